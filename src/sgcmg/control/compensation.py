"""Resonance compensation beyond the notch: a motor-side disturbance observer (DOB).

Why a disturbance observer
--------------------------
With motor-encoder (collocated) feedback the PI speed loop already damps the
harmonic-drive mode (closed-loop ζ ≈ 0.07 at 5 Hz); a notch at f_r takes that
damping away.  What excites the gimbal near f_r in the seed's servo is a
*motor-side torque disturbance*: cogging (24 periods/rev at 40 rpm = 16 Hz),
torque ripple (6th electrical harmonic, 16 Hz at 2 deg/s) and the mesh
friction.  Under load the flexspline's hysteresis term K_st·|Δθ|^α·sign(Δθ̇)
holds small twist oscillations almost rigid, so the gimbal follows that
disturbance through the whole inertia J_tot; either way the remedy is to
reject the disturbance where it enters, at the motor, with a bandwidth
well above 16 Hz.  The PI speed loop cannot do that at its 5 Hz crossover,
and raising its gain is limited by the rate low-pass and the resonance.
A DOB (Ohnishi; Umeno & Hori, IEEE TIE 38(5), 1991) estimates the torque
that the nominal motor inertia does not explain and cancels it inside the
speed loop: friction compensation and cogging/ripple rejection from one
block, tuned from J_pw + J_hw, K_t and the sample rate alone.

Discrete law (the kernel's ``speed_loop``), at the speed period T_s::

    r[k]     = (θ_m[k] − θ_m[k−1]) / T_s                 raw motor rate (mean over the period)
    d_raw[k] = K_t·(i*[k−1] + i*[k−2])/2 − J_n·(r[k] − r[k−1]) / T_s
    d̂[k]     = d̂[k−1] + a_q·(d_raw[k] − d̂[k−1]),   a_q = 1 − exp(−2π f_q T_s)
    i*[k]    = PI[k] + β·d̂[k] / K_t

``r[k] − r[k−1]`` is the angle's second difference, the acceleration
averaged over a triangle centred at ``k−1`` that spans the two previous
current references, hence their mean: for a rigid J_n and an ideal current
loop the estimate is exact.  In z, with ``Q(z) = a_q z/(z − 1 + a_q)``::

    i*_comp = β·Q(z)·[(z + 1)/(2 z²)·i* − J_n/(K_t T_s)·(1 − z⁻¹)·r]

Tuning from the plant
---------------------
* J_n = J_pw + J_hw ('motor', default): the flexspline torque T_cfs/N is part
  of the estimated disturbance, so the observer also cancels the load's
  reaction and the speed loop sees the motor inertia alone (robust to the
  load side, which is what changes with K_st and load).  'total' uses
  J_pw + J_hw + J_gwz/N² (a rigid-body observer).
* f_q (``compensation.observer_bandwidth``, 0 = automatic) =
  min(0.15·f_s, 20·f_r): as fast as the sampled loop allows.  The
  residual disturbance is about f/f_q of the input, and the delay of the
  sampled loop (backward difference, second difference and hold, about
  1.5 periods) is what limits f_q: at 0.15·f_s (300 Hz at 2 kHz) the
  linear loop keeps GM ≈ 10 dB and PM ≈ 58° on the seed plant, both with a
  free flexspline and with one locked by the hysteresis term.
* The PI is the same as without the observer (gains from J_tot); with
  J_n = J_pw + J_hw its crossover rises by J_tot/J_n ≈ 1.4.

The linear model below is the same discrete law, so its margins are those
of the kernel's loop (loop broken at the current reference i_q*, the
observer's use of i* counted as part of the controller).
"""

from __future__ import annotations

import math
from typing import Literal

import control
import numpy as np

from .filters import lowpass_coefficient

__all__ = [
    "observer_bandwidth",
    "observer_nominal_inertia",
    "dob_transfer_functions",
    "compensated_speed_loop",
    "loaded_twist",
    "tangent_stiffness",
    "resonance_at_load",
    "reference_load_torque",
    "notch_schedule_table",
]


def observer_nominal_inertia(p) -> float:
    """Nominal inertia J_n of the observer (kg·m², motor shaft) for a parameter set."""
    d = p.derived()
    if p.compensation.observer_inertia == "total" or not p.harmonic:
        return d.total_inertia_at_motor
    return d.motor_side_inertia


def observer_bandwidth(p) -> float:
    """Observer bandwidth f_q (Hz): ``compensation.observer_bandwidth`` or min(0.15·f_s, 20·f_r)."""
    f_q = p.compensation.observer_bandwidth
    if f_q > 0.0:
        return f_q
    fs = p.control.speed_loop_rate
    f_r = p.derived().resonance_frequency
    return 0.15 * fs if f_r is None else min(0.15 * fs, 20.0 * f_r)


def dob_transfer_functions(J_n: float, K_t: float, f_q: float, fs: float, beta: float = 1.0):
    """The observer's two transfer functions to the compensating current (A), discrete at f_s.

    Returns
    -------
    from_current, from_rate : control.TransferFunction
        ``i*_comp = from_current·i* + from_rate·r`` (r: raw motor rate, rad/s).
    """
    Ts = 1.0 / fs
    a = lowpass_coefficient(f_q, fs)
    q = control.tf([a, 0.0], [1.0, a - 1.0], Ts)
    from_current = beta * q * control.tf([0.5, 0.5], [1.0, 0.0, 0.0], Ts)
    from_rate = -beta * J_n / (K_t * Ts) * q * control.tf([1.0, -1.0], [1.0, 0.0], Ts)
    return from_current, from_rate


def _discrete_plant_two_outputs(plant, K_t, w_ci, Ts, feedback, N):
    """ZOH model from i_q* to [fed-back rate measurement, motor-rate measurement, motor speed, gimbal rate].

    Both measurements are backward differences of the sampled angles, modelled
    exactly as the mean rate over the last period (as in
    :func:`sgcmg.analysis.linear.speed_loop`).
    """
    Ap, Bp, Cp = (np.asarray(m, float) for m in (plant.A, plant.B, plant.C))
    n = Ap.shape[0]
    c_fb = Cp[0] if feedback == "motor" else N * Cp[1]
    c_m = Cp[0]
    # Continuous augmented state [i_q, x_p, θ_fb, θ_m].
    A = np.zeros((n + 3, n + 3))
    A[0, 0] = -w_ci
    A[1:n + 1, 0] = K_t * Bp[:, 0]
    A[1:n + 1, 1:n + 1] = Ap
    A[n + 1, 1:n + 1] = c_fb
    A[n + 2, 1:n + 1] = c_m
    B = np.zeros((n + 3, 1))
    B[0, 0] = w_ci
    disc = control.sample_system(control.ss(A, B, np.eye(n + 3), np.zeros((n + 3, 1))), Ts, method="zoh")
    Phi, Gam = np.asarray(disc.A), np.asarray(disc.B)
    nx = n + 1
    # States [i_q, x_p, r_fb, r_m]; the angles are replaced by their differences / Ts.
    Ad = np.zeros((nx + 2, nx + 2))
    Ad[:nx, :nx] = Phi[:nx, :nx]
    Ad[nx, :nx] = Phi[nx, :nx] / Ts
    Ad[nx + 1, :nx] = Phi[nx + 1, :nx] / Ts
    Bd = np.zeros((nx + 2, 1))
    Bd[:nx, 0] = Gam[:nx, 0]
    Bd[nx, 0] = Gam[nx, 0] / Ts
    Bd[nx + 1, 0] = Gam[nx + 1, 0] / Ts
    Cd = np.zeros((4, nx + 2))
    Cd[0, nx] = 1.0
    Cd[1, nx + 1] = 1.0
    Cd[2, 1:nx] = Cp[0]
    Cd[3, 1:nx] = Cp[1]
    return control.ss(Ad, Bd, Cd, np.zeros((4, 1)), Ts, inputs=["current_ref_applied"],
                      outputs=["rate_meas", "rate_meas_motor", "motor_speed", "gimbal_rate"], name="plant_d")


def compensated_speed_loop(
    plant: control.StateSpace,
    K_t: float,
    kp: float,
    ki: float,
    speed_rate_hz: float,
    current_bandwidth_hz: float,
    rate_filter_hz: float,
    feedback: Literal["motor", "gimbal"] = "motor",
    N: float = 1.0,
    notch: tuple[np.ndarray, np.ndarray] | None = None,
    dob: tuple[float, float, float] | None = None,
):
    """The discrete speed loop with the optional notch and disturbance observer, and its margins.

    Same structure and conventions as :func:`sgcmg.analysis.linear.speed_loop`
    (PI on the low-passed backward-difference rate, notch on the PI output),
    plus the observer of this module added to the PI output before the notch.

    Parameters
    ----------
    plant, K_t, kp, ki, speed_rate_hz, current_bandwidth_hz, rate_filter_hz, feedback, N, notch
        As in :func:`sgcmg.analysis.linear.speed_loop`.
    dob : (J_n, f_q, beta) or None
        Observer nominal inertia (kg·m², motor shaft), bandwidth (Hz) and
        feedback fraction (-); None for no observer.

    Returns
    -------
    sgcmg.analysis.linear.SpeedLoop
        ``open_loop`` is L(z) broken at i_q* (the observer's internal use of
        i_q* closed inside the controller); ``closed_loop`` from ``rate_ref``
        to ``controlled_rate``, ``motor_speed``, ``gimbal_rate``, ``current_ref``.
    """
    from ..analysis.linear import SpeedLoop, _margins

    Ts = 1.0 / speed_rate_hz
    w_ci = 2.0 * math.pi * current_bandwidth_hz
    plant_d = _discrete_plant_two_outputs(plant, K_t, w_ci, Ts, feedback, N)
    a = lowpass_coefficient(rate_filter_hz, speed_rate_hz)
    lpf = control.ss(control.tf([a, 0.0], [1.0, a - 1.0], Ts), inputs=["rate_meas"], outputs=["rate_filt"], name="lpf")
    pi = control.ss(control.tf([kp, ki * Ts - kp], [1.0, -1.0], Ts), inputs=["error"], outputs=["current_pi"], name="pi")
    if notch is None:
        nf = control.ss([], [], [], [[1.0]], Ts)
    else:
        nf = control.ss(control.tf(np.asarray(notch[0], float), np.asarray(notch[1], float), Ts))
    nf = control.ss(nf, inputs=["current_sum"], outputs=["current_ref"], name="notch")
    ctrl_blocks = [lpf, pi, nf, control.summing_junction(inputs=["rate_ref", "-rate_filt"], output="error",
                                                         dt=Ts, name="err")]
    if dob is None:
        # The motor-rate input is unused without the observer (a zero gain keeps the signal defined).
        ctrl_blocks += [control.ss([], [], [], [[0.0]], Ts, inputs=["rate_meas_motor"], outputs=["comp_r"], name="dob_r"),
                        control.summing_junction(inputs=["current_pi", "comp_r"], output="current_sum", dt=Ts,
                                                 name="add")]
    else:
        J_n, f_q, beta = dob
        f_cur, f_rate = dob_transfer_functions(J_n, K_t, f_q, speed_rate_hz, beta)
        # The observer reads the controller's own output i_q* (a copy of the notch output).
        ctrl_blocks += [
            control.ss(f_cur, inputs=["current_ref"], outputs=["comp_i"], name="dob_i"),
            control.ss(f_rate, inputs=["rate_meas_motor"], outputs=["comp_r"], name="dob_r"),
            control.summing_junction(inputs=["current_pi", "comp_i", "comp_r"], output="current_sum", dt=Ts,
                                     name="add"),
        ]
    ctrl = control.interconnect(ctrl_blocks, inputs=["rate_ref", "rate_meas", "rate_meas_motor"],
                                outputs=["current_ref"], check_unused=False, name="controller")
    # Open loop at i_q*: L = −K_y·P_y (the sign of the summing junction removed), K_y the
    # controller from the two measurements.
    open_loop = -control.series(plant_d[[0, 1], 0], ctrl[0, [1, 2]])
    ctrl_cl = control.ss(ctrl, inputs=["rate_ref", "rate_meas", "rate_meas_motor"], outputs=["current_ref_applied"])
    weights = [[N, 0.0]] if feedback == "gimbal" else [[0.0, 1.0]]
    sel = control.ss([], [], [], weights, Ts, inputs=["gimbal_rate", "motor_speed"], outputs=["controlled_rate"],
                     name="select")
    closed_loop = control.interconnect([plant_d, ctrl_cl, sel], inputs=["rate_ref"],
                                       outputs=["controlled_rate", "motor_speed", "gimbal_rate", "current_ref_applied"],
                                       check_unused=False, name="speed_loop")
    stable = bool(np.all(np.abs(closed_loop.poles()) < 1.0))
    gm, pm, sm, _wpc, wgc = _margins(control.ss(open_loop))
    return SpeedLoop(open_loop=control.ss(open_loop), closed_loop=closed_loop, gain_margin_db=gm, phase_margin_deg=pm,
                     crossover_hz=wgc / (2.0 * math.pi), stability_margin=sm, stable=stable, Ts=Ts)


def loaded_twist(torque: float, K1: float, K_st: float, alpha: float) -> float:
    """Twist Δθ ≥ 0 (rad) on the loading curve ``K1·Δθ + K_st·Δθ^α = |T|`` (monotone loading, Δθ̇ > 0)."""
    t = abs(float(torque))
    if t == 0.0:
        return 0.0
    if K_st == 0.0:
        return t / K1
    lo, hi = 0.0, t / K1
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if K1 * mid + K_st * mid**alpha < t:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def tangent_stiffness(torque: float, K1: float, K_st: float, alpha: float) -> float:
    """Slope dT/dΔθ = K1 + α·K_st·Δθ^(α−1) of the loading curve at flexspline torque |T| (N·m/rad).

    Infinite at T = 0 when α < 1 (the curve starts vertical).
    """
    if K_st == 0.0 or alpha == 1.0:
        return K1 + (K_st if alpha == 1.0 else 0.0)
    tw = loaded_twist(torque, K1, K_st, alpha)
    if tw == 0.0:
        return math.inf if alpha < 1.0 else K1
    return K1 + alpha * K_st * tw ** (alpha - 1.0)


def resonance_at_load(p, torque: float) -> tuple[float, float]:
    """(f_a, f_r) in Hz of the two-inertia model with the tangent stiffness at flexspline torque |T|."""
    d = p.derived()
    hd = p.harmonic_drive
    k = tangent_stiffness(torque, hd.stiffness, hd.hysteresis_coeff, hd.hysteresis_exp)
    j_m_load = d.motor_side_inertia * d.ratio**2
    f_a = math.sqrt(k / d.load_inertia) / (2 * math.pi)
    f_r = math.sqrt(k * (1.0 / d.load_inertia + 1.0 / j_m_load)) / (2 * math.pi)
    return f_a, f_r


def reference_load_torque(p) -> float:
    """Steady flexspline torque of the seed's constant-rate case, N·m: the bearing's sliding friction.

    2·K_c for the 'sum' friction reading, K_c for 'dahl' (parameters.md V6), plus
    K_v at 2 deg/s; if that is 0, a hundredth of the largest torque the motor can
    put through the gear.
    """
    br = p.bearing
    t = br.coulomb_torque * (2.0 if br.friction_model == "sum" else 1.0) + br.viscous_coeff * math.radians(2.0)
    if t > 0.0:
        return t
    d = p.derived()
    return 0.01 * d.ratio * d.torque_constant * d.current_limit


def notch_schedule_table(p, n_points: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints of the scheduled notch: |T_cfs| (N·m) and the notch centre f_r there (Hz).

    The first point is T = 0; the others are log-spaced from 1/100 to 10 times
    :func:`reference_load_torque`.  Centres are clamped to 0.4·f_s (the speed
    loop's Nyquist frequency is 0.5·f_s), which caps the infinite tangent
    stiffness at zero load for α < 1.
    """
    t_ref = reference_load_torque(p)
    torques = np.concatenate([[0.0], np.geomspace(0.01 * t_ref, 10.0 * t_ref, n_points - 1)])
    f_max = 0.4 * p.control.speed_loop_rate
    freqs = np.array([min(resonance_at_load(p, t)[1], f_max) for t in torques])
    return torques, freqs
