"""Sensors: angle encoders, and the white noise of a sensor read inside a loop.

An encoder of b bits counts 2^b times per revolution; its reading is the angle
floored to whole counts (``floor(θ/LSB)·LSB``), as an incremental or absolute
encoder reports it.  ``bits = 0`` stands for an ideal encoder (LSB = 0: the
reading is the angle itself).

A sensor the loop reads carries a fresh noise sample every tick.  The sample is
a function of the stream's key and the tick's index alone (:func:`counter_normal`),
not of a generator's state: a run split into chunks, the batch kernel, the FMU's
steps and the C port all draw the same sample for the same tick.
"""

import math

import numpy as np

from .._jit import law, vectorized

__all__ = ["encoder_lsb", "quantise", "counter_normal", "counter_normal_array"]

#: SplitMix64 (Steele, Lea & Flood, "Fast splittable pseudorandom number generators", OOPSLA 2014): the
#: state advances by the golden-ratio increment and each output is the state through the finaliser below.
_GOLDEN = 0x9E3779B97F4A7C15
_MIX_1 = 0xBF58476D1CE4E5B9
_MIX_2 = 0x94D049BB133111EB


def encoder_lsb(bits: int) -> float:
    """Angle of one count of a ``bits``-bit encoder, rad; 0 for an ideal encoder (``bits = 0``)."""
    return 0.0 if bits == 0 else 2 * math.pi / 2**bits


@law
def quantise(angle, lsb):
    """Encoder reading of ``angle`` (rad): floored to whole counts of ``lsb`` rad (0 = ideal)."""
    if lsb == 0.0:
        return angle
    return math.floor(angle / lsb) * lsb


@law
def _mix64(z):
    """SplitMix64's finaliser of a 64-bit word (wrapping unsigned arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX_1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX_2)
    return z ^ (z >> np.uint64(31))


@law
def _unit_uniform(z):
    """The top 53 bits of a 64-bit word as a uniform number in (0, 1), never 0 or 1."""
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@law
def counter_normal(key, counter):
    """The ``counter``-th sample (an integer ≥ 0) of the standard normal stream ``key`` (an integer ≥ 0).

    Box–Muller (Box & Muller 1958) on the SplitMix64 outputs 2·counter + 1 and 2·counter + 2 of the stream
    whose state starts at the finalised key plus one increment (the finaliser takes 0 to 0):
    √(−2 ln u₁)·cos(2π u₂).  The C port (``fmu/native``) computes the same words.
    """
    start = _mix64(np.uint64(key) + np.uint64(_GOLDEN))
    z = start + np.uint64(2 * counter + 1) * np.uint64(_GOLDEN)
    u1 = _unit_uniform(_mix64(z))
    u2 = _unit_uniform(_mix64(z + np.uint64(_GOLDEN)))
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


#: :func:`counter_normal` on arrays of keys and counters (whole numbers as floats).
counter_normal_array = vectorized(counter_normal)
