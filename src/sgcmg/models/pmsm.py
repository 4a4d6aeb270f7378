"""PMSM in the rotor dq frame (the seed's flux, voltage and torque equations).

Convention: ``ψ_d = L_d·i_d + ψ_f``, ``ψ_q = L_q·i_q``,
``u_d = R·i_d + L_d·di_d/dt − ω_e·ψ_q``, ``u_q = R·i_q + L_q·di_q/dt + ω_e·ψ_d``,
``T_e = k·p_n·(ψ_d·i_q − ψ_q·i_d)`` with ω_e = p_n·ω_m.  ``k = 3/2`` for the
amplitude-invariant Park transform (dq quantities equal phase amplitudes) and
``k = 1`` for the power-invariant one (the seed's form, with ψ_f, currents and
voltages scaled by √(3/2)).  The choice is ``motor.dq_convention``.
"""

import math

from .._jit import law

__all__ = ["torque_factor", "current_rates", "electromagnetic_torque", "ripple_torque", "sincos_small",
           "cogging_phase", "SERIES_LIMIT"]


def torque_factor(dq_convention: str) -> float:
    """k of ``T_e = k·p_n·(ψ_d i_q − ψ_q i_d)``: 3/2 amplitude-invariant, 1 power-invariant."""
    return 1.0 if dq_convention == "power-invariant" else 1.5


@law
def current_rates(i_d, i_q, u_d, u_q, w_e, r_s, l_d, l_q, inv_ld, inv_lq, psi_f):
    """dq current derivatives (A/s) from the voltage equations.

    Parameters
    ----------
    i_d, i_q : float
        dq currents, A.
    u_d, u_q : float
        dq voltages, V.
    w_e : float
        Electrical speed ω_e = p_n·ω_m, rad/s.
    r_s : float
        Phase resistance R_s, Ω.
    l_d, l_q, inv_ld, inv_lq : float
        Inductances L_d, L_q (H) and their reciprocals.
    psi_f : float
        Magnet flux linkage ψ_f, Wb.
    """
    di_d = (u_d - r_s * i_d + w_e * l_q * i_q) * inv_ld
    di_q = (u_q - r_s * i_q - w_e * (l_d * i_d + psi_f)) * inv_lq
    return di_d, di_q


@law
def electromagnetic_torque(i_d, i_q, p_n, psi_f, l_d, l_q, k):
    """Electromagnetic torque ``k·p_n·(ψ_d·i_q − ψ_q·i_d)``, N·m."""
    return k * p_n * (psi_f * i_q + (l_d - l_q) * i_d * i_q)


@law
def ripple_torque(t_e, theta_m, p_n, ripple_frac, ripple_order):
    """Torque ripple ``r·T_e·sin(k·p_n·θ_m)``, N·m: a fraction r of T_e at the k-th electrical
    harmonic (0 when r = 0)."""
    if ripple_frac == 0.0:
        return 0.0
    return ripple_frac * t_e * math.sin(ripple_order * p_n * theta_m)


#: Largest phase difference |d| (rad) for which :func:`sincos_small` uses its series;
#: the truncation errors there are below 3e-15.
SERIES_LIMIT = 0.1


@law
def sincos_small(d):
    """(sin d, cos d) by their Taylor series to d⁷ and d⁸, for |d| < ``SERIES_LIMIT`` (rad)."""
    d2 = d * d
    sin_d = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))))
    cos_d = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))))
    return sin_d, cos_d


@law
def cogging_phase(theta_m, theta_ref, sin_ref, cos_ref, cog_periods):
    """(sin φ, cos φ) of the cogging phase φ = n·θ_m from those at a nearby angle θ_ref.

    The cogging torque is ``A·sin φ``: n periods per mechanical revolution.

    ``sin(φ_ref + d) = sin φ_ref·cos d + cos φ_ref·sin d`` (and the cosine
    alike) with d = n·(θ_m − θ_ref): a few multiply-adds where the rotor
    turned little since θ_ref, instead of a full sine per RK stage, which
    is 40 % of an RK4 step otherwise.  Beyond ``SERIES_LIMIT`` the full sine and
    cosine are taken.

    Parameters
    ----------
    theta_m, theta_ref : float
        Rotor angle and reference angle, rad.
    sin_ref, cos_ref : float
        sin and cos of n·θ_ref.
    cog_periods : float
        Cogging periods per mechanical revolution n.
    """
    d = cog_periods * (theta_m - theta_ref)
    if abs(d) < SERIES_LIMIT:
        sin_d, cos_d = sincos_small(d)
        return sin_ref * cos_d + cos_ref * sin_d, cos_ref * cos_d - sin_ref * sin_d
    phase = cog_periods * theta_m
    return math.sin(phase), math.cos(phase)
