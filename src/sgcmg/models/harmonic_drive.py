"""Harmonic-drive transmission: kinematics and flexspline torque (the seed's two-port model).

``θ_nwg = N·θ_nfs``, ``θ_nfs = θ_cfs + Δθ``: the twist Δθ = θ_m/N − δ is the
flexspline deflection on the output side, where the catalogue stiffness K1
is defined.  The mesh friction T_fh is :func:`sgcmg.models.friction.stribeck_torque`
at the wave-generator speed.
"""

import math

from .._jit import law
from .friction import sat_sign


@law
def twist(theta_m, delta, inv_ratio):
    """Flexspline twist Δθ = θ_m/N − δ (rad, output side)."""
    return theta_m * inv_ratio - delta


@law
def flexspline_torque(dtheta, dtheta_rate, k1, k_st, alpha, inv_band):
    """Flexspline torque ``T_nfs = K1·Δθ + K_st·|Δθ|^α·sign(Δθ̇)`` (N·m, output side).

    Parameters
    ----------
    dtheta : float
        Twist Δθ, rad.
    dtheta_rate : float
        Twist rate Δθ̇, rad/s.
    k1 : float
        Stiffness K1, N·m/rad.
    k_st : float
        Hysteresis (structural damping) coefficient K_st, N·m/rad^α.
    alpha : float
        Hysteresis exponent α.
    inv_band : float
        1 / regularisation band of sign(Δθ̇), s/rad.
    """
    t = k1 * dtheta
    if k_st != 0.0:
        a = abs(dtheta)
        p = math.sqrt(a) if alpha == 0.5 else a ** alpha
        t += k_st * p * sat_sign(dtheta_rate, inv_band)
    return t
