"""Identification of the servo's parameters from test-bench records, and the design of test campaigns.

* :func:`identify_file` — an identification file (TOML: prior, keys, bounds,
  one ``[[experiment]]`` per record) to an :class:`IdentificationResult`:
  the identified set, estimates with standard errors, 95 % intervals and
  correlations, the keys these records cannot determine and why, and the
  prediction of holdout records;
* :func:`design_plan` — a plan of experiments not yet run to the keys it
  will identify and their expected standard errors (Fisher information from
  the same Jacobians, on records the simulator makes);
* :func:`optimise_plan` — a plan's test settings chosen within the bench's
  ``[limits]`` to minimise the expected errors of the requested keys
  (D- or A-optimal), with the campaign's expected errors before and after;
* :func:`synthesize` — one planned experiment simulated and logged as a bench
  logs it, in the format :func:`identify_file` reads.
"""

from .design import design_plan
from .fit import identify_spec
from .kinds import KINDS
from .optimise import optimise_plan
from .result import IdentificationResult
from .spec import IdentifySpec, load_spec
from .synthetic import OPTIONS, check_options, synthesize

__all__ = ["identify_file", "identify_spec", "design_plan", "optimise_plan", "IdentificationResult", "IdentifySpec",
           "load_spec", "KINDS", "OPTIONS", "check_options", "synthesize"]


def identify_file(path, *, say=None, threads=None) -> IdentificationResult:
    """Identify the servo described by the identification file at ``path`` (see :mod:`.fit`)."""
    return identify_spec(load_spec(path), say=say, threads=threads)
