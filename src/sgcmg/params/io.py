"""Presets, TOML parameter files, dotted-key overrides and the parameter table."""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import tomllib
from pathlib import Path
from typing import Any, Mapping

from .core import Params
from .schema import SECTIONS, ParameterError, field_info

__all__ = [
    "PRESETS", "preset", "load", "load_file", "with_overrides", "to_toml",
    "parameter_table", "sanity_warnings", "dotted_keys",
]

_E_1B = "E: parameters.md 1b (frameless direct-drive torque motor)"
_E_COG = ("E: slotted PMSMs cog at about 0.5-2 % of rated torque; the seed names motor nonlinearities "
          "as a cause of the direct drive's error but gives no number, so both motors get the same "
          "relative level, 1 % of rated torque;")

#: Values that differ from the dataclass defaults (which are the seed-harmonic
#: preset), with the provenance of each.
PRESETS: dict[str, dict[str, tuple[Any, str]]] = {
    "seed-harmonic": {
        "motor.cogging_torque": (0.006, _E_COG + " geared motor: 1 % of its 0.6 N·m rating (parameters.md 1a)"),
        "motor.cogging_periods": (24, "E: 8 poles in 12 slots, the common servo-motor pairing: lcm(8, 12) = 24 "
                                      "cogging periods per revolution"),
    },
    "seed-direct": {
        "drive.kind": ("direct", "seed: the case without harmonic drive"),
        "motor.pole_pairs": (16, _E_1B),
        "motor.flux_linkage": (0.10, _E_1B + ", K_t = 2.4 N·m/A"),
        "motor.resistance": (0.6, _E_1B),
        "motor.inductance_d": (4e-3, _E_1B),
        "motor.inductance_q": (4e-3, _E_1B),
        "motor.rotor_inertia": (1e-2, _E_1B + ", about 1 % of J_gwz"),
        "motor.coulomb_torque": (0.0, "E: a frameless motor runs on the gimbal bearings, which carry the friction"),
        "motor.viscous_coeff": (0.0, "E: as motor.coulomb_torque"),
        "motor.current_limit": (12.5, "E: 30 N·m peak (1.5 x the 20 N·m rating of 1b) / K_t"),
        "control.feedback": ("gimbal", "E: the motor sits on the gimbal axis, so the gimbal encoder is its encoder"),
        "motor.cogging_torque": (0.2, _E_COG + " torque motor: 1 % of its 20 N·m rating (parameters.md 1b)"),
        "motor.cogging_periods": (288, "E: 32 poles in 36 slots (a usual frameless torque-motor pairing): "
                                       "lcm(32, 36) = 288 cogging periods per revolution"),
    },
}


def dotted_keys() -> list[str]:
    """Every parameter key of a file, as ``section.name``."""
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls)]


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _default_provenance() -> dict[str, str]:
    return {f"{s}.{f.name}": f.metadata["info"].source
            for s, cls in SECTIONS.items() for f in dataclasses.fields(cls)}


def with_overrides(base: Params, overrides: Mapping[str, Any], origin: str = "override") -> Params:
    """A new parameter set: ``base`` with dotted-key ``overrides`` applied and validated.

    Parameters
    ----------
    base : Params
        The set to start from.
    overrides : mapping
        ``{"harmonic_drive.ratio": 80, ...}``.
    origin : str
        Provenance recorded for the overridden keys.
    """
    by_section: dict[str, dict[str, Any]] = {}
    known = set(dotted_keys())
    for key, value in overrides.items():
        if key not in known:
            section = key.split(".", 1)[0]
            if section not in SECTIONS:
                raise ParameterError(f"unknown section in key '{key}'{_suggest(section, SECTIONS)}; "
                                     f"sections are {', '.join(SECTIONS)}")
            raise ParameterError(f"unknown key '{key}'{_suggest(key, known)}")
        section, name = key.split(".", 1)
        by_section.setdefault(section, {})[name] = value
    sections = {}
    for section, values in by_section.items():
        sections[section] = dataclasses.replace(getattr(base, section), **values)
    provenance = dict(base.provenance) or _default_provenance()
    provenance.update({k: origin for k in overrides})
    return dataclasses.replace(base, provenance=provenance, **sections)


def preset(name: str) -> Params:
    """The named preset: ``'seed-harmonic'`` or ``'seed-direct'``."""
    if name not in PRESETS:
        raise ParameterError(f"unknown preset '{name}'{_suggest(name, PRESETS)}; presets are {', '.join(PRESETS)}")
    values = {k: v for k, (v, _) in PRESETS[name].items()}
    p = with_overrides(Params(provenance=_default_provenance()), values)
    provenance = dict(p.provenance)
    provenance.update({k: src for k, (_, src) in PRESETS[name].items()})
    return dataclasses.replace(p, provenance=provenance, source=f"preset {name}")


def _flatten(doc: Mapping[str, Any], where: str) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for section, table in doc.items():
        if section == "base":
            continue
        if section not in SECTIONS:
            raise ParameterError(f"{where}: unknown section or key '{section}'{_suggest(section, list(SECTIONS) + ['base'])}; "
                                 f"allowed: base, {', '.join(SECTIONS)}")
        if not isinstance(table, dict):
            raise ParameterError(f"{where}: '{section}' must be a table [{section}], got {table!r}")
        names = [f.name for f in dataclasses.fields(SECTIONS[section])]
        for name, value in table.items():
            if name not in names:
                raise ParameterError(f"{where}: unknown key '{section}.{name}'{_suggest(name, names)}; "
                                     f"keys of [{section}]: {', '.join(names)}")
            if isinstance(value, dict):
                raise ParameterError(f"{where}: key '{section}.{name}' must be a value, not a table")
            flat[f"{section}.{name}"] = value
    return flat


def load_file(path: str | Path, _seen: tuple = ()) -> Params:
    """Load a TOML parameter file (with ``base = PRESET | FILE``) and validate it.

    Raises
    ------
    ParameterError
        With the file, the key, the value and what is allowed.
    """
    path = Path(path)
    where = str(path)
    try:
        # utf-8-sig: a byte-order mark written by some editors is not part of the TOML.
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise ParameterError(f"{where}: no such parameter file") from None
    except IsADirectoryError:
        raise ParameterError(f"{where}: is a directory, expected a TOML parameter file") from None
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise ParameterError(f"{where}: line {line}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x}); "
                             f"expected a TOML parameter file") from None
    except (OSError, ValueError) as exc:
        raise ParameterError(f"{where}: cannot read the file ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{where}: not valid TOML: {exc}") from None
    if not doc:
        # An empty file would silently mean "the seed preset"; a truncated or wrong file is likelier.
        raise ParameterError(f"{where}: no keys (empty file); expected at least 'base = \"seed-harmonic\"' "
                             f"or a section such as [motor]")
    base_name = doc.get("base", "seed-harmonic")
    if not isinstance(base_name, str) or not base_name:
        raise ParameterError(f"{where}: key 'base' = {base_name!r}: expected a preset name "
                             f"({', '.join(PRESETS)}) or a parameter-file path")
    flat = _flatten(doc, where)
    for key in ("scenario.table", "scenario.base_rate_table"):
        if isinstance(flat.get(key), str) and flat[key]:
            if "\0" in flat[key]:
                raise ParameterError(f"{where}: key '{key}' = {flat[key]!r}: a path cannot contain a NUL character")
            flat[key] = str((path.parent / flat[key]).resolve())
    try:
        if base_name in PRESETS:
            base = preset(base_name)
        elif base_name.endswith(".toml") or "/" in base_name:
            if "\0" in base_name:
                raise ParameterError(f"key 'base' = {base_name!r}: a path cannot contain a NUL character")
            base_path = (path.parent / base_name).resolve()
            chain = _seen + (path.resolve(),)
            if base_path in chain:
                names = " -> ".join(q.name for q in chain[chain.index(base_path):] + (base_path,))
                raise ParameterError(f"key 'base' = {base_name!r}: files include each other in a cycle ({names})")
            base = load_file(base_path, _seen + (path.resolve(),))
        else:
            raise ParameterError(f"key 'base' = {base_name!r}: unknown preset{_suggest(base_name, PRESETS)}; "
                                 f"allowed: {', '.join(PRESETS)} or a path to a .toml file")
        p = with_overrides(base, flat, origin=f"file {path.name}")
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    return dataclasses.replace(p, source=where)


def load(file: str | Path | None = None, preset_name: str | None = None) -> Params:
    """A parameter set from a file or a preset (default ``seed-harmonic``)."""
    if file is not None and preset_name is not None:
        raise ParameterError("give a parameter file or --preset, not both")
    if file is not None:
        return load_file(file)
    return preset(preset_name or "seed-harmonic")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    return str(value)


def to_toml(p: Params) -> str:
    """A complete TOML file that loads back to the same parameter set."""
    lines = [f"# sgcmg parameter set, resolved from {p.source or 'defaults'}", 'base = "seed-harmonic"']
    for section, cls in SECTIONS.items():
        lines.append(f"\n[{section}]")
        for f in dataclasses.fields(cls):
            value = getattr(getattr(p, section), f.name)
            info = f.metadata["info"]
            if value is None:
                continue
            comment = f"{info.unit}" + (f"  [{info.symbol}]" if info.symbol else "")
            lines.append(f"{f.name} = {_toml_value(value)}  # {comment}")
    return "\n".join(lines) + "\n"


def sanity_warnings(p: Params) -> dict[str, str]:
    """Legal but doubtful settings, keyed by the dotted key they concern."""
    w: dict[str, str] = {}
    d = p.derived()
    hd = p.harmonic_drive
    if p.harmonic and hd.stribeck_torque < hd.coulomb_torque:
        w["harmonic_drive.stribeck_torque"] = (
            f"T_s = {hd.stribeck_torque:g} < T_c = {hd.coulomb_torque:g} N·m: the mesh friction rises "
            "with speed (a negative Stribeck effect), as the seed states")
    if p.harmonic and not p.filters.notch and d.antiresonance_frequency is not None:
        if p.control.speed_bandwidth > d.antiresonance_frequency / 2:
            w["control.speed_bandwidth"] = (
                f"{p.control.speed_bandwidth:g} Hz is above half the anti-resonance "
                f"({d.antiresonance_frequency:.2f} Hz) without a notch: the resonance "
                f"({d.resonance_frequency:.2f} Hz) will be excited")
    bits = p.sensors.motor_encoder_bits if p.control.feedback == "motor" else p.sensors.gimbal_encoder_bits
    lsb = 2 * math.pi / 2**bits
    scale = d.ratio if p.control.feedback == "motor" else 1.0
    rate_step = lsb * p.control.speed_loop_rate / scale
    w_cmd = abs(p.scenario.rate)
    if w_cmd > 0 and rate_step > 0.05 * w_cmd:
        key = "sensors.motor_encoder_bits" if p.control.feedback == "motor" else "sensors.gimbal_encoder_bits"
        w[key] = (f"one encoder count per speed sample is {math.degrees(rate_step):.3g} deg/s at the gimbal, "
                  f"{100 * rate_step / w_cmd:.0f} % of the commanded rate: the rate estimate relies on the low-pass filter")
    if p.bearing.friction_model == "sum":
        w["bearing.friction_model"] = (
            "'sum' reads the seed literally: Coulomb plus a Dahl state saturating at K_c, so the sliding "
            f"friction is 2·K_c = {2 * p.bearing.coulomb_torque:g} N·m")
    return w


def parameter_table(p: Params) -> list[dict[str, str]]:
    """Rows (key, value, unit, symbol, provenance, warning) of the resolved set."""
    warnings = sanity_warnings(p)
    rows = []
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            info = field_info(cls, f.name)
            value = getattr(getattr(p, section), f.name)
            rows.append({
                "key": key,
                "value": "derived" if value is None else _toml_value(value),
                "unit": info.unit,
                "symbol": info.symbol,
                "provenance": p.provenance.get(key, info.source),
                "warning": warnings.get(key, ""),
            })
    return rows
