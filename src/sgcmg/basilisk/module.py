"""A Basilisk module that drives ``vscmgStateEffector``'s gimbals with sgcmg servos.

:class:`SgcmgGimbalServos` is a Basilisk ``NumbaModel``: its update is compiled by numba and called by
Basilisk's scheduler once per task step.  Per task step of Δt = k speed periods, for every unit i:

1. read the effector's gimbal angle δ, gimbal rate δ̇ and wheel speed Ω (``VSCMGSpeedMsgPayload``), the
   hub's body rate ω and acceleration ω̇ (``SCStatesMsgPayload``: the true ones, which the servo's base
   coupling is, and ω̇, which ``NavAttMsgPayload`` lacks) and the reference gimbal rate δ̇_ref
   (``VSCMGRefStatesMsgPayload``, as ``vscmgGimbalRateServo`` reads it);
2. synchronise the servo's gimbal with Basilisk's: the effector writes its speed message before the hub's
   step, so it carries the state at the start of the last step; the servo's δ, δ̇ (and a direct drive's
   motor angle and rate, the same body) move by Basilisk's minus the servo's own at that instant.  The
   motor angle, the currents, the hysteresis states and the controller stay the servo's, so the
   flexspline's twist θ_m/N − δ follows Basilisk's gimbal;
3. advance the servo k speed periods (:func:`sgcmg.sim.array_kernel.unit_period`, the servo kernel's one
   sequence) with the base input held: ω resolved in the unit's {g0} and ĝ·ω̇;
4. hand Basilisk the gimbal torque that gives its gimbal the servo's rate change over the step,
   u = J·(δ̇_servo(t + Δt) − δ̇_servo(t))/Δt + mean T_gw, which is the mean over the step of the drive's
   torque on the gimbal (flexspline less bearing friction; direct drive: motor torque less its frictions),
   since the servo's gimbal obeys J·δ̈ = u − T_gw with T_gw held over each speed period; and the wheel torque
   I_ws·(Ω̇_ref + δ̇·ω_t + ŝ·ω̇) that holds the wheel's speed (sgcmg's units spin at constant speed).

Basilisk integrates the gimbal and the hub with u held over the step.  ``docs/basilisk.md`` gives the
scheme's error and the task rate it needs.  The ``inverse-dynamics`` mode applies ``vscmgGimbalRateServo``'s
law instead, u = J_g·(−K·(δ̇ − δ̇_ref)) − (J_s − J_t)·ω_s·ω_t − I_ws·Ω·ω_t and I_ws·(Ω̇_ref + δ̇·ω_t), on the
same messages: a check of the frames, the signs, the inertias and the wiring against Basilisk's own module.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from Basilisk.architecture import messaging
from Basilisk.architecture.numbaModel import NumbaModel
from Basilisk.simulation import vscmgStateEffector

from .._jit import block, law
from ..params import Params
from ..sim.array_kernel import unit_period
from ..sim.failure import failure_message
from ..sim.layout import CTRL, NS, PARAM, SIG, STATE
from ..sim.pack import initial_controller, initial_state, pack_params
from .errors import BasiliskSetupError

__all__ = ["SgcmgGimbalServos", "MODES", "unit_inertias_bsk", "effector_config"]

#: The module's laws: the sgcmg servo, or ``vscmgGimbalRateServo``'s inverse-dynamics law.
MODES = ("full", "inverse-dynamics")

#: status[0] codes beside the servo's (sim.layout.STATUS_*): the module was called after a time other than its
#: task step.
STATUS_STEP = 9

_NS_PER_S = 1_000_000_000

#: Rows of the servo signals (i_d, i_q, twist, drive torque) the module keeps between two drains
#: (:meth:`SgcmgGimbalServos.drain_log`).
LOG_CAPACITY = 256
#: Relative tolerance of an inertia or a wheel momentum compared with the effector's.
_REL_TOL = 1e-9


def unit_inertias_bsk(p: Params) -> dict:
    """What a unit's effector entry must hold for the servo set p: wheel inertias IW1..3 (rotor, spin axis
    first), gimbal-frame inertias IG1..3, wheel speed Ω (rad/s), in Basilisk's names; and the gimbal-axis
    inertia J the servo's gimbal equation has (J_gwz, geared; J_pw + J_gwz, direct drive)."""
    g = p.gimbal
    d = p.derived()
    j = d.load_inertia if p.harmonic else d.load_inertia + p.motor.rotor_inertia
    iw = tuple(float(v) for v in g.rotor_inertia)
    ig = tuple(float(v) for v in g.gimbal_inertia)
    if not p.harmonic:
        # The direct-drive motor's rotor turns with the gimbal: Basilisk's gimbal frame carries it.
        ig = (ig[0], ig[1], ig[2] + p.motor.rotor_inertia)
    return {"IW": iw, "IG": ig, "Omega": float(g.rotor_spin_rate), "J": float(j)}


def effector_config(p: Params, gs0, gt0, gg, gamma0: float = 0.0, gamma_dot0: float = 0.0):
    """A ``VSCMGConfigMsgPayload`` for the unit of servo set p with axes gs0, gt0, gg in {B} (unit vectors,
    gt0 = gg × gs0), balanced wheel (``VSCMGModel`` 0), initial gimbal angle and rate (rad, rad/s)."""
    v = vscmgStateEffector.VSCMGConfigMsgPayload()
    inert = unit_inertias_bsk(p)
    v.rGB_B = [[0.0], [0.0], [0.0]]
    v.gsHat0_B = [[float(a)] for a in gs0]
    v.gtHat0_B = [[float(a)] for a in gt0]
    v.ggHat_B = [[float(a)] for a in gg]
    v.u_s_max = -1
    v.u_s_min = -1
    v.u_s_f = 0.0
    v.wheelLinearFrictionRatio = -1
    v.u_g_current = 0.0
    v.u_g_max = -1
    v.u_g_min = -1
    v.u_g_f = 0.0
    v.gimbalLinearFrictionRatio = -1
    v.Omega = inert["Omega"]
    v.gamma = float(gamma0)
    v.gammaDot = float(gamma_dot0)
    v.Omega_max = -1
    v.gammaDot_max = -1
    v.IW1, v.IW2, v.IW3 = inert["IW"]
    v.IG1, v.IG2, v.IG3 = inert["IG"]
    v.VSCMGModel = 0
    return v


def _col(v) -> np.ndarray:
    return np.asarray(v, float).reshape(3)


class SgcmgGimbalServos(NumbaModel):
    """sgcmg gimbal servos on a ``vscmgStateEffector`` (one servo set per unit).

    Parameters
    ----------
    servos : sequence of Params
        Unit i's servo set (a preset, a file or an identified set), in the effector's unit order.
    effector : vscmgStateEffector.VSCMGStateEffector
        The effector the module drives: its units' axes, inertias and initial states are read at Reset
        and checked against the servo sets.
    task_step : float
        The step of the task the module runs in, s: a whole number of every servo's speed periods.
    mode : {"full", "inverse-dynamics"}
        The sgcmg servo, or ``vscmgGimbalRateServo``'s law with gain ``k_gamma`` (1/s).

    log_every : int
        Log the servo signals every ``log_every`` steps (0: none); :meth:`drain_log` returns them, at most
        :data:`LOG_CAPACITY` rows between drains.

    Messages: ``vscmgRefStatesInMsg`` (gimbal-rate references), ``speedsInMsg`` (the effector's
    ``speedOutMsg``), ``scStateInMsg`` (the hub's ``scStateOutMsg``: ω and ω̇ are the true ones, which the
    servo's base coupling is) in; ``cmdsOutMsg`` (gimbal and wheel torques, N·m) out.  The drive's work on
    the gimbals and the wheels (J) is in ``memory.work_gimbal`` and ``memory.work_wheel``.
    """

    def __init__(self, servos, effector, task_step: float, mode: str = "full", k_gamma: float = 0.0,
                 log_every: int = 0):
        super().__init__()
        if mode not in MODES:
            raise BasiliskSetupError(f"mode = {mode!r}: one of {', '.join(MODES)}")
        self.servos = tuple(servos)
        self.effector = effector
        self.task_step = float(task_step)
        self.mode = mode
        self.vscmgRefStatesInMsg = messaging.VSCMGRefStatesMsgReader()
        self.speedsInMsg = messaging.VSCMGSpeedMsgReader()
        self.scStateInMsg = messaging.SCStatesMsgReader()
        self.cmdsOutMsg = messaging.VSCMGArrayTorqueMsg()
        n = len(self.servos)
        P = np.stack([pack_params(p) for p in self.servos]) if n else np.zeros((0, len(PARAM)))
        m = self.memory
        m.P = np.ascontiguousarray(P)
        m.X = np.zeros((n, len(STATE)))
        m.C = np.zeros((n, len(CTRL)))
        m.sig = np.zeros((n, NS))
        m.axes = np.zeros((n, 9))
        m.inert = np.zeros((n, 4))
        m.periods = np.ones(n, dtype=np.int64)
        m.torque = np.zeros(n)
        m.wheel_torque = np.zeros(n)
        m.held = np.zeros((n, 2))
        m.work_gimbal = np.zeros(n)
        m.work_wheel = np.zeros(n)
        m.status = np.zeros(3, dtype=np.int64)
        m.stop_unit = np.int64(-1)
        m.inverse = np.int64(1 if mode == "inverse-dynamics" else 0)
        m.k_gamma = float(k_gamma)
        m.step_ns = np.int64(0)
        m.last_ns = np.int64(-1)
        m.dt = 0.0
        # A fixed capacity: the memory's layout is part of what Basilisk files the compiled update under.
        m.log = np.zeros((LOG_CAPACITY, n, 4))
        m.log_row = np.int64(0)
        m.log_every = np.int64(max(int(log_every), 0))
        m.steps = np.int64(0)
        # Basilisk files the compiled update under the update's own code and the memory's layout, not under the
        # code it calls: a field named after the servo kernel's sources gives an edited kernel a fresh compile.
        setattr(m, f"kernel_{_kernel_fingerprint()}", np.int64(0))

    def connect(self, references_msg, hub) -> None:
        """Wire the module between Basilisk's messages: the gimbal-rate references (a ``VSCMGRefStatesMsg``
        output, e.g. a steering module's ``vscmgRefStatesOutMsg``), the effector's ``speedOutMsg`` and the
        hub's ``scStateOutMsg`` in; the torques out to the effector's ``cmdsInMsg``."""
        self.vscmgRefStatesInMsg.subscribeTo(references_msg)
        self.speedsInMsg.subscribeTo(self.effector.speedOutMsg)
        self.scStateInMsg.subscribeTo(hub.scStateOutMsg)
        self.effector.cmdsInMsg.subscribeTo(self.cmdsOutMsg)

    # ----- checks ---------------------------------------------------------------------------------------------

    def step_nanos(self) -> int:
        """The task step in ns, refused unless it is a whole number of every servo's speed periods."""
        step_ns = round(self.task_step * _NS_PER_S)
        if step_ns <= 0 or abs(step_ns - self.task_step * _NS_PER_S) > 1e-3:
            raise BasiliskSetupError(f"task_step = {self.task_step!r} s: not a positive whole number of ns")
        for i, p in enumerate(self.servos):
            c = p.control
            speed_div = round(c.current_loop_rate / c.speed_loop_rate)
            ratio = self.task_step * c.current_loop_rate / speed_div
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise BasiliskSetupError(
                    f"task_step = {self.task_step:g} s: not a whole number of unit {i + 1}'s speed periods "
                    f"({speed_div / c.current_loop_rate:g} s, {speed_div} servo ticks of "
                    f"{1.0 / c.current_loop_rate:g} s)")
        return step_ns

    def check(self) -> list:
        """Refuse an effector that does not fit the servo sets (unit count, wheel and gimbal inertias, wheel
        momentum) or a task step that is not a whole number of speed periods; the effector's units
        (``VSCMGConfigMsgPayload``) when they fit."""
        units = list(self.effector.VSCMGData)
        if len(units) != len(self.servos):
            raise BasiliskSetupError(f"effector units = {len(units)}: the module has {len(self.servos)} servo "
                                     f"sets, one per unit")
        for i, (v, p) in enumerate(zip(units, self.servos)):
            want = unit_inertias_bsk(p)
            have = {"IW1": v.IW1, "IW2": v.IW2, "IW3": v.IW3, "IG1": v.IG1, "IG2": v.IG2, "IG3": v.IG3}
            for k, name in enumerate(("IW1", "IW2", "IW3")):
                _same(i, name, have[name], want["IW"][k])
            for k, name in enumerate(("IG1", "IG2", "IG3")):
                _same(i, name, have[name], want["IG"][k])
            _same(i, "Omega", v.Omega, want["Omega"])
            if v.VSCMGModel != 0:
                raise BasiliskSetupError(f"unit {i + 1} VSCMGModel = {v.VSCMGModel}: the servo module drives "
                                         "balanced wheels (0) only")
        self.step_nanos()
        return units

    # ----- Basilisk -------------------------------------------------------------------------------------------

    def Reset(self, CurrentSimNanos=0):
        """Check the setup (:meth:`check`), then start every servo at the effector's initial gimbal angle and
        rate, at rest inside (currents zero, no twist), and compile the update."""
        units = self.check()
        n = len(self.servos)
        X = np.zeros((n, len(STATE)))
        C = np.zeros((n, len(CTRL)))
        axes = np.zeros((n, 9))
        inert = np.zeros((n, 4))
        periods = np.zeros(n, dtype=np.int64)
        for i, (v, p) in enumerate(zip(units, self.servos)):
            d = p.derived()
            x = initial_state(p)
            x[STATE.gimbal_angle] = v.gamma
            x[STATE.gimbal_rate] = v.gammaDot
            x[STATE.motor_angle] = d.ratio * v.gamma
            x[STATE.motor_speed] = d.ratio * v.gammaDot
            X[i] = x
            C[i] = initial_controller(p, x)
            axes[i] = np.concatenate([_col(v.gsHat0_B), _col(v.gtHat0_B), _col(v.ggHat_B)])
            inert[i] = (v.IG1 + v.IW1 - v.IG2 - v.IW2, v.IG3 + v.IW3, v.IW1, unit_inertias_bsk(p)["J"])
            c = p.control
            periods[i] = round(self.task_step * c.speed_loop_rate)
        m = self.memory
        m.X, m.C, m.axes, m.inert, m.periods = X, C, axes, inert, periods
        m.sig = np.zeros((n, NS))
        m.status = np.zeros(3, dtype=np.int64)
        m.stop_unit = np.int64(-1)
        m.step_ns = np.int64(self.step_nanos())
        m.last_ns = np.int64(-1)
        m.dt = self.task_step
        m.held = np.array([[v.gamma, v.gammaDot] for v in units], float).reshape(n, 2)
        m.steps = np.int64(0)
        m.log = np.zeros_like(np.asarray(m.log))
        m.log_row = np.int64(0)
        for name in ("torque", "wheel_torque", "work_gimbal", "work_wheel"):
            setattr(m, name, np.zeros(n))
        super().Reset(CurrentSimNanos)

    def drain_log(self) -> np.ndarray:
        """The servo signals logged since the last drain, float[rows, n, 4]: i_d, i_q (A), twist (rad) and the
        drive's torque on the gimbal (N·m) at the start of every ``log_every``-th step; the log is emptied."""
        m = self.memory
        rows = np.array(m.log[:int(m.log_row)])
        m.log_row = np.int64(0)
        return rows

    def stopped(self) -> bool:
        """True once a servo has stopped (the module then hands Basilisk zero torques)."""
        return int(self.memory.status[0]) != 0

    def failure(self) -> str | None:
        """sgcmg's message for a stop (:func:`sgcmg.sim.failure.failure_message`), or None."""
        m = self.memory
        code, tick, state_tick = (int(v) for v in m.status)
        if code == 0:
            return None
        i = int(m.stop_unit)
        if code == STATUS_STEP:
            return (f"the module was called {tick} ns after its last step: task_step = {self.task_step:g} s is not "
                    "the step of the task it runs in")
        p = self.servos[i]
        return f"unit {i + 1}'s servo: " + failure_message(p, code, tick, state_tick, np.array(m.X[i]),
                                                           1.0 / p.control.current_loop_rate)

    @staticmethod
    def UpdateStateImpl(vscmgRefStatesInMsgPayload, speedsInMsgPayload, scStateInMsgPayload, cmdsOutMsgPayload,
                        CurrentSimNanos, memory):
        """One task step of every unit (the module docstring's sequence)."""
        _update(memory.P, memory.X, memory.C, memory.sig, memory.axes, memory.inert, memory.periods,
                memory.torque, memory.wheel_torque, memory.held, memory.work_gimbal, memory.work_wheel,
                memory.status, memory.log, memory, vscmgRefStatesInMsgPayload.gimbalRates,
                vscmgRefStatesInMsgPayload.wheelAccels, speedsInMsgPayload.gimbalAngles,
                speedsInMsgPayload.gimbalRates, speedsInMsgPayload.wheelSpeeds, scStateInMsgPayload.omega_BN_B,
                scStateInMsgPayload.omegaDot_BN_B, cmdsOutMsgPayload.gimbalTorque, cmdsOutMsgPayload.wheelTorque,
                np.int64(CurrentSimNanos))


def _kernel_fingerprint() -> str:
    """16 hex digits of the sources the compiled update is built from (this file, ``sim/``, ``models/``,
    ``control/``, ``_jit.py``)."""
    root = Path(__file__).resolve().parent.parent
    files = [Path(__file__).resolve(), root / "_jit.py"]
    for sub in ("sim", "models", "control"):
        files += sorted((root / sub).rglob("*.py"))
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def _same(i: int, name: str, have: float, want: float) -> None:
    if not math.isclose(have, want, rel_tol=_REL_TOL, abs_tol=1e-300):
        raise BasiliskSetupError(f"unit {i + 1} {name} = {have:.12g}: the servo set has {want:.12g}")


@law
def _dot3(a, j, w):
    """a[j:j+3]·w."""
    return a[j] * w[0] + a[j + 1] * w[1] + a[j + 2] * w[2]


@law
def _hand_nothing(torque, wheel_torque, out_gimbal, out_wheel):
    """Zero gimbal and wheel torques, in the module's buffers and its output message."""
    for i in range(torque.shape[0]):
        torque[i] = 0.0
        wheel_torque[i] = 0.0
        out_gimbal[i] = 0.0
        out_wheel[i] = 0.0


@block
def _update(P, X, C, sig, axes, inert, periods, torque, wheel_torque, held, work_gimbal, work_wheel, status, log,
            memory,
            ref_rates, ref_accels, gammas, rates, speeds, w, dw, out_gimbal, out_wheel, now):
    """One task step of every unit; see the module docstring.  ``held[i]`` is the servo's (δ, δ̇) at the start
    of the last step, the instant whose effector state the speed message carries now."""
    n = P.shape[0]
    dt = memory.dt
    first = memory.last_ns < 0
    if not first and now - memory.last_ns != memory.step_ns and status[0] == 0:
        status[0] = STATUS_STEP
        status[1] = now - memory.last_ns
        memory.stop_unit = -1
    memory.last_ns = now
    if (first and memory.inverse == 0) or status[0] != 0:
        # At Basilisk's first call the hub does not move: the servo starts with the first step it integrates.
        _hand_nothing(torque, wheel_torque, out_gimbal, out_wheel)
        return
    row = -1
    if memory.log_every > 0 and memory.steps % memory.log_every == 0 and memory.log_row < log.shape[0]:
        row = memory.log_row
        memory.log_row += 1
    memory.steps += 1
    for i in range(n):
        d0, r0 = X[i, STATE.gimbal_angle], X[i, STATE.gimbal_rate]
        if memory.inverse == 0:
            # Basilisk's gimbal minus the servo's, at the instant the speed message carries; the servo's gimbal
            # (and a direct drive's motor, the same body) moves by that difference now.
            e_d, e_r = gammas[i] - held[i, 0], rates[i] - held[i, 1]
            d0 += e_d
            r0 += e_r
            X[i, STATE.gimbal_angle], X[i, STATE.gimbal_rate] = d0, r0
            if P[i, PARAM.direct] != 0.0:
                X[i, STATE.motor_angle] += e_d
                X[i, STATE.motor_speed] += e_r
        held[i, 0], held[i, 1] = d0, r0
        cs, sn = math.cos(d0), math.sin(d0)
        w_x, w_y, w_z = _dot3(axes[i], 0, w), _dot3(axes[i], 3, w), _dot3(axes[i], 6, w)
        w_s = cs * w_x + sn * w_y
        w_t = -sn * w_x + cs * w_y
        dw_s = cs * _dot3(axes[i], 0, dw) + sn * _dot3(axes[i], 3, dw)
        js_minus_jt, j_g, i_ws, j_l = inert[i, 0], inert[i, 1], inert[i, 2], inert[i, 3]
        if memory.inverse != 0:
            # vscmgGimbalRateServo's law on the message's states, as that module computes it.
            cs, sn = math.cos(gammas[i]), math.sin(gammas[i])
            w_s = cs * w_x + sn * w_y
            w_t = -sn * w_x + cs * w_y
            torque[i] = (j_g * (-memory.k_gamma * (rates[i] - ref_rates[i])) - js_minus_jt * w_s * w_t
                         - i_ws * speeds[i] * w_t)
            wheel_torque[i] = i_ws * (ref_accels[i] + rates[i] * w_t)
        else:
            dw_z = _dot3(axes[i], 6, dw)
            t_gw = 0.0
            k = periods[i]
            for period in range(k):
                if not unit_period(P, X, C, i, ref_rates[i], w_x, w_y, w_z, dw_z, row >= 0 and period == 0, sig,
                                   status):
                    memory.stop_unit = i
                    break
                t_gw += C[i, CTRL.t_gw]
            if status[0] != 0:
                _hand_nothing(torque, wheel_torque, out_gimbal, out_wheel)
                return
            if row >= 0:
                log[row, i, 0], log[row, i, 1], log[row, i, 2] = sig[i, SIG.i_d], sig[i, SIG.i_q], sig[i, SIG.twist]
                # The drive's torque on the gimbal, as an array run saves it: the flexspline's, or the motor's.
                log[row, i, 3] = sig[i, SIG.torque_em] if P[i, PARAM.direct] != 0.0 else sig[i, SIG.flexspline_torque]
            r1 = X[i, STATE.gimbal_rate]
            torque[i] = j_l * (r1 - r0) / dt + t_gw / k
            wheel_torque[i] = i_ws * (ref_accels[i] + r0 * w_t + dw_s)
            work_gimbal[i] += torque[i] * 0.5 * (r0 + r1) * dt
            work_wheel[i] += wheel_torque[i] * speeds[i] * dt
        out_gimbal[i] = torque[i]
        out_wheel[i] = wheel_torque[i]
