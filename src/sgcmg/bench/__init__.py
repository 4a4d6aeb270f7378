"""``sgcmg bench``: the performance benchmark and its reference implementations.

* :mod:`sgcmg.bench.run` measures the figures and prints them as JSON;
* :mod:`sgcmg.bench.baseline_python` is the servo written as a Python user would
  with SciPy (``solve_ivp``), the reference of ``baseline_ratio``.
"""

from .run import TARGETS, machine_info, run_bench

__all__ = ["run_bench", "machine_info", "TARGETS"]
