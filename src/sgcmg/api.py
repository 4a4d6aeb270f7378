"""The library's entry point for simulating: :func:`simulate` and :func:`simulate_batch` return runs,
:func:`simulate_array` an array run.

A :class:`Run` is a :class:`~sgcmg.sim.result.SimulationResult` that also
offers its metrics and its figure, an :class:`ArrayRun` the same for an
:class:`~sgcmg.sim.array_result.ArraySimulationResult`.  This module sits
above every layer it uses; nothing below imports it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from .params import Params
from .params.array import ArrayParams, load_array
from .sim import array_engine, engine
from .sim.array_result import ArraySimulationResult
from .sim.result import SimulationResult

__all__ = ["Run", "ArrayRun", "simulate", "simulate_batch", "simulate_array", "identify"]


@dataclasses.dataclass
class Run(SimulationResult):
    """A simulated run with its metrics and figure at hand (see :class:`~sgcmg.sim.result.SimulationResult`)."""

    def metrics(self, linear: bool = True) -> dict:
        """The run's metrics (``metrics.json``): :func:`sgcmg.analysis.evaluate.run_metrics`."""
        # Deferred: the metrics bring SciPy and python-control (about 1.5 s), which a run does not need.
        from .analysis.evaluate import run_metrics

        return run_metrics(self, linear=linear)

    def plot(self, path=None):
        """Figure of the main signals (:func:`sgcmg.report.plots.plot_run`); saved as PNG when ``path`` is given."""
        # Deferred: matplotlib (about 0.5 s) loads only for a figure.
        from .report.plots import plot_run

        return plot_run(self, path)


def as_run(result: SimulationResult) -> Run:
    """The same result as a :class:`Run`."""
    return Run(**{f.name: getattr(result, f.name) for f in dataclasses.fields(SimulationResult)})


def simulate(params: Params | str | None = None, duration: float | None = None, **kwargs) -> Run:
    """Simulate one gimbal servo: :func:`sgcmg.sim.engine.simulate` (its parameters: a set, preset name or file
    path, the duration in s, ``progress``, ``check`` and the batch options), returned as a :class:`Run`."""
    return as_run(engine.simulate(params, duration, **kwargs))


def simulate_batch(params: Sequence[Params], duration: float | None = None, **kwargs) -> list[Run]:
    """Simulate many parameter sets in one kernel call per chunk (:func:`sgcmg.sim.engine.simulate_batch`)."""
    return [as_run(r) for r in engine.simulate_batch(params, duration, **kwargs)]


@dataclasses.dataclass
class ArrayRun(ArraySimulationResult):
    """An array run with its metrics and figure at hand (see :class:`~sgcmg.sim.array_result.ArraySimulationResult`)."""

    def metrics(self) -> dict:
        """The run's pointing metrics (``metrics.json``): :func:`sgcmg.analysis.array_metrics.array_run_metrics`."""
        # Deferred: the metrics bring SciPy (about 0.5 s), which a run does not need.
        from .analysis.array_metrics import array_run_metrics

        return array_run_metrics(self)

    def plot(self, path=None):
        """Figure of the attitude, rates, gimbals and torques (:func:`sgcmg.report.array_plots.plot_array_run`);
        saved as PNG when ``path`` is given."""
        # Deferred: matplotlib (about 0.5 s) loads only for a figure.
        from .report.array_plots import plot_array_run

        return plot_array_run(self, path)


def simulate_array(params: ArrayParams | str | Path, duration: float | None = None, **kwargs) -> ArrayRun:
    """Simulate a CMG array on a spacecraft: :func:`sgcmg.sim.array_engine.simulate_array`, returned as an
    :class:`ArrayRun`.

    Parameters
    ----------
    params : ArrayParams, str or Path
        An array set or the path of an array file.
    duration : float, optional
        Simulated time, s (default ``manoeuvre.duration``).
    **kwargs
        ``progress``, ``check``, ``chunk_seconds``.
    """
    if not isinstance(params, ArrayParams):
        params = load_array(params)
    r = array_engine.simulate_array(params, duration, **kwargs)
    return ArrayRun(**{f.name: getattr(r, f.name) for f in dataclasses.fields(ArraySimulationResult)})


def identify(file, out=None, **kwargs):
    """Identify the servo's parameters from bench records: :func:`sgcmg.calibrate.identify`.

    Parameters
    ----------
    file : path
        An identification file (TOML): the prior (``base``), the keys (``fit``), ``[bounds]`` and one
        ``[[experiment]]`` per record (docs/identify.md).
    out : path, optional
        Folder for ``identified.toml``, ``fit.json`` and ``report.html``.
    **kwargs
        ``overwrite``, ``say``, ``threads``.

    Returns
    -------
    sgcmg.studies.identify.IdentificationResult
        ``.identified`` (the identified :class:`~sgcmg.params.Params`), ``.parameters`` (estimate,
        standard error, 95 % interval of each key), ``.unidentifiable``, ``.validation``, ``.to_json()``.
    """
    # Deferred: the fit brings SciPy's optimiser, the report and matplotlib, which a simulation does not need.
    from .calibrate import identify as run_identification

    return run_identification(file, out, **kwargs)
