"""Scenarios: the gimbal-rate command and the base motion as functions of time."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..params.schema import ParameterError, ScenarioParams

__all__ = ["Scenario", "read_table"]


def read_table(path: str | Path, columns: tuple[str, ...], key: str) -> np.ndarray:
    """Read a CSV table with the given header; float[n_rows, len(columns)].

    Times (the first column) must be finite and strictly increasing.  Errors
    name the file, the line and what is allowed.
    """
    path = Path(path)
    want = ",".join(columns)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise ParameterError(f"key '{key}' = '{path}': no such file (a CSV with header '{want}')") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ParameterError(f"{path}: cannot read the CSV table for '{key}' ({exc})") from None
    rows = [r for r in rows if r and any(cell.strip() for cell in r)]
    if not rows:
        raise ParameterError(f"{path}: empty table; expected a header line '{want}' and at least 2 rows")
    header = tuple(cell.strip() for cell in rows[0])
    if header != columns:
        raise ParameterError(f"{path}: line 1: header {','.join(header)!r}: expected '{want}'")
    data = np.empty((len(rows) - 1, len(columns)))
    for i, row in enumerate(rows[1:]):
        line = i + 2
        if len(row) != len(columns):
            raise ParameterError(f"{path}: line {line}: {len(row)} fields, expected {len(columns)} ({want})")
        for j, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                raise ParameterError(f"{path}: line {line}: '{columns[j]}' = {cell.strip()!r} is not a number") from None
            if not math.isfinite(v):
                raise ParameterError(f"{path}: line {line}: '{columns[j]}' = {cell.strip()!r} must be finite")
            data[i, j] = v
    if data.shape[0] < 2:
        raise ParameterError(f"{path}: {data.shape[0]} data rows; at least 2 are needed")
    dt = np.diff(data[:, 0])
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        line = int(bad[0]) + 3
        raise ParameterError(f"{path}: line {line}: t = {data[bad[0] + 1, 0]:g} s is not after the previous "
                             f"time {data[bad[0], 0]:g} s; times must increase strictly")
    return data


@dataclass(frozen=True)
class Scenario:
    """Command and base motion of a run, evaluated on arrays of times (s).

    Build it with :meth:`from_params`; tables are read once.
    """

    params: ScenarioParams
    rate_table: np.ndarray | None = None
    base_table: np.ndarray | None = None

    @classmethod
    def from_params(cls, sp: ScenarioParams) -> "Scenario":
        rate = read_table(sp.table, ("t", "gimbal_rate_cmd"), "scenario.table") if sp.name == "table" else None
        base = None
        if sp.base_rate_table:
            base = read_table(sp.base_rate_table, ("t", "wx", "wy", "wz"), "scenario.base_rate_table")
        return cls(sp, rate, base)

    def command(self, t: np.ndarray) -> np.ndarray:
        """Gimbal-rate command δ̇_cmd(t), rad/s."""
        sp = self.params
        rate = sp.rate
        if sp.name == "constant":
            return np.full_like(t, rate)
        if sp.name == "sine":
            return rate * np.sin(2 * math.pi * t / sp.period)
        if sp.name == "step":
            return np.where(t >= sp.step_time, rate, 0.0)
        tab = self.rate_table
        return np.interp(t, tab[:, 0], tab[:, 1])

    @property
    def moving_base(self) -> bool:
        """True when the spacecraft base rotates."""
        return self.base_table is not None or any(w != 0.0 for w in self.params.base_rate)

    def base(self, t: np.ndarray) -> np.ndarray:
        """Base rate (ω_x, ω_y, ω_z) in {g0} (rad/s) and ω̇_z (rad/s²); float[len(t), 4]."""
        out = np.zeros((t.size, 4))
        if self.base_table is None:
            out[:, :3] = self.params.base_rate
            return out
        tab = self.base_table
        for j in range(3):
            out[:, j] = np.interp(t, tab[:, 0], tab[:, j + 1])
        # ω_z is piecewise linear in the table, so ω̇_z is the slope of the segment holding t.
        slope = np.diff(tab[:, 3]) / np.diff(tab[:, 0])
        seg = np.clip(np.searchsorted(tab[:, 0], t, side="right") - 1, 0, slope.size - 1)
        inside = (t >= tab[0, 0]) & (t < tab[-1, 0])
        out[:, 3] = np.where(inside, slope[seg], 0.0)
        return out
