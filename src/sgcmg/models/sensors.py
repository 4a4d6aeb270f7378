"""Sensors: angle encoders.

An encoder of b bits counts 2^b times per revolution; its reading is the angle
floored to whole counts (``floor(θ/LSB)·LSB``), as an incremental or absolute
encoder reports it.  ``bits = 0`` stands for an ideal encoder (LSB = 0: the
reading is the angle itself).
"""

import math

from .._jit import law

__all__ = ["encoder_lsb", "quantise"]


def encoder_lsb(bits: int) -> float:
    """Angle of one count of a ``bits``-bit encoder, rad; 0 for an ideal encoder (``bits = 0``)."""
    return 0.0 if bits == 0 else 2 * math.pi / 2**bits


@law
def quantise(angle, lsb):
    """Encoder reading of ``angle`` (rad): floored to whole counts of ``lsb`` rad (0 = ideal)."""
    if lsb == 0.0:
        return angle
    return math.floor(angle / lsb) * lsb
