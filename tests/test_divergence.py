"""Runs that blow up, runs that rest on a limit, and runs whose step size matters.

- Divergence: unstable current-loop gains stop the run (exit 1) with the
  time, the state and the likely cause, within one simulated second of the
  moment the instability starts (here: the command step; before it the
  servo is at rest and nothing excites the unstable loop).  A state that
  becomes non-finite stops a single run and an array run with the last
  finite state, a speed period before the stop, whatever the chunking.
- Counters: current-limit, integrator-clamp, voltage-saturation and stick
  counters are nonzero exactly when a run leans on that limit.
- Steady torque balance (docs/parameters.md §V6) and the pre-run feasibility checks.
- Convergence: halving the plant step changes the metrics of an RK4 run far
  less than those of a Heun (RK2) run, and the flag follows the tolerance.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sgcmg import simulate, simulate_array
from sgcmg.analysis.convergence import compare_metrics, convergence_columns, resolving_substeps
from sgcmg.analysis.feasibility import check_case_limits, check_feasible
from sgcmg.analysis.steady import steady_motor_torque
from sgcmg.cli import main
from sgcmg.params import ParameterError, with_overrides
from sgcmg.params import preset as _preset
from sgcmg.params.array import array_from_document
from sgcmg.sim.array_engine import _inputs, _run, _scratch, pack_array
from sgcmg.sim.array_kernel import run_array
from sgcmg.sim.array_layout import column_names
from sgcmg.sim.engine import SimulationError
from sgcmg.sim.failure import likely_cause
from sgcmg.sim.layout import STATE_NAMES, STATUS_NONFINITE
from sgcmg.sim.manoeuvres import Manoeuvre
from sgcmg.sim.stepper import Stepper
from sgcmg.studies.convergence import convergence_check, convergence_check_batch


def preset(name):
    """The named preset on the 5 Hz speed loop these tests' tolerances were set for (the presets
    themselves run at the study's tuned bandwidth)."""
    return with_overrides(_preset(name), {"control.speed_bandwidth": 5.0})

UNSTABLE = {"control.current_kp": 200.0, "motor.dc_bus_voltage": 1e4}  # 2.5x the discrete bound 2·L/T = 80 V/A
STEP_AT = 1.0


def _p(name="seed-harmonic", **overrides):
    return with_overrides(preset(name), {k.replace("__", "."): v for k, v in overrides.items()})


# --- divergence ----------------------------------------------------------------

def test_unstable_current_gain_stops_within_one_second_of_the_blow_up():
    p = with_overrides(preset("seed-harmonic"), {**UNSTABLE, "scenario.name": "step", "scenario.step_time": STEP_AT,
                                                 "scenario.duration": 3.0})
    r = simulate(p, check=False)
    assert not r.success
    t_stop = float(r.message.split("t = ")[1].split(" s")[0])
    # Before the step the servo rests (no current), so the blow-up starts at the step.
    assert STEP_AT <= t_stop <= STEP_AT + 1.0, r.message
    assert np.all(np.abs(r["i_q"][r.t < STEP_AT - 1e-3]) < 1e-6)
    for word in ("the current left", "state:", "i_q=", "motor_speed=", "likely cause:", "control.current_kp"):
        assert word in r.message, (word, r.message)


def _stop(message):
    """(stop time s, time of the reported state s, the reported state {name: value}) of a stop message."""
    t_stop = float(message.split("stopped at t = ")[1].split(" s")[0])
    t_state = float(message.split("last finite state (t = ")[1].split(" s)")[0])
    text = message.split("last finite state (t = ")[1].split("): ", 1)[1].split("; likely cause")[0]
    state = {k: float(v) for k, v in (item.split("=") for item in text.split(", "))}
    assert list(state) == list(STATE_NAMES)
    return t_stop, t_state, state


#: A hysteresis coefficient that makes the Dahl state blow up about 0.11 s after a 2 deg/s step at 1 s, so
#: the last finite state is a moving one; every speed sample saved, so that state is also a saved sample.
BLOW_UP = {"harmonic_drive.hysteresis_coeff": 1e6, "scenario.name": "step", "scenario.step_time": STEP_AT,
           "scenario.duration": 2.0, "solver.save_rate": 2000.0}


@pytest.mark.parametrize("chunk_seconds", [1.0, 1.111, 0.0005])
def test_non_finite_state_names_the_last_finite_state(chunk_seconds):
    # 1.111 s ends the first chunk on the very speed sample that finds the state non-finite, and 0.0005 s
    # is one speed period per chunk: the state reported must still be the finite one a speed period before.
    p = with_overrides(preset("seed-harmonic"), BLOW_UP)
    r = simulate(p, check=False, chunk_seconds=chunk_seconds)
    assert not r.success
    assert "non-finite" in r.message and "likely cause:" in r.message
    t_stop, t_state, state = _stop(r.message)
    period = 1.0 / p.control.speed_loop_rate
    assert STEP_AT < t_stop < STEP_AT + 0.5 and t_state == pytest.approx(t_stop - period, abs=1e-9)
    assert all(math.isfinite(v) for v in state.values()), r.message
    # The state at the reported time is the last saved sample (printed to 4 significant digits).
    assert r.t[-1] == pytest.approx(t_state, abs=1e-9)
    for name, value in state.items():
        assert value == pytest.approx(r[name][-1], rel=1e-3, abs=1e-12), name
    assert abs(state["dahl_torque"]) > 1e4 and abs(state["motor_speed"]) > 1.0   # diverging, not at rest


def test_a_co_simulation_step_ending_mid_period_reports_a_finite_state():
    # Steps of 3 ticks end between speed samples (10 ticks): the step in which the state becomes non-finite
    # stops there, naming the last state found finite (the last speed sample, or the step's start).
    p = with_overrides(preset("seed-harmonic"), BLOW_UP)
    st = Stepper(p)
    with pytest.raises(SimulationError) as exc:
        for _ in range(round(2.0 / (3 * st.dt))):
            st.advance(3, math.radians(2.0) if st.time >= STEP_AT else 0.0)
    t_stop, t_state, state = _stop(str(exc.value))
    assert STEP_AT < t_stop < STEP_AT + 0.5 and t_stop - 3 * st.dt <= t_state + 1e-9 < t_stop
    assert all(math.isfinite(v) for v in state.values()), str(exc.value)


def test_a_diverging_array_unit_reports_the_time_and_its_last_finite_state():
    ap = array_from_document({"array": {"set": {"harmonic_drive.hysteresis_coeff": 1e6}},
                              "manoeuvre": {"kind": "slew", "axis": [0.0, 0.0, 1.0], "angle_deg": 10.0,
                                            "time": 10.0, "duration": 2.0}})
    r = simulate_array(ap, check=False)
    assert not r.success and "unit 1's servo: a state became non-finite" in r.message
    t_stop, t_state, state = _stop(r.message)
    sched = pack_array(ap)["schedule"]
    assert 0.0 < t_stop < 1.0 and t_state == pytest.approx(t_stop - sched["period"], abs=1e-9)
    assert all(math.isfinite(v) for v in state.values()), r.message
    # The kernel leaves the unit at the state of the reported time: a run that stops there has it, bit for bit.
    stopped = pack_array(ap)
    _rows, status, _ = _run(ap, Manoeuvre.from_params(ap), stopped, sched, 1.0, None)
    assert status[0] == STATUS_NONFINITE and status[2] == 0
    n_periods = round(t_state / sched["period"])
    assert status[1] == (n_periods + 1) * sched["speed_div"]
    ran = pack_array(ap)
    ref, table, dist = _inputs(Manoeuvre.from_params(ap), sched, 0, n_periods, ap.n_units)
    out = np.empty((n_periods // sched["save_div"] + 1, len(column_names(ap.n_units))))
    run_array(*(ran[k] for k in ("P", "X", "C", "G", "B", "S", "cmd")), ref, table, dist, n_periods, out,
              *_scratch(ap.n_units))
    assert np.all(np.isfinite(stopped["X"][0])) and np.array_equal(stopped["X"][0], ran["X"][0])
    for name, value in state.items():
        assert value == pytest.approx(stopped["X"][0, STATE_NAMES.index(name)], rel=1e-3, abs=1e-12), name


def test_cli_divergence_exit_1_one_line_and_no_result(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["run", "--preset", "seed-harmonic", "--scenario", "step", "--duration", "2",
               "--set", f"scenario.step_time={STEP_AT}", "--set", "control.current_kp=200",
               "--set", "motor.dc_bus_voltage=1e4", "--out", str(out), "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("sgcmg: failed: simulation stopped at t = 1.0")
    assert "likely cause: control.current_kp = 200" in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".o.partial-*"))


def test_speed_gain_far_too_high_names_the_speed_gain():
    cause = likely_cause(_p(control__speed_kp=50.0))
    assert "control.speed_kp = 50" in cause and "crossover" in cause
    assert "anti-resonance" in likely_cause(_p(control__speed_bandwidth=20.0))
    assert likely_cause(_p()).startswith("unstable loop gains")   # a stable set breaks none of the bounds


# --- counters ------------------------------------------------------------------

COUNTERS = ("voltage_saturation_time", "current_limit_time", "integrator_clamp_time", "stick_events", "stick_time")


def _counters(p):
    r = simulate(p)
    return {k: r.stats[k] for k in COUNTERS}


def test_counters_zero_for_a_gentle_run():
    c = _counters(_p(scenario__duration=1.0))
    assert c["voltage_saturation_time"] == 0 and c["current_limit_time"] == 0 and c["integrator_clamp_time"] == 0
    # Starting from rest the gimbal sticks once, briefly, while the motor winds up the flexspline.
    assert c["stick_events"] == 1 and 0 < c["stick_time"] < 0.2


def test_no_stick_when_no_motion_is_commanded():
    c = _counters(_p(scenario__rate_deg_s=0.0, scenario__duration=1.0))
    assert c == {k: 0 for k in COUNTERS}


def test_small_current_limit_counts_limit_and_clamp_time():
    # 0.3 A holds the steady 10 deg/s (0.19 A) but not the start-up push.
    p = _p(motor__current_limit=0.3, scenario__name="step", scenario__rate_deg_s=10.0, scenario__duration=1.0)
    check_feasible(p)
    c = _counters(p)
    assert c["current_limit_time"] > 0.01 and c["integrator_clamp_time"] > 0.01
    assert c["integrator_clamp_time"] <= c["current_limit_time"]
    assert c["voltage_saturation_time"] == 0


def test_low_bus_voltage_counts_voltage_saturation():
    p = _p(motor__dc_bus_voltage=8.0, scenario__name="step", scenario__rate_deg_s=10.0, control__speed_bandwidth=20.0,
           filters__notch=True, scenario__duration=1.0)
    check_feasible(p)
    c = _counters(p)
    assert c["voltage_saturation_time"] > 0.01 and c["current_limit_time"] == 0


def test_sine_sticks_at_command_reversals():
    c = _counters(_p(scenario__name="sine", scenario__period=1.0, scenario__duration=1.0))
    assert c["stick_events"] >= 2  # the start and the reversal at t = 0.5 s


def test_cli_metrics_carry_the_counters(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--preset", "seed-harmonic", "--duration", "0.5", "--set", "motor.current_limit=0.3",
                 "--scenario", "step", "--rate-deg-s", "10", "--out", str(out), "--no-plots", "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["current_limit_time"] > 0 and m["integrator_clamp_time"] > 0 and m["voltage_saturation_time"] == 0


# --- steady torque balance and feasibility ------------------------------------------

def test_steady_torque_matches_parameters_md_v6():
    # V6: T_gwz = 0, T_fp = 0, 2 deg/s: T_ep = 0.05185 N·m ('sum') and 0.04935 N·m (single K_c).
    p = _p(motor__coulomb_torque=0.0, motor__viscous_coeff=0.0)
    assert steady_motor_torque(p, math.radians(2.0)) == pytest.approx(0.05185, abs=5e-6)
    q = with_overrides(p, {"bearing.friction_model": "dahl"})
    assert steady_motor_torque(q, math.radians(2.0)) == pytest.approx(0.04935, abs=5e-6)
    assert steady_motor_torque(p, -math.radians(2.0)) == pytest.approx(-0.05185, abs=5e-6)


def test_steady_torque_matches_a_simulated_constant_run():
    p = _p(scenario__duration=8.0)
    r = simulate(p)
    late = r.t > 6.0
    assert np.mean(r["torque_em"][late]) == pytest.approx(steady_motor_torque(p, math.radians(2.0)), rel=0.01)


def test_steady_torque_direct_drive_and_base_torque():
    p = _p("seed-direct")
    w = math.radians(2.0)
    assert steady_motor_torque(p, w) == pytest.approx(2 * 0.3 + 0.05 * w)
    assert steady_motor_torque(p, w, base_torque=1.0) == pytest.approx(2 * 0.3 + 0.05 * w + 1.0)
    h = _p()
    assert steady_motor_torque(h, w, base_torque=1.2) - steady_motor_torque(h, w) == pytest.approx(1.2 / 120)


def test_current_limit_that_cannot_hold_the_load_is_refused_with_the_limit_needed():
    need = steady_motor_torque(_p(), math.radians(2.0)) / _p().derived().torque_constant
    check_feasible(_p(motor__current_limit=need * 1.01))
    with pytest.raises(ParameterError, match=r"motor\.current_limit.*steady load torque.*>= 0\.17"):
        check_feasible(_p(motor__current_limit=need * 0.99))


def test_gyroscopic_base_torque_needs_current():
    # h = 1257 N·m·s; a 0.2 rad/s transverse base rate gives T_gw ≈ 251 N·m at the gimbal, 2.1 N·m at the motor.
    with pytest.raises(ParameterError, match="motor.current_limit.*base motion scenario.base_rate"):
        check_feasible(_p(scenario__base_rate=[0.0, 0.2, 0.0], scenario__duration=1.0))
    check_feasible(_p(scenario__base_rate=[0.0, 0.01, 0.0], scenario__duration=1.0))


def test_sweep_case_limits():
    with pytest.raises(ParameterError, match="scenario.duration.*3600"):
        check_case_limits(_p(scenario__duration=4000.0))
    check_case_limits(_p(scenario__duration=4000.0), max_duration=None)


# --- convergence -----------------------------------------------------------------

def test_convergence_rk4_changes_far_less_than_rk2():
    reps = {}
    for method in ("rk4", "rk2"):
        r = simulate(_p(solver__method=method, scenario__duration=1.0))
        reps[method] = convergence_check(r.params, r.metrics(linear=False))
    assert reps["rk4"]["converged"] and reps["rk2"]["converged"]
    assert reps["rk4"]["substeps"] == [1, 2]
    assert reps["rk4"]["max_change"] < reps["rk2"]["max_change"] / 10
    r = simulate(_p(solver__method="rk2", scenario__duration=1.0))
    strict = convergence_check(r.params, r.metrics(linear=False), tolerance=reps["rk2"]["max_change"] / 2)
    assert not strict["converged"] and strict["worst_metric"] == reps["rk2"]["worst_metric"]


def test_compare_metrics_floor_and_missing_values():
    a = {"rate_error_rms": 1.0e-3, "rate_error_mean": 1e-9, "zero_crossing_error_max": None, "stick_events": 3}
    b = {"rate_error_rms": 1.004e-3, "rate_error_mean": 3e-9, "zero_crossing_error_max": None, "stick_events": 4}
    rep = compare_metrics(a, b, tolerance=0.01, floors={"rate_error_mean": 1e-6})
    assert rep["changes"]["rate_error_rms"] == pytest.approx(0.004)
    assert rep["changes"]["rate_error_mean"] == pytest.approx(2e-3)  # floored: 2e-9 / 1e-6
    assert rep["changes"]["zero_crossing_error_max"] is None
    assert rep["converged"]  # stick_events moved 33 % but does not set the flag
    rep = compare_metrics(a, {**b, "rate_error_rms": None}, tolerance=0.01)
    assert not rep["converged"] and rep["worst_metric"] == "rate_error_rms"
    assert convergence_columns(rep)["convergence_max_change"] is None


def test_resolving_substeps_doubles_while_the_change_is_large_and_shrinks():
    """A step error of RK4's order (the change at n steps 300/n⁴ over its tolerance) is resolved at n = 8
    (300/4096 < 1); a change that does not shrink is not the step's, and the start is kept; the finer run of
    each check stays within ``most``."""
    asked = []

    def rk4(n):
        asked.append(n)
        return 300.0 / n**4

    assert resolving_substeps(rk4, 1) == (8, [300.0, 300.0 / 16, 300.0 / 256, 300.0 / 4096])
    assert asked == [1, 2, 4, 8]
    assert resolving_substeps(lambda n: 5.0, 1) == (1, [5.0, 5.0])
    assert resolving_substeps(lambda n: 0.5, 3) == (3, [0.5])
    steps, changes = resolving_substeps(rk4, 1, most=8)
    assert steps == 4 and len(changes) == 3   # 4 against 8 is the last check within 8


def test_convergence_batch_and_cli(tmp_path, capsys):
    ps = [_p(scenario__duration=0.5), _p(solver__method="rk2", scenario__duration=0.5)]
    ms = [simulate(p).metrics(linear=False) for p in ps]
    reps = convergence_check_batch(ps, ms, tolerance=0.01)
    assert all(r["converged"] for r in reps)
    assert convergence_check_batch(ps, [None, None]) == [None, None]
    out = tmp_path / "o"
    assert main(["run", "--preset", "seed-harmonic", "--duration", "0.5", "--check-convergence", "--out", str(out),
                 "--set", "control.speed_bandwidth=5", "--no-plots", "--quiet"]) == 0
    conv = json.loads((out / "metrics.json").read_text())["convergence"]
    assert conv["converged"] is True and conv["substeps"] == [1, 2] and conv["max_change"] < 0.01
    assert set(conv["changes"]) >= {"rate_error_rms", "output_torque_error_rms"}


def test_convergence_cannot_double_the_maximum_substeps():
    p = _p(solver__substeps=600, scenario__duration=0.01)
    with pytest.raises(ParameterError, match="solver.substeps"):
        convergence_check(p, {})


# ------------------------------------------------------------------ friction bands against the plant step

def test_band_stiffness_warning_only_where_the_band_chatters():
    # The seed's cases are inside RK4's real-axis limit; a 0.01 rad/s base rate puts ~19 N·m through
    # the flexspline, and its twist-rate band becomes a damper too stiff for one step per tick.
    from sgcmg.analysis.feasibility import band_step_warnings
    from sgcmg.analysis.steady import scenario_demand

    for name in ("seed-harmonic", "seed-direct"):
        for scenario in ("constant", "sine"):
            p = with_overrides(preset(name), {"scenario.name": scenario})
            assert band_step_warnings(p, scenario_demand(p)) == {}, (name, scenario)
    slewing = with_overrides(preset("seed-harmonic"), {"scenario.name": "sine", "scenario.base_rate": (0.0, 0.01, 0.0)})
    w = band_step_warnings(slewing, scenario_demand(slewing))
    assert list(w) == ["solver.substeps"]
    assert "twist-rate band" in w["solver.substeps"] and "substeps >= 2" in w["solver.substeps"]
    two = with_overrides(slewing, {"solver.substeps": 2})
    assert band_step_warnings(two, scenario_demand(two)) == {}


def test_the_warned_case_really_chatters_and_converges_at_the_advised_substeps():
    p = with_overrides(preset("seed-harmonic"), {"scenario.name": "sine", "scenario.base_rate": (0.0, 0.01, 0.0)})
    runs = {n: simulate(with_overrides(p, {"solver.substeps": n}), duration=10.0)["flexspline_torque"]
            for n in (1, 2, 4)}
    assert np.max(np.abs(runs[1] - runs[4])) > 0.5      # N·m: chatter inside the band (measured 2.1)
    assert np.max(np.abs(runs[2] - runs[4])) < 0.05     # converged (measured 0.007)
