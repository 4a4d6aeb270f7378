"""The checks a parameter set must pass to become an FMU, or to start one."""

from __future__ import annotations

from ..analysis.feasibility import band_step_warnings, check_step
from ..params import ParameterError, Params, sanity_warnings

__all__ = ["check_servo"]


def check_servo(p: Params) -> dict[str, str]:
    """The checks of a run that do not depend on its command; returns the warnings ``{key: text}``.

    The parameter set itself is validated when it is built (ranges, whole-number rate
    ratios, ...); this adds the plant-step check of a run (:func:`sgcmg.analysis.feasibility.check_step`),
    the sanity warnings and the friction-band warnings at no load.  What depends on the
    command (the steady torque and voltage a scenario needs) cannot be checked before the
    master runs it; the kernel's divergence bound stops a step that leaves the servo's range.

    Raises
    ------
    ParameterError
        Naming the key, its value and what is allowed.
    """
    if p.setup.mode != "speed":
        raise ParameterError(f"key 'setup.mode' = {p.setup.mode!r}: the FMU's input is the gimbal-rate command, "
                             f"which needs the speed loop closed; allowed: 'speed'")
    check_step(p)
    return {**sanity_warnings(p), **band_step_warnings(p, {})}
