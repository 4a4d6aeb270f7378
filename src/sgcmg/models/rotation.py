"""Attitude kinematics: vectors, quaternions and the kinematic law q̇ = ½·q ⊗ (0, ω).

Conventions (Schaub & Junkins, *Analytical Mechanics of Space Systems*, 4th ed., §3.5):
quaternions are scalar first, q = (q_0, q_1, q_2, q_3), and rotate body vectors
into the inertial frame, v_i = q ⊗ (0, v_b) ⊗ q*; ω is the body rate in the
body frame {b}.  Vectors are 3-tuples and quaternions 4-tuples in the kernel
laws (values, so nothing is allocated); the ``*_array`` twins take arrays of
shape (n, 3) and (n, 4) for analysis.
"""

import math

import numpy as np

from .._jit import law

__all__ = [
    "dot", "cross", "norm", "quat_mul", "quat_conj", "quat_normalize", "quat_rotate", "quat_rotate_inv",
    "quat_rate", "sym_solve", "sym_mul",
    "quat_mul_array", "quat_conj_array", "quat_rotate_array", "quat_rotate_inv_array", "rotation_vector_array",
]


@law
def dot(a, b):
    """a·b of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@law
def cross(a, b):
    """a × b of two 3-vectors."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@law
def norm(a):
    """|a| of a 3-vector."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@law
def quat_mul(a, b):
    """Hamilton product a ⊗ b (scalar first)."""
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@law
def quat_conj(q):
    """q* = (q_0, −q_1, −q_2, −q_3)."""
    return (q[0], -q[1], -q[2], -q[3])


@law
def quat_normalize(q):
    """q / |q|."""
    s = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


@law
def quat_rotate(q, v):
    """The body vector v in the inertial frame: the vector part of q ⊗ (0, v) ⊗ q* (q a unit quaternion).

    Written as v + 2·q_0·(u × v) + 2·u × (u × v), u = (q_1, q_2, q_3).
    """
    u = (q[1], q[2], q[3])
    c1 = cross(u, v)
    c2 = cross(u, c1)
    return (v[0] + 2.0 * (q[0] * c1[0] + c2[0]), v[1] + 2.0 * (q[0] * c1[1] + c2[1]),
            v[2] + 2.0 * (q[0] * c1[2] + c2[2]))


@law
def quat_rotate_inv(q, v):
    """The inertial vector v in the body frame: q* ⊗ (0, v) ⊗ q."""
    return quat_rotate(quat_conj(q), v)


@law
def quat_rate(q, w):
    """Kinematic law q̇ = ½·q ⊗ (0, ω), ω the body rate in {b} (rad/s); returns q̇ (1/s)."""
    return (0.5 * (-q[1] * w[0] - q[2] * w[1] - q[3] * w[2]),
            0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1]),
            0.5 * (q[0] * w[1] - q[1] * w[2] + q[3] * w[0]),
            0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0]))


@law
def sym_mul(m, v):
    """M·v for a symmetric 3×3 matrix M = (m_xx, m_yy, m_zz, m_xy, m_xz, m_yz)."""
    return (m[0] * v[0] + m[3] * v[1] + m[4] * v[2],
            m[3] * v[0] + m[1] * v[1] + m[5] * v[2],
            m[4] * v[0] + m[5] * v[1] + m[2] * v[2])


@law
def sym_solve(m, b):
    """x with M·x = b for a symmetric positive-definite 3×3 M = (m_xx, m_yy, m_zz, m_xy, m_xz, m_yz),
    by the adjugate (Cramer's rule)."""
    a, d, f, b_, c, e = m[0], m[1], m[2], m[3], m[4], m[5]
    # Cofactors of [[a, b_, c], [b_, d, e], [c, e, f]] (symmetric, so is its adjugate).
    A = d * f - e * e
    B = c * e - b_ * f
    C = b_ * e - c * d
    D = a * f - c * c
    E = b_ * c - a * e
    F = a * d - b_ * b_
    inv_det = 1.0 / (a * A + b_ * B + c * C)
    return ((A * b[0] + B * b[1] + C * b[2]) * inv_det,
            (B * b[0] + D * b[1] + E * b[2]) * inv_det,
            (C * b[0] + E * b[1] + F * b[2]) * inv_det)


# --- array twins (analysis) ----------------------------------------------------------------

def quat_mul_array(a, b):
    """a ⊗ b for arrays of quaternions, shape (n, 4) (or broadcastable)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
    b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
    return np.stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0], axis=-1)


def quat_conj_array(q):
    """q* for an array of quaternions, shape (n, 4)."""
    q = np.array(q, float)
    q[..., 1:] *= -1.0
    return q


def quat_rotate_array(q, v):
    """Body vectors v (n, 3) in the inertial frame, q (n, 4) unit quaternions."""
    q, v = np.asarray(q, float), np.asarray(v, float)
    u = q[..., 1:]
    c1 = np.cross(u, v)
    return v + 2.0 * (q[..., :1] * c1 + np.cross(u, c1))


def quat_rotate_inv_array(q, v):
    """Inertial vectors v (n, 3) in the body frame."""
    return quat_rotate_array(quat_conj_array(q), v)


def rotation_vector_array(q):
    """Rotation vectors θ·ê (rad) of quaternions (n, 4), the shorter way round."""
    q = np.asarray(q, float)
    v = np.where(q[..., :1] < 0.0, -q[..., 1:], q[..., 1:])
    c = np.abs(q[..., 0])
    s = np.linalg.norm(v, axis=-1)
    f = 2.0 * np.arctan2(s, c) / np.where(s > 0.0, s, 1.0)   # v = 0 where s = 0: any finite f
    return v * f[..., None]
