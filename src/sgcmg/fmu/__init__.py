"""The servo as an FMI 2.0 co-simulation FMU: ``sgcmg fmu`` builds it, an FMI importer runs it.

:func:`build_fmu` packs the slave (:mod:`sgcmg.fmu.sgcmg_servo`, built on pythonfmu)
with the complete parameter set; the variables are those of :mod:`sgcmg.fmu.variables`.
The stepping itself is :class:`sgcmg.sim.stepper.Stepper`, the kernel of ``sgcmg run``.
"""

from .build import FmuUnavailable, build_fmu
from .checks import check_servo

__all__ = ["FmuUnavailable", "build_fmu", "check_servo"]
