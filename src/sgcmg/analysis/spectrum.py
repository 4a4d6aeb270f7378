"""Amplitude spectra, power spectral densities and peak picking.

The metrics layer uses these to find the frequency of a resonance in the
gimbal-rate error e = δ̇ − δ̇_cmd (rad/s), for example the two-inertia mode of
the harmonic-drive servo (≈15.9 Hz with the seed parameters), and to give the
jitter of the attitude error as a power spectral density (rad²/Hz).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import welch, windows

__all__ = ["amplitude_spectrum", "power_spectral_density", "find_peak", "checked_pair"]



def _checked_signal(x, fs) -> tuple[np.ndarray, float]:
    """x as a 1-D float array of at least 2 finite samples and fs (Hz) as a finite positive float, or ValueError."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 2:
        raise ValueError(f"x must be a 1-D array with at least 2 samples, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x must contain only finite values (found NaN or inf)")
    fs = float(fs)
    if not (np.isfinite(fs) and fs > 0.0):
        raise ValueError(f"fs = {fs} Hz is not allowed; fs must be finite and > 0")
    return x, fs

def checked_pair(a, b, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """Two 1-D float arrays of the same length with only finite values, or ValueError naming them."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(f"{names[0]} and {names[1]} must be 1-D arrays of the same length, got shapes "
                         f"{a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError(f"{names[0]} and {names[1]} must contain only finite values")
    return a, b


def amplitude_spectrum(x, fs):
    """One-sided amplitude spectrum of a real, uniformly sampled signal.

    The mean is removed, the signal is multiplied by a periodic Hann window
    and transformed with a real FFT. The result is scaled by the coherent
    gain of the window, so that a sinusoid ``A sin(2π f0 t)`` whose frequency
    falls on a bin reads ``A`` at that bin (off-bin it reads up to 1.42 dB
    less, the Hann scalloping loss; :func:`find_peak` refines the frequency,
    not the amplitude)::

        X[k]  = Σ_n w[n] (x[n] − mean(x)) exp(−2πi k n / N)
        amp[k] = c_k |X[k]| / Σ_n w[n],   c_k = 1 at DC and Nyquist, else 2

    Parameters
    ----------
    x : array_like, shape (N,)
        Real signal, any unit (for example rad/s). N >= 2, all finite.
    fs : float
        Sample rate, Hz. Must be finite and > 0.

    Returns
    -------
    freq : numpy.ndarray, shape (N // 2 + 1,)
        Bin frequencies, Hz, spaced ``fs / N``.
    amplitude : numpy.ndarray, shape (N // 2 + 1,)
        Sinusoid amplitude at each bin, in the unit of ``x``.

    Raises
    ------
    ValueError
        If ``x`` is not 1-D with at least 2 finite samples, or ``fs`` is not
        finite and positive.

    References
    ----------
    G. Heinzel, A. Rüdiger, R. Schilling, "Spectrum and spectral density
    estimation by the Discrete Fourier transform (DFT)", Max-Planck-Institut
    für Gravitationsphysik, 2002, sections 9 and 10 (window normalisation).
    """
    x, fs = _checked_signal(x, fs)

    n = x.size
    # Periodic (sym=False) Hann: the DFT-even form, whose bins are exact for
    # periodic signals; the symmetric form is meant for filter design.
    w = windows.hann(n, sym=False)
    spectrum = np.fft.rfft((x - x.mean()) * w)
    amplitude = np.abs(spectrum) / w.sum()
    # One-sided: fold the negative frequencies onto the positive ones, except
    # for DC and (for even N) Nyquist, which have no mirror image.
    last = amplitude.size if n % 2 else amplitude.size - 1
    amplitude[1:last] *= 2.0
    freq = np.fft.rfftfreq(n, d=1.0 / fs)
    return freq, amplitude


def power_spectral_density(x, fs, segment=None, window="hann"):
    """One-sided power spectral density of a real, uniformly sampled signal (Welch's method).

    The signal is cut into segments of ``segment`` seconds that overlap by
    half; each has its mean removed, is multiplied by the window and
    transformed; the squared magnitudes are averaged and scaled to a density
    (:func:`scipy.signal.welch`, ``scaling="density"``)::

        S[k] = c_k / (fs · Σ_n w[n]²) · mean over segments of |Σ_n w[n] (x[n] − x̄) exp(−2πi k n / L)|²

    with c_k = 1 at DC and Nyquist, else 2, and L the segment's samples.  So
    Σ_k S[k] · Δf (Δf = fs / L) is the mean over segments of the windowed
    mean square Σ w²(x − x̄)² / Σ w², which for a stationary signal estimates
    its variance (Parseval); white noise of variance σ² reads 2σ²/fs.

    Parameters
    ----------
    x : array_like, shape (N,)
        Real signal, any unit u (for example rad). N >= 2, all finite.
    fs : float
        Sample rate, Hz. Must be finite and > 0.
    segment : float or None, optional
        Segment length, s. ``None``: a quarter of the series (at least 8
        samples, at most the series), so that 7 half-overlapping segments are
        averaged and the resolution is 4/T for a series of T seconds.
    window : str, optional
        The window of each segment (a :func:`scipy.signal.get_window` name);
        default ``"hann"``.

    Returns
    -------
    freq : numpy.ndarray, shape (L // 2 + 1,)
        Bin frequencies, Hz, spaced fs / L from 0.
    psd : numpy.ndarray, shape (L // 2 + 1,)
        Power spectral density, u²/Hz.

    Raises
    ------
    ValueError
        If ``x`` is not 1-D with at least 2 finite samples, ``fs`` is not
        finite and positive, or ``segment`` is not a finite positive time of
        at least 2 samples.

    References
    ----------
    P. D. Welch, "The use of fast Fourier transform for the estimation of power
    spectra: a method based on time averaging over short, modified
    periodograms", IEEE Trans. Audio Electroacoustics 15 (2), 1967.
    """
    x, fs = _checked_signal(x, fs)
    n = x.size
    if segment is None:
        nperseg = min(n, max(8, n // 4))
    else:
        segment = float(segment)
        nperseg = int(round(segment * fs)) if np.isfinite(segment) else 0
        if nperseg < 2:
            raise ValueError(f"segment = {segment} s is not allowed; it must be finite and at least 2 samples "
                             f"(2/fs = {2.0 / fs:g} s)")
        nperseg = min(n, nperseg)
    return welch(x, fs=fs, window=window, nperseg=nperseg, noverlap=nperseg // 2, detrend="constant",
                 return_onesided=True, scaling="density")


def find_peak(freq, amp, f_min, f_max=None, prominence=6.0):
    """Frequency of the largest spectral peak in a band, if it stands out.

    A *peak* is a bin that is a local maximum of the whole spectrum
    (``amp[k-1] <= amp[k] >= amp[k+1]``), so the falling skirt of a
    component below ``f_min`` is not taken for a peak at the band edge. The
    largest peak in ``f_min <= freq <= f_max`` *stands out* when::

        amp[k] >= prominence · median(amp[f_min <= freq <= f_max])

    The median of the band is a robust estimate of its noise floor. For
    white noise the amplitude bins are Rayleigh distributed, and the chance
    that any one exceeds 6 times the median is about exp(−24.9) ≈ 1.5e-11,
    so the default ``prominence = 6`` almost never reports a peak in noise.

    The frequency of a peak is refined by fitting a parabola to the natural
    log of the amplitude at bins k−1, k, k+1 (Gaussian interpolation); with
    a Hann window this is accurate to a few hundredths of a bin::

        a, b, c = ln amp[k−1], ln amp[k], ln amp[k+1]
        δ = (a − c) / (2 (a − 2b + c))          (bins, |δ| <= 1/2)
        f_peak = freq[k] + δ · Δf,   Δf = freq[k+1] − freq[k]

    Parameters
    ----------
    freq : array_like, shape (M,)
        Bin frequencies, Hz, uniformly spaced and increasing, as returned by
        :func:`amplitude_spectrum`.
    amp : array_like, shape (M,)
        Amplitude at each bin (any unit), >= 0.
    f_min : float
        Lower edge of the band, Hz.
    f_max : float or None, optional
        Upper edge of the band, Hz; ``None`` means the last bin.
    prominence : float, optional
        Ratio of the peak amplitude to the band median needed to report the
        peak, > 0. Default 6.

    Returns
    -------
    float or None
        Refined frequency of the peak, Hz, or ``None`` when the band holds
        fewer than 3 bins, no local maximum, or no peak that stands out.

    Raises
    ------
    ValueError
        If the arrays differ in shape, are not 1-D and finite, ``amp`` is
        negative, ``f_max < f_min`` or ``prominence <= 0``.

    References
    ----------
    M. Gasior, J. L. Gonzalez, "Improving FFT frequency measurement
    resolution by parabolic and Gaussian spectrum interpolation", AIP Conf.
    Proc. 732, 276 (2004).
    """
    freq, amp = checked_pair(freq, amp, ("freq", "amp"))
    if np.any(amp < 0.0):
        raise ValueError("amp must be >= 0 (it is an amplitude spectrum)")
    f_min = float(f_min)
    f_max = float(freq[-1]) if f_max is None else float(f_max)
    if not (np.isfinite(f_min) and np.isfinite(f_max)) or f_max < f_min:
        raise ValueError(
            f"band [f_min, f_max] = [{f_min}, {f_max}] Hz is not allowed; "
            "both must be finite with f_min <= f_max"
        )
    prominence = float(prominence)
    if not (np.isfinite(prominence) and prominence > 0.0):
        raise ValueError(
            f"prominence = {prominence} is not allowed; it must be finite and > 0"
        )

    in_band = np.flatnonzero((freq >= f_min) & (freq <= f_max))
    if in_band.size < 3:
        return None

    # Only interior bins of the whole spectrum can be judged local maxima.
    candidates = in_band[(in_band > 0) & (in_band < amp.size - 1)]
    is_peak = (amp[candidates] >= amp[candidates - 1]) & (
        amp[candidates] >= amp[candidates + 1]
    )
    candidates = candidates[is_peak & (amp[candidates] > 0.0)]
    if candidates.size == 0:
        return None
    k = int(candidates[np.argmax(amp[candidates])])
    if amp[k] < prominence * np.median(amp[in_band]):
        return None

    # The floor keeps log() finite where a neighbour is exactly zero; such a
    # neighbour then pulls the vertex towards bin k, which is the right limit.
    floor = np.finfo(float).tiny
    a, b, c = np.log(np.maximum(amp[k - 1 : k + 2], floor))
    curvature = a - 2.0 * b + c
    delta = 0.0 if curvature >= 0.0 else 0.5 * (a - c) / curvature
    delta = float(np.clip(delta, -0.5, 0.5))
    bin_width = freq[k + 1] - freq[k]
    return float(freq[k] + delta * bin_width)
