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


@law
def branch_turning_twist(k1, k_st, alpha):
    """Twist d_m (rad) where the loading branch turns: for α < 1 it rises on Δθ < −d_m and falls on
    (−d_m, 0), ``d_m = (α·K_st/K1)^(1/(1−α))`` (36 µrad for the seed); 0 for α = 1 (monotone while
    K_st < K1).  α > 1 is not supported (the branch falls again at large |Δθ|)."""
    if alpha >= 1.0 or k_st == 0.0:
        return 0.0
    return (alpha * k_st / k1) ** (1.0 / (1.0 - alpha))


@law
def _branch_root(torque, lo, hi, k1, k_st, alpha, direction):
    """The twist in [lo, hi] (rad) where the branch of :func:`flexspline_torque` with Δθ̇ of sign
    ``direction``, increasing there, equals torque (N·m); bisection to the last bit (60 halvings of
    at most a few mrad)."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if flexspline_torque(mid, direction, k1, k_st, alpha, 1.0) < torque:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@law
def twist_under_torque(dtheta, torque, dt, k1, k_st, alpha, inv_band):
    """The flexspline law solved for the twist: the twist (rad) dt seconds on from Δθ under a torque.

    :func:`flexspline_torque` read backwards.  Between the branches
    (``|T − K1·Δθ| ≤ K_st·|Δθ|^α``) the hysteresis term is inside its sign band and
    the twist creeps, ``dΔθ/dt = band·(T − K1·Δθ)/(K_st·|Δθ|^α)``, towards T/K1 and not
    past it.  Above the loading branch the twist moves at once to the nearest twist above
    Δθ on that branch, below the unloading branch to the nearest one below: a torque
    beyond the top of the loading branch on Δθ < 0 (:func:`branch_turning_twist`) makes
    it jump to Δθ > 0, the lost motion of a load reversal.  Needs α ≤ 1 and, for α = 1,
    K_st < K1 (branches increasing where they are solved).
    """
    r = torque - k1 * dtheta
    if r == 0.0:
        return dtheta
    h = k_st * abs(dtheta) ** alpha
    if abs(r) <= h:
        target = torque / k1
        moved = dtheta + dt * r / (h * inv_band)
        return target if (moved > target) != (dtheta > target) else moved
    # Solved on the loading branch; the unloading branch is that branch turned through 180°.
    s = 1.0 if r > 0.0 else -1.0
    d, t = s * dtheta, s * torque
    d_m = branch_turning_twist(k1, k_st, alpha)
    if d < -d_m and t <= flexspline_torque(-d_m, 1.0, k1, k_st, alpha, 1.0):
        return s * _branch_root(t, d, -d_m, k1, k_st, alpha, 1.0)
    lo = max(d, 0.0)
    hi = lo + abs(t) / k1 + 1e-12
    while flexspline_torque(hi, 1.0, k1, k_st, alpha, 1.0) < t:
        hi *= 2.0
    return s * _branch_root(t, lo, hi, k1, k_st, alpha, 1.0)
