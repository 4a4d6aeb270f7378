"""``sgcmg bench`` figures of the array kernel: four full gimbal servos and the spacecraft body on one core.

* ``array_rtf``: simulated s / wall s of a four-unit pyramid of the geared seed servo (the preset as it is,
  one plant step per tick) holding an attitude under a constant and a periodic disturbance, every servo
  modelled whole and coupled to the body at every speed-loop sample, saving at 100 Hz; the whole
  :func:`sgcmg.simulate_array` call after a warm-up run;
* ``array_slew_rtf``: the same array slewing 30 deg in 60 s with two plant steps per tick (what the
  checks ask for at the slew's gimbal load);
* ``array_ideal_rtf``: the slew with ideal servos (the body and the flight software alone);
* ``array_first_compile_s``: a fresh process with an empty numba cache running a short array: what the
  array kernel adds to a first run (the servo kernel's blocks it calls included).
"""

from __future__ import annotations

import statistics
import tempfile
import time

from ..api import simulate_array
from ..params.array import array_from_document

__all__ = ["bench_array", "ARRAY_HOLD", "ARRAY_SLEW"]

#: The benchmark's fine-pointing array (the array file's defaults: pyramid, seed-harmonic, 20 Hz flight software).
ARRAY_HOLD = {"array": {"servo_mode": "full"},
              "manoeuvre": {"kind": "hold", "save_rate": 100.0},
              "disturbance": {"constant": [0.02, -0.01, 0.01], "periodic_amplitude": [0.1, 0.05, 0.0],
                              "periodic_frequency": 0.05}}
ARRAY_SLEW = {"array": {"servo_mode": "full", "set": {"solver.substeps": 2}},
              "manoeuvre": {"kind": "slew", "axis": [1.0, 1.0, 0.5], "angle_deg": 30.0, "time": 60.0,
                            "save_rate": 100.0}}

_COMPILE_CODE = """
import json, time
t0 = time.perf_counter()
import sgcmg
from sgcmg.params.array import array_from_document
t1 = time.perf_counter()
sgcmg.simulate_array(array_from_document({"array": {}, "manoeuvre": {"kind": "hold", "duration": 0.5}}))
print(json.dumps({"import_s": t1 - t0, "run_s": time.perf_counter() - t1}))
"""


def _doc(base: dict, duration: float, mode: str | None = None) -> dict:
    doc = {k: dict(v) for k, v in base.items()}
    doc["manoeuvre"]["duration"] = duration
    if mode is not None:
        doc["array"] = {**doc["array"], "servo_mode": mode}
    return doc


def _rtf(doc: dict, reps: int) -> tuple[list[float], list[float], dict]:
    ap = array_from_document(doc)
    simulate_array(ap, 0.5)               # compile or load from the cache
    walls, kernel = [], []
    run = None
    for _ in range(reps):
        t0 = time.perf_counter()
        run = simulate_array(ap)
        walls.append(time.perf_counter() - t0)
        kernel.append(run.stats["wall_time"])
    return walls, kernel, run.stats


def bench_array(s: dict, figure, subprocess_run) -> dict:
    """The array figures (see the module docstring); ``figure`` and ``subprocess_run`` are the benchmark's
    own helpers (:func:`sgcmg.bench.run.figure`, ``_subprocess``)."""
    d, reps = s["array_duration"], s["array_reps"]
    out = {}
    for name, doc, what in (("array_rtf", _doc(ARRAY_HOLD, d), "hold, full servos, 1 plant step per tick"),
                            ("array_slew_rtf", _doc(ARRAY_SLEW, d), "slew, full servos, 2 plant steps per tick"),
                            ("array_ideal_rtf", _doc(ARRAY_SLEW, d, "ideal"), "slew, ideal servos")):
        walls, kernel, stats = _rtf(doc, reps)
        out[name] = figure([d / w for w in walls], "sim_s/wall_s", units=4, servo="seed-harmonic",
                           manoeuvre=what, duration_s=d, save_rate_hz=100.0, threads=1,
                           ticks=stats["ticks"], timed="whole sgcmg.simulate_array() call after a warm-up run",
                           kernel_loop_rtf_median=d / statistics.median(kernel))
    walls = []
    for _ in range(s["compile_reps"]):
        with tempfile.TemporaryDirectory(prefix="sgcmg-bench-numba-") as tmp:
            _, w = subprocess_run(_COMPILE_CODE, env={"NUMBA_CACHE_DIR": tmp})
            walls.append(w)
    out["array_first_compile_s"] = figure(walls, "s", timed="fresh process, empty NUMBA_CACHE_DIR: import sgcmg "
                                          "and a 0.5 s array run (every kernel it calls compiled)")
    return out
