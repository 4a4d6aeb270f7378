"""Pointing metrics against closed forms: known errors give known APE, MPE, RPE, PDE, jitter and settling.

The sampled windows are W samples wide, so the closed forms are written for
the discrete window: its samples span (W − 1)·dt and its mean of a sinusoid is
the Dirichlet kernel sin(W·ω·dt/2)/(W·sin(ω·dt/2)).  Window placements are
one sample apart, which leaves the worst case within (ω·dt)² of the
continuous maximum over the placement.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcmg.analysis import pointing

FS = 1000.0
T = np.arange(0.0, 40.0, 1.0 / FS)
T_SHORT = np.arange(0.0, 12.0, 1.0 / FS)


def _dirichlet(w: int, omega: float) -> float:
    dt = 1.0 / FS
    return math.sin(w * omega * dt / 2.0) / (w * math.sin(omega * dt / 2.0))


@pytest.mark.parametrize("f_dt", [0.05, 0.25, 0.5, 0.8, 1.0])
def test_rpe_of_a_sinusoid(f_dt):
    """Worst case over the window's placement: A·√(1 − 2·s·cos b + s²), b the half-span, s the window's
    mean factor (the deviation is largest at the window's edge with the mean on the other side); the
    centred statistic is A·(1 − s) at the crest."""
    a, f = 2.0e-4, 0.5
    win = f_dt / f
    r = pointing.rpe(a * np.sin(2 * np.pi * f * T), FS, win, confidence=100.0)
    w = r["window_samples"]
    omega = 2 * np.pi * f
    s = _dirichlet(w, omega)
    b = omega * (w - 1) / FS / 2.0
    worst = a * math.sqrt(1.0 - 2.0 * s * math.cos(b) + s * s)
    # One-sample placement steps: the maximum over placements is within (ω·dt)²/2 ≈ 5e-6 of the continuous one.
    assert r["max"] == pytest.approx(worst, rel=1e-5)
    # The centred statistic of an even window averages the windows half a sample to either side, so its
    # mean factor is s·cos(ω·dt/2).
    s_c = s * math.cos(omega / FS / 2.0) if w % 2 == 0 else s
    assert r["percentile"] == pytest.approx(a * abs(1.0 - s_c), rel=1e-5, abs=1e-12)
    # The same error as a vector along one axis gives the same worst case.
    if f_dt <= 0.25:
        v = np.zeros((T_SHORT.size, 3))
        v[:, 1] = a * np.sin(2 * np.pi * f * T_SHORT)
        short = pointing.rpe(a * np.sin(2 * np.pi * f * T_SHORT), FS, win)["max"]
        assert pointing.rpe(v, FS, win)["max"] == pytest.approx(short, rel=1e-12)
    # RPE can exceed the amplitude (a window whose mean is on the other side): at fΔt = 0.5 it is 1.185·A.
    if f_dt == 0.5:
        assert r["max"] / a == pytest.approx(math.sqrt(1.0 + 4.0 / math.pi**2), rel=2e-3)


def test_mpe_and_ape_of_a_bias_plus_sinusoid():
    bias, a, f = 1.0e-4, 3.0e-4, 0.2
    e = bias + a * np.sin(2 * np.pi * f * T)
    m = pointing.mpe(e, FS, 1.5)
    assert m["max"] == pytest.approx(bias + a * _dirichlet(m["window_samples"], 2 * np.pi * f), rel=1e-6)
    ap = pointing.ape(e, confidence=100.0)
    assert ap["max"] == pytest.approx(bias + a, rel=1e-6)
    # RMS of b + a·sin over whole periods: √(b² + a²/2).
    assert ap["rms"] == pytest.approx(math.sqrt(bias**2 + a**2 / 2.0), rel=1e-6)
    # A vector error: APE is the norm.
    v = np.stack([e, e, np.zeros_like(e)], axis=1)
    assert pointing.ape(v, confidence=100.0)["max"] == pytest.approx(math.sqrt(2.0) * (bias + a), rel=1e-6)


def test_pde_of_a_drift():
    """A drift r·t: the means of two windows Δt_s apart differ by r·Δt_s whatever the window."""
    r = 2.0e-6
    for window in (0.5, 2.0):
        d = pointing.pde(r * T, FS, window, 5.0)
        assert d["max"] == pytest.approx(r * 5.0, rel=1e-9)
    assert pointing.pde(r * T, FS, 30.0, 20.0)["max"] is None   # window + separation beyond the series


def test_settling_time_of_an_exponential():
    a, tau, thr = 3.0e-3, 2.0, 1.0e-5
    t_s = pointing.settling_time(T, a * np.exp(-T / tau), thr)
    assert t_s == pytest.approx(tau * math.log(a / thr), abs=1.0 / FS)
    # Measured from a later start, and never settling.
    assert pointing.settling_time(T, a * np.exp(-T / tau), thr, after=5.0) == pytest.approx(
        tau * math.log(a / thr) - 5.0, abs=1.0 / FS)
    assert pointing.settling_time(T, np.full(T.size, 1.0), thr) is None


def test_rate_stability_finds_the_jitter_line():
    a, f = 5.0e-6, 7.25
    rate = np.zeros((T_SHORT.size, 3))
    rate[:, 2] = a * np.sin(2 * np.pi * f * T_SHORT)
    rs = pointing.rate_stability(rate, FS, 1.0)
    # 12 s at 1 kHz: 1/12 Hz bins, 7.25 Hz on a bin (87 periods), so the Hann-windowed spectrum reads the
    # amplitude.
    assert rs["peak_frequency"] == pytest.approx(f, abs=1.0 / 12.0)
    assert rs["peak_amplitude"] == pytest.approx(a, rel=1e-6)
    # 7.25 periods in the 1 s window leave a window mean of a quarter period: the RPE is close to the amplitude.
    assert a <= rs["max"] <= 1.2 * a


def test_torque_error_and_singularity_summary():
    cmd = np.stack([np.sin(T), np.cos(T), np.zeros_like(T)], axis=1)
    err = 0.01 * np.stack([np.ones_like(T), np.zeros_like(T), np.zeros_like(T)], axis=1)
    te = pointing.torque_error(cmd + err, cmd)
    assert te["rms"] == pytest.approx(0.01) and te["max"] == pytest.approx(0.01)
    assert te["relative_rms"] == pytest.approx(0.01, rel=1e-9)
    assert te["rms_axes"] == pytest.approx([0.01, 0.0, 0.0])
    m = 0.5 + 0.4 * np.cos(2 * np.pi * T / 40.0)
    s = pointing.singularity_summary(T, m, 0.3)
    assert s["min"] == pytest.approx(0.1, abs=1e-6) and s["min_time"] == pytest.approx(20.0, abs=1e-3)
    # m < 0.3 where cos(2πt/40) < −0.5: a third of the period.
    assert s["time_below"] == pytest.approx(40.0 / 3.0, abs=2.0 / FS)


def test_windows_longer_than_the_series_are_refused():
    with pytest.raises(ValueError, match="longer than the series"):
        pointing.rpe(np.zeros(10), FS, 1.0)
