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
from collections.abc import Mapping, Sequence

from ..params import ParameterError, Params, with_overrides

__all__ = [
    "CHECKED_METRICS", "REPORTED_METRICS", "RATE_FLOOR_FRACTION", "compare_metrics", "convergence_check",
    "convergence_check_batch", "convergence_columns", "finer",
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
_MAX_SUBSTEPS = 1000  # the schema's upper bound of solver.substeps


def _scales(p: Params) -> dict[str, float]:
    from ..sim.scenarios import Scenario

    import numpy as np

    sc = Scenario.from_params(p.scenario)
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


def finer(p: Params) -> Params:
    """``p`` with the plant step halved (``solver.substeps`` doubled)."""
    n = 2 * p.solver.substeps
    if n > _MAX_SUBSTEPS:
        raise ParameterError(f"key 'solver.substeps' = {p.solver.substeps}: cannot be doubled for the "
                             f"convergence check (at most {_MAX_SUBSTEPS})")
    return with_overrides(p, {"solver.substeps": n}, origin="convergence check")


def convergence_check(p: Params, metrics: Mapping, tolerance: float = 0.01) -> dict:
    """Rerun ``p`` at half the plant step and compare its metrics with ``metrics``.

    Parameters
    ----------
    p : Params
        The parameter set of the run (``result.params``, duration included).
    metrics : mapping
        That run's metrics (``result.metrics()``).
    tolerance : float
        Largest relative change of a checked metric (:data:`CHECKED_METRICS`).

    Returns
    -------
    dict
        See :func:`compare_metrics`; plus ``substeps`` (coarse, fine).  When the
        fine run diverges, ``converged`` is False and ``error`` says why.
    """
    from ..sim.engine import simulate

    fine_p = finer(p)
    res = simulate(fine_p, check=False)
    if not res.success:
        return {"converged": False, "tolerance": tolerance, "max_change": math.inf, "worst_metric": None,
                "changes": {}, "fine": {}, "substeps": [p.solver.substeps, fine_p.solver.substeps],
                "error": f"the run at half the plant step stopped: {res.message}"}
    out = compare_metrics(metrics, res.metrics(linear=False), tolerance, _scales(p))
    out["substeps"] = [p.solver.substeps, fine_p.solver.substeps]
    return out


def convergence_check_batch(params: Sequence[Params], metrics: Sequence[Mapping | None],
                            tolerance: float = 0.01) -> list[dict | None]:
    """:func:`convergence_check` for many cases in one batch (for studies and sweeps).

    Cases whose ``metrics`` is None (failed runs) get None.  The fine runs
    share one kernel call per tick schedule, like :func:`sgcmg.sim.engine.run_batch`.
    """
    from ..sim.engine import simulate_batch

    out: list[dict | None] = [None] * len(params)
    groups: dict = {}
    for i, (p, m) in enumerate(zip(params, metrics)):
        if m is None:
            continue
        try:
            fp = finer(p)
        except ParameterError as exc:
            out[i] = {"converged": False, "tolerance": tolerance, "max_change": math.inf, "worst_metric": None,
                      "changes": {}, "fine": {}, "error": str(exc)}
            continue
        key = (p.control.current_loop_rate, p.control.speed_loop_rate, p.solver.save_rate, p.scenario.duration)
        groups.setdefault(key, []).append((i, fp))
    for group in groups.values():
        results = simulate_batch([fp for _, fp in group], signals=["gimbal_rate_cmd", "gimbal_rate", "output_torque"])
        for (i, fp), res in zip(group, results):
            if not res.success:
                out[i] = {"converged": False, "tolerance": tolerance, "max_change": math.inf, "worst_metric": None,
                          "changes": {}, "fine": {}, "error": f"the run at half the plant step stopped: {res.message}"}
                continue
            rep = compare_metrics(metrics[i], res.metrics(linear=False), tolerance, _scales(params[i]))
            rep["substeps"] = [params[i].solver.substeps, fp.solver.substeps]
            out[i] = rep
    return out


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
