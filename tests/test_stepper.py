"""The stepper: the run's kernel advanced a given number of ticks at a time, as a co-simulation master drives it.

A run and a stepper fed the run's command samples go through the same kernel over the
same ticks, so they must agree to the bit in every state the run saves; the only
rounding-level difference allowed is the cogging phase, which a run takes afresh every
ANCHOR_SPEED_SAMPLES speed samples at its chunk starts and a stepper carries across its
steps (see sim.kernel: the two stay within 1e-12 of the full sine).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import sgcmg
from sgcmg.models.gimbal import output_torque, output_torque_vector
from sgcmg.sim.engine import SimulationError
from sgcmg.sim.layout import SIG, SIGNAL_NAMES
from sgcmg.sim.scenarios import Scenario
from sgcmg.sim.stepper import StepError, Stepper

#: Signals that are functions of the plant state at the sample's tick (and of the held base rate).
STATE_SIGNALS = ("gimbal_rate", "gimbal_angle", "motor_speed", "motor_angle", "i_d", "i_q", "flexspline_torque",
                 "twist", "bearing_friction", "mesh_friction", "dahl_torque", "output_torque", "motor_friction")
#: Signals of the controller, held over the last tick before the sample.
CONTROLLER_SIGNALS = ("u_d", "u_q", "iq_ref", "rate_estimate", "base_torque", "disturbance_estimate",
                      "cogging_estimate")


def _params(preset="seed-harmonic", **overrides):
    return sgcmg.with_overrides(sgcmg.preset(preset), overrides) if overrides else sgcmg.preset(preset)


def _stepped(p, duration, step_ticks, every=None):
    """Step p through ``duration`` s in steps of ``step_ticks`` ticks, each step's command the scenario's
    at the step start; returns {tick: signals} at the ticks that are multiples of ``every``."""
    st = Stepper(p)
    sc = Scenario.from_params(p.scenario)
    n_total = round(duration * p.control.current_loop_rate)
    every = every or round(p.control.current_loop_rate / p.solver.save_rate)
    seen = {}
    base = sc.base(np.array([0.0]))[0]
    st.hold_inputs(float(sc.command(np.array([0.0]))[0]), base[:3], base[3])
    while st.ticks <= n_total:
        if st.ticks % every == 0:
            seen[st.ticks] = st.signals().copy()
        if st.ticks == n_total:
            break
        t = np.array([st.time])
        base = sc.base(t)[0]
        st.advance(min(step_ticks, n_total - st.ticks), float(sc.command(t)[0]), base[:3], base[3])
    return seen


def _max_rel(a, b):
    scale = np.max(np.abs(b))
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a - b)))


@pytest.mark.parametrize("step_ticks", [1, 3, 20, 37])
def test_steps_of_any_whole_number_of_ticks_give_the_run(step_ticks):
    # A constant command is the same at every speed sample, so any step length (across speed samples,
    # not a multiple of the 10-tick speed period) feeds the kernel the run's inputs.
    # The run saves every tick here, so every step's end has a row to compare with.
    p = _params(**{"scenario.name": "constant", "solver.save_rate": 20000.0})
    run = sgcmg.simulate(p, 0.3)
    seen = _stepped(p, 0.3, step_ticks, every=1)
    rows = sorted(k for k in seen if k < len(run.t))
    assert len(rows) == -(-len(run.t) // step_ticks)
    for name in STATE_SIGNALS:
        got = np.array([seen[k][SIG._fields.index(name)] for k in rows])
        assert np.array_equal(got, run[name][rows]), name
    # torque_em carries the cogging phase: rounding level only (see the module docstring)
    got = np.array([seen[k][SIG.torque_em] for k in rows])
    assert _max_rel(got, run["torque_em"][rows]) < 1e-12


def _assert_states_are_the_runs(seen, run):
    """Every plant signal the stepper showed at a saved tick (every 20 ticks) is the run's, to the bit."""
    rows = sorted(seen)[: len(run.t)]
    for name in STATE_SIGNALS:
        got = np.array([seen[k][SIG._fields.index(name)] for k in rows])
        assert np.array_equal(got, run[name][[k // 20 for k in rows]]), name


@pytest.mark.parametrize("preset", ["seed-harmonic", "seed-direct"])
def test_a_sine_stepped_at_the_speed_period_gives_the_run(preset):
    # Each step holds the command the run samples at that speed sample: the same inputs, the same bits.
    p = _params(preset, **{"scenario.name": "sine"})
    run = sgcmg.simulate(p, 1.0)
    seen = _stepped(p, 1.0, 10)
    _assert_states_are_the_runs(seen, run)


def test_controller_signals_are_those_held_over_the_last_tick():
    # The run saves a tick's controller values with the state at the tick's start; after a step the
    # stepper shows the values applied over the step's last tick: the run's row one tick earlier.
    p = _params(**{"scenario.name": "sine", "solver.save_rate": 20000.0})
    run = sgcmg.simulate(p, 0.2)
    seen = _stepped(p, 0.2, 10, every=10)
    ticks = [k for k in sorted(seen) if 0 < k < len(run.t)]
    for name in CONTROLLER_SIGNALS:
        got = np.array([seen[k][SIG._fields.index(name)] for k in ticks])
        want = run[name][[k - 1 for k in ticks]]
        assert np.array_equal(got, want), name
    assert np.any(run["u_q"] != 0.0) and np.any(run["iq_ref"] != 0.0)


def test_the_base_rate_input_gives_the_run_with_a_base_rate():
    w = (0.002, -0.003, 0.001)
    p = _params(**{"scenario.name": "sine", "scenario.base_rate": w})
    run = sgcmg.simulate(p, 0.5)
    seen = _stepped(p, 0.5, 10)
    _assert_states_are_the_runs(seen, run)
    # the inputs taken ahead of the first step give the run's first sample, base-coupling torque included
    assert seen[0][SIG.base_torque] == run["base_torque"][0] != 0.0
    assert seen[0][SIG.output_torque] == run["output_torque"][0] == pytest.approx(p.derived().angular_momentum * w[2])


def test_a_saved_state_restores_the_run_bit_for_bit():
    p = _params(**{"scenario.name": "sine"})
    st = Stepper(p)
    for k in range(300):
        st.advance(7, 0.1 * math.sin(k / 50.0), (0.001, 0.0, 0.0))
    saved = st.get_state()
    first = [st.advance(7, 0.05 * k, (0.0, 0.002, 0.0)).copy() for k in range(200)]
    st.set_state(saved)
    again = [st.advance(7, 0.05 * k, (0.0, 0.002, 0.0)).copy() for k in range(200)]
    assert np.array_equal(np.array(first), np.array(again))
    # a fresh stepper of the same set takes the state over
    other = Stepper(p)
    other.set_state(saved)
    assert other.ticks == 2100
    assert np.array_equal(np.array([other.advance(7, 0.05 * k, (0.0, 0.002, 0.0)).copy() for k in range(200)]),
                          np.array(first))
    assert other.get_state() == st.get_state()


@pytest.mark.parametrize("size, ticks", [(0.0005, 10), (5e-5, 1), (0.1 + 0.2 - 0.3 + 1.5e-4, 3), (20.0, 400000)])
def test_step_sizes_of_whole_ticks_are_counted(size, ticks):
    assert Stepper(_params()).ticks_in(size) == ticks


@pytest.mark.parametrize("size, words", [(2.5e-5, "shorter than one tick"), (7.5e-5, "1.5 ticks, not a whole"),
                                         (0.0, "must be positive"), (float("nan"), "must be positive"),
                                         (-5e-5, "must be positive")])
def test_step_sizes_that_are_not_whole_ticks_are_refused(size, words):
    with pytest.raises(StepError, match=words) as info:
        Stepper(_params()).ticks_in(size)
    assert "5e-05 s" in str(info.value) and "control.current_loop_rate = 20000 Hz" in str(info.value)


@pytest.mark.parametrize("inputs, name", [((float("nan"), (0, 0, 0)), "gimbal_rate_cmd"),
                                          ((0.0, (0, float("inf"), 0)), "base_rate_y"),
                                          ((0.0, (0, 0, 11.0)), "base_rate_z")])
def test_bad_inputs_are_refused_and_leave_the_state(inputs, name):
    st = Stepper(_params())
    st.advance(10, 0.03)
    before = st.get_state()
    with pytest.raises(StepError, match=name):
        st.advance(10, *inputs)
    assert st.get_state() == before


def test_a_diverging_step_says_why_and_restores_the_state():
    # A current-loop gain 2.5 times the discrete loop's bound 2·L/T = 80 V/A, with a bus voltage that does
    # not clip it, blows the current up within a second of the first command.
    p = _params(**{"control.current_kp": 200.0, "motor.dc_bus_voltage": 1e4})
    st = Stepper(p)
    st.advance(200, 0.0)
    before = st.get_state()
    with pytest.raises(SimulationError, match="control.current_kp") as info:
        st.advance(20000, 0.03)
    assert "the current left" in str(info.value)
    assert st.get_state() == before


def test_inputs_ahead_of_a_step_only_at_a_speed_sample():
    st = Stepper(_params())
    st.advance(3, 0.0)
    with pytest.raises(StepError, match="speed-loop sample"):
        st.hold_inputs(0.0)


# ------------------------------------------------------------------ the output torque as a vector

@pytest.mark.parametrize("delta, rate, w", [(0.0, 0.03, (0.0, 0.0, 0.0)), (0.7, -0.02, (0.01, -0.004, 0.002)),
                                            (-2.1, 0.15, (-0.03, 0.02, -0.01)), (3.0, 0.0, (0.0, 0.05, 0.0))])
def test_the_output_torque_vector_is_the_reaction_to_the_rotor_momentum(delta, rate, w):
    # τ = −d(h·s)/dt − ω × (h·s), s = (cos δ, sin δ, 0): the derivative by a central difference
    # (h = 1e-6 s: truncation ~h²·δ̇³ ≈ 1e-15, rounding ~1e-16/h ≈ 1e-10 of the 1e3 N·m scale).
    h_rotor = 1256.6
    ds = 1e-6

    def s(d):
        return np.array([math.cos(d), math.sin(d), 0.0])

    momentum_rate = h_rotor * (s(delta + rate * ds) - s(delta - rate * ds)) / (2 * ds)
    want = -momentum_rate - np.cross(np.array(w), h_rotor * s(delta))
    got = np.array(output_torque_vector(h_rotor, delta, rate, *w))
    assert np.allclose(got, want, rtol=0.0, atol=1e-6)
    # its component along −y_g = (sin δ, −cos δ, 0) is the scalar output torque about the output axis
    minus_y_g = np.array([math.sin(delta), -math.cos(delta), 0.0])
    assert got @ minus_y_g == pytest.approx(output_torque(h_rotor, rate, w[2]), rel=1e-12, abs=1e-12)
    # its z-component is h·ω_t, the transverse base rate ω_t = −ω_x·sin δ + ω_y·cos δ
    w_t = -w[0] * math.sin(delta) + w[1] * math.cos(delta)
    assert got[2] == pytest.approx(h_rotor * w_t, rel=1e-12, abs=1e-12)


def test_the_stepper_output_torque_vector_uses_the_held_base_rate():
    p = _params()
    st = Stepper(p)
    w = (0.004, 0.003, -0.002)
    st.advance(400, 0.0349, w)
    s = st.signals()
    tau = st.output_torque_vector()
    h = p.derived().angular_momentum
    assert tau == output_torque_vector(h, s[SIG.gimbal_angle], s[SIG.gimbal_rate], *w)
    minus_y_g = np.array([math.sin(s[SIG.gimbal_angle]), -math.cos(s[SIG.gimbal_angle]), 0.0])
    assert np.array(tau) @ minus_y_g == pytest.approx(s[SIG.output_torque], rel=1e-12)
    assert SIGNAL_NAMES[SIG.output_torque] == "output_torque"


def test_the_base_acceleration_input_gives_the_inertial_torque_on_the_gimbal_axis():
    # With no base rate, T_gw = J_g·ω̇_z (models.gimbal.base_coupling_torque), J_g = I_w,z + I_g,z.
    p = _params()
    st = Stepper(p)
    st.advance(10, 0.0, (0.0, 0.0, 0.0), 0.02)
    j_g = p.gimbal.rotor_inertia[2] + p.gimbal.gimbal_inertia[2]
    assert st.signals()[SIG.base_torque] == pytest.approx(j_g * 0.02, rel=1e-15)


def test_a_base_rate_ramp_fed_with_its_acceleration_gives_the_run_of_the_ramp(tmp_path):
    # The run takes ω(t) and ω̇_z(t) of a base-rate table at each speed sample; a stepper given both at
    # the speed period takes the same values: the same bits.
    table = tmp_path / "slew.csv"
    table.write_text("t,wx,wy,wz\n0,0,0,0\n0.25,0.001,0.002,0.004\n0.5,0.001,0.0,-0.002\n", encoding="utf-8")
    p = _params(**{"scenario.name": "sine", "scenario.base_rate_table": str(table)})
    run = sgcmg.simulate(p, 0.5)
    seen = _stepped(p, 0.5, 10)
    rows = sorted(seen)[: len(run.t)]
    for name in STATE_SIGNALS:
        if name == "output_torque":
            continue  # below: it takes the base rate held over the last step
        got = np.array([seen[k][SIG._fields.index(name)] for k in rows])
        assert np.array_equal(got, run[name][[k // 20 for k in rows]]), name
    assert np.ptp(run["base_torque"]) > 0.01  # the ramp's J_g·ω̇_z and h·ω_t are there
    # The run's sample at t takes ω_z(t); the stepper's output at the end of a step, the ω_z it held
    # over the step (taken at its start, 0.5 ms earlier): h·(δ̇ + ω_z(t − 0.5 ms)).
    h = p.derived().angular_momentum
    sc = Scenario.from_params(p.scenario)
    later = [k for k in rows if k > 0]
    held_wz = sc.base(np.array([(k - 10) * (1.0 / 20000.0) for k in later]))[:, 2]
    got = np.array([seen[k][SIG.output_torque] for k in later])
    assert np.allclose(got, h * (run["gimbal_rate"][[k // 20 for k in later]] + held_wz), rtol=1e-14, atol=1e-12)
