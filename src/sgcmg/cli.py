"""Command line: a thin table of subcommands over the library.

Exit codes: 0 success; 2 bad input (file, key, value, option), one line on
stderr; 1 any other failure (a diverged simulation, ...), with what and where.
"""

from __future__ import annotations

import argparse
import math
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from .output import InputError, commit_output, prepare_output, write_json
from .params import ParameterError, load, parameter_table, to_toml, with_overrides

EXIT_OK, EXIT_FAILURE, EXIT_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as the spec asks
        raise InputError(f"{self.prog}: {message}")


# --- helpers ---------------------------------------------------------------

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
    for item in getattr(args, "set", None) or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise InputError(f"--set {item!r}: expected KEY=VALUE, e.g. --set harmonic_drive.ratio=80")
        overrides[key.strip()] = _parse_value(raw.strip())
    return with_overrides(p, overrides, origin="command line") if overrides else p


def _scenario(p):
    """The run's scenario with its tables read; errors also name the parameter file."""
    from .sim.scenarios import Scenario

    try:
        return Scenario.from_params(p.scenario)
    except ParameterError as exc:
        src = p.source if p.source and not p.source.startswith("preset") else ""
        raise ParameterError(f"{src}: {exc}" if src and not str(exc).startswith(src) else str(exc)) from None


def _parse_value(raw: str):
    import tomllib

    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived; unwinds like KeyboardInterrupt so staging folders are removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame):
    raise Terminated(signum)


# --- subcommands -----------------------------------------------------------

def cmd_params(args) -> int:
    p = _params_from_args(args)
    if args.format == "toml":
        sys.stdout.write(to_toml(p))
        return EXIT_OK
    rows = parameter_table(p)
    widths = {k: max(len(k), *(len(r[k]) for r in rows)) for k in ("key", "value", "unit", "symbol")}
    head = f"{'key':<{widths['key']}}  {'value':>{widths['value']}}  {'unit':<{widths['unit']}}  " \
           f"{'symbol':<{widths['symbol']}}  provenance"
    print(f"# {p.source}")
    print(head)
    for r in rows:
        line = (f"{r['key']:<{widths['key']}}  {r['value']:>{widths['value']}}  {r['unit']:<{widths['unit']}}  "
                f"{r['symbol']:<{widths['symbol']}}  {r['provenance']}")
        print(line + (f"   WARNING: {r['warning']}" if r["warning"] else ""))
    d = p.derived()
    print(f"# derived: N = {d.ratio:g}, J_gwz = {d.load_inertia:g} kg·m², h = {d.angular_momentum:.1f} N·m·s, "
          f"K_t = {d.torque_constant:.4g} N·m/A, speed PI kp = {d.speed_kp:.4g} A·s/rad, ki = {d.speed_ki:.4g} A/rad"
          + (f", f_a = {d.antiresonance_frequency:.2f} Hz, f_r = {d.resonance_frequency:.2f} Hz" if p.harmonic else ""))
    return EXIT_OK


def cmd_validate(args) -> int:
    p = load(file=args.file)
    from .analysis.steady import band_step_warnings, check_case_limits

    demand = check_case_limits(p, max_duration=None, scenario=_scenario(p))
    from .params import sanity_warnings

    for key, text in {**sanity_warnings(p), **band_step_warnings(p, demand)}.items():
        print(f"warning: {key}: {text}", file=sys.stderr)
    print(f"{args.file}: valid ({p.drive.kind} drive, scenario '{p.scenario.name}')")
    return EXIT_OK


def cmd_run(args) -> int:
    from .sim.engine import SimulationError, simulate

    from .analysis.steady import band_step_warnings, check_case_limits

    p = _params_from_args(args)
    demand = check_case_limits(p, max_duration=None, scenario=_scenario(p))
    for key, text in band_step_warnings(p, demand).items():
        print(f"sgcmg: warning: {key} = {text}", file=sys.stderr)
    out = Path(args.out)
    stage = prepare_output(out, args.overwrite)
    try:
        t0 = time.perf_counter()
        result = simulate(p, progress=not args.quiet and sys.stderr.isatty(), check=False)
        wall = time.perf_counter() - t0
        (stage / "params.toml").write_text(to_toml(result.params), encoding="utf-8")
        result.to_dataframe().to_csv(stage / "timeseries.csv", index=False, float_format="%.10g")
        if not result.success:
            raise SimulationError(result.message)
        metrics = result.metrics()
        if args.check_convergence:
            from .analysis.convergence import convergence_check

            metrics["convergence"] = convergence_check(result.params, metrics)
        write_json(stage / "metrics.json", metrics)
        if not args.no_plots:
            result.plot(stage / "signals.png")
        commit_output(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if not args.quiet:
        print(f"{p.drive.kind} drive, {p.scenario.name}, {result.t[-1]:.3g} s simulated in {wall:.3f} s; "
              f"rate error rms {math.degrees(metrics['rate_error_rms']):.4g} deg/s -> {out}/")
    return EXIT_OK


def cmd_paper(args) -> int:
    from .studies.paper import run_paper

    return run_paper(args)


def cmd_sweep(args) -> int:
    from .studies.sweep_cli import run_sweep_cli

    return run_sweep_cli(args)


def cmd_plot_sweep(args) -> int:
    from .studies.sweep_cli import plot_sweep_cli

    return plot_sweep_cli(args)


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(args)


# --- parser ----------------------------------------------------------------

def _add_source(sp):
    sp.add_argument("file", nargs="?", help="parameter file (TOML)")
    sp.add_argument("--preset", help="preset name: seed-harmonic or seed-direct")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sgcmg", description="SGCMG gimbal servo with and without a harmonic drive.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    sp = sub.add_parser("params", help="print the resolved parameter set")
    _add_source(sp)
    sp.add_argument("--format", choices=("table", "toml"), default="table")
    sp.set_defaults(func=cmd_params)

    sp = sub.add_parser("validate", help="check a parameter file (exit 0 or 2)")
    sp.add_argument("file")
    sp.set_defaults(func=cmd_validate)

    sp = sub.add_parser("run", help="simulate one case and write time series, metrics, parameters, figures")
    _add_source(sp)
    sp.add_argument("--scenario", choices=("constant", "sine", "step", "table"))
    sp.add_argument("--duration", type=float, help="simulated time, s")
    sp.add_argument("--rate-deg-s", type=float, help="constant/step rate or sine amplitude, deg/s")
    sp.add_argument("--period", type=float, help="sine period, s")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter, e.g. motor.resistance=1.2")
    sp.add_argument("--out", default="out/run", help="output folder (default out/run)")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    sp.add_argument("--check-convergence", action="store_true", help="rerun at half the plant step and report metric changes")
    sp.add_argument("--no-plots", action="store_true")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("paper", help="the seed study: four cases (and variants), report.html")
    sp.add_argument("--out", default="out/paper")
    sp.add_argument("--overwrite", action="store_true")
    sp.add_argument("--quick", action="store_true", help="shorter runs and coarser curves (for a first look)")
    sp.set_defaults(func=cmd_paper)

    sp = sub.add_parser("sweep", help="run a parameter sweep into a Parquet table (resumable)")
    sp.add_argument("file")
    sp.add_argument("--out", help="output folder (default out/sweep-<file stem>)")
    sp.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    sp.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    sp.add_argument("--chunk-size", type=int, help="cases per task")
    sp.add_argument("--no-progress", action="store_true")
    sp.add_argument("--check-convergence", action="store_true",
                    help="rerun every case at half the plant step and flag metrics that move more than 1 %%")
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("plot-sweep", help="design curves from a sweep folder")
    sp.add_argument("dir")
    sp.add_argument("--out", help="figure folder (default DIR/plots)")
    sp.add_argument("--metrics", help="comma-separated metric names")
    sp.set_defaults(func=cmd_plot_sweep)

    sp = sub.add_parser("bench", help="performance benchmark, JSON on stdout")
    sp.add_argument("--quick", action="store_true")
    sp.set_defaults(func=cmd_bench)
    return parser


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"sgcmg: warning: {category.__name__}: {_one_line(message)}", file=sys.stderr)


def main(argv=None) -> int:
    import warnings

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
