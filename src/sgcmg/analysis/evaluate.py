"""From a parameter set or a finished run to the spec's metrics and the linear speed loop."""

from __future__ import annotations

import dataclasses
import functools

from ..params import Params
from ..params.schema import BearingParams, ScenarioParams
from .linear import SpeedLoop, rigid_plant, two_inertia_plant
from .metrics import compute_metrics

__all__ = ["linear_plant", "linear_speed_loop", "margins", "run_metrics"]


def linear_plant(p: Params):
    """Linearised plant, motor torque → (motor speed, gimbal rate), friction as viscous terms only.

    Harmonic drive: two inertias J_pw + J_hw and J_gwz joined by K1 (hysteresis,
    Coulomb and Stribeck terms dropped); direct drive: one rigid inertia.
    """
    d = p.derived()
    if p.harmonic:
        return two_inertia_plant(d.motor_side_inertia, d.load_inertia, p.harmonic_drive.stiffness, d.ratio,
                                 c_m=p.motor.viscous_coeff + p.harmonic_drive.viscous_coeff,
                                 c_L=p.bearing.viscous_coeff)
    return rigid_plant(d.motor_side_inertia, p.motor.viscous_coeff + p.bearing.viscous_coeff)


def _observer(p: Params):
    """(nominal inertia, bandwidth, gain) of the disturbance observer, or None when it is off."""
    if p.compensation.strategy != "dob":
        return None
    from ..control import compensation as comp

    return (comp.observer_nominal_inertia(p), comp.observer_bandwidth(p), p.compensation.observer_gain)


def linear_speed_loop(p: Params, notch_frequency: float | None = None, *, plant=None) -> SpeedLoop:
    """The linear discrete speed loop of ``p`` as configured: PI, notch, disturbance observer.

    Parameters
    ----------
    p : Params
    notch_frequency : float, optional
        Notch centre (Hz) instead of the configured one (a scheduled notch is
        analysed at each centre of its schedule).
    plant : control.StateSpace, optional
        Continuous plant (default :func:`linear_plant`).
    """
    from ..control.compensation import compensated_speed_loop
    from ..sim.pack import notch_coefficients_for

    d = p.derived()
    notch = notch_coefficients_for(p, notch_frequency) if p.filters.notch else None
    return compensated_speed_loop(
        linear_plant(p) if plant is None else plant, d.torque_constant, d.speed_kp, d.speed_ki,
        p.control.speed_loop_rate, p.control.current_bandwidth, p.sensors.rate_filter_cutoff,
        feedback=p.control.feedback, N=d.ratio, notch=notch, dob=_observer(p))


@functools.lru_cache(maxsize=256)
def _margins(p: Params) -> tuple[float | None, float | None]:
    from ..studies.resonance import worst_margins

    m = worst_margins(p)
    return m["gain_margin_db"], m["phase_margin_deg"]


def margins(p: Params) -> tuple[float | None, float | None]:
    """Gain (dB) and phase (deg) margins of the speed loop as configured (notch, observer, schedule).

    Cached on the parameter set with the scenario and the bearing's nonlinear friction reset,
    since the linear loop does not see them: a Monte Carlo over friction shares one loop.
    """
    key = dataclasses.replace(p, scenario=ScenarioParams(),
                              bearing=BearingParams(viscous_coeff=p.bearing.viscous_coeff))
    return _margins(key)


def run_metrics(result, linear: bool = True) -> dict:
    """The spec's metrics of a run, plus its counters (saturation, clamping, sticking).

    ``metrics.start`` is used as set, or half the run when the run is shorter.
    """
    p = result.params
    d = p.derived()
    start = p.metrics.start if p.metrics.start < 0.9 * float(result.t[-1]) else 0.5 * float(result.t[-1])
    gm = pm = None
    if linear:
        gm, pm = margins(p)
    m = compute_metrics(result.t, result["gimbal_rate_cmd"], result["gimbal_rate"], result["output_torque"],
                        d.angular_momentum, drive=p.drive.kind, scenario=p.scenario.name, metrics_start=start,
                        split_frequency=p.metrics.split_frequency,
                        zero_crossing_window=p.metrics.zero_crossing_window,
                        predicted_resonance_frequency=d.resonance_frequency,
                        gain_margin_db=gm, phase_margin_deg=pm)
    m.update({k: v for k, v in result.stats.items() if k not in ("wall_time",)})
    return m
