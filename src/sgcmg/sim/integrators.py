"""Fixed-step plant integrators over one step with the inputs held (zero-order hold).

Each takes the state ``x`` (:class:`~sgcmg.sim.layout.State`), the held inputs
(u_d, u_q V, t_gw N·m), the packed parameters ``q``, the step ``h`` (s) and the
cogging reference ``ref`` (see :func:`sgcmg.sim.plant.plant_rates`), and returns
the state after the step.  The right-hand side sees the same cogging reference
in every stage; :func:`sgcmg.models.pmsm.cogging_phase` carries it to the
stage's angle.
"""

from .._jit import inline, inlined_block
from .layout import State
from .plant import advance_reference, plant_rates

__all__ = ["rk4_scheme", "rk4_step", "heun_step", "advance_tick"]


@inline
def _axpy(x, k, h):
    """x + h·k, field by field."""
    return State(x.i_d + h * k.i_d, x.i_q + h * k.i_q, x.motor_angle + h * k.motor_angle,
                 x.motor_speed + h * k.motor_speed, x.gimbal_angle + h * k.gimbal_angle,
                 x.gimbal_rate + h * k.gimbal_rate, x.dahl_torque + h * k.dahl_torque,
                 x.hysteresis_torque + h * k.hysteresis_torque)


def rk4_scheme(rhs, axpy, combine):
    """The classical Runge–Kutta step (4th order) over any state: the one RK4 of the plant and of the body.

    Returns ``step(x, h, p, a0, am, a1)``, a compiled (inlined) function: the stages
    ``k1 = rhs(x, p, a0)``, ``k2 = rhs(axpy(x, k1, h/2), p, am)``, ``k3 = rhs(axpy(x, k2, h/2), p, am)``,
    ``k4 = rhs(axpy(x, k3, h), p, a1)`` and ``combine(x, k1, k2, k3, k4, h/6)``, which is
    ``x + h/6·(k1 + 2·(k2 + k3) + k4)`` written for the state's type.  ``p`` is what every stage shares
    (the packed parameters, passed apart from the inputs so that the large tuple is never copied into
    another); ``a0``, ``am``, ``a1`` are the inputs at the step's start, middle and end (all three the
    same for inputs held over the step).
    """

    @inline
    def step(x, h, p, a0, am, a1):
        k1 = rhs(x, p, a0)
        k2 = rhs(axpy(x, k1, 0.5 * h), p, am)
        k3 = rhs(axpy(x, k2, 0.5 * h), p, am)
        k4 = rhs(axpy(x, k3, h), p, a1)
        return combine(x, k1, k2, k3, k4, h / 6.0)

    return step


@inline
def _rk4_sum(x, k1, k2, k3, k4, h6):
    """x + h6·(k1 + 2·(k2 + k3) + k4), field by field."""
    return State(x.i_d + h6 * (k1.i_d + 2.0 * (k2.i_d + k3.i_d) + k4.i_d),
                 x.i_q + h6 * (k1.i_q + 2.0 * (k2.i_q + k3.i_q) + k4.i_q),
                 x.motor_angle + h6 * (k1.motor_angle + 2.0 * (k2.motor_angle + k3.motor_angle) + k4.motor_angle),
                 x.motor_speed + h6 * (k1.motor_speed + 2.0 * (k2.motor_speed + k3.motor_speed) + k4.motor_speed),
                 x.gimbal_angle + h6 * (k1.gimbal_angle + 2.0 * (k2.gimbal_angle + k3.gimbal_angle) + k4.gimbal_angle),
                 x.gimbal_rate + h6 * (k1.gimbal_rate + 2.0 * (k2.gimbal_rate + k3.gimbal_rate) + k4.gimbal_rate),
                 x.dahl_torque + h6 * (k1.dahl_torque + 2.0 * (k2.dahl_torque + k3.dahl_torque) + k4.dahl_torque),
                 x.hysteresis_torque + h6 * (k1.hysteresis_torque + 2.0 * (k2.hysteresis_torque
                                                                          + k3.hysteresis_torque)
                                             + k4.hysteresis_torque))


_plant_rk4 = rk4_scheme(plant_rates, _axpy, _rk4_sum)


@inline
def rk4_step(x, u_d, u_q, t_gw, q, h, ref):
    """One classical Runge–Kutta step (4th order) of the plant (:func:`rk4_scheme`)."""
    held = (u_d, u_q, t_gw, ref)
    return _plant_rk4(x, h, q, held, held, held)


@inline
def heun_step(x, u_d, u_q, t_gw, q, h, ref):
    """One Heun step (explicit trapezoidal, 2nd order)."""
    held = (u_d, u_q, t_gw, ref)
    k1 = plant_rates(x, q, held)
    k2 = plant_rates(_axpy(x, k1, h), q, held)
    hh = 0.5 * h
    return State(x.i_d + hh * (k1.i_d + k2.i_d), x.i_q + hh * (k1.i_q + k2.i_q),
                 x.motor_angle + hh * (k1.motor_angle + k2.motor_angle),
                 x.motor_speed + hh * (k1.motor_speed + k2.motor_speed),
                 x.gimbal_angle + hh * (k1.gimbal_angle + k2.gimbal_angle),
                 x.gimbal_rate + hh * (k1.gimbal_rate + k2.gimbal_rate),
                 x.dahl_torque + hh * (k1.dahl_torque + k2.dahl_torque),
                 x.hysteresis_torque + hh * (k1.hysteresis_torque + k2.hysteresis_torque))


@inlined_block
def advance_tick(x, u_d, u_q, t_gw, q, ref):
    """The plant over one tick: ``q.substeps`` steps of ``q.method`` with the inputs held.

    Returns (state, cogging reference) at the tick's end; the reference is carried from
    step to step by the series of :func:`sgcmg.models.pmsm.cogging_phase`.  An inlined block
    (:data:`sgcmg._jit.inlined_block`): its six copies of the right-hand side (four RK4 stages, two
    Heun stages) are built and typed once, not again in the servo period and in each of its hosts.
    The RK4 stages are called here directly, not through :func:`rk4_step`, and call
    :func:`~sgcmg.sim.plant.plant_rates` directly: two levels of IR inlining fewer, which took the tick's
    compile from 9.3 s to 6.9 s (numba's pass timers, 2-core machine), the code the same.
    """
    substeps = int(q.substeps)
    h = q.dt / substeps
    for _ in range(substeps):
        if q.method == 4.0:
            # rk4_step's body, one IR-inlining level fewer (above).
            held = (u_d, u_q, t_gw, ref)
            x = _plant_rk4(x, h, q, held, held, held)
        else:
            x = heun_step(x, u_d, u_q, t_gw, q, h, ref)
        ref = advance_reference(ref, x, q)
    return x, ref
