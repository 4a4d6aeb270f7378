"""The checks a run must pass before any work: feasibility, plant step, friction bands, duration and memory.

A run whose steady torque exceeds K_t·current_limit, or whose steady voltage
exceeds the inverter's linear range, cannot follow its command however the
loops are tuned; :func:`check_feasible` rejects it before any work starts,
naming the key to change (the steady demand is :mod:`sgcmg.analysis.steady`).
:func:`check_step` rejects a plant step too long for a linear mode,
:func:`band_step_warnings` warns where a friction band chatters, and
:func:`check_case_limits` adds a case's duration and the memory its saved
series need.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import ParameterError, Params
from ..sim.engine import schedule
from ..sim.layout import NS
from ..sim.scenarios import Scenario
from .steady import scenario_demand

__all__ = [
    "check_feasible", "check_step", "band_rates", "band_step_warnings", "check_case_limits",
    "SWEEP_MAX_DURATION", "MAX_SAVED_VALUES", "BAND_LIMIT",
]

#: Longest simulated duration of one sweep case, s (a guard against a typo such as 36000 for 3600).
SWEEP_MAX_DURATION = 3600.0
#: Most saved values (samples x signals) of one run kept in memory: 2e9 values = 16 GB of float64.
MAX_SAVED_VALUES = 2.0e9
_MIN_SAVED = 4  # saved samples a run needs for its metrics (at least 2 in the window after metrics_start)


def check_feasible(p: Params, scenario=None) -> dict:
    """Raise :class:`ParameterError` when the servo cannot hold its command in steady state.

    Checks the steady torque against K_t·``motor.current_limit`` and the
    steady dq voltage against the inverter's linear range (``motor.dc_bus_voltage``/√3).
    Returns the demand (see :func:`scenario_demand`) when it fits.  In torque mode
    (``setup.mode = 'torque'``) it checks the input table's i_q_cmd against the current limit instead.
    """
    d = p.derived()
    where = f"{p.source}: " if p.source and not p.source.startswith("preset") else ""
    if p.setup.mode == "torque":
        return _check_current_input(p, scenario, where)
    dem = scenario_demand(p, scenario)
    t_max = d.torque_constant * d.current_limit
    sp = p.scenario
    src = (f"the command of scenario.input_table '{sp.input_table}'" if sp.input_table
           else f"the command of scenario.table '{sp.table}'" if sp.name == "table"
           else f"scenario '{sp.name}', scenario.rate_deg_s = {math.degrees(sp.rate):g}")
    if sc_base := (sp.base_rate_table or (any(sp.base_rate) and "scenario.base_rate")):
        src += f", base motion {sc_base}"
    if p.setup.mode == "speed":
        _check_reachable_rate(p, dem, where)
    if not math.isfinite(dem["torque"]) or dem["torque"] > t_max:
        need = dem["torque"] / d.torque_constant / (d.current_limit / p.motor.current_limit)
        raise ParameterError(
            f"{where}key 'motor.current_limit' = {p.motor.current_limit:g}: cannot hold the steady load torque "
            f"{dem['torque']:.4g} N·m (at {math.degrees(dem['rate']):.4g} deg/s, t = {dem['time']:.4g} s); "
            f"K_t·current_limit = {t_max:.4g} N·m; allowed: a current limit >= {need:.4g} A "
            f"(or a smaller command or less friction); {src}")
    if not math.isfinite(dem["voltage"]) or dem["voltage"] > d.voltage_limit:
        raise ParameterError(
            f"{where}key 'motor.dc_bus_voltage' = {p.motor.dc_bus_voltage:g}: the steady voltage "
            f"{dem['voltage']:.4g} V at {math.degrees(dem['voltage_rate']):.4g} deg/s exceeds the inverter's "
            f"linear range {d.voltage_limit:.4g} V (V_dc/√3); allowed: a bus voltage >= "
            f"{dem['voltage'] * p.motor.dc_bus_voltage / d.voltage_limit:.4g} V (or a smaller command); {src}")
    return dem


def _check_current_input(p: Params, scenario, where: str) -> dict:
    """Torque mode: the input table's i_q_cmd must stay inside the current limit (else the loop clips it).

    Returns the demand of :func:`scenario_demand`'s form at the largest |i_q_cmd|: the flexspline
    carries at most N·K_t·|i_q_cmd| (the whole motor torque, as against a locked gimbal).
    """
    d = p.derived()
    sc = scenario if scenario is not None else Scenario.from_params(p.scenario, p.setup.mode)
    tab = sc.input_table
    i_cmd = np.abs(tab.columns["i_q_cmd"] + tab.columns.get("current_injection", 0.0))
    k = int(np.argmax(i_cmd))
    i_max = float(i_cmd[k])
    if i_max > d.current_limit:
        raise ParameterError(
            f"{where}{tab.path}: i_q_cmd reaches {i_max:.4g} A (t = {tab.t[k]:.4g} s), beyond the current limit "
            f"{d.current_limit:.4g} A (motor.current_limit), which would clip it; check the unit (A)")
    torque = d.torque_constant * i_max
    return {"torque": torque, "rate": 0.0, "time": float(tab.t[k]), "voltage": p.motor.resistance * i_max,
            "voltage_rate": 0.0, "load_torque": torque * d.ratio}


#: Gimbal rate (rad/s) beyond which a command is taken for a unit slip rather than a design question:
#: about 170 deg/s, several times what large CMGs are built for (docs/parameters.md §1e).
PLAUSIBLE_GIMBAL_RATE = 3.0


def _check_reachable_rate(p: Params, dem: dict, where: str) -> None:
    """A command beyond the motor's no-load speed and beyond any plausible gimbal rate is most likely a
    unit slip; say so, naming the command's key (not the bus voltage the user never touched).

    The no-load gimbal rate is V_lim/(p_n·ψ_f·N): the back-EMF alone takes the whole inverter voltage.
    """
    d = p.derived()
    w_max = d.voltage_limit / (p.motor.pole_pairs * p.motor.flux_linkage * d.ratio)
    w = abs(dem["voltage_rate"])
    if w <= w_max or w <= PLAUSIBLE_GIMBAL_RATE:
        return
    sp = p.scenario
    if sp.input_table:
        key, shown = "scenario.input_table", f"'{sp.input_table}' reaches {w:.4g} rad/s"
        hint = "its gimbal_rate_cmd column is in rad/s"
    elif sp.name == "table":
        key, shown = "scenario.table", f"'{sp.table}' reaches {w:.4g} rad/s"
        hint = "its gimbal_rate_cmd column is in rad/s"
    else:
        key, shown = "scenario.rate_deg_s", f"{math.degrees(sp.rate):g}"
        hint = f"the key is in deg/s ({math.degrees(sp.rate):g} deg/s = {sp.rate:.4g} rad/s)"
    raise ParameterError(
        f"{where}key '{key}' = {shown}: the gimbal cannot reach {math.degrees(w):.4g} deg/s, above the servo's "
        f"no-load rate {math.degrees(w_max):.4g} deg/s (motor.dc_bus_voltage {p.motor.dc_bus_voltage:g} V, "
        f"{p.motor.pole_pairs} pole pairs, ψ_f {p.motor.flux_linkage:g} Wb, ratio {d.ratio:g}); "
        f"check the unit: {hint}")


#: Largest h·|λ| of the explicit plant integrators on the linear modes checked by :func:`check_step`
#: (RK4's stability region reaches 2.79 on the real and 2.83 on the imaginary axis; Heun's 2.0 on the real one).
_STEP_LIMIT = {"rk4": 2.5, "rk2": 1.8}


def check_step(p: Params) -> None:
    """Raise :class:`ParameterError` when the plant step is too long for a linear mode of the plant.

    Three modes are checked, each linear (near rest) so an explicit integrator
    surely blows up past its stability limit: the electrical pole R_s/L (the
    stiffer of the d and q axes), the two-inertia resonance ω_r of the harmonic
    drive and the Dahl bristle mode sqrt(σ/J) of the bearing.
    Friction regularisation bands are nonlinear (they saturate) and are not checked.
    """
    d = p.derived()
    h = 1.0 / (p.control.current_loop_rate * p.solver.substeps)
    limit = _STEP_LIMIT[p.solver.method]
    lq = min(p.motor.inductance_d, p.motor.inductance_q)
    l_key = "motor.inductance_d" if p.motor.inductance_d <= p.motor.inductance_q else "motor.inductance_q"
    modes = [(l_key, lq, "the electrical pole R_s/L", p.motor.resistance / lq)]
    if p.harmonic and d.resonance_frequency is not None:
        modes.append(("harmonic_drive.stiffness", p.harmonic_drive.stiffness, "the harmonic-drive resonance",
                      2 * math.pi * d.resonance_frequency))
    if p.bearing.coulomb_torque > 0.0:
        # Near rest the Dahl state is a spring σ on the gimbal: dT/dt = σ·δ̇.
        j = d.load_inertia if p.harmonic else d.motor_side_inertia
        modes.append(("bearing.dahl_stiffness", p.bearing.dahl_stiffness, "the Dahl bristle mode sqrt(σ/J_gwz)",
                      math.sqrt(p.bearing.dahl_stiffness / j)))
    where = f"{p.source}: " if p.source and not p.source.startswith("preset") else ""
    for key, value, what, lam in modes:
        if h * lam <= limit:
            continue
        need = math.ceil(p.solver.substeps * h * lam / limit)
        detail = (f"the plant step {h:.3g} s is too long for {what} (rate {lam:.4g} 1/s, "
                  f"h·rate = {h * lam:.3g} > {limit:g} for solver.method = '{p.solver.method}')")
        if need <= 1000:
            raise ParameterError(f"{where}key 'solver.substeps' = {p.solver.substeps}: {detail}; "
                                 f"allowed: substeps >= {need}")
        raise ParameterError(f"{where}key '{key}' = {value:g}: {detail} even at the most solver.substeps (1000); "
                             f"allowed: a value that keeps the rate below "
                             f"{limit * 1000 / h / p.solver.substeps:.4g} 1/s")


#: Real-axis stability limits h·λ of the plant integrators (RK4 2.785, Heun 2).
BAND_LIMIT = {"rk4": 2.785, "rk2": 2.0}
#: Peak over steady flexspline torque assumed for the twist-rate band (measured 19 against 12.6 N·m
#: on the seed sine with a 0.01 rad/s base rate).
PEAK_OVER_STEADY = 1.5


def band_rates(p: Params, load_torque: float) -> dict[str, tuple[float, str]]:
    """Rates λ (1/s) of the friction regularisation bands, where each acts as a stiff damper.

    Inside ±band a regularised sign is linear, so the friction there is a damper of
    slope T/band on its inertia: motor band (T_fp + the larger of T_c, T_s)/band/J_m,
    bearing band K_c/band/J_gwz (the Coulomb term of the 'sum' reading), and the
    twist-rate band K_st·|Δθ|^α/band on the two-inertia mode, with Δθ = T/K1 at
    ``load_torque`` (N·m, flexspline) and the mode's inverse inertia 1/J_gwz + 1/(N²·J_m).
    Returns ``{solver key: (λ, what)}``.
    """
    d, sv, m, b = p.derived(), p.solver, p.motor, p.bearing
    j_load = d.load_inertia if p.harmonic else d.motor_side_inertia
    out = {}
    motor = m.coulomb_torque
    if p.harmonic:
        motor += max(p.harmonic_drive.coulomb_torque, p.harmonic_drive.stribeck_torque)
    if motor > 0.0:
        out["solver.motor_speed_band"] = (motor / sv.motor_speed_band / d.motor_side_inertia,
                                          "the motor-speed friction band")
    if b.friction_model == "sum" and b.coulomb_torque > 0.0:
        lam = b.coulomb_torque / sv.bearing_speed_band / j_load
        what = "the bearing-speed friction band"
        if not p.harmonic and "solver.motor_speed_band" in out:
            # A direct drive's motor and bearing bands damp the same shaft: their rates add.
            lam += out.pop("solver.motor_speed_band")[0]
            what = "the bearing- and motor-speed friction bands (one shaft)"
        out["solver.bearing_speed_band"] = (lam, what)
    hd = p.harmonic_drive
    if p.harmonic and hd.hysteresis_coeff > 0.0:
        twist = load_torque / hd.stiffness
        inv_j = 1.0 / d.load_inertia + 1.0 / (d.ratio**2 * d.motor_side_inertia)
        out["solver.twist_rate_band"] = (hd.hysteresis_coeff * twist**hd.hysteresis_exp / sv.twist_rate_band * inv_j,
                                         f"the twist-rate band at {load_torque:.3g} N·m through the flexspline")
    return out


def band_step_warnings(p: Params, demand: dict) -> dict[str, str]:
    """Warnings, keyed ``solver.substeps``, when a friction band is too stiff for the plant step.

    Past its stability limit the integrator overshoots inside the band; the sign function then
    saturates, so the run does not blow up but chatters there (with a 0.01 rad/s base rate the
    flexspline torque was 2 N·m off at one substep and converged at two).  The twist band is
    checked at :data:`PEAK_OVER_STEADY` times the steady load of ``demand``
    (:func:`scenario_demand`).
    """
    h = 1.0 / (p.control.current_loop_rate * p.solver.substeps)
    limit = BAND_LIMIT[p.solver.method]
    worst = None
    for key, (lam, what) in band_rates(p, PEAK_OVER_STEADY * demand.get("load_torque", 0.0)).items():
        if h * lam > limit and (worst is None or lam > worst[1]):
            worst = (key, lam, what)
    if worst is None:
        return {}
    key, lam, what = worst
    need = math.ceil(p.solver.substeps * h * lam / limit)
    return {"solver.substeps": (
        f"{p.solver.substeps}: {what} is a damper of rate {lam:.3g} 1/s, h·rate = {h * lam:.3g} > {limit:g} "
        f"for solver.method = '{p.solver.method}': the run stays bounded but chatters inside the band; "
        f"use solver.substeps >= {need} (or a wider {key})")}


def check_case_limits(p: Params, *, max_duration: float | None = SWEEP_MAX_DURATION,
                      n_signals: int = NS, scenario=None) -> dict:
    """All checks a case must pass before it is run (CLI ``run``/``validate`` and sweep cases).

    Parameters
    ----------
    p : Params
    max_duration : float or None
        Longest allowed ``scenario.duration``, s (None: no limit beyond the
        schema's); the sweep uses :data:`SWEEP_MAX_DURATION`.
    n_signals : int
        Signals kept per saved sample (for the memory estimate).
    scenario : Scenario, optional
        Already built from ``p.scenario`` (tables read once).

    Raises
    ------
    ParameterError
        Naming the key, its value and what is allowed.
    """
    dur = p.scenario.duration
    where = f"{p.source}: " if p.source and not p.source.startswith("preset") else ""
    if max_duration is not None and dur > max_duration:
        raise ParameterError(f"{where}key 'scenario.duration' = {dur:g}: longer than the {max_duration:g} s "
                             f"a sweep case may last; allowed: a number > 0 and <= {max_duration:g} [s]")
    try:
        sched = schedule(p, dur)
    except ParameterError as exc:
        raise ParameterError(f"{where}{exc}") from None
    n_saved = sched["n_ticks"] // sched["save_div"]
    if n_saved < _MIN_SAVED:
        need = _MIN_SAVED * sched["save_div"] * sched["dt"]
        need = math.ceil(need / (sched["unit"] * sched["dt"]) - 1e-9) * sched["unit"] * sched["dt"]
        raise ParameterError(f"{where}key 'scenario.duration' = {dur:g}: gives {n_saved} saved sample(s), too few "
                             f"for the metrics; allowed: a duration >= {need:g} s at solver.save_rate = "
                             f"{p.solver.save_rate:g} Hz")
    values = n_saved * n_signals
    if values > MAX_SAVED_VALUES:
        most = MAX_SAVED_VALUES / n_signals / p.solver.save_rate
        raise ParameterError(f"{where}key 'scenario.duration' = {dur:g}: {values:.3g} saved values at "
                             f"solver.save_rate = {p.solver.save_rate:g} Hz do not fit in memory; allowed: "
                             f"a duration <= {most:.4g} s at this save rate (or lower solver.save_rate)")
    check_step(p)
    return check_feasible(p, scenario)
