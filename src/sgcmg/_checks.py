"""Argument checks shared by the numerical helpers (errors name the argument, the value and the rule)."""

import math

__all__ = ["require_positive_finite", "require_nonnegative_finite"]


def require_positive_finite(name: str, value: float) -> float:
    """``value`` as a float; ValueError unless it is finite and > 0."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def require_nonnegative_finite(name: str, value: float) -> float:
    """``value`` as a float; ValueError unless it is finite and >= 0."""
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return value
