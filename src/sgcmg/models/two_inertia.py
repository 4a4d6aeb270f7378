"""The two-inertia model of motor, harmonic drive and gimbal (the seed's two equations, linear).

Referred to the load side, the motor-side inertia J_m (J_pw + J_hw) weighs
J_m·N²; the flexspline is a spring K between it and the gimbal J_L (J_gwz).
With friction linearised to viscous terms (c_m at the motor, c_L at the
gimbal, c_tw on the twist), in the state x = [Δθ = θ_m/N − δ, ω_m, δ̇]::

    Δθ̇       = ω_m/N − δ̇
    J_m ω̇_m  = T_e − c_m ω_m − (K Δθ + c_tw (ω_m/N − δ̇)) / N
    J_L δ̈    = K Δθ + c_tw (ω_m/N − δ̇) − c_L δ̇

Its anti-resonance (motor locked) is ω_a = √(K/J_L) and its resonance
ω_r = √(K·(1/J_L + 1/(J_m N²))) (docs/parameters.md §V3).
"""

import math

import numpy as np

__all__ = ["frequencies", "stiffness_for_resonance", "state_matrices"]


def frequencies(j_m: float, j_l: float, k: float, n: float) -> tuple[float, float]:
    """(f_a, f_r) in Hz: the anti-resonance √(K/J_L)/2π and the resonance √(K(1/J_L + 1/(J_m N²)))/2π."""
    w_a = math.sqrt(k / j_l)
    w_r = math.sqrt(k * (1.0 / j_l + 1.0 / (j_m * n * n)))
    return w_a / (2.0 * math.pi), w_r / (2.0 * math.pi)


def stiffness_for_resonance(f_r: float, j_m: float, j_l: float, n: float) -> float:
    """The spring K (N·m/rad, output side) that puts the resonance at f_r (Hz)."""
    return (2 * math.pi * f_r) ** 2 / (1.0 / j_l + 1.0 / (j_m * n**2))


def state_matrices(j_m: float, j_l: float, k: float, n: float, c_m: float = 0.0, c_l: float = 0.0,
                   c_tw: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the module's equations: input T_e (N·m), outputs ω_m and δ̇ (rad/s)."""
    A = np.array([
        [0.0, 1.0 / n, -1.0],
        [-k / (n * j_m), -(c_m + c_tw / n**2) / j_m, c_tw / (n * j_m)],
        [k / j_l, c_tw / (n * j_l), -(c_l + c_tw) / j_l],
    ])
    B = np.array([[0.0], [1.0 / j_m], [0.0]])
    C = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return A, B, C, np.zeros((2, 1))
