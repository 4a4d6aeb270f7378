"""Discrete filters of the speed loop: the biquad notch and the rate low-pass.

The notch is designed in continuous time and mapped to the speed-loop rate
by the bilinear (Tustin) transform with pre-warping at the notch centre, so
the discrete notch has its centre and its depth exactly where the continuous
one has them (Franklin, Powell & Workman, *Digital Control of Dynamic
Systems*, 3rd ed., sec. 6.3.2).

The rate low-pass is the one-pole recursion used on the backward-difference
rate measurement, ``y[k] = y[k-1] + a (x[k] - y[k-1])``.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import require_positive_finite
from .._jit import law

__all__ = [
    "notch_biquad",
    "notch_coefficients",
    "notch_response_analytic",
    "biquad_response",
    "lowpass_coefficient",
]


def _notch_dampings(depth_db: float, width: float) -> tuple[float, float]:
    """Return (zeta_z, zeta_p) of the continuous notch after validation."""
    depth_db = float(depth_db)
    if not math.isfinite(depth_db) or depth_db < 0.0:
        raise ValueError(
            f"depth_db must be a finite number >= 0 dB, got {depth_db!r}"
        )
    width = require_positive_finite("width", width)
    zeta_p = 0.5 * width
    zeta_z = zeta_p * 10.0 ** (-depth_db / 20.0)
    return zeta_z, zeta_p


def notch_coefficients(
    f0_hz: float, depth_db: float, width: float, fs_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete biquad notch, Tustin with pre-warping at the centre.

    Continuous prototype::

        N(s) = (s^2 + 2 zeta_z w0 s + w0^2) / (s^2 + 2 zeta_p w0 s + w0^2)
        zeta_p = width / 2,   zeta_z = zeta_p * 10**(-depth_db / 20)

    mapped with ``s = c (z - 1)/(z + 1)``, ``c = w0 / tan(w0 Ts / 2)``, so
    that ``z = exp(j w0 Ts)`` maps to ``s = j w0`` exactly.

    Parameters
    ----------
    f0_hz : float
        Notch centre f0 (Hz), ``0 < f0_hz < fs_hz / 2``.
    depth_db : float
        Attenuation at the centre (dB, >= 0): ``|N(j w0)| = 10**(-depth_db/20)``.
    width : float
        Relative width ``2 zeta_p`` (dimensionless, > 0). For a deep notch it
        is the -3 dB bandwidth divided by f0: the -3 dB points of
        ``N(j w)`` satisfy ``(f2 - f1)/f0 = width * sqrt(1 - 2*10**(-depth_db/10))``
        exactly (continuous prototype), which tends to ``width`` as the depth
        grows; 20 dB gives 0.99 * width. E.g. width 0.3 at 15.9 Hz is a
        4.8 Hz wide notch.
    fs_hz : float
        Sampling rate of the filter f_s (Hz), > 0.

    Returns
    -------
    b, a : ndarray, shape (3,)
        Numerator and denominator in powers of ``z**-1``, ``a[0] == 1``;
        ``y[k] = b0 x[k] + b1 x[k-1] + b2 x[k-2] - a1 y[k-1] - a2 y[k-2]``.

    Raises
    ------
    ValueError
        If an argument is outside its allowed range; the message names it.
    """
    fs_hz = require_positive_finite("fs_hz", fs_hz)
    f0_hz = require_positive_finite("f0_hz", f0_hz)
    if f0_hz >= 0.5 * fs_hz:
        raise ValueError(
            f"f0_hz must satisfy 0 < f0_hz < fs_hz/2 = {0.5 * fs_hz:g} Hz, "
            f"got {f0_hz:g}"
        )
    zeta_z, zeta_p = _notch_dampings(depth_db, width)
    b0, b1, b2, a1, a2 = notch_biquad(f0_hz, zeta_z, zeta_p, 1.0 / fs_hz)
    return np.array([b0, b1, b2]), np.array([1.0, a1, a2])


@law
def notch_biquad(f0, zeta_z, zeta_p, ts):
    """Biquad (b0, b1, b2, a1, a2) of the notch at f0 (Hz), Tustin pre-warped at f0; a0 = 1.

    The discrete image of ``(s² + 2ζ_z ω0 s + ω0²)/(s² + 2ζ_p ω0 s + ω0²)``
    under ``s = k (z − 1)/(z + 1)``, ``k = ω0 / tan(ω0 T/2)``: substituting and
    multiplying by (z + 1)²/z² gives the coefficients of z⁰, z⁻¹, z⁻² below,
    normalised by the leading denominator term.  The kernel calls it for the
    scheduled notch, :func:`notch_coefficients` for the fixed one.

    Parameters
    ----------
    f0 : float
        Centre, Hz, below the Nyquist frequency 1/(2·ts).
    zeta_z, zeta_p : float
        Damping ratios of the zeros and the poles.
    ts : float
        Sample period, s.
    """
    w0 = 2.0 * math.pi * f0
    k = w0 / math.tan(0.5 * w0 * ts)
    kk = k * k
    ww = w0 * w0
    den0 = kk + 2.0 * zeta_p * w0 * k + ww
    b1 = 2.0 * (ww - kk) / den0
    return ((kk + 2.0 * zeta_z * w0 * k + ww) / den0, b1, (kk - 2.0 * zeta_z * w0 * k + ww) / den0,
            b1, (kk - 2.0 * zeta_p * w0 * k + ww) / den0)


def notch_response_analytic(
    f_hz: np.ndarray | float, f0_hz: float, depth_db: float, width: float
) -> np.ndarray:
    """Frequency response N(j w) of the continuous notch prototype.

    Parameters
    ----------
    f_hz : array_like
        Frequencies (Hz).
    f0_hz, depth_db, width : float
        As in :func:`notch_coefficients` (Hz, dB, dimensionless).

    Returns
    -------
    ndarray of complex
        ``N(j 2 pi f)``, same shape as ``f_hz``.
    """
    f0_hz = require_positive_finite("f0_hz", f0_hz)
    zeta_z, zeta_p = _notch_dampings(depth_db, width)
    w0 = 2.0 * math.pi * f0_hz
    s = 2j * math.pi * np.asarray(f_hz, dtype=float)
    return (s * s + 2.0 * zeta_z * w0 * s + w0 * w0) / (
        s * s + 2.0 * zeta_p * w0 * s + w0 * w0
    )


def biquad_response(
    b: np.ndarray, a: np.ndarray, f_hz: np.ndarray | float, fs_hz: float
) -> np.ndarray:
    """Frequency response of a discrete filter at ``z = exp(j 2 pi f / fs)``.

    Parameters
    ----------
    b, a : array_like
        Numerator and denominator coefficients in powers of ``z**-1``.
    f_hz : array_like
        Frequencies (Hz).
    fs_hz : float
        Sampling rate (Hz).

    Returns
    -------
    ndarray of complex
        ``B(z)/A(z)``, same shape as ``f_hz``.
    """
    fs_hz = require_positive_finite("fs_hz", fs_hz)
    zinv = np.exp(-2j * math.pi * np.asarray(f_hz, dtype=float) / fs_hz)
    # np.polyval wants the highest power first; in z^-1 that is the last term.
    return np.polyval(np.asarray(b, float)[::-1], zinv) / np.polyval(
        np.asarray(a, float)[::-1], zinv
    )


def lowpass_coefficient(f_hz: float, fs_hz: float) -> float:
    """Gain ``a`` of the one-pole rate low-pass ``y[k] = y[k-1] + a (x[k] - y[k-1])``.

    ``a = 1 - exp(-2 pi f Ts)`` places the discrete pole at ``exp(-2 pi f Ts)``,
    the pole-matched image of the continuous ``1/(1 + s/(2 pi f))``; the
    filter has unit DC gain, transfer function ``a z / (z - (1 - a))``.

    Parameters
    ----------
    f_hz : float
        Corner frequency f_lp (Hz), > 0.
    fs_hz : float
        Rate at which the filter runs f_s (Hz), > 0.

    Returns
    -------
    float
        ``a`` in (0, 1) (dimensionless).
    """
    f_hz = require_positive_finite("f_hz", f_hz)
    fs_hz = require_positive_finite("fs_hz", fs_hz)
    return 1.0 - math.exp(-2.0 * math.pi * f_hz / fs_hz)
