"""The one place that decides how sgcmg's kernels are compiled.

``NUMBA_DISABLE_JIT=1`` turns every kernel into plain Python (for debugging and
coverage).  Compiled kernels are cached on disk so a new process loads them
instead of compiling again.  Numba checks a cached kernel only against the
file that defines it, not against the laws it inlines from other files, so
the cache lives in a folder named after a hash of the kernel's sources
(``models/``, ``sim/kernel.py``, ``sim/layout.py``, this file): any edit there
gives a fresh cache.  ``NUMBA_CACHE_DIR`` still wins if set.
"""

import hashlib
import os
from pathlib import Path

import numba


def _cache_dir() -> str:
    package = Path(__file__).resolve().parent
    digest = hashlib.sha1(numba.__version__.encode())
    for path in [package / "_jit.py", *sorted((package / "models").glob("*.py")),
                 package / "sim" / "kernel.py", package / "sim" / "layout.py"]:
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sgcmg"
    here = root / f"numba-{digest.hexdigest()[:16]}"
    if not here.exists():
        _drop_stale(root)
    return str(here)


def _drop_stale(root: Path, max_age_s: float = 7 * 86400) -> None:
    """Remove caches of other kernel versions unused for a week (best effort)."""
    import shutil
    import time

    for old in root.glob("numba-*"):
        try:
            if time.time() - old.stat().st_mtime > max_age_s:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = _cache_dir()

#: The one floating-point licence the kernels take: a·b + c may become one fused
#: multiply-add, rounded once instead of twice (at least as accurate, and about
#: 12 % off an RK4 tick).  Nothing that changes values beyond rounding (no
#: reassociation, approximate functions or "no NaN" assumptions, which would
#: break the divergence checks).
FASTMATH = {"contract"}

#: Small physical laws and the right-hand side, inlined at the numba IR level
#: into their caller: numba does not inline across separately compiled
#: functions, and a call per law per RK stage costs more than the law itself.
law = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FASTMATH)

#: Blocks of the tick loop (an integrator step, a controller update): called,
#: not inlined, which keeps compile time to seconds at a call per tick.
block = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)

#: Entry points called from Python.  They release the GIL, so the engine runs
#: slices of a batch on plain threads, one per core (no numba threading layer,
#: which keeps the kernels safe inside Dask worker processes).
batch_kernel = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
