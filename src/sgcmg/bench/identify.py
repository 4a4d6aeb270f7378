"""Benchmark figures of the identification: a grey-box fit of 8 keys to a 20 s record, its Jacobian, and the
same fit written the way a Python user would without sgcmg.

* ``identify_fit_s`` — wall time of :func:`sgcmg.studies.identify.identify_file` on a synthetic
  constant-rate record (the geared seed servo with six keys moved 30-50 %), ``fit`` naming 8 keys;
* ``identify_jacobian_s`` — median wall time of one Jacobian of that fit (one batch of kernel runs,
  one case per key, all cores);
* ``identify_baseline_ratio`` — ``scipy.optimize.least_squares`` around the plain-Python
  ``solve_ivp`` model of :mod:`sgcmg.bench.baseline_python`, run on a short window of the same record:
  its wall time per simulated second of one residual evaluation, times the simulated seconds the fit
  above needed, over that fit's wall time;
* ``identify_correlated_gram_s`` — wall time of the sandwich's JᵀRJ (:func:`sgcmg.analysis.fitting.correlated_gram`)
  for a long static record: ``identify_gram_samples`` samples, 8 columns, an AR(1) correlation (φ = 0.999)
  reaching every lag, by FFT; ``identify_correlated_gram_ratio`` — the same product lag by lag (n·K) over it.
"""

from __future__ import annotations

import csv
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..analysis.fitting import correlated_gram
from ..params import preset, with_overrides
from ..studies.identify import check_options, identify_file, synthesize
from .baseline_python import simulate_baseline

__all__ = ["bench_identify", "FIT_KEYS", "TRUTH"]

#: The 8 keys of the benchmark fit.
FIT_KEYS = ["motor.cogging_torque", "harmonic_drive.stiffness", "harmonic_drive.hysteresis_coeff",
            "harmonic_drive.coulomb_torque", "harmonic_drive.stribeck_torque", "harmonic_drive.viscous_coeff",
            "bearing.coulomb_torque", "motor.rotor_inertia"]

#: The servo that makes the benchmark record: the seed preset with six keys moved.
TRUTH = {"harmonic_drive.stiffness": 8876.0, "harmonic_drive.hysteresis_coeff": 114.0,
         "harmonic_drive.coulomb_torque": 0.0598, "bearing.coulomb_torque": 0.21, "motor.rotor_inertia": 3.5e-5,
         "motor.cogging_torque": 0.0084, "sensors.current_noise": 0.005, "sensors.torque_noise": 0.05}


def _record(folder: Path, duration: float) -> tuple[Path, dict]:
    p = with_overrides(preset("seed-harmonic"), TRUTH, origin="benchmark truth")
    d = p.derived()
    gains = {"control.speed_kp": d.speed_kp, "control.speed_ki": d.speed_ki}
    synthesize("tracking", check_options("tracking", {"duration": duration}, "bench"), p, folder / "record.csv")
    keys = ", ".join(f'"{k}"' for k in FIT_KEYS)
    sets = ", ".join(f'"{k}" = {v!r}' for k, v in gains.items())
    (folder / "fit.toml").write_text(
        f'base = "seed-harmonic"\nfit = [{keys}]\n[[experiment]]\nkind = "tracking"\nfile = "record.csv"\n'
        f'set = {{ {sets} }}\nnoise = {{ i_q = 0.005, flexspline_torque = 0.05 }}\n', encoding="utf-8")
    return folder / "fit.toml", gains


def _baseline(folder: Path, gains: dict, window: float) -> dict:
    """least_squares around solve_ivp on the record's first ``window`` seconds (2-point Jacobian)."""
    with open(folder / "record.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    fs = 1.0 / (float(rows[1]["t"]) - float(rows[0]["t"]))
    n = int(round(window * fs))
    angle = np.array([float(r["motor_angle"]) for r in rows[:n]])
    measured = np.gradient(angle, 1.0 / fs)
    base = with_overrides(preset("seed-harmonic"), {**gains, "scenario.name": "constant"})
    x0 = np.array([base.get(k) for k in FIT_KEYS])
    evals = {"n": 0, "wall": 0.0}

    def residual(x):
        t0 = time.perf_counter()
        p = with_overrides(base, dict(zip(FIT_KEYS, (float(v) for v in x))))
        out = simulate_baseline(p, window)
        evals["n"] += 1
        evals["wall"] += time.perf_counter() - t0
        w = out["signals"]["motor_speed"]
        m = min(w.size, measured.size)
        return (w[:m] - measured[:m]) / 0.05

    t0 = time.perf_counter()
    least_squares(residual, x0, x_scale=np.abs(x0), method="trf", max_nfev=1)
    return {"wall_s": time.perf_counter() - t0, "evaluations": evals["n"],
            "wall_per_sim_s": evals["wall"] / evals["n"] / window, "window_s": window}


def _gram_walls(samples: int, reps: int) -> tuple[list, list]:
    """Wall times (s) of JᵀRJ for an n × 8 Jacobian under an AR(1) correlation reaching every lag: by FFT, and lag
    by lag."""
    J = np.random.default_rng(0).standard_normal((samples, 8))
    rho = 0.999 ** np.arange(samples)
    fft, lag = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        correlated_gram(J, rho)
        fft.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        correlated_gram(J, rho, fft_lags=samples)
        lag.append(time.perf_counter() - t0)
    return fft, lag


def bench_identify(s: dict) -> dict:
    """The identification figures (see the module) as ``{name: (values, unit, detail)}``; ``s`` holds
    ``identify_duration``, ``identify_reps`` and ``identify_baseline_window``."""
    duration = s["identify_duration"]
    with tempfile.TemporaryDirectory(prefix="sgcmg-bench-identify-") as tmp:
        folder = Path(tmp)
        spec_file, gains = _record(folder, duration)
        identify_file(spec_file)          # the kernel compiled or loaded from the cache first
        walls, jac, cases, results = [], [], [], []
        for _ in range(s["identify_reps"]):
            t0 = time.perf_counter()
            res = identify_file(spec_file)
            walls.append(time.perf_counter() - t0)
            jac.append(res.timing["jacobian_s_median"])
            cases.append(res.timing["cases"])
            results.append(res)
        base = _baseline(folder, gains, s["identify_baseline_window"])
    gram_fft, gram_lag = _gram_walls(s["identify_gram_samples"], s["identify_reps"])
    res = results[-1]
    errors = {k: res.parameters[k]["estimate"] / TRUTH[k] - 1.0 for k in FIT_KEYS if k in TRUTH}
    sim_seconds = statistics.median(cases) * duration
    baseline_fit = base["wall_per_sim_s"] * sim_seconds
    return {
        "identify_fit_s": (walls, "s", {"record_s": duration, "keys": len(FIT_KEYS), "fit": FIT_KEYS,
                                        "cases": statistics.median(cases), "iterations": res.iterations,
                                        "converged": res.converged, "relative_errors": errors,
                                        "unidentifiable": list(res.unidentifiable)}),
        "identify_jacobian_s": (jac, "s", {"cases_per_jacobian": "one per free plant key (forward differences)"}),
        "identify_baseline_ratio": ([baseline_fit / w for w in walls], "x", {
            "baseline": base, "baseline_fit_estimate_s": baseline_fit, "simulated_seconds_of_the_fit": sim_seconds,
            "ratio": "(baseline wall per simulated second x the fit's simulated seconds) / the fit's wall time"}),
        "identify_correlated_gram_s": (gram_fft, "s", {"samples": s["identify_gram_samples"], "columns": 8,
                                                       "correlation": "AR(1), phi = 0.999, every lag",
                                                       "method": "FFT (fitting.FFT_LAGS)"}),
        "identify_correlated_gram_ratio": ([b / a for a, b in zip(gram_fft, gram_lag)], "x", {
            "baseline": "the same product lag by lag (n·K)", "baseline_s": gram_lag}),
    }
