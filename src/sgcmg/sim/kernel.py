"""The servo period and a run's tick loop: controllers on an integer tick clock, the plant integrated between ticks.

:func:`servo_period` is the one definition of the servo's sequence over one speed
sample; every host calls it (:func:`run_case` here for a run, a batch and the
co-simulation stepper; :func:`sgcmg.sim.array_kernel.unit_period` for a unit of an
array).  One tick is one current-loop period.  Per tick, in the order of the block
diagram:

1. every ``speed_div`` ticks, the speed loop (:func:`sgcmg.sim.controllers.speed_loop`):
   quantised encoder angle → backward-difference rate → first-order low-pass →
   (with the dual feedback, the outer gimbal-rate integrator added to the reference) →
   PI (anti-windup by conditional integration) → optional motor-side
   disturbance observer → optional notch (its centre optionally scheduled on
   the observer's load-torque estimate) → optional injected test current →
   optional model-based feedforward → current limit → ``i_q*``; the input and
   the base-coupling torque are sampled here and held;
2. the current loop: PI on i_d (reference 0) and i_q with ω_e decoupling,
   SVPWM voltage limit |u| ≤ V_lim by scaling, conditional integration when
   limited;
3. the plant: ``substeps`` steps of RK4 (4th order) or Heun (2nd order) over
   the tick with u_d, u_q held (zero-order hold), so no step straddles a
   controller update;
4. every ``save_div`` ticks the state at the tick start is written out.

The tick loop allocates nothing and draws no random numbers: outputs and
inputs come in arrays the caller allocates (the inputs pre-computed, one
chunk of ticks per call, so long runs stream and a co-simulation master can
step it).  The one allocation, in :func:`run_cases`, is the two empty
stand-ins for a case without base motion or injection, once per call.
"""

import math

import numba
import numpy as np
from numba.np.unsafe.ndarray import to_fixed_tuple

from .._jit import batch_kernel, block, inline, inlined_block
from ..models.gimbal import base_coupling_torque, output_torque
from .controllers import current_loop, speed_loop
from .integrators import advance_tick
from .layout import CTRL, NP, SIG, STATUS_BOUND, STATUS_NONFINITE, Packed
from .plant import cogging_reference, load_state, load_torques, motor_torque, state_is_finite, store_state

__all__ = ["packed", "hold_inputs", "servo_period", "run_case", "run_cases", "save_sample", "ANCHOR_SPEED_SAMPLES"]

#: Speed samples between fresh sines of the cogging reference (the series carries it in between:
#: 1000 steps at the preset rates; over 4000 steps it stays within 1e-12 of the full sine, see
#: tests/test_physics.py).
ANCHOR_SPEED_SAMPLES = 100


if numba.config.DISABLE_JIT:
    def packed(p):
        return Packed(*p)
else:
    @inline
    def packed(p):
        """The packed parameter row float[NP] as a :class:`~sgcmg.sim.layout.Packed` tuple: a value the
        compiler keeps out of reach of the stores to the controller state (no aliasing)."""
        return Packed(*to_fixed_tuple(p, NP))


@block
def save_sample(o, x, c, q, t, ref):
    """Write the signals of state x at time t (s) into the row o; ref: the cogging reference at x."""
    t_fs, t_fh, t_fp, t_fg = load_torques(x, q)
    o[SIG.t] = t
    o[SIG.gimbal_rate_cmd] = c[CTRL.cmd]
    o[SIG.gimbal_rate] = x.gimbal_rate
    o[SIG.gimbal_angle] = x.gimbal_angle
    o[SIG.motor_speed] = x.motor_speed
    o[SIG.motor_angle] = x.motor_angle
    o[SIG.i_d] = x.i_d
    o[SIG.i_q] = x.i_q
    o[SIG.u_d] = c[CTRL.u_d]
    o[SIG.u_q] = c[CTRL.u_q]
    o[SIG.torque_em] = motor_torque(x, q, ref)
    o[SIG.flexspline_torque] = t_fs
    o[SIG.twist] = x.motor_angle * q.inv_ratio - x.gimbal_angle if q.direct == 0.0 else 0.0
    o[SIG.bearing_friction] = t_fg
    o[SIG.mesh_friction] = t_fh
    o[SIG.dahl_torque] = x.dahl_torque
    o[SIG.output_torque] = output_torque(q.h, x.gimbal_rate, c[CTRL.w_z])
    o[SIG.iq_ref] = c[CTRL.iq_ref]
    o[SIG.rate_estimate] = c[CTRL.rate_est] * q.inv_ratio
    o[SIG.motor_friction] = t_fp
    o[SIG.base_torque] = c[CTRL.t_gw]
    o[SIG.disturbance_estimate] = c[CTRL.dob_est]
    o[SIG.load_torque_estimate] = c[CTRL.load_est]
    o[SIG.notch_frequency] = c[CTRL.notch_f0]
    o[SIG.cogging_estimate] = math.hypot(c[CTRL.cog_a_s], c[CTRL.cog_a_c])
    o[SIG.hysteresis_torque] = x.hysteresis_torque


@inline
def hold_inputs(c, x, q, cmd, coupled, w_x, w_y, w_z, dw_z):
    """Take the inputs a speed sample holds over its period into c: the command and, when ``coupled``,
    the base-coupling torque T_gw (N·m, :func:`sgcmg.models.gimbal.base_coupling_torque` at the gimbal
    angle of x) and the base rate ω_z about the gimbal axis (rad/s)."""
    c[CTRL.cmd] = cmd
    if coupled:
        c[CTRL.t_gw] = q.coupling * base_coupling_torque(x.gimbal_angle, w_x, w_y, dw_z, q.j_g, q.js_minus_jt, q.h)
        c[CTRL.w_z] = w_z


@inlined_block
def servo_period(c, x, q, ref, tick, n, cmd, coupled, w_x, w_y, w_z, dw_z, inj, save_div, to_save, out, n_saved,
                 status):
    """Advance one servo by one speed period, or by the part of it a chunk holds: the one definition of the
    servo's sequence, which every host calls (:func:`run_case`, :func:`sgcmg.sim.array_kernel.unit_period`).

    At a speed sample (``tick`` a multiple of ``speed_div``): the inputs taken and held
    (:func:`hold_inputs`), the state checked (finite, currents within ``i_bound``), the cogging reference
    taken afresh every :data:`ANCHOR_SPEED_SAMPLES` samples, the speed loop.  Then ``n`` ticks of current
    loop and plant (:func:`sgcmg.sim.integrators.advance_tick`), the signals of each tick that is a saved
    sample written to ``out[n_saved]`` before the tick's step.  Last, the state at the end is checked finite.

    Parameters
    ----------
    c : float[NC]
        Controller state, updated in place (the tick clock ``c[CTRL.tick]`` is the host's).
    x : State
        Plant state at ``tick``.
    q : Packed
        Packed parameters.
    ref : tuple of 3 floats
        Cogging reference carried from the last tick (see :func:`sgcmg.sim.plant.motor_torque`).
    tick : int
        Tick of the run's clock at which this call starts; between two speed samples (a co-simulation
        step that started there) there is no speed sample, and the inputs are not read.
    n : int
        Ticks to advance, at most to the next speed sample.
    cmd : float
        The gimbal-rate command, rad/s (in torque mode the q-current reference, A).
    coupled : bool
        Whether the base moves: w_x, w_y (rad/s, in {g0}), w_z (rad/s, about the gimbal axis) and dw_z
        (rad/s²) give the base-coupling torque; otherwise the held T_gw and ω_z stay as they are.
    inj : float
        Current added to i_q*, A.
    save_div, to_save : int
        Ticks between saved samples, and from ``tick`` to the next one (>= n: none in this call).
    out : float[n_saved_max, NS]
        Saved signals.
    n_saved : int
        Rows of ``out`` written so far.
    status : int64[3]
        On a stop: (code, tick of the stop, tick of the state returned).

    Returns
    -------
    (ok, x, ref, n_saved, to_save)
        ``ok`` False on a stop: at the speed sample, x is the state there (a current beyond its bound,
        or a non-finite state handed in); at the end, for a non-finite state, x is the last finite
        state, this call's start.

    Notes
    -----
    An inlined block (:data:`sgcmg._jit.inlined_block`): compiled once, with the plant's tick
    (:func:`~sgcmg.sim.integrators.advance_tick`, inlined the same way) inside, and inlined by LLVM
    into each host.  Called instead, with the packed tuple passed by value once a speed period, it
    cost a single run 5-9 % of its speed; IR-inlined into each host, a first compile took twice as long.
    """
    speed_div = int(q.speed_div)
    if tick % speed_div == 0:
        hold_inputs(c, x, q, cmd, coupled, w_x, w_y, w_z, dw_z)
        finite = state_is_finite(x)
        if not finite or abs(x.i_d) > q.i_bound or abs(x.i_q) > q.i_bound:
            status[0] = STATUS_BOUND if finite else STATUS_NONFINITE
            status[1] = tick
            status[2] = tick
            return False, x, ref, n_saved, to_save
        if (tick // speed_div) % ANCHOR_SPEED_SAMPLES == 0:  # counted from the run's start: chunking changes nothing
            ref = cogging_reference(x, q)
        speed_loop(c, x, q, cmd, inj)
    x_start = x
    for k in range(n):
        current_loop(c, x, q, tick + k)
        if to_save == 0:
            to_save = save_div
            save_sample(out[n_saved], x, c, q, (tick + k) * q.dt, ref)
            n_saved += 1
        to_save -= 1
        # The cogging reference is carried from step to step; taken afresh every
        # ANCHOR_SPEED_SAMPLES speed samples (above) so that rounding cannot accumulate.
        x, ref = advance_tick(x, c[CTRL.u_d], c[CTRL.u_q], c[CTRL.t_gw], q, ref)
    if not state_is_finite(x):
        # Found at the end of the call, the tick the next speed sample would name; the state reported is
        # the call's start, which was finite (checked at the sample, or at the end of the call before).
        status[0] = STATUS_NONFINITE
        status[1] = tick + n
        status[2] = tick
        return False, x_start, ref, n_saved, to_save
    return True, x, ref, n_saved, to_save


@block
def run_case(p, xs, c, cmd, base, inj, n_ticks, out, status):
    """Advance one case by n_ticks; xs (state) and c (controller) are updated in place.

    Parameters
    ----------
    p : float[NP]
        Packed parameters (layout :class:`~sgcmg.sim.layout.Packed`).
    xs : float[NX]
        Plant state at the chunk start; holds the final state on return.
    c : float[NC]
        Controller state.
    cmd : float[n_speed]
        Input at each speed sample of the chunk: the gimbal-rate command, rad/s (in torque mode the
        q-current reference, A).
    base : float[n_speed, 4]
        Base rate (ω_x, ω_y, ω_z rad/s) and ω̇_z (rad/s²) at each speed sample,
        or an empty array when the base does not move.
    inj : float[n_speed]
        Current added to i_q* at each speed sample, A (frequency-response
        tests), or an empty array for none.
    n_ticks : int
        Ticks in this chunk.  A chunk may start and end at any tick of the clock: the speed
        samples and the saved samples stay on the whole multiples of speed_div and save_div
        counted from the run's start (a run's chunks are multiples of both; a co-simulation
        step need not be).
    out : float[n_saved, NS]
        Saved signals; n_saved is the number of multiples of save_div among the chunk's ticks.
    status : int64[NSTATUS]
        (code, tick of the stop, tick of the state left in xs) of a stop; code 0 means the chunk ran
        through.  A stop is found at a speed sample (:func:`servo_period`), or at the end of a speed
        period or of the chunk for a non-finite state; for a non-finite state xs holds the last finite
        one (from the last speed sample before the stop, or the chunk's start), for a current beyond
        its bound the state at the stop.
    """
    q = packed(p)
    speed_div = int(q.speed_div)
    save_div = int(q.save_div)
    moving_base = base.shape[0] > 0
    injecting = inj.shape[0] > 0
    tick0 = int(c[CTRL.tick])
    x = load_state(xs)
    # (θ_ref, sin, cos) of the cogging phase (see sim.plant.motor_torque), carried across chunks in c.
    ref = (c[CTRL.cog_ref_theta], c[CTRL.cog_ref_sin], c[CTRL.cog_ref_cos])
    to_save = -tick0 % save_div             # ticks until the next saved sample
    n_saved = np.int64(0)             # typed as the count it becomes, not as the literal 0
    done = 0
    j = 0                                   # speed sample within the chunk
    while done < n_ticks:
        tick = tick0 + done
        n = min(speed_div - tick % speed_div, n_ticks - done)  # to the next speed sample or the chunk's end
        u, w_x, w_y, w_z, dw_z, i_inj = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if tick % speed_div == 0:
            u = cmd[j]
            if moving_base:
                w_x, w_y, w_z, dw_z = base[j, 0], base[j, 1], base[j, 2], base[j, 3]
            if injecting:
                i_inj = inj[j]
            j += 1
        ok, x, ref, n_saved, to_save = servo_period(c, x, q, ref, tick, n, u, moving_base, w_x, w_y, w_z, dw_z,
                                                    i_inj, save_div, to_save, out, n_saved, status)
        if not ok:
            done = status[1] - tick0
            break
        done += n
    store_state(xs, x)
    c[CTRL.cog_ref_theta], c[CTRL.cog_ref_sin], c[CTRL.cog_ref_cos] = ref[0], ref[1], ref[2]
    c[CTRL.tick] = tick0 + done


@batch_kernel
def run_cases(P, X, C, cmd, base, inj, n_ticks, out, status, first, last):
    """Advance cases first..last-1 by n_ticks (see :func:`run_case`); one thread runs one slice.

    Parameters
    ----------
    P : float[n_cases, NP]
    X : float[n_cases, NX]
    C : float[n_cases, NC]
    cmd : float[n_rows, n_speed]
        Input tables; case i uses row ``P[i].cmd_row``.
    base : float[n_rows_b, n_speed, 4]
        Base-motion tables; case i uses row ``P[i].base_row`` (−1: none).
    inj : float[n_rows_i, n_speed]
        Injected current-reference tables; case i uses row ``P[i].inj_row`` (−1: none).
    n_ticks : int
    out : float[n_cases, n_ticks // save_div, NS]
    status : int64[n_cases, NSTATUS]
    first, last : int
        The slice of cases.
    """
    empty = np.zeros((0, 4))
    no_inj = np.zeros(0)
    for i in range(first, last):
        if status[i, 0] != 0:
            continue
        q = packed(P[i])
        row = int(q.base_row)
        b = base[row] if row >= 0 else empty
        row_i = int(q.inj_row)
        r = inj[row_i] if row_i >= 0 else no_inj
        run_case(P[i], X[i], C[i], cmd[int(q.cmd_row)], b, r, n_ticks, out[i], status[i])
