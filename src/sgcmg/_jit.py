"""The one place that decides how sgcmg's kernels are compiled.

* ``NUMBA_DISABLE_JIT=1`` turns every kernel into plain Python (for debugging
  and coverage).
* Compiled kernels are cached on disk, in a folder named after a hash of every
  source file the kernels are built from (``models/``, ``control/``, ``sim/``,
  this file), of numba's version and of the compile target, so an edit, an
  upgrade or another target gives a fresh cache and a reinstall of the same
  sources keeps it.  ``NUMBA_CACHE_DIR`` still wins if set.
* The compile target is chosen here, not left to the machine: see
  :data:`TARGET`.

Five decorators, by role, and :func:`vectorized`, the array entry point of a law:

``law``
    a small physical or control law on scalars (friction, PMSM, flexspline,
    filters).  Compiled once; LLVM inlines it where it is called, which costs
    nothing at compile time.
``inline``
    a composition over the packed parameter tuple (the plant's right-hand
    side, an integrator step).  Inlined at numba's IR level: a tuple of a
    hundred parameters passed by value to a call would cost more than the
    work.  IR inlining copies the callee's whole IR at each call site, and
    again at each enclosing level that is inlined too, so it is kept below
    the inlined blocks.
``inlined_block``
    a large composition over the packed tuple that hosts call (the servo
    period, the plant over one tick).  Compiled once, as a block is, and
    inlined by LLVM into each caller (numba's ``forceinline``): the packed
    tuple costs nothing to pass, and the IR is built and typed once instead
    of being copied into every caller.  With the servo period and the plant's
    tick IR-inlined, a first compile of a run took 33-47 s on the project's
    2-core machine; as inlined blocks, 17-26 s, with results the same bit for
    bit.
``block`` / ``batch_kernel``
    a block of the tick loop, called (a controller sample, a saved sample),
    and the entry points called from Python, which release the GIL so the
    engine can run slices of a batch on plain threads.  The two compile
    alike; the names say which role a function has.

Every decorator states ``forceinline``: numba hands an unstated one down from
the function being compiled to the functions it compiles on the way, so a
block first compiled inside an inlined block would be inlined or not by the
order of compilation.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path

import llvmlite.binding as ll
import numba
import numpy as np
from numba.core import caching
from numba.core.registry import cpu_target

__all__ = ["law", "inline", "inlined_block", "block", "batch_kernel", "vectorized", "is_cached", "load_announced",
           "FASTMATH", "TARGET", "target_info"]


def _choose_target() -> dict:
    """The compile target: x86-64-v3 (AVX2 + FMA, generic tuning) on every x86 machine that has it.

    LLVM's own choice, the host CPU, gives each machine its own code, scheduled
    for that CPU's model, and its speed then varies from model to model (a
    Skylake-SP Xeon has been measured 2-4 times slower than an AMD EPYC with
    the host target; benchmarks/README.md).  One explicit target gives the
    same code, the same speed class and the same floating-point results on
    every modern x86 machine, Intel and AMD.  A user's ``NUMBA_CPU_NAME`` wins
    (``host`` for LLVM's own choice); other architectures (arm64) keep the host target.
    """
    host = ll.get_host_cpu_name()
    if numba.config.CPU_NAME == "host":  # LLVM's own choice for this CPU, name and features
        numba.config.CPU_NAME = None
        numba.config.CPU_FEATURES = None
        return {"name": host, "features": "host", "host": host, "chosen_by": "NUMBA_CPU_NAME=host"}
    if numba.config.CPU_NAME is not None:
        return {"name": numba.config.CPU_NAME, "features": numba.config.CPU_FEATURES or "host",
                "host": host, "chosen_by": "NUMBA_CPU_NAME"}
    feats = ll.get_host_cpu_features()
    wanted = ("avx", "avx2", "fma", "bmi", "bmi2", "f16c", "lzcnt", "movbe")
    if all(feats.get(f, False) for f in wanted):
        numba.config.CPU_NAME = "x86-64-v3"
        numba.config.CPU_FEATURES = ""
        return {"name": "x86-64-v3", "features": "implied by the name", "host": host, "chosen_by": "sgcmg"}
    return {"name": host, "features": "host", "host": host, "chosen_by": "host (no AVX2/FMA)"}


#: The compile target: ``name`` (LLVM CPU), ``features``, ``host`` (LLVM's name for this CPU), ``chosen_by``.
TARGET = _choose_target()


def target_info() -> dict:
    """The compile target and the codegen numba actually uses (for the benchmark and bug reports)."""
    triple, cpu, features = cpu_target.target_context.codegen().magic_tuple()
    return {**TARGET, "triple": triple, "codegen_cpu": cpu, "codegen_features": features or "(implied)"}


def _cache_dir() -> str:
    package = Path(__file__).resolve().parent
    digest = hashlib.sha1(f"{numba.__version__}|{TARGET['name']}|{TARGET['features']}".encode())
    sources = [package / "_jit.py"] + sorted(p for d in ("models", "control", "sim")
                                             for p in (package / d).rglob("*.py"))
    for path in sources:
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sgcmg"
    here = root / f"numba-{digest.hexdigest()[:16]}"
    if not here.exists():
        _drop_stale(root)
    return str(here)


def _drop_stale(root: Path, max_age_s: float = 7 * 86400) -> None:
    """Remove caches of other kernel versions unused for a week (best effort)."""
    for old in root.glob("numba-*"):
        try:
            if time.time() - old.stat().st_mtime > max_age_s:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


class _PackageCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """Caches of sgcmg's kernels in :func:`_cache_dir`, filed by module path inside the package.

    Numba files a cache under a hash of the source file's absolute path, so the
    same sources installed elsewhere (a new virtual environment) compile again;
    filed by the path inside the package, a reinstall finds its kernels.  Each
    entry still checks the source file's content hash and the compile target.
    """

    _root = Path(__file__).resolve().parent

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().relative_to(self._root).with_suffix("")
        self._cache_path = os.path.join(_CACHE_DIR, *rel.parts)

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            Path(py_file).resolve().relative_to(cls._root)
        except ValueError:
            return None
        return super().from_function(py_func, py_file)


if not os.environ.get("NUMBA_CACHE_DIR"):
    _CACHE_DIR = _cache_dir()
    # Numba's list of cache locators (numba.core.caching.CacheImpl); where a numba release
    # renames it, numba's own locator files the caches as before.
    _impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    if _impl is not None and isinstance(getattr(_impl, "_locator_classes", None), list):
        _impl._locator_classes.insert(0, _PackageCacheLocator)

#: The one floating-point licence the kernels take: a·b + c may become one fused
#: multiply-add, rounded once instead of twice (at least as accurate, and about
#: 12 % off an RK4 tick).  Nothing that changes values beyond rounding (no
#: reassociation, approximate functions or "no NaN" assumptions, which would
#: break the divergence checks).
FASTMATH = {"contract"}

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)

law = numba.njit(forceinline=False, **_OPTIONS)
inline = numba.njit(inline="always", forceinline=False, **_OPTIONS)
inlined_block = numba.njit(forceinline=True, **_OPTIONS)
block = numba.njit(forceinline=False, **_OPTIONS)
batch_kernel = numba.njit(forceinline=False, **_OPTIONS)


class _CompiledUfunc:
    """A law's compiled float64 ufunc, built (compiled, or loaded from the disk cache) at its first use.

    numba's ``vectorize`` with a signature compiles at once; built at import, the five ufuncs of the
    laws made a fresh process's import with an empty cache 1.47 s instead of 0.24 s (2-core machine),
    which a run, calling the scalar laws only, never needs.
    """

    def __init__(self, py_func):
        self._py_func = py_func
        self._signature = numba.float64(*([numba.float64] * py_func.__code__.co_argcount))
        self._built = None
        self._lock = threading.Lock()
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__doc__ = py_func.__doc__

    @property
    def ufunc(self) -> np.ufunc:
        """The NumPy ufunc itself (built on first access)."""
        if self._built is None:
            with self._lock:
                if self._built is None:
                    self._built = numba.vectorize([self._signature], cache=True, fastmath=FASTMATH)(self._py_func)
        return self._built.ufunc

    def __call__(self, *args, **kwargs):
        return self.ufunc(*args, **kwargs)


def vectorized(scalar_law):
    """The array entry point of a scalar law: a compiled NumPy ufunc of the law (broadcasting, any shape).

    One law, two entry points: the kernel calls the scalar law, analysis calls this on arrays; both
    compile the same source with the same options (numba's ``vectorize`` for float64, built at the first
    call and cached like the kernels), so the loop over the elements is compiled too.  With the JIT
    disabled it is NumPy's ``vectorize`` of the plain function.
    """
    if numba.config.DISABLE_JIT:
        return np.vectorize(scalar_law, otypes=[float])
    return _CompiledUfunc(getattr(scalar_law, "py_func", scalar_law))


def is_cached(kernel, args) -> bool | None:
    """Whether the disk cache holds ``kernel`` compiled for the types of ``args``; None when it cannot tell.

    Reads the cache index only (no load).  It relies on numba's cache internals
    (``Cache._index_key``, the index file); where a release changes them the
    answer is None and callers fall back to timing the load.
    """
    try:
        sig = tuple(kernel.typeof_pyval(a) for a in args)
        cache = kernel._cache
        return cache._index_key(sig, kernel.targetctx.codegen()) in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - any change in numba's internals means "cannot tell"
        return None


def load_announced(kernel, args, say: Callable[[str], None] | None, notice: str, name: str,
                   after_s: float = 1.0) -> float:
    """Call ``kernel(*args)`` once, so that it is loaded or compiled; returns the seconds it took.

    ``say`` receives ``notice`` before a compile (the cache index shows whether one is needed; where it
    cannot tell, once loading has taken ``after_s`` seconds), and a line naming ``name`` with the time
    once the kernel is ready.
    """
    cached = is_cached(kernel, args) if say is not None else True
    timer = None
    if cached is False:
        say(notice)
    elif cached is None:
        timer = threading.Timer(after_s, say, args=(notice,))
        timer.start()
    t0 = time.perf_counter()
    try:
        kernel(*args)
    finally:
        if timer is not None:
            timer.cancel()
    elapsed = time.perf_counter() - t0
    if cached is False or (cached is None and elapsed > after_s):
        say(f"{name} ready after {elapsed:.0f} s; it is cached, so later runs start at once")
    return elapsed
