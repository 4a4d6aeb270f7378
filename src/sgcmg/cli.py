"""Command line: a thin table of subcommands over :mod:`sgcmg.app`.

Exit codes: 0 success; 2 bad input (file, key, value, option), one line on
stderr; 1 any other failure (a diverged simulation, ...), with what and where.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
import tomllib
import warnings
from pathlib import Path

from .output import InputError
from .params import ParameterError, load, parameter_table, to_toml, with_overrides
from .params.array import is_array_file, load_array, with_array_overrides
from .params.array_toml import array_table, array_to_toml
from .params.schema import ScenarioParams, field_info

EXIT_OK, EXIT_FAILURE, EXIT_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2; the subcommand named, "sgcmg" said once by main
        command = self.prog.removeprefix("sgcmg").strip()
        raise InputError(f"{command}: {message}" if command else message)


def _say(text: str) -> None:
    print(f"sgcmg: {text}", file=sys.stderr, flush=True)


def _warn(key: str, text: str) -> None:
    _say(f"warning: {key}: {text}")


# --- helpers ---------------------------------------------------------------

def _parse_value(raw: str):
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def _set_overrides(items, example: str = "harmonic_drive.ratio=80") -> dict:
    """``--set KEY=VALUE`` options as a dict (values parsed as TOML, else kept as strings); the refusal of an
    item without ``=`` shows ``example``."""
    overrides = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise InputError(f"--set {item!r}: expected KEY=VALUE, e.g. --set {example}")
        overrides[key.strip()] = _parse_value(raw.strip())
    return overrides


def _params_from_args(args):
    p = load(file=args.file, preset_name=args.preset)
    overrides = {}
    if getattr(args, "scenario", None):
        overrides["scenario.name"] = args.scenario
    if getattr(args, "duration", None) is not None:
        overrides["scenario.duration"] = args.duration
    if getattr(args, "rate_deg_s", None) is not None:
        overrides["scenario.rate_deg_s"] = args.rate_deg_s
    if getattr(args, "period", None) is not None:
        overrides["scenario.period"] = args.period
    overrides.update(_set_overrides(getattr(args, "set", None)))
    return with_overrides(p, overrides, origin="command line") if overrides else p


def _array_from_args(args):
    """The array file of ``args.file`` with ``--duration`` and ``--set`` applied; the single-servo options
    (``--preset``, ``--scenario``, ``--rate-deg-s``, ``--period``) do not apply to it."""
    for opt in ("preset", "scenario", "rate_deg_s", "period"):
        if getattr(args, opt, None) is not None:
            raise InputError(f"--{opt.replace('_', '-')}: not for an array file ({args.file}); set its "
                             "[manoeuvre] keys, e.g. --set manoeuvre.angle_deg=20")
    ap = load_array(args.file)
    overrides = {}
    if getattr(args, "duration", None) is not None:
        overrides["manoeuvre.duration"] = args.duration
    overrides.update(_set_overrides(getattr(args, "set", None), example="manoeuvre.angle_deg=20"))
    return with_array_overrides(ap, overrides) if overrides else ap


def _is_array(args) -> bool:
    return bool(getattr(args, "file", None)) and is_array_file(args.file)


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived; unwinds like KeyboardInterrupt so staging folders are removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame):
    raise Terminated(signum)


# --- subcommands -----------------------------------------------------------
# Each imports sgcmg.app inside: the study, the report and the sweep engine bring SciPy,
# python-control, matplotlib and Dask (several seconds), which `sgcmg params` does not need.

def cmd_params(args) -> int:
    """`sgcmg params`: print the resolved parameter set (servo or array file) as a table or a TOML file.

    The servo table gives each key's value, unit, symbol, provenance and any warning, then the derived
    quantities (ratio, load inertia, momentum, K_t, speed PI gains, the two-inertia frequencies); returns
    the exit code (0).
    """
    if _is_array(args):
        ap = _array_from_args(args)
        if args.format == "toml":
            sys.stdout.write(array_to_toml(ap))
            return EXIT_OK
        print(f"# {ap.source}: {ap.n_units} units; every unit's servo: sgcmg params on [array] servo")
        for r in array_table(ap):
            print(f"{r['key']:<40}  {r['value']:>24}  {r['unit']:<8}  {r['meaning']}")
        return EXIT_OK
    p = _params_from_args(args)
    if args.format == "toml":
        sys.stdout.write(to_toml(p))
        return EXIT_OK
    rows = parameter_table(p)
    widths = {k: max(len(k), *(len(r[k]) for r in rows)) for k in ("key", "value", "unit", "symbol")}
    print(f"# {p.source}")
    print(f"{'key':<{widths['key']}}  {'value':>{widths['value']}}  {'unit':<{widths['unit']}}  "
          f"{'symbol':<{widths['symbol']}}  provenance")
    for r in rows:
        line = (f"{r['key']:<{widths['key']}}  {r['value']:>{widths['value']}}  {r['unit']:<{widths['unit']}}  "
                f"{r['symbol']:<{widths['symbol']}}  {r['provenance']}")
        print(line + (f"   {r['warning']}" if r["warning"] else ""))
    d = p.derived()
    print(f"# derived: N = {d.ratio:g}, J_gwz = {d.load_inertia:g} kg·m², h = {d.angular_momentum:.1f} N·m·s, "
          f"K_t = {d.torque_constant:.4g} N·m/A, speed PI kp = {d.speed_kp:.4g} A·s/rad, ki = {d.speed_ki:.4g} A/rad"
          + (f", f_a = {d.antiresonance_frequency:.2f} Hz, f_r = {d.resonance_frequency:.2f} Hz" if p.harmonic else ""))
    return EXIT_OK


def cmd_validate(args) -> int:
    """`sgcmg validate FILE`: load and check a parameter or array file, print one line saying it is valid,
    warn about keys the pre-run checks flag; returns the exit code (0; a bad file raises ParameterError,
    which :func:`main` turns into 2).
    """
    from .app import check_array_run, check_run  # deferred: see above

    if _is_array(args):
        ap = load_array(args.file)
        for key, text in check_array_run(ap).items():
            _warn(key, text)
        print(f"{args.file}: valid (array of {ap.n_units} units, {ap.array.servo_mode} servos, manoeuvre "
              f"'{ap.manoeuvre.kind}')")
        return EXIT_OK
    p = load(file=args.file)
    for key, text in check_run(p).items():
        _warn(key, text)
    print(f"{args.file}: valid ({p.drive.kind} drive, scenario '{p.scenario.name}')")
    return EXIT_OK


def cmd_run_array(args) -> int:
    """`sgcmg run ARRAY.toml`: simulate an array file and write its result folder (``--out``); print the
    simulated time, the speed against real time and the largest pointing error (APE, deg) where the run
    has pointing metrics, else the momentum drift; returns the exit code (0).
    """
    from .app import check_array_run, write_array_run  # deferred: see above

    if args.check_convergence:
        raise InputError("--check-convergence: not available for an array file; rerun with "
                         "--set servo.solver.substeps=N to compare plant steps")
    ap = _array_from_args(args)
    _warn_unless_quiet(check_array_run(ap), args.quiet)
    t0 = time.perf_counter()
    result, metrics = write_array_run(ap, Path(args.out), overwrite=args.overwrite, plots=not args.no_plots,
                                      progress=not args.quiet and sys.stderr.isatty(),
                                      say=None if args.quiet else _say)
    wall = time.perf_counter() - t0
    if not args.quiet:
        for text in result.warnings:
            _warn("run", text)
        kernel = result.stats["wall_time"]
        simulated = result.stats["simulated_time"]
        what = _array_summary(metrics)
        print(f"{ap.n_units}-unit array, {ap.array.servo_mode} servos, {ap.manoeuvre.kind}: {simulated:.4g} s "
              f"simulated in {kernel:.3g} s ({simulated / kernel:.0f}x real time; {wall:.1f} s with metrics and "
              f"files); {what} -> {args.out}/")
    return EXIT_OK


def _warn_unless_quiet(warnings: dict, quiet: bool) -> None:
    """Print the pre-run warnings ``{key: text}``, one line each, unless ``--quiet``."""
    if not quiet:
        for key, text in warnings.items():
            _warn(key, text)


def _array_summary(metrics: dict) -> str:
    """An array run's headline: the largest attitude error after the metrics start, else the momentum drift."""
    p = metrics.get("pointing")
    if p:
        return f"attitude error APE max {math.degrees(p['ape']['max']):.4g} deg from {metrics['metrics_start']:g} s"
    return f"momentum drift {metrics['momentum']['max_rel']:.3g} of n·h"


def cmd_basilisk(args) -> int:
    """`sgcmg basilisk ARRAY.toml --out DIR`: run an array file's spacecraft, servos and manoeuvre in Basilisk
    (sgcmg servos on ``vscmgStateEffector``'s gimbals) and write timeseries.csv, metrics.json, params.toml and
    basilisk.png; returns the exit code (0; 2 without Basilisk or for a setup it refuses)."""
    try:
        # Deferred: Basilisk is an optional dependency (the basilisk extra) and takes seconds to import.
        from .basilisk.errors import BasiliskSetupError
        from .basilisk.scenario import write_basilisk_run
    except ImportError as exc:
        raise InputError('basilisk: Basilisk is not installed: pip install "sgcmg[basilisk]"') from exc
    ap = _array_from_args(args)
    try:
        run, metrics = write_basilisk_run(ap, Path(args.out), overwrite=args.overwrite, plots=not args.no_plots,
                                          task_step=args.task_step)
    except BasiliskSetupError as exc:
        raise InputError(f"basilisk: {exc}") from exc
    if not args.quiet:
        b = metrics["basilisk"]
        what = _array_summary(metrics)
        print(f"Basilisk: {ap.n_units}-unit array, {ap.manoeuvre.kind}: {run.stats['simulated_time']:.4g} s "
              f"simulated in {b['wall_time']:.3g} s ({b['real_time_factor']:.1f}x real time, task step "
              f"{b['task_step']:g} s); {what} -> {args.out}/")
    return EXIT_OK


def cmd_run(args) -> int:
    """`sgcmg run`: simulate one servo case (or hand an array file to :func:`cmd_run_array`) and write its
    result folder (``--out``); print the simulated time, the speed against real time, the rate-error RMS
    (deg/s) and, with ``--check-convergence``, the half-step verdict; returns the exit code (0).
    """
    from .app import check_run, write_run  # deferred: see above

    if _is_array(args):
        return cmd_run_array(args)
    p = _params_from_args(args)
    _warn_unless_quiet(check_run(p), args.quiet)
    t0 = time.perf_counter()
    result, metrics = write_run(p, Path(args.out), overwrite=args.overwrite, plots=not args.no_plots,
                                check_convergence=args.check_convergence,
                                progress=not args.quiet and sys.stderr.isatty(),
                                say=None if args.quiet else _say)
    wall = time.perf_counter() - t0
    if not args.quiet:
        kernel = result.stats["wall_time"]
        simulated = result.stats["ticks"] / p.control.current_loop_rate
        print(f"{p.drive.kind} drive, {p.scenario.name}: {simulated:.4g} s simulated in {kernel:.3g} s "
              f"({simulated / kernel:.0f}x real time; {wall:.1f} s with metrics and files); "
              f"rate error RMS {math.degrees(metrics['rate_error_rms']):.4g} deg/s -> {args.out}/")
        conv = metrics.get("convergence")
        if conv is not None:
            worst = conv.get("worst_metric")
            verdict = "converged" if conv["converged"] else "NOT converged"
            print(f"half the plant step: {verdict} (largest change {100 * conv['max_change']:.3g} % in {worst}, "
                  f"tolerance {100 * conv['tolerance']:g} %)" if "error" not in conv else
                  f"half the plant step: NOT converged ({conv['error']})")
    return EXIT_OK


def cmd_paper(args) -> int:
    """`sgcmg paper`: run the seed study into ``--out`` (report.html, metrics.json, figures) and print how
    many of the seed's and the resonance-suppression checks hold; returns the exit code (0).
    """
    from .app import write_paper  # deferred: see above

    data = write_paper(Path(args.out), quick=args.quick, overwrite=args.overwrite)
    held = sum(1 for c in data["checks"] if c["holds"] is True)
    judged = sum(1 for c in data["checks"] if c["holds"] is not None)
    sup = data["suppression_checks"]
    print(f"seed study written to {args.out}/ (report.html, metrics.json, {len(data['figures'])} figures); "
          f"{held}/{judged} of the seed's checks hold, {sum(c['holds'] for c in sup)}/{len(sup)} of the "
          f"resonance-suppression checks; total time {data['total_time']:.1f} s", file=sys.stderr)
    return EXIT_OK


def cmd_sweep(args) -> int:
    """`sgcmg sweep FILE`: run a sweep file into a Parquet table (resumable), print the ok and failed
    counts, the ensemble 95 % pointing metrics (rad and arcsec) where present and, with
    ``--check-convergence``, the cases whose metrics move more than 1 % at half the plant step; returns
    the exit code (0).
    """
    from .analysis.array_metrics import ensemble_metrics  # deferred: see above
    from .app import sweep  # deferred: see above

    df, out = sweep(args.file, args.out, workers=args.workers, scheduler=args.scheduler, chunk_size=args.chunk_size,
                    progress=not args.no_progress, check_convergence=args.check_convergence)
    ok = int((df["status"] == "ok").sum())
    print(f"{ok} ok, {len(df) - ok} failed -> {out / 'results.parquet'}", file=sys.stderr)
    ens = ensemble_metrics(df[df["status"] == "ok"], 95.0) if ok else {}
    if ens:
        print(f"ensemble 95 % of the {ok} ok case(s): "
              + ", ".join(f"{k} {v:.4g} rad ({v * 180.0 / math.pi * 3600.0:.4g} arcsec)" for k, v in ens.items()),
              file=sys.stderr)
    if args.check_convergence and "converged" in df.columns:
        doubtful = df[(df["status"] == "ok") & (df["converged"] == False)]  # noqa: E712 - a column of bools
        print(f"{len(doubtful)} case(s) whose metrics move more than 1 % at half the plant step"
              + (f": case_id {', '.join(str(int(c)) for c in doubtful['case_id'][:10])}" if len(doubtful) else ""),
              file=sys.stderr)
    return EXIT_OK


def cmd_attribute(args) -> int:
    """`sgcmg attribute FILE`: attribute a run's metrics to its physical factors by controlled runs, print
    the attribution table and write attribution.json and attribution.png; returns the exit code (0).
    """
    from .app import write_attribution  # deferred: see above
    from .report.attribution_plots import attribution_table  # deferred: see above

    metrics = [m for group in args.metric or [] for m in group.split(",") if m.strip()] or None
    factors = [f for group in args.factor or [] for f in group.split(",") if f.strip()] or None
    if not Path(args.file).is_file():
        raise InputError(f"attribute: {args.file}: no such file (a parameter file or an array file)")
    doc, out = write_attribution(args.file, Path(args.out) if args.out else None, metrics, factors=factors,
                                 workers=args.workers, scheduler=args.scheduler, progress=not args.no_progress)
    print(attribution_table(doc))
    print(f"attribution.json, attribution.png -> {out}/", file=sys.stderr)
    return EXIT_OK


def cmd_plot_sweep(args) -> int:
    """`sgcmg plot-sweep DIR`: draw the design curves of a sweep folder and print each figure's path;
    returns the exit code (0).
    """
    from .app import plot_sweep_folder  # deferred: see above

    metrics = [m.strip() for m in args.metrics.split(",")] if args.metrics else None
    for path in plot_sweep_folder(Path(args.dir), Path(args.out) if args.out else None, metrics):
        print(path)
    return EXIT_OK


def cmd_fmu(args) -> int:
    """`sgcmg fmu`: write an FMI 2.0 co-simulation FMU of the servo set (native unless ``--python``) and print
    where, with the tick (µs) a communication step must be a whole number of; returns the exit code (0, or 2
    when the native unit cannot be built here).
    """
    from .fmu import NativeUnavailable, build_fmu, build_native_fmu  # deferred: see above (SciPy)

    p = _params_from_args(args)
    t0 = time.perf_counter()
    if args.python:
        if args.sources_only:
            raise InputError("--sources-only: the Python unit has no sources to build; drop --python for the "
                             "native unit's source FMU")
        path, warnings = build_fmu(p, Path(args.out), overwrite=args.overwrite)
        kind = "Python (pythonfmu; runs where sgcmg is installed)"
    else:
        try:
            path, warnings = build_native_fmu(p, Path(args.out), overwrite=args.overwrite,
                                              sources_only=args.sources_only)
        except NativeUnavailable as exc:
            print(f"sgcmg: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        kind = "native source (no binary: build it from sources/)" if args.sources_only else "native (no Python)"
    for key, text in warnings.items():
        _warn(key, text)
    print(f"FMI 2.0 co-simulation FMU, {kind}, of the {p.drive.kind} servo ({p.source}) written to {path} "
          f"in {time.perf_counter() - t0:.1f} s; one communication step = a whole number of "
          f"{1e6 / p.control.current_loop_rate:g} µs ticks")
    return EXIT_OK


def cmd_experiment(args) -> int:
    """`sgcmg experiment KIND` or `--plan FILE`: simulate a bench test (or a whole campaign) and write its
    record, identification file and true parameters, as `sgcmg identify` reads them; returns the exit
    code (0).
    """
    from .calibrate import write_campaign, write_experiment  # deferred: see above

    if args.plan:
        if args.kind or args.file or args.preset or args.set or args.option:
            raise InputError("experiment --plan: the plan names the kinds, the servo and the options; give only "
                             "--plan FILE --out DIR")
        paths = write_campaign(args.plan, Path(args.out), overwrite=args.overwrite, say=_say)
        print(f"{len(paths['records'])} records and {paths['identification'].name} -> {args.out}/", file=sys.stderr)
        return EXIT_OK
    if not args.kind:
        raise InputError("experiment: name a KIND (friction, torque_twist, frequency_response, tracking) "
                         "or --plan FILE")
    overrides = _set_overrides(args.set)
    p = load(file=args.file, preset_name=args.preset)
    p = with_overrides(p, overrides, origin="command line") if overrides else p
    options = {}
    for item in args.option or []:
        name, sep, raw = item.partition("=")
        if not sep:
            raise InputError(f"--option {item!r}: expected NAME=VALUE, e.g. --option step_duration=4")
        options[name.strip()] = _parse_value(raw.strip())
    base = args.prior or (str(Path(args.file).resolve()) if args.file else (args.preset or "seed-harmonic"))
    paths = write_experiment(args.kind, p, Path(args.out), base=base, overrides=overrides, options=options,
                             holdout=args.holdout, overwrite=args.overwrite)
    print(f"{paths['record'].name}, {paths['identification'].name}, {paths['truth'].name} -> {args.out}/",
          file=sys.stderr)
    return EXIT_OK


def _print_identification(result) -> None:
    print(f"{'key':<48} {'estimate':>12} {'std error':>10} {'total':>10} {'prior':>12}  unit")
    for key, v in result.parameters.items():
        se = "kept" if v["std_error"] is None else f"{v['std_error']:.3g}"
        total = "-" if v.get("std_error_total") is None else f"{v['std_error_total']:.3g}"
        tag = " (nuisance)" if v["nuisance"] else ""
        print(f"{key:<48} {v['estimate']:>12.6g} {se:>10} {total:>10} {v['prior']:>12.6g}  {v['unit']}{tag}")
    print("# std error: statistical (each signal's noise from its residuals); total: with the model error and "
          "the consider terms (fit.json: ci95, ci95_total, uncertainty_parts)")
    for key, why in result.unidentifiable.items():
        print(f"# {key}: {why}")
    comparison = getattr(result, "model_comparison", None)
    if comparison:
        ranked = sorted((n for n in comparison if isinstance(comparison[n], dict)), key=lambda n: comparison[n]["bic"])
        print("# laws by BIC: " + ", ".join(f"{n} (ΔBIC {comparison[n]['delta_bic']:.4g}, residual RMS "
                                              f"{comparison[n]['residual_rms']:.4g} N·m)" for n in ranked))
    for label, v in result.validation.items():
        if v.get("recorded") is not None and v.get("identified") is not None:
            print(f"# holdout {label}: rate-error RMS recorded {v['recorded']:.4g} rad/s, identified "
                  f"{v['identified']:.4g}, prior {v['prior']:.4g}")


def _print_optimised(data: dict) -> None:
    print(f"{'key':<40} {'before':>10} {'after':>10} {'ratio':>7} {'stat before':>12} {'stat after':>11}  unit")
    for key, v in data["keys"].items():
        cells = ["-" if v[n] is None else f"{v[n]:.3g}" for n in ("before", "after", "ratio", "before_data",
                                                                  "after_data")]
        print(f"{key:<40} {cells[0]:>10} {cells[1]:>10} {cells[2]:>7} {cells[3]:>12} {cells[4]:>11}  {v['unit']}")
    print(f"# expected standard errors (1 sigma) of the given and the optimised campaign: total (with the consider "
          f"terms) and statistical; criterion {data['criterion']}, {data['robust']}, {data['evaluations']} campaigns "
          f"evaluated")
    for label, settings in data["settings"].items():
        parts = [f"{n} {v['before']:.4g} -> {v['after']:.4g} {v['unit']}" + (f" (at {v['limit']})" if v["at_limit"]
                                                                           else "") for n, v in settings.items()]
        print(f"# {label}: " + ", ".join(parts))
    limits = ", ".join(f"{k} = {v['value']:.4g} {v['unit']} ({v['source']}{', touched' if v['touched'] else ''})"
                       for k, v in data["limits"].items() if v["value"] is not None)
    print(f"# limits: {limits}")
    print(f"optimised plan -> {data['plan_file']}", file=sys.stderr)


def cmd_identify(args) -> int:
    """`sgcmg identify FILE` or `--plan FILE`: identify the servo's parameters from bench records and
    print the estimates with their statistical and total standard errors, or design a campaign and print
    which keys it can identify; returns the exit code: 0, or 1 when the fit did not converge or, with
    ``--strict``, when a residual diagnostic failed.
    """
    from .calibrate import NotConverged, identify, write_plan  # deferred: see above

    say = None if args.quiet else _say
    if args.plan:
        if args.file:
            raise InputError("identify: give a FILE to fit or --plan FILE to design, not both")
    elif args.optimise:
        raise InputError("identify --optimise: it chooses a plan's settings; give --plan FILE --out DIR")
    if args.plan:
        data = write_plan(args.plan, Path(args.out) if args.out else None, overwrite=args.overwrite, say=say,
                          optimise=args.optimise)
        if args.optimise:
            _print_optimised(data)
            return EXIT_OK
        print(f"{'key':<48} {'identifiable':>12} {'std error':>10} {'relative':>9}  unit")
        for key, v in data["keys"].items():
            se = "-" if v["std_error"] is None else f"{v['std_error']:.3g}"
            rel = "-" if v["relative_std_error"] is None else f"{100 * v['relative_std_error']:.3g} %"
            print(f"{key:<48} {'yes' if v['identifiable'] else 'no':>12} {se:>10} {rel:>9}  {v['unit']}")
        for key, v in data["keys"].items():
            if v["reason"]:
                print(f"# {key}: {v['reason']}")
        return EXIT_OK
    if not args.file:
        raise InputError("identify: name an identification FILE (TOML), or --plan FILE for a campaign plan")
    out = Path(args.out) if args.out else Path("out") / f"identify-{Path(args.file).stem}"
    try:
        result = identify(args.file, out, overwrite=args.overwrite, say=say, compare_laws=args.compare_laws)
    except NotConverged as exc:
        print(f"sgcmg: not converged: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    if not args.quiet:
        _print_identification(result)
        print(f"identified set, fit.json and report.html -> {out}/", file=sys.stderr)
    else:
        for line in result.diagnostics.get("warnings", []):
            _say(f"warning: {line}")
    failed = len(result.diagnostics.get("warnings", []))
    if args.strict and failed:
        print(f"sgcmg: --strict: {failed} residual diagnostic(s) failed (fit.json: diagnostics); results written "
              f"to {out}/", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def cmd_bench(args) -> int:
    """`sgcmg bench`: the performance benchmark (:func:`sgcmg.bench.run_bench`), JSON on stdout; returns its
    exit code.
    """
    from .bench import run_bench  # deferred: see above

    return run_bench(args)


# --- parser ----------------------------------------------------------------

def _add_source(sp):
    sp.add_argument("file", nargs="?", help="parameter file (TOML)")
    sp.add_argument("--preset", help="preset name: seed-harmonic or seed-direct (default seed-harmonic)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand: each sets ``func`` to its ``cmd_*`` handler; a usage error
    raises InputError (one line, exit 2) instead of exiting.
    """
    parser = _Parser(prog="sgcmg", description="SGCMG gimbal servo with and without a harmonic drive.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    sp = sub.add_parser("params", help="print the resolved parameter set")
    _add_source(sp)
    sp.add_argument("--format", choices=("table", "toml"), default="table",
                    help="'table': key, value, unit, symbol, provenance, warnings; 'toml': a complete file "
                         "that loads back to the same set")
    sp.set_defaults(func=cmd_params)

    sp = sub.add_parser("validate", help="check a parameter file (exit 0 or 2)")
    sp.add_argument("file", help="parameter file (TOML)")
    sp.set_defaults(func=cmd_validate)

    scenarios = field_info(ScenarioParams, "name").choices
    sp = sub.add_parser("run", help="simulate one case (a servo, or an array file with an [array] section) and "
                                    "write time series, metrics, parameters, figures")
    _add_source(sp)
    sp.add_argument("--scenario", choices=scenarios, help="the command: " + ", ".join(scenarios))
    sp.add_argument("--duration", type=float, help="simulated time, s")
    sp.add_argument("--rate-deg-s", type=float, help="constant/step rate or sine amplitude, deg/s")
    sp.add_argument("--period", type=float, help="sine period, s")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a parameter, e.g. motor.resistance=1.2")
    sp.add_argument("--out", default="out/run", help="output folder (default out/run)")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder written by sgcmg")
    sp.add_argument("--check-convergence", action="store_true",
                    help="rerun at half the plant step and report how much the metrics move")
    sp.add_argument("--no-plots", action="store_true", help="do not draw signals.png")
    sp.add_argument("--quiet", action="store_true", help="no progress, warnings or summary on the console")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("basilisk", help="run an array file in Basilisk, sgcmg servos on vscmgStateEffector's "
                                         "gimbals (needs the basilisk extra)")
    sp.add_argument("file", help="array file (TOML with an [array] section)")
    sp.add_argument("--duration", type=float, help="simulated time, s")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a key of the array file, e.g. manoeuvre.angle_deg=20")
    sp.add_argument("--task-step", type=float, help="Basilisk's dynamics step, s (default: the servos' speed "
                                                    "period; a whole number of it)")
    sp.add_argument("--out", default="out/basilisk", help="output folder (default out/basilisk)")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder written by sgcmg")
    sp.add_argument("--no-plots", action="store_true", help="do not draw basilisk.png")
    sp.add_argument("--quiet", action="store_true", help="no summary on the console")
    sp.set_defaults(func=cmd_basilisk)

    sp = sub.add_parser("paper", help="the seed study: four cases (and variants), report.html")
    sp.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder written by sgcmg")
    sp.add_argument("--quick", action="store_true", help="shorter runs and coarser curves (a first look; "
                                                         "numbers differ from the full study)")
    sp.set_defaults(func=cmd_paper)

    sp = sub.add_parser("sweep", help="run a parameter sweep into a Parquet table (resumable)")
    sp.add_argument("file", help="sweep file (TOML)")
    sp.add_argument("--out", help="output folder (default out/sweep-<file stem>)")
    sp.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    sp.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    sp.add_argument("--chunk-size", type=int, help="cases per task")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument("--check-convergence", action="store_true",
                    help="rerun every case at half the plant step and flag metrics that move more than 1 %%")
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("attribute", help="attribute a run's metrics to its physical factors by controlled runs")
    sp.add_argument("file", help="a parameter file or an array file (TOML)")
    sp.add_argument("--metric", action="append", metavar="NAME",
                    help="dotted key of metrics.json, e.g. slew.tracking_error_max or pointing.ape.max "
                         "(repeatable; default: the file's main error metrics)")
    sp.add_argument("--factor", action="append", metavar="NAME",
                    help="limit the runs to these factors (repeatable), e.g. cogging; an unknown name lists them all")
    sp.add_argument("--out", help="output folder (default out/attribute-<file stem>)")
    sp.add_argument("--workers", type=int, help="local worker processes (default: one per core; 1: in this process)")
    sp.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_attribute)

    sp = sub.add_parser("plot-sweep", help="design curves from a sweep folder")
    sp.add_argument("dir", help="a sweep's output folder")
    sp.add_argument("--out", help="figure folder (default DIR/plots)")
    sp.add_argument("--metrics", help="comma-separated metric names")
    sp.set_defaults(func=cmd_plot_sweep)

    sp = sub.add_parser("fmu", help="write an FMI 2.0 co-simulation FMU of the servo (native C)")
    _add_source(sp)
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a parameter, e.g. harmonic_drive.ratio=80")
    sp.add_argument("--out", required=True, help="the FMU file to write, e.g. servo.fmu")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing file")
    sp.add_argument("--sources-only", action="store_true",
                    help="write the native unit's sources without a binary (for an importer that builds it)")
    sp.add_argument("--python", action="store_true",
                    help="the pythonfmu unit instead (needs sgcmg[fmu]; runs where Python and sgcmg are installed)")
    sp.set_defaults(func=cmd_fmu)

    kinds = ("friction", "torque_twist", "frequency_response", "tracking")
    sp = sub.add_parser("experiment", help="simulate a bench test and write its record, as 'identify' reads it")
    sp.add_argument("kind", nargs="?", choices=kinds, metavar="KIND", help="the test: " + ", ".join(kinds))
    _add_source(sp)
    sp.add_argument("--plan", help="a campaign plan (TOML): every experiment it lists, with its [truth]")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a parameter of the simulated servo or bench, e.g. harmonic_drive.stiffness=8000 "
                         "or sensors.torque_noise=0.05")
    sp.add_argument("--option", action="append", metavar="NAME=VALUE",
                    help="an option of the test, e.g. rates_deg_s=[0.1,1,5], amplitude=1.5, band=[2,60], "
                         "scenario='sine', duration=20 (see docs/identify.md)")
    sp.add_argument("--prior", help="the base the identification file names (default: FILE or --preset)")
    sp.add_argument("--holdout", action="store_true", help="mark the record as a holdout in the identification file")
    sp.add_argument("--out", required=True, help="output folder: the record, identify.toml, truth.toml")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder written by sgcmg")
    sp.set_defaults(func=cmd_experiment)

    sp = sub.add_parser("identify", help="identify the servo's parameters from bench records (or design a campaign)")
    sp.add_argument("file", nargs="?", help="identification file (TOML): base, fit, bounds, [[experiment]]")
    sp.add_argument("--plan", help="a campaign plan (TOML, experiments without files): which keys it will "
                                   "identify and to what standard error")
    sp.add_argument("--out", help="output folder (default out/identify-<file stem>; with --plan: plan.json there, "
                                  "if given)")
    sp.add_argument("--optimise", action="store_true", help="with --plan: choose the tests' settings within the "
                                                           "plan's [limits] (D- or A-optimal, [design]); writes "
                                                           "optimised-plan.toml and plan.json into --out")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder written by sgcmg")
    sp.add_argument("--quiet", action="store_true", help="no progress or summary on the console (warnings still)")
    sp.add_argument("--strict", action="store_true", help="exit 1 when a residual diagnostic fails (whiteness, "
                                                          "trend, noise level, torque-sensor consistency)")
    sp.add_argument("--compare-laws", action="store_true", help="static torque-twist records: fit every compliance "
                                                                "law and rank them by BIC (fit.json: model_comparison)")
    sp.set_defaults(func=cmd_identify)

    sp = sub.add_parser("bench", help="performance benchmark, JSON on stdout")
    sp.add_argument("--quick", action="store_true", help="fewer repetitions and shorter runs (about 80 s on 2 cores)")
    sp.add_argument("--only", action="append", metavar="FIGURE",
                    help="measure only the figures whose group starts with this name (repeatable)")
    sp.set_defaults(func=cmd_bench)
    return parser


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    _say(f"warning: {_one_line(message)}")


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``) and return the exit code.

    0 success; 2 bad input (InputError, ParameterError, SweepError, or no command), one line on stderr; 1
    any other failure, one line saying what; 130 on Ctrl-C and 128 + the signal on SIGTERM or SIGHUP
    (no partial result kept).  Warnings print as one line each on stderr.
    """
    parser = build_parser()
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            if hasattr(signal, name):
                handlers[getattr(signal, name)] = signal.signal(getattr(signal, name), _raise_terminated)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            args = parser.parse_args(argv)
            if args.command is None:
                parser.print_help()
                return EXIT_INPUT
            return args.func(args)
    except (InputError, ParameterError) as exc:
        print(f"sgcmg: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("sgcmg: interrupted; no partial result was kept", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"sgcmg: terminated by signal {exc.signum}; no partial result was kept", file=sys.stderr)
        return 128 + exc.signum
    except BrokenPipeError:  # output piped into a reader that stopped early (| head)
        sys.stderr.close()
        return EXIT_OK
    except Exception as exc:  # noqa: BLE001 - the CLI turns every other failure into exit 1 with a message
        # Deferred with the verbs that raise them (see the note above the subcommands).
        from .sim.engine import SimulationError
        from .studies.sweep import SweepError

        if isinstance(exc, SweepError):
            print(f"sgcmg: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        kind = "" if isinstance(exc, SimulationError) else f"{type(exc).__name__}: "
        print(f"sgcmg: failed: {kind}{_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        for signum, previous in handlers.items():
            signal.signal(signum, previous)


if __name__ == "__main__":
    sys.exit(main())
