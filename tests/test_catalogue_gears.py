"""The catalogue-gear presets (``csf-25-120``, ``csf-32-120``): the seed servo on a size-25 and a
size-32 CSF strain-wave gear, with the catalogue's three-slope stiffness (docs/parameters.md §1c).

The curve is checked against the manufacturer's own worked example of the torsion angle, the
speed bandwidth against the tuning rule run on the preset's own plant, and a simulated locked-output
torque ramp against the catalogue's torsion formula.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import sgcmg
from identify_helpers import record, write_spec
from sgcmg.models.harmonic_drive import three_slope_torque
from sgcmg.params import PRESETS, preset, with_overrides
from sgcmg.studies import tuning_rule
from sgcmg.studies.identify import identify_file
from sgcmg.studies.identify.result import law_branches

GEARS = ("csf-25-120", "csf-32-120")


def catalogue_twist(torque, k1, k2, k3, t1, t2):
    """The catalogue's torsion angle (rad) at output torque ``torque`` (N·m), its three cases."""
    t = abs(torque)
    if t <= t1:
        return t / k1
    if t <= t2:
        return t1 / k1 + (t - t1) / k2
    return t1 / k1 + (t2 - t1) / k2 + (t - t2) / k3


def _curve(p):
    hd = p.harmonic_drive
    return hd.stiffness, hd.stiffness_2, hd.stiffness_3, hd.torque_1, hd.torque_2


def test_presets_are_the_seed_servo_on_the_catalogue_curve():
    seed = preset("seed-harmonic")
    for name in GEARS:
        p = preset(name)
        assert p.harmonic_drive.compliance_model == "three_slope"
        assert p.harmonic_drive.ratio == seed.harmonic_drive.ratio == 120.0
        assert p.motor == seed.motor and p.bearing == seed.bearing and p.sensors == seed.sensors
        k1, k2, k3, t1, t2 = _curve(p)
        assert k1 < k2 < k3 and t1 < t2
        for key in ("stiffness", "stiffness_2", "stiffness_3", "torque_1", "torque_2", "wave_generator_inertia"):
            assert p.provenance[f"harmonic_drive.{key}"].startswith("S: Harmonic Drive"), key
    assert set(GEARS) <= set(PRESETS)


def test_size_32_curve_gives_the_manufacturers_worked_example():
    """Harmonic Drive's worked example for the size-32 curve (docs/parameters.md [S20d]): 60 N·m twists
    the output by 7.15e-4 rad (2.5 arcmin).  The preset's law, solved for the twist at 60 N·m on its
    centre line (no hysteresis band), must give the same angle to the example's three digits."""
    k1, k2, k3, t1, t2 = _curve(preset("csf-32-120"))
    twist = brentq(lambda x: three_slope_torque(x, 0.0, k1, k2, k3, t1, t2, 0.0) - 60.0, 0.0, 1e-2, xtol=1e-15)
    assert twist == pytest.approx(7.15e-4, abs=0.005e-4)
    assert math.degrees(twist) * 60.0 == pytest.approx(2.5, abs=0.05)


@pytest.mark.parametrize("name", GEARS)
def test_law_follows_the_catalogue_formula_in_every_segment(name):
    k1, k2, k3, t1, t2 = _curve(preset(name))
    for torque in (0.5 * t1, t1, 0.5 * (t1 + t2), t2, 1.5 * t2):
        twist = catalogue_twist(torque, k1, k2, k3, t1, t2)
        assert three_slope_torque(twist, 0.0, k1, k2, k3, t1, t2, 0.0) == pytest.approx(torque, rel=1e-12)
        assert three_slope_torque(-twist, 0.0, k1, k2, k3, t1, t2, 0.0) == pytest.approx(-torque, rel=1e-12)


@pytest.mark.parametrize("name", GEARS)
def test_speed_bandwidth_is_the_tuning_rule_on_the_presets_own_gear(name):
    p = preset(name)
    rule = tuning_rule.tune(p)
    assert rule["limited_by"] == "margins"
    assert p.control.speed_bandwidth == pytest.approx(rule["bandwidth"], rel=0.01)


def test_stiffer_gear_moves_the_resonance_up_as_the_square_root_of_k1():
    """The derived two-mass resonance scales with √K1 between the presets that share the motor, gimbal and
    ratio, up to the wave-generator inertia's small share of the motor-side inertia."""
    f = {name: preset(name).derived().resonance_frequency for name in ("seed-harmonic", *GEARS)}
    assert f["seed-harmonic"] < f["csf-25-120"] < f["csf-32-120"]
    k = {name: preset(name).harmonic_drive.stiffness for name in f}
    for name in GEARS:
        assert f[name] / f["seed-harmonic"] == pytest.approx(math.sqrt(k[name] / k["seed-harmonic"]), rel=0.15)


def test_simulated_twist_under_a_torque_ramp_follows_the_catalogue_curve(tmp_path):
    """Locked output, motor torque ramped through T1 and T2 of the size-25 gear: wherever the twist rises
    faster than the law's sign band (on the loading branch), the saved twist shifted by half the hysteresis
    loss is the catalogue's torsion angle at the saved flexspline torque."""
    p = preset("csf-25-120")
    k1, k2, k3, t1, t2 = _curve(p)
    n, kt = p.derived().ratio, p.derived().torque_constant
    peak, duration = 1.3 * t2, 2.0                    # N·m at the output (through T1 and T2), s
    t = np.linspace(0.0, duration, 401)
    iq = peak / (n * kt) * t / duration
    table = tmp_path / "iq.csv"
    table.write_text("t,i_q_cmd\n" + "".join(f"{a:.17g},{b:.17g}\n" for a, b in zip(t, iq)), encoding="utf-8")
    run = sgcmg.simulate(with_overrides(p, {"setup.mode": "torque", "setup.locked_gimbal": True,
                                            "scenario.input_table": str(table), "scenario.duration": duration}))
    tw, tau = run.signals["twist"], run.signals["flexspline_torque"]
    loading = np.gradient(tw, run.signals["t"]) > 2.0 * p.solver.twist_rate_band
    assert tau.max() > 1.1 * t2
    expected = np.array([catalogue_twist(x, k1, k2, k3, t1, t2) for x in tau[loading]])
    shifted = tw[loading] + 0.5 * p.harmonic_drive.hysteresis_loss
    assert loading.mean() > 0.8 and tau[loading].min() < 0.5 * t1
    assert np.abs(shifted - expected).max() <= 1e-9 * expected.max()


def test_constant_rate_error_on_the_size_25_gear_is_the_cogging_filtered_by_the_wave_generator():
    """The controlled runs behind docs/parameters.md §1c: on csf-25-120 at 2 deg/s, removing the cogging
    removes at least 95 % of the rate-error RMS, and the seed's heavier wave generator (1e-4 kg·m²) lowers
    it by 20-35 %."""
    def rms(**o):
        p = with_overrides(preset("csf-25-120"), {"scenario.name": "constant", "scenario.duration": 20.0, **o})
        return sgcmg.simulate(p).metrics()["rate_error_rms"]

    base = rms()
    assert rms(**{"motor.cogging_torque": 0.0}) < 0.05 * base
    assert 0.65 * base < rms(**{"harmonic_drive.wave_generator_inertia": 1e-4}) < 0.80 * base


def test_replayed_torque_twist_fit_of_a_catalogue_gear_takes_its_laws_keys(tmp_path):
    """A torque–twist record (2 A cycles, 72 N·m at the output: through T1 and T2, and 24 N·m along K3) of the
    size-25 gear with K1 −10 %, K2 +10 %, K3 +5 % and 0.05 N·m torque noise, identified with
    ``base = "csf-25-120"`` and no ``fit``: the three-slope law's keys are the defaults (K_st, which that law
    does not use, is not).  Each comes back within 1 % and inside its 95 % total interval (measured: K1
    +0.004 %, K2 −0.001 %, K3 −0.005 %, T1 +0.006 %, T2 −0.012 %).  The record and the replay each take the
    plant steps that resolve them (four and two per tick; at one, two move the torque by 0.89 N·m RMS).  On a
    1.5 A cycle (54 N·m) K3 is seen over its last 6 N·m only, and T2 is then 97 % confounded with it.
    Fitted over the motor's standstills (``standstill = "fit"``): this cycle shows K3 just before its load
    reversal, and the motor angle's residual near the standstill is 2.9 times that elsewhere, which by
    default ('auto') sends the fit round again without those samples, and K3 and T2 are then not
    identified from this record."""
    truth = {"harmonic_drive.stiffness": 3.1e4 * 0.9, "harmonic_drive.stiffness_2": 5.0e4 * 1.1,
             "harmonic_drive.stiffness_3": 5.7e4 * 1.05, "harmonic_drive.torque_1": 14.0,
             "harmonic_drive.torque_2": 48.0}
    p = with_overrides(preset("csf-25-120"), {**truth, "sensors.torque_noise": 0.05})
    record(tmp_path, "tt.csv", "torque_twist", p, period=4.0, cycles=1, amplitude=2.0)
    res = identify_file(write_spec(tmp_path, [{"kind": "torque_twist", "file": "tt.csv",
                                                "noise": {"flexspline_torque": 0.05}}], base="csf-25-120",
                                   options={"standstill": "fit"}))
    assert "harmonic_drive.hysteresis_coeff" not in res.parameters
    assert "harmonic_drive.hysteresis_loss" in res.parameters
    for key, value in truth.items():
        v = res.parameters[key]
        assert v["identified"], key
        assert v["estimate"] == pytest.approx(value, rel=0.01), key
        assert v["ci95_total"][0] <= value <= v["ci95_total"][1], key


def test_the_reports_law_curves_are_the_servos_own_law():
    """The torque–twist figure draws each set's own law: on the catalogue gear's three-slope curve the
    branches cross zero twist at ±K1·H_L/2 (the hysteresis band) and reach T1 where the catalogue puts it;
    on the seed law at Δθ = 1 mrad the loading branch is K1·Δθ + K_st·Δθ^α."""
    p = preset("csf-25-120")
    hd = p.harmonic_drive
    grid = np.array([-1e-3, 0.0, hd.torque_1 / hd.stiffness - 0.5 * hd.hysteresis_loss])
    b = law_branches(p, grid)
    assert b[1.0][1] == pytest.approx(0.5 * hd.stiffness * hd.hysteresis_loss, rel=1e-12)
    assert b[-1.0][1] == pytest.approx(-0.5 * hd.stiffness * hd.hysteresis_loss, rel=1e-12)
    assert b[1.0][2] == pytest.approx(hd.torque_1, rel=1e-12)
    s = preset("seed-harmonic").harmonic_drive
    seed = law_branches(preset("seed-harmonic"), np.array([0.0, 1e-3]))
    assert seed[1.0][1] == pytest.approx(s.stiffness * 1e-3 + s.hysteresis_coeff * 1e-3 ** s.hysteresis_exp, rel=1e-12)
    assert seed[-1.0][1] == pytest.approx(s.stiffness * 1e-3 - s.hysteresis_coeff * 1e-3 ** s.hysteresis_exp, rel=1e-12)
