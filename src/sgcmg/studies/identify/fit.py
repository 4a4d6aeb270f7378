"""The identification: first stage, identifiability, output-error fit through the kernel, uncertainty, validation.

1. Every record is read and checked; each experiment becomes an
   :class:`~sgcmg.studies.identify.model.ExperimentModel` (the bench's servo
   replaying the record's input).
2. The keys: those the file asks for (or each kind's defaults), the sensor
   offsets of the compared currents and torques (nuisance), and the plant
   keys each kind's replay cannot hold at a wrong prior (nuisance).
3. A first stage that needs no simulation gives starting values where the
   physics has a closed form (:mod:`~sgcmg.studies.identify.first_stage`).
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
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..._jit import vectorized
from ...analysis.fitting import correlation, covariance, noise_model, rate_from_angle, select_identifiable
from ...analysis.steady import gimbal_load_torque, steady_motor_torque
from ...models.harmonic_drive import flexspline_torque
from ...models.two_inertia import state_matrices
from ...params import ParameterError, Params, with_overrides
from ...params.schema import SECTIONS, field_info
from ...sim.engine import simulate_batch
from ...sim.pack import pack_params
from .diagnostics import ALPHA as DIAGNOSTIC_ALPHA
from .diagnostics import residual_diagnostics
from .first_stage import chirp_band, first_stage, frf_of, plateau_table, twist_of
from .kinds import default_keys, nuisance_keys
from .model import ExperimentModel, bench_params
from .records import load_record
from .spec import IdentifySpec
from .static import StaticResult, identify_static

__all__ = ["KeyInfo", "IdentificationResult", "Problem", "identify_spec", "consider", "priority_order",
           "structural_confounding", "DEFAULT_BOUND_FACTOR", "ANALYSIS_STEP"]

#: Default bounds: the schema's range, and within a factor of the prior each way.
DEFAULT_BOUND_FACTOR = 10.0
#: Weights are taken as settled when none changes by more than this fraction between passes.
WEIGHT_SETTLED = 0.1
#: Most passes of reweighting and fitting.
MAX_PASSES = 3
#: Step of the Jacobians that decide identifiability and give the covariance, as a fraction of each
#: key's scale: small enough that keys whose effects are one (two friction terms at the motor) give
#: columns that are one, though friction makes the replay strongly nonlinear.
ANALYSIS_STEP = 0.01
#: Most Gauss–Newton steps after the optimiser, and the step (as a fraction of each statistical standard
#: error) below which the estimate counts as at its optimum.
POLISH_STEPS = 2
POLISH_TOLERANCE = 0.1
#: The implementation choices whose uncertainty widens the intervals (``numerics_uncertainty``): the
#: zero-speed bands of the friction and hysteresis signs.
NUMERICS_KEYS = ("solver.twist_rate_band", "solver.motor_speed_band", "solver.bearing_speed_band")
#: 95 % two-sided quantile of the normal distribution.
Z95 = 1.959963984540054

flexspline_torque_array = vectorized(flexspline_torque)


@dataclass
class KeyInfo:
    """A key the fit may estimate.

    Attributes
    ----------
    key : str
    prior : float
        Value in the prior (0 for a sensor offset).
    start : float
        Starting value (the first stage's, or the prior).
    scale : float
        Unit of the fit's normalised parameter z = (value − prior)/scale.
    lo, hi : float
        Bounds.
    unit : str
    role : str
        'requested' (the file's ``fit`` or a kind's default), 'offset' (sensor offset, nuisance)
        or 'nuisance' (a plant key the replay needs free).
    """

    key: str
    prior: float
    start: float
    scale: float
    lo: float
    hi: float
    unit: str
    role: str

    @property
    def nuisance(self) -> bool:
        """Whether the key is estimated only so that the replay fits (role 'offset' or 'nuisance'), not asked for."""
        return self.role != "requested"

    @property
    def offset(self) -> bool:
        """Whether the key is a sensor offset (estimated on the records, not a parameter of the servo)."""
        return self.role == "offset"


def _zero_scale(key: str, p: Params) -> float:
    """A scale for a key whose prior is 0, from the servo's own magnitudes."""
    d = p.derived()
    unit = field_info(SECTIONS[key.split(".")[0]], key.split(".", 1)[1]).unit
    t_peak = d.torque_constant * d.current_limit
    w_max = d.voltage_limit / (p.motor.pole_pairs * p.motor.flux_linkage)
    return {"N·m": 0.01 * t_peak, "N·m·s/rad": 0.01 * t_peak / w_max, "N·m/rad": 0.01 * t_peak * 1e3,
            "N·m/rad^alpha": 0.01 * p.harmonic_drive.stiffness * 0.01, "kg·m²": d.motor_side_inertia,
            "-": 0.01, "A": 0.01 * d.current_limit}.get(unit, 1.0)


def _plant_key(key: str, role: str, p: Params, bounds: dict, start: float | None = None) -> KeyInfo:
    section, name = key.split(".", 1)
    info = field_info(SECTIONS[section], name)
    prior = float(p.get(key))
    scale = abs(prior) if prior != 0.0 else _zero_scale(key, p)
    if key in bounds:
        lo, hi = bounds[key]
    else:
        lo = -math.inf if info.lo is None else info.lo
        hi = math.inf if info.hi is None else info.hi
        if prior > 0.0:
            lo, hi = max(lo, prior / DEFAULT_BOUND_FACTOR), min(hi, prior * DEFAULT_BOUND_FACTOR)
        else:
            lo, hi = max(lo, prior - DEFAULT_BOUND_FACTOR * scale), min(hi, prior + DEFAULT_BOUND_FACTOR * scale)
    if info.lo_open and lo <= info.lo:
        lo = info.lo + 1e-9 * scale
    begin = prior if start is None else start
    return KeyInfo(key, prior, min(max(begin, lo), hi), scale, lo, hi, info.unit, role)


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

    def to_json(self) -> dict:
        """The content of ``fit.json``."""
        out = {"parameters": self.parameters, "correlation": self.correlation, "residuals": self.residuals,
               "cost": self.cost, "iterations": self.iterations, "converged": self.converged,
               "message": self.message, "unidentifiable": self.unidentifiable}
        if self.validation:
            out["validation"] = self.validation
        out.update({"noise_model": self.noise_model, "diagnostics": self.diagnostics,
                    "consider": self.spec.consider, "model_error": self.spec.options["model_error"]})
        out.update({"derived": self.derived, "first_stage": self.first_stage, "weights": self.weights,
                    "timing": self.timing, "file": str(self.spec.path), "base": self.spec.base_name,
                    "fit_requested": self.spec.fit, "options": self.spec.options,
                    "prior_uncertainty": self.spec.options["prior_uncertainty"],
                    "experiments": [{"label": e.label, "kind": e.kind.name, "file": str(e.file),
                                     "holdout": e.holdout, "locked_gimbal": e.locked_gimbal, "set": e.set,
                                     "cutoff_hz": e.cutoff_hz} for e in self.spec.experiments]})
        return out


def _jsonable(detail):
    """A first-stage detail with arrays as lists and complex numbers left out (fit.json is JSON)."""
    if isinstance(detail, dict):
        return {k: _jsonable(v) for k, v in detail.items() if not isinstance(v, np.ndarray) or v.dtype.kind != "c"}
    if isinstance(detail, (list, tuple)):
        return [_jsonable(v) for v in detail]
    if isinstance(detail, np.ndarray):
        return detail.tolist()
    if isinstance(detail, (np.floating, np.integer)):
        return detail.item()
    return detail


class Problem:
    """The joint output-error problem of the fitted experiments over a list of keys.

    Parameters
    ----------
    models : list of ExperimentModel
        The fitted experiments.
    keys : list of KeyInfo
    threads : int, optional
        Kernel threads (default: one per core).
    """

    def __init__(self, models: list, keys: list, threads: int | None = None, step: float = 0.01):
        self.models = models
        self.keys = keys
        self.index = {k.key: i for i, k in enumerate(keys)}
        self.threads = threads
        self.step = step
        self.cases = 0
        self.jacobian_times: list[float] = []
        self.failures: list = []
        self._cache: dict = {}

    # -- values ------------------------------------------------------------------------

    def values(self, z: np.ndarray) -> dict:
        """Key → value of the normalised parameters z."""
        return {k.key: k.prior + zi * k.scale for k, zi in zip(self.keys, z)}

    def z_of(self, values: dict) -> np.ndarray:
        """The normalised parameters z = (value − prior)/scale of ``values`` (key → value), in the order of
        ``keys``."""
        return np.array([(values[k.key] - k.prior) / k.scale for k in self.keys])

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of z, from each key's ``lo`` and ``hi``."""
        return (np.array([(k.lo - k.prior) / k.scale for k in self.keys]),
                np.array([(k.hi - k.prior) / k.scale for k in self.keys]))

    # -- simulation -------------------------------------------------------------------

    def simulate(self, candidates: list[dict], models: list | None = None, raw: bool = False) -> list[list]:
        """Processed signals of every model for every candidate (key → value dicts).

        One :func:`simulate_batch` call per tick schedule, all candidates and experiments in it (the
        shorter experiments run to the longest one's end and are cut).  Returns ``out[c][m]``: the
        processed dict of model m under candidate c, or None where the run stopped early; with
        ``raw`` the pair (processed, logged signals).
        """
        models = self.models if models is None else models
        out = [[None] * len(models) for _ in candidates]
        groups: dict = {}
        for j, m in enumerate(models):
            groups.setdefault(m.group, []).append(j)
        for members in groups.values():
            duration = max(models[j].duration for j in members)
            params, where = [], []
            for c, values in enumerate(candidates):
                for j in members:
                    params.append(models[j].params(values))
                    where.append((c, j))
            signals = sorted({s for j in members for s in models[j].signals})
            results = simulate_batch(params, duration, signals=signals, threads=self.threads)
            self.cases += len(params)
            for (c, j), res in zip(where, results):
                processed = models[j].process(res)
                if processed is None:
                    self.failures.append((models[j].label, res.message))
                if raw:
                    logged = None
                    if processed is not None:
                        n = models[j].n
                        logged = models[j].log({k: v[:n] for k, v in res.signals.items() if k != "t"},
                                               res.params.sensors.current_loop_offset)
                    out[c][j] = (processed, logged)
                else:
                    out[c][j] = processed
        return out

    def residual(self, processed: list, values: dict) -> np.ndarray:
        """The weighted residuals (record − simulation − offset)/σ of every fitted experiment, concatenated:
        ``processed[m]`` the processed signals of model m (None for a run that stopped), ``values`` key → value
        (the sensor offsets among them); :meth:`~sgcmg.studies.identify.model.ExperimentModel.residuals` per model.
        """
        return np.concatenate([m.residuals(s, values) for m, s in zip(self.models, processed)])

    def residual_at(self, z: np.ndarray) -> np.ndarray:
        """The weighted residuals at the normalised parameters z (:meth:`residual` of one simulation), the last
        z's kept so that the optimiser's repeated calls at one point simulate once.
        """
        key = z.tobytes()
        if key not in self._cache:
            values = self.values(z)
            self._cache = {key: self.residual(self.simulate([values])[0], values)}
        return self._cache[key]

    def jacobian(self, z: np.ndarray, free: list[int], step: float | None = None, central: bool = True) -> np.ndarray:
        """∂r/∂z of the keys ``free`` at z through the kernel (all cases in one batch per schedule).

        Central differences of ``step`` (default the problem's), or forward differences from the
        residual at z (half the runs; what the optimiser uses, the replay being smooth); one-sided
        where a bound or a stopped run leaves one side.  Analytic for the sensor offsets.
        """
        t0 = time.perf_counter()
        h = self.step if step is None else step
        lb, ub = self.bounds
        plant = [i for i in free if not self.keys[i].offset]
        here = self.values(z)
        cands, where = [], {}
        for i in plant:
            ends = []
            for sign in ((1.0, -1.0) if central else (1.0,)):
                zz = z.copy()
                zz[i] = min(z[i] + h, ub[i]) if sign > 0 else max(z[i] - h, lb[i])
                if zz[i] == z[i]:   # at a bound: step the other way
                    zz[i] = max(z[i] - h, lb[i]) if sign > 0 else min(z[i] + h, ub[i])
                ends.append(len(cands))
                cands.append(self.values(zz))
            where[i] = ends
        sims = self.simulate(cands) if cands else []
        r0 = self.residual_at(z)
        J = np.zeros((r0.size, len(free)))
        for col, i in enumerate(free):
            k = self.keys[i]
            if k.offset:
                J[:, col] = self._offset_column(k.key) * k.scale
                continue
            points = [(cands[c][k.key], self.residual(sims[c], cands[c]))
                      for c in where[i] if all(x is not None for x in sims[c])]
            if len(points) == 2 and points[0][0] != points[1][0]:
                (v1, r1), (v2, r2) = points
            elif points:
                (v1, r1), (v2, r2) = points[0], (here[k.key], r0)
            else:
                continue
            J[:, col] = (r1 - r2) / (v1 - v2) * k.scale
        self.jacobian_times.append(time.perf_counter() - t0)
        return J

    def _offset_column(self, key: str) -> np.ndarray:
        parts = []
        for m in self.models:
            for c in m.channels:
                n = int(c.mask.sum())
                parts.append(np.full(n, -1.0 / c.sigma) if c.offset == key else np.zeros(n))
        return np.concatenate(parts)

    # -- fitting -----------------------------------------------------------------------

    def solve(self, z0: np.ndarray, free: list[int], max_nfev: int):
        """least_squares over the keys ``free`` from z0 (the others held); returns (z, OptimizeResult)."""
        lb, ub = self.bounds
        lo, hi = lb[free], ub[free]
        width = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        x0 = np.clip(z0[free], lo + 1e-9 * width, hi - 1e-9 * width)

        def full(x):
            z = z0.copy()
            z[free] = x
            return z

        sol = least_squares(lambda x: self.residual_at(full(x)), x0,
                            jac=lambda x: self.jacobian(full(x), free, central=False),
                            bounds=(lo, hi), method="trf", x_scale=1.0, xtol=1e-3, ftol=1e-5, gtol=1e-8,
                            max_nfev=max_nfev)
        return full(sol.x), sol

    def numerics_columns(self, z: np.ndarray, factor: float, named: bool = False):
        """The change of the residuals when each sign band of the friction laws is ``factor`` times wider
        rather than narrower (half the difference): one column per band, for the consider covariance.

        How the sign of a friction law is taken at zero speed is a choice of each implementation of the
        model (here ``sat(v/band)``); another choice moves the estimates by what these columns say.
        """
        here = self.values(z)
        cands = []
        for key in NUMERICS_KEYS:
            band = self.models[0].fixed.get(key)
            cands += [{**here, key: band * factor}, {**here, key: band / factor}]
        sims = self.simulate(cands)
        cols = {}
        for key, c in zip(NUMERICS_KEYS, range(0, len(cands), 2)):
            if all(x is not None for x in sims[c]) and all(x is not None for x in sims[c + 1]):
                cols[key] = 0.5 * (self.residual(sims[c], cands[c]) - self.residual(sims[c + 1], cands[c + 1]))
        if named:
            return cols
        return np.column_stack(list(cols.values())) if cols else np.zeros((self.residual_at(z).size, 0))

    def consider_columns(self, z: np.ndarray, sigmas: dict) -> dict:
        """The change of the weighted residuals when each considered key moves by one sigma (half the
        difference of ±1 sigma; one-sided where the key's range or a stopped run leaves one side).

        Returns ``{key: column}``; a key whose replays both fail is left out.
        """
        here = self.values(z)
        cands, where = [], {}
        for key, sigma in sigmas.items():
            prior = float(self.models[0].fixed.get(key))
            ends = []
            for v in (prior + sigma, prior - sigma):
                try:
                    for m in self.models:
                        m.params({key: v})
                except ParameterError:
                    continue
                ends.append((v, len(cands)))
                cands.append({**here, key: v})
            where[key] = (prior, sigma, ends)
        sims = self.simulate(cands) if cands else []
        r0 = self.residual_at(z)
        cols = {}
        for key, (prior, sigma, ends) in where.items():
            pts = [(v, self.residual(sims[c], cands[c])) for v, c in ends if all(x is not None for x in sims[c])]
            if len(pts) == 2:
                cols[key] = (pts[0][1] - pts[1][1]) / (pts[0][0] - pts[1][0]) * sigma
            elif pts:
                cols[key] = (pts[0][1] - r0) / (pts[0][0] - prior) * sigma
        return cols

    def floor_rows(self, model_error: float) -> np.ndarray:
        """Per residual row, σ/max(σ, model_error·RMS): rows of the Jacobian rescaled to weights that
        never go below the model error's share of each signal.

        Which keys the records can tell apart is judged at these weights: a key whose effect a model
        error of that size could produce is confounded, however small the sensor noise.
        """
        parts = []
        for m in self.models:
            for c in m.channels:
                rms = float(np.sqrt(np.mean(c.record[c.mask] ** 2))) if c.mask.any() else 0.0
                parts.append(np.full(int(c.mask.sum()), c.sigma / max(c.sigma, model_error * rms, 1e-300)))
        return np.concatenate(parts) if parts else np.zeros(0)

    def channel_list(self) -> list:
        """(model, channel) of each group of :meth:`groups`, in order."""
        return [(m, c) for m in self.models for c in m.channels]

    def groups(self) -> list:
        """Where each signal of each record lies in the residual vector (slices, each in time order)."""
        out, first = [], 0
        for m in self.models:
            for _, sl in m.channel_slices():
                out.append(slice(first + sl.start, first + sl.stop))
            first += m.size
        return out

    def channel_rms(self, z: np.ndarray) -> list[list[float]]:
        """RMS of each channel's weighted residual at z, per model."""
        r = self.residual_at(z)
        out, k = [], 0
        for m in self.models:
            row = []
            for _, sl in m.channel_slices():
                seg = r[k + sl.start:k + sl.stop]
                row.append(float(np.sqrt(np.mean(seg**2))) if seg.size else 0.0)
            k += m.size
            out.append(row)
        return out

    def reweight(self, z: np.ndarray) -> float:
        """Weight each channel by max(its noise, its residual RMS at z); returns the largest relative change."""
        rms = self.channel_rms(z)
        change = 0.0
        for m, row in zip(self.models, rms):
            for c, r in zip(m.channels, row):
                new = max(c.noise, r * c.sigma)
                change = max(change, abs(new / c.sigma - 1.0))
                c.sigma = new
        self._cache = {}
        return change


def _polish(problem: Problem, z, r, J, Jk, noise, cols: list, all_idx: list):
    """Gauss–Newton steps with the central-difference Jacobian from the optimiser's end point, while the
    step is above :data:`POLISH_TOLERANCE` of a statistical standard error and lowers the cost (at most
    :data:`POLISH_STEPS`): the optimiser stops at ``xtol`` of each key's scale, which on a clean record
    is coarser than what the data determine.  Returns the updated (z, r, J, Jk, noise, steps taken)."""
    steps = 0
    lb, ub = problem.bounds
    for _ in range(POLISH_STEPS if cols else 0):
        se = np.sqrt(np.clip(np.diag(noise.covariance), 0.0, None))
        step = np.linalg.lstsq(Jk, -r, rcond=None)[0]
        if np.all(np.abs(step) <= POLISH_TOLERANCE * se):
            break
        trial = z.copy()
        trial[cols] = np.clip(z[cols] + step, lb[cols], ub[cols])
        r_trial = problem.residual_at(trial)
        if problem.failures or float(r_trial @ r_trial) >= float(r @ r):
            problem.failures.clear()
            problem.residual_at(z)
            break
        z, r, steps = trial, r_trial, steps + 1
        J = problem.jacobian(z, all_idx, ANALYSIS_STEP)
        Jk = J[:, [all_idx.index(i) for i in cols]]
        noise = noise_model(Jk, r, problem.groups())
    return z, r, J, Jk, noise, steps


def _model_error_covariance(problem: Problem, J: np.ndarray, model_error: float) -> np.ndarray:
    """The part of the covariance (z units) from ``model_error``: each compared signal taken to carry, besides
    its noise, an error of ``model_error`` times its RMS that no replay reproduces, independent from
    sample to sample, through the estimator's sandwich (JᵀJ)⁻¹·JᵀDJ·(JᵀJ)⁻¹."""
    if model_error <= 0 or J.shape[1] == 0:
        return np.zeros((J.shape[1], J.shape[1]))
    d = np.concatenate([np.full(int(c.mask.sum()), (model_error * float(np.sqrt(np.mean(c.record[c.mask] ** 2)))
                                                    / c.sigma) ** 2) for m in problem.models for c in m.channels])
    bread = np.linalg.pinv(J.T @ J)
    return bread @ (J.T * d) @ J @ bread


def _reason(entry: dict, key: str) -> str:
    """One-line reason a key is left at its prior."""
    if entry["reason"] == "no effect":
        return ("the simulation does not use it in these tests; kept at its prior" if entry.get("structural") else
                "these records do not depend on it; kept at its prior")
    se = entry["std_error"]
    if entry["reason"] == "undetermined":
        return (f"these records determine it only to ±{100 * se:.0f} % of its prior (1 sigma, with the keys "
                f"before it free); kept at its prior")
    others = entry["with"]
    hint = ""
    both = [key, *others]
    if all(k.split(".")[0] in ("motor", "harmonic_drive") and ("coulomb" in k or "viscous" in k or "stribeck" in k)
           for k in both) and any(k.startswith("motor.") for k in both):
        hint = " (both act at the motor)"
    elif any(k.split(".")[0] == key.split(".")[0] and {"coulomb_torque", "viscous_coeff"} ==
             {k.split(".")[1], key.split(".")[1]} for k in others):
        hint = " (Coulomb and viscous friction act alike at the record's speed: it needs plateaus at several speeds)"
    elif any("inertia" in k for k in others) and "inertia" in key:
        hint = " (both inertias act on the motor shaft)"
    if entry.get("structural"):
        return (f"confounded with {', '.join(others)}{hint}: the simulation sees only their combination, "
                f"whatever the record; kept at its prior")
    return (f"confounded with {', '.join(others)}{hint}: {100 * (1 - entry['sine']):.1f} % of its effect on these "
            f"records is theirs; kept at its prior")


def priority_order(keys: list) -> list[int]:
    """The order keys are judged in: those asked for (or the kinds' defaults), the sensor offsets, the
    plant nuisances; of two that are confounded the later is held at its prior."""
    return ([i for i, k in enumerate(keys) if k.role == "requested"] + [i for i, k in enumerate(keys) if k.offset]
            + [i for i, k in enumerate(keys) if k.role == "nuisance"])


def consider(cov: np.ndarray, J_kept: np.ndarray, J_held: np.ndarray, uncertainty: float) -> np.ndarray:
    """The covariance of the estimated keys widened by the keys held at their prior (Schmidt's consider
    covariance): held keys known to ±``uncertainty`` of their scale (1 sigma, the z units of the columns)
    move the estimates by S = (JₖᵀJₖ)⁻¹JₖᵀJ_h per unit, adding uncertainty²·S·Sᵀ."""
    if J_held.shape[1] == 0 or uncertainty <= 0 or J_kept.shape[1] == 0:
        return cov
    S = np.linalg.lstsq(J_kept, J_held, rcond=None)[0]
    return cov + uncertainty**2 * (S @ S.T)


def structural_confounding(models: list, keys: list, order: list[int]) -> dict:
    """Keys the simulation cannot tell apart whatever the record: their effects on the packed parameters
    of every replay are one (both inertias of the motor shaft enter only as their sum), or nil.

    The packed rows (:func:`sgcmg.sim.pack.pack_params`) of each replay, moved by ±1e-4 of a key's
    scale and taken relative to their magnitude (absolute where it is 0), are the columns; Gram–Schmidt
    in the fit's order with a sine of 1e-6 keeps the first of each group.
    """
    h = 1e-4
    base = [pack_params(m.fixed) for m in models]
    cols = []
    for i in order:
        k = keys[i]
        if k.offset:
            cols.append(np.ones(1))
            continue
        parts = []
        for m, p0 in zip(models, base):
            up = pack_params(m.params({k.key: k.prior + h * k.scale}))
            down = pack_params(m.params({k.key: k.prior - h * k.scale}))
            # An entry that is 0 at the prior (an offset that is off) moves in absolute terms.
            parts.append((up - down) / (2 * h) / np.where(p0 == 0.0, 1.0, np.abs(p0)))
        cols.append(np.concatenate(parts))
    width = max(c.size for c in cols)
    offsets = [j for j, i in enumerate(order) if keys[i].offset]
    J = np.zeros((width + len(offsets), len(order)))
    for j, c in enumerate(cols):
        if keys[order[j]].offset:
            J[width + offsets.index(j), j] = 1.0   # an offset is a parameter of its own
        else:
            J[:c.size, j] = c
    _, dropped = select_identifiable(J, [keys[i].key for i in order], confounded_sine=1e-6,
                                     undetermined_se=math.inf)
    for entry in dropped.values():
        entry["structural"] = True
    return dropped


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


def _linear_frf(p: Params, freq: np.ndarray) -> np.ndarray:
    """Motor speed per motor torque of the linear two-inertia plant (rad/s per N·m), viscous friction only."""
    d = p.derived()
    A, B, C, _ = state_matrices(d.motor_side_inertia, d.load_inertia, p.harmonic_drive.stiffness, d.ratio,
                                c_m=p.motor.viscous_coeff + p.harmonic_drive.viscous_coeff,
                                c_l=p.bearing.viscous_coeff)
    s = 2j * np.pi * np.asarray(freq)
    eye = np.eye(A.shape[0])
    return np.array([(C[0] @ np.linalg.solve(si * eye - A, B))[0] for si in s])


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
    with tempfile.TemporaryDirectory(prefix="sgcmg-identify-") as tmp:
        models = []
        for exp in spec.experiments:
            p_exp = bench_params(spec.base, exp)
            # Each signal weighted by its noise, or by its residual where the model matches it less well:
            # the model error is a term of the total intervals, not a floor under the weights.
            models.append(ExperimentModel(exp, load_record(exp, p_exp, Path(tmp)), spec.base,
                                          exact_quantisation=spec.options["exact_quantisation"]))
        return _identify(spec, models, say, threads, t_start)


def _candidate_keys(spec: IdentifySpec, fitted: list) -> list[KeyInfo]:
    base = spec.base
    requested = list(spec.fit) if spec.fit is not None else list(dict.fromkeys(
        k for m in fitted for k in default_keys(m.kind.name, base)))
    if not requested:
        raise ParameterError(f"{spec.path}: the kinds of these experiments have no default keys for a "
                             f"{base.drive.kind} drive; name the keys in 'fit'")
    nuisance = [k for k in dict.fromkeys(k for m in fitted for k in nuisance_keys(m.kind.name, base))
                if k not in requested] if spec.options["nuisance"] else []
    keys = [_plant_key(k, "requested", base, spec.bounds) for k in requested]
    for m in fitted:
        for off in dict.fromkeys(c.offset for c in m.channels if c.offset):
            ch = next(c for c in m.channels if c.offset == off)
            scale = max(ch.raw_noise, 1e-2 * float(np.sqrt(np.mean(ch.record[ch.mask] ** 2))), 1e-12)
            unit = "A" if off.startswith("sensors.current") else "N·m"
            keys.append(KeyInfo(off, 0.0, 0.0, scale, -math.inf, math.inf, unit, "offset"))
    keys += [_plant_key(k, "nuisance", base, spec.bounds) for k in nuisance]
    return keys


def _identify(spec: IdentifySpec, models: list, say, threads, t_start) -> IdentificationResult:
    fitted = [m for m in models if not m.exp.holdout]
    keys = _candidate_keys(spec, fitted)
    names = [k.key for k in keys]
    free_set = set(names)
    timing: dict = {}

    # First stage: starting values where a closed form exists.  Each experiment's estimates are taken
    # only where they make the replay match the records better than the values before them.
    t0 = time.perf_counter()
    problem = Problem(fitted, keys, threads, step=spec.options["jacobian_step"])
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
                 "detail": _jsonable({k: v for k, v in detail.items() if k not in ("freq", "H", "coherence")})}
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

    z = problem.z_of(start)
    problem.residual_at(z)
    problem.reweight(z)   # first weights: each signal at its own scale at the start (never below its noise)

    # Identifiability at the start, requested keys first, then the offsets, then the plant nuisances.
    t0 = time.perf_counter()
    all_idx = list(range(len(keys)))
    order = priority_order(keys)
    structural = structural_confounding(fitted, keys, order)
    order = [i for i in order if names[i] not in structural]
    J = problem.jacobian(z, all_idx, ANALYSIS_STEP)
    # At the start only confounding decides (the weights still hold the prior's misfit); whether a key is
    # determined well enough is judged at the optimum, with the weights the fit settles on.
    floor = problem.floor_rows(spec.options["model_error"])
    kept, dropped = select_identifiable((J * floor[:, None])[:, order], [names[i] for i in order],
                                        undetermined_se=math.inf)
    dropped = {**structural, **dropped}
    timing["identifiability_s"] = time.perf_counter() - t0
    for name in dropped:
        z[names.index(name)] = 0.0   # at its prior
    free = [names.index(k) for k in kept]
    say(f"fitting {len(free)} keys ({', '.join(kept)}); left at the prior: {', '.join(dropped) or 'none'}")

    t0 = time.perf_counter()
    iterations, nfev, sol = 0, 0, None
    converged, message = False, ""
    for attempt in range(2):
        for _ in range(MAX_PASSES):
            if not free:
                break
            z, sol = problem.solve(z, free, spec.options["max_evaluations"])
            iterations += sol.njev or 0
            nfev += sol.nfev
            converged, message = sol.status > 0, sol.message
            say(f"pass: cost {sol.cost:.6g} after {sol.nfev} evaluations ({message})")
            if not spec.options["reweight"] or problem.reweight(z) < WEIGHT_SETTLED:
                break
        # Identifiability again at the optimum: a key that these records cannot determine there goes back.
        J = problem.jacobian(z, all_idx, ANALYSIS_STEP)
        floor = problem.floor_rows(spec.options["model_error"])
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

    r = problem.residual_at(z)
    cols = [names.index(k) for k in kept]
    Jk = J[:, [all_idx.index(i) for i in cols]] if cols else np.zeros((r.size, 0))
    # The statistical part: each signal's noise from its own residuals, an autoregressive process (the
    # fit's weights only balance the signals; the sandwich holds whatever they were).
    noise = noise_model(Jk, r, problem.groups())
    z, r, J, Jk, noise, polished = _polish(problem, z, r, J, Jk, noise, cols, all_idx)
    timing["polish_steps"] = polished
    cost = 0.5 * float(r @ r)
    values = problem.values(z)
    _, s2 = covariance(Jk, r, at_least_weights=True) if cols else (None, 0.0)
    cov_stat = noise.covariance
    parts = {"model error": _model_error_covariance(problem, Jk, spec.options["model_error"])} if cols else {}
    held = [names.index(k) for k, v in dropped.items() if v["reason"] != "no effect" and k not in spec.consider]
    if cols:
        for col, i in zip(J[:, held].T, held):
            parts[f"prior: {names[i]}"] = consider(np.zeros_like(cov_stat), Jk, col[:, None],
                                                   spec.options["prior_uncertainty"])
        factor = spec.options["numerics_uncertainty"]
        if factor > 1.0:
            for name, col in problem.numerics_columns(z, factor, named=True).items():
                parts[f"numerics: {name}"] = consider(np.zeros_like(cov_stat), Jk, col[:, None], 1.0)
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
    diagnostics, warnings = residual_diagnostics(fitted, r)
    for line in warnings:
        say(f"warning: {line}")
    noise_json = {"method": "per-signal residual variance on n - leverage degrees of freedom, autoregressive "
                            "correlation in a sandwich covariance; Student t quantile at the effective sample size",
                  "dof": noise.dof, "quantile": noise.quantile,
                  "signals": {f"{m.label}/{c.channel.name}": g for (m, c), g in zip(problem.channel_list(),
                                                                                    noise.groups)}}
    unidentifiable = {k: _reason(v, k) for k, v in dropped.items()}

    plant_values = {k.key: values[k.key] for k in keys if not k.offset and k.key in kept}
    source = f"identified from {spec.path.name}"
    identified = with_overrides(spec.base, plant_values, origin=source) if plant_values else spec.base
    identified = identified.replace(source=source) if plant_values else identified

    # What the report shows: every experiment replayed by the prior and by the identified set.
    t0 = time.perf_counter()
    prior_values = {k.key: k.prior for k in keys}
    report_problem = Problem(models, keys, threads)
    sims = report_problem.simulate([prior_values, values], raw=True)
    residuals, weights, arrays, validation = {}, {}, {}, {}
    for j, m in enumerate(models):
        prior_sim, ident_sim = sims[0][j], sims[1][j]
        arrays[m.label] = _arrays(m, prior_sim, ident_sim, spec.base, identified, values)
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
                residuals[m.label][c.channel.name] = float(np.sqrt(np.mean(d**2)))
        weights[m.label] = {c.channel.name: {"noise": c.noise, "sigma": c.sigma, "per_sample_noise": c.raw_noise,
                                             "noise_source": c.noise_source, "unit": c.channel.unit}
                            for c in m.channels}
    timing["report_runs_s"] = time.perf_counter() - t0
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
        arrays=arrays, derived=derived)


def _arrays(m: ExperimentModel, prior_sim, ident_sim, prior: Params, identified: Params, values: dict) -> dict:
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
            laws = {}
            for label, p in (("prior", prior), ("identified", identified)):
                hd = p.harmonic_drive
                laws[label] = {s: flexspline_torque_array(grid, s, hd.stiffness, hd.hysteresis_coeff,
                                                          hd.hysteresis_exp, 1.0) for s in (1.0, -1.0)}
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
