"""The discrete controllers of the cascade: the speed loop (with its filters and compensation) and the current loop.

Both update the controller state ``c`` in place (columns named by
:data:`~sgcmg.sim.layout.CTRL`); the speed loop runs once per speed sample,
the current loop once per tick.
"""

import math

from .._jit import block, inline
from ..control.filters import notch_biquad
from ..models.friction import coulomb_viscous, stribeck_torque
from ..models.sensors import counter_normal, quantise
from .feedforward import adapt_cogging, dahl_at_command, feedforward_current, lost_motion_reference, start_lost_motion
from .layout import CTRL, NS_POINTS

__all__ = ["schedule_lookup", "disturbance_observer", "outer_rate_error", "speed_loop", "current_loop"]


@inline
def schedule_lookup(v, q):
    """Notch centre (Hz) at load torque |v| (N·m): linear in the table ns_t*/ns_f*, clamped at its ends."""
    ts = (q.ns_t0, q.ns_t1, q.ns_t2, q.ns_t3, q.ns_t4, q.ns_t5, q.ns_t6, q.ns_t7)
    fs = (q.ns_f0, q.ns_f1, q.ns_f2, q.ns_f3, q.ns_f4, q.ns_f5, q.ns_f6, q.ns_f7)
    a = abs(v)
    if a <= ts[0]:
        return fs[0]
    for i in range(1, NS_POINTS):
        if a < ts[i]:
            w = (a - ts[i - 1]) / (ts[i] - ts[i - 1])
            return fs[i - 1] + w * (fs[i] - fs[i - 1])
    return fs[NS_POINTS - 1]


@inline
def disturbance_observer(c, x, q, ts):
    """Motor-side disturbance estimate d̂ (N·m) at one speed sample; updates the observer states in c.

    ``d_raw = K_t·(i_fb[k−1] + i_fb[k−2])/2 − J_n·(r[k] − r[k−1])/T_s`` with r the
    raw backward-difference motor rate and i_fb = i* minus its feedforward part,
    then ``d̂ += a_q·(d_raw − d̂)`` (see :mod:`sgcmg.control.observer`).
    """
    if q.direct == 0.0:
        angle = quantise(x.motor_angle, q.lsb_m)
    else:
        angle = quantise(x.gimbal_angle, q.lsb_g)
    r = (angle - c[CTRL.dob_angle_prev]) / ts
    c[CTRL.dob_angle_prev] = angle
    # The feedforward current is left out: it already cancels its share of the disturbance,
    # and the observer is to estimate what is left.
    i_fb = c[CTRL.iq_ref] - c[CTRL.iff] + c[CTRL.iq_prev] - c[CTRL.iff_prev]
    d_raw = q.dob_kt * 0.5 * i_fb - q.dob_j_ts * (r - c[CTRL.dob_raw_prev])
    c[CTRL.dob_raw_prev] = r
    d = c[CTRL.dob_est] + q.dob_a * (d_raw - c[CTRL.dob_est])
    c[CTRL.dob_est] = d
    return d


@inline
def _limit_current(c, q, y, err):
    """i_q* limited to ±i_lim; the speed integrator advances unless that deepens the saturation."""
    ts = q.dt * q.speed_div
    i_lim = q.i_lim
    if y > i_lim or y < -i_lim:
        y = i_lim if y > 0.0 else -i_lim
        c[CTRL.cur_sat_samples] += 1.0
        # Conditional integration: stop integrating in the direction that deepens saturation.
        if err * y > 0.0:
            c[CTRL.int_clamp_samples] += 1.0
        else:
            c[CTRL.speed_int] += q.spd_ki * ts * err
    else:
        c[CTRL.speed_int] += q.spd_ki * ts * err
    return y


@inline
def outer_rate_error(c, x, q, cmd, ts):
    """Gimbal-rate error of the dual feedback's outer loop, rad/s: ``δ̇_cmd − (δ_q[k] − δ_q[k−1])/T_s``,
    δ_q the quantised gimbal-encoder angle (no low-pass: the loop's integrator sums the angle steps, so
    the quantisation does not accumulate in it); updates the stored angle in c."""
    angle = quantise(x.gimbal_angle, q.lsb_g)
    raw = (angle - c[CTRL.outer_angle_prev]) / ts
    c[CTRL.outer_angle_prev] = angle
    return cmd - raw


@block
def speed_loop(c, x, q, cmd, inj):
    """One speed-loop sample: rate estimate, feedforward models, PI, observer, notch and current limit;
    updates c in place.

    ``cmd`` is the gimbal-rate command (rad/s), or in torque mode (``q.torque_mode``, the speed loop
    open) the q-current reference itself (A).  ``inj`` (A) is added to i_q* after the notch, before
    the current limit (the input of a frequency-response test; 0 in normal runs).

    With the dual feedback (``q.dual``) the motor-speed reference is ``N·(δ̇_cmd + I_o)``, the outer
    integrator ``I_o[k+1] = I_o[k] + ω_o·T_s·e_o[k]`` on the gimbal-rate error of
    :func:`outer_rate_error` (forward Euler like the speed PI's), held while i_q* is at its limit.
    """
    n = q.ratio
    ts = q.dt * q.speed_div
    if q.gimbal_feedback == 0.0:
        angle = quantise(x.motor_angle, q.lsb_m)
        scale = 1.0
    else:
        angle = quantise(x.gimbal_angle, q.lsb_g)
        scale = n
    raw = (angle - c[CTRL.enc_prev]) / ts * scale
    c[CTRL.enc_prev] = angle
    rate = c[CTRL.rate_est] + q.lpf_a * (raw - c[CTRL.rate_est])
    c[CTRL.rate_est] = rate
    if q.torque_mode != 0.0:
        y = cmd + inj
        if y > q.i_lim or y < -q.i_lim:
            y = q.i_lim if y > 0.0 else -q.i_lim
            c[CTRL.cur_sat_samples] += 1.0
        c[CTRL.iq_prev] = c[CTRL.iq_ref]
        c[CTRL.iq_ref] = y
        return
    w_ref = n * cmd
    e_o = 0.0
    if q.dual != 0.0:
        e_o = outer_rate_error(c, x, q, cmd, ts)
        w_ref += n * c[CTRL.outer_int]
    twist_ff = q.ff_twist != 0.0
    if twist_ff and c[CTRL.ff_started] == 0.0:
        c[CTRL.ff_started] = 1.0
        start_lost_motion(c, q, cmd)
    if twist_ff or q.ff_fric != 0.0:
        c[CTRL.dahl_cmd] = dahl_at_command(c[CTRL.dahl_cmd], cmd, ts, q)
    if twist_ff:
        w_ref += lost_motion_reference(c, q, cmd, ts)
    err = w_ref - rate
    u = q.spd_kp * err + c[CTRL.speed_int]
    nb0, nb1, nb2, na1, na2 = q.nb0, q.nb1, q.nb2, q.na1, q.na2
    if q.dob_est_on != 0.0:
        d_hat = disturbance_observer(c, x, q, ts)
        if q.dob_on != 0.0:
            u += q.dob_gain * d_hat
        if q.ns_on != 0.0:
            # Flexspline torque: what the observer sees beyond the nominal motor and mesh friction, times N.
            t_f = (stribeck_torque(rate, q.t_c, q.t_s, q.inv_w_s, q.eps, q.k_vh, q.inv_band_motor)
                   + coulomb_viscous(rate, q.tfp_c, q.tfp_v, q.inv_band_motor))
            # d̂ leaves out what the feedforward cancels; the load estimate needs the whole disturbance.
            d_all = d_hat + q.dob_kt * 0.5 * (c[CTRL.iff] + c[CTRL.iff_prev])
            load = c[CTRL.load_est] + q.ns_load_a * (n * (d_all - t_f) - c[CTRL.load_est])
            c[CTRL.load_est] = load
            f0 = schedule_lookup(load, q)
            c[CTRL.notch_f0] = f0
            nb0, nb1, nb2, na1, na2 = notch_biquad(f0, q.ns_zz, q.ns_zp, ts)
    # Notch as a transposed direct-form-II biquad (identity when off).
    y = nb0 * u + c[CTRL.notch_s1]
    c[CTRL.notch_s1] = nb1 * u - na1 * y + c[CTRL.notch_s2]
    c[CTRL.notch_s2] = nb2 * u - na2 * y
    if inj != 0.0:
        y += inj
    if q.cog_mu != 0.0:
        adapt_cogging(c, x, q, raw)
    i_ff = 0.0
    if q.ff_fric != 0.0 or q.ff_cog != 0.0:
        i_ff = feedforward_current(x, c, q, cmd, raw)
        y += i_ff
    if twist_ff and q.twist_step_max != 0.0:
        # Kept out of i_ff: it accelerates the motor inertia, which the observer's model holds,
        # and cancels no disturbance.
        y += c[CTRL.twist_i_ff]
    y = _limit_current(c, q, y, err)
    if q.dual != 0.0 and -q.i_lim < y < q.i_lim:
        c[CTRL.outer_int] += q.outer_ki * ts * e_o
    c[CTRL.iq_prev] = c[CTRL.iq_ref]
    c[CTRL.iq_ref] = y
    c[CTRL.iff_prev] = c[CTRL.iff]
    c[CTRL.iff] = i_ff
    # Stick bookkeeping: the gimbal nearly at rest while commanded to move.
    band = 1.0 / q.inv_band_bear
    stuck = abs(x.gimbal_rate) < band and abs(cmd) > 10.0 * band
    if stuck:
        c[CTRL.stick_samples] += 1.0
        if c[CTRL.stuck] == 0.0:
            c[CTRL.stick_events] += 1.0
    c[CTRL.stuck] = 1.0 if stuck else 0.0


@inline
def current_loop(c, x, q, tick):
    """One current-loop tick (the run's ``tick``-th): dq PI with ω_e decoupling and the SVPWM voltage limit.

    The loop reads the q current through its sensor, ``i_q,meas = gain·i_q + offset + noise``
    (``q.i_q_sensor_gain``, ``q.i_q_sensor_offset``, and ``q.i_q_sensor_noise`` times the tick's sample of
    the stream ``q.noise_key``): the PI and the decoupling act on the measured current, the plant carries
    the true one, so at rest the true i_q settles at (i_q* − offset)/gain.
    """
    dt = q.dt
    w_e = q.p_n * x.motor_speed
    i_q = q.i_q_sensor_gain * x.i_q + q.i_q_sensor_offset
    if q.i_q_sensor_noise != 0.0:
        i_q += q.i_q_sensor_noise * counter_normal(q.noise_key, tick)
    e_d = -x.i_d
    e_q = c[CTRL.iq_ref] - i_q
    u_d = q.cur_kp * e_d + c[CTRL.int_d] - w_e * q.l_q * i_q
    u_q = q.cur_kp * e_q + c[CTRL.int_q] + w_e * (q.l_d * x.i_d + q.psi_f)
    mag2 = u_d * u_d + u_q * u_q
    v_lim = q.v_lim
    if mag2 > v_lim * v_lim:
        s = v_lim / math.sqrt(mag2)
        u_d *= s
        u_q *= s
        c[CTRL.volt_sat_ticks] += 1.0
    else:
        c[CTRL.int_d] += q.cur_ki * dt * e_d
        c[CTRL.int_q] += q.cur_ki * dt * e_q
    c[CTRL.u_d] = u_d
    c[CTRL.u_q] = u_q
