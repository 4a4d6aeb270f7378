"""The resolved parameter set of one gimbal servo, and the quantities derived from it."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ..models.pmsm import torque_factor
from ..models.sensors import encoder_lsb
from ..models.two_inertia import frequencies
from .schema import (
    OUTER_BANDWIDTH_FRACTION,
    BearingParams,
    CompensationParams,
    ControlParams,
    DriveParams,
    FilterParams,
    GimbalParams,
    HarmonicDriveParams,
    MetricsParams,
    MotorParams,
    ParameterError,
    ScenarioParams,
    SensorParams,
    SetupParams,
    SolverParams,
)
from .tuning import current_pi_gains, speed_pi_gains

__all__ = ["Params", "Derived"]


@dataclass(frozen=True, slots=True)
class Derived:
    """Quantities computed once from a parameter set (SI).

    Attributes
    ----------
    ratio : float
        Effective transmission ratio N (1 for direct drive).
    load_inertia : float
        J_gwz = I_w,zz + I_g,zz, gimbal-axis inertia of gimbal and rotor, kg·m².
    motor_side_inertia : float
        Harmonic drive: J_pw + J_hw; direct drive: J_pw + J_gwz (kg·m²).
    total_inertia_at_motor : float
        Rigid-body inertia seen by the motor, J_pw + J_hw + J_gwz/N², kg·m².
    angular_momentum : float
        Rotor angular momentum h = I_w,xx·Ω, N·m·s.
    torque_constant : float
        K_t = k·p_n·ψ_f with k = 3/2 (amplitude-invariant) or 1 (power-invariant), N·m/A.
    voltage_limit : float
        Largest dq voltage magnitude of the SVPWM inverter in its linear range, V.
    current_limit : float
        Largest dq current magnitude in the chosen convention, A.
    current_kp, current_ki : float
        Current PI gains (V/A, V/(A·s)).
    speed_kp, speed_ki : float
        Speed PI gains in motor units (A·s/rad, A/rad).
    antiresonance_frequency, resonance_frequency : float or None
        f_a and f_r of the linear two-inertia model, Hz (None for direct drive).
    js_minus_jt : float
        J_s − J_t, spin-axis minus transverse inertia of rotor and gimbal, kg·m².
    speed_crossover : float
        Rigid-body crossover ω_c = kp·K_t/J_tot of the speed loop, rad/s: 2π·control.speed_bandwidth
        for the derived gains, what an explicit control.speed_kp gives otherwise.
    motor_encoder_lsb, gimbal_encoder_lsb : float
        One count of each encoder, rad (0 for an ideal encoder).
    feedback_lsb : float
        One count of the encoder the speed PI reads, rad (motor or gimbal encoder; the motor
        encoder with the dual feedback).
    outer_gain : float
        Integral gain ω_o of the outer gimbal-rate loop of ``control.feedback = 'dual'``, 1/s:
        2π·control.outer_bandwidth, or 2π·OUTER_BANDWIDTH_FRACTION·control.speed_bandwidth when
        that is unset; 0 with motor or gimbal feedback.
    transverse_inertia : float
        J_t = I_w,yy + I_g,yy, transverse inertia of rotor and gimbal, kg·m².
    motor_rotor_inertia : float
        J_m, what turns at the motor speed relative to the base: J_pw (+ J_hw with a harmonic drive),
        kg·m²; with J_gwz the unit's inertia on the gimbal axis.
    """

    ratio: float
    load_inertia: float
    motor_side_inertia: float
    total_inertia_at_motor: float
    angular_momentum: float
    torque_constant: float
    torque_factor: float
    voltage_limit: float
    current_limit: float
    current_kp: float
    current_ki: float
    speed_kp: float
    speed_ki: float
    antiresonance_frequency: float | None
    resonance_frequency: float | None
    js_minus_jt: float
    speed_crossover: float
    motor_encoder_lsb: float
    gimbal_encoder_lsb: float
    feedback_lsb: float
    outer_gain: float
    transverse_inertia: float
    motor_rotor_inertia: float


@dataclass(frozen=True, slots=True)
class Params:
    """A complete, validated gimbal-servo parameter set with its scenario.

    ``provenance`` maps each dotted key to where its value came from,
    ``source`` names the preset or file the set was loaded from, and
    ``preset`` the preset at the root of its chain of files.
    """

    drive: DriveParams = field(default_factory=DriveParams)
    harmonic_drive: HarmonicDriveParams = field(default_factory=HarmonicDriveParams)
    motor: MotorParams = field(default_factory=MotorParams)
    gimbal: GimbalParams = field(default_factory=GimbalParams)
    bearing: BearingParams = field(default_factory=BearingParams)
    control: ControlParams = field(default_factory=ControlParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    filters: FilterParams = field(default_factory=FilterParams)
    compensation: CompensationParams = field(default_factory=CompensationParams)
    setup: SetupParams = field(default_factory=SetupParams)
    solver: SolverParams = field(default_factory=SolverParams)
    scenario: ScenarioParams = field(default_factory=ScenarioParams)
    metrics: MetricsParams = field(default_factory=MetricsParams)
    provenance: dict = field(default_factory=dict, compare=False)
    source: str = field(default="", compare=False)
    preset: str = field(default="seed-harmonic", compare=False)

    def __post_init__(self):
        _check_consistency(self)

    @property
    def harmonic(self) -> bool:
        """True when a harmonic drive sits between motor and gimbal."""
        return self.drive.kind == "harmonic"

    def derived(self) -> Derived:
        """The derived quantities (inertias, K_t, limits, gains, resonances)."""
        return _derive(self)

    def get(self, dotted: str):
        """Value of a dotted key such as ``'harmonic_drive.ratio'``."""
        section, name = dotted.split(".", 1)
        return getattr(getattr(self, section), name)

    def replace(self, **sections) -> Params:
        """A copy with whole sections replaced (validated again)."""
        return dataclasses.replace(self, **sections)


def _derive(p: Params) -> Derived:
    hd, m, g, c = p.harmonic_drive, p.motor, p.gimbal, p.control
    harmonic = p.harmonic
    n = hd.ratio if harmonic else 1.0
    j_load = g.rotor_inertia[2] + g.gimbal_inertia[2]
    if harmonic:
        j_motor = m.rotor_inertia + hd.wave_generator_inertia
        j_total = j_motor + j_load / n**2
    else:
        j_motor = m.rotor_inertia + j_load
        j_total = j_motor
    k = torque_factor(m.dq_convention)
    k_t = k * m.pole_pairs * m.flux_linkage
    # The linear SVPWM range reaches V_dc/√3 in phase amplitude; the
    # power-invariant transform scales dq voltages and currents by √(3/2).
    scale = math.sqrt(1.5) if m.dq_convention == "power-invariant" else 1.0
    v_lim = m.dc_bus_voltage / math.sqrt(3.0) * scale
    i_lim = m.current_limit * scale
    cur_kp, cur_ki = current_pi_gains(m.inductance_q, m.resistance, c.current_bandwidth)
    cur_kp = c.current_kp if c.current_kp is not None else cur_kp
    cur_ki = c.current_ki if c.current_ki is not None else cur_ki
    spd_kp, spd_ki = speed_pi_gains(j_total, k_t, c.speed_bandwidth, c.speed_integral_ratio)
    if c.speed_kp is not None:
        spd_kp = c.speed_kp
        spd_ki = spd_kp * (2.0 * math.pi * c.speed_bandwidth) / c.speed_integral_ratio  # the rule's zero, this kp
    spd_ki = c.speed_ki if c.speed_ki is not None else spd_ki
    f_a, f_r = frequencies(j_motor, j_load, hd.stiffness, n) if harmonic else (None, None)
    js_minus_jt = (g.rotor_inertia[0] + g.gimbal_inertia[0]) - (g.rotor_inertia[1] + g.gimbal_inertia[1])
    lsb_m, lsb_g = encoder_lsb(p.sensors.motor_encoder_bits), encoder_lsb(p.sensors.gimbal_encoder_bits)
    outer_gain = 0.0
    if c.feedback == "dual":
        f_o = c.outer_bandwidth if c.outer_bandwidth is not None else OUTER_BANDWIDTH_FRACTION * c.speed_bandwidth
        outer_gain = 2 * math.pi * f_o
    return Derived(n, j_load, j_motor, j_total, g.rotor_inertia[0] * g.rotor_spin_rate, k_t, k,
                   v_lim, i_lim, cur_kp, cur_ki, spd_kp, spd_ki, f_a, f_r, js_minus_jt,
                   spd_kp * k_t / j_total, lsb_m, lsb_g, lsb_g if c.feedback == "gimbal" else lsb_m, outer_gain,
                   g.rotor_inertia[1] + g.gimbal_inertia[1],
                   m.rotor_inertia + (hd.wave_generator_inertia if harmonic else 0.0))


def _check_consistency(p: Params) -> None:
    """Checks that involve more than one key; each names the keys involved."""
    c, s = p.control, p.solver
    ratio = c.current_loop_rate / c.speed_loop_rate
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ParameterError(
            f"key 'control.speed_loop_rate' = {c.speed_loop_rate:g}: the current-loop rate "
            f"({c.current_loop_rate:g} Hz) must be a whole multiple of it")
    save = c.current_loop_rate / s.save_rate
    if abs(save - round(save)) > 1e-9 or round(save) < 1:
        raise ParameterError(
            f"key 'solver.save_rate' = {s.save_rate:g}: must divide the current-loop rate "
            f"({c.current_loop_rate:g} Hz) into a whole number of ticks")
    if c.current_bandwidth > c.current_loop_rate / 4:
        raise ParameterError(
            f"key 'control.current_bandwidth' = {c.current_bandwidth:g}: must be at most a quarter "
            f"of control.current_loop_rate ({c.current_loop_rate / 4:g} Hz) for a discrete PI to be stable")
    if c.speed_bandwidth > c.speed_loop_rate / 10:
        raise ParameterError(
            f"key 'control.speed_bandwidth' = {c.speed_bandwidth:g}: must be at most a tenth "
            f"of control.speed_loop_rate ({c.speed_loop_rate / 10:g} Hz)")
    if p.sensors.rate_filter_cutoff >= c.speed_loop_rate / 2:
        raise ParameterError(
            f"key 'sensors.rate_filter_cutoff' = {p.sensors.rate_filter_cutoff:g}: must be below the "
            f"speed loop's Nyquist frequency ({c.speed_loop_rate / 2:g} Hz)")
    f = p.filters
    if f.notch and f.notch_frequency >= c.speed_loop_rate / 2:
        raise ParameterError(
            f"key 'filters.notch_frequency' = {f.notch_frequency:g}: must be below the speed loop's "
            f"Nyquist frequency ({c.speed_loop_rate / 2:g} Hz)")
    if f.notch_schedule and not f.notch:
        raise ParameterError("key 'filters.notch_schedule' = true needs filters.notch = true (it schedules the notch)")
    if f.notch and f.notch_frequency == 0.0 and not p.harmonic:
        # 0 means "the predicted two-inertia resonance", which a direct drive does not have.
        raise ParameterError(
            "key 'filters.notch_frequency' = 0: a direct drive has no predicted resonance to centre the "
            "notch on; allowed: a frequency > 0 below the speed loop's Nyquist frequency "
            f"({c.speed_loop_rate / 2:g} Hz), or filters.notch = false")
    comp = p.compensation
    if comp.strategy == "dob" and comp.observer_bandwidth >= c.speed_loop_rate / 2:
        raise ParameterError(
            f"key 'compensation.observer_bandwidth' = {comp.observer_bandwidth:g}: must be below the speed "
            f"loop's Nyquist frequency (control.speed_loop_rate / 2 = {c.speed_loop_rate / 2:g} Hz)")
    if comp.cogging_adaptation != 0.0 and comp.cogging_feedforward == 0.0:
        raise ParameterError(
            f"key 'compensation.cogging_adaptation' = {comp.cogging_adaptation:g}: adapts the anti-cogging table, "
            "which is off (compensation.cogging_feedforward = 0); allowed: 0, or a cogging_feedforward > 0 "
            "(the fraction of the nominal table the adaptation starts from)")
    if comp.twist_feedforward != 0.0 and not p.harmonic:
        raise ParameterError(
            f"key 'compensation.twist_feedforward' = {comp.twist_feedforward:g}: a direct drive has no flexspline "
            "twist to compensate; allowed: 0 with drive.kind = 'direct'")
    if comp.twist_feedforward != 0.0 and c.feedback == "gimbal":
        # With the gimbal encoder in the loop the gimbal itself would be asked to move the extra twist rate.
        raise ParameterError(
            f"key 'compensation.twist_feedforward' = {comp.twist_feedforward:g}: winds the flexspline ahead of "
            f"the load through the motor-speed reference, which needs control.feedback = 'motor' or 'dual' "
            f"(it is '{c.feedback}'); allowed: 0 with gimbal feedback")
    if c.feedback == "dual" and not p.harmonic:
        raise ParameterError(
            "key 'control.feedback' = 'dual': closes an outer loop on the gimbal encoder around the motor "
            "encoder's, and a direct drive has one encoder on one shaft; allowed: 'gimbal' or 'motor' with "
            "drive.kind = 'direct'")
    if c.outer_bandwidth is not None and c.feedback != "dual":
        raise ParameterError(
            f"key 'control.outer_bandwidth' = {c.outer_bandwidth:g}: sets the outer gimbal-rate loop of the dual "
            f"feedback, which is off (control.feedback = '{c.feedback}'); allowed: unset, or control.feedback = "
            "'dual'")
    if c.feedback == "dual" and c.outer_bandwidth is not None and c.outer_bandwidth > c.speed_loop_rate / 10:
        raise ParameterError(
            f"key 'control.outer_bandwidth' = {c.outer_bandwidth:g}: must be at most a tenth of "
            f"control.speed_loop_rate ({c.speed_loop_rate / 10:g} Hz)")
    if comp.twist_model == "hysteretic":
        hd = p.harmonic_drive
        if comp.twist_feedforward == 0.0:
            raise ParameterError(
                "key 'compensation.twist_model' = 'hysteretic': models the twist of the lost-motion "
                "feedforward, which is off (compensation.twist_feedforward = 0); allowed: 'linear', or a "
                "twist_feedforward > 0")
        # The branches must rise outside (−d_m, d_m) with d_m = (α·K_st/K1)^(1/(1−α)) well below 1 rad.
        if hd.hysteresis_exp > 1.0 or hd.hysteresis_exp * hd.hysteresis_coeff >= hd.stiffness:
            raise ParameterError(
                f"key 'compensation.twist_model' = 'hysteretic': solves the flexspline law for the twist, "
                f"which needs harmonic_drive.hysteresis_exp α ≤ 1 and α·hysteresis_coeff < stiffness; it has "
                f"α = {hd.hysteresis_exp:g}, K_st = {hd.hysteresis_coeff:g}, K1 = {hd.stiffness:g}; "
                "allowed: 'linear'")
    hd = p.harmonic_drive
    if hd.compliance_model != "seed":
        if hd.compliance_model == "three_slope" and hd.torque_2 < hd.torque_1:
            raise ParameterError(
                f"key 'harmonic_drive.torque_2' = {hd.torque_2:g}: below harmonic_drive.torque_1 = {hd.torque_1:g}; "
                "the three-slope law needs T1 ≤ T2 [N·m]")
        # The compensation's models of the flexspline are the seed law's (its branches, tangent stiffness).
        for key, on in (("compensation.twist_model = 'hysteretic'", comp.twist_model == "hysteretic"),
                        ("filters.notch_schedule = true", p.filters.notch and p.filters.notch_schedule)):
            if on:
                raise ParameterError(
                    f"key 'harmonic_drive.compliance_model' = '{hd.compliance_model}': {key} models the flexspline "
                    f"by the seed law; allowed with {hd.compliance_model}: compensation.twist_model = 'linear', no "
                    f"notch schedule")
    if p.setup.mode == "torque" and not p.scenario.input_table:
        raise ParameterError(
            "key 'setup.mode' = 'torque': the speed loop is open and i_q* follows the 'i_q_cmd' column of "
            "scenario.input_table, which is not set; allowed: 'speed', or a scenario.input_table")
    if p.scenario.name == "table" and not p.scenario.table:
        raise ParameterError("key 'scenario.table' is empty: scenario 'table' needs a CSV file 't,gimbal_rate_cmd'")
    if p.metrics.split_frequency >= s.save_rate / 2:
        raise ParameterError(
            f"key 'metrics.split_frequency' = {p.metrics.split_frequency:g}: must be below the Nyquist "
            f"frequency of the saved series (solver.save_rate / 2 = {s.save_rate / 2:g} Hz)")
    sc = p.scenario
    if sc.name == "sine" and sc.period < 2.0 / c.speed_loop_rate:
        raise ParameterError(
            f"key 'scenario.period' = {sc.period:g}: a sine faster than the speed loop's Nyquist frequency "
            f"cannot be followed; allowed: a period >= 2 / control.speed_loop_rate = {2.0 / c.speed_loop_rate:g} s")

