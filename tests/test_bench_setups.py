"""The bench set-ups in the simulator: input tables held sample to sample, torque mode, the locked gimbal,
and the sensor model of records; each against a closed form or an exact expectation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sgcmg
from sgcmg.cli import main
from sgcmg.models.harmonic_drive import loaded_twist
from sgcmg.params import ParameterError, preset, with_overrides
from sgcmg.sim.records import bench_record, hold, read_columns, read_input_table, write_columns


def _table(path, t, **columns):
    write_columns(path, np.asarray(t, dtype=float), {k: np.asarray(v, dtype=float) for k, v in columns.items()})
    return path


def test_hold_is_zero_order_and_exact_at_row_times():
    t = np.array([0.0, 0.1, 0.25])
    v = np.array([1.0, 2.0, 3.0])
    q = np.array([-0.01, 0.0, 0.05, 0.1 - 1e-15, 0.1, 0.2, 0.25, 9.0])
    # A query a rounding below a row's time counts as at the row (speed samples land on row times).
    assert hold(t, v, q).tolist() == [0.0, 1.0, 1.0, 2.0, 2.0, 2.0, 3.0, 3.0]


def test_input_table_command_is_held_between_rows(tmp_path):
    """A step in the table's gimbal_rate_cmd applies from its row to the next, at the speed samples."""
    t = np.arange(0.0, 1.0, 0.01)                 # 100 Hz rows, the speed loop at 2 kHz samples each 20 times
    cmd = np.where(t < 0.5, 0.0, 0.03) + 0.001 * np.arange(t.size)   # a ramp of held values
    path = _table(tmp_path / "in.csv", t, gimbal_rate_cmd=cmd)
    p = with_overrides(preset("seed-harmonic"), {"scenario.input_table": str(path), "scenario.duration": 1.0})
    r = sgcmg.simulate(p)
    rows = read_input_table(path).columns["gimbal_rate_cmd"]   # the values as written (12 digits)
    k = np.minimum((r.t / 0.01 + 1e-9).astype(int), t.size - 1)
    assert np.array_equal(r["gimbal_rate_cmd"], rows[k])   # the saved command is the held row, exactly


def test_input_table_injection_adds_to_the_callable(tmp_path):
    """current_injection from the table and from current_injection= add; i_q* (torque mode) shows both."""
    t = np.arange(0.0, 0.2, 0.001)
    path = _table(tmp_path / "in.csv", t, i_q_cmd=np.full(t.size, 0.3), current_injection=np.full(t.size, 0.1))
    p = with_overrides(preset("seed-harmonic"), {"scenario.input_table": str(path), "scenario.duration": 0.2,
                                                 "setup.mode": "torque", "setup.locked_gimbal": True})
    r = sgcmg.simulate(p, current_injection=lambda tt: 0.05 + 0.0 * tt)
    assert np.allclose(r["iq_ref"][1:], 0.45, rtol=0, atol=1e-12)
    assert np.all(r["gimbal_rate_cmd"] == 0.0)   # torque mode: no rate command


def test_torque_mode_follows_iq_through_the_current_loops_lag(tmp_path):
    """Locked rotor, i_q* stepped to 1 A: the current PI with pole-zero cancellation (K_p = L·ω_ci,
    K_i = R·ω_ci) closes a first-order lag at ω_ci.  Discretely, with the voltage held over each tick
    T, the loop is i[k+1] = i[k]·e^(−RT/L) + u[k]/R·(1 − e^(−RT/L)), u[k] = K_p·e[k] + K_i·T·Σe: the
    kernel agrees with this recursion to 1e-4 A (its RK4 step on the RL circuit is exact to that), and
    the recursion is the lag 1/(1 + s/ω_ci) to within the Euler factor (1 − ω_ci·T) per tick: 63 % of
    the step is reached within one tick of τ = 1/ω_ci."""
    t = np.arange(0.0, 0.05, 0.001)
    path = _table(tmp_path / "in.csv", t, i_q_cmd=np.where(t >= 0.01, 1.0, 0.0))
    p = with_overrides(preset("seed-harmonic"), {
        "scenario.input_table": str(path), "scenario.duration": 0.05, "setup.mode": "torque",
        "setup.locked_gimbal": True, "motor.rotor_inertia": 1e3, "solver.save_rate": 20000.0,
        "harmonic_drive.stiffness": 1e-6, "harmonic_drive.hysteresis_coeff": 0.0, "motor.cogging_torque": 0.0})
    r = sgcmg.simulate(p)
    d, m = p.derived(), p.motor
    T = 1.0 / p.control.current_loop_rate
    decay = math.exp(-m.resistance * T / m.inductance_q)
    i, integral, expected = 0.0, 0.0, []
    for _ in range(int(round(0.02 / T))):
        expected.append(i)
        e = 1.0 - i
        u = d.current_kp * e + integral
        integral += d.current_ki * T * e
        i = i * decay + u / m.resistance * (1.0 - decay)
    after = (r.t >= 0.01 - 1e-12)
    got = r["i_q"][after][:len(expected)]
    assert np.max(np.abs(got - np.array(expected))) < 1e-4
    w_ci = 2 * math.pi * p.control.current_bandwidth
    k63 = int(np.argmax(got >= 1.0 - math.exp(-1.0)))
    assert abs(k63 * T - 1.0 / w_ci) <= T


def test_locked_gimbal_twist_follows_the_loading_branch(tmp_path):
    """Gimbal clamped, i_q ramped slowly with no motor or mesh friction: the flexspline carries the whole
    motor torque T = N·K_t·i_q and the twist follows the loading branch K1·Δθ + K_st·Δθ^α = T
    (models.harmonic_drive.loaded_twist), δ and δ̇ stay 0.  Tolerance 1 % of the twist once it is 1 mrad:
    the motor inertia's share of the torque is J_m·N·Δθ̈ (under 0.1 % of T on this slow raised-cosine
    ramp) and the twist rate is far outside the twist-rate band."""
    t = np.arange(0.0, 2.0, 0.001)
    i_q = 1.5 * 0.5 * (1.0 - np.cos(np.pi * t / 2.0))   # starts with zero slope: no ringing of the locked mode
    path = _table(tmp_path / "in.csv", t, i_q_cmd=i_q)
    p = with_overrides(preset("seed-harmonic"), {
        "scenario.input_table": str(path), "scenario.duration": 2.0, "setup.mode": "torque",
        "setup.locked_gimbal": True, "harmonic_drive.coulomb_torque": 0.0, "harmonic_drive.stribeck_torque": 0.0,
        "motor.coulomb_torque": 0.0, "motor.cogging_torque": 0.0})
    r = sgcmg.simulate(p)
    d, hd = p.derived(), p.harmonic_drive
    torque = d.ratio * d.torque_constant * r["i_q"]
    expected = np.array([loaded_twist(T, hd.stiffness, hd.hysteresis_coeff, hd.hysteresis_exp) for T in torque])
    big = expected > 1e-3
    assert np.max(np.abs(r["twist"][big] / expected[big] - 1.0)) < 0.01
    assert np.all(r["gimbal_angle"] == 0.0) and np.all(r["gimbal_rate"] == 0.0)
    # Not the linear spring: the hysteresis term makes the twist smaller than T/K1 on loading.
    assert np.all(r["twist"][big] < torque[big] / hd.stiffness)


def test_torque_mode_needs_an_input_table_with_iq_cmd(tmp_path):
    with pytest.raises(ParameterError, match="setup.mode"):
        with_overrides(preset("seed-harmonic"), {"setup.mode": "torque"})
    t = np.arange(0.0, 1.0, 0.01)
    path = _table(tmp_path / "in.csv", t, gimbal_rate_cmd=np.zeros(t.size))
    p = with_overrides(preset("seed-harmonic"), {"setup.mode": "torque", "scenario.input_table": str(path)})
    with pytest.raises(ParameterError, match="i_q_cmd"):
        sgcmg.simulate(p, 0.1)


def test_input_table_errors_name_the_line_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,gimbal_rate_cmd\n0,0\n0.1,0\n0.05,0\n", encoding="utf-8")
    with pytest.raises(ParameterError, match=r"line 4: t = 0.05 s is not after"):
        read_input_table(bad)
    bad.write_text("t,gimbal_rate_cmnd\n0,0\n0.1,0\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="did you mean 'gimbal_rate_cmd'"):
        read_input_table(bad)
    bad.write_text("t,gimbal_rate_cmd,i_q_cmd\n0,0,0\n0.1,0,0\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="both"):
        read_input_table(bad)
    bad.write_text("t,i_q\n0,nan\n", encoding="utf-8")
    with pytest.raises(ParameterError, match=r"line 2: 'i_q' = 'nan'"):
        read_columns(bad)


def test_sgcmg_run_with_an_input_table(tmp_path, capsys):
    t = np.arange(0.0, 1.0, 0.001)
    path = _table(tmp_path / "in.csv", t, gimbal_rate_cmd=np.full(t.size, 0.02))
    out = tmp_path / "run"
    rc = main(["run", "--preset", "seed-harmonic", "--set", f"scenario.input_table='{path}'", "--duration", "1",
               "--no-plots", "--quiet", "--out", str(out)])
    assert rc == 0
    text = (out / "params.toml").read_text()
    assert "input_table" in text and str(path) in text


def test_bench_record_quantises_encoders_and_adds_seeded_noise_and_offsets():
    """floor(θ/LSB)·LSB for the angles; i_q and the torque sensor get N(offset, σ²) (mean and standard
    deviation within 4 standard errors of 20 000 samples), drawn again identically from the same seed."""
    n = 20000
    sig = {"motor_angle": np.linspace(0.0, 1.0, n), "gimbal_angle": np.linspace(0.0, 0.01, n),
           "i_q": np.zeros(n), "flexspline_torque": np.zeros(n), "motor_speed": np.ones(n)}
    p = with_overrides(preset("seed-harmonic"), {"sensors.current_noise": 0.01, "sensors.current_offset": 0.05,
                                                 "sensors.torque_noise": 0.2, "sensors.torque_offset": -0.3,
                                                 "sensors.noise_seed": 7})
    rec = bench_record(sig, p)
    lsb = 2 * math.pi / 2**17
    assert np.array_equal(rec["motor_angle"], np.floor(sig["motor_angle"] / lsb) * lsb)
    assert np.all(rec["motor_angle"] <= sig["motor_angle"]) and np.all(sig["motor_angle"] - rec["motor_angle"] < lsb)
    for name, mean, sd in (("i_q", 0.05, 0.01), ("flexspline_torque", -0.3, 0.2)):
        x = rec[name]
        assert abs(x.mean() - mean) < 4 * sd / math.sqrt(n)
        assert abs(x.std() / sd - 1.0) < 4 / math.sqrt(2 * n)
    assert np.array_equal(rec["motor_speed"], sig["motor_speed"])
    again = bench_record(sig, p)
    assert np.array_equal(again["i_q"], rec["i_q"])
    other = bench_record(sig, with_overrides(p, {"sensors.noise_seed": 8}))
    assert not np.array_equal(other["i_q"], rec["i_q"])
    # Off by default: the presets' records are the simulation, encoders quantised.
    clean = bench_record(sig, preset("seed-harmonic"))
    assert np.array_equal(clean["i_q"], sig["i_q"])
