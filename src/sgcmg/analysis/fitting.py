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
  its sandwich form robust to residuals correlated in time.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

__all__ = ["rate_from_angle", "lowpass_decimate", "decimation_factor", "noise_gain", "plateaus",
           "select_identifiable", "covariance", "block_covariance", "correlation", "LOWPASS_ORDER", "CONFOUNDED_SINE",
           "UNDETERMINED_SE"]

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
    n = int(max(64.0, 40.0 * fs / min(cutoff, 0.45 * fs)))
    n += n % 2
    x = np.zeros(n)
    x[n // 2] = 1.0
    y = rate_from_angle(x, fs) if differentiate else x
    if cutoff < 0.45 * fs:
        sos = signal.butter(LOWPASS_ORDER, cutoff, fs=fs, output="sos")
        y = signal.sosfiltfilt(sos, y, padtype="even", padlen=min(n - 1, int(3 * fs / cutoff)))
    return float(np.sqrt(np.sum(y * y)))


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
