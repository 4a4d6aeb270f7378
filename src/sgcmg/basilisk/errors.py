"""The refusals of the Basilisk host: one line each, naming the value."""

from __future__ import annotations

from ..sim.engine import SimulationError

__all__ = ["BasiliskSetupError", "BasiliskRunError", "INSTALL_HINT"]

#: What to install when Basilisk is missing.
INSTALL_HINT = 'pip install "sgcmg[basilisk]"'


class BasiliskSetupError(ValueError):
    """The effector, the task rate or the servo sets do not fit together (raised at Reset, before a step)."""


class BasiliskRunError(SimulationError):
    """A servo stopped inside a Basilisk run; the message is sgcmg's (:mod:`sgcmg.sim.failure`)."""
