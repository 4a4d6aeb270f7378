"""Residual diagnostics of an identification: does what the fit left over look like the noise it assumed?

Per fitted record and compared signal, on the residual (record − replay − offset) at the optimum:

* **whiteness** — the Ljung–Box test of the innovations of an autoregression
  fitted after the processing's own correlation of white noise is filtered out
  (:func:`~sgcmg.analysis.fitting.whiteness`): correlation the noise model of the
  intervals does not describe (unmodelled dynamics, a key held at a wrong value);
* **trend** — the slope of the residual against time, its significance
  corrected for the residual's correlation: a drifting sensor offset
  (the fit takes offsets as constant), a slow effect the model lacks;
* **noise** — the residual's RMS against the noise stated for the signal
  (or estimated from the record) after the processing, a χ² test on the
  effective samples: a model that misses the record (a wrong torque constant
  or sensor gain held), or a noise misstated.

Across signals of one torque-mode record (a geared servo with ``i_q``, the
torque sensor and the motor encoder): the motor-side torque balance K_t·i_q = T_fs/N + J_m·ω̇_m +
friction, fitted with an offset, a Coulomb and a viscous term where the motor
slides, gives the gain
of the torque sensor's reading on K_t·i_q, which is 1 when the torque constant
and the sensor's gain are right.

A diagnostic fails when its p-value is below :data:`ALPHA` and the effect is
material (:data:`NOISE_RATIO`, :data:`GAIN_TOLERANCE`); each failure is a
warning naming the record, the signal and the likely cause.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ...analysis.fitting import (
    WHITENESS_LAGS,
    ar_fit,
    lowpass_decimate,
    processing_correlation,
    rate_from_angle,
    residual_trend,
    whiteness,
)
from .model import STUCK_FRACTION, STUCK_REACH_CUTOFFS

__all__ = ["residual_diagnostics", "standstill_check", "torque_gain", "ALPHA", "NOISE_RATIO", "GAIN_TOLERANCE",
           "LJUNG_BOX_LAGS", "SLIDING_BANDS", "STANDSTILL_RATIO"]

#: Mean square of a torque–twist record's residual near the motor's standstills over that elsewhere, in any
#: compared signal, above which the stuck state is taken to differ from the replay's (the largest signal's: at
#: most 2.5 on records the replay reproduces, 5 to 4700 on records of other zero-speed bands).
STANDSTILL_RATIO = 4.0

#: Significance level of every diagnostic: with a few signals per record, a false warning on a record that
#: matches its model about once in a few hundred fits.
ALPHA = 1e-3
#: A residual RMS beyond this factor of the stated noise (or below its inverse) is material.
NOISE_RATIO = 1.5
#: A gain of the torque sensor's reading on K_t·i_q further than this from 1 is material (a torque constant
#: or a sensor gain a few percent off biases the stiffness by as much).
GAIN_TOLERANCE = 0.02
#: The motor slides where its speed is at least this many of its friction's zero-speed bands.
SLIDING_BANDS = 10.0
#: Lags of the Ljung–Box test (fewer for a short record: at most a fifth of its samples).
LJUNG_BOX_LAGS = WHITENESS_LAGS


def _baseline(m, c) -> np.ndarray | None:
    """The correlation white measurement noise has in a compared signal after the processing; None for an encoder
    weighted by its quantisation (its count error follows the motion)."""
    if c.noise_source == "quantisation":
        return None
    return processing_correlation(m.record.fs, m.cutoff, c.channel.rate)


def _channel(m, c, r_weighted: np.ndarray) -> tuple[dict, list[str]]:
    e = r_weighted * c.sigma
    t = m.t[:c.mask.size][c.mask]
    n = e.size
    name, unit = c.channel.name, c.channel.unit
    where = f"record {m.label}, signal {name}"
    warnings = []
    ar = ar_fit(e)
    baseline = _baseline(m, c)
    white = whiteness(e, baseline, LJUNG_BOX_LAGS, ar)
    white["passed"] = white["p_value"] >= ALPHA
    lag1 = white["lag1"]
    white_lag1 = float(baseline[1]) if baseline is not None and baseline.size > 1 else 0.0
    if not white["passed"]:
        warnings.append(f"{where}: residuals correlated beyond the AR({white['ar_order']}) noise model (Ljung-Box "
                        f"p = {white['p_value']:.2g}, lag-1 correlation {lag1:.2f}): likely dynamics the model "
                        f"misses or a key held at a wrong value; the statistical intervals assume that noise model")
    tr = residual_trend(t, e)
    trend = {**tr, "unit": f"{unit}/s", "passed": tr["p_value"] >= ALPHA}
    if not trend["passed"]:
        cause = ("a drifting sensor offset (the fit takes the offset as constant)" if c.offset else
                 "a slow effect the model lacks (a drifting sensor, a temperature)")
        warnings.append(f"{where}: residual drifts by {tr['change']:.3g} {unit} over the record "
                        f"(p = {tr['p_value']:.2g}): likely {cause}")
    rms = float(np.sqrt(np.mean(e**2))) if n else 0.0
    noise = None
    if c.noise_source != "quantisation" and c.sensor_noise > 0 and n:
        # A count's error of a slowly moving encoder is not white noise of LSB/√12 once differentiated and
        # filtered, so only stated and estimated noise is judged.
        ratio = rms / c.sensor_noise
        n_eff = n * min(1.0, 1.0 / ar.variance_factor)
        chi = ratio**2 * n_eff
        p_high, p_low = float(stats.chi2.sf(chi, n_eff)), float(stats.chi2.cdf(chi, n_eff))
        high, low = ratio > NOISE_RATIO and p_high < ALPHA, ratio < 1.0 / NOISE_RATIO and p_low < ALPHA
        noise = {"residual_rms": rms, "noise": c.sensor_noise, "noise_source": c.noise_source, "ratio": ratio,
                 "p_value": min(p_high, p_low), "unit": unit, "passed": not (high or low)}
        if high:
            coloured = ""
            if c.noise_source == "estimated from the record":
                coloured = (f"; or noise slower than the sample-to-sample differences that estimate reads (the "
                            f"residual's lag-1 correlation {lag1:.2f}, white noise's after the processing "
                            f"{white_lag1:.2f}): state the signal's noise in the experiment's noise table to "
                            f"judge against it")
            warnings.append(f"{where}: residual RMS {rms:.3g} {unit} is {ratio:.1f} times the noise "
                            f"{c.sensor_noise:.3g} {unit} ({c.noise_source}): the model misses the record: likely "
                            f"a key held at a wrong value (the torque constant motor.flux_linkage, a sensor gain; "
                            f"name it in [consider]), a sensor drift or offset, or noise understated{coloured}")
        elif low:
            warnings.append(f"{where}: residual RMS {rms:.3g} {unit} is {ratio:.2f} times the noise "
                            f"{c.sensor_noise:.3g} {unit} ({c.noise_source}): the noise is overstated")
    return {"whiteness": white, "trend": trend, "noise": noise}, warnings


def torque_gain(m) -> dict | None:
    """Gain of the torque sensor's reading T_fs/N on K_t·i_q in the motor-side balance of one record.

    The recorded ``i_q``, ``flexspline_torque`` and ``motor_angle`` go through the experiment's low-pass;
    y = T_fs/N + J_m·ω̇_m is regressed on K_t·i_q, a constant (the two sensors' offsets), sgn ω_m
    (Coulomb friction at the motor) and ω_m (viscous), with K_t, N, J_m the prior's, over the samples
    where the motor slides (|ω_m| at least :data:`SLIDING_BANDS` of ``solver.motor_speed_band``).  Returns None
    where the record lacks a signal or the drive has no gear; else ``{"gain", "std_error", "p_value",
    "passed"}`` (the standard error corrected for the correlation of the regression's residual).
    """
    cols = m.record.columns
    p = m.fixed
    # Only a torque-mode record drives i_q independently of the speed: on a closed-loop record i_q is the
    # friction's own, and its gain on K_t·i_q cannot be told from the friction terms.
    if (m.kind.mode != "torque" or not p.harmonic
            or not all(k in cols for k in ("i_q", "flexspline_torque", "motor_angle"))):
        return None
    fs = m.record.fs
    raw = {k: cols[k] for k in ("i_q", "flexspline_torque", "motor_angle")}
    if not all(np.isfinite(v).all() for v in raw.values()):
        return None
    d = p.derived()
    cutoff = min(m.cutoff, 0.45 * fs)
    i_q = lowpass_decimate(raw["i_q"], fs, cutoff)
    torque = lowpass_decimate(raw["flexspline_torque"], fs, cutoff)
    w = lowpass_decimate(rate_from_angle(raw["motor_angle"], fs), fs, cutoff)
    dt = float(m.t[1] - m.t[0]) if m.t.size > 1 else 1.0 / fs
    y = torque / d.ratio + d.motor_side_inertia * np.gradient(w, dt)
    x = d.torque_constant * i_q
    # Only where the motor slides: at rest its friction is anything within the Coulomb band.
    sliding = np.abs(w) >= SLIDING_BANDS * max(p.solver.motor_speed_band, 1e-9)
    X = np.column_stack([x, np.ones_like(x), np.sign(w), w])[sliding]
    y, x = y[sliding], x[sliding]
    if x.size < 10 or float(np.ptp(x)) == 0.0:
        return None
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    e = y - X @ coef
    inflate = max(1.0, ar_fit(e).variance_factor)
    s2 = float(e @ e) / max(x.size - X.shape[1], 1)
    cov = s2 * inflate * np.linalg.pinv(X.T @ X)
    se = math.sqrt(max(cov[0, 0], 0.0))
    gain = float(coef[0])
    dof = max(x.size / inflate - X.shape[1], 1.0)
    pval = float(2.0 * stats.t.sf(abs(gain - 1.0) / se, dof)) if se > 0 else 0.0
    return {"gain": gain, "std_error": se, "p_value": pval,
            "passed": not (abs(gain - 1.0) > GAIN_TOLERANCE and pval < ALPHA)}


def standstill_check(m, residual: np.ndarray) -> dict | None:
    """Where record m's motor stands (:attr:`ExperimentModel.standstill`): how many compared samples, whether
    they are left out, and if not each compared signal's mean square residual there over that elsewhere
    (``residual_ratio``, the largest of them in ``largest_ratio``; ``passed`` where it is at most
    :data:`STANDSTILL_RATIO`).  ``residual`` is m's weighted residual in
    :meth:`ExperimentModel.residuals` order.  None for a record without standstills."""
    if m.standstill is None or not m.standstill.any():
        return None
    out = {"samples": int(m.standstill.sum()), "compared": int(m.standstill.size), "left_out": m.standstill_left_out,
           "rule": f"compared samples within {STUCK_REACH_CUTOFFS:g} cutoff periods of a low-passed motor speed "
                   f"below {STUCK_FRACTION:g} of its median (options.standstill)"}
    if m.standstill_left_out:
        out["band_sensitive_left_out"] = int(m.band_sensitive.size)
        return out
    ratios = {}
    for c, sl in m.channel_slices():
        flag = m.standstill[:c.record.size][c.mask]
        still, moving = residual[sl][flag], residual[sl][~flag]
        if still.size and moving.size and np.any(moving):
            ratios[c.channel.name] = float(np.mean(still * still) / np.mean(moving * moving))
    if ratios:
        worst = max(ratios, key=ratios.get)
        out.update(residual_ratio=ratios, largest_ratio=ratios[worst], signal=worst,
                   passed=ratios[worst] <= STANDSTILL_RATIO)
    return out


def residual_diagnostics(models: list, residual: np.ndarray) -> tuple[dict, list[str]]:
    """The diagnostics of every fitted record (see the module) from the weighted residuals at the optimum.

    Parameters
    ----------
    models : list of ExperimentModel
        The fitted experiments, in the order of the residual vector.
    residual : float[m]
        Their weighted residuals (:meth:`ExperimentModel.residuals`), concatenated.

    Returns
    -------
    diagnostics : dict
        ``{record: {"channels": {signal: {"whiteness", "trend", "noise"}}, "consistency":
        {"torque_gain": ...}}}``, each test with its ``p_value`` and ``passed``.
    warnings : list of str
        One line per failed diagnostic, naming the record, the signal and the likely cause.
    """
    out, warnings, first = {}, [], 0
    for m in models:
        entry = {"channels": {}, "consistency": {}}
        for c, sl in m.channel_slices():
            seg = residual[first + sl.start:first + sl.stop]
            entry["channels"][c.channel.name], w = _channel(m, c, seg)
            warnings += w
        first += m.size
        still = standstill_check(m, residual[first - m.size:first])
        if still is not None:
            entry["standstill"] = still
            if still.get("passed") is False:
                warnings.append(
                    f"record {m.label}, signal {still['signal']}: the residual near the motor's standstills is "
                    f"{math.sqrt(still['largest_ratio']):.3g} times its RMS elsewhere: likely the stuck state, "
                    f"where the law leaves the torque's split between the hysteresis branch and the mesh "
                    f"friction to the zero-speed bands of another implementation; options.standstill = "
                    f"'leave_out' (or 'auto') fits without those samples")
        gain = torque_gain(m)
        if gain is not None:
            entry["consistency"]["torque_gain"] = gain
            reads = (f"record {m.label}, signals flexspline_torque and i_q: the torque sensor reads "
                     f"{gain['gain']:.4f} ± {gain['std_error']:.2g} times K_t·i_q·N in the motor-side balance")
            if gain["gain"] + 3.0 * gain["std_error"] < 0.0:
                warnings.append(
                    f"{reads}, the opposite sign: likely flexspline_torque or i_q logged with its sign reversed (the "
                    f"torque is positive when it twists the flexspline positively, twist = motor_angle/N − "
                    f"gimbal_angle, and i_q > 0 drives the motor angle up)")
            elif not gain["passed"]:
                warnings.append(
                    f"{reads}: likely a wrong torque constant (motor.flux_linkage, {100 * (gain['gain'] - 1):+.1f} %) "
                    f"or a torque-sensor or current-sensor gain; name the key in [consider] or correct it")
        out[m.label] = entry
    return out, warnings
