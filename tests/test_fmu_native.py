"""The native FMU (the servo in C, no Python where it runs) in the importers its users have.

What the unit promises, each checked here against sgcmg itself or against physics computed
outside the unit:

* it runs in FMPy with sgcmg, numba and pythonfmu out of reach, and in libcosim (an independent
  C++ master), and gives the run of ``sgcmg run`` (the servo is the C port that
  ``tests/test_native_conformance.py`` pins to the numba kernel);
* its reaction torque is −dH/dt − ω × H of its own momentum outputs;
* four units on a rigid body, integrated by a few lines of NumPy here, conserve the total angular
  momentum and give the body motion of the array run;
* its sources alone build it; bad calls return fmi2Error with sgcmg's message, a diverging step
  fmi2Discard with the state restored.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import venv
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy", reason="FMPy (the dev extra) runs the FMU in these tests")

from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

import sgcmg  # noqa: E402
from fmu_helpers import MAIN, PLANT, Session, build_presets, compare, drive  # noqa: E402
from sgcmg.analysis.metrics import compute_metrics  # noqa: E402
from sgcmg.cli import main  # noqa: E402
from sgcmg.fmu import build_native_fmu, cbuild  # noqa: E402
from sgcmg.fmu.variables import native_input_variables, native_output_variables, parameter_variables  # noqa: E402
from sgcmg.params.array import load_array  # noqa: E402
from sgcmg.sim.scenarios import Scenario  # noqa: E402

pytestmark = pytest.mark.skipif(cbuild.find_compiler() is None, reason="no C compiler to build the native unit")

#: Agreement with the run over the first second: the same servo in C and in numba differs by rounding only
#: (measured 1e-13 of the peak), far inside the 1e-6 a user is promised.
RTOL = 1e-9
#: The names the interface fixes for the native unit's reaction outputs.
REACTION = [f"{w}_{a}" for w in ("unit_momentum", "reaction_torque", "unit_momentum_body", "reaction_torque_body")
            for a in "xyz"]


@pytest.fixture(scope="module")
def units(tmp_path_factory):
    """The two presets built as native units through the command line."""
    return build_presets(tmp_path_factory.mktemp("units"))


def _sine(p):
    return sgcmg.with_overrides(p, {"scenario.name": "sine"})


def _commands(p, n_steps):
    """The scenario's command at the first n_steps speed samples, each at its tick's time (the run's sample)."""
    speed_div = round(p.control.current_loop_rate / p.control.speed_loop_rate)
    t = np.arange(n_steps) * speed_div * (1.0 / p.control.current_loop_rate)
    return Scenario.from_params(p.scenario).command(t)


# ------------------------------------------------------------------ what the unit is

def test_the_unit_validates_and_carries_a_binary_its_sources_and_no_python(units):
    path = units["seed-harmonic"]
    assert validate_fmu(str(path)) == []
    names = zipfile.ZipFile(path).namelist()
    assert "binaries/linux64/SgcmgServo.so" in names
    assert {"sources/buildDescription.xml", "sources/sgcmg_servo.c", "sources/fmi2_unit.c",
            "sources/sgcmg_layout.h", "sources/sgcmg_unit.c"} <= set(names)
    assert not [n for n in names if n.endswith(".py")]
    md = read_model_description(str(path), validate=True)
    assert md.coSimulation.needsExecutionTool is False
    by_name = {v.name: v for v in md.modelVariables}
    wanted = ([v.name for v in parameter_variables()] + [v.name for v in native_input_variables()]
              + [v.name for v in native_output_variables()])
    mounting = [f"mounting.{a}_axis[{i}]" for a in ("gimbal", "spin") for i in (1, 2, 3)]
    n_par = len(parameter_variables())
    assert list(by_name) == wanted[:n_par] + mounting + wanted[n_par:]
    assert set(REACTION) <= set(by_name)
    for name in REACTION:
        assert by_name[name].unit == ("N.m.s" if "momentum" in name else "N.m")
        assert by_name[name].causality == "output"
    for name in ("base_accel_x", "base_accel_y", "base_accel_z"):
        assert by_name[name].causality == "input" and by_name[name].unit == "rad/s2"
    p = sgcmg.preset("seed-harmonic")
    assert float(by_name["harmonic_drive.ratio"].start) == p.harmonic_drive.ratio
    assert by_name["drive.kind"].start == p.drive.kind


@pytest.mark.parametrize("preset, scenario, base", [
    ("seed-harmonic", "constant", (0.0, 0.0, 0.0)), ("seed-harmonic", "sine", (0.0, 0.0, 0.0)),
    ("seed-direct", "sine", (0.0, 0.0, 0.0)), ("seed-harmonic", "constant", (0.002, 0.004, 0.001))])
def test_the_unit_gives_the_run(units, preset, scenario, base):
    p = sgcmg.with_overrides(sgcmg.preset(preset), {"scenario.name": scenario, "scenario.base_rate": base})
    run = sgcmg.simulate(p, 1.0)
    start = dict(zip(("base_rate_x", "base_rate_y", "base_rate_z"), base))  # the inputs at t = 0, as the run's
    rows = drive(Session(units[preset], parameters=start), p, 1.0, base=base)
    worst = compare(rows, run, PLANT, every=round(p.control.speed_loop_rate / p.solver.save_rate))
    assert max(worst.values()) <= RTOL, worst
    assert np.max(np.abs(run["gimbal_rate"])) > 0.03  # the servo moved


def test_a_set_saving_every_tick_gives_the_same_unit(units, tmp_path):
    # solver.save_rate is a run's, not the unit's: at the tick rate a run saves ten samples a speed period,
    # and the unit (which keeps one) must step as the preset's does.
    path = tmp_path / "every-tick.fmu"
    assert main(["fmu", "--preset", "seed-harmonic", "--set", "solver.save_rate=20000", "--out", str(path)]) == 0
    p = _sine(sgcmg.preset("seed-harmonic"))
    assert drive(Session(path), p, 0.1).tolist() == drive(Session(units["seed-harmonic"]), p, 0.1).tolist()


def test_fmpy_runs_the_unit_with_sgcmg_numba_and_pythonfmu_out_of_reach(units, tmp_path):
    # A fresh interpreter in which importing sgcmg, numba, llvmlite or pythonfmu fails: FMPy's own master
    # runs the unit from its command table, and this process compares what it wrote with the run.
    p = _sine(sgcmg.preset("seed-harmonic"))
    k = np.arange(2001)
    np.save(tmp_path / "command.npy", np.column_stack([k * 0.0005, _commands(p, len(k))]))
    script = textwrap.dedent(f"""
        import importlib.abc, sys
        class Blocked(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("sgcmg", "numba", "llvmlite", "pythonfmu"):
                    raise ImportError(f"{{name}} is out of reach in this test")
        sys.meta_path.insert(0, Blocked())
        sys.path = [s for s in sys.path if "sgcmg" not in s and not s.endswith("src")]
        import numpy as np
        from fmpy import simulate_fmu
        for name in ("sgcmg", "numba", "pythonfmu"):
            try:
                __import__(name)
                raise SystemExit(name + " was importable")
            except ImportError:
                pass
        c = np.load({str(tmp_path / 'command.npy')!r})
        table = np.array(list(map(tuple, c)), dtype=[("time", float), ("gimbal_rate_cmd", float)])
        res = simulate_fmu({str(units['seed-harmonic'])!r}, stop_time=1.0, output_interval=0.0005, input=table,
                           output={list(MAIN)!r})
        np.save({str(tmp_path / 'out.npy')!r}, np.column_stack([res[n] for n in {list(MAIN)!r}]))
        print("modules:", sorted(m for m in sys.modules if m.split(".")[0] in ("sgcmg", "numba", "pythonfmu")))
    """)
    done = subprocess.run([sys.executable, "-I", "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "modules: []" in done.stdout
    worst = compare(np.load(tmp_path / "out.npy"), sgcmg.simulate(p, 1.0), MAIN, every=2)
    assert max(worst.values()) <= RTOL, worst


@pytest.mark.slow
def test_a_fresh_environment_with_fmpy_and_numpy_alone_runs_the_unit(units, tmp_path):
    # What a Simulink or Modelica user's machine has: no sgcmg, no numba.  Installs FMPy and NumPy from the
    # package index into a new virtual environment (about a minute): run with -m slow, as .ci/run does.
    env = tmp_path / "venv"
    venv.create(env, with_pip=True)
    python = env / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "fmpy", "numpy"], check=True, timeout=600)
    p = _sine(sgcmg.preset("seed-direct"))
    commands = _commands(p, 2001).tolist()
    script = textwrap.dedent(f"""
        import numpy as np
        from fmpy import simulate_fmu
        for name in ("sgcmg", "numba"):
            try:
                __import__(name)
                raise SystemExit(name + " is installed")
            except ImportError:
                pass
        k = np.arange(2001)
        table = np.array(list(zip(k * 0.0005, {commands!r})), dtype=[("time", float), ("gimbal_rate_cmd", float)])
        res = simulate_fmu({str(units['seed-direct'])!r}, stop_time=1.0, output_interval=0.0005, input=table,
                           output={list(MAIN)!r})
        np.save({str(tmp_path / 'out.npy')!r}, np.column_stack([res[n] for n in {list(MAIN)!r}]))
    """)
    done = subprocess.run([str(python), "-c", script], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    worst = compare(np.load(tmp_path / "out.npy"), sgcmg.simulate(p, 1.0), MAIN, every=2)
    assert max(worst.values()) <= RTOL, worst


def test_libcosim_runs_the_unit_and_gives_the_run(units):
    lc = pytest.importorskip("libcosimpy.CosimExecution", reason="libcosimpy (the dev extra) is libcosim's binding")
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    p = _sine(sgcmg.preset("seed-harmonic"))
    execution = lc.CosimExecution.from_step_size(step_size=500_000)  # ns: the speed-loop period
    index = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(units["seed-harmonic"]),
                                                                  instance_name="servo"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    override = CosimManipulator.create_override()
    execution.add_manipulator(manipulator=override)
    rows = [[0.0] * len(MAIN)]
    for cmd in _commands(p, 2000):
        override.slave_real_values(index, [refs["gimbal_rate_cmd"]], [float(cmd)])
        assert execution.step(), execution.status()
        rows.append(observer.last_real_values(index, [refs[n] for n in MAIN]))
    worst = compare(np.array(rows), sgcmg.simulate(p, 1.0), MAIN, every=2)
    assert max(worst.values()) <= RTOL, worst


# ------------------------------------------------------------------ the reaction on the base

def test_the_reaction_torque_is_minus_the_momentum_rate_less_omega_cross_h(units):
    # A constant base rate, the sine command: over every tick, H(t1) − H(t0) = −∫(τ + ω × H) dt, with H the
    # unit's momentum output and τ its torque output, by the trapezoid rule at the tick (error O(dt²)).
    p = _sine(sgcmg.preset("seed-harmonic"))
    w = np.array([0.002, 0.004, 0.001])
    s = Session(units["seed-harmonic"])
    dt = 1.0 / p.control.current_loop_rate
    names = [f"unit_momentum_{a}" for a in "xyz"] + [f"reaction_torque_{a}" for a in "xyz"]
    rows = [s.get(names)]
    commands = _commands(p, 800)
    for k in range(8000):
        s.step(dt, gimbal_rate_cmd=float(commands[k // 10]), base_rate_x=w[0], base_rate_y=w[1], base_rate_z=w[2])
        rows.append(s.get(names))
    rows = np.array(rows)[1:]  # from the first step on, every output carries the base rate
    h, tau = rows[:, :3], rows[:, 3:]
    rate = tau + np.cross(w, h)
    change = h[-1] - h[0]
    integral = np.sum(0.5 * (rate[1:] + rate[:-1]) * dt, axis=0)
    moved = np.sum(np.abs(rate) * dt, axis=0)
    assert np.all(np.abs(change + integral) <= 1e-4 * moved), (change, integral, moved)
    # and the gimbal and motor accelerations are in it: the spin momentum alone (the output_torque vector)
    # misses the gimbal-axis reaction L̇ by far more than that
    spin_only = np.array(s.get(["output_torque_x", "output_torque_y", "output_torque_z"]))
    assert abs(tau[-1, 2] - spin_only[2]) > 1e-3 * np.max(np.abs(tau[:, 2]))


def test_the_body_frame_outputs_are_the_unit_frame_ones_turned_by_the_mounting(units):
    g = np.array([0.0, 0.816496580927726, 0.577350269189626])
    s0 = np.array([-1.0, 0.0, 0.0])
    params = {f"mounting.gimbal_axis[{i + 1}]": g[i] for i in range(3)}
    params.update({f"mounting.spin_axis[{i + 1}]": s0[i] for i in range(3)})
    s = Session(units["seed-harmonic"], parameters=params)
    for _ in range(400):
        s.step(0.0005, gimbal_rate_cmd=0.0349, base_rate_x=0.001, base_rate_y=-0.002, base_rate_z=0.0005)
    frame = np.column_stack([s0, np.cross(g, s0), g])
    for what in ("unit_momentum", "reaction_torque"):
        unit_frame = np.array(s.get([f"{what}_{a}" for a in "xyz"]))
        body = np.array(s.get([f"{what}_body_{a}" for a in "xyz"]))
        assert np.allclose(body, frame @ unit_frame, rtol=0, atol=1e-12 * np.max(np.abs(unit_frame)))
    assert abs(np.linalg.norm(unit_frame)) > 0.1


def test_four_units_on_a_rigid_body_conserve_momentum_and_give_the_array_run(tmp_path):
    # The open-loop gimbal table (examples/array-gimbal-table.toml), 12 s: four native units built from the
    # array's own servo sets (unit 2 with its own bearing friction), mounted as the array mounts them, and a
    # rigid body integrated here from the units' reaction torques.  Each step the units take the body rate
    # in their frame and the body's last acceleration (as the array kernel feeds its servos); the body's
    # ω̇ solves (J + Σ A_i)·ω̇ = Σ (τ_i + A_i·ω̇_held) − ω × J·ω, the units' inertia A_i taken to the body side.
    examples = Path(__file__).resolve().parents[1] / "examples"
    (tmp_path / "gimbal_rates.csv").write_text((examples / "gimbal_rates.csv").read_text())
    duration, period = 12.0, 0.0005
    text = (examples / "array-gimbal-table.toml").read_text().replace("save_rate = 100.0", "save_rate = 2000.0")
    (tmp_path / "table.toml").write_text(text)
    ap = load_array(tmp_path / "table.toml")
    run = sgcmg.simulate_array(ap, duration)
    geo = ap.geometry()
    sessions = []
    for i, servo in enumerate(ap.servos):
        path = tmp_path / f"unit{i + 1}.fmu"
        build_native_fmu(servo, path)
        mounting = {f"mounting.gimbal_axis[{k + 1}]": geo.gimbal[i][k] for k in range(3)}
        mounting.update({f"mounting.spin_axis[{k + 1}]": geo.spin[i][k] for k in range(3)})
        sessions.append(Session(path, parameters=mounting))
    J = ap.inertia()
    n = round(duration / period)
    cmd = np.column_stack([run[f"gimbal_rate_cmd_{i + 1}"] for i in range(4)])
    w = np.zeros(3)
    dw = np.zeros(3)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    inertia_names = [f"unit_inertia_body_{c}" for c in ("xx", "yy", "zz", "xy", "xz", "yz")]
    out_names = [f"reaction_torque_body_{a}" for a in "xyz"] + [f"unit_momentum_body_{a}" for a in "xyz"] \
        + inertia_names
    rates, momenta = [w.copy()], []

    def total_momentum(w, w_held):
        h = J @ w
        for s in sessions:
            o = np.array(s.get(out_names))
            a = _sym(o[6:])
            h = h + o[3:6] + a @ (w - w_held)
        return h

    w_held = w.copy()
    momenta.append(_rotate(q, total_momentum(w, w_held)))
    for k in range(n):
        for i, s in enumerate(sessions):
            frame = np.array([geo.spin[i], np.cross(geo.gimbal[i], geo.spin[i]), geo.gimbal[i]])
            wi, dwi = frame @ w, frame @ dw
            s.step(period, gimbal_rate_cmd=float(cmd[k, i]), base_rate_x=wi[0], base_rate_y=wi[1],
                   base_rate_z=wi[2], base_accel_x=dwi[0], base_accel_y=dwi[1], base_accel_z=dwi[2])
        w_held = w.copy()
        torque = np.zeros(3)
        mass = J.copy()
        for s in sessions:
            o = np.array(s.get(out_names))
            a = _sym(o[6:])
            torque += o[:3] + a @ dw
            mass += a
        new_dw = np.linalg.solve(mass, torque - np.cross(w, J @ w))
        q = _step_quaternion(q, w, period)
        w = w + period * new_dw
        dw = new_dw
        rates.append(w.copy())
        momenta.append(_rotate(q, total_momentum(w, w_held)))
    rates = np.array(rates)
    momenta = np.array(momenta)
    exchanged = np.max(np.abs(np.array([run[f"array_momentum_{a}"] for a in "xyz"])))
    drift = np.max(np.linalg.norm(momenta - momenta[0], axis=1))
    assert exchanged > 1.0  # the gimbals moved momentum between the array and the bus
    assert drift <= 1e-4 * exchanged, (drift, exchanged)
    want = np.column_stack([run[f"body_rate_{a}"] for a in "xyz"])[: n + 1]
    peak = np.max(np.abs(want))
    assert peak > 1e-4
    miss = np.max(np.abs(rates[: len(want)] - want))
    print(f"momentum drift {drift:.3g} of {exchanged:.3g} N·m·s exchanged; body rates within {miss:.3g} of "
          f"their peak {peak:.3g} rad/s")
    assert miss <= 1e-3 * peak


def _sym(v):
    xx, yy, zz, xy, xz, yz = v
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def _rotate(q, v):
    """v (body) in the inertial frame, q the body's attitude (scalar first)."""
    w, x, y, z = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return r @ v


def _step_quaternion(q, w, dt):
    """q after turning at the body rate w (rad/s) for dt (s): the exact rotation for a rate held constant."""
    angle = np.linalg.norm(w) * dt
    if angle == 0.0:
        return q
    axis = w / np.linalg.norm(w)
    dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    a, b = q, dq
    return np.array([a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                     a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                     a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                     a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]])


# ------------------------------------------------------------------ saved states, sources, refusals

def test_a_saved_state_and_its_serialised_bytes_reproduce_the_steps_bit_for_bit(units):
    s = Session(units["seed-harmonic"])
    for _ in range(300):
        s.step(0.0005, gimbal_rate_cmd=0.0349)
    state = s.fmu.getFMUstate()
    data = s.fmu.serializeFMUstate(state)
    t = s.t

    def go():
        for _ in range(200):
            s.step(0.0005, gimbal_rate_cmd=0.02)
        return s.get(PLANT)

    first = go()
    s.fmu.setFMUstate(state)
    s.t = t
    assert go() == first
    s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(data))
    s.t = t
    assert go() == first


def test_the_source_fmu_alone_builds_the_same_unit(units, tmp_path):
    src = tmp_path / "source.fmu"
    assert main(["fmu", "--preset", "seed-harmonic", "--sources-only", "--out", str(src)]) == 0
    assert not [n for n in zipfile.ZipFile(src).namelist() if n.startswith("binaries/")]
    unzipped = Path(extract(str(src)))
    build = ElementTree.parse(unzipped / "sources" / "buildDescription.xml").getroot()
    files = [f.get("name") for f in build.iter("SourceFile")]
    binary = unzipped / "binaries" / "linux64" / "SgcmgServo.so"
    binary.parent.mkdir(parents=True)
    # What an importer does with the description: compile the listed files, nothing else, with the math library.
    subprocess.run([cbuild.find_compiler(), "-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off",
                    "-o", str(binary), *[str(unzipped / "sources" / f) for f in files], "-lm"], check=True)
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for f in unzipped.rglob("*"):
            if f.is_file():
                zf.write(f, f.relative_to(unzipped).as_posix())
    p = _sine(sgcmg.preset("seed-harmonic"))
    assert drive(Session(rebuilt), p, 0.2).tolist() == drive(Session(units["seed-harmonic"]), p, 0.2).tolist()


def _refused(session, call, words):
    with pytest.raises(FMICallException):
        call()
    assert words in session.messages(), session.messages()


def test_bad_calls_are_refused_with_the_message_and_leave_the_state(units):
    s = Session(units["seed-harmonic"])
    s.step(0.0005, gimbal_rate_cmd=0.0349)
    before = s.get(PLANT)
    s.set("gimbal_rate_cmd", math.nan)
    _refused(s, lambda: s.fmu.doStep(currentCommunicationPoint=s.t, communicationStepSize=0.0005),
             "input 'gimbal_rate_cmd' = nan: must be finite")
    s.set("gimbal_rate_cmd", 0.0349)
    _refused(s, lambda: s.fmu.doStep(currentCommunicationPoint=s.t, communicationStepSize=7.5e-5),
             "1.5 ticks, not a whole number")
    _refused(s, lambda: s.fmu.doStep(currentCommunicationPoint=s.t + 0.01, communicationStepSize=0.0005),
             "the unit is at")
    assert s.get(PLANT) == before
    s.step(0.0005)  # and it goes on
    fresh = Session(units["seed-harmonic"], initialise=False)
    fresh.set("harmonic_drive.ratio", float(fresh.var["harmonic_drive.ratio"].start))  # its own value: taken
    _refused(fresh, lambda: fresh.set("harmonic_drive.ratio", 80.0), "--set harmonic_drive.ratio=VALUE")
    fresh.set("mounting.spin_axis[1]", 0.5)
    _refused(fresh, fresh.fmu.exitInitializationMode, "mounting.spin_axis")


def test_a_diverging_servo_is_discarded_with_sgcmgs_message_and_the_state_restored(tmp_path):
    # A current-loop gain 2.5 times the discrete bound 2·L/T (with the bus voltage to drive it): the loop is
    # unstable: the command step at 0.1 s drives the current beyond its bound by the next speed sample.
    path = tmp_path / "wild.fmu"
    unstable = ["control.current_kp=200", "motor.dc_bus_voltage=1e4", "control.speed_bandwidth=5"]
    assert main(["fmu", "--preset", "seed-harmonic", *[a for s in unstable for a in ("--set", s)],
                 "--out", str(path)]) == 0
    s = Session(path)
    for _ in range(200):
        s.step(0.0005, gimbal_rate_cmd=0.0)
    calm = s.fmu.getFMUstate()
    s.step(0.0005, gimbal_rate_cmd=0.0349)
    before, t = s.get(PLANT), s.t
    with pytest.raises(FMICallException, match="discard"):
        s.step(0.0005, gimbal_rate_cmd=0.0349)
    assert "the servo diverged at t = 0.1005 s (a current beyond its bound)" in s.messages(), s.messages()
    assert "last finite state at t = 0.1005 s: i_d = " in s.messages()
    assert s.get(PLANT) == before
    assert s.fmu.getRealStatus(2) == pytest.approx(t, abs=1e-12)  # fmi2LastSuccessfulTime: the step's start
    # the state there already holds the current beyond its bound; a master rolls back to a saved state
    s.fmu.setFMUstate(calm)
    s.t = 0.1
    s.step(0.0005, gimbal_rate_cmd=0.0)


def test_without_a_c_compiler_the_command_exits_2_and_offers_the_source_fmu(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cbuild, "find_compiler", lambda: None)
    assert main(["fmu", "--preset", "seed-harmonic", "--out", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--sources-only" in err and len(err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
    assert main(["fmu", "--preset", "seed-harmonic", "--sources-only", "--out", str(tmp_path / "x.fmu")]) == 0


def test_fmpys_own_master_gives_the_runs_metrics_over_the_whole_sine(units):
    # 20 s of the seed sine through FMPy's simulate_fmu at the 0.5 ms speed period, as a user would run it:
    # the seed's metrics (rate-error RMS, its LF/HF split, the zero-crossing peak) of the unit's outputs at the
    # run's saved ticks are the run's within 1e-6, though stick-slip has amplified rounding for 20 s.
    for name in ("seed-harmonic", "seed-direct"):
        p = _sine(sgcmg.preset(name))
        k = np.arange(40001)
        table = np.array(list(zip(k * 0.0005, _commands(p, len(k)))),
                         dtype=[("time", float), ("gimbal_rate_cmd", float)])
        res = simulate_fmu(str(units[name]), stop_time=20.0, output_interval=0.0005, input=table,
                           output=["gimbal_rate", "output_torque"])
        run = sgcmg.simulate(p)
        n = len(run.t)

        def metrics(t, cmd, rate, torque, p=p):
            return compute_metrics(t, cmd, rate, torque, p.derived().angular_momentum, drive=p.drive.kind,
                                   scenario="sine", metrics_start=p.metrics.start,
                                   split_frequency=p.metrics.split_frequency,
                                   zero_crossing_window=p.metrics.zero_crossing_window)

        got = metrics(run.t, run["gimbal_rate_cmd"], res["gimbal_rate"][: 2 * n: 2], res["output_torque"][: 2 * n: 2])
        want = metrics(run.t, run["gimbal_rate_cmd"], run["gimbal_rate"], run["output_torque"])
        for key in ("rate_error_rms", "rate_error_lowfreq_rms", "rate_error_highfreq_rms", "zero_crossing_error_max"):
            assert got[key] == pytest.approx(want[key], rel=1e-6), (name, key)
        assert want["rate_error_rms"] > 0.0
