"""Result folders that appear only when complete: staging, atomic rename, JSON without NaN.

A command writes into ``.<out>.partial-<pid>`` beside its output folder and
renames it into place at the end, so an interrupted run leaves nothing that
looks finished (:func:`staged_output`): run, paper, identify and experiment write their folders so.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
from collections.abc import Iterator
from pathlib import Path

__all__ = ["InputError", "prepare_output", "commit_output", "staged_output", "write_json"]


class InputError(Exception):
    """Bad command-line input (exit 2)."""


#: What ``sgcmg run`` writes; ``--overwrite`` replaces only a folder holding nothing else.
_OUTPUT_MARKER = ".sgcmg-output"
_OUTPUT_SUFFIXES = (".toml", ".json", ".csv", ".parquet", ".png", ".html")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def _remove_stale(out: Path) -> None:
    """Remove staging (``.<out>.partial-<pid>``) and replaced (``.<out>.old-<pid>``) folders of dead runs."""
    for kind in ("partial", "old"):
        for leftover in out.parent.glob(f".{out.name}.{kind}-*"):
            pid = leftover.name.rsplit("-", 1)[-1]
            if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)) and leftover.is_dir():
                shutil.rmtree(leftover, ignore_errors=True)


def _foreign_entries(out: Path) -> list[str]:
    """Entries of ``out`` that sgcmg would not have written there."""
    entries = list(out.iterdir())
    if any(e.name == _OUTPUT_MARKER for e in entries):
        return []
    return sorted(e.name for e in entries if not (e.is_file() and e.suffix in _OUTPUT_SUFFIXES))


def prepare_output(out: Path, overwrite: bool) -> Path:
    """A fresh staging folder beside ``out``; the caller renames it into place when complete.

    Refuses (exit 2) a non-empty ``out`` without ``overwrite``, and even with
    it a folder that holds files sgcmg did not write, the current folder or
    one of its parents.  Staging folders left by killed runs are removed.
    """
    real = out.resolve()
    if real == Path(real.anchor) or real == Path.cwd() or real in Path.cwd().parents:
        raise InputError(f"--out {out}: is the current folder, one of its parents or the root; "
                         f"choose a folder of its own, e.g. --out out/run")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise InputError(f"--out {out}: folder exists and is not empty; pass --overwrite to replace it")
        foreign = _foreign_entries(out)
        if foreign:
            shown = ", ".join(repr(n) for n in foreign[:3]) + (" ..." if len(foreign) > 3 else "")
            raise InputError(f"--out {out}: holds files sgcmg did not write ({shown}); refusing to replace it "
                             f"even with --overwrite; choose another folder")
    _remove_stale(real)
    stage = real.parent / f".{real.name}.partial-{os.getpid()}"
    if stage.exists():
        shutil.rmtree(stage)
    try:
        stage.mkdir(parents=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the output folder ({exc.strerror})") from None
    (stage / _OUTPUT_MARKER).write_text("written by sgcmg; --overwrite may replace this folder\n", encoding="utf-8")
    return stage


def commit_output(stage: Path, out: Path) -> None:
    """Rename the finished ``stage`` to ``out`` (replacing an old result); signals wait until it is done."""
    out = out.resolve()
    blocked = {signal.SIGINT, signal.SIGTERM} | ({signal.SIGHUP} if hasattr(signal, "SIGHUP") else set())
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, blocked) if hasattr(signal, "pthread_sigmask") else None
    try:
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            if old.exists():
                shutil.rmtree(old)
            out.rename(old)
            stage.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            stage.rename(out)
    finally:
        if old_mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


@contextlib.contextmanager
def staged_output(out: Path, overwrite: bool) -> Iterator[Path]:
    """The staging folder of ``out`` (:func:`prepare_output`) for the block to write into: renamed to
    ``out`` when the block completes (:func:`commit_output`), removed when it raises or is interrupted."""
    stage = prepare_output(out, overwrite)
    try:
        yield stage
        commit_output(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def _finite_json(value):
    """``value`` with every non-finite float replaced by None (JSON has no inf or NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_json(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:  # numpy scalars
        return _finite_json(value.item())
    return value


def write_json(path: Path, obj) -> None:
    """Write ``obj`` as JSON; non-finite numbers become null."""
    path.write_text(json.dumps(_finite_json(obj), indent=2, allow_nan=False) + "\n", encoding="utf-8")
