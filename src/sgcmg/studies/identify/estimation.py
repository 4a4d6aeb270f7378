"""The estimation engine of an identification: the keys, the joint output-error problem, the uncertainty terms.

* :class:`KeyInfo` and :func:`candidate_keys` — the keys a fit may estimate
  (requested, sensor offsets, plant nuisances), each with its prior, start,
  scale and bounds, in the order :func:`priority_order` judges them;
* :func:`structural_confounding` — the keys the simulation sees only in
  combination, whatever the record;
* :class:`Problem` — the weighted residuals of the fitted experiments through
  the batch kernel, their Jacobians, the least-squares solve, the reweighting,
  and the columns of the numerics and ``[consider]`` terms;
* :func:`polish`, :func:`model_error_covariance`, :func:`consider` — the
  estimate's last Gauss–Newton steps and the terms of the total covariance;
* :func:`held_reason` — why a key is left at its prior, in one line.

The procedure that uses them is :mod:`~sgcmg.studies.identify.fit`'s;
experiment design (:mod:`~sgcmg.studies.identify.design`) reads the same
Jacobians at the prior.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ...analysis.convergence import resolving_substeps
from ...analysis.fitting import noise_model, processing_correlation, select_identifiable
from ...params import ParameterError, Params, with_overrides
from ...params.schema import SECTIONS, field_info
from ...sim.engine import simulate_batch
from ...sim.pack import pack_params
from .kinds import default_keys, nuisance_keys
from .spec import IdentifySpec

__all__ = ["KeyInfo", "Problem", "candidate_keys", "consider", "held_reason", "larger_move", "model_error_covariance",
           "polish", "priority_order", "structural_confounding", "ANALYSIS_STEP", "DEFAULT_BOUND_FACTOR",
           "BAND_SENSITIVE_NOISE", "NUMERICS_KEYS", "POLISH_STEPS", "POLISH_TOLERANCE", "STEP_MOVE_LIMIT", "Z95"]

#: Default bounds: the schema's range, and within a factor of the prior each way.
DEFAULT_BOUND_FACTOR = 10.0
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
#: A compared sample that a sign band ``numerics_uncertainty`` times wider or narrower moves by more than this
#: fraction of its signal's noise, at the optimum, depends on the implementation's choice of band
#: (:meth:`Problem.band_sensitive`).  On torque–twist records of other numerics (bands 3, 2 and 2 times the
#: replay's) such samples lie in the half second after the motor breaks free, as it slows to a load reversal
#: and where the torque crosses zero.  Left out besides the standstills, on 10 records: at 0.3 (44 more of 200)
#: K_st's interval held the truth in 6, the deviations left (0.2-0.27 of the noise, their sign the branch's)
#: passing to it; at 0.2 in 9; at 0.15 (64 more) K1, K_st and the offset in 10, 10 and 9 (0, 9 and 10 with the
#: standstills alone); at 0.1 (76 more) K1's in 7, its standard error from 46 compared samples too small.
BAND_SENSITIVE_NOISE = 0.15
#: A replay whose twice as many plant steps per tick move an estimated key by more than this many of its
#: statistical standard errors (:meth:`Problem.step_columns`) is named in a warning: its step error is then
#: a bias the statistical interval does not hold.
STEP_MOVE_LIMIT = 1.0
#: 95 % two-sided quantile of the normal distribution.
Z95 = 1.959963984540054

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


def candidate_keys(spec: IdentifySpec, fitted: list) -> list[KeyInfo]:
    """The keys a fit of ``spec`` over the experiments ``fitted`` may estimate, in the problem's order: the
    requested ones (the file's ``fit``, or the kinds' defaults), the sensor offset of each compared current
    and torque (nuisance, prior 0), then the kinds' plant nuisances (when ``options.nuisance``).

    Raises
    ------
    ParameterError
        No key requested and none by default for these kinds.
    """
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
            seen = ch.record[ch.mask]
            scale = max(ch.raw_noise, 1e-2 * float(np.sqrt(np.mean(seen ** 2))) if seen.size else 0.0, 1e-12)
            unit = "A" if off.startswith("sensors.current") else "N·m"
            keys.append(KeyInfo(off, 0.0, 0.0, scale, -math.inf, math.inf, unit, "offset"))
    keys += [_plant_key(k, "nuisance", base, spec.bounds) for k in nuisance]
    return keys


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
                        logged = models[j].log(models[j].at_record(res), res.params.sensors.current_loop_offset,
                                               res.params.sensors.current_loop_gain)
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

    def numerics_columns(self, z: np.ndarray, factor: float) -> dict:
        """The change of the residuals when each sign band of the friction laws is ``factor`` times wider, and
        when it is ``factor`` times narrower: ``{key: (wider, narrower)}`` (one side where the other's run
        stops; a band whose runs both stop is left out), for the consider covariance (:func:`larger_move`).

        How the sign of a friction law is taken at zero speed is a choice of each implementation of the
        model (here ``sat(v/band)``); another choice moves the estimates by what these columns say.  The two
        sides are far from symmetric, so each is kept: on a torque–twist record of sign bands 3, 2 and 2
        times the replay's, K1 moved 3.1 statistical standard errors with the twist-rate band 3 times wider
        and 0.2 with it 3 times narrower; their half difference, 1.6, understated the record's 3.2.
        """
        here = self.values(z)
        cands = []
        for key in NUMERICS_KEYS:
            band = self.models[0].fixed.get(key)
            cands += [{**here, key: band * factor}, {**here, key: band / factor}]
        sims = self.simulate(cands)
        r0 = self.residual_at(z)
        cols = {}
        for key, c in zip(NUMERICS_KEYS, range(0, len(cands), 2)):
            sides = tuple(self.residual(sims[i], cands[i]) - r0 for i in (c, c + 1)
                          if all(x is not None for x in sims[i]))
            if sides:
                cols[key] = sides
        return cols

    def band_sensitive(self, columns: dict) -> list[np.ndarray]:
        """Per model, the compared samples (indices, ascending) where a side of ``columns``
        (:meth:`numerics_columns`) moves a compared signal by more than :data:`BAND_SENSITIVE_NOISE` of its noise."""
        out, first = [], 0
        for m in self.models:
            worst = np.zeros(max((c.mask.size for c in m.channels), default=0))
            for sides in columns.values():
                for col in sides:
                    for c, sl in m.channel_slices():
                        idx = np.flatnonzero(c.mask)
                        moved = np.abs(col[first + sl.start:first + sl.stop]) * c.sigma / c.noise
                        worst[idx] = np.maximum(worst[idx], moved)
            out.append(np.flatnonzero(worst > BAND_SENSITIVE_NOISE))
            first += m.size
        return out

    def resolve_steps(self, z: np.ndarray, refine: bool = True) -> list[dict]:
        """Per model, the plant steps per tick that resolve its record at z, and how far twice as many move
        its compared signals there: each channel's RMS change (its unit) and that over its noise.

        A step that does not resolve the sign bands' zero-speed zones (a steep friction or hysteresis slope
        against the motor shaft's inertia) leaves the motor's stuck state to the integrator: the tests'
        servo at one step per tick moves by 1.04 N·m RMS near its standstills with two, the seed servo by
        5·10⁻⁶ N·m.  With ``refine``, each model whose signals move beyond their noise takes twice the
        steps while that converges (:func:`~sgcmg.analysis.convergence.resolving_substeps`, from the
        experiment's ``solver.substeps``); else the step is only checked.  Each entry: ``substeps`` (those
        kept), ``refined`` (twice that), ``channels`` (at those), ``resolved`` (no channel moves by more
        than its noise) and ``checked`` (each step tried: its largest ratio and channel).
        """
        values = self.values(z)
        runs: dict = {}

        def run(pairs: list) -> None:
            todo = [(j, n) for j, n in dict.fromkeys(pairs) if (j, n) not in runs]
            if not todo:
                return
            twins = [_at_substeps(self.models[j], n) for j, n in todo]
            for (j, n), sim in zip(todo, self.simulate([values], models=twins)[0]):
                runs[(j, n)] = sim

        def channels(j: int, n: int) -> dict:
            m, s0, s1 = self.models[j], runs[(j, n)], runs[(j, 2 * n)]
            out = {}
            if s0 is not None and s1 is not None:
                change = m.residuals(s1, values) - m.residuals(s0, values)
                for c, sl in m.channel_slices():
                    rms = float(np.sqrt(np.mean(change[sl] ** 2))) * c.sigma if sl.stop > sl.start else 0.0
                    out[c.channel.name] = {"rms_change": rms, "noise": c.noise, "ratio": rms / c.noise,
                                           "unit": c.channel.unit}
            return out

        # Every model's first check (its steps and twice them, resolving_substeps' doubling) in one batch; further
        # steps only where a model needs them.
        run([(j, k * m.fixed.solver.substeps) for j, m in enumerate(self.models) for k in (1, 2)])
        entries = []
        for j, m in enumerate(self.models):
            checked: list = []

            def change(n: int, j=j, checked=checked) -> float:
                run([(j, n), (j, 2 * n)])
                ch = channels(j, n)
                worst = max(ch.items(), key=lambda item: item[1]["ratio"], default=(None, {"ratio": 0.0}))
                checked.append({"substeps": n, "ratio": worst[1]["ratio"], "channel": worst[0]})
                return worst[1]["ratio"]

            n = m.fixed.solver.substeps
            if refine:
                n = resolving_substeps(change, n)[0]
            else:
                change(n)
            ch = channels(j, n)
            entries.append({"substeps": n, "refined": 2 * n, "channels": ch,
                            "resolved": all(v["ratio"] <= 1.0 for v in ch.values()), "checked": checked})
        for m, e in zip(self.models, entries):
            if e["substeps"] != m.fixed.solver.substeps:
                m.fixed = with_overrides(m.fixed, {"solver.substeps": e["substeps"]},
                                         origin=f"{m.fixed.source}, {e['substeps']} plant steps per tick")
                self._cache = {}
        return entries

    def step_columns(self, z: np.ndarray) -> dict:
        """Per model, the change of the weighted residuals (all models', zero outside its own) when its replay
        takes twice its plant steps per tick, at z: ``{label: column}``, for the consider covariance
        (:func:`consider`); a model whose finer run stops is left out.

        For an integrator that converges, the change from n to 2n steps is about the n-step replay's error
        against the exact solution (RK4: 15/16 of it), so its move of the estimates is the step's part of their
        error.  A change below the noise on every sample can still move an estimate by several standard errors,
        summed over the record: on a 30 s friction record made at 4 steps per tick, the replay at 2 (its
        signals moved by less than their noise) put the bearing Coulomb torque and K1 5.9 and 18 standard
        errors off, at 4 within 0.7.
        """
        values = self.values(z)
        twins = [_at_substeps(m, 2 * m.fixed.solver.substeps) for m in self.models]
        r0 = self.residual_at(z)
        cols, first = {}, 0
        for m, sim in zip(self.models, self.simulate([values], models=twins)[0]):
            if sim is not None:
                col = np.zeros_like(r0)
                col[first:first + m.size] = m.residuals(sim, values) - r0[first:first + m.size]
                cols[m.label] = col
            first += m.size
        return cols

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

    def processing_correlations(self) -> list:
        """Per group of :meth:`groups`, the correlation its residual has when the measurement noise is white:
        the processing's (:func:`~sgcmg.analysis.fitting.processing_correlation`); None for an encoder
        weighted by its quantisation, whose count error follows the motion rather than being white."""
        return [None if c.noise_source == "quantisation" else processing_correlation(m.record.fs, m.cutoff,
                                                                                     c.channel.rate)
                for m, c in self.channel_list()]

    def count_errors(self, z: np.ndarray) -> list:
        """Per group of :meth:`groups`, the weighted residuals the encoder's counts leave at z over the positions
        of its zero (:meth:`~sgcmg.studies.identify.model.ExperimentModel.count_errors`, float[phases, samples]);
        None for a signal not weighted by its quantisation."""
        pairs = self.channel_list()
        if not any(c.noise_source == "quantisation" and not m.exact for m, c in pairs):
            return [None] * len(pairs)
        sims = self.simulate([self.values(z)], raw=True)[0]
        out = []
        for m, sim in zip(self.models, sims):
            logged = sim[1] if sim is not None else None
            out += [None if logged is None else m.count_errors(c, logged[c.channel.source]) for c in m.channels]
        return out

    def noise(self, J: np.ndarray, r: np.ndarray, counts: list):
        """The statistical noise model of the weighted residuals r with Jacobian J
        (:func:`~sgcmg.analysis.fitting.noise_model`): the processing's correlation, the white level the records
        show and the encoders' count errors ``counts`` (:meth:`count_errors`) per group."""
        return noise_model(J, r, self.groups(), baselines=self.processing_correlations(),
                           white_variances=self.white_variances(), count_errors=counts)

    def white_variances(self) -> list:
        """Per group of :meth:`groups`, the variance of its weighted residual were the measurement noise white
        at the level the raw record shows (:attr:`~.model.ChannelData.white_noise`); None for an encoder weighted by
        its quantisation."""
        return [None if c.noise_source == "quantisation" else (c.white_noise / c.sigma) ** 2
                for _, c in self.channel_list()]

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

    def weights_at_noise(self) -> None:
        """Weight each channel by its noise alone (the weights before any reweighting)."""
        for m in self.models:
            for c in m.channels:
                c.sigma = c.noise
        self._cache = {}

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


def polish(problem: Problem, z, r, J, Jk, noise, cols: list, all_idx: list, counts: list):
    """Gauss–Newton steps with the central-difference Jacobian from the optimiser's end point, while the
    step is above :data:`POLISH_TOLERANCE` of a statistical standard error and lowers the cost (at most
    :data:`POLISH_STEPS`): the optimiser stops at ``xtol`` of each key's scale, which on a clean record
    is coarser than what the data determine.  ``counts``: the encoders' count errors of the noise model
    (:meth:`Problem.count_errors`), kept from the start (steps this small do not change the motion).  Returns
    the updated (z, r, J, Jk, noise, steps taken)."""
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
        noise = problem.noise(Jk, r, counts)
    return z, r, J, Jk, noise, steps


def model_error_covariance(problem: Problem, J: np.ndarray, model_error: float) -> np.ndarray:
    """The part of the covariance (z units) from ``model_error``: each compared signal taken to carry, besides
    its noise, an error of ``model_error`` times its RMS that no replay reproduces, independent from
    sample to sample, through the estimator's sandwich (JᵀJ)⁻¹·JᵀDJ·(JᵀJ)⁻¹."""
    if model_error <= 0 or J.shape[1] == 0:
        return np.zeros((J.shape[1], J.shape[1]))
    d = np.concatenate([np.full(int(c.mask.sum()), (model_error * float(np.sqrt(np.mean(c.record[c.mask] ** 2)))
                                                    / c.sigma) ** 2) for m in problem.models for c in m.channels])
    bread = np.linalg.pinv(J.T @ J)
    return bread @ (J.T * d) @ J @ bread


def held_reason(entry: dict, key: str) -> str:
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


def _at_substeps(model, n: int):
    """A copy of an experiment's model whose replay takes ``n`` plant steps per tick (for the step checks)."""
    twin = copy.copy(model)
    if n != twin.fixed.solver.substeps:
        twin.fixed = with_overrides(twin.fixed, {"solver.substeps": n}, origin="step check")
    return twin


def consider(cov: np.ndarray, J_kept: np.ndarray, J_held: np.ndarray, uncertainty: float) -> np.ndarray:
    """The covariance of the estimated keys widened by the keys held at their prior (Schmidt's consider
    covariance): held keys known to ±``uncertainty`` of their scale (1 sigma, the z units of the columns)
    move the estimates by S = (JₖᵀJₖ)⁻¹JₖᵀJ_h per unit, adding uncertainty²·S·Sᵀ."""
    if J_held.shape[1] == 0 or uncertainty <= 0 or J_kept.shape[1] == 0:
        return cov
    S = np.linalg.lstsq(J_kept, J_held, rcond=None)[0]
    return cov + uncertainty**2 * (S @ S.T)


def larger_move(cov: np.ndarray, J_kept: np.ndarray, sides: tuple) -> np.ndarray:
    """The consider covariance (:func:`consider`, one unit) of whichever of ``sides`` moves the estimated keys
    more, each key's move counted in its standard error of ``cov``: ``sides`` the residual columns of one held
    choice moved either way (:meth:`Problem.numerics_columns`)."""
    var = np.clip(np.diag(cov), 1e-300, None)
    parts = [consider(np.zeros_like(cov), J_kept, col[:, None], 1.0) for col in sides]
    return max(parts, key=lambda part: float(np.sum(np.diag(part) / var)))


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
