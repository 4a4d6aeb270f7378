"""Identification files and campaign plans (TOML): what to fit, from which records, within which bounds.

An identification file names a prior (``base``), the keys to estimate
(``fit``, optional), their ``[bounds]`` (optional), keys held at their prior value with a 1-sigma
uncertainty that widens the total intervals (``[consider]``, optional) and one ``[[experiment]]``
per record: its ``kind``, ``file``, the bench's settings during the test
(``set``, parameter overrides), ``locked_gimbal``, the stated sensor
``noise`` and whether it is a ``holdout``.  A plan has the same form with
experiments that have no file yet: each carries the options of its test
(:data:`sgcmg.studies.identify.synthetic.OPTIONS`), and a ``[truth]`` table
may say which servo ``sgcmg experiment --plan`` simulates.

Every error names the file, the experiment and the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from ...params import PRESETS, ParameterError, Params, load_file, preset, with_overrides
from ...params.io import read_toml
from ...params.overrides import dotted_keys, suggest
from ...params.schema import SECTIONS, field_info
from .kinds import KINDS, Kind
from .synthetic import COMMON_OPTIONS, OPTIONS, check_options

__all__ = ["ExperimentSpec", "IdentifySpec", "load_spec", "FITTABLE_SECTIONS", "FITTABLE_SENSOR_KEYS", "fittable_keys",
           "check_fittable", "LIMITS", "DESIGN_OPTIONS", "STANDSTILL_MODES"]

#: Sections whose numeric keys are plant parameters an identification may estimate.
FITTABLE_SECTIONS = ("harmonic_drive", "motor", "gimbal", "bearing")
#: Sensor keys an identification may estimate: the offset of the current sensor inside the current loop,
#: which moves the plant's current (one sensor, shared by every experiment), unlike the logging channels'
#: own offsets (the per-record nuisance keys ``sensors.current_offset@FILE``).
FITTABLE_SENSOR_KEYS = ("sensors.current_loop_offset",)

_TOP_KEYS = ("base", "fit", "bounds", "consider", "experiment", "truth", "options", "compare_laws", "limits",
             "design")
_EXPERIMENT_KEYS = ("kind", "file", "locked_gimbal", "set", "noise", "holdout", "cutoff_hz", "resample", "label",
                    "static", "torque_source", "offsets")
#: Where a static record's torque comes from: the in-line sensor, or the motor's q current (K_t·i_q·N).
TORQUE_SOURCES = ("sensor", "motor_current")
#: Columns a static record may carry a constant offset on, by torque source.
STATIC_OFFSETS = {"sensor": ("twist", "flexspline_torque"), "motor_current": ("twist", "i_q")}
#: Values of ``[options] standstill``.
STANDSTILL_MODES = ("auto", "leave_out", "fit")

#: Settings of the fit itself: (type, default, meaning).
FIT_OPTIONS = {
    "max_evaluations": (int, 100, "most evaluations of the residuals per least-squares pass"),
    "nuisance": (bool, True, "free the plant keys each kind's replay needs besides the requested ones (false: only "
                             "the requested keys and the sensor offsets)"),
    "reweight": (bool, True, "weight each compared signal by its own residual where the model matches it less "
                             "well than its stated noise, and fit again"),
    "exact_quantisation": (bool, False, "the replay's speed loop reads the bench's encoder counts and its angles are "
                                        "floored to counts (else the loop reads the ideal angle and the angles are "
                                        "compared as the mean of a floor to counts, θ − LSB/2)"),
    "prior_uncertainty": (float, 0.3, "relative 1-sigma uncertainty of the keys left at their prior; it widens the "
                                      "intervals of the keys they would move (0: the prior taken as exact)"),
    "model_error": (float, 0.01, "the part of each compared signal no replay reproduces (a real bench, an "
                                 "implementation of the model other than sgcmg's), as a fraction of its RMS: no "
                                 "signal is weighted as if known better, and the model-error term of the total "
                                 "intervals (0: the sensor noise alone)"),
    "numerics_uncertainty": (float, 3.0, "how far, as a factor (1 sigma), another implementation of the model may "
                                         "take the zero-speed bands of the friction and hysteresis signs; it "
                                         "widens the intervals by what that moves the estimates (1: off)"),
    "standstill": (str, "auto", "the compared samples of a locked-gimbal torque–twist record near a standstill of "
                                "its motor, where the law leaves the torque's split between the hysteresis branch "
                                "and the mesh friction to the solver's zero-speed bands: 'auto' fits again without "
                                "them where a compared signal's mean square residual there is above 4 times "
                                "(STANDSTILL_RATIO) the rest's, 'leave_out' always leaves them out, 'fit' never"),
    "refine_step": (bool, True, "each replay takes twice its plant steps per tick (from its experiment's "
                                "solver.substeps, at most 16) where that moves a compared signal beyond its noise, "
                                "at the start and at the optimum, fitting again where the optimum's step was "
                                "refined (false: the step is only checked, and a note names it)"),
    "jacobian_step": (float, 0.01, "step of the optimiser's forward-difference Jacobians, as a fraction of each "
                                   "key's scale (the intervals use central differences of 0.01)"),
}

#: A plan's ``[limits]``: what the bench allows its tests, (unit, meaning); each a finite number > 0.
LIMITS = {
    "current_max": ("A", "largest q current a test may command (a torque cycle's peak, a chirp's amplitude); at "
                         "most the prior's current limit"),
    "rate_max_deg_s": ("deg/s", "largest gimbal rate a test may command (a plateau, a chirp's carrier rate, a "
                                "tracking command)"),
    "duration_max": ("s", "longest campaign: the fitted records' lengths together"),
    "record_duration_max": ("s", "longest single record"),
}
#: A plan's ``[design]``: how ``sgcmg identify --plan FILE --optimise`` chooses the settings, (type, default, meaning).
DESIGN_OPTIONS = {
    "criterion": (str, "D", "'D': the largest log det of the requested keys' information, the nuisance keys "
                            "marginalised; 'A': the smallest sum of their relative variances"),
    "errors": (str, "statistical", "'statistical': the criterion on the expected statistical covariance (the "
                                   "noise alone); 'total': widened by the keys held at their prior and the sign "
                                   "bands, as the total intervals are"),
    "prior_samples": (int, 2, "servos drawn from the requested keys' ±prior_uncertainty, besides the prior, over "
                              "which the criterion is averaged (0: the prior alone)"),
    "evaluations": (int, 40, "most campaigns evaluated by the search (each one plan's batch of kernel runs per "
                             "servo)"),
}


def fittable_keys() -> list[str]:
    """Every key an identification may estimate: the float keys of the plant's sections, and the sensor
    keys of :data:`FITTABLE_SENSOR_KEYS`."""
    out = []
    for section in FITTABLE_SECTIONS:
        for f in dataclasses.fields(SECTIONS[section]):
            if f.type in ("float",) and field_info(SECTIONS[section], f.name).choices is None:
                out.append(f"{section}.{f.name}")
    return out + list(FITTABLE_SENSOR_KEYS)


def check_fittable(key: str, where: str) -> None:
    """Raise a one-line error unless ``key`` can be estimated."""
    if key in fittable_keys():
        return
    if key in dotted_keys():
        section = key.split(".", 1)[0]
        why = ("a setting of the bench or the controller (give it in an experiment's 'set')"
               if section not in FITTABLE_SECTIONS else "not a continuous plant parameter")
        raise ParameterError(f"{where}: key '{key}' in 'fit' cannot be estimated: {why}; allowed: "
                             f"the number keys of [{'], ['.join(FITTABLE_SECTIONS)}] and "
                             f"{', '.join(FITTABLE_SENSOR_KEYS)}")
    raise ParameterError(f"{where}: unknown key '{key}' in 'fit'{suggest(key, fittable_keys())}")


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment of an identification file or a plan.

    Attributes
    ----------
    index : int
        1-based position in the file.
    kind : Kind
    label : str
        How results name it: its ``file`` as written (a plan: ``kind-index``).
    file : Path or None
        The record (absolute); None in a plan.
    locked_gimbal : bool
    set : dict
        Parameter overrides of the bench during the test.
    noise : dict
        Stated 1-sigma noise per recorded signal, in the signal's unit.
    holdout : bool
        Predicted with the identified set, not fitted.
    cutoff_hz : float
        Low-pass of the compared signals, Hz.
    resample : bool
        A record whose ``t`` is not uniform is interpolated onto a uniform grid (else refused).
    options : dict
        A planned experiment's test options (:func:`~sgcmg.studies.identify.synthetic.check_options`).
    static : bool
        A torque–twist record fitted by the compliance law directly, no replay
        (:mod:`~sgcmg.studies.identify.static`).
    torque_source : str
        A static record's torque: "sensor" (flexspline_torque) or "motor_current" (K_t·i_q·N).
    offsets : tuple of str
        A static record's columns with an unknown constant offset, fitted as nuisance parameters.
    """

    index: int
    kind: Kind
    label: str
    file: Path | None
    locked_gimbal: bool
    set: dict
    noise: dict
    holdout: bool
    cutoff_hz: float
    resample: bool
    options: dict = field(default_factory=dict)
    static: bool = False
    torque_source: str = "sensor"
    offsets: tuple = ()

    @property
    def where(self) -> str:
        """Where the experiment is in the file, for messages: ``[[experiment]] INDEX (LABEL)``."""
        return f"[[experiment]] {self.index} ({self.label})"


@dataclass(frozen=True)
class IdentifySpec:
    """A parsed identification file (or plan).

    Attributes
    ----------
    path : Path
    base : Params
        The prior.
    base_name : str
        ``base`` as written (a preset name, or a file path resolved to absolute).
    fit : list of str or None
        The keys the user asked for (None: each kind's defaults).
    bounds : dict of str to (float, float)
    experiments : list of ExperimentSpec
    truth : dict
        ``[truth]`` overrides (plans only).
    options : dict
        Settings of the fit (:data:`FIT_OPTIONS`).
    consider : dict of str to float
        ``[consider]``: keys held at their prior value, not fitted, each with its 1-sigma
        uncertainty in the key's unit; it widens the total intervals of the fitted keys.
    compare_laws : bool
        Fit and rank every compliance law (static records).
    limits : dict of str to float
        A plan's ``[limits]`` (:data:`LIMITS`), only the keys given.
    design : dict
        A plan's ``[design]`` (:data:`DESIGN_OPTIONS`), defaults filled in.
    """

    path: Path
    base: Params
    base_name: str
    fit: list | None
    bounds: dict
    experiments: list
    truth: dict
    options: dict
    consider: dict = field(default_factory=dict)
    compare_laws: bool = False
    limits: dict = field(default_factory=dict)
    design: dict = field(default_factory=dict)

    @property
    def fitted_experiments(self) -> list:
        """The experiments the fit uses: all but the holdouts."""
        return [e for e in self.experiments if not e.holdout]


def _base(doc: dict, path: Path) -> tuple[Params, str]:
    name = doc.get("base", "seed-harmonic")
    if not isinstance(name, str) or not name:
        raise ParameterError(f"{path}: key 'base' = {name!r}: expected a preset name ({', '.join(PRESETS)}) "
                             f"or a parameter-file path")
    if name in PRESETS:
        return preset(name), name
    if name.endswith(".toml") or "/" in name:
        full = (path.parent / name).resolve()
        try:
            return load_file(full), str(full)
        except ParameterError as exc:
            raise ParameterError(f"{path}: key 'base': {exc}") from None
    raise ParameterError(f"{path}: key 'base' = {name!r}: unknown preset{suggest(name, PRESETS)}; allowed: "
                         f"{', '.join(PRESETS)} or a path to a .toml file")


def _bounds(doc: dict, path: Path) -> dict:
    table = doc.get("bounds", {})
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: 'bounds' must be a table [bounds] of \"key\" = [low, high]")
    out = {}
    keys = fittable_keys()
    for key, value in table.items():
        if key not in keys:
            if key in dotted_keys():
                check_fittable(key, f"{path}: [bounds]")
            raise ParameterError(f"{path}: [bounds]: unknown key '{key}'{suggest(key, keys)}")
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise ParameterError(f"{path}: [bounds] '{key}' = {value!r}: expected [low, high] in the key's unit")
        lo, hi = float(value[0]), float(value[1])
        section, name = key.split(".", 1)
        info = field_info(SECTIONS[section], name)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParameterError(f"{path}: [bounds] '{key}' = {value!r}: expected finite low < high [{info.unit}]")
        below = info.lo is not None and (lo <= info.lo if info.lo_open else lo < info.lo)
        above = info.hi is not None and hi > info.hi
        if below or above:
            raise ParameterError(f"{path}: [bounds] '{key}' = [{lo:g}, {hi:g}]: outside the key's range; "
                                 f"allowed {info.allowed()} [{info.unit}]")
        out[key] = (lo, hi)
    return out


def _consider(doc: dict, path: Path, base: Params, fit: list | None) -> dict:
    """``[consider]``: ``"key" = { sigma_pct = 5 }`` (percent of the prior value) or ``{ sigma = 0.002 }``
    (the key's unit), 1 sigma; returns key → sigma in the key's unit."""
    table = doc.get("consider", {})
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: 'consider' must be a table [consider] of \"key\" = {{ sigma_pct = 5 }} "
                             f"or {{ sigma = ... }}")
    out = {}
    numeric = [k for k in dotted_keys() if isinstance(base.get(k), float)]
    for key, value in table.items():
        if key not in numeric:
            why = ("not a number key of a parameter set" if key in dotted_keys()
                   else f"unknown key{suggest(key, numeric)}")
            raise ParameterError(f"{path}: [consider] '{key}': {why}; allowed: a float key such as "
                                 f"\"motor.flux_linkage\"")
        if fit is not None and key in fit:
            raise ParameterError(f"{path}: [consider] '{key}' is also in 'fit'; a considered key is held, not "
                                 f"fitted: name it in one of them")
        if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in ("sigma", "sigma_pct"):
            raise ParameterError(f"{path}: [consider] '{key}' = {value!r}: expected {{ sigma_pct = P }} (1 sigma, "
                                 f"percent of the prior value) or {{ sigma = S }} (1 sigma, the key's unit)")
        name, x = next(iter(value.items()))
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x > 0):
            raise ParameterError(f"{path}: [consider] '{key}' {name} = {x!r}: expected a finite number > 0")
        prior = float(base.get(key))
        if name == "sigma_pct" and prior == 0.0:
            raise ParameterError(f"{path}: [consider] '{key}': its prior is 0, so sigma_pct has no scale; give "
                                 f"{{ sigma = ... }} in the key's unit")
        out[key] = float(x) if name == "sigma" else abs(prior) * float(x) / 100.0
    return out


#: Keys a static fit can consider: both scale the torque K_t·i_q·N of a record with torque_source = "motor_current".
STATIC_CONSIDER_KEYS = ("motor.flux_linkage", "harmonic_drive.ratio")


def _static_consider(consider: dict, experiments: list, path: Path) -> None:
    """Refuse a ``[consider]`` key a static fit does not depend on: only K_t (through ``motor.flux_linkage``) and N
    enter it, and only through the torque of a record with ``torque_source = "motor_current"``."""
    for key in consider:
        if key not in STATIC_CONSIDER_KEYS:
            raise ParameterError(f"{path}: [consider] '{key}': a static fit depends on no held key but the torque "
                                 f"constant and the ratio of a torque taken from the motor current; allowed: "
                                 f"{', '.join(repr(k) for k in STATIC_CONSIDER_KEYS)}")
        if not any(e.torque_source == "motor_current" for e in experiments):
            raise ParameterError(f"{path}: [consider] '{key}': no static record takes its torque from the motor "
                                 f"current (torque_source = \"motor_current\"), so K_t·N does not enter the fit; "
                                 f"remove it")


def _limits(doc: dict, path: Path, base: Params, plan: bool) -> dict:
    """``[limits]`` of a plan (:data:`LIMITS`): each a finite number > 0 in its unit, the current within the prior's
    current limit."""
    table = doc.get("limits", {})
    if table and not plan:
        raise ParameterError(f"{path}: [limits] belongs in a plan (sgcmg identify --plan FILE --optimise)")
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: 'limits' must be a table [limits] with keys {', '.join(LIMITS)}")
    out = {}
    for key, value in table.items():
        if key not in LIMITS:
            raise ParameterError(f"{path}: [limits]: unknown key '{key}'{suggest(key, LIMITS)}; allowed: "
                                 f"{', '.join(LIMITS)}")
        unit = LIMITS[key][0]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{path}: [limits] '{key}' = {value!r}: expected a finite number > 0 [{unit}]")
        out[key] = float(value)
    i_lim = float(base.derived().current_limit)
    if out.get("current_max", 0.0) > i_lim:
        raise ParameterError(f"{path}: [limits] 'current_max' = {out['current_max']:g}: above the servo's current "
                             f"limit; allowed 0 < current_max <= {i_lim:g} [A]")
    if "duration_max" in out and out.get("record_duration_max", 0.0) > out["duration_max"]:
        raise ParameterError(f"{path}: [limits] 'record_duration_max' = {out['record_duration_max']:g}: longer than "
                             f"the campaign's 'duration_max' = {out['duration_max']:g}; allowed <= duration_max [s]")
    return out


def _design(doc: dict, path: Path, plan: bool) -> dict:
    """``[design]`` of a plan (:data:`DESIGN_OPTIONS`), defaults filled in."""
    table = doc.get("design", {})
    if table and not plan:
        raise ParameterError(f"{path}: [design] belongs in a plan (sgcmg identify --plan FILE --optimise)")
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: 'design' must be a table [design] with keys {', '.join(DESIGN_OPTIONS)}")
    for key in table:
        if key not in DESIGN_OPTIONS:
            raise ParameterError(f"{path}: [design]: unknown key '{key}'{suggest(key, DESIGN_OPTIONS)}; allowed: "
                                 f"{', '.join(DESIGN_OPTIONS)}")
    out = {}
    for key, (_typ, default, _) in DESIGN_OPTIONS.items():
        value = table.get(key, default)
        if key == "criterion":
            if value not in ("D", "A"):
                raise ParameterError(f"{path}: [design] 'criterion' = {value!r}; allowed: 'D', 'A'")
        elif key == "errors":
            if value not in ("statistical", "total"):
                raise ParameterError(f"{path}: [design] 'errors' = {value!r}; allowed: 'statistical', 'total'")
        else:
            low = 0 if key == "prior_samples" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ParameterError(f"{path}: [design] '{key}' = {value!r}: expected a whole number >= {low}")
        out[key] = value
    return out


def _fit(doc: dict, path: Path) -> list | None:
    if "fit" not in doc:
        return None
    fit = doc["fit"]
    if not isinstance(fit, list) or not all(isinstance(k, str) for k in fit):
        raise ParameterError(f"{path}: 'fit' = {fit!r}: expected a list of parameter keys, e.g. "
                             f"[\"harmonic_drive.stiffness\"]")
    if not fit:
        raise ParameterError(f"{path}: 'fit' = []: name at least one key, or leave 'fit' out for each kind's "
                             f"default keys")
    for key in fit:
        check_fittable(key, str(path))
    dup = [k for k in fit if fit.count(k) > 1]
    if dup:
        raise ParameterError(f"{path}: 'fit' names '{dup[0]}' twice")
    return list(fit)


def _options(doc: dict, path: Path) -> dict:
    table = doc.get("options", {})
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: 'options' must be a table [options]")
    out = {}
    for name in table:
        if name not in FIT_OPTIONS:
            raise ParameterError(f"{path}: [options]: unknown key '{name}'{suggest(name, FIT_OPTIONS)}; "
                                 f"allowed: {', '.join(FIT_OPTIONS)}")
    for name, (typ, default, _) in FIT_OPTIONS.items():
        value = table.get(name, default)
        ok = (isinstance(value, bool) if typ is bool else value in STANDSTILL_MODES if typ is str else
              isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
              and (value >= 0 if name in ("prior_uncertainty", "model_error") else
                   value >= 1 if name == "numerics_uncertainty" else value > 0))
        if not ok or (typ is int and float(value) != int(value)):
            need = ("true or false" if typ is bool else
                    "one of " + ", ".join(repr(m) for m in STANDSTILL_MODES) if typ is str else
                    "a finite number >= 1" if name == "numerics_uncertainty" else
                    "a finite number >= 0" if name in ("prior_uncertainty", "model_error") else
                    "a whole number > 0" if typ is int else "a finite number > 0")
            raise ParameterError(f"{path}: [options] '{name}' = {value!r}: expected {need}")
        out[name] = typ(value)
    return out


def _experiment(i: int, table, path: Path, base: Params, plan: bool) -> ExperimentSpec:
    where = f"{path}: [[experiment]] {i}"
    if not isinstance(table, dict):
        raise ParameterError(f"{where}: expected a table [[experiment]] with kind = ..., file = ...")
    kind_name = table.get("kind")
    if kind_name is None:
        raise ParameterError(f"{where}: no 'kind'; allowed: {', '.join(KINDS)}")
    if kind_name not in KINDS:
        raise ParameterError(f"{where}: kind = {kind_name!r}: unknown{suggest(str(kind_name), KINDS)}; "
                             f"allowed: {', '.join(KINDS)}")
    kind = KINDS[kind_name]
    plan_keys = tuple(COMMON_OPTIONS) + tuple(OPTIONS[kind_name])
    allowed = _EXPERIMENT_KEYS + (plan_keys if plan else ())
    for key in table:
        if key not in allowed:
            hint = (" (a test option: it belongs in a plan, 'sgcmg identify --plan')" if key in plan_keys else
                    suggest(key, allowed))
            raise ParameterError(f"{where}: unknown key '{key}'{hint}; allowed: {', '.join(allowed)}")
    file = table.get("file")
    if plan:
        if file is not None:
            raise ParameterError(f"{where}: a plan's experiments have no 'file' (they are not recorded yet)")
        record = None
        label = table.get("label") or f"{kind_name}-{i}"
    else:
        if not isinstance(file, str) or not file:
            raise ParameterError(f"{where}: no 'file'; expected the record's CSV, relative to {path.name}")
        record = (path.parent / file).resolve()
        if not record.is_file():
            raise ParameterError(f"{where}: file = {file!r}: no such record ({record})")
        label = table.get("label") or file
    flags = {}
    for key, default in (("locked_gimbal", kind.locked_gimbal), ("holdout", False), ("resample", False),
                         ("static", False)):
        value = table.get(key, default)
        if not isinstance(value, bool):
            raise ParameterError(f"{where}: '{key}' = {value!r}: expected true or false")
        flags[key] = value
    if kind_name == "torque_twist" and not flags["locked_gimbal"]:
        raise ParameterError(f"{where}: a torque_twist test clamps the gimbal; 'locked_gimbal' = false is not "
                             f"allowed (use kind = 'tracking' for a free gimbal)")
    overrides = table.get("set", {})
    if not isinstance(overrides, dict):
        raise ParameterError(f"{where}: 'set' must be a table of parameter overrides, e.g. "
                             f"set = {{ \"control.speed_bandwidth\" = 10.0 }}")
    for key in overrides:
        if key.startswith("setup.") or key.startswith("scenario."):
            raise ParameterError(f"{where}: set '{key}': the test's set-up comes from its kind and the record "
                                 f"(use 'locked_gimbal'); allowed: keys of the servo and the bench")
    try:
        with_overrides(base, overrides)
    except ParameterError as exc:
        raise ParameterError(f"{where}: set: {exc}") from None
    noise = table.get("noise", {})
    if not isinstance(noise, dict):
        raise ParameterError(f"{where}: 'noise' must be a table {{ signal = sigma }}, e.g. {{ i_q = 0.002 }}")
    for key, value in noise.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{where}: noise '{key}' = {value!r}: expected a 1-sigma > 0 in the signal's unit")
    cutoff = table.get("cutoff_hz", kind.cutoff_hz)
    if isinstance(cutoff, bool) or not isinstance(cutoff, (int, float)) or not (math.isfinite(cutoff) and cutoff > 0):
        raise ParameterError(f"{where}: 'cutoff_hz' = {cutoff!r}: expected a frequency > 0 (Hz)")
    options = check_options(kind_name, {k: v for k, v in table.items() if k in plan_keys}, where) if plan else {}
    source, offsets = _static_keys(table, where, kind_name, flags["static"], plan)
    return ExperimentSpec(i, kind, str(label), record, flags["locked_gimbal"], dict(overrides),
                          {k: float(v) for k, v in noise.items()}, flags["holdout"], float(cutoff),
                          flags["resample"], options, flags["static"], source, offsets)


def _static_keys(table: dict, where: str, kind_name: str, static: bool, plan: bool) -> tuple[str, tuple]:
    """``torque_source`` and ``offsets`` of a static experiment, checked."""
    if not static:
        for key in ("torque_source", "offsets"):
            if key in table:
                raise ParameterError(f"{where}: '{key}' belongs to a static record; set static = true (kind = "
                                     f"\"torque_twist\") or remove it")
        return "sensor", ()
    if kind_name != "torque_twist":
        raise ParameterError(f"{where}: static = true fits the compliance law to a torque–twist record; allowed "
                             f"only with kind = \"torque_twist\" (this is {kind_name!r})")
    if plan:
        raise ParameterError(f"{where}: static = true belongs in an identification file with a record, not in a plan")
    if table.get("holdout", False):
        raise ParameterError(f"{where}: a static record is fitted, not predicted; holdout = true is not allowed")
    source = table.get("torque_source", "sensor")
    if source not in TORQUE_SOURCES:
        raise ParameterError(f"{where}: torque_source = {source!r}; allowed: "
                             f"{', '.join(repr(s) for s in TORQUE_SOURCES)}")
    offsets = table.get("offsets", [])
    allowed = STATIC_OFFSETS[source]
    if not isinstance(offsets, list) or not all(isinstance(o, str) for o in offsets):
        raise ParameterError(f"{where}: offsets = {offsets!r}: expected a list of column names, e.g. "
                             f"[{', '.join(repr(a) for a in allowed)}]")
    for name in offsets:
        if name not in allowed:
            raise ParameterError(f"{where}: offsets names '{name}'; allowed with torque_source = \"{source}\": "
                                 f"{', '.join(repr(a) for a in allowed)}")
        if offsets.count(name) > 1:
            raise ParameterError(f"{where}: offsets names '{name}' twice")
    return source, tuple(offsets)


def load_spec(path: str | Path, *, plan: bool = False) -> IdentifySpec:
    """Read and check an identification file (``plan``: a campaign plan, experiments without files).

    Raises
    ------
    ParameterError
        One line naming the file, the experiment and the key.
    """
    path = Path(path)
    doc = read_toml(path, "plan file" if plan else "identification file")
    for key in doc:
        if key not in _TOP_KEYS:
            raise ParameterError(f"{path}: unknown key '{key}'{suggest(key, _TOP_KEYS)}; allowed: "
                                 f"{', '.join(_TOP_KEYS)}")
    base, base_name = _base(doc, path)
    fit = _fit(doc, path)
    bounds = _bounds(doc, path)
    options = _options(doc, path)
    limits = _limits(doc, path, base, plan)
    design = _design(doc, path, plan)
    truth = doc.get("truth", {})
    if truth and not plan:
        raise ParameterError(f"{path}: [truth] belongs in a plan (sgcmg experiment --plan); an identification "
                             f"file's truth is what it estimates")
    if not isinstance(truth, dict):
        raise ParameterError(f"{path}: 'truth' must be a table [truth] of parameter overrides")
    try:
        with_overrides(base, truth)
    except ParameterError as exc:
        raise ParameterError(f"{path}: [truth]: {exc}") from None
    tables = doc.get("experiment")
    if not tables:
        raise ParameterError(f"{path}: no [[experiment]]; add one per record: kind = \"...\", file = \"...\"")
    if not isinstance(tables, list):
        raise ParameterError(f"{path}: 'experiment' must be an array of tables [[experiment]]")
    consider = _consider(doc, path, base, fit)
    experiments = [_experiment(i + 1, t, path, base, plan) for i, t in enumerate(tables)]
    labels = [e.label for e in experiments]
    dup = next((lab for lab in labels if labels.count(lab) > 1), None)
    if dup is not None:
        raise ParameterError(f"{path}: two experiments are named '{dup}'; give each its own file or 'label'")
    if not any(not e.holdout for e in experiments):
        raise ParameterError(f"{path}: every experiment is a holdout; at least one must be fitted")
    static = [e.static for e in experiments]
    if any(static) and not all(static):
        first = experiments[static.index(False)]
        raise ParameterError(f"{path}: {first.where} is replayed through the kernel and another experiment is "
                             f"static; fit static torque–twist records in an identification file of their own")
    if any(static):
        for key, given in (("fit", fit is not None), ("bounds", bool(doc.get("bounds")))):
            if given:
                raise ParameterError(f"{path}: '{key}' does not apply to static torque–twist records: a static fit "
                                     f"estimates every key of its compliance law (harmonic_drive.compliance_model) "
                                     f"within the law's own bounds; remove '{key}'")
        _static_consider(consider, experiments, path)
    if any(static) and not base.harmonic:
        raise ParameterError(f"{path}: static torque–twist records identify a harmonic drive's compliance; the base "
                             f"{base_name!r} has a {base.drive.kind} drive")
    compare = doc.get("compare_laws", False)
    if not isinstance(compare, bool):
        raise ParameterError(f"{path}: 'compare_laws' = {compare!r}: expected true or false")
    if compare and not all(static):
        raise ParameterError(f"{path}: compare_laws = true fits the compliance laws to static records; set "
                             f"static = true in each [[experiment]] (kind = \"torque_twist\")")
    return IdentifySpec(path, base, base_name, fit, bounds, experiments, dict(truth), options, consider, compare,
                        limits, design)
