"""Model-based feedforward in the speed loop: friction, anti-cogging (fixed or adaptive), lost motion.

The laws run at every speed sample on the controller state ``c`` (indexed by
:data:`~sgcmg.sim.layout.CTRL`), the plant state ``x`` and the packed
parameters ``q``; their design constants (leads, rate limit, adaptation) come
from :mod:`sgcmg.control.feedforward`.  Each uses the parameter set's own
model values, so a fraction ``ff_* < 1`` models a calibration error.
"""

import math

from .._jit import inline
from ..models.friction import coulomb_viscous, dahl_after, stribeck_torque
from ..models.harmonic_drive import twist_under_torque
from ..models.sensors import quantise
from .layout import CTRL

__all__ = ["dahl_at_command", "bearing_torque_at_command", "gimbal_torque_at_command", "expected_twist",
           "adapt_cogging", "feedforward_current", "start_lost_motion", "lost_motion_reference",
           "ADAPT_MIN_COGGING_HZ"]

#: Cogging frequency (Hz) below which the adaptive anti-cogging holds its coefficients: the phase
#: hardly moves there, and the observer's estimate is mostly friction.
ADAPT_MIN_COGGING_HZ = 2.0


@inline
def dahl_at_command(z, cmd, ts, q):
    """The bearing's Dahl torque (N·m) the feedforward expects after one speed period ts (s) at the
    commanded rate cmd (rad/s): :func:`sgcmg.models.friction.dahl_after` with the bearing's values."""
    return dahl_after(z, cmd, ts, q.k_c, q.inv_k_c, q.sigma, q.lam)


@inline
def bearing_torque_at_command(cmd, z, q):
    """Bearing friction (N·m) the feedforward expects at the commanded rate: Coulomb (the 'sum'
    reading's sliding term) + viscous + the Dahl state z of :func:`dahl_at_command`."""
    return coulomb_viscous(cmd, q.k_c * q.coulomb_on, q.k_v, q.inv_band_bear) + z


@inline
def gimbal_torque_at_command(cmd, z, c, q):
    """Flexspline torque (N·m) the commanded motion needs: the bearing friction at the command cmd
    (rad/s) with the Dahl state z (N·m), plus the base-coupling torque (the gimbal equation in
    steady motion).

    The inertia term J_gwz·δ̈_cmd is left out: differentiated once more into the speed reference
    it turns a step command into a doublet that saturates the current, and on the seed's sine it
    changes the result by 0.3 %.
    """
    return bearing_torque_at_command(cmd, z, q) + c[CTRL.t_gw]


@inline
def expected_twist(cmd, c, q, ts):
    """Flexspline twist (rad) the commanded motion needs, times ``ff_twist``; advances the hysteretic
    model's state in c by one speed period ts (s).

    Linear model: T/K1.  Hysteretic model: the twist of
    :func:`sgcmg.models.harmonic_drive.twist_under_torque` under T, carried from sample to sample.
    With a lead the bearing's Dahl state is the led command's own (``dahl_lead``).
    """
    z = c[CTRL.dahl_lead] if q.ff_lead != 0.0 else c[CTRL.dahl_cmd]
    t = gimbal_torque_at_command(cmd, z, c, q)
    if q.twist_hyst == 0.0:
        return q.ff_twist * t / q.k1
    d = twist_under_torque(c[CTRL.twist_model], t, ts, q.k1, q.k_st, q.alpha, q.inv_band_twist)
    c[CTRL.twist_model] = d
    return q.ff_twist * d


@inline
def adapt_cogging(c, x, q, w_enc):
    """One LMS step of the cogging coefficients (a_s, a_c) from the observer's estimate.

    With the feedforward −(a_s·sin φ + a_c·cos φ)/K_t the observer (fed i* without
    it) sees −(A − a_s)·sin φ + a_c·cos φ plus slow loads; the slow part is taken out
    by a low-pass, the rest correlated with sin and cos of the phase the estimate
    refers to (the encoder angle less the observer's delay), so a_s → A and
    a_c → 0 with time constant τ_a while the cogging frequency is above ``ADAPT_MIN_COGGING_HZ``.
    """
    d = c[CTRL.dob_est]
    c[CTRL.dob_slow] += q.cog_hp_a * (d - c[CTRL.dob_slow])
    if abs(q.cog_periods * w_enc) < 2.0 * math.pi * ADAPT_MIN_COGGING_HZ:
        return
    angle = quantise(x.motor_angle, q.lsb_m) if q.direct == 0.0 else quantise(x.gimbal_angle, q.lsb_g)
    phase = q.cog_periods * (angle - q.cog_obs_lag * w_enc)
    e = 2.0 * q.cog_mu * (d - c[CTRL.dob_slow])
    c[CTRL.cog_a_s] -= e * math.sin(phase)
    c[CTRL.cog_a_c] -= e * math.cos(phase)


@inline
def feedforward_current(x, c, q, cmd, w_enc):
    """Model-based feedforward, A: nominal friction at the commanded rate and cogging at the encoder angle.

    Friction: motor Coulomb + viscous and mesh Stribeck at the commanded motor
    speed N·δ̇_cmd, plus the bearing friction at δ̇_cmd (:func:`bearing_torque_at_command`)
    reflected by 1/N; scaled by ``ff_fric``.  Cogging: ``ff_cog``·A·sin(n·θ), cancelled,
    with θ the encoder angle advanced by τ·w_enc (τ = ``ff_cog_lead``, w_enc the raw
    encoder rate in rad/s) for the delay until the current acts.
    """
    i_ff = 0.0
    if q.ff_fric != 0.0:
        n = q.ratio
        w = n * cmd
        t = coulomb_viscous(w, q.tfp_c, q.tfp_v, q.inv_band_motor)
        if q.direct == 0.0:
            t += stribeck_torque(w, q.t_c, q.t_s, q.inv_w_s, q.eps, q.k_vh, q.inv_band_motor)
        t += bearing_torque_at_command(cmd, c[CTRL.dahl_cmd], q) * q.inv_ratio
        i_ff += q.ff_fric * t * q.inv_k_t
    if q.ff_cog != 0.0 and q.cog_amp != 0.0:
        angle = quantise(x.motor_angle, q.lsb_m) if q.direct == 0.0 else quantise(x.gimbal_angle, q.lsb_g)
        phase = q.cog_periods * (angle + q.ff_cog_lead * w_enc)
        i_ff -= (c[CTRL.cog_a_s] * math.sin(phase) + c[CTRL.cog_a_c] * math.cos(phase)) * q.inv_k_t
    return i_ff


@inline
def start_lost_motion(c, q, cmd):
    """The twist feedforward's state at its first speed sample (command cmd, rad/s), before the Dahl
    models advance: it winds from the twist of this command, not from a jump to it.  The hysteretic
    model starts where its creep ends, at T/K1."""
    c[CTRL.cmd_last] = cmd
    c[CTRL.dahl_lead] = c[CTRL.dahl_cmd]
    c[CTRL.twist_model] = gimbal_torque_at_command(cmd, c[CTRL.dahl_cmd], c, q) / q.k1
    c[CTRL.twist_ff_prev] = expected_twist(cmd, c, q, 0.0)


@inline
def lost_motion_reference(c, q, cmd, ts):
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
    if q.ff_lead != 0.0:
        cmd_ff = cmd + q.ff_lead * (cmd - c[CTRL.cmd_last]) * q.inv_ts
        c[CTRL.cmd_last] = cmd
        c[CTRL.dahl_lead] = dahl_at_command(c[CTRL.dahl_lead], cmd_ff, ts, q)
    step = expected_twist(cmd_ff, c, q, ts) - c[CTRL.twist_ff_prev]
    step_max = q.twist_step_max
    if step_max != 0.0 and abs(step) > step_max:
        step = step_max if step > 0.0 else -step_max
    c[CTRL.twist_ff_prev] += step
    w = q.ratio * step * q.inv_ts
    if step_max == 0.0:
        return w
    c[CTRL.twist_i_ff] = (w - c[CTRL.twist_w_prev]) * q.inv_ts * q.inv_k_t / q.inv_j_m
    c[CTRL.twist_w_seen] += q.lpf_a * (c[CTRL.twist_w_prev] - c[CTRL.twist_w_seen])
    c[CTRL.twist_w_prev] = w
    return c[CTRL.twist_w_seen]
