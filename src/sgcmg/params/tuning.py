"""Reference PI tunings of the cascade (docs/parameters.md §V7, V8).

Both rules are the textbook rigid-body / pole-zero-cancellation designs.
They ignore the harmonic-drive compliance; :mod:`sgcmg.analysis.linear`
checks the margins they actually give on the flexible plant.  They sit with
the parameters so that the derived gains of a set (:class:`sgcmg.params.Derived`)
are these functions' values, and the analysis and the controllers above use the
same ones.
"""

from __future__ import annotations

import math

from .._checks import require_positive_finite

__all__ = ["speed_pi_gains", "current_pi_gains"]


def speed_pi_gains(
    J_total: float, K_t: float, bandwidth_hz: float, integral_ratio: float = 4.0
) -> tuple[float, float]:
    """Speed PI gains for a rigid inertia driven through an ideal current loop.

    With the plant ``w/i_q = K_t / (J s)`` the proportional gain
    ``kp = J w_c / K_t`` puts the crossover at ``w_c = 2 pi bandwidth_hz``;
    the integral zero is placed ``integral_ratio`` below it,
    ``ki = kp w_c / integral_ratio`` (docs/parameters.md §V8).

    Parameters
    ----------
    J_total : float
        Total inertia seen by the speed loop J_tot (kg m^2), in the units of
        the controlled shaft (motor side for the geared drive).
    K_t : float
        Torque constant K_t (N m/A).
    bandwidth_hz : float
        Design crossover f_c (Hz).
    integral_ratio : float, optional
        ``w_c / w_i`` (dimensionless, > 0), default 4.

    Returns
    -------
    kp : float
        Proportional gain (A/(rad/s)).
    ki : float
        Integral gain (A/rad), i.e. ``i_q* = kp e + ki * integral(e dt)``.

    Examples
    --------
    >>> kp, ki = speed_pi_gains(2.125e-4, 0.30, 5.0)   # V8: 0.0223, 0.175
    """
    J_total = require_positive_finite("J_total", J_total)
    K_t = require_positive_finite("K_t", K_t)
    bandwidth_hz = require_positive_finite("bandwidth_hz", bandwidth_hz)
    integral_ratio = require_positive_finite("integral_ratio", integral_ratio)
    w_c = 2.0 * math.pi * bandwidth_hz
    kp = J_total * w_c / K_t
    return kp, kp * w_c / integral_ratio


def current_pi_gains(L: float, R: float, bandwidth_hz: float) -> tuple[float, float]:
    """Current PI gains by pole-zero cancellation of the R-L winding.

    ``kp = L w_ci``, ``ki = R w_ci`` cancels the winding pole ``R/L`` and
    gives ``i/i* = w_ci / (s + w_ci)`` (docs/parameters.md §V7).

    Parameters
    ----------
    L : float
        Phase inductance L_q (H).
    R : float
        Phase resistance R_s (Ohm).
    bandwidth_hz : float
        Current-loop bandwidth (Hz), ``w_ci = 2 pi bandwidth_hz``.

    Returns
    -------
    kp : float
        Proportional gain (V/A).
    ki : float
        Integral gain (V/(A s)).
    """
    L = require_positive_finite("L", L)
    R = require_positive_finite("R", R)
    bandwidth_hz = require_positive_finite("bandwidth_hz", bandwidth_hz)
    w_ci = 2.0 * math.pi * bandwidth_hz
    return L * w_ci, R * w_ci
