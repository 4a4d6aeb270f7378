"""The motor-side disturbance observer (DOB): its design rules.

Why a disturbance observer
--------------------------
With motor-encoder (collocated) feedback the PI speed loop already damps the
harmonic-drive mode; a notch at f_r takes that damping away.  What excites
the gimbal near f_r in the seed's servo is a *motor-side torque disturbance*:
cogging (24 periods/rev at 40 rpm = 16 Hz), torque ripple and the mesh
friction.  The remedy is to reject the disturbance where it enters, at the
motor, with a bandwidth well above 16 Hz.  A DOB (Ohnishi; Umeno & Hori, IEEE
TIE 38(5), 1991) estimates the torque that the nominal motor inertia does not
explain and cancels it inside the speed loop: friction compensation and
cogging/ripple rejection from one block, tuned from J_pw + J_hw, K_t and the
sample rate alone.

Discrete law (the kernel's speed loop, :mod:`sgcmg.sim.controllers`), at the
speed period T_s::

    r[k]     = (θ_m[k] − θ_m[k−1]) / T_s                 raw motor rate (mean over the period)
    d_raw[k] = K_t·(i*[k−1] + i*[k−2])/2 − J_n·(r[k] − r[k−1]) / T_s
    d̂[k]     = d̂[k−1] + a_q·(d_raw[k] − d̂[k−1]),   a_q = 1 − exp(−2π f_q T_s)
    i*[k]    = PI[k] + β·d̂[k] / K_t

``r[k] − r[k−1]`` is the angle's second difference, the acceleration averaged
over a triangle centred at ``k−1`` that spans the two previous current
references, hence their mean: for a rigid J_n and an ideal current loop the
estimate is exact.  Its linear model (the same law in z) is part of the one
speed-loop builder, :func:`sgcmg.analysis.linear.speed_loop`.

Tuning from the plant
---------------------
* J_n = J_pw + J_hw ('motor', default): the flexspline torque T_cfs/N is part
  of the estimated disturbance, so the observer also cancels the load's
  reaction and the speed loop sees the motor inertia alone.  'total' uses
  J_pw + J_hw + J_gwz/N² (a rigid-body observer).
* f_q (``compensation.observer_bandwidth``, 0 = automatic) = min(0.15·f_s,
  20·f_r): as fast as the sampled loop allows.  The delay of the sampled loop
  (backward difference, second difference and hold, about 1.5 periods) is what
  limits f_q: at 0.15·f_s (300 Hz at 2 kHz) the linear loop keeps GM ≈ 10 dB
  and PM ≈ 58° on the seed plant.
"""

from __future__ import annotations

from ..params import Params

__all__ = ["observer_nominal_inertia", "observer_bandwidth", "AUTO_RATE_FRACTION", "AUTO_RESONANCE_MULTIPLE"]

#: The automatic bandwidth: min(AUTO_RATE_FRACTION·f_s, AUTO_RESONANCE_MULTIPLE·f_r).
AUTO_RATE_FRACTION = 0.15
AUTO_RESONANCE_MULTIPLE = 20.0


def observer_nominal_inertia(p: Params) -> float:
    """Nominal inertia J_n of the observer (kg·m², motor shaft)."""
    d = p.derived()
    if p.compensation.observer_inertia == "total" or not p.harmonic:
        return d.total_inertia_at_motor
    return d.motor_side_inertia


def observer_bandwidth(p: Params) -> float:
    """Observer bandwidth f_q (Hz): ``compensation.observer_bandwidth``, or min(0.15·f_s, 20·f_r) when 0."""
    f_q = p.compensation.observer_bandwidth
    if f_q > 0.0:
        return f_q
    fs = p.control.speed_loop_rate
    f_r = p.derived().resonance_frequency
    if f_r is None:
        return AUTO_RATE_FRACTION * fs
    return min(AUTO_RATE_FRACTION * fs, AUTO_RESONANCE_MULTIPLE * f_r)
