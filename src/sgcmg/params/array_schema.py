"""The array file's sections: every key with its unit, meaning, range and default.

One frozen dataclass per TOML section (``[array]``, ``[[array.unit]]``, ``[spacecraft]``,
``[attitude_control]``, ``[steering]``, ``[manoeuvre]``, ``[disturbance]``, ``[pointing]``),
validated on construction by :class:`sgcmg.params.schema.Section`, as the servo's sections are.
The file as a whole (references, units, cross-checks) is :mod:`sgcmg.params.array`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .schema import FieldInfo, ParameterError, Section

__all__ = [
    "ArraySection", "UnitSection", "SpacecraftSection", "AttitudeControlSection", "SteeringSection",
    "ManoeuvreSection", "DisturbanceSection", "PointingSection", "ARRAY_SECTIONS", "MANOEUVRE_KEYS",
    "PYRAMID_SKEW_DEG", "AXIS_TOLERANCE", "ARRAY_EXTRA", "UNIT_KEYS",
]

#: The pyramid's skew angle that makes its momentum envelope nearly spherical: arccos(1/√3), deg.
PYRAMID_SKEW_DEG = math.degrees(math.acos(1.0 / math.sqrt(3.0)))
#: Given unit vectors may be off unit length, and spin axes off perpendicular to their gimbal axes,
#: by this much; they are normalised (and the spin axis made exactly perpendicular) on reading.
AXIS_TOLERANCE = 1e-3
_SPEC = "E: docs/array.md"


def _f(default, unit, doc, kind="number", *, lo=None, hi=None, lo_open=False, choices=None, length=None,
       optional=False, source=_SPEC):
    info = FieldInfo(unit, "", source, doc, lo, hi, lo_open, tuple(choices) if choices else None, length, optional)
    return field(default=default, metadata={"info": info, "kind": kind})


@dataclass(frozen=True)
class ArraySection(Section):
    """The units: their axes, initial gimbal angles and servo."""

    SECTION = "array"
    geometry: str = _f("pyramid", "-", "'pyramid': four units, gimbal axes skew_deg from +z on the ±x and ±y faces "
                       "(Wie's pyramid); 'roof': four units, two pairs of parallel gimbal axes ±skew_deg from +z in "
                       "the xz-plane; 'custom': the axes given", "choice", choices=("custom", "pyramid", "roof"))
    skew_deg: float = _f(PYRAMID_SKEW_DEG, "deg", "angle of each gimbal axis from +z (pyramid and roof)",
                         lo=0.0, hi=90.0, lo_open=True)
    gimbal_axes: tuple | None = _f(None, "-", "custom: unit gimbal axes g_i in {b}, one [x, y, z] per unit",
                                   "vectors", lo=-2.0, hi=2.0, optional=True)
    spin_axes: tuple | None = _f(None, "-", "custom: unit spin axes s0_i at δ = 0, perpendicular to g_i",
                                 "vectors", lo=-2.0, hi=2.0, optional=True)
    initial_gimbal_deg: tuple | None = _f(None, "deg", "gimbal angle of each unit at t = 0 (unset: all 0)",
                                          "numbers", lo=-3600.0, hi=3600.0, optional=True)
    servo: str = _f("seed-harmonic", "-", "the gimbal servo of every unit: a preset name or a parameter file "
                    "(relative to this file)", "string")
    servo_mode: str = _f("full", "-", "'full': every gimbal servo modelled whole (motor, drive, friction, "
                         "loops); 'ideal': each gimbal follows its rate command exactly from each "
                         "flight-software sample", "choice", choices=("full", "ideal"))


@dataclass(frozen=True)
class UnitSection(Section):
    """One ``[[array.unit]]`` table: a unit's own servo overrides and mounting misalignment."""

    SECTION = "array.unit"
    unit: float = _f(1, "-", "the unit (1 … n)", lo=1, hi=1000)
    misalign_s_deg: float = _f(0.0, "deg", "mounting error: the unit's frame turned about its s0 axis (the "
                               "dynamics use it, the flight software the nominal axes)", lo=-10.0, hi=10.0)
    misalign_t_deg: float = _f(0.0, "deg", "mounting error: the unit's frame turned about its t0 = g × s0 axis",
                               lo=-10.0, hi=10.0)


@dataclass(frozen=True)
class SpacecraftSection(Section):
    """The bus (without the units) and its initial state."""

    SECTION = "spacecraft"
    inertia: tuple = _f(((8000.0, 0.0, 0.0), (0.0, 8000.0, 0.0), (0.0, 0.0, 5000.0)), "kg·m²",
                        "inertia of the bus about its centre of mass, in {b}; the units' rotors, gimbals and "
                        "motors are the array's", "matrix", lo=-1e18, hi=1e18)
    initial_rate: tuple = _f((0.0, 0.0, 0.0), "rad/s", "body rate ω at t = 0, in {b}", "vector",
                             lo=-1.0, hi=1.0, length=3)
    initial_attitude: tuple = _f((1.0, 0.0, 0.0, 0.0), "-", "quaternion at t = 0, scalar first, {b} relative to "
                                 "the inertial frame (normalised on reading)", "vector", lo=-2.0, hi=2.0, length=4)


@dataclass(frozen=True)
class AttitudeControlSection(Section):
    """Quaternion feedback (PID or PD) with feedforward and gyroscopic decoupling, run by the flight software."""

    SECTION = "attitude_control"
    law: str = _f("pid", "-", "'pid': quaternion feedback with integral action, u = −K_p·2·q_e,v − K_d·ω_e − K_i·z "
                  "+ J_c·ω̇_r + ω × J_c·ω, z the integral of 2·q_e,v (with anti-windup); 'pd': the same without "
                  "the integral, u = −K_p·2·q_e,v − K_d·ω_e + J_c·ω̇_r + ω × J_c·ω (docs/array.md)", "choice",
                  choices=("pid", "pd"))
    bandwidth: float = _f(0.1, "Hz", "natural frequency f_n of each axis's complex pole pair; 'pd': "
                          "K_p = (2π·f_n)²·J_c [N·m/rad], K_d = 2·ζ·2π·f_n·J_c [N·m·s/rad], J_c the spacecraft's "
                          "inertia with its units ('pid': with the integral pole, docs/array.md)",
                          lo=0.0, hi=100.0, lo_open=True)
    damping: float = _f(0.8, "-", "damping ratio ζ of each axis's complex pole pair", lo=0.0, hi=10.0, lo_open=True)
    integral_bandwidth: float = _f(0.02, "Hz", "'pid': the real closed-loop pole f_i that the integral adds, "
                                   "J_c·s³ + K_d·s² + K_p·s + K_i = J_c·(s² + 2ζω_n·s + ω_n²)·(s + 2π·f_i); "
                                   "0: no integral action (the 'pd' gains)", lo=0.0, hi=100.0)
    integral_torque_limit: float = _f(1.0, "N·m", "'pid': largest magnitude of the integral torque K_i·z (the "
                                      "integral is clamped to it)", lo=0.0, hi=1e6)
    sample_rate: float = _f(20.0, "Hz", "flight-software rate: attitude loop and steering; the servos' speed-loop "
                            "rate must be a whole multiple of it", lo=0.0, hi=1e5, lo_open=True)


@dataclass(frozen=True)
class SteeringSection(Section):
    """The singularity-robust inverse and the gimbal-rate limit."""

    SECTION = "steering"
    law: str = _f("sr-inverse", "-", "'sr-inverse': δ̇ = Aᵀ(A·Aᵀ + λ·1)⁻¹·ḣ_cmd, λ = λ_0·h̄²·exp(−μ·m²)",
                  "choice", choices=("sr-inverse",))
    lambda0: float = _f(0.01, "-", "λ_0, the weight at a singularity (0: the Moore-Penrose inverse)", lo=0.0, hi=1e3)
    mu: float = _f(10.0, "-", "μ, how fast the weight fades as the singularity measure m = √det(A·Aᵀ)/h̄³ grows",
                   lo=0.0, hi=1e6)
    gimbal_rate_limit_deg_s: float = _f(5.0, "deg/s", "largest gimbal-rate command; a larger vector is scaled "
                                        "as a whole", lo=0.0, hi=1e4, lo_open=True)
    singular_measure_min: float = _f(0.1, "-", "a steered manoeuvre must start with m above this; the run "
                                     "reports the time spent below it", lo=0.0, hi=100.0)


#: The manoeuvre keys that belong to one kind only (a key set for another kind is an error).
MANOEUVRE_KEYS = {"slew": ("axis", "angle_deg", "time", "start"), "hold": ("attitude",),
                  "scan": ("rate", "ramp_time"), "gimbal_table": ("table",)}


@dataclass(frozen=True)
class ManoeuvreSection(Section):
    """What the spacecraft does; the keys of other kinds must stay unset."""

    SECTION = "manoeuvre"
    kind: str = _f("hold", "-", "'slew': rest-to-rest about a body axis; 'hold': an attitude under the "
                   "disturbance; 'scan': a constant body rate; 'gimbal_table': the gimbal-rate commands of a "
                   "table, no attitude loop", "choice", choices=("slew", "hold", "scan", "gimbal_table"))
    duration: float = _f(60.0, "s", "simulated time", lo=0.0, hi=1e6, lo_open=True)
    save_rate: float = _f(100.0, "Hz", "rows per second of timeseries.csv; the speed-loop rate must be a whole "
                          "multiple of it", lo=0.0, hi=1e6, lo_open=True)
    axis: tuple | None = _f(None, "-", "slew: the axis in {b} at the start (normalised; unset: +z)", "vector",
                            lo=-1e6, hi=1e6, length=3, optional=True)
    angle_deg: float | None = _f(None, "deg", "slew: the angle (unset: 30)", lo=-360.0, hi=360.0, optional=True)
    time: float | None = _f(None, "s", "slew: its duration, a cycloidal profile θ = Θ·(τ − sin(2πτ)/2π), "
                            "τ = (t − start)/time (unset: 60)", lo=0.0, hi=1e6, lo_open=True, optional=True)
    start: float | None = _f(None, "s", "slew: when it begins (unset: 0)", lo=0.0, hi=1e6, optional=True)
    attitude: tuple | None = _f(None, "-", "hold: the quaternion to hold (unset: the initial attitude)", "vector",
                                lo=-2.0, hi=2.0, length=4, optional=True)
    rate: tuple | None = _f(None, "rad/s", "scan: the body rate in {b} (unset: 0)", "vector", lo=-1.0, hi=1.0,
                            length=3, optional=True)
    ramp_time: float | None = _f(None, "s", "scan: the reference reaches the rate over this time, on the "
                                 "cycloidal profile's rate (unset: 10)", lo=0.0, hi=1e6, lo_open=True, optional=True)
    table: str | None = _f(None, "-", "gimbal_table: CSV 't,gimbal_rate_cmd_1,…,gimbal_rate_cmd_n' (s, rad/s), "
                           "relative to this file; linear between rows, the last row held", "string", optional=True)


@dataclass(frozen=True)
class DisturbanceSection(Section):
    """External torque on the body, in {b}: τ_ext = constant + amplitude·sin(2π·f·t + φ)."""

    SECTION = "disturbance"
    constant: tuple = _f((0.0, 0.0, 0.0), "N·m", "constant part", "vector", lo=-1e6, hi=1e6, length=3)
    periodic_amplitude: tuple = _f((0.0, 0.0, 0.0), "N·m", "amplitude of the periodic part", "vector",
                                   lo=-1e6, hi=1e6, length=3)
    periodic_frequency: float = _f(0.0, "Hz", "frequency f of the periodic part", lo=0.0, hi=1e4)
    periodic_phase_deg: float = _f(0.0, "deg", "phase φ of the periodic part", lo=-360.0, hi=360.0)


@dataclass(frozen=True)
class PointingSection(Section):
    """Windows and thresholds of the pointing metrics (ECSS-E-ST-60-10C; docs/array.md)."""

    SECTION = "pointing"
    start: float | None = _f(None, "s", "first time in the pointing metrics (unset: the end of a slew or a scan's "
                             "ramp, else 0)", lo=0.0, hi=1e6, optional=True)
    rpe_window: float = _f(1.0, "s", "window Δt of the relative performance error", lo=0.0, hi=1e6, lo_open=True)
    stability_window: float = _f(1.0, "s", "window of the body-rate stability (jitter)", lo=0.0, hi=1e6,
                                 lo_open=True)
    drift_separation: float = _f(10.0, "s", "separation of the two windows of the performance drift error",
                                 lo=0.0, hi=1e6, lo_open=True)
    confidence: float = _f(99.73, "%", "temporal confidence level of the statistics (99.73 %: 3σ of a normal "
                           "error)", lo=50.0, hi=100.0)
    settle_attitude_deg: float = _f(0.01, "deg", "slew settled: attitude error below this for good", lo=0.0,
                                    lo_open=True, hi=180.0)
    settle_rate_deg_s: float = _f(0.001, "deg/s", "slew settled: body-rate error below this for good", lo=0.0,
                                  lo_open=True, hi=1e3)
    boresight: tuple = _f((0.0, 0.0, 1.0), "-", "the instrument's line of sight in {b}, for the line-of-sight "
                          "error (normalised on reading; non-zero)", "vector", lo=-1e6, hi=1e6, length=3)

    def __post_init__(self):
        super().__post_init__()
        b = self.boresight
        length = math.sqrt(sum(x * x for x in b))
        if not length > 1e-9:
            raise ParameterError(f"key 'pointing.boresight' = {list(b)}: a zero vector (length {length:.3g}); "
                                 "allowed: any [x, y, z] in {b} of length > 1e-9")
        # A vector already of unit length is kept as given, so that a written file reads back to an equal set.
        if abs(length - 1.0) > 1e-12:
            object.__setattr__(self, "boresight", tuple(x / length for x in b))


ARRAY_SECTIONS: dict[str, type] = {
    "array": ArraySection, "spacecraft": SpacecraftSection, "attitude_control": AttitudeControlSection,
    "steering": SteeringSection, "manoeuvre": ManoeuvreSection, "disturbance": DisturbanceSection,
    "pointing": PointingSection,
}
#: Keys of ``[array]`` that are not fields of :class:`ArraySection`: the unit tables and the servo overrides.
ARRAY_EXTRA = ("unit", "set")
UNIT_KEYS = ("unit", "set", "misalign_s_deg", "misalign_t_deg")
