"""Figures of a sweep's results table (PNG, matplotlib's Agg canvas, no pyplot state).

Which figures :func:`plot_sweep` draws depends on what was varied:

- ``line_<key>.png`` for each discrete numeric key (a grid or zip key): every
  metric against that key, one subplot per metric.  With exactly one other
  discrete key of at most six values, one line per value of it; otherwise
  the median over all other variation, with the 5-95 % band when there is
  more than one case per point.
- ``heatmap_<key1>__<key2>.png`` for each pair of discrete keys (at most
  six pairs): the median of each metric on the key1 x key2 grid.
- ``hist.png`` when there are random keys: a histogram of each metric over
  all ok cases, with its 5th, 50th and 95th percentiles.
- ``sensitivity.png``: standardized regression coefficients of each metric
  on the numeric varied keys, with R² in each title (see
  :mod:`sgcmg.analysis.sensitivity`; trust the bars only where R² is high).

Rates are drawn in deg/s (the table keeps rad/s); every axis and colour bar
names its unit.

Failed cases are left out of every figure.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..analysis.sensitivity import R2, rank_sensitivity
from .labels import axis_label, display

__all__ = ["plot_sweep"]

_MAX_DISCRETE = 25  # more distinct values than this: a continuous (random) key
_MAX_LINES = 6
_MAX_PAIRS = 6
_RESERVED = ("case_id", "status", "error")
_SETTINGS = ("metrics_start", "split_frequency", "sample_rate", "ticks", "plant_steps")


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _is_numeric(s: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)


def _grid(n: int) -> tuple[Figure, list]:
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(4.6 * ncols, 3.5 * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(n)]
    return fig, axes


def _fmt(v: object) -> str:
    """One format for every tick and legend value: four significant digits, no trailing zeros."""
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        x = float(v)
        if x == 0.0 or not math.isfinite(x):
            return f"{x:g}"
        if 1e-3 <= abs(x) < 1e6:  # fixed notation with four significant digits (17720, 2549, 0.01234)
            return f"{x:.{max(0, 3 - math.floor(math.log10(abs(x))))}f}"
        return f"{x:.3e}"
    return str(v)


def _scaled(ok: pd.DataFrame, metric: str) -> pd.Series:
    """A metric column in the unit it is shown in (rates in deg/s)."""
    return ok[metric] * display(metric)[2]


def _wide_range(values: np.ndarray) -> bool:
    return bool(np.all(values > 0) and values.max() / values.min() >= 20)


def _save(fig: Figure, path: Path, paths: list[Path]) -> None:
    fig.savefig(path, dpi=110)
    paths.append(path)


def plot_sweep(df: pd.DataFrame, varied_keys: Sequence[str], metrics: Sequence[str] | None,
               out_dir: str | Path, *, random_keys: Sequence[str] | None = None) -> list[Path]:
    """Draw the figures of a sweep (see the module docstring) and return their paths.

    Parameters
    ----------
    df : pandas.DataFrame
        A sweep results table (``results.parquet``).
    varied_keys : sequence of str
        The varied columns (``SweepSpec.varied_keys``).
    metrics : sequence of str or None
        Metric columns to plot; None: every numeric column that varies across the
        cases and is not a varied key, ``case_id``, ``status``, ``error`` or a
        setting echoed into the table (``metrics_start``, ``split_frequency``,
        ``sample_rate``, ``ticks``, ``plant_steps``).
    out_dir : path-like
        Folder for the PNG files (created).
    random_keys : sequence of str, optional
        The keys drawn at random (``SweepSpec.random_keys``).  When not
        given, a numeric key with more than 25 distinct values is taken as
        random and the others as grid keys.

    Returns
    -------
    list of pathlib.Path
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    varied = list(varied_keys)
    missing = [k for k in varied if k not in df.columns]
    if missing:
        raise ValueError(f"varied keys {missing} are not columns of the table")
    ok = df[df["status"] == "ok"] if "status" in df.columns else df
    if metrics is None:
        # Every numeric result that varies across the cases; settings echoed into the table
        # (metrics_start, split_frequency, sample_rate, ticks, ...) are constant and left out.
        metrics = [c for c in df.columns if c not in varied and c not in _RESERVED and _is_numeric(df[c])
                   and ok[c].nunique(dropna=True) > 1 and c not in _SETTINGS]
    metrics = [m for m in metrics if m in ok.columns and _is_numeric(ok[m]) and ok[m].notna().any()]
    if random_keys is None:
        random_keys = [k for k in varied if _is_numeric(df[k]) and df[k].nunique() > _MAX_DISCRETE]
    discrete = [k for k in varied if k not in random_keys and ok[k].nunique() >= 2]
    paths: list[Path] = []
    if ok.empty or not metrics:
        return paths

    for key in discrete:
        if _is_numeric(ok[key]):
            _save(_lines(ok, key, [k for k in discrete if k != key], metrics), out_dir / f"line_{_safe(key)}.png",
                  paths)
    for k1, k2 in itertools.islice(itertools.combinations(discrete, 2), _MAX_PAIRS):
        _save(_heatmaps(ok, k1, k2, metrics), out_dir / f"heatmap_{_safe(k1)}__{_safe(k2)}.png", paths)
    if random_keys:
        _save(_histograms(ok, metrics), out_dir / "hist.png", paths)
    fig = _sensitivity(ok, [k for k in varied if _is_numeric(ok[k])], metrics)
    if fig is not None:
        _save(fig, out_dir / "sensitivity.png", paths)
    return paths


def _lines(ok: pd.DataFrame, key: str, others: list[str], metrics: Sequence[str]) -> Figure:
    split = others[0] if len(others) == 1 and ok[others[0]].nunique() <= _MAX_LINES else None
    groups = list(ok.groupby(split, sort=True)) if split else [(None, ok)]
    fig, axes = _grid(len(metrics))
    for ax, metric in zip(axes, metrics):
        for label, sub in groups:
            stats = sub.assign(_y=_scaled(sub, metric)).groupby(key)["_y"].quantile([0.05, 0.5, 0.95]).unstack()
            x = stats.index.to_numpy(dtype=float)
            name = None if split is None else f"{display(split)[0]} = {_fmt(label)} {display(split)[1]}".strip()
            line, = ax.plot(x, stats[0.5], marker="o", ms=3, label=name)
            if sub.groupby(key)[metric].size().max() > 1:
                ax.fill_between(x, stats[0.05], stats[0.95], color=line.get_color(), alpha=0.2, lw=0)
        if _wide_range(ok[key].to_numpy(dtype=float)):
            ax.set_xscale("log")
        ax.set_xlabel(axis_label(key))
        ax.set_ylabel(axis_label(metric))
        ax.set_title(display(metric)[0], fontsize="small")
        ax.grid(True, alpha=0.3)
        if split is not None:
            ax.legend(fontsize="x-small")
    fig.suptitle(f"metrics against {display(key)[0]}" + ("" if split else " (median, 5-95 % band over the other keys)"))
    return fig


def _heatmaps(ok: pd.DataFrame, k1: str, k2: str, metrics: Sequence[str]) -> Figure:
    fig, axes = _grid(len(metrics))
    for ax, metric in zip(axes, metrics):
        table = ok.assign(_y=_scaled(ok, metric)).pivot_table(values="_y", index=k2, columns=k1, aggfunc="median")
        table = table.sort_index().sort_index(axis=1)
        image = ax.imshow(table.to_numpy(dtype=float), origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(table.shape[1]), [_fmt(v) for v in table.columns],
                      rotation=45, fontsize="x-small")
        ax.set_yticks(range(table.shape[0]), [_fmt(v) for v in table.index],
                      fontsize="x-small")
        ax.set_xlabel(axis_label(k1))
        ax.set_ylabel(axis_label(k2))
        ax.set_title(display(metric)[0], fontsize="small")
        fig.colorbar(image, ax=ax, label=display(metric)[1] or None)
    fig.suptitle(f"median of each metric over {display(k1)[0]} × {display(k2)[0]}")
    return fig


def _histograms(ok: pd.DataFrame, metrics: Sequence[str]) -> Figure:
    fig, axes = _grid(len(metrics))
    for ax, metric in zip(axes, metrics):
        values = _scaled(ok, metric).dropna().to_numpy(dtype=float)
        bins = int(np.clip(np.sqrt(values.size), 10, 50))
        if np.ptp(values) <= 1e-9 * np.max(np.abs(values)):
            bins = 1   # equal to rounding (a conserved quantity, say): finer bins would have no width
        ax.hist(values, bins=bins, color="0.6")
        for q, style in zip((5, 50, 95), (":", "-", ":")):
            v = np.percentile(values, q)
            ax.axvline(v, color="C3", ls=style, label=f"P{q} = {_fmt(v)} {display(metric)[1]}".strip())
        ax.set_xlabel(axis_label(metric))
        ax.set_ylabel("cases")
        ax.set_title(display(metric)[0], fontsize="small")
        ax.legend(fontsize="x-small")
    fig.suptitle(f"distribution of the metrics over {len(ok)} ok cases")
    return fig


def _sensitivity(ok: pd.DataFrame, inputs: list[str], metrics: Sequence[str]) -> Figure | None:
    inputs = [k for k in inputs if ok[k].nunique() >= 2]
    outputs = [m for m in metrics if ok[m].nunique() >= 2]
    if not inputs or not outputs or len(ok) < len(inputs) + 2:
        return None
    table = rank_sensitivity(ok, inputs, outputs)
    fig, axes = _grid(len(outputs))
    order = [k for k in table.index if k != R2][::-1]  # most influential at the top
    for ax, metric in zip(axes, outputs):
        src = table.loc[order, metric]
        ax.barh(range(len(order)), src.fillna(0.0), color=["C0" if v >= 0 else "C3" for v in src.fillna(0.0)])
        ax.set_yticks(range(len(order)), [display(k)[0] for k in order], fontsize="x-small")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlim(-1.05, 1.05)
        ax.set_xlabel("standardized regression coefficient (-)")
        ax.set_title(f"{display(metric)[0]} (R² = {table.loc[R2, metric]:.2f})", fontsize="small")
    fig.suptitle("standardized regression coefficients (meaningful where R² is high)")
    return fig
