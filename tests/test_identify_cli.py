"""The commands: sgcmg experiment writes what sgcmg identify reads; identify writes identified.toml, fit.json and
report.html (numbers equal to fit.json, figures that load in a browser); --plan; a fit that does not converge."""

from __future__ import annotations

import json
import shutil
import subprocess
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import pytest

import sgcmg
from sgcmg.cli import main
from sgcmg.params import load_file

FIT_KEYS_SPEC = ("parameters", "correlation", "residuals", "cost", "iterations", "converged", "unidentifiable")


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """A torque_twist record made by `sgcmg experiment` (K1 and K_st moved) and its identification."""
    root = tmp_path_factory.mktemp("cli")
    bench = root / "bench"
    rc = main(["experiment", "torque_twist", "--preset", "seed-harmonic", "--set", "harmonic_drive.stiffness=8876",
               "--set", "harmonic_drive.hysteresis_coeff=114", "--set", "sensors.torque_noise=0.05",
               "--set", "sensors.torque_offset=0.2", "--option", "period=4", "--option", "cycles=1",
               "--out", str(bench)])
    assert rc == 0
    # The fast test frees only the kind's own keys: the stub's commented fit line made real, no nuisances.
    lines = []
    for line in (bench / "identify.toml").read_text().splitlines():
        if line.startswith("# fit = "):
            line = line[2:].split("   #")[0]
        if line == "[[experiment]]" and "[options]" not in lines:
            lines += ["[options]", "nuisance = false"]
        lines.append(line)
    (bench / "identify.toml").write_text("\n".join(lines) + "\n")
    out = root / "identified"
    rc = main(["identify", str(bench / "identify.toml"), "--out", str(out), "--quiet"])
    assert rc == 0
    return bench, out


def test_experiment_writes_a_record_the_stub_and_the_truth(identified):
    bench, _ = identified
    header = (bench / "torque_twist.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "i_q_cmd", "motor_angle", "i_d", "i_q", "flexspline_torque"]
    doc = tomllib.loads((bench / "identify.toml").read_text())
    exp = doc["experiment"][0]
    assert doc["base"] == "seed-harmonic" and exp["kind"] == "torque_twist" and exp["file"] == "torque_twist.csv"
    assert exp["noise"]["flexspline_torque"] == 0.05
    assert "control.speed_kp" in exp["set"]          # the bench's gains, explicit
    assert load_file(bench / "truth.toml").harmonic_drive.stiffness == 8876.0


def test_identify_writes_the_identified_set_with_its_provenance(identified, capsys):
    bench, out = identified
    assert sorted(p.name for p in out.iterdir() if p.suffix in (".toml", ".json", ".html")) == [
        "fit.json", "identified.toml", "report.html"]
    p = load_file(out / "identified.toml")
    assert abs(p.harmonic_drive.stiffness / 8876.0 - 1.0) < 0.05
    assert p.provenance["harmonic_drive.stiffness"] == "identified from identify.toml"
    assert main(["params", str(out / "identified.toml")]) == 0
    table = capsys.readouterr().out
    line = next(ln for ln in table.splitlines() if ln.startswith("harmonic_drive.stiffness"))
    assert "identified from identify.toml" in line
    # It is a complete set: it runs.
    assert sgcmg.simulate(p, 0.1).success


def test_fit_json_has_the_keys_of_the_contract(identified):
    _, out = identified
    fit = json.loads((out / "fit.json").read_text())
    for key in FIT_KEYS_SPEC:
        assert key in fit
    entry = fit["parameters"]["harmonic_drive.stiffness"]
    assert set(entry) >= {"estimate", "prior", "std_error", "ci95", "unit", "nuisance"}
    assert entry["ci95"][0] < entry["estimate"] < entry["ci95"][1] and entry["unit"] == "N·m/rad"
    assert fit["parameters"]["sensors.torque_offset@torque_twist.csv"]["nuisance"] is True
    assert set(fit["correlation"]) == {"keys", "matrix"}
    assert fit["residuals"]["torque_twist.csv"]["flexspline_torque"] > 0
    assert fit["converged"] is True and isinstance(fit["iterations"], int)


class _Nums(HTMLParser):
    def __init__(self):
        super().__init__()
        self.nums = []
        self.images = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "span" and a.get("class") == "num":
            self.nums.append((a["data-key"], float(a["data-value"])))
        if tag == "img" and a.get("src", "").startswith("data:image/png;base64,"):
            self.images += 1


def _lookup(data, key):
    for part in key.split("/"):
        part = part.replace("%2F", "/")
        data = data[int(part)] if isinstance(data, list) else data[part]
    return data


def test_report_numbers_are_those_of_fit_json(identified):
    _, out = identified
    fit = json.loads((out / "fit.json").read_text())
    parser = _Nums()
    parser.feed((out / "report.html").read_text())
    assert len(parser.nums) > 20 and parser.images >= 2
    for key, value in parser.nums:
        assert _lookup(fit, key) == pytest.approx(value, rel=1e-12, abs=0.0), key


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(_chromium() is None, reason="headless Chromium (Debian package 'chromium') not installed")
def test_report_renders_in_chromium(identified, tmp_path):
    _, out = identified
    cmd = [_chromium(), "--headless", "--disable-gpu", "--no-sandbox", "--disable-dev-shm-usage",
           "--virtual-time-budget=5000", "--dump-dom", (out / "report.html").as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    start = dom.index('id="render-check"')
    tag = dom[start:dom.index(">", start)]
    images = int(tag.split('data-images="')[1].split('"')[0])
    loaded = int(tag.split('data-loaded="')[1].split('"')[0])
    assert images >= 2 and loaded == images


def test_a_fit_that_does_not_converge_exits_1_with_results(identified, tmp_path, capsys):
    bench, _ = identified
    text = (bench / "identify.toml").read_text().replace("nuisance = false", "nuisance = false\nmax_evaluations = 1")
    spec = bench / "one-step.toml"
    spec.write_text(text)
    out = tmp_path / "stopped"
    rc = main(["identify", str(spec), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and "not converged" in err and len(err.strip().splitlines()) == 1
    fit = json.loads((out / "fit.json").read_text())
    assert fit["converged"] is False and (out / "identified.toml").exists() and (out / "report.html").exists()


def test_identify_from_python_returns_the_result(identified):
    bench, _ = identified
    res = sgcmg.identify(bench / "identify.toml")
    assert res.converged and abs(res.identified.harmonic_drive.hysteresis_coeff / 114.0 - 1.0) < 0.2
    assert res.to_json()["parameters"].keys() == res.parameters.keys()


def test_plan_reports_what_a_campaign_will_identify(tmp_path, capsys):
    """A staircase at one speed cannot tell the bearing's viscous term from its Coulomb term; the plan says
    so before any bench runs, and gives the others' expected standard errors."""
    plan = tmp_path / "plan.toml"
    plan.write_text('base = "seed-harmonic"\nfit = ["bearing.coulomb_torque", "bearing.viscous_coeff"]\n'
                    '[options]\nnuisance = false\n'
                    '[[experiment]]\nkind = "friction"\nrates_deg_s = [2.0]\nstep_duration = 5.0\n'
                    'noise = { i_q = 0.005, flexspline_torque = 0.05 }\n')
    out = tmp_path / "design"
    assert main(["identify", "--plan", str(plan), "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "plan.json").read_text())
    coul, visc = data["keys"]["bearing.coulomb_torque"], data["keys"]["bearing.viscous_coeff"]
    assert coul["identifiable"] and 0 < coul["relative_std_error"] < 0.05
    assert not visc["identifiable"] and "several speeds" in visc["reason"]
    assert "bearing.viscous_coeff" in capsys.readouterr().out


def test_campaign_from_a_plan(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text('base = "seed-harmonic"\n[truth]\n"harmonic_drive.stiffness" = 8000.0\n'
                    '[[experiment]]\nkind = "tracking"\nduration = 2.0\n'
                    '[[experiment]]\nkind = "tracking"\nscenario = "sine"\nduration = 2.0\nholdout = true\n')
    out = tmp_path / "bench"
    assert main(["experiment", "--plan", str(plan), "--out", str(out)]) == 0
    doc = tomllib.loads((out / "identify.toml").read_text())
    assert [e["file"] for e in doc["experiment"]] == ["01-tracking.csv", "02-tracking.csv"]
    assert doc["experiment"][1]["holdout"] is True and "holdout" not in doc["experiment"][0]
    assert load_file(out / "truth.toml").harmonic_drive.stiffness == 8000.0
    assert Path(out / "01-tracking.csv").read_text().startswith("t,gimbal_rate_cmd,motor_angle,gimbal_angle")
