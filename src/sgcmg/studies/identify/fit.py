"""The identification: first stage, identifiability, output-error fit through the kernel, uncertainty, validation.

1. Every record is read and checked; each experiment becomes an
   :class:`~sgcmg.studies.identify.model.ExperimentModel` (the bench's servo
   replaying the record's input).
2. The keys: those the file asks for (or each kind's defaults), the sensor
   offsets of the compared currents and torques (nuisance), and the plant
   keys each kind's replay cannot hold at a wrong prior (nuisance).
3. A first stage that needs no simulation gives starting values where the
   physics has a closed form (:mod:`~sgcmg.studies.identify.first_stage`);
   each replay takes the plant steps per tick that resolve its record there
   (:meth:`~sgcmg.studies.identify.estimation.Problem.resolve_steps`), and
   again at the optimum of step 5, which is fitted again where they changed.
4. Keys the kernel sees only in combination (their effects on the packed
   parameters are one) are held at their prior; then the Jacobian of the
   weighted residuals at the start (rows weighted never below the model
   error's share of each signal), by central differences through the
   batch kernel (two cases per key, every experiment and key in one
   :func:`~sgcmg.sim.engine.simulate_batch` call per tick schedule, on all
   cores), decides which keys these records can tell apart
   (:func:`~sgcmg.analysis.fitting.select_identifiable`, requested keys
   first); the others stay at their prior, with the reason.
5. ``scipy.optimize.least_squares`` (trust-region reflective, within the
   bounds, forward-difference Jacobians: one case per key) minimises the
   weighted output error of all fitted experiments jointly.  Each compared
   signal is weighted by its noise after the processing, never below the
   model error's share of it; where the model matches a signal less well
   (a residual above that), by the residual, and the fit is repeated until
   the weights settle.
6. At the optimum: the statistical standard errors and 95 % intervals from the
   noise each signal's residuals show (an autoregressive process per signal, in a
   sandwich covariance, the Student quantile of the effective sample size:
   :func:`~sgcmg.analysis.fitting.noise_model`); the total ones add the
   ``model_error`` term and the consider terms of the keys held at their
   prior, of the friction sign bands and of the ``[consider]`` keys, each
   reported on its own; the residual diagnostics
   (:mod:`~sgcmg.studies.identify.diagnostics`); the identifiability checked
   again, and each holdout experiment predicted by the prior and by the
   identified set.

This module is the procedure: :func:`identify_spec` reads the records and
runs the steps above, each a function of its own (the starting values, the
key selection, the fit passes, the uncertainty, the report's replays and the
validation).  What it runs on is :mod:`~sgcmg.studies.identify.estimation`
(the keys and their order, the joint problem through the kernel, the
covariance and consider terms, the structural-confounding check); what it
returns is :mod:`~sgcmg.studies.identify.result`'s
:class:`~sgcmg.studies.identify.result.IdentificationResult`.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ...analysis.convergence import MOST_RESOLVING_SUBSTEPS
from ...analysis.fitting import correlation, covariance, rate_from_angle, select_identifiable
from ...params import Params, with_overrides
from .diagnostics import ALPHA as DIAGNOSTIC_ALPHA
from .diagnostics import residual_diagnostics
from .estimation import (
    ANALYSIS_STEP,
    BAND_SENSITIVE_NOISE,
    STEP_MOVE_LIMIT,
    Z95,
    KeyInfo,
    Problem,
    candidate_keys,
    consider,
    held_reason,
    larger_move,
    model_error_covariance,
    polish,
    priority_order,
    structural_confounding,
)
from .first_stage import first_stage
from .model import ExperimentModel, bench_params
from .records import load_record
from .result import IdentificationResult, jsonable, report_arrays
from .spec import IdentifySpec
from .static import StaticResult, identify_static

__all__ = ["identify_spec", "MAX_PASSES", "WEIGHT_SETTLED"]

#: Weights are taken as settled when none changes by more than this fraction between passes.
WEIGHT_SETTLED = 0.1
#: Most passes of reweighting and fitting.
MAX_PASSES = 3


def identify_spec(spec: IdentifySpec, *, say: Callable[[str], None] | None = None,
                  threads: int | None = None) -> IdentificationResult | StaticResult:
    """Identify the servo of an identification file (see the module's steps); the result holds everything.

    A file whose experiments are all static torque–twist records is fitted without the kernel
    (:func:`~sgcmg.studies.identify.static.identify_static`).

    Raises
    ------
    ParameterError
        A record or a setting that cannot be used (one line naming the file, row or key).
    """
    say = say or (lambda text: None)
    t_start = time.perf_counter()
    if spec.experiments and all(e.static for e in spec.experiments):
        return identify_static(spec, [bench_params(spec.base, e) for e in spec.experiments], say=say)
    mode = spec.options["standstill"]
    with tempfile.TemporaryDirectory(prefix="sgcmg-identify-") as tmp:
        records = [(exp, load_record(exp, bench_params(spec.base, exp), Path(tmp))) for exp in spec.experiments]
        for exp, rec in records:
            if rec.resample:
                say(f"{exp.label}: {rec.resample['note']}")

        def build(leave_out: set, sensitive: dict | None = None) -> list:
            # Each signal weighted by its noise, or by its residual where the model matches it less well:
            # the model error is a term of the total intervals, not a floor under the weights.
            models = [ExperimentModel(exp, rec, spec.base, exact_quantisation=spec.options["exact_quantisation"],
                                      leave_out_standstill=mode == "leave_out" or exp.label in leave_out,
                                      band_sensitive=(sensitive or {}).get(exp.label))
                      for exp, rec in records]
            for m in models:
                if m.standstill_left_out:
                    say(f"{m.label}: {int(m.standstill.sum())} of {m.standstill.size} compared samples near a "
                        f"standstill of the motor left out (where the law leaves the torque's split to the "
                        f"zero-speed bands; options.standstill)")
            return models

        if mode != "auto":
            return _identify(spec, build(set()), say, threads, t_start)
        held: list = []
        result = _identify(spec, build(set()), lambda text: held.append(text) if text.startswith("warning:")
                           else say(text), threads, t_start)
        flagged = {label: e["standstill"] for label, e in result.diagnostics["records"].items()
                  if e.get("standstill", {}).get("passed") is False}
        if not flagged:
            for line in held:
                say(line)
            return result
        for label, still in flagged.items():
            say(f"{label}: the {still['signal']} residual near the motor's standstills is "
                f"{math.sqrt(still['largest_ratio']):.3g} times its RMS elsewhere (the stuck state differs from the "
                f"replay's); fitting again without those samples.  Where the record's friction sign bands or step "
                f"are not the replay's, they can move the estimates beyond the statistical intervals elsewhere "
                f"too: the total intervals' 'numerics' terms hold the bands'")
        result = _identify(spec, build(set(flagged)), say, threads, t_start)
        # Where the stuck state differs, so may the motion the bands touch besides it: those samples go too.
        sensitive = {label: e["standstill"]["band_sensitive"]["samples"] for label, e in
                     result.diagnostics["records"].items()
                     if label in flagged and e.get("standstill", {}).get("band_sensitive", {}).get("samples")}
        if sensitive:
            for label, found in sensitive.items():
                say(f"{label}: {len(found)} more compared samples left out, where a sign band "
                    f"{spec.options['numerics_uncertainty']:g} times wider or narrower moves a signal by more than "
                    f"{BAND_SENSITIVE_NOISE:g} of its noise (the motor breaking free, slowing to a reversal or "
                    f"crossing zero torque); fitting again")
            third = _identify(spec, build(set(flagged), sensitive), say, threads, t_start)
            # On a short record the rest may not determine a key: then the standstills alone go.
            lost = [k for k, v in result.parameters.items()
                    if v["identified"] and not third.parameters.get(k, {}).get("identified")]
            if lost:
                say(f"note: without those samples the records do not determine {', '.join(lost)}; the fit "
                    f"without the standstills alone is kept")
            else:
                result = third
        for label, still in flagged.items():
            result.diagnostics["records"][label]["standstill"]["first_fit_residual_ratio"] = still["residual_ratio"]
        return result


def _identify(spec: IdentifySpec, models: list, say, threads, t_start) -> IdentificationResult:
    """Steps 2–6 of the module's procedure on the experiments' models (holdouts among them)."""
    fitted = [m for m in models if not m.exp.holdout]
    keys = candidate_keys(spec, fitted)
    timing: dict = {}
    problem = Problem(fitted, keys, threads, step=spec.options["jacobian_step"])
    first, start = _starting_values(problem, fitted, keys, timing, say)

    z = problem.z_of(start)
    refine = spec.options["refine_step"]
    _resolve_steps(problem, z, refine, timing, say)
    problem.residual_at(z)
    problem.reweight(z)   # first weights: each signal at its own scale at the start (never below its noise)

    z, order, kept, dropped = _select_keys(problem, fitted, keys, z, spec.options["model_error"], timing, say)
    z, J, kept, dropped, passes = _fit_passes(problem, keys, z, order, kept, dropped, spec.options, timing, say)
    iterations, nfev, converged, message = passes
    steps, refined = _resolve_steps(problem, z, refine, timing, say)
    if refined:
        # The optimum's servo needs a finer step than the start's (a lighter or stickier motor): fit again there.
        fit_s = timing["fit_s"]
        z, J, kept, dropped, passes = _fit_passes(problem, keys, z, order, kept, dropped, spec.options, timing, say)
        timing["fit_s"] += fit_s
        iterations, nfev = iterations + passes[0], nfev + passes[1]
        converged, message = passes[2], passes[3]

    z, r, noise, cov, cols, s2, parameters, numerics = _uncertainty(problem, spec, keys, z, J, kept, dropped, timing)
    cost = 0.5 * float(r @ r)
    values = problem.values(z)
    diagnostics, warnings = residual_diagnostics(fitted, r)
    moves = _step_moves(fitted, parameters)
    for m, step in zip(fitted, steps):
        key, move = max(moves[m.label].items(), key=lambda item: item[1], default=(None, 0.0))
        if move > STEP_MOVE_LIMIT:
            warnings.append(f"record {m.label}: twice the replay's plant steps ({step['refined']} per tick) move {key} "
                            f"by {move:.3g} statistical standard errors, which its statistical interval does not "
                            f"hold (the total interval's 'numerics: solver.substeps' term does); give "
                            f"\"solver.substeps\" = {step['refined']} or more in the experiment's set")
    for line in warnings:
        say(f"warning: {line}")
    for m, step, found in zip(fitted, steps, problem.band_sensitive(numerics)):
        diagnostics.setdefault(m.label, {})["step"] = {**step, "estimate_move": moves[m.label]}
        if m.standstill_left_out and "standstill" in diagnostics[m.label]:
            diagnostics[m.label]["standstill"]["band_sensitive"] = {
                "samples": found.tolist(), "times": m.t[found[found < m.t.size]].tolist(),
                "rule": f"compared samples a sign band {spec.options['numerics_uncertainty']:g} times wider or "
                        f"narrower moves by more than {BAND_SENSITIVE_NOISE:g} of a signal's noise, at this optimum"}
        moved = {name: v for name, v in step["channels"].items() if v["ratio"] > 1.0}
        if moved:
            name, v = max(moved.items(), key=lambda item: item[1]["ratio"])
            how = (f"more steps did not converge it (at most {MOST_RESOLVING_SUBSTEPS} per tick)" if refine else
                   f"give \"solver.substeps\" = {step['refined']} in the experiment's set, or options.refine_step")
            say(f"note: {m.label}: the replay's plant step does not resolve this record: {step['refined']} steps "
                f"per tick move {name} by {v['rms_change']:.3g} {v['unit']} RMS, {v['ratio']:.3g} times its noise "
                f"(a steep zero-speed friction slope against the motor's inertia); {how}")
    noise_json = {"method": "per-signal noise from its residual, corrected for the fit's projection: the "
                            "processing's correlation of white noise or an autoregressive one (lower BIC), in a "
                            "sandwich covariance; Student t quantile at the effective sample size",
                  "dof": noise.dof, "quantile": noise.quantile,
                  "signals": {f"{m.label}/{c.channel.name}": g for (m, c), g in zip(problem.channel_list(),
                                                                                    noise.groups)}}
    unidentifiable = {k: held_reason(v, k) for k, v in dropped.items()}

    plant_values = {k.key: values[k.key] for k in keys if not k.offset and k.key in kept}
    source = f"identified from {spec.path.name}"
    identified = with_overrides(spec.base, plant_values, origin=source) if plant_values else spec.base
    identified = identified.replace(source=source) if plant_values else identified

    residuals, weights, arrays, validation = _replays(models, keys, values, spec.base, identified, threads, timing,
                                                      refine)
    jt = problem.jacobian_times
    timing.update({"total_s": time.perf_counter() - t_start, "jacobians": len(jt),
                   "jacobian_s_median": float(np.median(jt)) if jt else None, "cases": problem.cases,
                   "function_evaluations": nfev})
    derived = {}
    for label, p in (("prior", spec.base), ("identified", identified)):
        d = p.derived()
        derived[label] = {"resonance_frequency_hz": d.resonance_frequency,
                          "antiresonance_frequency_hz": d.antiresonance_frequency,
                          "motor_side_inertia": d.motor_side_inertia,
                          "total_inertia_at_motor": d.total_inertia_at_motor}
    derived["residual_variance"] = s2
    return IdentificationResult(
        spec=spec, prior=spec.base, identified=identified, parameters=parameters, noise_model=noise_json,
        diagnostics={"alpha": DIAGNOSTIC_ALPHA, "records": diagnostics, "warnings": warnings,
                     "passed": not warnings},
        correlation={"keys": kept, "matrix": correlation(cov).tolist() if cols else []},
        residuals=residuals, cost=cost, iterations=int(iterations), converged=bool(converged), message=str(message),
        unidentifiable=unidentifiable, validation=validation, first_stage=first, weights=weights, timing=timing,
        arrays=arrays, derived=derived,
        records={m.label: {"samples": int(m.record.t.size), "sample_rate_hz": m.record.fs,
                           "resample": m.record.resample} for m in models})


def _step_moves(fitted: list, parameters: dict) -> dict:
    """Per record, how far twice its replay's plant steps move each estimated key, in statistical standard
    errors (the ``numerics: solver.substeps@label`` part of its total interval over its ``std_error``)."""
    out = {}
    for m in fitted:
        part = f"numerics: solver.substeps@{m.label}"
        out[m.label] = {k: v["uncertainty_parts"][part] / v["std_error"] for k, v in parameters.items()
                        if v["identified"] and v["std_error"] and part in v["uncertainty_parts"]}
    return out


def _resolve_steps(problem: Problem, z: np.ndarray, refine: bool, timing: dict, say) -> tuple[list[dict], bool]:
    """The replays' plant steps at z (:meth:`~sgcmg.studies.identify.estimation.Problem.resolve_steps`), a line
    for each record whose step was refined; returns the step entries and whether any step was refined."""
    t0 = time.perf_counter()
    before = [m.fixed.solver.substeps for m in problem.models]
    steps = problem.resolve_steps(z, refine)
    timing["step_check_s"] = timing.get("step_check_s", 0.0) + time.perf_counter() - t0
    refined = False
    for m, n, step in zip(problem.models, before, steps):
        if step["substeps"] != n:
            refined = True
            first = step["checked"][0]
            say(f"{m.label}: replayed at {step['substeps']} plant steps per tick: from {n}, twice as many moved "
                f"{first['channel']} by {first['ratio']:.3g} times its noise (options.refine_step)")
    return steps, refined


def _starting_values(problem: Problem, fitted: list, keys: list[KeyInfo], timing: dict, say) -> tuple[dict, dict]:
    """Step 3, the first stage: starting values where a closed form exists.

    Each experiment's estimates (clipped to the keys' bounds) are taken only where they make the replay
    match the records better than the values before them.  Sets each key's ``start``; returns the
    first-stage entries ``{experiment: {"estimates", "used", "detail"}}`` and the start (key → value).

    Raises
    ------
    RuntimeError
        The replay of an experiment with the prior stops.
    """
    names = [k.key for k in keys]
    free_set = set(names)
    t0 = time.perf_counter()
    start = {k.key: k.prior for k in keys}
    r = problem.residual_at(problem.z_of(start))
    if problem.failures:
        label, why = problem.failures[0]
        raise RuntimeError(f"the replay of {label} with the prior stopped: {why}")
    cost = float(r @ r)
    first = {}
    for m in fitted:
        est, detail = first_stage(m, m.fixed, free_set)
        est = {k: min(max(v, keys[names.index(k)].lo), keys[names.index(k)].hi)
               for k, v in est.items() if k in free_set and math.isfinite(v)}
        entry = {"estimates": est, "used": False,
                 "detail": jsonable({k: v for k, v in detail.items() if k not in ("freq", "H", "coherence")})}
        if est:
            trial = {**start, **est}
            r = problem.residual_at(problem.z_of(trial))
            if not problem.failures and float(r @ r) < cost:
                start, cost, entry["used"] = trial, float(r @ r), True
            problem.failures.clear()
        first[m.label] = entry
    for k in keys:
        k.start = start[k.key]
    timing["first_stage_s"] = time.perf_counter() - t0
    used = {k: v for m in first.values() if m["used"] for k, v in m["estimates"].items() if "@" not in k}
    say(f"first stage: {', '.join(f'{k}={v:.4g}' for k, v in used.items()) or 'none used'}")
    return first, start


def _select_keys(problem: Problem, fitted: list, keys: list[KeyInfo], z: np.ndarray, model_error: float,
                 timing: dict, say) -> tuple[np.ndarray, list[int], list[str], dict]:
    """Step 4, the keys to fit: identifiability at the start, requested keys first, then the offsets, then
    the plant nuisances (:func:`~sgcmg.studies.identify.estimation.priority_order`).

    Keys the simulation sees only in combination
    (:func:`~sgcmg.studies.identify.estimation.structural_confounding`) are held first; of the others only
    confounding decides here, at the weights floored at ``model_error`` (the weights still hold the prior's
    misfit); whether a key is determined well enough is judged at the optimum (:func:`_fit_passes`).
    Returns (z with the held keys at their prior, the judging order of the keys' indices without the
    structural ones, the kept key names, ``{held key: selection entry}``).
    """
    names = [k.key for k in keys]
    t0 = time.perf_counter()
    all_idx = list(range(len(keys)))
    order = priority_order(keys)
    structural = structural_confounding(fitted, keys, order)
    order = [i for i in order if names[i] not in structural]
    J = problem.jacobian(z, all_idx, ANALYSIS_STEP)
    floor = problem.floor_rows(model_error)
    kept, dropped = select_identifiable((J * floor[:, None])[:, order], [names[i] for i in order],
                                        undetermined_se=math.inf)
    dropped = {**structural, **dropped}
    timing["identifiability_s"] = time.perf_counter() - t0
    z = z.copy()
    for name in dropped:
        z[names.index(name)] = 0.0   # at its prior
    say(f"fitting {len(kept)} keys ({', '.join(kept)}); left at the prior: {', '.join(dropped) or 'none'}")
    return z, order, kept, dropped


def _fit_passes(problem: Problem, keys: list[KeyInfo], z: np.ndarray, order: list[int], kept: list[str],
                dropped: dict, options: dict, timing: dict, say):
    """Step 5, the fit: passes of least squares over the kept keys and reweighting (at most
    :data:`MAX_PASSES`, until no weight changes by more than :data:`WEIGHT_SETTLED`, or one pass without
    ``options.reweight``), first without the plant nuisances (from the start's weights, then once more from
    that optimum with the noise's weights) and then with them from there; then the
    identifiability judged again at the optimum; a key these records cannot determine there goes back to
    its prior and the fit is run once more.

    Returns (z, the central-difference Jacobian of every key at z, the kept key names, the held keys with
    their entries, (iterations, function evaluations, converged, message)).
    """
    names = [k.key for k in keys]
    all_idx = list(range(len(keys)))
    dropped = dict(dropped)
    free = [names.index(k) for k in kept]
    t0 = time.perf_counter()
    iterations, nfev = 0, 0
    converged, message = False, ""

    def passes(z, free):
        nonlocal iterations, nfev, converged, message
        for _ in range(MAX_PASSES):
            if not free:
                break
            z, sol = problem.solve(z, free, options["max_evaluations"])
            iterations += sol.njev or 0
            nfev += sol.nfev
            converged, message = sol.status > 0, sol.message
            say(f"pass: cost {sol.cost:.6g} after {sol.nfev} evaluations ({message})")
            if not options["reweight"] or problem.reweight(z) < WEIGHT_SETTLED:
                break
        return z

    # The plant nuisances join from the optimum of the others: freed at once from the start, the friction
    # keys can trade an encoder channel's misfit against the torque's, and the reweighting then settles on
    # that trade as if it were the records' noise (a stationary point whose weighted cost is the samples').
    first = [i for i in free if keys[i].role != "nuisance"]
    # Weighted by the start's misfit, an exact channel is held so loosely that the optimiser can stop short of
    # its optimum and the reweighting settle there; so the first stage is fitted once more from its optimum
    # with the noise's weights.
    z = passes(z, first)
    problem.weights_at_noise()
    z = passes(z, first)
    for attempt in range(2):
        z = passes(z, free)
        # Identifiability again at the optimum: a key that these records cannot determine there goes back.
        J = problem.jacobian(z, all_idx, ANALYSIS_STEP)
        floor = problem.floor_rows(options["model_error"])
        kept2, dropped2 = select_identifiable((J * floor[:, None])[:, order], [names[i] for i in order])
        newly = [k for k in kept if k in dropped2]
        if not newly or attempt == 1:
            break
        for name in newly:
            z[names.index(name)] = 0.0
            dropped[name] = dropped2[name]
        kept = [k for k in kept if k not in newly]
        free = [names.index(k) for k in kept]
    timing["fit_s"] = time.perf_counter() - t0
    if not free:
        converged, message = True, "no key these records determine: the prior is kept"
    return z, J, kept, dropped, (iterations, nfev, converged, message)


def _uncertainty(problem: Problem, spec: IdentifySpec, keys: list[KeyInfo], z: np.ndarray, J: np.ndarray,
                 kept: list[str], dropped: dict, timing: dict):
    """Step 6, the estimates' uncertainty at the optimum, after the last Gauss–Newton steps
    (:func:`~sgcmg.studies.identify.estimation.polish`).

    The statistical covariance from each signal's noise in its own residuals (an autoregressive process in
    a sandwich: :func:`~sgcmg.analysis.fitting.noise_model`; the fit's weights only balance the signals);
    the total adds the model-error term and the consider terms of the keys held at their prior (other than
    those without effect and the ``[consider]`` ones), of the friction sign bands (``numerics_uncertainty``
    above 1) and of the ``[consider]`` keys.  Returns (z, the weighted residuals at z, the noise model,
    the total covariance of the kept keys in their units, the kept keys' indices, the residual variance,
    ``{key: entry}`` of fit.json's ``parameters``).
    """
    names = [k.key for k in keys]
    all_idx = list(range(len(keys)))
    r = problem.residual_at(z)
    cols = [names.index(k) for k in kept]
    Jk = J[:, [all_idx.index(i) for i in cols]] if cols else np.zeros((r.size, 0))
    counts = problem.count_errors(z)
    noise = problem.noise(Jk, r, counts)
    z, r, J, Jk, noise, polished = polish(problem, z, r, J, Jk, noise, cols, all_idx, counts)
    timing["polish_steps"] = polished
    values = problem.values(z)
    _, s2 = covariance(Jk, r, at_least_weights=True) if cols else (None, 0.0)
    cov_stat = noise.covariance
    parts = {"model error": model_error_covariance(problem, Jk, spec.options["model_error"])} if cols else {}
    held = [names.index(k) for k, v in dropped.items() if v["reason"] != "no effect" and k not in spec.consider]
    factor, numerics = spec.options["numerics_uncertainty"], {}
    if cols:
        for col, i in zip(J[:, held].T, held):
            parts[f"prior: {names[i]}"] = consider(np.zeros_like(cov_stat), Jk, col[:, None],
                                                   spec.options["prior_uncertainty"])
        if factor > 1.0:
            numerics = problem.numerics_columns(z, factor)
            for name, sides in numerics.items():
                parts[f"numerics: {name}"] = larger_move(cov_stat, Jk, sides)
        t0 = time.perf_counter()
        for label, col in problem.step_columns(z).items():
            parts[f"numerics: solver.substeps@{label}"] = consider(np.zeros_like(cov_stat), Jk, col[:, None], 1.0)
        timing["step_check_s"] = timing.get("step_check_s", 0.0) + time.perf_counter() - t0
        for name, col in problem.consider_columns(z, spec.consider).items():
            parts[f"consider: {name}"] = consider(np.zeros_like(cov_stat), Jk, col[:, None], 1.0)
    cov_z = cov_stat + sum(parts.values()) if cols else cov_stat
    scales = np.array([keys[i].scale for i in cols])
    cov = cov_z * np.outer(scales, scales)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se_stat = np.sqrt(np.clip(np.diag(cov_stat), 0.0, None)) * scales
    part_se = {name: np.sqrt(np.clip(np.diag(c), 0.0, None)) * scales for name, c in parts.items()}
    parameters = {}
    for k in keys:
        entry = {"estimate": values[k.key], "prior": k.prior, "std_error": None, "ci95": None, "unit": k.unit,
                 "nuisance": k.nuisance, "identified": k.key in kept, "role": k.role,
                 "std_error_data": None, "start": k.start, "bounds": [k.lo, k.hi]}
        if k.key in kept:
            j = kept.index(k.key)
            est = values[k.key]
            entry.update({
                "std_error": float(se_stat[j]), "std_error_data": float(se_stat[j]), "interval": "statistical",
                "ci95": [est - float(noise.key_quantile[j]) * float(se_stat[j]),
                         est + float(noise.key_quantile[j]) * float(se_stat[j])],
                "quantile": float(noise.key_quantile[j]), "dof": float(noise.key_dof[j]),
                "std_error_total": float(se[j]), "ci95_total": [est - Z95 * float(se[j]), est + Z95 * float(se[j])],
                "uncertainty_parts": {"statistical": float(se_stat[j]),
                                      **{name: float(v[j]) for name, v in part_se.items()}}})
        parameters[k.key] = entry
    return z, r, noise, cov, cols, s2, parameters, numerics


def _replays(models: list, keys: list[KeyInfo], values: dict, prior: Params, identified: Params, threads,
             timing: dict, refine: bool = True):
    """Step 6, what the report shows and the validation: every experiment replayed by the prior and by the
    identified set (each holdout, with ``refine``, at the plant steps that resolve it at the identified set).

    Returns (``{experiment: {signal: RMS}}`` of the fitted experiments' residuals at the identified set,
    their weights, the report's arrays per experiment, ``{holdout: {recorded, prior, identified}}``
    gimbal-rate-error RMS).
    """
    t0 = time.perf_counter()
    prior_values = {k.key: k.prior for k in keys}
    holdouts = Problem([m for m in models if m.exp.holdout], keys, threads)
    if refine and holdouts.models:
        holdouts.resolve_steps(holdouts.z_of(values))
    report_problem = Problem(models, keys, threads)
    sims = report_problem.simulate([prior_values, values], raw=True)
    residuals, weights, arrays, validation = {}, {}, {}, {}
    for j, m in enumerate(models):
        prior_sim, ident_sim = sims[0][j], sims[1][j]
        arrays[m.label] = report_arrays(m, prior_sim, ident_sim, prior, identified, values)
        if m.exp.holdout:
            p_id = m.params(values)
            validation[m.label] = {
                "recorded": _holdout_metric(m, m.record.columns.get("gimbal_angle"), p_id),
                "prior": _holdout_metric(m, None if prior_sim[1] is None else prior_sim[1].get("gimbal_angle"), p_id),
                "identified": _holdout_metric(m, None if ident_sim[1] is None else ident_sim[1].get("gimbal_angle"),
                                              p_id)}
            continue
        if ident_sim[0] is not None:
            residuals[m.label] = {}
            for c in m.channels:
                off = values.get(c.offset, 0.0) if c.offset else 0.0
                d = (c.record - ident_sim[0][c.channel.name] - off)[c.mask]
                if d.size:
                    residuals[m.label][c.channel.name] = float(np.sqrt(np.mean(d**2)))
        weights[m.label] = {c.channel.name: {"noise": c.noise, "sigma": c.sigma, "per_sample_noise": c.raw_noise,
                                             "noise_source": c.noise_source, "unit": c.channel.unit}
                            for c in m.channels}
    timing["report_runs_s"] = time.perf_counter() - t0
    return residuals, weights, arrays, validation


def _holdout_metric(model: ExperimentModel, gimbal_angle: np.ndarray, p: Params) -> float | None:
    """RMS of (rate from gimbal_angle by central differences − gimbal_rate_cmd) after ``metrics.start``, rad/s."""
    rec = model.record
    if gimbal_angle is None or "gimbal_rate_cmd" not in rec.columns:
        return None
    ok = np.isfinite(gimbal_angle)
    if ok.sum() < 3:
        return None
    angle = gimbal_angle if ok.all() else np.interp(rec.t, rec.t[ok], gimbal_angle[ok])
    err = rate_from_angle(angle, rec.fs) - rec.columns["gimbal_rate_cmd"]
    start = p.metrics.start if p.metrics.start < 0.9 * rec.t[-1] else 0.5 * rec.t[-1]
    w = rec.t >= start
    return float(np.sqrt(np.mean(err[w] ** 2)))
