"""Parameter sweeps: a TOML description of many cases, run in chunks, resumable.

A sweep file names one base parameter set and the keys to vary::

    base = "seed-harmonic"        # preset name or path of a parameter file
    scenario = "constant"         # a name, or a table as in [scenario]
    duration = 10.0               # s, merged into the scenario

    [grid]                        # crossed with each other
    "harmonic_drive.ratio" = { values = [30, 50, 80] }
    "harmonic_drive.stiffness" = { start = 3000.0, stop = 12000.0, num = 10 }
    "control.speed_bandwidth" = { start = 1.0, stop = 20.0, num = 5, log = true }

    [zip]                         # varied together, crossed with the grid
    "motor.inductance_d" = { values = [1e-3, 2e-3] }
    "motor.inductance_q" = { values = [1e-3, 2e-3] }

    [random]                      # n draws for each grid point
    n = 100
    seed = 1
    "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, std = 0.03 }
    "motor.resistance" = { dist = "normal", mean = 1.0, tol_pct = 10 }
    "harmonic_drive.coulomb_torque" = { dist = "uniform", low = 0.040, high = 0.052 }
    "harmonic_drive.stiffness" = { dist = "lognormal", median = 6340.0, sigma = 0.1 }

Optional top-level keys: ``chunk_size`` (cases per task, default 8) and
``max_cases`` (a guard against a typo that asks for billions of cases,
default 1 000 000).

Case order and count
--------------------
Case ids run 0 .. N-1.  The grid axes are crossed in file order with the
first axis varying slowest; the zip group is one more axis, after the grid
axes; the random draws vary fastest.  N = (product of grid sizes) x (zip
length) x n, each factor being 1 where its section is absent.

Random draws
------------
One ``numpy.random.default_rng(seed)`` draws ``n`` values for each random
key in file order.  The same ``n`` draws are reused at every grid point
(common random numbers): differences between grid points then come from
the grid keys alone, not from sampling noise.  The same file always gives
the same cases (for a given NumPy, whose ``Generator`` streams are stable
across releases in practice; a resumed sweep checks the stored case values).

Distributions: ``normal`` (``mean`` and ``std``, or ``mean`` and ``tol_pct``,
a tolerance of +-tol_pct % of the mean read as +-3 sigma, so
sigma = |mean| * tol_pct / 300), ``uniform`` (``low``, ``high``) and
``lognormal`` (``median`` > 0 and ``sigma``, the standard deviation of the
natural log: value = median * exp(sigma * N(0, 1))).  Draws are not truncated;
a draw that makes an invalid parameter set is caught by ``validate_case``
before any work starts.

Output directory
----------------
``run_sweep`` writes into ``out_dir``:

- ``sweep.toml``: the sweep in canonical form.  A rerun into the same
  directory continues the sweep only when its spec is the same
  (``chunk_size`` and ``max_cases`` may differ); otherwise it refuses.
- ``parts/part-<first case id>-<hash>.parquet``: one file per finished chunk,
  written to a temporary name, fsynced and renamed, so a killed process
  leaves either a whole part or none.  These are the journal a rerun resumes
  from; a part that cannot be read is renamed ``*.corrupt`` and its cases
  are run again.
- ``results.parquet``: all rows sorted by ``case_id``, rebuilt atomically at
  the end (and every ``rebuild_every`` seconds while running).

Columns: ``case_id``, every varied key under its dotted name, ``status``
(``"ok"`` or ``"failed"``), ``error`` (message or null) and the metrics the
batch function returned.

Execution
---------
Work is done by a batch function named ``"module:function"`` so that worker
processes can import it::

    run_batch(base: str, scenario: dict, cases: list[tuple[int, dict]]) -> list[dict]

returning one row ``{"case_id", "status", "error", **metrics}`` per case.
Without ``scheduler``, ``workers=None`` starts a local Dask cluster with one
single-threaded worker process per CPU, ``workers=N > 1`` one with N
processes, and ``workers=1`` runs the chunks in this process without Dask
(for debugging: breakpoints and tracebacks work, but a case that crashes the
interpreter ends the sweep).  ``scheduler="tcp://host:port"`` uses an
existing Dask cluster, whose workers must be able to import ``sgcmg`` and
the batch function's module.

A chunk whose batch function raises becomes failed rows for its cases.
A chunk whose worker dies is first rescheduled by Dask itself (up to the
scheduler's ``distributed.scheduler.allowed-failures``, default 3; tasks are
submitted with ``retries=1`` as well, which covers errors outside the batch
function); if it is still lost, each of its cases is retried once on its
own, and a case lost again becomes a failed row.  Either way the sweep goes
on.
"""

from __future__ import annotations

import collections
import contextlib
import difflib
import hashlib
import importlib
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "Axis",
    "Draw",
    "RandomSpec",
    "SweepError",
    "SweepSpec",
    "SweepWarning",
    "expand_cases",
    "iter_cases",
    "load_results",
    "load_sweep",
    "parse_sweep",
    "run_sweep",
    "sweep_to_toml",
]

DEFAULT_RUN_BATCH = "sgcmg.sim.engine:run_batch"
DEFAULT_CHUNK_SIZE = 8
DEFAULT_MAX_CASES = 1_000_000

Case = tuple[int, dict[str, object]]


class SweepError(ValueError):
    """An invalid sweep file, spec or output directory (CLI exit code 2)."""


class SweepWarning(UserWarning):
    """Something in an output directory was skipped or repaired."""


# --------------------------------------------------------------------------
# Spec
# --------------------------------------------------------------------------

_TOP_KEYS = ("base", "scenario", "duration", "grid", "zip", "random", "chunk_size", "max_cases")
_AXIS_KEYS = ("values", "start", "stop", "num", "log")
_DIST_KEYS = {
    "normal": (("mean", "std"), ("mean", "tol_pct")),
    "uniform": (("low", "high"),),
    "lognormal": (("median", "sigma"),),
}
_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)+$")


@dataclass(frozen=True, slots=True)
class Axis:
    """One varied key of ``[grid]`` or ``[zip]``.

    Attributes
    ----------
    key : str
        Dotted parameter key, e.g. ``"harmonic_drive.ratio"``.
    values : tuple
        The values the key takes, in order.
    rule : tuple of (str, object)
        The TOML table it came from (``values``, or ``start``/``stop``/``num``/
        ``log``), kept to write the spec back.
    """

    key: str
    values: tuple
    rule: tuple[tuple[str, object], ...]


@dataclass(frozen=True, slots=True)
class Draw:
    """One key of ``[random]``: a distribution and its parameters.

    Attributes
    ----------
    key : str
        Dotted parameter key.
    dist : str
        ``"normal"``, ``"uniform"`` or ``"lognormal"``.
    params : tuple of (str, float)
        As written: ``(mean, std)``, ``(mean, tol_pct)``, ``(low, high)`` or
        ``(median, sigma)``.
    """

    key: str
    dist: str
    params: tuple[tuple[str, float], ...]

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` values, shape (n,)."""
        p = dict(self.params)
        if self.dist == "normal":
            std = p["std"] if "std" in p else abs(p["mean"]) * p["tol_pct"] / 300.0
            return rng.normal(p["mean"], std, n)
        if self.dist == "uniform":
            return rng.uniform(p["low"], p["high"], n)
        return rng.lognormal(math.log(p["median"]), p["sigma"], n)


@dataclass(frozen=True, slots=True)
class RandomSpec:
    """The ``[random]`` section: ``n`` draws from ``default_rng(seed)``."""

    n: int
    seed: int
    draws: tuple[Draw, ...]


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """A validated sweep; build it with :func:`load_sweep` or :func:`parse_sweep`.

    Attributes
    ----------
    base : str
        Preset name, or absolute path of a parameter file.
    scenario : dict
        Scenario settings passed to the batch function (``name``, ``duration``,
        ...); treat as read-only.
    grid, zip : tuple of Axis
        Crossed axes, and axes varied together (all of one length).
    random : RandomSpec or None
        Random draws, crossed with the grid.
    chunk_size : int or None
        Cases per task, when the file sets it.
    max_cases : int
        Largest case count accepted.
    source : str
        Where the spec came from, for messages.
    """

    base: str
    scenario: dict
    grid: tuple[Axis, ...] = ()
    zip: tuple[Axis, ...] = ()
    random: RandomSpec | None = None
    chunk_size: int | None = None
    max_cases: int = DEFAULT_MAX_CASES
    source: str = field(default="<sweep>", compare=False)

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(a.key for a in self.grid)

    @property
    def zip_keys(self) -> tuple[str, ...]:
        return tuple(a.key for a in self.zip)

    @property
    def random_keys(self) -> tuple[str, ...]:
        return tuple(d.key for d in self.random.draws) if self.random else ()

    @property
    def varied_keys(self) -> tuple[str, ...]:
        """Every varied key: grid, then zip, then random, in file order."""
        return self.grid_keys + self.zip_keys + self.random_keys

    @property
    def n_cases(self) -> int:
        return _count(self.grid, self.zip, self.random)

    def identity(self) -> dict:
        """What decides the cases; two specs with equal identity resume each other."""
        data = _spec_to_data(self)
        data.pop("chunk_size", None)
        data.pop("max_cases", None)
        return data


def _count(grid, zip_axes, random) -> int:
    n = math.prod(len(a.values) for a in grid)
    if zip_axes:
        n *= len(zip_axes[0].values)
    if random is not None:
        n *= random.n
    return n


def _suggest(word: str, candidates: Iterable[str]) -> str:
    match = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{match[0]}'?)" if match else ""


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def load_sweep(path: str | os.PathLike, *, known_keys: Iterable[str] | None = None) -> SweepSpec:
    """Read and validate a sweep file.

    Parameters
    ----------
    path : path-like
        TOML sweep file.  A ``base`` that ends in ``.toml`` or contains a
        path separator is a parameter file, relative to this file's folder.
    known_keys : iterable of str, optional
        Dotted keys a parameter set accepts; when given, an unknown varied key
        is an error with a "did you mean" suggestion.

    Raises
    ------
    SweepError
        Unreadable file or any invalid entry; the message names the file, the
        key and what is allowed.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise SweepError(f"{path}: cannot read sweep file: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from exc
    return parse_sweep(data, source=str(path), base_dir=path.parent, known_keys=known_keys)


def parse_sweep(
    data: Mapping[str, object],
    *,
    source: str = "<sweep>",
    base_dir: str | os.PathLike | None = None,
    known_keys: Iterable[str] | None = None,
) -> SweepSpec:
    """Validate a sweep given as a dict (the parsed TOML); see :func:`load_sweep`."""

    def fail(where: str, what: str) -> SweepError:
        return SweepError(f"{source}: {where}: {what}")

    for key in data:
        if key not in _TOP_KEYS:
            raise fail(key, f"unknown top-level key{_suggest(key, _TOP_KEYS)}; allowed: {', '.join(_TOP_KEYS)}")
    known = set(known_keys) if known_keys is not None else None

    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise fail("base", "required: a preset name or the path of a parameter file")
    if base.endswith(".toml") or "/" in base or os.sep in base:
        base_path = Path(base)
        if not base_path.is_absolute():
            base_path = Path(base_dir or ".") / base_path
        base_path = base_path.resolve()
        if not base_path.is_file():
            raise fail("base", f"parameter file {base_path} does not exist")
        base = str(base_path)

    scen = data.get("scenario", {})
    if isinstance(scen, str):
        scenario: dict = {"name": scen}
    elif isinstance(scen, Mapping):
        scenario = dict(scen)
        if "name" in scenario and not isinstance(scenario["name"], str):
            raise fail("scenario.name", "must be a string such as 'constant' or 'sine'")
    else:
        raise fail("scenario", "must be a scenario name or a table like [scenario]")
    if isinstance(scenario.get("table"), str) and not Path(scenario["table"]).is_absolute():
        # like a parameter file's [scenario], a command table is relative to the file that names it
        scenario["table"] = str((Path(base_dir or ".") / scenario["table"]).resolve())
    if "duration" in data:
        if "duration" in scenario:
            raise fail("duration", "given both at top level and in [scenario]; give it once")
        scenario["duration"] = data["duration"]
    if "duration" in scenario:
        d = scenario["duration"]
        if not _is_number(d) or not (d > 0 and math.isfinite(d)):
            raise fail("duration", f"must be a number of seconds > 0, got {d!r}")
        scenario["duration"] = float(d)

    def check_key(section: str, key: str) -> None:
        if not _KEY_RE.match(key):
            top = _suggest(key, _TOP_KEYS)
            hint = f"{top}; top-level keys go before the first [section]" if top or key in _TOP_KEYS else ""
            raise fail(f"[{section}] {key!r}",
                       f"a varied key must be a dotted parameter key like 'harmonic_drive.ratio'{hint}")
        if known is not None and key not in known:
            raise fail(f"[{section}] {key!r}", f"unknown parameter key{_suggest(key, known)}")

    grid = tuple(_parse_axis(source, "grid", k, v, check_key) for k, v in _entries(data, "grid", source, _AXIS_KEYS))
    zip_axes = tuple(_parse_axis(source, "zip", k, v, check_key) for k, v in _entries(data, "zip", source, _AXIS_KEYS))
    if zip_axes:
        lengths = {a.key: len(a.values) for a in zip_axes}
        if len(set(lengths.values())) > 1:
            raise fail("[zip]", f"keys varied together must have equal lengths, got {lengths}")
    random = _parse_random(source, data, check_key)

    seen: dict[str, str] = {}
    for section, keys in (("grid", [a.key for a in grid]), ("zip", [a.key for a in zip_axes]),
                          ("random", [d.key for d in random.draws] if random else [])):
        for key in keys:
            if key in seen:
                raise fail(key, f"appears in both [{seen[key]}] and [{section}]; "
                                "a key may be varied in one section only")
            seen[key] = section

    chunk_size = data.get("chunk_size")
    if chunk_size is not None and (not isinstance(chunk_size, int) or isinstance(chunk_size, bool) or chunk_size < 1):
        raise fail("chunk_size", f"must be an integer >= 1, got {chunk_size!r}")
    max_cases = data.get("max_cases", DEFAULT_MAX_CASES)
    if not isinstance(max_cases, int) or isinstance(max_cases, bool) or max_cases < 1:
        raise fail("max_cases", f"must be an integer >= 1, got {max_cases!r}")
    count = _count(grid, zip_axes, random)
    if count > max_cases:
        raise fail("max_cases", f"the sweep has {count} cases, more than max_cases = {max_cases}; "
                   "reduce [grid]/[random] or raise max_cases")
    return SweepSpec(base=base, scenario=scenario, grid=grid, zip=zip_axes, random=random,
                     chunk_size=chunk_size, max_cases=max_cases, source=source)


def _entries(data, section, source, leaf_keys, reserved=()) -> list[tuple[str, object]]:
    """The (dotted key, table) pairs of a section.

    Unquoted dotted keys (``harmonic_drive.ratio = {...}``) parse in TOML as
    nested tables; they are flattened back so both spellings work.
    """
    table = data.get(section, {})
    if not isinstance(table, Mapping):
        raise SweepError(f"{source}: {section}: must be a table [{section}]")
    out: list[tuple[str, object]] = []

    def walk(t: Mapping, prefix: str) -> None:
        for k, v in t.items():
            if not prefix and k in reserved:
                continue
            name = f"{prefix}.{k}" if prefix else k
            nested = (isinstance(v, Mapping) and v and not any(x in v for x in leaf_keys)
                      and all(isinstance(x, Mapping) for x in v.values()))
            if nested:
                walk(v, name)
            else:
                out.append((name, v))

    walk(table, "")
    return out


def _parse_axis(source, section, key, rule, check_key) -> Axis:
    where = f"[{section}] {key!r}"

    def fail(what: str) -> SweepError:
        return SweepError(f"{source}: {where}: {what}")

    check_key(section, key)
    allowed = "{ values = [...] } or { start, stop, num } (add log = true for log spacing)"
    if not isinstance(rule, Mapping):
        raise fail(f"must be a table {allowed}, got {rule!r}")
    for k in rule:
        if k not in _AXIS_KEYS:
            raise fail(f"unknown entry '{k}'{_suggest(k, _AXIS_KEYS)}; allowed: {allowed}")
    if "values" in rule:
        if set(rule) != {"values"}:
            raise fail(f"'values' cannot be combined with {sorted(set(rule) - {'values'})}; allowed: {allowed}")
        values = rule["values"]
        if not isinstance(values, list) or not values:
            raise fail("'values' must be a non-empty list")
        kinds = {"number" if _is_number(v) else type(v).__name__ for v in values}
        if len(kinds) != 1 or kinds - {"number", "str", "bool"}:
            raise fail(f"'values' must all be numbers, all strings or all booleans, got {values!r}")
        if "number" in kinds and not all(math.isfinite(v) for v in values):
            raise fail("'values' must be finite numbers")
        return Axis(key, tuple(values), (("values", list(values)),))
    missing = [k for k in ("start", "stop", "num") if k not in rule]
    if missing:
        raise fail(f"missing {', '.join(missing)}; allowed: {allowed}")
    start, stop, num, log = rule["start"], rule["stop"], rule["num"], rule.get("log", False)
    for name, v in (("start", start), ("stop", stop)):
        if not _is_number(v) or not math.isfinite(v):
            raise fail(f"'{name}' must be a finite number, got {v!r}")
    if not isinstance(num, int) or isinstance(num, bool) or num < 1:
        raise fail(f"'num' must be an integer >= 1, got {num!r}")
    if not isinstance(log, bool):
        raise fail(f"'log' must be true or false, got {log!r}")
    if log:
        if start <= 0 or stop <= 0:
            raise fail(f"log spacing needs start > 0 and stop > 0, got start = {start}, stop = {stop}")
        values = np.geomspace(start, stop, num)
    else:
        values = np.linspace(start, stop, num)
    rule_items = (("start", float(start)), ("stop", float(stop)), ("num", num)) + ((("log", True),) if log else ())
    return Axis(key, tuple(float(v) for v in values), rule_items)


def _parse_random(source, data, check_key) -> RandomSpec | None:
    if "random" not in data:
        return None
    table = data["random"]
    if not isinstance(table, Mapping):
        raise SweepError(f"{source}: random: must be a table [random]")
    n, seed = table.get("n"), table.get("seed", 0)
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise SweepError(f"{source}: [random] n: must be an integer >= 1 (draws per grid point), got {n!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SweepError(f"{source}: [random] seed: must be an integer >= 0, got {seed!r}")
    draws = []
    for key, rule in _entries(data, "random", source, ("dist",), reserved=("n", "seed")):
        where = f"[random] {key!r}"
        if key not in ("n", "seed") and "." not in key and _suggest(key, ("n", "seed")):
            raise SweepError(f"{source}: {where}: unknown entry{_suggest(key, ('n', 'seed'))}")
        check_key("random", key)
        draws.append(_parse_draw(source, where, key, rule))
    if not draws:
        raise SweepError(f"{source}: [random]: needs at least one key to draw, "
                         "e.g. \"bearing.coulomb_torque\" = { dist = \"normal\", mean = 0.3, std = 0.03 }")
    return RandomSpec(n=n, seed=seed, draws=tuple(draws))


def _parse_draw(source, where, key, rule) -> Draw:
    def fail(what: str) -> SweepError:
        return SweepError(f"{source}: {where}: {what}")

    forms = "; ".join(f"dist = \"{d}\" with " + " | ".join(", ".join(f) for f in fs) for d, fs in _DIST_KEYS.items())
    if not isinstance(rule, Mapping):
        raise fail(f"must be a table {{ dist = ..., ... }}: {forms}")
    dist = rule.get("dist")
    if dist not in _DIST_KEYS:
        hint = _suggest(dist, _DIST_KEYS) if isinstance(dist, str) else ""
        raise fail(f"unknown dist {dist!r}{hint}; allowed: {forms}")
    given = set(rule) - {"dist"}
    form = next((f for f in _DIST_KEYS[dist] if set(f) == given), None)
    if form is None:
        allowed_names = sorted({k for f in _DIST_KEYS[dist] for k in f})
        unknown = sorted(given - set(allowed_names))
        hint = _suggest(unknown[0], allowed_names) if unknown else ""
        raise fail(f"dist = \"{dist}\" takes " + " or ".join("{" + ", ".join(f) + "}" for f in _DIST_KEYS[dist])
                   + f", got {{{', '.join(sorted(given))}}}{hint}")
    params = []
    for name in form:
        v = rule[name]
        if not _is_number(v) or not math.isfinite(v):
            raise fail(f"'{name}' must be a finite number, got {v!r}")
        params.append((name, float(v)))
    p = dict(params)
    for name in ("std", "sigma", "tol_pct"):
        if name in p and p[name] < 0:
            raise fail(f"'{name}' must be >= 0, got {p[name]}")
    if dist == "uniform" and p["high"] < p["low"]:
        raise fail(f"'high' must be >= 'low', got low = {p['low']}, high = {p['high']}")
    if dist == "lognormal" and p["median"] <= 0:
        raise fail(f"'median' must be > 0, got {p['median']}")
    return Draw(key, dist, tuple(params))


# --------------------------------------------------------------------------
# Canonical TOML (sweep.toml in the output directory)
# --------------------------------------------------------------------------

def _spec_to_data(spec: SweepSpec) -> dict:
    data: dict = {"base": spec.base, "scenario": dict(spec.scenario)}
    if spec.chunk_size is not None:
        data["chunk_size"] = spec.chunk_size
    data["max_cases"] = spec.max_cases
    if spec.grid:
        data["grid"] = {a.key: dict(a.rule) for a in spec.grid}
    if spec.zip:
        data["zip"] = {a.key: dict(a.rule) for a in spec.zip}
    if spec.random:
        r = {"n": spec.random.n, "seed": spec.random.seed}
        r.update({d.key: {"dist": d.dist, **dict(d.params)} for d in spec.random.draws})
        data["random"] = r
    return data


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} ({type(v).__name__}) to TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def sweep_to_toml(spec: SweepSpec) -> str:
    """The spec as a TOML sweep file that :func:`load_sweep` reads back to an equal spec."""
    data = _spec_to_data(spec)
    lines = [f"# sgcmg sweep: {spec.n_cases} cases over {', '.join(spec.varied_keys) or 'no keys'}"]
    for key in ("base", "chunk_size", "max_cases"):
        if key in data:
            lines.append(f"{key} = {_toml_value(data[key])}")
    for section in ("scenario", "grid", "zip", "random"):
        if section in data:
            lines.append(f"\n[{section}]")
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data[section].items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------
# Cases
# --------------------------------------------------------------------------

def iter_cases(spec: SweepSpec) -> Iterator[Case]:
    """Yield ``(case_id, overrides)`` in case-id order; see the module docstring."""
    draws: list[tuple[str, np.ndarray]] = []
    n_draws = 1
    if spec.random is not None:
        rng = np.random.default_rng(spec.random.seed)
        n_draws = spec.random.n
        draws = [(d.key, d.sample(rng, n_draws)) for d in spec.random.draws]
    zip_points = list(zip(*(a.values for a in spec.zip))) if spec.zip else [()]
    case_id = 0
    for grid_point in itertools.product(*(a.values for a in spec.grid)):
        for zip_point in zip_points:
            fixed = dict(zip(spec.grid_keys, grid_point))
            fixed.update(zip(spec.zip_keys, zip_point))
            for j in range(n_draws):
                overrides = dict(fixed)
                overrides.update((key, float(values[j])) for key, values in draws)
                yield case_id, overrides
                case_id += 1


def expand_cases(spec: SweepSpec, validate_case: Callable[[dict], None] | None = None) -> list[Case]:
    """All cases of a sweep as ``[(case_id, overrides), ...]``, ids 0..N-1.

    Parameters
    ----------
    spec : SweepSpec
    validate_case : callable, optional
        Called with each case's overrides; raises (typically ``ValueError``)
        for a case that cannot be run.  Every case is checked and all
        failures are reported in one :class:`SweepError`.
    """
    cases = list(iter_cases(spec))
    if validate_case is not None:
        _validate(spec, cases, validate_case)
    return cases


def _validate(spec: SweepSpec, cases: Iterable[Case], validate_case: Callable[[dict], None], shown: int = 5) -> None:
    failures: list[str] = []
    n_bad = n_all = 0
    for case_id, overrides in cases:
        n_all += 1
        try:
            validate_case(dict(overrides))
        except Exception as exc:  # the hook's own error type is not known here
            n_bad += 1
            if len(failures) < shown:
                failures.append(f"case {case_id} {overrides}: {exc}")
    if n_bad:
        more = f"\n  ... and {n_bad - shown} more" if n_bad > shown else ""
        raise SweepError(f"{spec.source}: {n_bad} of {n_all} cases are invalid:\n  "
                         + "\n  ".join(failures) + more)


# --------------------------------------------------------------------------
# Batch function and chunk wrapper (runs on workers)
# --------------------------------------------------------------------------

@lru_cache(maxsize=8)
def _import_function(path: str) -> Callable:
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise SweepError(f"run_batch: {path!r} must be 'module:function', e.g. {DEFAULT_RUN_BATCH!r}")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise SweepError(f"run_batch: cannot import module {module_name!r}: {exc}") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise SweepError(f"run_batch: module {module_name!r} has no {attr!r}") from None
    if not callable(obj):
        raise SweepError(f"run_batch: {path!r} is not callable")
    return obj


def _failed_rows(cases: Sequence[Case], message: str) -> list[dict]:
    return [{"case_id": cid, **ov, "status": "failed", "error": message} for cid, ov in cases]


def _run_chunk(run_batch: str, base: str, scenario: dict, cases: list[Case]) -> list[dict]:
    """Run one chunk and return its finished rows (overrides, status, error, metrics).

    Exceptions from the batch function become failed rows, so a bad case
    never stops the sweep; malformed answers are reported the same way.
    """
    try:
        fn = _import_function(run_batch)
        results = fn(base, dict(scenario), [(cid, dict(ov)) for cid, ov in cases])
        by_id = {r["case_id"]: r for r in results}
    except Exception as exc:
        return _failed_rows(cases, f"{type(exc).__name__}: {exc}")
    rows = []
    for cid, ov in cases:
        r = by_id.get(cid)
        if r is None:
            rows += _failed_rows([(cid, ov)], "run_batch returned no row for this case")
            continue
        status = r.get("status")
        error = r.get("error")
        if status not in ("ok", "failed"):
            status, error = "failed", f"run_batch returned status {status!r} (allowed: 'ok', 'failed')"
        metrics = {k: v for k, v in r.items() if k not in ("case_id", "status", "error") and k not in ov}
        rows.append({"case_id": cid, **ov, "status": status, "error": None if error is None else str(error),
                     **metrics})
    return rows


# --------------------------------------------------------------------------
# Output directory
# --------------------------------------------------------------------------

def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _atomic_write(path: Path, write: Callable) -> None:
    """Write via ``write(file)`` to a temporary name, fsync, then rename to ``path``."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    _fsync_dir(path.parent)


def _arrow_safe(df: pd.DataFrame) -> pd.DataFrame:
    """Object columns holding several kinds of value (say str and float) as strings."""
    for col in df.columns[df.dtypes == object]:
        kinds = {type(v) for v in df[col] if v is not None and not (isinstance(v, float) and math.isnan(v))}
        if len(kinds) > 1 and not kinds <= {int, float}:
            df[col] = [None if v is None or (isinstance(v, float) and math.isnan(v)) else str(v) for v in df[col]]
    return df


def _write_parquet(path: Path, df: pd.DataFrame) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(_arrow_safe(df), preserve_index=False)
    _atomic_write(path, lambda f: pq.write_table(table, f))


def _part_name(fingerprint: str, case_ids: Sequence[int]) -> str:
    digest = hashlib.sha1(json.dumps([fingerprint, list(case_ids)]).encode()).hexdigest()[:12]
    return f"part-{case_ids[0]:09d}-{digest}.parquet"


@contextlib.contextmanager
def _lock(out_dir: Path) -> Iterator[None]:
    try:
        import fcntl
    except ImportError:  # not POSIX: no guard against two runs into one directory
        yield
        return
    with open(out_dir / ".sweep.lock", "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"{out_dir}: another sweep is running into this directory") from None
        yield


def _check_same_sweep(spec: SweepSpec, out_dir: Path) -> None:
    """Refuse a directory that holds another sweep's results."""
    toml_path = out_dir / "sweep.toml"
    if toml_path.exists():
        old = load_sweep(toml_path)
        old_id, new_id = old.identity(), spec.identity()
        if old_id != new_id:
            differ = sorted(k for k in old_id.keys() | new_id.keys() if old_id.get(k) != new_id.get(k))
            raise SweepError(f"{out_dir}: holds a different sweep (sweep.toml differs in {', '.join(differ)}); "
                             "use another output directory, or delete this one to start again")
        return
    if any((out_dir / "parts").glob("part-*.parquet")):
        raise SweepError(f"{out_dir}: has parts/ but no sweep.toml, so they cannot be matched to this sweep; "
                         "use another output directory")


def _read_parts(out_dir: Path) -> list[pd.DataFrame]:
    """Every readable part, sorted by first case id; unreadable ones are set aside."""
    import pyarrow.parquet as pq

    parts_dir = out_dir / "parts"
    for stale in parts_dir.glob(".part-*.tmp-*"):  # a writer killed before its rename
        stale.unlink(missing_ok=True)
    frames = []
    for path in sorted(parts_dir.glob("part-*.parquet")):
        try:
            frame = pq.read_table(path).to_pandas()
            if "case_id" not in frame.columns or "status" not in frame.columns:
                raise ValueError("no case_id/status column")
        except Exception as exc:  # pyarrow raises several types for a damaged file
            warnings.warn(f"{path}: unreadable part ({exc}); its cases will be run again", SweepWarning,
                          stacklevel=3)
            os.replace(path, path.with_name(path.name + ".corrupt"))
            continue
        frames.append(frame)
    return frames


def _check_parts(spec: SweepSpec, out_dir: Path, frames: list[pd.DataFrame], expected: dict[int, dict]) -> None:
    """Stored case values must be this sweep's (guards against a changed RNG or edited parts)."""
    keys = list(spec.varied_keys)
    for frame in frames:
        absent = [k for k in keys if k not in frame.columns]
        if absent:
            raise SweepError(f"{out_dir}: a stored part lacks the varied keys {absent}; use another output directory")
        for cid, *values in frame[["case_id", *keys]].itertuples(index=False):
            ov = expected.get(int(cid))
            if ov is None or any(ov[k] != v for k, v in zip(keys, values)):
                raise SweepError(f"{out_dir}: stored case {cid} ({dict(zip(keys, values))}) is not this sweep's "
                                 f"case {cid} ({ov}); use another output directory")


def _combine(spec: SweepSpec, frames: list[pd.DataFrame]) -> pd.DataFrame:
    """One table, one row per case id, sorted, with the leading columns fixed."""
    frames = sorted((f for f in frames if len(f)), key=lambda f: int(f["case_id"].iloc[0]))
    if not frames:
        return pd.DataFrame(columns=["case_id", *spec.varied_keys, "status", "error"])
    df = pd.concat(frames, ignore_index=True, sort=False).sort_values("case_id", kind="stable")
    n_dup = int(df["case_id"].duplicated().sum())
    if n_dup:
        warnings.warn(f"{n_dup} case ids appear in more than one part; keeping the first", SweepWarning,
                      stacklevel=3)
        df = df.drop_duplicates("case_id", keep="first")
    lead = ["case_id", *spec.varied_keys, "status", "error"]
    for col in lead:
        if col not in df.columns:
            df[col] = None
    df = df[lead + [c for c in df.columns if c not in lead]].reset_index(drop=True)
    df["case_id"] = df["case_id"].astype("int64")
    return df


def load_results(out_dir: str | os.PathLike) -> pd.DataFrame:
    """The results of a sweep directory: ``results.parquet``, or the parts so far if it is not there yet."""
    out_dir = Path(out_dir)
    results = out_dir / "results.parquet"
    if results.exists():
        return pd.read_parquet(results)
    import pyarrow as pa

    spec = load_sweep(out_dir / "sweep.toml")
    df = _combine(spec, _read_parts(out_dir))
    return pa.Table.from_pandas(_arrow_safe(df), preserve_index=False).to_pandas()  # the dtypes of the file


# --------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------

def _chunks(cases: Iterable[Case], size: int) -> Iterator[list[Case]]:
    it = iter(cases)
    while chunk := list(itertools.islice(it, size)):
        yield chunk


def _execute_local(run_batch: str, spec: SweepSpec, chunks: Iterator[list[Case]], done: Callable) -> None:
    for chunk in chunks:
        done(chunk, _run_chunk(run_batch, spec.base, spec.scenario, chunk))


def _execute_dask(client, run_batch: str, spec: SweepSpec, chunks: Iterator[list[Case]], done: Callable) -> None:
    """Keep a bounded number of chunks in flight; write each as it finishes.

    A chunk lost with its worker (``KilledWorker`` once the scheduler's
    ``allowed-failures`` are used up, or a lost or cancelled task) is retried
    once, case by case, one retry at a time: the case that kills workers then
    takes no innocent case down with it a second time, and the others of its
    chunk (and any queued behind it on the dying worker) still finish.
    """
    from distributed import as_completed

    in_flight: dict[str, tuple[list[Case], bool]] = {}
    retry_queue: collections.deque[list[Case]] = collections.deque()
    retrying = False
    scenario = dict(spec.scenario)

    def submit(chunk: list[Case], is_retry: bool):
        fut = client.submit(_run_chunk, run_batch, spec.base, scenario, chunk, retries=1, pure=False,
                            key=f"sgcmg-sweep-{chunk[0][0]}-{uuid.uuid4().hex[:8]}")
        in_flight[fut.key] = (chunk, is_retry)
        return fut

    window = max(4, 2 * sum(client.nthreads().values()))
    pending = as_completed([submit(c, False) for c in itertools.islice(chunks, window)])
    for fut in pending:
        chunk, is_retry = in_flight.pop(fut.key)
        try:
            rows = fut.result()
        except Exception as exc:  # KilledWorker, a lost or cancelled task, ...
            if is_retry:
                done(chunk, _failed_rows(chunk, f"failed twice on the cluster (in its chunk, then alone): "
                                                f"{type(exc).__name__}: {exc}"))
            else:
                retry_queue.extend([case] for case in chunk)
        else:
            done(chunk, rows)
        fut.release()
        retrying = retrying and not is_retry
        if retry_queue and not retrying:
            pending.add(submit(retry_queue.popleft(), True))
            retrying = True
        if not is_retry and (nxt := next(chunks, None)) is not None:
            pending.add(submit(nxt, False))


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike,
    *,
    run_batch: str = DEFAULT_RUN_BATCH,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
    validate_case: Callable[[dict], None] | None = None,
    rebuild_every: float | None = 300.0,
) -> pd.DataFrame:
    """Run (or continue) a sweep into ``out_dir`` and return its results table.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path-like
        Output directory (created); see the module docstring for its layout.
        Rerunning the same spec into it runs only the cases not finished.
    run_batch : str
        ``"module:function"`` of the batch function; imported by each worker.
    workers : int, optional
        Local worker processes (default: one per CPU); 1 runs in this
        process without Dask.  Not allowed together with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. ``"tcp://127.0.0.1:8786"``.
    chunk_size : int, optional
        Cases per task; default: the file's ``chunk_size``, else 8.  Larger
        chunks mean fewer tasks and part files, smaller ones finer resume.
    progress : bool
        Show a progress bar (cases done/total, rate, ETA) on stderr.
    validate_case : callable, optional
        Called with the overrides of every case to be run before any work;
        all failures are raised as one :class:`SweepError`.
    rebuild_every : float or None
        Seconds between rebuilds of ``results.parquet`` while running
        (None: only at the end).

    Returns
    -------
    pandas.DataFrame
        One row per case, sorted by ``case_id``; the contents of
        ``results.parquet``.
    """
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise SweepError(f"workers: must be an integer >= 1, got {workers!r}")
    if workers is not None and scheduler is not None:
        raise SweepError("workers: give either workers (a local cluster) or scheduler (an existing one), not both")
    size = chunk_size or spec.chunk_size or DEFAULT_CHUNK_SIZE
    if size < 1:
        raise SweepError(f"chunk_size: must be an integer >= 1, got {size!r}")
    _import_function(run_batch)  # fail here, not in every task, if the path is wrong

    out_dir = Path(out_dir)
    (out_dir / "parts").mkdir(parents=True, exist_ok=True)
    with _lock(out_dir):
        _check_same_sweep(spec, out_dir)
        frames = _read_parts(out_dir)
        if frames:
            _check_parts(spec, out_dir, frames, dict(iter_cases(spec)))
        finished = set().union(*(set(f["case_id"].astype(int)) for f in frames)) if frames else set()
        pending = [c for c in iter_cases(spec) if c[0] not in finished]
        if validate_case is not None:
            _validate(spec, pending, validate_case)
        if not (out_dir / "sweep.toml").exists():  # only now, so a rejected spec leaves the directory reusable
            text = sweep_to_toml(spec)
            _atomic_write(out_dir / "sweep.toml", lambda f: f.write(text.encode()))

        fingerprint = hashlib.sha1(json.dumps(spec.identity(), sort_keys=True).encode()).hexdigest()
        results_path = out_dir / "results.parquet"
        last_rebuild = time.monotonic()
        n_failed = sum(int((f["status"] != "ok").sum()) for f in frames)

        from tqdm import tqdm

        bar = tqdm(total=spec.n_cases, initial=spec.n_cases - len(pending), unit="case", file=sys.stderr,
                   disable=not progress, dynamic_ncols=True, desc="sweep")

        def done(chunk: list[Case], rows: list[dict]) -> None:
            nonlocal last_rebuild, n_failed
            frame = pd.DataFrame(rows)
            _write_parquet(out_dir / "parts" / _part_name(fingerprint, [c[0] for c in chunk]), frame)
            frames.append(frame)
            n_failed += int((frame["status"] != "ok").sum())
            bar.update(len(chunk))
            bar.set_postfix(failed=n_failed, refresh=False)
            if rebuild_every is not None and time.monotonic() - last_rebuild > rebuild_every:
                _write_parquet(results_path, _combine(spec, frames))
                last_rebuild = time.monotonic()

        chunks = _chunks(pending, size)
        try:
            if pending and scheduler is None and workers == 1:
                _execute_local(run_batch, spec, chunks, done)
            elif pending:
                from distributed import Client, LocalCluster

                if scheduler is not None:
                    with Client(scheduler) as client:
                        _execute_dask(client, run_batch, spec, chunks, done)
                else:
                    n = workers or os.cpu_count() or 1
                    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
                        _execute_dask(client, run_batch, spec, chunks, done)
        finally:
            bar.close()

        df = _combine(spec, frames)
        if len(df) != spec.n_cases or not np.array_equal(df["case_id"].to_numpy(), np.arange(spec.n_cases)):
            raise RuntimeError(f"{out_dir}: the sweep ended with {len(df)} rows for {spec.n_cases} cases")
        _write_parquet(results_path, df)
        return pd.read_parquet(results_path)
