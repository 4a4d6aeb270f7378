"""Statistical intervals, residual diagnostics and consider keys end to end, on torque–twist records.

The records are made by the replay's own model (no other numerics), so a clean record's residual is
its sensor noise; a drift added to the torque sensor, or a torque constant 5 % off in the servo that
made the record, is what the diagnostics must name.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from identify_helpers import (
    NOISE,
    OTHER_NUMERICS,
    TRUTH,
    add_to_column,
    ar1_series,
    gains,
    record,
    truth_params,
    write_spec,
)
from sgcmg.cli import main
from sgcmg.params import preset, with_overrides
from sgcmg.sim.records import read_columns, write_columns
from sgcmg.studies.identify import identify_file

TWIST = {"harmonic_drive.stiffness": 7500.0,
         "harmonic_drive.hysteresis_coeff": TRUTH["harmonic_drive.hysteresis_coeff"]}
K1 = "harmonic_drive.stiffness"


def _twist(folder, name, *, extra=None, consider=None, drift=0.0, noise=NOISE, sensors=True, seed=0, coloured=None,
           options=None, period=4.0, cycles=1):
    p = truth_params(TWIST, sensors=sensors, seed=seed)
    if extra:
        p = with_overrides(p, extra)
    path = record(folder, f"{name}.csv", "torque_twist", p, period=period, cycles=cycles)
    if drift:
        add_to_column(path, "flexspline_torque", lambda t: drift * t / t[-1])
    if coloured is not None:
        add_to_column(path, "flexspline_torque", coloured)
    spec = write_spec(folder, [{"kind": "torque_twist", "file": f"{name}.csv", "noise": noise}], fit=list(TWIST),
                      options={"nuisance": False, **(options or {})}, name=f"{name}.toml")
    if consider:
        text = spec.read_text().replace("[[experiment]]", f"[consider]\n{consider}\n[[experiment]]", 1)
        spec.write_text(text)
    return spec


def _inside(entry, truth, which="ci95"):
    lo, hi = entry[which]
    return lo <= truth <= hi


def test_clean_record_statistical_interval_is_the_noise_and_total_adds_the_terms(tmp_path):
    """The residual is the sensor noise: every diagnostic passes, the statistical standard error of K1 is
    far below the total (which carries the 1 % model error and the sign bands), the total is the
    quadrature sum of its listed parts, and the truth lies inside the statistical interval."""
    res = identify_file(_twist(tmp_path, "clean"))
    assert res.diagnostics["passed"], res.diagnostics["warnings"]
    k1 = res.parameters[K1]
    assert k1["interval"] == "statistical" and k1["quantile"] > 1.959
    assert k1["std_error"] < 0.05 * k1["std_error_total"]
    parts = k1["uncertainty_parts"]
    assert {"statistical", "model error"} <= set(parts)
    assert math.sqrt(sum(v**2 for v in parts.values())) == pytest.approx(k1["std_error_total"], rel=1e-9)
    assert _inside(k1, TWIST[K1]) and _inside(k1, TWIST[K1], "ci95_total")
    # The torque sensor's residual RMS matches its stated noise after the processing.
    noise = res.diagnostics["records"]["clean.csv"]["channels"]["flexspline_torque"]["noise"]
    assert 0.8 < noise["ratio"] < 1.25
    gain = res.diagnostics["records"]["clean.csv"]["consistency"]["torque_gain"]
    assert abs(gain["gain"] - 1.0) < 0.02


def test_a_drifting_torque_sensor_raises_the_trend_diagnostic(tmp_path, capsys):
    """0 → 0.5 N·m over the record on the torque sensor: the trend test names the record, the signal and a
    drifting offset, on the console even with ``--quiet``, and ``--strict`` makes it exit 1 with the
    results written (a clean record exits 0: the CLI tests)."""
    spec = _twist(tmp_path, "drift", drift=0.5)
    assert main(["identify", str(spec), "--out", str(tmp_path / "out"), "--quiet", "--strict"]) == 1
    err = capsys.readouterr().err
    assert "record drift.csv, signal flexspline_torque: residual drifts by" in err and "drifting sensor offset" in err
    assert "--strict" in err
    fit = json.loads((tmp_path / "out" / "fit.json").read_text())
    trend = fit["diagnostics"]["records"]["drift.csv"]["channels"]["flexspline_torque"]["trend"]
    assert not trend["passed"] and trend["change"] == pytest.approx(0.5, abs=0.1)
    assert fit["diagnostics"]["passed"] is False


def test_the_bench_torque_drift_key_raises_the_trend_diagnostic(tmp_path):
    """The same drift made by the bench's sensor model, ``sensors.torque_drift`` = 0.125 N·m/s over the 4 s
    record (0 → 0.5 N·m): the trend test fails with a change of 0.5 N·m and the warning names a drifting
    offset; the constant offset alone (the same record without the drift) passes it."""
    res = identify_file(_twist(tmp_path, "bench_drift", extra={"sensors.torque_drift": 0.125}))
    trend = res.diagnostics["records"]["bench_drift.csv"]["channels"]["flexspline_torque"]["trend"]
    assert not trend["passed"] and trend["change"] == pytest.approx(0.5, abs=0.1)
    assert any("bench_drift.csv, signal flexspline_torque: residual drifts by" in w and "drifting sensor offset" in w
               for w in res.diagnostics["warnings"])
    res = identify_file(_twist(tmp_path, "bench_steady"))
    assert res.diagnostics["records"]["bench_steady.csv"]["channels"]["flexspline_torque"]["trend"]["passed"]


def test_the_sign_bands_term_is_what_another_band_moves_the_estimates_by(tmp_path):
    """A record of the replay's own numerics fitted by the default replay and by one whose twist-rate band is 3
    times wider (the experiment's ``set``; the standstills left out of both): the first fit's term
    ``numerics: solver.twist_rate_band`` (numerics_uncertainty 3) is K1's and K_st's move between the two
    within 0.75-1.5 times.  The two sides of a band are far from symmetric; their half difference gave 0.47
    and 0.61 times.  Measured: move 6.05 and 4.00 statistical standard errors, term 5.09 and 4.98."""
    spec = _twist(tmp_path, "bands", options={"standstill": "leave_out", "model_error": 0.0})
    narrow = identify_file(spec)
    spec.write_text(spec.read_text() + 'set = { "solver.twist_rate_band" = 3e-4 }\n')
    wide = identify_file(spec)
    for key in TWIST:
        a, b = narrow.parameters[key], wide.parameters[key]
        move = abs(b["estimate"] - a["estimate"])
        assert move > 2.0 * a["std_error"], (key, move, a)   # the case: a move the statistical interval misses
        term = a["uncertainty_parts"]["numerics: solver.twist_rate_band"]
        assert 0.75 < term / move < 1.5, (key, term, move)


def test_the_replay_refines_a_plant_step_that_does_not_resolve_the_standstills(tmp_path):
    """The records' servo (K_st +50 %) at one plant step per tick leaves the motor's stuck state to the integrator:
    two steps move the replayed torque far beyond its noise.  The replay takes two steps and says so, and four
    then move nothing; with ``refine_step`` off it keeps one, and the fit names the setting to give.
    Measured: from one step, 214 times the noise (1.03 N·m RMS); at two, 8·10⁻⁵ times it."""
    lines = []
    fit = identify_file(_twist(tmp_path, "auto"), say=lines.append)
    step = fit.diagnostics["records"]["auto.csv"]["step"]
    assert (step["substeps"], step["refined"]) == (2, 4) and step["resolved"], step
    assert step["channels"]["flexspline_torque"]["ratio"] < 0.01, step
    refined = [line for line in lines if line.startswith("auto.csv: replayed at 2 plant steps per tick")]
    assert refined and "flexspline_torque" in refined[0], lines
    assert not any(line.startswith("note:") and "plant step" in line for line in lines), lines
    spec = _twist(tmp_path, "kept", options={"refine_step": False, "standstill": "fit"})
    lines = []
    kept = identify_file(spec, say=lines.append)
    step = kept.diagnostics["records"]["kept.csv"]["step"]
    assert (step["substeps"], step["refined"]) == (1, 2) and not step["resolved"], step
    assert step["channels"]["flexspline_torque"]["ratio"] > 10.0, step
    assert any(line.startswith("note: kept.csv") and '"solver.substeps" = 2' in line for line in lines), lines


def test_a_replay_step_too_coarse_for_the_intervals_is_named_and_its_term_is_the_bias(tmp_path):
    """A 12 s friction record made at two plant steps per tick (ideal encoders, so that the bench resolves it), the
    replay at one: twice as many move no compared signal beyond its noise, so the replay keeps one step, yet
    summed over the record that step error moves the estimates by several statistical standard errors.  The
    term ``numerics: solver.substeps@f.csv`` of the total intervals, the move from one step to two, is then
    each key's error to within 0.7-1.4 times (for the keys it moves by more than 3 standard errors), the
    total intervals hold the truth, and a warning names the key and the step to give.  Measured: K1 23.3
    standard errors off, the term 24.7; the bearing Coulomb torque 7.8 and 8.2."""
    ideal = {"sensors.motor_encoder_bits": 0, "sensors.gimbal_encoder_bits": 0}
    p = with_overrides(truth_params(), ideal)
    record(tmp_path, "f.csv", "friction", p, rates_deg_s=[0.05, 0.2, 1.0], step_duration=2.0)
    truth = {**TRUTH, "sensors.current_offset@f.csv": 0.01, "sensors.torque_offset@f.csv": 0.2}
    lines = []
    res = identify_file(write_spec(tmp_path, [{"kind": "friction", "file": "f.csv", "set": {**gains(p), **ideal},
                                               "noise": NOISE}]), say=lines.append)
    step = res.diagnostics["records"]["f.csv"]["step"]
    assert step["substeps"] == 1 and step["resolved"], step   # the case: every sample within its noise
    prior, checked = preset("seed-harmonic"), 0
    for key, v in res.parameters.items():
        if not v["identified"]:
            continue
        true = truth[key] if key in truth else prior.get(key)
        term = v["uncertainty_parts"]["numerics: solver.substeps@f.csv"]
        assert math.isclose(step["estimate_move"][key], term / v["std_error"], rel_tol=1e-9)
        assert v["ci95_total"][0] <= true <= v["ci95_total"][1], (key, v)
        if term > 3.0 * v["std_error"]:
            checked += 1
            assert 0.7 < abs(v["estimate"] - true) / term < 1.4, (key, v["estimate"], true, term)
    assert checked >= 4, step["estimate_move"]
    assert not res.diagnostics["passed"]
    assert any(line.startswith("warning: record f.csv: twice the replay's plant steps (2 per tick) move "
                               "harmonic_drive.stiffness") and '"solver.substeps" = 2' in line for line in lines), lines


def test_a_wrong_torque_constant_is_named_and_considering_it_covers_the_truth(tmp_path):
    """The servo of the record has K_t 5 % above the prior's: K1 comes out about 5 % low, far outside its
    statistical interval; the torque sensor's consistency with K_t·i_q·N (gain ≈ 1.05) and its residual
    RMS name the torque constant.  With motor.flux_linkage considered at 5 % (1 sigma), the total interval
    of K1 covers the truth and that term is most of it."""
    wrong = {"motor.flux_linkage": 0.05 * 1.05}
    res = identify_file(_twist(tmp_path, "kt", extra=wrong))
    k1 = res.parameters[K1]
    assert k1["estimate"] / TWIST[K1] - 1.0 < -0.03 and not _inside(k1, TWIST[K1])
    gain = res.diagnostics["records"]["kt.csv"]["consistency"]["torque_gain"]
    assert not gain["passed"] and gain["gain"] == pytest.approx(1.05, abs=0.015)
    assert any("motor.flux_linkage" in w and "kt.csv" in w for w in res.diagnostics["warnings"])
    res = identify_file(_twist(tmp_path, "ktc", extra=wrong, consider='"motor.flux_linkage" = { sigma_pct = 5 }'))
    k1 = res.parameters[K1]
    assert _inside(k1, TWIST[K1], "ci95_total")
    parts = k1["uncertainty_parts"]
    assert parts["consider: motor.flux_linkage"] > 0.9 * k1["std_error_total"]
    assert res.to_json()["consider"] == {"motor.flux_linkage": pytest.approx(0.0025)}


def test_a_torque_logged_with_its_sign_reversed_is_named(tmp_path):
    """The torque sensor's column negated: the motor-side balance reads it as −1.006 ± 0.005 times K_t·i_q·N,
    and the warning names a reversed sign, not a torque constant 200 % off."""
    spec = _twist(tmp_path, "neg")
    add_to_column(tmp_path / "neg.csv", "flexspline_torque",
                  lambda t: -2.0 * read_columns(tmp_path / "neg.csv").data["flexspline_torque"])
    res = identify_file(spec)
    gain = res.diagnostics["records"]["neg.csv"]["consistency"]["torque_gain"]
    assert gain["gain"] == pytest.approx(-1.0, abs=0.05) and not gain["passed"]
    named = [w for w in res.diagnostics["warnings"] if "flexspline_torque and i_q" in w]
    assert len(named) == 1 and "the opposite sign" in named[0] and "sign reversed" in named[0]
    assert "wrong torque constant" not in named[0]


def test_a_gap_in_the_log_across_the_peak_of_the_torque_ramp_is_bridged(tmp_path):
    """The log stops for 0.1 s (1.999 to 2.1 s) across the peak of the 1.5 A current triangle.  Held at its last
    row through the gap, i_q_cmd steps at the gap's end, and K_st came out 4.4 standard errors off (114.19 ±
    0.044 against 114).  Interpolated between the rows either side, the fit keeps K1, K_st and the 0.2 N·m offset
    within 3 standard errors and every diagnostic passes.  Its standstills (31 of 50 compared samples) are left
    out; the 10 more the sign bands move would leave too few to determine any key, so that fit is not kept."""
    spec = _twist(tmp_path, "gap")
    cols = read_columns(tmp_path / "gap.csv")
    keep = (cols.data["t"] < 1.9995) | (cols.data["t"] > 2.0995)
    write_columns(tmp_path / "gap.csv", cols.data["t"][keep], {k: v[keep] for k, v in cols.data.items() if k != "t"})
    spec.write_text(spec.read_text().replace('file = "gap.csv"', 'file = "gap.csv"\nresample = true'))
    lines = []
    with pytest.warns(UserWarning, match="1 gap"):
        res = identify_file(spec, say=lines.append)
    assert any("do not determine" in line for line in lines), lines
    assert res.diagnostics["records"]["gap.csv"]["standstill"]["band_sensitive_left_out"] == 0
    for key, true in (*TWIST.items(), ("sensors.torque_offset@gap.csv", 0.2)):
        v = res.parameters[key]
        assert abs(v["estimate"] - true) < 3.0 * v["std_error"], (key, v)
    assert res.diagnostics["passed"], res.diagnostics["warnings"]
    assert res.to_json()["records"]["gap.csv"]["resample"]["left_out_in_gaps"] == 100


@pytest.mark.slow
def test_a_record_of_other_sign_bands_is_fitted_again_without_the_motors_standstills(tmp_path, capsys):
    """A 16 s record made with other zero-speed bands (N·twist_rate_band/motor_speed_band 1.8 against the
    replay's 1.2) differs from the replay most while the motor stands at a load reversal, where the law
    leaves the torque's split between the hysteresis branch and the mesh friction to that ratio.  Fitted
    over them (standstill = 'fit') the residual there is far above the rest's, a warning names the
    option, and K_st misses by more than 3 statistical standard errors; by default ('auto') that check
    sends the fit round again without those samples, and once more without the samples the sign bands
    still move (BAND_SENSITIVE_NOISE: the motor breaking free, slowing to a reversal, crossing zero
    torque): K1 and K_st within 3 standard errors, the twist-rate band's term below half K1's standard
    error, the residual its noise, no warning.  A record of the replay's own bands is fitted once, over
    every sample.  Measured: fitted over them, residual 237 times the noise, z = −4.1 (K1) and −4.4 (K_st);
    without the 78 of 200 compared samples at the standstills, z = +1.15 and −1.09, the band's term 3.2
    of K1's standard error; without 66 more, z = −1.01 and −2.87 (the encoder's zero the same in every
    draw, so one draw of its count errors), the band's term 0.05."""
    def z(res, key):
        v = res.parameters[key]
        return (v["estimate"] - TWIST[key]) / v["std_error"]

    def torque(res, name):
        return res.diagnostics["records"][f"{name}.csv"]["channels"]["flexspline_torque"]["noise"]["ratio"]

    kept = identify_file(_twist(tmp_path, "kept", extra=OTHER_NUMERICS, period=8.0, cycles=2,
                                options={"standstill": "fit"}))
    still = kept.diagnostics["records"]["kept.csv"]["standstill"]
    assert not still["left_out"] and not still["passed"] and still["largest_ratio"] > 100.0
    assert any("kept.csv" in w and "options.standstill" in w for w in kept.diagnostics["warnings"])
    assert torque(kept, "kept") > 3.0 and abs(z(kept, "harmonic_drive.hysteresis_coeff")) > 3.0
    lines = []
    out = identify_file(_twist(tmp_path, "out", extra=OTHER_NUMERICS, period=8.0, cycles=2), say=lines.append)
    still = out.diagnostics["records"]["out.csv"]["standstill"]
    assert still["left_out"] and max(still["first_fit_residual_ratio"].values()) > 100.0
    assert 0.2 < still["samples"] / still["compared"] < 0.45, still
    assert any("fitting again without those samples" in line for line in lines)
    assert still["band_sensitive_left_out"] > 20 and any("more compared samples left out" in line for line in lines)
    assert not any(line.startswith("warning:") and "standstill" in line for line in lines)
    assert abs(z(out, K1)) < 3.0 and abs(z(out, "harmonic_drive.hysteresis_coeff")) < 3.0
    k1 = out.parameters[K1]
    assert k1["uncertainty_parts"]["numerics: solver.twist_rate_band"] < 0.5 * k1["std_error"], k1
    assert torque(out, "out") < 1.5 and out.diagnostics["passed"], out.diagnostics["warnings"]
    own = identify_file(_twist(tmp_path, "own", period=8.0, cycles=2))
    still = own.diagnostics["records"]["own.csv"]["standstill"]
    assert not still["left_out"] and still["passed"] and "first_fit_residual_ratio" not in still


def _ar1_noise(n, phi, sigma, seed):
    return ar1_series(np.random.default_rng(seed), n, phi, sigma)


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_statistical_intervals_cover_at_their_level_on_torque_twist_records(tmp_path, tau):
    """20 records of a 4 s torque–twist cycle differing only in their torque-sensor noise: white (0.5 N·m) or
    AR(1) with a time constant of 0.5 s (0.3 N·m).  Of the 60 statistical intervals of K1, K_st and the
    torque offset at least 50 contain the truth (if each covers with 95 %, fewer happen with probability
    under 1 %, the three of a record being correlated), and the standardised errors' RMS lies within
    0.5-2 (the interval's width within a factor 2 of the estimates' spread).  Measured: white 56 of 60
    (RMS 0.81, 0.61, 1.23); AR(1) 54 of 60 (0.78, 1.77, 1.96: 50 compared samples over 8 time constants
    leave the offset's correlation underestimated)."""
    inside, z = 0, []
    for seed in range(20):
        sigma = 0.5 if tau == 0.0 else 0.3
        coloured = None
        if tau:
            phi = math.exp(-1e-3 / tau)   # per sample at the records' 1 kHz

            def coloured(t, phi=phi, sigma=sigma, seed=seed):
                return _ar1_noise(t.size, phi, sigma, seed)

        spec = _twist(tmp_path, f"mc{seed}", sensors=False, seed=seed, noise={"flexspline_torque": sigma},
                      coloured=coloured, extra=None if tau else {"sensors.torque_noise": sigma})
        res = identify_file(spec)
        truth = {**TWIST, f"sensors.torque_offset@mc{seed}.csv": 0.0}
        for key, value in truth.items():
            entry = res.parameters[key]
            inside += _inside(entry, value)
            z.append((entry["estimate"] - value) / entry["std_error"])
    assert inside >= 50, (inside, z)
    assert 0.5 < math.sqrt(float(np.mean(np.square(z)))) < 2.0, z
