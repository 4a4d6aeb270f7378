"""Pointing metrics on sampled error signals, in the terms of ECSS-E-ST-60-10C (Control performance).

The standard names the errors of a pointing system by what they compare
(our wording of its definitions, section 3.2 and annex A):

* **APE**, absolute performance error: the difference between the target
  and the actual pointing at a given time (here the error e(t) itself);
* **MPE**, mean performance error: the mean of the APE over a time interval
  Δt;
* **RPE**, relative performance error: the APE at a time within an interval
  Δt minus the MPE over the same interval — what a window of length Δt sees
  once its mean is taken away (jitter seen by an instrument integrating for
  Δt);
* **PDE**, performance drift error: the difference between the MPEs of two
  intervals of length Δt separated by Δt_s;

each with a statistical interpretation: here the *temporal* one (the fraction
of time the error stays within the value, at a stated confidence level) and
the worst case over every placement of the window.  The functions take
uniformly sampled series (n,) or (n, 3) (a vector error, rad or rad/s), the
sample rate fs in Hz and windows in seconds, and return plain floats in the
unit of the signal.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from .spectrum import amplitude_spectrum

__all__ = ["magnitude", "window_samples", "ape", "window_means", "mpe", "rpe", "pde", "rate_stability",
           "settling_time", "torque_error", "singularity_summary"]


def magnitude(x) -> np.ndarray:
    """|x| per sample: the absolute value of a series (n,), the Euclidean norm of a vector series (n, 3)."""
    x = np.asarray(x, float)
    return np.abs(x) if x.ndim == 1 else np.linalg.norm(x, axis=1)


def window_samples(fs: float, window: float, n: int) -> int:
    """Samples in a window of ``window`` s at ``fs`` Hz (at least 1); ValueError when the series is shorter."""
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"fs = {fs} Hz: must be finite and > 0")
    w = max(1, int(round(window * fs)))
    if w > n:
        raise ValueError(f"window {window:g} s = {w} samples is longer than the series ({n} samples)")
    return w


def ape(err, confidence: float = 99.73) -> dict:
    """Absolute performance error of ``err``: ``max``, ``rms`` and the ``percentile`` of |e| at the
    temporal ``confidence`` level (%), all in the unit of ``err``."""
    a = magnitude(err)
    return {"max": float(np.max(a)), "rms": float(np.sqrt(np.mean(a**2))),
            "percentile": float(np.percentile(a, confidence)), "confidence": confidence}


def window_means(x, w: int) -> np.ndarray:
    """Means of every window of ``w`` consecutive samples (sliding by one sample), shape (n − w + 1, ...)."""
    x = np.asarray(x, float)
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)], axis=0)
    return (c[w:] - c[:-w]) / w


def mpe(err, fs: float, window: float) -> dict:
    """Mean performance error: the largest |mean of e| over every window of ``window`` s (``max``) and the
    window in samples."""
    e = np.asarray(err, float)
    w = window_samples(fs, window, e.shape[0])
    return {"max": float(np.max(magnitude(window_means(e, w)))), "window": window, "window_samples": w}


def _centred_deviation(e: np.ndarray, w: int) -> np.ndarray:
    """e(t) minus the mean of the window of ``w`` samples centred on t, where that window lies inside the
    series (the first and last w/2 samples have none).  An even window is centred by averaging the two
    windows half a sample to either side (a window of w + 1 samples with half weight at its ends)."""
    half = w // 2
    means = window_means(e, w)
    if w % 2:
        return e[half: half + means.shape[0]] - means
    return e[half: half + means.shape[0] - 1] - 0.5 * (means[:-1] + means[1:])


def rpe(err, fs: float, window: float, confidence: float = 99.73) -> dict:
    """Relative performance error over windows of ``window`` s.

    ``max``: the worst case over every placement of the window, max over windows W and samples k in W
    of |e_k − mean_W(e)| (for a vector error the norm of the difference); ``percentile`` and ``rms``: the
    temporal statistics of |e(t) − mean of the window centred on t| (over the times that have a whole
    centred window), the percentile at ``confidence`` (%).  For a sinusoid
    A·sin(2πft) and fΔt ≤ 1 the worst case is A·√(1 − 2·s·cos b + s²), b = πfΔt, s = sin(b)/b (the window
    mean on the other side of zero).
    """
    e = np.asarray(err, float)
    n = e.shape[0]
    w = window_samples(fs, window, n)
    means = window_means(e, w)
    if e.ndim == 1:
        # max over each window of e, and min: the deviation from the window's mean is largest at one of them.
        # The filters centred at j + w//2 cover exactly the window [j, j + w − 1] (odd and even w alike).
        hi = maximum_filter1d(e, w)[w // 2: w // 2 + n - w + 1]
        lo = minimum_filter1d(e, w)[w // 2: w // 2 + n - w + 1]
        worst = float(np.max(np.maximum(hi - means, means - lo)))
    else:
        worst = 0.0
        view = np.lib.stride_tricks.sliding_window_view(e, w, axis=0)   # (n − w + 1, 3, w), no copy
        chunk = max(1, 2_000_000 // (e.shape[1] * w))                   # ~16 MB of differences at a time
        for j in range(0, view.shape[0], chunk):
            v = view[j:j + chunk]
            d = np.linalg.norm(v - means[j:j + chunk, :, None], axis=1)
            worst = max(worst, float(np.max(d)))
    dev = magnitude(_centred_deviation(e, w))
    return {"max": worst, "percentile": float(np.percentile(dev, confidence)), "rms": float(np.sqrt(np.mean(dev**2))),
            "window": window, "window_samples": w, "confidence": confidence}


def pde(err, fs: float, window: float, separation: float) -> dict:
    """Performance drift error: the largest |MPE(t + Δt_s) − MPE(t)| of windows of ``window`` s whose starts
    are ``separation`` s apart (None when the series is shorter than window + separation)."""
    e = np.asarray(err, float)
    w = window_samples(fs, window, e.shape[0])
    k = int(round(separation * fs))
    means = window_means(e, w)
    if k <= 0 or k >= means.shape[0]:
        return {"max": None, "window": window, "separation": separation}
    return {"max": float(np.max(magnitude(means[k:] - means[:-k]))), "window": window, "separation": separation}


def rate_stability(rate_err, fs: float, window: float, confidence: float = 99.73) -> dict:
    """Body-rate stability (jitter): the RPE of the rate error over ``window`` s (rad/s), its RMS and the
    largest line of its amplitude spectrum (each axis's spectrum, the largest amplitude of any axis).

    Returns ``max``, ``percentile``, ``rms`` (rad/s), ``peak_frequency`` (Hz) and ``peak_amplitude`` (rad/s),
    and ``spectrum`` = (freq Hz, amplitude rad/s of the axes' root-sum-square) for figures.
    """
    r = rpe(rate_err, fs, window, confidence)
    x = np.asarray(rate_err, float)
    cols = [x] if x.ndim == 1 else [x[:, j] for j in range(x.shape[1])]
    spectra = [amplitude_spectrum(c, fs) for c in cols]
    freq = spectra[0][0]
    amp = np.sqrt(sum(a**2 for _, a in spectra))
    k = int(np.argmax(amp[1:]) + 1) if amp.size > 1 else 0
    return {"max": r["max"], "percentile": r["percentile"], "rms": r["rms"], "window": window,
            "confidence": confidence, "peak_frequency": float(freq[k]), "peak_amplitude": float(amp[k]),
            "spectrum": (freq, amp)}


def settling_time(t, err, threshold: float, after: float = 0.0) -> float | None:
    """Time from ``after`` (s) until |e| stays below ``threshold`` to the end of the series, s: 0 when it
    is below from ``after`` on, None when it never settles (or is above at the last sample)."""
    t = np.asarray(t, float)
    a = magnitude(err)
    sel = t >= after
    if not np.any(sel):
        return None
    ts, ab = t[sel], a[sel]
    if ab[-1] >= threshold:
        return None
    above = np.flatnonzero(ab >= threshold)
    if above.size == 0:
        return 0.0
    return float(ts[above[-1] + 1] - after)


def torque_error(tau, tau_cmd) -> dict:
    """The torque error τ − τ_cmd (N·m): ``rms`` and ``max`` of its magnitude, ``rms_axes`` per axis, and
    ``relative_rms`` = rms / rms of τ_cmd (None when the command is zero)."""
    e = np.asarray(tau, float) - np.asarray(tau_cmd, float)
    m = magnitude(e)
    ref = float(np.sqrt(np.mean(magnitude(tau_cmd) ** 2)))
    rms = float(np.sqrt(np.mean(m**2)))
    return {"rms": rms, "max": float(np.max(m)),
            "rms_axes": [float(v) for v in np.sqrt(np.mean(np.atleast_2d(e.T) ** 2, axis=-1))],
            "relative_rms": rms / ref if ref > 0.0 else None}


def singularity_summary(t, measure, threshold: float) -> dict:
    """The singularity measure along a run: ``min``, ``mean``, ``time_below`` ``threshold`` (s) and where the
    minimum was (``min_time``, s)."""
    t = np.asarray(t, float)
    m = np.asarray(measure, float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    k = int(np.argmin(m))
    return {"min": float(m[k]), "min_time": float(t[k]), "mean": float(np.mean(m)),
            "time_below": float(np.count_nonzero(m < threshold) * dt), "threshold": threshold}
