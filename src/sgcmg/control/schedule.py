"""The scheduled notch: its centre follows the loaded resonance of the flexspline.

Under load the K_st·|Δθ|^α term stiffens the flexspline: its tangent stiffness
K1 + α·K_st·Δθ^(α−1) on the loading curve (:func:`sgcmg.models.harmonic_drive.tangent_stiffness`)
moves the two-inertia resonance up.  The kernel looks the notch centre up in
a table of (|T_cfs|, f_r) built here, at the flexspline torque the observer
estimates.
"""

from __future__ import annotations

import math

import numpy as np

from ..models.harmonic_drive import tangent_stiffness
from ..models.two_inertia import frequencies
from ..params import Params

__all__ = ["resonance_at_load", "reference_load_torque", "notch_schedule_table"]


def resonance_at_load(p: Params, torque: float) -> tuple[float, float]:
    """(f_a, f_r) in Hz of the two-inertia model with the tangent stiffness at flexspline torque |T| (N·m)."""
    d = p.derived()
    hd = p.harmonic_drive
    k = tangent_stiffness(float(torque), hd.stiffness, hd.hysteresis_coeff, hd.hysteresis_exp)
    return frequencies(d.motor_side_inertia, d.load_inertia, k, d.ratio)


def reference_load_torque(p: Params) -> float:
    """Steady flexspline torque of the seed's constant-rate case, N·m: the bearing's sliding friction.

    2·K_c for the 'sum' friction reading, K_c for 'dahl' (docs/parameters.md §V6),
    plus K_v at 2 deg/s; if that is 0, a hundredth of the largest torque the motor
    can put through the gear.
    """
    br = p.bearing
    t = br.coulomb_torque * (2.0 if br.friction_model == "sum" else 1.0) + br.viscous_coeff * math.radians(2.0)
    if t > 0.0:
        return t
    d = p.derived()
    return 0.01 * d.ratio * d.torque_constant * d.current_limit


def notch_schedule_table(p: Params, n_points: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints of the scheduled notch: |T_cfs| (N·m) and the notch centre f_r there (Hz).

    The first point is T = 0; the others are log-spaced from 1/100 to 10 times
    :func:`reference_load_torque`.  Centres are clamped to 0.4·f_s (the speed
    loop's Nyquist frequency is 0.5·f_s), which caps the infinite tangent
    stiffness at zero load for α < 1.
    """
    t_ref = reference_load_torque(p)
    torques = np.concatenate([[0.0], np.geomspace(0.01 * t_ref, 10.0 * t_ref, n_points - 1)])
    f_max = 0.4 * p.control.speed_loop_rate
    freqs = np.array([min(resonance_at_load(p, t)[1], f_max) for t in torques])
    return torques, freqs
