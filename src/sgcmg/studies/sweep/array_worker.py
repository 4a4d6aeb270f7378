"""The sweep's batch function and case check for array files: one array run per case, one row of pointing
metrics each (:func:`sgcmg.analysis.array_metrics.flat_array_metrics`).

``sgcmg sweep`` picks these when the sweep's ``base`` is an array file (a TOML file with an ``[array]``
section).  Varied keys are the array file's dotted keys (:func:`sgcmg.params.array.array_dotted_keys`):
``manoeuvre.angle_deg``, ``servo.bearing.coulomb_torque`` (every unit), ``unit2.bearing.coulomb_torque``
(unit-to-unit spread), ``unit3.misalign_s_deg`` (mounting misalignment), and so on.
"""

from __future__ import annotations

from ...analysis.array_checks import check_array
from ...analysis.array_metrics import array_run_metrics, flat_array_metrics
from ...params import ParameterError
from ...params.array import load_array, with_array_overrides
from ...sim.array_engine import simulate_array
from .spec import SweepError

__all__ = ["run_array_batch", "array_case_validator", "array_scenario", "ARRAY_BATCH"]

#: The batch function's name, as worker processes import it.
ARRAY_BATCH = "sgcmg.studies.sweep.array_worker:run_array_batch"


def array_scenario(scenario: dict) -> dict:
    """The overrides a sweep's scenario makes on an array file: its ``duration`` (``manoeuvre.duration``);
    any other scenario key belongs to a single servo and is an error."""
    extra = sorted(k for k in scenario if k != "duration")
    if extra:
        raise SweepError(f"scenario keys {extra}: a sweep over an array file takes only 'duration'; vary the "
                         "[manoeuvre] keys instead (e.g. \"manoeuvre.angle_deg\" in [grid])")
    return {"manoeuvre.duration": scenario["duration"]} if "duration" in scenario else {}


def array_case_validator(spec):
    """A function that builds (and so validates) one case's array set and runs its pre-run checks."""
    base = load_array(spec.base)
    scenario = array_scenario(spec.scenario)

    def validate(overrides: dict) -> None:
        try:
            check_array(with_array_overrides(base, {**scenario, **overrides}))
        except ParameterError as exc:
            raise SweepError(str(exc)) from None

    return validate


def run_array_batch(base: str, scenario: dict, cases: list) -> list[dict]:
    """Run array sweep cases and return one row of metrics each (the sweep engine's worker function).

    Parameters
    ----------
    base : str
        Path of the array file.
    scenario : dict
        The sweep's scenario (only ``duration`` applies).
    cases : list of (case_id, overrides)
    """
    base_ap = load_array(base)
    scen = array_scenario(scenario)
    rows = []
    for case_id, overrides in cases:
        try:
            ap = with_array_overrides(base_ap, {**scen, **overrides})
            run = simulate_array(ap, check=False)
        except ParameterError as exc:
            rows.append({"case_id": case_id, "status": "failed", "error": str(exc)})
            continue
        if not run.success:
            rows.append({"case_id": case_id, "status": "failed", "error": run.message})
            continue
        try:
            rows.append({"case_id": case_id, "status": "ok", "error": None,
                         **flat_array_metrics(array_run_metrics(run))})
        except Exception as exc:  # a metric that cannot be computed fails this case only
            rows.append({"case_id": case_id, "status": "failed", "error": f"metrics: {exc}"})
    return rows
