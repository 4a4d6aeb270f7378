"""The fitting helpers: processing that keeps noise statistics known, plateaus, identifiability, covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcmg.analysis.fitting import (
    correlation,
    covariance,
    lowpass_decimate,
    noise_gain,
    noise_model,
    plateaus,
    rate_from_angle,
    select_identifiable,
)
from sgcmg.studies.identify.estimation import consider, larger_move


@pytest.mark.parametrize("cutoff, differentiate", [(5.0, False), (80.0, False), (5.0, True), (80.0, True)])
def test_noise_gain_is_the_processed_standard_deviation_of_white_noise(cutoff, differentiate):
    """σ after the processing = σ·noise_gain, within 3 % (the sampling error of the std of ~1e3-2e4
    nearly independent decimated samples is under 2.5 %); the ends are kept, so end effects count too."""
    x = np.random.default_rng(1).normal(0.0, 1.0, 400_000)
    y = rate_from_angle(x, 1000.0) if differentiate else x
    got = lowpass_decimate(y, 1000.0, cutoff).std()
    assert got == pytest.approx(noise_gain(1000.0, cutoff, differentiate), rel=0.03)


def test_central_difference_rate_of_a_quadratic_is_exact_inside():
    t = np.arange(0.0, 1.0, 0.001)
    r = rate_from_angle(3.0 * t**2 + 2.0 * t, 1000.0)
    assert np.allclose(r[1:-1], 6.0 * t[1:-1] + 2.0, rtol=0, atol=1e-9)


def test_plateaus_of_a_staircase():
    t = np.arange(0.0, 6.0, 0.01)
    cmd = np.select([t < 2.0, t < 2.5, t < 6.0], [0.1, 0.2, -0.1])
    segs = plateaus(t, cmd, min_duration=1.0, settle=0.5)
    assert [s["value"] for s in segs] == [0.1, -0.1]        # the 0.5 s step is too short
    assert segs[0]["t0"] == pytest.approx(1.0) and segs[1]["t0"] == pytest.approx(4.25)


def test_select_identifiable_names_confounded_keys_and_keeps_priority():
    rng = np.random.default_rng(2)
    a, b, c = rng.normal(size=(3, 500))
    J = np.column_stack([a, b, 2.0 * a + 0.5 * b, np.zeros(500), 1e-3 * c])
    kept, dropped = select_identifiable(J, ["a", "b", "sum", "nil", "weak"])
    assert kept == ["a", "b"]
    assert dropped["sum"]["reason"] == "confounded" and set(dropped["sum"]["with"]) == {"a", "b"}
    assert dropped["nil"]["reason"] == "no effect"
    # 1e-3·‖c‖ ≈ 0.022: a standard error of about 45 times its scale.
    assert dropped["weak"]["reason"] == "undetermined" and dropped["weak"]["std_error"] > 10
    # Priority: of two confounded keys the first given is kept.
    kept, dropped = select_identifiable(np.column_stack([2.0 * a, a]), ["first", "second"])
    assert kept == ["first"] and dropped["second"]["with"] == ["first"]


def test_covariance_is_the_least_squares_covariance_of_a_linear_model():
    """For y = Xβ + ε the Gauss–Newton covariance is s²(XᵀX)⁻¹ exactly, and a Monte Carlo of 400 noisy
    data sets puts the truth inside ±1.96 standard errors in 95 % of them (within 3 binomial standard
    deviations, ±3.3 %)."""
    rng = np.random.default_rng(3)
    X = np.column_stack([np.ones(200), np.linspace(0, 1, 200)])
    beta = np.array([1.0, -2.0])
    inside = 0
    for _ in range(400):
        y = X @ beta + rng.normal(0.0, 0.3, 200)
        est = np.linalg.lstsq(X, y, rcond=None)[0]
        r = y - X @ est
        cov, s2 = covariance(-X, r)   # the Jacobian of the residual y − Xβ is −X
        assert np.allclose(cov, s2 * np.linalg.inv(X.T @ X))
        se = np.sqrt(np.diag(cov))
        inside += int(np.all(np.abs(est - beta) <= 1.959964 * se))
    frac = inside / 400
    # Both intervals at once cover with probability ≥ 0.95² = 0.9025 and ≤ 0.95.
    assert 0.9025 - 0.045 <= frac <= 0.95 + 0.033


def test_consider_covariance_accounts_for_a_key_held_at_a_wrong_prior():
    """y = a·x + b·w with b held at its prior: the estimate of a moves by S = (xᵀx)⁻¹xᵀw per unit of b's
    error, and the consider variance adds u²·S² — with b off by u, the interval must cover the bias."""
    rng = np.random.default_rng(4)
    x = rng.normal(size=300)
    w = 0.6 * x + 0.8 * rng.normal(size=300)
    Jk, Jh = x[:, None], w[:, None]
    S = float(x @ w / (x @ x))
    cov = np.array([[1e-6]])
    widened = consider(cov, Jk, Jh, 0.3)
    assert widened[0, 0] == pytest.approx(1e-6 + 0.09 * S * S)
    assert consider(cov, Jk, np.zeros((300, 0)), 0.3) is cov


def test_a_sign_band_counts_the_side_that_moves_the_estimates_more():
    """Two one-sided residual changes of a held choice, one moving the estimates (a, b) by (0.1, 0) and the other
    by (0, −3), with standard errors 1 and 2: the term is the second's S·Sᵀ = diag(0, 9), whichever side comes
    first; the half difference, (0.05, 1.5), would understate the larger move by half."""
    rng = np.random.default_rng(6)
    Jk = rng.normal(size=(300, 2))
    small, large = Jk @ np.array([-0.1, 0.0]), Jk @ np.array([0.0, 3.0])
    cov = np.diag([1.0, 4.0])
    for sides in ((small, large), (large, small)):
        assert larger_move(cov, Jk, sides) == pytest.approx(np.diag([0.0, 9.0]), abs=1e-12)
    assert larger_move(cov, Jk, (small,)) == pytest.approx(np.diag([0.01, 0.0]), abs=1e-12)


def test_correlation_of_a_covariance():
    c = correlation(np.array([[4.0, 1.0], [1.0, 1.0]]))
    assert c[0, 1] == pytest.approx(0.5) and c[0, 0] == 1.0 and math.isclose(c[1, 1], 1.0)


def test_noise_model_covariance_follows_a_columns_scale_however_small():
    """Scaling a key by c scales its column by c and its variance by 1/c²: the covariance of the noise model is
    the same statement in other units, for c = 1e-14 as for 1 (a key scaled by an estimate near 0).  The
    pseudo-inverse still drops a column that depends on the others (the third, the sum of the first two)."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(400, 3))
    r = rng.normal(size=400)
    r -= J @ np.linalg.lstsq(J, r, rcond=None)[0]
    base = noise_model(J, r, [slice(0, 400)]).covariance
    for c in (1e-14, 1e8):
        scaled = noise_model(J * np.array([1.0, c, 1.0]), r, [slice(0, 400)]).covariance
        back = scaled * np.outer([1.0, c, 1.0], [1.0, c, 1.0])
        assert np.allclose(back, base, rtol=1e-8, atol=0.0), (c, back, base)
    dependent = np.column_stack([J[:, 0], J[:, 1], J[:, 0] + J[:, 1]])
    cov = noise_model(dependent, r, [slice(0, 400)]).covariance
    assert np.linalg.matrix_rank(cov) == 2
