"""The array kernel: n gimbal servos and the spacecraft body, advanced together one speed-loop period at a time.

Per speed period T (the servos' speed-loop sample), in this order:

1. at a flight-software sample: the attitude controller's torque demand u
   (:func:`sgcmg.control.attitude.tracking_torque`, less the integral term
   K_i·z of the PID law) and the steering law's gimbal-rate commands
   (:func:`sgcmg.control.steering.steering_rates`, rate limit), from the
   measured attitude, body rate and gimbal angles and the units' nominal axes,
   then the integral's update with its anti-windup
   (:func:`_integrate_error`); or the next row of a gimbal-rate table;
2. every unit's servo over the period (:func:`unit_period`: the servo kernel's
   own speed loop, current loop and plant steps on the unit's packed tuple and
   state), with its base input — the body rate resolved in the unit's {g0} and
   the body's acceleration about the gimbal axis — held over the period; or,
   with ideal servos, each gimbal turning at its command;
3. the body over the same period from the conservation law
   d/dt(J·ω + H_a)|_b = −ω × (J·ω + H_a) + τ_ext, by one RK4 step of the total
   momentum H = J·ω + H_a and the attitude quaternion, with the array momentum
   H_a(t) from the units' gimbal angles and rates at both ends of the period
   (gimbal angle and axial momentum linear in time, so the spin axis at the
   midpoint is the bisector of its ends); ω = (J + Σ A_i)⁻¹·(H − Σ(L_i·g_i + h_i·s_i)).

The body's momentum is conserved by construction (up to the RK4 step of the
body); the servos see the body's rate at the period's start and its mean
acceleration over the previous period.  The kernel allocates nothing and draws
no random numbers; the flight software's reference, the gimbal-rate table and
the disturbance torque come in per-chunk arrays.  ``docs/array.md`` derives the
scheme and its error.
"""

import math

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from .._jit import batch_kernel, block, inline
from ..control.attitude import DELIVERY_TOLERANCE, attitude_error, tracking_torque
from ..control.steering import limit_rates, steering_rates
from ..models.cmg_array import add_outer, unit_axes, unit_relative_momentum, unit_torque
from ..models.rotation import cross, dot, quat_normalize, quat_rate, quat_rotate, sym_mul, sym_solve
from .array_layout import (
    ACOL,
    AST,
    BCOL,
    BODY,
    GEO,
    N_ARRAY_COLS,
    N_BODY_COLS,
    N_SERVO_COLS,
    N_UNIT_COLS,
    SCOL,
    STATUS_BODY,
    UCOL,
)
from .integrators import rk4_scheme
from .kernel import servo_period
from .layout import CTRL, NP, PARAM, SIG, STATE, Packed
from .plant import drive_accelerations, load_state, store_state

__all__ = ["unit_period", "gimbal_accelerations", "run_array", "packed_row", "body_stage", "flight_software", "N_WORK",
           "WORK_S0", "WORK_T0", "WORK_S1", "WORK_L0", "WORK_L1", "WORK_D0", "WORK_R0", "WORK_LD"]

#: Work columns per unit (work[i, :]): s and t at the period start, s at its end, L at both ends, δ and δ̇
#: at the start, L̇ at a saved row.
WORK_S0, WORK_T0, WORK_S1, WORK_L0, WORK_L1, WORK_D0, WORK_R0, WORK_LD = 0, 3, 6, 9, 10, 11, 12, 13
N_WORK = 14


if numba.config.DISABLE_JIT:
    def packed_row(P, i):
        return Packed(*P[i])
else:
    _PACKED = types.NamedUniTuple(types.float64, NP, Packed)

    @intrinsic
    def packed_row(typingctx, P, i):
        """Row i of the packed parameters P (float[n, NP], C-contiguous) as a :class:`~sgcmg.sim.layout.Packed`
        tuple, read in one load: a tuple of this size built element by element costs microseconds, and this
        runs every speed period of every unit."""
        if not (isinstance(P, types.Array) and P.dtype == types.float64 and P.ndim == 2 and P.layout == "C"
                and isinstance(i, types.Integer)):
            return None

        def codegen(context, builder, sig, args):
            ary = context.make_array(sig.args[0])(context, builder, args[0])
            row = builder.gep(ary.data, [builder.mul(args[1], context.get_constant(types.intp, NP))])
            return builder.load(builder.bitcast(row, context.get_value_type(sig.return_type).as_pointer()))

        return _PACKED(P, types.intp), codegen


@block
def unit_period(P, X, C, i, cmd, w_x, w_y, w_z, dw_z, save, sig, status):
    """Advance unit i's full servo by one speed period (:func:`~sgcmg.sim.kernel.servo_period`); False when it
    stopped (status set).

    The servo period with a moving base: the command and the base-coupling torque sampled and held, the
    speed loop, then ``speed_div`` ticks of current loop and plant.  With ``save`` the servo's signals at
    the period's start are written into ``sig[i]`` (layout :data:`~sgcmg.sim.layout.SIG`).  A current
    beyond its bound at the period's start stops the unit there; a state that becomes non-finite during
    the period stops it at the period's end, with ``X[i]`` left at the last finite state (the period's
    start), as :func:`~sgcmg.sim.kernel.run_case` reports it.

    Parameters
    ----------
    P, X, C : float[n, NP], float[n, NX], float[n, NC]
        The units' packed parameters, plant states and controller states (row i updated in place).
    i : int
        The unit.
    cmd : float
        Gimbal-rate command, rad/s.
    w_x, w_y, w_z : float
        Body rate in the unit's {g0} (s0, t0, g), rad/s.
    dw_z : float
        Body acceleration about the gimbal axis, rad/s².
    save : bool
    sig : float[n, NS]
    status : int64[3]
        (code, tick, unit) of a stop; the caller fills the unit.  For a non-finite state the tick is the
        period's end, and the state left in X[i] is that of the period's start.
    """
    q = packed_row(P, i)
    c = C[i]
    speed_div = int(q.speed_div)
    tick0 = int(c[CTRL.tick])
    x = load_state(X[i])
    ref = (c[CTRL.cog_ref_theta], c[CTRL.cog_ref_sin], c[CTRL.cog_ref_cos])
    # With ``save`` one saved sample, the period's first, into row i of sig; without, none (to_save = speed_div
    # is not reached within the period).
    # The base always moves (np.bool_: the literal True would type, and compile, a second servo period).
    ok, x, ref, _n, _t = servo_period(c, x, q, ref, tick0, speed_div, cmd, np.bool_(True), w_x, w_y, w_z, dw_z,
                                      0.0, speed_div, 0 if save else speed_div, sig, i, status)
    if not ok:
        return False
    store_state(X[i], x)
    c[CTRL.cog_ref_theta], c[CTRL.cog_ref_sin], c[CTRL.cog_ref_cos] = ref[0], ref[1], ref[2]
    c[CTRL.tick] = tick0 + speed_div
    return True


@inline
def gimbal_accelerations(sig, p):
    """(δ̈, θ̈_m) in rad/s² from a unit's saved signals and packed row:
    :func:`sgcmg.sim.plant.drive_accelerations`, the mechanics of :func:`~sgcmg.sim.plant.plant_rhs`, on the
    torques :func:`~sgcmg.sim.kernel.save_sample` wrote (flexspline, frictions, motor torque with cogging and
    ripple, base coupling)."""
    dm, dd = drive_accelerations(sig[SIG.torque_em], sig[SIG.flexspline_torque], sig[SIG.mesh_friction],
                                 sig[SIG.motor_friction], sig[SIG.bearing_friction], sig[SIG.base_torque],
                                 p[PARAM.direct], p[PARAM.inv_ratio], p[PARAM.inv_j_m], p[PARAM.inv_j_l])
    return dd, dm


@inline
def _v(a, j):
    """The 3-vector a[j:j+3] as a tuple."""
    return (a[j], a[j + 1], a[j + 2])


@inline
def _m(B, j):
    """The symmetric matrix B[j:j+6] as a tuple."""
    return (B[j], B[j + 1], B[j + 2], B[j + 3], B[j + 4], B[j + 5])


@inline
def body_stage(B, G, work, col_s, col_l, mid):
    """(M, H_rel) of the body at a stage: M = M0 + Σ (J_s − J_t)·s·sᵀ, H_rel = Σ (L·g + h·s); ``mid``
    takes the midpoint of the period (s the bisector of its ends, L their mean)."""
    m = _m(B, BODY.m0_xx)
    hr = (0.0, 0.0, 0.0)
    for i in range(G.shape[0]):
        gi = G[i]
        g = _v(gi, GEO.g_x)
        if mid:
            a = _v(work[i], WORK_S0)
            b = _v(work[i], WORK_S1)
            s = (a[0] + b[0], a[1] + b[1], a[2] + b[2])
            k = 1.0 / math.sqrt(dot(s, s))
            s = (s[0] * k, s[1] * k, s[2] * k)
            lax = 0.5 * (work[i, WORK_L0] + work[i, WORK_L1])
        else:
            s = _v(work[i], col_s)
            lax = work[i, col_l]
        m = add_outer(m, gi[GEO.js_minus_jt], s)
        r = unit_relative_momentum(s, g, gi[GEO.h], lax)
        hr = (hr[0] + r[0], hr[1] + r[1], hr[2] + r[2])
    return m, hr


@inline
def _body_rhs(q, h, m, hr, t_ext):
    """(q̇, Ḣ, ω) of the body: ω = M⁻¹·(H − H_rel), q̇ = ½·q ⊗ (0, ω), Ḣ = −ω × H + τ_ext (all in {b})."""
    w = sym_solve(m, (h[0] - hr[0], h[1] - hr[1], h[2] - hr[2]))
    dh = cross(w, h)
    return quat_rate(q, w), (t_ext[0] - dh[0], t_ext[1] - dh[1], t_ext[2] - dh[2]), w


@inline
def _body_rates(x, _p, a):
    """(q̇, Ḣ) of the body state x = (q, H) at the stage inputs a = (M, H_rel, τ_ext) (:func:`_body_rhs`)."""
    dq, dh, _w = _body_rhs(x[0], x[1], a[0], a[1], a[2])
    return dq, dh


@inline
def _body_axpy(x, k, f):
    """x + f·k for the body state (q, H)."""
    q, h = x
    kq, kh = k
    return ((q[0] + f * kq[0], q[1] + f * kq[1], q[2] + f * kq[2], q[3] + f * kq[3]),
            (h[0] + f * kh[0], h[1] + f * kh[1], h[2] + f * kh[2]))


@inline
def _body_rk4_sum(x, k1, k2, k3, k4, t6):
    """x + t6·(k1 + 2·(k2 + k3) + k4) for the body state (q, H)."""
    q, h = x
    a, b, c, d = k1[0], k2[0], k3[0], k4[0]
    e, f, g, m = k1[1], k2[1], k3[1], k4[1]
    return ((q[0] + t6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
             q[1] + t6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
             q[2] + t6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
             q[3] + t6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3])),
            (h[0] + t6 * (e[0] + 2.0 * (f[0] + g[0]) + m[0]),
             h[1] + t6 * (e[1] + 2.0 * (f[1] + g[1]) + m[1]),
             h[2] + t6 * (e[2] + 2.0 * (f[2] + g[2]) + m[2])))


#: The body's RK4 over one period: the plant's scheme (:func:`sgcmg.sim.integrators.rk4_scheme`) on (q, H), with
#: the mass matrix, relative momentum and external torque at the period's start, middle and end.
_body_rk4 = rk4_scheme(_body_rates, _body_axpy, _body_rk4_sum)


@block
def _integrate_error(B, S, a_buf, rates, hdot, theta, limited):
    """The PID law's integral at a flight-software sample: z += T_s·θ_e unless the array cannot deliver the
    demand (``limited``: the rates were scaled to the limit; or |A·δ̇ − ḣ_cmd| > DELIVERY_TOLERANCE·|ḣ_cmd|),
    then z scaled so that |K_i·z| stays within the integral torque limit (N·m)."""
    got = (0.0, 0.0, 0.0)
    for i in range(a_buf.shape[0]):
        r = rates[i]
        got = (got[0] + a_buf[i, 0] * r, got[1] + a_buf[i, 1] * r, got[2] + a_buf[i, 2] * r)
    miss = (got[0] - hdot[0], got[1] - hdot[1], got[2] - hdot[2])
    if limited or dot(miss, miss) > DELIVERY_TOLERANCE**2 * dot(hdot, hdot):
        S[AST.integral_held_samples] += 1.0
        return
    t_s = B[BODY.fsw_div] * B[BODY.period]
    z = (S[AST.z_x] + t_s * theta[0], S[AST.z_y] + t_s * theta[1], S[AST.z_z] + t_s * theta[2])
    ti = sym_mul(_m(B, BODY.ki_xx), z)
    size = math.sqrt(dot(ti, ti))
    if size > B[BODY.integral_limit]:
        k = B[BODY.integral_limit] / size
        z = (z[0] * k, z[1] * k, z[2] * k)
    S[AST.z_x], S[AST.z_y], S[AST.z_z] = z


@block
def flight_software(X, G, B, S, ref_row, table_row, work, a_buf, rates, cmd):
    """One flight-software sample: ``cmd`` (rad/s) from the steering law or the table row; updates S."""
    n = G.shape[0]
    # The flight software's model: nominal axes and momenta, rotor momentum only.
    h_est = (0.0, 0.0, 0.0)
    for i in range(n):
        gi = G[i]
        s, t = unit_axes(_v(gi, GEO.ns0_x), _v(gi, GEO.nt0_x), X[i, STATE.gimbal_angle])
        hn = gi[GEO.h_nom]
        h_est = (h_est[0] + hn * s[0], h_est[1] + hn * s[1], h_est[2] + hn * s[2])
        a_buf[i, 0], a_buf[i, 1], a_buf[i, 2] = hn * t[0], hn * t[1], hn * t[2]
    if B[BODY.steered] == 0.0:
        # A table gives the commands; the singularity measure is still the array's.
        measure, _lam = steering_rates(a_buf, (0.0, 0.0, 0.0), 0.0, 0.0, B[BODY.h_ref], rates)
        S[AST.measure] = measure
        S[AST.measure_min_seen] = min(S[AST.measure_min_seen], measure)
        for i in range(n):
            cmd[i] = table_row[i]
        return
    q = (S[AST.q0], S[AST.q1], S[AST.q2], S[AST.q3])
    q_ref = (ref_row[0], ref_row[1], ref_row[2], ref_row[3])
    m, hr = body_stage(B, G, work, WORK_S0, WORK_L0, False)
    w = sym_solve(m, (S[AST.h_x] - hr[0], S[AST.h_y] - hr[1], S[AST.h_z] - hr[2]))
    u = tracking_torque(q, w, q_ref, _v(ref_row, 4), _v(ref_row, 7),
                        _m(B, BODY.jc_xx), _m(B, BODY.kp_xx), _m(B, BODY.kd_xx))
    pid = B[BODY.integral] != 0.0
    if pid:
        ti = sym_mul(_m(B, BODY.ki_xx), _v(S, AST.z_x))
        u = (u[0] - ti[0], u[1] - ti[1], u[2] - ti[2])
    gyro = cross(w, h_est)
    hdot = (-u[0] - gyro[0], -u[1] - gyro[1], -u[2] - gyro[2])
    measure, lam = steering_rates(a_buf, hdot, B[BODY.lambda0], B[BODY.mu], B[BODY.h_ref], rates)
    limited = limit_rates(rates, B[BODY.rate_limit]) < 1.0
    if limited:
        S[AST.limited_samples] += 1.0
    if measure < B[BODY.measure_min]:
        S[AST.low_samples] += 1.0
    if pid:
        e = attitude_error(q, q_ref)
        _integrate_error(B, S, a_buf, rates, hdot, (2.0 * e[1], 2.0 * e[2], 2.0 * e[3]), limited)
    S[AST.measure_min_seen] = min(S[AST.measure_min_seen], measure)
    S[AST.u_x], S[AST.u_y], S[AST.u_z] = u
    S[AST.measure], S[AST.lam] = measure, lam
    for i in range(n):
        cmd[i] = rates[i]


@block
def _save_row(o, P, G, B, S, sig, work, cmd, t, t_ext, m, w):
    """Write the saved row o at the period's start (time t, s): body, units, array (layout
    :func:`sgcmg.sim.array_layout.column_names`); m and w are the body's mass matrix and rate there."""
    n = G.shape[0]
    q = (S[AST.q0], S[AST.q1], S[AST.q2], S[AST.q3])
    h_b = _v(S, AST.h_x)
    ideal = B[BODY.ideal] != 0.0
    # ω̇ at this instant: M·ω̇ = −ω × H + τ_ext − Σ (L̇·g + h·δ̇·t + (J_s − J_t)·δ̇·(t·(s·ω) + s·(t·ω))).
    gyro = cross(w, h_b)
    r = (t_ext[0] - gyro[0], t_ext[1] - gyro[1], t_ext[2] - gyro[2])
    for i in range(n):
        gi = G[i]
        s, tt, g = _v(work[i], WORK_S0), _v(work[i], WORK_T0), _v(gi, GEO.g_x)
        dd = work[i, WORK_R0]
        ldot = 0.0  # L̇ = J_g·δ̈ + J_m·θ̈_m (0 for an ideal servo), kept for the unit torques below
        if not ideal:
            a_g, a_m = gimbal_accelerations(sig[i], P[i])
            ldot = gi[GEO.j_g] * a_g + gi[GEO.j_m] * a_m
        work[i, WORK_LD] = ldot
        k = gi[GEO.js_minus_jt] * dd
        ws, wt = dot(w, s), dot(w, tt)
        hd = gi[GEO.h] * dd
        r = (r[0] - ldot * g[0] - hd * tt[0] - k * (tt[0] * ws + s[0] * wt),
             r[1] - ldot * g[1] - hd * tt[1] - k * (tt[1] * ws + s[1] * wt),
             r[2] - ldot * g[2] - hd * tt[2] - k * (tt[2] * ws + s[2] * wt))
    dw = sym_solve(m, r)
    o[BCOL.t] = t
    o[BCOL.body_rate_x], o[BCOL.body_rate_y], o[BCOL.body_rate_z] = w
    o[BCOL.q_0], o[BCOL.q_1], o[BCOL.q_2], o[BCOL.q_3] = q
    tau = (0.0, 0.0, 0.0)
    tau_cmd = (0.0, 0.0, 0.0)
    h_rotor = (0.0, 0.0, 0.0)
    for i in range(n):
        gi = G[i]
        s, tt, g = _v(work[i], WORK_S0), _v(work[i], WORK_T0), _v(gi, GEO.g_x)
        dd = work[i, WORK_R0]
        ti = unit_torque(w, dw, s, tt, g, gi[GEO.h], gi[GEO.js_minus_jt], gi[GEO.j_t], gi[GEO.j_g] + gi[GEO.j_m],
                         work[i, WORK_L0], work[i, WORK_LD], dd)
        j = N_BODY_COLS + N_UNIT_COLS * i
        o[j + UCOL.gimbal_angle] = work[i, WORK_D0]
        o[j + UCOL.gimbal_rate] = dd
        o[j + UCOL.gimbal_rate_cmd] = cmd[i]
        o[j + UCOL.output_torque_x], o[j + UCOL.output_torque_y], o[j + UCOL.output_torque_z] = ti
        col = N_BODY_COLS + N_UNIT_COLS * n + N_ARRAY_COLS + N_SERVO_COLS * i
        if ideal:
            o[col + SCOL.i_d], o[col + SCOL.i_q], o[col + SCOL.drive_torque], o[col + SCOL.twist] = 0.0, 0.0, 0.0, 0.0
        else:
            # The torque the drive puts on the gimbal: the flexspline's (geared) or the motor's (direct).
            o[col + SCOL.i_d], o[col + SCOL.i_q] = sig[i, SIG.i_d], sig[i, SIG.i_q]
            direct = P[i, PARAM.direct] != 0.0
            o[col + SCOL.drive_torque] = sig[i, SIG.torque_em] if direct else sig[i, SIG.flexspline_torque]
            o[col + SCOL.twist] = sig[i, SIG.twist]
        tau = (tau[0] + ti[0], tau[1] + ti[1], tau[2] + ti[2])
        hc = gi[GEO.h] * cmd[i]
        tau_cmd = (tau_cmd[0] - hc * tt[0], tau_cmd[1] - hc * tt[1], tau_cmd[2] - hc * tt[2])
        h_rotor = (h_rotor[0] + gi[GEO.h] * s[0], h_rotor[1] + gi[GEO.h] * s[1], h_rotor[2] + gi[GEO.h] * s[2])
    gr = cross(w, h_rotor)
    tau_cmd = (tau_cmd[0] - gr[0], tau_cmd[1] - gr[1], tau_cmd[2] - gr[2])
    jw = sym_mul(_m(B, BODY.jb_xx), w)
    j = N_BODY_COLS + N_UNIT_COLS * n
    o[j + ACOL.array_torque_x], o[j + ACOL.array_torque_y], o[j + ACOL.array_torque_z] = tau
    o[j + ACOL.array_momentum_x] = h_b[0] - jw[0]
    o[j + ACOL.array_momentum_y] = h_b[1] - jw[1]
    o[j + ACOL.array_momentum_z] = h_b[2] - jw[2]
    o[j + ACOL.torque_cmd_x], o[j + ACOL.torque_cmd_y], o[j + ACOL.torque_cmd_z] = tau_cmd
    u = (S[AST.u_x], S[AST.u_y], S[AST.u_z]) if B[BODY.steered] != 0.0 else tau_cmd
    o[j + ACOL.control_torque_x], o[j + ACOL.control_torque_y], o[j + ACOL.control_torque_z] = u
    o[j + ACOL.disturbance_torque_x], o[j + ACOL.disturbance_torque_y], o[j + ACOL.disturbance_torque_z] = t_ext
    h_n = quat_rotate(q, h_b)
    o[j + ACOL.momentum_inertial_x], o[j + ACOL.momentum_inertial_y], o[j + ACOL.momentum_inertial_z] = h_n
    o[j + ACOL.singularity_measure] = S[AST.measure]
    o[j + ACOL.steering_weight] = S[AST.lam]


@block
def _unit_starts(X, G, work, carried):
    """Spin and output axes, axial momentum L = J_g·δ̇ + J_m·θ̇_m, δ and δ̇ of every unit into work, at the
    period's start.  With ``carried`` the spin axis is the last period's end (the same gimbal angle), and
    the output axis t = g × s needs no sine."""
    for i in range(G.shape[0]):
        gi = G[i]
        if carried:
            s = (work[i, WORK_S1], work[i, WORK_S1 + 1], work[i, WORK_S1 + 2])
            t = cross(_v(gi, GEO.g_x), s)
        else:
            s, t = unit_axes(_v(gi, GEO.s0_x), _v(gi, GEO.t0_x), X[i, STATE.gimbal_angle])
        work[i, WORK_S0], work[i, WORK_S0 + 1], work[i, WORK_S0 + 2] = s
        work[i, WORK_T0], work[i, WORK_T0 + 1], work[i, WORK_T0 + 2] = t
        work[i, WORK_L0] = gi[GEO.j_g] * X[i, STATE.gimbal_rate] + gi[GEO.j_m] * X[i, STATE.motor_speed]
        work[i, WORK_D0] = X[i, STATE.gimbal_angle]
        work[i, WORK_R0] = X[i, STATE.gimbal_rate]


@block
def _unit_ends(X, G, work):
    """Spin axis and axial momentum L = J_g·δ̇ + J_m·θ̇_m of every unit into work, at the period's end.

    Two functions, not one with a flag: numba types a literal flag by its value and would compile one
    per call site."""
    for i in range(G.shape[0]):
        gi = G[i]
        s, _t = unit_axes(_v(gi, GEO.s0_x), _v(gi, GEO.t0_x), X[i, STATE.gimbal_angle])
        work[i, WORK_S1], work[i, WORK_S1 + 1], work[i, WORK_S1 + 2] = s
        work[i, WORK_L1] = gi[GEO.j_g] * X[i, STATE.gimbal_rate] + gi[GEO.j_m] * X[i, STATE.motor_speed]


@block
def _advance_units(P, X, C, G, S, cmd, w0, save, sig, status):
    """Every unit's servo over one period, its base input from the body rate w0 and the last period's
    acceleration; False when one stopped (status[2] the unit)."""
    dw = (S[AST.dw_x], S[AST.dw_y], S[AST.dw_z])
    for i in range(G.shape[0]):
        s0 = (G[i, GEO.s0_x], G[i, GEO.s0_y], G[i, GEO.s0_z])
        t0 = (G[i, GEO.t0_x], G[i, GEO.t0_y], G[i, GEO.t0_z])
        g = (G[i, GEO.g_x], G[i, GEO.g_y], G[i, GEO.g_z])
        if not unit_period(P, X, C, i, cmd[i], dot(w0, s0), dot(w0, t0), dot(w0, g), dot(dw, g), save, sig, status):
            status[2] = i
            return False
    return True


@batch_kernel
def run_array(P, X, C, G, B, S, cmd, ref, table, dist, n_periods, out, sig, work, a_buf, rates, status):
    """Advance the array and the body by ``n_periods`` speed periods; returns the rows written to ``out``.

    Parameters
    ----------
    P, X, C : float[n, NP], float[n, NX], float[n, NC]
        The units' packed parameters, plant states and controller states (updated in place).
    G : float[n, NG]
        The units' geometry (layout :class:`~sgcmg.sim.array_layout.UnitGeometry`).
    B : float[NB]
        Body, flight software and schedule (:class:`~sgcmg.sim.array_layout.BodyParams`).
    S : float[NA]
        Body and flight-software state (:class:`~sgcmg.sim.array_layout.ArrayState`), updated in place.
    cmd : float[n]
        The gimbal-rate commands held since the last flight-software sample, rad/s (updated).
    ref : float[n_fsw, 10]
        The reference at each flight-software sample of the chunk (:data:`~sgcmg.sim.array_layout.REF_COLUMNS`).
    table : float[n_fsw, n]
        Gimbal-rate commands at each flight-software sample (gimbal-table runs), rad/s.
    dist : float[n_periods + 1, 3]
        External torque at the period boundaries, N·m, {b} (linear in between).
    n_periods : int
        Periods in this chunk; the chunk starts on a flight-software sample and on a saved row.
    out : float[n_periods // save_div, n_columns]
    sig, work, a_buf, rates : scratch, float[n, NS], float[n, N_WORK], float[n, 3], float[n]
    status : int64[3]
        (code, tick, unit) of a stop; code 0 means the chunk ran through.
    """
    n = G.shape[0]
    fsw_div = int(B[BODY.fsw_div])
    save_div = int(B[BODY.save_div])
    T = B[BODY.period]
    ideal = B[BODY.ideal] != 0.0
    j_f = 0
    n_saved = 0
    for k in range(n_periods):
        kg = int(S[AST.period_index])
        _unit_starts(X, G, work, k > 0)
        if kg % fsw_div == 0:
            flight_software(X, G, B, S, ref[j_f] if ref.shape[0] > 0 else dist[0],
                             table[j_f] if table.shape[0] > 0 else dist[0], work, a_buf, rates, cmd)
            j_f += 1
            if ideal:
                for i in range(n):
                    X[i, STATE.gimbal_rate] = cmd[i]
                    X[i, STATE.motor_speed] = G[i, GEO.ratio] * cmd[i]
                _unit_starts(X, G, work, k > 0)
        q = (S[AST.q0], S[AST.q1], S[AST.q2], S[AST.q3])
        h = (S[AST.h_x], S[AST.h_y], S[AST.h_z])
        m0, hr0 = body_stage(B, G, work, WORK_S0, WORK_L0, False)
        w0 = sym_solve(m0, (h[0] - hr0[0], h[1] - hr0[1], h[2] - hr0[2]))
        if ideal:
            for i in range(n):
                X[i, STATE.gimbal_angle] += cmd[i] * T
                X[i, STATE.motor_angle] += G[i, GEO.ratio] * cmd[i] * T
        elif not _advance_units(P, X, C, G, S, cmd, w0, kg % save_div == 0, sig, status):
            return n_saved
        _unit_ends(X, G, work)
        t_a = (dist[k, 0], dist[k, 1], dist[k, 2])
        t_b = (dist[k + 1, 0], dist[k + 1, 1], dist[k + 1, 2])
        if kg % save_div == 0:
            _save_row(out[n_saved], P, G, B, S, sig, work, cmd, kg * T, t_a, m0, w0)
            n_saved += 1
        t_m = (0.5 * (t_a[0] + t_b[0]), 0.5 * (t_a[1] + t_b[1]), 0.5 * (t_a[2] + t_b[2]))
        mm, hrm = body_stage(B, G, work, WORK_S0, WORK_L0, True)
        m1, hr1 = body_stage(B, G, work, WORK_S1, WORK_L1, False)
        qh = _body_rk4((q, h), T, 0.0, (m0, hr0, t_a), (mm, hrm, t_m), (m1, hr1, t_b))
        q = quat_normalize(qh[0])
        h = qh[1]
        w1 = sym_solve(m1, (h[0] - hr1[0], h[1] - hr1[1], h[2] - hr1[2]))
        if not (math.isfinite(h[0] + h[1] + h[2]) and math.isfinite(q[0] + q[1] + q[2] + q[3])):
            status[0] = STATUS_BODY
            status[1] = kg * int(P[0, PARAM.speed_div])
            status[2] = -1
            return n_saved
        S[AST.q0], S[AST.q1], S[AST.q2], S[AST.q3] = q
        S[AST.h_x], S[AST.h_y], S[AST.h_z] = h
        S[AST.dw_x] = (w1[0] - w0[0]) / T
        S[AST.dw_y] = (w1[1] - w0[1]) / T
        S[AST.dw_z] = (w1[2] - w0[2]) / T
        S[AST.period_index] = kg + 1
    return n_saved
