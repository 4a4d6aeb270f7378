"""The array file: CMG units on a spacecraft, its attitude control, steering, manoeuvre and disturbance.

An array file is TOML with an ``[array]`` section (what tells ``sgcmg run`` it
is not a single servo's file)::

    [array]             geometry (custom | pyramid | roof), axes, initial gimbal angles,
                        the servo of every unit (a preset or a parameter file), servo_mode,
                        set = {servo overrides for every unit}
    [[array.unit]]      unit = i, set = {servo overrides of unit i}, misalignment of unit i
    [spacecraft]        inertia (bus without the units), initial rate and attitude
    [attitude_control]  quaternion feedback, PID or PD: bandwidth, damping, integral pole, flight-software rate
    [steering]          the singularity-robust inverse: λ_0, μ, gimbal-rate limit
    [manoeuvre]         slew | hold | scan | gimbal_table, duration, save rate
    [disturbance]       constant and periodic external torque
    [pointing]          windows and thresholds of the pointing metrics

Vectors are in the body frame {b}, SI units; degrees only in keys that say so.
Every key is checked on reading, and every error names the file, the key, the
value and what is allowed.  Frames, equations and the file format are in
``docs/array.md``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .core import Params
from .io import load_file, read_toml, toml_value
from .io import to_toml as servo_to_toml
from .overrides import dotted_keys, suggest, with_overrides
from .presets import PRESETS, preset
from .schema import FieldInfo, ParameterError, Section

__all__ = [
    "ArrayParams", "ArraySection", "UnitSection", "SpacecraftSection", "AttitudeControlSection", "SteeringSection",
    "ManoeuvreSection", "DisturbanceSection", "PointingSection", "ARRAY_SECTIONS", "Geometry",
    "is_array_file", "load_array", "array_from_document", "with_array_overrides", "array_to_toml",
    "array_dotted_keys", "servo_file_text", "array_table", "MANOEUVRE_KEYS", "PYRAMID_SKEW_DEG", "AXIS_TOLERANCE",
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
_ARRAY_EXTRA = ("unit", "set")
_UNIT_KEYS = ("unit", "set", "misalign_s_deg", "misalign_t_deg")


@dataclass(frozen=True)
class Geometry:
    """The units' axes in {b}, float[n, 3] each: the ones the dynamics use (with misalignment) and the nominal
    ones the flight software uses."""

    gimbal: np.ndarray
    spin: np.ndarray
    transverse: np.ndarray
    gimbal_nominal: np.ndarray
    spin_nominal: np.ndarray
    transverse_nominal: np.ndarray


@dataclass(frozen=True, eq=False)
class ArrayParams:
    """A complete, validated array file: sections, unit tables and every unit's resolved servo set.

    ``servos[i]`` is unit i+1's gimbal-servo parameter set (the ``[array] servo``
    with ``[array] set`` and the unit's ``set`` applied); ``nominal_servo`` the
    set without the unit's own overrides, which the flight software assumes.  ``document`` is the
    file as read (paths resolved), from which overrides rebuild a new set.
    """

    array: ArraySection
    spacecraft: SpacecraftSection
    attitude_control: AttitudeControlSection
    steering: SteeringSection
    manoeuvre: ManoeuvreSection
    disturbance: DisturbanceSection
    pointing: PointingSection
    units: tuple
    servos: tuple
    nominal_servo: Params
    document: dict = field(repr=False)
    source: str = ""

    def __eq__(self, other) -> bool:
        if not isinstance(other, ArrayParams):
            return NotImplemented
        names = [f.name for f in dataclasses.fields(self) if f.name not in ("document", "source")]
        return all(getattr(self, n) == getattr(other, n) for n in names)

    __hash__ = None

    @property
    def n_units(self) -> int:
        """The number of units (one servo set each)."""
        return len(self.servos)

    @property
    def ideal(self) -> bool:
        """True when the gimbals follow their commands exactly (no servo modelled)."""
        return self.array.servo_mode == "ideal"

    @property
    def steered(self) -> bool:
        """True when the attitude loop and the steering law command the gimbals (not a gimbal table)."""
        return self.manoeuvre.kind != "gimbal_table"

    def initial_gimbal(self) -> np.ndarray:
        """Gimbal angles at t = 0, rad, float[n]."""
        deg = self.array.initial_gimbal_deg or (0.0,) * self.n_units
        return np.radians(np.asarray(deg, float))

    def geometry(self) -> Geometry:
        """The units' axes (see :class:`Geometry`)."""
        g, s = _nominal_axes(self.array)
        t = np.cross(g, s)
        ga, sa, ta = g.copy(), s.copy(), t.copy()
        for u in self.units:
            i = int(u.unit) - 1
            rot = _rotation(t[i], math.radians(u.misalign_t_deg)) @ _rotation(s[i], math.radians(u.misalign_s_deg))
            ga[i], sa[i], ta[i] = rot @ g[i], rot @ s[i], rot @ t[i]
        return Geometry(ga, sa, ta, g, s, t)

    def inertia(self) -> np.ndarray:
        """The bus inertia J, kg·m², float[3, 3]."""
        return np.asarray(self.spacecraft.inertia, float)


def _rotation(axis, angle: float) -> np.ndarray:
    """Rotation matrix by ``angle`` (rad) about the unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * kx @ kx


def _named_axes(geometry: str, skew_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Gimbal and spin axes (n, 3) of the named geometries."""
    b = math.radians(skew_deg)
    sb, cb = math.sin(b), math.cos(b)
    if geometry == "pyramid":
        g = np.array([[sb, 0.0, cb], [0.0, sb, cb], [-sb, 0.0, cb], [0.0, -sb, cb]])
        s = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    else:  # roof: two pairs of parallel gimbal axes in the xz-plane, each pair's spin axes opposed at δ = 0
        g = np.array([[sb, 0.0, cb], [sb, 0.0, cb], [-sb, 0.0, cb], [-sb, 0.0, cb]])
        s = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    return g, s


def _nominal_axes(a: ArraySection) -> tuple[np.ndarray, np.ndarray]:
    """Unit gimbal and spin axes as read: normalised, the spin axis made exactly perpendicular."""
    if a.geometry != "custom":
        return _named_axes(a.geometry, a.skew_deg)
    g = np.asarray(a.gimbal_axes, float)
    s = np.asarray(a.spin_axes, float)
    g = g / np.linalg.norm(g, axis=1)[:, None]
    s = s / np.linalg.norm(s, axis=1)[:, None]
    s = s - np.sum(s * g, axis=1)[:, None] * g
    return g, s / np.linalg.norm(s, axis=1)[:, None]


# --- reading ---------------------------------------------------------------------------

def is_array_file(path) -> bool:
    """True when ``path`` is a readable TOML file with an ``[array]`` section (False on any read error,
    which the single-servo reader then reports)."""
    try:
        doc = tomllib.loads(Path(path).read_bytes().decode("utf-8-sig"))
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(doc.get("array"), dict)


def load_array(path) -> ArrayParams:
    """Read and validate an array file; a :class:`ParameterError` names the file, the key, the value and what
    is allowed."""
    path = Path(path)
    doc = read_toml(path, "array file")
    return array_from_document(_resolve_paths(doc, path.parent), str(path))


def _resolve_paths(doc: dict, base: Path) -> dict:
    """The document with its file references (the servo file, the gimbal table) made absolute."""
    doc = copy.deepcopy(doc)
    a = doc.get("array")
    if (isinstance(a, dict) and isinstance(a.get("servo"), str) and a["servo"] not in PRESETS
            and (a["servo"].endswith(".toml") or "/" in a["servo"])):
        if "\0" in a["servo"]:
            raise ParameterError(f"key 'array.servo' = {a['servo']!r}: a path cannot contain a NUL character")
        a["servo"] = str((base / a["servo"]).resolve())
    m = doc.get("manoeuvre")
    if isinstance(m, dict) and isinstance(m.get("table"), str) and m["table"]:
        if "\0" in m["table"]:
            raise ParameterError(f"key 'manoeuvre.table' = {m['table']!r}: a path cannot contain a NUL character")
        m["table"] = str((base / m["table"]).resolve())
    return doc


def array_from_document(doc: Mapping[str, Any], where: str = "<array>") -> ArrayParams:
    """Validate a parsed array file (paths already absolute) into :class:`ArrayParams`."""
    try:
        return _build(copy.deepcopy(dict(doc)), where)
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def _section_values(doc: dict, name: str) -> dict:
    cls = ARRAY_SECTIONS[name]
    table = doc.get(name, {})
    if not isinstance(table, dict):
        raise ParameterError(f"'{name}' must be a table [{name}], got {table!r}")
    names = [f.name for f in dataclasses.fields(cls)]
    extra = _ARRAY_EXTRA if name == "array" else ()
    for key in table:
        if key not in names and key not in extra:
            options = names + list(extra)
            raise ParameterError(f"unknown key '{name}.{key}'{suggest(key, options)}; keys of [{name}]: "
                                 f"{', '.join(options)}")
    return {k: v for k, v in table.items() if k in names}


def _build(doc: dict, where: str) -> ArrayParams:
    for name in doc:
        if name not in ARRAY_SECTIONS:
            raise ParameterError(f"unknown section '{name}'{suggest(name, ARRAY_SECTIONS)}; sections of an "
                                 f"array file: {', '.join(ARRAY_SECTIONS)}")
    sections = {name: cls(**_section_values(doc, name)) for name, cls in ARRAY_SECTIONS.items()}
    a: ArraySection = sections["array"]
    n = _check_axes(a)
    units = _unit_tables(doc.get("array", {}).get("unit", []), n)
    servo_set = doc.get("array", {}).get("set", {})
    if not isinstance(servo_set, dict):
        raise ParameterError(f"key 'array.set' = {servo_set!r}: expected a table of servo keys, "
                             "e.g. set = { \"bearing.coulomb_torque\" = 0.35 }")
    base = _servo_base(a.servo)
    shared = _with_servo_set(base, servo_set, "array.set")
    unit_sets = {int(u.unit): s for u, s in units}
    servos = tuple(_with_servo_set(shared, unit_sets.get(i + 1, {}), f"array.unit[{i + 1}].set")
                   for i in range(n))
    _check_manoeuvre_keys(doc.get("manoeuvre", {}), sections["manoeuvre"])
    ap = ArrayParams(**sections, units=tuple(u for u, _ in units), servos=servos, nominal_servo=shared, document=doc,
                     source=where)
    _check_consistency(ap)
    return ap


def _servo_base(name: str) -> Params:
    if name in PRESETS:
        return preset(name)
    if not (name.endswith(".toml") or "/" in name):
        raise ParameterError(f"key 'array.servo' = {name!r}: unknown preset{suggest(name, PRESETS)}; allowed: "
                             f"{', '.join(PRESETS)} or a parameter file (.toml)")
    try:
        return load_file(name)
    except ParameterError as exc:
        raise ParameterError(f"key 'array.servo': {exc}") from None


def _with_servo_set(p: Params, overrides, key: str) -> Params:
    if not overrides:
        return p
    try:
        return with_overrides(p, overrides, origin=f"array file {key}")
    except ParameterError as exc:
        raise ParameterError(f"key '{key}': {exc}") from None


def _check_axes(a: ArraySection) -> int:
    """The number of units; checks the axes (unit length, perpendicular) and the initial angles."""
    if a.geometry != "custom":
        for name in ("gimbal_axes", "spin_axes"):
            if getattr(a, name) is not None:
                raise ParameterError(f"key 'array.{name}' is given with geometry = '{a.geometry}', which defines "
                                     f"its own axes; allowed: geometry = 'custom' with both axes, or no {name}")
        n = 4
    else:
        for name in ("gimbal_axes", "spin_axes"):
            if getattr(a, name) is None:
                raise ParameterError(f"key 'array.{name}' is missing: geometry 'custom' needs gimbal_axes and "
                                     "spin_axes, one [x, y, z] per unit")
        n = len(a.gimbal_axes)
        if len(a.spin_axes) != n:
            raise ParameterError(f"key 'array.spin_axes': {len(a.spin_axes)} axes for {n} gimbal axes; "
                                 "allowed: one spin axis per unit")
        for name in ("gimbal_axes", "spin_axes"):
            for i, v in enumerate(getattr(a, name)):
                length = math.sqrt(sum(x * x for x in v))
                if abs(length - 1.0) > AXIS_TOLERANCE:
                    raise ParameterError(f"key 'array.{name}' unit {i + 1} = {list(v)}: length {length:.6g}; "
                                         f"allowed: a unit vector (length within {AXIS_TOLERANCE:g} of 1, "
                                         "normalised on reading)")
        for i, (g, s) in enumerate(zip(a.gimbal_axes, a.spin_axes)):
            c = sum(x * y for x, y in zip(g, s)) / math.sqrt(sum(x * x for x in g) * sum(y * y for y in s))
            if abs(c) > AXIS_TOLERANCE:
                raise ParameterError(f"key 'array.spin_axes' unit {i + 1} = {list(s)}: not perpendicular to its "
                                     f"gimbal axis {list(g)} (cos = {c:.4g}); allowed: |cos| <= {AXIS_TOLERANCE:g}")
        gs = np.asarray(a.gimbal_axes, float)
        gs = gs / np.linalg.norm(gs, axis=1)[:, None]
        if n >= 2 and np.linalg.matrix_rank(gs, tol=1e-6) < 2:
            raise ParameterError("key 'array.gimbal_axes': every gimbal axis is parallel, so no unit can give "
                                 "torque about that axis (a degenerate array); allowed: at least two directions")
    if a.initial_gimbal_deg is not None and len(a.initial_gimbal_deg) != n:
        raise ParameterError(f"key 'array.initial_gimbal_deg' = {list(a.initial_gimbal_deg)}: "
                             f"{len(a.initial_gimbal_deg)} angles for {n} units; allowed: one per unit")
    return n


def _unit_tables(tables, n: int) -> list[tuple[UnitSection, dict]]:
    if isinstance(tables, dict):
        tables = [tables]
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ParameterError("key 'array.unit' must be tables [[array.unit]], each with unit = i")
    out, seen = [], set()
    for pos, t in enumerate(tables):
        for key in t:
            if key not in _UNIT_KEYS:
                raise ParameterError(f"unknown key 'array.unit.{key}'{suggest(key, _UNIT_KEYS)}; keys of "
                                     f"[[array.unit]]: {', '.join(_UNIT_KEYS)}")
        if "unit" not in t:
            raise ParameterError(f"[[array.unit]] table {pos + 1} has no 'unit': say which unit (1 … {n}) it sets")
        u = UnitSection(**{k: v for k, v in t.items() if k != "set"})
        if u.unit != int(u.unit) or not 1 <= u.unit <= n:
            raise ParameterError(f"key 'array.unit.unit' = {t['unit']!r}: allowed a whole number 1 … {n}")
        if int(u.unit) in seen:
            raise ParameterError(f"key 'array.unit.unit' = {int(u.unit)}: two [[array.unit]] tables for one unit; "
                                 "allowed: one table per unit")
        seen.add(int(u.unit))
        s = t.get("set", {})
        if not isinstance(s, dict):
            raise ParameterError(f"key 'array.unit[{int(u.unit)}].set' = {s!r}: expected a table of servo keys")
        out.append((u, s))
    return sorted(out, key=lambda x: x[0].unit)


def _check_manoeuvre_keys(table: dict, m: ManoeuvreSection) -> None:
    for kind, keys in MANOEUVRE_KEYS.items():
        for key in keys:
            if key in table and kind != m.kind:
                raise ParameterError(f"key 'manoeuvre.{key}' belongs to kind '{kind}', not to kind = "
                                     f"'{m.kind}'; allowed for '{m.kind}': "
                                     f"{', '.join(MANOEUVRE_KEYS[m.kind]) or 'none'}")
    if m.kind == "gimbal_table" and not m.table:
        raise ParameterError("key 'manoeuvre.table' is missing: kind 'gimbal_table' needs a CSV file "
                             "'t,gimbal_rate_cmd_1,…,gimbal_rate_cmd_n'")
    if m.kind == "slew" and m.axis is not None and math.sqrt(sum(x * x for x in m.axis)) < 1e-9:
        raise ParameterError(f"key 'manoeuvre.axis' = {list(m.axis)}: a zero vector; allowed: any non-zero axis")


def _unit_quaternion(key: str, q) -> None:
    length = math.sqrt(sum(x * x for x in q))
    if abs(length - 1.0) > AXIS_TOLERANCE:
        raise ParameterError(f"key '{key}' = {list(q)}: length {length:.6g}; allowed: a unit quaternion (length "
                             f"within {AXIS_TOLERANCE:g} of 1, normalised on reading)")


def _check_consistency(ap: ArrayParams) -> None:
    """Checks across keys and sections; each names the key to change."""
    j = ap.inertia()
    scale = float(np.max(np.abs(j)))
    if scale == 0.0 or not np.allclose(j, j.T, rtol=0.0, atol=1e-9 * scale):
        raise ParameterError(f"key 'spacecraft.inertia' = {j.tolist()}: not symmetric; allowed: a symmetric "
                             "positive-definite matrix, kg·m²")
    eig = np.linalg.eigvalsh(j)
    if eig[0] <= 1e-12 * scale:
        raise ParameterError(f"key 'spacecraft.inertia' = {j.tolist()}: not positive definite (principal moments "
                             f"{', '.join(f'{e:.6g}' for e in eig)} kg·m²); allowed: all principal moments > 0")
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9):
        raise ParameterError(f"key 'spacecraft.inertia' = {j.tolist()}: principal moments {eig.round(6).tolist()} "
                             "break the triangle inequality J1 + J2 >= J3, which every rigid body keeps")
    _unit_quaternion("spacecraft.initial_attitude", ap.spacecraft.initial_attitude)
    m = ap.manoeuvre
    if m.attitude is not None:
        _unit_quaternion("manoeuvre.attitude", m.attitude)
    rates = {(p.control.current_loop_rate, p.control.speed_loop_rate) for p in ap.servos}
    if len(rates) != 1:
        raise ParameterError("key 'control.speed_loop_rate': the units' servos run at different rates "
                             f"{sorted(rates)} (current loop, speed loop, Hz); allowed: one pair for every unit "
                             "(the body moves once per speed-loop sample)")
    for i, p in enumerate(ap.servos):
        key = f"array.unit[{i + 1}].set" if any(int(u.unit) == i + 1 for u in ap.units) else "array.servo"
        if p.setup.mode != "speed" or p.setup.locked_gimbal:
            raise ParameterError(f"key '{key}': unit {i + 1}'s servo has setup.mode = '{p.setup.mode}', "
                                 f"locked_gimbal = {str(p.setup.locked_gimbal).lower()}; allowed in an array: "
                                 "mode 'speed' with a free gimbal")
    f_speed = ap.servos[0].control.speed_loop_rate
    for key, f in (("attitude_control.sample_rate", ap.attitude_control.sample_rate),
                   ("manoeuvre.save_rate", m.save_rate)):
        ratio = f_speed / f
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError(f"key '{key}' = {f:g}: the servos' speed-loop rate ({f_speed:g} Hz) must be a "
                                 f"whole multiple of it; allowed: {f_speed:g} Hz divided by a whole number")
    if m.duration * ap.attitude_control.sample_rate < 2.0 or m.duration * m.save_rate < 4.0:
        raise ParameterError(f"key 'manoeuvre.duration' = {m.duration:g}: shorter than two flight-software "
                             "samples or four saved rows; allowed: a longer duration")
    if ap.steered and ap.n_units < 3:
        raise ParameterError(f"key 'array.gimbal_axes': {ap.n_units} unit(s) cannot steer three axes; allowed: "
                             "at least 3 units, or manoeuvre kind 'gimbal_table' (no attitude loop)")


# --- overrides ---------------------------------------------------------------------------

_UNIT_KEY = re.compile(r"^unit(\d+)\.(.+)$")


def array_dotted_keys(ap: ArrayParams | None = None) -> list[str]:
    """The dotted keys an array file takes in overrides (``--set``, sweeps): ``section.key`` of every
    section, ``servo.<servo key>`` (every unit) and ``unit<i>.<servo key>`` / ``unit<i>.misalign_s_deg``,
    ``unit<i>.misalign_t_deg`` for each unit i of ``ap`` (units 1-4 when not given)."""
    keys = [f"{s}.{f.name}" for s, cls in ARRAY_SECTIONS.items() for f in dataclasses.fields(cls)]
    servo = dotted_keys()
    keys += [f"servo.{k}" for k in servo]
    n = ap.n_units if ap is not None else 4
    for i in range(1, n + 1):
        keys += [f"unit{i}.{k}" for k in servo] + [f"unit{i}.misalign_s_deg", f"unit{i}.misalign_t_deg"]
    return keys


def with_array_overrides(ap: ArrayParams, overrides: Mapping[str, Any]) -> ArrayParams:
    """A new array set: ``ap`` with dotted-key ``overrides`` (see :func:`array_dotted_keys`) applied and
    validated again."""
    doc = copy.deepcopy(ap.document)
    for key, value in overrides.items():
        section, sep, rest = key.partition(".")
        if not sep or not rest:
            raise ParameterError(f"override '{key}': expected a dotted key such as 'manoeuvre.angle_deg'")
        um = _UNIT_KEY.match(key)
        if section == "servo":
            doc.setdefault("array", {}).setdefault("set", {})[rest] = value
        elif um:
            i = int(um.group(1))
            if not 1 <= i <= ap.n_units:
                raise ParameterError(f"override '{key}': unit {i} does not exist; the array has units 1 … {ap.n_units}")
            tables = doc.setdefault("array", {}).setdefault("unit", [])
            if isinstance(tables, dict):
                tables = doc["array"]["unit"] = [tables]
            table = next((t for t in tables if t.get("unit") == i), None)
            if table is None:
                table = {"unit": i}
                tables.append(table)
            name = um.group(2)
            if name in ("misalign_s_deg", "misalign_t_deg"):
                table[name] = value
            else:
                table.setdefault("set", {})[name] = value
        elif section in ARRAY_SECTIONS:
            names = [f.name for f in dataclasses.fields(ARRAY_SECTIONS[section])]
            if rest not in names:
                raise ParameterError(f"unknown key '{key}'{suggest(key, array_dotted_keys(ap))}")
            doc.setdefault(section, {})[rest] = value
        else:
            raise ParameterError(f"unknown key '{key}'{suggest(key, array_dotted_keys(ap))}; array keys are "
                                 f"{', '.join(ARRAY_SECTIONS)}.<key>, servo.<servo key> and unit<i>.<servo key>")
    return array_from_document(doc, ap.source)


# --- writing -----------------------------------------------------------------------------

def array_to_toml(ap: ArrayParams, servo_ref: str | None = None, table_ref: str | None = None) -> str:
    """A complete array file of ``ap`` that loads back to an equal set.

    ``servo_ref`` and ``table_ref`` replace the ``[array] servo`` and ``[manoeuvre] table`` references (the
    caller writes those files itself, e.g. ``servo.toml`` beside the result); by default the preset name
    or the absolute paths stay.
    """
    lines = [f"# sgcmg array file, resolved from {ap.source or 'defaults'}",
             "# Every key in SI units (degrees only where a key says so); loads back to the same set."]
    doc = ap.document
    for name, cls in ARRAY_SECTIONS.items():
        sec = getattr(ap, name)
        lines.append(f"\n[{name}]")
        for f in dataclasses.fields(cls):
            value = getattr(sec, f.name)
            info = f.metadata["info"]
            if name == "array" and f.name == "servo" and servo_ref is not None:
                value = servo_ref
            if name == "manoeuvre" and f.name == "table" and table_ref is not None and value is not None:
                value = table_ref
            if value is None:
                lines.append(f"# {f.name} =   # {info.unit}; unset: {info.doc}")
                continue
            lines.append(f"{f.name} = {toml_value(value)}  # {info.unit}")
        if name == "array":
            shared = doc.get("array", {}).get("set", {})
            if shared:
                lines.append("set = { " + ", ".join(f"{toml_value(k)} = {toml_value(v)}" for k, v in shared.items())
                             + " }")
    for u in ap.units:
        i = int(u.unit)
        table = next(t for t in _unit_docs(doc) if t.get("unit") == i)
        lines.append("\n[[array.unit]]")
        lines.append(f"unit = {i}")
        lines.append(f"misalign_s_deg = {toml_value(u.misalign_s_deg)}")
        lines.append(f"misalign_t_deg = {toml_value(u.misalign_t_deg)}")
        if table.get("set"):
            lines.append("set = { " + ", ".join(f"{toml_value(k)} = {toml_value(v)}" for k, v in table["set"].items())
                         + " }")
    return "\n".join(lines) + "\n"


def _unit_docs(doc: dict) -> list[dict]:
    tables = doc.get("array", {}).get("unit", [])
    return [tables] if isinstance(tables, dict) else list(tables)


def servo_file_text(ap: ArrayParams) -> str | None:
    """The servo set every unit starts from, as a parameter file, when ``[array] servo`` is a file (None for a
    preset, which needs no file)."""
    if ap.array.servo in PRESETS:
        return None
    return servo_to_toml(_servo_base(ap.array.servo))


def array_table(ap: ArrayParams) -> list[dict[str, str]]:
    """Rows (key, value, unit, meaning) of every key of the array file, as resolved (``sgcmg params``)."""
    rows = []
    for name, cls in ARRAY_SECTIONS.items():
        sec = getattr(ap, name)
        for f in dataclasses.fields(cls):
            info = f.metadata["info"]
            value = getattr(sec, f.name)
            rows.append({"key": f"{name}.{f.name}", "value": "(unset)" if value is None else toml_value(value),
                         "unit": info.unit, "meaning": info.doc})
    for u in ap.units:
        i = int(u.unit)
        sets = next((t.get("set", {}) for t in _unit_docs(ap.document) if t.get("unit") == i), {})
        for k in ("misalign_s_deg", "misalign_t_deg"):
            rows.append({"key": f"unit{i}.{k}", "value": toml_value(getattr(u, k)), "unit": "deg",
                         "meaning": "mounting error of the unit's frame"})
        for k, v in sets.items():
            rows.append({"key": f"unit{i}.{k}", "value": toml_value(v), "unit": "", "meaning": "servo override"})
    return rows
