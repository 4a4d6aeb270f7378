"""CMG steering: the singularity-robust inverse, its singularity measure and the gimbal-rate limit.

The array's rotor momentum h_a = Σ h_i·s_i(δ_i) changes as ḣ_a = A·δ̇ with the
Jacobian A = [h_1·t_1 … h_n·t_n] (3×n, t_i the output axes).  Steering asks
for the gimbal rates that give a commanded ḣ_a (Nakamura & Hanafusa 1986;
Wie, *Space Vehicle Dynamics and Control*, 2nd ed., §7.8)::

    δ̇ = Aᵀ·(A·Aᵀ + λ·1)⁻¹·ḣ_cmd
    m = √det(A·Aᵀ) / h̄³                   (singularity measure, 0 when singular)
    λ = λ_0·h̄²·exp(−μ·m²)                  (the weight grows as m falls)

h̄ is the units' mean rotor momentum, so m and λ_0 are dimensionless.  Far from
a singularity λ is negligible and δ̇ is the minimum-norm solution (A·δ̇ =
ḣ_cmd); near one the inverse trades a torque error for bounded rates: each
singular value σ of A becomes σ/(σ² + λ) ≤ 1/(2√λ).  A rate vector with a
component above the limit is scaled as a whole, which keeps the torque's
direction.
"""

import math

import numpy as np

from .._jit import law
from ..models.rotation import sym_solve

__all__ = ["sym_det", "steering_rates", "limit_rates", "singularity_measure_array"]


@law
def sym_det(m):
    """det of a symmetric 3×3 matrix (xx, yy, zz, xy, xz, yz)."""
    a, d, f, b, c, e = m[0], m[1], m[2], m[3], m[4], m[5]
    return a * (d * f - e * e) - b * (b * f - c * e) + c * (b * e - c * d)


@law
def steering_rates(a, hdot, lambda0, mu, h_ref, rates):
    """Gimbal-rate commands (rad/s) of the singularity-robust inverse, written into ``rates``.

    Parameters
    ----------
    a : float[n, 3]
        Columns of the Jacobian, h_i·t_i (N·m·s), in {b}.
    hdot : 3-tuple
        Commanded ḣ_a, N·m.
    lambda0, mu : float
        λ_0 and μ of the weight's schedule (dimensionless).
    h_ref : float
        h̄, N·m·s.
    rates : float[n]
        Output.

    Returns
    -------
    (m, lam) : the singularity measure and the weight λ/h̄² used (both dimensionless).
    """
    n = a.shape[0]
    m6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for i in range(n):
        x, y, z = a[i, 0], a[i, 1], a[i, 2]
        m6 = (m6[0] + x * x, m6[1] + y * y, m6[2] + z * z, m6[3] + x * y, m6[4] + x * z, m6[5] + y * z)
    det = sym_det(m6)
    m = math.sqrt(max(det, 0.0)) / (h_ref * h_ref * h_ref)
    lam = lambda0 * math.exp(-mu * m * m)
    lh = lam * h_ref * h_ref
    # The matrix is positive definite for λ > 0, or for a non-singular A.
    y0, y1, y2 = sym_solve((m6[0] + lh, m6[1] + lh, m6[2] + lh, m6[3], m6[4], m6[5]), hdot)
    for i in range(n):
        rates[i] = a[i, 0] * y0 + a[i, 1] * y1 + a[i, 2] * y2
    return m, lam


@law
def limit_rates(rates, limit):
    """Scale ``rates`` (rad/s) in place so that none exceeds ``limit`` (rad/s); returns the factor (≤ 1)."""
    top = 0.0
    for i in range(rates.shape[0]):
        top = max(top, abs(rates[i]))
    if top <= limit:
        return 1.0
    k = limit / top
    for i in range(rates.shape[0]):
        rates[i] *= k
    return k


def singularity_measure_array(t_axes, h, h_ref=None) -> float:
    """m = √det(A·Aᵀ)/h̄³ of output axes ``t_axes`` (n, 3) and momenta ``h`` (n,) (NumPy)."""
    h = np.asarray(h, float)
    a = np.asarray(t_axes, float) * h[:, None]
    h_ref = float(np.mean(h)) if h_ref is None else h_ref
    return math.sqrt(max(float(np.linalg.det(a.T @ a)), 0.0)) / h_ref**3
