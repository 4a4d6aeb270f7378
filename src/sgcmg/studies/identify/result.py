"""What an identification returns: :class:`IdentificationResult`, the content of ``fit.json``, and the arrays
the report's figures are drawn from (:func:`report_arrays`).

The numbers are made by :mod:`~sgcmg.studies.identify.fit`; this module only
holds and lays them out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...analysis.fitting import rate_from_angle
from ...analysis.steady import gimbal_load_torque, steady_motor_torque
from ...models.two_inertia import state_matrices
from ...params import Params
from .first_stage import chirp_band, frf_of, plateau_table, twist_of
from .model import ExperimentModel
from .spec import IdentifySpec
from .static import LAWS

__all__ = ["IdentificationResult", "jsonable", "report_arrays", "law_branches"]


@dataclass
class IdentificationResult:
    """What an identification found: the identified set, the estimates with their uncertainty, the fit.

    Attributes
    ----------
    spec : IdentifySpec
    prior : Params
    identified : Params
        The prior with every estimated plant key replaced; provenance "identified from FILE".
    parameters : dict
        ``{key: {estimate, prior, start, bounds, unit, nuisance, identified, role, std_error,
        std_error_data, ci95}}`` for every key of the fit, SI (the key's unit).  For a key the fit did not
        determine (``identified`` false) the three uncertainty entries are None and the identified set
        keeps the prior's value.  For an identified key ``std_error`` (= ``std_error_data``) and ``ci95``
        (estimate ± ``quantile``·std_error) are statistical, the entry adding ``interval`` =
        "statistical", the Student t ``quantile`` and its ``dof``; ``std_error_total`` and
        ``ci95_total`` (estimate ± 1.96·std_error_total) add the model error and the consider terms,
        and ``uncertainty_parts`` gives each term's standard error (``statistical`` and one per term).
    correlation : dict
        ``{"keys": [...], "matrix": [[...]]}`` of the estimated keys.
    residuals : dict
        ``{experiment: {signal: RMS}}`` at the identified set (SI, the compared signals).
    cost : float
        Half the sum of squared weighted residuals at the optimum.
    iterations : int
        Least-squares iterations (Jacobian evaluations) over all passes.
    converged : bool
    message : str
        Why the optimiser stopped.
    unidentifiable : dict
        ``{key: reason}``.
    validation : dict
        ``{holdout experiment: {recorded, prior, identified}}`` gimbal-rate-error RMS, rad/s.
    first_stage : dict
        ``{experiment: {"estimates": {...}, "detail": {...}}}``.
    weights : dict
        ``{experiment: {signal: {noise, sigma, per_sample_noise, noise_source, unit}}}`` for every fitted
        (not held-out) experiment: ``noise`` the processed samples' standard deviation (the measurement
        noise after processing, never below the model error's share of the signal), ``sigma`` the weight
        the fit settled on, ``per_sample_noise`` the raw samples' noise, ``noise_source`` where that
        came from ("stated", "quantisation" or "estimated from the record"), all in ``unit``
        (:class:`~sgcmg.studies.identify.model.ChannelData`).
    timing : dict
        Wall times (s) of the stages, the Jacobian's and the case counts.
    arrays : dict
        Per experiment, what the report's figures are drawn from.
    derived : dict
        The two-inertia frequencies of the prior and identified sets.
    noise_model : dict
        The statistical intervals' noise: per signal its variance, AR model and effective samples.
    diagnostics : dict
        ``{"alpha", "records": {record: {"channels": ..., "consistency": ...}}, "warnings": [...],
        "passed"}`` (:func:`~sgcmg.studies.identify.diagnostics.residual_diagnostics`).
    records : dict
        ``{record: {"samples", "sample_rate_hz", "resample"}}``: ``resample`` what the resampling of a
        non-uniform ``t`` did (its step, samples, rows, gaps and note), else None.
    """

    spec: IdentifySpec
    prior: Params
    identified: Params
    parameters: dict
    correlation: dict
    residuals: dict
    cost: float
    iterations: int
    converged: bool
    message: str
    unidentifiable: dict
    validation: dict
    first_stage: dict
    weights: dict
    timing: dict
    arrays: dict = field(default_factory=dict, repr=False)
    derived: dict = field(default_factory=dict)
    noise_model: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    records: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The content of ``fit.json``."""
        out = {"parameters": self.parameters, "correlation": self.correlation, "residuals": self.residuals,
               "cost": self.cost, "iterations": self.iterations, "converged": self.converged,
               "message": self.message, "unidentifiable": self.unidentifiable}
        if self.validation:
            out["validation"] = self.validation
        out.update({"records": self.records, "noise_model": self.noise_model, "diagnostics": self.diagnostics,
                    "consider": self.spec.consider, "model_error": self.spec.options["model_error"]})
        out.update({"derived": self.derived, "first_stage": self.first_stage, "weights": self.weights,
                    "timing": self.timing, "file": str(self.spec.path), "base": self.spec.base_name,
                    "fit_requested": self.spec.fit, "options": self.spec.options,
                    "prior_uncertainty": self.spec.options["prior_uncertainty"],
                    "experiments": [{"label": e.label, "kind": e.kind.name, "file": str(e.file),
                                     "holdout": e.holdout, "locked_gimbal": e.locked_gimbal, "set": e.set,
                                     "cutoff_hz": e.cutoff_hz} for e in self.spec.experiments]})
        return out


def jsonable(detail):
    """A first-stage detail with arrays as lists and complex numbers left out (fit.json is JSON)."""
    if isinstance(detail, dict):
        return {k: jsonable(v) for k, v in detail.items() if not isinstance(v, np.ndarray) or v.dtype.kind != "c"}
    if isinstance(detail, (list, tuple)):
        return [jsonable(v) for v in detail]
    if isinstance(detail, np.ndarray):
        return detail.tolist()
    if isinstance(detail, (np.floating, np.integer)):
        return detail.item()
    return detail


def report_arrays(m: ExperimentModel, prior_sim, ident_sim, prior: Params, identified: Params, values: dict) -> dict:
    """What the report draws for one experiment: compared signals, and the kind's own curves."""
    out = {"t": m.t, "kind": m.kind.name, "holdout": m.exp.holdout, "channels": {}}
    for c in m.channels:
        off = values.get(c.offset, 0.0) if c.offset else 0.0
        entry = {"record": np.where(c.mask, c.record - off, np.nan), "unit": c.channel.unit}
        for label, sim in (("prior", prior_sim), ("identified", ident_sim)):
            entry[label] = None if sim[0] is None else sim[0][c.channel.name]
        out["channels"][c.channel.name] = entry
    kind = m.kind.name
    p_rec = m.fixed
    if kind == "friction":
        rows = plateau_table(m, p_rec)
        w = np.array([r["rate"] for r in rows]) if rows else np.zeros(0)
        grid = np.linspace(-1.1 * np.max(np.abs(w)), 1.1 * np.max(np.abs(w)), 401) if w.size else np.zeros(0)
        curves = {}
        for label, p in (("prior", prior), ("identified", identified)):
            load = gimbal_load_torque(p, grid)
            motor = steady_motor_torque(p, grid) - (load / p.derived().ratio if p.harmonic else load)
            curves[label] = {"bearing": np.asarray(load), "motor_side": np.asarray(motor)}
        d = p_rec.derived()
        t_off = values.get(f"sensors.torque_offset@{m.label}", 0.0)
        i_off = values.get(f"sensors.current_offset@{m.label}", 0.0)
        meas = {"rate": w}
        if rows and "flexspline_torque" in rows[0]:
            meas["bearing"] = np.array([r["flexspline_torque"] for r in rows]) - t_off
        if rows and "i_q" in rows[0]:
            load = meas.get("bearing", gimbal_load_torque(identified, w))
            meas["motor_side"] = (d.torque_constant * (np.array([r["i_q"] for r in rows]) - i_off)
                                  - (load / d.ratio if p_rec.harmonic else load))
        out["friction"] = {"grid": grid, "curves": curves, "measured": meas}
    if kind == "torque_twist":
        rec_pair = twist_of(m, p_rec)
        sim_pair = (twist_of(m, p_rec, ident_sim[1])
                    if ident_sim[1] is not None and "flexspline_torque" in ident_sim[1] else None)
        if rec_pair is not None:
            tw, T = rec_pair
            t_off = values.get(f"sensors.torque_offset@{m.label}", 0.0)
            lim = float(np.nanmax(np.abs(tw)))
            grid = np.linspace(-lim, lim, 401)
            laws = {label: law_branches(p, grid) for label, p in (("prior", prior), ("identified", identified))}
            out["torque_twist"] = {"record": (tw, T - t_off), "identified": sim_pair, "grid": grid, "laws": laws}
    if kind == "frequency_response" and p_rec.harmonic:
        frf_rec = frf_of(m, p_rec)
        frf_sim = frf_of(m, p_rec, ident_sim[1]) if ident_sim[1] is not None else None
        if frf_rec is not None:
            f = frf_rec["freq"]
            out["frf"] = {"record": frf_rec, "identified": frf_sim, "band_hz": list(chirp_band(m)),
                          "linear": {"prior": _linear_frf(prior, f), "identified": _linear_frf(identified, f)},
                          "resonance_hz": {"prior": prior.derived().resonance_frequency,
                                           "identified": identified.derived().resonance_frequency}}
    if m.exp.holdout and "gimbal_rate_cmd" in m.record.columns:
        cmd = m.record.columns["gimbal_rate_cmd"]
        err = {}
        for label, angle in (("recorded", m.record.columns.get("gimbal_angle")),
                             ("prior", None if prior_sim[1] is None else prior_sim[1].get("gimbal_angle")),
                             ("identified", None if ident_sim[1] is None else ident_sim[1].get("gimbal_angle"))):
            if angle is not None:
                err[label] = rate_from_angle(np.nan_to_num(angle), m.record.fs) - cmd
        out["holdout_error"] = {"t": m.record.t, "error": err}
    return out


def law_branches(p: Params, grid: np.ndarray) -> dict:
    """The flexspline torque (N·m) of ``p``'s own compliance law on the twist ``grid`` (rad, rising):
    ``{1.0: loading branch, −1.0: unloading branch}`` (the Dahl law's state followed along each branch from
    zero)."""
    law = LAWS[p.harmonic_drive.compliance_model]
    v = np.array([p.get(k) for k, _, _ in law.keys])
    up = law.torque(v, grid, np.ones(grid.size), np.diff(grid, prepend=grid[0]))
    down = grid[::-1]
    return {1.0: up, -1.0: law.torque(v, down, -np.ones(grid.size), np.diff(down, prepend=down[0]))[::-1]}


def _linear_frf(p: Params, freq: np.ndarray) -> np.ndarray:
    """Motor speed per motor torque of the linear two-inertia plant (rad/s per N·m), viscous friction only."""
    d = p.derived()
    A, B, C, _ = state_matrices(d.motor_side_inertia, d.load_inertia, p.harmonic_drive.stiffness, d.ratio,
                                c_m=p.motor.viscous_coeff + p.harmonic_drive.viscous_coeff,
                                c_l=p.bearing.viscous_coeff)
    s = 2j * np.pi * np.asarray(freq)
    eye = np.eye(A.shape[0])
    return np.array([(C[0] @ np.linalg.solve(si * eye - A, B))[0] for si in s])
