"""Static torque–twist records: the compliance laws in closed form, their fit, the comparison and the input checks.

The fits run on records made by a known law (tests/static_records.py) with noise, jittered timestamps and
constant offsets: each recovers its own law's values within the 95 % interval it states, and BIC ranks the
law that made the record first.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from sgcmg import ParameterError
from sgcmg.models.harmonic_drive import dahl_hysteresis_after, dahl_hysteresis_path, three_slope_torque
from sgcmg.sim.records import read_columns, write_columns
from sgcmg.studies.identify import identify_file, load_spec
from sgcmg.studies.identify.static import LAWS, fit_law, load_static_record, play, turned
from static_records import DAHL, SEED, THREE_SLOPE, torque_path, twist_path, write_identification, write_static_record

K1, K2, K3, T1, T2, HL = 6000.0, 9000.0, 11000.0, 20.0, 60.0, 3e-4


# -- the laws in closed form -------------------------------------------------------------------------------------

def test_three_slope_static_torque_at_given_twists():
    """T(Δθ) on each slope, by hand: θ1 = T1/K1 = 3.333 mrad, θ2 = θ1 + (T2 − T1)/K2 = 7.778 mrad."""
    th1, th2 = T1 / K1, T1 / K1 + (T2 - T1) / K2
    for tw, expected in ((0.002, K1 * 0.002), (0.005, T1 + K2 * (0.005 - th1)), (0.01, T2 + K3 * (0.01 - th2))):
        assert three_slope_torque(tw, 0.0, K1, K2, K3, T1, T2, 0.0) == pytest.approx(expected, rel=1e-12)
        assert three_slope_torque(-tw, 0.0, K1, K2, K3, T1, T2, 0.0) == pytest.approx(-expected, rel=1e-12)


def test_three_slope_continuous_at_the_breakpoints_and_band_width():
    th1, th2 = T1 / K1, T1 / K1 + (T2 - T1) / K2
    for th, t in ((th1, T1), (th2, T2)):
        below = three_slope_torque(th * (1 - 1e-12), 0.0, K1, K2, K3, T1, T2, 0.0)
        above = three_slope_torque(th * (1 + 1e-12), 0.0, K1, K2, K3, T1, T2, 0.0)
        assert below == pytest.approx(t, rel=1e-9) and above == pytest.approx(t, rel=1e-9)
    # The loading branch crosses zero torque at −H_L/2, the unloading one at +H_L/2: a loop H_L wide.
    assert three_slope_torque(-HL / 2, 1.0, K1, K2, K3, T1, T2, HL) == 0.0
    assert three_slope_torque(HL / 2, -1.0, K1, K2, K3, T1, T2, HL) == 0.0
    # Loading above unloading by K·H_L on a slope (energy lost per cycle).
    up = three_slope_torque(0.005, 1.0, K1, K2, K3, T1, T2, HL)
    down = three_slope_torque(0.005, -1.0, K1, K2, K3, T1, T2, HL)
    assert up - down == pytest.approx(K2 * HL, rel=1e-9)


def test_dahl_saturation_closed_form():
    """A monotone twist from z = 0: z = T_h·(1 − exp(−σ·Δθ/T_h)), saturating at T_h (and −T_h backwards)."""
    t_h, sigma = 3.0, 3e4
    for tw in (1e-5, 1e-4, 1e-3):
        assert dahl_hysteresis_after(0.0, tw, t_h, sigma) == pytest.approx(t_h * (1 - math.exp(-sigma * tw / t_h)),
                                                                           rel=1e-12)
    steps = np.full(1000, 1e-5)
    z = dahl_hysteresis_path(steps, 0.0, t_h, sigma, np.empty(steps.size))
    assert np.all(np.diff(z[:100]) > 0) and np.all(np.diff(z) >= 0) and z[-1] == pytest.approx(t_h, rel=1e-12)
    assert dahl_hysteresis_path(-steps, 0.0, t_h, sigma, np.empty(steps.size))[-1] == pytest.approx(-t_h, rel=1e-12)


def test_dahl_energy_per_cycle():
    """∮ z dΔθ over a steady symmetric cycle ±A equals 4·T_h·(A − (T_h/σ)·tanh(σA/T_h))."""
    t_h, sigma, amp = 3.0, 3e4, 4e-4
    tw = amp * np.sin(np.linspace(0.0, 6 * np.pi, 60001))
    steps = np.diff(tw, prepend=0.0)
    z = dahl_hysteresis_path(steps, 0.0, t_h, sigma, np.empty(steps.size))
    last = slice(40000, None)   # the third cycle: steady (the start transient decays within a few T_h/σ)
    work = float(np.sum(0.5 * (z[last][1:] + z[last][:-1]) * np.diff(tw[last])))
    expected = 4 * t_h * (amp - t_h / sigma * math.tanh(sigma * amp / t_h))
    assert work == pytest.approx(expected, rel=1e-4)


def test_play_and_turning_points():
    x = np.concatenate([np.linspace(0, 1, 11), np.linspace(0.9, 0.0, 10)])
    p, d = play(x, 0.25)
    assert d[0] == 0 and d[3] == 1 and d[-1] == -1
    assert np.all(np.abs(p - x) <= 0.25 + 1e-12)
    # the play lags x by 0.25, so it turns once x is 0.5 below the top (row 16); turned() moves that to the top
    assert np.flatnonzero(np.diff(d) < 0)[0] + 1 == 16
    assert np.flatnonzero(np.diff(turned(d, x)) < 0)[0] + 1 == 10


# -- fits of known laws -----------------------------------------------------------------------------------------

def _fit(tmp_path, law, values, **kw):
    write_static_record(tmp_path / f"{law}.csv", law, values, **kw)
    path = write_identification(tmp_path / f"{law}.toml", f"{law}.csv")
    lines = []
    return identify_file(path, say=lines.append), lines


def _assert_recovered(result, law, values):
    """Each true value within 3 standard errors of its estimate (99.7 % each, about 98 % for six keys jointly:
    one record; the 95 % intervals' coverage is measured over ten records in the slow test), and each
    interval informative."""
    entries = result.model_comparison[law]["parameters"]
    for key, true in values.items():
        e = entries[key]
        assert abs(e["estimate"] - true) <= 3.0 * e["std_error"], (key, true, e)
        lo, hi = e["ci95"]
        assert hi - lo < 0.1 * abs(true), (key, lo, hi)


def test_three_slope_record_recovered_and_ranked_first(tmp_path):
    result, lines = _fit(tmp_path, "three_slope", THREE_SLOPE)
    _assert_recovered(result, "three_slope", THREE_SLOPE)
    mc = result.model_comparison
    assert mc["best"] == "three_slope"
    assert min(mc[n]["delta_bic"] for n in ("seed", "dahl")) > 1000
    assert mc["three_slope"]["residual_rms"] == pytest.approx(0.2, rel=0.25)   # about the torque noise
    assert any("resampled" in line and "uniform grid" in line for line in lines)
    rec = result.to_json()["records"]["three_slope.csv"]
    assert rec["resample"]["step_s"] == pytest.approx(2e-3, rel=0.01)


def test_seed_record_recovered_and_ranked_first(tmp_path):
    result, _ = _fit(tmp_path, "seed", SEED)
    _assert_recovered(result, "seed", SEED)
    mc = result.model_comparison
    assert mc["best"] == "seed" and min(mc[n]["delta_bic"] for n in ("three_slope", "dahl")) > 1000
    # the simulator's law is the seed's: its keys are the fit's parameters and the identified set's values
    assert result.law == "seed"
    hd = result.identified.harmonic_drive
    assert hd.stiffness == result.parameters["harmonic_drive.stiffness"]["estimate"]
    # both offsets determined under the seed law (its |Δθ|^α term is not linear in the twist)
    off = result.parameters["offset.flexspline_torque@seed.csv"]
    assert abs(off["estimate"] - 1.5) <= 3.0 * off["std_error"]


@pytest.mark.slow
@pytest.mark.parametrize("law, values", [("three_slope", THREE_SLOPE), ("seed", SEED)])
def test_static_intervals_cover_over_ten_records(tmp_path, law, values):
    """Over ten records (noise seeds) the 95 % intervals of the law's keys and both offsets hold the true
    value about 95 % of the time, and the estimates scatter by their standard errors (RMS of z ≈ 1)."""
    z, inside = [], []
    truth = {**values, f"offset.twist@{law}.csv": 1e-4, f"offset.flexspline_torque@{law}.csv": 1.5}
    for seed in range(1, 11):
        write_static_record(tmp_path / f"{law}.csv", law, values, seed=seed)
        spec = load_spec(write_identification(tmp_path / f"{law}.toml", f"{law}.csv", compare=False))
        exp = spec.experiments[0]
        params = fit_law(LAWS[law], [load_static_record(exp, spec.base)], {exp.label: exp.offsets}).entries()
        for key, true in truth.items():
            e = params[key]
            z.append((e["estimate"] - true) / e["std_error"])
            inside.append(e["ci95"][0] <= true <= e["ci95"][1])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 < rms < 1.5, rms
    assert np.mean(inside) >= 0.85, np.mean(inside)


def test_dahl_record_ranked_first_and_offsets_confounded(tmp_path):
    result, _ = _fit(tmp_path, "dahl", DAHL)
    mc = result.model_comparison
    assert mc["best"] == "dahl" and min(mc[n]["delta_bic"] for n in ("three_slope", "seed")) > 1000
    entries = mc["dahl"]["parameters"]
    for key, true in DAHL.items():
        lo, hi = entries[key]["ci95"]
        assert lo <= true <= hi, (key, true, lo, hi)
    # T = K·Δθ + z: a twist offset and a torque offset act alike; the later one is held, not given a false interval
    assert entries["offset.flexspline_torque@dahl.csv"]["ci95"] is None


def _spring_record(path, *, delay=0.0, loss=0.0, torque_noise=0.2, seed=3, three_slope=None):
    """A three-slope record (500 Hz, uniform, two 4 s cycles to ±100 N·m, no offsets; THREE_SLOPE updated by
    ``three_slope``) whose torque column is the torque ``delay`` seconds earlier than the twist's."""
    rng = np.random.default_rng(seed)
    t = np.arange(4000) * 2e-3
    values = {**THREE_SLOPE, **(three_slope or {}), "harmonic_drive.hysteresis_loss": loss}
    twist = twist_path("three_slope", values, torque_path(t, 100.0, 4.0))
    torque = torque_path(t - delay, 100.0, 4.0) + torque_noise * rng.standard_normal(t.size)
    write_columns(path, t, {"twist": twist + 2e-6 * rng.standard_normal(t.size), "flexspline_torque": torque})


def test_a_loop_running_the_wrong_way_is_named_with_the_delay_that_gives_it(tmp_path):
    """A spring without hysteresis whose torque is logged 10 ms late: at the same twist the loading branch lies
    below the unloading one by 2·τ·|dT/dt| (the cosine cycle's mean |dT/dt| is 4·100/4 = 100 N·m/s: 2 N·m),
    which no law dissipating energy gives.  The warning names the delay within 10 %.  The same spring logged
    on time shows no loop, and a three-slope loop of H_L = 0.3 mrad lies up by K·H_L, between K1·H_L and K3·H_L."""
    _spring_record(tmp_path / "late.csv", delay=0.01)
    path = write_identification(tmp_path / "late.toml", "late.csv", resample=False, offsets=(), compare=False)
    lines = []
    result = identify_file(path, say=lines.append)
    loop = result.to_json()["records"]["late.csv"]["loop"]
    assert loop["reversed"] and loop["delay_s"] == pytest.approx(0.01, rel=0.1), loop
    (warning,) = result.diagnostics["warnings"]
    assert "runs the wrong way" in warning and "0.01" in warning and f"warning: {warning}" in lines
    assert not result.diagnostics["passed"]
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "sgcmg", "identify", str(path), "--out", str(out), "--strict"],
                         capture_output=True, text=True)
    assert run.returncode == 1 and "wrong way" in run.stderr and (out / "fit.json").exists(), run.stderr
    for name, loss in (("on_time", 0.0), ("lossy", HL)):
        _spring_record(tmp_path / f"{name}.csv", loss=loss)
        path = write_identification(tmp_path / f"{name}.toml", f"{name}.csv", resample=False, offsets=(), compare=False)
        rec = load_static_record(load_spec(path).experiments[0], load_spec(path).base)
        loop = rec.info["loop"]
        assert not loop["reversed"], (name, loop)
        if loss:
            assert K1 * HL < 2.0 * loop["half_height_n_m"] < K3 * HL, loop
        else:
            assert abs(loop["half_height_n_m"]) < 0.02, loop


def test_a_key_on_its_bound_keeps_its_standard_error_and_is_named(tmp_path):
    """The seed law fitted to a linear spring (K = 6000 N·m/rad, no loop) with white torque noise: K_st's unbounded
    estimate falls below 0 for about half the noise draws, and there it ends on its lower bound 0, where α has no
    effect.  The model is then linear, T = K1·Δθ + K_st·|Δθ|^α·branch, and K_st's standard error is the
    least-squares one, σ·√[(AᵀA)⁻¹]₂₂, A those two columns and σ the residual's RMS, whatever scale the fit
    gives the key near 0.  Its interval is clipped at the bound and the key named.  Of ten draws, the first on
    the bound is taken (all ten miss it with odds 1 in 1024)."""
    linear = {"harmonic_drive.stiffness_2": K1, "harmonic_drive.stiffness_3": K1}
    for seed in range(10):
        _spring_record(tmp_path / f"spring{seed}.csv", seed=seed, three_slope=linear)
        path = write_identification(tmp_path / f"spring{seed}.toml", f"spring{seed}.csv", resample=False, offsets=(),
                                    compare=False)
        result = identify_file(path)
        k_st, alpha = (result.parameters[f"harmonic_drive.{k}"] for k in ("hysteresis_coeff", "hysteresis_exp"))
        if k_st.get("at_bound"):
            break
    assert k_st["at_bound"] == "lower" and k_st["ci95"][0] == 0.0 and alpha["std_error"] is None, (k_st, alpha)
    assert "lower bound 0" in result.at_bound["harmonic_drive.hysteresis_coeff"]
    rec = result.records[0]
    used = rec.used
    A = np.column_stack([rec.twist[used], np.abs(rec.twist[used]) ** alpha["estimate"] * rec.branch[used]])
    sigma = result.residuals[f"spring{seed}.csv"]["flexspline_torque"]
    expected = sigma * math.sqrt(np.linalg.inv(A.T @ A)[1, 1])
    assert k_st["std_error"] == pytest.approx(expected, rel=0.01), (k_st, expected)


def test_motor_current_torque_and_angles(tmp_path):
    """torque_source = "motor_current": T = K_t·i_q·N with the prior's K_t, stated; twist from motor_angle/N."""
    t, twist, torque = write_static_record(tmp_path / "r.csv", "three_slope", THREE_SLOPE, jitter=0.0,
                                           columns="angles", torque_offset=0.0)
    kt_n = 0.3 * 120.0
    data = np.genfromtxt(tmp_path / "r.csv", delimiter=",", names=True)
    rows = ["t,motor_angle,i_q"] + [f"{a:.12g},{b:.12g},{c / kt_n:.12g}" for a, b, c in
                                    zip(data["t"], data["motor_angle"], data["flexspline_torque"])]
    (tmp_path / "r.csv").write_text("\n".join(rows) + "\n")
    path = write_identification(tmp_path / "r.toml", "r.csv", resample=False, offsets=("twist",), compare=False,
                                extra='torque_source = "motor_current"\n')
    lines = []
    result = identify_file(path, say=lines.append)
    ts = result.to_json()["records"]["r.csv"]["torque_source"]
    assert ts["source"] == "motor_current" and ts["torque_constant_n_m_per_a"] == pytest.approx(0.3)
    assert any("K_t" in line and "0.3" in line for line in lines)
    assert result.model_comparison is None and result.law == "seed"


def test_a_torque_constant_5_percent_off_is_covered_when_considered(tmp_path):
    """torque_source = "motor_current" from a motor whose K_t is 5 % above the prior's: T = K_t·i_q·N reads 1/1.05
    of the torque, so every torque-valued key of the law comes out 4.8 % low, far outside its statistical interval.
    With K_t considered at 5 % (and N at 1 %) each such key's part is exactly 5 % (1 %) of its estimate (the law
    scales with the torque), the exponent's is 0, and the total interval holds the truth."""
    write_static_record(tmp_path / "r.csv", "seed", SEED, jitter=0.0, columns="angles", torque_offset=0.0)
    data = np.genfromtxt(tmp_path / "r.csv", delimiter=",", names=True)
    kt_n = 1.05 * 0.3 * 120.0
    rows = ["t,motor_angle,i_q"] + [f"{a:.12g},{b:.12g},{c / kt_n:.12g}" for a, b, c in
                                    zip(data["t"], data["motor_angle"], data["flexspline_torque"])]
    (tmp_path / "r.csv").write_text("\n".join(rows) + "\n")
    path = write_identification(tmp_path / "r.toml", "r.csv", resample=False, offsets=("twist", "i_q"),
                                compare=False, extra='torque_source = "motor_current"\n')
    plain = identify_file(path).parameters
    path.write_text(path.read_text() + '\n[consider]\n"motor.flux_linkage" = { sigma_pct = 5 }\n'
                    '"harmonic_drive.ratio" = { sigma = 1.2 }\n')
    considered = identify_file(path).parameters
    for key in ("harmonic_drive.stiffness", "harmonic_drive.hysteresis_coeff"):
        true, v = SEED[key], considered[key]
        assert plain[key]["estimate"] == pytest.approx(true / 1.05, rel=0.02)
        assert not plain[key]["ci95"][0] <= true <= plain[key]["ci95"][1] and "ci95_total" not in plain[key]
        parts = v["uncertainty_parts"]
        assert parts["consider: motor.flux_linkage"] == pytest.approx(0.05 * v["estimate"], rel=1e-6)
        assert parts["consider: harmonic_drive.ratio"] == pytest.approx(0.01 * v["estimate"], rel=1e-6)
        assert v["std_error_total"] == pytest.approx(math.sqrt(sum(x * x for x in parts.values())), rel=1e-12)
        assert v["ci95_total"][0] <= true <= v["ci95_total"][1]
    alpha = considered["harmonic_drive.hysteresis_exp"]["uncertainty_parts"]
    assert alpha["consider: motor.flux_linkage"] < 1e-6 * alpha["statistical"]


def test_consider_with_static_records_only_for_a_motor_current_torque(tmp_path):
    (tmp_path / "r.csv").write_text("t,twist,flexspline_torque\n0,0,0\n")
    path = write_identification(tmp_path / "r.toml", "r.csv", compare=False, offsets=("twist",))
    text = path.read_text()
    path.write_text(text + '\n[consider]\n"motor.flux_linkage" = { sigma_pct = 5 }\n')
    with pytest.raises(ParameterError, match=r"no static record takes its torque from the motor current"):
        load_spec(path)
    path.write_text(text + 'torque_source = "motor_current"\n[consider]\n"motor.rotor_inertia" = { sigma_pct = 5 }\n')
    with pytest.raises(ParameterError, match=r"\[consider\] 'motor.rotor_inertia': a static fit depends on no held "
                                             r"key but .*'motor.flux_linkage', 'harmonic_drive.ratio'"):
        load_spec(path)


# -- input checks (exit 2 lines) ----------------------------------------------------------------------------------

def _record(tmp_path, rows, header="t,twist,flexspline_torque", **kw):
    (tmp_path / "r.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    return write_identification(tmp_path / "r.toml", "r.csv", compare=False, **kw)


def _good_rows(n=400, dt=1e-2):
    t = np.arange(n) * dt
    tq = 50 * np.sin(2 * np.pi * t / 2.0)
    return [f"{a:.9g},{b / 6000:.9g},{b:.9g}" for a, b in zip(t, tq)]


def test_non_uniform_time_refused_without_resample(tmp_path):
    rows = _good_rows()
    rows[40] = "0.4031," + rows[40].split(",", 1)[1]
    path = _record(tmp_path, rows, resample=False)
    with pytest.raises(ParameterError, match=r"r\.csv: line 42: .*resample = true"):
        identify_file(path)


def test_backward_time_refused(tmp_path):
    rows = _good_rows()
    rows[41] = "0.39," + rows[41].split(",", 1)[1]
    with pytest.raises(ParameterError, match=r"line 43: t = 0.39 s is not after"):
        identify_file(_record(tmp_path, rows))


def test_repeated_times_merged_with_resample_and_refused_without(tmp_path):
    """A timestamp coarser than the sampling: rows 0.40 and 0.41 both stamped 0.40 (lines 42 and 43).  With
    resample = true they are merged into their mean and the record resampled, the note naming the line;
    without it the line and the option are named."""
    rows = _good_rows()
    rows[41] = "0.40," + rows[41].split(",", 1)[1]
    with pytest.raises(ParameterError, match=r"line 43: t repeats the previous row's time; set resample = true"):
        identify_file(_record(tmp_path, rows, resample=False))
    spec = load_spec(_record(tmp_path, rows))
    rec = load_static_record(spec.experiments[0], spec.base)
    note = rec.info["resample"]
    assert note["merged_rows"] == 1 and note["first_repeat_line"] == 43 and "line 43" in note["note"]
    assert rec.t.size == 400 and np.allclose(np.diff(rec.t), 1e-2)
    # t = 0.40 holds the mean of the two rows; t = 0.41 lies halfway between it and t = 0.42
    tw = [float(r.split(",")[1]) for r in rows]
    assert rec.twist[40] == pytest.approx(0.5 * (tw[40] + tw[41]), rel=1e-9)
    assert rec.twist[41] == pytest.approx(0.5 * (rec.twist[40] + tw[42]), rel=1e-9)


def test_nan_and_empty_values_refused_without_resample(tmp_path):
    for cell in ("nan", "NaN", ""):
        rows = _good_rows()
        rows[10] = rows[10].rsplit(",", 1)[0] + "," + cell
        with pytest.raises(ParameterError, match=r"line 12: 'flexspline_torque' is empty \(or nan\); .*set resample "
                                                 r"= true"):
            identify_file(_record(tmp_path, rows, resample=False))
    rows = _good_rows()
    rows[10] = rows[10].rsplit(",", 1)[0] + ",inf"
    with pytest.raises(ParameterError, match=r"line 12: 'flexspline_torque' = 'inf': values must be finite"):
        identify_file(_record(tmp_path, rows, resample=False))


def test_semicolon_and_tab_separated_records_read_as_commas(tmp_path):
    """A record as a spreadsheet with a decimal comma writes it (fields by ';', '0,5') and one separated by tabs
    read to the same columns as the comma-separated file; a comma file's decimal comma stays an error."""
    write_static_record(tmp_path / "c.csv", "three_slope", THREE_SLOPE, jitter=0.0)
    text = (tmp_path / "c.csv").read_text(encoding="utf-8")
    (tmp_path / "s.csv").write_text(text.replace(",", ";").replace(".", ","), encoding="utf-8")
    (tmp_path / "tab.csv").write_text("# logged by the rig\n" + text.replace(",", "\t"), encoding="utf-8")
    want = read_columns(tmp_path / "c.csv")
    for name in ("s.csv", "tab.csv"):
        got = read_columns(tmp_path / name)
        assert got.names == want.names
        for col in want.names:
            assert np.array_equal(got.data[col], want.data[col]), (name, col)
    (tmp_path / "bad.csv").write_text("t,twist,flexspline_torque\n0,0,0\n0,002,1e-5,\"1,5\"\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="line 3"):
        read_columns(tmp_path / "bad.csv")


def test_rows_without_a_value_left_out_with_resample(tmp_path):
    """A three-slope record with nan in 14 scattered rows (as MATLAB and pandas write a missing value: 11 twists,
    3 torques), 3 empty torque fields and a run of 60 rows (0.12 s) without a torque: the rows are left out and
    counted, the run is a gap whose chord is left out too, and the law fits the rest to its noise and values."""
    path = tmp_path / "three_slope.csv"
    write_static_record(path, "three_slope", THREE_SLOPE)
    text = path.read_text().splitlines()
    rng = np.random.default_rng(3)
    scattered = rng.choice(np.arange(100, 3900), 17, replace=False)
    for k, row in enumerate(sorted(scattered)):
        t, tw, tq = text[row].split(",")
        text[row] = f"{t},nan,{tq}" if k % 3 else f"{t},{tw},{'NaN' if k % 2 else ''}"
    for row in range(2000, 2060):
        text[row] = text[row].rsplit(",", 1)[0] + ","
    path.write_text("\n".join(text) + "\n")
    lines = []
    result = identify_file(write_identification(tmp_path / "m.toml", "three_slope.csv"), say=lines.append)
    rec = result.to_json()["records"]["three_slope.csv"]
    missing = len(set(scattered) | set(range(2000, 2060)))
    assert rec["left_out_missing_rows"] == rec["resample"]["missing_rows"] == missing
    assert rec["resample"]["first_missing_line"] == min(scattered) + 1
    assert len(rec["resample"]["gaps"]) == 1 and rec["left_out_in_gaps"] > 50
    assert any(f"{missing} row(s) without a value left out" in line for line in lines)
    assert result.model_comparison["three_slope"]["residual_rms"] == pytest.approx(0.2, rel=0.25)
    _assert_recovered(result, "three_slope", THREE_SLOPE)


def test_a_gap_in_the_log_is_left_out_of_the_fit(tmp_path):
    """A log that stops for 0.4 s while the torque rises from −16 to 45 N·m: resampling draws a chord across
    the gap, 199 samples that nobody measured and that cut the corner at T1 = 20 N·m by up to 6 N·m.  They
    are left out and counted, and the three-slope law fits the rest to its noise (0.2 N·m) and values."""
    path = tmp_path / "three_slope.csv"
    write_static_record(path, "three_slope", THREE_SLOPE)
    cols = read_columns(path)
    keep = (cols.data["t"] < 0.9) | (cols.data["t"] > 1.3)
    write_columns(path, cols.data["t"][keep], {k: v[keep] for k, v in cols.data.items() if k != "t"})
    lines = []
    result = identify_file(write_identification(tmp_path / "gap.toml", "three_slope.csv"), say=lines.append)
    rec = result.to_json()["records"]["three_slope.csv"]
    assert rec["left_out_in_gaps"] == rec["resample"]["left_out_in_gaps"] == pytest.approx(199, abs=2)
    assert len(rec["resample"]["gaps"]) == 1 and rec["resample"]["gaps"][0][0] == pytest.approx(0.9, abs=4e-3)
    assert any("inside gaps of the log" in line for line in lines)
    assert result.model_comparison["three_slope"]["residual_rms"] == pytest.approx(0.2, rel=0.25)
    _assert_recovered(result, "three_slope", THREE_SLOPE)


def test_twist_in_degrees_refused(tmp_path):
    rows = [f"{r.split(',')[0]},{float(r.split(',')[1]) * 180 / math.pi:.9g},{r.split(',')[2]}" for r in _good_rows()]
    with pytest.raises(ParameterError, match=r"is 'twist' in degrees\? expected rad"):
        identify_file(_record(tmp_path, rows))


def test_current_in_milliamps_refused(tmp_path):
    rows = [f"{r.split(',')[0]},{r.split(',')[1]},{float(r.split(',')[2]) / 36 * 1000:.9g}" for r in _good_rows()]
    path = _record(tmp_path, rows, header="t,twist,i_q", offsets=(), extra='torque_source = "motor_current"\n')
    with pytest.raises(ParameterError, match=r"i_q = .* A is beyond .*is it in mA\? expected A"):
        identify_file(path)


def test_a_torque_beyond_the_motor_is_an_outside_load_and_n_mm_is_refused(tmp_path):
    """The seed servo puts at most N·K_t·I_lim = 216 N·m through its gear.  A bench that loads the gear from outside
    (a lever, a dynamometer) to ±500 N·m is fitted with a warning naming it; a 50 N·m cycle logged in N·mm
    (50 000) is refused."""
    t = np.arange(400) * 1e-2
    tq = 500.0 * np.sin(2 * np.pi * t / 2.0)
    rows = [f"{a:.9g},{b / 60000:.9g},{b:.9g}" for a, b in zip(t, tq)]
    with pytest.warns(UserWarning, match=r"flexspline_torque = 500 N·m is more than the prior's motor can put "
                                         r"through the gear .*216 N·m\): fitted as N·m, a load from outside"):
        result = identify_file(_record(tmp_path, rows, offsets=("flexspline_torque",)))
    assert result.parameters["harmonic_drive.stiffness"]["estimate"] == pytest.approx(60000.0, rel=1e-3)
    rows = [f"{r.split(',')[0]},{r.split(',')[1]},{float(r.split(',')[2]) * 1000:.9g}" for r in _good_rows()]
    with pytest.raises(ParameterError, match=r"flexspline_torque = 50000 N·m is 231 times what the motor can put "
                                             r"through the gear .*is it in N·mm\? expected N·m"):
        identify_file(_record(tmp_path, rows))


def test_a_missing_column_names_the_nearest_and_the_records_columns(tmp_path):
    rows = _good_rows()
    with pytest.raises(ParameterError, match=r"no 'flexspline_torque' column \(did you mean 'flexspline_torgue'\?\)"
                                             r".*its columns: t, twist, flexspline_torgue$"):
        identify_file(_record(tmp_path, rows, header="t,twist,flexspline_torgue"))
    with pytest.raises(ParameterError, match=r"no 'twist' column and no 'motor_angle' \(did you mean 'twists'\?\)"
                                             r".*its columns: t, twists, flexspline_torque$"):
        identify_file(_record(tmp_path, rows, header="t,twists,flexspline_torque"))


def test_columns_a_static_fit_does_not_read_are_named_and_left_out(tmp_path):
    rows = [f"{r},{25.0 + 0.01 * i:.2f},0" for i, r in enumerate(_good_rows())]
    with pytest.warns(UserWarning, match=r"column\(s\) 'temperature', 'i_q' not used by a static fit \(it reads t, "
                                         r"twist and flexspline_torque\); left out"):
        result = identify_file(_record(tmp_path, rows, header="t,twist,flexspline_torque,temperature,i_q"))
    assert result.parameters["harmonic_drive.stiffness"]["estimate"] == pytest.approx(6000.0, rel=1e-3)


def test_torque_sign_opposite_to_twist_refused(tmp_path):
    rows = [f"{r.split(',')[0]},{r.split(',')[1]},{-float(r.split(',')[2]):.9g}" for r in _good_rows()]
    with pytest.raises(ParameterError, match=r"'flexspline_torque' falls as the twist rises .*reversed"):
        identify_file(_record(tmp_path, rows))


@pytest.mark.parametrize("extra, match", [
    ('torque_source = "strain_gauge"\n', r"torque_source = 'strain_gauge'; allowed: 'sensor', 'motor_current'"),
    ('', r"offsets names 'i_q'; allowed with torque_source = \"sensor\": 'twist', 'flexspline_torque'"),
])
def test_static_keys_checked(tmp_path, extra, match):
    (tmp_path / "r.csv").write_text("t,twist,flexspline_torque\n0,0,0\n")
    path = write_identification(tmp_path / "r.toml", "r.csv", compare=False, extra=extra,
                                offsets=("i_q",) if not extra else ())
    with pytest.raises(ParameterError, match=match):
        load_spec(path)


def test_static_only_with_torque_twist_and_not_mixed(tmp_path):
    (tmp_path / "r.csv").write_text("t,twist,flexspline_torque\n0,0,0\n")
    path = tmp_path / "a.toml"
    path.write_text('[[experiment]]\nkind = "friction"\nfile = "r.csv"\nstatic = true\n')
    with pytest.raises(ParameterError, match=r"static = true .* only with kind = \"torque_twist\""):
        load_spec(path)
    path.write_text('compare_laws = true\n[[experiment]]\nkind = "torque_twist"\nfile = "r.csv"\n')
    with pytest.raises(ParameterError, match=r"compare_laws = true fits the compliance laws to static records"):
        load_spec(path)


def test_fit_refused_with_static_records(tmp_path):
    (tmp_path / "r.csv").write_text("t,twist,flexspline_torque\n0,0,0\n")
    path = write_identification(tmp_path / "r.toml", "r.csv", compare=False)
    path.write_text('fit = ["harmonic_drive.stiffness"]\n' + path.read_text())
    with pytest.raises(ParameterError, match=r"'fit' does not apply to static torque–twist records"):
        load_spec(path)


def test_cli_compare_laws_and_exit_2(tmp_path):
    write_static_record(tmp_path / "r.csv", "three_slope", THREE_SLOPE)
    path = write_identification(tmp_path / "r.toml", "r.csv", compare=False)
    run = subprocess.run([sys.executable, "-m", "sgcmg", "identify", str(path), "--out", str(tmp_path / "out"),
                          "--compare-laws"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    data = json.loads((tmp_path / "out" / "fit.json").read_text())
    mc = data["model_comparison"]
    assert mc["best"] == "three_slope"
    assert set(mc["three_slope"]) >= {"aic", "bic", "residual_rms", "n_parameters", "parameters"}
    assert "uniform grid" in run.stderr and "laws by BIC: three_slope" in run.stdout
    assert "Compliance laws compared" in (tmp_path / "out" / "report.html").read_text()
    bad = write_identification(tmp_path / "b.toml", "r.csv", resample=False, compare=False)
    run = subprocess.run([sys.executable, "-m", "sgcmg", "identify", str(bad), "--out", str(tmp_path / "o2")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert "r.csv: line" in run.stderr and "resample = true" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_three_slope_prior_gives_an_identified_three_slope_set(tmp_path):
    """With harmonic_drive.compliance_model = "three_slope" in the prior, the fit's parameters and the identified
    set are the three-slope law's keys (the simulator then runs that law)."""
    write_static_record(tmp_path / "r.csv", "three_slope", THREE_SLOPE)
    (tmp_path / "prior.toml").write_text('base = "seed-harmonic"\n[harmonic_drive]\ncompliance_model = '
                                         '"three_slope"\n', encoding="utf-8")
    path = write_identification(tmp_path / "r.toml", "r.csv", compare=False)
    path.write_text(path.read_text().replace('base = "seed-harmonic"', 'base = "prior.toml"'))
    result = identify_file(path)
    assert result.law == "three_slope"
    hd = result.identified.harmonic_drive
    assert hd.compliance_model == "three_slope"
    for key, true in THREE_SLOPE.items():
        e = result.parameters[key]
        assert getattr(hd, key.split(".")[1]) == e["estimate"]
        assert abs(e["estimate"] - true) <= 3.0 * e["std_error"], (key, e)


def test_dahl_prior_gives_an_identified_dahl_set(tmp_path):
    write_static_record(tmp_path / "r.csv", "dahl", DAHL)
    (tmp_path / "prior.toml").write_text('base = "seed-harmonic"\n[harmonic_drive]\ncompliance_model = "dahl"\n',
                                         encoding="utf-8")
    path = write_identification(tmp_path / "r.toml", "r.csv", compare=False, offsets=("twist",))
    path.write_text(path.read_text().replace('base = "seed-harmonic"', 'base = "prior.toml"'))
    result = identify_file(path)
    hd = result.identified.harmonic_drive
    assert result.law == "dahl" and hd.compliance_model == "dahl"
    for key, true in DAHL.items():
        e = result.parameters[key]
        assert getattr(hd, key.split(".")[1]) == e["estimate"]
        assert abs(e["estimate"] - true) <= 3.0 * e["std_error"], (key, e)
