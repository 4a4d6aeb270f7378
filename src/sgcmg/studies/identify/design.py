"""Experiment design: what a planned campaign will identify, and how well, before the bench runs.

Each planned experiment is simulated with the prior and logged with the
planned sensor noise (:func:`~sgcmg.studies.identify.synthetic.synthesize`);
the replay of that record weights each compared signal by what is left at
the prior itself (the sensor noise and the encoder's quantisation as the
loop reacts to it), or by ``model_error`` times the signal's RMS where that
is more (the part of a real bench no model reproduces), and the Jacobian
through the kernel at the prior gives the Fisher information F = JᵀJ of the
campaign.  Keys are taken in the same
order and by the same rule as an identification
(:func:`~sgcmg.analysis.fitting.select_identifiable`); the expected statistical
standard errors are the square roots of the diagonal of F⁻¹·(Σ_g J_gᵀR_gJ_g)·F⁻¹
over the keys kept, R_g the correlation in time of each signal's residual at
the prior (its AR model, as a fit's statistical intervals take it; for white
residuals F⁻¹, the Cramér–Rao bound; an encoder's count errors as a fit takes
them), and the total ones are these widened by the keys held at their prior and
by the implementation's sign bands, as in an identification.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ...analysis.fitting import UNDETERMINED_SE, correlated_covariance, correlation, select_identifiable
from ...params import with_overrides
from .estimation import (
    ANALYSIS_STEP,
    Z95,
    Problem,
    candidate_keys,
    consider,
    held_reason,
    larger_move,
    priority_order,
    structural_confounding,
)
from .model import ExperimentModel, bench_params
from .records import load_record
from .spec import IdentifySpec
from .synthetic import synthesize

__all__ = ["design_plan", "plan_information", "PlanInformation", "noise_overrides"]


def noise_overrides(noise: dict) -> dict:
    """The ``[sensors]`` keys that log a record with the stated 1-sigma noise (i_q or i_d, flexspline_torque)."""
    out = {}
    current = noise.get("i_q", noise.get("i_d"))
    if current is not None:
        out["sensors.current_noise"] = current
    if "flexspline_torque" in noise:
        out["sensors.torque_noise"] = noise["flexspline_torque"]
    return out


@dataclasses.dataclass
class PlanInformation:
    """The linearisation of a plan at its prior: what :func:`design_plan` and the optimiser
    (:mod:`~sgcmg.studies.identify.optimise`) both read.

    Attributes
    ----------
    keys : list of KeyInfo
        Every candidate key (requested, sensor offsets, nuisance), in the problem's order.
    J : float[m, p]
        Central-difference Jacobian of the weighted residuals at the prior, z units (∂r/∂z, z = Δvalue/scale).
    numerics : dict
        The sign bands' residual columns, each band's (wider, narrower), for the consider covariance
        (:meth:`~.estimation.Problem.numerics_columns`; empty when ``numerics_uncertainty`` is 1).
    order : list of int
        The keys judged, in priority order, the structurally confounded ones left out.
    structural : dict
        The keys the simulation cannot tell apart whatever the record (:func:`structural_confounding`).
    experiments : list of dict
        Each planned test: label, kind, duration, signals, weights, options.
    cases, jacobian_s : int, float
        Kernel runs and the Jacobian's time.
    residual : float[m]
        The weighted residual the prior leaves of its own record (the planned noise, the encoders' flips).
    groups : list of slice
        Where each signal of each record lies in the residual.
    baselines : list of float arrays
        Per group, the correlation white measurement noise has after the processing.
    counts : list, optional
        Per group, an encoder's count errors of the prior's motion (:meth:`Problem.count_errors`), or None.
    """

    keys: list
    J: np.ndarray
    numerics: dict
    order: list
    structural: dict
    experiments: list
    cases: int
    jacobian_s: float | None
    residual: np.ndarray
    groups: list
    baselines: list
    counts: list | None = None

    @property
    def names(self) -> list[str]:
        """The candidate keys' names."""
        return [k.key for k in self.keys]

    def covariance(self, cols: list[int]) -> np.ndarray:
        """Expected statistical covariance of the keys ``cols`` estimated together (z units): each signal at its
        weight, correlated in time as the prior's residual of it is (:func:`correlated_covariance`), as a fit's
        statistical intervals take it."""
        return correlated_covariance(self.J[:, cols], self.residual, self.groups, self.baselines, self.counts)

    def widened(self, cov: np.ndarray, cols: list[int], held: list[int], prior_uncertainty: float) -> np.ndarray:
        """The covariance ``cov`` of the keys ``cols`` widened, as an identification's total intervals are, by the
        keys ``held`` at their prior (±``prior_uncertainty``, :func:`consider`) and by the sign bands, each band's
        side that moves them more (:func:`larger_move`)."""
        widened = consider(cov, self.J[:, cols], self.J[:, held], prior_uncertainty)
        return widened + sum((larger_move(cov, self.J[:, cols], sides) for sides in self.numerics.values()),
                             np.zeros_like(cov))

    def held(self, dropped: dict) -> list[int]:
        """The columns of the keys held at their prior that move the records (dropped for a reason other than
        having no effect)."""
        names = self.names
        return [names.index(k) for k, v in dropped.items() if v["reason"] != "no effect"]

    def selection(self) -> tuple[list[str], dict]:
        """(kept, dropped) keys by the identification's rule (:func:`select_identifiable`), the structural
        confounding among the dropped."""
        names = self.names
        kept, dropped = select_identifiable(self.J[:, self.order], [names[i] for i in self.order])
        return kept, {**self.structural, **dropped}


def plan_information(spec: IdentifySpec, *, say: Callable[[str], None] | None = None,
                     threads: int | None = None) -> PlanInformation:
    """Simulate each fitted experiment of a plan with the prior, log it with the planned noise, and
    linearise the campaign there (:class:`PlanInformation`)."""
    say = say or (lambda text: None)
    with tempfile.TemporaryDirectory(prefix="sgcmg-plan-") as tmp:
        models = []
        for exp in spec.fitted_experiments:
            path = Path(tmp) / f"{exp.index}-{exp.kind.name}.csv"
            p_bench = with_overrides(bench_params(spec.base, exp),
                                     {**noise_overrides(exp.noise), "sensors.noise_seed": exp.index},
                                     origin="planned noise")
            say(f"simulating planned experiment {exp.index} ({exp.kind.name})")
            synthesize(exp.kind.name, exp.options, p_bench, path, locked=exp.locked_gimbal)
            planned = dataclasses.replace(exp, file=path)
            models.append(ExperimentModel(planned, load_record(planned, p_bench, Path(tmp)), spec.base,
                                          exact_quantisation=spec.options["exact_quantisation"],
                                          model_error=spec.options["model_error"],
                                          leave_out_standstill=spec.options["standstill"] == "leave_out"))
        keys = candidate_keys(spec, models)
        names = [k.key for k in keys]
        problem = Problem(models, keys, threads, step=spec.options["jacobian_step"])
        z = np.zeros(len(keys))
        # The replay at the steps that resolve the records, as a fit's (the records are made at those).
        problem.resolve_steps(z)
        # What the prior leaves of its own record: the sensor noise, the encoder's flips, and at least the
        # model error's share of each signal.
        problem.reweight(z)
        order = priority_order(keys)
        structural = structural_confounding(models, keys, order)
        order = [i for i in order if names[i] not in structural]
        J = problem.jacobian(z, list(range(len(keys))), ANALYSIS_STEP)
        factor = spec.options["numerics_uncertainty"]
        numerics = problem.numerics_columns(z, factor) if factor > 1.0 else {}
        residual = problem.residual_at(z)
        counts = problem.count_errors(z)
    experiments = [{"label": m.label, "kind": m.kind.name, "duration_s": m.record.duration,
                    "signals": [c.channel.name for c in m.channels],
                    "weights": {c.channel.name: c.sigma for c in m.channels}, "options": m.exp.options}
                   for m in models]
    return PlanInformation(keys, J, numerics, order, structural, experiments, problem.cases,
                           problem.jacobian_times[-1] if problem.jacobian_times else None, residual,
                           problem.groups(), problem.processing_correlations(), counts)


def design_plan(spec: IdentifySpec, *, say: Callable[[str], None] | None = None, threads: int | None = None) -> dict:
    """Expected identifiability and standard errors of a plan (an :class:`IdentifySpec` read with ``plan=True``).

    Returns
    -------
    dict
        ``keys``: ``{key: {prior, unit, role, identifiable, std_error, relative_std_error, ci95, reason}}``;
        ``correlation``: ``{keys, matrix}``; ``experiments``: each planned test with its duration and
        signals; ``timing``.
    """
    t0 = time.perf_counter()
    info = plan_information(spec, say=say, threads=threads)
    keys, names = info.keys, info.names
    model_error = spec.options["model_error"]
    kept, dropped = info.selection()
    cols = [names.index(k) for k in kept]
    held = info.held(dropped)
    # Each signal weighted by the residual it is expected to keep (s² = 1), correlated as the prior's residual is.
    cov_data = info.covariance(cols) if cols else np.zeros((0, 0))
    cov_z = info.widened(cov_data, cols, held, spec.options["prior_uncertainty"])
    scales = np.array([keys[i].scale for i in cols])
    se = np.sqrt(np.clip(np.diag(cov_z), 0.0, None)) * scales
    se_data = np.sqrt(np.clip(np.diag(cov_data), 0.0, None)) * scales
    out_keys = {}
    for k in keys:
        entry = {"prior": k.prior, "unit": k.unit, "role": k.role, "identifiable": k.key in kept,
                 "std_error": None, "relative_std_error": None, "std_error_data": None, "ci95": None, "reason": None}
        if k.key in kept:
            j = kept.index(k.key)
            s = float(se[j])
            entry.update({"std_error": s, "relative_std_error": s / abs(k.prior) if k.prior else None,
                          "std_error_data": float(se_data[j]), "ci95": [k.prior - Z95 * s, k.prior + Z95 * s]})
            if s > UNDETERMINED_SE * k.scale:
                entry["identifiable"] = False
                held = 100 * spec.options["prior_uncertainty"]
                entry["reason"] = (f"determined only to ±{100 * s / k.scale:.0f} % of its prior once the keys held at "
                                   f"their prior are taken as uncertain (±{held:.0f} %)")
        else:
            entry["reason"] = held_reason(dropped[k.key], k.key)
        out_keys[k.key] = entry
    cov = cov_z * np.outer(scales, scales)
    return {
        "plan": str(spec.path), "base": spec.base_name, "keys": out_keys,
        "correlation": {"keys": kept, "matrix": correlation(cov).tolist()},
        "model_error": model_error, "prior_uncertainty": spec.options["prior_uncertainty"],
        "experiments": info.experiments,
        "timing": {"total_s": time.perf_counter() - t0, "cases": info.cases, "jacobian_s": info.jacobian_s},
    }
