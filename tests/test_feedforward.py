"""Model-based feedforward in the speed loop: friction at the commanded rate, anti-cogging at the encoder angle."""

import math

import numpy as np
import pytest

import sgcmg
from sgcmg.params import preset, with_overrides
from sgcmg.sim import layout as L
from sgcmg.sim.kernel import feedforward_current
from sgcmg.sim.pack import pack_params


def test_friction_feedforward_is_the_v6_torque_balance():
    # Seed geared drive at 2 deg/s, gain 1: (T_fp + T_fh + (2·K_c + K_v·δ̇)/N)/K_t (parameters.md V5, V6).
    p = with_overrides(preset("seed-harmonic"), {"compensation.friction_feedforward": 1.0,
                                                  "motor.cogging_torque": 0.0})
    w_g = math.radians(2.0)
    w_m = 120.0 * w_g
    t_fp = 2e-3 + 1e-5 * w_m
    t_fh = 0.046 + (0.03 - 0.046) * math.exp(-w_m / 0.1) + 2e-4 * w_m
    t_fg = 2 * 0.3 + 0.05 * w_g
    expected = (t_fp + t_fh + t_fg / 120.0) / 0.3
    i_ff = feedforward_current(np.zeros(7), pack_params(p), w_g)
    assert i_ff == pytest.approx(expected, rel=1e-12)
    # Odd in the command, and scaled by the gain.
    assert feedforward_current(np.zeros(7), pack_params(p), -w_g) == pytest.approx(-expected, rel=1e-12)
    half = with_overrides(p, {"compensation.friction_feedforward": 0.5})
    assert feedforward_current(np.zeros(7), pack_params(half), w_g) == pytest.approx(0.5 * expected, rel=1e-12)


def test_anticogging_cancels_the_cogging_torque_at_the_encoder_angle():
    p = with_overrides(preset("seed-harmonic"), {"compensation.cogging_feedforward": 1.0,
                                                  "sensors.motor_encoder_bits": 0})
    theta = 0.0123
    x = np.zeros(7)
    x[L.X_MOTOR_ANGLE] = theta
    i_ff = feedforward_current(x, pack_params(p), 0.0)
    # −A·sin(n·θ)/K_t with A = 0.006 N·m, n = 24, K_t = 0.30 N·m/A (the preset's cogging).
    assert i_ff == pytest.approx(-0.006 * math.sin(24 * theta) / 0.3, rel=1e-12)


def _metrics(overrides, scenario, duration):
    p = with_overrides(preset("seed-harmonic"), {"scenario.name": scenario, **overrides})
    return sgcmg.simulate(p, duration=duration).metrics(linear=False)


def test_anticogging_with_a_10_percent_calibration_error_removes_the_resonance_excitation():
    # The 16 Hz line at 2 deg/s is the geared motor's cogging on the lightly damped mode; cancelling
    # 90 % of it must cut the high-frequency error by about 1/(1 − 0.9), at least 5x, leaving the
    # low-frequency error within 10 %.
    plain = _metrics({}, "constant", 10.0)
    ff = _metrics({"compensation.cogging_feedforward": 0.9}, "constant", 10.0)
    assert ff["rate_error_highfreq_rms"] < plain["rate_error_highfreq_rms"] / 5
    assert ff["rate_error_lowfreq_rms"] <= 1.1 * plain["rate_error_lowfreq_rms"]


def test_friction_feedforward_shrinks_the_zero_crossing_error():
    plain = _metrics({}, "sine", 12.0)
    ff = _metrics({"compensation.friction_feedforward": 1.0}, "sine", 12.0)
    assert ff["zero_crossing_error_max"] < 0.5 * plain["zero_crossing_error_max"]
