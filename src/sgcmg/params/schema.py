"""Parameter schema: one frozen dataclass per file section, SI units inside.

Every field carries its unit, the seed's symbol (where the seed has one), the
provenance of its default value and the range it may take.  The range check
lives in the metadata, so the parameter table, the TOML writer and the
validation are all generated from this one description.

Provenance tags follow ``docs/parameters.md``: *seed* (stated in
the seed document), *S*/*R* (a source), *E* (engineering estimate with the
reasoning given in that file's section).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "ParameterError",
    "FieldInfo",
    "Section",
    "checked_value",
    "DriveParams",
    "HarmonicDriveParams",
    "COMPLIANCE_LAW_KEYS",
    "MotorParams",
    "GimbalParams",
    "BearingParams",
    "ControlParams",
    "SensorParams",
    "FilterParams",
    "CompensationParams",
    "SetupParams",
    "SolverParams",
    "ScenarioParams",
    "MetricsParams",
    "SECTIONS",
    "OUTER_BANDWIDTH_FRACTION",
    "field_info",
]


class ParameterError(ValueError):
    """A parameter value or file that cannot be used; the message names the key."""


@dataclass(frozen=True, slots=True)
class FieldInfo:
    """What a parameter means: unit, seed symbol, provenance and allowed values."""

    unit: str
    symbol: str
    source: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None
    optional: bool = False

    def allowed(self) -> str:
        """Human-readable description of the allowed values."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"<= {self.hi:g}")
        what = f"a list of {self.length} numbers" if self.length else "a number"
        return what + (" " + " and ".join(parts) if parts else "")


def _p(default, unit, symbol, source, doc, *, lo=None, hi=None, lo_open=False,
       choices=None, length=None, optional=False):
    info = FieldInfo(unit, symbol, source, doc, lo, hi, lo_open,
                     tuple(choices) if choices else None, length, optional)
    return field(default=default, metadata={"info": info})


def field_info(cls_or_obj, name: str) -> FieldInfo:
    """The :class:`FieldInfo` of field ``name`` of a section dataclass."""
    for f in dataclasses.fields(cls_or_obj):
        if f.name == name:
            return f.metadata["info"]
    raise KeyError(name)


def _check_number(section: str, name: str, value: Any, info: FieldInfo) -> None:
    key = f"{section}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"key '{key}' = {value!r}: expected {info.allowed()} [{info.unit}]")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # a TOML integer beyond the float range
        raise ParameterError(f"key '{key}' = {value!r}: out of range; allowed {info.allowed()} [{info.unit}]") from None
    if not finite:
        raise ParameterError(f"key '{key}' = {value!r}: must be finite; allowed {info.allowed()}")
    too_low = info.lo is not None and (value <= info.lo if info.lo_open else value < info.lo)
    too_high = info.hi is not None and value > info.hi
    if too_low or too_high:
        raise ParameterError(f"key '{key}' = {value!r}: out of range; allowed {info.allowed()} [{info.unit}]")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _kind(f: dataclasses.Field) -> str:
    """What a field holds: the metadata's ``kind`` where given, else read from its info and annotation."""
    kind = f.metadata.get("kind")
    if kind is not None:
        return kind
    info: FieldInfo = f.metadata["info"]
    if info.choices is not None:
        return "choice"
    if info.length is not None:
        return "vector"
    if f.type in ("str", "str | None"):
        return "string"
    if f.type == "bool":
        return "bool"
    return "integer" if f.type.startswith("int") else "number"


def checked_value(key: str, value: Any, info: FieldInfo, kind: str) -> Any:
    """``value`` of the dotted ``key`` checked against ``info`` and returned in its stored form (floats, ints,
    tuples); :class:`ParameterError` naming the key, the value and what is allowed.

    ``kind`` is one of ``number``, ``integer``, ``bool``, ``string``, ``choice``, ``vector`` (``info.length``
    numbers), ``numbers`` (a non-empty list), ``vectors`` (a list of [x, y, z]) and ``matrix`` (3×3).
    """
    section, name = key.split(".", 1)
    if kind == "choice":
        if not isinstance(value, str) or value not in info.choices:
            close = difflib.get_close_matches(value.lower(), info.choices, n=1, cutoff=0.6) \
                if isinstance(value, str) else []
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ParameterError(f"key '{key}' = {value!r}: allowed {info.allowed()}{hint}")
        return value
    if kind == "string":
        if not isinstance(value, str):
            raise ParameterError(f"key '{key}' = {value!r}: expected a string")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"key '{key}' = {value!r}: expected true or false")
        return value
    if kind in ("number", "integer"):
        _check_number(section, name, value, info)
        if kind == "number":
            return float(value)
        if float(value) != int(value):
            raise ParameterError(f"key '{key}' = {value!r}: expected an integer, {info.allowed()}")
        return int(value)
    if kind in ("vector", "numbers"):
        fixed = kind == "vector"
        if (not isinstance(value, (list, tuple)) or (len(value) != info.length if fixed else not value)
                or not all(_is_number(v) for v in value)):
            what = info.allowed() if fixed else "a non-empty list of numbers"
            raise ParameterError(f"key '{key}' = {value!r}: expected {what} [{info.unit}]")
        for v in value:
            _check_number(section, name, v, info)
        return tuple(float(v) for v in value)
    if kind in ("vectors", "matrix"):
        rows_ok = (isinstance(value, (list, tuple)) and value
                   and all(isinstance(r, (list, tuple)) and len(r) == 3 and all(_is_number(v) for v in r)
                           for r in value))
        if not rows_ok or (kind == "matrix" and len(value) != 3):
            what = "a 3×3 matrix [[.., .., ..], [..], [..]]" if kind == "matrix" else "a list of [x, y, z] vectors"
            raise ParameterError(f"key '{key}' = {value!r}: expected {what} [{info.unit}]")
        for r in value:
            for v in r:
                _check_number(section, name, v, info)
        return tuple(tuple(float(v) for v in r) for r in value)
    raise AssertionError(kind)


class Section:
    """Validation shared by every section of a servo set and of an array file: each field checked by
    :func:`checked_value` (types, ranges, choices) from its metadata, and stored in its checked form."""

    SECTION = ""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            info: FieldInfo = f.metadata["info"]
            value = getattr(self, f.name)
            if value is None and info.optional:
                continue
            object.__setattr__(self, f.name, checked_value(f"{self.SECTION}.{f.name}", value, info, _kind(f)))



SEED = "seed"
E_1A = "E: docs/parameters.md §1a (geared PMSM sizing)"
E_1C = "E: docs/parameters.md §1c"
E_1D = "E: docs/parameters.md §1d (preloaded bearing pair)"
E_1E = "E: docs/parameters.md §1e"
E_DH = "E: docs/parameters.md §1c (Dahl law; T_h = K1·H_L/2 for a 1 arcmin loop, σ_h = 10·K1)"
E_3S = "E: docs/parameters.md §1c (three-slope law; K2 = K3 = the seed's K1: a straight line)"


@dataclass(frozen=True, slots=True)
class DriveParams(Section):
    """Which transmission sits between the gimbal motor and the gimbal."""

    SECTION = "drive"
    kind: str = _p("harmonic", "-", "", SEED,
                   "'harmonic': motor -> harmonic drive -> gimbal; 'direct': motor on the gimbal axis",
                   choices=("harmonic", "direct"))


@dataclass(frozen=True, slots=True)
class HarmonicDriveParams(Section):
    """Harmonic drive: ratio, flexspline compliance, mesh friction, wave-generator inertia."""

    SECTION = "harmonic_drive"
    ratio: float = _p(120.0, "-", "N_hdt", SEED, "reduction ratio, theta_nwg = N * theta_nfs", lo=1.0, hi=1e4)
    stiffness: float = _p(6340.0, "N·m/rad", "K1", SEED, "flexspline torsional stiffness, output side", lo=0.0, lo_open=True, hi=1e9)
    hysteresis_coeff: float = _p(76.0, "N·m/rad^alpha", "K_st", E_1C,
                                 "structural damping term K_st·|Δθ|^α·sign(Δθ̇); 76 gives a ~1 arcmin hysteresis loop", lo=0.0, hi=1e8)
    hysteresis_exp: float = _p(0.5, "-", "alpha", E_1C, "exponent of the hysteresis term", lo=0.0, hi=2.0, lo_open=True)
    compliance_model: str = _p("seed", "-", "", SEED,
                               "flexspline compliance law: 'seed' K1·Δθ + K_st·|Δθ|^α·sign(Δθ̇); 'three_slope' the "
                               "catalogue's curve (K1 to torque_1, stiffness_2 to torque_2, stiffness_3 beyond) with "
                               "a hysteresis band hysteresis_loss wide; 'dahl' K1·Δθ + z, dz/dΔθ = "
                               "dahl_stiffness·(1 − z·sign(Δθ̇)/dahl_torque)", choices=("seed", "three_slope", "dahl"))
    stiffness_2: float = _p(6340.0, "N·m/rad", "K2", E_3S,
                            "three_slope: stiffness between torque_1 and torque_2, output side", lo=0.0, lo_open=True,
                            hi=1e9)
    stiffness_3: float = _p(6340.0, "N·m/rad", "K3", E_3S, "three_slope: stiffness beyond torque_2, output side",
                            lo=0.0, lo_open=True, hi=1e9)
    torque_1: float = _p(7.0, "N·m", "T1", E_3S, "three_slope: torque where the stiffness K1 ends", lo=0.0,
                         lo_open=True, hi=1e6)
    torque_2: float = _p(25.0, "N·m", "T2", E_3S, "three_slope: torque where stiffness_2 ends (at least torque_1)",
                         lo=0.0, lo_open=True, hi=1e6)
    hysteresis_loss: float = _p(2.9e-4, "rad", "H_L", E_3S,
                                "three_slope: width in twist of the hysteresis loop at zero torque (2.9e-4 rad = "
                                "1 arcmin)", lo=0.0, hi=0.1)
    dahl_torque: float = _p(0.92, "N·m", "T_h", E_DH, "dahl: saturation of the hysteretic torque z", lo=0.0,
                            lo_open=True, hi=1e6)
    dahl_stiffness: float = _p(6.34e4, "N·m/rad", "σ_h", E_DH, "dahl: initial stiffness of the hysteretic torque "
                                                              "(K1 + σ_h just after a reversal)", lo=0.0,
                               lo_open=True, hi=1e12)
    wave_generator_inertia: float = _p(1e-4, "kg·m²", "J_hw", SEED, "wave-generator inertia (motor side)", lo=0.0, hi=10.0)
    coulomb_torque: float = _p(0.046, "N·m", "T_c", SEED, "mesh Coulomb friction, wave-generator side", lo=0.0, hi=1e3)
    stribeck_torque: float = _p(0.03, "N·m", "T_s", SEED, "mesh friction at zero speed (seed: below T_c)", lo=0.0, hi=1e3)
    stribeck_speed: float = _p(0.1, "rad/s", "θ̇_s", SEED, "Stribeck speed, wave-generator side", lo=0.0, lo_open=True, hi=1e5)
    stribeck_exp: float = _p(1.0, "-", "ε", SEED, "Stribeck exponent", lo=0.0, lo_open=True, hi=10.0)
    viscous_coeff: float = _p(2e-4, "N·m·s/rad", "K_vh", E_1C, "mesh viscous friction, wave-generator side", lo=0.0, hi=1e3)


#: The flexspline keys of each compliance law (``harmonic_drive.compliance_model``), in the order the laws
#: take them (:mod:`sgcmg.models.harmonic_drive`).
COMPLIANCE_LAW_KEYS = {
    "seed": ("harmonic_drive.stiffness", "harmonic_drive.hysteresis_coeff", "harmonic_drive.hysteresis_exp"),
    "three_slope": ("harmonic_drive.stiffness", "harmonic_drive.stiffness_2", "harmonic_drive.stiffness_3",
                    "harmonic_drive.torque_1", "harmonic_drive.torque_2", "harmonic_drive.hysteresis_loss"),
    "dahl": ("harmonic_drive.stiffness", "harmonic_drive.dahl_torque", "harmonic_drive.dahl_stiffness"),
}


@dataclass(frozen=True, slots=True)
class MotorParams(Section):
    """PMSM in the dq frame (i_d = 0 control), friction and torque ripple."""

    SECTION = "motor"
    pole_pairs: int = _p(4, "-", "p_n", E_1A, "pole pairs", lo=1, hi=200)
    resistance: float = _p(1.0, "Ω", "R_s", E_1A, "phase resistance", lo=0.0, lo_open=True, hi=1e4)
    inductance_d: float = _p(2e-3, "H", "L_d", E_1A, "d-axis inductance", lo=0.0, lo_open=True, hi=100.0)
    inductance_q: float = _p(2e-3, "H", "L_q", E_1A, "q-axis inductance", lo=0.0, lo_open=True, hi=100.0)
    flux_linkage: float = _p(0.05, "Wb", "ψ_f", E_1A, "permanent-magnet flux linkage (in the chosen dq convention)", lo=0.0, lo_open=True, hi=1e3)
    rotor_inertia: float = _p(5e-5, "kg·m²", "J_pw", E_1A, "motor rotor inertia", lo=0.0, lo_open=True, hi=1e4)
    coulomb_torque: float = _p(2e-3, "N·m", "T_fp", "S (order): docs/parameters.md §1a [S27]", "motor Coulomb friction (part of T_fp)", lo=0.0, hi=1e4)
    viscous_coeff: float = _p(1e-5, "N·m·s/rad", "T_fp", "S (order): docs/parameters.md §1a [S27]", "motor viscous friction (part of T_fp)", lo=0.0, hi=1e4)
    current_limit: float = _p(6.0, "A", "", E_1A, "peak phase current limit (1.8 N·m peak torque / K_t)", lo=0.0, lo_open=True, hi=1e5)
    dc_bus_voltage: float = _p(28.0, "V", "V_dc", "E/S: docs/parameters.md §1a (28 V satellite bus)", "DC bus; SVPWM linear limit V_dc/√3", lo=0.0, lo_open=True, hi=1e5)
    dq_convention: str = _p("amplitude-invariant", "-", "", "E: docs/parameters.md §V7 flag",
                            "Park transform: 'amplitude-invariant' (T = 1.5·p_n·(ψ_d i_q − ψ_q i_d)) or "
                            "'power-invariant' (T = p_n·(ψ_d i_q − ψ_q i_d), the seed's form)",
                            choices=("amplitude-invariant", "power-invariant"))
    cogging_torque: float = _p(0.0, "N·m", "", "E: off in the seed", "cogging torque amplitude, T = A·sin(n·θ_m)", lo=0.0, hi=1e4)
    cogging_periods: int = _p(24, "-", "", "E", "cogging periods per mechanical revolution n", lo=1, hi=10000)
    ripple_fraction: float = _p(0.0, "-", "", "E: off in the seed", "torque ripple amplitude as a fraction of T_e", lo=0.0, hi=1.0)
    ripple_order: int = _p(6, "-", "", "E: 6th electrical harmonic is typical", "ripple harmonic order per electrical revolution", lo=1, hi=1000)


@dataclass(frozen=True, slots=True)
class GimbalParams(Section):
    """Rotor and gimbal: inertias, rotor spin; the gimbal axis is the third axis."""

    SECTION = "gimbal"
    rotor_inertia: tuple = _p((2.0, 0.5, 0.5), "kg·m²", "I_w", SEED, "rotor principal inertias, spin axis first", lo=0.0, lo_open=True, hi=1e6, length=3)
    gimbal_inertia: tuple = _p((0.5, 0.4, 0.4), "kg·m²", "I_g", SEED, "gimbal principal inertias (spin, transverse, gimbal axis)", lo=0.0, lo_open=True, hi=1e6, length=3)
    rotor_mass: float = _p(120.0, "kg", "m_w", SEED, "rotor mass (recorded; no gravity or imbalance model uses it)", lo=0.0, lo_open=True, hi=1e6)
    rotor_spin_rate: float = _p(200.0 * math.pi, "rad/s", "Ω", SEED, "rotor spin rate relative to the gimbal", lo=0.0, hi=1e5)
    base_coupling: float = _p(1.0, "-", "", "E: the physics (1)", "fraction of the base-coupling torque T_gw (gyroscopic load h·ω_t and the other base-motion terms) the gimbal axis feels; 1 = the physics, 0 = that load path cut (a what-if that attribution runs; the base's momentum is then not the servo's reaction)", lo=0.0, hi=1.0)


@dataclass(frozen=True, slots=True)
class BearingParams(Section):
    """Gimbal support bearings: Coulomb + viscous + Dahl."""

    SECTION = "bearing"
    coulomb_torque: float = _p(0.3, "N·m", "K_c", E_1D, "Coulomb level (also the Dahl saturation level)", lo=0.0, hi=1e5)
    viscous_coeff: float = _p(0.05, "N·m·s/rad", "K_v", E_1D, "viscous coefficient", lo=0.0, hi=1e5)
    dahl_stiffness: float = _p(3000.0, "N·m/rad", "σ", E_1D, "Dahl rest stiffness", lo=0.0, lo_open=True, hi=1e10)
    dahl_exp: float = _p(1.0, "-", "λ", "S: [S19]", "Dahl exponent", lo=0.0, lo_open=True, hi=10.0)
    friction_model: str = _p("sum", "-", "", "seed (literal reading, docs/parameters.md §1d (a))",
                             "'sum': T_fg = T_cou + T_vis + T_dah as the seed writes it (sliding friction 2·K_c); "
                             "'dahl': T_fg = T_dah + T_vis (the Dahl state replaces the Coulomb term)",
                             choices=("sum", "dahl"))


#: Crossover of the outer gimbal-rate loop of the dual feedback over the speed-loop design bandwidth, when
#: ``control.outer_bandwidth`` is unset: an integral loop a decade below the inner one sees the inner loop as
#: nearly unity gain and stays clear of the flexspline mode at f_a.
OUTER_BANDWIDTH_FRACTION = 0.1


@dataclass(frozen=True, slots=True)
class ControlParams(Section):
    """Cascade i_d = 0 vector control: PI current loops, PI speed loop."""

    SECTION = "control"
    current_loop_rate: float = _p(20000.0, "Hz", "", E_1E, "current-loop sample rate (the tick clock)", lo=100.0, hi=1e6)
    speed_loop_rate: float = _p(2000.0, "Hz", "", E_1E, "speed-loop sample rate; current_loop_rate must be a whole multiple", lo=1.0, hi=1e6)
    current_bandwidth: float = _p(1000.0, "Hz", "", E_1E, "current-loop bandwidth (gains by pole-zero cancellation)", lo=0.0, lo_open=True, hi=1e6)
    speed_bandwidth: float = _p(5.0, "Hz", "", E_1E, "speed-loop crossover (rigid-body gains, docs/parameters.md §V8)", lo=0.0, lo_open=True, hi=1e6)
    speed_integral_ratio: float = _p(4.0, "-", "", "E: docs/parameters.md §V8", "ki = kp·ω_c/ratio", lo=0.0, lo_open=True, hi=1e6)
    feedback: str = _p("motor", "-", "", E_1E,
                       "speed feedback from the 'motor' encoder or the 'gimbal' encoder, or 'dual': the speed PI "
                       "on the motor encoder inside and an integral gimbal-rate loop on the gimbal encoder "
                       "outside, ω_m,ref = N·(δ̇_cmd + I_o), I_o += ω_o·T_s·(δ̇_cmd − δ̇_enc) (δ̇_enc the backward "
                       "difference of the gimbal encoder; ω_o = 2π·outer_bandwidth)",
                       choices=("motor", "gimbal", "dual"))
    outer_bandwidth: float | None = _p(None, "Hz", "ω_o/2π", "E: a loop well inside the speed loop",
                                       "crossover of the outer gimbal-rate loop of feedback = 'dual' (its integral "
                                       "gain ω_o, 1/s); unset = OUTER_BANDWIDTH_FRACTION (0.1) × speed_bandwidth",
                                       lo=0.0, lo_open=True, hi=1e5, optional=True)
    current_kp: float | None = _p(None, "V/A", "", "derived", "explicit current PI proportional gain (else L·ω_ci)", lo=0.0, lo_open=True, hi=1e6, optional=True)
    current_ki: float | None = _p(None, "V/(A·s)", "", "derived", "explicit current PI integral gain (else R·ω_ci)", lo=0.0, hi=1e9, optional=True)
    speed_kp: float | None = _p(None, "A·s/rad", "", "derived", "explicit speed PI proportional gain, motor units (else J·ω_c/K_t)", lo=0.0, lo_open=True, hi=1e6, optional=True)
    speed_ki: float | None = _p(None, "A/rad", "", "derived", "explicit speed PI integral gain, motor units (else kp·ω_c/ratio)", lo=0.0, hi=1e9, optional=True)


@dataclass(frozen=True, slots=True)
class SensorParams(Section):
    """Angle encoders and the rate estimate made from them."""

    SECTION = "sensors"
    motor_encoder_bits: int = _p(17, "bit", "", E_1E, "motor encoder resolution, 2^bits counts per revolution; 0 = ideal", lo=0, hi=40)
    gimbal_encoder_bits: int = _p(23, "bit", "", E_1E, "gimbal encoder resolution, 2^bits counts per revolution; 0 = ideal", lo=0, hi=40)
    rate_filter_cutoff: float = _p(100.0, "Hz", "", "E", "first-order low-pass on the backward-difference rate estimate", lo=0.0, lo_open=True, hi=1e6)
    current_noise: float = _p(0.0, "A", "", "E: off (an ideal current sensor)",
                              "1-sigma Gaussian noise on the recorded i_d and i_q (bench records only; the "
                              "current loop does not see it)", lo=0.0, hi=1e3)
    current_offset: float = _p(0.0, "A", "", "E: off",
                               "constant offset on the recorded i_d and i_q that the current loop does not see "
                               "(the logging channel's own; bench records only; see current_loop_offset)",
                               lo=-1e3, hi=1e3)
    current_loop_offset: float = _p(0.0, "A", "", "E: off",
                                    "offset of the q-current sensor the current loop reads: the loop regulates "
                                    "i_q + offset, so the plant's i_q settles offset below i_q*; the recorded "
                                    "i_q is that sensor's reading (plus current_offset)", lo=-1e3, hi=1e3)
    current_loop_gain: float = _p(1.0, "-", "", "E: ideal",
                                  "gain of the q-current sensor the current loop reads, i_q,meas = gain·i_q + "
                                  "current_loop_offset: the plant's i_q settles at (i_q* − offset)/gain; the "
                                  "recorded i_q is that sensor's reading", lo=0.5, hi=2.0)
    current_loop_noise: float = _p(0.0, "A", "", "E: off",
                                   "1-sigma white noise of the q-current sensor the current loop reads, a fresh "
                                   "sample every current-loop tick (the stream seeded by noise_seed, the same for "
                                   "the same tick in every host); the recorded i_q is that sensor's reading",
                                   lo=0.0, hi=1e3)
    torque_noise: float = _p(0.0, "N·m", "", "E: off (an ideal torque sensor)",
                             "1-sigma Gaussian noise on the recorded flexspline_torque (the in-line torque sensor "
                             "of a bench; records only)", lo=0.0, hi=1e5)
    torque_offset: float = _p(0.0, "N·m", "", "E: off", "constant offset on the recorded flexspline_torque (records only)",
                              lo=-1e5, hi=1e5)
    torque_drift: float = _p(0.0, "N·m/s", "", "E: off",
                             "linear drift of the recorded flexspline_torque, drift·(t − t_0) from the record's "
                             "first sample (records only)", lo=-1e5, hi=1e5)
    noise_seed: int = _p(0, "-", "", "E", "seed of the sensor noise, recorded and in the loop (the same seed gives "
                         "the same record)",
                         lo=0, hi=2**31 - 1)


@dataclass(frozen=True, slots=True)
class FilterParams(Section):
    """Filters in the speed loop (a notch on the current reference)."""

    SECTION = "filters"
    notch: bool = _p(False, "-", "", "E", "enable the biquad notch on the speed-loop output i_q*")
    notch_frequency: float = _p(0.0, "Hz", "", "E", "notch centre; 0 = the predicted two-inertia resonance", lo=0.0, hi=1e6)
    notch_depth: float = _p(20.0, "dB", "", "E: docs/parameters.md §1e", "attenuation at the centre", lo=0.0, lo_open=True, hi=80.0)
    notch_width: float = _p(0.5, "-", "", "E: docs/parameters.md §1e", "notch width (2·ζ of the notch poles)", lo=0.0, lo_open=True, hi=4.0)
    notch_schedule: bool = _p(False, "-", "", "E: docs/resonance.md",
                              "schedule the notch centre on the estimated flexspline torque: f_r of the tangent "
                              "stiffness K1 + α·K_st·|Δθ|^(α−1) of the loading curve at that torque (runs the "
                              "disturbance observer of [compensation] for the estimate)")
    schedule_filter: float = _p(2.0, "Hz", "", "E: docs/resonance.md",
                                "low-pass corner of the load-torque estimate that drives the schedule", lo=0.0,
                                lo_open=True, hi=1e4)


E_RES = "E: docs/resonance.md"


@dataclass(frozen=True, slots=True)
class CompensationParams(Section):
    """Resonance compensation beyond the notch: the motor-side disturbance observer."""

    SECTION = "compensation"
    strategy: str = _p("none", "-", "", E_RES,
                       "'none', or 'dob': a disturbance observer on the motor inertia whose estimate (friction, "
                       "cogging, ripple, flexspline reaction) is added to i_q*", choices=("none", "dob"))
    observer_bandwidth: float = _p(0.0, "Hz", "f_q", E_RES,
                                   "observer low-pass corner; 0 = automatic, min(0.15·f_s, 20·f_r) (f_s: speed-loop "
                                   "rate, f_r: predicted resonance)", lo=0.0, hi=1e5)
    observer_inertia: str = _p("motor", "-", "J_n", E_RES,
                               "nominal inertia of the observer: 'motor' = J_pw + J_hw (the flexspline torque is "
                               "estimated and cancelled) or 'total' = J_pw + J_hw + J_gwz/N² (rigid body)",
                               choices=("motor", "total"))
    observer_gain: float = _p(1.0, "-", "β", E_RES, "fraction of the estimate fed back to i_q*", lo=0.0, hi=1.0)
    friction_feedforward: float = _p(0.0, "-", "", "E: model-based friction feedforward (Olsson et al. 1998, §6)",
                                     "fraction of the nominal friction model (motor + mesh Stribeck + bearing/N at "
                                     "the commanded rate) added to i_q*; 0 = off, 1 = the model as calibrated",
                                     lo=0.0, hi=2.0)
    cogging_feedforward: float = _p(0.0, "-", "", "E: anti-cogging table from a calibration run",
                                    "fraction of the nominal cogging torque A·sin(n·θ), θ from the encoder, "
                                    "cancelled through i_q*; 0 = off", lo=0.0, hi=2.0)
    cogging_adaptation: float = _p(0.0, "s", "τ_a", "E: adaptive feedforward cancellation",
                                   "time constant of the on-line estimate of the cogging harmonic (its sine and "
                                   "cosine coefficients, by LMS on the disturbance observer's estimate), starting "
                                   "from cogging_feedforward × the nominal table; 0 = a fixed table", lo=0.0, hi=1e4)
    cogging_lead: float | None = _p(None, "s", "τ", "E: delay from the encoder sample to the torque",
                                    "anti-cogging angle advanced by τ times the encoder rate; unset = automatic "
                                    "T_s/2 + 1/(2π·f_cc) + T/2 (speed-sample hold, current-loop lag, PWM hold), "
                                    "0 = none", lo=0.0, hi=1.0, optional=True)
    twist_feedforward: float = _p(0.0, "-", "", "E: lost-motion compensation of the flexspline",
                                  "fraction of the expected twist rate added to the motor-speed reference: the "
                                  "twist T/K1 at the torque T the gimbal needs at the commanded rate (bearing "
                                  "Coulomb + Dahl state + viscous, base coupling; the steady balance), "
                                  "differenced backwards over the speed period (so it acts on a load change one "
                                  "period late); 0 = off, 1 = the model as calibrated (other values: a "
                                  "calibration error); needs control.feedback = 'motor' or 'dual'",
                                  lo=0.0, hi=2.0)
    twist_model: str = _p("linear", "-", "", "E: the seed's flexspline law read backwards",
                          "twist the lost-motion feedforward expects: 'linear' = T/K1, or 'hysteretic' = the "
                          "flexspline law K1·Δθ + K_st·|Δθ|^α·sign(Δθ̇) solved for Δθ under T, with its creep "
                          "between the branches and its jump at a load reversal (needs α ≤ 1 and α·K_st < K1)",
                          choices=("linear", "hysteretic"))
    feedforward_lead: float | None = _p(None, "s", "τ_ff", "E: lag of the closed speed loop",
                                        "the twist model runs on the command extrapolated τ_ff ahead (with its "
                                        "own Dahl state; the friction current is not led); unset = automatic: "
                                        "1/ω_c (ω_c = kp·K_t/J, 2π·control.speed_bandwidth for the default "
                                        "gains) with twist_model = 'hysteretic', else 0", lo=0.0, hi=1.0, optional=True)
    twist_rate_limit: float | None = _p(None, "rad/s", "", "E: the jump spread over the speed loop's lag",
                                        "largest twist rate the lost-motion feedforward asks for; a limited "
                                        "ramp is run as a two-degree-of-freedom command (the motor inertia's "
                                        "current fed forward, the PI shown the ramp as its rate estimate sees "
                                        "it); unset = automatic: the hysteretic model's jump at a load reversal "
                                        "times ω_c (0.0097 rad/s for the seed at 36.7 Hz) with twist_model = "
                                        "'hysteretic', else none; 0 = none (and the ramp goes to the PI "
                                        "alone)", lo=0.0, hi=1e3, optional=True)


@dataclass(frozen=True, slots=True)
class SetupParams(Section):
    """The test set-up: how the servo is held and driven (a flight servo, or a bench test)."""

    SECTION = "setup"
    mode: str = _p("speed", "-", "", "E: the flight servo",
                   "'speed': the speed loop closed on the gimbal-rate command; 'torque': the speed loop open, "
                   "the current loop following an i_q reference (scenario.input_table column i_q_cmd)",
                   choices=("speed", "torque"))
    locked_gimbal: bool = _p(False, "-", "", "E: the flight servo",
                             "the gimbal clamped to the base (a bench test): δ and δ̇ stay 0, the flexspline "
                             "twists against the clamp")


@dataclass(frozen=True, slots=True)
class SolverParams(Section):
    """Integration and saving; regularisation of the sign functions at zero speed."""

    SECTION = "solver"
    method: str = _p("rk4", "-", "", "E", "plant integrator: 'rk4' (4th order) or 'rk2' (Heun, 2nd order)", choices=("rk4", "rk2"))
    substeps: int = _p(1, "-", "", "E", "plant steps per current-loop tick (inputs held over the tick)", lo=1, hi=1000)
    save_rate: float = _p(1000.0, "Hz", "", "E", "rate of the saved time series; must divide the current-loop rate", lo=0.0, lo_open=True, hi=1e6)
    bearing_speed_band: float = _p(1e-4, "rad/s", "", "E", "sign(δ̇) is linear inside ±band (Coulomb term)", lo=0.0, lo_open=True, hi=1e3)
    motor_speed_band: float = _p(1e-2, "rad/s", "", "E", "sign(ω_m) is linear inside ±band (motor and mesh friction)", lo=0.0, lo_open=True, hi=1e3)
    twist_rate_band: float = _p(1e-4, "rad/s", "", "E", "sign(Δθ̇) is linear inside ±band (hysteresis term)", lo=0.0, lo_open=True, hi=1e3)
    divergence_current_factor: float = _p(5.0, "-", "", "E", "stop when |i| exceeds this many current limits", lo=1.0, hi=1e6)


@dataclass(frozen=True, slots=True)
class ScenarioParams(Section):
    """Gimbal-rate command, base motion and duration."""

    SECTION = "scenario"
    name: str = _p("constant", "-", "", SEED, "command shape", choices=("constant", "sine", "step", "table"))
    duration: float = _p(20.0, "s", "", "E", "simulated time", lo=0.0, lo_open=True, hi=1e6)
    rate_deg_s: float | None = _p(None, "deg/s", "", SEED,
                                  "constant/step: the rate; sine: the amplitude; unset = the seed's "
                                  "(2 deg/s constant and step, 10 deg/s sine)", lo=-1e4, hi=1e4, optional=True)
    period: float = _p(10.0, "s", "", SEED, "sine period (the seed's 10·sin(πt/5) has 10 s)", lo=0.0, lo_open=True, hi=1e7)
    step_time: float = _p(0.0, "s", "", "E", "step: time of the step from 0 to rate_deg_s", lo=0.0, hi=1e6)
    table: str = _p("", "-", "", "E: none by default",
                    "table: CSV 't,gimbal_rate_cmd' (s, rad/s), relative to the parameter file")
    base_rate: tuple = _p((0.0, 0.0, 0.0), "rad/s", "ω", "E: zero by default",
                          "spacecraft angular velocity in {g0}; rotor spin on axis 1, gimbal axis 3", lo=-10.0, hi=10.0, length=3)
    base_rate_table: str = _p("", "-", "", "E: none by default",
                              "CSV 't,wx,wy,wz' (s, rad/s) of base angular velocity; overrides base_rate")
    input_table: str = _p("", "-", "", "E: none by default",
                          "CSV with 't' (s) and any of 'gimbal_rate_cmd' (rad/s), 'i_q_cmd' (A, setup.mode = "
                          "'torque'), 'current_injection' (A, added to i_q*), relative to the parameter file: each "
                          "value holds from its row's time to the next row's (zero-order hold), the run starting at "
                          "the first row; a command column overrides the scenario's command; recorded signal "
                          "columns (a bench record) are ignored")

    @property
    def rate(self) -> float:
        """The command rate (constant, step) or amplitude (sine), rad/s."""
        deg = self.rate_deg_s if self.rate_deg_s is not None else SEED_RATE_DEG_S[self.name]
        return math.radians(deg)


#: The seed's command rates, deg/s, used when ``scenario.rate_deg_s`` is not set.
SEED_RATE_DEG_S = {"constant": 2.0, "step": 2.0, "sine": 10.0, "table": 0.0}


@dataclass(frozen=True, slots=True)
class MetricsParams(Section):
    """Where and how the metrics are computed."""

    SECTION = "metrics"
    start: float = _p(5.0, "s", "", "E", "first time included in the metrics (steady part)", lo=0.0, hi=1e6)
    split_frequency: float = _p(5.0, "Hz", "", "E", "low/high split of the rate error (>= 1 mHz: below it the filter design is singular)", lo=1e-3)
    zero_crossing_window: float = _p(0.25, "s", "", "E", "half-width of the window around command zero crossings", lo=0.0, lo_open=True, hi=1e6)


SECTIONS: dict[str, type] = {
    "drive": DriveParams,
    "harmonic_drive": HarmonicDriveParams,
    "motor": MotorParams,
    "gimbal": GimbalParams,
    "bearing": BearingParams,
    "control": ControlParams,
    "sensors": SensorParams,
    "filters": FilterParams,
    "compensation": CompensationParams,
    "setup": SetupParams,
    "solver": SolverParams,
    "scenario": ScenarioParams,
    "metrics": MetricsParams,
}
