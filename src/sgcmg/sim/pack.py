"""Params → packed arrays for the kernel (the one place that knows both)."""

from __future__ import annotations

import math

import numpy as np

from ..models.harmonic_drive import branch_turning_twist, flexspline_torque, twist_under_torque
from ..params import Params
from . import layout as L

__all__ = ["pack_params", "initial_state", "initial_controller", "notch_coefficients_for", "encoder_lsb", "cogging_lead",
           "feedforward_lead", "reversal_jump", "speed_crossover", "twist_rate_limit"]


def encoder_lsb(bits: int) -> float:
    """Angle of one encoder count, rad (0 for an ideal encoder, ``bits = 0``)."""
    return 0.0 if bits == 0 else 2 * math.pi / 2**bits


def notch_coefficients_for(p: Params, centre: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Biquad (b, a) of the speed-loop notch at the speed-loop rate; identity when off.

    The centre is ``centre`` (Hz) if given, else ``filters.notch_frequency``, else
    the predicted two-inertia resonance (a direct drive must name a frequency,
    which the parameter checks enforce).
    """
    if not p.filters.notch:
        return np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    from ..control.filters import notch_coefficients

    f0 = centre or p.filters.notch_frequency or p.derived().resonance_frequency
    return notch_coefficients(f0, p.filters.notch_depth, p.filters.notch_width, p.control.speed_loop_rate)


def cogging_lead(p: Params) -> float:
    """Anti-cogging lead τ, s: ``compensation.cogging_lead``, or when unset the delay from the encoder
    sample to the motor torque, T_s/2 (i_q* held over the speed period) + 1/(2π·f_cc) (current-loop
    lag) + T/2 (voltage held over the current tick)."""
    if p.compensation.cogging_lead is not None:
        return p.compensation.cogging_lead
    c = p.control
    return 0.5 / c.speed_loop_rate + 1.0 / (2 * math.pi * c.current_bandwidth) + 0.5 / c.current_loop_rate


def feedforward_lead(p: Params) -> float:
    """Lead τ_ff (s) of the twist model on the command: ``compensation.feedforward_lead``, or when
    unset 1/ω_c with the hysteretic twist model (the time constant of the closed speed loop that
    executes it; of 0.5, 1, 1.5 and 2 times that, 1 measured best) and 0 otherwise."""
    comp = p.compensation
    if comp.feedforward_lead is not None:
        return comp.feedforward_lead
    if comp.twist_model != "hysteretic":
        return 0.0
    return 1.0 / speed_crossover(p)


def speed_crossover(p: Params) -> float:
    """Rigid-body crossover ω_c = kp·K_t/J (rad/s) of the speed loop: 2π·f_c when the gains come from
    control.speed_bandwidth (parameters.md V8), and what control.speed_kp gives otherwise."""
    d = p.derived()
    return d.speed_kp * d.torque_constant / d.total_inertia_at_motor


def reversal_jump(p: Params) -> float:
    """Lost-motion jump (rad) of the hysteretic twist model at a load reversal: from the loading
    branch's top at −d_m to the twist on its rising part with the same torque (42 µrad for the seed)."""
    hd = p.harmonic_drive
    k1, k_st, alpha = hd.stiffness, hd.hysteresis_coeff, hd.hysteresis_exp
    d_m = branch_turning_twist(k1, k_st, alpha)
    if d_m == 0.0:
        return 0.0
    t_top = flexspline_torque(-d_m, 1.0, k1, k_st, alpha, 1.0)   # the loading branch's top
    return d_m + twist_under_torque(0.0, t_top, 0.0, k1, k_st, alpha, 1.0)


def twist_rate_limit(p: Params) -> float:
    """Largest twist rate (rad/s) the lost-motion feedforward asks for (0 = none):
    ``compensation.twist_rate_limit``, or when unset with the hysteretic model the reversal jump
    spread over the closed speed loop's lag 1/ω_c (:func:`speed_crossover`)."""
    comp = p.compensation
    if comp.twist_rate_limit is not None:
        return comp.twist_rate_limit
    if comp.twist_model != "hysteretic":
        return 0.0
    return reversal_jump(p) * speed_crossover(p)


def _adaptation_values(p: Params) -> dict:
    """Packed values of the adaptive anti-cogging (all zero when off)."""
    comp = p.compensation
    if comp.cogging_adaptation == 0.0:
        return {"cog_mu": 0.0, "cog_obs_lag": 0.0, "cog_hp_a": 0.0}
    from ..control import compensation as cmp
    from ..control.filters import lowpass_coefficient

    fs = p.control.speed_loop_rate
    return {"cog_mu": 1.0 / (comp.cogging_adaptation * fs),
            "cog_obs_lag": 1.0 / fs + 1.0 / (2 * math.pi * cmp.observer_bandwidth(p)),
            "cog_hp_a": lowpass_coefficient(ADAPTATION_SLOW_HZ, fs)}


#: Corner (Hz) of the slow part (friction, load) taken out of the observer estimate before it is
#: correlated with the cogging phase.
ADAPTATION_SLOW_HZ = 2.0


def _compensation_values(p: Params) -> dict:
    """Packed values of the disturbance observer (which the adaptive anti-cogging also runs) and the
    scheduled notch (all zero when none of the three is on)."""
    names = ["dob_est_on", "dob_on", "dob_a", "dob_kt", "dob_j_ts", "dob_gain", "ns_on", "ns_zz", "ns_zp",
             "ns_load_a"] + [f"ns_t{i}" for i in range(L.NS_POINTS)] + [f"ns_f{i}" for i in range(L.NS_POINTS)]
    values = dict.fromkeys(names, 0.0)
    dob = p.compensation.strategy == "dob"
    schedule = p.harmonic and p.filters.notch and p.filters.notch_schedule
    adapt = p.compensation.cogging_adaptation > 0.0
    if not (dob or schedule or adapt):
        return values
    # Imported here: compensation pulls in python-control, which a plain run does not need.
    from ..control import compensation as comp
    from ..control.filters import lowpass_coefficient

    d = p.derived()
    fs = p.control.speed_loop_rate
    values.update({
        "dob_est_on": 1.0, "dob_on": 1.0 if dob else 0.0,
        "dob_a": lowpass_coefficient(comp.observer_bandwidth(p), fs),
        "dob_kt": d.torque_constant,
        "dob_j_ts": comp.observer_nominal_inertia(p) * fs,
        "dob_gain": p.compensation.observer_gain / d.torque_constant,
    })
    if schedule:
        torques, freqs = comp.notch_schedule_table(p, L.NS_POINTS)
        zeta_p = 0.5 * p.filters.notch_width
        values.update({"ns_on": 1.0, "ns_zp": zeta_p, "ns_zz": zeta_p * 10.0 ** (-p.filters.notch_depth / 20.0),
                       "ns_load_a": lowpass_coefficient(p.filters.schedule_filter, fs)})
        values.update({f"ns_t{i}": float(t) for i, t in enumerate(torques)})
        values.update({f"ns_f{i}": float(f) for i, f in enumerate(freqs)})
    return values


def pack_params(p: Params, cmd_row: int = 0, base_row: int = -1, inj_row: int = -1) -> np.ndarray:
    """The packed parameter row float[NP] of one case (layout ``PARAM_NAMES``)."""
    d = p.derived()
    hd, m, g, br, c, s, sv = p.harmonic_drive, p.motor, p.gimbal, p.bearing, p.control, p.sensors, p.solver
    b, a = notch_coefficients_for(p)
    ts_speed = 1.0 / c.speed_loop_rate
    values = {
        "direct": 0.0 if p.harmonic else 1.0,
        "inv_ratio": 1.0 / d.ratio,
        "ratio": d.ratio,
        "k1": hd.stiffness, "k_st": hd.hysteresis_coeff, "alpha": hd.hysteresis_exp,
        "inv_j_m": 1.0 / d.motor_side_inertia,
        "inv_j_l": 1.0 / d.load_inertia,
        "t_c": hd.coulomb_torque, "t_s": hd.stribeck_torque, "inv_w_s": 1.0 / hd.stribeck_speed,
        "eps": hd.stribeck_exp, "k_vh": hd.viscous_coeff,
        "r_s": m.resistance, "l_d": m.inductance_d, "l_q": m.inductance_q,
        "inv_ld": 1.0 / m.inductance_d, "inv_lq": 1.0 / m.inductance_q,
        "psi_f": m.flux_linkage, "p_n": float(m.pole_pairs), "k_torque": d.torque_factor,
        "tfp_c": m.coulomb_torque, "tfp_v": m.viscous_coeff,
        "cog_amp": m.cogging_torque, "cog_periods": float(m.cogging_periods),
        "ripple_frac": m.ripple_fraction, "ripple_order": float(m.ripple_order),
        "k_c": br.coulomb_torque, "inv_k_c": 1.0 / br.coulomb_torque if br.coulomb_torque > 0 else 0.0,
        "k_v": br.viscous_coeff, "sigma": br.dahl_stiffness,
        "lam": br.dahl_exp, "coulomb_on": 1.0 if br.friction_model == "sum" else 0.0,
        "h": d.angular_momentum, "j_g": d.load_inertia,
        "js_minus_jt": (g.rotor_inertia[0] + g.gimbal_inertia[0]) - (g.rotor_inertia[1] + g.gimbal_inertia[1]),
        "dt": 1.0 / c.current_loop_rate, "substeps": float(sv.substeps),
        "rk_order": 4.0 if sv.method == "rk4" else 2.0,
        "v_lim": d.voltage_limit, "i_lim": d.current_limit,
        "cur_kp": d.current_kp, "cur_ki": d.current_ki, "spd_kp": d.speed_kp, "spd_ki": d.speed_ki,
        "speed_div": float(round(c.current_loop_rate / c.speed_loop_rate)),
        "save_div": float(round(c.current_loop_rate / sv.save_rate)),
        "gimbal_feedback": 1.0 if c.feedback == "gimbal" else 0.0,
        "lsb_m": encoder_lsb(s.motor_encoder_bits), "lsb_g": encoder_lsb(s.gimbal_encoder_bits),
        "lpf_a": 1.0 - math.exp(-2 * math.pi * s.rate_filter_cutoff * ts_speed),
        "nb0": b[0], "nb1": b[1], "nb2": b[2], "na1": a[1], "na2": a[2],
        "inv_band_bear": 1.0 / sv.bearing_speed_band,
        "inv_band_motor": 1.0 / sv.motor_speed_band,
        "inv_band_twist": 1.0 / sv.twist_rate_band,
        "i_bound": sv.divergence_current_factor * d.current_limit,
        "cmd_row": float(cmd_row), "base_row": float(base_row),
        "ff_fric": p.compensation.friction_feedforward, "ff_cog": p.compensation.cogging_feedforward,
        "inv_k_t": 1.0 / d.torque_constant, "inj_row": float(inj_row),
        "ff_cog_lead": cogging_lead(p), "ff_twist": p.compensation.twist_feedforward,
        "ff_lead": feedforward_lead(p),
        "twist_hyst": 1.0 if p.compensation.twist_model == "hysteretic" else 0.0,
        "twist_step_max": twist_rate_limit(p) / c.speed_loop_rate,
        "inv_ts": c.speed_loop_rate,
        **_adaptation_values(p),
        **_compensation_values(p),
    }
    row = np.empty(L.NP)
    for i, name in enumerate(L.PARAM_NAMES):
        row[i] = values[name]
    return row


def initial_state(p: Params) -> np.ndarray:
    """Plant state at t = 0: at rest, δ = 0, no twist, no Dahl torque; float[NX]."""
    return np.zeros(L.NX)


def initial_controller(p: Params, x0: np.ndarray) -> np.ndarray:
    """Controller state at t = 0: integrators empty, encoder reading of x0; float[NC]."""
    c = np.zeros(L.NC)
    s = p.sensors
    if p.control.feedback == "motor":
        lsb, angle = encoder_lsb(s.motor_encoder_bits), x0[L.X_MOTOR_ANGLE]
    else:
        lsb, angle = encoder_lsb(s.gimbal_encoder_bits), x0[L.X_GIMBAL_ANGLE]
    c[L.C_ENC_PREV] = angle if lsb == 0.0 else math.floor(angle / lsb) * lsb
    # The disturbance observer reads the motor encoder (the gimbal encoder for direct drive).
    if p.harmonic:
        lsb, angle = encoder_lsb(s.motor_encoder_bits), x0[L.X_MOTOR_ANGLE]
    else:
        lsb, angle = encoder_lsb(s.gimbal_encoder_bits), x0[L.X_GIMBAL_ANGLE]
    c[L.C_DOB_ANGLE_PREV] = angle if lsb == 0.0 else math.floor(angle / lsb) * lsb
    c[L.C_COG_A_S] = p.compensation.cogging_feedforward * p.motor.cogging_torque
    # The cogging reference of the kernel's series at x0, as sim.kernel.cogging_reference gives it.
    theta = x0[L.X_MOTOR_ANGLE]
    phase = p.motor.cogging_periods * theta
    on = p.motor.cogging_torque != 0.0
    c[L.C_COG_REF_THETA] = theta
    c[L.C_COG_REF_SIN] = math.sin(phase) if on else 0.0
    c[L.C_COG_REF_COS] = math.cos(phase) if on else 1.0
    return c
