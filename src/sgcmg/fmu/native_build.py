"""Building the native FMU: the servo in C, compiled on this machine, with its sources for any other.

The unit is FMI 2.0 co-simulation and needs no Python where it runs.  Its files:

* ``binaries/<platform>/SgcmgServo.<so|dylib>``: built here by the system C compiler
  (:mod:`sgcmg.fmu.cbuild`) from the sources below;
* ``sources/``: the servo (``sgcmg_servo.c``, pinned to the numba kernel by
  ``tests/test_native_conformance.py``), the FMI interface (``fmi2_unit.c``), the layout
  header generated from :mod:`sgcmg.sim.layout` and the unit's data (``sgcmg_unit.c``:
  the packed parameters, the initial state and the variable table, generated here), with
  ``buildDescription.xml`` and the model description's ``SourceFiles`` for an importer
  that builds the binary itself (Windows, macOS, QNX);
* ``modelDescription.xml``, and in ``resources/`` the complete parameter set
  (``params.toml``) and a build record (``build.json``).

The parameter set is compiled in: the packed row (tuning rules and derived values
included) is what :mod:`sgcmg.sim.pack` makes of it.  Its parameter variables keep
their names and start values; a master may set each to its own value again, and any
other value is refused with the ``--set`` that builds it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import re
import tempfile
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from .._version import __version__
from ..output import InputError
from ..params import Params, to_toml
from ..params.schema import ScenarioParams, field_info
from ..sim.layout import PARAM, SIGNAL_NAMES, STATE_NAMES
from ..sim.pack import initial_controller, initial_state, pack_params
from .build import BUILD_FILE, PARAMS_FILE, checked_fmu_path
from .cbuild import CompilerMissing, compile_library
from .cgen import NATIVE_DIR, write_sources
from .checks import check_servo
from .variables import (
    UNITS,
    Variable,
    mounting_variables,
    native_input_variables,
    native_output_variables,
    parameter_start,
    parameter_variables,
)

__all__ = ["MODEL_IDENTIFIER", "NativeUnavailable", "build_native_fmu", "binary_platform",
           "unit_variables"]

#: The FMI model identifier: the binary's name and the prefix of nothing (the functions are exported bare).
MODEL_IDENTIFIER = "SgcmgServo"
#: The hand-written C sources of the unit's FMI interface (the servo's are :data:`sgcmg.fmu.cgen.C_SOURCES`).
_HAND_WRITTEN = ("fmi2_unit.c", "fmi2_abi.h", "sgcmg_unit.h")
_UNIT_DATA = "sgcmg_unit.c"


class NativeUnavailable(RuntimeError):
    """The native binary cannot be built here (no C compiler, or a platform FMI 2.0 has no name for); the
    message says what is missing and that ``--sources-only`` still writes the source FMU."""


def binary_platform() -> tuple[str, str] | None:
    """(FMI 2.0 platform folder, library suffix) of this machine, or None where FMI 2.0 names none."""
    system, machine = platform.system(), platform.machine().lower()
    bits64 = machine in ("x86_64", "amd64", "arm64", "aarch64")
    if system == "Linux" and machine in ("x86_64", "amd64"):
        return "linux64", ".so"
    if system == "Darwin" and bits64:
        return "darwin64", ".dylib"
    return None


def _enum(header: str, prefix: str) -> list[str]:
    """The member names of the C enum in ``sgcmg_unit.h`` whose members start with ``prefix`` (lower case,
    without it), in order, up to the count member ``N_...``."""
    text = (NATIVE_DIR / header).read_text(encoding="utf-8")
    names = re.findall(rf"\b{prefix}([A-Z0-9_]+)\b", text)
    return [n.lower() for n in dict.fromkeys(names)]


def unit_variables(p: Params) -> list[tuple[Variable, str, int, object]]:
    """Every variable of the native unit in value-reference order: (variable, kind, index, value).

    ``kind`` is the C table's: ``constant`` (a compiled-in parameter, with its value), ``mounting``,
    ``input``, ``signal`` or ``derived`` (with the index into the C arrays).
    """
    inputs = _enum("sgcmg_unit.h", "IN_")
    derived = _enum("sgcmg_unit.h", "D_")
    out: list[tuple[Variable, str, int, object]] = []
    for var in parameter_variables():
        out.append((var, "constant", 0, parameter_start(p, var)))
    for i, (var, start) in enumerate(mounting_variables()):
        out.append((var, "mounting", i, start))
    for var in native_input_variables():
        out.append((var, "input", inputs.index(var.name), None))
    for var in native_output_variables():
        if var.name in SIGNAL_NAMES:
            out.append((var, "signal", SIGNAL_NAMES.index(var.name), None))
        else:
            out.append((var, "derived", derived.index(var.name), None))
    return out


def _c_double(v: float) -> str:
    if math.isinf(v):
        return "HUGE_VAL" if v > 0 else "-HUGE_VAL"
    return repr(float(v))


def _c_text(text: str) -> str:
    """``text`` as a C string literal, non-ASCII characters as UTF-8 octal escapes."""
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= byte < 127:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _input_start(p: Params) -> dict[str, float]:
    """Start values of the inputs by name: the set's ``scenario.base_rate``, zero for the rest."""
    start = {var.name: 0.0 for var in native_input_variables()}
    start.update(zip(("base_rate_x", "base_rate_y", "base_rate_z"), (float(w) for w in p.scenario.base_rate)))
    return start


def _unit_data(p: Params, variables, guid: str, description: str) -> str:
    """The C source of the unit's data: packed row, initial state, constants and the variable table."""
    inert = p.derived()
    P = pack_params(p, cmd_row=0, base_row=0)
    # One saved sample per speed period at most (the unit's one-row buffer, fmi2_unit.c): the unit's outputs come
    # from its state at each communication point, not from saved samples, so solver.save_rate does not matter.
    P[PARAM.save_div] = P[PARAM.speed_div]
    x0 = initial_state(p)
    c0 = initial_controller(p, x0)
    inputs = _enum("sgcmg_unit.h", "IN_")
    start = _input_start(p)
    mounting = [value for _var, value in mounting_variables()]

    def row(values):
        return "{" + ", ".join(_c_double(v) for v in values) + "}"

    lines = [
        "/* The unit's data, written by `sgcmg fmu` (sgcmg " + __version__ + ") from the parameter set in",
        " * resources/params.toml: regenerate it with sgcmg rather than edit it. */",
        "#include <math.h>",
        "#include <stddef.h>",
        "",
        '#include "sgcmg_unit.h"',
        "",
        "const sgcmg_unit_data SGCMG_UNIT = {",
        f"    {_c_text(guid)},",
        f"    {_c_text(description)},",
        f"    {row(P)},",
        f"    {row(x0)},",
        f"    {row(c0)},",
        f"    {row(start[n] for n in inputs)},",
        f"    {row(mounting)},",
        f"    {_c_double(field_info(ScenarioParams, 'base_rate').hi)},",
        f"    {_c_double(inert.angular_momentum)},",
        f"    {_c_double(inert.transverse_inertia)},",
        f"    {_c_double(inert.load_inertia)},",
        f"    {_c_double(inert.motor_rotor_inertia)},",
        f"    {_c_double(inert.js_minus_jt)},",
        "    {" + ", ".join(_c_text(n) for n in STATE_NAMES) + "},",
        "};",
        "",
        "const sgcmg_variable SGCMG_VARIABLES[] = {",
    ]
    types = {"Real": "T_REAL", "Integer": "T_INTEGER", "Boolean": "T_BOOLEAN", "String": "T_STRING"}
    for var, kind, index, value in variables:
        real, integer, text = 0.0, 0, "NULL"
        if kind == "constant":
            if var.type == "String":
                text = _c_text(str(value))
            elif var.type in ("Integer", "Boolean"):
                integer = int(value)
            else:
                real = float(value)
        lines.append(f"    {{{_c_text(var.name)}, {types[var.type]}, K_{kind.upper()}, {index}, {_c_double(real)}, "
                     f"{integer}, {text}}},")
    lines += ["};", "", f"const int SGCMG_N_VARIABLES = {len(variables)};", ""]
    return "\n".join(lines)


def _start_text(var: Variable, value) -> str:
    if var.type == "Boolean":
        return "true" if value else "false"
    if var.type == "Integer":
        return str(int(value))
    if var.type == "String":
        return str(value)
    return repr(float(value))


def _model_description(p: Params, variables, guid: str, description: str, sources: list[str]) -> bytes:
    """modelDescription.xml (FMI 2.0): variables with units and ranges, outputs without direct feedthrough."""
    root = Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": MODEL_IDENTIFIER, "guid": guid, "description": description,
        "generationTool": f"sgcmg {__version__}", "variableNamingConvention": "flat", "numberOfEventIndicators": "0"})
    cs = SubElement(root, "CoSimulation", {
        "modelIdentifier": MODEL_IDENTIFIER, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    files = SubElement(cs, "SourceFiles")
    for name in sources:
        SubElement(files, "File", {"name": name})
    used = sorted({var.unit for var, *_ in variables if var.unit is not None})
    units = SubElement(root, "UnitDefinitions")
    for name in used:
        exponents, display = UNITS[name]
        unit = SubElement(units, "Unit", {"name": name})
        SubElement(unit, "BaseUnit", {k: str(v) for k, v in exponents.items()})
        for shown, factor in display.items():
            SubElement(unit, "DisplayUnit", {"name": shown, "factor": repr(factor)})
    SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(float(p.scenario.duration)),
                                           "stepSize": repr(1.0 / p.control.speed_loop_rate)})
    model_variables = SubElement(root, "ModelVariables")
    starts = _input_start(p)
    outputs = []
    for vr, (var, kind, _index, value) in enumerate(variables):
        attrs = {"name": var.name, "valueReference": str(vr), "description": var.description,
                 "causality": var.causality}
        if kind in ("constant", "mounting"):
            attrs["variability"] = "fixed"
        elif var.causality == "input":
            attrs["variability"] = "continuous"
        sv = SubElement(model_variables, "ScalarVariable", attrs)
        typed = {}
        if var.unit is not None:
            typed["unit"] = var.unit
        number = int if var.type == "Integer" else float
        if var.minimum is not None and var.type in ("Real", "Integer"):
            typed["min"] = repr(number(var.minimum))
        if var.maximum is not None and var.type in ("Real", "Integer"):
            typed["max"] = repr(number(var.maximum))
        if kind in ("constant", "mounting"):
            typed["start"] = _start_text(var, value)
        elif var.causality == "input":
            typed["start"] = repr(starts[var.name])
        SubElement(sv, var.type, typed)
        if var.causality == "output":
            outputs.append(vr + 1)
    structure = SubElement(root, "ModelStructure")
    out_el = SubElement(structure, "Outputs")
    initial = SubElement(structure, "InitialUnknowns")
    for index in outputs:
        # The outputs are the state at the end of a step, with the inputs held over it: no direct feedthrough.
        SubElement(out_el, "Unknown", {"index": str(index), "dependencies": ""})
        SubElement(initial, "Unknown", {"index": str(index), "dependencies": ""})
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def _build_description(sources: list[str]) -> bytes:
    """sources/buildDescription.xml (the FMI 3.0 schema, which FMI 2.0.4 adopts for source FMUs)."""
    root = Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = SubElement(root, "BuildConfiguration", {"modelIdentifier": MODEL_IDENTIFIER,
                                                     "description": "C99; link with the math library (-lm)"})
    files = SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in sources:
        SubElement(files, "SourceFile", {"name": name})
    SubElement(config, "Library", {"name": "m", "description": "the C math library (libm)"})
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def build_native_fmu(p: Params, out: str | Path, *, overwrite: bool = False,
                     sources_only: bool = False) -> tuple[Path, dict[str, str]]:
    """Write the native FMI 2.0 co-simulation FMU of the servo ``p`` to ``out`` (a ``.fmu`` file).

    Parameters
    ----------
    p : Params
        The servo; its packed row is compiled in and its complete set kept in ``resources/params.toml``.
    out : path
        The FMU file; it appears only when complete.
    overwrite : bool
        Replace an existing file.
    sources_only : bool
        Write the source FMU without a binary (for an importer that compiles it, or a machine without
        a C compiler).

    Returns
    -------
    (Path, dict)
        The file and the set's warnings ``{key: text}``.

    Raises
    ------
    InputError
        For an output path that is not a new ``.fmu`` file.
    ParameterError
        For a set the FMU would refuse.
    NativeUnavailable
        Without a C compiler, or on a platform FMI 2.0 names no binary folder for.
    """
    out = checked_fmu_path(out, overwrite)
    warnings = check_servo(p)
    target = None if sources_only else binary_platform()
    if not sources_only and target is None:
        raise NativeUnavailable(f"no FMI 2.0 binary folder for {platform.system()} {platform.machine()}; "
                                f"pass --sources-only to write the source FMU and build it on the target")
    variables = unit_variables(p)
    description = (f"SGCMG gimbal servo, {p.drive.kind} drive ({p.source}); sgcmg {__version__}, native; one "
                   f"communication step = whole current-loop ticks of {1.0 / p.control.current_loop_rate:g} s")
    with tempfile.TemporaryDirectory(prefix="sgcmg-native-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        write_sources(src)
        for name in _HAND_WRITTEN:
            (src / name).write_bytes((NATIVE_DIR / name).read_bytes())
        # The GUID is the hash of everything the unit is built from: the same set and sources, the same GUID.
        digest = hashlib.sha256()
        for f in sorted(src.iterdir()):
            digest.update(f.name.encode() + b"\0" + f.read_bytes())
        digest.update(to_toml(p).encode())
        h = digest.hexdigest()
        guid = f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"
        (src / _UNIT_DATA).write_text(_unit_data(p, variables, guid, description), encoding="utf-8")
        c_files = sorted(f.name for f in src.iterdir() if f.suffix == ".c")
        headers = sorted(f.name for f in src.iterdir() if f.suffix == ".h")
        files = {
            "modelDescription.xml": _model_description(p, variables, guid, description, c_files),
            "sources/buildDescription.xml": _build_description(c_files),
            f"resources/{PARAMS_FILE}": to_toml(p).encode(),
            f"resources/{BUILD_FILE}": (json.dumps({
                "sgcmg": __version__, "native": True, "source": p.source, "guid": guid,
                "platform": None if target is None else target[0], "machine": platform.machine(),
                "variables": [v.name for v, *_ in variables]}, indent=2) + "\n").encode(),
        }
        for name in c_files + headers:
            files[f"sources/{name}"] = (src / name).read_bytes()
        if target is not None:
            library = Path(tmp) / f"{MODEL_IDENTIFIER}{target[1]}"
            try:
                compile_library([src / n for n in c_files], library, include_dirs=[src])
            except CompilerMissing as exc:
                raise NativeUnavailable(f"{exc}; or pass --sources-only to write the source FMU") from None
            files[f"binaries/{target[0]}/{library.name}"] = library.read_bytes()
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out {out}: cannot create the folder {out.parent} ({exc.strerror})") from None
        stage = out.parent / f".{out.stem}.partial-{os.getpid()}.fmu"
        try:
            with zipfile.ZipFile(stage, "w", zipfile.ZIP_DEFLATED) as zf:
                for name, data in files.items():
                    zf.writestr(name, data)
            os.replace(stage, out)
        except BaseException:
            stage.unlink(missing_ok=True)
            raise
    return out, warnings

