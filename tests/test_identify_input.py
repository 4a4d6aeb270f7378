"""Bad identification input: every case exits 2 with one line naming the file, row or key, writes nothing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from identify_helpers import write_spec
from sgcmg.cli import main
from sgcmg.params import preset
from sgcmg.sim.records import write_columns
from sgcmg.studies.identify.records import load_record
from sgcmg.studies.identify.spec import load_spec


def _friction_columns(duration=12.0, fs=100.0, scale=1.0):
    """A plausible staircase record without simulation: ±0.01 and ±0.03 rad/s plateaus of 3 s (times scale)."""
    t = np.arange(0.0, duration, 1.0 / fs)
    levels = scale * np.array([0.01, 0.03, -0.01, -0.03])
    cmd = levels[np.minimum((t / 3.0).astype(int), 3)]
    angle = np.concatenate([[0.0], np.cumsum(cmd[:-1]) / fs])
    return t, {"gimbal_rate_cmd": cmd, "gimbal_angle": angle, "i_q": 0.2 * np.sign(cmd)}


def _write_rows(path: Path, names, rows):
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")


def _case(tmp_path, mutate=None, kind="friction", fit=None, bounds=None, columns=None):
    t, cols = columns or _friction_columns()
    if mutate is not None:
        t, cols = mutate(t, cols)
    write_columns(tmp_path / "rec.csv", t, cols)
    return write_spec(tmp_path, [{"kind": kind, "file": "rec.csv"}], fit=fit, bounds=bounds)


def _run_bad(spec, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["identify", str(spec), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sgcmg: error:") and "Traceback" not in err, err
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))
    return lines[0]


def _edit_line(path: Path, line: int, new: str):
    text = path.read_text().splitlines()
    text[line - 1] = new
    path.write_text("\n".join(text) + "\n")


def test_non_monotonic_time_names_the_first_bad_row(tmp_path, capsys):
    spec = _case(tmp_path)
    lines = (tmp_path / "rec.csv").read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]     # rows of t = 0.09 and 0.10 swapped: line 12 goes back
    (tmp_path / "rec.csv").write_text("\n".join(lines) + "\n")
    msg = _run_bad(spec, tmp_path, capsys)
    assert "rec.csv: line 12: t = 0.09 s is not after" in msg


def test_non_uniform_time_names_the_first_bad_row_and_resampling_accepts_it(tmp_path, capsys):
    def gap(t, cols):
        keep = np.ones(t.size, dtype=bool)
        keep[500] = False                           # one sample lost: a step of two
        return t[keep], {k: v[keep] for k, v in cols.items()}
    spec = _case(tmp_path, gap)
    msg = _run_bad(spec, tmp_path, capsys)
    assert "line 502: t = 5.01 s is 0.02 s after the previous row" in msg and "uniform within 1 %" in msg
    assert "resample = true" in msg
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "rec.csv", "resample": True}], name="resampled.toml")
    exp = load_spec(spec).experiments[0]
    rec = load_record(exp, preset("seed-harmonic"), tmp_path)
    assert np.allclose(np.diff(rec.t), 0.01) and rec.t.size == 1200


def test_a_gap_in_a_resampled_record_is_missing_signal_not_a_chord(tmp_path):
    """The log stops for 0.5 s (t = 4.00 to 4.50 s, on a 3.0 s plateau): the resampled grid's 50 samples inside
    the gap carry the input, interpolated between the rows either side, and leave the angle missing, with a
    warning naming the gap; a single lost sample (a step of two) is interpolated."""
    t, cols = _friction_columns()
    keep = ((t < 3.995) | (t > 4.495)) & (np.arange(t.size) != 800)
    write_columns(tmp_path / "rec.csv", t[keep], {k: v[keep] for k, v in cols.items()})
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "rec.csv", "resample": True}], name="gap.toml")
    with pytest.warns(UserWarning, match=r"1 gap\(s\) in the log .* from t = 3.99 s to 4.5 s, line 402\): the "
                                         r"inputs are interpolated linearly across them and the signals' 50 "
                                         r"resampled samples"):
        rec = load_record(load_spec(spec).experiments[0], preset("seed-harmonic"), tmp_path)
    note = rec.resample
    assert note["gaps"] == [[pytest.approx(3.99), pytest.approx(4.5)]] and note["left_out_in_gaps"] == 50
    assert note["rows"] == t.size - 51 and note["samples"] == t.size and note["step_s"] == pytest.approx(0.01)
    assert note["note"].startswith("t not uniform: resampled by holding the inputs and interpolating the signals")
    inside = (rec.t > 3.995) & (rec.t < 4.495)
    assert inside.sum() == 50 and np.all(np.isnan(rec.columns["gimbal_angle"][inside]))
    assert np.all(np.isfinite(rec.columns["gimbal_angle"][~inside]))
    assert np.all(rec.columns["gimbal_rate_cmd"][inside] == 0.03)
    assert rec.columns["gimbal_angle"][800] == pytest.approx(cols["gimbal_angle"][800], abs=1e-12)


def test_nan_value_is_refused(tmp_path, capsys):
    spec = _case(tmp_path)
    t, cols = _friction_columns()
    row = [f"{v:.12g}" for v in (t[38], cols["gimbal_rate_cmd"][38], cols["gimbal_angle"][38])]
    _edit_line(tmp_path / "rec.csv", 40, ",".join(row + ["nan"]))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "line 40: 'i_q' = 'nan'" in msg


def test_text_value_is_refused(tmp_path, capsys):
    spec = _case(tmp_path)
    _edit_line(tmp_path / "rec.csv", 7, "0.05,0.01,abc,0.2")
    msg = _run_bad(spec, tmp_path, capsys)
    assert "line 7: 'gimbal_angle' = 'abc' is not a number" in msg


def test_missing_input_column_for_the_kind(tmp_path, capsys):
    spec = _case(tmp_path, lambda t, c: (t, {k: v for k, v in c.items() if k != "gimbal_rate_cmd"}))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "no 'gimbal_rate_cmd' column; a friction record needs gimbal_rate_cmd" in msg


def test_rate_in_deg_per_s(tmp_path, capsys):
    """Slow enough that the servo could run it: the gimbal's own encoder shows the command 57.3 times too big."""
    spec = _case(tmp_path, lambda t, c: (t, {**c, "gimbal_rate_cmd": np.degrees(c["gimbal_rate_cmd"])}),
                 columns=_friction_columns(scale=0.1))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "57.3" in msg and "degrees" in msg


def test_large_rate_in_deg_per_s_is_beyond_the_no_load_rate(tmp_path, capsys):
    def fast(t, c):
        return t, {**c, "gimbal_rate_cmd": 10.0 * c["gimbal_rate_cmd"] * 57.3, "gimbal_angle": 10 * c["gimbal_angle"]}
    msg = _run_bad(_case(tmp_path, fast), tmp_path, capsys)
    assert "gimbal_rate_cmd" in msg and "no-load rate" in msg and "deg/s" in msg


def test_angle_in_encoder_counts(tmp_path, capsys):
    counts = 2**23 / (2 * math.pi)
    spec = _case(tmp_path, lambda t, c: (t, {**c, "gimbal_angle": np.floor(c["gimbal_angle"] * counts)}))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "'gimbal_angle'" in msg and "encoder counts" in msg


def test_current_in_milliampere(tmp_path, capsys):
    spec = _case(tmp_path, lambda t, c: (t, {**c, "i_q": 1000.0 * c["i_q"]}))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "i_q = 200 A" in msg and "mA" in msg


def test_record_too_short_names_the_minimum(tmp_path, capsys):
    spec = _case(tmp_path, columns=_friction_columns(duration=6.0))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "6 s long; a friction record needs at least 10 s" in msg


def test_torque_twist_record_needs_both_branches(tmp_path, capsys):
    t = np.arange(0.0, 5.0, 0.01)
    cols = {"i_q_cmd": 0.2 * t, "motor_angle": 0.01 * t, "flexspline_torque": 7.0 * t}
    spec = _case(tmp_path, kind="torque_twist", columns=(t, cols))
    msg = _run_bad(spec, tmp_path, capsys)
    assert "i_q_cmd only rises" in msg and "unloading" in msg


def test_unknown_key_in_fit(tmp_path, capsys):
    msg = _run_bad(_case(tmp_path, fit=["harmonic_drive.stifness"]), tmp_path, capsys)
    assert "unknown key 'harmonic_drive.stifness' in 'fit' (did you mean 'harmonic_drive.stiffness'?)" in msg


def test_setting_not_a_plant_key_in_fit(tmp_path, capsys):
    msg = _run_bad(_case(tmp_path, fit=["control.speed_bandwidth"]), tmp_path, capsys)
    assert "'control.speed_bandwidth' in 'fit' cannot be estimated" in msg


def test_bounds_outside_the_schema_range(tmp_path, capsys):
    msg = _run_bad(_case(tmp_path, bounds={"harmonic_drive.stiffness": [-10.0, 1e4]}), tmp_path, capsys)
    assert "[bounds] 'harmonic_drive.stiffness' = [-10, 10000]: outside the key's range; allowed a number > 0" in msg


def test_unknown_kind_and_experiment_key(tmp_path, capsys):
    write_columns(tmp_path / "rec.csv", *_friction_columns())
    spec = write_spec(tmp_path, [{"kind": "frictoin", "file": "rec.csv"}])
    assert "did you mean 'friction'" in _run_bad(spec, tmp_path, capsys)
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "rec.csv", "noize": {"i_q": 0.1}}])
    assert "unknown key 'noize' (did you mean 'noise'?)" in _run_bad(spec, tmp_path, capsys)
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "missing.csv"}])
    assert "file = 'missing.csv': no such record" in _run_bad(spec, tmp_path, capsys)


def test_interrupt_leaves_nothing(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the fit: exit 130, no output folder and no staging folder left."""
    from sgcmg import calibrate

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(calibrate, "identify_spec", interrupted)
    spec = _case(tmp_path)
    out = tmp_path / "out"
    rc = main(["identify", str(spec), "--out", str(out)])
    assert rc == 130
    assert not out.exists() and not list(tmp_path.glob(".out.*"))


def test_unknown_and_zero_columns_are_left_out(tmp_path):
    """A bench logs more than the model knows: an unknown column is left out with a warning (naming the
    nearest known name), and the other kind's command, zero throughout, is not an input."""
    t, cols = _friction_columns()
    write_columns(tmp_path / "rec.csv", t, {**cols, "temperature": np.full(t.size, 21.0), "i_q_cmd": np.zeros(t.size)})
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "rec.csv"}])
    exp = load_spec(spec).experiments[0]
    with pytest.warns(UserWarning, match="column 'temperature' is not a signal or input of the model"):
        rec = load_record(exp, preset("seed-harmonic"), tmp_path / "replay")
    assert "temperature" not in rec.columns and "i_q_cmd" not in rec.columns
    assert rec.path.name == "rec.replay.csv" and rec.path.read_text().startswith("t,gimbal_rate_cmd")



@pytest.mark.parametrize("option, value, need", [("max_evaluations", "inf", "a whole number > 0"),
                                                 ("max_evaluations", "2.5", "a whole number > 0"),
                                                 ("model_error", "inf", "a finite number >= 0"),
                                                 ("jacobian_step", "nan", "a finite number > 0"),
                                                 ("standstill", '"skip"', "one of 'auto', 'leave_out', 'fit'"),
                                                 ("standstill", "true", "one of 'auto', 'leave_out', 'fit'")])
def test_options_must_be_finite(tmp_path, capsys, option, value, need):
    spec = _case(tmp_path)
    lines = spec.read_text().splitlines()
    spec.write_text("\n".join([lines[0], "[options]", f"{option} = {value}", *lines[1:]]) + "\n")
    msg = _run_bad(spec, tmp_path, capsys)
    shown = {'"skip"': "'skip'", "true": "True"}.get(value, value)
    assert f"[options] '{option}' = {shown}: expected {need}" in msg


def test_a_resampled_record_names_the_file_line_of_an_empty_input(tmp_path, capsys):
    def gap_and_hole(t, cols):
        keep = np.ones(t.size, dtype=bool)
        keep[300:350] = False                       # half a second not logged
        cmd = cols["gimbal_rate_cmd"].copy()
        cmd[800] = np.nan                           # an empty input at t = 8.00 s
        return t[keep], {k: (cmd if k == "gimbal_rate_cmd" else v)[keep] for k, v in cols.items()}
    t, cols = gap_and_hole(*_friction_columns())
    write_columns(tmp_path / "rec.csv", t, cols)
    line = 2 + int(np.flatnonzero(np.isclose(t, 8.0))[0])   # the header is line 1
    assert (tmp_path / "rec.csv").read_text().splitlines()[line - 1].split(",")[0].startswith("8")
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "rec.csv", "resample": True}])
    msg = _run_bad(spec, tmp_path, capsys)
    assert f"rec.csv: line {line}: 'gimbal_rate_cmd' is empty" in msg


@pytest.mark.parametrize("entry, expect", [
    ('"motor.flux_lincage" = { sigma_pct = 5 }', "[consider] 'motor.flux_lincage': unknown key (did you mean "
                                                 "'motor.flux_linkage'?)"),
    ('"motor.flux_linkage" = 5', "expected { sigma_pct = P }"),
    ('"motor.flux_linkage" = { sigma = -1.0 }', "[consider] 'motor.flux_linkage' sigma = -1.0: expected a finite "
                                                "number > 0"),
    ('"bearing.coulomb_torque" = { sigma_pct = 5 }', "is also in 'fit'"),
    ('"setup.mode" = { sigma = 1.0 }', "[consider] 'setup.mode': not a number key"),
])
def test_consider_table_is_checked(tmp_path, capsys, entry, expect):
    spec = _case(tmp_path, fit=["bearing.coulomb_torque"])
    spec.write_text(spec.read_text().replace("[[experiment]]", f"[consider]\n{entry}\n[[experiment]]", 1))
    assert expect in _run_bad(spec, tmp_path, capsys)


def test_consider_sigma_in_percent_is_of_the_prior_value(tmp_path):
    spec = _case(tmp_path)
    spec.write_text(spec.read_text().replace("[[experiment]]", '[consider]\n"motor.flux_linkage" = { sigma_pct = 4 }\n'
                                             '"gimbal.rotor_spin_rate" = { sigma = 0.5 }\n[[experiment]]', 1))
    got = load_spec(spec).consider
    assert got["motor.flux_linkage"] == pytest.approx(0.04 * preset("seed-harmonic").motor.flux_linkage)
    assert got["gimbal.rotor_spin_rate"] == 0.5
