"""sgcmg's gimbal servos in Basilisk: a ``vscmgStateEffector`` driver module and the array scenario.

Needs the optional dependency ``bsk`` (``pip install "sgcmg[basilisk]"``); importing this package without it
raises ImportError.  See ``docs/basilisk.md``.
"""

from .errors import INSTALL_HINT, BasiliskRunError, BasiliskSetupError
from .module import MODES, SgcmgGimbalServos, effector_config, unit_inertias_bsk

__all__ = ["SgcmgGimbalServos", "MODES", "effector_config", "unit_inertias_bsk", "BasiliskSetupError",
           "BasiliskRunError", "INSTALL_HINT"]
