"""The compile layer: the cache check that decides whether a run announces a compile."""

import os
import subprocess
import sys
import textwrap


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
