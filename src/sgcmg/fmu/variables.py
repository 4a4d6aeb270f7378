"""The FMU's variables: the parameter keys, the inputs and the outputs, with their FMI units.

Everything here is data drawn from the parameter schema and the signal layout, so the
model description, the slave and the documentation are generated from one place.

* Parameters: every key of the parameter set under its dotted name
  (``harmonic_drive.ratio``), a list key as one variable per component
  (``gimbal.rotor_inertia[1]``), except the keys listed in :data:`LEFT_OUT`.  Numbers
  are FMI ``Real`` (``Integer`` for whole-number keys), switches ``Boolean``, choices
  ``String``.  A key that may be left unset (an explicit gain, a lead) takes a negative
  value for "unset".
* Inputs: :data:`sgcmg.sim.stepper.INPUT_NAMES`.
* Outputs: the time-series columns of a run (:data:`sgcmg.sim.layout.SIGNAL_NAMES`,
  without ``t`` and the command, which is an input), and the output torque as a vector
  in {g0}.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..params import Params
from ..params.schema import SECTIONS, FieldInfo
from ..sim.layout import SIGNAL_NAMES
from ..sim.stepper import INPUT_NAMES

__all__ = [
    "LEFT_OUT",
    "UNITS",
    "UNSET",
    "Variable",
    "input_variables",
    "mounting_variables",
    "native_input_variables",
    "native_output_variables",
    "output_variables",
    "overrides_from",
    "parameter_start",
    "parameter_variables",
]

#: The value an optional parameter takes for "unset" (its derived or automatic value is used);
#: every optional key's allowed range starts at 0, so a negative value cannot be a setting.
UNSET = -1.0

#: FMI units: name -> (SI base-unit exponents, display units {name: factor}).  The names follow
#: the usual FMI/Modelica spelling ("N.m", "kg.m2"); the exponents say what each one is.
UNITS: dict[str, tuple[dict[str, int], dict[str, float]]] = {
    "s": ({"s": 1}, {}),
    "Hz": ({"s": -1}, {}),
    "rad": ({"rad": 1}, {"deg": 180.0 / math.pi}),
    "rad/s": ({"rad": 1, "s": -1}, {"deg/s": 180.0 / math.pi}),
    "rad/s2": ({"rad": 1, "s": -2}, {}),
    "A": ({"A": 1}, {}),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, {}),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, {}),
    "H": ({"kg": 1, "m": 2, "s": -2, "A": -2}, {}),
    "Wb": ({"kg": 1, "m": 2, "s": -2, "A": -1}, {}),
    "kg": ({"kg": 1}, {}),
    "kg.m2": ({"kg": 1, "m": 2}, {}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {}),
    "N.m.s": ({"kg": 1, "m": 2, "s": -1}, {}),
    "N.m/s": ({"kg": 1, "m": 2, "s": -3}, {}),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
    "V/A": ({"kg": 1, "m": 2, "s": -3, "A": -2}, {}),
    "V/(A.s)": ({"kg": 1, "m": 2, "s": -4, "A": -2}, {}),
    "A.s/rad": ({"A": 1, "s": 1, "rad": -1}, {}),
    "A/rad": ({"A": 1, "rad": -1}, {}),
    "dB": ({}, {}),
}

#: The schema's unit strings in FMI spelling; None: no FMI unit (dimensionless, or a dimension
#: that depends on another key, such as K_st in N·m/rad^α, which the description then states).
_SCHEMA_UNITS = {
    "-": None, "bit": None, "N·m/rad^alpha": None,
    "s": "s", "Hz": "Hz", "rad": "rad", "rad/s": "rad/s", "A": "A", "V": "V", "Ω": "Ohm", "H": "H", "Wb": "Wb",
    "kg": "kg", "kg·m²": "kg.m2", "N·m": "N.m", "N·m/s": "N.m/s", "N·m/rad": "N.m/rad", "N·m·s/rad": "N.m.s/rad",
    "V/A": "V/A", "V/(A·s)": "V/(A.s)", "A·s/rad": "A.s/rad", "A/rad": "A/rad", "dB": "dB",
}

#: Keys that are not FMU parameters, and why.
LEFT_OUT = {
    "scenario.*": "the command and the base rate are the FMU's inputs and the master sets the stop time "
                  "(scenario.base_rate gives the base-rate inputs' start values, scenario.duration the "
                  "default stop time)",
    "metrics.*": "the metrics of a run are not computed by the FMU",
    "solver.save_rate": "sets what a run saves; the FMU's outputs come at its communication points",
    "setup.mode": "the FMU's input is the gimbal-rate command, so its speed loop is always closed",
}

#: Output units and descriptions, by signal name (every signal of the layout but t and the command).
_OUTPUTS = {
    "gimbal_rate": ("rad/s", "gimbal rate δ̇"),
    "gimbal_angle": ("rad", "gimbal angle δ"),
    "motor_speed": ("rad/s", "motor speed ω_m"),
    "motor_angle": ("rad", "motor angle θ_m"),
    "i_d": ("A", "d-axis current"),
    "i_q": ("A", "q-axis current"),
    "u_d": ("V", "d-axis voltage applied over the last tick"),
    "u_q": ("V", "q-axis voltage applied over the last tick"),
    "torque_em": ("N.m", "motor torque T_e with cogging and ripple"),
    "flexspline_torque": ("N.m", "flexspline torque T_cfs, output side (0 for direct drive)"),
    "twist": ("rad", "flexspline twist Δθ = θ_m/N − δ (0 for direct drive)"),
    "bearing_friction": ("N.m", "gimbal bearing friction T_fg (Coulomb, viscous and Dahl)"),
    "mesh_friction": ("N.m", "harmonic-drive mesh friction T_fh, wave-generator side"),
    "dahl_torque": ("N.m", "Dahl state of the bearing friction T_dah"),
    "hysteresis_torque": ("N.m", "hysteretic torque z of the flexspline's Dahl-type law (0 under the other laws)"),
    "output_torque": ("N.m", "CMG output torque h·(δ̇ + ω_z) about −y_g"),
    "iq_ref": ("A", "q-current reference of the last speed-loop sample"),
    "rate_estimate": ("rad/s", "gimbal-rate estimate of the speed loop, last sample"),
    "motor_friction": ("N.m", "motor friction T_fp"),
    "base_torque": ("N.m", "base-coupling torque T_gw on the gimbal axis, held over the speed period"),
    "disturbance_estimate": ("N.m", "disturbance observer's estimate, motor side (0 when off)"),
    "load_torque_estimate": ("N.m", "low-passed flexspline-torque estimate of the notch schedule (0 when off)"),
    "notch_frequency": ("Hz", "centre of the scheduled notch (0 when not scheduled)"),
    "cogging_estimate": ("N.m", "amplitude of the anti-cogging table in use"),
}

_VECTOR = {
    "output_torque_x": "CMG output torque on the base, x-component in {g0}",
    "output_torque_y": "CMG output torque on the base, y-component in {g0}",
    "output_torque_z": "CMG output torque on the base, z-component in {g0} (h·ω_t, the gimbal axis)",
}

_INPUTS = {
    "gimbal_rate_cmd": ("rad/s", "gimbal-rate command δ̇_cmd, sampled at every speed-loop sample of a step"),
    "base_rate_x": ("rad/s", "spacecraft angular velocity in the base frame {g0}, x (the rotor spin axis at δ = 0)"),
    "base_rate_y": ("rad/s", "spacecraft angular velocity in {g0}, y"),
    "base_rate_z": ("rad/s", "spacecraft angular velocity in {g0}, z (the gimbal axis)"),
    "base_accel_z": ("rad/s2", "spacecraft angular acceleration about the gimbal axis (the J_g·ω̇_z torque)"),
}


#: The native unit's further inputs: the rest of the base's angular acceleration in {g0}.
_NATIVE_INPUTS = {
    "base_accel_x": ("rad/s2", "spacecraft angular acceleration in {g0}, x (enters the reaction torque only)"),
    "base_accel_y": ("rad/s2", "spacecraft angular acceleration in {g0}, y (enters the reaction torque only)"),
}

#: The native unit's further outputs, by name: unit and description.  Each is computed at a communication
#: point from the signals there and the inputs held over the last step.
_NATIVE_OUTPUTS = {
    **{f"unit_momentum_{a}": ("N.m.s", f"the unit's angular momentum H = A·ω + L·g + h·s relative to inertial "
                                       f"space, {a}-component in {{g0}}") for a in "xyz"},
    **{f"reaction_torque_{a}": ("N.m", f"the unit's torque on the base, −dH/dt|_base − ω × H, {a}-component in "
                                       f"{{g0}}") for a in "xyz"},
    **{f"unit_momentum_body_{a}": ("N.m.s", f"unit_momentum, {a}-component in the body frame (the mounting)")
       for a in "xyz"},
    **{f"reaction_torque_body_{a}": ("N.m", f"reaction_torque, {a}-component in the body frame (the mounting)")
       for a in "xyz"},
    **{f"unit_inertia_body_{c}": ("kg.m2", f"the unit's inertia A = J_t·1 + (J_s − J_t)·s·sᵀ + (J_g + J_m − "
                                           f"J_t)·g·gᵀ in the body frame, {c} (to add to the body's)")
       for c in ("xx", "yy", "zz", "xy", "xz", "yz")},
}

#: The mounting, in the body frame: settable parameters of the native unit until initialisation ends.
_MOUNTING = {
    "mounting.gimbal_axis": ((0.0, 0.0, 1.0), "gimbal axis g in the body frame, a unit vector"),
    "mounting.spin_axis": ((1.0, 0.0, 0.0), "spin axis s0 at δ = 0 in the body frame, a unit vector ⟂ g"),
}


@dataclass(frozen=True)
class Variable:
    """One FMU variable.

    Attributes
    ----------
    name : str
        FMI name: a dotted key, a key's component ``key[i]`` (1-based), an input or an output.
    type : str
        ``"Real"``, ``"Integer"``, ``"Boolean"`` or ``"String"``.
    causality : str
        ``"parameter"``, ``"input"`` or ``"output"``.
    unit : str or None
        FMI unit name (a key of :data:`UNITS`).
    description : str
    key : str or None
        The dotted parameter key (parameters only).
    component : int or None
        0-based component of a list key.
    minimum, maximum : float or None
        Allowed range of a number (the schema's; an open bound is checked when the set is applied).
    optional : bool
        True for a key that may be unset (:data:`UNSET`).
    """

    name: str
    type: str
    causality: str
    unit: str | None
    description: str
    key: str | None = None
    component: int | None = None
    minimum: float | None = None
    maximum: float | None = None
    optional: bool = False


def _left_out(key: str) -> bool:
    return key in LEFT_OUT or f"{key.split('.')[0]}.*" in LEFT_OUT


def _describe(info: FieldInfo) -> str:
    text = info.doc + (f" [{info.symbol}]" if info.symbol else "")
    if _SCHEMA_UNITS[info.unit] is None and info.unit not in ("-", "bit"):
        text += f"; unit {info.unit}"
    if info.choices:
        text += "; one of " + ", ".join(info.choices)
    if info.optional:
        text += f"; a negative value (start {UNSET:g}) = unset"
    return text


def parameter_variables() -> list[Variable]:
    """One variable per parameter key (per component of a list key), in the order of the schema."""
    out = []
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            if _left_out(key):
                continue
            info: FieldInfo = f.metadata["info"]
            unit = _SCHEMA_UNITS[info.unit]
            if f.type == "bool":
                out.append(Variable(key, "Boolean", "parameter", None, _describe(info), key))
            elif f.type in ("str", "str | None"):
                out.append(Variable(key, "String", "parameter", None, _describe(info), key))
            elif info.length:
                for i in range(info.length):
                    out.append(Variable(f"{key}[{i + 1}]", "Real", "parameter", unit,
                                        f"{_describe(info)}; component {i + 1}", key, i, info.lo, info.hi))
            else:
                kind = "Integer" if f.type.startswith("int") else "Real"
                lo = None if info.optional else info.lo
                out.append(Variable(key, kind, "parameter", unit, _describe(info), key, None, lo, info.hi,
                                    info.optional))
    return out


def input_variables() -> list[Variable]:
    """The inputs, held over each communication step."""
    return [Variable(name, "Real", "input", *_INPUTS[name]) for name in INPUT_NAMES]


def output_variables() -> list[Variable]:
    """The outputs: the run's time-series columns (without t and the command) and the torque vector."""
    names = [n for n in SIGNAL_NAMES if n not in ("t", "gimbal_rate_cmd")]
    missing = [n for n in names if n not in _OUTPUTS]
    if missing:
        raise KeyError(f"sgcmg.fmu.variables has no unit for the signals {missing}")
    return ([Variable(n, "Real", "output", *_OUTPUTS[n]) for n in names]
            + [Variable(n, "Real", "output", "N.m", d) for n, d in _VECTOR.items()])


def parameter_start(p: Params, var: Variable):
    """The value of parameter ``var`` in the set ``p`` (:data:`UNSET` for an unset key)."""
    value = p.get(var.key)
    if value is None:
        return UNSET
    if var.component is not None:
        return value[var.component]
    return value


def overrides_from(p: Params, values: dict) -> dict:
    """The dotted-key overrides of ``p`` that the FMU parameter values ``{name: value}`` make.

    Components of a list key are put back together; a negative value of an optional key means
    unset (None); keys whose value equals the set's are left out.
    """
    by_name = {v.name: v for v in parameter_variables()}
    overrides: dict = {}
    for name, value in values.items():
        var = by_name[name]
        if var.component is not None:
            parts = list(overrides.get(var.key, p.get(var.key)))
            parts[var.component] = value
            overrides[var.key] = tuple(parts)
        elif var.optional and value < 0.0:
            overrides[var.key] = None
        else:
            overrides[var.key] = value
    return {k: v for k, v in overrides.items() if v != p.get(k)}


def mounting_variables() -> list[tuple[Variable, float]]:
    """The native unit's mounting parameters, one per component, with their start values (the identity:
    the body frame is {g0})."""
    out = []
    for key, (start, text) in _MOUNTING.items():
        for i, value in enumerate(start):
            out.append((Variable(f"{key}[{i + 1}]", "Real", "parameter", None, f"{text}; component {i + 1}", key, i,
                                 -1.0, 1.0), value))
    return out


def native_input_variables() -> list[Variable]:
    """The native unit's inputs: those of :func:`input_variables`, and the base acceleration's x and y."""
    return input_variables() + [Variable(n, "Real", "input", *v) for n, v in _NATIVE_INPUTS.items()]


def native_output_variables() -> list[Variable]:
    """The native unit's outputs: those of :func:`output_variables`, then momentum, reaction torque and inertia."""
    return output_variables() + [Variable(n, "Real", "output", *v) for n, v in _NATIVE_OUTPUTS.items()]
