"""The servo as an FMI 2.0 co-simulation FMU, run in a real importer (FMPy).

The FMU steps the kernel of ``sgcmg run``: a master that feeds it the run's command
samples at the run's speed-loop samples gets the run's states.  The tolerance the
comparisons are held to is 1e-9 relative (what a user of the FMU is promised); the
path is the same kernel over the same ticks, so they agree to the bit here.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy", reason="FMPy (the dev extra) runs the FMU in these tests")
pytest.importorskip("pythonfmu", reason="pythonfmu (the fmu extra) builds the FMU")

from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

import sgcmg  # noqa: E402
from fmu_helpers import MAIN, PLANT, Session, build_presets, compare, drive  # noqa: E402
from sgcmg.cli import main  # noqa: E402
from sgcmg.fmu.variables import LEFT_OUT, parameter_variables  # noqa: E402
from sgcmg.params import SECTIONS  # noqa: E402
from sgcmg.sim.scenarios import Scenario  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RTOL = 1e-9


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """The two presets built through the command line."""
    return build_presets(tmp_path_factory.mktemp("fmus"), "--python")


# ------------------------------------------------------------------ the model description

def test_the_model_description_validates_and_names_every_variable_with_its_unit(fmus):
    for path in fmus.values():
        assert validate_fmu(str(path)) == []
        md = read_model_description(str(path), validate=True)
        var = {v.name: v for v in md.modelVariables}
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        for name in ("gimbal_rate_cmd", "base_rate_x", "base_rate_y", "base_rate_z"):
            assert var[name].causality == "input" and var[name].unit == "rad/s"
        for name in MAIN + ("output_torque_x", "output_torque_y", "output_torque_z"):
            assert var[name].causality == "output"
        assert (var["gimbal_angle"].unit, var["gimbal_rate"].unit, var["i_q"].unit,
                var["flexspline_torque"].unit, var["output_torque_z"].unit) == ("rad", "rad/s", "A", "N.m", "N.m")
        # every key of the set but those left out (with a reason), under its dotted name
        names = {v.name for v in parameter_variables()}
        for section, cls in SECTIONS.items():
            for f in cls.__dataclass_fields__.values():
                key = f"{section}.{f.name}"
                if key in LEFT_OUT or f"{section}.*" in LEFT_OUT:
                    continue
                assert key in names or f"{key}[1]" in names, key
                assert var[key if key in names else f"{key}[1]"].causality == "parameter"
                assert var[key if key in names else f"{key}[1]"].variability == "fixed"
        units = {u.name: u.baseUnit for u in md.unitDefinitions}
        n_m = units["N.m"]
        assert (n_m.kg, n_m.m, n_m.s) == (1, 2, -2)
        assert var["harmonic_drive.stiffness"].unit == "N.m/rad"
        assert var["control.speed_bandwidth"].unit == "Hz" and var["motor.resistance"].unit == "Ohm"
        assert var["gimbal.rotor_inertia[1]"].unit == "kg.m2"
        assert float(md.defaultExperiment.stepSize) == 0.0005  # the speed-loop period
    harmonic = {v.name: v for v in read_model_description(str(fmus["seed-harmonic"])).modelVariables}
    assert float(harmonic["harmonic_drive.ratio"].start) == 120.0
    assert float(harmonic["control.speed_bandwidth"].start) == 36.7
    assert harmonic["drive.kind"].start == "harmonic" and harmonic["drive.kind"].type == "String"
    assert harmonic["motor.pole_pairs"].type == "Integer" and harmonic["filters.notch"].type == "Boolean"
    direct = {v.name: v for v in read_model_description(str(fmus["seed-direct"])).modelVariables}
    assert direct["drive.kind"].start == "direct" and float(direct["control.speed_bandwidth"].start) == 46.0


# ------------------------------------------------------------------ the run, through the FMU

@pytest.mark.parametrize("preset, scenario", [("seed-harmonic", "constant"), ("seed-harmonic", "sine"),
                                              ("seed-direct", "sine")])
def test_the_fmu_in_fmpy_gives_the_run(fmus, preset, scenario):
    p = sgcmg.with_overrides(sgcmg.preset(preset), {"scenario.name": scenario})
    run = sgcmg.simulate(p, 1.0)
    rows = drive(Session(fmus[preset]), p, 1.0)
    worst = compare(rows, run, PLANT, every=round(p.control.speed_loop_rate / p.solver.save_rate))
    assert max(worst.values()) <= RTOL, worst
    assert np.max(np.abs(run["gimbal_rate"])) > 0.03  # the servo moved


@pytest.mark.parametrize("scenario", ["constant", "sine"])
def test_fmpys_own_master_gives_the_run(fmus, scenario):
    # FMPy's simulate_fmu with the command as an input table at its communication points (every 0.5 ms,
    # the speed-loop period), each value the run's sample at that tick: δ̇_cmd(tick·dt), dt = 1/20 kHz.
    p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": scenario})
    run = sgcmg.simulate(p, 1.0)
    k = np.arange(2001)
    command = Scenario.from_params(p.scenario).command(k * 10 * (1.0 / p.control.current_loop_rate))
    table = np.array(list(zip(k * 0.0005, command)), dtype=[("time", float), ("gimbal_rate_cmd", float)])
    res = simulate_fmu(str(fmus["seed-harmonic"]), stop_time=1.0, output_interval=0.0005, input=table,
                       output=list(MAIN))
    rows = np.column_stack([res[n] for n in MAIN])
    worst = compare(rows, run, MAIN, every=2)
    assert max(worst.values()) <= RTOL, worst


def test_parameters_set_before_initialisation_are_the_runs(fmus):
    changes = {"control.speed_bandwidth": 20.0, "harmonic_drive.ratio": 100.0, "bearing.coulomb_torque": 0.2,
               "bearing.friction_model": "dahl", "motor.pole_pairs": 5, "filters.notch": True,
               "gimbal.rotor_inertia[1]": 1.8, "control.speed_ki": 15.0}
    overrides = {k: v for k, v in changes.items() if "[" not in k}
    overrides["gimbal.rotor_inertia"] = (1.8, 0.5, 0.5)
    p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {**overrides, "scenario.name": "sine"})
    run = sgcmg.simulate(p, 1.0)
    rows = drive(Session(fmus["seed-harmonic"], parameters=changes), p, 1.0)
    worst = compare(rows, run, PLANT, every=2)
    assert max(worst.values()) <= RTOL, worst
    # and they change the servo: the preset's run is not this one
    plain = sgcmg.simulate(sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": "sine"}), 1.0)
    assert np.max(np.abs(plain["i_q"] - run["i_q"])) > 0.01


# ------------------------------------------------------------------ base rate, gyroscopic torque

def test_the_base_rate_gives_the_gyroscopic_torque_in_the_flexspline_and_the_output_vector(fmus):
    # Constant 2 deg/s from δ = 0, without cogging (a clean steady state); a transverse base rate ω_y
    # loads the gimbal axis with T_gw = −h·ω_t − (J_s − J_t)·ω_s·ω_t, ω_t = ω_y·cos δ, ω_s = ω_y·sin δ,
    # which the flexspline carries on top of the bearing friction once the loop has settled.
    w_y = 0.004
    base = {"motor.cogging_torque": 0.0, "scenario.name": "constant"}
    p0 = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), base)
    p1 = sgcmg.with_overrides(p0, {"scenario.base_rate": (0.0, w_y, 0.0)})
    names = ("gimbal_angle", "gimbal_rate", "flexspline_torque", "bearing_friction", "output_torque_z",
             "output_torque_x", "output_torque_y", "output_torque")
    still = drive(Session(fmus["seed-harmonic"], parameters={"motor.cogging_torque": 0.0}), p0, 1.5, names=names)
    moving = drive(Session(fmus["seed-harmonic"], parameters={"motor.cogging_torque": 0.0}), p1, 1.5,
                    base=(0.0, w_y, 0.0), names=names)
    h = p0.derived().angular_momentum
    d = p0.derived()
    late = slice(-1000, None)  # the last 0.5 s: the PI has taken the step load up (crossover 36.7 Hz)
    delta = moving[late, 0]
    shift = moving[late, 2] - still[late, 2]
    t_gw = -h * w_y * np.cos(delta) - d.js_minus_jt * (w_y * np.sin(delta)) * (w_y * np.cos(delta))
    # Averaged over the window the shift is T_gw: the bearing friction of the two runs differs by its
    # slope K_v·Δδ̇ (5e-6 N·m) and the mean inertia torque J·Δδ̇/0.5 s is smaller still, so 1e-4 of
    # h·ω_y (5.0 N·m) holds with margin (measured 1.4e-5).  Sample by sample the encoder's rate ripple
    # gives the two runs different J·δ̈ (±0.04 N·m measured): within 1.5 %.
    assert np.mean(shift) == pytest.approx(np.mean(t_gw), rel=1e-4)
    assert np.max(np.abs(shift - t_gw)) < 0.015 * h * w_y
    # in closed form: the sliding bearing (2·K_c + K_v·δ̇ for the 'sum' reading) plus T_gw, to 1e-3 of
    # h·ω_y (the Dahl state sits within 0.1 % of K_c after 1 s of sliding at σ = 3000 N·m/rad)
    b = p0.bearing
    steady = 2 * b.coulomb_torque + b.viscous_coeff * p0.scenario.rate + np.mean(t_gw)
    assert abs(np.mean(moving[late, 2]) - steady) < 1e-3 * h * w_y
    # the output torque vector: z is h·ω_t (the law, exact), the reaction to what the flexspline carries
    assert np.allclose(moving[late, 4], h * w_y * np.cos(delta), rtol=1e-12, atol=0.0)
    assert np.mean(moving[late, 4] + shift) == pytest.approx(0.0, abs=1e-4 * h * w_y)
    # its component along −y_g is the scalar output torque h·(δ̇ + ω_z)
    along = moving[:, 5] * np.sin(moving[:, 0]) - moving[:, 6] * np.cos(moving[:, 0])
    assert np.allclose(along, moving[:, 7], rtol=1e-12, atol=1e-12)
    # and the FMU with a base rate gives the run with that base rate
    run = sgcmg.simulate(p1, 1.5)
    worst = compare(moving[:, [0, 1, 2, 3, 7]], run, ("gimbal_angle", "gimbal_rate", "flexspline_torque",
                                                        "bearing_friction", "output_torque"), every=2)
    assert max(worst.values()) <= RTOL, worst


# ------------------------------------------------------------------ FMU state

def test_a_saved_fmu_state_reproduces_the_run_bit_for_bit(fmus):
    path = fmus["seed-harmonic"]
    s = Session(path)
    for k in range(400):
        s.step(0.0005, gimbal_rate_cmd=0.1 * math.sin(k / 80.0), base_rate_y=0.001)
    state = s.fmu.getFMUstate()
    blob = s.fmu.serializeFMUstate(state)
    t_saved = s.t

    def go(session):
        rows = []
        for k in range(300):
            session.step(0.0005, gimbal_rate_cmd=0.02 * k, base_rate_x=0.002)
            rows.append(session.get(PLANT + ("output_torque_x",)))
        return np.array(rows)

    first = go(s)
    s.fmu.setFMUstate(state)
    s.t = t_saved
    again = go(s)
    assert np.array_equal(first, again)
    # a serialized state restores into another instance
    other = Session(path)
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
    other.t = t_saved
    assert np.array_equal(go(other), first)


# ------------------------------------------------------------------ bad input

def _refused(session, call, words):
    with pytest.raises(FMICallException):
        call()
    assert any(status == 3 and words in message for status, message in session.log), session.messages()


def test_a_non_finite_input_is_refused_with_the_message(fmus):
    s = Session(fmus["seed-harmonic"])
    s.step(0.0005, gimbal_rate_cmd=0.03)
    _refused(s, lambda: s.step(0.0005, gimbal_rate_cmd=float("nan")), "input 'gimbal_rate_cmd' = nan: must be finite")


@pytest.mark.parametrize("size, words", [(2.5e-5, "shorter than one tick"), (7.5e-5, "1.5 ticks, not a whole number")])
def test_a_step_that_is_not_whole_ticks_is_refused_with_the_message(fmus, size, words):
    s = Session(fmus["seed-harmonic"])
    _refused(s, lambda: s.step(size), words)
    assert "whole multiple of one tick, 5e-05 s" in s.messages()


def test_a_parameter_outside_its_range_is_refused_when_initialisation_ends(fmus):
    s = Session(fmus["seed-harmonic"], parameters={"harmonic_drive.ratio": 0.0}, initialise=False)
    _refused(s, s.fmu.exitInitializationMode, "key 'harmonic_drive.ratio' = 0.0: out of range; allowed a number >= 1")
    # a set that fails a check across keys: the plant step against the electrical pole R/L
    s = Session(fmus["seed-harmonic"], parameters={"motor.inductance_q": 2e-6}, initialise=False)
    _refused(s, s.fmu.exitInitializationMode, "key 'solver.substeps' = 1: the plant step 5e-05 s is too long")


def test_other_refusals_name_what_to_do(fmus):
    s = Session(fmus["seed-harmonic"])
    _refused(s, lambda: s.set("harmonic_drive.ratio", 80.0), "parameter 'harmonic_drive.ratio' is fixed")
    s = Session(fmus["seed-harmonic"], start_time=10.0)
    s.step(0.0005)
    assert s.t == 10.0005
    s.t = 10.1
    _refused(s, lambda: s.step(0.0005), "communication point 10.1 s: the FMU is at 10.0005 s")


def _edited(path, tmp_path, name, edit):
    """A copy of the FMU at ``path`` with its resource ``name`` passed through ``edit(text) -> text``."""
    out = tmp_path / f"edited-{name}.fmu"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == f"resources/{name}":
                data = edit(data.decode("utf-8")).encode("utf-8")
            dst.writestr(item, data)
    return out


def test_an_fmu_of_another_sgcmg_version_says_so(fmus, tmp_path):
    path = fmus["seed-harmonic"]
    # a set that this version cannot load: refused when initialisation ends, with the reason
    broken = _edited(path, tmp_path, "params.toml", lambda text: text + "\n[motor_extra]\nx = 1\n")
    s = Session(broken, initialise=False)
    _refused(s, s.fmu.exitInitializationMode, "does not load into sgcmg")
    assert "unknown section or key 'motor_extra'" in s.messages()
    # variables laid out differently from this version's: refused (value references would not match)
    other = _edited(path, tmp_path, "build.json",
                    lambda text: json.dumps({**json.loads(text), "variables": ["a", "b"], "sgcmg": "0.0.1"}))
    s = Session(other, initialise=False)
    _refused(s, s.fmu.exitInitializationMode, "whose variables differ")
    # only the version differs: a warning, and the FMU runs
    older = _edited(path, tmp_path, "build.json", lambda text: json.dumps({**json.loads(text), "sgcmg": "0.0.1"}))
    s = Session(older)
    s.step(0.0005, gimbal_rate_cmd=0.03)
    assert any(status == 1 and "built with sgcmg 0.0.1" in m for status, m in s.log), s.messages()


def test_the_importer_survives_refusals_and_frees_the_instances(fmus, tmp_path):
    # In a process of its own (a crash must not take the test run with it): each refusal, then the
    # instance terminated and freed, then a clean run; the process exits normally.
    script = tmp_path / "importer.py"
    script.write_text(textwrap.dedent(f"""
        import gc, math
        from fmpy import extract, read_model_description
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import FMU2Slave
        path = {str(fmus["seed-harmonic"])!r}
        md = read_model_description(path)
        vr = {{v.name: v.valueReference for v in md.modelVariables}}
        unzipped = extract(path)

        def session(ratio=120.0):
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="SgcmgServo", instanceName="s")
            fmu.instantiate(loggingOn=False)
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.setReal([vr["harmonic_drive.ratio"]], [ratio])
            fmu.exitInitializationMode()
            return fmu

        refused = 0
        try:
            session(ratio=0.0)
        except FMICallException:
            refused += 1
        for size, cmd in ((2.5e-5, 0.0), (5e-4, math.nan)):
            fmu = session()
            fmu.setReal([vr["gimbal_rate_cmd"]], [cmd])
            try:
                fmu.doStep(0.0, size)
            except FMICallException:
                refused += 1
            fmu.terminate()
            fmu.freeInstance()
            gc.collect()
        fmu = session()
        fmu.setReal([vr["gimbal_rate_cmd"]], [0.0349])
        for k in range(200):
            fmu.doStep(k * 5e-4, 5e-4)
        rate = fmu.getReal([vr["gimbal_rate"]])[0]
        fmu.terminate()
        fmu.freeInstance()
        gc.collect()
        print("refused", refused, "rate", rate)
    """))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    words = done.stdout.split()
    assert words[:2] == ["refused", "3"]
    assert 0.01 < float(words[3]) < 0.06  # a 2 deg/s command, 0.1 s into the run


# ------------------------------------------------------------------ the command line

def test_the_command_writes_the_fmu_atomically(tmp_path, capsys):
    out = tmp_path / "x.fmu"
    assert main(["fmu", "--preset", "seed-direct", "--out", str(out)]) == 0
    assert out.is_file() and out.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.fmu"]  # no staging file left
    assert "x.fmu" in capsys.readouterr().out
    md = read_model_description(str(out), validate=True)
    assert {v.name: v.start for v in md.modelVariables}["drive.kind"] == "direct"
    # an existing file is kept unless --overwrite
    assert main(["fmu", "--preset", "seed-direct", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["fmu", "--preset", "seed-harmonic", "--out", str(out), "--overwrite",
                 "--set", "harmonic_drive.ratio=80"]) == 0
    md = read_model_description(str(out))
    assert float({v.name: v.start for v in md.modelVariables}["harmonic_drive.ratio"]) == 80.0


@pytest.mark.parametrize("args, words", [
    (["bad.toml"], "bad.toml: key 'harmonic_drive.ratio' = 0: out of range"),
    (["--preset", "seed-harmonic", "--set", "setup.mode=\"torque\""], "key 'setup.mode' = 'torque'"),
    (["--preset", "seed-harmonic", "--set", "solver.substeps=1", "--set", "motor.inductance_q=2e-6"],
     "key 'solver.substeps' = 1"),
    (["--preset", "seed-nope"], "unknown preset 'seed-nope'"),
])
def test_bad_input_to_the_command_exits_2_with_one_line(tmp_path, capsys, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text("[harmonic_drive]\nratio = 0\n", encoding="utf-8")
    assert main(["fmu", *args, "--out", "x.fmu"]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x.fmu").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_an_output_that_is_not_an_fmu_file_exits_2(tmp_path, capsys):
    assert main(["fmu", "--preset", "seed-harmonic", "--out", str(tmp_path / "x.zip")]) == 2
    assert "ends in .fmu" in capsys.readouterr().err
    assert main(["fmu", "--preset", "seed-harmonic", "--out", str(tmp_path)]) == 2
    assert "ends in .fmu" in capsys.readouterr().err


def test_without_pythonfmu_the_command_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pythonfmu", None)  # an import of it now fails
    assert main(["fmu", "--python", "--preset", "seed-harmonic", "--out", str(tmp_path / "x.fmu")]) == 1
    err = capsys.readouterr().err.strip()
    assert "pip install 'sgcmg[fmu]'" in err and len(err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
