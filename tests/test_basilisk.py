"""sgcmg's servos in Basilisk, checked against Basilisk itself: its own gimbal servo module, its integrator's
conservation of momentum and energy, and sgcmg's own array run of the same manoeuvre."""

import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm

pytest.importorskip("Basilisk")

from Basilisk.architecture import messaging  # noqa: E402
from Basilisk.fswAlgorithms import vscmgGimbalRateServo  # noqa: E402
from Basilisk.simulation import spacecraft, vscmgStateEffector  # noqa: E402
from Basilisk.utilities import SimulationBaseClass  # noqa: E402

from sgcmg import cli  # noqa: E402
from sgcmg.api import simulate_array  # noqa: E402
from sgcmg.basilisk import BasiliskSetupError, SgcmgGimbalServos, effector_config  # noqa: E402
from sgcmg.basilisk.errors import BasiliskRunError  # noqa: E402
from sgcmg.basilisk.scenario import simulate_array_basilisk  # noqa: E402
from sgcmg.params import preset  # noqa: E402
from sgcmg.params.array import load_array, with_array_overrides  # noqa: E402

pytestmark = pytest.mark.basilisk

EXAMPLES = __import__("pathlib").Path(__file__).resolve().parent.parent / "examples"
NS = 1_000_000_000


def _array(**over):
    ap = load_array(EXAMPLES / "array-slew.toml")
    return with_array_overrides(ap, over) if over else ap


def _effector(ap, gammas=None, rates=None):
    geo = ap.geometry()
    eff = vscmgStateEffector.VSCMGStateEffector()
    for i, p in enumerate(ap.servos):
        eff.AddVSCMG(effector_config(p, geo.spin[i], geo.transverse[i], geo.gimbal[i],
                                     0.0 if gammas is None else gammas[i], 0.0 if rates is None else rates[i]))
    return eff


def _period(ap):
    c = ap.servos[0].control
    return round(c.current_loop_rate / c.speed_loop_rate) / c.current_loop_rate


def test_inverse_dynamics_mode_reproduces_vscmg_gimbal_rate_servo():
    """With the same states, references and gain, the module's inverse-dynamics mode gives Basilisk's
    vscmgGimbalRateServo torques: the same axes, frames, signs and inertias read from one servo set."""
    ap = _array()
    n = ap.n_units
    rng = np.random.default_rng(3)
    eff = _effector(ap)
    geo = ap.geometry()
    cfg = messaging.VSCMGArrayConfigMsgPayload()
    units = list(eff.VSCMGData)
    cfg.numVSCMG = n
    cfg.Gs0Matrix_B = [float(v) for v in geo.spin.ravel()] + [0.0] * (108 - 3 * n)
    cfg.Gt0Matrix_B = [float(v) for v in geo.transverse.ravel()] + [0.0] * (108 - 3 * n)
    cfg.GgMatrix_B = [float(v) for v in geo.gimbal.ravel()] + [0.0] * (108 - 3 * n)
    pad = [0.0] * (36 - n)
    cfg.JsList = [u.IG1 + u.IW1 for u in units] + pad
    cfg.JtList = [u.IG2 + u.IW2 for u in units] + pad
    cfg.JgList = [u.IG3 + u.IW3 for u in units] + pad
    cfg.IwsList = [u.IW1 for u in units] + pad
    cfg.Omega0List = [u.Omega for u in units] + pad
    worst = 0.0
    for _ in range(4):
        speeds = messaging.VSCMGSpeedMsgPayload()
        speeds.gimbalAngles = list(rng.uniform(-3, 3, n)) + pad
        speeds.gimbalRates = list(rng.uniform(-0.1, 0.1, n)) + pad
        speeds.wheelSpeeds = list(rng.uniform(500, 700, n)) + pad
        ref = messaging.VSCMGRefStatesMsgPayload()
        ref.gimbalRates = list(rng.uniform(-0.1, 0.1, n)) + pad
        ref.wheelAccels = list(rng.uniform(-1, 1, n)) + pad
        w = list(rng.uniform(-0.02, 0.02, 3))
        nav = messaging.NavAttMsgPayload()
        nav.omega_BN_B = w
        scs = messaging.SCStatesMsgPayload()
        scs.omega_BN_B = w
        msgs = [messaging.VSCMGSpeedMsg().write(speeds), messaging.VSCMGRefStatesMsg().write(ref),
                messaging.NavAttMsg().write(nav), messaging.SCStatesMsg().write(scs),
                messaging.VSCMGArrayConfigMsg().write(cfg)]
        sim = SimulationBaseClass.SimBaseClass()
        sim.CreateNewProcess("p").addTask(sim.CreateNewTask("t", round(_period(ap) * NS)))
        theirs = vscmgGimbalRateServo.VscmgGimbalRateServo()
        theirs.setK_gammaDot(7.5)
        theirs.speedsInMsg.subscribeTo(msgs[0])
        theirs.vscmgRefStatesInMsg.subscribeTo(msgs[1])
        theirs.attInMsg.subscribeTo(msgs[2])
        theirs.vsmcgParamsInMsg.subscribeTo(msgs[4])
        ours = SgcmgGimbalServos(ap.servos, eff, _period(ap), mode="inverse-dynamics", k_gamma=7.5)
        ours.speedsInMsg.subscribeTo(msgs[0])
        ours.vscmgRefStatesInMsg.subscribeTo(msgs[1])
        ours.scStateInMsg.subscribeTo(msgs[3])
        r_theirs, r_ours = theirs.cmdsOutMsg.recorder(), ours.cmdsOutMsg.recorder()
        for m in (theirs, ours, r_theirs, r_ours):
            sim.AddModelToTask("t", m)
        sim.InitializeSimulation()
        sim.ConfigureStopTime(round(3 * _period(ap) * NS))
        sim.ExecuteSimulation()
        a, b = np.asarray(r_theirs.gimbalTorque)[:, :n], np.asarray(r_ours.gimbalTorque)[:, :n]
        assert np.max(np.abs(a)) > 1.0  # the gyroscopic terms are there: the comparison is not of zeros
        wa, wb = np.asarray(r_theirs.wheelTorque)[:, :n], np.asarray(r_ours.wheelTorque)[:, :n]
        worst = max(worst, float(np.max(np.abs(a - b))), float(np.max(np.abs(wa - wb))))
    assert worst < 1e-9


def _free_hub(ap, w0, rates_ref, duration):
    """Hub and effector with the full servos, no external torque: returns (H_N rows, energy, module)."""
    n = ap.n_units
    step = _period(ap)
    sim = SimulationBaseClass.SimBaseClass()
    sim.CreateNewProcess("p").addTask(sim.CreateNewTask("t", round(step * NS)))
    sc = spacecraft.Spacecraft()
    sc.hub.mHub = 1000.0
    sc.hub.IHubPntBc_B = ap.inertia().tolist()
    sc.hub.omega_BN_BInit = [[v] for v in w0]
    eff = _effector(ap)
    sc.addStateEffector(eff)
    mod = SgcmgGimbalServos(ap.servos, eff, step)
    ref = messaging.VSCMGRefStatesMsgPayload()
    ref.gimbalRates = list(rates_ref) + [0.0] * (36 - n)
    ref_msg = messaging.VSCMGRefStatesMsg().write(ref)
    mod.vscmgRefStatesInMsg.subscribeTo(ref_msg)
    mod.speedsInMsg.subscribeTo(eff.speedOutMsg)
    mod.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    eff.cmdsInMsg.subscribeTo(mod.cmdsOutMsg)
    log = sc.logger(["totRotAngMomPntC_N", "totRotEnergy"])
    sim.AddModelToTask("t", mod, 30)
    sim.AddModelToTask("t", eff, 20)
    sim.AddModelToTask("t", sc, 10)
    sim.AddModelToTask("t", log, 0)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(round(duration * NS))
    sim.ExecuteSimulation()
    return np.asarray(log.totRotAngMomPntC_N), np.asarray(log.totRotEnergy).ravel(), mod


def test_full_servo_conserves_momentum_and_accounts_for_energy():
    """No external torque: the hub's and units' momentum stays constant (the drive's torques are internal);
    the rotational energy moves by the work of the gimbal and wheel torques the module reports."""
    ap = _array()
    h, e, mod = _free_hub(ap, [0.01, -0.004, 0.006], [0.02, -0.01, 0.015, -0.02], 2.0)
    assert mod.failure() is None
    n_h = sum(p.derived().angular_momentum for p in ap.servos)
    assert np.max(np.linalg.norm(h - h[0], axis=1)) / n_h < 1e-9
    work = float(np.sum(mod.memory.work_gimbal) + np.sum(mod.memory.work_wheel))
    de = e[-1] - e[0]
    assert abs(work) > 1e-3  # the gimbals did work on the bus
    assert abs(de - work) < 2e-3 * abs(work)


@pytest.mark.parametrize("servo", ["seed-harmonic", "seed-direct"])
def test_slew_agrees_with_sgcmg_run(servo):
    """A short slew in Basilisk (sgcmg servos, flight software and manoeuvre) and in sgcmg's own array run:
    body rates within 5 % of their peak (measured: about 1e-4), and Basilisk's inertial momentum constant."""
    ap = _array(**{"array.servo": servo, "manoeuvre.angle_deg": 2.0, "manoeuvre.time": 3.0,
                   "manoeuvre.duration": 8.0})
    run, extra = simulate_array_basilisk(ap)
    ref = simulate_array(ap)
    w_b, w_s = run.vector("body_rate"), ref.vector("body_rate")
    assert w_b.shape == w_s.shape
    peak = np.max(np.abs(w_s))
    assert np.max(np.abs(w_b - w_s)) < 0.05 * peak
    assert np.max(np.abs(run.unit("gimbal_rate") - ref.unit("gimbal_rate"))) < 0.05 * np.max(
        np.abs(ref.unit("gimbal_rate")))
    m = run.metrics()
    assert m["momentum"]["max_rel"] < 1e-9
    assert set(m) >= set(ref.metrics())
    assert np.all(np.isnan(run["output_torque_x_1"]))
    assert "output_torque_x_1" in extra["columns_not_provided"]


def test_setup_refusals_name_the_value():
    ap = _array()
    eff = _effector(ap)
    with pytest.raises(BasiliskSetupError, match="effector units = 4: the module has 3"):
        SgcmgGimbalServos(ap.servos[:3], eff, _period(ap)).check()
    with pytest.raises(BasiliskSetupError, match=r"task_step = 0.0007 s: not a whole number of unit 1's speed"):
        SgcmgGimbalServos(ap.servos, eff, 0.0007).check()
    units = list(eff.VSCMGData)
    units[2].IG3 = 0.5
    geo = ap.geometry()
    wrong = vscmgStateEffector.VSCMGStateEffector()
    for i, u in enumerate(units):
        wrong.AddVSCMG(u if i == 2 else effector_config(ap.servos[i], geo.spin[i], geo.transverse[i], geo.gimbal[i]))
    with pytest.raises(BasiliskSetupError, match="unit 3 IG3 = 0.5: the servo set has 0.4"):
        SgcmgGimbalServos(ap.servos, wrong, _period(ap)).check()


def test_cli_refuses_a_task_step_with_exit_2(capsys, tmp_path):
    code = cli.main(["basilisk", str(EXAMPLES / "array-slew.toml"), "--out", str(tmp_path / "o"),
                     "--duration", "0.5", "--task-step", "0.0007"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "task_step = 0.0007" in err[0]


def test_a_diverging_servo_stops_the_run_with_sgcmgs_message():
    ap = _array(**{"servo.control.current_kp": 200.0, "servo.motor.dc_bus_voltage": 1e4, "manoeuvre.duration": 1.0})
    with pytest.raises(BasiliskRunError, match=r"unit 1's servo: simulation stopped at t = .*likely cause: "
                                               r"control.current_kp = 200"):
        simulate_array_basilisk(ap)


def _pyramid_example():
    spec = importlib.util.spec_from_file_location("basilisk_pyramid", EXAMPLES / "basilisk_pyramid.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def pyramid_run():
    """examples/basilisk_pyramid.py for 20 s: Basilisk's guidance, control and steering, sgcmg servos."""
    example = _pyramid_example()
    return example, example.run_scenario(duration=20.0)


def test_pyramid_example_follows_the_linear_closed_loop(pyramid_run):
    """The 20° step through inertial3D, attTrackingError, mrpFeedback and vscmgVelocitySteering with sgcmg
    servos: the error at 20 s is the linear closed loop's, J_j·θ̈ + P·θ̇ + (K/4)·θ = 0 per body axis, within
    5 % of the initial error (measured: 0.16 %; the small-angle MRP, the 20 Hz hold and the servo's lag
    account for it), and has fallen by more than a factor 3 (wheel accelerations exactly zero)."""
    example, r = pyramid_run
    err = r["att_err"]
    assert np.isclose(np.linalg.norm(err[0]), np.radians(20.0), rtol=1e-9)
    k, p = r["gains"]["K"], r["gains"]["P"]
    t_end = r["t"][-1]
    want = np.zeros(3)
    for j, jj in enumerate(np.diag(example.HUB_INERTIA)):
        a = np.array([[0.0, 1.0], [-k / (4.0 * jj), -p / jj]])
        want[j] = (expm(a * t_end) @ np.array([err[0, j], 0.0]))[0]
    assert np.linalg.norm(err[-1] - want) < 0.05 * np.linalg.norm(err[0])
    assert np.linalg.norm(err[-1]) < np.linalg.norm(err[0]) / 3.0
    assert np.all(r["wheel_accel_ref"] == 0.0)


def test_pyramid_example_conserves_inertial_momentum(pyramid_run):
    """No external torque: the hub's totRotAngMomPntC_N stays within 1e-10 of n·h (measured 5e-15 over
    20 s) while the units exchange up to 120 N·m·s with the bus."""
    example, r = pyramid_run
    h = r["H_N"]
    assert np.max(np.linalg.norm(h - h[0], axis=1)) < 1e-10 * 4.0 * r["h"]
    j = np.diag(example.HUB_INERTIA)
    assert np.max(np.linalg.norm(r["omega"] * j, axis=1)) > 50.0   # the bus did turn: the check is not of zeros


def test_pyramid_example_gimbal_torque_comes_from_the_servos_drive(pyramid_run):
    """The gimbal torque the module hands the effector is the servo's drive torque: over the run its mean
    matches the mean flexspline torque within the bearing's Coulomb torque (u = J·δ̈ + T_fs − T_bearing; the
    mean of J·δ̈ is J·Δδ̇/T ≈ 1e-3 N·m), for means of up to 10 N·m (measured difference ≤ 0.04 N·m).  In
    ``inverse-dynamics`` mode the drive torque is zero and this fails."""
    _, r = pyramid_run
    u, drive = r["gimbal_torque"], r["drive_torque"]
    keep = ~np.any(np.isnan(drive), axis=1)
    mean_u, mean_drive = u[keep].mean(0), drive[keep].mean(0)
    assert np.max(np.abs(mean_u)) > 5.0
    coulomb = preset("seed-harmonic").bearing.coulomb_torque
    assert np.all(np.abs(mean_u - mean_drive) < coulomb)


def test_pyramid_example_runs_from_the_command_line(tmp_path):
    """`python examples/basilisk_pyramid.py --out DIR --duration 2` exits 0 and writes the figure and
    metrics.json."""
    env = dict(os.environ, PYTHONPATH=str(EXAMPLES.parent / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "bsk-pyramid"
    proc = subprocess.run([sys.executable, str(EXAMPLES / "basilisk_pyramid.py"), "--out", str(out), "--duration",
                           "2"], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (out / "basilisk_pyramid.png").stat().st_size > 10_000
    m = json.loads((out / "metrics.json").read_text())
    assert m["momentum_drift_rel"] < 1e-10
    assert "inertial angular momentum" in proc.stdout
