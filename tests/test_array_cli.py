"""Array files from the command line: what ``sgcmg run ARRAY.toml`` writes, and what bad input does.

The files are checked against the format of docs/array.md (its columns
in order, metrics, a params.toml that loads back to the run's array set), the
momentum in them is conserved, and every refused input exits 2 with one line
naming the key.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from sgcmg.cli import main
from sgcmg.params import ParameterError
from sgcmg.params.array import array_dotted_keys, array_from_document, is_array_file, load_array, with_array_overrides
from sgcmg.params.array_toml import array_to_toml, servo_file_text

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SPEC_COLUMNS = (["t", "body_rate_x", "body_rate_y", "body_rate_z", "q_0", "q_1", "q_2", "q_3"]
                + [f"{n}_{i}" for i in range(1, 5) for n in ("gimbal_angle", "gimbal_rate", "gimbal_rate_cmd",
                                                               "output_torque_x", "output_torque_y",
                                                               "output_torque_z")]
                + ["array_torque_x", "array_torque_y", "array_torque_z",
                   "array_momentum_x", "array_momentum_y", "array_momentum_z"])

SLEW = """
[array]
geometry = "pyramid"
servo = "seed-harmonic"
servo_mode = "{mode}"
initial_gimbal_deg = [30.0, -10.0, 20.0, 5.0]

[spacecraft]
initial_rate = [0.0005, 0.0, -0.0003]

[manoeuvre]
kind = "slew"
axis = [0.0, 1.0, 0.0]
angle_deg = 5.0
time = 8.0
duration = 12.0
save_rate = 100.0
"""


def _write(tmp_path: Path, text: str, name: str = "array.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _run(capsys, *args) -> tuple[int, str]:
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("mode", ["ideal", "full"])
def test_run_writes_the_spec_files_and_conserves_momentum(tmp_path, capsys, mode):
    path = _write(tmp_path, SLEW.format(mode=mode) + "\n[pointing]\nboresight = [1.0, 1.0, 0.0]\n")
    out = tmp_path / "out"
    code, err = _run(capsys, "run", path, "--out", out)
    assert code == 0, err
    ts = pd.read_csv(out / "timeseries.csv")
    assert list(ts.columns[: len(SPEC_COLUMNS)]) == SPEC_COLUMNS
    assert len(ts) == 1200 and ts["t"].iloc[-1] == pytest.approx(11.99)
    assert np.all(np.isfinite(ts[SPEC_COLUMNS].to_numpy()))
    # Momentum from the file's own columns: H_I = R(q)·(J·ω + H_a), J from params.toml.
    ap = load_array(out / "params.toml")
    J = ap.inertia()
    w = ts[["body_rate_x", "body_rate_y", "body_rate_z"]].to_numpy()
    h_b = w @ J.T + ts[["array_momentum_x", "array_momentum_y", "array_momentum_z"]].to_numpy()
    q = ts[["q_0", "q_1", "q_2", "q_3"]].to_numpy()
    c1 = np.cross(q[:, 1:], h_b)
    h_i = h_b + 2.0 * (q[:, :1] * c1 + np.cross(q[:, 1:], c1))
    n_h = sum(p.derived().angular_momentum for p in ap.servos)
    # The file holds 10 significant digits: |H| ~ 2e3 N·m·s is written to ~2e-7, 4e-11 of n·h; the run itself
    # conserves to rounding (tests/test_array_physics.py).
    assert np.max(np.linalg.norm(h_i - h_i[0], axis=1)) / n_h < 1e-9
    assert np.linalg.norm(h_i[0]) > 0.1 * n_h
    # Metrics: the pointing numbers of the slew, consistent with the series.
    m = json.loads((out / "metrics.json").read_text())
    assert m["manoeuvre"] == "slew" and m["servo_mode"] == mode and m["n_units"] == 4
    assert m["metrics_start"] == 8.0 and m["momentum"]["max_rel"] < 1e-9
    err_v = ts.loc[ts["t"] >= 8.0, ["attitude_error_x", "attitude_error_y", "attitude_error_z"]].to_numpy()
    assert m["pointing"]["ape"]["max"] == pytest.approx(np.max(np.linalg.norm(err_v, axis=1)), rel=1e-6)
    for key in ("rpe", "mpe", "pde"):
        assert key in m["pointing"]
    # The line of sight (the boresight normalised on reading): the angle between b and R(θ_e)·b, here with
    # SciPy's rotation, no larger than |θ_e|.
    b = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    rb = Rotation.from_rotvec(err_v).apply(b)
    los = np.arccos(np.clip(rb @ b, -1.0, 1.0))
    assert m["pointing"]["los"]["boresight"] == pytest.approx(b.tolist(), rel=1e-15)
    assert m["pointing"]["los"]["max"] == pytest.approx(np.max(los), rel=1e-5)
    assert m["pointing"]["los"]["max"] <= m["pointing"]["ape"]["max"]
    assert m["jitter"]["resolution"] == pytest.approx(4.0 / len(err_v) * 100.0)
    assert m["slew"]["tracking_error_max"] > 0.0 and "torque_error" in m and "singularity" in m
    # params.toml is the run's array file, resolved, and loads back to it.
    assert ap == load_array(path)
    assert (out / "array.png").stat().st_size > 10_000
    assert not list(tmp_path.glob(".out.partial-*"))


def test_gimbal_table_run_and_its_folder_runs_again(tmp_path, capsys):
    out = tmp_path / "table"
    code, err = _run(capsys, "run", EXAMPLES / "array-gimbal-table.toml", "--duration", 4, "--out", out,
                     "--no-plots")
    assert code == 0, err
    ts = pd.read_csv(out / "timeseries.csv")
    # Units 1 and 3 ramp to ±0.01 rad/s over 2 s (linear between the table's rows).
    cmd = ts[["gimbal_rate_cmd_1", "gimbal_rate_cmd_3"]].to_numpy()
    t = ts["t"].to_numpy()
    # The commands are held over each flight-software sample (20 Hz), so they trail the ramp by < 0.05 s.
    assert np.all(np.abs(cmd[:, 0] - 0.005 * np.minimum(t, 2.0)) <= 0.005 * 0.05 + 1e-12)
    assert np.allclose(cmd[:, 1], -cmd[:, 0])
    assert (out / "gimbal_table.csv").is_file()
    # The folder holds its table, and its params.toml is the example's set with the table there.
    again = load_array(out / "params.toml")
    expected = with_array_overrides(load_array(EXAMPLES / "array-gimbal-table.toml"), {"manoeuvre.duration": 4.0})
    assert again.manoeuvre == dataclasses.replace(expected.manoeuvre, table=str(out.resolve() / "gimbal_table.csv"))
    assert (again.array, again.spacecraft, again.units, again.servos) == (
        expected.array, expected.spacecraft, expected.units, expected.servos)
    assert again.servos[1].bearing.coulomb_torque == 0.35 and again.servos[0].bearing.coulomb_torque == 0.3


def test_set_and_duration_options(tmp_path, capsys):
    path = _write(tmp_path, SLEW.format(mode="ideal"))
    out = tmp_path / "set"
    code, err = _run(capsys, "run", path, "--out", out, "--duration", 2, "--no-plots", "--set",
                     "manoeuvre.angle_deg=2.0", "--set", "unit3.bearing.coulomb_torque=0.4",
                     "--set", "unit2.misalign_s_deg=0.05")
    assert code == 0, err
    ap = load_array(out / "params.toml")
    assert ap.manoeuvre.angle_deg == 2.0 and ap.manoeuvre.duration == 2.0
    assert ap.servos[2].bearing.coulomb_torque == 0.4 and ap.units[0].misalign_s_deg == 0.05
    code, err = _run(capsys, "run", path, "--out", tmp_path / "x", "--scenario", "sine")
    assert code == 2 and "--scenario: not for an array file" in err


def test_validate_and_params_read_array_files(capsys):
    code = main(["validate", str(EXAMPLES / "array-slew.toml")])
    out = capsys.readouterr()
    assert code == 0 and "valid (array of 4 units" in out.out
    code = main(["params", str(EXAMPLES / "array-slew.toml"), "--format", "toml"])
    text = capsys.readouterr().out
    assert code == 0 and "[manoeuvre]" in text and 'kind = "slew"' in text


def _bad(tmp_path, capsys, text, *, tail="") -> str:
    path = _write(tmp_path, text + tail)
    code, err = _run(capsys, "run", path, "--out", tmp_path / "bad")
    assert code == 2, err
    lines = [line for line in err.strip().splitlines() if line.startswith("sgcmg: error")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "bad").exists()
    return lines[0]


CUSTOM = """
[array]
geometry = "custom"
gimbal_axes = {g}
spin_axes = {s}
[manoeuvre]
kind = "hold"
duration = 2.0
"""


@pytest.mark.parametrize("text, key, what", [
    (CUSTOM.format(g="[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
                   s="[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.1, 0.0, 1.0]]"), "array.spin_axes", "length"),
    (CUSTOM.format(g="[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
                   s="[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0998, 0.0, 0.995]]"), "array.spin_axes",
     "not perpendicular"),
    (CUSTOM.format(g="[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]",
                   s="[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]"), "array.gimbal_axes", "parallel"),
    (CUSTOM.format(g="[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]", s="[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"),
     "array.gimbal_axes", "cannot steer three axes"),
    ("[array]\n[spacecraft]\ninertia = [[100.0, 0, 0], [0, -5.0, 0], [0, 0, 100.0]]\n", "spacecraft.inertia",
     "positive definite"),
    ("[array]\n[spacecraft]\ninertia = [[100.0, 0, 0], [0, 10.0, 0], [0, 0, 200.0]]\n", "spacecraft.inertia",
     "triangle inequality"),
    ("[array]\n[spacecraft]\ninertia = [[100.0, 1.0, 0], [0, 100.0, 0], [0, 0, 100.0]]\n", "spacecraft.inertia",
     "not symmetric"),
    ("[array]\ninitial_gimbal_deg = [-90.0, 0.0, 90.0, 180.0]\n", "array.initial_gimbal_deg",
     "singular configuration"),
    ("[array]\n[spacecraft]\ninertia = [[80000.0, 0, 0], [0, 80000.0, 0], [0, 0, 50000.0]]\n[manoeuvre]\n"
     "kind = \"slew\"\naxis = [1.0, 0.0, 0.0]\nangle_deg = 90.0\ntime = 30.0\n", "manoeuvre.time", "envelope"),
    ("[array]\n[steering]\ngimbal_rate_limit_deg_s = 60.0\n", "steering.gimbal_rate_limit_deg_s",
     "no-load speed"),
    ("[array]\nservo = \"seed-direct\"\n[manoeuvre]\nkind = \"slew\"\nangle_deg = 30.0\ntime = 20.0\n",
     "manoeuvre.time", "more than its servo can hold"),
    ("[array]\n[manoeuvre]\nkind = \"hold\"\nangle_deg = 10.0\n", "manoeuvre.angle_deg", "belongs to kind 'slew'"),
    ("[array]\ngeometri = \"pyramid\"\n", "array.geometri", "did you mean 'geometry'"),
    ("[array]\nservo = \"seed-harmonik\"\n", "array.servo", "did you mean 'seed-harmonic'"),
    ("[array]\nset = { \"bearing.coulomb = 0.3 }\n", "", "not valid TOML"),
    ("[array]\nset = { \"bearing.coulomb\" = 0.3 }\n", "bearing.coulomb", "did you mean 'bearing.coulomb_torque'"),
    ("[array]\n[attitude_control]\nsample_rate = 300.0\n", "attitude_control.sample_rate", "whole multiple"),
    ("[array]\n[[array.unit]]\nunit = 7\n", "array.unit.unit", "1 … 4"),
    ("[array]\n[spacecraft]\ninitial_attitude = [1.0, 0.1, 0.0, 0.0]\n", "spacecraft.initial_attitude",
     "unit quaternion"),
    ("[array]\n[pointing]\nboresight = [0.0, 0.0, 0.0]\n", "pointing.boresight", "zero vector"),
    ("[array]\n[pointing]\nboresight = [0.0, 1.0]\n", "pointing.boresight", "list of 3 numbers"),
])
def test_bad_input_exits_2_with_one_line_naming_the_key(tmp_path, capsys, text, key, what):
    line = _bad(tmp_path, capsys, text)
    assert key in line and what in line, line


def test_bad_gimbal_table(tmp_path, capsys):
    (tmp_path / "rates.csv").write_text("t,gimbal_rate_cmd_1,gimbal_rate_cmd_2\n0,0,0\n1,0,0\n", encoding="utf-8")
    line = _bad(tmp_path, capsys, "[array]\n[manoeuvre]\nkind = \"gimbal_table\"\ntable = \"rates.csv\"\n")
    assert "rates.csv" in line and "gimbal_rate_cmd_3" in line, line
    (tmp_path / "fast.csv").write_text("t,gimbal_rate_cmd_1,gimbal_rate_cmd_2,gimbal_rate_cmd_3,gimbal_rate_cmd_4\n"
                                       "0,0,0,0,0\n1,2.0,0,0,0\n", encoding="utf-8")
    line = _bad(tmp_path, capsys, "[array]\n[manoeuvre]\nkind = \"gimbal_table\"\ntable = \"fast.csv\"\n")
    assert "manoeuvre.table" in line and "no-load speed" in line, line


def test_the_installed_command_refuses_without_a_traceback(tmp_path):
    path = _write(tmp_path, "[array]\n[spacecraft]\ninertia = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]]\n")
    r = subprocess.run([sys.executable, "-m", "sgcmg", "run", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "spacecraft.inertia" in r.stderr


@pytest.mark.parametrize("example", sorted(p.name for p in EXAMPLES.glob("array-*.toml")
                                           if is_array_file(p)))
def test_an_exported_array_file_exports_again_byte_identical(example, tmp_path):
    # The writer resolves the servo and table references to absolute paths; written again from the file it
    # wrote, nothing but the header line (which names the file it was resolved from) may change.
    first = array_to_toml(load_array(EXAMPLES / example))
    f = tmp_path / "first.toml"
    f.write_text(first, encoding="utf-8")
    again = array_to_toml(load_array(f))
    assert again.split("\n", 1)[1] == first.split("\n", 1)[1]
    assert again.split("\n", 1)[0] != first.split("\n", 1)[0]


def test_an_array_on_a_servo_file_and_its_servo_file_export_again_byte_identical(tmp_path):
    servo = tmp_path / "servo.toml"
    servo.write_text('base = "seed-direct"\n[bearing]\ncoulomb_torque = 0.25\n', encoding="utf-8")
    ap = array_from_document({"array": {"servo": str(servo), "set": {"control.speed_bandwidth": 30.0}}})
    first_servo, first = servo_file_text(ap), array_to_toml(ap, servo_ref="servo.toml")
    out = tmp_path / "out"
    out.mkdir()
    (out / "servo.toml").write_text(first_servo, encoding="utf-8")
    (out / "array.toml").write_text(first, encoding="utf-8")
    again = load_array(out / "array.toml")
    assert [(q.bearing.coulomb_torque, q.control.speed_bandwidth) for q in again.servos] == [(0.25, 30.0)] * 4
    assert servo_file_text(again).split("\n", 1)[1] == first_servo.split("\n", 1)[1]
    assert array_to_toml(again, servo_ref="servo.toml").split("\n", 1)[1] == first.split("\n", 1)[1]


def test_overrides_and_the_writer_round_trip(tmp_path):
    servo = tmp_path / "servo.toml"
    servo.write_text('base = "seed-direct"\n[bearing]\ncoulomb_torque = 0.25\n', encoding="utf-8")
    doc = {"array": {"geometry": "roof", "servo": str(servo), "initial_gimbal_deg": [45.0, -45.0, -45.0, 45.0],
                     "set": {"control.speed_bandwidth": 30.0},
                     "unit": [{"unit": 3, "misalign_t_deg": 0.1, "set": {"motor.cogging_torque": 0.1}}]},
           "manoeuvre": {"kind": "scan", "rate": [0.0, 0.0, 0.002], "ramp_time": 5.0},
           "disturbance": {"periodic_amplitude": [0.0, 0.1, 0.0], "periodic_frequency": 0.2}}
    ap = array_from_document(doc)
    assert [p.control.speed_bandwidth for p in ap.servos] == [30.0] * 4
    assert ap.servos[2].motor.cogging_torque == 0.1 and ap.servos[0].motor.cogging_torque == 0.2
    assert ap.servos[0].bearing.coulomb_torque == 0.25
    geo = ap.geometry()
    # A misalignment turns the unit's frame: g and s0 stay orthonormal, and only unit 3 moves, by 0.1 deg.
    assert np.allclose(np.sum(geo.gimbal * geo.spin, axis=1), 0.0, atol=1e-15)
    tilt = np.degrees(np.arccos(np.clip(np.sum(geo.gimbal * geo.gimbal_nominal, axis=1), -1, 1)))
    assert tilt[2] == pytest.approx(0.1, rel=1e-6) and np.allclose(tilt[[0, 1, 3]], 0.0, atol=1e-6)
    again = array_from_document(__import__("tomllib").loads(array_to_toml(ap)))
    assert again == ap
    # The boresight is normalised on reading, and the written unit vector reads back equal.
    tilted = array_from_document({**doc, "pointing": {"boresight": [0.0, 3.0, 4.0]}})
    assert tilted.pointing.boresight == pytest.approx((0.0, 0.6, 0.8), rel=1e-15)
    assert array_from_document(__import__("tomllib").loads(array_to_toml(tilted))) == tilted
    assert ap.pointing.boresight == (0.0, 0.0, 1.0)
    ov = with_array_overrides(ap, {"servo.bearing.viscous_coeff": 0.07, "unit1.misalign_s_deg": -0.2,
                                   "disturbance.periodic_frequency": 0.5})
    assert all(p.bearing.viscous_coeff == 0.07 for p in ov.servos) and ov.units[0].unit == 1
    assert ov.disturbance.periodic_frequency == 0.5 and ov != ap
    assert "unit4.harmonic_drive.ratio" in array_dotted_keys(ap) and "manoeuvre.angle_deg" in array_dotted_keys(ap)
    for key, what in (("unit9.bearing.coulomb_torque", "unit 9 does not exist"),
                      ("manoeuvre.angle", "did you mean 'manoeuvre.angle_deg'"),
                      ("orbit.altitude", "unknown key 'orbit.altitude'")):
        with pytest.raises(ParameterError, match=what):
            with_array_overrides(ap, {key: 1.0})


def test_a_diverging_servo_exits_1_with_the_time_and_unit_and_writes_nothing(tmp_path, capsys):
    text = SLEW.format(mode="full").replace(
        'servo_mode = "full"', 'servo_mode = "full"\nset = { "control.current_kp" = 200.0, '
                               '"motor.dc_bus_voltage" = 1e4 }')
    out = tmp_path / "out"
    code, err = _run(capsys, "run", _write(tmp_path, text), "--out", out, "--no-plots", "--quiet")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("sgcmg: failed: array run stopped at t = ") and "unit 1's servo" in lines[0]
    assert "likely cause: control.current_kp = 200" in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))
