"""Numerical trust: rerun at half the plant step and compare the metrics.

The plant is integrated with ``solver.substeps`` fixed steps per current-loop
tick (inputs held over the tick, so the controllers are unchanged).  Doubling
``substeps`` halves the plant step h; with RK4 the integration error falls by
about 2⁴ = 16, so the change between the two runs estimates the error of the
coarse one.  A metric whose relative change exceeds ``tolerance`` rests on
the step size, not on the model: the run is flagged ``converged = False``.

Relative change of metric m between the coarse value a and the fine value b::

    rel = |b − a| / max(|a|, floor_m)

The floor keeps metrics that are near zero by design (the mean rate error of
a well-tuned loop, the error around zero crossings) from reporting a huge
relative change for a tiny absolute one: for rate-error metrics it is
``RATE_FLOOR_FRACTION`` of the largest commanded rate, for the output-torque
error the same fraction of h·max|δ̇_cmd|.

Metrics from the linear model (margins, predicted resonance) and settings
(``split_frequency``, ``metrics_start``) do not depend on the step and are not
compared; the saturation and stick counters are reported but do not set the
flag (they count discrete events and may move by one sample).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from ..params import Params
from ..sim.scenarios import Scenario

__all__ = [
    "CHECKED_METRICS", "REPORTED_METRICS", "RATE_FLOOR_FRACTION", "compare_metrics", "metric_floors",
    "convergence_columns", "MOST_RESOLVING_SUBSTEPS", "CONVERGING_SHRINK", "resolving_substeps",
]

#: Metrics whose relative change sets the ``converged`` flag.
CHECKED_METRICS = (
    "rate_error_mean", "rate_error_rms", "rate_error_max", "rate_error_lowfreq_rms", "rate_error_highfreq_rms",
    "zero_crossing_error_max", "output_torque_error_rms",
)
#: Metrics whose change is reported but does not set the flag.
REPORTED_METRICS = (
    "resonance_peak_frequency", "voltage_saturation_time", "current_limit_time", "integrator_clamp_time",
    "stick_events", "stick_time",
)
#: Floor of the relative-change denominator for rate-error metrics, as a fraction of max|δ̇_cmd|.
RATE_FLOOR_FRACTION = 1e-3


def metric_floors(p: Params) -> dict[str, float]:
    """Smallest denominator of each checked metric's relative change (absolute, in its unit)."""
    sc = Scenario.from_params(p.scenario, p.setup.mode)
    t = np.linspace(0.0, p.scenario.duration, 2001)
    w = float(np.max(np.abs(sc.command(t)))) or 1e-3
    floor = RATE_FLOOR_FRACTION * w
    h = p.derived().angular_momentum
    out = {m: floor for m in CHECKED_METRICS}
    out["output_torque_error_rms"] = max(floor * h, 1e-12)
    return out


def compare_metrics(coarse: Mapping, fine: Mapping, tolerance: float = 0.01,
                    floors: Mapping[str, float] | None = None) -> dict:
    """Relative change of each metric from ``coarse`` to ``fine``, and the verdict.

    Parameters
    ----------
    coarse, fine : mapping
        Metric dicts of the same case at plant step h and h/2.
    tolerance : float
        Largest relative change of a checked metric for ``converged``.
    floors : mapping, optional
        Smallest denominator per metric (absolute, in the metric's unit).

    Returns
    -------
    dict
        ``converged`` (bool), ``tolerance``, ``max_change`` (largest relative
        change of a checked metric), ``worst_metric``, ``changes`` (metric →
        relative change, None where a value is missing in both) and
        ``fine`` (the fine run's values of the compared metrics).
    """
    floors = floors or {}
    changes: dict[str, float | None] = {}
    for key in CHECKED_METRICS + REPORTED_METRICS:
        if key not in coarse and key not in fine:
            continue
        a, b = coarse.get(key), fine.get(key)
        if a is None and b is None:
            changes[key] = None
            continue
        if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            changes[key] = math.inf
            continue
        den = max(abs(a), floors.get(key, 0.0), 1e-300)
        changes[key] = abs(b - a) / den
    checked = {k: v for k, v in changes.items() if k in CHECKED_METRICS and v is not None}
    worst = max(checked, key=checked.get) if checked else None
    max_change = checked[worst] if worst else 0.0
    return {
        "converged": bool(max_change <= tolerance),
        "tolerance": tolerance,
        "max_change": max_change,
        "worst_metric": worst,
        "changes": changes,
        "fine": {k: fine.get(k) for k in changes},
    }


def convergence_columns(report: Mapping | None) -> dict:
    """Flat columns of a convergence report for a results table (one row per case).

    ``converged`` (bool or None), ``convergence_max_change`` (float or None) and
    ``convergence_worst_metric`` (str or None).
    """
    if report is None:
        return {"converged": None, "convergence_max_change": None, "convergence_worst_metric": None}
    mc = report.get("max_change")
    return {"converged": report.get("converged"),
            "convergence_max_change": None if mc is None or not math.isfinite(mc) else float(mc),
            "convergence_worst_metric": report.get("worst_metric")}


#: Most plant steps per tick :func:`resolving_substeps` goes to.
MOST_RESOLVING_SUBSTEPS = 16
#: A doubling of the steps converges where it shrinks the change at least this much (RK4 shrinks a resolved
#: step's change by about 16, Heun by 4; a change that does not shrink is not the step's: quantised feedback
#: flips counts at any step).
CONVERGING_SHRINK = 2.0


def resolving_substeps(change: Callable[[int], float], start: int,
                       most: int = MOST_RESOLVING_SUBSTEPS) -> tuple[int, list[float]]:
    """The plant steps per tick, doubled from ``start``, at which twice as many move nothing that matters.

    ``change(s)``: how far ``2·s`` steps per tick move the run from ``s``, over its tolerance (at most 1:
    resolved).  The steps are doubled while the change is above 1, each doubling shrinks it by at least
    :data:`CONVERGING_SHRINK` and the check's finer run stays within ``most``; where a doubling does not
    shrink it, the step is not what moves the run, and the coarser step is kept.

    Returns (the steps per tick, the changes checked in order: ``change(start)``, ``change(2·start)``, ...).
    """
    steps, changes = start, [change(start)]
    while changes[-1] > 1.0 and 4 * steps <= most:
        changes.append(change(2 * steps))
        if changes[-1] > changes[-2] / CONVERGING_SHRINK:
            break
        steps *= 2
    return steps, changes
