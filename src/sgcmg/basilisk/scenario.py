"""An array file's spacecraft, units and manoeuvre run in Basilisk, with sgcmg servos on the gimbals.

Basilisk integrates the hub (``spacecraft.Spacecraft``, the bus inertia J of the file) and the units
(``vscmgStateEffector``, balanced wheels, one entry per unit built from its servo set and the file's
axes); :class:`~sgcmg.basilisk.module.SgcmgGimbalServos` drives the gimbals.  The flight software is a
Basilisk module at the file's sample rate that runs sgcmg's own attitude law and steering
(:func:`sgcmg.sim.array_kernel` flight-software sample: the PD or PID tracking law, the singularity-robust
steering inverse, the rate limit; or the gimbal table): Basilisk's VSCMG steering
(``vscmgVelocitySteering``), with its wheel mode off for units spinning at constant speed, is a plain
minimum-norm gimbal-rate inverse without either (``examples/basilisk_pyramid.py`` uses it).  The result
has the columns and the metrics of ``sgcmg run`` on the same file (:class:`~sgcmg.api.ArrayRun`); the
columns Basilisk does not provide are NaN and named in ``metrics.json`` (``basilisk.columns_not_provided``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from Basilisk.architecture import messaging, sysModel
from Basilisk.simulation import spacecraft, vscmgStateEffector
from Basilisk.utilities import RigidBodyKinematics, SimulationBaseClass

from ..api import ArrayRun
from ..models.rotation import sym_mul
from ..output import staged_output, write_json
from ..params.array import ArrayParams, with_array_overrides
from ..params.array_toml import array_to_toml
from ..sim import array_kernel
from ..sim.array_engine import array_schedule, fsw_references, pack_array, servo_stats, unit_inertias
from ..sim.array_layout import AST, GEO, column_names
from ..sim.layout import NX, STATE
from ..sim.manoeuvres import Manoeuvre
from .errors import BasiliskRunError, BasiliskSetupError
from .module import LOG_CAPACITY, SgcmgGimbalServos, effector_config

__all__ = ["ArrayFlightSoftware", "BasiliskArray", "build_array", "simulate_array_basilisk",
           "write_basilisk_run", "NOT_PROVIDED"]

#: Columns of ``sgcmg run`` that a Basilisk run does not provide (NaN in timeseries.csv): the torque each unit
#: puts on the body (the effector reports no per-unit reaction).
NOT_PROVIDED = ("output_torque_x", "output_torque_y", "output_torque_z")

_NS = 1_000_000_000


class ArrayFlightSoftware(sysModel.SysModel):
    """sgcmg's flight software sample as a Basilisk module: the array kernel's flight-software block
    (attitude law, steering, rate limit, or the gimbal table) on Basilisk's hub and gimbal states.

    ``scStateInMsg`` (attitude, body rate) and ``speedsInMsg`` (gimbal angles) in,
    ``vscmgRefStatesOutMsg`` (gimbal-rate references, rad/s) out.  It runs in a task of the file's sample
    period that starts one dynamics step late, so that it reads the hub's state at the sample instant.
    """

    def __init__(self, ap: ArrayParams, packed: dict, man: Manoeuvre, dyn_step: float):
        super().__init__()
        self.ap, self.man, self.dyn_step = ap, man, dyn_step
        self.G, self.B = packed["G"], packed["B"]
        n = ap.n_units
        self.X = np.zeros((n, NX))
        self.S = packed["S"].copy()
        self.work = np.zeros((n, array_kernel.N_WORK))
        self.a_buf = np.zeros((n, 3))
        self.rates = np.zeros(n)
        self.cmd = np.zeros(n)
        self.scStateInMsg = messaging.SCStatesMsgReader()
        self.speedsInMsg = messaging.VSCMGSpeedMsgReader()
        self.vscmgRefStatesOutMsg = messaging.VSCMGRefStatesMsg()
        self.log: list = []
        self.sample_calls = 0

    def Reset(self, CurrentSimNanos):
        """Write a zero reference (the gimbals at rest until the first sample)."""
        self.vscmgRefStatesOutMsg.write(messaging.VSCMGRefStatesMsgPayload(), CurrentSimNanos, self.moduleID)

    def UpdateState(self, CurrentSimNanos):
        """One flight-software sample at t = CurrentSimNanos − dynamics step (the hub's state there)."""
        t = CurrentSimNanos / _NS - self.dyn_step
        sc = self.scStateInMsg()
        sp = self.speedsInMsg()
        n = self.ap.n_units
        q = RigidBodyKinematics.MRP2EP(np.asarray(sc.sigma_BN, float))
        w = np.asarray(sc.omega_BN_B, float)
        G, work = self.G, self.work
        for i in range(n):
            d = sp.gimbalAngles[i] if self.sample_calls else self.ap.initial_gimbal()[i]
            self.X[i, STATE.gimbal_angle] = d
            s = math.cos(d) * G[i, GEO.s0_x:GEO.s0_z + 1] + math.sin(d) * G[i, GEO.t0_x:GEO.t0_z + 1]
            work[i, array_kernel.WORK_S0:array_kernel.WORK_S0 + 3] = s
            work[i, array_kernel.WORK_L0] = 0.0
        # The block reads the body rate as M⁻¹·(H − H_rel): the total momentum that gives Basilisk's ω.
        m, hr = array_kernel.body_stage(self.B, G, work, array_kernel.WORK_S0, array_kernel.WORK_L0, False)
        h = np.asarray(sym_mul(m, tuple(w))) + np.asarray(hr)
        self.S[AST.q0:AST.q3 + 1] = q
        self.S[AST.h_x:AST.h_z + 1] = h
        tt = np.array([t])
        ref = self.man.reference_rows(tt)[0] if self.ap.steered else np.zeros(10)
        table = self.man.gimbal_commands(tt)[0] if not self.ap.steered else np.zeros(n)
        array_kernel.flight_software(self.X, G, self.B, self.S, np.ascontiguousarray(ref),
                                      np.ascontiguousarray(table), work, self.a_buf, self.rates, self.cmd)
        out = messaging.VSCMGRefStatesMsgPayload()
        out.gimbalRates = list(self.cmd) + [0.0] * (36 - n)
        self.vscmgRefStatesOutMsg.write(out, CurrentSimNanos, self.moduleID)
        self.log.append((t, self.cmd.copy(), self.S[AST.u_x:AST.u_z + 1].copy(), float(self.S[AST.measure]),
                         float(self.S[AST.lam])))
        self.sample_calls += 1


class BasiliskArray:
    """A Basilisk simulation of an array file, built (:func:`build_array`) and ready to run."""

    def __init__(self, ap, sim, sc, effector, servos, fsw, recorders, schedule, task_step):
        self.ap, self.sim, self.sc, self.effector, self.servos, self.fsw = ap, sim, sc, effector, servos, fsw
        self.recorders, self.schedule, self.task_step = recorders, schedule, task_step
        self.servo_log = np.zeros((0, ap.n_units, 4))

    def run(self, duration: float, chunk: float = 1.0) -> float:
        """Run to ``duration`` (s) in chunks of at most ``chunk`` s (and of the servo log's capacity), collecting
        the servo signals into ``servo_log`` and stopping with sgcmg's message when a servo stops
        (:class:`~sgcmg.basilisk.errors.BasiliskRunError`); wall time, s."""
        t0 = time.perf_counter()
        self.sim.InitializeSimulation()
        chunk = min(chunk, (LOG_CAPACITY - 1) / self.ap.manoeuvre.save_rate)
        parts = []
        t = 0.0
        while t < duration - 1e-12:
            t = min(duration, t + chunk)
            self.sim.ConfigureStopTime(round(t * _NS))
            self.sim.ExecuteSimulation()
            parts.append(self.servos.drain_log())
            msg = self.servos.failure()
            if msg is not None:
                raise BasiliskRunError(f"Basilisk run stopped: {msg}")
        self.servo_log = np.concatenate(parts, axis=0)
        return time.perf_counter() - t0


def build_array(ap: ArrayParams, task_step: float | None = None, mode: str = "full",
                k_gamma: float = 0.0) -> BasiliskArray:
    """The Basilisk simulation of array file ``ap``: hub, effector, servo module (``mode``), flight software
    and recorders at the file's save rate.

    Parameters
    ----------
    ap : ArrayParams
    task_step : float, optional
        The dynamics task's step, s (default: the servos' speed period).  A whole number of speed periods.
    mode, k_gamma
        The servo module's law (:class:`~sgcmg.basilisk.module.SgcmgGimbalServos`).
    """
    if ap.ideal:
        raise BasiliskSetupError("array.servo_mode = 'ideal': the Basilisk host runs the full servos")
    man = Manoeuvre.from_params(ap)
    sched = array_schedule(ap)
    if task_step is None:
        task_step = sched["period"]
    t_check = np.arange(0.0, sched["duration"], 1.0 / ap.manoeuvre.save_rate)
    if np.any(man.disturbance(t_check) != 0.0):
        raise BasiliskSetupError("disturbance: an external torque is set; the Basilisk scenario runs without one")
    packed = pack_array(ap)
    geo = ap.geometry()
    step_ns = round(task_step * _NS)
    fsw_step = 1.0 / ap.attitude_control.sample_rate
    save_step = 1.0 / ap.manoeuvre.save_rate
    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("sgcmg")
    proc.addTask(sim.CreateNewTask("fsw", round(fsw_step * _NS), FirstStart=step_ns), 20)
    proc.addTask(sim.CreateNewTask("dynamics", step_ns), 10)
    # The effector writes its speed message before the hub's step, and the servo module its torque for the
    # step to come: recorded one step late, both belong to the saved instant.
    proc.addTask(sim.CreateNewTask("log", round(save_step * _NS), FirstStart=step_ns), 5)
    sc = spacecraft.Spacecraft()
    sc.ModelTag = "spacecraft"
    sc.hub.mHub = 1000.0
    sc.hub.IHubPntBc_B = ap.inertia().tolist()
    sc.hub.omega_BN_BInit = [[float(v)] for v in ap.spacecraft.initial_rate]
    q0 = np.asarray(ap.spacecraft.initial_attitude, float)
    sc.hub.sigma_BNInit = [[float(v)] for v in RigidBodyKinematics.EP2MRP(q0 / np.linalg.norm(q0))]
    eff = vscmgStateEffector.VSCMGStateEffector()
    eff.ModelTag = "vscmg"
    delta0 = ap.initial_gimbal()
    for i, p in enumerate(ap.servos):
        eff.AddVSCMG(effector_config(p, geo.spin[i], geo.transverse[i], geo.gimbal[i], delta0[i], 0.0))
    sc.addStateEffector(eff)
    save_every = round(save_step / task_step)
    servos = SgcmgGimbalServos(ap.servos, eff, task_step, mode=mode, k_gamma=k_gamma, log_every=save_every)
    servos.ModelTag = "sgcmgServos"
    # Reset refuses the same, but through Basilisk's scheduler a Python error arrives as SWIG's RuntimeError.
    servos.check()
    for name, value in (("attitude_control.sample_rate", fsw_step), ("manoeuvre.save_rate", save_step)):
        if abs(value / task_step - round(value / task_step)) > 1e-9:
            raise BasiliskSetupError(f"task_step = {task_step:g} s: not a whole fraction of {name}'s period "
                                     f"{value:g} s")
    fsw = ArrayFlightSoftware(ap, packed, man, task_step)
    fsw.ModelTag = "sgcmgFlightSoftware"
    fsw.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    fsw.speedsInMsg.subscribeTo(eff.speedOutMsg)
    servos.connect(fsw.vscmgRefStatesOutMsg, sc)
    sim.AddModelToTask("fsw", fsw, 10)
    # The servo module first, then the effector (which reads its torques), then the hub's integration.
    sim.AddModelToTask("dynamics", servos, 30)
    sim.AddModelToTask("dynamics", eff, 20)
    sim.AddModelToTask("dynamics", sc, 10)
    save_ns = round(save_step * _NS)
    rec = {"sc": sc.scStateOutMsg.recorder(save_ns), "totals": sc.logger(["totRotAngMomPntC_N", "totRotEnergy"],
                                                                            save_ns)}
    for r in rec.values():
        sim.AddModelToTask("dynamics", r, 0)
    rec["torque"] = servos.cmdsOutMsg.recorder()
    rec["speeds"] = eff.speedOutMsg.recorder()
    sim.AddModelToTask("log", rec["torque"], 0)
    sim.AddModelToTask("log", rec["speeds"], 0)
    return BasiliskArray(ap, sim, sc, eff, servos, fsw, rec, sched, task_step)


# The array engine's fsw_references and servo_stats are the one definition of a steered run's errors and of a
# servo's counters; this module reuses them rather than restating them.


def _unit_momenta(ap, delta, rate, w):
    """Σ H_i of the units in {b} from Basilisk's states (rotor spin, gimbal-frame and wheel inertias turning
    with ω and δ̇; the effector has no motor rotor), N·m·s, float[n, 3]."""
    geo = ap.geometry()
    h = np.zeros_like(w)
    for i, p in enumerate(ap.servos):
        u = unit_inertias(p)
        g = geo.gimbal[i]
        s = np.cos(delta[:, i])[:, None] * geo.spin[i] + np.sin(delta[:, i])[:, None] * geo.transverse[i]
        t = np.cross(g, s)
        ws, wt, wg = (w * s).sum(1), (w * t).sum(1), (w * g).sum(1)
        j_s = u["js_minus_jt"] + u["j_t"]
        h += ((u["h"] + j_s * ws)[:, None] * s + (u["j_t"] * wt)[:, None] * t
              + (u["j_g"] * (wg + rate[:, i]))[:, None] * g)
    return h


def simulate_array_basilisk(ap: ArrayParams, duration: float | None = None, task_step: float | None = None,
                            mode: str = "full", k_gamma: float = 0.0) -> tuple[ArrayRun, dict]:
    """Run array file ``ap`` in Basilisk (:func:`build_array`); the run as an :class:`~sgcmg.api.ArrayRun`
    (the columns of ``sgcmg run``) and a dict of what Basilisk adds (wall time, the servo module's cost per
    task step, the drive's work, Basilisk's rotational energy, the columns not provided)."""
    if duration is not None and duration != ap.manoeuvre.duration:
        ap = with_array_overrides(ap, {"manoeuvre.duration": float(duration)})
    b = build_array(ap, task_step, mode, k_gamma)
    sched = b.schedule
    n_rows = sched["n_periods"] // sched["save_div"]
    dur = n_rows / ap.manoeuvre.save_rate
    wall = b.run(dur)
    return _result(b, n_rows, wall)


def _result(b: BasiliskArray, n_rows: int, wall: float) -> tuple[ArrayRun, dict]:
    ap, n = b.ap, b.ap.n_units
    r_sc, r_tq, r_tot = b.recorders["sc"], b.recorders["torque"], b.recorders["totals"]
    t = r_sc.times()[:n_rows] / _NS
    w = np.asarray(r_sc.omega_BN_B)[:n_rows]
    dw = np.asarray(r_sc.omegaDot_BN_B)[:n_rows]
    sigma = np.asarray(r_sc.sigma_BN)[:n_rows]
    q = np.array([RigidBodyKinematics.MRP2EP(s) for s in sigma])
    # The gimbal states at the saved instants: the effector's states at each row (its speed message is written
    # before the hub's step, one step late), read from the hub's totals' recorder time base.
    r_sp = b.recorders["speeds"]
    delta = np.asarray(r_sp.gimbalAngles)[:n_rows, :n]
    rate = np.asarray(r_sp.gimbalRates)[:n_rows, :n]
    fsw_t = np.array([e[0] for e in b.fsw.log])
    fsw_cmd = np.array([e[1] for e in b.fsw.log])
    idx = np.clip(np.searchsorted(fsw_t, t + 1e-12, side="right") - 1, 0, len(fsw_t) - 1)
    J = ap.inertia()
    tau_array = dw @ J.T + np.cross(w, w @ J.T)
    h_units = _unit_momenta(ap, delta, rate, w)
    geo = ap.geometry()
    tau_cmd = np.zeros((n_rows, 3))
    h_rotor = np.zeros((n_rows, 3))
    for i, p in enumerate(ap.servos):
        hh = p.derived().angular_momentum
        s = np.cos(delta[:, i])[:, None] * geo.spin[i] + np.sin(delta[:, i])[:, None] * geo.transverse[i]
        tt = np.cross(geo.gimbal[i], s)
        tau_cmd -= (hh * fsw_cmd[idx, i])[:, None] * tt
        h_rotor += hh * s
    tau_cmd -= np.cross(w, h_rotor)
    names = column_names(n)
    sig = {name: np.full(n_rows, np.nan) for name in names}
    sig["t"] = t
    for j, c in enumerate("xyz"):
        sig[f"body_rate_{c}"] = w[:, j]
        sig[f"array_torque_{c}"] = tau_array[:, j]
        sig[f"array_momentum_{c}"] = h_units[:, j]
        sig[f"torque_cmd_{c}"] = tau_cmd[:, j]
        sig[f"control_torque_{c}"] = (np.array([e[2] for e in b.fsw.log])[idx, j] if ap.steered
                                      else tau_cmd[:, j])
        sig[f"disturbance_torque_{c}"] = np.zeros(n_rows)
        sig[f"momentum_inertial_{c}"] = np.asarray(r_tot.totRotAngMomPntC_N)[:n_rows, j]
    for k in range(4):
        sig[f"q_{k}"] = q[:, k]
    sig["singularity_measure"] = np.array([e[3] for e in b.fsw.log])[idx]
    sig["steering_weight"] = np.array([e[4] for e in b.fsw.log])[idx]
    servo_log = b.servo_log[:n_rows]
    for i in range(n):
        sig[f"gimbal_angle_{i + 1}"] = delta[:, i]
        sig[f"gimbal_rate_{i + 1}"] = rate[:, i]
        sig[f"gimbal_rate_cmd_{i + 1}"] = fsw_cmd[idx, i]
        sig[f"drive_torque_{i + 1}"] = servo_log[:, i, 3]
        sig[f"i_d_{i + 1}"] = servo_log[:, i, 0]
        sig[f"i_q_{i + 1}"] = servo_log[:, i, 1]
        sig[f"twist_{i + 1}"] = servo_log[:, i, 2]
    man = Manoeuvre.from_params(ap)
    if ap.steered:
        # The reference and the errors, as the array engine adds them.
        fsw_references(man, t, sig)
    C = np.asarray(b.servos.memory.C)
    stats = {"wall_time": wall, "simulated_time": float(n_rows / ap.manoeuvre.save_rate),
             "task_step": b.task_step, "units": [servo_stats(C[i], p, b.schedule) for i, p in enumerate(ap.servos)]}
    run = ArrayRun(t, sig, ap, True, f"ran {stats['simulated_time']:g} s in Basilisk", stats, [])
    mem = b.servos.memory
    extra = {"wall_time": wall, "task_step": b.task_step,
             "work_gimbal": np.array(mem.work_gimbal).tolist(), "work_wheel": np.array(mem.work_wheel).tolist(),
             "rot_energy": np.asarray(r_tot.totRotEnergy)[:n_rows].ravel(),
             "gimbal_torque": np.asarray(r_tq.gimbalTorque)[:n_rows, :n],
             "columns_not_provided": [f"{c}_{i + 1}" for i in range(n) for c in NOT_PROVIDED]}
    return run, extra


def write_basilisk_run(ap: ArrayParams, out: Path, *, overwrite: bool = False, plots: bool = True,
                       task_step: float | None = None) -> tuple[ArrayRun, dict]:
    """Run array file ``ap`` in Basilisk and write ``out/``: timeseries.csv and metrics.json with the columns
    and metric names of ``sgcmg run`` on the file (columns Basilisk does not provide NaN and listed under
    ``basilisk.columns_not_provided``), params.toml and basilisk.png (attitude error, body rate, gimbal rates,
    torques)."""
    with staged_output(out, overwrite) as stage:
        run, extra = simulate_array_basilisk(ap, task_step=task_step)
        run.to_dataframe().to_csv(stage / "timeseries.csv", index=False, float_format="%.10g")
        metrics = run.metrics()
        metrics["basilisk"] = {"task_step": extra["task_step"], "wall_time": extra["wall_time"],
                               "real_time_factor": run.stats["simulated_time"] / extra["wall_time"],
                               "columns_not_provided": extra["columns_not_provided"],
                               "work_gimbal": extra["work_gimbal"], "work_wheel": extra["work_wheel"]}
        write_json(stage / "metrics.json", metrics)
        (stage / "params.toml").write_text(array_to_toml(ap), encoding="utf-8")
        if plots:
            run.plot(stage / "basilisk.png")
    return run, metrics

