"""The application: the verbs the CLI offers, each composed from the library's layers.

Each verb validates, runs and writes a result folder that appears only when
complete; the CLI (:mod:`sgcmg.cli`) parses options, calls one of these and
turns errors into exit codes.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

from .analysis.array_checks import check_array
from .analysis.feasibility import band_step_warnings, check_case_limits
from .api import ArrayRun, Run, simulate, simulate_array
from .output import staged_output, write_json
from .params import ParameterError, Params, dotted_keys, sanity_warnings, to_toml
from .params.array import ArrayParams, array_dotted_keys, is_array_file, load_array
from .params.array_toml import array_to_toml, servo_file_text
from .report.attribution_plots import plot_attribution
from .report.html import build_report
from .report.paper_plots import make_figures
from .report.pointing_html import pointing_figures
from .report.resonance_plots import resonance_figures
from .report.sweep_plots import plot_sweep
from .sim import array_engine, engine
from .sim.scenarios import Scenario
from .studies.attribution import attribute
from .studies.convergence import convergence_check
from .studies.paper import Progress, run_study
from .studies.sweep import SweepError, load_results, load_sweep, run_sweep
from .studies.sweep.array_worker import ARRAY_BATCH, array_case_validator
from .studies.sweep.worker import case_validator

__all__ = ["check_run", "write_run", "write_paper", "sweep", "plot_sweep_folder", "check_array_run", "write_array_run"]


def check_run(p: Params) -> dict[str, str]:
    """Every check a run is held to before it starts; returns the warnings ``{key: text}``.

    Raises :class:`~sgcmg.params.ParameterError` for a run that cannot work (infeasible load,
    plant step too long, unreadable tables); the warnings are the legal but doubtful settings
    (:func:`sgcmg.params.sanity_warnings`) and the friction bands too stiff for the plant step.
    """
    try:
        scenario = Scenario.from_params(p.scenario, p.setup.mode)
    except ParameterError as exc:
        src = p.source if p.source and not p.source.startswith("preset") else ""
        raise ParameterError(f"{src}: {exc}" if src and not str(exc).startswith(src) else str(exc)) from None
    demand = check_case_limits(p, max_duration=None, scenario=scenario)
    return {**sanity_warnings(p), **band_step_warnings(p, demand)}


def write_run(p: Params, out: Path, *, overwrite: bool = False, plots: bool = True, check_convergence: bool = False,
              progress: bool = False, say: Callable[[str], None] | None = None) -> tuple[Run, dict]:
    """Simulate ``p`` and write ``out/``: timeseries.csv, metrics.json, params.toml and signals.png.

    The folder appears only when complete: a run that stops early (divergence)
    writes nothing and raises :class:`~sgcmg.sim.engine.SimulationError`,
    whose message gives the time, the state and the likely cause.

    Parameters
    ----------
    say : callable, optional
        Where to report what is happening (the kernel compile on a first run).

    Returns
    -------
    (Run, dict)
        The run and its metrics (with ``convergence`` when checked).
    """
    with staged_output(out, overwrite) as stage:
        engine.prepare_kernel(say)
        result = simulate(p, progress=progress, check=False)
        if not result.success:
            raise engine.SimulationError(result.message)
        (stage / "params.toml").write_text(to_toml(result.params), encoding="utf-8")
        result.to_dataframe().to_csv(stage / "timeseries.csv", index=False, float_format="%.10g")
        metrics = result.metrics()
        if check_convergence:
            if say is not None:
                say("checking convergence: the run again at half the plant step")
            metrics["convergence"] = convergence_check(result.params, metrics)
        write_json(stage / "metrics.json", metrics)
        if plots:
            result.plot(stage / "signals.png")
    return result, metrics


def check_array_run(ap: ArrayParams) -> dict[str, str]:
    """Every check an array run is held to before it starts (:func:`sgcmg.analysis.array_checks.check_array`);
    returns the warnings ``{key: text}``, raises :class:`~sgcmg.params.ParameterError` for a run that cannot work."""
    return check_array(ap)


def write_array_run(ap: ArrayParams, out: Path, *, overwrite: bool = False, plots: bool = True,
                    progress: bool = False, say: Callable[[str], None] | None = None) -> tuple[ArrayRun, dict]:
    """Simulate the array ``ap`` and write ``out/``: timeseries.csv, metrics.json, params.toml (with
    servo.toml and gimbal_table.csv when the file names them, so the folder runs again on its own) and
    array.png.  The folder appears only when complete: a run that stops early writes nothing and raises
    :class:`~sgcmg.sim.engine.SimulationError`, whose message gives the time, the unit and the likely cause.
    """
    with staged_output(out, overwrite) as stage:
        array_engine.prepare_array_kernel(say)
        result = simulate_array(ap, progress=progress, check=False)
        if not result.success:
            raise engine.SimulationError(result.message)
        servo_text = servo_file_text(result.params)
        if servo_text is not None:
            (stage / "servo.toml").write_text(servo_text, encoding="utf-8")
        table = result.params.manoeuvre.table
        if result.params.manoeuvre.kind == "gimbal_table":
            shutil.copyfile(table, stage / "gimbal_table.csv")
        (stage / "params.toml").write_text(
            array_to_toml(result.params, servo_ref="servo.toml" if servo_text is not None else None,
                          table_ref="gimbal_table.csv"), encoding="utf-8")
        result.to_dataframe().to_csv(stage / "timeseries.csv", index=False, float_format="%.10g")
        metrics = result.metrics()
        write_json(stage / "metrics.json", metrics)
        if plots:
            result.plot(stage / "array.png")
    return result, metrics


def write_paper(out: Path, *, quick: bool = False, overwrite: bool = False, stream=None) -> dict:
    """Run the seed study and write ``out/``: metrics.json, report.html and the figures.

    Progress goes to ``stream`` (default stderr), one line per step.  Returns
    the study's data (the content of ``metrics.json``).
    """
    with staged_output(out, overwrite) as stage:
        prog = Progress(12, stream=stream)
        data, runs = run_study(quick, prog, stage / "attribution")
        prog.step("figures and report")
        figures = (make_figures(data, runs, stage) + resonance_figures(runs["resonance"], stage)
                   + pointing_figures(runs["pointing"], data["pointing"], stage))
        data["figures"] = [f["file"] for f in figures]
        data["total_time"] = prog.elapsed
        write_json(stage / "metrics.json", data)
        (stage / "report.html").write_text(build_report(data, figures, stage), encoding="utf-8")
    return data


def sweep(file: str | Path, out: Path | None = None, *, workers: int | None = None, scheduler: str | None = None,
          chunk_size: int | None = None, progress: bool = True, check_convergence: bool = False):
    """Run (or continue) the sweep of ``file`` into ``out`` (default ``out/sweep-<file stem>``).

    Returns ``(results DataFrame, output folder)``; see :func:`sgcmg.studies.sweep.run_sweep`.
    """
    spec = load_sweep(file)
    if is_array_file(spec.base):
        # An array file as the base: its own keys, its checks and the array batch function.
        if check_convergence:
            raise SweepError(f"{file}: --check-convergence is not available for an array base; vary "
                             "\"servo.solver.substeps\" instead")
        try:
            spec = load_sweep(file, known_keys=array_dotted_keys(load_array(spec.base)))
            validate = array_case_validator(spec)
        except ParameterError as exc:
            raise SweepError(f"{file}: key 'base': {exc}") from None
        batch = ARRAY_BATCH
    else:
        spec = load_sweep(file, known_keys=dotted_keys())
        try:
            validate = case_validator(spec)
        except ParameterError as exc:
            raise SweepError(f"{file}: key 'base': {exc}") from None
        batch = "sgcmg.studies.sweep.worker:run_batch" + ("_checked" if check_convergence else "")
    out = Path(out) if out else Path("out") / f"sweep-{Path(file).stem}"
    df = run_sweep(spec, out, run_batch=batch, workers=workers, scheduler=scheduler, chunk_size=chunk_size,
                   progress=progress, validate_case=validate)
    return df, out


def plot_sweep_folder(folder: Path, out: Path | None = None, metrics: Sequence[str] | None = None) -> list[Path]:
    """Design curves of a finished (or partly finished) sweep folder; returns the figure paths."""
    folder = Path(folder)
    if not (folder / "sweep.toml").is_file():
        raise SweepError(f"{folder}: not a sweep folder (no sweep.toml); run 'sgcmg sweep FILE --out {folder}' first")
    spec = load_sweep(folder / "sweep.toml")
    df = load_results(folder)
    return plot_sweep(df, spec.varied_keys, metrics, Path(out) if out else folder / "plots",
                      random_keys=spec.random_keys)


def write_attribution(file: str | Path, out: Path | None = None, metrics: Sequence[str] | None = None, *,
                      factors: Sequence[str] | None = None, workers: int | None = None,
                      scheduler: str | None = None, progress: bool = True) -> tuple[dict, Path]:
    """Attribute the metrics of ``file``'s run to its physical factors and write ``out/`` (default
    ``out/attribute-<file stem>``): ``attribution.json``, ``attribution.png`` and the runs (``runs/``, the
    sweep engine's resumable parts: a rerun into the same folder runs only what is missing).

    Returns ``(document, folder)``; see :func:`sgcmg.studies.attribution.attribute`.
    """
    out = Path(out) if out else Path("out") / f"attribute-{Path(file).stem}"
    doc = attribute(file, out, metrics, factors=factors, workers=workers, scheduler=scheduler, progress=progress)
    tmp = out / "attribution.json.partial"
    write_json(tmp, doc)
    tmp.replace(out / "attribution.json")
    plot_attribution(doc, out / "attribution.png")
    return doc, out
