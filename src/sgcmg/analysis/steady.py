"""Steady-state torque balance of the servo at a constant gimbal rate (docs/parameters.md §V6).

At a constant gimbal rate δ̇ (no acceleration) the seed's equations reduce to::

    T_cfs = T_fg(δ̇) + T_gw                       (gimbal side)
    T_e   = T_fp(N·δ̇) + T_fh(N·δ̇) + T_cfs / N    (motor side, harmonic drive)
    T_e   = T_fp(δ̇) + T_fg(δ̇) + T_gw             (direct drive)

with the kernel's own friction laws (:mod:`sgcmg.models.friction`, their
array entry points) at their sliding values: the bearing's Dahl state
saturated at K_c·sgn(δ̇), so T_fg = K_c·sgn + K_v·δ̇ plus, in the 'sum'
reading, the Coulomb term K_c·sgn once more.
"""

from __future__ import annotations

import numpy as np

from ..models.friction import coulomb_viscous_array, stribeck_torque_array
from ..models.gimbal import base_coupling_torque_array
from ..params import Params
from ..sim.scenarios import Scenario

__all__ = ["steady_motor_torque", "gimbal_load_torque", "base_torque_along", "scenario_demand"]


def steady_motor_torque(p: Params, gimbal_rate, base_torque=0.0):
    """Motor torque T_e that holds a constant gimbal rate, N·m (docs/parameters.md §V6).

    Parameters
    ----------
    p : Params
        The parameter set.
    gimbal_rate : float or array
        Gimbal rate δ̇, rad/s.
    base_torque : float or array
        Base-coupling torque T_gw on the gimbal axis (gyroscopic and base
        motion, :func:`sgcmg.models.gimbal.base_coupling_torque`), N·m; the
        gimbal side must supply T_fg + T_gw.

    Returns
    -------
    float or array
        T_e, N·m, signed like the friction it overcomes.  At δ̇ = 0 every
        friction law gives 0, as in the regularised model, so only ``base_torque`` remains.
    """
    w = np.asarray(gimbal_rate, dtype=float)
    m, sv = p.motor, p.solver
    inv_band = 1.0 / sv.motor_speed_band
    t_load = gimbal_load_torque(p, w, base_torque)
    if not p.harmonic:
        t = coulomb_viscous_array(w, m.coulomb_torque, m.viscous_coeff, inv_band) + t_load
    else:
        hd = p.harmonic_drive
        n = hd.ratio
        w_m = n * w
        t_fh = stribeck_torque_array(w_m, hd.coulomb_torque, hd.stribeck_torque, 1.0 / hd.stribeck_speed,
                                     hd.stribeck_exp, hd.viscous_coeff, inv_band)
        t_fp = coulomb_viscous_array(w_m, m.coulomb_torque, m.viscous_coeff, inv_band)
        t = t_fp + t_fh + t_load / n
    t = np.asarray(t, dtype=float)
    return float(t) if t.ndim == 0 else t


def gimbal_load_torque(p: Params, gimbal_rate, base_torque=0.0):
    """Torque the gimbal side needs in steady motion, T_fg + T_gw (N·m): the flexspline torque of a
    harmonic drive.  The bearing law at the sliding Dahl state K_c·sgn(δ̇)."""
    w = np.asarray(gimbal_rate, dtype=float)
    b = p.bearing
    coulomb = b.coulomb_torque if b.friction_model == "sum" else 0.0
    t = (coulomb_viscous_array(w, coulomb, b.viscous_coeff, 1.0 / p.solver.bearing_speed_band)
         + b.coulomb_torque * np.sign(w) + np.asarray(base_torque, dtype=float))
    return np.asarray(t, dtype=float)


def base_torque_along(p: Params, base, delta):
    """T_gw along a trajectory, N·m.

    Parameters
    ----------
    base : float[n, 4]
        (ω_x, ω_y, ω_z, ω̇_z) of the base in {g0} (rad/s, rad/s²), as
        :meth:`sgcmg.sim.scenarios.Scenario.base` returns.
    delta : float[n]
        Gimbal angle δ, rad.
    """
    d = p.derived()
    return base_coupling_torque_array(delta, base[:, 0], base[:, 1], base[:, 3], d.load_inertia, d.js_minus_jt,
                                      d.angular_momentum)


def scenario_demand(p: Params, scenario=None, n_points: int = 20001) -> dict:
    """Largest steady motor torque and voltage the scenario asks for.

    The command is sampled on ``n_points`` times over the run (and at every
    row of a command table), the gimbal angle is its integral, and the base
    torque follows from the base motion along that angle.  Acceleration
    torque is left out: this is the steady demand, a lower bound.

    Returns
    -------
    dict
        ``torque`` (N·m), ``rate`` (rad/s, where the torque peaks), ``time`` (s),
        ``voltage`` (V, the largest steady |u_dq|), ``voltage_rate`` (rad/s) and
        ``load_torque`` (N·m, the largest steady |T_fg + T_gw| the gimbal side needs:
        the flexspline torque of a harmonic drive).
    """
    sc = scenario if scenario is not None else Scenario.from_params(p.scenario, p.setup.mode)
    duration = p.scenario.duration
    t = np.linspace(0.0, duration, n_points)
    extra = []
    if sc.rate_table is not None:
        extra.append(sc.rate_table[:, 0])
    if sc.base_table is not None:
        extra.append(sc.base_table[:, 0])
    if sc.input_table is not None:
        extra.append(sc.input_table.t)
    if extra:
        e = np.concatenate(extra)
        t = np.union1d(t, e[(e >= 0.0) & (e <= duration)])
    rate = sc.command(t)
    delta = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    t_gw = base_torque_along(p, sc.base(t), delta) if sc.moving_base else 0.0
    load = np.abs(gimbal_load_torque(p, rate, t_gw) * np.ones_like(rate))
    with np.errstate(over="ignore", invalid="ignore"):
        torque = np.abs(steady_motor_torque(p, rate, t_gw)) * np.ones_like(rate)
        d = p.derived()
        i_q = torque / d.torque_constant
        w_e = p.motor.pole_pairs * d.ratio * np.abs(rate)
        u_q = p.motor.resistance * i_q + w_e * p.motor.flux_linkage
        u_d = w_e * p.motor.inductance_q * i_q
        volt = np.hypot(u_q, u_d)
    k = int(np.nanargmax(torque)) if np.any(np.isfinite(torque)) else 0
    kv = int(np.nanargmax(volt)) if np.any(np.isfinite(volt)) else 0
    return {"torque": float(torque[k]), "rate": float(rate[k]), "time": float(t[k]),
            "voltage": float(volt[kv]), "voltage_rate": float(rate[kv]), "load_torque": float(np.max(load))}


