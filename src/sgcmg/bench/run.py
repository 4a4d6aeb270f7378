"""``sgcmg bench``: the performance benchmark (one JSON object on stdout, progress on stderr).

Every figure is ``{"median", "min", "max", "n", "unit"}`` over ``n``
repetitions (plus a ``detail`` dict saying what exactly was run), so a
noisy machine shows up as a wide min–max range instead of a wrong number.
What each figure measures is written down in ``benchmarks/README.md``.
No timing is asserted anywhere in the test suite; this command is the only
place where speed is measured.
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np
import scipy

from .._jit import target_info
from .._version import __version__
from ..api import simulate, simulate_batch
from ..params import preset, with_overrides
from ..studies.sweep.worker import run_batch
from .array import bench_array
from .baseline_numba import simulate_numba_baseline
from .baseline_python import simulate_baseline
from .fmu import bench_fmu
from .identify import bench_identify

__all__ = ["run_bench", "machine_info", "TARGETS"]

#: The performance targets on a 2-core machine: (comparison, value).  single_rtf 1000 is the goal,
#: 500 the floor on a 2 GHz AVX-512 Xeon; the batch figure is on both cores.
TARGETS = {
    "single_rtf": (">=", 1000.0),
    "single_rtf_floor": (">=", 500.0),
    "numba_baseline_ratio": (">=", 2.0),
    "batch_case_steps_per_s_all_cores": (">=", 1.5e7),
    "baseline_ratio": (">=", 300.0),
    "cold_start_s": ("<=", 2.0),
    "first_compile_s": ("<=", 45.0),
    "peak_memory_mb": ("<=", 300.0),
    "accuracy_max_rel": ("<=", 1e-5),
    "array_rtf": (">=", 100.0),
    "identify_fit_s": ("<=", 60.0),
    "fmu_step_ratio": ("<=", 2.0),
    "fmu_fmpy_speedup": (">=", 3.0),
}

#: Compile targets compared side by side (``bench_targets``): label -> environment of the subprocess.
#: The default is sgcmg's own choice (sgcmg._jit.TARGET); "host" is LLVM's choice for this CPU.
COMPARED_TARGETS = {
    "sgcmg default": {},
    "host": {"NUMBA_CPU_NAME": "host"},
    "x86-64-v2": {"NUMBA_CPU_NAME": "x86-64-v2", "NUMBA_CPU_FEATURES": ""},
    "generic": {"NUMBA_CPU_NAME": "generic"},
    "skylake-avx512": {"NUMBA_CPU_NAME": "skylake-avx512", "NUMBA_CPU_FEATURES": ""},
}

#: Settings of the full and the quick benchmark.
SETTINGS = {
    "full": {"single_reps": 7, "single_processes": 3, "batch_cases": 256, "batch_duration": 1.0, "batch_reps": 5,
             "cold_reps": 5, "compile_reps": 2, "memory_duration": 3600.0, "baseline_window": 0.2,
             "baseline_reps": 3, "sweep_cases": 32, "sweep_reps": 3, "numba_reps": 5,
             "targets": list(COMPARED_TARGETS), "target_reps": 5, "array_duration": 30.0, "array_reps": 5,
             "identify_duration": 20.0, "identify_reps": 2, "identify_baseline_window": 0.1,
             "identify_gram_samples": 32000},
    "quick": {"single_reps": 3, "single_processes": 2, "batch_cases": 256, "batch_duration": 0.25, "batch_reps": 2,
              "cold_reps": 2, "compile_reps": 1, "memory_duration": 360.0, "baseline_window": 0.05,
              "baseline_reps": 1, "sweep_cases": 8, "sweep_reps": 1, "numba_reps": 3,
              "targets": ["sgcmg default", "host"], "target_reps": 3, "array_duration": 10.0, "array_reps": 2,
              "identify_duration": 5.0, "identify_reps": 1, "identify_baseline_window": 0.02,
              "identify_gram_samples": 8000},
}

#: Metrics that are inputs or bookkeeping, not results of the run, left out of ``accuracy``.
_NOT_COMPARED = {"metrics_start", "split_frequency", "predicted_resonance_frequency", "sample_rate",
                 "gain_margin_db", "phase_margin_deg", "ticks", "plant_steps", "wall_time"}

#: The benchmark case: the seed's geared servo on the sine command with a 5 Hz speed loop.  The
#: timing does not depend on the bandwidth; at the preset's 36.7 Hz the accuracy figure would measure
#: encoder-count flips (2.5e-4) rather than the integrator (7.5e-6).
BENCH_PRESET = "seed-harmonic"
BENCH_SCENARIO = {"scenario.name": "sine", "scenario.duration": 20.0, "control.speed_bandwidth": 5.0}


def _log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def figure(values, unit: str, **detail) -> dict:
    """``{median, min, max, n, unit}`` of repeated measurements (and ``detail`` when given)."""
    vals = [float(v) for v in values]
    out = {"median": statistics.median(vals), "min": min(vals), "max": max(vals), "n": len(vals), "unit": unit}
    if detail:
        out["detail"] = detail
    return out


# --- the machine ------------------------------------------------------------------

def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_mhz() -> float | None:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("cpu mhz"):
                    return float(line.split(":", 1)[1])
    except (OSError, ValueError):
        pass
    return None


def machine_info() -> dict:
    """CPU, cores, load, the compile target and the versions of everything that sets the speed."""
    import llvmlite  # the version only (numba depends on it)

    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "cpu": _cpu_model(), "cpu_mhz": _cpu_mhz(), "cores": os.cpu_count(), "usable_cores": usable,
        "compile_target": target_info(), "load_average": load, "python": platform.python_version(),
        "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
        "llvmlite": llvmlite.__version__, "sgcmg": __version__, "os": platform.platform(),
    }


def _bench_params(**overrides):
    return with_overrides(preset(BENCH_PRESET), {**BENCH_SCENARIO, **overrides})


def _subprocess(code: str, env: dict | None = None) -> tuple[dict, float]:
    """Run ``python -c code`` in a fresh interpreter; its last stdout line is JSON.  (result, wall s)."""
    full_env = dict(os.environ)
    if env:
        full_env.update(env)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full_env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1]), wall


_COLD_CODE = """
import json, time
t0 = time.perf_counter()
import sgcmg
t1 = time.perf_counter()
r = sgcmg.simulate("seed-harmonic", 1.0)
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "run_s": t2 - t1, "total_s": t2 - t0}))
"""

_MEMORY_CODE = """
import json, resource, sys, time


def peak_kb():
    # VmHWM: the peak resident set of this process image.  ru_maxrss would also count the parent's
    # memory at the fork that started this process (Linux carries it over across exec).
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


import sgcmg
d = float(sys.argv[1]) if len(sys.argv) > 1 else {duration!r}
p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"),
                         {{"scenario.name": "sine", "solver.save_rate": 100.0}})
r0 = peak_kb()
sgcmg.simulate(p, 1.0)
r1 = peak_kb()
t = time.perf_counter()
r = sgcmg.simulate(p, d)
wall = time.perf_counter() - t
r2 = peak_kb()
print(json.dumps({{"import_kb": r0, "warm_kb": r1, "peak_kb": r2, "samples": int(r.t.size),
                   "signals": len(r.signals), "wall_s": wall}}))
"""


def _compare_metrics(m: dict, ref: dict) -> tuple[dict, list]:
    """Relative difference per metric, and the metrics left out of the max as near zero.

    When the reference mean rate error is below 1e-3 of the reference
    ``rate_error_rms`` (a well-tracked constant command), ``rate_error_mean``
    and ``rate_error_mean_rel`` are listed but not counted: their relative
    difference then measures rounding, not accuracy.
    """
    rel, near_zero = {}, []
    floor = 1e-3 * abs(ref.get("rate_error_rms") or 0.0)
    for key, ref_v in ref.items():
        v = m.get(key)
        if key in _NOT_COMPARED or isinstance(v, bool) or not isinstance(v, (int, float)) \
                or not isinstance(ref_v, (int, float)) or isinstance(ref_v, bool):
            continue
        if ref_v == 0:
            rel[key] = 0.0 if v == 0 else math.inf
        else:
            rel[key] = abs(v - ref_v) / abs(ref_v)
    mean = ref.get("rate_error_mean")
    if isinstance(mean, float) and abs(mean) < floor:
        near_zero = [k for k in ("rate_error_mean", "rate_error_mean_rel") if k in rel]
    return rel, near_zero


# --- the figures ------------------------------------------------------------------

_SINGLE_CODE = """
import json, time
import sgcmg
from sgcmg.bench.run import _bench_params
p = _bench_params()
sgcmg.simulate(p, 0.1)
sgcmg.simulate(p)
walls, kernel = [], []
for _ in range({reps}):
    t0 = time.perf_counter()
    r = sgcmg.simulate(p)
    walls.append(time.perf_counter() - t0)
    kernel.append(r.stats["wall_time"])
print(json.dumps({{"walls": walls, "kernel": kernel, "ticks": r.stats["ticks"]}}))
"""


def bench_single(s: dict) -> dict:
    """single_rtf and single_ns_per_tick: one 20 s seed sine run, warm, repeated in several processes.

    The same build runs 10-40 % apart from one process to the next on a shared virtual
    machine, so the repetitions are spread over ``single_processes`` fresh processes (the
    first is this one) and the figure is the median of all of them.
    """
    p = _bench_params()
    simulate(p, 0.1)              # compile or load from the cache
    simulate(p, p.scenario.duration)  # warm caches and pages
    walls, kernel_walls, ticks = [], [], 0
    for _ in range(s["single_reps"]):
        t0 = time.perf_counter()
        r = simulate(p)
        walls.append(time.perf_counter() - t0)
        kernel_walls.append(r.stats["wall_time"])
        ticks = r.stats["ticks"]
    per_process = [statistics.median(walls)]
    for _ in range(s["single_processes"] - 1):
        r, _ = _subprocess(_SINGLE_CODE.format(reps=s["single_reps"]))
        walls += r["walls"]
        kernel_walls += r["kernel"]
        per_process.append(statistics.median(r["walls"]))
    d = p.scenario.duration
    detail = {"preset": BENCH_PRESET, "scenario": "sine", "duration_s": d, "ticks": ticks,
              "save_rate_hz": p.solver.save_rate, "method": p.solver.method, "substeps": p.solver.substeps,
              "processes": s["single_processes"], "reps_per_process": s["single_reps"],
              "rtf_median_per_process": [d / w for w in per_process],
              "timed": "whole simulate() call (packing, command tables, kernel, result arrays)",
              "kernel_loop_rtf_median": d / statistics.median(kernel_walls)}
    return {"single_rtf": figure([d / w for w in walls], "sim_s/wall_s", **detail),
            "single_ns_per_tick": figure([w / ticks * 1e9 for w in walls], "ns/tick",
                                         kernel_loop_median=statistics.median(kernel_walls) / ticks * 1e9)}


def bench_batch(s: dict) -> dict:
    """batch_case_steps_per_s on 1 thread and on all cores."""
    base = with_overrides(preset(BENCH_PRESET), {"scenario.name": "constant"})
    n = s["batch_cases"]
    ratios = np.linspace(100.0, 140.0, n)
    params = [with_overrides(base, {"harmonic_drive.ratio": float(r)}) for r in ratios]
    cores = os.cpu_count() or 1
    simulate_batch(params[:2], 0.05, signals=["gimbal_rate"], threads=1)
    out = {}
    for label, threads in (("1_thread", 1), ("all_cores", cores)):
        rates, kernel_rates = [], []
        for _ in range(s["batch_reps"]):
            t0 = time.perf_counter()
            res = simulate_batch(params, s["batch_duration"], signals=["gimbal_rate"], threads=threads)
            wall = time.perf_counter() - t0
            steps = sum(r.stats["plant_steps"] for r in res)
            rates.append(steps / wall)
            kernel_rates.append(steps / sum(r.stats["wall_time"] for r in res))
            if not all(r.success for r in res):
                raise RuntimeError("a benchmark batch case diverged")
        out[f"batch_case_steps_per_s_{label}"] = figure(
            rates, "plant_steps/s", cases=n, duration_s=s["batch_duration"], threads=threads,
            scenario="constant, harmonic_drive.ratio 100..140", signals=["gimbal_rate"],
            kernel_loop_median=statistics.median(kernel_rates))
    return out


def bench_cold(s: dict) -> dict:
    """cold_start_s (warm numba cache, fresh process) and first_compile_s (empty cache)."""
    _subprocess(_COLD_CODE)             # make sure the cache is filled
    runs = [_subprocess(_COLD_CODE) for _ in range(s["cold_reps"])]
    out = {"cold_start_s": figure(
        [w for _, w in runs], "s",
        timed="whole subprocess: interpreter start, import sgcmg, kernel from cache, 1 s seed run",
        import_s_median=statistics.median(r["import_s"] for r, _ in runs),
        run_s_median=statistics.median(r["run_s"] for r, _ in runs))}
    walls = []
    for _ in range(s["compile_reps"]):
        with tempfile.TemporaryDirectory(prefix="sgcmg-bench-numba-") as tmp:
            _, w = _subprocess(_COLD_CODE, env={"NUMBA_CACHE_DIR": tmp})
            walls.append(w)
    out["first_compile_s"] = figure(walls, "s", timed="as cold_start_s with an empty NUMBA_CACHE_DIR")
    return out


def bench_memory(s: dict) -> dict:
    """peak_memory_mb: long run saving at 100 Hz, peak RSS of a subprocess."""
    d = s["memory_duration"]
    _subprocess(_MEMORY_CODE.format(duration=1.0))   # the kernel in the cache (no compiler in the measured process)
    r, _ = _subprocess(_MEMORY_CODE.format(duration=d))
    kb = 1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0
    return {"peak_memory_mb": figure(
        [r["peak_kb"] / kb], "MB", duration_s=d, save_rate_hz=100.0, samples=r["samples"],
        signals=r["signals"], after_import_mb=r["import_kb"] / kb, after_1s_run_mb=r["warm_kb"] / kb,
        run_wall_s=r["wall_s"], measured="VmHWM (peak resident set) of a fresh process")}


def bench_baseline(s: dict, single: dict) -> dict:
    """baseline_ratio: plain-Python solve_ivp implementation vs the kernel, per simulated second."""
    p = _bench_params()
    w = s["baseline_window"]
    per_s, nfev = [], 0
    for _ in range(s["baseline_reps"]):
        b = simulate_baseline(p, w)
        per_s.append(b["wall_time"] / b["duration"])
        nfev = b["nfev"] / b["ticks"]
    kernel_per_s = 1.0 / single["single_rtf"]["median"]
    return {"baseline_ratio": figure(
        [x / kernel_per_s for x in per_s], "x",
        baseline_window_s=w, baseline_wall_per_sim_s_median=statistics.median(per_s),
        baseline_rtf_median=1.0 / statistics.median(per_s), baseline_rhs_evals_per_tick=nfev,
        kernel_wall_per_sim_s=kernel_per_s,
        baseline="sgcmg.bench.baseline_python: solve_ivp RK45 rtol 1e-6 per current-loop tick, Python controllers",
        ratio="(baseline wall per sim s, first window of the sine case) / (median single_rtf run's)")}


def bench_accuracy(s: dict) -> dict:
    """accuracy: the benchmark case's metrics against a run at a quarter of the plant step."""
    p = _bench_params()
    m = simulate(p).metrics(linear=False)
    ref = simulate(with_overrides(p, {"solver.substeps": 4 * p.solver.substeps})).metrics(linear=False)
    rel, near_zero = _compare_metrics(m, ref)
    counted = {k: v for k, v in rel.items() if k not in near_zero}
    worst = max(counted, key=counted.get) if counted else None
    return {"accuracy": {"per_metric_rel": rel, "max": counted[worst] if worst else 0.0, "worst_metric": worst,
                         "near_zero_not_counted": near_zero,
                         "unit": "relative difference", "reference": "solver.substeps x4 (quarter plant step)",
                         "case": f"{BENCH_PRESET} sine {p.scenario.duration:g} s"}}


def bench_sweep(s: dict) -> dict:
    """sweep_cases_per_s: the sweep engine's worker function on cases varying harmonic_drive.ratio."""
    n = s["sweep_cases"]
    cases = [(i, {"harmonic_drive.ratio": float(r)}) for i, r in enumerate(np.linspace(80.0, 160.0, n))]
    scen = {"name": "constant", "duration": 10.0}
    run_batch(BENCH_PRESET, {"name": "constant", "duration": 0.1}, cases[:1])
    rates = []
    for _ in range(s["sweep_reps"]):
        t0 = time.perf_counter()
        rows = run_batch(BENCH_PRESET, scen, cases)
        rates.append(n / (time.perf_counter() - t0))
        failed = [r for r in rows if r["status"] != "ok"]
        if failed:
            raise RuntimeError(f"sweep benchmark case failed: {failed[0]['error']}")
    return {"sweep_cases_per_s": figure(rates, "cases/s", cases=n, scenario=scen,
                                        varied="harmonic_drive.ratio 80..160",
                                        timed="sgcmg.studies.sweep.worker.run_batch "
                                              "(params, kernel on all cores, metrics)")}


def bench_numba_baseline(s: dict) -> dict:
    """numba_baseline_ratio: an independent numba implementation of the same model (written the usual way,
    :mod:`sgcmg.bench.baseline_numba`) against the kernel, on the benchmark case, alternated in one process."""
    p = _bench_params()
    simulate_numba_baseline(p, 0.1)     # compile or load
    simulate(p, 0.1)
    base, kern = [], []
    for _ in range(s["numba_reps"]):
        base.append(simulate_numba_baseline(p)["wall_time"])
        t0 = time.perf_counter()
        simulate(p)
        kern.append(time.perf_counter() - t0)
    d = p.scenario.duration
    ratios = [b / k for b, k in zip(base, kern)]
    return {"numba_baseline_ratio": figure(
        ratios, "x", baseline="sgcmg.bench.baseline_numba (arrays, allocating RK4, one @njit loop)",
        baseline_rtf_median=d / statistics.median(base), kernel_rtf_median=d / statistics.median(kern),
        timed="jitted loop of the baseline against the whole sgcmg.simulate() call, alternated")}


_TARGET_CODE = """
import json, time, statistics
import sgcmg
from sgcmg._jit import target_info
from sgcmg.bench.run import _bench_params
p = _bench_params()
t0 = time.perf_counter()
sgcmg.simulate(p, 0.1)
compile_s = time.perf_counter() - t0
sgcmg.simulate(p)
walls = []
for _ in range({reps}):
    t0 = time.perf_counter()
    r = sgcmg.simulate(p)
    walls.append(time.perf_counter() - t0)
print(json.dumps({{"walls": walls, "ticks": r.stats["ticks"], "compile_s": compile_s, "target": target_info()}}))
"""


def bench_targets(s: dict) -> dict:
    """single_ns_per_tick of the same build for each compile target, side by side (fresh caches, fresh
    processes): sgcmg's choice against LLVM's host CPU and the older x86 levels."""
    import llvmlite.binding as ll  # only for the host's feature list

    avx512 = ll.get_host_cpu_features().get("avx512f", False)
    out = {}
    for label in s["targets"]:
        env = COMPARED_TARGETS[label]
        if env.get("NUMBA_CPU_NAME") == "skylake-avx512" and not avx512:
            out[label] = {"skipped": "this CPU has no AVX-512"}
            continue
        with tempfile.TemporaryDirectory(prefix="sgcmg-bench-target-") as tmp:
            r, _ = _subprocess(_TARGET_CODE.format(reps=s["target_reps"]), env={**env, "NUMBA_CACHE_DIR": tmp})
        ns = [w / r["ticks"] * 1e9 for w in r["walls"]]
        out[label] = {**figure(ns, "ns/tick"), "compile_s": r["compile_s"], "codegen_cpu": r["target"]["codegen_cpu"],
                      "environment": env}
    return {"compile_targets": out}


def _check_targets(fig: dict) -> dict:
    values = {
        "single_rtf": fig.get("single_rtf", {}).get("median"),
        "single_rtf_floor": fig.get("single_rtf", {}).get("median"),
        "numba_baseline_ratio": fig.get("numba_baseline_ratio", {}).get("median"),
        "first_compile_s": fig.get("first_compile_s", {}).get("median"),
        "batch_case_steps_per_s_all_cores": fig.get("batch_case_steps_per_s_all_cores", {}).get("median"),
        "baseline_ratio": fig.get("baseline_ratio", {}).get("median"),
        "cold_start_s": fig.get("cold_start_s", {}).get("median"),
        "peak_memory_mb": fig.get("peak_memory_mb", {}).get("median"),
        "accuracy_max_rel": fig.get("accuracy", {}).get("max"),
        "array_rtf": fig.get("array_rtf", {}).get("median"),
        "identify_fit_s": fig.get("identify_fit_s", {}).get("median"),
        "fmu_step_ratio": fig.get("fmu_step_ratio", {}).get("median"),
        "fmu_fmpy_speedup": fig.get("fmu_fmpy_20s_s", {}).get("detail", {}).get("speedup_over_python_unit"),
    }
    out = {}
    for name, (op, target) in TARGETS.items():
        v = values[name]
        ok = None if v is None else (v >= target if op == ">=" else v <= target)
        out[name] = {"target": f"{op} {target:g}", "value": v, "pass": ok}
    return out


def run(quick: bool = False, only: list[str] | None = None) -> dict:
    """Run the benchmark and return its JSON-ready dict."""
    s = SETTINGS["quick" if quick else "full"]
    t_start = time.perf_counter()
    result = {"benchmark": "sgcmg bench", "mode": "quick" if quick else "full",
              "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": machine_info(), "settings": s}
    fig: dict = {}
    steps = [("single", lambda: bench_single(s)), ("batch", lambda: bench_batch(s)),
             ("cold start / first compile", lambda: bench_cold(s)), ("peak memory", lambda: bench_memory(s)),
             ("baseline", lambda: bench_baseline(s, fig)), ("numba baseline", lambda: bench_numba_baseline(s)),
             ("accuracy", lambda: bench_accuracy(s)), ("sweep", lambda: bench_sweep(s)),
             ("compile targets", lambda: bench_targets(s)), ("array", lambda: bench_array(s, figure, _subprocess)),
             ("identify", lambda: {k: figure(v, unit, **detail) for k, (v, unit, detail) in bench_identify(s).items()}),
             ("fmu", lambda: bench_fmu(s, figure))]
    errors = {}
    for name, fn in steps:
        if only and not any(name.startswith(o) for o in only):
            continue
        if name == "baseline" and "single_rtf" not in fig:
            fig.update(bench_single(s))
        _log(f"{name} ...")
        t0 = time.perf_counter()
        try:
            fig.update(fn())
        except Exception as exc:  # one failing figure must not hide the others
            errors[name] = f"{type(exc).__name__}: {exc}"
            _log(f"{name} FAILED: {exc}")
        _log(f"{name} done in {time.perf_counter() - t0:.1f} s")
    result["figures"] = fig
    result["targets"] = _check_targets(fig)
    result["all_targets_pass"] = all(t["pass"] for t in result["targets"].values())
    if errors:
        result["errors"] = errors
    result["machine"]["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result["bench_wall_s"] = time.perf_counter() - t_start
    return result


def run_bench(args) -> int:
    """CLI entry: print the JSON object; exit 0 when every figure was measured (targets are reported, not enforced)."""
    result = run(quick=bool(getattr(args, "quick", False)), only=getattr(args, "only", None))
    print(json.dumps(result, indent=2, default=float))
    return 1 if result.get("errors") else 0
