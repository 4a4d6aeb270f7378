"""The implementer's contract of ``sgcmg.sim`` (its module docstring): each site a plant state or a host touches.

Each test fails when one site of the list is missed: a state left out of the
divergence check, the integrators, the row readers, the saved signals or the FMU's
outputs; a State built from bare row indices outside ``plant.load_state``; a second
copy of the servo period's sequence outside ``kernel.servo_period``.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import sgcmg
from sgcmg.fmu.variables import output_variables
from sgcmg.params.array import array_from_document
from sgcmg.sim.array_engine import pack_array
from sgcmg.sim.failure import stop_description
from sgcmg.sim.integrators import _axpy, heun_step, rk4_step
from sgcmg.sim.kernel import packed, save_sample
from sgcmg.sim.layout import NC, NS, NX, SIG, SIGNAL_NAMES, STATE, STATE_NAMES, STATUS_NONFINITE, State
from sgcmg.sim.pack import initial_controller, initial_state, pack_params
from sgcmg.sim.plant import cogging_reference, load_state, plant_rhs, state_is_finite, store_state
from sgcmg.sim.stepper import Stepper

SIM = Path(sgcmg.__file__).resolve().parent / "sim"

#: A state with a distinct value in each field (none zero, so a field read from the wrong place shows).
DISTINCT = State(*(0.1 * (k + 1) + 0.01 * k * k for k in range(NX)))


def _q(name="seed-harmonic"):
    return packed(pack_params(sgcmg.preset(name)))


def test_the_state_layout_is_one_list_of_names():
    assert STATE_NAMES == State._fields and NX == len(STATE_NAMES)
    assert tuple(STATE) == tuple(range(NX))
    assert initial_state(sgcmg.preset("seed-harmonic")).shape == (NX,)


def test_load_and_store_state_put_every_field_in_its_column():
    row = np.array([10.0 + k for k in range(NX)])
    x = load_state(row)
    for name in STATE_NAMES:
        assert getattr(x, name) == row[getattr(STATE, name)], name
    out = np.full(NX, np.nan)
    store_state(out, DISTINCT)
    assert [out[getattr(STATE, n)] for n in STATE_NAMES] == list(DISTINCT)


@pytest.mark.parametrize("name", STATE_NAMES)
def test_the_divergence_check_sees_every_state(name):
    assert state_is_finite(DISTINCT)
    assert not state_is_finite(DISTINCT._replace(**{name: math.nan})), name
    assert not state_is_finite(DISTINCT._replace(**{name: math.inf})), name


@pytest.mark.parametrize("preset", ["seed-harmonic", "seed-direct"])
def test_the_plant_gives_every_state_a_rate_and_the_integrators_step_every_state(preset):
    q = _q(preset)
    x = DISTINCT._replace(i_d=0.02, i_q=0.3, motor_speed=0.5, gimbal_rate=0.01, dahl_torque=0.001)
    if preset == "seed-direct":
        x = x._replace(motor_angle=x.gimbal_angle, motor_speed=x.gimbal_rate)
    ref = cogging_reference(x, q)
    k = plant_rhs(x, 1.0, 2.0, 0.05, q, ref)
    assert isinstance(k, tuple) and len(k) == NX
    assert k.gimbal_angle == x.gimbal_rate                     # kinematics: the angles' rates are the speeds
    assert k.motor_angle == (x.motor_speed if preset == "seed-harmonic" else x.gimbal_rate)

    # _axpy, field by field.
    y = _axpy(x, DISTINCT, 0.5)
    for name in STATE_NAMES:
        assert getattr(y, name) == pytest.approx(getattr(x, name) + 0.5 * getattr(DISTINCT, name), rel=1e-15), name

    # RK4 and Heun against the same schemes written over arrays: a field left out or put in another's place differs.
    h = 1e-5
    arr = lambda s: np.array(s, dtype=float)  # noqa: E731
    f = lambda s: arr(plant_rhs(State(*s), 1.0, 2.0, 0.05, q, ref))  # noqa: E731
    x0 = arr(x)
    k1 = f(x0)
    k2 = f(x0 + 0.5 * h * k1)
    k3 = f(x0 + 0.5 * h * k2)
    k4 = f(x0 + h * k3)
    want = x0 + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    np.testing.assert_allclose(arr(rk4_step(x, 1.0, 2.0, 0.05, q, h, ref)), want, rtol=1e-12, atol=1e-15)
    k2 = f(x0 + h * k1)
    want = x0 + 0.5 * h * (k1 + k2)
    np.testing.assert_allclose(arr(heun_step(x, 1.0, 2.0, 0.05, q, h, ref)), want, rtol=1e-12, atol=1e-15)


def test_every_state_is_a_saved_signal_and_an_fmu_output():
    p = sgcmg.preset("seed-harmonic")
    q = packed(pack_params(p))
    o = np.full(NS, np.nan)
    c = initial_controller(p, initial_state(p))
    save_sample(o, DISTINCT, c, q, 0.0, cogging_reference(DISTINCT, q))
    outputs = {v.name for v in output_variables()}
    for name in STATE_NAMES:
        assert name in SIGNAL_NAMES, f"plant state {name!r} has no saved signal"
        assert o[getattr(SIG, name)] == getattr(DISTINCT, name), name
        assert name in outputs, f"plant state {name!r} is not an FMU output"


def test_the_hosts_carry_whole_states():
    p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.duration": 0.01})
    st = Stepper(p)
    st.advance(7, 0.01)
    s = st.get_state()
    assert len(s.x) == NX and len(s.c) == NC
    ap = array_from_document({"manoeuvre": {"kind": "slew", "axis": [0.0, 0.0, 1.0], "angle_deg": 1.0,
                                            "time": 1.0, "duration": 2.0}})
    X = pack_array(ap)["X"]
    assert X.shape[1] == NX
    report = stop_description(p, STATUS_NONFINITE, list(DISTINCT), 0.0)
    assert all(f"{name}=" in report for name in STATE_NAMES), report


def _functions(path: Path):
    """(function name, its node) of every function in the module at path, nested ones included."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            yield node.name, node


def _calls(node, names):
    return [n for n in ast.walk(node)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in names]


def test_states_are_built_from_rows_only_by_load_state():
    """A State built from literal row indices (``State(xs[0], ...)``) anywhere but plant.load_state would miss a
    new state's column without failing; every State(...) call gives all NX fields."""
    for path in sorted(SIM.glob("*.py")):
        for fname, fn in _functions(path):
            for call in _calls(fn, {"State"}):
                if any(isinstance(a, ast.Starred) for a in call.args):
                    continue
                where = f"{path.name}:{call.lineno} ({fname})"
                assert len(call.args) + len(call.keywords) == NX, where
                from_row = any(isinstance(a, ast.Subscript) for a in call.args)
                assert not from_row or (path.name, fname) == ("plant.py", "load_state"), where


def test_the_servo_sequence_is_written_once():
    """Only kernel.servo_period calls the speed loop, the current loop and the plant's tick, and only
    servo_period and the stepper's input hold take the inputs into the controller state."""
    allowed = {"speed_loop": {("kernel.py", "servo_period")}, "current_loop": {("kernel.py", "servo_period")},
               "advance_tick": {("kernel.py", "servo_period")},
               "hold_inputs": {("kernel.py", "servo_period"), ("stepper.py", "_hold_inputs_at")}}
    seen = {name: set() for name in allowed}
    for path in sorted(SIM.glob("*.py")):
        for fname, fn in _functions(path):
            for call in _calls(fn, set(allowed)):
                seen[call.func.id].add((path.name, fname))
    assert seen == allowed
    # Nothing else writes the held inputs: the base-coupling torque is computed only by hold_inputs.
    for path in sorted(SIM.glob("*.py")):
        for fname, fn in _functions(path):
            if _calls(fn, {"base_coupling_torque"}):
                assert (path.name, fname) == ("kernel.py", "hold_inputs"), f"{path.name}: {fname}"


def test_the_one_rk4_scheme_is_fourth_order_exact_on_a_linear_system():
    """integrators.rk4_scheme (the plant's and the body's RK4) on ẋ = λ·x, with the input λ given at the
    step's start, middle and end: one step multiplies x by 1 + z + z²/2 + z³/6 + z⁴/24, z = λ·h."""
    from sgcmg._jit import inline
    from sgcmg.sim.integrators import rk4_scheme

    @inline
    def rate(x, _p, lam):
        return (lam * x[0], 2.0 * lam * x[1])

    @inline
    def axpy(x, k, f):
        return (x[0] + f * k[0], x[1] + f * k[1])

    @inline
    def combine(x, k1, k2, k3, k4, h6):
        return (x[0] + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
                x[1] + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]))

    step = rk4_scheme(rate, axpy, combine)
    lam, h = -3.0, 0.1
    y = step((1.0, 1.0), h, 0.0, lam, lam, lam)
    for got, z in zip(y, (lam * h, 2.0 * lam * h)):
        assert got == pytest.approx(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, rel=1e-14)
    # Inputs that vary over the step are taken at the start (k1), middle (k2, k3) and end (k4).
    y = step((1.0, 0.0), 1.0, 0.0, 0.0, 0.0, 1.0)
    assert y[0] == pytest.approx(1.0 + (1.0 / 6.0) * 1.0, rel=1e-15)  # only k4 = λ_end·(x + h·k3) = 1 counts


def test_every_layout_is_packed_by_name_and_a_missing_or_extra_name_is_refused():
    """sim.layout.pack_named packs the servo's and the array's layouts: each value lands in its named column,
    and a name the layout lacks or a field the values lack stops the packing, naming both."""
    import numpy as np

    from sgcmg.params.array import array_from_document
    from sgcmg.sim.array_engine import pack_array, unit_inertias
    from sgcmg.sim.array_layout import BODY, GEO, BodyParams
    from sgcmg.sim.layout import pack_named

    values = {name: float(i) for i, name in enumerate(BodyParams._fields)}
    assert pack_named(BodyParams, values, "test").tolist() == list(range(len(BodyParams._fields)))
    with pytest.raises(KeyError, match=r"missing \['period'\]"):
        pack_named(BodyParams, {k: v for k, v in values.items() if k != "period"}, "test")
    with pytest.raises(KeyError, match=r"not in the layout \['periods'\]"):
        pack_named(BodyParams, {**values, "periods": 1.0}, "test")
    ap = array_from_document({"array": {}, "spacecraft": {"inertia": [[8000.0, 1.0, 2.0], [1.0, 7000.0, 3.0],
                                                                       [2.0, 3.0, 5000.0]]},
                              "manoeuvre": {"kind": "hold", "duration": 1.0}})
    packed = pack_array(ap)
    G, B = packed["G"], packed["B"]
    inert = unit_inertias(ap.servos[0])
    assert G[0, GEO.h] == inert["h"] and G[0, GEO.j_m] == inert["j_m"] and G[0, GEO.ratio] == inert["ratio"]
    assert np.allclose(G[:, [GEO.g_x, GEO.g_y, GEO.g_z]], ap.geometry().gimbal)
    assert (B[BODY.jb_xx], B[BODY.jb_yy], B[BODY.jb_xy], B[BODY.jb_yz]) == (8000.0, 7000.0, 1.0, 3.0)
