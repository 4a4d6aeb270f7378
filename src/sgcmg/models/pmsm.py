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
def torque_disturbance(t_e, theta_m, p_n, cog_amp, cog_periods, ripple_frac, ripple_order):
    """Cogging and torque ripple added to T_e, N·m.

    ``A·sin(n·θ_m) + r·T_e·sin(k·p_n·θ_m)``: cogging with n periods per
    mechanical revolution, ripple as a fraction r of T_e at the k-th
    electrical harmonic.
    """
    d = 0.0
    if cog_amp != 0.0:
        d += cog_amp * math.sin(cog_periods * theta_m)
    if ripple_frac != 0.0:
        d += ripple_frac * t_e * math.sin(ripple_order * p_n * theta_m)
    return d
