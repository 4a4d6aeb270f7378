"""Design rules of the model-based feedforward: the leads, the twist-rate limit, the adaptation.

The feedforward laws themselves run in the kernel (:mod:`sgcmg.sim.feedforward`);
what they need from the parameter set is decided here, once:

* the anti-cogging lead τ: the delay from the encoder sample to the motor torque;
* the lead τ_ff of the twist model on the command: the closed speed loop's time constant;
* the twist-rate limit: the hysteretic model's jump at a load reversal spread over that lag;
* the adaptive anti-cogging's step and delays.
"""

from __future__ import annotations

import math

from ..models.harmonic_drive import reversal_jump
from ..params import Params
from .filters import lowpass_coefficient
from .observer import observer_bandwidth

__all__ = ["cogging_lead", "feedforward_lead", "twist_rate_limit", "adaptation_constants", "ADAPTATION_SLOW_HZ"]

#: Corner (Hz) of the slow part (friction, load) taken out of the observer estimate before it is
#: correlated with the cogging phase.
ADAPTATION_SLOW_HZ = 2.0


def cogging_lead(p: Params) -> float:
    """Anti-cogging lead τ, s: ``compensation.cogging_lead``, or when unset the delay from the encoder
    sample to the motor torque, T_s/2 (i_q* held over the speed period) + 1/(2π·f_cc) (current-loop
    lag) + T/2 (voltage held over the current tick)."""
    if p.compensation.cogging_lead is not None:
        return p.compensation.cogging_lead
    c = p.control
    return 0.5 / c.speed_loop_rate + 1.0 / (2 * math.pi * c.current_bandwidth) + 0.5 / c.current_loop_rate


def feedforward_lead(p: Params) -> float:
    """Lead τ_ff (s) of the twist model on the command: ``compensation.feedforward_lead``, or when
    unset 1/ω_c with the hysteretic twist model (the time constant of the closed speed loop that
    executes it, ω_c = :attr:`~sgcmg.params.Derived.speed_crossover`) and 0 otherwise."""
    comp = p.compensation
    if comp.feedforward_lead is not None:
        return comp.feedforward_lead
    if comp.twist_model != "hysteretic":
        return 0.0
    return 1.0 / p.derived().speed_crossover


def twist_rate_limit(p: Params) -> float:
    """Largest twist rate (rad/s) the lost-motion feedforward asks for (0 = none):
    ``compensation.twist_rate_limit``, or when unset with the hysteretic model the reversal jump
    (:func:`sgcmg.models.harmonic_drive.reversal_jump`) spread over the closed speed loop's lag 1/ω_c."""
    comp = p.compensation
    if comp.twist_rate_limit is not None:
        return comp.twist_rate_limit
    if comp.twist_model != "hysteretic":
        return 0.0
    hd = p.harmonic_drive
    return reversal_jump(hd.stiffness, hd.hysteresis_coeff, hd.hysteresis_exp) * p.derived().speed_crossover


def adaptation_constants(p: Params) -> tuple[float, float, float]:
    """(μ, lag, a_slow) of the adaptive anti-cogging: the LMS step 1/(τ_a·f_s), the delay of the
    observer's estimate behind the encoder angle T_s + 1/(2π f_q) (s), and the low-pass coefficient of
    the slow part at :data:`ADAPTATION_SLOW_HZ`; all 0 when the adaptation is off."""
    comp = p.compensation
    if comp.cogging_adaptation == 0.0:
        return 0.0, 0.0, 0.0
    fs = p.control.speed_loop_rate
    return (1.0 / (comp.cogging_adaptation * fs), 1.0 / fs + 1.0 / (2 * math.pi * observer_bandwidth(p)),
            lowpass_coefficient(ADAPTATION_SLOW_HZ, fs))
