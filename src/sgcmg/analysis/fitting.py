"""Helpers of grey-box identification: comparable signals, steady segments, identifiability, uncertainty.

Everything here works on arrays and Jacobians; what is simulated and fitted
is :mod:`sgcmg.studies.identify`.

* :func:`rate_from_angle`, :func:`lowpass_decimate` and :func:`noise_gain`:
  the same processing applied to a record and to a simulation (central
  differences of angles, a zero-phase low-pass, decimation to the filter's
  band), and what it does to white measurement noise;
* :func:`plateaus`: the segments where a held command stays constant;
* :func:`select_identifiable`: which keys a Jacobian can determine, in a
  priority order (rank-revealing Gram–Schmidt);
* :func:`covariance`, :func:`block_covariance` and :func:`correlation`: the
  Gauss–Newton covariance at an optimum, scaled by the residual variance, and
  its sandwich form robust to residuals correlated in time;
* :func:`noise_model`: the covariance of a weighted least-squares estimate with
  each group's noise (a signal of a record) estimated from its own residuals, as
  an autoregressive process or with the processing's known correlation of white
  noise (:func:`processing_correlation`, :func:`noise_choice`) where the white noise the raw record shows
  (:func:`white_noise_level`) accounts for the residual (:func:`white_explains`), corrected for what
  the fit's projection takes from the residual (:func:`projected_noise`), and the
  Student quantile of its effective sample size;
* :func:`ljung_box`, :func:`whiteness` and :func:`residual_trend`: whether residuals are white (about the
  processing's correlation and an autoregression) and whether they drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats
from scipy.linalg import toeplitz

__all__ = ["rate_from_angle", "lowpass_decimate", "decimation_factor", "noise_gain", "white_noise_level",
           "processing_correlation", "plateaus", "select_identifiable", "covariance", "block_covariance",
           "correlation", "LOWPASS_ORDER", "CONFOUNDED_SINE", "UNDETERMINED_SE", "NoiseModel", "noise_model",
           "projected_noise", "noise_choice", "white_explains", "WHITE_TEST_ALPHA",
           "expected_residual_autocovariance", "ARFit", "ar_fit", "ar_model", "debiased", "sample_autocovariance",
           "correlated_gram", "count_share", "toeplitz_apply", "ljung_box", "whiteness", "WHITENESS_LAGS",
           "residual_trend", "baseline_ar", "MAX_AR_ORDER", "MIN_AR_ORDER", "PROJECTION_ROUNDS", "BASELINE_ORDER"]

#: Order of the Butterworth low-pass run forwards and backwards (zero phase, |H|² = 1/(1 + (f/f_c)^8)).
LOWPASS_ORDER = 4

#: Samples per period of the cutoff kept after filtering: beyond 2.5 f_c the filtered spectrum is
#: below 3 % (|H(2.5 f_c)|² = 1/(1 + 2.5^8)), so the kept samples carry what the filter let through
#: and filtered white noise stays nearly uncorrelated from sample to sample.
SAMPLES_PER_CUTOFF = 2.5

#: A key whose sensitivity lies within this sine of the span of the keys kept before it (an angle
#: under 3°, a correlation above 0.9987: at most 0.25 % of its effect's energy is its own) is
#: confounded with them, however small the noise: so little of a record is left to tell the keys
#: apart that a small difference between the model and the bench would do it instead.
CONFOUNDED_SINE = 0.05

#: A key whose standard error, with the keys before it free, exceeds this fraction of its scale
#: (prior value) is left at its prior: the data cannot determine it.
UNDETERMINED_SE = 0.5


def rate_from_angle(angle: np.ndarray, fs: float) -> np.ndarray:
    """Rate (rad/s) of an angle (rad) sampled at fs (Hz): central differences, one-sided at the ends."""
    return np.gradient(np.asarray(angle, dtype=float), 1.0 / fs)


def decimation_factor(fs: float, cutoff: float) -> int:
    """Samples of fs (Hz) per kept sample after a low-pass at cutoff (Hz): about fs/(2.5·cutoff), at least 1."""
    return max(1, int(fs / (SAMPLES_PER_CUTOFF * cutoff) + 1e-6))   # a rate a rounding below a whole one counts


def lowpass_decimate(x: np.ndarray, fs: float, cutoff: float) -> np.ndarray:
    """x low-passed forwards and backwards at ``cutoff`` (Hz) and kept every :func:`decimation_factor` samples.

    A cutoff at or above 0.45·fs leaves x unfiltered (every sample kept).  The ends are extended by
    their mirror image (even extension), three periods of the cutoff long: an odd extension would
    turn the noise of the end sample into a step that rings through the first and last periods.
    """
    x = np.asarray(x, dtype=float)
    if cutoff >= 0.45 * fs:
        return x.copy()
    sos = signal.butter(LOWPASS_ORDER, cutoff, fs=fs, output="sos")
    pad = min(x.size - 1, int(3 * fs / cutoff))
    y = signal.sosfiltfilt(sos, x, padtype="even", padlen=pad)
    return y[::decimation_factor(fs, cutoff)]


def noise_gain(fs: float, cutoff: float, differentiate: bool = False) -> float:
    """Standard deviation after the processing of unit white noise (per sample) at fs (Hz).

    The processing is :func:`rate_from_angle` (when ``differentiate``, giving
    1/s) followed by :func:`lowpass_decimate`; the gain is the norm of its
    impulse response in the interior of a long record, so a measurement
    noise of σ per sample becomes σ·gain in the compared samples.
    """
    y = _processing_impulse(fs, cutoff, differentiate)
    return float(np.sqrt(np.sum(y * y)))


def white_noise_level(x: np.ndarray) -> float:
    """Per-sample white-noise level of a smooth signal sampled far above its band: the median absolute second
    difference over 0.6745·√6 (a second difference of white noise σ has standard deviation σ·√6, and the median
    of |N(0, s²)| is 0.6745·s), missing samples left out; 0 for fewer than 8 samples."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 8:
        return 0.0
    return float(np.median(np.abs(np.diff(x, 2))) / (0.6745 * math.sqrt(6.0)))


def processing_correlation(fs: float, cutoff: float, differentiate: bool = False) -> np.ndarray:
    """Autocorrelation at lags 0, 1, … of the compared samples of white noise at fs (Hz) after the processing
    of :func:`noise_gain`: the impulse response's autocorrelation at multiples of the decimation, carried
    while above :data:`RHO_CUTOFF`.  The correlation a white measurement noise has in a residual."""
    y = _processing_impulse(fs, cutoff, differentiate)
    q = decimation_factor(fs, cutoff) if cutoff < 0.45 * fs else 1
    energy = float(y @ y)
    rho = [1.0]
    for lag in range(q, y.size, q):
        value = float(y[lag:] @ y[:-lag]) / energy
        if abs(value) < RHO_CUTOFF and abs(rho[-1]) < RHO_CUTOFF:
            break
        rho.append(value)
    return np.asarray(rho)


def _processing_impulse(fs: float, cutoff: float, differentiate: bool) -> np.ndarray:
    """The processing's response to a unit sample in the interior of a long record, at fs."""
    n = int(max(64.0, 40.0 * fs / min(cutoff, 0.45 * fs)))
    n += n % 2
    x = np.zeros(n)
    x[n // 2] = 1.0
    y = rate_from_angle(x, fs) if differentiate else x
    if cutoff < 0.45 * fs:
        sos = signal.butter(LOWPASS_ORDER, cutoff, fs=fs, output="sos")
        y = signal.sosfiltfilt(sos, y, padtype="even", padlen=min(n - 1, int(3 * fs / cutoff)))
    return y


def plateaus(t: np.ndarray, command: np.ndarray, min_duration: float, settle: float = 0.5) -> list[dict]:
    """Segments of a held command that stay constant for at least ``min_duration`` seconds.

    Parameters
    ----------
    t : float[n]
        Times, s, increasing.
    command : float[n]
        The held command (any unit).
    min_duration : float
        Shortest segment kept, s.
    settle : float
        Fraction of each segment left out at its start (the transient after the step).

    Returns
    -------
    list of dict
        ``{"start", "stop"}`` (indices of the kept part, stop exclusive),
        ``"t0", "t1"`` (s) and ``"value"``.
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(command, dtype=float)
    scale = max(float(np.max(np.abs(c))), 1e-300)
    edges = np.flatnonzero(np.abs(np.diff(c)) > 1e-9 * scale) + 1
    bounds = np.concatenate([[0], edges, [c.size]])
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2 or t[b - 1] - t[a] < min_duration:
            continue
        k = a + int(math.ceil(settle * (b - a)))
        out.append({"start": k, "stop": int(b), "t0": float(t[k]), "t1": float(t[b - 1]), "value": float(c[a])})
    return out


def select_identifiable(J: np.ndarray, names: list[str], *, confounded_sine: float = CONFOUNDED_SINE,
                        undetermined_se: float = UNDETERMINED_SE) -> tuple[list[str], dict[str, dict]]:
    """Keys a Jacobian determines, taken in the order given (the first have priority).

    Parameters
    ----------
    J : float[m, p]
        Jacobian of the noise-weighted residuals (dimensionless) with respect
        to the keys scaled by their prior scale, so a column's inverse norm is
        the key's relative standard error if it alone were fitted.
    names : list of str
        The p keys, in priority order.

    Returns
    -------
    kept : list of str
        Keys the data determine, in the given order.
    dropped : dict
        For each other key ``{"reason": "confounded" | "undetermined" |
        "no effect", "with": [keys], "sine": s, "std_error": se}``: its
        column's sine to the span of the keys kept before it and its
        relative standard error with them free.

    Notes
    -----
    Gram–Schmidt in the given order (Golub & Van Loan, *Matrix Computations*,
    4th ed., sec. 5.4.6, subset selection): a key is kept when the part of its
    sensitivity that the keys kept before it cannot produce is at least
    ``confounded_sine`` of the whole, and the key's standard error with them
    free, 1/‖that part‖, is at most ``undetermined_se``.  A key dropped for
    confounding names the kept keys that produce its effect (the largest
    coefficients of its column on theirs).
    """
    J = np.asarray(J, dtype=float)
    kept: list[str] = []
    basis: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    dropped: dict[str, dict] = {}
    for j, name in enumerate(names):
        v = J[:, j]
        norm = float(np.linalg.norm(v))
        if not np.isfinite(norm) or norm == 0.0:
            dropped[name] = {"reason": "no effect", "with": [], "sine": 0.0, "std_error": math.inf}
            continue
        q = v.copy()
        for b in basis:
            q -= (b @ q) * b
        for b in basis:  # a second pass keeps the basis orthogonal to rounding
            q -= (b @ q) * b
        rest = float(np.linalg.norm(q))
        sine = rest / norm
        se = 1.0 / rest if rest > 0 else math.inf
        if sine < confounded_sine and cols:
            coef, *_ = np.linalg.lstsq(np.column_stack(cols), v, rcond=None)
            share = np.abs(coef) * np.array([np.linalg.norm(c) for c in cols])
            order = np.argsort(share)[::-1]
            big = [kept[i] for i in order if share[i] >= 0.2 * share[order[0]]][:3]
            dropped[name] = {"reason": "confounded", "with": big, "sine": sine, "std_error": se}
            continue
        if se > undetermined_se or sine < confounded_sine:
            dropped[name] = {"reason": "undetermined", "with": list(kept), "sine": sine, "std_error": se}
            continue
        kept.append(name)
        cols.append(v)
        basis.append(q / rest)
    return kept, dropped


def covariance(J: np.ndarray, residual: np.ndarray, at_least_weights: bool = False) -> tuple[np.ndarray, float]:
    """Gauss–Newton covariance s²·(JᵀJ)⁻¹ of the parameters at a least-squares optimum.

    ``s² = ‖r‖²/(m − p)`` is the residual variance of the weighted residuals: a
    residual larger than the weights (the model missing part of the record)
    widens the intervals in proportion; with ``at_least_weights`` one smaller
    than them does not narrow them (the weights are the noise the record is
    known to carry).  A singular JᵀJ gives the pseudo-inverse.  Returns
    ``(covariance, s²)``.
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(residual, dtype=float)
    m, p = J.shape
    s2 = float(r @ r) / max(m - p, 1)
    if at_least_weights:
        s2 = max(s2, 1.0)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    keep = sv > sv[0] * 1e-12 if sv.size else sv.astype(bool)
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    return s2 * inv, s2


def block_covariance(J: np.ndarray, residual: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Cluster-robust (sandwich) covariance of the parameters, the residuals grouped in time blocks.

    ``(JᵀJ)⁻¹·(G/(G−1))·Σ_b (J_bᵀr_b)(J_bᵀr_b)ᵀ·(JᵀJ)⁻¹`` over the G blocks b (Liang & Zeger,
    Biometrika 73, 1986): residuals correlated within a block — a model that misses the record
    for a while, the same way in every signal — count as one piece of evidence per block rather
    than one per sample.  For independent residuals it estimates s²·(JᵀJ)⁻¹.
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(residual, dtype=float)
    blocks = np.asarray(blocks)
    ids = np.unique(blocks)
    g = np.array([J[blocks == b].T @ r[blocks == b] for b in ids])
    meat = g.T @ g * (ids.size / max(ids.size - 1, 1))
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    keep = sv > sv[0] * 1e-12 if sv.size else sv.astype(bool)
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    return inv @ meat @ inv


def correlation(cov: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance (zero where a variance is zero)."""
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = cov / np.outer(d, d)
    c = np.nan_to_num(c)
    np.fill_diagonal(c, np.where(d > 0, 1.0, 0.0))
    return c


#: Largest reflection coefficient (partial autocorrelation) the noise model takes: beyond it a residual
#: is a trend rather than noise, and its samples would count as under 1 % of their number.
MAX_REFLECTION = 0.98
#: Highest order of the autoregressive noise model (chosen by BIC): the processing's low-pass alone
#: makes white noise an AR(2)-like series (lag-1 correlation +0.3, lag-2 −0.16 at 2.5 samples per
#: cutoff period).
MAX_AR_ORDER = 5
#: Lowest order of the noise model's autoregression (:func:`noise_choice`).  Order 0, white noise, is not
#: taken by BIC's pre-test: on a short record a correlation the residual hides by chance then goes
#: unmodelled and the interval is too narrow.  On 50 samples of AR(1) noise (φ = 0.5) under an offset, a
#: slope and a square wave the intervals held the truth in 90-91 % of 400 records with order 0 allowed,
#: 94-95 % with order 1 the least; on white noise 93-95 % either way (half-widths over 1.96 of 0.97-1.05
#: times the estimates' spread, against 0.94-1.02).
MIN_AR_ORDER = 1
#: Autocorrelations of the AR model are carried until they fall below this (or to the record's length).
RHO_CUTOFF = 1e-4


def _pinv_gram(J: np.ndarray) -> np.ndarray:
    """(JᵀJ)⁻¹, the pseudo-inverse where JᵀJ is singular (singular values below 1e-12 of the largest).

    The columns are equilibrated to unit norm first, so a key whose scale makes its column small (a key
    at a bound of 0 scaled by its estimate) keeps its variance; only columns that are truly dependent lose
    theirs.  A column of zeros (no effect) gets a variance of 0."""
    norms = np.linalg.norm(J, axis=0)
    d = np.divide(1.0, norms, out=np.zeros_like(norms), where=norms > 0.0)
    _, sv, vt = np.linalg.svd(J * d, full_matrices=False)
    keep = sv > sv[0] * 1e-12 if sv.size else sv.astype(bool)
    return d[:, None] * ((vt[keep].T / sv[keep] ** 2) @ vt[keep]) * d[None, :]


@dataclass
class ARFit:
    """An autoregressive model xₜ = Σᵢ aᵢxₜ₋ᵢ + uₜ of a residual (:func:`ar_fit`).

    Attributes
    ----------
    coefficients : float[p]
        a₁..a_p (p = 0: white).
    rho : float[K + 1]
        The model's autocorrelations at lags 0..K (ρ₀ = 1), K where they fall below
        :data:`RHO_CUTOFF` or the series ends.
    variance_factor : float
        Long-run variance over the variance, 1 + 2Σρₖ = (σ_u²/γ₀)/(1 − Σaᵢ)²: how many samples
        count as one independent one.
    processing : bool
        The correlation is the processing's of white measurement noise (:func:`noise_choice`), not fitted.
    """

    coefficients: np.ndarray
    rho: np.ndarray
    variance_factor: float
    processing: bool = False

    def innovations(self, x: np.ndarray) -> np.ndarray:
        """uₜ = xₜ − Σᵢ aᵢxₜ₋ᵢ for t ≥ p."""
        p = self.coefficients.size
        return signal.lfilter(np.concatenate([[1.0], -self.coefficients]), [1.0], x)[p:] if p else np.asarray(x)


def ar_fit(x: np.ndarray, max_order: int = MAX_AR_ORDER, min_order: int = 0) -> ARFit:
    """The autoregressive model of a residual, its order (``min_order`` to ``max_order``) chosen by BIC.

    Yule–Walker equations solved by the Levinson–Durbin recursion on the autocorrelations about zero
    (the residual's mean is not removed: a constant residual is correlated), each reflection
    coefficient within ±:data:`MAX_REFLECTION`, so the model is stationary; BIC = n·ln σ²_k + k·ln n
    (Schwarz 1978).  The order is at most n/10: fewer than 10 samples give white noise.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    g0 = float(x @ x) / max(n, 1)
    max_order = min(max_order, n // 10)
    if g0 == 0.0 or max_order < 1:
        return ARFit(np.zeros(0), np.ones(1), 1.0)
    r = sample_autocovariance(x, max_order) / g0
    best, best_bic = 0, 0.0   # BIC relative to the white model's n·ln γ₀
    for k, (_, err) in enumerate(_levinson(r, max_order), start=1):
        bic = n * math.log(err) + k * math.log(n)
        if bic < best_bic or k <= min_order:
            best, best_bic = k, bic
    return ar_model(r, best, n)


def debiased(ar: ARFit, n: int) -> ARFit:
    """The AR model ``ar``, estimated from ``n`` samples, less its estimate's bias: for autocovariances
    estimated without bias, the Yule–Walker coefficients' bias to order 1/n is the second-order delta method's,
    E[â] − a ≈ ½·Σⱼₖ ∂²a/∂γⱼ∂γₖ·Cov(γ̂ⱼ, γ̂ₖ), with n·Cov(γ̂ⱼ, γ̂ₖ) = Σₘ (γₘγₘ₊ₖ₋ⱼ + γₘ₊ₖγₘ₋ⱼ) for Gaussian
    noise (Bartlett 1946; Brockwell & Davis 1991, Proposition 7.3.1).  For AR(1) it is −2φ/n, the classic
    bias of the known-mean estimate (Marriott & Pope 1954).

    The corrected coefficients solve a = â − bias(a) (three fixed-point steps), each step shortened towards
    â until every reflection coefficient is within ±:data:`MAX_REFLECTION`.  A slow residual's correlation is
    what its long-run variance, and so every interval it enters, rests on: on 50 samples of AR(1) noise
    (φ = 0.85) under an offset, a slope and a square wave, the noise model's median lag-1 autocorrelation is
    0.805 uncorrected and 0.861 corrected.
    """
    a_hat = ar.coefficients
    if not a_hat.size or ar.processing or n < 2:
        return ar
    a = a_hat
    for _ in range(3):
        target = a_hat - _yule_walker_bias(a) / n
        for shrink in (1.0, 0.5, 0.25, 0.125, 0.0):
            candidate = a_hat + shrink * (target - a_hat)
            kappa = _reflections(candidate)
            if kappa is not None and np.all(np.abs(kappa) <= MAX_REFLECTION):
                break
        a = candidate
    rho = _yule_walker_rho(a, n)
    innovation = 1.0 - float(a @ rho[1:a.size + 1])       # σ_u²/γ₀
    return ARFit(a, rho, float(innovation / (1.0 - float(a.sum())) ** 2))


#: Lags to which :func:`_yule_walker_bias` carries the model's autocorrelations (they stop earlier once below
#: :data:`RHO_CUTOFF`: about 460 lags at a reflection coefficient of :data:`MAX_REFLECTION`).
BIAS_LAGS = 100_000


def _yule_walker_bias(a: np.ndarray) -> np.ndarray:
    """n times the bias of the Yule–Walker coefficients of the AR model a from n samples (:func:`debiased`)."""
    p = a.size
    rho = _yule_walker_rho(a, BIAS_LAGS)
    g = rho[:p + 1]
    # ρ over lags −L..L, zero beyond the carried ones, so every shift of the Bartlett sums stays inside.
    L = rho.size - 1 + p
    full = np.zeros(2 * L + 1)
    full[L - rho.size + 1:L + rho.size] = np.concatenate([rho[:0:-1], rho])
    window = np.arange(p, 2 * L + 1 - p)

    def at(shift: int) -> np.ndarray:
        return full[window + shift]

    bartlett = np.array([[at(0) @ at(k - j) + at(k) @ at(-j) for k in range(p + 1)] for j in range(p + 1)])

    def moved(j: int, k: int, dj: float, dk: float) -> np.ndarray:
        """The Yule–Walker coefficients of the autocorrelations g with γⱼ and γₖ moved."""
        x = g.copy()
        x[j] += dj
        x[k] += dk
        return np.linalg.solve(toeplitz(x[:p]), x[1:])

    h = 1e-4
    out = np.zeros(p)
    for j in range(p + 1):
        for k in range(j, p + 1):     # both the Hessian and Bartlett's covariance are symmetric
            hessian = (moved(j, k, h, h) - moved(j, k, h, -h) - moved(j, k, -h, h) + moved(j, k, -h, -h)) / (4 * h * h)
            out += (0.5 if j == k else 1.0) * hessian * bartlett[j, k]
    return out


def _reflections(a: np.ndarray) -> np.ndarray | None:
    """The reflection coefficients (partial autocorrelations) of the AR model a, by the step-down
    recursion; None where it is not stationary."""
    a = np.asarray(a, dtype=float).copy()
    kappa = np.zeros(a.size)
    for m in range(a.size, 0, -1):
        kappa[m - 1] = a[-1]
        if not abs(kappa[m - 1]) < 1.0:
            return None
        a = (a[:-1] + kappa[m - 1] * a[:-1][::-1]) / (1.0 - kappa[m - 1] ** 2)
    return kappa


def sample_autocovariance(x: np.ndarray, max_lag: int) -> np.ndarray:
    """γ̂ₖ = Σₜ xₜxₜ₊ₖ / n for k = 0..max_lag (about zero, the biased estimator Yule–Walker uses)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    return np.array([x[k:] @ x[:n - k] for k in range(max_lag + 1)]) / max(n, 1)


def _levinson(r: np.ndarray, order: int):
    """The Levinson–Durbin recursion on autocorrelations r₀..r_order (r₀ = 1): for k = 1..order, the AR(k)
    coefficients and the innovation variance over γ₀, each reflection coefficient within ±MAX_REFLECTION."""
    a, err = np.zeros(0), 1.0
    for k in range(1, order + 1):
        kappa = (r[k] - a @ r[k - 1:0:-1]) / err if k > 1 else r[1]
        kappa = float(np.clip(kappa, -MAX_REFLECTION, MAX_REFLECTION))
        a = np.concatenate([a - kappa * a[::-1], [kappa]])
        err *= 1.0 - kappa * kappa
        yield a, err


def ar_model(r: np.ndarray, order: int, n: int) -> ARFit:
    """The AR(``order``) model of autocorrelations r₀..r_order (r₀ = 1), its autocorrelations carried to at
    most n lags."""
    if order == 0:
        return ARFit(np.zeros(0), np.ones(1), 1.0)
    *_, (a, err) = _levinson(r, order)
    factor = err / (1.0 - float(a.sum())) ** 2
    # The model's autocorrelations: the Yule–Walker ones up to p, then the recursion ρₖ = Σ aᵢρₖ₋ᵢ.
    return ARFit(a, _yule_walker_rho(a, n), float(factor))


def _yule_walker_rho(a: np.ndarray, n: int) -> np.ndarray:
    """Autocorrelations 0..K of the stationary AR model a (the solution of its Yule–Walker equations)."""
    p = a.size
    # ρ₀..ρ_p from the linear system ρₖ = Σᵢ aᵢρ_|k−i| (k = 1..p), ρ₀ = 1.
    A = np.zeros((p, p))
    rhs = np.zeros(p)
    for k in range(1, p + 1):
        for i in range(1, p + 1):
            lag = abs(k - i)
            if lag == 0:
                rhs[k - 1] += a[i - 1]
            else:
                A[k - 1, lag - 1] -= a[i - 1]
        A[k - 1, k - 1] += 1.0
    rho = [1.0, *np.linalg.solve(A, rhs)]
    tail = 0
    while len(rho) < n and tail < p:
        nxt = float(a @ np.array(rho[-1:-p - 1:-1]))
        rho.append(nxt)
        tail = tail + 1 if abs(nxt) < RHO_CUTOFF else 0
    return np.asarray(rho)


def count_share(J_g: np.ndarray, q: np.ndarray, variance: float) -> tuple[np.ndarray, float, float]:
    """A group's known share J_gᵀ·E[qqᵀ]·J_g of an encoder's count errors q (float[k, n_g], one row per
    equally likely position of its zero), their mean square, and the fraction of the group's ``variance``
    they leave to its correlated noise, max(0, 1 − mean q²/variance)."""
    G = q @ J_g
    power = float(np.mean(q * q))
    return G.T @ G / q.shape[0], power, (max(0.0, 1.0 - power / variance) if variance > 0.0 else 0.0)


def correlated_gram(J: np.ndarray, rho: np.ndarray, fft_lags: int | None = None) -> np.ndarray:
    """JᵀRJ for R the Toeplitz correlation matrix ρ_|i−j| (ρ given to lag K, zero beyond), without forming R;
    by FFT where ρ has more than ``fft_lags`` lags (default :data:`FFT_LAGS`)."""
    J = np.asarray(J, dtype=float)
    if min(rho.size, J.shape[0]) > (FFT_LAGS if fft_lags is None else fft_lags):
        out = J.T @ toeplitz_apply(rho, J, fft_lags)
        return 0.5 * (out + out.T)
    out = J.T @ J
    for k in range(1, min(rho.size, J.shape[0])):
        if rho[k] != 0.0:
            c = J[:-k].T @ J[k:]
            out += rho[k] * (c + c.T)
    return out


@dataclass
class NoiseModel:
    """What :func:`noise_model` found.

    Attributes
    ----------
    covariance : float[p, p]
        Covariance of the parameters (the Jacobian's units).
    dof : float
        Degrees of freedom of the variance estimates: over the groups, the samples less their leverage, each
        group's divided by its long-run variance factor (for white noise m − p).
    quantile : float
        Student-t quantile of the requested two-sided level at ``dof``.
    groups : list of dict
        Per group: ``n`` (samples), ``leverage`` (its share of the p parameters: the hat matrix's
        trace over its samples), ``variance`` (of its residual, the residual's units, ‖r‖²/(n −
        leverage)), ``ar_order``, ``ar`` (the coefficients), ``lag1`` (the model's lag-1
        autocorrelation), ``n_eff`` (n over the long-run variance factor, at most n), ``correlation``
        ('processing': the processing's of white noise; 'autoregressive': fitted to the residual); with an
        encoder's count errors, ``count_error_variance`` (their mean square, the residual's units squared)
        and ``other_noise_fraction`` (the share of the variance they leave to the autoregression).
    key_dof : float[p]
        Each parameter's degrees of freedom (Welch–Satterthwaite over the groups its variance comes
        from, each group's share with the uncertainty of its AR coefficients, :func:`coefficient_dof`): a
        key that only one short, correlated signal determines has few, whatever the others.
    key_quantile : float[p]
        Student-t quantile of the requested level at ``key_dof``: the interval's half-width over the
        standard error, key by key.
    """

    covariance: np.ndarray
    dof: float
    quantile: float
    groups: list
    key_dof: np.ndarray = None
    key_quantile: np.ndarray = None


def noise_model(J: np.ndarray, residual: np.ndarray, groups: list, level: float = 0.95,
                baselines: list | None = None, white_variances: list | None = None,
                count_errors: list | None = None) -> NoiseModel:
    """Covariance of a least-squares estimate with each group's noise estimated from its residuals.

    The estimate minimised ‖r‖² with r the residuals as weighted (any weights); its covariance is the
    sandwich (JᵀJ)⁻¹·(Σ_g σ_g²·J_gᵀR_gJ_g)·(JᵀJ)⁻¹, whatever the weights were, with each group g (a
    signal of a record) a stationary autoregressive process of variance σ_g² and correlation R_g.
    The residual is the noise projected off the fit's columns, r = (I − H)ε with H = J(JᵀJ)⁻¹Jᵀ, so
    it is smaller and looks less correlated than the noise: most where a group is short and
    correlated, and a column (an offset) takes out its slow part.  The model of each group is the
    one whose residual, so projected, has the autocovariances the residual shows
    (:func:`projected_noise`): the AR fitted to the residual (:func:`ar_fit`, which chooses the
    order), or the group's ``baseline`` correlation where that describes the residual better
    (:func:`noise_choice`), its autocovariances then corrected by what the projection takes from them.
    Intervals use the Student quantile at the effective sample size, key by key.

    Parameters
    ----------
    J : float[m, p]
        Jacobian of the residuals at the optimum.
    residual : float[m]
        Residuals at the optimum, in the same weighting as J.
    groups : list of slice
        Where each group's samples lie, in time order within each.
    level : float
        Two-sided confidence level of :attr:`NoiseModel.quantile`.
    baselines : list of float arrays, optional
        Per group, the correlation its noise has when the measurement noise is white (the processing's,
        :func:`processing_correlation`); None where unknown.
    white_variances : list of float, optional
        Per group, the variance (the residual's units squared) of the white noise the raw record shows,
        after the processing; the baseline is taken only where that can account for the residual
        (:func:`white_explains`).  None (or a None entry): not checked.
    count_errors : list of float[k, n_g] arrays, optional
        Per group, the residual an encoder's quantisation leaves for each of k equally likely positions of
        its zero (a deterministic function of the motion, known once the motion is): the group's share is
        their mean J_gᵀqqᵀJ_g, exact and counted as known (no degrees of freedom lost), plus the residual's
        autoregressive share scaled by the fraction of its variance the counts do not account for,
        max(0, 1 − mean q²/σ_g²) (other noise on the encoder).  None (or a None entry): the residual's alone.

    Notes
    -----
    For white noise (order 0) of one variance this is s²·(JᵀJ)⁻¹ with s² = ‖r‖²/(m − p), the classic
    covariance.  The correlated form is the covariance of the estimate under the noise a
    prewhitening (Prais & Winsten 1954) would remove, applied to the estimator actually used; the
    projection's correction is the bias correction of residual autocovariances of regression
    diagnostics, exact for a linear model (E[rrᵀ] = (I − H)Σ(I − H)).
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(residual, dtype=float)
    m, p = J.shape
    if p == 0:
        return NoiseModel(np.zeros((0, 0)), float(max(m, 1)), float(stats.t.ppf(0.5 + level / 2, max(m, 1))), [],
                          np.zeros(0), np.zeros(0))
    bread = _pinv_gram(J)
    leverage = np.sum((J @ bread) * J, axis=1)
    baselines = baselines if baselines is not None else [None] * len(groups)
    whites = white_variances if white_variances is not None else [None] * len(groups)
    counts = count_errors if count_errors is not None else [None] * len(groups)
    kept = [(g, b, w, q) for g, b, w, q in zip(groups, baselines, whites, counts) if r[g].size]
    groups, baselines, whites, counts = ([k[i] for k in kept] for i in range(4)) if kept else ([], [], [], [])
    noise = projected_noise(J, r, groups, bread, baselines, whites)
    meat = np.zeros((p, p))
    out = []
    # Per group: its contribution to each parameter's variance, the degrees of freedom of its own variance
    # (nu_var), and the contribution's share of the Welch–Satterthwaite spread (its square over its degrees of
    # freedom, the AR coefficients' uncertainty included; a known count error's share adds none).
    contribution, spread_terms, nu_var = [], [], []
    for g, (var, ar), q in zip(groups, noise, counts):
        n = r[g].size
        h = float(np.sum(leverage[g]))
        part = var * correlated_gram(J[g], ar.rho)
        n_eff = n * min(1.0, 1.0 / ar.variance_factor)
        nu_var.append(max(n_eff * (1.0 - h / n), 1.0))
        nu = coefficient_dof(J[g], bread, ar, n, nu_var[-1])
        entry = {"n": int(n), "leverage": h, "variance": var, "ar_order": int(ar.coefficients.size),
                 "ar": ar.coefficients.tolist(), "lag1": float(ar.rho[1]) if ar.rho.size > 1 else 0.0,
                 "n_eff": n_eff, "correlation": "processing" if ar.processing else "autoregressive"}
        known, other = np.zeros((p, p)), 1.0
        if q is not None and q.size:
            known, power, other = count_share(J[g], q, var)
            entry.update({"count_error_variance": power, "other_noise_fraction": other})
        residual_part = np.diag(bread @ (other * part) @ bread)
        meat += known + other * part
        contribution.append(np.diag(bread @ known @ bread) + residual_part)
        spread_terms.append(residual_part ** 2 / nu)
        out.append(entry)
    dof = max(float(sum(nu_var)), 1.0)
    key_dof = np.full(p, dof)
    if contribution:
        c = np.array(contribution)
        total, spread = c.sum(axis=0), np.sum(spread_terms, axis=0)
        ok = spread > 0.0
        key_dof[ok] = np.clip(total[ok] ** 2 / spread[ok], 1.0, dof)
    quantile = lambda d: stats.t.ppf(0.5 + level / 2, d)  # noqa: E731
    return NoiseModel(bread @ meat @ bread, dof, float(quantile(dof)), out, key_dof, np.asarray(quantile(key_dof)))


#: Fewest degrees of freedom :func:`coefficient_dof` takes a share down to (never below the share's own
#: ``variance_dof``).  Near a unit root the delta method's linearisation of ln(1 − Σa) overstates how far a
#: bounded, stationary AR estimate moves the variance, and the Student quantile's tails below 3 degrees
#: (t₀.₉₇₅ = 4.3 at 2, 12.7 at 1) outgrow it: on 20 torque–twist records with AR(1) noise on both channels
#: (50 samples, φ = 0.85) the torque offset's half-width was 4.7 times the estimates' spread (×1.96)
#: without the floor, 2.0 with it, and its interval held the truth in 19 of 20 either way.
MIN_COEFFICIENT_DOF = 3.0


def coefficient_dof(J_g: np.ndarray, bread: np.ndarray, ar: ARFit, n: int, variance_dof: float) -> np.ndarray:
    """Per parameter, the degrees of freedom of one group's share of its variance, the uncertainty of the
    group's AR coefficients included: ``variance_dof`` for white noise or a known (processing) correlation.

    The share is v(σ_u², a) = σ_u²·[B·J_gᵀ·S(a)·J_g·B]ₖₖ, S(a) the autocovariance of the AR process a of
    unit innovations; σ̂_u² and â are independent to first order, Var(ln σ̂_u²) is taken as
    2/``variance_dof`` (the variance's own degrees of freedom, fewer than the innovations') and
    Cov(â) = (σ_u²/γ₀)·R_p⁻¹/n, the Yule–Walker estimate's large-sample covariance (Brockwell & Davis
    1991, Theorem 8.1.1; R_p the Toeplitz matrix of ρ₀..ρ_{p−1}), so by
    the delta method Var(ln v) = 2/ν_u + gᵀ·Cov(â)·g with g = ∂ ln v/∂a (central differences), and the
    share's degrees of freedom are 2/Var(ln v), the χ² whose log has that variance, but no fewer than
    :data:`MIN_COEFFICIENT_DOF` (or ``variance_dof`` where that is fewer).  On 40 samples of AR(1) noise
    (φ = 0.8) the share then counts 3 degrees of freedom, not the 5.6 of the effective sample size.
    """
    a = ar.coefficients
    order = a.size
    k = bread.shape[0]
    if order == 0 or ar.processing or ar.rho.size <= order:
        return np.full(k, variance_dof)
    step = 1e-5
    rhos, innovations = [], []
    for i in range(order):
        for sign in (1.0, -1.0):
            coefficients = a.copy()
            coefficients[i] += sign * step
            rho = _yule_walker_rho(coefficients, n)
            innovation = 1.0 - float(coefficients @ rho[1:order + 1])   # σ_u²/γ₀ of this model
            if not (innovation > 0.0 and np.all(np.isfinite(rho))):
                return np.full(k, variance_dof)
            rhos.append(rho)
            innovations.append(innovation)
    # [B·J_gᵀ·R·J_g·B]ₖₖ = Σ_lag ρ_lag·(lag product of column k of J_g·B), the lag products computed once.
    C = J_g @ bread
    lags = min(max(rho.size for rho in rhos), C.shape[0])
    products = np.array([np.einsum("ij,ij->j", C[:C.shape[0] - m], C[m:]) for m in range(lags)])

    def share(rho: np.ndarray, innovation: float) -> np.ndarray:
        w = np.zeros(lags)
        m = min(rho.size, lags)
        w[:m] = 2.0 * rho[:m]
        w[0] = 1.0
        return (w @ products) / innovation

    shares = np.array([share(rho, innovation) for rho, innovation in zip(rhos, innovations)])
    # A parameter this group does not see (share 0) keeps variance_dof: its share weighs nothing.
    seen = np.all(shares > 0.0, axis=0)
    logs = np.log(np.where(seen, shares, 1.0))
    G = (logs[0::2] - logs[1::2]) / (2.0 * step)            # order × parameters
    cov_a = (1.0 - float(a @ ar.rho[1:order + 1])) * np.linalg.pinv(toeplitz(ar.rho[:order])) / max(n, 1)
    var_log = 2.0 / variance_dof + np.einsum("ik,ij,jk->k", G, cov_a, G)
    return np.clip(2.0 / var_log, min(variance_dof, MIN_COEFFICIENT_DOF), variance_dof)


#: Rounds of the projection correction of :func:`projected_noise`, each a fixed-point step: on 50-sample
#: AR(1) records (φ = 0.85) the coverage of the 95 % intervals is the same after 6 rounds as after 15.
PROJECTION_ROUNDS = 8


def projected_noise(J: np.ndarray, residual: np.ndarray, groups: list, bread: np.ndarray | None = None,
                    baselines: list | None = None, white_variances: list | None = None) -> list:
    """Each group's noise (variance σ_g², :class:`ARFit`) whose projection r = (I − H)ε onto the residual
    has the residual's own autocovariances at lags 0..p_g.

    The correlation is the one :func:`noise_choice` picks on the residual: an AR of order p_g, or the
    group's baseline (known, so only the variance is matched, p_g = 0) where the group's white variance, if
    given, can account for the residual (:func:`white_explains`).  For the linearised fit
    E[r_g r_gᵀ] = Σ_g − H_ggΣ_g − Σ_gH_gg + J_g·B·M·B·J_gᵀ (B = (JᵀJ)⁻¹, M = Σ_h J_hᵀΣ_hJ_h), so the
    expected sample autocovariance of the residual at lag k falls short of the noise's σ_g²ρ_k by a
    computable amount; the noise's autocovariances are the residual's plus that shortfall, found by
    fixed-point iteration (:data:`PROJECTION_ROUNDS`) from the residual's own model, the AR coefficients
    of each round less their small-sample bias (:func:`debiased`).

    Returns
    -------
    list of (float, ARFit)
        Per group: the noise variance (the residual's units squared) and its AR model.
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(residual, dtype=float)
    bread = _pinv_gram(J) if bread is None else bread
    leverage = np.sum((J @ bread) * J, axis=1)
    baselines = baselines if baselines is not None else [None] * len(groups)
    whites = white_variances if white_variances is not None else [None] * len(groups)
    models, observed, known = [], [], []
    for g, baseline, white in zip(groups, baselines, whites):
        n = r[g].size
        if white is not None and baseline is not None and not white_explains(r[g], float(np.sum(leverage[g])),
                                                                             white, baseline):
            baseline = None
        ar, is_baseline = noise_choice(r[g], baseline)
        order = 0 if is_baseline else ar.coefficients.size
        known.append(is_baseline)
        observed.append(sample_autocovariance(r[g], order))
        models.append((float(r[g] @ r[g]) / max(n - float(np.sum(leverage[g])), 1.0), ar))
    for _ in range(PROJECTION_ROUNDS):
        expected = expected_residual_autocovariance(J, groups, models, [o.size - 1 for o in observed], bread)
        updated = []
        for g, (var, ar), obs, exp, fixed in zip(groups, models, observed, expected, known):
            order = obs.size - 1
            target = obs + var * _padded(ar.rho, order + 1) - exp
            if not target[0] > 0.0:
                updated.append((var, ar))
            elif fixed:
                updated.append((float(target[0]), ar))
            else:
                updated.append((float(target[0]), debiased(ar_model(target / target[0], order, r[g].size),
                                                           r[g].size)))
        models = updated
    return models


#: Significance of the test of :func:`white_explains`: white noise of the level the raw record shows leaves a
#: residual variance above the test's bound in 0.1 % of records.
WHITE_TEST_ALPHA = 1e-3


def white_explains(x: np.ndarray, leverage: float, white_variance: float, baseline: np.ndarray) -> bool:
    """Whether white measurement noise of processed variance ``white_variance`` (the level the raw record's
    sample-to-sample differences show) can account for a residual x: its variance ‖x‖²/(n − leverage) is
    within the upper :data:`WHITE_TEST_ALPHA` quantile of σ²·χ²_ν/ν, ν the samples' effective number under
    the ``baseline`` correlation less the leverage.

    A residual well above it carries what white noise at that level cannot: noise correlated below the
    processing's cutoff (drift, a coloured sensor), or a misfit of the model, for neither of which the
    baseline's correlation holds.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2 or not white_variance > 0.0:
        return not float(x @ x) > 0.0
    factor = max(float(1.0 + 2.0 * baseline[1:n].sum()), 1.0)
    nu = max((n - leverage) / factor, 1.0)
    variance = float(x @ x) / max(n - leverage, 1.0)
    return variance <= white_variance * float(stats.chi2.ppf(1.0 - WHITE_TEST_ALPHA, nu)) / nu


#: Highest order of the AR form of a baseline correlation that :func:`noise_choice` filters with.
BASELINE_ORDER = 20


def baseline_ar(baseline: np.ndarray, n: int) -> np.ndarray:
    """The AR coefficients of a known ``baseline`` correlation (Levinson–Durbin on it) that :func:`noise_choice`
    and :func:`whiteness` filter a residual of n samples with: order up to :data:`BASELINE_ORDER` and a fifth of
    n."""
    *_, (a, _) = _levinson(baseline, min(baseline.size - 1, BASELINE_ORDER, n // 5))
    return a


def noise_choice(x: np.ndarray, baseline: np.ndarray | None = None) -> tuple[ARFit, bool]:
    """The noise model of a residual: :func:`ar_fit`'s, or the ``baseline`` correlation (the processing's of a
    white measurement noise, no parameter to estimate) where its BIC is the lower; and whether it is the
    baseline.

    Both are judged by their one-step prediction errors over the same samples, BIC = n·ln(σ_u²/γ₀) + k·ln n
    (k = the AR order, 0 for the baseline): on a short record the AR's long-run variance is a noisy estimate
    (its factor ranges 0.5-2 on 50 samples of low-passed white noise whose true factor is 1.39), the
    baseline's is exact when the measurement noise is white.
    """
    x = np.asarray(x, dtype=float)
    ar = ar_fit(x, min_order=MIN_AR_ORDER)
    n = x.size
    if baseline is None or baseline.size < 2 or n < 10 or not float(x @ x) > 0.0:
        return ar, False
    a_base = baseline_ar(baseline, n)
    skip = max(a_base.size, ar.coefficients.size)
    g0 = float(x @ x) / n

    def bic(coefficients: np.ndarray, estimated: int) -> float:
        u = signal.lfilter(np.concatenate([[1.0], -coefficients]), [1.0], x)[skip:]
        return u.size * math.log(max(float(u @ u) / u.size, 1e-300) / g0) + estimated * math.log(n)

    if bic(a_base, 0) < bic(ar.coefficients, ar.coefficients.size):
        rho = baseline[:n]
        return ARFit(a_base, rho, max(float(1.0 + 2.0 * rho[1:].sum()), 1e-12), processing=True), True
    return ar, False


def expected_residual_autocovariance(J: np.ndarray, groups: list, noise: list, max_lags: list,
                                     bread: np.ndarray | None = None) -> list:
    """The expected sample autocovariances (Σₜ rₜrₜ₊ₖ/n, k = 0..max_lag) of each group's residual
    r = (I − H)ε of a linear least-squares fit, ε of the groups' ``noise`` [(variance, ARFit), ...]
    independent between groups: the lag sums of E[r_g r_gᵀ] = Σ_g − H_ggΣ_g − Σ_gH_gg + J_g·B·M·B·J_gᵀ."""
    J = np.asarray(J, dtype=float)
    bread = _pinv_gram(J) if bread is None else bread
    sigma_j = [var * toeplitz_apply(ar.rho, J[g]) for g, (var, ar) in zip(groups, noise)]
    bmb = bread @ sum(J[g].T @ sj for g, sj in zip(groups, sigma_j)) @ bread
    out = []
    for g, (var, ar), sj, lags in zip(groups, noise, sigma_j, max_lags):
        Jg = J[g]
        n = Jg.shape[0]
        jb, jbmb = Jg @ bread, Jg @ bmb
        rho = _padded(ar.rho, lags + 1)
        out.append(np.array([var * (n - k) * rho[k] - _lag_dot(jb, sj, k) - _lag_dot(sj, jb, k)
                             + _lag_dot(jbmb, Jg, k) for k in range(lags + 1)]) / n)
    return out


def _padded(rho: np.ndarray, size: int) -> np.ndarray:
    """rho cut or padded with zeros to ``size`` lags."""
    out = np.zeros(size)
    out[:min(size, rho.size)] = rho[:size]
    return out


#: Lags of ρ beyond which :func:`toeplitz_apply` and :func:`correlated_gram` convolve by FFT (n·log n) instead of
#: summing lag by lag (n·K: minutes for a static record of 10⁵ samples whose AR correlation reaches every lag).
FFT_LAGS = 64


def toeplitz_apply(rho: np.ndarray, J: np.ndarray, fft_lags: int | None = None) -> np.ndarray:
    """R·J for R the Toeplitz correlation matrix ρ_|i−j| (ρ given to lag K, zero beyond), without forming R;
    by FFT where ρ has more than ``fft_lags`` lags (default :data:`FFT_LAGS`), else lag by lag."""
    J = np.asarray(J, dtype=float)
    n = J.shape[0]
    lags = min(rho.size, n)
    if lags > (FFT_LAGS if fft_lags is None else fft_lags):
        kernel = np.concatenate([rho[lags - 1:0:-1], rho[:lags]]).reshape((-1,) + (1,) * (J.ndim - 1))
        return signal.fftconvolve(J, kernel, mode="full", axes=0)[lags - 1:lags - 1 + n]
    out = J.copy()
    for k in range(1, lags):
        if rho[k] != 0.0:
            out[k:] += rho[k] * J[:-k]
            out[:-k] += rho[k] * J[k:]
    return out


def _lag_dot(a: np.ndarray, b: np.ndarray, k: int) -> float:
    """Σₜ a[t + k]·b[t] over the rows of a and b (row vectors dotted)."""
    n = a.shape[0]
    return float(np.sum(a[k:] * b[:n - k])) if k < n else 0.0


def correlated_covariance(J: np.ndarray, residual: np.ndarray, groups: list,
                          baselines: list | None = None, count_errors: list | None = None) -> np.ndarray:
    """The expected covariance of a least-squares estimate whose weights are each group's noise (unit variance),
    the noise correlated in time as each group's ``residual`` says (its model by :func:`noise_choice`, with the
    group's baseline correlation where given): (JᵀJ)⁻¹·Σ_g J_gᵀR_gJ_g·(JᵀJ)⁻¹.

    What :func:`noise_model` estimates after a fit, predicted before it: with white residuals it is the
    Cramér–Rao bound (JᵀJ)⁻¹; the low-pass of the compared signals alone makes white noise AR(2)-like, which
    widens it.  ``count_errors``: per group, an encoder's count errors as :func:`noise_model` takes them (their
    share known, the correlated share scaled by the fraction of the residual's variance they leave).
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(residual, dtype=float)
    p = J.shape[1]
    if p == 0:
        return np.zeros((0, 0))
    bread = _pinv_gram(J)
    meat = np.zeros((p, p))
    baselines = baselines if baselines is not None else [None] * len(groups)
    counts = count_errors if count_errors is not None else [None] * len(groups)
    for g, baseline, q in zip(groups, baselines, counts):
        if not r[g].size:
            continue
        other = 1.0
        if q is not None and q.size:
            known, _, other = count_share(J[g], q, float(r[g] @ r[g]) / r[g].size)
            meat += known
        meat += other * correlated_gram(J[g], noise_choice(r[g], baseline)[0].rho)
    return bread @ meat @ bread


def ljung_box(x: np.ndarray, lags: int, fitted: int = 0) -> tuple[float, float]:
    """Ljung–Box portmanteau statistic of a series and its p-value (χ² with ``lags − fitted`` dof).

    Q = n(n + 2)·Σₖ ρₖ²/(n − k) over k = 1..lags, ρₖ the autocorrelations of x about its mean
    (Ljung & Box, Biometrika 65, 1978); a small p-value says x is not white.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    lags = min(lags, n - 2)
    if lags < 1:
        return 0.0, 1.0
    x = x - x.mean()
    den = float(x @ x)
    if den == 0.0:
        return 0.0, 1.0
    rho = np.array([x[k:] @ x[:-k] for k in range(1, lags + 1)]) / den
    q = float(n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, lags + 1))))
    return q, float(stats.chi2.sf(q, max(lags - fitted, 1)))


#: Largest Ljung–Box lag count of :func:`whiteness` (at most a fifth of the series).
WHITENESS_LAGS = 10


def whiteness(x: np.ndarray, baseline: np.ndarray | None = None, lags: int = WHITENESS_LAGS,
              ar: ARFit | None = None) -> dict:
    """Whether a residual's correlation is that of an autoregression: the Ljung–Box test of the innovations of
    :func:`ar_fit`'s model, after a ``baseline`` correlation (the processing's of white noise) is filtered out.

    The processing's low-pass leaves almost no power near the decimated Nyquist frequency, which no AR of
    order :data:`MAX_AR_ORDER` follows: its innovations then stay correlated however well the model holds.
    Prewhitened by the baseline's AR form (order up to :data:`BASELINE_ORDER`, the one :func:`noise_choice`
    filters with), processed white noise is white and processed coloured noise is the aliased noise itself,
    which a low-order AR describes.  Returns ``{"statistic", "lags", "p_value", "ar_order", "lag1" (the
    residual's AR model's lag-1 autocorrelation), "prewhitened"}``; ``ar``, the residual's :func:`ar_fit`
    where the caller has it.
    """
    x = np.asarray(x, dtype=float)
    ar = ar_fit(x) if ar is None else ar
    lag1 = float(ar.rho[1]) if ar.rho.size > 1 else 0.0
    y, ar_y, prewhitened = x, ar, False
    if baseline is not None and baseline.size > 1 and x.size >= 10:
        y = ARFit(baseline_ar(baseline, x.size), baseline, 1.0).innovations(x)
        ar_y, prewhitened = ar_fit(y), True
    order = int(ar_y.coefficients.size)
    lags = max(order + 1, min(lags, y.size // 5))
    q, p = ljung_box(ar_y.innovations(y), lags, fitted=order)
    return {"statistic": q, "lags": lags, "p_value": p, "ar_order": order, "lag1": lag1, "prewhitened": prewhitened}


def residual_trend(t: np.ndarray, x: np.ndarray) -> dict:
    """Least-squares slope of a residual against time, with its significance under correlated noise.

    The slope's variance is s²/Σ(t − t̄)² times the long-run variance factor of the detrended
    residual's AR model (:func:`ar_fit`; at least 1), and the p-value two-sided from the Student
    distribution at the effective sample size less 2.  Returns ``{"slope" (x's unit per s), "std_error", "change" (slope
    times the span of t), "p_value"}``.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 4 or t[-1] == t[0]:
        return {"slope": 0.0, "std_error": math.inf, "change": 0.0, "p_value": 1.0}
    tc = t - t.mean()
    slope = float(tc @ (x - x.mean()) / (tc @ tc))
    e = x - x.mean() - slope * tc
    inflate = max(1.0, ar_fit(e).variance_factor)
    s2 = float(e @ e) / (n - 2)
    se = math.sqrt(s2 / float(tc @ tc) * inflate)
    dof = max(n / inflate - 2.0, 1.0)
    p = float(2.0 * stats.t.sf(abs(slope) / se, dof)) if se > 0 else (0.0 if slope else 1.0)
    return {"slope": slope, "std_error": se, "change": slope * float(t[-1] - t[0]), "p_value": p}
