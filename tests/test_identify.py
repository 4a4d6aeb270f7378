"""Identification end to end: synthetic records of a servo moved 20-60 % from the prior, fitted back.

The fast tests (default run) fit the kind's main keys on short records with sensor noise and offsets;
the slow ones fit each kind's default keys with every one of six keys moved, on records integrated
differently from any replay (Heun at half the step, wider sign bands: a stand-in for an independent
implementation), jointly with a holdout, and the coverage of the 95 % intervals over repeated records.

Tolerances are the acceptance thresholds of the identification (mesh and bearing Coulomb 10 %, K1 5 %,
K_st 20 %, resonance 2 %, motor inertia 10 %, cogging 15 %, holdout 20 %); the fits typically land
within a few tenths of a percent, so a wrong model, a wrong replay or a wrong sign fails them by far.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from identify_helpers import (
    NOISE,
    TRUTH,
    add_to_column,
    ar1_series,
    gains,
    record,
    relative_error,
    truth_params,
    write_spec,
)
from sgcmg.models.two_inertia import frequencies
from sgcmg.params import preset, with_overrides
from sgcmg.studies.identify import identify_file


def _resonance(p, values: dict) -> float:
    q = with_overrides(p, {k: v for k, v in values.items() if "@" not in k})
    d = q.derived()
    return frequencies(d.motor_side_inertia, d.load_inertia, q.harmonic_drive.stiffness, d.ratio)[1]


def _true_resonance(truth: dict) -> float:
    return _resonance(preset("seed-harmonic"), truth)


def _covered(result, key, truth, which="ci95") -> bool:
    lo, hi = result.parameters[key][which]
    return lo <= truth[key] <= hi


# ------------------------------------------------------------------ fast: one kind, its main keys

def test_friction_staircase_gives_mesh_and_bearing_coulomb(tmp_path):
    truth = {"harmonic_drive.coulomb_torque": TRUTH["harmonic_drive.coulomb_torque"],
             "bearing.coulomb_torque": TRUTH["bearing.coulomb_torque"]}
    p = truth_params(truth)
    record(tmp_path, "stairs.csv", "friction", p, rates_deg_s=[0.5, 5.0, 20.0], step_duration=2.0)
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "stairs.csv", "set": gains(p), "noise": NOISE}],
                      fit=["harmonic_drive.coulomb_torque", "bearing.coulomb_torque", "motor.coulomb_torque"],
                      options={"nuisance": False})
    res = identify_file(spec)
    assert res.converged
    for key in truth:
        assert abs(relative_error(res, key, truth)) < 0.10
        # The record's encoders are floored to counts, the replay's compared at the counts' mean: a model
        # difference of the record, which the total interval (with the model error) carries.
        assert _covered(res, key, truth, "ci95_total")
    # Motor and mesh friction both act at the motor: the one asked for last stays at its prior.
    assert not res.parameters["motor.coulomb_torque"]["identified"]
    assert "both act at the motor" in res.unidentifiable["motor.coulomb_torque"]
    assert res.parameters["motor.coulomb_torque"]["estimate"] == preset("seed-harmonic").motor.coulomb_torque
    # The sensor offsets are estimated as nuisance parameters.
    off = res.parameters["sensors.torque_offset@stairs.csv"]
    assert off["nuisance"] and abs(off["estimate"] - 0.2) < 0.02
    # The first stage (plateau least squares, no simulation) is already close.
    first = res.first_stage["stairs.csv"]["estimates"]
    assert abs(first["bearing.coulomb_torque"] / truth["bearing.coulomb_torque"] - 1.0) < 0.1


def test_torque_twist_cycle_gives_k1_and_k_st(tmp_path):
    truth = {"harmonic_drive.stiffness": TRUTH["harmonic_drive.stiffness"],
             "harmonic_drive.hysteresis_coeff": TRUTH["harmonic_drive.hysteresis_coeff"]}
    p = truth_params(truth)
    record(tmp_path, "twist.csv", "torque_twist", p, period=4.0, cycles=1)
    spec = write_spec(tmp_path, [{"kind": "torque_twist", "file": "twist.csv", "noise": NOISE}],
                      fit=list(truth), options={"nuisance": False})
    res = identify_file(spec)
    assert res.converged
    assert abs(relative_error(res, "harmonic_drive.stiffness", truth)) < 0.05
    assert abs(relative_error(res, "harmonic_drive.hysteresis_coeff", truth)) < 0.20
    first = res.first_stage["twist.csv"]["estimates"]
    assert abs(first["harmonic_drive.stiffness"] / truth["harmonic_drive.stiffness"] - 1.0) < 0.05


def test_current_injection_chirp_gives_resonance_k1_and_motor_inertia(tmp_path):
    truth = {"harmonic_drive.stiffness": TRUTH["harmonic_drive.stiffness"],
             "motor.rotor_inertia": TRUTH["motor.rotor_inertia"]}
    p = truth_params(truth)
    record(tmp_path, "chirp.csv", "frequency_response", p, duration=10.0)
    spec = write_spec(tmp_path, [{"kind": "frequency_response", "file": "chirp.csv", "set": gains(p),
                                  "noise": NOISE}], fit=list(truth), options={"nuisance": False})
    res = identify_file(spec)
    assert res.converged
    est = {k: res.parameters[k]["estimate"] for k in truth}
    assert abs(_resonance(preset("seed-harmonic"), est) / _true_resonance(truth) - 1.0) < 0.02
    assert abs(relative_error(res, "harmonic_drive.stiffness", truth)) < 0.05
    assert abs(relative_error(res, "motor.rotor_inertia", truth)) < 0.10
    assert (res.derived["identified"]["resonance_frequency_hz"]
            == pytest.approx(_resonance(preset("seed-harmonic"), est)))


def test_constant_rate_tracking_gives_the_cogging_amplitude(tmp_path):
    truth = {"motor.cogging_torque": TRUTH["motor.cogging_torque"]}
    p = truth_params(truth)
    record(tmp_path, "constant.csv", "tracking", p, duration=3.0)
    spec = write_spec(tmp_path, [{"kind": "tracking", "file": "constant.csv", "set": gains(p), "noise": NOISE}],
                      fit=list(truth), options={"nuisance": False})
    res = identify_file(spec)
    assert res.converged
    assert abs(relative_error(res, "motor.cogging_torque", truth)) < 0.15
    # The first stage reads the cogging from the motor-side torque balance: sine and cosine at 24/rev.
    first = res.first_stage["constant.csv"]["estimates"]["motor.cogging_torque"]
    assert abs(first / truth["motor.cogging_torque"] - 1.0) < 0.3


def test_one_speed_cannot_tell_bearing_viscous_from_coulomb(tmp_path):
    """Plateaus of one speed in both directions: a Coulomb and a viscous term act alike."""
    p = truth_params({})
    record(tmp_path, "one.csv", "friction", p, rates_deg_s=[2.0], step_duration=5.0)
    spec = write_spec(tmp_path, [{"kind": "friction", "file": "one.csv", "set": gains(p), "noise": NOISE}],
                      fit=["bearing.coulomb_torque", "bearing.viscous_coeff"], options={"nuisance": False})
    res = identify_file(spec)
    assert res.parameters["bearing.coulomb_torque"]["identified"]
    assert not res.parameters["bearing.viscous_coeff"]["identified"]
    why = res.unidentifiable["bearing.viscous_coeff"]
    assert "bearing.coulomb_torque" in why and "several speeds" in why


#: The flexspline keys the torque–twist records below are fitted for, at their truth, and the torque offset
#: (N·m) the records' torque sensor adds.
FLEXSPLINE = {"harmonic_drive.stiffness": TRUTH["harmonic_drive.stiffness"],
              "harmonic_drive.hysteresis_coeff": TRUTH["harmonic_drive.hysteresis_coeff"]}
TORQUE_OFFSET = 0.2


def _flexspline_fit(folder, seed, rng, noise, add_noise):
    """A 4 s torque–twist cycle of the servo at FLEXSPLINE (sensors ideal, the noise seed ``seed``), its columns
    made noisy by ``add_noise(path, t, rng)``, fitted for the flexspline keys with the default nuisances and the
    replay's own numerics (model_error 0, numerics_uncertainty 1), ``noise`` the stated sensor noise."""
    path = record(folder, f"tw{seed}.csv", "torque_twist", truth_params(FLEXSPLINE, sensors=False, seed=seed),
                  period=4.0, cycles=1)
    add_noise(path, np.loadtxt(path, delimiter=",", skiprows=1, usecols=0), rng)
    spec = write_spec(folder, [{"kind": "torque_twist", "file": f"tw{seed}.csv", "noise": noise}],
                      fit=list(FLEXSPLINE), options={"model_error": 0.0, "numerics_uncertainty": 1.0},
                      name=f"tw{seed}.toml")
    return identify_file(spec)


def _flexspline_entries(res):
    """(key without its record, fit.json entry, truth) of the flexspline keys and the torque offset of a fit."""
    for key, v in res.parameters.items():
        true = FLEXSPLINE.get(key, TORQUE_OFFSET if key.startswith("sensors.torque_offset@") else None)
        if true is not None:
            yield key.split("@")[0], v, true


def test_an_exact_encoder_channel_keeps_its_weight_from_a_start_off_the_optimum(tmp_path):
    """A torque–twist record whose motor angle is exact to its counts (noise 1.3e-6 rad) and whose torque carries
    AR(1) noise (0.3 N·m, τ = 0.5 s) and an offset, its first stage 0.3 % off in K1: the fit reaches the
    encoder's optimum (K1 within 0.1 of the truth; its standard error is about 0.007) with the encoder weighted
    near its noise.  Weighted by the start's misfit alone, the encoder channel took 4400 times its noise, the
    optimiser stopped 0.1 % short and the weights settled there (K1 −8.3, weight 3500 times)."""
    def coloured_torque(path, t, rng):
        phi = math.exp(-(t[1] - t[0]) / 0.5)
        add_to_column(path, "flexspline_torque", ar1_series(rng, t.size, phi, 0.3) + TORQUE_OFFSET)

    res = _flexspline_fit(tmp_path, 2, np.random.default_rng(102), {"flexspline_torque": 0.3}, coloured_torque)
    k1 = FLEXSPLINE["harmonic_drive.stiffness"]
    start = res.parameters["harmonic_drive.stiffness"]["start"]
    assert abs(start / k1 - 1.0) > 0.002   # the case: a start off the optimum
    assert abs(res.parameters["harmonic_drive.stiffness"]["estimate"] - k1) < 0.1
    encoder = res.weights["tw2.csv"]["motor_angle"]
    assert encoder["sigma"] < 10.0 * encoder["noise"], encoder


# ------------------------------------------------------------------ slow: default keys, everything moved

KIND_RECORDS = {
    "friction": {},
    "torque_twist": {},
    "frequency_response": {},
    "tracking": {},
}


@pytest.fixture(scope="module")
def other_numerics_records(tmp_path_factory):
    folder = tmp_path_factory.mktemp("records")
    p = truth_params(other_numerics=True)
    for i, kind in enumerate(KIND_RECORDS):
        record(folder, f"{kind}.csv", kind, with_overrides(p, {"sensors.noise_seed": i}))
    return folder, p


@pytest.fixture(scope="module")
def default_fits(other_numerics_records):
    """Each record fitted alone with its kind's default keys (and nuisances), default options."""
    folder, p = other_numerics_records
    return {kind: identify_file(write_spec(folder, [{"kind": kind, "file": f"{kind}.csv", "set": gains(p),
                                                     "noise": NOISE}], name=f"{kind}.toml"))
            for kind in KIND_RECORDS}


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(KIND_RECORDS))
def test_each_kind_with_its_default_keys_on_records_of_other_numerics(kind, default_fits):
    res = default_fits[kind]
    assert res.converged
    if kind == "friction":
        assert abs(relative_error(res, "harmonic_drive.coulomb_torque")) < 0.10
        assert abs(relative_error(res, "bearing.coulomb_torque")) < 0.10
    elif kind == "torque_twist":
        assert abs(relative_error(res, "harmonic_drive.stiffness")) < 0.05
        assert abs(relative_error(res, "harmonic_drive.hysteresis_coeff")) < 0.20
    elif kind == "frequency_response":
        est = {k: v["estimate"] for k, v in res.parameters.items()}
        assert abs(_resonance(preset("seed-harmonic"), est) / _true_resonance(TRUTH) - 1.0) < 0.02
        assert abs(relative_error(res, "harmonic_drive.stiffness")) < 0.05
        assert abs(relative_error(res, "motor.rotor_inertia")) < 0.10
        assert "harmonic_drive.wave_generator_inertia" in res.unidentifiable
    else:
        assert abs(relative_error(res, "motor.cogging_torque")) < 0.15


@pytest.mark.slow
def test_intervals_of_default_fits_cover_the_truth_of_other_numerics(default_fits):
    """On records of other numerics (the stand-in for an independent implementation) the total intervals
    include the model error, the keys held at their prior and the sign bands another implementation may
    choose: of the estimated plant keys of the four fits (27), at least 85 % contain the truth (25 do)."""
    prior = preset("seed-harmonic")
    inside, total = 0, 0
    for res in default_fits.values():
        for key, v in res.parameters.items():
            if "@" in key or not v["identified"]:
                continue
            truth = TRUTH.get(key, prior.get(key))
            total += 1
            inside += v["ci95_total"][0] <= truth <= v["ci95_total"][1]
    assert total >= 20 and inside >= 0.85 * total, (inside, total)


#: A servo for which the prior predicts the sine's error badly.
HOLDOUT_TRUTH = {"harmonic_drive.stiffness": 6340 * 0.6, "harmonic_drive.hysteresis_coeff": 76 * 1.6,
                 "harmonic_drive.coulomb_torque": 0.046 * 0.6, "bearing.coulomb_torque": 0.3 * 1.6,
                 "motor.rotor_inertia": 5e-5 * 0.6, "motor.cogging_torque": 0.006 * 1.6}


@pytest.mark.slow
def test_joint_fit_of_four_kinds_predicts_a_holdout_sine(tmp_path):
    p = truth_params(HOLDOUT_TRUTH, other_numerics=True)
    # The bench tuned its loop on the prior: its gains are the prior's, given explicitly.
    bench = gains(preset("seed-harmonic"))
    p = with_overrides(p, bench)
    exps = []
    for i, (kind, opts) in enumerate([("friction", {}), ("torque_twist", {}), ("frequency_response", {}),
                                      ("tracking", {}), ("tracking", {"scenario": "sine"})]):
        name = f"{i}-{kind}.csv"
        record(tmp_path, name, kind, with_overrides(p, {"sensors.noise_seed": i}), **opts)
        exps.append({"kind": kind, "file": name, "set": bench, "noise": NOISE, **({"holdout": True} if i == 4 else {})})
    res = identify_file(write_spec(tmp_path, exps))
    assert res.converged
    v = res.validation["4-tracking.csv"]
    miss_identified = abs(v["identified"] / v["recorded"] - 1.0)
    miss_prior = abs(v["prior"] / v["recorded"] - 1.0)
    assert miss_identified < 0.20
    assert miss_prior > 0.25 and miss_prior > 2.0 * miss_identified
    for key, tol in (("harmonic_drive.coulomb_torque", 0.10), ("bearing.coulomb_torque", 0.10),
                     ("harmonic_drive.stiffness", 0.05), ("motor.cogging_torque", 0.15)):
        assert abs(relative_error(res, key, HOLDOUT_TRUTH)) < tol, key


@pytest.mark.slow
def test_intervals_cover_the_truth_at_their_confidence(tmp_path):
    """20 records differing only in their sensor noise (torque 0.5 N·m and motor angle 10⁻⁴ rad, white, 1 sigma,
    each drawn anew; an ideal encoder, so that no count error common to every record sets the estimates),
    made by the replay's own model and numerics (so neither a model error nor another implementation's sign
    bands is assumed: model_error = 0, numerics_uncertainty = 1): the 95 % intervals of K1 and K_st contain
    the truth in about 95 % of them.  Of 40 intervals at least 33 must (if each covers with 95 %, fewer than
    33 happen with probability 0.2 %), and each key's standardised errors spread as a unit normal's would
    (intervals twice too wide halve that spread, twice too narrow double it)."""
    truth = {"harmonic_drive.stiffness": TRUTH["harmonic_drive.stiffness"],
             "harmonic_drive.hysteresis_coeff": TRUTH["harmonic_drive.hysteresis_coeff"]}
    ideal = {"sensors.motor_encoder_bits": 0}
    inside, z = 0, {key: [] for key in truth}
    for seed in range(20):
        p = truth_params(truth, sensors=False, seed=seed)
        p = with_overrides(p, {"sensors.torque_noise": 0.5, **ideal})
        path = record(tmp_path, f"twist{seed}.csv", "torque_twist", p, period=4.0, cycles=1)
        rng = np.random.default_rng(seed)
        add_to_column(path, "motor_angle", lambda t, rng=rng: rng.normal(0.0, 1e-4, t.size))
        spec = write_spec(tmp_path, [{"kind": "torque_twist", "file": f"twist{seed}.csv", "set": ideal,
                                      "noise": {"flexspline_torque": 0.5, "motor_angle": 1e-4}}],
                          fit=list(truth), options={"nuisance": False, "model_error": 0.0,
                                                    "numerics_uncertainty": 1.0},
                          name=f"twist{seed}.toml")
        res = identify_file(spec)
        for key in truth:
            inside += _covered(res, key, truth)
            z[key].append((res.parameters[key]["estimate"] - truth[key]) / res.parameters[key]["std_error"])
    assert inside >= 33, (inside, z)
    # The spread of each key's standardised errors is about 1 for intervals as wide as the estimates' spread
    # (0.6-1.45 for 20 samples of a unit normal); an interval up to twice as wide as the spread is accepted.
    for key, errors in z.items():
        assert 0.5 < float(np.std(errors, ddof=1)) < 1.45, (key, errors)


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_flexspline_keys_and_the_torque_offset_cover_under_white_and_coloured_noise(tmp_path, tau):
    """20 torque–twist records with a torque-sensor offset of 0.2 N·m and torque noise of 0.3 N·m, white or
    AR(1) with a time constant of 0.5 s (its 50 compared samples span 8 time constants), fitted with the
    default keys and nuisances: of the 60 statistical 95 % intervals of K1, K_st and the offset at least 52
    hold the truth (57 expected; fewer than 52 with probability 0.3 % if each covers with 95 %), and with
    white noise the standardised errors' RMS stays below 2.  Measured on these records: white 59/60 (RMS 0.55,
    0.62, 1.18), coloured 58/60 (0.55, 0.62, 1.78); over 40 records before the staged fit and the noise model's
    projection correction and processing baseline, the offset alone 24/40 and 30/40.  K1 and K_st come from
    the encoder channel, which is the same in every record (only the torque noise differs): their estimates
    barely spread and carry the same error in every record, the replay's mean-of-count reading against the
    record's counts, which their intervals cover; their widths are judged where every channel is noisy
    (:func:`test_interval_widths_follow_the_estimates_spread_when_every_channel_is_noisy`)."""
    sigma = 0.3

    def torque_noise(path, t, rng):
        phi = math.exp(-(t[1] - t[0]) / tau) if tau else 0.0
        add_to_column(path, "flexspline_torque", ar1_series(rng, t.size, phi, sigma) + TORQUE_OFFSET)

    inside, z = 0, {}
    for seed in range(20):
        res = _flexspline_fit(tmp_path, seed, np.random.default_rng(100 + seed), {"flexspline_torque": sigma},
                              torque_noise)
        for name, v, true in _flexspline_entries(res):
            inside += v["ci95"][0] <= true <= v["ci95"][1]
            z.setdefault(name, []).append((v["estimate"] - true) / v["std_error"])
    assert inside >= 52, (inside, z)
    if not tau:
        assert all(math.sqrt(np.mean(np.square(v))) < 2.0 for v in z.values()), z


@pytest.mark.slow
def test_interval_widths_follow_the_estimates_spread_when_every_channel_is_noisy(tmp_path):
    """20 torque–twist records as above, with white noise on the motor angle too (2e-4 rad, stated) and the
    torque's 0.3 N·m: of the 60 statistical 95 % intervals of K1, K_st and the torque offset at least 52 hold
    the truth, and each key's median standard error (half-width over its quantile) lies within 0.5-2 times the
    spread of its estimates (interquartile range over 1.349).  Measured: 58/60; 1.01, 1.31 and 1.32."""
    sigma, angle_sigma = 0.3, 2e-4

    def white_noise(path, t, rng):
        add_to_column(path, "flexspline_torque", rng.normal(0.0, sigma, t.size) + TORQUE_OFFSET)
        add_to_column(path, "motor_angle", rng.normal(0.0, angle_sigma, t.size))

    inside, error, std_error = 0, {}, {}
    for seed in range(20):
        res = _flexspline_fit(tmp_path, seed, np.random.default_rng(300 + seed),
                              {"flexspline_torque": sigma, "motor_angle": angle_sigma}, white_noise)
        for name, v, true in _flexspline_entries(res):
            inside += v["ci95"][0] <= true <= v["ci95"][1]
            error.setdefault(name, []).append(v["estimate"] - true)
            std_error.setdefault(name, []).append(v["std_error"])
    assert inside >= 52, (inside, error, std_error)
    for name in error:
        q75, q25 = np.percentile(error[name], [75, 25])
        ratio = float(np.median(std_error[name])) / ((q75 - q25) / 1.349)
        assert 0.5 < ratio < 2.0, (name, ratio)
