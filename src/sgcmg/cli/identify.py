"""The identification subcommands: experiment (simulate a bench test) and identify (fit, or design a
campaign), with the tables they print."""

from __future__ import annotations

import sys
from pathlib import Path

from ..output import InputError
from ..params import load, with_overrides
from .common import EXIT_FAILURE, EXIT_OK, one_line, parse_set_overrides, parse_value, say

# Each handler imports sgcmg.app (or the module it needs) inside: the study, the report and the sweep
# engine bring SciPy, python-control, matplotlib and Dask (several seconds), which `sgcmg params` does
# not need.

def cmd_experiment(args) -> int:
    """`sgcmg experiment KIND` or `--plan FILE`: simulate a bench test (or a whole campaign) and write its
    record, identification file and true parameters, as `sgcmg identify` reads them; returns the exit
    code (0).
    """
    from ..calibrate import write_campaign, write_experiment  # deferred: see above

    if args.plan:
        if args.kind or args.file or args.preset or args.set or args.option:
            raise InputError("experiment --plan: the plan names the kinds, the servo and the options; give only "
                             "--plan FILE --out DIR")
        paths = write_campaign(args.plan, Path(args.out), overwrite=args.overwrite, say=say)
        print(f"{len(paths['records'])} records and {paths['identification'].name} -> {args.out}/", file=sys.stderr)
        return EXIT_OK
    if not args.kind:
        raise InputError("experiment: name a KIND (friction, torque_twist, frequency_response, tracking) "
                         "or --plan FILE")
    overrides = parse_set_overrides(args.set)
    p = load(file=args.file, preset_name=args.preset)
    p = with_overrides(p, overrides, origin="command line") if overrides else p
    options = {}
    for item in args.option or []:
        name, sep, raw = item.partition("=")
        if not sep:
            raise InputError(f"--option {item!r}: expected NAME=VALUE, e.g. --option step_duration=4")
        options[name.strip()] = parse_value(raw.strip())
    base = args.prior or (str(Path(args.file).resolve()) if args.file else (args.preset or "seed-harmonic"))
    paths = write_experiment(args.kind, p, Path(args.out), base=base, overrides=overrides, options=options,
                             holdout=args.holdout, overwrite=args.overwrite,
                             say=lambda text: print(f"note: {text}", file=sys.stderr))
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
    for key, why in {**result.unidentifiable, **getattr(result, "at_bound", {})}.items():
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
    from ..calibrate import NotConverged, identify, write_plan  # deferred: see above

    progress = None if args.quiet else say
    if args.plan:
        if args.file:
            raise InputError("identify: give a FILE to fit or --plan FILE to design, not both")
    elif args.optimise:
        raise InputError("identify --optimise: it chooses a plan's settings; give --plan FILE --out DIR")
    if args.plan:
        data = write_plan(args.plan, Path(args.out) if args.out else None, overwrite=args.overwrite, say=progress,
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
        result = identify(args.file, out, overwrite=args.overwrite, say=progress, compare_laws=args.compare_laws)
    except NotConverged as exc:
        print(f"sgcmg: not converged: {one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    if not args.quiet:
        _print_identification(result)
        print(f"identified set, fit.json and report.html -> {out}/", file=sys.stderr)
    else:
        for line in result.diagnostics.get("warnings", []):
            say(f"warning: {line}")
    failed = len(result.diagnostics.get("warnings", []))
    if args.strict and failed:
        print(f"sgcmg: --strict: {failed} residual diagnostic(s) failed (fit.json: diagnostics); results written "
              f"to {out}/", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK
