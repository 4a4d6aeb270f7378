"""Reading a bench record for identification, with every check that makes a fit meaningful.

A record is refused (one line naming the file, the row or the column) when
its ``t`` is not strictly increasing or not uniform within 1 % (unless the
experiment allows resampling), when it lacks the input columns of its kind
or the signals its kind is compared on, when it is shorter than its kind
needs, when a value is not a finite number, and when its values are
implausible for their unit (a rate in deg/s where rad/s is expected, an
angle in encoder counts, a current in mA, a torque in N·mm), judged against
what the prior servo can do.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...analysis.fitting import lowpass_decimate, rate_from_angle
from ...params import ParameterError, Params
from ...params.overrides import suggest
from ...sim.layout import SIGNAL_NAMES
from ...sim.records import INPUT_COLUMNS, INPUT_UNITS, check_times_increase, hold, read_columns, write_columns
from .kinds import Kind
from .spec import ExperimentSpec

__all__ = ["Record", "load_record", "check_time", "in_gaps", "resample_note", "UNIFORM_TOLERANCE", "MAX_GAP_STEPS"]

#: Largest relative deviation of a sample step from the record's median step.
UNIFORM_TOLERANCE = 0.01
#: A value beyond this many times what the prior servo can reach is taken for a unit slip.
PLAUSIBLE_FACTOR = 1.5
#: With ``resample = true``, a step in ``t`` longer than this many median steps is a gap in the log: the grid's
#: samples inside it lie on a chord nobody measured.
MAX_GAP_STEPS = 10.0
#: Ratio of the commanded to the measured gimbal rate beyond which a unit slip is reported.
RATIO_LIMIT = 5.0


@dataclass
class Record:
    """A checked record: times from its first row, its sample rate and its columns (NaN = missing).

    Attributes
    ----------
    path : Path
        The file (or its uniform resampling, when the experiment allows it).
    source : Path
        The file as given.
    t : float[n]
        Times from the first row, s.
    fs : float
        Sample rate, Hz (1 / median step).
    columns : dict of str to float[n]
        Input and signal columns.
    lines : int[n]
        Line of each row in the file.
    resample : dict or None
        With ``resample = true`` on a non-uniform ``t``, what the resampling did (:func:`resample_note`).
    """

    path: Path
    source: Path
    t: np.ndarray
    fs: float
    columns: dict
    lines: np.ndarray
    resample: dict | None = None

    @property
    def duration(self) -> float:
        """Length of the record, s (its samples times the step)."""
        return self.t.size / self.fs

    def filled(self, name: str) -> np.ndarray:
        """Column ``name`` with its missing values interpolated linearly in t (as recorded where it has none)."""
        v = self.columns[name]
        ok = np.isfinite(v)
        return v if ok.all() else np.interp(self.t, self.t[ok], v[ok])

    def has(self, name: str) -> bool:
        """Whether the record has a column ``name`` with at least one finite value."""
        return name in self.columns and bool(np.any(np.isfinite(self.columns[name])))


def check_time(cols, path: Path, allow_resample: bool) -> tuple[np.ndarray, float, bool]:
    """The time column ``t`` of a record's columns, checked: present, at least three rows, none empty,
    increasing, and uniform within :data:`UNIFORM_TOLERANCE` of the median step unless ``allow_resample``.

    Returns (t in s, the sample rate 1/median step in Hz, whether any step is off the median).  Raises
    :class:`~sgcmg.params.ParameterError` naming ``path`` and the line.
    """
    if "t" not in cols.data:
        raise ParameterError(f"{path}: no 't' column; a record needs 't' (s) and its input and signal columns")
    t = cols.data["t"]
    if t.size < 3:
        raise ParameterError(f"{path}: {t.size} data row(s); a record needs many samples")
    missing = np.flatnonzero(np.isnan(t))
    if missing.size:
        raise ParameterError(f"{path}: line {cols.lines[missing[0]]}: 't' is empty; every row needs its time")
    check_times_increase(t, cols.lines, path)
    step = np.diff(t)
    dt = float(np.median(step))
    off = np.flatnonzero(np.abs(step - dt) > UNIFORM_TOLERANCE * dt)
    if off.size and not allow_resample:
        k = int(off[0])
        raise ParameterError(f"{path}: line {cols.lines[k + 1]}: t = {t[k + 1]:.9g} s is {step[k]:.6g} s after the "
                             f"previous row; the record's step is {dt:.6g} s and must be uniform within 1 % "
                             f"(set resample = true in the experiment to interpolate onto a uniform grid)")
    return t, 1.0 / dt, bool(off.size)


def in_gaps(t: np.ndarray, grid: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Which samples of a uniform ``grid`` (s, step ``dt``) lie strictly inside a gap of the recorded times ``t``
    (a step longer than :data:`MAX_GAP_STEPS` steps), and the index k of each gap's row before it (t[k] to t[k+1])."""
    step = np.diff(t)
    right = np.clip(np.searchsorted(t, grid, side="right"), 1, t.size - 1)
    tol = 1e-6 * dt    # a grid sample on a recorded time, but for rounding, is measured
    inside = (step[right - 1] > MAX_GAP_STEPS * dt) & (grid > t[right - 1] + tol) & (grid < t[right] - tol)
    return inside, np.flatnonzero(step > MAX_GAP_STEPS * dt)


def resample_note(t: np.ndarray, grid: np.ndarray, inside: np.ndarray, gaps: np.ndarray, how: str,
                  gap_fate: str) -> dict:
    """What fit.json and the console say of a record resampled from its times ``t`` onto ``grid`` (s): the step,
    the samples and rows, the extreme steps, each gap's start and end, and a sentence; ``how`` the interpolation,
    ``gap_fate`` what became of the ``inside`` samples (``{n}`` their number)."""
    step = np.diff(t)
    dt = float(grid[1] - grid[0]) if grid.size > 1 else float(np.median(step))
    return {"step_s": dt, "samples": int(grid.size), "rows": int(t.size), "start_s": float(t[0]),
            "end_s": float(grid[-1]), "largest_step_s": float(step.max()), "smallest_step_s": float(step.min()),
            "gaps": [[float(t[k]), float(t[k + 1])] for k in gaps], "left_out_in_gaps": int(inside.sum()),
            "note": f"t not uniform: resampled by {how} onto a uniform grid of step {dt:.6g} s (the median step), "
                    f"{grid.size} samples from {t.size} rows"
                    + (f"; {len(gaps)} gap(s) longer than {MAX_GAP_STEPS:g} steps (the first from t = "
                       f"{t[gaps[0]]:.6g} s to {t[gaps[0] + 1]:.6g} s): {gap_fate.format(n=int(inside.sum()))}"
                       if len(gaps) else "")}


def _copy(cols, data: dict, t: np.ndarray, fs: float, folder: Path, resample: bool) -> tuple:
    """The record as the replay reads it: the columns the fit uses, on a uniform grid at the median step when
    ``resample`` (inputs held, signals interpolated linearly; inside a gap of the log the inputs interpolated
    linearly and the signals missing).  Returns (the copy's path, its times, its columns, and None or the
    resampling's :func:`resample_note` with the line of the row that ends the first gap)."""
    grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fs)) + 1) / fs if resample else t
    inside, gaps = in_gaps(t, grid, 1.0 / fs) if resample else (np.zeros(grid.size, dtype=bool), [])
    out = {}
    for name, v in data.items():
        if not resample:
            out[name] = v
        elif name in INPUT_COLUMNS:
            out[name] = hold(t - t[0], v, grid - t[0])
            # Across a gap the bench went on applying a command nobody logged: a line between the rows either side
            # follows a ramp or a sine, where holding the last row steps at the gap's end.
            out[name][inside] = np.interp(grid[inside], t, v)
        else:
            ok = np.isfinite(v)
            out[name] = np.interp(grid, t[ok], v[ok]) if ok.sum() >= 2 else np.full(grid.size, np.nan)
            out[name][inside] = np.nan
    note = None
    if resample:
        note = resample_note(t, grid, inside, gaps, "holding the inputs and interpolating the signals linearly",
                             "the inputs are interpolated linearly across them and the signals' {n} resampled "
                             "samples inside them are missing values")
        note["first_gap_line"] = int(cols.lines[gaps[0] + 1]) if len(gaps) else None
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{Path(cols.path).stem}.{'resampled' if resample else 'replay'}.csv"
    write_columns(path, grid, out)
    return path, grid, out, note


def _plausibility(rec: Record, kind: Kind, p: Params, locked: bool) -> None:
    """Refuse values the prior servo cannot produce: a unit slip is likelier than a new servo."""
    d = p.derived()
    path = rec.source
    w_motor = d.voltage_limit / (p.motor.pole_pairs * p.motor.flux_linkage)   # no-load motor speed, rad/s
    w_gimbal = w_motor / d.ratio
    cols = rec.columns
    if "gimbal_rate_cmd" in cols:
        c = cols["gimbal_rate_cmd"]
        k = int(np.argmax(np.abs(c)))
        if abs(c[k]) > PLAUSIBLE_FACTOR * w_gimbal:
            raise ParameterError(
                f"{path}: line {rec.lines[k]}: gimbal_rate_cmd = {c[k]:.6g} rad/s is beyond the servo's no-load "
                f"rate {w_gimbal:.4g} rad/s ({math.degrees(w_gimbal):.4g} deg/s); is it in deg/s? expected rad/s")
    for name, w_max, bits in (("motor_angle", w_motor, p.sensors.motor_encoder_bits),
                              ("gimbal_angle", w_gimbal, p.sensors.gimbal_encoder_bits)):
        if not rec.has(name) or (name == "gimbal_angle" and locked):
            continue
        if np.isfinite(cols[name]).sum() < 8:
            continue
        rate = lowpass_decimate(rate_from_angle(rec.filled(name), rec.fs), rec.fs, min(20.0, 0.2 * rec.fs))
        peak = float(np.max(np.abs(rate)))
        if peak > PLAUSIBLE_FACTOR * w_max:
            raise ParameterError(
                f"{path}: column '{name}' changes at up to {peak:.4g} rad/s, beyond the servo's no-load "
                f"{'motor speed' if name == 'motor_angle' else 'gimbal rate'} {w_max:.4g} rad/s; is it in encoder "
                f"counts (2^{bits} per revolution) or degrees? expected rad")
    if "gimbal_rate_cmd" in cols and not locked and kind.mode == "speed":
        c = cols["gimbal_rate_cmd"]
        for name in ("gimbal_angle", "motor_angle"):
            if not rec.has(name):
                continue
            rate = rate_from_angle(rec.filled(name), rec.fs) / (d.ratio if name == "motor_angle" else 1.0)
            slow = lowpass_decimate(rate, rec.fs, min(2.0, 0.2 * rec.fs))
            cmd = lowpass_decimate(c, rec.fs, min(2.0, 0.2 * rec.fs))
            rms_cmd, rms_rate = float(np.sqrt(np.mean(cmd**2))), float(np.sqrt(np.mean(slow**2)))
            if rms_cmd > 0 and rms_rate > 0:
                ratio = rms_cmd / rms_rate
                if ratio > RATIO_LIMIT or ratio < 1.0 / RATIO_LIMIT:
                    hint = (" (57.3: one is in degrees, rad expected)" if 40 < max(ratio, 1 / ratio) < 80 else "")
                    raise ParameterError(
                        f"{path}: gimbal_rate_cmd is {ratio:.3g} times the gimbal rate that '{name}' shows{hint}; "
                        f"check the units: rad/s for the command, rad for the angle")
            break
    i_lim = d.current_limit
    for name in ("i_q", "i_d", "i_q_cmd", "current_injection"):
        if not rec.has(name):
            continue
        v = cols[name]
        k = int(np.nanargmax(np.abs(v)))
        limit = i_lim if name in ("i_q_cmd",) else PLAUSIBLE_FACTOR * i_lim
        if abs(v[k]) > limit:
            raise ParameterError(
                f"{path}: line {rec.lines[k]}: {name} = {v[k]:.6g} A is beyond "
                f"{'the' if limit == i_lim else f'{PLAUSIBLE_FACTOR:g} times the'} current limit {i_lim:.4g} A "
                f"(motor.current_limit); is it in mA? expected A")
    if rec.has("flexspline_torque"):
        v = cols["flexspline_torque"]
        k = int(np.nanargmax(np.abs(v)))
        t_max = d.torque_constant * i_lim * d.ratio
        if abs(v[k]) > PLAUSIBLE_FACTOR * t_max:
            raise ParameterError(
                f"{path}: line {rec.lines[k]}: flexspline_torque = {v[k]:.6g} N·m is more than the motor can put "
                f"through the gear (N·K_t·current limit = {t_max:.4g} N·m); is it in N·mm? expected N·m")


def _check_length(rec: Record, kind: Kind) -> None:
    path = rec.source
    if rec.duration < kind.min_duration * (1.0 - 1e-6):
        raise ParameterError(f"{path}: the record is {rec.duration:.4g} s long; a {kind.name} record needs at least "
                             f"{kind.min_duration:g} s ({kind.test})")
    if kind.name == "torque_twist":
        c = rec.columns["i_q_cmd"]
        rises, falls = bool(np.any(np.diff(c) > 0)), bool(np.any(np.diff(c) < 0))
        if not (rises and falls):
            raise ParameterError(f"{path}: i_q_cmd only {'rises' if rises else 'falls'}; a torque_twist record "
                                 f"needs a loading and an unloading branch (i_q_cmd up and down)")
    if kind.name == "frequency_response" and not np.any(rec.columns["current_injection"] != 0):
        raise ParameterError(f"{path}: current_injection is 0 throughout; a frequency_response record needs "
                             f"the injected test current")


def load_record(exp: ExperimentSpec, p: Params, folder: Path) -> Record:
    """Read and check the record of experiment ``exp`` against the prior ``p`` (with the experiment's set).

    ``folder`` (a temporary one) takes the copy the replay reads where the file is not used as it is: a
    uniform resampling (``resample = true``), or the record without the columns the model does not know.
    """
    kind = exp.kind
    source = Path(exp.file)
    cols = read_columns(source)
    known = set(SIGNAL_NAMES) | set(INPUT_COLUMNS)
    for name in cols.names:
        if name not in known and name != "t":
            # A bench logs more than the model knows (temperatures, flags); left out, with a word in case of a typo.
            warnings.warn(f"{source}: column '{name}' is not a signal or input of the model{suggest(name, known)}; "
                          f"left out", stacklevel=2)
    t, fs, jitter = check_time(cols, source, exp.resample)
    data = {n: v for n, v in cols.data.items() if n in known and n != "t"}
    other = {"gimbal_rate_cmd": "i_q_cmd", "i_q_cmd": "gimbal_rate_cmd"}[kind.inputs[0]]
    if other in data:
        if np.any(np.nan_to_num(data[other]) != 0.0):
            raise ParameterError(f"{source}: column '{other}' does not drive a {kind.name} test ({kind.test}); "
                                 f"remove it or choose the kind it belongs to")
        del data[other]    # logged but zero throughout: not an input of this test
    path, lines, note = source, cols.lines, None
    if jitter or set(data) != set(cols.names) - {"t"}:
        # The replay reads its input from the record: a uniform copy of what the fit uses.
        path, grid, data, note = _copy(cols, data, t, fs, Path(folder), jitter)
        if jitter:
            # a resampled row is named by the file line of the recorded row whose inputs it holds
            t, lines = grid, hold(t - t[0], np.asarray(cols.lines), grid - t[0]).astype(int)
    for name in kind.inputs:
        if name not in data or not np.any(np.isfinite(data[name])):
            raise ParameterError(f"{source}: no '{name}' column; a {kind.name} record needs {', '.join(kind.inputs)} "
                                 f"({INPUT_UNITS[name]}: {kind.test})")
    for name in INPUT_COLUMNS:
        if name in data:
            gap = np.flatnonzero(np.isnan(data[name]))
            if gap.size:
                raise ParameterError(f"{source}: line {lines[gap[0]]}: '{name}' is empty; the input must have a "
                                     f"value in every row")
    for group in kind.needs:
        if not any(name in data and np.any(np.isfinite(data[name])) for name in group):
            raise ParameterError(f"{source}: a {kind.name} record needs {' or '.join(repr(g) for g in group)} "
                                 f"among its signals")
    for name in exp.noise:
        if name not in SIGNAL_NAMES:   # a signal the record lacks is fine: a template may state every sensor's
            raise ParameterError(f"{exp.where}: noise is stated for '{name}', which is not a signal"
                                 f"{suggest(name, SIGNAL_NAMES)}; signals are named as in timeseries.csv")
    data = {n: v for n, v in data.items() if np.any(np.isfinite(v))}  # a column empty throughout is absent
    rec = Record(path, source, t - t[0], fs, data, lines, note)
    _check_length(rec, kind)
    _plausibility(rec, kind, p, exp.locked_gimbal)
    if note and note["gaps"]:
        first = note["gaps"][0]
        warnings.warn(f"{source}: {len(note['gaps'])} gap(s) in the log longer than {MAX_GAP_STEPS:g} steps (the first "
                      f"from t = {first[0]:.6g} s to {first[1]:.6g} s, line {note['first_gap_line']}): the inputs are "
                      f"interpolated linearly across them and the signals' {note['left_out_in_gaps']} resampled "
                      f"samples inside them are missing values", stacklevel=2)
    return rec
