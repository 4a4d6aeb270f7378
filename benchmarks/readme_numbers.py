"""Regenerate the measured numbers of the README from runs made here, and say where they were made.

The README's number blocks sit between markers ``<!-- numbers:NAME -->`` and
``<!-- /numbers:NAME -->``; this script replaces each block's content:

* ``main-job``: the README's main command (the geared preset, constant 2 deg/s, 20 s), its metrics;
* ``study``: the seed study's four cases and its headline checks, from a full ``sgcmg paper``;
* ``sweep``: the example sweep's wall time;
* ``performance``: the figures of a ``sgcmg bench`` JSON (given, or the newest in benchmarks/results);
* ``fmu``: the FMU's build time and examples/fmu_fmpy.py's FMPy run of the seed sine against ``sgcmg run``;
* ``identify``: the identification figures of the same ``sgcmg bench`` JSON;
* ``array``: momentum conservation of an array slew, the array benchmark's real-time factor and the
  pointing section of the same full ``sgcmg paper``;
* ``attribution-pointing`` (also in docs/array.md) and ``attribution-seed`` (also in docs/study.md): the causes
  of the geared array's pointing errors and of the seed cases' errors, as the same full ``sgcmg paper``'s
  attributions rank them;
* ``like-for-like``: the geared servo's sensing and compensation choices and each drive at the other's
  bandwidth, with their costs, from the same full ``sgcmg paper``.

It also redraws the README's figures in docs/figures from the same runs.

    python benchmarks/readme_numbers.py                 # runs the main job, the study and the sweep
    python benchmarks/readme_numbers.py --paper out/paper --bench benchmarks/results/bench-...json
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import sgcmg
from sgcmg.bench.run import machine_info

REPO = Path(__file__).resolve().parents[1]
DEG = 180.0 / math.pi


def _machine_line(m: dict | None = None) -> str:
    m = m or machine_info()
    target = m.get("compile_target", {})
    return (f"*Measured on {m['cpu']} ({m['usable_cores']} cores), Python {m['python']}, numba {m['numba']}, "
            f"compile target {target.get('codegen_cpu', '?')}, {time.strftime('%Y-%m-%d')}.*")


FIGURES = REPO / "docs" / "figures"


def main_job() -> str:
    run = sgcmg.simulate("seed-harmonic")
    m = run.metrics()
    sine = sgcmg.simulate(sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": "sine"}))
    sine.plot(FIGURES / "run-seed-harmonic-sine.png")
    rows = [("rate error RMS", m["rate_error_rms"]), ("low-frequency RMS (below 5 Hz)", m["rate_error_lowfreq_rms"]),
            ("high-frequency RMS", m["rate_error_highfreq_rms"]), ("largest error", m["rate_error_max"])]
    lines = ["| metric (from 5 s) | deg/s | rad/s |", "|---|---|---|"]
    lines += [f"| {name} | {v * DEG:.4g} | {v:.4g} |" for name, v in rows]
    lines.append(f"| largest error line above 5 Hz | {m['resonance_peak_frequency']:.4g} Hz (predicted resonance "
                 f"{m['predicted_resonance_frequency']:.4g} Hz) | |")
    lines.append(f"| gain / phase margin | {m['gain_margin_db']:.3g} dB / {m['phase_margin_deg']:.3g}° | |")
    return "\n".join(lines) + "\n\n" + _machine_line()


_PAPER: dict = {}


def _paper(paper_dir: Path | None) -> Path:
    """The full study's folder: the one given, or one run here (once for every block that reads it)."""
    if paper_dir is not None:
        return paper_dir
    if "dir" not in _PAPER:
        _PAPER["dir"] = Path(tempfile.mkdtemp(prefix="sgcmg-readme-")) / "paper"
        subprocess.run([sys.executable, "-m", "sgcmg", "paper", "--out", str(_PAPER["dir"])], check=True)
    return _PAPER["dir"]


def study(paper_dir: Path | None) -> str:
    paper_dir = _paper(paper_dir)
    data = json.loads((paper_dir / "metrics.json").read_text())
    shutil.copyfile(paper_dir / "zero_crossing.png", FIGURES / "study-zero-crossing.png")
    shutil.copyfile(paper_dir / "spectrum.png", FIGURES / "study-spectrum.png")

    def case(label, sc):
        return next(c for c in data["cases"] if c["label"] == label and c["scenario"] == sc)

    lines = ["| case | tuned bandwidth | low-freq. RMS | high-freq. RMS | zero-crossing max | "
             "largest error line above 5 Hz |", "|---|---|---|---|---|---|"]
    for label, sc, title in (("harmonic", "constant", "harmonic, constant 2 deg/s"),
                             ("direct", "constant", "direct, constant 2 deg/s"),
                             ("harmonic", "sine", "harmonic, sine 10 sin(πt/5) deg/s"),
                             ("direct", "sine", "direct, sine")):
        c = case(label, sc)
        zc = c["zero_crossing_error_max"]
        peak = c["resonance_peak_frequency"]
        lines.append(f"| {title} | {c['speed_bandwidth']:.3g} Hz | {c['rate_error_lowfreq_rms'] * DEG:.3g} | "
                     f"{c['rate_error_highfreq_rms'] * DEG:.3g} | {'—' if zc is None else f'{zc * DEG:.3g}'} | "
                     f"{'—' if peak is None else f'{peak:.4g} Hz'} |")
    checks = {(c["check"], c["scenario"]): c for c in data["checks"]}
    lf_c, lf_s = checks[("lowfreq", "constant")], checks[("lowfreq", "sine")]
    zc = checks[("zero_crossing", "sine")]
    sup = data["suppression_checks"]
    ff = {c["scenario"]: c for c in sup if c["check"] == "suppression" and c.get("label") == "harmonic+ff"}
    lines += ["", "Rates in deg/s, metrics from 5 s; constant 20 s, sine 30 s.  Direct/harmonic low-frequency "
              f"ratio: constant {lf_c['ratio']:.3g}×, sine {lf_s['ratio']:.3g}×; zero-crossing ratio "
              f"{zc['ratio']:.3g}×.  With model-based feedforward (harmonic+ff) the high-frequency error falls "
              f"{ff['constant']['highfreq_ratio']:.3g}× (constant) and {ff['sine']['highfreq_ratio']:.3g}× (sine).  "
              f"The study ran in {data['total_time']:.0f} s.", "", _machine_line()]
    return "\n".join(lines)


def sweep() -> str:
    out = Path(tempfile.mkdtemp(prefix="sgcmg-readme-sweep-")) / "sweep"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sgcmg", "sweep", str(REPO / "examples" / "ratio-stiffness.toml"),
                    "--out", str(out), "--no-progress"], check=True)
    wall = time.perf_counter() - t0
    plots = Path(tempfile.mkdtemp(prefix="sgcmg-readme-plots-"))
    subprocess.run([sys.executable, "-m", "sgcmg", "plot-sweep", str(out), "--out", str(plots)], check=True,
                   stdout=subprocess.DEVNULL)
    shutil.copyfile(plots / "line_harmonic_drive.ratio.png", FIGURES / "sweep-ratio-stiffness.png")
    return f"The example sweep (200 cases of 10 s) took {wall:.0f} s.\n\n" + _machine_line()


def performance(bench_file: Path | None) -> str:
    bench_file, r = _bench(bench_file)
    f = r["figures"]

    def med(name, fmt="{:.3g}"):
        return fmt.format(f[name]["median"]) if name in f else "—"

    rows = [
        ("`single_rtf` (20 s seed sine, 5 Hz loop)", f"{med('single_rtf', '{:.0f}')} "
         f"({med('single_ns_per_tick', '{:.0f}')} ns per tick)", "≥ 1000 goal, ≥ 500 floor"),
        ("`numba_baseline_ratio` (an independent numba implementation)", f"{med('numba_baseline_ratio')}×", "≥ 2"),
        ("`batch_case_steps_per_s`, 1 thread / all cores",
         f"{med('batch_case_steps_per_s_1_thread')} / {med('batch_case_steps_per_s_all_cores')}", "≥ 1.5e7 on 2 cores"),
        ("`baseline_ratio` (against `solve_ivp` + Python controllers)", f"{med('baseline_ratio', '{:.0f}')}×", "≥ 300"),
        ("`cold_start_s` / `first_compile_s`", f"{med('cold_start_s')} s / {med('first_compile_s')} s",
         "≤ 2 s / ≤ 45 s"),
        ("`peak_memory_mb` (3600 s at 100 Hz)", f"{med('peak_memory_mb', '{:.0f}')} MB", "≤ 300 MB"),
        ("`accuracy` (against a quarter of the plant step)", f"{f['accuracy']['max']:.2g}" if "accuracy" in f else "—",
         "≤ 1e-5"),
        ("`array_rtf` (four full servos and the body, one core)", med("array_rtf", "{:.0f}"), "≥ 100"),
        ("`identify_fit_s` (8 keys, a 20 s record)", f"{med('identify_fit_s')} s", "≤ 60 s"),
    ]
    lines = ["| figure | measured | target |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]
    targets = f.get("compile_targets", {})
    if targets:
        lines += ["", "The same build for other compile targets (ns per tick): " + ", ".join(
            f"{k} {v['median']:.0f}" for k, v in targets.items() if "median" in v) + "."]
    lines += ["", _machine_line(r["machine"]) + f" From `{Path(bench_file).relative_to(REPO)}`."]
    return "\n".join(lines)


def _bench(bench_file: Path | None) -> tuple[Path, dict]:
    if bench_file is None:
        files = sorted((REPO / "benchmarks" / "results").glob("bench-*-full.json"))
        if not files:
            raise SystemExit("no full benchmark JSON in benchmarks/results; run benchmarks/run.sh first")
        bench_file = files[-1]
    return Path(bench_file), json.loads(Path(bench_file).read_text())


def identify_block(bench_file: Path | None) -> str:
    bench_file, r = _bench(bench_file)
    f = r["figures"]
    if "identify_fit_s" not in f:
        raise SystemExit(f"{bench_file} has no identification figures; run benchmarks/run.sh (full)")
    fit, jac, ratio = f["identify_fit_s"], f["identify_jacobian_s"], f["identify_baseline_ratio"]
    rows = [
        ("a fit of 8 keys to a 20 s record (`identify_fit_s`)", f"{fit['median']:.3g} s", "≤ 60 s"),
        ("one Jacobian: a batch of kernel runs, one per key (`identify_jacobian_s`)", f"{jac['median']:.2g} s", ""),
        ("against `least_squares` around a `solve_ivp` model (`identify_baseline_ratio`)",
         f"{ratio['median']:.0f}× faster", ""),
    ]
    lines = ["| identification | measured | target |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]
    lines += ["", _machine_line(r["machine"]) + f" From `{bench_file.relative_to(REPO)}`."]
    return "\n".join(lines)


def fmu() -> str:
    path = Path(tempfile.mkdtemp(prefix="sgcmg-readme-fmu-")) / "servo.fmu"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sgcmg", "fmu", "--preset", "seed-harmonic", "--out", str(path)],
                   check=True, stdout=subprocess.DEVNULL)
    build = time.perf_counter() - t0
    done = subprocess.run([sys.executable, str(REPO / "examples" / "fmu_fmpy.py"), str(path),
                           str(FIGURES / "fmu-fmpy.png"), "--json"], check=True, capture_output=True, text=True)
    r = json.loads(done.stdout.strip().splitlines()[-1])
    c, s = r["compare"], r["step_by_step"]
    worst = max(c["worst"].values())
    rows = [
        ("`sgcmg fmu --preset seed-harmonic`: the native unit, compiled here (starting Python and sgcmg included)",
         f"{build:.1f} s"),
        ("instantiate / initialise (no Python: the binary's own)",
         f"{1e3 * s['instantiate']:.2f} ms / {1e3 * s['initialise']:.2f} ms"),
        (f"{c['duration']:g} s of the seed sine in FMPy's `simulate_fmu`, {c['steps']} steps of 0.5 ms",
         f"{c['fmu_wall']:.1f} s ({1e6 * c['fmu_wall'] / c['steps']:.0f} µs per step)"),
        ("one step by FMPy's calls (set the command, doStep, read six outputs)",
         f"{1e6 * s['loop'] / s['steps']:.0f} µs"),
        ("`sgcmg run`'s kernel for the same 20 s", f"{c['kernel_wall']:.3f} s"),
        ("largest difference FMU − run, six signals, relative to each one's peak",
         "0 (to the bit)" if worst == 0.0 else f"{worst:.2g}"),
    ]
    lines = ["| the FMU | measured |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(lines) + "\n\n" + _machine_line()


def _bench_with(figure: str, bench_file: Path | None) -> dict | None:
    """The given benchmark JSON, or the newest in benchmarks/results that holds ``figure``."""
    files = [bench_file] if bench_file is not None else sorted((REPO / "benchmarks" / "results").glob("bench-*.json"))
    for f in reversed(files):
        r = json.loads(Path(f).read_text())
        if figure in r.get("figures", {}):
            return {**r, "file": Path(f)}
    return None


def array(paper_dir: Path | None, bench_file: Path | None) -> str:
    from sgcmg.params.array import array_from_document

    # The test's 60 s slew from a state with momentum (tests/test_array_physics.py).
    slew = {"array": {"initial_gimbal_deg": [40.0, -20.0, 10.0, 65.0]},
            "spacecraft": {"initial_rate": [0.001, -0.002, 0.0005]},
            "manoeuvre": {"kind": "slew", "duration": 60.0, "save_rate": 100.0, "angle_deg": 20.0, "time": 40.0,
                          "axis": [1.0, 2.0, 0.5]}}
    drift = {}
    for mode in ("ideal", "full"):
        doc = {k: dict(v) for k, v in slew.items()}
        doc["array"]["servo_mode"] = mode
        drift[mode] = sgcmg.simulate_array(array_from_document(doc)).metrics()["momentum"]["max_rel"]
    paper_dir = _paper(paper_dir)
    p = json.loads((paper_dir / "metrics.json").read_text())["pointing"]
    shutil.copyfile(paper_dir / "pointing-slew.png", FIGURES / "pointing-slew.png")
    arcsec = DEG * 3600.0
    cols = [("ideal", "ideal servos"), ("harmonic", "geared"), ("direct", "direct"), ("harmonic+ff", "geared + ff")]

    def cell(man, lab, key):
        c = p["ideal"][man] if lab == "ideal" else p["cases"][man][lab]
        return "—" if c.get(key) is None else f"{c[key] * arcsec:.3g}″"

    lines = ["| arcsec | " + " | ".join(t for _, t in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for man, key, what in (("slew", "slew_tracking_error_max", "slew: tracking error max"),
                           ("slew", "ape_max", "after the slew: APE max"),
                           ("slew", "rpe_max", "after the slew: RPE max (1 s)"),
                           ("fine_pointing", "ape_max", "fine pointing: APE max"),
                           ("fine_pointing", "rpe_max", "fine pointing: RPE max (1 s)")):
        lines.append(f"| {what} | " + " | ".join(cell(man, lab, key) for lab, _ in cols) + " |")
    r = p["cases"]["slew"]["harmonic"]["reasons"]
    bench = _bench_with("array_rtf", bench_file)
    rtf = (f"{bench['figures']['array_rtf']['median']:.0f}× real time (from `"
           f"{bench['file'].relative_to(REPO)}`)" if bench else "— (no benchmark JSON with `array_rtf`)")
    lines += ["", f"Momentum drift over the 60 s slew: {drift['ideal']:.2g}·n·h with ideal servos, "
              f"{drift['full']:.2g}·n·h with full servos.  Four full servos and the body: {rtf}.  "
              f"After the slew (from {p['manoeuvres']['slew']['metrics_start']:g} s) the geared servo's torque "
              f"error above 5 Hz, "
              f"{r['torque_error_rms'][2]:.2g} N·m RMS, becomes {r['attitude_error_predicted_rms'][2] * arcsec:.2g}″; "
              f"below 5 Hz {r['torque_error_rms'][0]:.2g} + {r['torque_error_rms'][1]:.2g} N·m become "
              f"{r['attitude_error_predicted_rms'][0] * arcsec:.2g}″ + "
              f"{r['attitude_error_predicted_rms'][1] * arcsec:.2g}″ "
              f"(measured share {r['servo_attitude_error_rms'][0] * arcsec:.2g}″ + "
              f"{r['servo_attitude_error_rms'][1] * arcsec:.2g}″).", "", _machine_line()]
    return "\n".join(lines)


def _attribution_rows(docs: dict, names: dict) -> list[str]:
    """One table row per attributed metric: the causes in rank order with their shares, the factors under the
    stated share, those whose removal raises the error, the floor and the joint action (see
    ``sgcmg.report.attribution_plots.attribution_summary``)."""
    from sgcmg.report.attribution_plots import STATED_SHARE, attribution_summary, shown

    def pct(v):
        return "—" if v is None else f"{100 * v:.0f} %".replace("-", "−")

    lines = [f"| case | metric | baseline | causes, ranked (share of the baseline) "
             f"| under {100 * STATED_SHARE:.0f} % each "
             "| removing it raises the error | left with all idealised | factors together |",
             "|---|---|---|---|---|---|---|---|"]
    for key, case in names.items():
        doc = docs[key]
        for m in doc["metrics"]:
            s = attribution_summary(doc, m)
            causes = "; ".join(f"{lab} {pct(sh)}" for _, lab, sh in s["causes"]) or "—"
            minor = ", ".join(lab for _, lab, _ in s["minor"]) or "—"
            against = "; ".join(f"{lab} {pct(-sh)}" for _, lab, sh in s["against"]) or "—"
            lines.append(f"| {case} | `{m}` | {shown(m, doc['baseline'][m])} | {causes} | {minor} | {against} | "
                         f"{pct(s['floor'])} | {pct(s['interaction'])} |")
    return lines


def attribution_pointing(paper_dir: Path | None) -> str:
    p = json.loads((_paper(paper_dir) / "metrics.json").read_text())["pointing"]
    lines = _attribution_rows(p["attribution"], {"slew": "geared array, slew",
                                                 "fine_pointing": "geared array, fine pointing"})
    s = p["summary"]
    arcsec = DEG * 3600.0
    floor = []
    for man, what in (("slew", "after the slew"), ("fine_pointing", "in fine pointing")):
        e = s[man]["ape_max"]
        above = ", ".join(f"{lab} {v * arcsec:.2g}″" for lab, v in e["above_floor"].items() if v is not None)
        floor.append(f"APE max {what}: {e['ideal'] * arcsec:.3g}″ with ideal servos (the attitude controller's "
                     f"floor); above it {above}")
    lines += ["", ".  ".join(floor) + ".", "", _machine_line()]
    return "\n".join(lines)


def like_for_like(paper_dir: Path | None) -> str:
    lf = json.loads((_paper(paper_dir) / "metrics.json").read_text())["pointing"]["like_for_like"]
    arcsec = DEG * 3600.0
    rows = [("slew", "slew_tracking_error_max", "slew: tracking error max", arcsec, "{:.3g}″"),
            ("slew", "ape_max", "after the slew: APE max", arcsec, "{:.3g}″"),
            ("fine_pointing", "ape_max", "fine pointing: APE max", arcsec, "{:.3g}″"),
            ("slew", "current_peak_max", "slew: peak current, worst unit", 1.0, "{:.2g} A"),
            ("slew", "current_margin_min", "slew: margin to the current limit", 100.0, "{:.0f} %"),
            ("slew", "copper_loss_mean_total", "slew: mean copper loss, four units", 1.0, "{:.2g} W"),
            ("slew", "torque_used_max", "slew: gimbal torque used of available", 100.0, "{:.2g} %")]
    labels = [lab for lab in lf["variants"] if lab in lf["cases"]["slew"]]
    lines = ["| | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|",
             "| speed-loop bandwidth (the rule's) | " + " | ".join(
                 f"{lf['variants'][lab]['bandwidth']:.3g} Hz" for lab in labels) + " |"]
    for man, key, what, scale, fmt in rows:
        cells = [("—" if lf["cases"][man][lab].get(key) is None else fmt.format(lf["cases"][man][lab][key] * scale))
                 for lab in labels]
        lines.append(f"| {what} | " + " | ".join(cells) + " |")
    untuned = [f"{lab} ({n['limited_by']})" for lab, n in lf["variants"].items() if n["bandwidth"] is None]
    if untuned:
        lines += ["", "Not run: " + "; ".join(untuned) + "."]
    effects = []
    for choice, d in lf["decomposition"]["slew"].items():
        v = d.get("slew_tracking_error_max")
        if v is not None:
            effects.append(f"{choice} {v * arcsec:+.2g}″")
    lines += ["", "Each choice's effect on the slew's tracking error: " + "; ".join(effects) + ".", "",
              _machine_line()]
    return "\n".join(lines)


def attribution_seed(paper_dir: Path | None) -> str:
    data = json.loads((_paper(paper_dir) / "metrics.json").read_text())
    names = {"harmonic-constant": "geared, constant", "direct-constant": "direct, constant",
             "harmonic-sine": "geared, sine", "direct-sine": "direct, sine"}
    return "\n".join(_attribution_rows(data["attribution"], names) + ["", _machine_line()])


def replace_block(text: str, name: str, content: str) -> str:
    pattern = re.compile(rf"(<!-- numbers:{name} -->\n).*?(\n<!-- /numbers:{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"README.md has no block <!-- numbers:{name} --> ... <!-- /numbers:{name} -->")
    return pattern.sub(lambda m: m.group(1) + content + m.group(2), text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper", type=Path, help="a finished full `sgcmg paper` folder to read instead of running it")
    ap.add_argument("--bench", type=Path, help="a `sgcmg bench` JSON (default: the newest full one in "
                                               "benchmarks/results)")
    ap.add_argument("--only", action="append", choices=("main-job", "study", "sweep", "performance", "identify", "fmu",
                                                        "array", "attribution-pointing", "attribution-seed",
                                                        "like-for-like"))
    args = ap.parse_args(argv)
    readme = REPO / "README.md"
    text = readme.read_text(encoding="utf-8")
    blocks = {"main-job": main_job, "study": lambda: study(args.paper), "sweep": sweep,
              "performance": lambda: performance(args.bench), "identify": lambda: identify_block(args.bench),
              "fmu": fmu,
              "array": lambda: array(args.paper, args.bench),
              "attribution-pointing": lambda: attribution_pointing(args.paper),
              "attribution-seed": lambda: attribution_seed(args.paper),
              "like-for-like": lambda: like_for_like(args.paper)}
    made = {}
    for name, make in blocks.items():
        if args.only and name not in args.only:
            continue
        print(f"readme_numbers: {name} ...", file=sys.stderr)
        made[name] = make()
        text = replace_block(text, name, made[name])
    readme.write_text(text, encoding="utf-8")
    # docs/array.md and docs/study.md carry the pointing numbers and the attributions too, from the same runs.
    for name, page in (("array", "array.md"), ("attribution-pointing", "array.md"), ("attribution-seed", "study.md")):
        if name in made:
            doc = REPO / "docs" / page
            doc.write_text(replace_block(doc.read_text(encoding="utf-8"), name, made[name]), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
