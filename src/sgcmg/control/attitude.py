"""Attitude control: quaternion feedback with the reference's feedforward and gyroscopic decoupling.

The controller's model of the spacecraft is the rigid body with its CMG rotors,
J_c·ω̇ + ω × (J_c·ω + h_a) = τ_cmg + τ_ext, J_c the inertia of the bus with the
units and h_a = Σ h_i·s_i the rotors' momentum.  It asks for the torque

    u = −K_p·2·q_e,v − K_d·ω_e + J_c·(R_eᵀ·ω̇_r − ω_e × ω_r,b) + ω × J_c·ω

where q_e = q_r* ⊗ q is the attitude error (the sign with q_e,0 ≥ 0, the
shorter way), ω_r,b = R_eᵀ·ω_r the reference rate in the body frame and
ω_e = ω − ω_r,b the rate error.  With u delivered, the error obeys
J_c·ω̇_e = −K_p·2·q_e,v − K_d·ω_e, a linear second-order loop per axis for small
errors (2·q_e,v ≈ the rotation-vector error θ_e).  With K_p = ω_n²·J_c and
K_d = 2·ζ·ω_n·J_c every axis has natural frequency ω_n and damping ζ.
References: Wie, *Space Vehicle Dynamics and Control*, 2nd ed., §7.3 (quaternion
feedback); Schaub & Junkins, *Analytical Mechanics of Space Systems*, 4th ed.,
§8.3 (tracking with feedforward).
"""

import math

import numpy as np

from .._jit import law
from ..models.rotation import cross, quat_conj, quat_mul, quat_rotate_inv, sym_mul

__all__ = ["attitude_error", "tracking_torque", "pd_gains", "error_loop_response"]


@law
def attitude_error(q, q_ref):
    """q_e = q_ref* ⊗ q (the body relative to the reference), the sign with q_e,0 ≥ 0."""
    e = quat_mul(quat_conj(q_ref), q)
    if e[0] < 0.0:
        return (-e[0], -e[1], -e[2], -e[3])
    return e


@law
def tracking_torque(q, w, q_ref, w_ref, dw_ref, j_c, k_p, k_d):
    """The controller's torque demand u (N·m, {b}).

    Parameters
    ----------
    q : 4-tuple
        Attitude quaternion (scalar first, body to inertial).
    w : 3-tuple
        Body rate, rad/s, {b}.
    q_ref, w_ref, dw_ref : tuples
        Reference attitude, its rate (rad/s) and acceleration (rad/s²) in the reference frame.
    j_c, k_p, k_d : 6-tuples
        Symmetric 3×3 matrices (xx, yy, zz, xy, xz, yz): the controller's inertia J_c (kg·m²),
        K_p (N·m/rad) and K_d (N·m·s/rad).
    """
    e = attitude_error(q, q_ref)
    # R_eᵀ takes reference-frame vectors into the body frame.
    w_rb = quat_rotate_inv(e, w_ref)
    dw_rb = quat_rotate_inv(e, dw_ref)
    w_e = (w[0] - w_rb[0], w[1] - w_rb[1], w[2] - w_rb[2])
    th = (2.0 * e[1], 2.0 * e[2], 2.0 * e[3])
    c = cross(w_e, w_rb)
    ff = sym_mul(j_c, (dw_rb[0] - c[0], dw_rb[1] - c[1], dw_rb[2] - c[2]))
    gyro = cross(w, sym_mul(j_c, w))
    kp = sym_mul(k_p, th)
    kd = sym_mul(k_d, w_e)
    return (ff[0] + gyro[0] - kp[0] - kd[0], ff[1] + gyro[1] - kp[1] - kd[1], ff[2] + gyro[2] - kp[2] - kd[2])


def pd_gains(j_c, bandwidth_hz: float, damping: float):
    """K_p = ω_n²·J_c (N·m/rad) and K_d = 2·ζ·ω_n·J_c (N·m·s/rad), ω_n = 2π·bandwidth (3×3 arrays)."""
    w_n = 2.0 * math.pi * bandwidth_hz
    j_c = np.asarray(j_c, float)
    return w_n**2 * j_c, 2.0 * damping * w_n * j_c


def error_loop_response(f, bandwidth_hz: float, damping: float, inertia: float, delay: float = 0.0):
    """|θ_e/τ_d|(f) (rad/(N·m)): the attitude error per disturbance torque through the closed loop,
    1 / |J·(s² + 2ζω_n·s + ω_n²)| with s = 2πj·f, the loop's derivative and proportional terms acting
    ``delay`` s late (e^(−s·delay): the flight software's sample-and-hold, about half a sample).

    Parameters
    ----------
    f : array_like
        Frequencies, Hz.
    bandwidth_hz, damping : float
        f_n and ζ of the loop.
    inertia : float
        J about the axis, kg·m².
    """
    s = 2j * np.pi * np.asarray(f, float)
    w_n = 2.0 * np.pi * bandwidth_hz
    lag = np.exp(-s * delay)
    return 1.0 / np.abs(inertia * (s**2 + (2.0 * damping * w_n * s + w_n**2) * lag))
