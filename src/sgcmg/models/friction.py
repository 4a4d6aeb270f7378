"""Friction laws: regularised sign, Coulomb + viscous, Stribeck, Dahl.

Zero velocity: every ``sign(v)`` in a stateless friction law is replaced by
``sat(v/band)``, linear inside ``±band`` and ±1 outside.  This "regularisation
band" keeps the right-hand side Lipschitz so a fixed-step explicit integrator
stays stable; inside the band the contact behaves as a very stiff viscous
damper (slope ``T/band``), so a "stuck" body creeps at less than ``band``.
The Dahl torque is a true state whose rate is given by :func:`dahl_rate`;
:func:`dahl_after` is its exact solution over an interval at a held rate.

Each law takes scalars (the kernel calls it); its ``*_array`` twin applies the
same compiled law element-wise to arrays (analysis calls that).
"""

import math

from .._jit import law, vectorized

__all__ = ["sat_sign", "coulomb_viscous", "stribeck_shape", "stribeck_torque", "dahl_rate", "dahl_after",
           "coulomb_viscous_array", "stribeck_shape_array", "stribeck_torque_array"]


@law
def sat_sign(v, inv_band):
    """Regularised sign: ``clip(v·inv_band, -1, 1)``.

    Parameters
    ----------
    v : float
        Velocity, rad/s.
    inv_band : float
        1 / regularisation band, s/rad.
    """
    # min/max rather than branches: near zero speed the sign flips unpredictably,
    # and a mispredicted branch costs more than the whole law.
    return min(1.0, max(-1.0, v * inv_band))


@law
def coulomb_viscous(v, coulomb, viscous, inv_band):
    """Coulomb + viscous friction torque ``T_c·sign(v) + B·v`` (N·m).

    Parameters
    ----------
    v : float
        Velocity, rad/s.
    coulomb : float
        Coulomb level T_c, N·m.
    viscous : float
        Viscous coefficient B, N·m·s/rad.
    inv_band : float
        1 / regularisation band of the sign, s/rad.
    """
    return coulomb * sat_sign(v, inv_band) + viscous * v


@law
def stribeck_shape(w, inv_w_s, eps):
    """The Stribeck curve's shape exp(−(|w|/w_s)^ε), 1 at rest and falling to 0 with speed (-).

    ``w`` in rad/s, ``inv_w_s`` = 1 / Stribeck speed in s/rad, ``eps`` the exponent ε.
    """
    r = abs(w) * inv_w_s
    if eps != 1.0:
        r = r * r if eps == 2.0 else r ** eps
    # exp(-36) < 2.4e-16: beyond it the Stribeck term is below double rounding of T_c, so skip the exp.
    return math.exp(-r) if r < 36.0 else 0.0


@law
def stribeck_torque(w, t_c, t_s, inv_w_s, eps, k_v, inv_band):
    """Mesh friction with a Stribeck curve (the seed's T_fh), N·m.

    ``T_fh = [T_c + (T_s − T_c)·exp(−(|w|/w_s)^ε)]·sign(w) + K_vh·w``

    Parameters
    ----------
    w : float
        Wave-generator speed θ̇_nwg, rad/s.
    t_c, t_s : float
        Coulomb and zero-speed (Stribeck) levels T_c, T_s, N·m.  ``T_s < T_c``
        (as in the seed) gives a friction that rises with speed.
    inv_w_s : float
        1 / Stribeck speed θ̇_s, s/rad.
    eps : float
        Stribeck exponent ε.
    k_v : float
        Viscous coefficient K_vh, N·m·s/rad.
    inv_band : float
        1 / regularisation band of the sign, s/rad.
    """
    shape = stribeck_shape(w, inv_w_s, eps)
    return (t_c + (t_s - t_c) * shape) * sat_sign(w, inv_band) + k_v * w


@law
def dahl_rate(t_dahl, v, inv_k_c, sigma, lam):
    """Rate of the Dahl friction torque (the seed's bearing law), N·m/s.

    ``dT/dt = σ·|1 − T/K_c·sgn v|^λ·sgn(1 − T/K_c·sgn v)·v``

    following Olsson et al. (1998), eq. 7, with the seed's ``T_cou`` read as
    the constant level ``K_c``.  For λ = 1 this is ``σ·(v − T·|v|/K_c)``.
    ``K_c = 0`` (passed as ``inv_k_c = 0``) turns the Dahl torque off: it stays at 0.

    Parameters
    ----------
    t_dahl : float
        Dahl torque T_dah, N·m.
    v : float
        Gimbal rate δ̇, rad/s.
    inv_k_c : float
        1 / saturation level K_c, 1/(N·m); 0 turns the Dahl torque off.
    sigma : float
        Rest stiffness σ, N·m/rad.
    lam : float
        Exponent λ.
    """
    if inv_k_c == 0.0:
        return 0.0
    if lam == 1.0:
        return sigma * (v - t_dahl * abs(v) * inv_k_c)
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    z = 1.0 - t_dahl * inv_k_c * s
    if z >= 0.0:
        return sigma * z ** lam * v
    return -sigma * (-z) ** lam * v


@law
def dahl_after(z, v, dt, k_c, inv_k_c, sigma, lam):
    """The Dahl torque (N·m) dt seconds after z at a held rate v (rad/s): :func:`dahl_rate` solved exactly.

    With u = 1 − z·sgn(v)/K_c the law is u' = −a·u^λ, a = σ·|v|/K_c, so
    u = u₀·exp(−a·dt) for λ = 1 and u = (u₀^(1−λ) + (λ−1)·a·dt)^(1/(1−λ))
    otherwise (0 once λ < 1 has reached the saturation).  Exact for |z| ≤ K_c,
    which the state keeps from z = 0; a state beyond K_c is taken back to it at
    once.  ``inv_k_c = 0`` (no Dahl torque) or v = 0 hold z.
    """
    if inv_k_c == 0.0 or v == 0.0:
        return z
    s = 1.0 if v > 0.0 else -1.0
    a = sigma * abs(v) * inv_k_c * dt
    u0 = max(0.0, 1.0 - z * s * inv_k_c)
    if lam == 1.0:
        u = u0 * math.exp(-a)
    elif u0 == 0.0:
        u = 0.0
    else:
        base = u0 ** (1.0 - lam) + (lam - 1.0) * a
        u = base ** (1.0 / (1.0 - lam)) if base > 0.0 else 0.0
    return s * k_c * (1.0 - u)


#: Array entry points: the same compiled laws, element-wise.
coulomb_viscous_array = vectorized(coulomb_viscous)
stribeck_torque_array = vectorized(stribeck_torque)
stribeck_shape_array = vectorized(stribeck_shape)
