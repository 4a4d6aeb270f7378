"""Numerical trust, by rerunning: a case again at half the plant step, its metrics compared.

See :mod:`sgcmg.analysis.convergence` for the comparison and its tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from ..analysis.convergence import compare_metrics, metric_floors
from ..analysis.evaluate import run_metrics
from ..params import ParameterError, Params, with_overrides
from ..sim.engine import simulate, simulate_batch

__all__ = ["finer", "convergence_check", "convergence_check_batch"]

_MAX_SUBSTEPS = 1000  # the schema's upper bound of solver.substeps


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
    fine_p = finer(p)
    res = simulate(fine_p, check=False)
    if not res.success:
        return {"converged": False, "tolerance": tolerance, "max_change": math.inf, "worst_metric": None,
                "changes": {}, "fine": {}, "substeps": [p.solver.substeps, fine_p.solver.substeps],
                "error": f"the run at half the plant step stopped: {res.message}"}
    out = compare_metrics(metrics, run_metrics(res, linear=False), tolerance, metric_floors(p))
    out["substeps"] = [p.solver.substeps, fine_p.solver.substeps]
    return out


def convergence_check_batch(params: Sequence[Params], metrics: Sequence[Mapping | None],
                            tolerance: float = 0.01) -> list[dict | None]:
    """:func:`convergence_check` for many cases in one batch (for studies and sweeps).

    Cases whose ``metrics`` is None (failed runs) get None.  The fine runs
    share one kernel call per tick schedule, like :func:`sgcmg.sim.engine.run_batch`.
    """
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
            rep = compare_metrics(metrics[i], run_metrics(res, linear=False), tolerance, metric_floors(params[i]))
            rep["substeps"] = [params[i].solver.substeps, fp.solver.substeps]
            out[i] = rep
    return out


