"""One test for each defect found in the architecture review, each able to fail if it returns.

The defects: an ideal encoder read as one count per revolution by the sanity
warnings; the observer bandwidth's help text disagreeing with the code; a stale
signal count in the memory guard; package data that names missing files; a
notch variant whose label names the
other notch; ``run`` and ``validate`` printing different warnings; the CLI's
scenario choices kept apart from the schema; docstrings that record history.
"""

import ast
import io
import math
import re
import subprocess
import sys
import tokenize
import tomllib
from pathlib import Path

import pytest

from sgcmg.analysis.feasibility import MAX_SAVED_VALUES, check_case_limits
from sgcmg.cli import build_parser
from sgcmg.control.observer import AUTO_RATE_FRACTION, AUTO_RESONANCE_MULTIPLE, observer_bandwidth
from sgcmg.params import ParameterError, preset, sanity_warnings, with_overrides
from sgcmg.params.schema import CompensationParams, ScenarioParams, field_info
from sgcmg.sim.layout import NS, SIGNAL_NAMES

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "sgcmg"


def _gimbal_feedback(bits: int):
    return with_overrides(preset("seed-harmonic"), {"control.feedback": "gimbal", "filters.notch": True,
                                                     "sensors.gimbal_encoder_bits": bits})


def test_ideal_encoder_gives_no_quantisation_warning():
    key = "sensors.gimbal_encoder_bits"
    assert key in sanity_warnings(_gimbal_feedback(10))  # coarse: one count per speed sample is > 5 % of 2 deg/s
    assert key not in sanity_warnings(_gimbal_feedback(0))  # ideal: no counts at all


def test_observer_help_states_the_automatic_rule_the_code_applies():
    help_text = field_info(CompensationParams, "observer_bandwidth").doc
    assert f"{AUTO_RATE_FRACTION:g}·f_s" in help_text and f"{AUTO_RESONANCE_MULTIPLE:g}·f_r" in help_text
    p = with_overrides(preset("seed-harmonic"), {"compensation.strategy": "dob"})
    d = p.derived()
    expected = min(AUTO_RATE_FRACTION * p.control.speed_loop_rate, AUTO_RESONANCE_MULTIPLE * d.resonance_frequency)
    assert observer_bandwidth(p) == pytest.approx(expected, rel=1e-12)


def test_memory_guard_counts_the_signals_a_run_saves():
    assert NS == len(SIGNAL_NAMES)
    p = preset("seed-harmonic")
    # The longest duration whose saved values fit: just below it passes, just above it fails.
    longest = MAX_SAVED_VALUES / NS / p.solver.save_rate
    fits = with_overrides(p, {"scenario.duration": math.floor(longest * 0.99)})
    check_case_limits(fits, max_duration=None)
    too_long = with_overrides(p, {"scenario.duration": math.ceil(longest * 1.01)})
    with pytest.raises(ParameterError, match="do not fit in memory"):
        check_case_limits(too_long, max_duration=None)


def test_package_data_globs_match_files():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    package_data = config.get("tool", {}).get("setuptools", {}).get("package-data", {})
    for package, globs in package_data.items():
        folder = SRC.parent / package.replace(".", "/") if package != "*" else SRC
        for pattern in globs:
            assert list(folder.glob(pattern)), f"package-data {package}: {pattern!r} matches no file in {folder}"


def test_notch_variants_build_the_notch_their_label_names():
    from sgcmg.studies.variants import compensation_variants, with_notch, with_scheduled_notch

    base = preset("seed-harmonic")
    fixed, scheduled = with_notch(base), with_scheduled_notch(base)
    assert fixed.filters.notch and not fixed.filters.notch_schedule
    assert scheduled.filters.notch and scheduled.filters.notch_schedule
    labels = dict(compensation_variants())
    assert labels["harmonic+notch"] is with_notch
    assert labels["harmonic+scheduled-notch"] is with_scheduled_notch


def _warning_lines(text: str) -> list[str]:
    return sorted(line for line in text.splitlines() if line.startswith("sgcmg: warning: "))


def test_run_and_validate_print_the_same_warnings_in_one_format(tmp_path):
    f = tmp_path / "coarse.toml"
    f.write_text('base = "seed-harmonic"\n[control]\nfeedback = "gimbal"\n[sensors]\ngimbal_encoder_bits = 10\n',
                 encoding="utf-8")
    cli = [sys.executable, "-m", "sgcmg"]
    v = subprocess.run([*cli, "validate", f], capture_output=True, text=True, timeout=120)
    r = subprocess.run([*cli, "run", f, "--duration", "1", "--no-plots", "--out", tmp_path / "out"],
                       capture_output=True, text=True, timeout=600)
    assert v.returncode == 0 and r.returncode == 0, (v.stderr, r.stderr)
    warnings = _warning_lines(v.stderr)
    assert len(warnings) == 2  # the crossover without a notch on the gimbal encoder, and the encoder counts
    assert _warning_lines(r.stderr) == warnings


def test_cli_scenario_choices_are_the_schema_choices():
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    scenario = next(a for a in run._actions if "--scenario" in a.option_strings)
    assert tuple(scenario.choices) == field_info(ScenarioParams, "name").choices


_HISTORY = re.compile(r"\bissue(?:'s)?\s*#?\d*\b|#\d{1,3}\b|\bspec's\b|\bpreviously\b|\bno longer\b|\bused to be\b"
                      r"|\bearlier (?:figure|version|code|release)s?\b|\bnow (?:runs|uses|is)\b", re.IGNORECASE)


def _prose(source: str):
    """(line, text) of every docstring and comment in ``source``."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                yield node.body[0].lineno, doc
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string


def test_docstrings_and_comments_describe_the_code_not_its_history():
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for line, text in _prose(path.read_text(encoding="utf-8")):
            found += [f"{path.relative_to(SRC)}:{line}: {m.group(0)!r}" for m in _HISTORY.finditer(text)]
    assert not found, "\n".join(found)
