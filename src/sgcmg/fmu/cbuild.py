"""Compiling the native servo (:mod:`sgcmg.fmu.cgen`'s sources) into a shared library with the system's C compiler."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
from pathlib import Path

__all__ = ["CompilerMissing", "SUPPORTED_PLATFORMS", "find_compiler", "compile_flags", "compile_library"]

#: (system, machine) pairs a library is built for, as :func:`platform.system` and :func:`platform.machine`
#: name them.
SUPPORTED_PLATFORMS = (("Linux", "x86_64"), ("Linux", "aarch64"), ("Darwin", "x86_64"), ("Darwin", "arm64"))

#: Lines of the compiler's output kept in the message of a failed compile.
_STDERR_TAIL = 20


class CompilerMissing(RuntimeError):
    """No C compiler was found (``$CC``, ``cc``, ``gcc``, ``clang``); the message names what was looked for."""


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC`` if set (its first word found on PATH, or an existing path), then the
    first of ``cc``, ``gcc``, ``clang`` on PATH; None when there is none.

    Returns
    -------
    str or None
        The compiler's path (or ``$CC`` as given when it carries options).
    """
    env = os.environ.get("CC", "").strip()
    if env:
        first = env.split()[0]
        if shutil.which(first) or Path(first).is_file():
            return env
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _check_platform() -> None:
    here = (platform.system(), platform.machine())
    if here not in SUPPORTED_PLATFORMS:
        names = ", ".join(f"{s} {m}" for s, m in SUPPORTED_PLATFORMS)
        raise RuntimeError(f"native servo: platform {here[0]} {here[1]} is not supported (supported: {names})")


def compile_flags() -> list[str]:
    """The compiler flags of :func:`compile_library`, before the sources and the output.

    ``-ffp-contract=off``: each ``a*b + c`` is rounded twice, as C99 and IEEE 754 write it, whatever
    the compiler, its defaults (GCC's GNU modes and clang on arm64 fuse into FMA) and the target; so
    one set of sources gives the same numbers on every supported platform, and they differ from the
    numba kernel (which may fuse) by rounding only, a difference the conformance test bounds.
    ``-O3`` rather than ``-O2``: the same numbers, a communication step about 5 % faster (``sgcmg bench``).
    """
    flags = ["-std=c99", "-O3", "-fPIC", "-shared", "-ffp-contract=off"]
    if platform.system() == "Darwin":
        flags.append("-dynamiclib")
    return flags


def compile_library(sources: list[Path], out: Path, include_dirs=(), defines=()) -> Path:
    """Compile C sources into the shared library ``out`` (:func:`compile_flags`, then ``-lm``).

    Parameters
    ----------
    sources : list of Path
        C files to compile (headers among them are skipped: they are found through ``include_dirs``
        and the sources' own folders).
    out : Path
        The library to write (``.so`` on Linux, ``.dylib`` on macOS, by the caller's choice of name).
    include_dirs : sequence of path
        Extra folders for ``#include``.
    defines : sequence of str
        Preprocessor macros (``NAME`` or ``NAME=value``), passed as ``-D``; the native servo takes
        ``SGCMG_EXPORT_LAWS`` to export its laws for a test.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    CompilerMissing
        No C compiler found.
    RuntimeError
        An unsupported platform, or the compiler failed (the message ends with its output's tail).
    """
    _check_platform()
    cc = find_compiler()
    if cc is None:
        looked = f"$CC ({os.environ['CC']!r}), " if os.environ.get("CC") else "$CC (unset), "
        raise CompilerMissing(f"native servo: no C compiler found; looked for {looked}cc, gcc and clang on PATH")
    sources = [Path(s) for s in sources]
    c_files = [s for s in sources if s.suffix == ".c"]
    if not c_files:
        raise RuntimeError("native servo: no .c file among the sources")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dirs = list(dict.fromkeys([*(str(Path(d)) for d in include_dirs), *(str(s.parent) for s in sources)]))
    cmd = [*cc.split(), *compile_flags(), *(f"-D{m}" for m in defines), *(f"-I{d}" for d in dirs),
           *(str(s) for s in c_files),
           "-o", str(out), "-lm"]
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise CompilerMissing(f"native servo: the C compiler {cc!r} could not be started: {exc}") from None
    if run.returncode != 0:
        tail = "\n".join((run.stderr or run.stdout).strip().splitlines()[-_STDERR_TAIL:])
        raise RuntimeError(f"native servo: {Path(cc.split()[0]).name} failed (exit {run.returncode}) "
                           f"compiling {', '.join(s.name for s in c_files)}:\n{tail}")
    return out
