"""Building the FMU: the slave script, the embedded parameter set and pythonfmu's native wrapper in one file."""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
from pathlib import Path

from .._version import __version__
from ..output import InputError
from ..params import Params, to_toml
from .checks import check_servo
from .variables import input_variables, output_variables, parameter_variables

__all__ = ["BUILD_FILE", "PARAMS_FILE", "SLAVE_SCRIPT", "FmuUnavailable", "build_fmu", "checked_fmu_path"]

#: Files the FMU carries in its resources folder: the complete parameter set and the build record.
PARAMS_FILE, BUILD_FILE = "params.toml", "build.json"
#: The script pythonfmu packs; the importer's Python loads it from the FMU's resources.
SLAVE_SCRIPT = Path(__file__).with_name("sgcmg_servo.py")


class FmuUnavailable(RuntimeError):
    """Building an FMU needs pythonfmu, which is not installed."""


def _build_record(p: Params) -> dict:
    """What ``build.json`` records: the versions the FMU was built with, where its set came from, and
    its variables in the order of their value references (checked when the FMU starts)."""
    names = [v.name for v in parameter_variables() + input_variables() + output_variables()]
    return {"sgcmg": __version__, "python": platform.python_version(), "system": platform.system(),
            "machine": platform.machine(), "source": p.source, "variables": names}


def checked_fmu_path(out: str | Path, overwrite: bool) -> Path:
    """``out`` as the path of a new ``.fmu`` file; :class:`InputError` for another suffix, a folder, or an
    existing file without ``overwrite``."""
    out = Path(out)
    if out.suffix != ".fmu":
        raise InputError(f"--out {out}: an FMU file name ends in .fmu, e.g. --out servo.fmu")
    if out.is_dir():
        raise InputError(f"--out {out}: is a folder; give the FMU's file name, e.g. --out {out / 'servo.fmu'}")
    if out.exists() and not overwrite:
        raise InputError(f"--out {out}: file exists; pass --overwrite to replace it")
    return out


def build_fmu(p: Params, out: str | Path, *, overwrite: bool = False) -> tuple[Path, dict[str, str]]:
    """Write the FMI 2.0 co-simulation FMU of the servo ``p`` to ``out`` (a ``.fmu`` file).

    The file appears only when complete (built beside it and renamed into place).

    Parameters
    ----------
    p : Params
        The servo; its complete set is embedded (``resources/params.toml``).
    out : path
        The FMU file to write.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    (Path, dict)
        The file and the set's warnings ``{key: text}`` (:func:`sgcmg.fmu.checks.check_servo`).

    Raises
    ------
    InputError
        For an output path that is not a new ``.fmu`` file (or an existing one without ``overwrite``).
    ParameterError
        For a set the FMU would refuse.
    FmuUnavailable
        When pythonfmu is not installed.
    """
    out = checked_fmu_path(out, overwrite)
    warnings = check_servo(p)
    try:
        # Deferred: pythonfmu (the optional 'fmu' extra) is needed to build an FMU, not to run sgcmg.
        from pythonfmu import FmuBuilder
    except ImportError:
        raise FmuUnavailable("building an FMU needs pythonfmu: python3 -m pip install 'sgcmg[fmu]'") from None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the folder {out.parent} ({exc.strerror})") from None
    stage = out.parent / f".{out.stem}.partial-{os.getpid()}.fmu"
    saved_path = list(sys.path)
    with tempfile.TemporaryDirectory(prefix="sgcmg-fmu-") as tmp:
        files = [Path(tmp) / PARAMS_FILE, Path(tmp) / BUILD_FILE]
        files[0].write_text(to_toml(p), encoding="utf-8")
        files[1].write_text(json.dumps(_build_record(p), indent=2) + "\n", encoding="utf-8")
        try:
            FmuBuilder.build_FMU(SLAVE_SCRIPT, dest=stage, project_files=files,
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True)
            os.replace(stage, out)
        except BaseException:
            stage.unlink(missing_ok=True)
            raise
        finally:
            # The builder puts the script's folder on sys.path and imports the script as a top-level module.
            sys.path[:] = saved_path
            sys.modules.pop(SLAVE_SCRIPT.stem, None)
    return out, warnings
