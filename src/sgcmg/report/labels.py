"""How figures and tables name what they show: a short name, and the unit a user reads.

Rates are shown in deg/s (the files keep rad/s); everything else in its SI unit.
"""

from __future__ import annotations

import math

from ..analysis.metrics import METRIC_INFO
from ..params import SECTIONS
from ..params.schema import field_info

__all__ = ["display", "axis_label"]

_DEG = 180.0 / math.pi


def display(name: str) -> tuple[str, str, float]:
    """(label, unit, scale) for a metric or a dotted parameter key: values are shown as value·scale in unit.

    Rates (rad/s) are shown in deg/s; a parameter key keeps its key, with the seed's symbol, in the label.
    """
    if name in METRIC_INFO:
        label, unit = METRIC_INFO[name]
    elif "." in name and name.split(".", 1)[0] in SECTIONS:
        section, key = name.split(".", 1)
        try:
            info = field_info(SECTIONS[section], key)
        except KeyError:
            return name, "", 1.0
        label = f"{name} {info.symbol}".strip() if info.symbol else name
        unit = info.unit
    else:
        return name, "", 1.0
    if unit == "rad/s":
        return label, "deg/s", _DEG
    return label, unit, 1.0


def axis_label(name: str) -> str:
    """``label (unit)`` for an axis or a colour bar."""
    label, unit, _ = display(name)
    return f"{label} ({unit})" if unit else label
