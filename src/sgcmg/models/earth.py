"""The Earth's rotation as the base rate of a bench fixed to the ground.

A test bench turns with the Earth at Ω_E about the polar axis.  In the local
East-North-Up frame at latitude φ that rate is ``Ω_E·(0, cos φ, sin φ)``: along
the local vertical at a pole, horizontal (north) at the equator.  Resolved in
the base frame {g0} of :mod:`sgcmg.models.gimbal` (z_g0 the gimbal axis, x_g0
the spin axis at δ = 0, y_g0 = z_g0 × x_g0) it is the constant
``scenario.base_rate`` of a bench run, and the rotor feels ``h·ω_t`` on the
gimbal axis with ω_t = −ω_x·sin δ + ω_y·cos δ.

Ω_E is the nominal mean angular velocity of the Earth of the IERS Conventions
(2010), IERS Technical Note 36, Table 1.1 (7.292115×10⁻⁵ rad/s).
"""

import math

import numpy as np

__all__ = ["EARTH_RATE", "earth_rate_enu", "earth_rate_in_base"]

#: The Earth's nominal mean angular velocity Ω_E, rad/s (IERS Conventions 2010).
EARTH_RATE = 7.2921150e-5


def earth_rate_enu(latitude: float) -> np.ndarray:
    """The Earth's rate in the local East-North-Up frame, rad/s: ``Ω_E·(0, cos φ, sin φ)``.

    Parameters
    ----------
    latitude : float
        Geodetic latitude φ of the bench, rad (north positive), in [−π/2, π/2].

    Returns
    -------
    float[3]
        (east, north, up) components, rad/s.
    """
    if not -0.5 * math.pi - 1e-12 <= latitude <= 0.5 * math.pi + 1e-12:
        raise ValueError(f"latitude {latitude!r} rad is outside [-pi/2, pi/2]")
    return EARTH_RATE * np.array([0.0, math.cos(latitude), math.sin(latitude)])


def earth_rate_in_base(latitude: float, gimbal_axis=(0.0, 0.0, 1.0), spin_axis=(0.0, 1.0, 0.0)) -> np.ndarray:
    """The Earth's rate resolved in the bench's base frame {g0}, rad/s: ``scenario.base_rate`` of a bench run.

    Parameters
    ----------
    latitude : float
        Latitude φ of the bench, rad (north positive).
    gimbal_axis : sequence of 3 float
        The gimbal axis z_g0 in the local East-North-Up frame (default: the local vertical, up).
    spin_axis : sequence of 3 float
        The spin axis at δ = 0, x_g0, in East-North-Up (default: north); perpendicular to the gimbal axis.

    Returns
    -------
    float[3]
        ``(ω·x_g0, ω·y_g0, ω·z_g0)`` with ω = :func:`earth_rate_enu` and y_g0 = z_g0 × x_g0.  For a
        vertical gimbal axis and the spin axis at azimuth α from north at δ = 0 this is
        ``Ω_E·(cos φ·cos α, cos φ·sin α, sin φ)``.

    Raises
    ------
    ValueError
        An axis of zero length, or axes that are not perpendicular (to 1e-9 of their lengths).
    """
    z = np.asarray(gimbal_axis, dtype=float)
    x = np.asarray(spin_axis, dtype=float)
    if z.shape != (3,) or x.shape != (3,):
        raise ValueError("gimbal_axis and spin_axis must be 3-vectors (east, north, up)")
    nz, nx = float(np.linalg.norm(z)), float(np.linalg.norm(x))
    if nz == 0.0 or nx == 0.0:
        raise ValueError("gimbal_axis and spin_axis must not be zero")
    z, x = z / nz, x / nx
    if abs(float(z @ x)) > 1e-9:
        raise ValueError(f"spin_axis {tuple(x)} is not perpendicular to gimbal_axis {tuple(z)}")
    w = earth_rate_enu(latitude)
    return np.array([w @ x, w @ np.cross(z, x), w @ z])
