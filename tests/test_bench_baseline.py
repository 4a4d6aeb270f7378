"""The plain-Python baseline of ``sgcmg bench`` simulates the same model as the kernel.

Not timed: only agreement is checked.  On these cases the two agree to about
1e-5 of each signal's peak with the kernel at its preset step (RK4, 50 µs),
and to about 1e-6 at a quarter of it; the tolerances below leave a factor of
about 100 for platform and solver differences.
"""

import numpy as np
import pytest

import sgcmg
from sgcmg.bench.baseline_python import simulate_baseline

#: Largest |kernel − baseline| allowed, as a fraction of the signal's peak |value|.
TOL = {"gimbal_rate": 1e-3, "motor_speed": 5e-3, "i_q": 1e-3, "u_q": 1e-3, "iq_ref": 1e-3, "dahl_torque": 1e-3}

IDEAL = {"sensors.motor_encoder_bits": 0, "sensors.gimbal_encoder_bits": 0, "solver.save_rate": 20000.0}


def _compare(p, duration, tol):
    kernel = sgcmg.simulate(p, duration)
    base = simulate_baseline(p, duration)
    assert base["ticks"] == kernel.stats["ticks"]
    for name, rel in tol.items():
        a, b = kernel[name], base["signals"][name]
        assert a.shape == b.shape, name
        scale = np.max(np.abs(a))
        assert scale > 0, name
        err = np.max(np.abs(a - b))
        assert err <= rel * scale, f"{name}: max |kernel - baseline| = {err:.3g}, peak {scale:.3g}"
    # i_d stays near 0 (i_d* = 0): compare it on the scale of i_q.
    assert np.max(np.abs(kernel["i_d"] - base["signals"]["i_d"])) <= 1e-3 * np.max(np.abs(kernel["i_q"]))
    return kernel, base


@pytest.mark.parametrize("preset", ["seed-harmonic", "seed-direct"])
def test_baseline_matches_kernel_constant_ideal_encoders(preset):
    p = sgcmg.with_overrides(sgcmg.preset(preset), {"scenario.name": "constant", **IDEAL})
    _compare(p, 0.05, TOL)


def test_baseline_matches_kernel_at_quarter_step_closer():
    """With the kernel's step cut to a quarter both converge on the same solution."""
    p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": "constant", **IDEAL})
    _compare(sgcmg.with_overrides(p, {"solver.substeps": 4}), 0.05, {k: v / 10 for k, v in TOL.items()})


def test_baseline_matches_kernel_sine_quantised_encoders():
    """Sine command with the preset's quantised encoders: the same counts, the same controller path."""
    p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": "sine", "solver.save_rate": 20000.0})
    _compare(p, 0.05, TOL)


def _imported_modules(source: str, package: str) -> set[str]:
    """Every module and name ``source`` imports, in any form and anywhere (also inside functions)."""
    import ast

    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            stem = ".".join(x for x in (base, node.module) if x)
            imported.add(stem)
            imported.update(f"{stem}.{a.name}" for a in node.names)
    return imported


def test_import_collector_sees_every_form_of_import():
    src = ("import numpy as np\nfrom ..sim import kernel\nfrom . import baseline_numba\n"
           "def f():\n    import sgcmg  # inside a function\n    return sgcmg\n")
    assert _imported_modules(src, "sgcmg.bench") >= {"numpy", "sgcmg", "sgcmg.sim.kernel",
                                                     "sgcmg.bench.baseline_numba"}


def test_baseline_does_not_use_the_kernel():
    """The baseline imports none of the kernel's modules or laws (any form of import, anywhere in the file)."""
    import sgcmg.bench.baseline_python as b

    imported = _imported_modules(open(b.__file__, encoding="utf-8").read(), "sgcmg.bench")
    forbidden = {"sgcmg", "sgcmg.api", "sgcmg.sim.kernel", "sgcmg.sim.plant", "sgcmg.sim.integrators",
                 "sgcmg.sim.controllers", "sgcmg.sim.feedforward", "sgcmg.sim.engine", "sgcmg.models.friction",
                 "sgcmg.models.harmonic_drive", "sgcmg.models.pmsm", "sgcmg.models.gimbal", "numba"}
    assert imported and not imported & forbidden, imported & forbidden


@pytest.mark.parametrize("preset, scenario", [("seed-harmonic", "constant"), ("seed-harmonic", "sine"),
                                              ("seed-direct", "constant")])
def test_numba_baseline_matches_kernel(preset, scenario):
    """The independent numba implementation follows the kernel: same model, same ticks, the presets'
    quantised encoders.  Its cogging is a full sine per stage and its RK4 runs without fused
    multiply-adds, so the two agree to rounding at first and to ~1e-6 of each signal's peak after
    0.2 s (measured below 1e-7; encoder-count flips can widen it)."""
    from sgcmg.bench.baseline_numba import simulate_numba_baseline

    p = sgcmg.with_overrides(sgcmg.preset(preset), {"scenario.name": scenario, "solver.save_rate": 20000.0})
    kernel = sgcmg.simulate(p, 0.2)
    base = simulate_numba_baseline(p, 0.2)
    assert base["ticks"] == kernel.stats["ticks"]
    for name in ("gimbal_rate", "motor_speed", "i_q", "u_q", "iq_ref"):
        a, b = kernel[name], base["signals"][name]
        assert a.shape == b.shape, name
        assert np.max(np.abs(a - b)) <= 1e-4 * np.max(np.abs(a)), name


def test_numba_baseline_does_not_use_the_kernel():
    """It may read the parameter set and the scenario tables, nothing of the kernel or its laws."""
    import sgcmg.bench.baseline_numba as b

    imported = _imported_modules(open(b.__file__, encoding="utf-8").read(), "sgcmg.bench")
    packages = {m for m in imported if m.startswith("sgcmg")}
    allowed = ("sgcmg.params", "sgcmg.sim.scenarios", "sgcmg.bench.baseline_python")
    assert packages and all(m.startswith(allowed) for m in packages), packages
