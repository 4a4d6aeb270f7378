"""Params → packed arrays for the kernel: the one place that knows both.

Every field of :class:`~sgcmg.sim.layout.Packed` is computed here by name; a
name the layout lacks, or a field left out, is an error, not a silent zero.
"""

from __future__ import annotations

import math

import numpy as np

from ..control import feedforward as ff
from ..control.filters import lowpass_coefficient, notch_coefficients
from ..control.observer import observer_bandwidth, observer_nominal_inertia
from ..control.schedule import notch_schedule_table
from ..models.sensors import quantise
from ..params import Params
from .layout import CTRL, NC, NS_POINTS, NX, STATE, Packed, pack_named

__all__ = ["pack_params", "pack", "initial_state", "initial_controller", "notch_coefficients_for", "notch_centre"]


def notch_centre(p: Params) -> float:
    """Centre of the fixed notch, Hz: ``filters.notch_frequency``, or the predicted two-inertia
    resonance when it is 0 (a direct drive must name a frequency, which the parameter checks enforce)."""
    return p.filters.notch_frequency or p.derived().resonance_frequency


def notch_coefficients_for(p: Params, centre: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Biquad (b, a) of the speed-loop notch at the speed-loop rate, centred at ``centre`` (Hz) or
    :func:`notch_centre`; the identity when the notch is off."""
    if not p.filters.notch:
        return np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    f0 = centre or notch_centre(p)
    return notch_coefficients(f0, p.filters.notch_depth, p.filters.notch_width, p.control.speed_loop_rate)


def _compensation_values(p: Params) -> dict:
    """The disturbance observer (which the adaptive anti-cogging also runs) and the scheduled notch;
    all zero when none of the three is on."""
    names = ["dob_est_on", "dob_on", "dob_a", "dob_kt", "dob_j_ts", "dob_gain", "ns_on", "ns_zz", "ns_zp",
             "ns_load_a"] + [f"ns_t{i}" for i in range(NS_POINTS)] + [f"ns_f{i}" for i in range(NS_POINTS)]
    values = dict.fromkeys(names, 0.0)
    dob = p.compensation.strategy == "dob"
    schedule = p.harmonic and p.filters.notch and p.filters.notch_schedule
    adapt = p.compensation.cogging_adaptation > 0.0
    if not (dob or schedule or adapt):
        return values
    d = p.derived()
    fs = p.control.speed_loop_rate
    values.update({
        "dob_est_on": 1.0, "dob_on": 1.0 if dob else 0.0,
        "dob_a": lowpass_coefficient(observer_bandwidth(p), fs),
        "dob_kt": d.torque_constant,
        "dob_j_ts": observer_nominal_inertia(p) * fs,
        "dob_gain": p.compensation.observer_gain / d.torque_constant,
    })
    if schedule:
        torques, freqs = notch_schedule_table(p, NS_POINTS)
        zeta_p = 0.5 * p.filters.notch_width
        values.update({"ns_on": 1.0, "ns_zp": zeta_p, "ns_zz": zeta_p * 10.0 ** (-p.filters.notch_depth / 20.0),
                       "ns_load_a": lowpass_coefficient(p.filters.schedule_filter, fs)})
        values.update({f"ns_t{i}": float(t) for i, t in enumerate(torques)})
        values.update({f"ns_f{i}": float(f) for i, f in enumerate(freqs)})
    return values


def pack_params(p: Params, cmd_row: int = 0, base_row: int = -1, inj_row: int = -1) -> np.ndarray:
    """The packed parameter row float[NP] of one case (layout :class:`~sgcmg.sim.layout.Packed`).

    Parameters
    ----------
    p : Params
    cmd_row, base_row, inj_row : int
        Rows of the case's input, base-motion and injection tables in the kernel's inputs
        (−1: no base motion, no injection).
    """
    d = p.derived()
    hd, m, br, c, sv = p.harmonic_drive, p.motor, p.bearing, p.control, p.solver
    b, a = notch_coefficients_for(p)
    ts_speed = 1.0 / c.speed_loop_rate
    mu, lag, slow = ff.adaptation_constants(p)
    values = {
        "direct": 0.0 if p.harmonic else 1.0,
        "inv_ratio": 1.0 / d.ratio,
        "ratio": d.ratio,
        "k1": hd.stiffness, "k_st": hd.hysteresis_coeff, "alpha": hd.hysteresis_exp,
        "compliance": {"seed": 0.0, "three_slope": 1.0, "dahl": 2.0}[hd.compliance_model],
        "k2": hd.stiffness_2, "k3": hd.stiffness_3, "t1": hd.torque_1, "t2": hd.torque_2,
        "h_loss": hd.hysteresis_loss,
        "inv_t_h": 1.0 / hd.dahl_torque if p.harmonic and hd.compliance_model == "dahl" else 0.0,
        "sigma_h": hd.dahl_stiffness,
        "i_q_sensor_offset": p.sensors.current_loop_offset,
        "i_q_sensor_gain": p.sensors.current_loop_gain,
        "i_q_sensor_noise": p.sensors.current_loop_noise,
        "noise_key": float(p.sensors.noise_seed),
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
        "h": d.angular_momentum, "j_g": d.load_inertia, "js_minus_jt": d.js_minus_jt,
        "coupling": p.gimbal.base_coupling,
        "locked": 1.0 if p.setup.locked_gimbal else 0.0,
        "dt": 1.0 / c.current_loop_rate, "substeps": float(sv.substeps),
        "method": 4.0 if sv.method == "rk4" else 2.0,
        "v_lim": d.voltage_limit, "i_lim": d.current_limit,
        "cur_kp": d.current_kp, "cur_ki": d.current_ki, "spd_kp": d.speed_kp, "spd_ki": d.speed_ki,
        "torque_mode": 1.0 if p.setup.mode == "torque" else 0.0,
        "speed_div": float(round(c.current_loop_rate / c.speed_loop_rate)),
        "save_div": float(round(c.current_loop_rate / sv.save_rate)),
        "gimbal_feedback": 1.0 if c.feedback == "gimbal" else 0.0,
        "dual": 1.0 if c.feedback == "dual" else 0.0, "outer_ki": d.outer_gain,
        "lsb_m": d.motor_encoder_lsb, "lsb_g": d.gimbal_encoder_lsb,
        "lpf_a": 1.0 - math.exp(-2 * math.pi * p.sensors.rate_filter_cutoff * ts_speed),
        "nb0": b[0], "nb1": b[1], "nb2": b[2], "na1": a[1], "na2": a[2],
        "inv_band_bear": 1.0 / sv.bearing_speed_band,
        "inv_band_motor": 1.0 / sv.motor_speed_band,
        "inv_band_twist": 1.0 / sv.twist_rate_band,
        "i_bound": sv.divergence_current_factor * d.current_limit,
        "cmd_row": float(cmd_row), "base_row": float(base_row), "inj_row": float(inj_row),
        "ff_fric": p.compensation.friction_feedforward, "ff_cog": p.compensation.cogging_feedforward,
        "inv_k_t": 1.0 / d.torque_constant,
        "ff_cog_lead": ff.cogging_lead(p), "ff_twist": p.compensation.twist_feedforward,
        "ff_lead": ff.feedforward_lead(p),
        "twist_hyst": 1.0 if p.compensation.twist_model == "hysteretic" else 0.0,
        "twist_step_max": ff.twist_rate_limit(p) / c.speed_loop_rate,
        "inv_ts": c.speed_loop_rate,
        "cog_mu": mu, "cog_obs_lag": lag, "cog_hp_a": slow,
        **_compensation_values(p),
    }
    return pack_named(Packed, values, "pack_params")


def pack(p: Params) -> Packed:
    """The packed parameters of ``p`` as the :class:`~sgcmg.sim.layout.Packed` tuple the kernel's laws take."""
    return Packed(*pack_params(p))


def initial_state(p: Params) -> np.ndarray:
    """Plant state at t = 0: at rest, δ = 0, no twist, no Dahl torques; float[NX]."""
    return np.zeros(NX)


def initial_controller(p: Params, x0: np.ndarray) -> np.ndarray:
    """Controller state at t = 0: integrators empty, encoder readings of x0; float[NC]."""
    c = np.zeros(NC)
    d = p.derived()
    motor_angle, gimbal_angle = x0[STATE.motor_angle], x0[STATE.gimbal_angle]
    if p.control.feedback == "gimbal":
        c[CTRL.enc_prev] = quantise(gimbal_angle, d.gimbal_encoder_lsb)
    else:
        c[CTRL.enc_prev] = quantise(motor_angle, d.motor_encoder_lsb)
    if p.control.feedback == "dual":
        c[CTRL.outer_angle_prev] = quantise(gimbal_angle, d.gimbal_encoder_lsb)
    # The disturbance observer reads the motor encoder (the gimbal encoder for direct drive).
    if p.harmonic:
        c[CTRL.dob_angle_prev] = quantise(motor_angle, d.motor_encoder_lsb)
    else:
        c[CTRL.dob_angle_prev] = quantise(gimbal_angle, d.gimbal_encoder_lsb)
    c[CTRL.cog_a_s] = p.compensation.cogging_feedforward * p.motor.cogging_torque
    # The cogging reference of the kernel's series at x0, as sim.plant.cogging_reference gives it.
    phase = p.motor.cogging_periods * motor_angle
    on = p.motor.cogging_torque != 0.0
    c[CTRL.cog_ref_theta] = motor_angle
    c[CTRL.cog_ref_sin] = math.sin(phase) if on else 0.0
    c[CTRL.cog_ref_cos] = math.cos(phase) if on else 1.0
    return c
