"""The noise model of the identification's intervals, on linear regressions whose answer is known.

Each record is y = Xβ + ε over two signals of different noise and, for the coloured case, AR(1)
noise ε_t = φε_{t−1} + u_t: a weighted least-squares estimate with deliberately wrong weights
(one for both signals), its 95 % statistical interval from :func:`noise_model`, over many seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal, stats

from identify_helpers import ar1_series, record, truth_params, write_spec
from sgcmg.analysis import fitting
from sgcmg.analysis.fitting import (
    ARFit,
    ar_fit,
    ar_model,
    coefficient_dof,
    correlated_gram,
    debiased,
    expected_residual_autocovariance,
    ljung_box,
    lowpass_decimate,
    noise_choice,
    noise_gain,
    noise_model,
    processing_correlation,
    residual_trend,
    sample_autocovariance,
    toeplitz_apply,
    white_explains,
    white_noise_level,
    whiteness,
)
from sgcmg.models.sensors import encoder_lsb
from sgcmg.sim.records import write_columns
from sgcmg.studies.identify.estimation import Problem
from sgcmg.studies.identify.model import ExperimentModel
from sgcmg.studies.identify.records import load_record
from sgcmg.studies.identify.spec import load_spec

#: Seeds of the coverage Monte Carlo: with a 95 % interval the count inside is binomial(400, 0.95),
#: standard deviation 4.4; the band below is ±3.5 of them (a false failure about once in 2000 runs).
SEEDS = 400
TOLERANCE = 3.5 * math.sqrt(0.95 * 0.05 / SEEDS)




def _monte_carlo(phi, n=300):
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 1.0, n)
    # Two signals, each depending on both parameters, with noise 0.05 and 0.5: the parameter b is
    # seen mostly by the noisier one.
    X1 = np.column_stack([np.ones(n), np.sin(2 * np.pi * t)])
    X2 = np.column_stack([0.3 * t, np.cos(3 * np.pi * t)])
    X = np.vstack([X1, X2])
    beta = np.array([1.0, -2.0])
    groups = [slice(0, n), slice(n, 2 * n)]
    est, se, covered, q = [], [], 0, []
    for _ in range(SEEDS):
        noise = np.concatenate([ar1_series(rng, n, phi, 0.05), ar1_series(rng, n, phi, 0.5)])
        y = X @ beta + noise
        b = np.linalg.lstsq(X, y, rcond=None)[0]
        nm = noise_model(-X, y - X @ b, groups)     # the Jacobian of y − Xb is −X
        s = np.sqrt(np.diag(nm.covariance))
        covered += int(abs(b[1] - beta[1]) <= nm.quantile * s[1])
        est.append(b[1])
        se.append(s[1])
        q.append(nm.quantile)
    return covered / SEEDS, float(np.std(est)), float(np.mean(se)), q


@pytest.mark.parametrize("phi", [0.0, 0.7])
def test_statistical_interval_covers_the_truth_at_its_level(phi):
    """White and AR(1) noise (φ = 0.7, effective sample size 18 % of the samples): the 95 % interval
    covers the truth in 95 % ± 3.8 % of 400 records, and the standard error matches the spread of the
    estimates within 20 % (the interval would cover ~70 % if the AR(1) correction were missing)."""
    frac, spread, mean_se, q = _monte_carlo(phi)
    assert abs(frac - 0.95) <= TOLERANCE, frac
    assert 0.8 < mean_se / spread < 1.2, (mean_se, spread)
    if phi:
        # Effective samples 2·300·0.3/1.7 ≈ 106: the t quantile is above the normal's.
        assert np.median(q) > stats.norm.ppf(0.975) + 0.005


@pytest.mark.parametrize("n, lags", [(60, 60), (60, 5), (400, 400), (400, 90)])
@pytest.mark.parametrize("fft_lags", [0, None, 10**9])
def test_correlated_gram_and_product_are_the_toeplitz_form(n, lags, fft_lags):
    """Against the dense R, by FFT (fft_lags 0), lag by lag (10⁹) and as chosen (FFT beyond 64 lags); ρ to lag K,
    zero beyond."""
    rng = np.random.default_rng(2)
    J = rng.normal(size=(n, 3))
    rho = 0.97 ** np.arange(lags)
    k = np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    R = np.where(k < lags, np.concatenate([rho, np.zeros(n)])[np.minimum(k, n)], 0.0)
    scale = np.abs(R @ J).max()
    assert np.allclose(toeplitz_apply(rho, J, fft_lags), R @ J, rtol=1e-12, atol=1e-12 * scale)
    assert np.allclose(toeplitz_apply(rho, J[:, 0], fft_lags), R @ J[:, 0], rtol=1e-12, atol=1e-12 * scale)
    dense = J.T @ R @ J
    got = correlated_gram(J, rho, fft_lags)
    assert np.allclose(got, dense, rtol=1e-12, atol=1e-12 * np.abs(dense).max()) and np.array_equal(got, got.T)


def test_ar_fit_of_an_ar1_series_and_of_white_noise():
    """An AR(1) of φ = 0.7 on 4000 samples: order 1 (BIC), φ within 0.03 (its standard error is 0.011),
    the model's autocorrelations φᵏ and the long-run factor (1 + φ)/(1 − φ) = 5.67 within 15 %."""
    rng = np.random.default_rng(3)
    fit = ar_fit(ar1_series(rng, 4000, 0.7, 1.0))
    assert fit.coefficients.size == 1 and fit.coefficients[0] == pytest.approx(0.7, abs=0.03)
    assert fit.rho[3] == pytest.approx(fit.coefficients[0] ** 3, rel=1e-9)
    assert fit.variance_factor == pytest.approx(1.7 / 0.3, rel=0.15)
    white = ar_fit(rng.normal(size=4000))
    assert white.coefficients.size == 0 and white.variance_factor == 1.0


def test_ar_fit_keeps_the_least_order_it_is_asked_for():
    """White noise: BIC takes order 0, and order 1 where that is the least allowed (the noise model's
    MIN_AR_ORDER), its coefficient near 0 (standard error 1/√n = 0.016) and its long-run factor near 1."""
    x = np.random.default_rng(4).normal(size=4000)
    assert ar_fit(x).coefficients.size == 0
    fit = ar_fit(x, min_order=fitting.MIN_AR_ORDER)
    assert fit.coefficients.size == 1 and abs(fit.coefficients[0]) < 0.05
    assert fit.variance_factor == pytest.approx(1.0, abs=0.15)


@pytest.mark.parametrize("phi", [0.3, 0.85])
def test_the_yule_walker_bias_of_ar1_is_minus_two_phi_over_n(phi):
    """The second-order delta method on Bartlett's covariances gives the closed form −2φ/n for AR(1)."""
    assert fitting._yule_walker_bias(np.array([phi])) == pytest.approx([-2.0 * phi], rel=1e-5)


def test_debiased_ar2_coefficients_are_unbiased_where_the_estimates_are_not():
    """4000 series of 100 samples of the AR(2) xₜ = 0.5xₜ₋₁ + 0.3xₜ₋₂ + uₜ, their coefficients from autocovariances
    estimated without bias (Σxₜxₜ₊ₖ/(n − k)): the estimates' mean misses a₂ by −0.019 (13 standard errors of
    the mean); corrected (debiased), both coefficients' means are within 3 standard errors of the truth."""
    rng = np.random.default_rng(6)
    n, a, runs = 100, np.array([0.5, 0.3]), 4000
    u = rng.normal(size=(runs, n + 300))
    x = signal.lfilter([1.0], [1.0, -a[0], -a[1]], u, axis=1)[:, 300:]
    raw, corrected = [], []
    for row in x:
        gamma = np.array([row[k:] @ row[:n - k] / (n - k) for k in range(3)])
        ar = ar_model(gamma / gamma[0], 2, n)
        raw.append(ar.coefficients)
        corrected.append(debiased(ar, n).coefficients)
    raw, corrected = np.array(raw), np.array(corrected)
    se = raw.std(axis=0) / math.sqrt(runs)
    assert raw.mean(axis=0)[1] - a[1] < -8.0 * se[1], raw.mean(axis=0)
    assert np.all(np.abs(corrected.mean(axis=0) - a) < 3.0 * se), (corrected.mean(axis=0), se)


def test_white_noise_passes_ljung_box_and_ar1_fails_it():
    rng = np.random.default_rng(5)
    white = rng.normal(size=500)
    assert ljung_box(white, 10)[1] > 0.01
    coloured = ar1_series(rng, 500, 0.5, 1.0)
    assert ljung_box(coloured, 10)[1] < 1e-6
    # The Q statistic of white noise is χ² with 10 dof: its mean over many series is 10.
    qs = [ljung_box(rng.normal(size=400), 10)[0] for _ in range(300)]
    assert 9.0 < np.mean(qs) < 11.0


def _processed(rng, tau: float, fs: float = 1000.0, cutoff: float = 5.0, seconds: float = 16.0) -> np.ndarray:
    """Unit AR(1) noise of time constant tau (s; 0: white) at fs, through the torque–twist processing."""
    n = int(seconds * fs) + 1
    x = ar1_series(rng, n, math.exp(-1.0 / (fs * tau)), 1.0) if tau else rng.normal(size=n)
    e = lowpass_decimate(x, fs, cutoff)
    return e - e.mean()


@pytest.mark.parametrize("tau", [0.0, 0.5, 2.0])
def test_whiteness_of_processed_noise_rejects_at_about_its_level(tau):
    """White or coloured measurement noise through the low-pass and decimation is what an AR describes once the
    processing's own correlation is filtered out: at p < 1e-3 the test rejects at most 2 % of 200 records (the
    AR's innovations alone, without that filter, reject 3 % of white and 24-28 % of τ = 2 s records of 16 s)."""
    rng = np.random.default_rng(11)
    baseline = processing_correlation(1000.0, 5.0)
    p = np.array([whiteness(_processed(rng, tau), baseline)["p_value"] for _ in range(200)])
    assert np.mean(p < 1e-3) <= 0.02
    # The p-values spread over (0, 1), not piled at 1 as a filter that took the correlation itself would leave.
    assert 0.2 < np.median(p) < 0.8


def test_whiteness_without_the_processing_filter_overstates_correlation_and_an_echo_is_found():
    rng = np.random.default_rng(12)
    baseline = processing_correlation(1000.0, 5.0)
    slow = [_processed(rng, 2.0) for _ in range(100)]
    assert np.mean([whiteness(e)["p_value"] < 1e-3 for e in slow]) >= 0.1
    # A correlation at lag 7 (an echo of the residual, as an unmodelled delay would leave) no AR of order
    # MAX_AR_ORDER takes up: found in nearly every record.
    echo = [e[7:] + 0.6 * e[:-7] for e in (_processed(rng, 0.0) for _ in range(50))]
    assert np.mean([whiteness(e, baseline)["p_value"] < 1e-3 for e in echo]) >= 0.9


@pytest.mark.parametrize("extra", [0.0, 1.0])
def test_an_encoders_count_error_is_known_once_the_motion_is_and_sets_the_interval(extra):
    """A slope fitted to an angle read by an encoder of unit count, moving 40 counts and back in 8 s, the zero's
    position within a count random, and white noise of ``extra`` counts besides: the standard error from the
    count errors of 32 zero positions (``count_errors``, the residual's AR share scaled by what they leave) is
    the estimates' spread over 60 zeros.  The residual's autoregression alone (the count error taken for
    stationary noise) gives half of it without the extra noise, since the count error of the slow turning
    points, where the slope is seen most, passes the low-pass whole."""
    fs, cutoff = 1000.0, 5.0
    u = np.sin(2.0 * math.pi * np.arange(8000) / fs / 8.0)
    J = lowpass_decimate(u, fs, cutoff)[:, None]
    slope = 40.3

    def read(theta, zero):
        return np.floor(theta + zero) - zero

    rng = np.random.default_rng(3)
    zeros = (np.arange(32) + 0.5) / 32
    est, se, se_residual = [], [], []
    for _ in range(60):
        y = lowpass_decimate(read(slope * u, rng.uniform()) + 0.5 + extra * rng.normal(size=u.size), fs, cutoff)
        b = float(J[:, 0] @ y / (J[:, 0] @ J[:, 0]))
        r = y - b * J[:, 0]
        theta = b * u
        q = np.array([lowpass_decimate(read(theta, z) - (theta - 0.5), fs, cutoff) for z in zeros])
        groups = [slice(0, r.size)]
        est.append(b)
        se.append(math.sqrt(noise_model(J, r, groups, count_errors=[q]).covariance[0, 0]))
        se_residual.append(math.sqrt(noise_model(J, r, groups).covariance[0, 0]))
    spread = float(np.std(est, ddof=1))
    assert 0.8 < np.median(se) / spread < 1.25
    if extra == 0.0:
        assert np.median(se_residual) / spread < 0.7


def test_trend_of_a_ramp_is_found_and_of_coloured_noise_is_not_overstated():
    rng = np.random.default_rng(8)
    t = np.linspace(0.0, 10.0, 400)
    ramp = residual_trend(t, 0.05 * t + rng.normal(0.0, 0.1, t.size))
    assert ramp["p_value"] < 1e-6 and ramp["change"] == pytest.approx(0.5, abs=0.05)
    # AR(1) noise with no trend: the p-value is uniform, so below 0.01 in about 1 % of the series
    # (without the AR(1) inflation about 20 %).
    low = sum(residual_trend(t, ar1_series(rng, t.size, 0.8, 1.0))["p_value"] < 0.01 for _ in range(300))
    assert low <= 12


def test_a_key_seen_by_one_short_correlated_signal_gets_that_signals_degrees_of_freedom():
    """Two signals, each determining one parameter: a long white one (2000 samples) for a, a short AR(1)
    one (40 samples, φ = 0.8, about 4 effective samples) for b.  The pooled degrees of freedom (hundreds)
    give b the normal quantile; Welch–Satterthwaite gives it its own signal's few, its AR coefficient's
    uncertainty included (coefficient_dof), and a wider interval.  Measured over 400 records: pooled
    89.0 %, per key 95.5 % (3.0 degrees of freedom, the floor).  The white signal's key gets about a third
    of its samples, 665: its AR(1) coefficient is estimated too (MIN_AR_ORDER), and for white noise
    Var(ln v) = 2/n + 4/n."""
    rng = np.random.default_rng(5)
    n1, n2, phi = 2000, 40, 0.8
    X = np.zeros((n1 + n2, 2))
    X[:n1, 0] = 1.0
    X[n1:, 1] = 1.0
    groups = [slice(0, n1), slice(n1, n1 + n2)]
    covered, covered_pooled, dofs = 0, 0, []
    for _ in range(SEEDS):
        y = np.concatenate([rng.normal(0.0, 0.1, n1), ar1_series(rng, n2, phi, 1.0)])
        b = np.linalg.lstsq(X, y, rcond=None)[0]
        nm = noise_model(-X, y - X @ b, groups)
        se = math.sqrt(nm.covariance[1, 1])
        covered += int(abs(b[1]) <= nm.key_quantile[1] * se)
        covered_pooled += int(abs(b[1]) <= nm.quantile * se)
        dofs.append(nm.key_dof)
    dofs = np.array(dofs)
    assert np.median(dofs[:, 0]) > 500 and np.median(dofs[:, 1]) < 4.5, np.median(dofs, axis=0)
    assert covered_pooled / SEEDS < 0.95 - TOLERANCE, covered_pooled / SEEDS
    assert abs(covered / SEEDS - 0.95) <= TOLERANCE, (covered, covered_pooled)


def test_coefficient_dof_of_a_mean_under_ar1_noise_is_the_delta_methods_closed_form():
    """The mean of n samples of AR(1) noise: its variance is σ_u²/(1 − φ)²/n for n(1 − φ) large, so
    Var(ln v) = 2/ν_u + (2/(1 − φ))²·(1 − φ²)/n, and the share's degrees of freedom are 2/Var(ln v).  A
    parameter the group does not see keeps ν_u; white noise and a known correlation add nothing; no share
    falls below MIN_COEFFICIENT_DOF unless its own ν_u does."""
    n, phi, nu_u = 4000, 0.6, 500.0
    ar = ar_model(np.array([1.0, phi]), 1, n)
    J = np.column_stack([-np.ones(n), np.zeros(n)])
    J[0, 1] = 1.0               # a second parameter that only the first sample sees, weakly
    bread = np.diag([1.0 / n, 1.0])
    want = 2.0 / (2.0 / nu_u + (2.0 / (1.0 - phi)) ** 2 * (1.0 - phi * phi) / n)
    got = coefficient_dof(J, bread, ar, n, nu_u)
    assert got[0] == pytest.approx(want, rel=2e-3), (got, want)
    J[0, 1] = 0.0
    assert coefficient_dof(J, bread, ar, n, nu_u)[1] == nu_u
    white = ar_model(np.array([1.0, 0.0]), 0, n)
    assert np.all(coefficient_dof(J, bread, white, n, nu_u) == nu_u)
    known = ARFit(ar.coefficients, ar.rho, ar.variance_factor, processing=True)
    assert np.all(coefficient_dof(J, bread, known, n, nu_u) == nu_u)
    short = ar_model(np.array([1.0, 0.95]), 1, 30)
    J = -np.ones((30, 1))
    assert coefficient_dof(J, np.array([[1.0 / 30]]), short, 30, 8.0)[0] == fitting.MIN_COEFFICIENT_DOF
    assert coefficient_dof(J, np.array([[1.0 / 30]]), short, 30, 2.0)[0] == 2.0


def _toeplitz(rho, n):
    return np.array([[rho[abs(i - j)] if abs(i - j) < rho.size else 0.0 for j in range(n)] for i in range(n)])


def test_expected_residual_autocovariance_is_the_dense_projection():
    """Two groups of different AR noise, columns shared between them: the lag sums of
    (I − H)Σ(I − H), formed densely, over each group's block."""
    rng = np.random.default_rng(2)
    n1, n2 = 60, 45
    J = rng.normal(size=(n1 + n2, 3))
    groups = [slice(0, n1), slice(n1, n1 + n2)]
    noise = [(0.7, ARFit(np.array([0.8]), 0.8 ** np.arange(n1), 9.0)),
             (2.5, ARFit(np.array([0.5, -0.3]), fitting.ar_model(np.array([1.0, 0.38, -0.11]), 2, n2).rho, 1.0))]
    sigma = np.zeros((n1 + n2, n1 + n2))
    for g, (var, ar) in zip(groups, noise):
        sigma[g, g] = var * _toeplitz(ar.rho, g.stop - g.start)
    P = np.eye(n1 + n2) - J @ np.linalg.inv(J.T @ J) @ J.T
    E = P @ sigma @ P
    got = expected_residual_autocovariance(J, groups, noise, [3, 2])
    for g, lags, row in zip(groups, (3, 2), got):
        block = E[g, g]
        want = [np.trace(block, offset=k) / block.shape[0] for k in range(lags + 1)]
        assert np.allclose(row, want, rtol=1e-12, atol=1e-14), (row, want)


def _offset_slope_branch_coverage(n, phi, seeds=SEEDS):
    """Coverage of the 95 % intervals of an offset, a slope and a square wave fitted to AR(1) noise."""
    rng = np.random.default_rng(3)
    X = np.column_stack([np.ones(n), np.linspace(-1.0, 1.0, n), np.sign(np.sin(2 * np.pi * np.linspace(0, 2, n)))])
    covered = np.zeros(3)
    for _ in range(seeds):
        y = ar1_series(rng, n, phi, 1.0)
        b = np.linalg.lstsq(X, y, rcond=None)[0]
        nm = noise_model(-X, y - X @ b, [slice(0, n)])
        covered += np.abs(b) <= nm.key_quantile * np.sqrt(np.diag(nm.covariance))
    return covered / seeds


@pytest.mark.parametrize("phi, least", [(0.5, 0.95 - TOLERANCE), (0.85, 0.89)])
def test_fifty_correlated_samples_cover_with_the_ar_unbiased_and_no_white_pretest(phi, least):
    """50 samples of AR(1) noise under an offset, a slope and a square wave (about 17 and 4 effective samples).
    Measured over 400 records: φ = 0.5, 94-95 % (90-91 % where BIC may take order 0); φ = 0.85, 91, 94 and
    96 % (87, 93 and 95 % with order 0 offered and the AR's small-sample bias left in, median lag-1 0.805)."""
    covered = _offset_slope_branch_coverage(50, phi)
    assert np.all(covered >= least), covered


def test_projection_correction_restores_coverage_on_short_correlated_records(monkeypatch):
    """100 samples of AR(1) noise (φ = 0.85, about 8 effective samples) under an offset, a slope and a square
    wave: the residual, projected off the columns, looks whiter and smaller than the noise.  Its AR model alone
    covers the truth 86-89 % of the time; corrected for the projection (projected_noise), 94-96 % (92-93 % with
    the effective sample size alone as the degrees of freedom, without coefficient_dof)."""
    corrected = _offset_slope_branch_coverage(100, 0.85)
    monkeypatch.setattr(fitting, "PROJECTION_ROUNDS", 0)
    raw = _offset_slope_branch_coverage(100, 0.85)
    assert np.all(corrected >= 0.89), corrected
    assert np.all(corrected - raw >= 0.05), (corrected, raw)


def test_processing_correlation_is_that_of_processed_white_noise():
    """The autocorrelation of white noise low-passed at 5 Hz from 1 kHz and decimated, over 400 records of 4 s
    (51 samples each), against processing_correlation: lags 1-3 within 0.02 (their spread over 400 records is
    about 0.007), and the variance of the mean within 15 % of σ²·(1 + 2Σρₖ)/n."""
    rng = np.random.default_rng(4)
    rho = processing_correlation(1000.0, 5.0)
    acc, means, var = np.zeros(4), [], []
    for _ in range(SEEDS):
        y = lowpass_decimate(rng.normal(0.0, 1.0, 4001), 1000.0, 5.0)
        c = sample_autocovariance(y, 3)
        acc += c / c[0]
        means.append(y.mean())
        var.append(y.var())
    assert np.allclose(acc[1:] / SEEDS, rho[1:4], atol=0.02), (acc / SEEDS, rho[:4])
    factor = 1.0 + 2.0 * rho[1:].sum()
    assert np.var(means) == pytest.approx(np.mean(var) * factor / y.size, rel=0.15)
    # A central-difference rate of white noise without the low-pass: −1/2 at lag 2, nothing else.
    assert np.allclose(processing_correlation(1000.0, 600.0, differentiate=True)[:3], [1.0, 0.0, -0.5])


def test_noise_choice_takes_the_processing_for_white_noise_and_the_ar_for_slow_noise():
    """On 51 processed samples the AR's long-run variance factor of white noise ranges 0.5-2 (true 1.39): the
    processing's own correlation is chosen for white measurement noise, the AR for a slow AR(1) (τ = 0.5 s);
    and the 95 % interval of a mean under white noise then covers at its level."""
    rng = np.random.default_rng(7)
    base = processing_correlation(1000.0, 5.0)
    white, slow, covered = 0, 0, 0
    for _ in range(SEEDS):
        y = lowpass_decimate(rng.normal(0.0, 1.0, 4001), 1000.0, 5.0)
        X = np.column_stack([np.ones(y.size), np.linspace(-1.0, 1.0, y.size)])
        b = np.linalg.lstsq(X, y, rcond=None)[0]
        r = y - X @ b
        white += noise_choice(r, base)[1]
        nm = noise_model(-X, r, [slice(0, y.size)], baselines=[base])
        covered += int(abs(b[0]) <= nm.key_quantile[0] * math.sqrt(nm.covariance[0, 0]))
        z = lowpass_decimate(ar1_series(rng, 4001, math.exp(-1e-3 / 0.5), 1.0), 1000.0, 5.0)
        slow += noise_choice(z - z.mean(), base)[1]
    assert white / SEEDS > 0.9 and slow / SEEDS < 0.1, (white, slow)
    assert abs(covered / SEEDS - 0.95) <= TOLERANCE, covered / SEEDS


def _correlation_model(X, r, base, **white_level) -> str:
    """Which correlation the noise model takes for a one-group residual r of the columns X."""
    return noise_model(-X, r, [slice(0, r.size)], baselines=[base], **white_level).groups[0]["correlation"]


def test_the_processing_baseline_is_refused_where_the_records_white_noise_cannot_explain_the_residual():
    """Raw records of 4 s at 1 kHz, low-passed at 5 Hz (51 samples) and fitted with a mean and a slope: white
    noise's residual is explained by the white level its raw samples show (all but the test's 0.1 %), a slow
    AR(1) of the same raw variance (τ = 0.5 s), whose sample-to-sample level is 27 times smaller, is not; and
    the noise model, given that level, then describes the slow noise by its AR even where the baseline's BIC
    would be the lower (a residual that happens to look like processed white noise)."""
    rng = np.random.default_rng(5)
    base, gain = processing_correlation(1000.0, 5.0), noise_gain(1000.0, 5.0)
    X = np.column_stack([np.ones(51), np.linspace(-1.0, 1.0, 51)])
    white, slow, taken_without, taken_with = 0, 0, 0, 0
    for _ in range(SEEDS):
        raw = rng.normal(0.0, 1.0, 4001)
        y = lowpass_decimate(raw, 1000.0, 5.0)
        r = y - X @ np.linalg.lstsq(X, y, rcond=None)[0]
        assert white_noise_level(raw) == pytest.approx(1.0, rel=0.1)
        white += white_explains(r, 2.0, (white_noise_level(raw) * gain) ** 2, base)
        raw = ar1_series(rng, 4001, math.exp(-1e-3 / 0.5), 1.0)
        z = lowpass_decimate(raw, 1000.0, 5.0)
        r = z - X @ np.linalg.lstsq(X, z, rcond=None)[0]
        level = (white_noise_level(raw) * gain) ** 2
        slow += white_explains(r, 2.0, level, base)
        taken_without += _correlation_model(X, r, base) == "processing"
        taken_with += _correlation_model(X, r, base, white_variances=[level]) == "processing"
    assert white >= 0.99 * SEEDS and slow == 0, (white, slow)
    assert taken_without > 0 and taken_with == 0, (taken_without, taken_with)


@pytest.mark.parametrize("rate", [1000.0, 300.0])
def test_the_replays_logged_angle_is_at_the_records_times_and_gives_its_count_errors(tmp_path, rate):
    """At a record rate the current loop's does not divide (300 Hz of 20 kHz), the replay's signals are
    interpolated to the record's times: its logged angle, processed, is the compared signal (not the
    simulation's first samples at its own rate), and the count errors of the 17-bit encoder have the compared
    samples' shape, their mean square near the processed LSB²/12 over the weight's square."""
    p = truth_params(sensors=False)
    path = record(tmp_path, "tw.csv", "torque_twist", p, period=4.0, cycles=1)
    if rate != 1000.0:
        names = path.read_text().splitlines()[0].split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        t = np.arange(0.0, data[-1, 0], 1.0 / rate)
        write_columns(path, t, {k: np.interp(t, data[:, 0], data[:, i]) for i, k in enumerate(names) if k != "t"})
    spec = load_spec(write_spec(tmp_path, [{"kind": "torque_twist", "file": "tw.csv"}]))
    exp = spec.experiments[0]
    m = ExperimentModel(exp, load_record(exp, spec.base, tmp_path), spec.base)
    assert m.interpolate == (rate == 300.0)
    processed, logged = Problem([m], []).simulate([{}], raw=True)[0][0]
    (angle,) = [c for c in m.channels if c.channel.source == "motor_angle"]
    assert logged["motor_angle"].size == m.record.t.size
    assert np.allclose(m._process(logged["motor_angle"], angle.channel), processed["motor_angle"], rtol=0.0,
                       atol=1e-12)
    q = m.count_errors(angle, logged["motor_angle"])
    assert q.shape == (32, int(angle.mask.sum()))
    assert m.count_errors([c for c in m.channels if c is not angle][0], logged["motor_angle"]) is None
    lsb = encoder_lsb(p.sensors.motor_encoder_bits)
    white = lsb / math.sqrt(12.0) * noise_gain(m.record.fs, m.cutoff) / angle.sigma
    assert 0.1 < math.sqrt(np.mean(q * q)) / white < 10.0
