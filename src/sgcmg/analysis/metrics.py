"""Scalar metrics of one gimbal-servo run (the content of ``metrics.json``).

All inputs and outputs are SI: s, rad/s, N·m, N·m·s, Hz. The gimbal-rate
error is e = δ̇ − δ̇_cmd (rad/s). The *metrics window* is the steady part of
the run, ``t >= metrics_start``; the *start-up segment* is ``t < metrics_start``
and only feeds ``startup_overshoot`` and ``settling_time``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from sgcmg.analysis.spectrum import amplitude_spectrum, checked_pair, find_peak

__all__ = ["compute_metrics", "rate_error_split", "zero_crossings", "METRIC_INFO"]

#: Short name and SI unit of every metric of :func:`compute_metrics` and of the run counters.
METRIC_INFO = {
    "metrics_start": ("first time in the metrics", "s"),
    "rate_error_mean": ("mean rate error", "rad/s"),
    "rate_error_rms": ("rate-error RMS", "rad/s"),
    "rate_error_max": ("largest rate error", "rad/s"),
    "rate_error_lowfreq_rms": ("low-frequency rate-error RMS", "rad/s"),
    "rate_error_highfreq_rms": ("high-frequency rate-error RMS", "rad/s"),
    "split_frequency": ("low/high split", "Hz"),
    "resonance_peak_frequency": ("largest error line above the split", "Hz"),
    "predicted_resonance_frequency": ("predicted resonance", "Hz"),
    "zero_crossing_error_max": ("largest error near a zero crossing", "rad/s"),
    "output_torque_error_rms": ("output-torque error RMS", "N·m"),
    "gain_margin_db": ("gain margin", "dB"),
    "phase_margin_deg": ("phase margin", "deg"),
    "startup_overshoot": ("start-up overshoot", "-"),
    "settling_time": ("settling time", "s"),
    "rate_error_mean_rel": ("mean rate error / mean |command|", "-"),
    "sample_rate": ("saved sample rate", "Hz"),
    "voltage_saturation_time": ("time at the voltage limit", "s"),
    "current_limit_time": ("time at the current limit", "s"),
    "integrator_clamp_time": ("time with the speed integrator held", "s"),
    "stick_events": ("stick events", "-"),
    "stick_time": ("time stuck", "s"),
    "convergence_max_change": ("largest metric change at half the plant step", "-"),
}

DRIVE_KINDS = ("harmonic", "direct")

#: Order of the Butterworth low-pass that splits e into low and high parts.
SPLIT_FILTER_ORDER = 4

#: Length of the odd extension at each end of the record before the
#: forward-backward filter, in periods of the split frequency.
SPLIT_PAD_PERIODS = 3.0

#: Settling band, as a fraction of the command amplitude max|δ̇_cmd|.
SETTLING_FRACTION = 0.02

#: The resonance search stops at this fraction of the Nyquist frequency,
#: where anti-aliasing and the sample-and-hold distort the spectrum.
PEAK_SEARCH_NYQUIST_FRACTION = 0.9

#: Relative spread of the sample intervals accepted as uniform sampling; a
#: time vector built by repeated addition of dt stays well inside it.
UNIFORM_SAMPLING_RTOL = 1e-3


def rate_error_split(e, fs, split_frequency):
    """Split a gimbal-rate error into low- and high-frequency parts.

    The low part is e filtered forwards and backwards by a 4th-order
    Butterworth low-pass (``scipy.signal.sosfiltfilt``), so it has no phase
    lag; the high part is the rest::

        low  = filtfilt(H, e),  |H(f)|² = 1 / (1 + (f / f_split)^8)
        high = e − low

    The forward-backward magnitude is |H|², so at ``split_frequency`` the low
    part carries half the amplitude (−6 dB), and the mean of e lies entirely
    in the low part.

    Each end of the record is extended by its point reflection (odd
    extension, 3 periods of ``split_frequency`` long) before filtering. That
    continues the value and slope of e but not its curvature, so about
    ``2.5 / split_frequency`` seconds at each end carry a transient, of the
    order of the curvature of e there times ``1 / (2π split_frequency)²``.
    :func:`compute_metrics` therefore filters the whole record
    and cuts the metrics window afterwards, which puts the start transient
    in the start-up segment; the end transient stays in the window.

    Parameters
    ----------
    e : array_like, shape (N,)
        Gimbal-rate error, rad/s, uniformly sampled, N >= 2, finite.
    fs : float
        Sample rate, Hz, > 0.
    split_frequency : float
        Corner of the low-pass, Hz, 0 < split_frequency < fs / 2.

    Returns
    -------
    low : numpy.ndarray, shape (N,)
        Low-frequency part, rad/s.
    high : numpy.ndarray, shape (N,)
        High-frequency part ``e - low``, rad/s.

    Raises
    ------
    ValueError
        If ``e`` is not 1-D with at least 2 finite samples, ``fs`` is not
        positive, or ``split_frequency`` is outside (0, fs / 2).

    References
    ----------
    F. Gustafsson, "Determining the initial states in forward-backward
    filtering", IEEE Trans. Signal Processing 44(4), 1996 (the method behind
    ``scipy.signal.filtfilt``).
    """
    e = np.asarray(e, dtype=float)
    if e.ndim != 1 or e.size < 2:
        raise ValueError(
            f"e must be a 1-D array with at least 2 samples, got shape {e.shape}"
        )
    if not np.all(np.isfinite(e)):
        raise ValueError("e must contain only finite values (found NaN or inf)")
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"fs = {fs} Hz is not allowed; fs must be finite and > 0")
    _check_split_frequency(split_frequency, fs)

    sos = signal.butter(
        SPLIT_FILTER_ORDER, float(split_frequency), btype="low", fs=fs, output="sos"
    )
    # The odd extension must outlast the filter's transient, or the ends of
    # the record ring: scipy's default (3 samples per coefficient) is ~15
    # samples, far shorter than the slowest pole's time constant
    # 1 / (2π f_split sin(π/8)) ≈ 0.42 / f_split. SPLIT_PAD_PERIODS / f_split is
    # seven of those time constants. A short record is padded as far as it allows.
    padlen = min(math.ceil(SPLIT_PAD_PERIODS * fs / split_frequency), e.size - 1)
    low = signal.sosfiltfilt(sos, e, padlen=padlen)
    return low, e - low


def zero_crossings(t, x):
    """Times at which a sampled signal changes sign.

    Only true sign changes count: a signal that touches zero and returns to
    the same side, or that starts or ends at zero (a command starting from
    rest), has no crossing there. Between two nonzero samples of opposite
    sign the crossing is found by linear interpolation; where the signal is
    exactly zero at one or more samples between them (a sine sampled at its
    zero), the crossing is the middle of that run of zeros.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s, increasing.
    x : array_like, shape (N,)
        Signal, any unit, finite.

    Returns
    -------
    numpy.ndarray, shape (K,)
        Crossing times, s, increasing; empty when there is none.

    Raises
    ------
    ValueError
        If ``t`` and ``x`` are not 1-D arrays of the same length, contain
        non-finite values, or ``t`` is not strictly increasing.
    """
    t, x = checked_pair(t, x, ("t", "x"))
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing")

    nonzero = np.flatnonzero(x != 0.0)
    if nonzero.size < 2:
        return np.empty(0)
    before = nonzero[:-1]
    after = nonzero[1:]
    change = np.sign(x[before]) != np.sign(x[after])
    i = before[change]
    j = after[change]

    adjacent = j == i + 1
    # Interpolation for adjacent samples; the weight is in (0, 1) because
    # x[i] and x[j] have opposite signs.
    weight = x[i] / (x[i] - x[j])
    interpolated = t[i] + weight * (t[j] - t[i])
    # i < j, so i + 1 and j - 1 are valid indices (both inside the zero run).
    zero_run_middle = 0.5 * (t[i + 1] + t[j - 1])
    return np.where(adjacent, interpolated, zero_run_middle)


def compute_metrics(
    t,
    rate_cmd,
    rate,
    output_torque,
    angular_momentum,
    *,
    drive,
    scenario,
    metrics_start=5.0,
    split_frequency=5.0,
    zero_crossing_window=0.25,
    predicted_resonance_frequency=None,
    gain_margin_db=None,
    phase_margin_deg=None,
):
    """Metrics of one gimbal-servo run, as a JSON-ready dict.

    With e = δ̇ − δ̇_cmd and W the metrics window ``t >= metrics_start``:

    - ``rate_error_mean``, ``rate_error_rms``, ``rate_error_max``: mean(e),
      sqrt(mean(e²)) and max|e| over W, rad/s.
    - ``rate_error_lowfreq_rms``, ``rate_error_highfreq_rms``: RMS over W of
      the two parts from :func:`rate_error_split` at ``split_frequency``.
      The filter runs over the whole record and W is cut afterwards, so its
      start transient falls in the start-up segment rather than in W (the
      end transient, small, is unavoidable). The low part includes the mean
      of e.
    - ``resonance_peak_frequency``: :func:`~sgcmg.analysis.spectrum.find_peak`
      on the Hann amplitude spectrum of e over W, in the band
      [split_frequency, 0.9 · fs / 2], Hz; ``None`` if no peak stands out.
    - ``zero_crossing_error_max``: max|e| over samples of W within
      ±``zero_crossing_window`` of each sign change of δ̇_cmd (see
      :func:`zero_crossings`) that lies in W, rad/s; if the window is
      narrower than the sampling, the sample nearest the crossing is used.
      ``None`` when δ̇_cmd does not change sign in W.
    - ``output_torque_error_rms``: RMS over W of τ_out − h · δ̇_cmd, N·m,
      where h is the rotor angular momentum (the torque of an ideal CMG
      whose gimbal follows its command exactly).
    - ``rate_error_mean_rel``: mean(e) / mean(|δ̇_cmd|) over W, -; ``None``
      if the command is 0 throughout W.
    - ``startup_overshoot``: for a run that starts from rest towards a
      nonzero command, max over the start-up segment of
      (δ̇ − r) / r, where r is the command at the last sample before
      ``metrics_start``, clipped below at 0 (a response that never passes
      r has no overshoot), -. ``None`` if the command at t[0] is exactly 0
      (for example the sine scenario) or the start-up segment is empty.
    - ``settling_time``: with the band b = 0.02 · max|δ̇_cmd| over the whole
      run, the time from t[0] to the first sample after the last start-up
      sample with |e| > b (0 if |e| <= b throughout), s. ``None`` if the
      last start-up sample is still outside the band (not settled before
      ``metrics_start``), the start-up segment is empty, or the command is
      0 throughout.
    - ``sample_rate``: (N − 1) / (t[-1] − t[0]), Hz.

    ``drive``, ``scenario``, ``metrics_start``, ``split_frequency``,
    ``predicted_resonance_frequency``, ``gain_margin_db`` and
    ``phase_margin_deg`` are stored as given. Non-finite margins (an
    infinite gain margin, a NaN from a failed linearisation) are stored as
    ``None``, because JSON has no infinity or NaN.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s, uniformly spaced and strictly increasing.
    rate_cmd : array_like, shape (N,)
        Gimbal-rate command δ̇_cmd, rad/s.
    rate : array_like, shape (N,)
        Gimbal rate δ̇, rad/s.
    output_torque : array_like, shape (N,)
        CMG output torque τ_out about the output axis, N·m, with the sign
        convention τ_out = h · δ̇ for an ideal gimbal.
    angular_momentum : float or array_like, shape (N,)
        Rotor angular momentum h = I_w,x · Ω, N·m·s; a scalar for a constant
        rotor speed.
    drive : str
        ``"harmonic"`` or ``"direct"``.
    scenario : str
        Scenario name, stored as given.
    metrics_start : float, optional
        First time of the metrics window, s; at least 2 samples must lie at
        or after it. Default 5.
    split_frequency : float, optional
        Low/high split and lower edge of the resonance search, Hz,
        0 < split_frequency < fs / 2. Default 5.
    zero_crossing_window : float, optional
        Half-width of the window around each command zero crossing, s, >= 0.
        Default 0.25.
    predicted_resonance_frequency : float or None, optional
        Two-inertia resonance of the linearised model, Hz (``None`` for the
        direct drive).
    gain_margin_db : float or None, optional
        Gain margin of the speed loop, dB.
    phase_margin_deg : float or None, optional
        Phase margin of the speed loop, deg.

    Returns
    -------
    dict
        The metric keys of the interface specification, in its table order,
        then ``startup_overshoot``, ``settling_time``,
        ``rate_error_mean_rel`` and ``sample_rate``; values are Python
        ``float``, ``str`` or ``None``, so ``json.dumps`` accepts the dict.

    Raises
    ------
    ValueError
        If an argument has the wrong shape, non-finite values, or a value
        outside its allowed range; the message names the argument.
    """
    t = _as_signal("t", t)
    n = t.size
    if n < 2:
        raise ValueError(f"t must hold at least 2 samples, got {n}")
    rate_cmd = _as_signal("rate_cmd", rate_cmd, n)
    rate = _as_signal("rate", rate, n)
    output_torque = _as_signal("output_torque", output_torque, n)
    h = np.asarray(angular_momentum, dtype=float)
    if h.ndim != 0:
        h = _as_signal("angular_momentum", h, n)
    elif not math.isfinite(float(h)):
        raise ValueError(f"angular_momentum = {float(h)} N·m·s must be finite")
    fs = _sample_rate(t)

    if drive not in DRIVE_KINDS:
        raise ValueError(f"drive = {drive!r} is not allowed; use one of {DRIVE_KINDS}")
    if not isinstance(scenario, str):
        raise ValueError(f"scenario must be a string (the scenario name), got {scenario!r}")
    metrics_start = _finite_float("metrics_start", metrics_start, "s")
    in_window = t >= metrics_start
    if np.count_nonzero(in_window) < 2:
        raise ValueError(
            f"metrics_start = {metrics_start} s leaves fewer than 2 samples in the "
            f"metrics window; allowed: metrics_start <= {t[-2]} s (the run ends at "
            f"t = {t[-1]} s)"
        )
    split_frequency = _check_split_frequency(split_frequency, fs)
    zero_crossing_window = _finite_float("zero_crossing_window", zero_crossing_window, "s")
    if zero_crossing_window < 0.0:
        raise ValueError(
            f"zero_crossing_window = {zero_crossing_window} s is not allowed; it must be >= 0"
        )

    e_full = rate - rate_cmd
    e = e_full[in_window]
    low, high = rate_error_split(e_full, fs, split_frequency)
    freq, amp = amplitude_spectrum(e, fs)
    peak = find_peak(
        freq, amp, split_frequency, PEAK_SEARCH_NYQUIST_FRACTION * fs / 2.0
    )
    torque_error = output_torque - h * rate_cmd
    mean_abs_cmd = float(np.mean(np.abs(rate_cmd[in_window])))
    rate_error_mean = float(np.mean(e))

    return {
        "drive": drive,
        "scenario": scenario,
        "metrics_start": metrics_start,
        "rate_error_mean": rate_error_mean,
        "rate_error_rms": _rms(e),
        "rate_error_max": float(np.max(np.abs(e))),
        "rate_error_lowfreq_rms": _rms(low[in_window]),
        "rate_error_highfreq_rms": _rms(high[in_window]),
        "split_frequency": split_frequency,
        "resonance_peak_frequency": peak,
        "predicted_resonance_frequency": _optional_float(
            "predicted_resonance_frequency", predicted_resonance_frequency
        ),
        "zero_crossing_error_max": _zero_crossing_error_max(
            t, rate_cmd, e_full, in_window, zero_crossing_window
        ),
        "output_torque_error_rms": _rms(torque_error[in_window]),
        "gain_margin_db": _optional_float("gain_margin_db", gain_margin_db),
        "phase_margin_deg": _optional_float("phase_margin_deg", phase_margin_deg),
        "startup_overshoot": _startup_overshoot(rate_cmd, rate, ~in_window),
        "settling_time": _settling_time(t, rate_cmd, e_full, ~in_window),
        "rate_error_mean_rel": (
            rate_error_mean / mean_abs_cmd if mean_abs_cmd > 0.0 else None
        ),
        "sample_rate": fs,
    }


def _as_signal(name, x, n=None):
    """``x`` as a finite 1-D float array, of length ``n`` if given."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {x.shape}")
    if n is not None and x.size != n:
        raise ValueError(f"{name} has {x.size} samples; it must have {n}, like t")
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x))[0])
        raise ValueError(f"{name} must be finite; sample {bad} is {x[bad]}")
    return x


def _sample_rate(t):
    """Sample rate of a uniformly spaced time vector, Hz."""
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise ValueError("t must be strictly increasing")
    mean_dt = (t[-1] - t[0]) / (t.size - 1)
    spread = float(np.max(np.abs(dt - mean_dt)) / mean_dt)
    if spread > UNIFORM_SAMPLING_RTOL:
        raise ValueError(
            f"t must be uniformly sampled; its intervals differ from their mean "
            f"{mean_dt} s by up to {spread:.2%} (allowed {UNIFORM_SAMPLING_RTOL:.1%})"
        )
    return float(1.0 / mean_dt)


def _finite_float(name, value, unit):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value} {unit} is not allowed; it must be finite")
    return value


def _check_split_frequency(split_frequency, fs):
    split_frequency = _finite_float("split_frequency", split_frequency, "Hz")
    if not 0.0 < split_frequency < fs / 2.0:
        raise ValueError(
            f"split_frequency = {split_frequency} Hz is not allowed; it must lie in "
            f"(0, {fs / 2.0}) Hz, below the Nyquist frequency of the {fs} Hz sampling"
        )
    return split_frequency


def _optional_float(name, value):
    """Pass-through value as float, with ``None`` for missing or non-finite."""
    if value is None:
        return None
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or None, got {value!r}") from None
    return value if math.isfinite(value) else None


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _zero_crossing_error_max(t, rate_cmd, e_full, in_window, half_width):
    crossings = zero_crossings(t, rate_cmd)
    first = int(np.argmax(in_window))
    crossings = crossings[crossings >= t[first]]
    if crossings.size == 0:
        return None
    worst = 0.0
    for tc in crossings:
        lo = int(np.searchsorted(t, tc - half_width, side="left"))
        hi = int(np.searchsorted(t, tc + half_width, side="right"))
        if hi <= lo:
            lo = int(np.argmin(np.abs(t - tc)))
            hi = lo + 1
        lo = max(lo, first)
        if hi > lo:
            worst = max(worst, float(np.max(np.abs(e_full[lo:hi]))))
    return worst


def _startup_overshoot(rate_cmd, rate, in_startup):
    if rate_cmd[0] == 0.0 or not np.any(in_startup):
        return None
    cmd = rate_cmd[in_startup]
    final_cmd = cmd[-1]
    if final_cmd == 0.0:
        return None
    # Dividing by the signed command measures overshoot in the direction of
    # motion, so a negative command that is overshot also reads positive.
    overshoot = float(np.max((rate[in_startup] - final_cmd) / final_cmd))
    return max(overshoot, 0.0)


def _settling_time(t, rate_cmd, e_full, in_startup):
    amplitude = float(np.max(np.abs(rate_cmd)))
    if amplitude == 0.0 or not np.any(in_startup):
        return None
    n_startup = int(np.count_nonzero(in_startup))
    outside = np.flatnonzero(np.abs(e_full[:n_startup]) > SETTLING_FRACTION * amplitude)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == n_startup - 1:
        return None
    return float(t[last + 1] - t[0])
