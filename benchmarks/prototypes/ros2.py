"""Prototype: a two-stage linearly implicit Rosenbrock step (ROS2) in place of RK4, measured against RK4.

The kernel's only stiff terms are the friction regularisation bands (motor, bearing, twist rate) and,
mildly, the electrical pole.  ROS2 (Verwer, Spee, Blom & Hundsdorfer, SIAM J. Sci. Comput. 20(4),
1999) treats them implicitly through a block Jacobian (two 2×2 solves per stage) at two right-hand
sides per step instead of RK4's four.  This script builds the kernel privately with the Heun step
replaced by ROS2 (a fresh numba cache; ``solver.method = 'rk2'`` then runs ROS2) and prints

* the speed (ns per tick) of RK4, ROS2 and Heun on the benchmark case;
* the benchmark's accuracy figure (largest relative metric change against RK4 at a quarter step) for each;
* the breakaway from rest (ideal encoders, 0.3 s) against RK4 at an eighth of the step.

    python benchmarks/prototypes/ros2.py

Result on the 2-core development machine (Intel Xeon, x86-64-v3 build), see benchmarks/README.md:
ROS2 runs at 64 ns per tick against RK4's 79, but its accuracy figure is 4.0e-5 against RK4's 7.5e-6
(the target is 1e-5) and its breakaway error 3.9e-4 against 8e-6 in the motor speed: it does not hold
RK4's accuracy, so it is not part of the package.
"""

import math
import os
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_CACHE_DIR", tempfile.mkdtemp(prefix="sgcmg-ros2-"))

import numpy as np  # noqa: E402

from sgcmg._jit import inline  # noqa: E402
from sgcmg.sim import integrators  # noqa: E402
from sgcmg.sim.integrators import _axpy  # noqa: E402
from sgcmg.sim.layout import State  # noqa: E402
from sgcmg.sim.plant import plant_rhs  # noqa: E402

ROS2_GAMMA = 1.0 + 0.5 ** 0.5


@inline
def stiff_jacobian(x, q):
    """The stiff part of ∂f/∂x at x: the electrical (i_d, i_q) block and the friction bands' (ω_m, δ̇) block.

    Electrical: the exact Jacobian of the voltage equations at the held speed,
    ``[[−R/L_d, ω_e·L_q/L_d], [−ω_e·L_d/L_q, −R/L_q]]``.  Mechanical: inside a regularisation band a
    friction law is a damper of slope T/band (motor Coulomb and mesh Stribeck on ω_m, the bearing's
    Coulomb on δ̇, the hysteresis term on the twist rate ω_m/N − δ̇), plus the viscous terms.  The
    coupling between the blocks (back-EMF, torque) is left out: a W-method needs no exact Jacobian.

    Returns
    -------
    (j_dd, j_dq, j_qd, j_qq, j_mm, j_mg, j_gm, j_gg) : floats, 1/s
        Rows and columns (d, q) and (m = ω_m, g = δ̇).
    """
    w_e = q.p_n * x.motor_speed
    j_dd = -q.r_s * q.inv_ld
    j_dq = w_e * q.l_q * q.inv_ld
    j_qd = -w_e * q.l_d * q.inv_lq
    j_qq = -q.r_s * q.inv_lq
    w_m = x.motor_speed
    w_g = x.gimbal_rate
    in_m = 1.0 if abs(w_m) * q.inv_band_motor < 1.0 else 0.0
    in_g = 1.0 if abs(w_g) * q.inv_band_bear < 1.0 else 0.0
    c_m = (q.tfp_c * q.inv_band_motor) * in_m + q.tfp_v
    c_g = (q.k_c * q.coulomb_on * q.inv_band_bear) * in_g + q.k_v
    if q.direct == 0.0:
        c_m += (max(q.t_c, q.t_s) * q.inv_band_motor) * in_m + q.k_vh
        tw = x.motor_angle * q.inv_ratio - x.gimbal_angle
        in_t = 1.0 if abs(w_m * q.inv_ratio - w_g) * q.inv_band_twist < 1.0 else 0.0
        c_t = q.k_st * math.sqrt(abs(tw)) * q.inv_band_twist * in_t if q.alpha == 0.5 else \
            q.k_st * abs(tw) ** q.alpha * q.inv_band_twist * in_t
        n_inv = q.inv_ratio
        j_mm = -(c_m + c_t * n_inv * n_inv) * q.inv_j_m
        j_mg = c_t * n_inv * q.inv_j_m
        j_gm = c_t * n_inv * q.inv_j_l
        j_gg = -(c_g + c_t) * q.inv_j_l
        return j_dd, j_dq, j_qd, j_qq, j_mm, j_mg, j_gm, j_gg
    j = -(c_m + c_g) * q.inv_j_m
    return j_dd, j_dq, j_qd, j_qq, j, 0.0, 0.0, j


@inline
def _solve_w(k, a):
    """(I − a)⁻¹·k for the block matrix a = γh·J of :func:`stiff_jacobian`: two 2×2 solves,
    the other states unchanged."""
    a_dd, a_dq, a_qd, a_qq, a_mm, a_mg, a_gm, a_gg = a
    m11, m12, m21, m22 = 1.0 - a_dd, -a_dq, -a_qd, 1.0 - a_qq
    inv = 1.0 / (m11 * m22 - m12 * m21)
    i_d = (m22 * k.i_d - m12 * k.i_q) * inv
    i_q = (m11 * k.i_q - m21 * k.i_d) * inv
    n11, n12, n21, n22 = 1.0 - a_mm, -a_mg, -a_gm, 1.0 - a_gg
    inv = 1.0 / (n11 * n22 - n12 * n21)
    w_m = (n22 * k.motor_speed - n12 * k.gimbal_rate) * inv
    w_g = (n11 * k.gimbal_rate - n21 * k.motor_speed) * inv
    return State(i_d, i_q, k.motor_angle, w_m, k.gimbal_angle, w_g, k.dahl_torque)


@inline
def ros2_step(x, u_d, u_q, t_gw, q, h, ref):
    """One step of the two-stage linearly implicit Rosenbrock method ROS2 (2nd order, L-stable).

    Verwer, Spee, Blom & Hundsdorfer, SIAM J. Sci. Comput. 20(4), 1999::

        (I − γhJ)·k1 = f(x),   (I − γhJ)·k2 = f(x + h·k1) − 2·k1,   x' = x + h·(3/2·k1 + 1/2·k2)

    with γ = 1 + 1/√2 and J the stiff part of the Jacobian (:func:`stiff_jacobian`);
    the method keeps its order for any J (a W-method), so the friction bands and the electrical pole
    are treated implicitly at the cost of two small solves.
    """
    gh = ROS2_GAMMA * h
    j = stiff_jacobian(x, q)
    a = (gh * j[0], gh * j[1], gh * j[2], gh * j[3], gh * j[4], gh * j[5], gh * j[6], gh * j[7])
    k1 = _solve_w(plant_rhs(x, u_d, u_q, t_gw, q, ref), a)
    f2 = plant_rhs(_axpy(x, k1, h), u_d, u_q, t_gw, q, ref)
    k2 = _solve_w(_axpy(f2, k1, -2.0), a)
    return State(x.i_d + h * (1.5 * k1.i_d + 0.5 * k2.i_d), x.i_q + h * (1.5 * k1.i_q + 0.5 * k2.i_q),
                 x.motor_angle + h * (1.5 * k1.motor_angle + 0.5 * k2.motor_angle),
                 x.motor_speed + h * (1.5 * k1.motor_speed + 0.5 * k2.motor_speed),
                 x.gimbal_angle + h * (1.5 * k1.gimbal_angle + 0.5 * k2.gimbal_angle),
                 x.gimbal_rate + h * (1.5 * k1.gimbal_rate + 0.5 * k2.gimbal_rate),
                 x.dahl_torque + h * (1.5 * k1.dahl_torque + 0.5 * k2.dahl_torque))




def main() -> int:
    integrators.heun_step = ros2_step   # before anything compiles: 'rk2' now runs ROS2
    import sgcmg
    from sgcmg.bench.run import _compare_metrics

    def worst(m, ref):
        rel, near = _compare_metrics(m, ref)
        counted = {k: v for k, v in rel.items() if k not in near}
        key = max(counted, key=counted.get)
        return counted[key], key

    names = {"rk4": "RK4", "rk2": "ROS2"}
    bench = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": "sine", "scenario.duration": 20.0,
                                                                  "control.speed_bandwidth": 5.0})
    ref = sgcmg.simulate(sgcmg.with_overrides(bench, {"solver.substeps": 4})).metrics(linear=False)
    for method in ("rk4", "rk2"):
        p = sgcmg.with_overrides(bench, {"solver.method": method})
        sgcmg.simulate(p, 0.1)
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            r = sgcmg.simulate(p)
            walls.append(time.perf_counter() - t0)
        acc, key = worst(r.metrics(linear=False), ref)
        print(f"{names[method]:5s} {min(walls) / r.stats['ticks'] * 1e9:6.1f} ns/tick; accuracy {acc:.2g} ({key})")
    p0 = sgcmg.with_overrides(bench, {"scenario.name": "constant", "solver.save_rate": 20000.0,
                                      "sensors.motor_encoder_bits": 0, "sensors.gimbal_encoder_bits": 0})
    fine = sgcmg.simulate(sgcmg.with_overrides(p0, {"solver.substeps": 8}), 0.3)
    for method in ("rk4", "rk2"):
        r = sgcmg.simulate(sgcmg.with_overrides(p0, {"solver.method": method}), 0.3)
        errs = {k: float(np.max(np.abs(r[k] - fine[k])) / np.max(np.abs(fine[k])))
                for k in ("motor_speed", "gimbal_rate", "i_q", "flexspline_torque")}
        print(f"{names[method]:5s} breakaway: " + ", ".join(f"{k} {v:.2g}" for k, v in errs.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
