"""Bench records: CSV tables of named columns, inputs held sample to sample, and the sensors that log them.

A bench record is one CSV file with a header row: ``t`` (s) and any of the
saved signal names (:data:`sgcmg.sim.layout.SIGNAL_NAMES`) and the input
columns :data:`INPUT_COLUMNS`, in SI units.  An empty field is a missing value.

* :func:`read_columns` reads such a file (any columns, missing values as NaN)
  with errors that name the file, the line and the column;
* :class:`InputTable` holds the inputs of a record or of a run's
  ``scenario.input_table``: each value applies from its row's time until the
  next row's (zero-order hold, as a bench logs the input it applied), the run
  starting at the first row;
* :func:`bench_record` turns a simulated run into the record a bench would
  log: encoder angles floored to whole counts (``floor(θ/LSB)·LSB``), currents
  and torque with seeded Gaussian noise and constant offsets (the
  ``[sensors]`` keys ``current_noise``, ``current_offset``, ``torque_noise``,
  ``torque_offset``, ``noise_seed``) and a linear torque drift
  (``torque_drift``).

What the loop sees and what the log sees.  The current loop reads the q
current through its sensor, whose gain and offset ``sensors.current_loop_gain``
and ``current_loop_offset`` are in the packed row
(:func:`sgcmg.sim.controllers.current_loop`): the loop regulates the measured
current and the plant carries the true one; ``current_loop_noise`` adds a white
sample every tick (:func:`sgcmg.models.sensors.counter_normal`).  The record logs that same sensor,
so its ``i_q`` is gain times the true current plus offset and that tick's noise; ``current_offset``
and ``current_noise`` are the
logging channel's own, which the loop does not see.  The torque sensor and
the encoders' record are outside the loop (the encoders the loop reads are
quantised in the kernel itself).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..models.sensors import counter_normal_array, encoder_lsb
from ..params import ParameterError, Params
from ..params.overrides import suggest
from .layout import SIGNAL_NAMES

__all__ = ["check_times_increase", "INPUT_COLUMNS", "INPUT_UNITS", "Columns", "read_columns", "write_columns",
           "InputTable", "read_input_table", "hold", "bench_record", "quantise_angle"]

#: Columns that drive a test: the gimbal-rate command (rad/s, speed loop closed), the q-current
#: reference (A, speed loop open: setup.mode = 'torque') and a test current added to i_q* (A).
INPUT_COLUMNS = ("gimbal_rate_cmd", "i_q_cmd", "current_injection")

#: Units of the input columns, for messages.
INPUT_UNITS = {"gimbal_rate_cmd": "rad/s", "i_q_cmd": "A", "current_injection": "A"}


@dataclass(frozen=True)
class Columns:
    """A CSV table of named columns.

    Attributes
    ----------
    path : Path
    names : tuple of str
        Column names in file order.
    data : dict of str to float[n]
        One array per column; missing values (empty fields) are NaN.
    lines : int[n]
        The line of each row in the file, as an editor counts it.
    """

    path: Path
    names: tuple[str, ...]
    data: dict
    lines: np.ndarray

    def __len__(self) -> int:
        return int(self.lines.size)


_CACHE: dict = {}


def read_columns(path: str | Path, what: str = "record", *, nan_missing: bool = False) -> Columns:
    """Read a CSV table with a header of column names; empty fields are missing values (NaN).

    Accepted as :func:`sgcmg.sim.scenarios.read_table` accepts: a UTF-8
    byte-order mark, spaces around cells, blank lines and ``#`` comment lines;
    besides commas, fields separated by semicolons (with a decimal comma
    allowed) or tabs, as the header shows (:func:`_delimiter`).
    A value that is not a number, or not finite (``nan``, ``inf``), is an
    error naming the file, the line and the column; with ``nan_missing`` a
    ``nan`` (any case, as MATLAB and pandas write a missing value) is a
    missing value too.  The table is read once per file version (path, size
    and modification time).

    Raises
    ------
    ParameterError
        Unreadable file, no header, a repeated column, a row with the wrong
        number of fields or a value that is not a finite number.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ParameterError(f"{path}: no such {what} file") from None
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, nan_missing)
    if key in _CACHE:
        return _CACHE[key]
    if path.is_dir():
        raise ParameterError(f"{path}: is a directory, expected a CSV {what}")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            delimiter = _delimiter(fh)
            reader = csv.reader(fh, delimiter=delimiter)
            rows = [(reader.line_num, row) for row in reader
                    if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")]
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
                             f"expected a CSV {what}") from None
    except (OSError, csv.Error) as exc:
        raise ParameterError(f"{path}: cannot read the CSV {what} ({exc})") from None
    if not rows:
        raise ParameterError(f"{path}: empty file; expected a header line such as 't,gimbal_rate_cmd,...' "
                             f"and data rows")
    head_line, head = rows[0]
    names = tuple(c.strip() for c in head)
    seen = set()
    for name in names:
        if not name:
            raise ParameterError(f"{path}: line {head_line}: an empty column name in the header")
        if name in seen:
            raise ParameterError(f"{path}: line {head_line}: column '{name}' appears twice in the header")
        seen.add(name)
    n = len(names)
    body = rows[1:]
    values = np.empty((len(body), n))
    lines = np.empty(len(body), dtype=np.int64)
    for i, (line, row) in enumerate(body):
        if len(row) != n:
            raise ParameterError(f"{path}: line {line}: {len(row)} fields, expected {n} ({','.join(names)})")
        lines[i] = line
        for j, cell in enumerate(row):
            cell = cell.strip()
            if not cell:
                values[i, j] = math.nan
                continue
            try:
                v = float(cell.replace(",", ".") if delimiter == ";" else cell)
            except ValueError:
                raise ParameterError(f"{path}: line {line}: '{names[j]}' = {cell!r} is not a number") from None
            if math.isnan(v) and nan_missing:
                values[i, j] = math.nan
                continue
            if not math.isfinite(v):
                raise ParameterError(f"{path}: line {line}: '{names[j]}' = {cell!r}: values must be finite "
                                     f"numbers (leave the field empty for a missing value)")
            values[i, j] = v
    out = Columns(path, names, {name: values[:, j].copy() for j, name in enumerate(names)}, lines)
    if len(_CACHE) > 32:
        _CACHE.clear()
    _CACHE[key] = out
    return out


def _delimiter(fh) -> str:
    """The table's field separator, from its header (the first line that is neither blank nor a comment): a comma;
    a semicolon where the header has one and no comma (as spreadsheets write CSV where the decimal mark is a comma,
    which its cells may then use); a tab where it has one and neither.  ``fh`` is left at the start."""
    head = ""
    for line in fh:
        if line.strip() and not line.lstrip().startswith("#"):
            head = line
            break
    fh.seek(0)
    if "," in head:
        return ","
    return ";" if ";" in head else "\t" if "\t" in head else ","


def check_times_increase(t: np.ndarray, lines, path) -> None:
    """Refuse times (s) that do not increase strictly, naming the file line (``lines[i]`` of row i) of the first
    row that does not."""
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        k = int(bad[0])
        raise ParameterError(f"{path}: line {lines[k + 1]}: t = {t[k + 1]:.9g} s is not after the previous row's "
                             f"{t[k]:.9g} s; times must increase strictly")


def write_columns(path: str | Path, t: np.ndarray, columns: dict) -> None:
    """Write a record CSV: ``t`` then the columns in order, 12 significant digits (one count of a 23-bit
    encoder at 100 rad is 7.5e-7 rad, well inside them); NaN (a missing value) as an empty field."""
    names = ["t", *columns]
    data = np.column_stack([np.asarray(t, dtype=float), *(np.asarray(columns[c], dtype=float) for c in columns)])
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(names) + "\n")
        for row in data:
            fh.write(",".join("" if v != v else f"{v:.12g}" for v in row) + "\n")


def hold(t_rows: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Zero-order hold: at each time of ``t`` (s) the value of the last row at or before it (0 before the first).

    A time within a millionth of the smallest row spacing of a row's time counts as at that row, so
    speed samples that land on a row's time take that row's value whatever the rounding of either.
    """
    t_rows = np.asarray(t_rows, dtype=float)
    tol = 1e-6 * float(np.min(np.diff(t_rows))) if t_rows.size > 1 else 1e-12
    idx = np.searchsorted(t_rows, np.asarray(t, dtype=float) + tol, side="right") - 1
    return np.where(idx >= 0, np.asarray(values, dtype=float)[np.clip(idx, 0, None)], 0.0)


@dataclass(frozen=True)
class InputTable:
    """The inputs of a test, held from row to row; times from the first row (s).

    Attributes
    ----------
    path : Path
    t : float[n]
        Row times relative to the first row, s (strictly increasing).
    columns : dict of str to float[n]
        The input columns present (names from :data:`INPUT_COLUMNS`), SI.
    """

    path: Path
    t: np.ndarray
    columns: dict

    def value(self, name: str, t: np.ndarray) -> np.ndarray:
        """Column ``name`` held at times ``t`` (s from the table's first row)."""
        return hold(self.t, self.columns[name], t)

    @property
    def command_column(self) -> str | None:
        """The command column present ('gimbal_rate_cmd' or 'i_q_cmd'), or None."""
        return next((c for c in ("gimbal_rate_cmd", "i_q_cmd") if c in self.columns), None)


def read_input_table(path: str | Path, key: str = "scenario.input_table") -> InputTable:
    """The input columns of a CSV table (a command table or a whole bench record).

    ``t`` must be present and strictly increasing; the inputs must have a
    value in every row.  Recorded signal columns (names of the saved signals)
    are ignored; any other column is an error, with the nearest name.
    """
    cols = read_columns(path, what=f"input table ('{key}')")
    path = cols.path
    if "t" not in cols.names:
        raise ParameterError(f"{path}: no 't' column; '{key}' needs 't' (s) and any of {', '.join(INPUT_COLUMNS)}")
    known = set(INPUT_COLUMNS) | set(SIGNAL_NAMES)
    for name in cols.names:
        if name not in known:
            raise ParameterError(f"{path}: unknown column '{name}'{suggest(name, known)}; an input table has 't' "
                                 f"and any of {', '.join(INPUT_COLUMNS)} (recorded signals "
                                 f"{', '.join(SIGNAL_NAMES[1:6])}, ... are ignored)")
    present = [c for c in INPUT_COLUMNS if c in cols.names]
    if not present:
        raise ParameterError(f"{path}: no input column; '{key}' needs any of {', '.join(INPUT_COLUMNS)}")
    if "gimbal_rate_cmd" in present and "i_q_cmd" in present:
        raise ParameterError(f"{path}: has both 'gimbal_rate_cmd' and 'i_q_cmd': a test drives either the speed "
                             f"loop (rate command) or the current loop (torque mode), not both")
    if len(cols) < 1:
        raise ParameterError(f"{path}: no data rows")
    t = cols.data["t"]
    for name in ("t", *present):
        bad = np.flatnonzero(np.isnan(cols.data[name]))
        if bad.size:
            raise ParameterError(f"{path}: line {cols.lines[bad[0]]}: '{name}' is empty; every row needs a "
                                 f"value of {'t' if name == 't' else 'each input column'}")
    check_times_increase(t, cols.lines, path)
    return InputTable(path, t - t[0], {c: cols.data[c] for c in present})


def quantise_angle(angle: np.ndarray, bits: int) -> np.ndarray:
    """Encoder reading of angles (rad): floored to whole counts of a ``bits``-bit encoder (0 = ideal)."""
    lsb = encoder_lsb(bits)
    angle = np.asarray(angle, dtype=float)
    return angle if lsb == 0.0 else np.floor(angle / lsb) * lsb


#: Signals each sensor of :func:`bench_record` acts on.
CURRENT_SIGNALS = ("i_d", "i_q")
TORQUE_SIGNALS = ("flexspline_torque",)


def bench_record(signals: dict, p: Params, names=None, *, noise: bool = True) -> dict:
    """The record a bench logs of simulated signals: quantised encoders, noisy currents and torque.

    Parameters
    ----------
    signals : dict of str to float[n]
        Simulated signals (SI), ``t`` among them.
    p : Params
        The set that ran: encoder bits and the ``[sensors]`` noise keys.
    names : sequence of str, optional
        Signals to record (default: every one of ``signals``).
    noise : bool
        Add the logging channels' noise, offsets and drift (False: encoders and the loop's current
        sensor only, as the fit compares its simulations).

    Returns
    -------
    dict of str to float[n]
        ``motor_angle`` and ``gimbal_angle`` floored to counts of
        ``sensors.motor_encoder_bits`` and ``gimbal_encoder_bits``; ``i_q``
        times ``current_loop_gain`` plus ``current_loop_offset`` and the tick's sample of
        ``current_loop_noise`` (the loop's sensor, always); ``i_d``,
        ``i_q`` plus ``current_offset`` and N(0, ``current_noise``²);
        ``flexspline_torque`` plus ``torque_offset``,
        ``torque_drift``·(t − t[0]) and N(0, ``torque_noise``²), drawn from
        ``sensors.noise_seed`` (one generator, signals drawn in the order of
        ``names``); other signals unchanged.
    """
    s = p.sensors
    rng = np.random.default_rng(s.noise_seed)
    out = {}
    for name in (names if names is not None else signals):
        x = np.asarray(signals[name], dtype=float)
        if name == "motor_angle":
            x = quantise_angle(x, s.motor_encoder_bits)
        elif name == "gimbal_angle":
            x = quantise_angle(x, s.gimbal_encoder_bits)
        if name == "i_q" and (s.current_loop_offset != 0.0 or s.current_loop_gain != 1.0):
            x = s.current_loop_gain * x + s.current_loop_offset
        if name == "i_q" and s.current_loop_noise != 0.0:
            # The same sample the loop read at each saved tick (a run saves at whole ticks).
            ticks = np.rint(np.asarray(signals["t"], dtype=float) * p.control.current_loop_rate)
            x = x + s.current_loop_noise * counter_normal_array(float(s.noise_seed), ticks)
        if noise and name in CURRENT_SIGNALS:
            x = x + s.current_offset + (rng.normal(0.0, s.current_noise, x.size) if s.current_noise > 0 else 0.0)
        elif noise and name in TORQUE_SIGNALS:
            x = x + s.torque_offset + (rng.normal(0.0, s.torque_noise, x.size) if s.torque_noise > 0 else 0.0)
            if s.torque_drift != 0.0:
                t = np.asarray(signals["t"], dtype=float)
                x = x + s.torque_drift * (t - t[0])
        out[name] = x
    return out
