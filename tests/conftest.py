"""Session hooks of the test suite: the tests marked ``slow`` run when a run selects them (``pytest -m slow``).

They are skipped at collection, so that their fixtures (minutes of fits) are not set up in the default run
either; ``.ci/run`` runs them in a step of their own.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config, items):
    """Skip every test marked ``slow`` unless the marker expression names it (``-m slow``)."""
    if "slow" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="a long test: run with -m slow")
    for item in items:
        if item.get_closest_marker("slow"):
            item.add_marker(skip)
