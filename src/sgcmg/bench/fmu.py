"""``sgcmg bench`` figures of the native FMU: the cost of a communication step, and a whole run in FMPy.

* ``fmu_step_us``: one ``fmi2DoStep`` of 0.5 ms (10 ticks of the geared seed servo, the seed sine's
  command set before each step), called directly from C (``fmu_step_timer.c``, compiled here, the
  monotonic clock around each call); median, 99th percentile and worst over 20 s (40 000 steps).
  Beside it the kernel's own 10 ticks (a 20 s :func:`sgcmg.simulate`'s kernel loop per tick, times
  10), the same step called through ctypes from Python, the ctypes overhead of a call that does
  nothing, and one ``fmi2GetReal`` of every output after a step (the unit computes its outputs on
  that first read).
* ``fmu_step_ratio``: the step's median over the kernel's 10 ticks.
* ``fmu_fmpy_20s_s``: 20 s of the seed sine in FMPy's ``simulate_fmu`` at 0.5 ms (the command as an
  input table), the native unit; with FMPy's own per-step overhead (the wall less the unit's
  steps) and, when pythonfmu is installed, the Python unit's wall on the same run.
"""

from __future__ import annotations

import ctypes
import statistics
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from ..api import simulate
from ..fmu import build_fmu, build_native_fmu
from ..fmu.cbuild import find_compiler
from ..params import preset, with_overrides
from ..sim.scenarios import Scenario

__all__ = ["bench_fmu"]

#: The C loop that times the unit's step (the seed sine's command, as :func:`_commands`).
_TIMER_SOURCE = Path(__file__).with_name("fmu_step_timer.c")

_LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
_ALLOC = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
_FREE = ctypes.CFUNCTYPE(None, ctypes.c_void_p)


class _Callbacks(ctypes.Structure):
    _fields_ = [("logger", _LOGGER), ("allocateMemory", _ALLOC), ("freeMemory", _FREE),
                ("stepFinished", ctypes.c_void_p), ("componentEnvironment", ctypes.c_void_p)]


def _commands(p, n_steps: int) -> np.ndarray:
    speed_div = round(p.control.current_loop_rate / p.control.speed_loop_rate)
    return Scenario.from_params(p.scenario).command(np.arange(n_steps) * speed_div / p.control.current_loop_rate)


def _step_times(binary: Path, guid: str, vr_cmd: int, outputs: list[int], commands: np.ndarray,
                step: float) -> tuple[list, list, float]:
    """(seconds of each fmi2DoStep, seconds of each read of every output after it, seconds of a ctypes call
    that does nothing) on the unit's binary."""
    lib = ctypes.CDLL(str(binary))
    libc = ctypes.CDLL(None)
    libc.calloc.restype = ctypes.c_void_p
    libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    callbacks = _Callbacks(_LOGGER(lambda *a: None), _ALLOC(libc.calloc), _FREE(libc.free), None, None)
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                    ctypes.POINTER(_Callbacks), ctypes.c_int, ctypes.c_int]
    unit = lib.fmi2Instantiate(b"bench", 1, guid.encode(), b"", ctypes.byref(callbacks), 0, 0)
    if not unit:
        raise RuntimeError("the native unit did not instantiate")
    c = ctypes.c_void_p(unit)
    for name in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode"):
        getattr(lib, name).argtypes = [ctypes.c_void_p]
    lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_int, ctypes.c_double]
    lib.fmi2SetReal.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                                ctypes.POINTER(ctypes.c_double)]
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2GetReal.argtypes = lib.fmi2SetReal.argtypes
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
    lib.fmi2EnterInitializationMode(c)
    lib.fmi2ExitInitializationMode(c)
    vr = (ctypes.c_uint * 1)(vr_cmd)
    value = (ctypes.c_double * 1)()
    read = (ctypes.c_uint * len(outputs))(*outputs)
    got = (ctypes.c_double * len(outputs))()
    do_step, set_real, get_real, clock = lib.fmi2DoStep, lib.fmi2SetReal, lib.fmi2GetReal, time.perf_counter
    times, reads = [], []
    for k, cmd in enumerate(commands):
        value[0] = cmd
        set_real(c, vr, 1, value)
        t0 = clock()
        status = do_step(c, k * step, step, 1)
        t1 = clock()
        get_real(c, read, len(outputs), got)
        reads.append(clock() - t1)
        times.append(t1 - t0)
        if status != 0:
            raise RuntimeError(f"fmi2DoStep returned {status} at step {k}")
    lib.fmi2FreeInstance(c)
    nothing = lib.fmi2GetTypesPlatform
    t0 = clock()
    for _ in range(10000):
        nothing()
    return times, reads, (clock() - t0) / 10000


def _c_step_times(binary: Path, guid: str, vr_cmd: int, n_steps: int, step: float, tmp: Path) -> np.ndarray:
    """Seconds of each fmi2DoStep timed from C (``fmu_step_timer.c``, built here with the system compiler)."""
    timer = tmp / "fmu_step_timer"
    if not timer.exists():
        subprocess.run([find_compiler(), "-std=c99", "-O2", f"-I{binary.parents[2] / 'sources'}", "-o", str(timer),
                        str(_TIMER_SOURCE), "-ldl", "-lm"], check=True, capture_output=True)
    out = tmp / "steps.bin"
    subprocess.run([str(timer), str(binary), guid, str(vr_cmd), repr(step), str(n_steps), str(out)], check=True,
                   capture_output=True)
    return np.fromfile(out)


def bench_fmu(s: dict, figure) -> dict:
    """The native unit's step cost against the kernel's, and 20 s of the seed sine in FMPy (see the module)."""
    from fmpy import read_model_description, simulate_fmu  # deferred: FMPy is a dev dependency

    p = with_overrides(preset("seed-harmonic"), {"scenario.name": "sine"})
    duration, step = p.scenario.duration, 1.0 / p.control.speed_loop_rate
    n = round(duration / step)
    commands = _commands(p, n + 1)
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="sgcmg-bench-fmu-") as tmp:
        native, _ = build_native_fmu(p, Path(tmp) / "native.fmu")
        md = read_model_description(str(native))
        vr_cmd = next(v.valueReference for v in md.modelVariables if v.name == "gimbal_rate_cmd")
        outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
        with zipfile.ZipFile(native) as zf:
            zf.extractall(Path(tmp) / "native")
        binary = Path(tmp) / "native" / "binaries" / "linux64" / "SgcmgServo.so"
        simulate(p, 0.1)
        run = simulate(p)
        kernel_10_ticks = run.stats["wall_time"] / run.stats["ticks"] * 10
        steps, reads, overhead = [], [], 0.0
        for _ in range(s.get("fmu_reps", 3)):
            times, read, overhead = _step_times(binary, md.guid, vr_cmd, outputs, commands[:n], step)
            steps.append(times)
            reads.append(read)
        c_steps = [_c_step_times(binary, md.guid, vr_cmd, n, step, Path(tmp)) for _ in range(s.get("fmu_reps", 3))]
        per_rep = [float(np.median(t)) for t in c_steps]
        every = np.concatenate(c_steps)
        out["fmu_step_us"] = figure([m * 1e6 for m in per_rep], "µs", step_s=step, ticks_per_step=10,
                                    p99_us=float(np.percentile(every, 99)) * 1e6, worst_us=float(every.max()) * 1e6,
                                    steps_per_rep=n, kernel_10_ticks_us=kernel_10_ticks * 1e6,
                                    through_ctypes_us=statistics.median(statistics.median(t) for t in steps) * 1e6,
                                    ctypes_call_us=overhead * 1e6,
                                    read_all_outputs_us=statistics.median(np.concatenate(reads)) * 1e6,
                                    outputs=len(outputs),
                                    timed="each fmi2DoStep called from C, the monotonic clock around it")
        out["fmu_step_ratio"] = figure([m / kernel_10_ticks for m in per_rep], "x",
                                       against="the kernel's 10 ticks (20 s simulate(), kernel loop per tick × 10)")
        def fmpy_wall(path):
            # Every input in the table (the command, the rest held at zero), as a master would wire them.
            names = [v.name for v in read_model_description(str(path)).modelVariables if v.causality == "input"]
            table = np.zeros(n + 1, dtype=[("time", float)] + [(name, float) for name in names])
            table["time"] = np.arange(n + 1) * step
            table["gimbal_rate_cmd"] = commands
            t0 = time.perf_counter()
            simulate_fmu(str(path), stop_time=duration, output_interval=step, input=table, output=["gimbal_rate"])
            return time.perf_counter() - t0

        walls = [fmpy_wall(native) for _ in range(s.get("fmu_reps", 3))]
        unit_s = statistics.median([float(np.sum(t)) for t in c_steps])
        detail = {"duration_s": duration, "step_s": step, "native_steps_s": unit_s,
                  "fmpy_overhead_us_per_step": (statistics.median(walls) - unit_s) / n * 1e6}
        try:
            python_unit, _ = build_fmu(p, Path(tmp) / "python.fmu")
        except RuntimeError as exc:  # pythonfmu (the fmu extra) is not installed
            detail["python_unit"] = f"not measured: {exc}"
        else:
            fmpy_wall(python_unit)  # loads the kernel from numba's cache
            python_wall = fmpy_wall(python_unit)
            detail["python_unit_s"] = python_wall
            detail["speedup_over_python_unit"] = python_wall / statistics.median(walls)
        out["fmu_fmpy_20s_s"] = figure(walls, "s", **detail)
    return out
