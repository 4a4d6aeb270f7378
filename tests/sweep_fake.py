"""A stand-in for ``sgcmg.sim.engine:run_batch`` with metrics known in closed form.

Metrics are simple arithmetic of the overrides so that a test can recompute
every row.  Special values of ``harmonic_drive.ratio``:

- 13: that case returns ``status = "failed"`` (a case the engine rejects);
- 666: the whole call raises (a batch that crashes);
- -1: the worker process exits at once (a worker that dies).

Environment: ``SGCMG_FAKE_SLEEP`` (s per case) slows it down, and
``SGCMG_FAKE_LOG`` names a file to which each executed case id is appended,
so a test can tell which cases ran and how often.
"""

from __future__ import annotations

import os
import time

UNLUCKY_RATIO = 13
CRASH_RATIO = 666
DIE_RATIO = -1


def expected_metrics(base: str, scenario: dict, overrides: dict) -> dict:
    """What ``run_batch`` returns for one ok case, besides case_id/status/error."""
    ratio = float(overrides.get("harmonic_drive.ratio", 120.0))
    stiffness = float(overrides.get("harmonic_drive.stiffness", 6340.0))
    coulomb = float(overrides.get("bearing.coulomb_torque", 0.3))
    return {
        "drive": "harmonic" if "harmonic" in base else "direct",
        "scenario": scenario.get("name"),
        "rate_error_rms": 1e-3 * ratio + 1e-6 * stiffness + 0.1 * coulomb,
        "rate_error_max": ratio * coulomb,
        "duration_seen": scenario.get("duration"),
    }


def run_batch(base: str, scenario: dict, cases: list[tuple[int, dict]]) -> list[dict]:
    sleep = float(os.environ.get("SGCMG_FAKE_SLEEP", "0"))
    log = os.environ.get("SGCMG_FAKE_LOG")
    rows = []
    for case_id, overrides in cases:
        ratio = overrides.get("harmonic_drive.ratio")
        if ratio == DIE_RATIO:
            os._exit(3)
        if ratio == CRASH_RATIO:
            raise RuntimeError(f"solver blew up at case {case_id}")
        if sleep:
            time.sleep(sleep)
        if log:
            with open(log, "a") as f:
                f.write(f"{case_id}\n")
        if ratio == UNLUCKY_RATIO:
            rows.append({"case_id": case_id, "status": "failed", "error": "ratio 13 is unlucky"})
        else:
            rows.append({"case_id": case_id, "status": "ok", "error": None,
                         **expected_metrics(base, scenario, overrides)})
    return rows
