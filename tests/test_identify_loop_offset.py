"""A current-sensor offset inside the current loop, seen by the identification (records of ``sgcmg experiment``).

10 mA on the geared seed servo, K_t·N·offset = 0.36 N·m at the gimbal:

* friction (speed loop closed): the speed PI restores the torque, the logged i_q reads 10 mA high, and
  the per-record nuisance offset ``sensors.current_offset@friction.csv`` takes it up;
* torque–twist (speed loop open): the true torque is 0.36 N·m low.  The torque offset key takes the
  torque's share but not the twist's, so the torque sensor's residual RMS is flagged and the misfit, taken
  as noise, widens the flexspline keys' intervals (K_st +3 % within an interval 35 N·m/rad^α wide); with
  ``sensors.current_loop_offset`` in ``fit`` the offset is estimated and the flexspline keys return to
  the truth with narrow intervals.
"""

from __future__ import annotations

import re

import pytest

from sgcmg.calibrate import write_experiment
from sgcmg.params import preset, with_overrides
from sgcmg.studies.identify import identify_file

OFFSET = 0.01   # A
SENSORS = {"sensors.current_noise": 0.005, "sensors.torque_noise": 0.05}
TWIST_KEYS = ["harmonic_drive.stiffness", "harmonic_drive.hysteresis_coeff", "harmonic_drive.hysteresis_exp"]


def _experiment(folder, kind, options, offset=OFFSET):
    over = {**SENSORS, "sensors.current_loop_offset": offset}
    p = with_overrides(preset("seed-harmonic"), over)
    return write_experiment(kind, p, folder, base="seed-harmonic", overrides=over, options=options)["identification"]


def _with_fit(spec, keys, name):
    text = re.sub(r"^# fit = .*$", f"fit = {keys!r}".replace("'", '"'), spec.read_text(), count=1, flags=re.M)
    assert text.startswith("#") and "\nfit = [" in text
    out = spec.with_name(name)
    out.write_text(text)
    return out


def test_the_identification_file_does_not_know_the_offset(tmp_path):
    spec = _experiment(tmp_path / "tt", "torque_twist", {"period": 4.0, "cycles": 1})
    assert "current_loop_offset" not in spec.read_text()


def test_the_identification_file_does_not_know_the_in_loop_noise_and_the_truth_does(tmp_path):
    over = {**SENSORS, "sensors.current_loop_noise": 0.02}
    p = with_overrides(preset("seed-harmonic"), over)
    paths = write_experiment("torque_twist", p, tmp_path / "tt", base="seed-harmonic", overrides=over,
                             options={"period": 4.0, "cycles": 1})
    assert "current_loop_noise" not in paths["identification"].read_text()
    assert re.search(r"^current_loop_noise = 0\.02", paths["truth"].read_text(), flags=re.M)


def test_closed_loop_friction_the_current_offset_key_takes_it_up(tmp_path):
    spec = _experiment(tmp_path / "fr", "friction", {"rates_deg_s": [0.2, 1.0, 5.0], "step_duration": 2.0})
    res = identify_file(spec)
    assert res.parameters["sensors.current_offset@friction.csv"]["estimate"] == pytest.approx(OFFSET, abs=5e-4)
    for key, truth in (("harmonic_drive.coulomb_torque", 0.046), ("bearing.coulomb_torque", 0.3)):
        assert res.parameters[key]["estimate"] == pytest.approx(truth, rel=0.01)


def _width(entry):
    lo, hi = entry["ci95"]
    return hi - lo


def test_torque_twist_flags_the_loop_offset_unless_it_is_fitted(tmp_path):
    spec = _experiment(tmp_path / "tt", "torque_twist", {"period": 4.0, "cycles": 1})
    res = identify_file(spec)
    p = res.parameters
    assert p["sensors.torque_offset@torque_twist.csv"]["estimate"] == pytest.approx(-0.36, abs=0.03)
    assert any("torque_twist.csv, signal flexspline_torque: residual RMS" in w for w in res.diagnostics["warnings"])
    lo, hi = p["harmonic_drive.hysteresis_coeff"]["ci95"]
    assert lo <= 76.0 <= hi
    unfitted = _width(p["harmonic_drive.hysteresis_coeff"])
    res = identify_file(_with_fit(spec, [*TWIST_KEYS, "sensors.current_loop_offset"], "fit_loop.toml"))
    p = res.parameters
    assert p["sensors.current_loop_offset"]["estimate"] == pytest.approx(OFFSET, rel=0.01)
    assert p["harmonic_drive.hysteresis_coeff"]["estimate"] == pytest.approx(76.0, rel=0.01)
    assert _width(p["harmonic_drive.hysteresis_coeff"]) < 0.2 * unfitted
    assert p["harmonic_drive.stiffness"]["estimate"] == pytest.approx(6340.0, rel=0.002)
    assert abs(p["sensors.torque_offset@torque_twist.csv"]["estimate"]) < 0.03
    assert res.diagnostics["passed"], res.diagnostics["warnings"]
