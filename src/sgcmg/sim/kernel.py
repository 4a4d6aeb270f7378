"""The simulation kernel: controllers on an integer tick clock, plant by RK4 (or Heun).

One tick is one current-loop period.  Per tick, in the order of the block
diagram:

1. every ``speed_div`` ticks, the speed loop: quantised encoder angle →
   backward-difference rate → first-order low-pass → PI (anti-windup by
   conditional integration) → optional motor-side disturbance observer
   (added to the PI output) → optional notch (its centre optionally
   scheduled on the observer's load-torque estimate) → optional injected
   test current → optional model-based feedforward (friction, anti-cogging;
   the twist feedforward acts on the speed reference instead) → current
   limit → ``i_q*``; the command and the base-coupling torque are sampled
   here and held;
2. the current loop: PI on i_d (reference 0) and i_q with ω_e decoupling,
   SVPWM voltage limit |u| ≤ V_lim by scaling, conditional integration when
   limited;
3. the plant: ``substeps`` steps of RK4 (4th order) or Heun (2nd order) over
   the tick with u_d, u_q held (zero-order hold), so no step straddles a
   controller update;
4. every ``save_div`` ticks the state at the tick start is written out.

The kernel allocates nothing and draws no random numbers; inputs come in
pre-computed arrays, one chunk of ticks per call, so long runs stream.
"""

import math

import numba
import numpy as np
from numba.np.unsafe.ndarray import to_fixed_tuple

from .._jit import batch_kernel, block, law
from ..models.friction import coulomb_viscous, dahl_rate, stribeck_torque
from ..models.gimbal import base_coupling_torque, output_torque
from ..models.harmonic_drive import flexspline_torque, twist_under_torque
from ..models.pmsm import cogging_phase, current_rates, electromagnetic_torque, ripple_torque
from . import layout as L

#: Speed samples between fresh sines of the cogging reference (the series carries it in between:
#: 1000 steps at the preset rates; over 4000 steps it stays within 1e-12 of the full sine, see
#: tests/test_physics.py).
ANCHOR_SPEED_SAMPLES = 100

#: Cogging frequency (Hz) below which the adaptive anti-cogging holds its coefficients: the phase
#: hardly moves there, and the observer's estimate is mostly friction.
ADAPT_MIN_COGGING_HZ = 2.0

# to_fixed_tuple needs its length as a literal in the source; it must equal the layout's.
_NP_LITERAL = 101
assert _NP_LITERAL == L.NP, "update _NP_LITERAL in sim/kernel.py to len(layout.PARAM_NAMES)"


@law
def _load_torques(x, p):
    """Friction and transmission torques of state x (N·m): (T_fs, T_fh, T_fp, T_fg)."""
    w_m = x[3]
    w_g = x[5]
    if p[L.P_DIRECT] == 0.0:
        inv_n = p[L.P_INV_RATIO]
        t_fs = flexspline_torque(x[2] * inv_n - x[4], w_m * inv_n - w_g,
                                 p[L.P_K1], p[L.P_K_ST], p[L.P_ALPHA], p[L.P_INV_BAND_TWIST])
        t_fh = stribeck_torque(w_m, p[L.P_T_C], p[L.P_T_S], p[L.P_INV_W_S], p[L.P_EPS], p[L.P_K_VH],
                               p[L.P_INV_BAND_MOTOR])
    else:
        t_fs = 0.0
        t_fh = 0.0
    t_fp = coulomb_viscous(w_m, p[L.P_TFP_C], p[L.P_TFP_V], p[L.P_INV_BAND_MOTOR])
    t_fg = coulomb_viscous(w_g, p[L.P_K_C] * p[L.P_COULOMB_ON], p[L.P_K_V], p[L.P_INV_BAND_BEAR]) + x[6]
    return t_fs, t_fh, t_fp, t_fg


@law
def _motor_torque(x, p, ref):
    """T_e plus cogging and ripple, N·m.

    ``ref`` = (θ_ref, sin, cos of n·θ_ref): the cogging phase at a nearby angle
    (see :func:`sgcmg.models.pmsm.cogging_phase`).
    """
    t_e = electromagnetic_torque(x[0], x[1], p[L.P_P_N], p[L.P_PSI_F], p[L.P_L_D], p[L.P_L_Q], p[L.P_K_TORQUE])
    t = t_e + ripple_torque(t_e, x[2], p[L.P_P_N], p[L.P_RIPPLE_FRAC], p[L.P_RIPPLE_ORDER])
    if p[L.P_COG_AMP] != 0.0:
        t += p[L.P_COG_AMP] * cogging_phase(x[2], ref[0], ref[1], ref[2], p[L.P_COG_PERIODS])[0]
    return t


@law
def cogging_reference(x, p):
    """(θ_m, sin φ, cos φ) of state x, φ = n·θ_m the cogging phase: the reference of a step's stages."""
    if p[L.P_COG_AMP] == 0.0:
        return x[2], 0.0, 1.0
    phase = p[L.P_COG_PERIODS] * x[2]
    return x[2], math.sin(phase), math.cos(phase)


@law
def advance_reference(ref, x, p):
    """The cogging reference moved to state x by the series of :func:`sgcmg.models.pmsm.cogging_phase`."""
    if p[L.P_COG_AMP] == 0.0:
        return x[2], 0.0, 1.0
    s, c = cogging_phase(x[2], ref[0], ref[1], ref[2], p[L.P_COG_PERIODS])
    return x[2], s, c


@law
def plant_rhs(x, u_d, u_q, t_gw, p, ref):
    """Time derivative of the plant state (the seed's motor-side and gimbal-side equations).

    Harmonic drive::

        (J_pw + J_hw)·ω̇_m = T_e − T_fp − T_fh − T_cfs/N
        J_gwz·δ̈          = T_cfs − T_fg − T_gw

    Direct drive: ``(J_pw + J_gwz)·δ̈ = T_e − T_fp − T_fg − T_gw`` and θ_m ≡ δ: the motor
    states get the gimbal's derivatives, so from equal initial values the integrator keeps
    them bit-for-bit equal without a copy per tick.

    Parameters
    ----------
    x : tuple of 7 floats
        (i_d A, i_q A, θ_m rad, ω_m rad/s, δ rad, δ̇ rad/s, T_dah N·m).
    u_d, u_q : float
        Applied dq voltages, V.
    t_gw : float
        Base-coupling torque T_gw, N·m.
    p : 1-D float array or tuple
        Packed parameters (layout ``PARAM_NAMES``).
    ref : tuple of 3 floats
        (θ_ref rad, sin, cos of n·θ_ref): the cogging phase at a nearby rotor angle θ_ref.
    """
    w_m = x[3]
    di_d, di_q = current_rates(x[0], x[1], u_d, u_q, p[L.P_P_N] * w_m, p[L.P_R_S], p[L.P_L_D], p[L.P_L_Q],
                               p[L.P_INV_LD], p[L.P_INV_LQ], p[L.P_PSI_F])
    t_e = _motor_torque(x, p, ref)
    t_fs, t_fh, t_fp, t_fg = _load_torques(x, p)
    dt_dahl = dahl_rate(x[6], x[5], p[L.P_INV_K_C], p[L.P_SIGMA], p[L.P_LAM])
    if p[L.P_DIRECT] == 0.0:
        dw_m = (t_e - t_fp - t_fh - t_fs * p[L.P_INV_RATIO]) * p[L.P_INV_J_M]
        dw_g = (t_fs - t_fg - t_gw) * p[L.P_INV_J_L]
        return (di_d, di_q, w_m, dw_m, x[5], dw_g, dt_dahl)
    dw_g = (t_e - t_fp - t_fg - t_gw) * p[L.P_INV_J_M]
    return (di_d, di_q, x[5], dw_g, x[5], dw_g, dt_dahl)


@law
def _axpy(x, k, h):
    return (x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3],
            x[4] + h * k[4], x[5] + h * k[5], x[6] + h * k[6])


@law
def rk4_step(x, u_d, u_q, t_gw, p, h, ref):
    """One classical Runge–Kutta step of length h (s) with inputs held; ref: see :func:`plant_rhs`."""
    k1 = plant_rhs(x, u_d, u_q, t_gw, p, ref)
    k2 = plant_rhs(_axpy(x, k1, 0.5 * h), u_d, u_q, t_gw, p, ref)
    k3 = plant_rhs(_axpy(x, k2, 0.5 * h), u_d, u_q, t_gw, p, ref)
    k4 = plant_rhs(_axpy(x, k3, h), u_d, u_q, t_gw, p, ref)
    h6 = h / 6.0
    return (x[0] + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            x[1] + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            x[2] + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            x[3] + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            x[4] + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            x[5] + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            x[6] + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]))


@law
def heun_step(x, u_d, u_q, t_gw, p, h, ref):
    """One Heun (explicit trapezoidal, 2nd order) step of length h (s); ref: see :func:`plant_rhs`."""
    k1 = plant_rhs(x, u_d, u_q, t_gw, p, ref)
    k2 = plant_rhs(_axpy(x, k1, h), u_d, u_q, t_gw, p, ref)
    hh = 0.5 * h
    return (x[0] + hh * (k1[0] + k2[0]), x[1] + hh * (k1[1] + k2[1]), x[2] + hh * (k1[2] + k2[2]),
            x[3] + hh * (k1[3] + k2[3]), x[4] + hh * (k1[4] + k2[4]), x[5] + hh * (k1[5] + k2[5]),
            x[6] + hh * (k1[6] + k2[6]))


@law
def quantise(angle, lsb):
    """Encoder reading: the angle floored to whole counts of ``lsb`` rad (0 = ideal)."""
    if lsb == 0.0:
        return angle
    return math.floor(angle / lsb) * lsb


@law
def notch_biquad(f0, zeta_z, zeta_p, ts):
    """Biquad (b0, b1, b2, a1, a2) of the notch at f0 (Hz): Tustin, pre-warped at f0.

    The same design as :func:`sgcmg.control.filters.notch_coefficients`, here
    for the notch whose centre is scheduled during the run.
    """
    w0 = 2.0 * math.pi * f0
    k = w0 / math.tan(0.5 * w0 * ts)
    kk = k * k
    ww = w0 * w0
    inv = 1.0 / (kk + 2.0 * zeta_p * w0 * k + ww)
    b1 = 2.0 * (ww - kk) * inv
    return ((kk + 2.0 * zeta_z * w0 * k + ww) * inv, b1, (kk - 2.0 * zeta_z * w0 * k + ww) * inv,
            b1, (kk - 2.0 * zeta_p * w0 * k + ww) * inv)


@law
def schedule_lookup(v, p):
    """Notch centre (Hz) at load torque |v| (N·m): linear in the table ns_t*/ns_f*, clamped at its ends."""
    a = abs(v)
    t0 = L.P_NS_T0
    f0 = L.P_NS_F0
    if a <= p[t0]:
        return p[f0]
    for i in range(1, L.NS_POINTS):
        if a < p[t0 + i]:
            w = (a - p[t0 + i - 1]) / (p[t0 + i] - p[t0 + i - 1])
            return p[f0 + i - 1] + w * (p[f0 + i] - p[f0 + i - 1])
    return p[f0 + L.NS_POINTS - 1]


@law
def disturbance_observer(c, x, p, ts):
    """Motor-side disturbance estimate d̂ (N·m) at one speed sample; updates the observer states in c.

    ``d_raw = K_t·(i_fb[k−1] + i_fb[k−2])/2 − J_n·(r[k] − r[k−1])/T_s`` with r the
    raw backward-difference motor rate and i_fb = i* minus its feedforward part,
    then ``d̂ += a_q·(d_raw − d̂)``
    (see :mod:`sgcmg.control.compensation`).
    """
    if p[L.P_DIRECT] == 0.0:
        angle = quantise(x[2], p[L.P_LSB_M])
    else:
        angle = quantise(x[4], p[L.P_LSB_G])
    r = (angle - c[L.C_DOB_ANGLE_PREV]) / ts
    c[L.C_DOB_ANGLE_PREV] = angle
    # The feedforward current is left out: it already cancels its share of the disturbance,
    # and the observer is to estimate what is left.
    i_fb = c[L.C_IQ_REF] - c[L.C_IFF] + c[L.C_IQ_PREV] - c[L.C_IFF_PREV]
    d_raw = p[L.P_DOB_KT] * 0.5 * i_fb - p[L.P_DOB_J_TS] * (r - c[L.C_DOB_RAW_PREV])
    c[L.C_DOB_RAW_PREV] = r
    d = c[L.C_DOB_EST] + p[L.P_DOB_A] * (d_raw - c[L.C_DOB_EST])
    c[L.C_DOB_EST] = d
    return d


@law
def dahl_at_command(z, cmd, ts, p):
    """The bearing's Dahl torque (N·m) after one speed period T_s (s) at the commanded rate cmd (rad/s).

    The feedforward's model of the Dahl state, exact for a rate held over the period:
    with u = 1 − z·sgn(v)/K_c the law is u' = −a·u^λ, a = σ·|v|/K_c, so
    u = u₀·exp(−a·T_s) for λ = 1 and u = (u₀^(1−λ) + (λ−1)·a·T_s)^(1/(1−λ)) otherwise
    (0 once λ < 1 has reached the saturation).  Exact for |z| ≤ K_c, which the state keeps from
    z = 0; a state beyond K_c is taken back to it at once.
    """
    if p[L.P_INV_K_C] == 0.0 or cmd == 0.0:
        return z
    s = 1.0 if cmd > 0.0 else -1.0
    a = p[L.P_SIGMA] * abs(cmd) * p[L.P_INV_K_C] * ts
    u0 = max(0.0, 1.0 - z * s * p[L.P_INV_K_C])
    lam = p[L.P_LAM]
    if lam == 1.0:
        u = u0 * math.exp(-a)
    elif u0 == 0.0:
        u = 0.0
    else:
        base = u0 ** (1.0 - lam) + (lam - 1.0) * a
        u = base ** (1.0 / (1.0 - lam)) if base > 0.0 else 0.0
    return s * p[L.P_K_C] * (1.0 - u)


@law
def bearing_torque_at_command(cmd, z, p):
    """Bearing friction (N·m) the feedforward expects at the commanded rate: Coulomb (the 'sum'
    reading's sliding term) + viscous + the Dahl state z of :func:`dahl_at_command`."""
    return coulomb_viscous(cmd, p[L.P_K_C] * p[L.P_COULOMB_ON], p[L.P_K_V], p[L.P_INV_BAND_BEAR]) + z


@law
def gimbal_torque_at_command(cmd, z, c, p):
    """Flexspline torque (N·m) the commanded motion needs: the bearing friction at the command cmd
    (rad/s) with the Dahl state z (N·m), plus the base-coupling torque (the gimbal equation in
    steady motion).

    The inertia term J_gwz·δ̈_cmd is left out: differentiated once more into the speed reference
    it turns a step command into a doublet that saturates the current, and on the seed's sine it
    changes the result by 0.3 %.
    """
    return bearing_torque_at_command(cmd, z, p) + c[L.C_T_GW]


@law
def expected_twist(cmd, c, p, ts):
    """Flexspline twist (rad) the commanded motion needs, times ``ff_twist``; advances the hysteretic
    model's state in c by one speed period ts (s).

    Linear model: T/K1.  Hysteretic model: the twist of
    :func:`sgcmg.models.harmonic_drive.twist_under_torque` under T, carried from sample to sample.
    With a lead the bearing's Dahl state is the led command's own (``dahl_lead``).
    """
    z = c[L.C_DAHL_LEAD] if p[L.P_FF_LEAD] != 0.0 else c[L.C_DAHL_CMD]
    t = gimbal_torque_at_command(cmd, z, c, p)
    if p[L.P_TWIST_HYST] == 0.0:
        return p[L.P_FF_TWIST] * t / p[L.P_K1]
    d = twist_under_torque(c[L.C_TWIST_MODEL], t, ts, p[L.P_K1], p[L.P_K_ST], p[L.P_ALPHA],
                           p[L.P_INV_BAND_TWIST])
    c[L.C_TWIST_MODEL] = d
    return p[L.P_FF_TWIST] * d


@law
def adapt_cogging(c, x, p, w_enc):
    """One LMS step of the cogging coefficients (a_s, a_c) from the observer's estimate.

    With the feedforward −(a_s·sin φ + a_c·cos φ)/K_t the observer (fed i* without
    it) sees −(A − a_s)·sin φ + a_c·cos φ plus slow loads; the slow part is taken out
    by a low-pass, the rest correlated with sin and cos of the phase the estimate
    refers to (the encoder angle less the observer's delay), so a_s → A and
    a_c → 0 with time constant τ_a while the cogging frequency is above ``ADAPT_MIN_COGGING_HZ``.
    """
    d = c[L.C_DOB_EST]
    c[L.C_DOB_SLOW] += p[L.P_COG_HP_A] * (d - c[L.C_DOB_SLOW])
    if abs(p[L.P_COG_PERIODS] * w_enc) < 2.0 * math.pi * ADAPT_MIN_COGGING_HZ:
        return
    angle = quantise(x[2], p[L.P_LSB_M]) if p[L.P_DIRECT] == 0.0 else quantise(x[4], p[L.P_LSB_G])
    phase = p[L.P_COG_PERIODS] * (angle - p[L.P_COG_OBS_LAG] * w_enc)
    e = 2.0 * p[L.P_COG_MU] * (d - c[L.C_DOB_SLOW])
    c[L.C_COG_A_S] -= e * math.sin(phase)
    c[L.C_COG_A_C] -= e * math.cos(phase)


@law
def feedforward_current(x, c, p, cmd, w_enc):
    """Model-based feedforward, A: nominal friction at the commanded rate and cogging at the encoder angle.

    Friction: motor Coulomb + viscous and mesh Stribeck at the commanded motor
    speed N·δ̇_cmd, plus the bearing friction at δ̇_cmd (:func:`bearing_torque_at_command`)
    reflected by 1/N; scaled by ``ff_fric``.  Cogging: ``ff_cog``·A·sin(n·θ), cancelled,
    with θ the encoder angle advanced by τ·w_enc (τ = ``ff_cog_lead``, w_enc the raw
    encoder rate in rad/s) for the delay until the current acts.  Both use the parameter
    set's own values, so ``ff_* < 1`` models a calibration error.
    """
    i_ff = 0.0
    if p[L.P_FF_FRIC] != 0.0:
        n = p[L.P_RATIO]
        w = n * cmd
        t = coulomb_viscous(w, p[L.P_TFP_C], p[L.P_TFP_V], p[L.P_INV_BAND_MOTOR])
        if p[L.P_DIRECT] == 0.0:
            t += stribeck_torque(w, p[L.P_T_C], p[L.P_T_S], p[L.P_INV_W_S], p[L.P_EPS], p[L.P_K_VH],
                                 p[L.P_INV_BAND_MOTOR])
        t += bearing_torque_at_command(cmd, c[L.C_DAHL_CMD], p) * p[L.P_INV_RATIO]
        i_ff += p[L.P_FF_FRIC] * t * p[L.P_INV_K_T]
    if p[L.P_FF_COG] != 0.0 and p[L.P_COG_AMP] != 0.0:
        angle = quantise(x[2], p[L.P_LSB_M]) if p[L.P_DIRECT] == 0.0 else quantise(x[4], p[L.P_LSB_G])
        phase = p[L.P_COG_PERIODS] * (angle + p[L.P_FF_COG_LEAD] * w_enc)
        i_ff -= (c[L.C_COG_A_S] * math.sin(phase) + c[L.C_COG_A_C] * math.cos(phase)) * p[L.P_INV_K_T]
    return i_ff


@law
def start_lost_motion(c, p, cmd):
    """The twist feedforward's state at its first speed sample (command cmd, rad/s), before the Dahl
    models advance: it winds from the twist of this command, not from a jump to it.  The hysteretic
    model starts where its creep ends, at T/K1."""
    c[L.C_CMD_LAST] = cmd
    c[L.C_DAHL_LEAD] = c[L.C_DAHL_CMD]
    c[L.C_TWIST_MODEL] = gimbal_torque_at_command(cmd, c[L.C_DAHL_CMD], c, p) / p[L.P_K1]
    c[L.C_TWIST_FF_PREV] = expected_twist(cmd, c, p, 0.0)


@law
def lost_motion_reference(c, p, cmd, ts):
    """Twist part of the motor-speed reference (rad/s) at one speed sample; sets ``twist_i_ff``.

    The motor also winds up the twist the load is expected to need (:func:`expected_twist`), at most
    ``twist_step_max`` per sample.  The twist model runs on the command led by ``ff_lead`` (the
    lag of the loop that executes it), with its own Dahl state.  A rate-limited ramp is executed
    as a two-degree-of-freedom command: the motor inertia's torque of the ramp goes to i_q*
    directly, and the PI is given the ramp as its rate estimate will show it, one sample late
    (the current acts over the next sample) and through the same low-pass; without that the PI
    both follows the ramp late and then winds the motor back, and the twist rate reverses.
    """
    cmd_ff = cmd
    if p[L.P_FF_LEAD] != 0.0:
        cmd_ff = cmd + p[L.P_FF_LEAD] * (cmd - c[L.C_CMD_LAST]) * p[L.P_INV_TS]
        c[L.C_CMD_LAST] = cmd
        c[L.C_DAHL_LEAD] = dahl_at_command(c[L.C_DAHL_LEAD], cmd_ff, ts, p)
    step = expected_twist(cmd_ff, c, p, ts) - c[L.C_TWIST_FF_PREV]
    step_max = p[L.P_TWIST_STEP_MAX]
    if step_max != 0.0 and abs(step) > step_max:
        step = step_max if step > 0.0 else -step_max
    c[L.C_TWIST_FF_PREV] += step
    w = p[L.P_RATIO] * step * p[L.P_INV_TS]
    if step_max == 0.0:
        return w
    c[L.C_TWIST_I_FF] = (w - c[L.C_TWIST_W_PREV]) * p[L.P_INV_TS] * p[L.P_INV_K_T] / p[L.P_INV_J_M]
    c[L.C_TWIST_W_SEEN] += p[L.P_LPF_A] * (c[L.C_TWIST_W_PREV] - c[L.C_TWIST_W_SEEN])
    c[L.C_TWIST_W_PREV] = w
    return c[L.C_TWIST_W_SEEN]


@block
def speed_loop(c, x, p, cmd, inj):
    """One speed-loop sample: rate estimate, feedforward models, PI, observer, notch and current limit;
    updates c in place.

    ``inj`` (A) is added to i_q* after the notch, before the current limit
    (the input of a frequency-response test; 0 in normal runs).
    """
    n = p[L.P_RATIO]
    ts = p[L.P_DT] * p[L.P_SPEED_DIV]
    if p[L.P_GIMBAL_FEEDBACK] == 0.0:
        angle = quantise(x[2], p[L.P_LSB_M])
        scale = 1.0
    else:
        angle = quantise(x[4], p[L.P_LSB_G])
        scale = n
    raw = (angle - c[L.C_ENC_PREV]) / ts * scale
    c[L.C_ENC_PREV] = angle
    rate = c[L.C_RATE_EST] + p[L.P_LPF_A] * (raw - c[L.C_RATE_EST])
    c[L.C_RATE_EST] = rate
    w_ref = n * cmd
    twist_ff = p[L.P_FF_TWIST] != 0.0
    if twist_ff and c[L.C_FF_STARTED] == 0.0:
        c[L.C_FF_STARTED] = 1.0
        start_lost_motion(c, p, cmd)
    if twist_ff or p[L.P_FF_FRIC] != 0.0:
        c[L.C_DAHL_CMD] = dahl_at_command(c[L.C_DAHL_CMD], cmd, ts, p)
    if twist_ff:
        w_ref += lost_motion_reference(c, p, cmd, ts)
    err = w_ref - rate
    u = p[L.P_SPD_KP] * err + c[L.C_SPEED_INT]
    nb0, nb1, nb2, na1, na2 = p[L.P_NB0], p[L.P_NB1], p[L.P_NB2], p[L.P_NA1], p[L.P_NA2]
    if p[L.P_DOB_EST_ON] != 0.0:
        d_hat = disturbance_observer(c, x, p, ts)
        if p[L.P_DOB_ON] != 0.0:
            u += p[L.P_DOB_GAIN] * d_hat
        if p[L.P_NS_ON] != 0.0:
            # Flexspline torque: what the observer sees beyond the nominal motor and mesh friction, times N.
            t_f = (stribeck_torque(rate, p[L.P_T_C], p[L.P_T_S], p[L.P_INV_W_S], p[L.P_EPS], p[L.P_K_VH],
                                   p[L.P_INV_BAND_MOTOR])
                   + coulomb_viscous(rate, p[L.P_TFP_C], p[L.P_TFP_V], p[L.P_INV_BAND_MOTOR]))
            # d̂ leaves out what the feedforward cancels; the load estimate needs the whole disturbance.
            d_all = d_hat + p[L.P_DOB_KT] * 0.5 * (c[L.C_IFF] + c[L.C_IFF_PREV])
            load = c[L.C_LOAD_EST] + p[L.P_NS_LOAD_A] * (n * (d_all - t_f) - c[L.C_LOAD_EST])
            c[L.C_LOAD_EST] = load
            f0 = schedule_lookup(load, p)
            c[L.C_NOTCH_F0] = f0
            nb0, nb1, nb2, na1, na2 = notch_biquad(f0, p[L.P_NS_ZZ], p[L.P_NS_ZP], ts)
    # Notch as a transposed direct-form-II biquad (identity when off).
    y = nb0 * u + c[L.C_NOTCH_S1]
    c[L.C_NOTCH_S1] = nb1 * u - na1 * y + c[L.C_NOTCH_S2]
    c[L.C_NOTCH_S2] = nb2 * u - na2 * y
    if inj != 0.0:
        y += inj
    if p[L.P_COG_MU] != 0.0:
        adapt_cogging(c, x, p, raw)
    i_ff = 0.0
    if p[L.P_FF_FRIC] != 0.0 or p[L.P_FF_COG] != 0.0:
        i_ff = feedforward_current(x, c, p, cmd, raw)
        y += i_ff
    if twist_ff and p[L.P_TWIST_STEP_MAX] != 0.0:
        # Kept out of i_ff: it accelerates the motor inertia, which the observer's model holds,
        # and cancels no disturbance.
        y += c[L.C_TWIST_I_FF]
    i_lim = p[L.P_I_LIM]
    if y > i_lim or y < -i_lim:
        y = i_lim if y > 0.0 else -i_lim
        c[L.C_CUR_SAT_SAMPLES] += 1.0
        # Conditional integration: stop integrating in the direction that deepens saturation.
        if err * y > 0.0:
            c[L.C_INT_CLAMP_SAMPLES] += 1.0
        else:
            c[L.C_SPEED_INT] += p[L.P_SPD_KI] * ts * err
    else:
        c[L.C_SPEED_INT] += p[L.P_SPD_KI] * ts * err
    c[L.C_IQ_PREV] = c[L.C_IQ_REF]
    c[L.C_IQ_REF] = y
    c[L.C_IFF_PREV] = c[L.C_IFF]
    c[L.C_IFF] = i_ff
    # Stick bookkeeping: the gimbal nearly at rest while commanded to move.
    band = 1.0 / p[L.P_INV_BAND_BEAR]
    stuck = abs(x[5]) < band and abs(cmd) > 10.0 * band
    if stuck:
        c[L.C_STICK_SAMPLES] += 1.0
        if c[L.C_STUCK] == 0.0:
            c[L.C_STICK_EVENTS] += 1.0
    c[L.C_STUCK] = 1.0 if stuck else 0.0


@law
def current_loop(c, x, p):
    """One current-loop tick: dq PI with ω_e decoupling and the SVPWM voltage limit."""
    dt = p[L.P_DT]
    w_e = p[L.P_P_N] * x[3]
    e_d = -x[0]
    e_q = c[L.C_IQ_REF] - x[1]
    u_d = p[L.P_CUR_KP] * e_d + c[L.C_INT_D] - w_e * p[L.P_L_Q] * x[1]
    u_q = p[L.P_CUR_KP] * e_q + c[L.C_INT_Q] + w_e * (p[L.P_L_D] * x[0] + p[L.P_PSI_F])
    mag2 = u_d * u_d + u_q * u_q
    v_lim = p[L.P_V_LIM]
    if mag2 > v_lim * v_lim:
        s = v_lim / math.sqrt(mag2)
        u_d *= s
        u_q *= s
        c[L.C_VOLT_SAT_TICKS] += 1.0
    else:
        c[L.C_INT_D] += p[L.P_CUR_KI] * dt * e_d
        c[L.C_INT_Q] += p[L.P_CUR_KI] * dt * e_q
    c[L.C_U_D] = u_d
    c[L.C_U_Q] = u_q


@block
def save_sample(o, x, c, p, t, ref):
    """Write the spec's signals of state x at time t (s) into the row o; ref: the cogging reference at x."""
    t_fs, t_fh, t_fp, t_fg = _load_torques(x, p)
    o[L.S_T] = t
    o[L.S_GIMBAL_RATE_CMD] = c[L.C_CMD]
    o[L.S_GIMBAL_RATE] = x[5]
    o[L.S_GIMBAL_ANGLE] = x[4]
    o[L.S_MOTOR_SPEED] = x[3]
    o[L.S_MOTOR_ANGLE] = x[2]
    o[L.S_I_D] = x[0]
    o[L.S_I_Q] = x[1]
    o[L.S_U_D] = c[L.C_U_D]
    o[L.S_U_Q] = c[L.C_U_Q]
    o[L.S_TORQUE_EM] = _motor_torque(x, p, ref)
    o[L.S_FLEXSPLINE_TORQUE] = t_fs
    o[L.S_TWIST] = x[2] * p[L.P_INV_RATIO] - x[4] if p[L.P_DIRECT] == 0.0 else 0.0
    o[L.S_BEARING_FRICTION] = t_fg
    o[L.S_MESH_FRICTION] = t_fh
    o[L.S_DAHL_TORQUE] = x[6]
    o[L.S_OUTPUT_TORQUE] = output_torque(p[L.P_H], x[5], c[L.C_W_Z])
    o[L.S_IQ_REF] = c[L.C_IQ_REF]
    o[L.S_RATE_ESTIMATE] = c[L.C_RATE_EST] * p[L.P_INV_RATIO]
    o[L.S_MOTOR_FRICTION] = t_fp
    o[L.S_BASE_TORQUE] = c[L.C_T_GW]
    o[L.S_DISTURBANCE_ESTIMATE] = c[L.C_DOB_EST]
    o[L.S_LOAD_TORQUE_ESTIMATE] = c[L.C_LOAD_EST]
    o[L.S_NOTCH_FREQUENCY] = c[L.C_NOTCH_F0]
    o[L.S_COGGING_ESTIMATE] = math.hypot(c[L.C_COG_A_S], c[L.C_COG_A_C])


if numba.config.DISABLE_JIT:
    def _as_tuple(p):
        return tuple(p)
else:
    @law
    def _as_tuple(p):
        """The packed parameters as a tuple: a value the compiler keeps out of reach of the
        stores to the controller state (no aliasing, no reference counting in the RK stages)."""
        return to_fixed_tuple(p, _NP_LITERAL)


@law
def _finite(x):
    return (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])
            and math.isfinite(x[4]) and math.isfinite(x[5]) and math.isfinite(x[6]))


@block
def run_case(p, xs, c, cmd, base, inj, n_ticks, out, status):
    """Advance one case by n_ticks; xs (state) and c (controller) are updated in place.

    Parameters
    ----------
    p : float[NP]
        Packed parameters.
    xs : float[NX]
        Plant state at the chunk start; holds the final state on return.
    c : float[NC]
        Controller state.
    cmd : float[n_speed]
        Gimbal-rate command at each speed sample of the chunk, rad/s.
    base : float[n_speed, 4]
        Base rate (ω_x, ω_y, ω_z rad/s) and ω̇_z (rad/s²) at each speed sample,
        or an empty array when the base does not move.
    inj : float[n_speed]
        Current added to i_q* at each speed sample, A (frequency-response
        tests), or an empty array for none.
    n_ticks : int
        Ticks in this chunk (a multiple of speed_div and save_div).
    out : float[n_ticks // save_div, NS]
        Saved signals.
    status : int64[2]
        (code, tick) of a stop; code 0 means the chunk ran through.
    """
    speed_div = int(p[L.P_SPEED_DIV])
    save_div = int(p[L.P_SAVE_DIV])
    substeps = int(p[L.P_SUBSTEPS])
    dt = p[L.P_DT]
    h = dt / substeps
    rk4 = p[L.P_RK_ORDER] == 4.0
    i_bound = p[L.P_I_BOUND]
    moving_base = base.shape[0] > 0
    injecting = inj.shape[0] > 0
    tick0 = int(c[L.C_TICK])
    x = (xs[0], xs[1], xs[2], xs[3], xs[4], xs[5], xs[6])
    x_good = x
    q = _as_tuple(p)
    # (θ_ref, sin, cos) of the cogging phase (see _motor_torque), carried across chunks in c.
    ref = (c[L.C_COG_REF_THETA], c[L.C_COG_REF_SIN], c[L.C_COG_REF_COS])
    speed0 = tick0 // speed_div   # speed samples before this chunk
    done = n_ticks
    j = 0          # speed sample within the chunk
    to_speed = 0   # ticks until the next speed sample
    to_save = 0    # ticks until the next saved sample
    n_saved = 0
    for k in range(n_ticks):
        if to_speed == 0:
            to_speed = speed_div
            c[L.C_CMD] = cmd[j]
            if moving_base:
                c[L.C_T_GW] = base_coupling_torque(x[4], base[j, 0], base[j, 1], base[j, 3],
                                                   p[L.P_J_G], p[L.P_JS_MINUS_JT], p[L.P_H])
                c[L.C_W_Z] = base[j, 2]
            finite = _finite(x)
            if not finite or abs(x[0]) > i_bound or abs(x[1]) > i_bound:
                status[0] = L.STATUS_BOUND if finite else L.STATUS_NONFINITE
                status[1] = tick0 + k
                done = k
                if not finite:
                    x = x_good  # report the last finite state, one speed period earlier
                break
            x_good = x
            if (speed0 + j) % ANCHOR_SPEED_SAMPLES == 0:  # counted from the run's start: chunking changes nothing
                ref = cogging_reference(x, q)
            speed_loop(c, x, p, c[L.C_CMD], inj[j] if injecting else 0.0)
            j += 1
        to_speed -= 1
        current_loop(c, x, q)
        if to_save == 0:
            to_save = save_div
            save_sample(out[n_saved], x, c, p, (tick0 + k) * dt, ref)
            n_saved += 1
        to_save -= 1
        u_d = c[L.C_U_D]
        u_q = c[L.C_U_Q]
        t_gw = c[L.C_T_GW]
        for _ in range(substeps):
            if rk4:
                x = rk4_step(x, u_d, u_q, t_gw, q, h, ref)
            else:
                x = heun_step(x, u_d, u_q, t_gw, q, h, ref)
            # Carried from step to step by the series; taken afresh every ANCHOR_SPEED_SAMPLES
            # speed samples so that rounding cannot accumulate.
            ref = advance_reference(ref, x, q)
    for i in range(7):
        xs[i] = x[i]
    c[L.C_COG_REF_THETA], c[L.C_COG_REF_SIN], c[L.C_COG_REF_COS] = ref[0], ref[1], ref[2]
    c[L.C_TICK] = tick0 + done


@batch_kernel
def run_cases(P, X, C, cmd, base, inj, n_ticks, out, status, first, last):
    """Advance cases first..last-1 by n_ticks (see :func:`run_case`); one thread runs one slice.

    Parameters
    ----------
    P : float[n_cases, NP]
    X : float[n_cases, NX]
    C : float[n_cases, NC]
    cmd : float[n_rows, n_speed]
        Command tables; case i uses row ``P[i, cmd_row]``.
    base : float[n_rows_b, n_speed, 4]
        Base-motion tables; case i uses row ``P[i, base_row]`` (−1: none).
    inj : float[n_rows_i, n_speed]
        Injected current-reference tables; case i uses row ``P[i, inj_row]`` (−1: none).
    n_ticks : int
    out : float[n_cases, n_ticks // save_div, NS]
    status : int64[n_cases, 2]
    first, last : int
        The slice of cases.
    """
    empty = np.zeros((0, 4))
    no_inj = np.zeros(0)
    for i in range(first, last):
        if status[i, 0] != 0:
            continue
        row = int(P[i, L.P_BASE_ROW])
        b = base[row] if row >= 0 else empty
        row_i = int(P[i, L.P_INJ_ROW])
        r = inj[row_i] if row_i >= 0 else no_inj
        run_case(P[i], X[i], C[i], cmd[int(P[i, L.P_CMD_ROW])], b, r, n_ticks, out[i], status[i])

