"""agno-batch: the same table for every engine and worker count, run k is run_closed_loop with run k's draw, a failed
run is a row, the aggregate's statistics, the CLI's outputs and refusals. Every cluster binds 127.0.0.1 only."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from agno_msgs_free_pkg.batch import BatchResult, aggregate, check_loopback, load_study, parse_vary, run_batch
from agno_msgs_free_pkg.metrics import CHANNELS, rmse
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_msgs_free_pkg.study import StudyConfig, closed_loop_arguments, draw_run

from agno_msgs_free_pkg import batch

ALL = ["agno", "agno_tuned", "ekf"]
# Everything varied at once on short random pushes: every stream (draw, push, noise, latency) is used.
STUDY = StudyConfig(name="every", scenario="random", duration=6.0, mass=0.1, inertia=0.2, com=0.02, com_shift=0.02,
                    thrust=0.05, motor_lag=0.05, latency=20.0, jitter=5.0, noise=2.0)


def same_bits(a: dict, b: dict) -> bool:
    """Rows equal, floats bit for bit (NaN included)."""
    if list(a) != list(b):
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, float) or isinstance(y, float):
            if np.float64(x).tobytes() != np.float64(y).tobytes():
                return False
        elif x != y:
            return False
    return True


def assert_same_table(a: BatchResult, b: BatchResult) -> None:
    assert len(a.rows) == len(b.rows)
    for ra, rb in zip(a.rows, b.rows):
        assert same_bits(ra, rb), (ra, rb)


def test_the_table_is_the_same_for_one_or_two_workers_and_dask():
    from distributed import LocalCluster

    one = run_batch(STUDY, 4, ALL, seed=11, workers=1, progress=False)
    assert [row["run"] for row in one.rows] == [0, 1, 2, 3]
    assert all(row["status"] == "ok" for row in one.rows), [row["reason"] for row in one.rows]
    assert sum(row["push_peak_force"] > 0 for row in one.rows) == 3  # 6-s tables: not every run has a push
    two = run_batch(STUDY, 4, ALL, seed=11, workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        dask = run_batch(STUDY, 4, ALL, seed=11, workers=2, engine="dask", scheduler=cluster.scheduler_address,
                         progress=False)
    assert_same_table(one, two)
    assert_same_table(one, dask)
    assert_same_table(one, run_batch(STUDY, 4, ALL, seed=11, workers=2, chunk=1, progress=False))
    other_seed = run_batch(STUDY, 2, ALL, seed=12, progress=False)
    assert other_seed.rows[0]["mass_scale"] != one.rows[0]["mass_scale"]
    # Fewer runs: run k is the same run (its streams depend on the seed and k only).
    assert same_bits(other_seed.rows[1], run_batch(STUDY, 3, ALL, seed=12, progress=False).rows[1])


def test_run_k_is_run_closed_loop_with_run_ks_drawn_parameters():
    seed, runs, k = 11, 4, 2
    row, _ = batch.run_one(STUDY, ALL, seed, runs, k)
    draw, push, noise, latency = (np.random.default_rng(s)
                                  for s in np.random.SeedSequence(seed).spawn(runs)[k].spawn(4))
    drawn = draw_run(STUDY, draw, push, run=k)
    log = run_closed_loop(estimators=ALL, **closed_loop_arguments(STUDY, drawn, noise, latency))
    for column, value in drawn.row().items():
        assert row[column] == value
    for name in ALL:
        for c, value in rmse(log.estimates_world[name], log.truth_world).items():
            assert row[f"rmse_{name}_{c}"] == value  # the same run: the same bits
    for i, c in enumerate(CHANNELS):
        assert row[f"truth_rms_{c}"] == pytest.approx(float(np.sqrt(np.mean(log.truth_world[:, i] ** 2))), abs=1e-12)
    assert log.compiled  # the batch's runs fly the compiled loop (its bits are the Python loop's: test_loop_kernels)
    assert row["push_peak_force"] > 1.0 and max(row[f"truth_rms_{c}"] for c in CHANNELS[:3]) > 0.1  # it was pushed


def test_a_diverging_run_is_a_failed_row_with_its_parameters_not_a_crash():
    # Run 0 of seed 0 draws an odometry latency of 86.8 ms: the loop loses control (pitch past 1.2 rad at 2.87 s);
    # run 1's 35 ms flies.
    result = run_batch(StudyConfig(duration=4.0, latency=200.0), 2, ["agno"], seed=0, progress=False)
    failed, flown = result.rows
    assert failed["status"] == "diverged" and failed["latency_ms"] == pytest.approx(86.84, abs=0.01)
    assert "closed loop diverged" in failed["reason"] and "t = 2.87 s" in failed["reason"]
    assert math.isnan(failed["rmse_agno_fx"])
    assert flown["status"] == "ok" and flown["latency_ms"] == pytest.approx(35.26, abs=0.01)
    summary = aggregate(result)
    assert summary["ok"] == 1 and summary["failed"] == 1
    assert summary["failures"][0]["run"] == 0 and summary["failures"][0]["latency_ms"] == failed["latency_ms"]
    assert summary["rmse"]["agno"]["fx"]["n"] == 1
    assert summary["rmse"]["agno"]["fx"]["median"] == flown["rmse_agno_fx"]
    assert summary["win_rate_vs_ekf"] is None  # no EKF in this batch


def test_aggregate_statistics_and_win_rates_by_hand():
    def row(k, agno, ekf, status="ok"):
        values = {f"rmse_agno_{c}": agno for c in CHANNELS} | {f"rmse_ekf_{c}": ekf for c in CHANNELS}
        return {"run": k, "mass_scale": 1.0, "status": status, "reason": "" if status == "ok" else "boom",
                "estimator_failures": "", **values}

    rows = [row(0, 1.0, 2.0), row(1, 2.0, 2.0), row(2, 3.0, 2.0), row(3, 4.0, 2.0), row(4, 5.0, 2.0),
            row(5, math.nan, math.nan, "error")]
    result = BatchResult(StudyConfig(driver="agno"), ("agno", "ekf"), 0, tuple(rows), (0.0,) * 6, 1.0, "local", 1)
    summary = aggregate(result)
    stats = summary["rmse"]["agno"]["fz"]
    # numpy's linear percentiles of 1..5: p90 at index 3.6 -> 4.6, p99 at 3.96 -> 4.96
    assert (stats["n"], stats["median"], stats["p90"], stats["p99"], stats["mean"]) == (5, 3.0, 4.6, 4.96, 3.0)
    assert summary["win_rate_vs_ekf"] == {"agno": dict.fromkeys(CHANNELS, 0.2)}  # only run 0 (the tie is no win)
    assert summary["failures"] == [{"run": 5, "mass_scale": 1.0, "status": "error", "reason": "boom",
                                    "estimator_failures": ""}]
    text = batch.format_aggregate(summary)
    assert "| agno | fz [N] | 5 | 3.0000 | 4.6000 | 4.9600 | 20.0 % |" in text
    assert "| 5 | error | boom |" in text


def test_cli_writes_the_table_the_aggregate_the_figures_and_the_worst_run(tmp_path, capsys):
    out = tmp_path / "batch"
    args = ["--runs", "3", "--duration", "2", "--vary", "mass=0.1,com=0.02", "--estimators", "agno,ekf",
            "--seed", "4", "--out", str(out), "--no-progress"]
    assert batch.main(args) == 0
    with (out / "rows.csv").open() as f:
        table = list(csv.DictReader(f))
    result = run_batch(StudyConfig(name="cli", duration=2.0, mass=0.1, com=0.02), 3, ["agno", "ekf"], seed=4,
                       progress=False)
    assert [int(r["run"]) for r in table] == [0, 1, 2]
    for written, row in zip(table, result.rows):
        for key in ("mass_scale", "com_x", "rmse_agno_fx", "rmse_ekf_mz"):
            assert float(written[key]) == row[key]  # repr: read back bit for bit
    summary = json.loads((out / "aggregate.json").read_text())
    assert summary["runs"] == 3 and summary["study"]["mass"] == 0.1 and summary["estimators"] == ["agno", "ekf"]
    assert summary["batch"]["simulated_s"] == 6.0
    assert "| ekf | mz [N m] | 3 |" in (out / "aggregate.md").read_text()
    for name in ("boxplots.png", "rmse_vs_mass.png", "rmse_vs_com.png", "worst_run/wrench_estimates.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    worst = batch.worst_run(result)
    flown = json.loads((out / "worst_run" / "metrics.json").read_text())
    # The worst run flown again with run_closed_loop: its row.
    assert flown["agno"]["rmse"]["fx"] == result.rows[worst]["rmse_agno_fx"]
    printed = capsys.readouterr().out
    assert "| agno | fx [N] | 3 |" in printed and "x real time" in printed


def test_a_study_file_on_dasks_own_local_cluster_gives_the_in_process_table(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\nruns: 2\nseed: 5\nestimators: [agno_tuned]\nscenario: random\nduration: 3\n"
                    "vary: {thrust: 0.1, motor_lag: 0.05, noise: 1.5}\n")
    study, given = load_study(path)
    assert given == {"runs": 2, "seed": 5, "estimators": ["agno_tuned"]}
    assert (study.scenario, study.duration, study.thrust, study.noise) == ("random", 3.0, 0.1, 1.5)
    out = tmp_path / "out"
    assert batch.main(["--study", str(path), "--engine", "dask", "--workers", "1", "--out", str(out),
                       "--no-figures", "--no-progress"]) == 0
    with (out / "rows.csv").open() as f:
        table = list(csv.DictReader(f))
    local = run_batch(study, 2, ["agno_tuned"], 5, progress=False)
    for written, row in zip(table, local.rows):
        assert float(written["rmse_agno_tuned_fx"]) == row["rmse_agno_tuned_fx"]
        assert float(written["thrust_scale_2"]) == row["thrust_scale_2"]
    assert json.loads((out / "aggregate.json").read_text())["batch"]["engine"] == "dask"


def test_the_published_study_file_is_valid():
    study, given = load_study("robustness")
    assert given["runs"] == 1000 and set(given["estimators"]) == {"agno", "agno_tuned", "ekf"}
    assert study.scenario == "random" and study.duration == 70.0
    assert set(study.varied()) == {"mass", "inertia", "com", "com_shift", "thrust", "motor_lag", "latency",
                                   "jitter", "noise", "push"}


@pytest.mark.parametrize(("text", "reason"), [
    ("foo=1", r"'foo=1' is not NAME=VALUE with NAME one of mass, inertia"),
    ("mass", r"'mass' is not NAME=VALUE"),
    ("mass=lots", r"'lots' is not a number"),
])
def test_malformed_vary_is_refused_naming_the_item(text, reason):
    with pytest.raises(ValueError, match=reason):
        parse_vary(text)


@pytest.mark.parametrize(("args", "reason"), [
    (["--vary", "mass=0.9"], "StudyConfig.mass must be in [0, 0.5] relative, got 0.9"),
    (["--vary", "mass=0.1", "--study", "x.yaml"], "not allowed with argument"),
    (["--estimators", "agno,kalman"], "estimators must be registered ones"),
    (["--runs", "0"], "runs must be an integer in [1, 1000000], got 0"),
    (["--chunk", "0"], "chunk must be an integer in [1, 1000000], got 0"),
    (["--engine", "dask", "--scheduler", "tcp://10.1.2.3:8786"], "connects to a scheduler on this machine only"),
    (["--scheduler", "tcp://127.0.0.1:8786"], "a scheduler ('tcp://127.0.0.1:8786') needs engine 'dask'"),
    (["--scenario", "paper70", "--duration", "90"], "must be <= 70 s for paper70"),
])
def test_cli_refuses_bad_arguments_with_the_reason(tmp_path, capsys, args, reason):
    with pytest.raises(SystemExit) as exit_:
        batch.main([*args, "--out", str(tmp_path / "never"), "--no-progress"])
    assert exit_.value.code == 2
    assert reason in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize(("text", "reason"), [
    ("runs: 10\nvary: {mass: 0.1}\nspeed: 3\n", r"unknown field\(s\) \['speed'\]"),
    ("vary: {weight: 0.1}\n", r"field 'vary': unknown perturbation\(s\) \['weight'\]"),
    ("vary: [mass]\n", r"field 'vary': expected a mapping"),
    ("runs: ten\n", r"field 'runs': expected an integer"),
    ("vary: {com: 0.5}\n", r"StudyConfig.com must be in \[0, 0.1\] m, got 0.5"),
    ("vary: {mass: 0.1\n", r"not valid YAML at line"),
])
def test_study_files_are_refused_naming_the_file_and_the_field(tmp_path, text, reason):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=reason) as err:
        load_study(path)
    assert "bad.yaml" in str(err.value)


def test_only_loopback_schedulers_are_accepted():
    for address in ("tcp://127.0.0.1:8786", "127.0.0.1:8786", "tcp://localhost:8786", "tcp://[::1]:8786"):
        assert check_loopback(address) == address
    for address in ("tcp://192.168.1.5:8786", "tcp://scheduler.example.com:8786", "tcp://127.0.0.1"):
        with pytest.raises(ValueError, match="on this machine only"):
            check_loopback(address)
