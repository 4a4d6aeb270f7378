"""The servo as an FMI 2.0 co-simulation FMU: ``sgcmg fmu`` builds it, an FMI importer runs it.

:func:`build_native_fmu` compiles the servo's C port (:mod:`sgcmg.fmu.cgen`, pinned to the
numba kernel by a conformance test) with the FMI interface into a unit that needs no Python;
:func:`build_fmu` packs the pythonfmu slave (:mod:`sgcmg.fmu.sgcmg_servo`), which steps
:class:`sgcmg.sim.stepper.Stepper` where Python and sgcmg are installed.  The variables of both
are those of :mod:`sgcmg.fmu.variables`.
"""

from .build import FmuUnavailable, build_fmu
from .checks import check_servo
from .native_build import NativeUnavailable, build_native_fmu

__all__ = ["FmuUnavailable", "NativeUnavailable", "build_fmu", "build_native_fmu", "check_servo"]
