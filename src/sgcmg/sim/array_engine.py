"""Array file → packed arrays → array kernel → result: one path for every array run.

The units are packed by :func:`sgcmg.sim.pack.pack_params` (one row each, as a
single servo), the body, the flight software and the units' axes by
:func:`pack_array`; the kernel (:func:`sgcmg.sim.array_kernel.run_array`) runs
one chunk of speed periods per call, with the chunk's reference, gimbal table
and disturbance evaluated here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numba
import numpy as np

from .._jit import load_announced
from ..control.attitude import pd_gains, pid_gains
from ..control.steering import singularity_measure_array
from ..models.cmg_array import unit_momentum
from ..models.rotation import quat_conj_array, quat_mul_array, quat_rotate_inv_array, rotation_vector_array
from ..params import ParameterError
from ..params.array import ArrayParams, array_from_document, with_array_overrides
from .array_kernel import N_WORK, run_array
from .array_layout import AST, BODY, GEO, NA, NG, STATUS_BODY, BodyParams, UnitGeometry, column_names
from .array_result import ArraySimulationResult
from .engine import SimulationError
from .failure import stop_description
from .layout import CTRL, NS, PARAM, STATE, STATUS_NONFINITE, pack_named
from .manoeuvres import Manoeuvre
from .pack import initial_controller, initial_state, pack_params

__all__ = ["array_schedule", "pack_array", "unit_inertias", "simulate_array", "prepare_array_kernel",
           "fsw_references", "servo_stats", "ARRAY_COMPILE_NOTICE"]

ARRAY_COMPILE_NOTICE = ("compiling the array kernel (once per machine and sgcmg version: about half a minute on a "
                        "small machine) ...")


def array_schedule(ap: ArrayParams, duration: float | None = None) -> dict:
    """Schedule of an array run: ticks per speed period, the period, the flight-software and save dividers
    (in periods), the chunk unit and the periods of the run."""
    p = ap.servos[0]
    duration = ap.manoeuvre.duration if duration is None else duration
    speed_div = round(p.control.current_loop_rate / p.control.speed_loop_rate)
    period = speed_div / p.control.current_loop_rate
    fsw_div = round(p.control.speed_loop_rate / ap.attitude_control.sample_rate)
    save_div = round(p.control.speed_loop_rate / ap.manoeuvre.save_rate)
    unit = math.lcm(fsw_div, save_div)
    n_periods = int(math.floor(duration / period / unit + 1e-9)) * unit
    if n_periods == 0:
        raise ParameterError(f"key 'manoeuvre.duration' = {duration:g}: shorter than one flight-software and "
                             f"save period ({unit * period:g} s)")
    return {"speed_div": speed_div, "period": period, "fsw_div": fsw_div, "save_div": save_div, "unit": unit,
            "n_periods": n_periods, "duration": n_periods * period}


def unit_inertias(p) -> dict:
    """A unit's momentum and inertias from its servo set: h, J_s − J_t, J_t, J_g, J_m (kg·m², N·m·s) and the
    drive ratio (θ̇_m/δ̇ with a rigid drive)."""
    d = p.derived()
    return {"h": d.angular_momentum, "js_minus_jt": d.js_minus_jt, "j_t": d.transverse_inertia,
            "j_g": d.load_inertia, "j_m": d.motor_rotor_inertia, "ratio": d.ratio}


def _sym6(name: str, m) -> dict:
    """A symmetric 3×3 matrix as the six named fields ``name_xx, _yy, _zz, _xy, _xz, _yz`` of a layout."""
    m = np.asarray(m, float)
    return {f"{name}_xx": m[0, 0], f"{name}_yy": m[1, 1], f"{name}_zz": m[2, 2], f"{name}_xy": m[0, 1],
            f"{name}_xz": m[0, 2], f"{name}_yz": m[1, 2]}


def _vec3(name: str, v) -> dict:
    """A 3-vector as the three named fields ``name_x, _y, _z`` of a layout."""
    return {f"{name}_{a}": float(c) for a, c in zip("xyz", v)}


def pack_array(ap: ArrayParams) -> dict:
    """Every array the kernel reads, at t = 0: P, X, C (units), G, B, S, cmd; and the schedule's dividers."""
    n = ap.n_units
    geo = ap.geometry()
    delta0 = ap.initial_gimbal()
    sched = array_schedule(ap)
    P = np.empty((n, len(PARAM)))
    X = np.empty((n, len(STATE)))
    C = np.empty((n, len(CTRL)))
    G = np.empty((n, NG))
    nominal = unit_inertias(ap.nominal_servo)
    J = ap.inertia()
    m0 = J.copy()
    j_c = J.copy()
    for i, p in enumerate(ap.servos):
        P[i] = pack_params(p)
        # One saved servo row per speed period: the kernel writes it at the period's start.
        P[i, PARAM.save_div] = sched["speed_div"]
        inert = unit_inertias(p)
        x = initial_state(p)
        x[STATE.gimbal_angle] = delta0[i]
        x[STATE.motor_angle] = inert["ratio"] * delta0[i]
        X[i] = x
        C[i] = initial_controller(p, x)
        g, s0, t0 = geo.gimbal[i], geo.spin[i], geo.transverse[i]
        G[i] = pack_named(UnitGeometry, {
            **_vec3("s0", s0), **_vec3("t0", t0), **_vec3("g", g), **_vec3("ns0", geo.spin_nominal[i]),
            **_vec3("nt0", geo.transverse_nominal[i]), **_vec3("ng", geo.gimbal_nominal[i]),
            "h": inert["h"], "h_nom": nominal["h"], "js_minus_jt": inert["js_minus_jt"], "j_t": inert["j_t"],
            "j_g": inert["j_g"], "j_m": inert["j_m"], "ratio": inert["ratio"]}, "pack_array")
        gg = np.outer(g, g)
        m0 += inert["j_t"] * (np.eye(3) - gg) + (inert["j_g"] + inert["j_m"]) * gg
        # The controller's inertia: the bus with every unit at its initial angle, nominal axes and values.
        gn = geo.gimbal_nominal[i]
        sn = math.cos(delta0[i]) * geo.spin_nominal[i] + math.sin(delta0[i]) * geo.transverse_nominal[i]
        j_c += (nominal["j_t"] * (np.eye(3) - np.outer(gn, gn)) + nominal["js_minus_jt"] * np.outer(sn, sn)
                + (nominal["j_g"] + nominal["j_m"]) * np.outer(gn, gn))
    ac, st = ap.attitude_control, ap.steering
    pid = ac.law == "pid"
    if pid:
        k_p, k_d, k_i = pid_gains(j_c, ac.bandwidth, ac.damping, ac.integral_bandwidth)
    else:
        k_p, k_d = pd_gains(j_c, ac.bandwidth, ac.damping)
        k_i = np.zeros((3, 3))
    h_ref = float(np.mean(G[:, GEO.h_nom]))
    B = pack_named(BodyParams, {
        **_sym6("m0", m0), **_sym6("jb", J), **_sym6("jc", j_c), **_sym6("kp", k_p), **_sym6("kd", k_d),
        **_sym6("ki", k_i), "integral": 1.0 if pid else 0.0, "integral_limit": ac.integral_torque_limit,
        "lambda0": st.lambda0, "mu": st.mu, "h_ref": h_ref, "rate_limit": math.radians(st.gimbal_rate_limit_deg_s),
        "measure_min": st.singular_measure_min, "steered": 1.0 if ap.steered else 0.0,
        "ideal": 1.0 if ap.ideal else 0.0, "fsw_div": float(sched["fsw_div"]), "save_div": float(sched["save_div"]),
        "period": sched["period"]}, "pack_array")
    # The body's total momentum J·ω + Σ H_i at t = 0 (gimbals at rest).
    w0 = np.asarray(ap.spacecraft.initial_rate, float)
    h_total = J @ w0
    for i in range(n):
        gi = G[i]
        s = math.cos(delta0[i]) * gi[GEO.s0_x:GEO.s0_z + 1] + math.sin(delta0[i]) * gi[GEO.t0_x:GEO.t0_z + 1]
        h_total = h_total + np.asarray(unit_momentum(tuple(w0), tuple(s), tuple(gi[GEO.g_x:GEO.g_z + 1]), gi[GEO.h],
                                                     gi[GEO.js_minus_jt], gi[GEO.j_t], gi[GEO.j_g] + gi[GEO.j_m], 0.0))
    q0 = np.asarray(ap.spacecraft.initial_attitude, float)
    q0 = q0 / np.linalg.norm(q0)
    S = np.zeros(NA)
    S[AST.q0:AST.q3 + 1] = q0
    S[AST.h_x:AST.h_z + 1] = h_total
    tn = np.cos(delta0)[:, None] * geo.transverse_nominal - np.sin(delta0)[:, None] * geo.spin_nominal
    S[AST.measure] = singularity_measure_array(tn, G[:, GEO.h_nom], h_ref)
    S[AST.measure_min_seen] = math.inf
    return {"P": P, "X": X, "C": C, "G": G, "B": B, "S": S, "cmd": np.zeros(n), "schedule": sched}


def _inputs(man: Manoeuvre, sched: dict, p0: int, n: int, n_units: int):
    T = sched["period"]
    t_f = (p0 + np.arange(0, n, sched["fsw_div"])) * T
    if man.steered:
        ref = man.reference_rows(t_f)
        table = np.zeros((0, n_units))
    else:
        ref = np.zeros((0, 10))
        table = man.gimbal_commands(t_f)
    dist = man.disturbance((p0 + np.arange(n + 1)) * T)
    return ref, table, dist


def _scratch(n_units: int) -> tuple:
    """The kernel's scratch arrays: the units' saved signals, work columns, Jacobian, rates; and its status."""
    return (np.zeros((n_units, NS)), np.zeros((n_units, N_WORK)), np.zeros((n_units, 3)), np.zeros(n_units),
            np.zeros(3, dtype=np.int64))


def prepare_array_kernel(say: Callable[[str], None] | None = None, after_s: float = 1.0) -> float:
    """Load the compiled array kernel, compiling it first where no cache has it; seconds it took.

    ``say`` receives :data:`ARRAY_COMPILE_NOTICE` before a compile (the cache index shows whether one is
    needed; where it cannot tell, once loading has taken ``after_s`` seconds), and a line with the time once
    the kernel is ready.
    """
    if numba.config.DISABLE_JIT or run_array.signatures:
        return 0.0
    ap = array_from_document({"array": {}, "manoeuvre": {"duration": 0.2, "save_rate": 20.0}})
    packed = pack_array(ap)
    sched = packed["schedule"]
    n = sched["unit"]
    ref, table, dist = _inputs(Manoeuvre.from_params(ap), sched, 0, n, ap.n_units)
    rows = np.empty((n // sched["save_div"], len(column_names(ap.n_units))))
    args = (*(packed[k] for k in ("P", "X", "C", "G", "B", "S", "cmd")), ref, table, dist, n, rows,
            *_scratch(ap.n_units))
    return load_announced(run_array, args, say, ARRAY_COMPILE_NOTICE, "array kernel", after_s)


def _run(ap, man, packed, sched, chunk_seconds, bar):
    P, X, C, G, B, S, cmd = (packed[k] for k in ("P", "X", "C", "G", "B", "S", "cmd"))
    n_units = ap.n_units
    n_total = sched["n_periods"]
    unit = sched["unit"]
    chunk = max(1, round(chunk_seconds / sched["period"] / unit)) * unit
    out = np.empty((n_total // sched["save_div"], len(column_names(n_units))))
    sig, work, a_buf, rates, status = _scratch(n_units)
    n_saved = 0
    t_wall = time.perf_counter()
    for p0 in range(0, n_total, chunk):
        n = min(chunk, n_total - p0)
        ref, table, dist = _inputs(man, sched, p0, n, n_units)
        rows = out[n_saved:n_saved + n // sched["save_div"]]
        n_saved += run_array(P, X, C, G, B, S, cmd, ref, table, dist, n, rows, sig, work, a_buf, rates, status)
        if bar is not None:
            bar.update(n * sched["period"])
        if status[0] != 0:
            break
    return out[:n_saved], status, time.perf_counter() - t_wall


def _integral_torque(B: np.ndarray, S: np.ndarray) -> list[float]:
    """The PID law's integral torque K_i·z at the end of the run, N·m, {b} (zeros for the PD law)."""
    k_i = np.array([[B[BODY.ki_xx], B[BODY.ki_xy], B[BODY.ki_xz]], [B[BODY.ki_xy], B[BODY.ki_yy], B[BODY.ki_yz]],
                    [B[BODY.ki_xz], B[BODY.ki_yz], B[BODY.ki_zz]]])
    return (k_i @ S[AST.z_x:AST.z_z + 1]).tolist()


def servo_stats(c, p, sched) -> dict:
    """A unit's servo statistics from its controller row c (saturation and stick time, s; counts), as a
    single run reports them."""
    ts = sched["period"]
    dt = 1.0 / p.control.current_loop_rate
    return {"voltage_saturation_time": float(c[CTRL.volt_sat_ticks] * dt),
            "current_limit_time": float(c[CTRL.cur_sat_samples] * ts),
            "integrator_clamp_time": float(c[CTRL.int_clamp_samples] * ts),
            "stick_events": int(c[CTRL.stick_events]), "stick_time": float(c[CTRL.stick_samples] * ts)}


def _failure(ap, status, X, sched) -> str:
    code, tick, unit = (int(v) for v in status)
    t = tick / ap.servos[0].control.current_loop_rate
    if code == STATUS_BODY:
        return (f"array run stopped at t = {t:.4f} s: the body's momentum or attitude became non-finite; likely "
                f"cause: gimbal-rate commands the steering cannot bound (steering.lambda0 = 0 at a singularity) "
                f"or a diverged servo")
    p = ap.servos[unit]
    # A unit's non-finite state is found at the end of a speed period; the kernel leaves the one at its start.
    t_state = (tick - sched["speed_div"] if code == STATUS_NONFINITE else tick) / p.control.current_loop_rate
    return (f"array run stopped at t = {t:.4f} s: unit {unit + 1}'s servo: "
            f"{stop_description(p, code, X[unit], t_state)}")


def fsw_references(man: Manoeuvre, t: np.ndarray, signals: dict) -> None:
    """Add the reference, the attitude error (rotation vector, rad) and the rate error (rad/s) of a steered
    run to ``signals``."""
    q_r, w_r, _ = man.reference(t)
    q = np.stack([signals[f"q_{i}"] for i in range(4)], axis=1)
    q_e = quat_mul_array(quat_conj_array(q_r), q)
    err = rotation_vector_array(q_e)
    w_rb = quat_rotate_inv_array(q_e, w_r)
    w = np.stack([signals[f"body_rate_{c}"] for c in "xyz"], axis=1)
    for i in range(4):
        signals[f"q_ref_{i}"] = q_r[:, i]
    for j, c in enumerate("xyz"):
        signals[f"body_rate_ref_{c}"] = w_rb[:, j]
        signals[f"attitude_error_{c}"] = err[:, j]
        signals[f"rate_error_{c}"] = w[:, j] - w_rb[:, j]


def simulate_array(ap: ArrayParams, duration: float | None = None, *, chunk_seconds: float = 1.0,
                   progress: bool = False, check: bool = True) -> ArraySimulationResult:
    """Simulate the units of ``ap`` and the spacecraft together.

    Parameters
    ----------
    ap : ArrayParams
        The array file (:func:`sgcmg.params.array.load_array`).
    duration : float, optional
        Simulated time, s (default ``manoeuvre.duration``).
    chunk_seconds : float
        Simulated time per kernel call (memory for the chunk's inputs grows with it).
    progress : bool
        Show a progress bar.
    check : bool
        Raise :class:`~sgcmg.sim.engine.SimulationError` when the run stops early (else return it with
        ``success = False``).
    """
    if duration is not None and duration != ap.manoeuvre.duration:
        ap = with_array_overrides(ap, {"manoeuvre.duration": float(duration)})
    man = Manoeuvre.from_params(ap)
    packed = pack_array(ap)
    sched = packed["schedule"]
    bar = None
    if progress:
        prepare_array_kernel()
        # Deferred: tqdm is needed only for a progress bar.
        from tqdm import tqdm

        bar = tqdm(total=sched["duration"], unit="sim-s", desc="simulating", leave=False,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")
    try:
        rows, status, wall = _run(ap, man, packed, sched, chunk_seconds, bar)
    finally:
        if bar is not None:
            bar.close()
    names = column_names(ap.n_units)
    signals = {name: rows[:, j].copy() for j, name in enumerate(names)}
    t = signals["t"]
    if man.steered and t.size:
        fsw_references(man, t, signals)
    S = packed["S"]
    fsw_rate = ap.attitude_control.sample_rate
    stats = {"wall_time": wall, "periods": int(S[AST.period_index]),
             "ticks": int(S[AST.period_index]) * sched["speed_div"],
             "simulated_time": float(S[AST.period_index]) * sched["period"],
             "rate_limited_time": float(S[AST.limited_samples] / fsw_rate),
             "near_singular_time": float(S[AST.low_samples] / fsw_rate),
             "singularity_measure_min": (float(S[AST.measure_min_seen]) if math.isfinite(S[AST.measure_min_seen])
                                         else None),
             "integral_held_time": float(S[AST.integral_held_samples] / fsw_rate),
             "integral_torque": _integral_torque(packed["B"], S),
             "units": ([servo_stats(packed["C"][i], p, sched) for i, p in enumerate(ap.servos)]
                       if not ap.ideal else None)}
    warnings = []
    if stats["near_singular_time"] > 0.0:
        warnings.append(f"the steering spent {stats['near_singular_time']:.3g} s with the singularity measure below "
                        f"steering.singular_measure_min = {ap.steering.singular_measure_min:g} (smallest "
                        f"{stats['singularity_measure_min']:.3g}); the singularity-robust inverse kept the gimbal "
                        "rates bounded at the cost of torque error there")
    if stats["rate_limited_time"] > 0.0:
        warnings.append(f"the gimbal-rate commands were scaled to steering.gimbal_rate_limit_deg_s = "
                        f"{ap.steering.gimbal_rate_limit_deg_s:g} for {stats['rate_limited_time']:.3g} s")
    if stats["units"]:
        for i, u in enumerate(stats["units"]):
            if u["current_limit_time"] > 0.0:
                warnings.append(f"unit {i + 1}'s servo held its current limit for {u['current_limit_time']:.3g} s: "
                                "the gimbal could not follow its command there")
    success = status[0] == 0
    message = f"ran {sched['duration']:g} s" if success else _failure(ap, status, packed["X"], sched)
    result = ArraySimulationResult(t, signals, ap, success, message, stats, warnings)
    if check and not success:
        raise SimulationError(message)
    return result
