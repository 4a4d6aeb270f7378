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

__all__ = [
    "notch_coefficients",
    "notch_response_analytic",
    "biquad_response",
    "lowpass_coefficient",
]


def _require_positive_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def _notch_dampings(depth_db: float, width: float) -> tuple[float, float]:
    """Return (zeta_z, zeta_p) of the continuous notch after validation."""
    depth_db = float(depth_db)
    if not math.isfinite(depth_db) or depth_db < 0.0:
        raise ValueError(
            f"depth_db must be a finite number >= 0 dB, got {depth_db!r}"
        )
    width = _require_positive_finite("width", width)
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
    fs_hz = _require_positive_finite("fs_hz", fs_hz)
    f0_hz = _require_positive_finite("f0_hz", f0_hz)
    if f0_hz >= 0.5 * fs_hz:
        raise ValueError(
            f"f0_hz must satisfy 0 < f0_hz < fs_hz/2 = {0.5 * fs_hz:g} Hz, "
            f"got {f0_hz:g}"
        )
    zeta_z, zeta_p = _notch_dampings(depth_db, width)
    w0 = 2.0 * math.pi * f0_hz
    ts = 1.0 / fs_hz
    c = w0 / math.tan(0.5 * w0 * ts)
    # Substituting s = c (z-1)/(z+1) into s^2 + 2 zeta w0 s + w0^2 and
    # multiplying by (z+1)^2 / z^2 gives these coefficients of z^0, z^-1, z^-2.
    def quad(zeta: float) -> np.ndarray:
        return np.array(
            [
                c * c + 2.0 * zeta * w0 * c + w0 * w0,
                2.0 * (w0 * w0 - c * c),
                c * c - 2.0 * zeta * w0 * c + w0 * w0,
            ]
        )

    num = quad(zeta_z)
    den = quad(zeta_p)
    return num / den[0], den / den[0]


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
    f0_hz = _require_positive_finite("f0_hz", f0_hz)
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
    fs_hz = _require_positive_finite("fs_hz", fs_hz)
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
    f_hz = _require_positive_finite("f_hz", f_hz)
    fs_hz = _require_positive_finite("fs_hz", fs_hz)
    return 1.0 - math.exp(-2.0 * math.pi * f_hz / fs_hz)
