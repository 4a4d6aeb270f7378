"""The native (C99) servo against the numba kernel it ports: the same packed arrays in, the same run out.

The library is built once per session from the sources :func:`sgcmg.fmu.cgen.write_sources` writes
(the generated layout header and the hand-written C), with :func:`sgcmg.fmu.cbuild.compile_library`,
and called through ctypes.  Each case packs P, X and C with :mod:`sgcmg.sim.pack` and the inputs with
:class:`sgcmg.sim.scenarios.Scenario` as a run does, gives identical copies to ``run_cases`` and to
``sgcmg_run_case``, and compares every saved signal, the final plant and controller state and the
status row.

Tolerances.  The numba kernel lets LLVM fuse ``a*b + c`` (fastmath ``contract``) and the C does not
(``-ffp-contract=off``), so the two differ by rounding, about 1e-16 relative per operation.  Over a
short horizon (0.2 s, before the bearing's stick-slip amplifies rounding) the saved signals agree to
1e-9 of each signal's peak; over a longer run the metrics of :func:`sgcmg.analysis.metrics.compute_metrics`
agree to 1e-6 relative.  Counters (saturation, sticking) and the status row must be equal.
"""

from __future__ import annotations

import ctypes
import math
import platform
import re
import subprocess

import numpy as np
import pytest

from sgcmg.analysis.metrics import compute_metrics
from sgcmg.control.filters import notch_biquad
from sgcmg.fmu.cbuild import CompilerMissing, compile_library, find_compiler
from sgcmg.fmu.cgen import NATIVE_DIR, layout_header, write_sources
from sgcmg.models import friction, gimbal, harmonic_drive, pmsm, sensors
from sgcmg.models.sensors import quantise
from sgcmg.params import preset, with_overrides
from sgcmg.sim import layout
from sgcmg.sim.array_kernel import gimbal_accelerations
from sgcmg.sim.engine import schedule
from sgcmg.sim.kernel import ANCHOR_SPEED_SAMPLES, run_cases
from sgcmg.sim.layout import CTRL, NC, NP, NS, NSTATUS, NX, PARAM, SIG, SIGNAL_NAMES
from sgcmg.sim.pack import initial_controller, initial_state, pack_params
from sgcmg.sim.scenarios import Scenario
from sgcmg.sim.stepper import _hold_inputs_at, _signals_at

#: Short horizon of the golden-signal comparison, s, and the tolerance relative to each signal's peak.
SHORT = 0.2
SIGNAL_RTOL = 1e-9
#: The final controller and plant state: relative to the value, with an absolute floor relative to the
#: column's scale (a state that crosses zero has no relative digits there).
STATE_RTOL = 1e-9
#: Metrics of the longer run, relative.
METRIC_RTOL = 1e-6

#: Controller columns that count events: equal in both, not close.
COUNTERS = ("volt_sat_ticks", "cur_sat_samples", "int_clamp_samples", "stick_events", "stick_samples", "stuck",
            "ff_started", "tick")

_VP = ctypes.c_void_p


@pytest.fixture(scope="session")
def native(tmp_path_factory):
    """The native servo library, built once for the session (skipped without a C compiler)."""
    if find_compiler() is None:
        pytest.skip("no C compiler ($CC, cc, gcc or clang) to build the native servo")
    folder = tmp_path_factory.mktemp("native")
    try:
        path = compile_library(write_sources(folder / "sources"), folder / "libsgcmg_servo.so")
    except CompilerMissing as exc:
        pytest.skip(str(exc))
    lib = ctypes.CDLL(str(path))
    lib.sgcmg_run_case.argtypes = [_VP, _VP, _VP, _VP, _VP, _VP, ctypes.c_int64, _VP, _VP]
    lib.sgcmg_run_case.restype = ctypes.c_int
    lib.sgcmg_signals.argtypes = [_VP, _VP, _VP, _VP]
    lib.sgcmg_signals.restype = None
    d = ctypes.c_double
    lib.sgcmg_hold_inputs.argtypes = [_VP, _VP, _VP, d, d, d, d, d]
    lib.sgcmg_hold_inputs.restype = None
    lib.sgcmg_gimbal_accelerations.argtypes = [_VP, _VP, _VP, _VP]
    lib.sgcmg_gimbal_accelerations.restype = None
    lib.sgcmg_supported.argtypes = [_VP, ctypes.c_char_p, ctypes.c_int]
    lib.sgcmg_supported.restype = ctypes.c_int
    return lib


@pytest.fixture(scope="session")
def laws(tmp_path_factory):
    """The native servo built with its laws exported (``SGCMG_EXPORT_LAWS``), for law-by-law tests."""
    if find_compiler() is None:
        pytest.skip("no C compiler ($CC, cc, gcc or clang) to build the native servo")
    folder = tmp_path_factory.mktemp("native_laws")
    path = compile_library(write_sources(folder / "sources"), folder / "libsgcmg_laws.so",
                           defines=("SGCMG_EXPORT_LAWS",))
    return ctypes.CDLL(str(path))


def _ptr(a):
    return None if a is None else a.ctypes.data


class Case:
    """One servo packed as a run packs it, with its input tables over ``duration`` seconds."""

    def __init__(self, p, duration, injection=None):
        sched = schedule(p, duration)
        self.params = p
        self.n_ticks = sched["n_ticks"]
        self.save_div = sched["save_div"]
        sc = Scenario.from_params(p.scenario, p.setup.mode)
        t_spd = np.arange(self.n_ticks // sched["speed_div"]) * sched["speed_div"] * sched["dt"]
        self.cmd = np.ascontiguousarray(sc.command(t_spd), dtype=float)
        self.base = np.ascontiguousarray(sc.base(t_spd)) if sc.moving_base else None
        self.inj = None if injection is None else np.ascontiguousarray(injection(t_spd), dtype=float)
        self.P = pack_params(p, 0, 0 if self.base is not None else -1, 0 if self.inj is not None else -1)
        self.X = initial_state(p)
        self.C = initial_controller(p, self.X)

    def run_numba(self):
        """(out, X, C, status) of the numba kernel."""
        P, X, C = self.P[None, :].copy(), self.X[None, :].copy(), self.C[None, :].copy()
        base = self.base[None] if self.base is not None else np.zeros((0, self.cmd.size, 4))
        inj = self.inj[None] if self.inj is not None else np.zeros((0, self.cmd.size))
        out = np.zeros((1, self.n_ticks // self.save_div, NS))
        status = np.zeros((1, NSTATUS), dtype=np.int64)
        run_cases(P, X, C, self.cmd[None], base, inj, self.n_ticks, out, status, 0, 1)
        return out[0], X[0], C[0], status[0]

    def run_native(self, lib):
        """(out, X, C, status) of ``sgcmg_run_case``."""
        P, X, C = self.P.copy(), self.X.copy(), self.C.copy()
        out = np.zeros((self.n_ticks // self.save_div, NS))
        status = np.zeros(NSTATUS, dtype=np.int64)
        code = lib.sgcmg_run_case(_ptr(P), _ptr(X), _ptr(C), _ptr(self.cmd), _ptr(self.base), _ptr(self.inj),
                                  self.n_ticks, _ptr(out), _ptr(status))
        assert code == status[0]
        assert np.array_equal(P, self.P), "the packed row must be read only"
        return out, X, C, status


def signal_differences(a, b):
    """Largest |a − b| per signal column over the rows, relative to the column's peak |b| (0 where both
    are 0 throughout, inf where only a is nonzero)."""
    diff = np.max(np.abs(a - b), axis=0)
    peak = np.max(np.abs(b), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(peak > 0.0, diff / np.where(peak > 0.0, peak, 1.0), np.where(diff > 0.0, np.inf, 0.0))
    return dict(zip(SIGNAL_NAMES, rel))


def assert_same_run(native_run, numba_run, rtol=SIGNAL_RTOL):
    """Every saved signal within ``rtol`` of its peak, the final state and controller close, counters and
    status equal; returns the largest relative signal difference."""
    out_c, x_c, c_c, st_c = native_run
    out_n, x_n, c_n, st_n = numba_run
    assert list(st_c) == list(st_n), "status rows differ"
    assert np.all(np.isfinite(out_n)) and np.all(np.isfinite(out_c))
    rel = signal_differences(out_c, out_n)
    bad = {k: v for k, v in rel.items() if not v <= rtol}
    assert not bad, f"signals beyond {rtol:g} of their peak: {bad}"
    for name in COUNTERS:
        assert c_c[getattr(CTRL, name)] == c_n[getattr(CTRL, name)], name
    # State after the run: each column within rtol of its value, with a floor of rtol times the column's
    # scale in the run (its saved signal's peak where it has one, else the value).
    scale_x = np.max(np.abs(out_n[:, [SIGNAL_NAMES.index(n) for n in layout.STATE_NAMES]]), axis=0)
    tol_x = rtol * np.maximum(np.abs(x_n), scale_x) + 1e-300
    assert np.all(np.abs(x_c - x_n) <= tol_x), dict(zip(layout.STATE_NAMES, np.abs(x_c - x_n) / tol_x * rtol))
    tol_c = rtol * np.maximum(np.abs(c_n), _ctrl_scale(out_n, c_n)) + 1e-300
    assert np.all(np.abs(c_c - c_n) <= tol_c), {n: float(abs(c_c[i] - c_n[i])) for i, n in
                                                enumerate(layout.CTRL_NAMES) if abs(c_c[i] - c_n[i]) > tol_c[i]}
    return max(rel.values())


#: Controller columns and the saved signal whose peak is their scale.
_CTRL_SCALE = {"u_d": "u_d", "u_q": "u_q", "int_d": "u_d", "int_q": "u_q", "iq_ref": "iq_ref", "iq_prev": "iq_ref",
               "speed_int": "iq_ref", "iff": "iq_ref", "iff_prev": "iq_ref", "twist_i_ff": "iq_ref",
               "notch_s1": "iq_ref", "notch_s2": "iq_ref", "dob_est": "disturbance_estimate",
               "dob_slow": "disturbance_estimate", "load_est": "load_torque_estimate"}


def _ctrl_scale(out_n, c_n):
    scale = np.abs(c_n).copy()
    for col, sig in _CTRL_SCALE.items():
        scale[getattr(CTRL, col)] = max(scale[getattr(CTRL, col)], np.max(np.abs(out_n[:, getattr(SIG, sig)])))
    # Rates in motor units: the motor speed's peak.
    w = np.max(np.abs(out_n[:, SIG.motor_speed]))
    for col in ("rate_est", "dob_raw_prev", "twist_w_prev", "twist_w_seen"):
        scale[getattr(CTRL, col)] = max(scale[getattr(CTRL, col)], w)
    return scale


def _set(name="seed-harmonic", scenario="sine", base=False, **overrides):
    over = {"scenario.name": scenario, **{k.replace("__", "."): v for k, v in overrides.items()}}
    if base:
        over["scenario.base_rate"] = (0.0, 0.01, 0.0)
    return with_overrides(preset(name), over)


# --- the layout header ------------------------------------------------------------------------------

def _macros(text):
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^#define (\w+) +(-?\d+)\s*$", text, re.MULTILINE)}


def test_the_header_names_every_column_of_every_layout():
    macros = _macros(layout_header())
    assert (macros["SGCMG_NP"], macros["SGCMG_NX"], macros["SGCMG_NC"], macros["SGCMG_NS"]) == (NP, NX, NC, NS)
    assert macros["SGCMG_NSTATUS"] == NSTATUS and macros["ANCHOR_SPEED_SAMPLES"] == ANCHOR_SPEED_SAMPLES
    assert macros["SGCMG_NS_POINTS"] == layout.NS_POINTS
    assert (macros["SGCMG_STATUS_OK"], macros["SGCMG_STATUS_NONFINITE"], macros["SGCMG_STATUS_BOUND"]) == (
        layout.STATUS_OK, layout.STATUS_NONFINITE, layout.STATUS_BOUND)
    for prefix, names in (("P", layout.PARAM_NAMES), ("X", layout.STATE_NAMES), ("C", layout.CTRL_NAMES),
                          ("S", layout.SIGNAL_NAMES)):
        got = {k[2:].lower(): v for k, v in macros.items() if k.startswith(prefix + "_")}
        assert got == {n: i for i, n in enumerate(names)}, prefix
    tables = dict(re.findall(r"SGCMG_NS_(\w)_INDEX\[SGCMG_NS_POINTS\] = \{([^}]*)\}", layout_header()))
    assert [macros[m.strip()] for m in tables["T"].split(",")] == [getattr(PARAM, f"ns_t{i}")
                                                                   for i in range(layout.NS_POINTS)]
    assert [macros[m.strip()] for m in tables["F"].split(",")] == [getattr(PARAM, f"ns_f{i}")
                                                                   for i in range(layout.NS_POINTS)]


def test_the_c_core_names_no_column_by_number():
    # Every array read goes through a macro of the header: p[...], x[...], c[...], o[...] with a literal
    # index would survive a layout change silently.
    text = (NATIVE_DIR / "sgcmg_servo.c").read_text()
    found = re.findall(r"\b(?:p|xs|x|c|o|k|y)\[\s*\d+\s*\]", text)
    assert not found, found


def test_the_c_core_keeps_no_state_and_includes_only_the_c_library_it_may():
    # Reentrant: no file-scope variable (every file-scope declaration is a function, a type or a macro),
    # and only <math.h>, <stdint.h>, <string.h> besides its own headers.
    for name in ("sgcmg_servo.c", "sgcmg_servo.h"):
        text = (NATIVE_DIR / name).read_text()
        includes = set(re.findall(r"^#include\s+([<\"][^>\"]+[>\"])", text, re.MULTILINE))
        assert includes <= {"<math.h>", "<stdint.h>", "<string.h>", '"sgcmg_servo.h"', '"sgcmg_layout.h"'}, includes
        assert not re.search(r"\b(malloc|calloc|realloc|free|printf|fopen)\s*\(", text)
        top = [ln for ln in text.splitlines() if ln and not ln[0].isspace()
               and ln.split()[0] in ("static", "SGCMG_LAW", "double", "int", "int64_t", "const")]
        assert all("(" in ln for ln in top), [ln for ln in top if "(" not in ln]
    assert re.findall(r"^static const int \w+\[", layout_header(), re.MULTILINE)  # read-only tables only


def test_the_c_core_compiles_without_warnings(tmp_path):
    cc = find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    src = write_sources(tmp_path)
    run = subprocess.run([*cc.split(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Werror",
                          "-fsyntax-only", f"-I{tmp_path}", str(src[-1])], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_write_sources_writes_the_header_and_the_c_files(tmp_path):
    files = write_sources(tmp_path)
    assert [f.name for f in files] == ["sgcmg_layout.h", "sgcmg_servo.h", "sgcmg_servo.c"]
    assert files[0].read_text() == layout_header()


# --- golden signals over a short horizon --------------------------------------------------------------

SEED_CASES = [(name, scenario, base) for name in ("seed-harmonic", "seed-direct")
              for scenario in ("constant", "sine") for base in (False, True)]


@pytest.mark.parametrize(("name", "scenario", "base"), SEED_CASES)
def test_seed_runs_match_the_numba_kernel(native, name, scenario, base):
    case = Case(_set(name, scenario, base), SHORT)
    if scenario == "sine":
        # The seed's 10·sin(πt/5) deg/s; the constant one 2 deg/s.
        assert case.cmd[-1] == pytest.approx(math.radians(10.0) * math.sin(math.pi * (case.cmd.size - 1)
                                                                            / 2000.0 / 5.0))
    else:
        assert np.all(case.cmd == math.radians(2.0))
    assert (case.base is not None) == base
    assert_same_run(case.run_native(native), case.run_numba())


def test_a_wrong_input_is_seen(native):
    # The comparison is not blind: a command 1e-6 larger changes the run beyond the tolerance.
    case = Case(_set(), SHORT)
    ref = case.run_numba()
    case.cmd = case.cmd * (1.0 + 1e-6)
    with pytest.raises(AssertionError):
        assert_same_run(case.run_native(native), ref)


# --- one short case per option ------------------------------------------------------------------------

_COG = {"motor__cogging_torque": 0.02}
#: Stands for the path of :func:`torque_table` in an option's overrides.
TORQUE_TABLE = "<torque table>"
OPTIONS = {
    "observer": dict(compensation__strategy="dob"),
    "observer-direct": dict(name="seed-direct", compensation__strategy="dob"),
    "notch": dict(filters__notch=True),
    "scheduled-notch": dict(filters__notch=True, filters__notch_schedule=True),
    "scheduled-notch-dob": dict(filters__notch=True, filters__notch_schedule=True, compensation__strategy="dob",
                                compensation__friction_feedforward=1.0),
    "friction-ff": dict(compensation__friction_feedforward=0.8),
    "friction-ff-direct": dict(name="seed-direct", compensation__friction_feedforward=1.0),
    "cogging": dict(**_COG),
    "cogging-ff": dict(**_COG, compensation__cogging_feedforward=1.0),
    "cogging-lms": dict(**_COG, compensation__cogging_feedforward=0.5, compensation__cogging_adaptation=0.05,
                        scenario="constant"),
    "ripple": dict(motor__ripple_fraction=0.02),
    "twist-ff-linear": dict(compensation__twist_feedforward=1.0),
    "twist-ff-hysteretic": dict(compensation__twist_feedforward=1.0, compensation__twist_model="hysteretic"),
    "twist-ff-reversals": dict(compensation__twist_feedforward=1.0, compensation__twist_model="hysteretic",
                               scenario__period=0.05),
    "twist-ff-no-lead": dict(compensation__twist_feedforward=0.9, compensation__twist_model="hysteretic",
                             compensation__feedforward_lead=0.0, compensation__twist_rate_limit=0.0),
    "dual-loop": dict(control__feedback="dual"),
    "gimbal-feedback": dict(control__feedback="gimbal", control__speed_bandwidth=1.0),
    "three-slope": dict(harmonic_drive__compliance_model="three_slope", harmonic_drive__torque_1=0.01,
                        harmonic_drive__torque_2=0.05),
    "dahl-compliance": dict(harmonic_drive__compliance_model="dahl"),
    "bearing-dahl": dict(bearing__friction_model="dahl", bearing__dahl_exp=1.5),
    "bearing-dahl-ff": dict(bearing__friction_model="dahl", bearing__dahl_exp=1.5,
                            compensation__friction_feedforward=1.0, compensation__twist_feedforward=1.0),
    "hysteresis-exp": dict(harmonic_drive__hysteresis_exp=0.7, harmonic_drive__stribeck_exp=2.0),
    "stribeck-exp": dict(harmonic_drive__stribeck_exp=1.5),
    "heun": dict(solver__method="rk2"),
    "substeps-2": dict(solver__substeps=2),
    "locked-gimbal": dict(setup__locked_gimbal=True, scenario="constant"),
    "locked-direct": dict(name="seed-direct", setup__locked_gimbal=True, scenario="constant"),
    "torque-mode": dict(setup__mode="torque", scenario__input_table=TORQUE_TABLE),
    "ideal-encoders": dict(sensors__motor_encoder_bits=0, sensors__gimbal_encoder_bits=0),
    "coarse-encoder": dict(sensors__motor_encoder_bits=12),
    "voltage-limit": dict(scenario="step", scenario__rate_deg_s=30.0, motor__dc_bus_voltage=6.0),
    "current-limit": dict(scenario="step", scenario__rate_deg_s=60.0),
    "coupling": dict(base=True, gimbal__base_coupling=0.5),
    "current-loop-offset": dict(sensors__current_loop_offset=0.01),
    "current-loop-gain": dict(sensors__current_loop_gain=1.05, sensors__current_loop_offset=0.01),
    "current-loop-noise": dict(sensors__current_loop_noise=0.02, sensors__noise_seed=3),
}


@pytest.fixture(scope="session")
def torque_table(tmp_path_factory):
    """An input table of i_q* steps (A), for the torque mode."""
    path = tmp_path_factory.mktemp("inputs") / "iq.csv"
    path.write_text("t,i_q_cmd\n0.0,0.0\n0.02,0.4\n0.08,-0.3\n0.14,0.6\n")
    return str(path)


def _option_set(option, table):
    kw = {k: (table if v == TORQUE_TABLE else v) for k, v in OPTIONS[option].items()}
    return _set(kw.pop("name", "seed-harmonic"), kw.pop("scenario", "sine"), kw.pop("base", False), **kw)


@pytest.mark.parametrize("option", list(OPTIONS))
def test_each_option_matches_the_numba_kernel(native, torque_table, option):
    case = Case(_option_set(option, torque_table), SHORT)
    assert native.sgcmg_supported(_ptr(case.P), None, 0) == 1
    assert_same_run(case.run_native(native), case.run_numba())


def test_the_options_exercise_their_branches(torque_table):
    # The packed rows of the option cases turn on what their names say (an option the schema renamed
    # would otherwise pass as the seed run).
    rows = {k: pack_params(_option_set(k, torque_table)) for k in OPTIONS}
    assert rows["observer"][PARAM.dob_on] == 1.0 and rows["scheduled-notch"][PARAM.ns_on] == 1.0
    assert rows["notch"][PARAM.nb1] != 0.0 and rows["cogging-lms"][PARAM.cog_mu] > 0.0
    assert rows["twist-ff-hysteretic"][PARAM.twist_hyst] == 1.0 and rows["twist-ff-hysteretic"][PARAM.ff_lead] > 0
    assert rows["twist-ff-hysteretic"][PARAM.twist_step_max] > 0.0
    assert rows["dual-loop"][PARAM.dual] == 1.0 and rows["gimbal-feedback"][PARAM.gimbal_feedback] == 1.0
    assert rows["three-slope"][PARAM.compliance] == 1.0 and rows["dahl-compliance"][PARAM.compliance] == 2.0
    assert rows["heun"][PARAM.method] == 2.0 and rows["substeps-2"][PARAM.substeps] == 2.0
    assert rows["locked-gimbal"][PARAM.locked] == 1.0 and rows["torque-mode"][PARAM.torque_mode] == 1.0
    assert rows["ideal-encoders"][PARAM.lsb_m] == 0.0 and rows["coarse-encoder"][PARAM.lsb_m] > 1e-3
    assert rows["bearing-dahl"][PARAM.coulomb_on] == 0.0 and rows["bearing-dahl"][PARAM.lam] == 1.5
    assert rows["current-loop-offset"][PARAM.i_q_sensor_offset] == 0.01
    assert rows["current-loop-gain"][PARAM.i_q_sensor_gain] == 1.05
    assert rows["current-loop-noise"][PARAM.i_q_sensor_noise] == 0.02
    assert rows["current-loop-noise"][PARAM.noise_key] == 3.0


def test_injection_matches_the_numba_kernel(native):
    case = Case(_set(), SHORT, injection=lambda t: 0.05 * np.sin(2 * math.pi * 40.0 * t))
    assert case.P[PARAM.inj_row] == 0.0
    assert_same_run(case.run_native(native), case.run_numba())


def test_chunked_runs_carry_the_state(native):
    # A chunk that ends between speed samples and between saved samples (as a co-simulation step may)
    # continues where it stopped: the C run in chunks of 7 ticks equals the numba run in one.
    case = Case(_set(**_COG_KW), 0.05)
    ref = case.run_numba()
    P, X, C = case.P.copy(), case.X.copy(), case.C.copy()
    out = np.zeros((case.n_ticks // case.save_div, NS))
    status = np.zeros(NSTATUS, dtype=np.int64)
    speed_div = int(case.P[PARAM.speed_div])
    done, saved = 0, 0
    while done < case.n_ticks:
        n = min(7, case.n_ticks - done)
        j0, j1 = -(-done // speed_div), -(-(done + n) // speed_div)
        k1 = -(-(done + n) // case.save_div)
        cmd = np.ascontiguousarray(case.cmd[j0:j1])
        native.sgcmg_run_case(_ptr(P), _ptr(X), _ptr(C), _ptr(cmd) if cmd.size else None, None, None, n,
                              _ptr(out[saved:]) if k1 > saved else None, _ptr(status))
        saved, done = k1, done + n
    assert C[CTRL.tick] == case.n_ticks
    assert_same_run((out, X, C, status), ref)


_COG_KW = {"motor__cogging_torque": 0.02, "compensation__strategy": "dob"}


# --- law by law -------------------------------------------------------------------------------------

_RNG_SEED = 20240611
_N_DRAWS = 400


def _draws(*columns):
    """Argument tuples: every combination of the fixed choices (tuples) with uniform draws in the
    (lo, hi) ranges (lists), _N_DRAWS of them, from a fixed seed."""
    rng = np.random.default_rng(_RNG_SEED)
    out = []
    for _ in range(_N_DRAWS):
        out.append(tuple(float(rng.choice(c)) if isinstance(c, tuple) else float(rng.uniform(*c))
                         for c in columns))
    return out


_SEED_HD = dict(k1=6340.0, k_st=76.0)
#: (C name, Python law, number of outputs, argument tuples, relative tolerance, absolute tolerance).
LAWS = [
    ("quantise", quantise, 1, _draws([-10.0, 10.0], (0.0, 2 * math.pi / 2**17, 2 * math.pi / 2**12)), 0.0, 0.0),
    ("sat_sign", friction.sat_sign, 1, _draws([-3e-4, 3e-4], (1e4, 1e2)), 0.0, 0.0),
    ("coulomb_viscous", friction.coulomb_viscous, 1, _draws([-0.1, 0.1], (0.46, 0.0), (0.05,), (1e4,)),
     1e-14, 1e-18),
    ("stribeck_shape", friction.stribeck_shape, 1, _draws([-40.0, 40.0], (10.0, 0.5), (1.0, 2.0, 0.7, 1.5)),
     1e-14, 1e-300),
    ("stribeck_torque", friction.stribeck_torque, 1,
     _draws([-3.0, 3.0], (0.046,), (0.03, 0.06), (10.0,), (1.0, 2.0, 0.7), (2e-4,), (1e2,)), 1e-14, 1e-18),
    ("dahl_rate", friction.dahl_rate, 1,
     _draws([-0.6, 0.6], [-0.1, 0.1], (0.0, 1 / 0.46), (3000.0,), (1.0, 1.5, 0.6)), 1e-13, 1e-15),
    ("dahl_after", friction.dahl_after, 1,
     _draws([-0.46, 0.46], [-0.05, 0.05], (5e-4, 0.0, 1.0), (0.46,), (1 / 0.46, 0.0), (3000.0,),
            (1.0, 1.5, 0.6)), 1e-13, 1e-15),
    ("flexspline_torque", harmonic_drive.flexspline_torque, 1,
     _draws([-2e-4, 2e-4], [-2e-4, 2e-4], (6340.0,), (0.0, 76.0), (0.5, 0.7, 1.0), (1e4,)), 1e-13, 1e-16),
    ("branch_turning_twist", harmonic_drive.branch_turning_twist, 1,
     _draws((6340.0, 1000.0), (0.0, 76.0, 300.0), (0.5, 0.7, 1.0)), 1e-14, 0.0),
    ("twist_under_torque", harmonic_drive.twist_under_torque, 1,
     # Both branches, the jump of a load reversal, and (band 10 rad/s, long dt) the creep that reaches T/K1.
     _draws([-2e-4, 2e-4], [-1.0, 1.0], (0.0, 5e-4), (_SEED_HD["k1"],), (_SEED_HD["k_st"],), (0.5, 0.7), (1e4,))
     + _draws([-6e-5, 6e-5], [-0.3, 0.3], (0.0, 5e-4, 0.1), (_SEED_HD["k1"],), (_SEED_HD["k_st"],), (0.5, 0.7),
              (1e4, 10.0)), 1e-11, 1e-16),
    ("three_slope_torque", harmonic_drive.three_slope_torque, 1,
     _draws([-1e-3, 1e-3], [-1.0, 1.0], (6340.0,), (9000.0,), (12000.0,), (0.5,), (2.0, 0.2), (2.9e-4, 0.0)),
     1e-13, 1e-15),
    ("dahl_flexspline_torque", harmonic_drive.dahl_flexspline_torque, 1,
     _draws([-1e-4, 1e-4], [-0.9, 0.9], (6340.0,)), 1e-14, 1e-16),
    ("current_rates", pmsm.current_rates, 2,
     _draws([-3.0, 3.0], [-3.0, 3.0], [-24.0, 24.0], [-24.0, 24.0], [-500.0, 500.0], (1.2,), (2e-3,), (2.5e-3,),
            (500.0,), (400.0,), (0.05,)), 1e-12, 1e-9),
    ("electromagnetic_torque", pmsm.electromagnetic_torque, 1,
     _draws([-3.0, 3.0], [-3.0, 3.0], (4.0,), (0.05,), (2e-3,), (2.5e-3,), (1.5, 1.0)), 1e-13, 1e-16),
    ("ripple_torque", pmsm.ripple_torque, 1, _draws([-1.0, 1.0], [-50.0, 50.0], (4.0,), (0.0, 0.02), (6.0,)),
     1e-12, 1e-16),
    ("sincos_small", pmsm.sincos_small, 2, _draws([-0.1, 0.1]), 1e-15, 1e-17),
    ("base_coupling_torque", gimbal.base_coupling_torque, 1,
     _draws([-3.0, 3.0], [-0.02, 0.02], [-0.02, 0.02], [-0.01, 0.01], (0.3,), (0.1,), (50.0,)), 1e-12, 1e-15),
    ("output_torque", gimbal.output_torque, 1, _draws((50.0,), [-0.2, 0.2], [-0.02, 0.02]), 1e-14, 1e-15),
    ("notch_biquad", notch_biquad, 5, _draws([1.0, 800.0], (0.025, 0.0), (0.25,), (5e-4,)), 1e-12, 1e-14),
]


def _cogging_draws():
    rng = np.random.default_rng(_RNG_SEED)
    out = []
    for _ in range(_N_DRAWS):
        theta_ref = rng.uniform(-3.0, 3.0)
        theta = theta_ref + rng.choice([rng.uniform(-3e-3, 3e-3), rng.uniform(-0.1, 0.1)])
        n = float(rng.choice([24.0, 1.0]))
        out.append((theta, theta_ref, math.sin(n * theta_ref), math.cos(n * theta_ref), n))
    return out


LAWS.append(("cogging_phase", pmsm.cogging_phase, 2, _cogging_draws(), 1e-14, 1e-15))


@pytest.mark.parametrize(("name", "law", "n_out", "draws", "rtol", "atol"), LAWS, ids=[law[0] for law in LAWS])
def test_each_law_matches_its_python_twin(laws, name, law, n_out, draws, rtol, atol):
    f = getattr(laws, name)
    n_in = len(draws[0])
    f.argtypes = [ctypes.c_double] * n_in + ([] if n_out == 1 else [ctypes.POINTER(ctypes.c_double)] * n_out)
    f.restype = ctypes.c_double if n_out == 1 else None
    for args in draws:
        want = law(*args)
        if n_out == 1:
            got = f(*args)
            want = (want,)
            got = (got,)
        else:
            outs = [ctypes.c_double() for _ in range(n_out)]
            f(*args, *(ctypes.byref(o) for o in outs))
            got = tuple(o.value for o in outs)
        for g, w in zip(got, want):
            assert abs(g - w) <= rtol * abs(w) + atol, (name, args, g, w)


def test_the_noise_stream_matches_its_python_twin(laws):
    # The in-loop sensor's samples, by key and tick, to the last bits (the words are integers; only the
    # logarithm and the cosine are the C library's).
    laws.counter_normal.argtypes = [ctypes.c_double, ctypes.c_int64]
    laws.counter_normal.restype = ctypes.c_double
    for key in (0, 1, 3, 2**31 - 1):
        for tick in (0, 1, 2, 999, 2**40 + 7):
            want = sensors.counter_normal(float(key), tick)
            assert abs(laws.counter_normal(float(key), tick) - want) <= 1e-14 * abs(want), (key, tick)


# --- divergence --------------------------------------------------------------------------------------

#: A current loop beyond its discrete stability bound (stops on the current bound) and a hysteresis
#: coefficient that makes the states non-finite, each after a step at 0.05 s.
DIVERGING = {
    "current-bound": {"control.current_kp": 200.0, "motor.dc_bus_voltage": 1e4},
    "non-finite": {"harmonic_drive.hysteresis_coeff": 1e6, "solver.save_rate": 2000.0},
}


@pytest.mark.parametrize("kind", list(DIVERGING))
def test_a_diverging_set_stops_with_the_same_status_row(native, kind):
    p = with_overrides(preset("seed-harmonic"), {**DIVERGING[kind], "scenario.name": "step",
                                                 "scenario.step_time": 0.05})
    case = Case(p, 0.5)
    ref = case.run_numba()
    got = case.run_native(native)
    code = {"current-bound": layout.STATUS_BOUND, "non-finite": layout.STATUS_NONFINITE}[kind]
    assert ref[3][0] == code, ref[3]
    assert list(got[3]) == list(ref[3])
    n_ok = (int(ref[3][1]) - 1) // case.save_div + 1
    assert np.all(np.isfinite(got[1])) and np.all(np.isfinite(ref[1]))
    # The state left is the one the status row names; saved samples up to the stop agree over the start
    # (the blow-up amplifies rounding, so the comparison stops 50 ms before it).
    assert got[2][CTRL.tick] == ref[2][CTRL.tick]
    keep = max(1, n_ok - round(0.05 * case.params.solver.save_rate))
    rel = signal_differences(got[0][:keep], ref[0][:keep])
    assert all(v <= SIGNAL_RTOL for v in rel.values()), rel


# --- the longer run: metrics --------------------------------------------------------------------------

LONG = 8.0


def _metrics(out, p):
    return compute_metrics(out[:, SIG.t], out[:, SIG.gimbal_rate_cmd], out[:, SIG.gimbal_rate],
                           out[:, SIG.output_torque], p.derived().angular_momentum, drive=p.drive.kind,
                           scenario=p.scenario.name, metrics_start=2.0, split_frequency=p.metrics.split_frequency,
                           zero_crossing_window=p.metrics.zero_crossing_window)


METRICS = ("rate_error_rms", "rate_error_lowfreq_rms", "rate_error_highfreq_rms", "zero_crossing_error_max",
           "rate_error_mean", "output_torque_error_rms")


@pytest.mark.parametrize("name", ["seed-harmonic", "seed-direct"])
def test_the_metrics_of_a_longer_sine_match(native, name):
    case = Case(_set(name, "sine"), LONG)
    got = case.run_native(native)
    ref = case.run_numba()
    assert list(got[3]) == list(ref[3]) == [0, 0, 0]
    m_c, m_n = _metrics(got[0], case.params), _metrics(ref[0], case.params)
    assert m_n["zero_crossing_error_max"] is not None
    for key in METRICS:
        assert m_c[key] == pytest.approx(m_n[key], rel=METRIC_RTOL, abs=1e-15), key


# --- the stepper's entry points and the array's accelerations -------------------------------------------

def _advanced(p, n_ticks=1234):
    """(P, X, C) of p after n_ticks of the numba kernel, with a moving base, mid-speed-period."""
    case = Case(with_overrides(p, {"scenario.base_rate": (0.002, 0.01, 0.003)}), 0.1)
    P, X, C = case.P[None, :].copy(), case.X[None, :].copy(), case.C[None, :].copy()
    n_spd = -(-n_ticks // int(case.P[PARAM.speed_div]))
    run_cases(P, X, C, case.cmd[None, :n_spd], case.base[None, :n_spd], np.zeros((0, n_spd)), n_ticks,
              np.zeros((1, n_ticks // case.save_div + 1, NS)), np.zeros((1, NSTATUS), dtype=np.int64), 0, 1)
    return P[0], X[0], C[0]


@pytest.mark.parametrize("name", ["seed-harmonic", "seed-direct"])
def test_signals_hold_inputs_and_accelerations_match(native, name):
    p = _set(name, **_COG_KW)
    P, X, C = _advanced(p)
    o_n, o_c = np.zeros(NS), np.zeros(NS)
    _signals_at(P, X, C, o_n)
    native.sgcmg_signals(_ptr(P), _ptr(X), _ptr(C), _ptr(o_c))
    assert o_n[SIG.t] == pytest.approx(1234 / p.control.current_loop_rate)
    np.testing.assert_allclose(o_c, o_n, rtol=1e-13, atol=1e-300)
    assert np.count_nonzero(o_n) > NS // 2

    c_n, c_c = C.copy(), C.copy()
    inputs = (0.03, 0.01, -0.02, 0.004, 0.5)
    _hold_inputs_at(P, X, c_n, *inputs)
    native.sgcmg_hold_inputs(_ptr(P), _ptr(X), _ptr(c_c), *inputs)
    assert c_n[CTRL.t_gw] != C[CTRL.t_gw] and c_n[CTRL.cmd] == 0.03
    np.testing.assert_allclose(c_c, c_n, rtol=1e-14, atol=1e-300)

    dd_n, dm_n = gimbal_accelerations(o_n, P)
    dd, dm = ctypes.c_double(), ctypes.c_double()
    native.sgcmg_gimbal_accelerations(_ptr(P), _ptr(o_n), ctypes.byref(dd), ctypes.byref(dm))
    assert dd.value == pytest.approx(dd_n, rel=1e-14) and dm.value == pytest.approx(dm_n, rel=1e-14)
    assert dd_n != 0.0


def test_supported_names_what_it_refuses(native):
    p = pack_params(preset("seed-harmonic"))
    why = ctypes.create_string_buffer(200)
    assert native.sgcmg_supported(_ptr(p), why, 200) == 1 and why.value == b""
    bad = p.copy()
    bad[PARAM.method] = 3.0
    assert native.sgcmg_supported(_ptr(bad), why, 200) == 0
    assert b"solver.method" in why.value
    short = ctypes.create_string_buffer(8)
    assert native.sgcmg_supported(_ptr(bad), short, 8) == 0 and len(short.value) == 7


# --- the compile helper ----------------------------------------------------------------------------------

def test_no_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("PATH", str(tmp_path))
    assert find_compiler() is None
    with pytest.raises(CompilerMissing, match="no C compiler found.*cc, gcc and clang"):
        compile_library(write_sources(tmp_path / "s"), tmp_path / "lib.so")


def test_a_compiler_failure_carries_its_message(tmp_path):
    if find_compiler() is None:
        pytest.skip("no C compiler")
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { return undeclared_name; }\n")
    with pytest.raises(RuntimeError, match="undeclared_name") as exc:
        compile_library([bad], tmp_path / "bad.so")
    assert not isinstance(exc.value, CompilerMissing)


def test_an_unsupported_platform_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(platform, "system", lambda: "Windows")
    with pytest.raises(RuntimeError, match="platform Windows .* not supported"):
        compile_library(write_sources(tmp_path / "s"), tmp_path / "lib.so")
