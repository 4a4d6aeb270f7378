"""The named parameter sets: the seed's geared servo and its direct-drive counterpart.

Each preset lists only the values that differ from the schema's defaults, with
the provenance of each; the schema's defaults are the geared seed servo.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from .core import Params
from .overrides import default_provenance, suggest, with_overrides
from .schema import ParameterError

__all__ = ["PRESETS", "preset"]

_E_1B = "E: docs/parameters.md §1b (frameless direct-drive torque motor)"
_E_TUNED = ("E: the seed study's tuning rule (sgcmg paper): the highest speed-loop bandwidth with gain margin "
            ">= 6 dB, phase margin >= 45 deg and encoder noise <= 0.005 deg/s on this drive's own plant and "
            "encoder; docs/parameters.md §1e")
_E_COG = ("E: slotted PMSMs cog at about 0.5-2 % of rated torque; the seed names motor nonlinearities "
          "as a cause of the direct drive's error but gives no number, so both motors get the same "
          "relative level, 1 % of rated torque;")

#: Values that differ from the dataclass defaults (which are the seed-harmonic
#: preset), with the provenance of each.
PRESETS: dict[str, dict[str, tuple[Any, str]]] = {
    "seed-harmonic": {
        "control.speed_bandwidth": (36.7, _E_TUNED),
        "motor.cogging_torque": (0.006, _E_COG + " geared motor: 1 % of its 0.6 N·m rating (docs/parameters.md §1a)"),
        "motor.cogging_periods": (24, "E: 8 poles in 12 slots, the common servo-motor pairing: lcm(8, 12) = 24 "
                                      "cogging periods per revolution"),
    },
    "seed-direct": {
        "drive.kind": ("direct", "seed: the case without harmonic drive"),
        "motor.pole_pairs": (16, _E_1B),
        "motor.flux_linkage": (0.10, _E_1B + ", K_t = 2.4 N·m/A"),
        "motor.resistance": (0.6, _E_1B),
        "motor.inductance_d": (4e-3, _E_1B),
        "motor.inductance_q": (4e-3, _E_1B),
        "motor.rotor_inertia": (1e-2, _E_1B + ", about 1 % of J_gwz"),
        "motor.coulomb_torque": (0.0, "E: a frameless motor runs on the gimbal bearings, which carry the friction"),
        "motor.viscous_coeff": (0.0, "E: as motor.coulomb_torque"),
        "motor.current_limit": (12.5, "E: 30 N·m peak (1.5 x the 20 N·m rating of 1b) / K_t"),
        "control.feedback": ("gimbal", "E: the motor sits on the gimbal axis, so the gimbal encoder is its encoder"),
        "control.speed_bandwidth": (46.0, _E_TUNED),
        "motor.cogging_torque": (0.2, _E_COG + " torque motor: 1 % of its 20 N·m rating (docs/parameters.md §1b)"),
        "motor.cogging_periods": (288, "E: 32 poles in 36 slots (a usual frameless torque-motor pairing): "
                                       "lcm(32, 36) = 288 cogging periods per revolution"),
    },
}



def preset(name: str) -> Params:
    """The named preset: ``'seed-harmonic'`` or ``'seed-direct'``."""
    if name not in PRESETS:
        raise ParameterError(f"unknown preset '{name}'{suggest(name, PRESETS)}; presets are {', '.join(PRESETS)}")
    values = {k: v for k, (v, _) in PRESETS[name].items()}
    p = with_overrides(Params(provenance=default_provenance()), values)
    provenance = dict(p.provenance)
    provenance.update({k: src for k, (_, src) in PRESETS[name].items()})
    return dataclasses.replace(p, provenance=provenance, source=f"preset {name}", preset=name)


