"""``sgcmg sweep`` and ``sgcmg plot-sweep``: the sweep engine wired to the simulator."""

from __future__ import annotations

import sys
from pathlib import Path

from ..analysis.steady import check_case_limits
from ..params import ParameterError, dotted_keys, load, with_overrides
from .sweep import SweepError, load_results, load_sweep, run_sweep

__all__ = ["run_sweep_cli", "plot_sweep_cli", "case_validator"]

#: Longest simulated duration a sweep case may ask for, s (a guard against typos).
MAX_CASE_DURATION = 3600.0


def case_validator(spec):
    """A function that builds (and so validates) the parameter set of one case's overrides."""
    base = load(file=spec.base) if spec.base.endswith(".toml") else load(preset_name=spec.base)
    scenario = {f"scenario.{k}": v for k, v in spec.scenario.items()}

    def validate(overrides: dict) -> None:
        try:
            p = with_overrides(base, {**scenario, **overrides}, origin="sweep")
            # Feasibility (current and voltage limits against the steady load, plant step, duration).
            check_case_limits(p, max_duration=MAX_CASE_DURATION)
        except ParameterError as exc:
            raise SweepError(str(exc)) from None

    return validate


def run_sweep_cli(args) -> int:
    """Run a sweep file into its output folder; exit 0 even when some cases failed (they are rows)."""
    spec = load_sweep(args.file, known_keys=dotted_keys())
    try:
        validate = case_validator(spec)
    except ParameterError as exc:
        raise SweepError(f"{args.file}: key 'base': {exc}") from None
    out = Path(args.out) if args.out else Path("out") / f"sweep-{Path(args.file).stem}"
    batch = "sgcmg.sim.engine:run_batch_checked" if args.check_convergence else "sgcmg.sim.engine:run_batch"
    df = run_sweep(spec, out, run_batch=batch, workers=args.workers, scheduler=args.scheduler,
                   chunk_size=args.chunk_size, progress=not args.no_progress, validate_case=validate)
    ok = int((df["status"] == "ok").sum())
    print(f"{ok} ok, {len(df) - ok} failed -> {out / 'results.parquet'}", file=sys.stderr)
    if args.check_convergence and "converged" in df.columns:
        doubtful = df[(df["status"] == "ok") & (df["converged"] == False)]  # noqa: E712 - a column of bools
        print(f"{len(doubtful)} case(s) whose metrics move more than 1 % at half the plant step"
              + (f": case_id {', '.join(str(int(c)) for c in doubtful['case_id'][:10])}" if len(doubtful) else ""),
              file=sys.stderr)
    return 0


def plot_sweep_cli(args) -> int:
    """Design curves of a finished (or partly finished) sweep folder."""
    from ..report.sweep_plots import plot_sweep

    folder = Path(args.dir)
    if not (folder / "sweep.toml").is_file():
        raise SweepError(f"{folder}: not a sweep folder (no sweep.toml); run 'sgcmg sweep FILE --out {folder}' first")
    spec = load_sweep(folder / "sweep.toml")
    df = load_results(folder)
    metrics = [m.strip() for m in args.metrics.split(",")] if args.metrics else None
    paths = plot_sweep(df, spec.varied_keys, metrics, Path(args.out) if args.out else folder / "plots",
                       random_keys=spec.random_keys)
    for path in paths:
        print(path)
    return 0
