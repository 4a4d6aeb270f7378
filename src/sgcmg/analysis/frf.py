"""Frequency-response identification of the drive: sweep, H1 estimate, resonance fit.

Used to identify the harmonic-drive resonance from motor torque and motor
speed, as on a test bench: drive the motor with a logarithmic sine sweep
(plus whatever noise the bench has), estimate the FRF with the H1 estimator,
then locate the resonance peak and the anti-resonance dip of |H| and fit a
second-order section to each (Ewins, *Modal Testing*, 2nd ed., secs. 4.3
and 4.3.2; Bendat & Piersol, *Random Data*, 4th ed., sec. 9.1.1).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

__all__ = ["chirp", "chirp_at", "estimate_frf", "closed_loop_frf", "fit_resonance"]


def chirp_at(
    t: np.ndarray, start: float, duration: float, f0_hz: float, f1_hz: float, amplitude: float
) -> np.ndarray:
    """Logarithmic sine sweep from f0 at ``start`` to f1 at ``start + duration``, 0 outside, at times t (s).

    ``u(t) = A sin(2 pi f0 T ((f1/f0)**(tau/T) - 1) / ln(f1/f0))``, with
    ``tau = t - start`` and ``T = duration``; the instantaneous frequency is
    ``f0 (f1/f0)**(tau/T)``, so every octave gets the same time and the sweep
    starts at u = 0 (no step).

    Parameters
    ----------
    t : ndarray
        Times (s), any shape.
    start, duration : float
        Start (s) and length (s, > 0) of the sweep.
    f0_hz, f1_hz : float
        Start and end frequency (Hz), both > 0 and different.
    amplitude : float
        Amplitude A, in the unit of the excitation (e.g. A of current).
    """
    for name, f in (("f0_hz", f0_hz), ("f1_hz", f1_hz)):
        if not math.isfinite(f) or f <= 0.0:
            raise ValueError(f"{name} must be a finite number > 0, got {f!r}")
    if f0_hz == f1_hz:
        raise ValueError("f1_hz must differ from f0_hz for a sweep")
    if not math.isfinite(duration) or duration <= 0.0:
        raise ValueError(f"duration must be a finite number > 0, got {duration!r}")
    k = math.log(f1_hz / f0_hz)
    T = duration
    tau = np.asarray(t, dtype=float) - start
    on = (tau >= 0.0) & (tau <= T)
    tau_c = np.clip(tau, 0.0, T)
    return np.where(on, amplitude * np.sin(2.0 * math.pi * f0_hz * T * (np.exp(k * tau_c / T) - 1.0) / k), 0.0)


def chirp(
    t: np.ndarray, f0_hz: float, f1_hz: float, amplitude: float
) -> np.ndarray:
    """Logarithmic sine sweep from f0 at ``t[0]`` to f1 at ``t[-1]`` (:func:`chirp_at` over the whole of t).

    Parameters
    ----------
    t : ndarray, shape (n,)
        Increasing sample times (s), n >= 2.
    f0_hz, f1_hz : float
        Start and end frequency (Hz), both > 0 and different.
    amplitude : float
        Amplitude A, in the unit of the excitation (e.g. N m).

    Returns
    -------
    ndarray, shape (n,)
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("t must be a 1-D increasing array of at least 2 samples")
    return chirp_at(t, t[0], t[-1] - t[0], f0_hz, f1_hz, amplitude)


def estimate_frf(
    u: np.ndarray, y: np.ndarray, fs_hz: float, nperseg: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H1 estimate of the FRF from input u to output y, with coherence.

    ``H1(f) = G_uy(f) / G_uu(f)`` with Welch averages (Hann window, 50 %
    overlap, linear detrend). H1 is unbiased by output noise; the coherence
    ``|G_uy|^2 / (G_uu G_yy)`` flags bins where noise or leakage dominate.
    Leakage biases lightly damped peaks low and wide when the half-power
    width ``2 zeta f_r`` is not much larger than the bin width ``fs/nperseg``:
    choose ``nperseg`` so that ``nperseg/fs`` is several modal time
    constants ``1/(zeta w_r)``.

    Parameters
    ----------
    u, y : ndarray, shape (n,)
        Input (e.g. motor torque, N m) and output (e.g. motor speed, rad/s),
        sampled at fs_hz.
    fs_hz : float
        Sampling rate (Hz).
    nperseg : int, optional
        Segment length (samples); default ``n // 4`` (seven averages).

    Returns
    -------
    freq : ndarray, shape (m,)
        Frequencies (Hz), 0 to fs/2.
    H : ndarray of complex, shape (m,)
        FRF in units of y per unit of u.
    coherence : ndarray, shape (m,)
        Ordinary coherence (dimensionless, 0..1).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.ndim != 1 or u.shape != y.shape:
        raise ValueError(
            f"u and y must be 1-D arrays of equal length, got {u.shape} and {y.shape}"
        )
    if not math.isfinite(fs_hz) or fs_hz <= 0.0:
        raise ValueError(f"fs_hz must be a finite number > 0, got {fs_hz!r}")
    if nperseg is None:
        nperseg = u.size // 4
    if not 8 <= int(nperseg) <= u.size:
        raise ValueError(
            f"nperseg must be an integer in [8, len(u) = {u.size}], got {nperseg!r}"
        )
    kw = dict(fs=fs_hz, window="hann", nperseg=int(nperseg), detrend="linear")
    freq, g_uu = signal.welch(u, **kw)
    _, g_yy = signal.welch(y, **kw)
    # scipy's csd(x, y) is conj(X) Y, so G_uy / G_uu is the H1 estimate.
    _, g_uy = signal.csd(u, y, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = g_uy / g_uu
        coh = np.abs(g_uy) ** 2 / (g_uu * g_yy)
    return freq, H, np.nan_to_num(coh)


def closed_loop_frf(
    r: np.ndarray, u: np.ndarray, y: np.ndarray, fs_hz: float, nperseg: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plant FRF u → y measured inside a closed loop, by the indirect method ``H = G_ry / G_ru``.

    r is an injected test signal (uncorrelated with the loop's disturbances and
    noise), u the plant input it produced and y the plant output: the feedback
    does not bias the ratio of the two cross-spectra with r, where ``G_uy/G_uu``
    would be biased towards the controller's inverse (Ljung, *System
    Identification*, 2nd ed., sec. 13.5).  Welch averages, Hann window, 50 %
    overlap, linear detrend.

    Returns
    -------
    freq : ndarray (Hz), H : ndarray of complex (y per unit of u), coherence : ndarray
        The coherence is that of r and y (0..1).
    """
    r, u, y = (np.asarray(v, dtype=float) for v in (r, u, y))
    if not (r.ndim == 1 and r.shape == u.shape == y.shape):
        raise ValueError(f"r, u and y must be 1-D arrays of equal length, got {r.shape}, {u.shape}, {y.shape}")
    if not 8 <= int(nperseg) <= r.size:
        raise ValueError(f"nperseg must be an integer in [8, {r.size}], got {nperseg!r}")
    kw = dict(fs=fs_hz, window="hann", nperseg=int(nperseg), detrend="linear")
    freq, g_ry = signal.csd(r, y, **kw)
    _, g_ru = signal.csd(r, u, **kw)
    _, g_rr = signal.welch(r, **kw)
    _, g_yy = signal.welch(y, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = g_ry / g_ru
        coh = np.nan_to_num(np.abs(g_ry) ** 2 / (g_rr * g_yy))
    return freq, H, coh


def _fit_pole_zero_pair(
    f_hz: np.ndarray, G: np.ndarray, n_iter: int = 10
) -> tuple[complex, complex]:
    """Fit ``G(s) ~ (b2 s^2 + b1 s + b0) / (s^2 + a1 s + a0)`` on ``s = j 2 pi f``.

    Sanathanan-Koerner iteration (IEEE TAC 8(1), 1963): the linearised
    residual ``N(s) - G(s) D(s)`` is divided by ``|D_prev(s) G(s)|`` from
    the last iterate, so at convergence the relative error ``(G - N/D)/G``
    is minimised and the peak and the dip weigh alike.

    Returns
    -------
    pole, zero : complex
        The upper-half-plane pole and zero (rad/s); real if the fit gives a
        real pair (no resonance shape).
    """
    s = 2j * math.pi * f_hz
    scale = float(np.median(np.abs(s)))
    sn = s / scale  # conditioning: coefficients of order 1
    weight = 1.0 / np.abs(G)
    coef = None
    for _ in range(n_iter):
        M = np.column_stack([sn * sn, sn, np.ones_like(sn), -G * sn, -G])
        rhs = G * sn * sn
        M = M * weight[:, None]
        rhs = rhs * weight
        A = np.vstack([M.real, M.imag])
        y = np.concatenate([rhs.real, rhs.imag])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        d_prev = sn * sn + coef[3] * sn + coef[4]
        weight = 1.0 / np.abs(d_prev * G)
    b2, b1, b0, a1, a0 = coef
    poles = np.roots([1.0, a1, a0]) * scale
    zeros = np.roots([b2, b1, b0]) * scale
    return poles[np.argmax(poles.imag)], zeros[np.argmax(zeros.imag)]


def _natural(root: complex) -> tuple[float, float]:
    """(frequency in Hz, damping ratio) of a complex root; nan if it is real."""
    if root.imag <= 0.0:
        return math.nan, math.nan
    w_n = abs(root)
    return float(w_n / (2.0 * math.pi)), float(-root.real / w_n)


def fit_resonance(
    freq: np.ndarray,
    H: np.ndarray,
    coherence: np.ndarray,
    f_min: float,
    f_max: float,
    coherence_min: float = 0.8,
    fit_margin: float = 1.25,
) -> dict[str, float]:
    """Resonance and anti-resonance of a motor-speed/torque FRF.

    The method is given under Notes.

    Parameters
    ----------
    freq : ndarray, shape (m,)
        Frequencies (Hz), increasing.
    H : ndarray of complex, shape (m,)
        FRF, motor speed over motor torque (rad/s per N m).
    coherence : ndarray, shape (m,)
        Coherence of each bin (0..1).
    f_min, f_max : float
        Search band (Hz).
    coherence_min : float, optional
        Bins with lower coherence are ignored.
    fit_margin : float, optional
        The fit window runs from the lower extremum / fit_margin to the
        upper extremum * fit_margin (dimensionless, > 1).

    Returns
    -------
    dict
        ``resonance_frequency_hz``, ``resonance_damping``,
        ``antiresonance_frequency_hz``, ``antiresonance_damping``
        (Hz, dimensionless).

    Notes
    -----
    1. Keep bins in ``[f_min, f_max]`` with coherence >= ``coherence_min``.
    2. Remove the rigid-body trend: ``|H| * f`` (the FRF of speed/torque
       falls as 1/f away from the modes, ``1/(J_tot w)``), so that the dip is
       an interior minimum and not the band edge.
    3. Resonance = the maximum of ``|H| f``; anti-resonance = the minimum of
       ``|H| f`` below the resonance (the two-inertia order: the locked-motor
       frequency ``sqrt(K/J_L)`` is under ``w_r``); if no bin lies below the
       peak, the minimum above it.
    4. Refine both together: fit ``j w H(j w)`` (speed/torque times s, which
       removes the rigid-body integrator) by one second-order section
       ``(b2 s^2 + b1 s + b0)/(s^2 + a1 s + a0)`` over the bins from the
       lower extremum / ``fit_margin`` to the upper one * ``fit_margin``,
       by Sanathanan-Koerner iterations on the relative error. The pole
       pair gives the resonance frequency ``|p|/(2 pi)`` and damping
       ``-Re p/|p|``, the zero pair the anti-resonance. A pair that comes
       out real is reported as nan.

    The damping is biased high when the half-power width ``2 zeta f`` spans
    only a few bins (window leakage); the frequencies are not.
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H)
    coherence = np.asarray(coherence, dtype=float)
    if not (freq.shape == H.shape == coherence.shape) or freq.ndim != 1:
        raise ValueError("freq, H and coherence must be 1-D arrays of equal length")
    if not 0.0 <= f_min < f_max:
        raise ValueError(f"need 0 <= f_min < f_max, got f_min={f_min!r}, f_max={f_max!r}")
    keep = (freq >= f_min) & (freq <= f_max) & (coherence >= coherence_min) & (freq > 0)
    if keep.sum() < 5:
        raise ValueError(
            f"fewer than 5 bins in [{f_min:g}, {f_max:g}] Hz with coherence >= "
            f"{coherence_min:g}; widen the band or lengthen the record"
        )
    f = freq[keep]
    mag = np.abs(H[keep]) * f

    i_r = int(np.argmax(mag))
    below = np.arange(i_r)
    i_a = int(below[np.argmin(mag[below])]) if below.size else i_r + 1 + int(
        np.argmin(mag[i_r + 1:])
    )

    # Fit window: the extrema with a margin, inside the user's band, so
    # that dynamics far from the pair do not bend the second-order section.
    f_lo = max(f[i_a] if i_a < i_r else f[i_r], f[0]) / fit_margin
    f_hi = (f[i_a] if i_a > i_r else f[i_r]) * fit_margin
    win = (f >= f_lo) & (f <= f_hi)
    if win.sum() < 5:
        raise ValueError(
            "fewer than 5 bins around the resonance and anti-resonance; "
            "lengthen nperseg for a finer frequency resolution"
        )
    pole, zero = _fit_pole_zero_pair(f[win], H[keep][win] * 2j * math.pi * f[win])
    f_r, z_r = _natural(pole)
    f_a, z_a = _natural(zero)
    return {
        "resonance_frequency_hz": f_r,
        "resonance_damping": z_r,
        "antiresonance_frequency_hz": f_a,
        "antiresonance_damping": z_a,
    }
