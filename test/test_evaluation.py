"""Offline evaluation (agno_msgs_free_pkg.evaluation): input alignment by hand, evaluate == the closed loop's own
estimates, CSV/NPZ logs (round trip, agno-sim's log.npz, errors naming file and column)."""

import json

import numpy as np
import pytest
from agno_msgs_free_pkg.cli import main as agno_sim
from agno_msgs_free_pkg.evaluation import COMPONENTS, RecordedRun, evaluate, inputs_applied, read_log
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_sim_node.bag import main as agno_bag

HOVER = (1.0, 0.0, 0.0, 0.0)


def test_inputs_applied_holds_the_control_stamped_before_each_sample():
    a, b, c = ([float(i), 0.1 * i, 0.2 * i, 0.3 * i] for i in (2, 3, 4))
    u = inputs_applied([0.0, 0.01, 0.02, 0.03, 0.05], [0.0, 0.01, 0.03], [a, b, c], HOVER)
    # t=0: nothing before it -> hover; 0.01: the control stamped 0.0; 0.02: 0.01; 0.03: still 0.01 (0.03 acts
    # after sample 0.03); 0.05: 0.03.
    np.testing.assert_array_equal(u, [HOVER, a, b, b, c])
    with pytest.raises(ValueError, match="non-decreasing"):
        inputs_applied([0.0], [0.02, 0.01], [a, b], HOVER)


@pytest.fixture(scope="module")
def closed_loop():
    return run_closed_loop(get_scenario("paper70").shortened(1.5), ["agno", "ekf"], noise=MeasurementNoise(),
                           rng=np.random.default_rng(3))


def test_evaluate_reproduces_the_closed_loop_estimates(closed_loop):
    log = closed_loop
    run = RecordedRun(log.t, log.eta_meas, log.eta_dot_meas, log.u, log.truth_world)
    result = evaluate(run, ["ekf", "agno"])
    for name in ("agno", "ekf"):
        np.testing.assert_array_equal(result.estimates[name], log.estimates[name])
        np.testing.assert_array_equal(result.estimates_world[name], log.estimates_world[name])
    assert set(result.us_per_step) == {"agno", "ekf"} and all(v > 0 for v in result.us_per_step.values())


def test_evaluate_screens_bad_rows_as_the_node_does(closed_loop):
    """A NaN row, a repeated stamp, a gap and a singular roll: each counted under the node's counter name, the
    estimate held (not recomputed) on those rows, and the rows before the first fault unchanged."""
    log = closed_loop
    eta, eta_dot, t = log.eta_meas.copy(), log.eta_dot_meas.copy(), log.t.copy()
    eta[20, 2] = np.nan  # refused: odometry_non_finite
    t[40] = t[39]  # a re-send: duplicates_ignored
    t[60:] += 0.5  # a 0.51-s step: gap_reinits (> max_gap 0.1 s)
    eta[100:103, 3] = np.radians(88.0)  # in the ZXY singular band: withheld
    run = RecordedRun(t, eta, eta_dot, log.u, log.truth_world)
    result = evaluate(run, ["agno"])
    counts, published, est = result.counts["agno"], result.published["agno"], result.estimates["agno"]
    assert counts["odometry_non_finite"] == 1 and counts["duplicates_ignored"] == 1
    assert counts["gap_reinits"] == 1 and counts["withheld_singular_attitude"] == 3
    assert counts["samples"] == len(t) - 5  # every other row estimated (the gap row initializes)
    assert not published[[20, 40, 100, 101, 102]].any() and published[[19, 21, 39, 41, 60, 99, 103]].all()
    np.testing.assert_array_equal(est[:20], log.estimates["agno"][:20])
    np.testing.assert_array_equal(est[20], est[19])  # held
    np.testing.assert_array_equal(est[60], np.zeros(6))  # re-initialized over the gap: the initial estimate
    assert np.isfinite(result.estimates_world["agno"]).all()


def test_evaluate_withholds_the_rows_whose_input_the_node_refuses(closed_loop):
    log = closed_loop
    u = log.u.copy()
    u[30, 1] = np.nan  # non-finite
    u[50, 0] = 1e3  # 1000 N: beyond the carrier's 70 N (+ margin)
    result = evaluate(RecordedRun(log.t, log.eta_meas, log.eta_dot_meas, u, log.truth_world), ["agno"])
    counts = result.counts["agno"]
    assert counts["control_non_finite"] == 1 and counts["control_out_of_range"] == 1
    assert counts["withheld_rejected_control"] == 2 and not result.published["agno"][[30, 50]].any()
    np.testing.assert_array_equal(result.estimates["agno"][:30], log.estimates["agno"][:30])


def test_csv_and_npz_logs_round_trip(closed_loop, tmp_path):
    log = closed_loop
    groups = {"t": log.t, "eta": log.eta_meas, "eta_dot": log.eta_dot_meas, "u": log.u, "truth": log.truth_world}
    np.savez(tmp_path / "run.npz", **groups)
    header = ["t"] + [f"{g}_{c}" for g in COMPONENTS for c in COMPONENTS[g]]
    table = np.hstack([log.t[:, None], log.eta_meas, log.eta_dot_meas, log.u, log.truth_world])
    np.savetxt(tmp_path / "run.csv", table, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    for path in (tmp_path / "run.npz", tmp_path / "run.csv"):
        run = read_log(path)
        for group, values in groups.items():
            np.testing.assert_array_equal(getattr(run, group), values, err_msg=f"{path.name} {group}")
    # CSV without the truth columns: a run without truth.
    np.savetxt(tmp_path / "notruth.csv", table[:, :-4], delimiter=",", header=",".join(header[:-4]), comments="")
    assert read_log(tmp_path / "notruth.csv").truth is None


def test_read_log_errors_name_the_file_and_the_column(closed_loop, tmp_path):
    log = closed_loop
    np.savez(tmp_path / "short.npz", t=log.t, eta=log.eta_meas, u=log.u)
    with pytest.raises(ValueError, match=r"short\.npz: no array 'eta_dot'"):
        read_log(tmp_path / "short.npz")
    t = log.t.copy()
    t[5] = np.inf
    np.savez(tmp_path / "time.npz", t=t, eta=log.eta_meas, eta_dot=log.eta_dot_meas, u=log.u)
    with pytest.raises(ValueError, match="t is not finite at row 5"):
        read_log(tmp_path / "time.npz")
    (tmp_path / "partial.csv").write_text("t,eta_x\n0,0\n0.01,0\n")
    with pytest.raises(ValueError, match=r"partial\.csv: missing column\(s\) \['eta_y'"):
        read_log(tmp_path / "partial.csv")
    with pytest.raises(ValueError, match="unknown column group"):
        read_log(tmp_path / "run.npz", {"pose": "eta"})


def test_bag_eval_of_an_agno_sim_log_equals_agno_sim(tmp_path, capsys):
    """agno-bag eval on agno-sim's own log.npz (what its estimators saw) gives agno-sim's metrics.json."""
    assert agno_sim(["--scenario", "paper70", "--noise", "--duration", "1", "--estimators", "agno,ekf",
                     "--no-figures", "--out", str(tmp_path / "sim")]) == 0
    assert agno_bag(["eval", str(tmp_path / "sim" / "log.npz"), "--estimators", "agno,ekf", "--no-figures",
                     "--columns", "eta=eta_meas,eta_dot=eta_dot_meas,truth=truth_world",
                     "--out", str(tmp_path / "eval")]) == 0
    sim = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    ev = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    for name in ("agno", "ekf"):
        assert ev[name]["rmse"] == pytest.approx(sim[name]["rmse"], rel=0, abs=1e-12)
    assert "real time" in capsys.readouterr().out
