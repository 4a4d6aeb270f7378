"""The compile layer: the cache check that decides whether a run announces a compile."""

import os
import subprocess
import sys
import textwrap

import pytest


def test_is_cached_reads_the_cache_index(tmp_path):
    """False before the first compile, True in a later process, False again for other argument types."""
    (tmp_path / "tiny.py").write_text("from sgcmg._jit import block\n\n\n@block\ndef twice(x):\n    return 2 * x\n",
                                      encoding="utf-8")
    code = textwrap.dedent("""
        import sys
        from sgcmg._jit import is_cached
        from tiny import twice
        before = is_cached(twice, (1.0,))
        twice(1.0)
        print(before, is_cached(twice, (1,)))
    """)
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))}

    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                           env={**os.environ, **env}) for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert [r.stdout.split() for r in runs] == [["False", "False"], ["True", "False"]]


def test_importing_sgcmg_compiles_nothing(tmp_path):
    """A fresh process with an empty cache compiles nothing at import, the laws' ufuncs included (built at
    their first call): a run that never calls them does not pay for them."""
    code = textwrap.dedent("""
        from numba.core import event
        with event.install_recorder("numba:compile") as rec:
            import sgcmg
            import sgcmg.analysis.steady
            import sgcmg.sim.records
            import sgcmg.studies.identify
        print(sorted({ev.data["dispatcher"].py_func.__qualname__ for _, ev in rec.buffer}))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                       env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[]"]


def test_the_array_entry_point_of_a_law_is_a_compiled_ufunc_of_the_same_law():
    # _jit.vectorized: numba's vectorize of the law's own source (a ufunc, its element loop compiled), not
    # NumPy's vectorize (a Python loop); element by element it is the scalar law to the bit, and it broadcasts.
    import numpy as np

    from sgcmg.models.friction import stribeck_torque, stribeck_torque_array
    from sgcmg.models.gimbal import base_coupling_torque, base_coupling_torque_array

    assert isinstance(getattr(stribeck_torque_array, "ufunc", None), np.ufunc)
    rng = np.random.default_rng(3)
    w = rng.normal(0.0, 0.5, (4, 50))
    got = stribeck_torque_array(w, 0.1, 0.05, 20.0, 2.0, 0.3, 100.0)
    assert got.shape == w.shape
    assert got.tolist() == [[stribeck_torque(v, 0.1, 0.05, 20.0, 2.0, 0.3, 100.0) for v in row] for row in w]
    delta = rng.uniform(-3.0, 3.0, 20)
    wx = rng.normal(0.0, 0.01, (3, 1))
    got = base_coupling_torque_array(delta, wx, 0.004, 0.0, 1.2, 0.4, 50.0)
    assert got.shape == (3, 20)
    assert got[2, 7] == base_coupling_torque(delta[7], wx[2, 0], 0.004, 0.0, 1.2, 0.4, 50.0)


def _kernels():
    """Every compiled function of the kernel packages (models, control, sim), by qualified name."""
    import importlib
    import pkgutil

    import numba
    from numba.core.registry import CPUDispatcher

    import sgcmg

    if numba.config.DISABLE_JIT:
        pytest.skip("NUMBA_DISABLE_JIT: no dispatchers")
    found = {}
    for info in pkgutil.walk_packages(sgcmg.__path__, "sgcmg."):
        if info.name.split(".")[1] not in ("models", "control", "sim"):
            continue
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.py_func.__module__ == info.name:
                found[f"{info.name}.{name}"] = value
    return found


def test_every_kernel_states_whether_llvm_inlines_it():
    # Numba hands an unstated forceinline down from the function it compiles to the functions compiled on
    # the way: a block first compiled inside an inlined block would become inlined too, by the order of
    # compilation.  Every kernel decorator of sgcmg._jit states it.
    kernels = _kernels()
    assert len(kernels) > 50
    unstated = sorted(name for name, d in kernels.items() if "forceinline" not in d.targetoptions)
    assert not unstated, unstated
    inlined = sorted(name for name, d in kernels.items() if d.targetoptions["forceinline"])
    assert inlined == ["sgcmg.sim.integrators.advance_tick", "sgcmg.sim.kernel.servo_period"]


def test_a_block_compiled_inside_an_inlined_block_stays_a_called_block(tmp_path):
    """The inlined block is inlined by LLVM (its declaration always-inline); the block it compiles on the way,
    and a plain numba function compiled there, show what the explicit option prevents."""
    (tmp_path / "nested.py").write_text(textwrap.dedent("""
        import numba
        from sgcmg._jit import block, inlined_block

        @block
        def stated(x):
            return 2.0 * x

        @numba.njit
        def unstated(x):
            return 3.0 * x

        @inlined_block
        def outer(x):
            return stated(x) + unstated(x)
    """), encoding="utf-8")
    code = textwrap.dedent("""
        from nested import outer, stated, unstated
        assert outer(1.0) == 5.0
        print(*(next(iter(f.overloads.values())).fndesc.inline for f in (outer, stated, unstated)))
    """)
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                       env={**os.environ, **env})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "False", "True"]


@pytest.mark.slow
def test_a_run_and_an_array_share_one_compiled_servo_period(tmp_path):
    """From an empty cache: a single run and an array compile the servo period, and every other kernel, once,
    for the same argument types (a literal argument would type a second one), and only the inlined blocks
    are inlined by LLVM."""
    code = textwrap.dedent("""
        import sgcmg
        from sgcmg.params.array import array_from_document
        from sgcmg.sim import controllers, integrators, kernel
        sgcmg.simulate("seed-harmonic", 0.05)
        sgcmg.simulate_array(array_from_document({"array": {}, "manoeuvre": {"kind": "hold", "duration": 0.5}}))
        print(len(kernel.servo_period.overloads))
        for f in (kernel.servo_period, integrators.advance_tick, controllers.speed_loop, kernel.save_sample):
            print(f.__name__, *(cres.fndesc.inline for cres in f.overloads.values()))
        import importlib, pkgutil
        from numba.core.registry import CPUDispatcher
        twice = set()
        for info in pkgutil.walk_packages(sgcmg.__path__, "sgcmg."):
            if info.name.split(".")[1] in ("models", "control", "sim"):
                for name, f in vars(importlib.import_module(info.name)).items():
                    if isinstance(f, CPUDispatcher) and len(f.overloads) > 1:
                        twice.add(name)
        print("compiled twice:", *sorted(twice))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                       env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["1", "servo_period True", "advance_tick True", "speed_loop False",
                                     "save_sample False", "compiled twice:"]
