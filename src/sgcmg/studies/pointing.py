"""The seed's question at the spacecraft: does the harmonic drive help, in pointing error?

Every variant of the seed study (:func:`sgcmg.studies.variants.paper_variants`:
geared, direct and the compensated geared servos), each at the bandwidth the
study's tuning rule gives it, drives the same four-unit pyramid on the same
spacecraft through the same two manoeuvres:

* **slew**: 30 deg about a skew body axis in 60 s on the cycloidal profile
  (peak body rate 1 deg/s, which puts h·ω ≈ 22 N·m on every gimbal), then
  30 s of settling; metrics: tracking error during the slew, settling time,
  APE and RPE after it;
* **fine pointing**: hold an attitude under a constant and a periodic
  disturbance torque (the gimbals turn slowly and reverse every half period);
  metrics from 20 s: APE, RPE over 1 s windows, body-rate stability.

Ideal servos (each gimbal following its command exactly) give the reference
that CMG steering tools compute; the difference is the servo's share.  The
reasons in numbers: the array's torque error τ − τ_cmd (N·m) split into
bands — below the attitude loop's bandwidth f_n, from f_n to 5 Hz, above 5 Hz —
and each band carried to the attitude through the loop's disturbance response
(:func:`sgcmg.control.attitude.error_loop_response`: 1/|J·(s² + 2ζω_n·s + ω_n²)| for the PD law, with
the integral pole for the PID), which falls as 1/f² above f_n: the predicted attitude error of each band
against the measured one says which part of the servo's error reaches the
pointing.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from scipy.signal import periodogram

from ..analysis.array_checks import gimbal_load, substeps_for_load
from ..analysis.array_metrics import array_run_metrics, flat_array_metrics, metrics_start
from ..analysis.pointing import magnitude
from ..analysis.spectrum import amplitude_spectrum
from ..control.attitude import error_loop_response
from ..params import Params, dotted_keys, preset, with_overrides
from ..params.array import array_from_document
from ..params.array_toml import array_to_toml
from ..sim.array_engine import simulate_array
from . import tuning_rule
from .attribution import attribute

__all__ = ["pointing_study", "PLAN", "BANDS_HZ", "servo_overrides", "ATTRIBUTED", "COST_KEYS", "like_for_like_variants",
           "LIKE_FOR_LIKE_METRICS"]

DEG = 180.0 / math.pi

#: The spacecraft, array and flight software of the study (the array file's defaults, written out: the PID law
#: with its integral pole, so that a constant disturbance leaves no steady attitude error of the controller's).
SPACECRAFT = {"inertia": [[8000.0, 0.0, 0.0], [0.0, 8000.0, 0.0], [0.0, 0.0, 5000.0]]}
ATTITUDE = {"law": "pid", "bandwidth": 0.1, "damping": 0.8, "integral_bandwidth": 0.02, "sample_rate": 20.0}

def _plan(angle_deg: float, slew_time: float, slew_duration: float, hold_duration: float) -> dict:
    """The two manoeuvres: a slew of ``angle_deg`` in ``slew_time`` s (run for ``slew_duration`` s), and fine
    pointing under the benchmark's disturbance for ``hold_duration`` s, measured from 20 s."""
    return {
        "slew": {"manoeuvre": {"kind": "slew", "axis": [1.0, 1.0, 0.5], "angle_deg": angle_deg, "time": slew_time,
                               "duration": slew_duration, "save_rate": 100.0},
                 "pointing": {"rpe_window": 1.0}},
        "fine_pointing": {"manoeuvre": {"kind": "hold", "duration": hold_duration, "save_rate": 100.0},
                          "disturbance": {"constant": [0.02, -0.01, 0.01], "periodic_amplitude": [0.1, 0.05, 0.0],
                                          "periodic_frequency": 0.05},
                          "pointing": {"start": 20.0, "rpe_window": 1.0}},
    }


#: The two manoeuvres, full study and --quick.  The slew keeps its peak rate (1 deg/s) in the quick study.
PLAN = {"full": _plan(30.0, 60.0, 90.0, 80.0), "quick": _plan(20.0, 40.0, 60.0, 50.0)}

#: The metrics attributed to the geared servo's factors on each manoeuvre (dotted keys of metrics.json).
ATTRIBUTED = {"slew": ["slew.tracking_error_max", "pointing.ape.max"],
              "fine_pointing": ["pointing.ape.max", "pointing.rpe.max"]}
#: What the servos spend, per run: the worst unit's current peak (A), RMS (A) and margin to its limit (-),
#: the units' summed mean copper loss (W) and the largest share of the available gimbal torque used (-).
COST_KEYS = ("current_peak_max", "current_rms_max", "current_margin_min", "copper_loss_mean_total",
             "torque_used_max")

#: Edges of the torque-error bands, Hz: [0, f_n) (inside the attitude loop), [f_n, 5), [5, Nyquist).
SPLIT_HZ = 5.0
BANDS_HZ = ("below the attitude bandwidth", "attitude bandwidth to 5 Hz", "above 5 Hz")


def servo_overrides(p: Params) -> tuple[str, dict]:
    """(preset, {dotted key: value}) that rebuild ``p`` from its preset: the servo of an array file."""
    base = preset(p.preset)
    return p.preset, {k: (list(p.get(k)) if isinstance(p.get(k), tuple) else p.get(k))
                      for k in dotted_keys() if p.get(k) != base.get(k)}


def _array(p: Params, mode: str, plan: dict, extra_set: dict) -> object:
    name, ov = servo_overrides(p)
    doc = {"array": {"geometry": "pyramid", "servo": name, "servo_mode": mode, "set": {**ov, **extra_set}},
           "spacecraft": dict(SPACECRAFT), "attitude_control": dict(ATTITUDE)}
    for section, values in plan.items():
        doc[section] = dict(values)
    return array_from_document(doc, where=f"pointing study ({name})")


def _substeps_for(ap) -> dict:
    """The plant steps the checks ask for at this manoeuvre's gimbal load (a servo override), else none:
    a numerical setting, the same physics at a shorter plant step."""
    load = gimbal_load(ap)
    need = max(substeps_for_load(p, load) for p in ap.servos)
    return {"solver.substeps": need} if need > ap.servos[0].solver.substeps else {}


def _band_rms(x: np.ndarray, fs: float, edges: list[float], weight=None) -> list[float]:
    """RMS of each axis-summed band of x (n, 3) between ``edges`` (Hz), optionally after |weight(f)|."""
    # No detrending: the mean belongs to the lowest band, so the bands add up to the whole mean square.
    f, p = periodogram(x, fs=fs, window="hann", detrend=False, scaling="density", axis=0)
    p = p.sum(axis=1) if p.ndim == 2 else p
    if weight is not None:
        p = p * weight(f) ** 2
    df = f[1] - f[0]
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        out.append(float(math.sqrt(np.sum(p[sel]) * df)))
    return out


def _reasons(run, start: float, ideal_attitude: np.ndarray) -> dict:
    """The servo's torque error by band and what each band does to the attitude (see the module docstring):
    the attitude error each band predicts through the loop, against the servo's share of the measured
    attitude error (this run's minus the ideal servos', same manoeuvre and times)."""
    ap = run.params
    fs = ap.manoeuvre.save_rate
    sel = run.t >= start
    tau_err = (run.vector("array_torque") - run.vector("torque_cmd"))[sel]
    rate_err = (run.unit("gimbal_rate") - run.unit("gimbal_rate_cmd"))[sel]
    att = run.vector("attitude_error")[sel]
    share = att - ideal_attitude[sel]
    f_n = ap.attitude_control.bandwidth
    edges = [0.0, f_n, SPLIT_HZ, fs / 2.0 + 1e-9]
    j = np.mean(np.diag(ap.inertia()))
    delay = 0.5 / ap.attitude_control.sample_rate
    # The attitude error each band of the torque error makes through the loop (axis inertias averaged).
    ac = ap.attitude_control
    f_i = ac.integral_bandwidth if ac.law == "pid" else 0.0
    predicted = _band_rms(tau_err, fs, edges, lambda f: error_loop_response(f, f_n, ac.damping, j, delay, f_i))
    tau_bands = _band_rms(tau_err, fs, edges)
    # Per unit: the units' summed band power over their number.
    rate_bands = [v / math.sqrt(rate_err.shape[1]) for v in _band_rms(rate_err, fs, edges)]
    total = math.sqrt(sum(v * v for v in predicted))
    return {"bands": list(BANDS_HZ), "band_edges_hz": edges[:-1] + [fs / 2.0],
            "torque_error_rms": tau_bands, "gimbal_rate_error_rms": rate_bands,
            "attitude_error_predicted_rms": predicted, "attitude_error_predicted_total": total,
            "servo_attitude_error_rms": _band_rms(share, fs, edges),
            "servo_attitude_error_total": float(np.sqrt(np.mean(np.sum(share**2, axis=1)))),
            "attitude_error_measured_rms": float(np.sqrt(np.mean(np.sum(att**2, axis=1)))),
            "dominant_band": BANDS_HZ[int(np.argmax(predicted))],
            "dominant_fraction": (max(predicted) ** 2 / total**2) if total > 0 else None}


def _costs(m: dict) -> dict:
    c = m.get("costs")
    if not c:
        return {}
    return {"current_peak_max": c["current_peak_max"], "current_rms_max": max(u["current_rms"] for u in c["units"]),
            "current_margin_min": c["current_margin_min"], "copper_loss_mean_total": c["copper_loss_mean_total"],
            "torque_used_max": c["torque_used_max"]}


def _run_case(ap, start: float, ideal_attitude=None):
    run = simulate_array(ap)
    m = array_run_metrics(run)
    row = {**flat_array_metrics(m), **_costs(m), "success": run.success, "warnings": list(run.warnings)}
    if ideal_attitude is not None:
        row["reasons"] = _reasons(run, start, ideal_attitude)
    return row, run


def _figure_arrays(run, start: float) -> dict:
    ap = run.params
    fs = ap.manoeuvre.save_rate
    sel = run.t >= start
    out = {"t": run.t, "attitude_error_deg": magnitude(run.vector("attitude_error")) * DEG,
           "rate_error_deg_s": magnitude(run.vector("rate_error")) * DEG}
    if not ap.ideal:
        tau_err = magnitude(run.vector("array_torque")[sel] - run.vector("torque_cmd")[sel])
        out["torque_error_spectrum"] = amplitude_spectrum(tau_err, fs)
        out["attitude_error_spectrum"] = amplitude_spectrum(magnitude(run.vector("attitude_error")[sel]), fs)
        out["gimbal_rate_error_1"] = (run.unit("gimbal_rate")[:, 0] - run.unit("gimbal_rate_cmd")[:, 0])
    return out


#: The metrics the like-for-like comparison decomposes (flat sweep-row names, rad).
LIKE_FOR_LIKE_METRICS = ("slew_tracking_error_max", "ape_max", "rpe_max")


def like_for_like_variants(tuned: dict[str, Params], n_grid: int = 30) -> tuple[dict[str, Params], dict]:
    """What a designer can choose, each tuned by the study's one rule: the geared servo on its motor encoder,
    on its gimbal encoder, with the dual loop (motor speed inside, gimbal rate outside) and with twist
    compensation (the load's twist rate fed forward, :data:`compensation.twist_feedforward` = 1); the geared
    servo at the direct drive's bandwidth, the direct drive at the geared servo's, and the direct drive.

    Returns ``({label: Params}, {label: {what, feedback, bandwidth, limited_by}})``; a variant the rule finds
    no bandwidth for is described and not run."""
    h, d = tuned["harmonic"], tuned["direct"]
    bw_h, bw_d = h.control.speed_bandwidth, d.control.speed_bandwidth
    variants: dict[str, Params] = {}
    notes: dict[str, dict] = {}

    def add(label, p, what, tune=False):
        limited = "as tuned in the study"
        if tune:
            t = tuning_rule.tune(p, n_grid=n_grid)
            limited = t["limited_by"]
            if t["bandwidth"] is None:
                notes[label] = {"what": what, "feedback": p.control.feedback, "bandwidth": None,
                                "limited_by": "no bandwidth meets the rule's margins: not run"}
                return
            p = tuning_rule.with_bandwidth(p, t["bandwidth"])
        variants[label] = p
        notes[label] = {"what": what, "feedback": p.control.feedback, "bandwidth": p.control.speed_bandwidth,
                        "limited_by": limited}

    add("geared", h, "harmonic drive, motor encoder (the study's geared servo)")
    add("geared, gimbal encoder", with_overrides(h, {"control.feedback": "gimbal"}, origin="like for like"),
        "speed loop closed on the gimbal encoder", tune=True)
    add("geared, dual loop", with_overrides(h, {"control.feedback": "dual"}, origin="like for like"),
        "motor speed inside, gimbal rate outside", tune=True)
    add("geared + twist compensation",
        with_overrides(h, {"compensation.twist_feedforward": 1.0}, origin="like for like"),
        "the load's twist rate (T/K1 at the gimbal's torque, base coupling included) fed forward to the motor")
    add("geared at the direct's bandwidth",
        with_overrides(h, {"control.speed_bandwidth": bw_d}, origin="like for like"),
        f"geared servo at {bw_d:.3g} Hz")
    add("direct at the geared's bandwidth",
        with_overrides(d, {"control.speed_bandwidth": bw_h}, origin="like for like"),
        f"direct drive at {bw_h:.3g} Hz")
    add("direct", d, "direct drive, its encoder on the gimbal (the study's direct servo)")
    return variants, notes


def _decomposition(cases: dict) -> dict:
    """Each choice's effect on each metric, as the change from the geared servo (rad; negative is better):
    the drive at equal bandwidth, the sensing and the compensation of the geared servo, and the bandwidth of
    each drive."""
    pairs = {"drive (direct against geared, both at the geared's bandwidth)":
             ("direct at the geared's bandwidth", "geared"),
             "sensing (dual loop against motor encoder, geared)": ("geared, dual loop", "geared"),
             "sensing (gimbal encoder against motor encoder, geared)": ("geared, gimbal encoder", "geared"),
             "twist compensation (geared)": ("geared + twist compensation", "geared"),
             "bandwidth (geared, the direct's against its own)": ("geared at the direct's bandwidth", "geared"),
             "bandwidth (direct, its own against the geared's)": ("direct", "direct at the geared's bandwidth")}
    out = {}
    for what, (a, b) in pairs.items():
        if a not in cases or b not in cases:
            continue
        out[what] = {m: (cases[a][m] - cases[b][m] if cases[a].get(m) is not None and cases[b].get(m) is not None
                         else None) for m in LIKE_FOR_LIKE_METRICS}
    return out


def _attribution(ap, name: str, folder: Path | None, workers: int | None) -> dict:
    """The attribution of the geared array ``ap`` on manoeuvre ``name`` (:func:`sgcmg.studies.attribution.attribute`),
    its array file and runs written under ``folder`` (a temporary folder when None)."""
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(folder) if folder is not None else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        file = where / f"{name}.toml"
        file.write_text(array_to_toml(ap), encoding="utf-8")
        doc = attribute(file, where / name, ATTRIBUTED[name], workers=workers)
    if folder is None:
        doc["file"] = f"{name}.toml"
    return doc


def pointing_study(tuned: dict[str, Params], quick: bool = False, attribution_dir: Path | None = None,
                   attribution_workers: int | None = None, n_grid: int = 30) -> tuple[dict, dict]:
    """Run the pointing study on the tuned variants ``{label: Params}``; returns (JSON-ready data, arrays for
    the figures).  See the module docstring.  The attribution of the geared servo (the ``"harmonic"``
    variant) on each manoeuvre writes its array file and runs under ``attribution_dir``, with
    ``attribution_workers`` as :func:`~sgcmg.studies.sweep.run_sweep`'s ``workers``."""
    plan = PLAN["quick" if quick else "full"]
    data: dict = {"spacecraft": SPACECRAFT, "attitude_control": ATTITUDE, "geometry": "pyramid",
                  "variants": list(tuned), "manoeuvres": {}, "cases": {}, "ideal": {}, "summary": {},
                  "attribution": {}, "like_for_like": {}}
    arrays: dict = {}
    base = next(iter(tuned.values()))
    lfl, lfl_notes = like_for_like_variants(tuned, n_grid)
    data["like_for_like"] = {"variants": lfl_notes, "cases": {}, "decomposition": {}}
    for name, mplan in plan.items():
        probe = _array(base, "full", mplan, {})
        start = metrics_start(probe)
        ideal_ap = _array(base, "ideal", mplan, {})
        row, run = _run_case(ideal_ap, start)
        data["ideal"][name] = row
        arrays[(name, "ideal")] = _figure_arrays(run, start)
        ideal_attitude = run.vector("attitude_error")
        cases = {}
        for label, p in tuned.items():
            ap = _array(p, "full", mplan, {})
            extra = _substeps_for(ap)
            if extra:
                ap = _array(p, "full", mplan, extra)
            row, run = _run_case(ap, start, ideal_attitude)
            row["speed_bandwidth"] = p.control.speed_bandwidth
            row["solver_substeps"] = ap.servos[0].solver.substeps
            cases[label] = row
            arrays[(name, label)] = _figure_arrays(run, start)
            if label == "harmonic":
                data["attribution"][name] = _attribution(ap, name, attribution_dir, attribution_workers)
        data["cases"][name] = cases
        same = {"geared": "harmonic", "direct": "direct"}
        lfl_cases = {}
        for label, p in lfl.items():
            if same.get(label) in cases:
                lfl_cases[label] = cases[same[label]]
                continue
            ap = _array(p, "full", mplan, {})
            ap = _array(p, "full", mplan, _substeps_for(ap)) if _substeps_for(ap) else ap
            row, _ = _run_case(ap, start, ideal_attitude)
            row["speed_bandwidth"] = p.control.speed_bandwidth
            lfl_cases[label] = row
        data["like_for_like"]["cases"][name] = lfl_cases
        data["like_for_like"]["decomposition"][name] = _decomposition(lfl_cases)
        m = mplan["manoeuvre"]
        data["manoeuvres"][name] = {"kind": m["kind"], "duration": m["duration"], "metrics_start": start,
                                    "save_rate": m["save_rate"], **{k: v for k, v in m.items() if k not in
                                                                    ("kind", "duration", "save_rate")},
                                    **({"disturbance": mplan["disturbance"]} if "disturbance" in mplan else {}),
                                    "rpe_window": mplan["pointing"]["rpe_window"]}
        data["summary"][name] = _summary(cases, data["ideal"][name])
    data["bands_hz"] = {"split_hz": SPLIT_HZ, "attitude_bandwidth_hz": ATTITUDE["bandwidth"], "names": list(BANDS_HZ)}
    return data, arrays


def _summary(cases: dict, ideal: dict) -> dict:
    """Geared against direct and every variant against the ideal servo, in the headline metrics."""
    out = {}
    for key in ("ape_max", "rpe_max", "jitter_max", "torque_error_rms", "slew_tracking_error_max", "settling_time"):
        h, d = cases.get("harmonic", {}).get(key), cases.get("direct", {}).get(key)
        i = ideal.get(key)
        entry = {"harmonic": h, "direct": d, "ideal": i,
                 "direct_over_harmonic": (d / h) if (h and d is not None) else None,
                 # Each variant's share above the controller's floor (the ideal servos' run).
                 "above_floor": {lab: (v.get(key) - i if v.get(key) is not None and i is not None else None)
                                 for lab, v in cases.items()}}
        best = [(v.get(key), lab) for lab, v in cases.items() if v.get(key) is not None]
        entry["best_variant"] = min(best)[1] if best else None
        out[key] = entry
    return out
