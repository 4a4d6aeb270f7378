"""Experiment design that chooses (`sgcmg identify --plan FILE --optimise`): the optimised campaign predicts
smaller standard errors than the given one, a fit to its synthetic records reaches them, the settings stay
within the bench's [limits], and bad limits are refused with one line naming the file, key, value and range."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from sgcmg.cli import main
from sgcmg.sim.records import read_columns
from sgcmg.studies.identify import load_spec
from sgcmg.studies.identify.design import PlanInformation
from sgcmg.studies.identify.estimation import KeyInfo
from sgcmg.studies.identify.optimise import apply_settings, campaign_limits, design_criterion, free_settings
from sgcmg.studies.identify.synthetic import experiment_duration

#: A torque–twist cycle of the geared seed servo with K1 and K_st requested, no plant nuisances, and the plan's
#: weights the sensor noise alone (model_error = 0), so that its expected standard errors are the Cramér–Rao
#: bounds a fit's statistical intervals estimate.
TINY = """base = "seed-harmonic"
fit = ["harmonic_drive.stiffness", "harmonic_drive.hysteresis_coeff"]
[options]
nuisance = false
model_error = 0.0
numerics_uncertainty = 1.0
[[experiment]]
kind = "torque_twist"
amplitude = {amplitude}
period = 4.0
cycles = {cycles}
noise = {{ i_q = 0.005, flexspline_torque = 0.05 }}
"""
KEYS = ("harmonic_drive.stiffness", "harmonic_drive.hysteresis_coeff")


def _plan(tmp_path, extra: str, amplitude: float = 0.8, cycles: int = 1):
    path = tmp_path / "plan.toml"
    path.write_text(TINY.format(amplitude=amplitude, cycles=cycles) + extra)
    return path


def test_optimised_settings_stay_within_the_limits(tmp_path, capsys):
    """The given cycle of 1.5 A breaks current_max = 1.0 A: the design starts from it clipped to the limit and
    never leaves the limits (the amplitude at most 1.0 A, the record at most duration_max); the plan it writes
    reads back as a plan with the chosen options, and its criterion is no worse than the clipped start's."""
    plan = _plan(tmp_path, "[limits]\ncurrent_max = 1.0\nduration_max = 6.0\n"
                           "[design]\nprior_samples = 0\nevaluations = 6\n", amplitude=1.5)
    out = tmp_path / "design"
    assert main(["identify", "--plan", str(plan), "--optimise", "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "plan.json").read_text())
    tt = data["settings"]["torque_twist-1"]
    assert tt["amplitude"]["before"] == 1.5 and tt["amplitude"]["after"] <= 1.0 + 1e-12
    assert tt["period"]["after"] <= 6.0 + 1e-9
    assert data["limits"]["current_max"] == {"value": 1.0, "unit": "A", "source": "[limits]",
                                             "touched": tt["amplitude"]["at_limit"]}
    assert data["evaluations"] <= 6 and data["score"]["after"] <= data["score"]["before"]
    spec = load_spec(out / "optimised-plan.toml", plan=True)
    opts = spec.experiments[0].options
    assert opts["amplitude"] == tt["amplitude"]["after"] and opts["period"] == tt["period"]["after"]
    assert spec.limits == {"current_max": 1.0, "duration_max": 6.0, "record_duration_max": 6.0}
    table = capsys.readouterr().out
    assert "harmonic_drive.stiffness" in table and "# limits: current_max = 1 A ([limits]" in table


@pytest.mark.slow
def test_optimised_campaign_predicts_smaller_errors_and_a_fit_reaches_them(tmp_path):
    """The design of two 4 s, 0.8 A cycles within 1.2 A and 16 s: the optimised campaign's expected standard
    errors of K1 and K_st are smaller than the given one's; its records, simulated by `sgcmg experiment --plan`
    from the prior and fitted by `sgcmg identify`, give statistical standard errors within 1.5 times the
    expected ones (either way) and errors within 3 times 1.5 of them; the records command at most 1.2 A and
    last at most 16 s.  From a servo with K1 +5 % and K_st +10 %, the fit's statistical intervals hold the truth.

    The expected errors are the prior's.  Away from it they move with where the motion's slow turns fall on
    the encoder's counts, whose error is the same in every record of one motion: at the design chosen here
    (1.06 A, 5.66 s), K1's standard error over servos with K1 +0, 1, 2.5, 4, 5 and 6 % was 1.37, 1.24, 2.19,
    2.60, 3.53 and 2.92·10⁻³ N·m/rad, against 1.33·10⁻³ expected; at the +5 %/+10 % servo 3.8 and 2.4 times
    the expected ones."""
    plan = _plan(tmp_path, "[limits]\ncurrent_max = 1.2\nduration_max = 16.0\n"
                           "[design]\nprior_samples = 1\nevaluations = 16\n", cycles=2)
    t0 = time.perf_counter()
    out = tmp_path / "design"
    assert main(["identify", "--plan", str(plan), "--optimise", "--out", str(out), "--quiet"]) == 0
    t_design = time.perf_counter() - t0
    data = json.loads((out / "plan.json").read_text())
    for key in KEYS:
        assert data["keys"][key]["after_data"] < data["keys"][key]["before_data"], (key, data["keys"][key])
    optimised = (out / "optimised-plan.toml").read_text()
    prior = {"harmonic_drive.stiffness": 6340.0, "harmonic_drive.hysteresis_coeff": 76.0}
    moved = {"harmonic_drive.stiffness": 6340.0 * 1.05, "harmonic_drive.hysteresis_coeff": 76.0 * 1.10}
    fits = {}
    for label, truth in (("prior", None), ("moved", moved)):
        plan_file = tmp_path / f"{label}.toml"
        plan_file.write_text(optimised + ("\n[truth]\n" + "".join(f'"{k}" = {v!r}\n' for k, v in truth.items())
                                          if truth else ""))
        bench = tmp_path / f"bench-{label}"
        assert main(["experiment", "--plan", str(plan_file), "--out", str(bench)]) == 0
        record = read_columns(bench / "01-torque_twist.csv").data
        assert np.max(np.abs(record["i_q_cmd"])) <= 1.2 + 1e-12
        assert record["t"][-1] <= 16.0
        fitted = tmp_path / f"fitted-{label}"
        assert main(["identify", str(bench / "identify.toml"), "--out", str(fitted), "--quiet"]) == 0
        fits[label] = json.loads((fitted / "fit.json").read_text())["parameters"]
    for key in KEYS:
        expected, fit = data["keys"][key]["after_data"], fits["prior"][key]
        assert 1 / 1.5 <= fit["std_error"] / expected <= 1.5, (key, fit["std_error"], expected)
        assert abs(fit["estimate"] - prior[key]) <= 3 * 1.5 * expected, (key, fit["estimate"])
        lo, hi = fits["moved"][key]["ci95"]
        assert lo <= moved[key] <= hi, (key, fits["moved"][key])
    print(f"design {t_design:.1f} s; " + "; ".join(
        f"{k}: before {data['keys'][k]['before_data']:.3g}, after {data['keys'][k]['after_data']:.3g}, "
        f"achieved {fits['prior'][k]['std_error']:.3g} (moved servo {fits['moved'][k]['std_error']:.3g})"
        for k in KEYS))


@pytest.mark.parametrize("table, words", [
    ("[limits]\ncurrent_max = -1.0\n", ["[limits] 'current_max' = -1.0", "expected a finite number > 0 [A]"]),
    ("[limits]\ncurrent_max = 50.0\n", ["[limits] 'current_max' = 50", "allowed 0 < current_max <= 6 [A]"]),
    ("[limits]\ncurent_max = 1.0\n", ["[limits]: unknown key 'curent_max'", "current_max"]),
    ("[limits]\nrate_max_deg_s = true\n", ["'rate_max_deg_s' = True", "> 0 [deg/s]"]),
    ("[limits]\nduration_max = 5.0\nrecord_duration_max = 6.0\n", ["'record_duration_max' = 6", "<= duration_max"]),
    ("[limits]\nduration_max = 2.0\n", ["'duration_max' = 2", "allowed: duration_max >= 4 [s]"]),
    ("[design]\ncriterion = \"E\"\n", ["[design] 'criterion' = 'E'", "allowed: 'D', 'A'"]),
])
def test_bad_limits_exit_2_naming_file_key_value_and_range(tmp_path, capsys, table, words):
    plan = _plan(tmp_path, table)
    rc = main(["identify", "--plan", str(plan), "--optimise", "--out", str(tmp_path / "design"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sgcmg: error:") and str(plan) in err, err
    for w in words:
        assert w in err, (w, err)
    assert not (tmp_path / "design").exists()


def test_limits_belong_in_a_plan_and_optimise_needs_one(tmp_path, capsys):
    ident = tmp_path / "identify.toml"
    ident.write_text('base = "seed-harmonic"\n[limits]\ncurrent_max = 1.0\n'
                     '[[experiment]]\nkind = "tracking"\nfile = "none.csv"\n')
    assert main(["identify", str(ident), "--out", str(tmp_path / "o")]) == 2
    assert "[limits] belongs in a plan" in capsys.readouterr().err
    assert main(["identify", str(ident), "--optimise"]) == 2
    assert "give --plan FILE --out DIR" in capsys.readouterr().err
    assert main(["identify", "--plan", str(_plan(tmp_path, "")), "--optimise"]) == 2
    assert "give --out DIR" in capsys.readouterr().err


def _info(J: np.ndarray, roles: list[str]) -> PlanInformation:
    keys = [KeyInfo(f"k{i}", 1.0, 1.0, 1.0, 0.1, 10.0, "-", role) for i, role in enumerate(roles)]
    return PlanInformation(keys, J, {}, list(range(len(roles))), {}, [], 0, None,
                           np.zeros(J.shape[0]), [slice(0, J.shape[0])], [None])


def test_criterion_is_the_schur_complement_of_the_requested_keys():
    """White residuals: the D criterion is −log det of J_rᵀJ_r − J_rᵀJ_n(J_nᵀJ_n)⁻¹J_nᵀJ_r and the A criterion the
    trace of its inverse, the nuisance key marginalised (not held: holding it would give log det J_rᵀJ_r)."""
    rng = np.random.default_rng(3)
    J = rng.standard_normal((200, 3))
    J[:, 2] += 0.8 * J[:, 0]                 # a nuisance correlated with the first requested key
    info = _info(J, ["requested", "requested", "nuisance"])
    Jr, Jn = J[:, :2], J[:, 2:]
    schur = Jr.T @ Jr - Jr.T @ Jn @ np.linalg.solve(Jn.T @ Jn, Jn.T @ Jr)
    assert design_criterion(info, "D") == pytest.approx(-np.linalg.slogdet(schur)[1], rel=1e-9)
    assert design_criterion(info, "A") == pytest.approx(np.trace(np.linalg.inv(schur)), rel=1e-9)
    assert design_criterion(info, "D") > -np.linalg.slogdet(Jr.T @ Jr)[1] + 0.1


def _plan_box(tmp_path, text: str):
    """(spec, limits, free settings) of the plan file ``text`` written into ``tmp_path``."""
    plan = tmp_path / "plan.toml"
    plan.write_text(text)
    spec = load_spec(plan, plan=True)
    limits = campaign_limits(spec)
    return spec, limits, free_settings(spec, limits)


def test_campaign_longer_than_duration_max_is_scaled_into_it(tmp_path):
    """Two records whose settings ask for 2 × 30 s within duration_max = 24 s are shortened together to 24 s, each
    at most record_duration_max, the currents at most current_max: no kernel run needed to see it."""
    spec, limits, settings = _plan_box(
        tmp_path, 'base = "seed-harmonic"\n[limits]\ncurrent_max = 1.0\nduration_max = 24.0\n'
                  'record_duration_max = 15.0\n[[experiment]]\nkind = "torque_twist"\nperiod = 8.0\ncycles = 2\n'
                  '[[experiment]]\nkind = "frequency_response"\nduration = 20.0\n')
    assert {s.name: s.high for s in settings if s.index == 1} == {"amplitude": 1.0, "period": 7.5}
    out = apply_settings(spec, settings, np.ones(len(settings)), limits)
    lengths = [experiment_duration(e.kind.name, e.options) for e in out.experiments]
    assert sum(lengths) == pytest.approx(24.0) and max(lengths) <= 15.0
    assert out.experiments[0].options["amplitude"] == 1.0 and out.experiments[1].options["amplitude"] == 1.0
    assert lengths[0] / lengths[1] == pytest.approx(1.0)    # both asked for 15 s, both scaled alike


def test_every_kind_has_settings_within_the_limits(tmp_path):
    """The example campaign (friction, torque_twist, frequency_response, tracking, a holdout) with [limits]: at
    the corners and the middle of the settings' box, every commanded current and rate and every length keeps to
    the limits, the staircase keeps its number of plateaus, and the holdout is left as written."""
    text = (Path(__file__).resolve().parents[1] / "examples" / "bench-campaign.toml").read_text()
    plan = tmp_path / "campaign.toml"
    plan.write_text(text.replace("\n[truth]\n", "\n[limits]\ncurrent_max = 1.0\nrate_max_deg_s = 10.0\n"
                                                "duration_max = 70.0\nrecord_duration_max = 25.0\n\n[truth]\n"))
    spec = load_spec(plan, plan=True)
    limits = campaign_limits(spec)
    settings = free_settings(spec, limits)
    assert {s.label for s in settings} == {"friction-1", "torque_twist-2", "frequency_response-3", "tracking-4"}
    for x in (0.0, 0.5, 1.0):
        out = apply_settings(spec, settings, np.full(len(settings), x), limits)
        fr, tt, frf, tr, hold = out.experiments
        lengths = [experiment_duration(e.kind.name, e.options) for e in (fr, tt, frf, tr)]
        assert sum(lengths) <= 70.0 * (1 + 1e-9) and max(lengths) <= 25.0 * (1 + 1e-9), lengths
        assert len(fr.options["rates_deg_s"]) == 5 and max(fr.options["rates_deg_s"]) <= 10.0
        assert tt.options["amplitude"] <= 1.0 and frf.options["amplitude"] <= 1.0
        assert abs(frf.options["rate_deg_s"]) <= 10.0 and abs(tr.options["rate_deg_s"]) <= 10.0
        assert 0 < frf.options["band"][0] < frf.options["band"][1] <= 0.9 * frf.cutoff_hz
        assert hold.options == spec.experiments[4].options


def test_total_criterion_widens_by_the_keys_held_at_their_prior():
    """errors = "total": a nuisance key confounded with a requested one is held at its prior, and the criterion
    takes its ±prior_uncertainty as the total intervals do: C = (J_rᵀJ_r)⁻¹ + u²·S·Sᵀ, S = lstsq(J_r, J_held)."""
    rng = np.random.default_rng(5)
    J = rng.standard_normal((300, 3))
    J[:, 2] = J[:, 0] + 0.01 * rng.standard_normal(300)   # sine to the first column ≈ 0.01: confounded
    info = _info(J, ["requested", "requested", "nuisance"])
    kept, dropped = info.selection()
    assert kept == ["k0", "k1"] and dropped["k2"]["reason"] == "confounded"
    Jr = J[:, :2]
    S = np.linalg.lstsq(Jr, J[:, 2:], rcond=None)[0]
    C = np.linalg.inv(Jr.T @ Jr) + 0.3**2 * S @ S.T
    assert design_criterion(info, "D") == pytest.approx(np.linalg.slogdet(np.linalg.inv(Jr.T @ Jr))[1], rel=1e-9)
    assert design_criterion(info, "D", "total", 0.3) == pytest.approx(np.linalg.slogdet(C)[1], rel=1e-9)
    assert design_criterion(info, "A", "total", 0.3) == pytest.approx(np.trace(C), rel=1e-9)


def test_the_given_campaign_is_the_search_start(tmp_path):
    """Within its limits, the given campaign's own settings map to a point of the box that gives back the same
    options: the search starts from the campaign written, a staircase's uneven plateaus included."""
    spec, limits, settings = _plan_box(
        tmp_path, 'base = "seed-harmonic"\n[limits]\nrate_max_deg_s = 30.0\nduration_max = 100.0\n'
                  '[[experiment]]\nkind = "friction"\nrates_deg_s = [0.05, 0.2, 1.0, 5.0, 20.0]\n'
                  '[[experiment]]\nkind = "tracking"\nscenario = "sine"\nrate_deg_s = 5.0\nduration = 12.0\n')
    given = {1: {"rate_low_deg_s": 0.05, "rate_high_deg_s": 20.0, "step_duration": 3.0},
             2: {"rate_deg_s": 5.0, "duration": 12.0, "period": 10.0}}
    x0 = np.array([s.coordinate(given[s.index][s.name]) for s in settings])
    out = apply_settings(spec, settings, x0, limits)
    assert out.experiments[0].options["rates_deg_s"] == pytest.approx([0.05, 0.2, 1.0, 5.0, 20.0], rel=1e-12)
    for name in ("step_duration",):
        assert out.experiments[0].options[name] == pytest.approx(spec.experiments[0].options[name], rel=1e-12)
    for name in ("rate_deg_s", "duration", "period"):
        assert out.experiments[1].options[name] == pytest.approx(spec.experiments[1].options[name], rel=1e-12)
