"""The synthetic bench: what the loop sees, what the log sees, and the Earth's rate on the rotor.

* The current sensor the loop reads (``sensors.current_loop_offset``): with the speed loop open the
  plant's i_q settles the offset below i_q*, so the motor torque is K_t·offset low (K_t·N·offset at the
  gimbal, 0.36 N·m per 10 mA for the geared seed); with it closed the speed PI puts the torque back and
  i_q* (and the logged current) carries the offset.  The record logs the loop's sensor.
* The current sensor's white noise in the loop (``sensors.current_loop_noise``): the loop regulates the
  reading, the plant follows the noise through the loop's complementary sensitivity.
* The torque sensor's drift (``sensors.torque_drift``): in the record only, drift·(t − t_0).
* The Earth's rate (:mod:`sgcmg.models.earth`) against its closed form, and its gyroscopic torque h·ω_t
  in the flexspline torque of a tracking record.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcmg.models.earth import EARTH_RATE, earth_rate_enu, earth_rate_in_base
from sgcmg.params import preset, with_overrides
from sgcmg.sim.engine import simulate
from sgcmg.sim.layout import PARAM
from sgcmg.sim.pack import pack_params
from sgcmg.sim.records import bench_record, read_columns
from sgcmg.studies.identify.synthetic import check_options, record_substeps, synthesize

#: No cogging or ripple: the motor torque is K_t·i_q exactly, whatever angle the motor rests at.
SMOOTH = {"motor.cogging_torque": 0.0, "motor.ripple_fraction": 0.0}
OFFSET = 0.01   # A


def _torque_mode(tmp_path, offset, i_ref=0.5, **overrides):
    """0.3 s of i_q* = i_ref (A) with the gimbal locked and an in-loop current offset (A), and ``overrides``."""
    table = tmp_path / "iq.csv"
    table.write_text(f"t,i_q_cmd\n0.0,{i_ref}\n")
    p = with_overrides(preset("seed-harmonic"), {**SMOOTH, "setup.mode": "torque", "setup.locked_gimbal": True,
                                                 "scenario.input_table": str(table),
                                                 "sensors.current_loop_offset": offset, **overrides})
    return p, simulate(p, 0.3).signals


def test_the_offset_is_packed_and_zero_by_default():
    assert pack_params(preset("seed-harmonic"))[PARAM.i_q_sensor_offset] == 0.0
    p = with_overrides(preset("seed-harmonic"), {"sensors.current_loop_offset": -0.02})
    assert pack_params(p)[PARAM.i_q_sensor_offset] == -0.02


def test_an_in_loop_offset_takes_its_torque_from_the_motor_with_the_speed_loop_open(tmp_path):
    """i_q* = 0.5 A, locked gimbal: the loop holds the measured i_q at 0.5 A, so the true i_q is 0.49 A and
    the motor torque K_t·i_q is 3 mN·m (0.36 N·m through N = 120) lower; the record's i_q reads 0.5 A."""
    p, clean = _torque_mode(tmp_path, 0.0)
    _, off = _torque_mode(tmp_path, OFFSET)
    d = p.derived()
    end = slice(-200, None)
    assert np.allclose(clean["i_q"][end], 0.5, atol=1e-9)
    assert np.allclose(off["i_q"][end], 0.5 - OFFSET, atol=1e-9)
    shift = np.mean(off["torque_em"][end] - clean["torque_em"][end]) * d.ratio
    assert shift == pytest.approx(-d.torque_constant * d.ratio * OFFSET, rel=1e-6)
    assert shift == pytest.approx(-0.36, rel=1e-6)
    # The flexspline carries it too (the motor creeps in its friction band, so to within a third).
    t_fs = np.mean(off["flexspline_torque"][end] - clean["flexspline_torque"][end])
    assert -0.36 * 1.4 < t_fs < -0.36 * 0.7
    # The log shows what the loop's sensor reads.
    p_off = with_overrides(p, {"sensors.current_loop_offset": OFFSET})
    rec = bench_record(off, p_off, ["t", "i_q", "i_d"])
    assert np.allclose(rec["i_q"][end], 0.5, atol=1e-9)
    assert np.array_equal(rec["i_d"], off["i_d"])
    # The log-only offset adds on top and leaves the plant alone.
    both = bench_record(off, with_overrides(p_off, {"sensors.current_offset": 0.003}), ["i_q", "i_d"])
    assert np.allclose(both["i_q"] - rec["i_q"], 0.003) and np.allclose(both["i_d"] - off["i_d"], 0.003)


def test_an_in_loop_gain_scales_the_true_current_with_the_speed_loop_open(tmp_path):
    """A q-current sensor 5 % high with a 10 mA offset, i_q* = 0.5 A, locked gimbal: the loop holds the reading
    at 0.5 A, so the true i_q is (0.5 − 0.01)/1.05 and the motor torque K_t·i_q follows it; the record's i_q
    is that sensor's reading."""
    table = tmp_path / "iq.csv"
    table.write_text("t,i_q_cmd\n0.0,0.5\n")
    base = {**SMOOTH, "setup.mode": "torque", "setup.locked_gimbal": True, "scenario.input_table": str(table)}
    p = with_overrides(preset("seed-harmonic"), {**base, "sensors.current_loop_gain": 1.05,
                                                 "sensors.current_loop_offset": OFFSET})
    assert pack_params(p)[PARAM.i_q_sensor_gain] == 1.05
    assert pack_params(preset("seed-harmonic"))[PARAM.i_q_sensor_gain] == 1.0
    run = simulate(p, 0.3).signals
    end = slice(-200, None)
    true = (0.5 - OFFSET) / 1.05
    assert np.allclose(run["i_q"][end], true, atol=1e-9)
    assert np.allclose(run["torque_em"][end] - p.derived().torque_constant * true, 0.0, atol=1e-3 * 0.3 * true)
    assert np.allclose(bench_record(run, p, ["i_q"])["i_q"][end], 0.5, atol=1e-9)


def _noisy_loop(tmp_path, sigma, seed):
    return _torque_mode(tmp_path, 0.0, **{"solver.save_rate": 20000.0, "sensors.current_loop_noise": sigma,
                                          "sensors.noise_seed": seed})


def test_in_loop_current_noise_is_what_the_loop_regulates_and_the_plant_follows(tmp_path):
    """i_q* = 0.5 A, locked gimbal, a q-current sensor of white noise σ = 20 mA read every tick: the loop's
    integral holds the reading's mean at i_q*, and the true current follows the noise through the loop's
    complementary sensitivity ω_c/(s + ω_c) (pole-zero cancellation, ω_c = 2π·1 kHz), whose output has the
    standard deviation σ·√(ω_c·dt/2) = 0.396σ for white samples of period dt = 50 µs (within 15 %: the tick's
    hold and delay); twice the noise moves the plant twice as far (a linear loop); another seed another
    sequence; without noise the current is exact."""
    p, one = _noisy_loop(tmp_path, 0.02, 1)
    _, two = _noisy_loop(tmp_path, 0.04, 1)
    _, other = _noisy_loop(tmp_path, 0.02, 2)
    _, clean = _noisy_loop(tmp_path, 0.0, 1)
    late = one["t"] > 0.1
    deviation = one["i_q"][late] - 0.5
    c = p.control
    expected = 0.02 * math.sqrt(2 * math.pi * c.current_bandwidth / c.current_loop_rate / 2)
    assert np.std(deviation) == pytest.approx(expected, rel=0.15)
    # Linear to 5e-6 of the deviation (the motor's friction at rest is all that is not).
    assert np.max(np.abs(two["i_q"][late] - 0.5 - 2.0 * deviation)) < 1e-4 * np.std(deviation)
    assert abs(np.corrcoef(other["i_q"][late] - 0.5, deviation)[0, 1]) < 0.05
    assert np.allclose(clean["i_q"][late], 0.5, atol=1e-9)
    reading = bench_record(one, p, ["t", "i_q"])["i_q"][late]
    # The reading's mean at i_q* (its samples are about white: 3 standard errors of their mean).
    assert abs(np.mean(reading) - 0.5) < 3.0 * np.std(reading) / math.sqrt(reading.size)
    assert np.std(reading) > np.std(deviation)


def test_an_in_loop_offset_is_taken_up_by_the_speed_loop_when_it_is_closed():
    """2 deg/s: the speed PI's integrator raises i_q* by the offset, the true current and the motion are
    those of an ideal sensor, and the logged i_q reads the offset high."""
    runs = {}
    for off in (0.0, OFFSET):
        p = with_overrides(preset("seed-harmonic"), {**SMOOTH, "scenario.name": "constant",
                                                     "sensors.current_loop_offset": off})
        runs[off] = (p, simulate(p, 1.0).signals)
    (p0, a), (p1, b) = runs[0.0], runs[OFFSET]
    late = a["t"] > 0.6
    assert np.mean(b["iq_ref"][late] - a["iq_ref"][late]) == pytest.approx(OFFSET, rel=0.02)
    assert abs(np.mean(b["i_q"][late] - a["i_q"][late])) < 0.02 * OFFSET
    assert np.max(np.abs(b["gimbal_rate"][late] - a["gimbal_rate"][late])) < 1e-3 * math.radians(2.0)
    logged = bench_record(b, p1, ["i_q"])["i_q"] - bench_record(a, p0, ["i_q"])["i_q"]
    assert np.mean(logged[late]) == pytest.approx(OFFSET, rel=0.02)


def test_the_torque_drift_is_in_the_log_only():
    t = np.linspace(0.0, 4.0, 401)
    sig = {"t": t + 2.0, "flexspline_torque": np.full(t.size, 3.0), "i_q": np.zeros(t.size)}
    p = with_overrides(preset("seed-harmonic"), {"sensors.torque_drift": 0.125, "sensors.torque_offset": 0.2})
    rec = bench_record(sig, p)
    assert rec["flexspline_torque"] == pytest.approx(3.2 + 0.125 * t)
    assert np.array_equal(rec["i_q"], sig["i_q"])
    assert np.array_equal(bench_record(sig, p, noise=False)["flexspline_torque"], sig["flexspline_torque"])
    # Not a parameter of the loop: the packed row is the preset's.
    assert np.array_equal(pack_params(p), pack_params(preset("seed-harmonic")))


# --- the Earth's rate ------------------------------------------------------------------------------------

def test_the_earth_rate_against_its_closed_form():
    assert EARTH_RATE == 7.2921150e-5
    # At the north pole the rate is along the local vertical, the gimbal axis; at the equator horizontal.
    assert earth_rate_in_base(math.pi / 2) == pytest.approx([0.0, 0.0, EARTH_RATE], abs=1e-20)
    assert earth_rate_in_base(-math.pi / 2) == pytest.approx([0.0, 0.0, -EARTH_RATE], abs=1e-20)
    assert earth_rate_in_base(0.0) == pytest.approx([EARTH_RATE, 0.0, 0.0], abs=1e-20)
    # Vertical gimbal, spin axis at azimuth α from north: Ω_E·(cos φ cos α, cos φ sin α, sin φ);
    # y_g0 = up × x_g0 points west of a north spin axis.
    for lat, az in ((math.radians(48.1), math.radians(30.0)), (math.radians(-33.9), math.radians(-120.0))):
        x = (math.sin(az), math.cos(az), 0.0)
        w = earth_rate_in_base(lat, spin_axis=x)
        assert w == pytest.approx(EARTH_RATE * np.array([math.cos(lat) * math.cos(az), math.cos(lat) * math.sin(az),
                                                         math.sin(lat)]), rel=1e-12)
        assert np.linalg.norm(w) == pytest.approx(EARTH_RATE, rel=1e-12)
    # A horizontal gimbal axis pointing north at the equator: the whole rate about the gimbal axis.
    assert earth_rate_in_base(0.0, gimbal_axis=(0, 1, 0), spin_axis=(1, 0, 0)) == pytest.approx(
        [0.0, 0.0, EARTH_RATE], abs=1e-20)
    assert earth_rate_enu(math.radians(60.0)) == pytest.approx(EARTH_RATE * np.array([0.0, 0.5, math.sqrt(0.75)]))
    with pytest.raises(ValueError, match="perpendicular"):
        earth_rate_in_base(0.3, spin_axis=(0.0, 1.0, 0.1))
    with pytest.raises(ValueError, match="latitude"):
        earth_rate_in_base(2.0)


def test_the_earth_rate_shows_as_h_omega_t_in_the_flexspline_torque_of_a_record(tmp_path):
    """A 200 N·m·s rotor at the equator, gimbal axis vertical, spin axis east at δ = 0: ω_t = Ω_E·cos δ and
    the gimbal must carry T_gw = −h·ω_t = −14.6 mN·m through the flexspline.  A 2 deg/s tracking record
    with that base rate, less the same record without it, is −h·Ω_E·cos δ to 2 % of it."""
    base = with_overrides(preset("seed-harmonic"), {**SMOOTH, "gimbal.rotor_spin_rate": 100.0})
    h = base.derived().angular_momentum
    assert h == pytest.approx(200.0)
    w = earth_rate_in_base(0.0, spin_axis=(1.0, 0.0, 0.0))
    assert w == pytest.approx([0.0, EARTH_RATE, 0.0], abs=1e-20)
    opts = check_options("tracking", {"duration": 2.0}, "test")
    recs = {}
    for label, rate in (("still", (0.0, 0.0, 0.0)), ("earth", tuple(float(v) for v in w))):
        p = with_overrides(base, {"scenario.base_rate": rate})
        synthesize("tracking", opts, p, tmp_path / f"{label}.csv")
        recs[label] = read_columns(tmp_path / f"{label}.csv").data
    t, delta = recs["earth"]["t"], recs["earth"]["gimbal_angle"]
    late = t > 1.0
    diff = recs["earth"]["flexspline_torque"][late] - recs["still"]["flexspline_torque"][late]
    expected = -h * EARTH_RATE * np.cos(delta[late])
    assert np.mean(diff) == pytest.approx(np.mean(expected), rel=0.02)
    assert h * EARTH_RATE == pytest.approx(0.014584, rel=1e-4) and np.all(np.cos(delta[late]) > 0.997)


def test_a_record_takes_the_plant_steps_that_resolve_its_standstills(tmp_path):
    """The torque–twist cycle of a lighter, stickier motor (rotor inertia −30 %, mesh Coulomb +30 %, K_st +50 %)
    is not resolved at one plant step per tick: two move its torque by about 1 N·m RMS near the standstills,
    four move it from two by 10⁻⁶ N·m.  The record is made at two steps, exactly as one asked for two; the
    seed servo's is resolved at one (5·10⁻⁶ N·m)."""
    sticky = with_overrides(preset("seed-harmonic"), {"motor.rotor_inertia": 3.5e-5, "harmonic_drive.coulomb_torque":
                                                      0.0598, "harmonic_drive.hysteresis_coeff": 114.0})
    opts = check_options("torque_twist", {"period": 4.0, "cycles": 1}, "test")
    notes = []
    auto = synthesize("torque_twist", opts, sticky, tmp_path / "auto.csv", say=notes.append)
    two = synthesize("torque_twist", opts, with_overrides(sticky, {"solver.substeps": 2}), tmp_path / "two.csv")
    assert np.array_equal(auto["flexspline_torque"], two["flexspline_torque"])
    assert len(notes) == 1 and "2 steps per tick" in notes[0], notes
    run_p = with_overrides(sticky, {"setup.mode": "torque", "setup.locked_gimbal": True,
                                    "scenario.input_table": str(tmp_path / "two.csv"), "scenario.duration": 4.0})
    steps, changes, _ = record_substeps(run_p, ["flexspline_torque"])
    assert steps == 2 and changes[0] > 10.0 and changes[1] < 1e-2, changes
    seed = with_overrides(run_p, {"motor.rotor_inertia": 5e-5, "harmonic_drive.coulomb_torque": 0.046,
                                  "harmonic_drive.hysteresis_coeff": 76.0})
    steps, changes, _ = record_substeps(seed, ["flexspline_torque"])
    assert steps == 1 and changes == [changes[0]] and changes[0] < 1.0, changes
