"""Gimbal-axis dynamics from the angular-momentum theorem.

Frames: base {g0}; gimbal {g} turned by δ about z; rotor spinning at Ω about
x_g.  With J_s = I_w,x + I_g,x, J_t = I_w,y + I_g,y, J_g = I_w,z + I_g,z and
the base rate resolved in {g} as ω_s = ω_x·cosδ + ω_y·sinδ,
ω_t = −ω_x·sinδ + ω_y·cosδ, the z-component of dH/dt = T gives the seed's
``J_gw·δ̈ = T_g − T_gw`` with

    T_gw = J_g·ω̇_z − (J_s − J_t)·ω_s·ω_t − h·ω_t,   h = I_w,x·Ω

(Schaub, Vadali & Junkins 1998, the VSCMG gimbal equation; docs/parameters.md §V2).
"""

import math

from .._jit import law, vectorized

__all__ = ["base_coupling_torque", "output_torque", "output_torque_vector", "base_coupling_torque_array"]


@law
def base_coupling_torque(delta, w_x, w_y, dw_z, j_g, js_minus_jt, h):
    """Gyroscopic and base-motion torque T_gw on the gimbal axis, N·m.

    Parameters
    ----------
    delta : float
        Gimbal angle δ, rad.
    w_x, w_y : float
        Base angular velocity in {g0}, rad/s.
    dw_z : float
        Base angular acceleration about the gimbal axis, rad/s².
    j_g, js_minus_jt : float
        J_g and J_s − J_t, kg·m².
    h : float
        Rotor angular momentum I_w,x·Ω, N·m·s.
    """
    c = math.cos(delta)
    s = math.sin(delta)
    w_s = w_x * c + w_y * s
    w_t = -w_x * s + w_y * c
    return j_g * dw_z - js_minus_jt * w_s * w_t - h * w_t


@law
def output_torque(h, delta_rate, w_z):
    """CMG output torque on the spacecraft about the output axis −y_g, N·m.

    The rotor momentum h·x_g turns at δ̇ + ω_z, so the reaction on the base is
    ``h·(δ̇ + ω_z)`` about −y_g.
    """
    return h * (delta_rate + w_z)


@law
def output_torque_vector(h, delta, delta_rate, w_x, w_y, w_z):
    """CMG output torque on the spacecraft as a vector in the base frame {g0}, N·m: (τ_x, τ_y, τ_z).

    The rotor momentum h·s, s = (cos δ, sin δ, 0) in {g0}, changes in inertial space at
    d(h·s)/dt + ω × (h·s) (its rate in the base frame plus the turn of the base at ω); the
    reaction on the base is

        τ = −h·δ̇·(−sin δ, cos δ, 0) − ω × (h·s)
          = h·((δ̇ + ω_z)·sin δ, −(δ̇ + ω_z)·cos δ, ω_y·cos δ − ω_x·sin δ).

    Its component along −y_g = (sin δ, −cos δ, 0) is :func:`output_torque`, h·(δ̇ + ω_z); its
    z-component is h·ω_t (ω_t = −ω_x·sin δ + ω_y·cos δ, the transverse base rate), the
    gyroscopic torque the gimbal axis carries (:func:`base_coupling_torque`).  Like
    :func:`output_torque` it counts the rotor's spin momentum only, not the rotor's and the
    gimbal's own inertia turning with δ̇ and ω.

    Parameters
    ----------
    h : float
        Rotor angular momentum I_w,x·Ω, N·m·s.
    delta, delta_rate : float
        Gimbal angle δ (rad) and rate δ̇ (rad/s).
    w_x, w_y, w_z : float
        Base angular velocity in {g0}, rad/s.
    """
    c = math.cos(delta)
    s = math.sin(delta)
    w = delta_rate + w_z
    return h * w * s, -h * w * c, h * (w_y * c - w_x * s)


#: Array entry point: the same compiled law, element-wise.
base_coupling_torque_array = vectorized(base_coupling_torque)
