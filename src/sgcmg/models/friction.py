"""Friction laws: regularised sign, Coulomb + viscous, Stribeck, Dahl.

Zero velocity: every ``sign(v)`` in a stateless friction law is replaced by
``sat(v/band)``, linear inside ``±band`` and ±1 outside.  This "regularisation
band" keeps the right-hand side Lipschitz so a fixed-step explicit integrator
stays stable; inside the band the contact behaves as a very stiff viscous
damper (slope ``T/band``), so a "stuck" body creeps at less than ``band``.
The Dahl torque is a true state whose rate is given by :func:`dahl_rate`.
"""

import math

from .._jit import law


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
    r = abs(w) * inv_w_s
    if eps != 1.0:
        r = r * r if eps == 2.0 else r ** eps
    # exp(-36) < 2.4e-16: beyond it the Stribeck term is below double rounding of T_c, so skip the exp.
    shape = math.exp(-r) if r < 36.0 else 0.0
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
