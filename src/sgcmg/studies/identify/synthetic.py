"""Synthetic bench records: the inputs of each kind of test, simulated and logged as a bench logs them.

A planned experiment (a kind and its options) becomes its input columns on
the record's time grid (:func:`experiment_inputs`); :func:`synthesize` runs
them through the simulator in the test's set-up (torque mode, locked gimbal)
and logs the result with the sensor model of
:func:`sgcmg.sim.records.bench_record`, in exactly the format
``sgcmg identify`` reads.  The plant takes as many steps per tick as resolve
the record (:func:`record_substeps`): a bench's record is the physics, not an
integrator's error.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from ...analysis.convergence import resolving_substeps
from ...analysis.frf import chirp_at
from ...params import ParameterError, Params, with_overrides
from ...params.schema import ScenarioParams
from ...sim.engine import simulate
from ...sim.records import bench_record, write_columns
from ...sim.scenarios import Scenario
from .kinds import KINDS

__all__ = ["OPTIONS", "COMMON_OPTIONS", "check_options", "experiment_inputs", "experiment_duration",
           "synthesize", "record_signals", "record_substeps", "BENCH_SECTIONS", "RECORD_STEP_TOLERANCE"]

#: Options every planned experiment takes: (type, default, meaning).
COMMON_OPTIONS = {
    "duration": (float, None, "record length, s (default: the kind's)"),
    "record_rate": (float, None, "sample rate of the record, Hz (default solver.save_rate)"),
    "signals": (list, None, "recorded signal columns (default: both encoders, i_d, i_q and the torque sensor)"),
}

#: The options of each kind's test: (type, default, meaning).
OPTIONS = {
    "friction": {
        "rates_deg_s": (list, [0.05, 0.2, 1.0, 5.0, 20.0], "plateau rates, deg/s, run up in each direction"),
        "step_duration": (float, 3.0, "length of each plateau, s"),
    },
    "torque_twist": {
        "amplitude": (float, 1.5, "peak of the triangular i_q_cmd cycle, A"),
        "period": (float, 8.0, "period of the cycle, s"),
        "cycles": (int, 2, "cycles in the record"),
    },
    "frequency_response": {
        "rate_deg_s": (float, 2.0, "the constant rate the chirp rides on, deg/s"),
        "amplitude": (float, 1.0, "chirp amplitude added to i_q*, A"),
        "band": (list, [2.0, 60.0], "start and end frequency of the logarithmic chirp, Hz"),
        "settle": (float, 1.0, "time at the rate before the chirp starts, s"),
    },
    "tracking": {
        "scenario": (str, "constant", "the command: 'constant', 'sine' or 'step' (as [scenario])"),
        "rate_deg_s": (float, None, "rate or sine amplitude, deg/s (default: the seed's, 2 or 10)"),
        "period": (float, 10.0, "sine period, s"),
        "step_time": (float, 0.0, "step: time of the step, s"),
    },
}

#: Sections of a parameter set that describe the bench's settings rather than the servo's plant:
#: what an experiment's ``set`` carries into the identification file.
BENCH_SECTIONS = ("control", "sensors", "filters", "compensation", "solver", "metrics")

#: Signals a synthetic record carries by default (the encoders, the phase currents, the torque sensor).
DEFAULT_SIGNALS = ("motor_angle", "gimbal_angle", "i_d", "i_q", "flexspline_torque")


#: A record's plant step is resolved where twice the steps per tick move no recorded signal by more than this
#: fraction of its standard deviation (RMS).
RECORD_STEP_TOLERANCE = 1e-4

#: Options that may be zero or negative (a rate, a time offset); every other number must be > 0.
_SIGNED = {"rate_deg_s"}
_NON_NEGATIVE = {"settle", "step_time"}


def check_options(kind: str, options: dict, where: str) -> dict:
    """The options of a planned experiment, defaults filled in; unknown names and wrong types are errors."""
    allowed = {**COMMON_OPTIONS, **OPTIONS[kind]}
    out = {}
    for name, (typ, default, _) in allowed.items():
        value = options.get(name, default)
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if value is None:
            pass
        elif typ is float and number:
            value = float(value)
            low_ok = True if name in _SIGNED else (value >= 0 if name in _NON_NEGATIVE else value > 0)
            if not (math.isfinite(value) and low_ok):
                need = "a finite number" + ("" if name in _SIGNED else " >= 0" if name in _NON_NEGATIVE else " > 0")
                raise ParameterError(f"{where}: '{name}' = {value!r}: expected {need}")
        elif typ is int and number and float(value).is_integer():
            value = int(value)
            if value < 1:
                raise ParameterError(f"{where}: '{name}' = {value!r}: expected an integer >= 1")
        elif typ is list and isinstance(value, list):
            if name == "signals":
                if not all(isinstance(v, str) for v in value):
                    raise ParameterError(f"{where}: 'signals' = {value!r}: expected a list of signal names")
            elif not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                         for v in value):
                raise ParameterError(f"{where}: '{name}' = {value!r}: expected a list of numbers")
        elif not (typ is str and isinstance(value, str)):
            raise ParameterError(f"{where}: '{name}' = {value!r}: expected {typ.__name__}")
        out[name] = value
    if kind == "frequency_response":
        band = out["band"]
        if len(band) != 2 or not 0 < band[0] < band[1]:
            raise ParameterError(f"{where}: 'band' = {band!r}: expected [f0, f1] with 0 < f0 < f1 (Hz)")
    if kind == "friction" and (not out["rates_deg_s"] or any(r <= 0 for r in out["rates_deg_s"])):
        raise ParameterError(f"{where}: 'rates_deg_s' = {out['rates_deg_s']!r}: expected rates > 0 (deg/s); each "
                             f"is run in both directions")
    if kind == "tracking" and out["scenario"] not in ("constant", "sine", "step"):
        raise ParameterError(f"{where}: 'scenario' = {out['scenario']!r}: allowed 'constant', 'sine', 'step'")
    return out


def experiment_duration(kind: str, options: dict) -> float:
    """Record length of a planned experiment, s: the ``duration`` option or the kind's own."""
    if options.get("duration") is not None:
        return float(options["duration"])
    if kind == "friction":
        return 2 * len(options["rates_deg_s"]) * options["step_duration"]
    if kind == "torque_twist":
        return options["cycles"] * options["period"]
    return 20.0


def experiment_inputs(kind: str, options: dict, t: np.ndarray) -> dict:
    """Input columns of a planned experiment at the record's times t (s), SI.

    * friction: ``gimbal_rate_cmd`` up the plateaus ``rates_deg_s`` forwards, then the same backwards,
      ``step_duration`` each;
    * torque_twist: ``i_q_cmd`` a triangle 0 → +A → −A → 0 per ``period``;
    * frequency_response: ``gimbal_rate_cmd`` the constant ``rate_deg_s`` and ``current_injection``
      a logarithmic chirp over ``band`` (:func:`sgcmg.analysis.frf.chirp_at`) from ``settle`` to
      half a second before the end;
    * tracking: ``gimbal_rate_cmd`` the named scenario's command.
    """
    t = np.asarray(t, dtype=float)
    if kind == "friction":
        rates = np.radians(np.asarray(options["rates_deg_s"], dtype=float))
        levels = np.concatenate([rates, -rates])
        k = np.minimum((t / options["step_duration"]).astype(int), levels.size - 1)
        return {"gimbal_rate_cmd": levels[k]}
    if kind == "torque_twist":
        a, period = options["amplitude"], options["period"]
        phase = np.mod(t / period, 1.0)
        tri = np.where(phase < 0.25, 4 * phase, np.where(phase < 0.75, 2 - 4 * phase, 4 * phase - 4))
        return {"i_q_cmd": a * tri}
    if kind == "frequency_response":
        duration = float(t[-1] + (t[1] - t[0]))
        f0, f1 = options["band"]
        start = options["settle"]
        length = duration - start - 0.5
        if length <= 0:
            raise ParameterError(f"frequency_response: duration {duration:g} s leaves no time for the chirp after "
                                 f"'settle' = {start:g} s; allowed: a duration > settle + 0.5 s")
        return {"gimbal_rate_cmd": np.full(t.size, math.radians(options["rate_deg_s"])),
                "current_injection": chirp_at(t, start, length, f0, f1, options["amplitude"])}
    sp = ScenarioParams(name=options["scenario"], rate_deg_s=options["rate_deg_s"], period=options["period"],
                        step_time=options["step_time"])
    return {"gimbal_rate_cmd": Scenario(sp).command(t)}


def record_signals(kind: str, p: Params, locked: bool, options: dict) -> list[str]:
    """Signal columns a synthetic record carries: the ``signals`` option or the defaults (a locked
    gimbal's encoder and a direct drive's torque sensor left out)."""
    if options.get("signals") is not None:
        return list(options["signals"])
    return [s for s in DEFAULT_SIGNALS
            if not (s == "gimbal_angle" and locked) and not (s == "flexspline_torque" and not p.harmonic)]


def record_substeps(run_p: Params, signals: list[str]) -> tuple[int, list[float], object]:
    """The plant steps per tick that resolve a record of ``run_p`` (:func:`resolving_substeps` from
    ``solver.substeps``, each change the largest RMS change of a signal over :data:`RECORD_STEP_TOLERANCE` of
    its standard deviation); returns (steps, the changes checked, the run at those steps).

    The tests' servo (rotor inertia −30 %, mesh Coulomb +30 %, K_st +50 %) on its torque–twist cycle moves its
    torque by 1.04 N·m RMS from one step per tick to two, 3.5·10⁻² of its spread, near the motor's standstills;
    from two to four by 10⁻⁶ N·m.  With the encoders' counts in the speed loop, a free gimbal's torque moves by about
    10⁻² N·m at any step (the counts flip elsewhere): no doubling shrinks that, and the step is kept.
    """
    runs: dict = {}

    def run(steps: int):
        if steps not in runs:
            q = run_p if steps == run_p.solver.substeps else with_overrides(
                run_p, {"solver.substeps": steps}, origin=f"{run_p.source}, {steps} plant steps per tick")
            runs[steps] = simulate(q, signals=signals)
        return runs[steps]

    def change(steps: int) -> float:
        a, b = run(steps), run(2 * steps)
        worst = 0.0
        for name in signals:
            x, y = a.signals[name], b.signals[name]
            m = min(x.size, y.size)
            spread = float(np.std(x[:m])) if m else 0.0
            if m == 0 or spread == 0.0:
                continue
            worst = max(worst, float(np.sqrt(np.mean((x[:m] - y[:m]) ** 2))) / (RECORD_STEP_TOLERANCE * spread))
        return worst

    steps, changes = resolving_substeps(change, run_p.solver.substeps)
    return steps, changes, runs[steps]


def synthesize(kind: str, options: dict, p: Params, path: Path, *, locked: bool | None = None,
               say=None) -> dict:
    """Simulate a planned experiment and write its record to ``path`` (CSV); returns the record's columns.

    Parameters
    ----------
    kind : str
        One of :data:`~sgcmg.studies.identify.kinds.KINDS`.
    options : dict
        The experiment's options (:func:`check_options`).
    p : Params
        The servo that makes the record, with the bench's settings and the
        ``[sensors]`` noise keys applied.
    path : Path
        Where the record goes.
    locked : bool, optional
        Gimbal clamped (default: the kind's set-up).
    say : callable, optional
        Takes a note where the plant needs more steps per tick than ``p``'s to resolve the record
        (:func:`record_substeps`).
    """
    k = KINDS[kind]
    locked = k.locked_gimbal if locked is None else locked
    if kind == "torque_twist" and not p.harmonic:
        raise ParameterError("kind 'torque_twist' twists a harmonic drive's flexspline; this set is a direct drive")
    rate = options.get("record_rate") or p.solver.save_rate
    duration = experiment_duration(kind, options)
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    inputs = experiment_inputs(kind, options, t)
    names = record_signals(kind, p, locked, options)
    with tempfile.TemporaryDirectory(prefix="sgcmg-experiment-") as tmp:
        table = Path(tmp) / "inputs.csv"
        write_columns(table, t, inputs)
        run_p = with_overrides(p, {"setup.mode": k.mode, "setup.locked_gimbal": locked,
                                   "scenario.input_table": str(table), "scenario.duration": n / rate,
                                   "solver.save_rate": rate}, origin=f"experiment {kind}")
        steps, changes, result = record_substeps(run_p, [s for s in names if s != "t"])
    if steps != run_p.solver.substeps and say:
        say(f"{kind}: the plant took {steps} steps per tick ({run_p.solver.substeps} moved a recorded signal by "
            f"{changes[0] * RECORD_STEP_TOLERANCE:.3g} of its spread against twice as many)")
    record = bench_record(result.signals, run_p, names)
    m = min(n, result.t.size)
    columns = {**{c: v[:m] for c, v in inputs.items()}, **{c: v[:m] for c, v in record.items()}}
    write_columns(path, t[:m], columns)
    return {"t": t[:m], **columns}
