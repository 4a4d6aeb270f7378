"""Parameter sweeps: a TOML description of many cases, run in chunks, resumable.

A sweep file names one base parameter set and the keys to vary::

    base = "seed-harmonic"        # preset name or path of a parameter file
    scenario = "constant"         # a name, or a table as in [scenario]
    duration = 10.0               # s, merged into the scenario

    [grid]                        # crossed with each other
    "harmonic_drive.ratio" = { values = [30, 50, 80] }
    "harmonic_drive.stiffness" = { start = 3000.0, stop = 12000.0, num = 10 }
    "control.speed_bandwidth" = { start = 1.0, stop = 20.0, num = 5, log = true }

    [zip]                         # varied together, crossed with the grid
    "motor.inductance_d" = { values = [1e-3, 2e-3] }
    "motor.inductance_q" = { values = [1e-3, 2e-3] }

    [random]                      # n draws for each grid point
    n = 100
    seed = 1
    "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, std = 0.03 }
    "motor.resistance" = { dist = "normal", mean = 1.0, tol_pct = 10 }
    "harmonic_drive.coulomb_torque" = { dist = "uniform", low = 0.040, high = 0.052 }
    "harmonic_drive.stiffness" = { dist = "lognormal", median = 6340.0, sigma = 0.1 }

Optional top-level keys: ``chunk_size`` (cases per task, default 8) and
``max_cases`` (a guard against a typo that asks for billions of cases,
default 1 000 000).

Case order and count
--------------------
Case ids run 0 .. N-1.  The grid axes are crossed in file order with the
first axis varying slowest; the zip group is one more axis, after the grid
axes; the random draws vary fastest.  N = (product of grid sizes) x (zip
length) x n, each factor being 1 where its section is absent.

Random draws
------------
One ``numpy.random.default_rng(seed)`` draws ``n`` values for each random
key in file order.  The same ``n`` draws are reused at every grid point
(common random numbers): differences between grid points then come from
the grid keys alone, not from sampling noise.  The same file always gives
the same cases (for a given NumPy, whose ``Generator`` streams are stable
across releases in practice; a resumed sweep checks the stored case values).

Distributions: ``normal`` (``mean`` and ``std``, or ``mean`` and ``tol_pct``,
a tolerance of +-tol_pct % of the mean read as +-3 sigma, so
sigma = |mean| * tol_pct / 300), ``uniform`` (``low``, ``high``) and
``lognormal`` (``median`` > 0 and ``sigma``, the standard deviation of the
natural log: value = median * exp(sigma * N(0, 1))).  Draws are not truncated;
a draw that makes an invalid parameter set is caught by ``validate_case``
before any work starts.

Output directory
----------------
``run_sweep`` writes into ``out_dir``:

- ``sweep.toml``: the sweep in canonical form.  A rerun into the same
  directory continues the sweep only when its spec is the same
  (``chunk_size`` and ``max_cases`` may differ); otherwise it refuses.
- ``parts/part-<first case id>-<hash>.parquet``: one file per finished chunk,
  written to a temporary name, fsynced and renamed, so a killed process
  leaves either a whole part or none.  These are the journal a rerun resumes
  from; a part that cannot be read is renamed ``*.corrupt`` and its cases
  are run again.
- ``results.parquet``: all rows sorted by ``case_id``, rebuilt atomically at
  the end (and every ``rebuild_every`` seconds while running).

Columns: ``case_id``, every varied key under its dotted name, ``status``
(``"ok"`` or ``"failed"``), ``error`` (message or null) and the metrics the
batch function returned.

Execution
---------
Work is done by a batch function named ``"module:function"`` so that worker
processes can import it::

    run_batch(base: str, scenario: dict, cases: list[tuple[int, dict]]) -> list[dict]

returning one row ``{"case_id", "status", "error", **metrics}`` per case.
Without ``scheduler``, ``workers=None`` starts a local Dask cluster with one
single-threaded worker process per CPU, ``workers=N > 1`` one with N
processes, and ``workers=1`` runs the chunks in this process without Dask
(for debugging: breakpoints and tracebacks work, but a case that crashes the
interpreter ends the sweep).  ``scheduler="tcp://host:port"`` uses an
existing Dask cluster, whose workers must be able to import ``sgcmg`` and
the batch function's module.

A chunk whose batch function raises becomes failed rows for its cases.
A chunk whose worker dies is first rescheduled by Dask itself (up to the
scheduler's ``distributed.scheduler.allowed-failures``, default 3; tasks are
submitted with ``retries=1`` as well, which covers errors outside the batch
function); if it is still lost, each of its cases is retried once on its
own, and a case lost again becomes a failed row.  Either way the sweep goes
on.
"""

from .cases import expand_cases, iter_cases
from .execute import run_sweep
from .spec import Axis, Draw, RandomSpec, SweepError, SweepSpec, SweepWarning, load_sweep, parse_sweep, sweep_to_toml
from .store import load_results

__all__ = [
    "Axis", "Draw", "RandomSpec", "SweepError", "SweepSpec", "SweepWarning", "expand_cases", "iter_cases",
    "load_results", "load_sweep", "parse_sweep", "run_sweep", "sweep_to_toml",
]
