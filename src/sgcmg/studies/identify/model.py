"""One experiment as the fit sees it: the bench's servo for a candidate set, its replay, and the residuals.

The replay runs the full nonlinear kernel on the recorded input (the record
file is the run's ``scenario.input_table``) in the test's set-up, with the
experiment's ``set`` (the bench's settings) applied to every candidate: gains
that ``set`` gives stay as given, gains it leaves to the tuning rule follow
the candidate's inertia.  Its speed loop reads the ideal angles and its angles
are compared in the mean of the bench's encoder, θ − LSB/2 (the bench's
count flips are noise no replay reproduces sample by sample, and floored
angles would make the replay jump as a parameter moves them; the option
``exact_quantisation`` floors both to counts instead), then record and
simulation go through the same processing (rates from angles by central
differences, a zero-phase low-pass at the experiment's ``cutoff_hz``,
decimation to that band) and are compared sample by sample, each signal
weighted by its noise after that processing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...analysis.fitting import decimation_factor, lowpass_decimate, noise_gain, rate_from_angle, white_noise_level
from ...models.sensors import encoder_lsb
from ...params import ParameterError, Params, with_overrides
from ...sim.records import bench_record
from .kinds import CHANNELS, Channel
from .records import Record
from .spec import ExperimentSpec

__all__ = ["ChannelData", "ExperimentModel", "bench_params", "offset_key", "COUNT_PHASES", "STUCK_FRACTION",
           "STUCK_REACH_CUTOFFS"]

#: Positions of an encoder's zero within a count over which :meth:`ExperimentModel.count_errors` takes the
#: quantisation's error (evenly spaced): on a 40-count cycle through a torque–twist record's processing, the
#: standard error it gives is within 1.5 % of that of 64 positions and of 128.
COUNT_PHASES = 32

#: A locked-gimbal torque–twist record's motor stands where its low-passed speed is below this fraction of
#: the record's median speed.
STUCK_FRACTION = 0.1
#: Periods of the cutoff by which a standstill is widened: the low-pass's reach (1.4 % of its impulse
#: response lies beyond 1.5 periods).
STUCK_REACH_CUTOFFS = 1.5

#: Least weight floor of a compared signal, as a fraction of its processed record's RMS, whatever
#: ``model_error`` says: the weight of a signal stated (or quantised) as noise-free stays finite.
NOISE_FLOOR = 1e-6


def offset_key(sensor: str, label: str) -> str:
    """Name of the nuisance offset of a sensor ('current' or 'torque') in one experiment."""
    return f"sensors.{sensor}_offset@{label}"


def bench_params(base: Params, exp: ExperimentSpec) -> Params:
    """The prior with the experiment's ``set``: the bench's settings during the test.

    Every candidate set is this with its fitted keys replaced; what the set derives (the speed and
    current PI gains from the inertias, a notch on the predicted resonance) is derived from the
    candidate, and what ``set`` gives explicitly stays as given.
    """
    try:
        return with_overrides(base, exp.set, origin=f"bench setting ({exp.label})") if exp.set else base
    except ParameterError as exc:
        raise ParameterError(f"{exp.where}: set: {exc}") from None


@dataclass
class ChannelData:
    """A compared signal of one experiment.

    Attributes
    ----------
    channel : Channel
    record : float[m]
        The processed record (decimated), SI.
    mask : bool[m]
        Samples compared (away from missing values).
    noise : float
        Standard deviation of the processed samples from the measurement noise, and never below the
        model error's share of the signal, SI.
    raw_noise : float
        The per-sample noise it comes from (stated, quantisation or estimated), SI.
    noise_source : str
        'stated', 'quantisation' or 'estimated from the record'.
    sigma : float
        The weight in use (noise, or the residual where the model matches less well), SI.
    offset : str or None
        Key of the nuisance offset on this signal.
    sensor_noise : float
        The per-sample noise after the processing, without the model error's floor, SI: what the
        residual's RMS is judged against.
    white_noise : float
        The white noise the raw record shows (its robust sample-to-sample level) after the processing, SI:
        what a residual of white measurement noise would be, whatever the stated noise.
    """

    channel: Channel
    record: np.ndarray
    mask: np.ndarray
    noise: float
    raw_noise: float
    noise_source: str
    sigma: float
    offset: str | None
    sensor_noise: float = 0.0
    white_noise: float = 0.0


def _widened(flags: np.ndarray, reach: int) -> np.ndarray:
    """``flags`` with every sample within ``reach`` samples of a flagged one flagged too."""
    out = np.zeros(flags.size, dtype=bool)
    for k in np.flatnonzero(flags):
        out[max(0, k - reach):k + reach + 1] = True
    return out


class ExperimentModel:
    """The replay of one record.

    Parameters
    ----------
    exp : ExperimentSpec
    record : Record
    base : Params
        The prior (the experiment's ``set`` is applied here).
    leave_out_standstill : bool
        Leave the compared samples near the motor's standstills (:meth:`_standstill`) out of every channel.
    band_sensitive : int array, optional
        Compared samples (indices) left out with them, where another implementation's sign bands move a
        compared signal beyond a fraction of its noise.
    """

    def __init__(self, exp: ExperimentSpec, record: Record, base: Params, exact_quantisation: bool = False,
                 model_error: float = 0.0, leave_out_standstill: bool = False,
                 band_sensitive: np.ndarray | None = None):
        self.exp = exp
        #: Fraction of each compared signal's RMS below which its weight does not go (the part no replay
        #: reproduces, however small the sensor noise).
        self.model_error = model_error
        self.kind = exp.kind
        self.record = record
        self.label = exp.label
        bench = bench_params(base, exp)
        #: The bench's set: its encoders log the simulated angles as the record's were logged.
        self.bench = bench
        fs = record.fs
        rate = bench.control.current_loop_rate
        ratio = rate / fs
        if abs(ratio - round(ratio)) <= 1e-6 * ratio and round(ratio) >= 1:
            save_rate, self.interpolate = fs, False
        else:
            save_rate, self.interpolate = rate / max(1, math.floor(ratio)), True
        self.n = record.t.size
        # Whole schedule units covering the record (its last sample included), plus half a tick so that
        # the schedule's floor cannot lose a unit to rounding.
        speed_div = round(rate / bench.control.speed_loop_rate)
        save_div = round(rate / save_rate)
        unit = math.lcm(speed_div, save_div)
        need = (self.n * save_div if not self.interpolate
                else math.ceil(float(record.t[-1]) * rate) + 2 * save_div)
        self.duration = (math.ceil(need / unit) * unit + 0.5) / rate
        # The replay reads the ideal angles unless asked otherwise: an encoder floored to counts makes the
        # replay jump whenever a parameter moves a count's flip, in the loop and in the compared angle,
        # and the bench's flips are its own noise, which no replay reproduces sample by sample.
        self.exact = exact_quantisation
        # Nor does it draw the bench's in-loop current noise, whose realisation is the bench's own.
        loop = {"sensors.current_loop_noise": 0.0}
        if not self.exact:
            loop.update({"sensors.motor_encoder_bits": 0, "sensors.gimbal_encoder_bits": 0})
        try:
            self.fixed = with_overrides(bench, {
                **loop, "setup.mode": self.kind.mode, "setup.locked_gimbal": exp.locked_gimbal,
                "scenario.input_table": str(record.path), "scenario.duration": self.duration,
                "solver.save_rate": save_rate,
                "metrics.split_frequency": min(bench.metrics.split_frequency, 0.4 * save_rate)},
                origin=f"replay of {exp.label}")
        except ParameterError as exc:
            raise ParameterError(f"{exp.where}: {exc}") from None
        self.cutoff = min(exp.cutoff_hz, 0.45 * fs)
        #: Recorded samples per compared one (1 where the cutoff is the record's own limit: no decimation).
        self.decimation = decimation_factor(fs, self.cutoff) if self.cutoff < 0.45 * fs else 1
        #: Compared samples near a standstill of the motor (None: not a locked-gimbal torque–twist record).
        self.standstill = self._standstill()
        #: Whether they are left out of every channel.
        self.standstill_left_out = bool(leave_out_standstill and self.standstill is not None
                                        and self.standstill.any())
        #: Compared samples left out besides the standstills, where the sign bands' choice moves a signal
        #: (:meth:`~sgcmg.studies.identify.estimation.Problem.band_sensitive`; only with the standstills).
        self.band_sensitive = (np.asarray(band_sensitive, dtype=int) if band_sensitive is not None
                               and self.standstill_left_out else np.zeros(0, dtype=int))
        self.channels = self._channels()
        #: Simulated signals the replay keeps: the compared ones, and the gimbal angle a holdout is judged on.
        self.signals = sorted({c.channel.source for c in self.channels} | {"gimbal_angle"})
        self.t = record.t[::self.decimation].copy()

    def _channels(self) -> list[ChannelData]:
        rec, exp = self.record, self.exp
        out, seen = [], set()
        for col in self.kind.columns:
            if not rec.has(col):
                continue
            if exp.locked_gimbal and col in ("gimbal_angle", "gimbal_rate"):
                continue
            ch = CHANNELS[col]
            if self.kind.name == "torque_twist" and col == "motor_angle":
                ch = Channel("motor_angle", "motor_angle", unit="rad")   # a locked gimbal: the angle is the twist·N
            if ch.name in seen:
                continue
            seen.add(ch.name)
            out.append(self._channel(ch))
        return out

    def _standstill(self) -> np.ndarray | None:
        """Which compared samples of a locked-gimbal torque–twist record lie near a standstill of its motor
        (None for other records).

        While the motor stands at a load reversal, the compliance law's hysteresis branch and the mesh
        friction both follow the sign of the one motor speed (the gimbal held), so how the torque is shared
        between them is left to the ratio of the two signs' zero-speed bands, N·twist_rate_band /
        motor_speed_band: records of other numerics differ from the replay there and nowhere else.  A
        standstill: the record's low-passed motor speed below :data:`STUCK_FRACTION` of its median, widened
        by :data:`STUCK_REACH_CUTOFFS` periods of the cutoff, the reach of the low-pass.
        """
        rec = self.record
        if self.kind.name != "torque_twist" or not self.exp.locked_gimbal:
            return None
        name = next((n for n in ("motor_angle", "twist") if rec.has(n)), None)
        if name is None or np.isfinite(rec.columns[name]).sum() < 3:
            return None
        speed = np.abs(np.gradient(lowpass_decimate(rec.filled(name), rec.fs, self.cutoff)))
        slow = speed < STUCK_FRACTION * np.median(speed)
        return _widened(slow, int(math.ceil(STUCK_REACH_CUTOFFS * rec.fs / (self.cutoff * self.decimation))))

    def _process(self, x: np.ndarray, ch: Channel) -> np.ndarray:
        fs = self.record.fs
        if ch.rate:
            x = rate_from_angle(x, fs)
        return lowpass_decimate(x, fs, self.cutoff)

    def _channel(self, ch: Channel) -> ChannelData:
        rec, exp, fs = self.record, self.exp, self.record.fs
        raw = rec.columns[ch.source]
        ok = np.isfinite(raw)
        processed = self._process(rec.filled(ch.source), ch)
        mask = np.ones(processed.size, dtype=bool)
        if not ok.all():
            # A compared sample within two filter time constants of a missing value would carry the filling.
            mask = ~_widened(~ok, int(2 * fs / self.cutoff) + 1)[::self.decimation][:processed.size]
        if self.standstill_left_out:
            mask &= ~self.standstill[:processed.size]
            mask[self.band_sensitive[self.band_sensitive < mask.size]] = False
        if ch.source in exp.noise:
            sigma, source = exp.noise[ch.source], "stated"
        elif ch.source in ("motor_angle", "gimbal_angle"):
            sigma, source = self.lsb(ch.source) / math.sqrt(12.0), "quantisation"
        else:
            sigma, source = white_noise_level(raw), "estimated from the record"
        gain = noise_gain(fs, self.cutoff, differentiate=ch.rate)
        sensor = sigma * gain
        rms = float(np.sqrt(np.mean(processed[mask] ** 2))) if mask.any() else 0.0
        noise = max(sensor, max(self.model_error, NOISE_FLOOR) * rms, 1e-300)
        offset = offset_key(ch.sensor, self.label) if ch.sensor else None
        white = (sigma if source == "estimated from the record" else white_noise_level(raw)) * gain
        return ChannelData(ch, processed, mask, noise, sigma, source, noise, offset, sensor, white)

    # -- candidates -----------------------------------------------------------------

    def params(self, values: dict) -> Params:
        """The replayed servo with the plant keys of ``values`` (nuisance offsets are not parameters)."""
        plant = {k: float(v) for k, v in values.items() if "@" not in k}
        return with_overrides(self.fixed, plant, origin="candidate") if plant else self.fixed

    def at_record(self, result) -> dict | None:
        """A simulated run's signals at the record's times, as simulated (None when the run stopped early)."""
        if not result.success:
            return None
        sig = result.signals
        if self.interpolate:
            return {k: np.interp(self.record.t, result.t, v) for k, v in sig.items() if k != "t"}
        if result.t.size < self.n:
            return None
        return {k: v[:self.n] for k, v in sig.items() if k != "t"}

    def process(self, result) -> dict | None:
        """The compared signals of a simulated run (None when the run stopped early)."""
        sig = self.at_record(result)
        if sig is None:
            return None
        logged = self.log(sig, result.params.sensors.current_loop_offset, result.params.sensors.current_loop_gain)
        return {c.channel.name: self._process(logged[c.channel.source], c.channel) for c in self.channels}

    def lsb(self, angle: str) -> float:
        """One count of the bench's encoder of ``angle`` ('motor_angle' or 'gimbal_angle'), rad (0: ideal)."""
        s = self.bench.sensors
        return encoder_lsb(s.motor_encoder_bits if angle == "motor_angle" else s.gimbal_encoder_bits)

    def count_errors(self, c: ChannelData, angle: np.ndarray, phases: int = COUNT_PHASES) -> np.ndarray | None:
        """The weighted residuals an encoder's counts leave on channel ``c`` of this record, for ``phases``
        positions of the encoder's zero within a count: float[phases, compared samples].

        ``angle`` is the replay's logged angle at the record's times (:meth:`log`: θ − LSB/2, rad).  The
        reading with its zero φ into a count is LSB·⌊(θ + φ)/LSB⌋ − φ, so the count error is the difference, through
        the channel's processing and over its weight; φ = (k + ½)·LSB/phases.  Which φ a bench has is unknown:
        over these it is the error quantisation makes, a deterministic function of the motion, not white
        noise of LSB/√12 (on a slowly moving angle it stays in one count, at the slowest and most informative
        part of a torque–twist cycle).  None for a channel not weighted by its quantisation, or with
        ``exact_quantisation`` (the replay floors to counts itself).
        """
        if self.exact or c.noise_source != "quantisation":
            return None
        lsb = self.lsb(c.channel.source)
        if not lsb > 0.0:
            return None
        theta = np.asarray(angle, dtype=float) + 0.5 * lsb
        out = np.empty((phases, int(c.mask.sum())))
        for k in range(phases):
            phi = (k + 0.5) * lsb / phases
            error = lsb * np.floor((theta + phi) / lsb) - phi - (theta - 0.5 * lsb)
            out[k] = self._process(error, c.channel)[c.mask] / c.sigma
        return out

    def log(self, signals: dict, loop_offset: float | None = None, loop_gain: float | None = None) -> dict:
        """Simulated signals as the bench's sensors log them, without noise.

        The encoders floored to the bench's counts with ``exact_quantisation``; else in the mean of
        that floor, θ − LSB/2 (a moving angle's reading lies uniformly in the count below it), which
        leaves the record's own quantisation as the noise it is weighted by.  ``i_q`` is the reading of
        the current loop's sensor, ``loop_gain`` times the simulated current plus ``loop_offset`` (A;
        default the bench's ``sensors.current_loop_gain`` and ``current_loop_offset``; a candidate that
        estimates them passes its own).
        """
        s = self.bench.sensors
        offset = s.current_loop_offset if loop_offset is None else loop_offset
        gain = s.current_loop_gain if loop_gain is None else loop_gain
        if self.exact:
            out = bench_record(signals, self.bench, noise=False)
        else:
            out = dict(signals)
            for name in ("motor_angle", "gimbal_angle"):
                if name in out:
                    out[name] = np.asarray(out[name], dtype=float) - 0.5 * self.lsb(name)
        if "i_q" in signals and (offset != 0.0 or gain != 1.0):
            out["i_q"] = gain * np.asarray(signals["i_q"], dtype=float) + offset
        return out

    def residuals(self, processed: dict | None, offsets: dict) -> np.ndarray:
        """Weighted residuals (record − simulation − offset)/σ of every channel, concatenated.

        A failed simulation gives the record's own processed values three times over (a cost far above
        any candidate that runs), so an optimiser steps back from it.
        """
        parts = []
        for c in self.channels:
            off = offsets.get(c.offset, 0.0) if c.offset else 0.0
            if processed is None:
                diff = 3.0 * (np.abs(c.record) + c.sigma)
            else:
                diff = c.record - processed[c.channel.name] - off
            parts.append(diff[c.mask] / c.sigma)
        return np.concatenate(parts) if parts else np.zeros(0)

    def residual_times(self) -> np.ndarray:
        """Time (s) of each of :meth:`residuals`' samples."""
        return np.concatenate([self.t[:c.mask.size][c.mask] for c in self.channels]) if self.channels else np.zeros(0)

    def channel_slices(self) -> list[tuple[ChannelData, slice]]:
        """Where each channel's residuals lie in :meth:`residuals`."""
        out, k = [], 0
        for c in self.channels:
            n = int(c.mask.sum())
            out.append((c, slice(k, k + n)))
            k += n
        return out

    @property
    def size(self) -> int:
        """Compared samples over every channel (the length of the residual vector)."""
        return int(sum(c.mask.sum() for c in self.channels))

    @property
    def group(self) -> tuple:
        """Runs with equal keys share one kernel call (the same tick schedule)."""
        c, s = self.fixed.control, self.fixed.solver
        return (c.current_loop_rate, c.speed_loop_rate, s.save_rate)
