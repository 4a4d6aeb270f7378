"""The plant's right-hand side: the seed's motor-side and gimbal-side equations, composed from the laws.

Harmonic drive::

    (J_pw + J_hw)·ω̇_m = T_e − T_fp − T_fh − T_cfs/N
    J_gwz·δ̈          = T_cfs − T_fg − T_gw

Direct drive: ``(J_pw + J_gwz)·δ̈ = T_e − T_fp − T_fg − T_gw`` with θ_m ≡ δ (the
motor states get the gimbal's derivatives, so from equal initial values the
integrator keeps them bit-for-bit equal without a copy per tick).

A locked gimbal (``q.locked``, the bench's clamp) holds δ and δ̇ at their
initial values; the flexspline then twists against the base.

Every function takes the plant state ``x`` (:class:`~sgcmg.sim.layout.State`)
and the packed parameters ``q`` (:class:`~sgcmg.sim.layout.Packed`).
"""

import math

from .._jit import inline
from ..models.friction import coulomb_viscous, dahl_rate, sat_sign, stribeck_torque
from ..models.harmonic_drive import dahl_flexspline_torque, flexspline_torque, three_slope_torque
from ..models.pmsm import cogging_phase, current_rates, electromagnetic_torque, ripple_torque
from .layout import State

__all__ = ["load_torques", "motor_torque", "cogging_reference", "advance_reference", "drive_accelerations",
           "plant_rates", "plant_rhs", "load_state", "store_state", "state_is_finite"]


@inline
def load_torques(x, q):
    """Friction and transmission torques of state x (N·m): (T_fs, T_fh, T_fp, T_fg)."""
    w_m = x.motor_speed
    w_g = x.gimbal_rate
    if q.direct == 0.0:
        inv_n = q.inv_ratio
        if q.compliance == 0.0:
            t_fs = flexspline_torque(x.motor_angle * inv_n - x.gimbal_angle, w_m * inv_n - w_g,
                                     q.k1, q.k_st, q.alpha, q.inv_band_twist)
        elif q.compliance == 1.0:
            t_fs = three_slope_torque(x.motor_angle * inv_n - x.gimbal_angle,
                                      sat_sign(w_m * inv_n - w_g, q.inv_band_twist),
                                      q.k1, q.k2, q.k3, q.t1, q.t2, q.h_loss)
        else:
            t_fs = dahl_flexspline_torque(x.motor_angle * inv_n - x.gimbal_angle, x.hysteresis_torque, q.k1)
        t_fh = stribeck_torque(w_m, q.t_c, q.t_s, q.inv_w_s, q.eps, q.k_vh, q.inv_band_motor)
    else:
        t_fs = 0.0
        t_fh = 0.0
    t_fp = coulomb_viscous(w_m, q.tfp_c, q.tfp_v, q.inv_band_motor)
    t_fg = coulomb_viscous(w_g, q.k_c * q.coulomb_on, q.k_v, q.inv_band_bear) + x.dahl_torque
    return t_fs, t_fh, t_fp, t_fg


@inline
def motor_torque(x, q, ref):
    """T_e plus cogging and ripple, N·m.

    ``ref`` = (θ_ref, sin, cos of n·θ_ref): the cogging phase at a nearby angle
    (see :func:`sgcmg.models.pmsm.cogging_phase`).
    """
    t_e = electromagnetic_torque(x.i_d, x.i_q, q.p_n, q.psi_f, q.l_d, q.l_q, q.k_torque)
    t = t_e + ripple_torque(t_e, x.motor_angle, q.p_n, q.ripple_frac, q.ripple_order)
    if q.cog_amp != 0.0:
        t += q.cog_amp * cogging_phase(x.motor_angle, ref[0], ref[1], ref[2], q.cog_periods)[0]
    return t


@inline
def cogging_reference(x, q):
    """(θ_m, sin φ, cos φ) of state x, φ = n·θ_m the cogging phase: the reference of a step's stages."""
    if q.cog_amp == 0.0:
        return x.motor_angle, 0.0, 1.0
    phase = q.cog_periods * x.motor_angle
    return x.motor_angle, math.sin(phase), math.cos(phase)


@inline
def advance_reference(ref, x, q):
    """The cogging reference moved to state x by the series of :func:`sgcmg.models.pmsm.cogging_phase`."""
    if q.cog_amp == 0.0:
        return x.motor_angle, 0.0, 1.0
    s, c = cogging_phase(x.motor_angle, ref[0], ref[1], ref[2], q.cog_periods)
    return x.motor_angle, s, c


@inline
def drive_accelerations(t_e, t_fs, t_fh, t_fp, t_fg, t_gw, direct, inv_ratio, inv_j_m, inv_j_l):
    """(θ̈_m, δ̈) in rad/s² from the torques on the drive (N·m): the mechanical equations of the module
    docstring, for the plant's right-hand side and the array's reaction torques (from saved signals).

    ``t_e`` the motor torque (cogging and ripple included), ``t_fs`` the flexspline's, ``t_fh``, ``t_fp``,
    ``t_fg`` the mesh, motor and bearing friction (Dahl included), ``t_gw`` the base coupling; ``direct``
    (1: direct drive, one inertia, θ̈_m = δ̈), 1/N, 1/J_m and 1/J_gwz as packed (:class:`~sgcmg.sim.layout.Packed`).
    """
    if direct == 0.0:
        return (t_e - t_fp - t_fh - t_fs * inv_ratio) * inv_j_m, (t_fs - t_fg - t_gw) * inv_j_l
    dw_g = (t_e - t_fp - t_fg - t_gw) * inv_j_m
    return dw_g, dw_g


@inline
def plant_rates(x, q, held):
    """Time derivative of the plant state, as a :class:`~sgcmg.sim.layout.State` of rates: the right-hand
    side the integrators call, with the inputs held over a step in one tuple.

    Parameters
    ----------
    x : State
        (i_d A, i_q A, θ_m rad, ω_m rad/s, δ rad, δ̇ rad/s, T_dah N·m, z N·m).
    q : Packed
        Packed parameters.
    held : (u_d, u_q, t_gw, ref)
        Applied dq voltages u_d, u_q (V); the base-coupling torque T_gw (N·m); the cogging reference ref,
        (θ_ref rad, sin, cos of n·θ_ref), the cogging phase at a nearby rotor angle θ_ref.

    Notes
    -----
    The integrators' stages call this form, not :func:`plant_rhs`: numba's IR inlining copies the
    right-hand side's whole IR again at each level, and each level fewer takes about 1 s off the first
    compile of the plant's tick (:func:`sgcmg.sim.integrators.advance_tick`, 2-core machine).
    """
    u_d, u_q, t_gw, ref = held
    w_m = x.motor_speed
    di_d, di_q = current_rates(x.i_d, x.i_q, u_d, u_q, q.p_n * w_m, q.r_s, q.l_d, q.l_q,
                               q.inv_ld, q.inv_lq, q.psi_f)
    t_e = motor_torque(x, q, ref)
    t_fs, t_fh, t_fp, t_fg = load_torques(x, q)
    dt_dahl = dahl_rate(x.dahl_torque, x.gimbal_rate, q.inv_k_c, q.sigma, q.lam)
    # The flexspline's Dahl hysteresis, dz/dt = σ·(Δθ̇ − z·|Δθ̇|/T_h): 0 under the other laws (inv_t_h = 0).
    dz = dahl_rate(x.hysteresis_torque, w_m * q.inv_ratio - x.gimbal_rate, q.inv_t_h, q.sigma_h, 1.0)
    dw_m, dw_g = drive_accelerations(t_e, t_fs, t_fh, t_fp, t_fg, t_gw, q.direct, q.inv_ratio, q.inv_j_m, q.inv_j_l)
    if q.direct == 0.0:
        if q.locked != 0.0:
            return State(di_d, di_q, w_m, dw_m, 0.0, 0.0, dt_dahl, dz)
        return State(di_d, di_q, w_m, dw_m, x.gimbal_rate, dw_g, dt_dahl, dz)
    if q.locked != 0.0:
        return State(di_d, di_q, 0.0, 0.0, 0.0, 0.0, dt_dahl, dz)
    return State(di_d, di_q, x.gimbal_rate, dw_g, x.gimbal_rate, dw_g, dt_dahl, dz)


@inline
def plant_rhs(x, u_d, u_q, t_gw, q, ref):
    """:func:`plant_rates` with the inputs one by one: u_d, u_q (V), T_gw (N·m), the cogging reference ref."""
    return plant_rates(x, q, (u_d, u_q, t_gw, ref))


@inline
def load_state(xs):
    """The plant state row xs (float[NX], layout :data:`~sgcmg.sim.layout.STATE`) as a
    :class:`~sgcmg.sim.layout.State`."""
    return State(xs[0], xs[1], xs[2], xs[3], xs[4], xs[5], xs[6], xs[7])


@inline
def store_state(xs, x):
    """Write the :class:`~sgcmg.sim.layout.State` x into the row xs (float[NX])."""
    xs[0], xs[1], xs[2], xs[3], xs[4], xs[5], xs[6], xs[7] = x


@inline
def state_is_finite(x):
    """Whether every plant state is finite (the divergence check after each tick)."""
    return (math.isfinite(x.i_d) and math.isfinite(x.i_q) and math.isfinite(x.motor_angle)
            and math.isfinite(x.motor_speed) and math.isfinite(x.gimbal_angle) and math.isfinite(x.gimbal_rate)
            and math.isfinite(x.dahl_torque) and math.isfinite(x.hysteresis_torque))
