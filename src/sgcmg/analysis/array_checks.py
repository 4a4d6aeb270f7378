"""The checks an array run must pass before any work, and the warnings on doubtful but legal settings.

Refused (:class:`~sgcmg.params.ParameterError`, naming the key): a gimbal table
that cannot be read, a steered manoeuvre that starts in a singular
configuration, a slew or scan whose momentum exceeds the array's envelope along
its axis, a body rate whose gyroscopic torque h·|ω| on a gimbal exceeds what
that unit's servo can hold, a gimbal-rate limit (or table command) beyond the
servo's no-load speed, and a plant step too long for a unit's servo.  Warned:
momentum close to the envelope, torque close to a servo's capacity, a
friction band that chatters at the array's gimbal load, a torque demand the
rate limit cannot meet.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.steering import singularity_measure_array
from ..models.cmg_array import momentum_envelope
from ..params import ParameterError, Params
from ..params.array import ArrayParams
from ..sim.array_engine import unit_inertias
from ..sim.manoeuvres import Manoeuvre
from .feasibility import BAND_LIMIT, PEAK_OVER_STEADY, band_rates, band_step_warnings, check_step

__all__ = ["check_array", "servo_torque_capacity", "servo_max_gimbal_rate", "substeps_for_load", "gimbal_load",
           "ENVELOPE_WARN", "CAPACITY_WARN"]

#: Fraction of the envelope beyond which a manoeuvre warns (internal singularities lie inside the envelope).
ENVELOPE_WARN = 0.7
#: Fraction of a servo's torque capacity beyond which a manoeuvre warns.
CAPACITY_WARN = 0.8


def servo_torque_capacity(p: Params) -> float:
    """Largest steady torque the servo can put on its gimbal, N·m: K_t·i_lim at the motor less the motor's
    Coulomb and (geared) the mesh's larger friction level, times N (geared), less the bearing's sliding
    friction."""
    d = p.derived()
    motor = d.torque_constant * d.current_limit - p.motor.coulomb_torque
    if p.harmonic:
        motor -= max(p.harmonic_drive.coulomb_torque, p.harmonic_drive.stribeck_torque)
    sliding = (2.0 if p.bearing.friction_model == "sum" else 1.0) * p.bearing.coulomb_torque
    return motor * d.ratio - sliding


def servo_max_gimbal_rate(p: Params) -> float:
    """The gimbal rate at which the motor's back-EMF alone reaches the inverter's voltage limit, rad/s:
    V_lim/(p_n·ψ_f)/N (i_d = 0, no load)."""
    d = p.derived()
    return d.voltage_limit / (p.motor.pole_pairs * p.motor.flux_linkage) / d.ratio


def substeps_for_load(p: Params, load_torque: float) -> int:
    """The fewest plant steps per tick that keep every friction band of ``p`` inside its integrator's
    stability limit with ``load_torque`` (N·m) on the gimbal (the flexspline carries it): the rule of
    :func:`sgcmg.analysis.feasibility.band_step_warnings`, as a number (at least ``solver.substeps``)."""
    h = 1.0 / (p.control.current_loop_rate * p.solver.substeps)
    limit = BAND_LIMIT[p.solver.method]
    worst = max((lam for lam, _ in band_rates(p, PEAK_OVER_STEADY * load_torque).values()), default=0.0)
    return max(p.solver.substeps, math.ceil(p.solver.substeps * h * worst / limit))


def gimbal_load(ap: ArrayParams, manoeuvre: Manoeuvre | None = None) -> float:
    """The largest gyroscopic torque h·|ω| the manoeuvre puts on a gimbal, N·m (|ω| up to the initial
    rate plus the reference's peak rate)."""
    man = manoeuvre if manoeuvre is not None else Manoeuvre.from_params(ap)
    w_max = float(np.linalg.norm(ap.spacecraft.initial_rate)) + man.peak_rate
    return max(unit_inertias(p)["h"] for p in ap.servos) * w_max


def _where(ap: ArrayParams) -> str:
    return f"{ap.source}: " if ap.source and not ap.source.startswith("<") else ""


def check_array(ap: ArrayParams, manoeuvre: Manoeuvre | None = None) -> dict[str, str]:
    """Every check of the module docstring; returns the warnings ``{key: text}``.

    Raises
    ------
    ParameterError
        With the file, the key, the value and what is allowed.
    """
    where = _where(ap)
    try:
        man = manoeuvre if manoeuvre is not None else Manoeuvre.from_params(ap)
    except ParameterError as exc:
        raise ParameterError(f"{where}{exc}") from None
    warnings: dict[str, str] = {}
    geo = ap.geometry()
    delta0 = ap.initial_gimbal()
    h_nom = np.array([unit_inertias(ap.nominal_servo)["h"]] * ap.n_units)
    h = np.array([unit_inertias(p)["h"] for p in ap.servos])
    t_nom = np.cos(delta0)[:, None] * geo.transverse_nominal - np.sin(delta0)[:, None] * geo.spin_nominal
    if man.steered:
        m0 = singularity_measure_array(t_nom, h_nom)
        if m0 < ap.steering.singular_measure_min:
            raise ParameterError(f"{where}key 'array.initial_gimbal_deg' = "
                                 f"{[round(math.degrees(x), 6) for x in delta0]}: a singular configuration "
                                 f"(singularity measure {m0:.3g} < steering.singular_measure_min = "
                                 f"{ap.steering.singular_measure_min:g}): the array cannot give torque about "
                                 "every axis; allowed: initial angles with a measure above the minimum")
    j = ap.inertia()
    w0 = np.asarray(ap.spacecraft.initial_rate, float)
    w_peak = man.peak_rate
    need = 0.0
    if man.kind in ("slew", "scan") and w_peak > 0.0:
        e = man.axis
        need = float(np.linalg.norm(j @ e)) * w_peak
        env = momentum_envelope(e, geo.gimbal_nominal, h_nom)
        key = "manoeuvre.time" if man.kind == "slew" else "manoeuvre.rate"
        value = ap.manoeuvre.time if man.kind == "slew" else list(ap.manoeuvre.rate)
        if need > env:
            raise ParameterError(f"{where}key '{key}' = {value}: the {man.kind}'s peak body rate {w_peak:.4g} rad/s "
                                 f"needs {need:.4g} N·m·s of array momentum along its axis, beyond the array's "
                                 f"envelope there ({env:.4g} N·m·s); allowed: a slower {man.kind} (peak rate "
                                 f"<= {env / float(np.linalg.norm(j @ e)):.4g} rad/s)")
        if need > ENVELOPE_WARN * env:
            warnings[key] = (f"the {man.kind} needs {need:.4g} N·m·s, {100 * need / env:.0f} % of the array's "
                             f"envelope along its axis ({env:.4g} N·m·s): internal singularities lie in that range")
    if man.steered and np.any(w0 != 0.0):
        e0 = w0 / np.linalg.norm(w0)
        h0 = float(np.linalg.norm(j @ w0))
        env0 = momentum_envelope(e0, geo.gimbal_nominal, h_nom)
        if h0 > env0:
            raise ParameterError(f"{where}key 'spacecraft.initial_rate' = {list(w0)}: the body's momentum "
                                 f"{h0:.4g} N·m·s is beyond what the array can absorb along it ({env0:.4g} N·m·s)")
    w_max = float(np.linalg.norm(w0)) + w_peak
    for i, p in enumerate(ap.servos):
        name = f"unit {i + 1}"
        cap = servo_torque_capacity(p)
        gyro = h[i] * w_max
        if gyro > cap:
            if man.kind == "slew" and w_peak > 0.0:
                key, value = "manoeuvre.time", man.time
                spare = cap / h[i] - float(np.linalg.norm(w0))   # rad/s of peak slew rate the servo can take
                allowed = (f"a slew time >= {2.0 * abs(man.angle) / spare:.4g} s (peak rate 2·angle/time)"
                           if spare > 0.0 else "a slower initial rate")
            elif man.kind == "scan" and w_peak > 0.0:
                key, value, allowed = "manoeuvre.rate", list(ap.manoeuvre.rate), "a slower scan"
            else:
                key, value, allowed = "spacecraft.initial_rate", list(w0), "a slower initial rate"
            raise ParameterError(f"{where}key '{key}' = {value}: the body rate of up to {w_max:.4g} rad/s puts "
                                 f"h·ω = {gyro:.4g} N·m on {name}'s gimbal, more than its servo can hold "
                                 f"({cap:.4g} N·m: K_t·i_lim less friction); allowed: {allowed}")
        if gyro > CAPACITY_WARN * cap:
            warnings[f"unit{i + 1}.motor.current_limit"] = (
                f"the body rate of up to {w_max:.4g} rad/s puts {gyro:.4g} N·m on {name}'s gimbal, "
                f"{100 * gyro / cap:.0f} % of what it can hold ({cap:.4g} N·m)")
        w_top = servo_max_gimbal_rate(p)
        limit = math.radians(ap.steering.gimbal_rate_limit_deg_s)
        if man.steered and limit > w_top:
            raise ParameterError(f"{where}key 'steering.gimbal_rate_limit_deg_s' = "
                                 f"{ap.steering.gimbal_rate_limit_deg_s:g}: beyond {name}'s servo no-load speed "
                                 f"({math.degrees(w_top):.4g} deg/s, where the back-EMF reaches the inverter's "
                                 f"voltage limit); allowed: a limit <= {math.degrees(w_top):.4g} deg/s")
        if not man.steered:
            top = float(np.max(np.abs(man.table[:, i + 1])))
            if top > w_top:
                raise ParameterError(f"{where}key 'manoeuvre.table' = '{ap.manoeuvre.table}': column "
                                     f"gimbal_rate_cmd_{i + 1} reaches {top:.4g} rad/s, beyond {name}'s servo no-load "
                                     f"speed ({w_top:.4g} rad/s); allowed: |command| <= {w_top:.4g} rad/s")
        if not ap.ideal:
            try:
                check_step(p)
            except ParameterError as exc:
                raise ParameterError(f"{where}{name}'s servo (key 'servo.solver.substeps' or the unit's set): "
                                     f"{exc}") from None
            band = band_step_warnings(p, {"load_torque": gyro})
            if band and "servo.solver.substeps" not in warnings:
                warnings["servo.solver.substeps"] = (f"{name}'s servo at h·ω = {gyro:.3g} N·m: solver.substeps = "
                                                     f"{band['solver.substeps']}")
    if man.steered and man.peak_acceleration > 0.0:
        e = man.axis
        torque = float(np.linalg.norm(j @ e)) * man.peak_acceleration
        a = t_nom * h_nom[:, None]
        sigma_max = math.sqrt(float(np.max(np.linalg.eigvalsh(a.T @ a))))
        most = sigma_max * math.radians(ap.steering.gimbal_rate_limit_deg_s)
        if torque > most:
            warnings["steering.gimbal_rate_limit_deg_s"] = (
                f"the manoeuvre asks for up to {torque:.4g} N·m; at the rate limit the array gives at most about "
                f"{most:.4g} N·m in its best direction, so the rates will be limited")
    return warnings
