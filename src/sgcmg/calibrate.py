"""Calibration to a test bench: the verbs ``sgcmg identify`` and ``sgcmg experiment``, and ``sgcmg.identify``.

* :func:`identify` — identify the servo of an identification file; with
  ``out`` it writes ``identified.toml``, ``fit.json`` and ``report.html`` into
  a folder that appears only when complete (also when the fit does not
  converge: then ``converged`` is false and :class:`NotConverged` follows);
* :func:`write_plan` — the expected identifiability of a planned campaign (``plan.json``), or with
  ``optimise`` the campaign's settings chosen within the bench's limits (``plan.json`` and
  ``optimised-plan.toml``, a plan ``sgcmg experiment --plan`` reads);
* :func:`write_experiment` and :func:`write_campaign` — synthetic records of one test or of a whole plan,
  in the format :func:`identify` reads, with the identification file that fits them.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

from .output import InputError, staged_output, write_json
from .params import Params, to_toml, with_overrides
from .params.io import read_toml, toml_value
from .report.identify_html import build_identify_report, build_static_report
from .report.identify_plots import identify_figures, static_figures
from .studies.identify import (
    KINDS,
    IdentificationResult,
    check_options,
    design_plan,
    identify_spec,
    load_spec,
    synthesize,
)
from .studies.identify.design import noise_overrides
from .studies.identify.kinds import default_keys
from .studies.identify.optimise import optimise_plan
from .studies.identify.spec import IdentifySpec
from .studies.identify.static import StaticResult
from .studies.identify.synthetic import BENCH_SECTIONS, COMMON_OPTIONS, OPTIONS

__all__ = ["NotConverged", "identify", "write_plan", "write_experiment", "write_campaign"]


class NotConverged(RuntimeError):
    """The fit stopped without converging; the results were written with ``converged: false``."""


def _write_identification(result: IdentificationResult | StaticResult, stage: Path) -> None:
    (stage / "identified.toml").write_text(to_toml(result.identified), encoding="utf-8")
    data = result.to_json()
    write_json(stage / "fit.json", data)
    static = isinstance(result, StaticResult)
    figures = static_figures(result, stage) if static else identify_figures(result, stage)
    build = build_static_report if static else build_identify_report
    (stage / "report.html").write_text(build(json.loads((stage / "fit.json").read_text()), figures, stage),
                                       encoding="utf-8")


def identify(file: str | Path, out: str | Path | None = None, *, overwrite: bool = False,
             say: Callable[[str], None] | None = None, threads: int | None = None,
             compare_laws: bool = False) -> IdentificationResult | StaticResult:
    """Identify the servo described by an identification file (TOML); see :mod:`sgcmg.studies.identify`.

    Parameters
    ----------
    file : path
        The identification file: prior, keys, bounds and one ``[[experiment]]`` per record.
    out : path, optional
        Folder for ``identified.toml`` (the complete identified set), ``fit.json`` and ``report.html``;
        nothing is written without it.
    overwrite : bool
        Replace an existing output folder written by sgcmg.
    say : callable, optional
        Where progress lines go.
    compare_laws : bool
        Fit every compliance law to the file's static records and rank them (as ``compare_laws = true``
        in the file).

    Returns
    -------
    IdentificationResult or StaticResult
        ``.identified`` (a :class:`~sgcmg.params.Params`), ``.parameters`` (estimates, standard
        errors, 95 % intervals), ``.unidentifiable``, ``.validation``, ``.to_json()``.

    Raises
    ------
    sgcmg.ParameterError
        A bad identification file or record (one line naming the file, row or key).
    NotConverged
        With ``out``: the fit did not converge (the folder is written, ``converged: false``).
    """
    spec = load_spec(file)
    if compare_laws and not spec.compare_laws:
        if not all(e.static for e in spec.experiments):
            raise InputError(f"{file}: --compare-laws fits the compliance laws to static records; set static = true "
                             f"in each [[experiment]] (kind = \"torque_twist\")")
        spec = dataclasses.replace(spec, compare_laws=True)
    if out is None:
        return identify_spec(spec, say=say, threads=threads)
    out = Path(out)
    with staged_output(out, overwrite) as stage:
        result = identify_spec(spec, say=say, threads=threads)
        _write_identification(result, stage)
    if not result.converged:
        raise NotConverged(f"the fit did not converge ({result.message}); results written to {out}/ with "
                           f"converged: false")
    return result



def write_plan(file: str | Path, out: str | Path | None = None, *, overwrite: bool = False,
               say: Callable[[str], None] | None = None, optimise: bool = False) -> dict:
    """The expected identifiability of a planned campaign (:func:`sgcmg.studies.identify.design_plan`);
    with ``out`` also written as ``out/plan.json``.

    With ``optimise``, the campaign's free settings chosen within its ``[limits]``
    (:func:`sgcmg.studies.identify.optimise.optimise_plan`): ``plan.json`` reports the campaign before and
    after, and ``out/optimised-plan.toml`` is the optimised plan (``out`` required).
    """
    spec = load_spec(file, plan=True)
    if optimise:
        if out is None:
            raise InputError("identify --plan FILE --optimise: give --out DIR for plan.json and optimised-plan.toml")
        with staged_output(Path(out), overwrite) as stage:
            data = optimise_plan(spec, say=say)
            optimised = data.pop("spec")
            (stage / "optimised-plan.toml").write_text(plan_toml(spec, optimised, data["limits"]), encoding="utf-8")
            data["plan_file"] = str(Path(out) / "optimised-plan.toml")
            write_json(stage / "plan.json", data)
        return data
    if out is None:
        return design_plan(spec, say=say)
    out = Path(out)
    with staged_output(out, overwrite) as stage:
        data = design_plan(spec, say=say)
        write_json(stage / "plan.json", data)
    return data


def _table_lines(name: str, table: dict) -> list[str]:
    lines = [f"[{name}]"]
    for key, value in table.items():
        lines.append(f"{json.dumps(key)} = {_inline(value) if isinstance(value, dict) else toml_value(value)}")
    return lines + [""]


def plan_toml(spec: IdentifySpec, optimised: IdentifySpec, limits: dict) -> str:
    """The text of the optimised plan: the given plan file's keys and tables, the fitted experiments' options
    replaced by the optimised ones, ``[limits]`` the limits kept to (stated or the given campaign's), the base
    resolved (a parameter file by its absolute path)."""
    doc = read_toml(spec.path, "plan file")
    lines = [f"# The plan {spec.path.name} with its settings chosen by sgcmg identify --plan --optimise "
             f"(criterion {optimised.design.get('criterion', 'D')}).",
             f"base = {json.dumps(spec.base_name)}"]
    if "fit" in doc:
        lines.append(f"fit = {toml_value(doc['fit'])}")
    lines.append("")
    for name in ("truth", "bounds", "consider", "options"):
        if doc.get(name):
            lines += _table_lines(name, doc[name])
    lines += _table_lines("limits", {k: v["value"] for k, v in limits.items() if v["value"] is not None})
    if doc.get("design"):
        lines += _table_lines("design", doc["design"])
    by_index = {e.index: e for e in optimised.experiments}
    for i, table in enumerate(doc["experiment"], start=1):
        exp = by_index[i]
        option_names = set(COMMON_OPTIONS) | set(OPTIONS[exp.kind.name])
        entries = {k: v for k, v in table.items() if k not in option_names}
        if not exp.holdout:
            entries.update({k: v for k, v in exp.options.items() if v is not None})
        else:
            entries.update({k: v for k, v in table.items() if k in option_names})
        lines.append("[[experiment]]")
        for key, value in entries.items():
            lines.append(f"{key} = {_inline(value) if isinstance(value, dict) else toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


#: Sensor keys that make a synthetic record but that the bench does not know, so an identification file's
#: ``set`` leaves them out: the noise, offsets and drift of the sensors, the loop's current sensor among them.
_SENSOR_FAULTS = ("sensors.current_noise", "sensors.current_offset", "sensors.current_loop_offset",
                  "sensors.current_loop_gain", "sensors.current_loop_noise",
                  "sensors.torque_noise", "sensors.torque_offset", "sensors.torque_drift", "sensors.noise_seed")


def _bench_set(p: Params, overrides: dict) -> dict:
    """What an identification file's ``set`` must carry for a synthetic record: the bench's settings among
    the overrides, and the PI gains the bench ran (explicit, so a fitted inertia does not move them)."""
    keep = {k: v for k, v in overrides.items() if k.split(".")[0] in BENCH_SECTIONS
            and k not in _SENSOR_FAULTS}
    d = p.derived()
    for key, value in (("control.speed_kp", d.speed_kp), ("control.speed_ki", d.speed_ki),
                       ("control.current_kp", d.current_kp), ("control.current_ki", d.current_ki)):
        keep.setdefault(key, float(value))
    return keep


def _inline(table: dict) -> str:
    return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in table.items()) + " }"


def _experiment_block(kind: str, file: str, p: Params, overrides: dict, locked: bool, holdout: bool) -> str:
    s = p.sensors
    noise = {}
    if s.current_noise > 0:
        noise.update({"i_q": s.current_noise, "i_d": s.current_noise})
    if s.torque_noise > 0 and p.harmonic:
        noise["flexspline_torque"] = s.torque_noise
    lines = ["[[experiment]]", f"kind = {json.dumps(kind)}", f"file = {json.dumps(file)}"]
    if locked != KINDS[kind].locked_gimbal:
        lines.append(f"locked_gimbal = {toml_value(locked)}")
    lines.append(f"set = {_inline(_bench_set(p, overrides))}   # the bench's settings during the test")
    if noise:
        lines.append(f"noise = {_inline(noise)}   # 1 sigma, the sensors' own")
    if holdout:
        lines.append("holdout = true   # predicted, not fitted")
    return "\n".join(lines) + "\n"


def _stub(base: str, blocks: list[str], kinds: list[str], p: Params, note: str, fit: list | None = None) -> str:
    defaults = list(dict.fromkeys(k for kind in kinds for k in default_keys(kind, p)))
    head = [f"# {note}", "# sgcmg identify this file --out DIR; edit 'fit' and [bounds] as needed.",
            f"base = {json.dumps(base)}   # the prior: the starting values and every key not fitted"]
    head.append(f"fit = {toml_value(fit)}" if fit is not None
                else f"# fit = {toml_value(defaults)}   # left out: each kind's keys")
    return "\n".join(head) + "\n\n" + "\n".join(blocks)


def write_experiment(kind: str, p: Params, out: str | Path, *, base: str, overrides: dict | None = None,
                     options: dict | None = None, holdout: bool = False, locked: bool | None = None,
                     overwrite: bool = False, say: Callable[[str], None] | None = None) -> dict:
    """Simulate one bench test of ``p`` and write ``out/KIND.csv``, ``out/identify.toml`` and ``out/truth.toml``.

    Parameters
    ----------
    kind : str
        friction, torque_twist, frequency_response or tracking.
    p : Params
        The servo that makes the record (with the bench's settings and the [sensors] noise keys).
    base : str
        The prior the identification file names (a preset or a parameter file).
    overrides : dict
        The overrides that made ``p`` from ``base``; those of the bench's sections go into ``set``.
    options : dict
        The test's options (:data:`sgcmg.studies.identify.OPTIONS`).
    say : callable, optional
        Takes a note where the record needs more plant steps per tick than ``p``'s.

    Returns
    -------
    dict
        ``{"record", "identification", "truth"}``: the paths written.
    """
    if kind not in KINDS:
        raise InputError(f"unknown kind '{kind}'; allowed: {', '.join(KINDS)}")
    opts = check_options(kind, options or {}, f"experiment {kind}")
    locked = KINDS[kind].locked_gimbal if locked is None else locked
    out = Path(out)
    with staged_output(out, overwrite) as stage:
        synthesize(kind, opts, p, stage / f"{kind}.csv", locked=locked, say=say)
        block = _experiment_block(kind, f"{kind}.csv", p, overrides or {}, locked, holdout)
        (stage / "identify.toml").write_text(_stub(base, [block], [kind], p, f"record {kind}.csv, simulated by "
                                                                             "sgcmg experiment"), encoding="utf-8")
        (stage / "truth.toml").write_text(to_toml(dataclasses.replace(p, source="the servo that made the record")),
                                          encoding="utf-8")
    return {"record": out / f"{kind}.csv", "identification": out / "identify.toml", "truth": out / "truth.toml"}


def write_campaign(plan: str | Path, out: str | Path, *, overwrite: bool = False,
                   say: Callable[[str], None] | None = None) -> dict:
    """Simulate every experiment of a plan with its ``[truth]`` and write the records, ``identify.toml`` (which
    fits them, holdouts as planned) and ``truth.toml`` into ``out``; returns the paths written."""
    spec = load_spec(plan, plan=True)
    truth = with_overrides(spec.base, spec.truth, origin="truth of the plan") if spec.truth else spec.base
    out = Path(out)
    records, blocks = [], []
    with staged_output(out, overwrite) as stage:
        for exp in spec.experiments:
            name = f"{exp.index:02d}-{exp.kind.name}.csv"
            p = with_overrides(truth, {**exp.set, **noise_overrides(exp.noise), "sensors.noise_seed": exp.index},
                               origin=f"experiment {exp.index}")
            if say:
                say(f"simulating experiment {exp.index} ({exp.kind.name}) -> {name}")
            synthesize(exp.kind.name, exp.options, p, stage / name, locked=exp.locked_gimbal, say=say)
            blocks.append(_experiment_block(exp.kind.name, name, p, exp.set, exp.locked_gimbal, exp.holdout))
            records.append(out / name)
        text = _stub(spec.base_name, blocks, [e.kind.name for e in spec.experiments], truth,
                     f"records of the plan {spec.path.name}, simulated by sgcmg experiment --plan", spec.fit)
        options = read_toml(spec.path, "plan file").get("options")
        if options:   # the fit's settings as the plan judged the campaign with them
            text = text.replace("\n\n", "\n\n" + "\n".join(_table_lines("options", options)) + "\n", 1)
        (stage / "identify.toml").write_text(text, encoding="utf-8")
        (stage / "truth.toml").write_text(to_toml(dataclasses.replace(truth, source="the servo that made the records")),
                                          encoding="utf-8")
    return {"records": records, "identification": out / "identify.toml", "truth": out / "truth.toml"}
