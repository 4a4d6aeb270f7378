"""Sweep engine: expansion, validation, resumable execution (in-process and Dask), sensitivity, plots.

The batch function is ``tests/sweep_fake.py``, whose metrics are closed-form
functions of the overrides, so every row can be checked exactly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

TESTS = Path(__file__).parent
SRC = TESTS.parent / "src"
sys.path.insert(0, str(TESTS))  # the fake must import as a top-level module here and in worker processes

import sweep_fake  # noqa: E402
from sgcmg.analysis.sensitivity import R2, rank_sensitivity, standardized_regression  # noqa: E402
from sgcmg.studies.sweep import (  # noqa: E402
    SweepError,
    SweepWarning,
    expand_cases,
    load_results,
    load_sweep,
    parse_sweep,
    run_sweep,
    sweep_to_toml,
)
from sgcmg.studies.sweep.store import combine_parts, read_parquet  # noqa: E402

FAKE = "sweep_fake:run_batch"

BASIC = """
base = "seed-harmonic"
scenario = "constant"
duration = 10.0

[grid]
"harmonic_drive.ratio" = { values = [30, 13, 80] }
"harmonic_drive.stiffness" = { start = 3000.0, stop = 12000.0, num = 4 }
"""


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def spec_of(tmp_path: Path, text: str):
    return load_sweep(write(tmp_path, text))


def check_rows(spec, df: pd.DataFrame) -> None:
    """Every row is what the fake returns for that case's overrides."""
    cases = expand_cases(spec)
    assert list(df["case_id"]) == list(range(len(cases)))
    for (cid, ov), row in zip(cases, df.to_dict("records")):
        for key, value in ov.items():
            assert row[key] == value, (cid, key)
        if ov.get("harmonic_drive.ratio") == sweep_fake.UNLUCKY_RATIO:
            assert row["status"] == "failed" and row["error"] == "ratio 13 is unlucky"
        else:
            assert row["status"] == "ok" and pd.isna(row["error"])
            for key, value in sweep_fake.expected_metrics(spec.base, spec.scenario, ov).items():
                if isinstance(value, str):
                    assert row[key] == value, (cid, key)
                else:
                    assert row[key] == pytest.approx(value, rel=1e-12), (cid, key)


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.reset_index(drop=True)


# --------------------------------------------------------------------------
# Expansion
# --------------------------------------------------------------------------

def test_grid_count_order_and_spacing(tmp_path):
    spec = spec_of(tmp_path, BASIC + '"control.speed_bandwidth" = { start = 1.0, stop = 100.0, num = 3, log = true }\n')
    cases = expand_cases(spec)
    assert spec.n_cases == len(cases) == 3 * 4 * 3
    assert [c[0] for c in cases] == list(range(36))
    # first grid key varies slowest, the last fastest
    assert [c[1]["harmonic_drive.ratio"] for c in cases[:12]] == [30] * 12
    assert [c[1]["control.speed_bandwidth"] for c in cases[:3]] == pytest.approx([1.0, 10.0, 100.0])
    stiffness = sorted({c[1]["harmonic_drive.stiffness"] for c in cases})
    assert stiffness == pytest.approx([3000.0, 6000.0, 9000.0, 12000.0])


def test_unquoted_dotted_keys_mean_the_same(tmp_path):
    quoted = spec_of(tmp_path, BASIC)
    unquoted = load_sweep(write(tmp_path, BASIC.replace('"harmonic_drive.ratio"', "harmonic_drive.ratio"), "u.toml"))
    assert expand_cases(quoted) == expand_cases(unquoted)


def test_zip_is_one_axis_crossed_with_grid(tmp_path):
    spec = spec_of(tmp_path, BASIC + """
        [zip]
        "motor.inductance_d" = { values = [1e-3, 2e-3] }
        "motor.inductance_q" = { start = 1e-3, stop = 2e-3, num = 2 }
        """)
    cases = expand_cases(spec)
    assert len(cases) == 3 * 4 * 2
    assert all(ov["motor.inductance_d"] == ov["motor.inductance_q"] for _, ov in cases)


def test_random_only_is_n_cases_deterministic_per_seed(tmp_path):
    text = """
        base = "seed-direct"
        [random]
        n = 2000
        seed = 7
        "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, tol_pct = 15 }
        "harmonic_drive.coulomb_torque" = { dist = "uniform", low = 0.040, high = 0.052 }
        "harmonic_drive.stiffness" = { dist = "lognormal", median = 6340.0, sigma = 0.2 }
        "motor.resistance" = { dist = "normal", mean = 1.0, std = 0.05 }
        """
    spec = spec_of(tmp_path, text)
    cases = expand_cases(spec)
    assert len(cases) == 2000
    assert cases == expand_cases(load_sweep(write(tmp_path, text, "again.toml")))
    other = expand_cases(load_sweep(write(tmp_path, text.replace("seed = 7", "seed = 8"), "other.toml")))
    assert cases != other
    df = pd.DataFrame([ov for _, ov in cases])
    # tol_pct is +-3 sigma: 15 % of 0.3 = 0.045 = 3 sigma -> sigma = 0.015
    assert df["bearing.coulomb_torque"].std() == pytest.approx(0.015, rel=0.06)
    assert df["bearing.coulomb_torque"].mean() == pytest.approx(0.3, abs=0.002)
    assert df["harmonic_drive.coulomb_torque"].between(0.040, 0.052).all()
    assert df["harmonic_drive.stiffness"].median() == pytest.approx(6340.0, rel=0.03)
    assert np.log(df["harmonic_drive.stiffness"]).std() == pytest.approx(0.2, rel=0.06)
    assert df["motor.resistance"].std() == pytest.approx(0.05, rel=0.06)


def test_grid_and_random_draw_n_per_grid_point_with_common_numbers(tmp_path):
    spec = spec_of(tmp_path, BASIC + """
        [random]
        n = 5
        seed = 1
        "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, std = 0.03 }
        """)
    cases = expand_cases(spec)
    assert len(cases) == 3 * 4 * 5
    draws = np.array([ov["bearing.coulomb_torque"] for _, ov in cases]).reshape(12, 5)
    assert len(set(draws[0])) == 5  # five different draws ...
    assert (draws == draws[0]).all()  # ... the same five at every grid point
    assert spec.varied_keys == ("harmonic_drive.ratio", "harmonic_drive.stiffness", "bearing.coulomb_torque")


def test_canonical_toml_loads_back_to_the_same_spec(tmp_path):
    spec = spec_of(tmp_path, BASIC + """
        [zip]
        "motor.inductance_d" = { values = [1e-3, 2e-3] }
        [random]
        n = 3
        seed = 4
        "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, tol_pct = 10 }
        """)
    again = load_sweep(write(tmp_path, sweep_to_toml(spec), "canonical.toml"))
    assert again == spec
    assert expand_cases(again) == expand_cases(spec)


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("text", "named", "hint"),
    [
        (BASIC + "[gird]\n", "gird", "did you mean 'grid'"),
        (BASIC + "max_cases = 5\n", "max_cases", "before the first [section]"),
        ("chunksize = 4\n" + BASIC, "chunksize", "did you mean 'chunk_size'"),
        (BASIC + '[random]\nn = 3\n"harmonic_drive.ratio" = { dist = "normal", mean = 1, std = 1 }\n',
         "harmonic_drive.ratio", "both [grid] and [random]"),
        ('base = "seed-harmonic"\n[grid]\n"motor.resistance" = { values = [] }\n', "motor.resistance", "non-empty"),
        ('base = "seed-harmonic"\n[grid]\n"motor.resistance" = { valeus = [1.0] }\n', "motor.resistance",
         "did you mean 'values'"),
        ('base = "seed-harmonic"\n[grid]\n"motor.resistance" = { start = 1.0, stop = 2.0, num = 0 }\n',
         "motor.resistance", "integer >= 1"),
        ('base = "seed-harmonic"\n[grid]\n"motor.resistance" = { start = 0.0, stop = 2.0, num = 3, log = true }\n',
         "motor.resistance", "start > 0"),
        ('base = "seed-harmonic"\n[grid]\n"motor.resistance" = { values = [1.0, "x"] }\n', "motor.resistance",
         "all be numbers"),
        ('base = "seed-harmonic"\n[random]\nn = 3\n"motor.resistance" = { dist = "normal", mean = 1, std = -1 }\n',
         "motor.resistance", "'std' must be >= 0"),
        ('base = "seed-harmonic"\n[random]\nn = 3\n"motor.resistance" = { dist = "normall", mean = 1, std = 1 }\n',
         "motor.resistance", "did you mean 'normal'"),
        ('base = "seed-harmonic"\n[random]\nn = 3\n"motor.resistance" = { dist = "uniform", low = 1, hihg = 2 }\n',
         "motor.resistance", "did you mean 'high'"),
        ('base = "seed-harmonic"\n[random]\nn = 0\n"motor.resistance" = { dist = "normal", mean = 1, std = 1 }\n',
         "n", "integer >= 1"),
        ('base = "seed-harmonic"\n[random]\nn = 3\nsed = 1\n'
         '"motor.resistance" = { dist = "normal", mean = 1, std = 1 }\n',
         "sed", "did you mean 'seed'"),
        ("max_cases = 11\n" + BASIC, "max_cases", "12 cases"),
        ('base = "seed-harmonic"\n[grid]\nresistance = { values = [1.0] }\n', "resistance", "dotted parameter key"),
        ('base = "seed-harmonic"\n[zip]\n"motor.inductance_d" = { values = [1, 2] }\n'
         '"motor.inductance_q" = { values = [1, 2, 3] }\n', "[zip]", "equal lengths"),
        ('scenario = "constant"\n', "base", "preset name"),
        ('base = "missing/params.toml"\n', "base", "does not exist"),
    ],
)
def test_invalid_files_name_file_key_and_what_is_allowed(tmp_path, text, named, hint):
    path = write(tmp_path, text)
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    message = str(info.value)
    assert str(path) in message
    assert named in message
    assert hint in message


def test_max_cases_default_guards_against_huge_sweeps(tmp_path):
    text = 'base = "seed-harmonic"\n[grid]\n' + "".join(
        f'"motor.k{i}" = {{ start = 1.0, stop = 2.0, num = 100 }}\n' for i in range(4))
    with pytest.raises(SweepError, match="100000000 cases, more than max_cases = 1000000"):
        load_sweep(write(tmp_path, text))


def test_known_keys_suggest_the_right_spelling(tmp_path):
    path = write(tmp_path, 'base = "seed-harmonic"\n[grid]\n"harmonic_drive.ration" = { values = [1.0] }\n')
    with pytest.raises(SweepError, match="did you mean 'harmonic_drive.ratio'"):
        load_sweep(path, known_keys=["harmonic_drive.ratio", "motor.resistance"])


def test_base_parameter_file_is_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "mine.toml").write_text('base = "seed-harmonic"\n')
    spec = spec_of(tmp_path, 'base = "mine.toml"\n')
    assert spec.base == str((tmp_path / "mine.toml").resolve())
    assert spec.n_cases == 1 and expand_cases(spec) == [(0, {})]


def test_scenario_table_and_its_command_file_path(tmp_path):
    spec = spec_of(tmp_path, 'base = "seed-direct"\n[scenario]\nname = "table"\ntable = "cmd.csv"\nduration = 4\n')
    assert spec.scenario == {"name": "table", "table": str((tmp_path / "cmd.csv").resolve()), "duration": 4.0}
    with pytest.raises(SweepError, match="duration: given both"):
        spec_of(tmp_path, 'base = "seed-direct"\nduration = 3.0\n[scenario]\nname = "sine"\nduration = 4\n')


def test_every_scenario_table_is_relative_to_the_sweep_file(tmp_path):
    text = ('base = "seed-direct"\n[scenario]\nname = "constant"\nbase_rate_table = "base.csv"\n'
            'input_table = "in.csv"\n')
    (tmp_path / "sub").mkdir()
    spec = load_sweep(write(tmp_path / "sub", text))
    assert spec.scenario["base_rate_table"] == str((tmp_path / "sub" / "base.csv").resolve())
    assert spec.scenario["input_table"] == str((tmp_path / "sub" / "in.csv").resolve())


@pytest.mark.parametrize("raw, hint", [(b"base = \"seed-h\xe9\"\n", "line 1: not UTF-8"),
                                       (b"\xef\xbb\xbfbase = 3\n", "base")])
def test_a_sweep_file_is_read_as_a_parameter_file_is(tmp_path, raw, hint):
    # not UTF-8: a SweepError naming the line; a byte-order mark is not part of the TOML
    path = tmp_path / "sweep.toml"
    path.write_bytes(raw)
    with pytest.raises(SweepError, match=hint) as info:
        load_sweep(path)
    assert str(path) in str(info.value)


def test_validate_case_reports_every_bad_case_before_any_work(tmp_path):
    spec = spec_of(tmp_path, BASIC)

    def validate(ov):
        if ov["harmonic_drive.stiffness"] > 10000.0:
            raise ValueError("harmonic_drive.stiffness above the datasheet range")

    with pytest.raises(SweepError) as info:
        expand_cases(spec, validate_case=validate)
    message = str(info.value)
    assert "3 of 12 cases are invalid" in message
    assert "case 3 " in message and "datasheet range" in message

    out = tmp_path / "out"
    with pytest.raises(SweepError, match="3 of 12 cases"):
        run_sweep(spec, out, run_batch=FAKE, workers=1, progress=False, validate_case=validate)
    assert not list((out / "parts").glob("part-*")) and not (out / "sweep.toml").exists()
    fixed = spec_of(tmp_path, BASIC.replace("stop = 12000.0", "stop = 9000.0"))
    assert len(run_sweep(fixed, out, run_batch=FAKE, workers=1, progress=False, validate_case=validate)) == 12


def test_bad_run_batch_path_fails_before_work(tmp_path):
    spec = spec_of(tmp_path, BASIC)
    with pytest.raises(SweepError, match="module:function"):
        run_sweep(spec, tmp_path / "out", run_batch="sweep_fake.run_batch", workers=1, progress=False)
    with pytest.raises(SweepError, match="has no 'nope'"):
        run_sweep(spec, tmp_path / "out", run_batch="sweep_fake:nope", workers=1, progress=False)


# --------------------------------------------------------------------------
# In-process execution, resume, corruption
# --------------------------------------------------------------------------

def test_in_process_sweep_gives_the_fake_rows_case_by_case(tmp_path):
    spec = spec_of(tmp_path, BASIC + """
        [random]
        n = 2
        seed = 3
        "bearing.coulomb_torque" = { dist = "uniform", low = 0.2, high = 0.4 }
        """)
    out = tmp_path / "out"
    df = run_sweep(spec, out, run_batch=FAKE, workers=1, chunk_size=5, progress=False)
    assert len(df) == 24
    assert list(df.columns[:6]) == ["case_id", "harmonic_drive.ratio", "harmonic_drive.stiffness",
                                    "bearing.coulomb_torque", "status", "error"]
    check_rows(spec, df)
    assert (df["status"] == "failed").sum() == 8  # ratio 13: 4 stiffnesses x 2 draws
    pd.testing.assert_frame_equal(df, read_parquet(out / "results.parquet"))
    assert len(list((out / "parts").glob("part-*.parquet"))) == 5  # ceil(24 / 5)
    assert load_sweep(out / "sweep.toml") == spec


def test_a_batch_that_raises_becomes_failed_rows_and_the_sweep_goes_on(tmp_path):
    spec = parse_sweep({"base": "seed-harmonic", "grid": {"harmonic_drive.ratio": {"values": [30, 666, 80, 90]}}})
    df = run_sweep(spec, tmp_path / "out", run_batch=FAKE, workers=1, chunk_size=2, progress=False)
    assert list(df["status"]) == ["failed", "failed", "ok", "ok"]
    assert df["error"][0] == "RuntimeError: solver blew up at case 1"  # the whole chunk {0, 1} failed
    assert df["rate_error_max"][2] == pytest.approx(80 * 0.3)


def test_a_different_sweep_is_refused_in_the_same_directory(tmp_path):
    out = tmp_path / "out"
    run_sweep(spec_of(tmp_path, BASIC), out, run_batch=FAKE, workers=1, progress=False)
    changed = spec_of(tmp_path, BASIC.replace("num = 4", "num = 5"))
    with pytest.raises(SweepError, match="different sweep.*grid"):
        run_sweep(changed, out, run_batch=FAKE, workers=1, progress=False)
    # a different chunk size is still the same sweep
    df = run_sweep(spec_of(tmp_path, "chunk_size = 3\n" + BASIC), out, run_batch=FAKE, workers=1, progress=False)
    assert len(df) == 12


def ran(log: Path) -> list[int]:
    return [int(line) for line in log.read_text().split()] if log.exists() else []


def test_resume_after_sigkill_runs_only_the_missing_cases(tmp_path, monkeypatch):
    spec_path = write(tmp_path, BASIC.replace("num = 4", "num = 10"))  # 30 cases
    spec = load_sweep(spec_path)
    out = tmp_path / "out"
    log = tmp_path / "ran.log"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), str(TESTS)]),
           "SGCMG_FAKE_SLEEP": "0.03", "SGCMG_FAKE_LOG": str(log)}
    code = ("from sgcmg.studies.sweep import load_sweep, run_sweep; "
            f"run_sweep(load_sweep({str(spec_path)!r}), {str(out)!r}, run_batch={FAKE!r}, workers=1, "
            "chunk_size=2, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.monotonic() + 30
        while len(list((out / "parts").glob("part-*.parquet"))) < 4:
            assert proc.poll() is None and time.monotonic() < deadline, "the sweep ended or stalled before the kill"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "results.parquet").exists()
    stored = set(pd.concat([read_parquet(p) for p in (out / "parts").glob("part-*.parquet")])["case_id"])
    assert 8 <= len(stored) < 30
    first_run = ran(log)

    monkeypatch.setenv("SGCMG_FAKE_LOG", str(log))
    df = run_sweep(spec, out, run_batch=FAKE, workers=1, chunk_size=4, progress=False)
    second_run = ran(log)[len(first_run):]
    assert sorted(second_run) == sorted(set(range(30)) - stored)  # each missing case once, no stored one again
    assert df["case_id"].is_unique and len(df) == 30
    check_rows(spec, df)

    monkeypatch.delenv("SGCMG_FAKE_LOG")
    fresh = run_sweep(spec, tmp_path / "fresh", run_batch=FAKE, workers=1, progress=False)
    pd.testing.assert_frame_equal(comparable(df), comparable(fresh))

    monkeypatch.setenv("SGCMG_FAKE_LOG", str(log))
    again = run_sweep(spec, out, run_batch=FAKE, workers=1, progress=False)  # finished: nothing to run
    assert ran(log)[len(first_run) + len(second_run):] == []
    pd.testing.assert_frame_equal(again, df)


def test_a_corrupt_part_is_ignored_and_its_cases_rerun(tmp_path, monkeypatch):
    spec = spec_of(tmp_path, BASIC)
    out = tmp_path / "out"
    full = run_sweep(spec, out, run_batch=FAKE, workers=1, chunk_size=3, progress=False)
    parts = sorted((out / "parts").glob("part-*.parquet"))
    victim = parts[1]
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])  # killed mid-write, no rename guard
    (out / "parts" / ".part-000000099-x.parquet.tmp-1-abc").write_bytes(b"PAR1")  # a stale temporary
    (out / "results.parquet").unlink()
    log = tmp_path / "ran.log"
    monkeypatch.setenv("SGCMG_FAKE_LOG", str(log))
    with pytest.warns(SweepWarning, match="unreadable part"):
        df = run_sweep(spec, out, run_batch=FAKE, workers=1, chunk_size=3, progress=False)
    assert sorted(ran(log)) == [3, 4, 5]
    pd.testing.assert_frame_equal(df, full)
    assert victim.with_name(victim.name + ".corrupt").exists()
    assert not list((out / "parts").glob(".part-*"))


def test_load_results_reads_parts_of_an_unfinished_sweep(tmp_path):
    spec = spec_of(tmp_path, BASIC)
    out = tmp_path / "out"
    full = run_sweep(spec, out, run_batch=FAKE, workers=1, chunk_size=5, progress=False)
    (out / "results.parquet").unlink()
    next(iter(sorted((out / "parts").glob("part-*.parquet")))).unlink()
    partial = load_results(out)
    assert list(partial["case_id"]) == list(range(5, 12))
    pd.testing.assert_frame_equal(comparable(partial), comparable(full.iloc[5:]))


def test_a_metric_some_parts_lack_keeps_the_dtype_of_the_parts_that_have_it(tmp_path):
    # settling_time is None where a scenario does not define it: such parts must not turn the column to object
    spec = spec_of(tmp_path, BASIC)
    frames = [pd.DataFrame({"case_id": [0, 1], "status": ["ok"] * 2, "error": [None] * 2, "settling_time": [None] * 2}),
              pd.DataFrame({"case_id": [2, 3], "status": ["ok"] * 2, "error": [None] * 2, "settling_time": [0.5, 0.7]})]
    for f, ids in zip(frames, ([0, 1], [2, 3])):
        for k in spec.varied_keys:
            f[k] = [expand_cases(spec)[i][1][k] for i in ids]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # pandas' FutureWarning on concatenating all-NA columns included
        df = combine_parts(spec, frames)
    assert df["settling_time"].dtype == np.float64
    assert np.isnan(df["settling_time"].iloc[:2]).all() and list(df["settling_time"].iloc[2:]) == [0.5, 0.7]
    assert df["error"].isna().all() and list(df["case_id"]) == [0, 1, 2, 3]


def test_reading_results_starts_no_arrow_threads(tmp_path):
    # Arrow's pool threads can abort the interpreter at exit (seen with pyarrow 14): sweeps read in one thread
    spec = spec_of(tmp_path, BASIC)
    out = tmp_path / "out"
    run_sweep(spec, out, run_batch=FAKE, workers=1, chunk_size=5, progress=False)
    code = textwrap.dedent(f"""
        import os, sys
        from sgcmg.studies.sweep import load_results
        from sgcmg.studies.sweep.store import read_parts
        from pathlib import Path
        before = len(os.listdir("/proc/self/task"))
        load_results({str(out)!r}); read_parts(Path({str(out)!r}))
        (Path({str(out)!r}) / "results.parquet").unlink(); load_results({str(out)!r})
        print(len(os.listdir("/proc/self/task")) - before)
    """)
    if not Path("/proc/self/task").is_dir():
        pytest.skip("counts threads through /proc")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False,
                         env={**os.environ, "PYTHONPATH": str(SRC)})
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[-1] == "0"


# --------------------------------------------------------------------------
# Dask: a real scheduler and worker processes on loopback
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cluster():
    import dask
    from distributed import LocalCluster

    # one death marks a task as failed, so the worker-death test needs two restarts, not eight
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address="127.0.0.1:0") as c:
            yield c


def test_dask_cluster_gives_the_same_table_as_in_process(tmp_path, cluster):
    spec = spec_of(tmp_path, BASIC + """
        [random]
        n = 2
        seed = 3
        "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, std = 0.01 }
        """)
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    local = run_sweep(spec, tmp_path / "local", run_batch=FAKE, workers=1, progress=False)
    remote = run_sweep(spec, tmp_path / "dask", run_batch=FAKE, scheduler=cluster.scheduler_address,
                       chunk_size=3, progress=False)
    pd.testing.assert_frame_equal(remote, local)
    check_rows(spec, remote)


def test_a_dying_worker_fails_only_its_case_and_the_sweep_goes_on(tmp_path, cluster):
    ratios = [30, 40, sweep_fake.DIE_RATIO, 80, 90, 100, 110]
    spec = spec_of(tmp_path, f'base = "seed-harmonic"\n[grid]\n"harmonic_drive.ratio" = {{ values = {ratios} }}\n')
    df = run_sweep(spec, tmp_path / "out", run_batch=FAKE, scheduler=cluster.scheduler_address, chunk_size=2,
                   progress=False)
    # the chunk {2, 3} is lost with its worker; retried case by case, 3 succeeds and 2 is lost again
    assert list(df["status"]) == ["ok", "ok", "failed", "ok", "ok", "ok", "ok"]
    assert "failed twice" in df["error"][2] and "KilledWorker" in df["error"][2]
    assert df["rate_error_max"][3] == pytest.approx(80 * 0.3)


def test_run_sweep_starts_and_closes_its_own_local_cluster(tmp_path, capfd):
    spec = spec_of(tmp_path, BASIC)
    local = run_sweep(spec, tmp_path / "local", run_batch=FAKE, workers=1, progress=False)
    own = run_sweep(spec, tmp_path / "own", run_batch=FAKE, workers=2, chunk_size=4, progress=True)
    pd.testing.assert_frame_equal(own, local)
    err = capfd.readouterr().err
    assert "12/12" in err and "case/s" in err  # the progress bar: done/total and rate, on stderr


def test_workers_and_scheduler_are_exclusive(tmp_path):
    with pytest.raises(SweepError, match="not both"):
        run_sweep(spec_of(tmp_path, BASIC), tmp_path / "out", run_batch=FAKE, workers=2,
                  scheduler="tcp://127.0.0.1:1", progress=False)


# --------------------------------------------------------------------------
# Sensitivity and plots
# --------------------------------------------------------------------------

def synthetic(n: int = 4000, noise: float = 0.5, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    a, b, c = rng.normal(size=(3, n))
    y = 3.0 * a + 1.0 * b + noise * rng.normal(size=n)
    return pd.DataFrame({"a": a, "b": b, "c": c, "y": y, "status": "ok", "error": None})


def test_src_recovers_known_coefficients():
    df = synthetic()
    # garbage in failed rows must not count
    bad = pd.DataFrame({"a": [100.0] * 50, "b": [-100.0] * 50, "c": 0.0, "y": [1e6] * 50, "status": "failed",
                        "error": "diverged"})
    src = standardized_regression(pd.concat([df, bad]), ["a", "b", "c"], "y")
    total = np.sqrt(3.0**2 + 1.0**2 + 0.5**2)  # std of y
    assert src["a"] == pytest.approx(3.0 / total, abs=0.02)
    assert src["b"] == pytest.approx(1.0 / total, abs=0.02)
    assert src["c"] == pytest.approx(0.0, abs=0.02)
    assert src[R2] == pytest.approx(10.0 / 10.25, abs=0.01)


def test_rank_sensitivity_orders_inputs_and_flags_poor_fits():
    df = synthetic()
    df["z"] = df["c"] ** 2  # depends on c, but not linearly: SRC ~ 0 with a low R^2
    table = rank_sensitivity(df, ["c", "b", "a"], ["y", "z"])
    assert list(table.index) == ["a", "b", "c", R2]
    assert table.loc[R2, "y"] > 0.95
    assert table.loc[R2, "z"] < 0.05
    assert standardized_regression(df, ["a", "b", "c"], "y", ranks=True)["a"] > 0.9


def test_a_constant_input_gets_nan_not_a_crash():
    df = synthetic(n=200)
    df["k"] = 1.0
    src = standardized_regression(df, ["a", "k"], "y")
    assert np.isnan(src["k"]) and src["a"] > 0.9


def test_plot_sweep_writes_each_kind_of_figure(tmp_path):
    spec = spec_of(tmp_path, """
        base = "seed-harmonic"
        [grid]
        "harmonic_drive.ratio" = { values = [30, 80, 120] }
        "harmonic_drive.stiffness" = { start = 3000.0, stop = 12000.0, num = 3 }
        [random]
        n = 30
        seed = 2
        "bearing.coulomb_torque" = { dist = "normal", mean = 0.3, std = 0.03 }
        """)
    df = run_sweep(spec, tmp_path / "out", run_batch=FAKE, workers=1, progress=False)
    from sgcmg.report.sweep_plots import plot_sweep

    paths = plot_sweep(df, spec.varied_keys, ["rate_error_rms", "rate_error_max"], tmp_path / "plots",
                       random_keys=spec.random_keys)
    names = sorted(p.name for p in paths)
    assert names == sorted([
        "line_harmonic_drive.ratio.png", "line_harmonic_drive.stiffness.png",
        "heatmap_harmonic_drive.ratio__harmonic_drive.stiffness.png", "hist.png", "sensitivity.png"])
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    # without the spec, the random key (30 distinct values, > 25) is recognised as random
    guessed = plot_sweep(df, spec.varied_keys, ["rate_error_rms"], tmp_path / "guessed")
    assert sorted(p.name for p in guessed) == names
