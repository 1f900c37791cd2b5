"""simulation.run_lanes: B closed loops side by side give each run's run_closed_loop, lane by lane.

The reference is run_closed_loop itself (the scalar path the nodes and agno-sim run), flown once per run with the
same drawn arguments; the lanes agree to rounding (numpy's elementwise functions give math's bits here; the EKF's
matrix products and solves may differ in the last bits)."""

from __future__ import annotations

import numpy as np
import pytest
from agno_msgs_free_pkg.batch import run_arguments, run_batch, run_chunk, run_one
from agno_msgs_free_pkg.metrics import CHANNELS
from agno_msgs_free_pkg.simulation import run_closed_loop, run_lanes
from agno_msgs_free_pkg.study import StudyConfig

ALL = ["agno", "agno_literal", "agno_tuned", "ekf"]
# Every perturbation at once, on random pushes, with the odometry late and jittered: lanes take their samples at
# different steps, sometimes two in one step.
STUDY = StudyConfig(name="lanes", scenario="random", duration=8.0, mass=0.1, inertia=0.2, com=0.02, com_shift=0.02,
                    com_shift_ramp=0.5, thrust=0.05, motor_lag=0.05, latency=20.0, jitter=5.0, noise=2.0)


def lane_arguments(study: StudyConfig, runs: int, seed: int = 3, estimators=ALL) -> list[dict]:
    return [run_arguments(study, estimators, seed, runs, k)[1] for k in range(runs)]


def test_each_lane_is_its_run_closed_loop():
    runs = 5
    outcomes = run_lanes(lane_arguments(STUDY, runs), record=True)
    worst, pushed = 0.0, 0
    for k, lane in enumerate(outcomes):
        assert lane.status == "ok", lane.reason
        log = run_closed_loop(**lane_arguments(STUDY, runs)[k])
        pushed += np.abs(log.truth_world).max() > 0.5
        np.testing.assert_allclose(lane.truth_world, log.truth_world, rtol=0, atol=1e-12)
        for name in ALL:
            diff = np.abs(lane.estimates_world[name] - log.estimates_world[name]).max()
            worst = max(worst, diff)
            assert diff <= 1e-12, (k, name, diff)
    assert pushed >= 3  # most 8-s random tables push: the comparison is not between resting estimates
    assert worst < 1e-12


def test_batch_rows_from_lanes_match_run_one_and_do_not_depend_on_the_grouping():
    runs = 4
    rows = [row for _, row, _ in run_chunk(STUDY, ALL, 3, runs, range(runs))]
    for k, row in enumerate(rows):
        one, _ = run_one(STUDY, ALL, 3, runs, k)
        assert row["status"] == one["status"] == "ok"
        for key, value in one.items():
            if key.startswith(("rmse_", "truth_rms_")):
                assert row[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
            else:
                assert row[key] == value, key
    alone = run_batch(STUDY, runs, ALL, seed=3, lanes=1, progress=False).rows
    grouped = run_batch(STUDY, runs, ALL, seed=3, lanes=3, progress=False).rows
    for a, b, c in zip(alone, grouped, rows):
        assert a.keys() == b.keys() == c.keys()
        for key in a:
            assert np.float64(a[key]).tobytes() == np.float64(b[key]).tobytes() if isinstance(a[key], float) \
                else a[key] == b[key] == c[key], key


def test_a_diverging_lane_fails_alone_with_run_closed_loops_reason():
    # 150 ms of odometry latency destabilises the loop (study finding: >= 84 ms); 0-1 ms does not.
    late = StudyConfig(name="late", scenario="paper70", duration=6.0, latency=150.0, noise=1.0,
                       measurement_noise=False)
    fine = StudyConfig(name="fine", scenario="paper70", duration=6.0, latency=1.0, noise=1.0,
                       measurement_noise=False)
    bad = run_arguments(late, ["agno", "ekf"], 3, 1, 0)[1]
    assert bad["latency"].latency > 0.1  # the draw is U(0, 150 ms): run 0 of seed 3 is late enough (144 ms)
    good = run_arguments(fine, ["agno", "ekf"], 0, 1, 0)[1]
    outcome_bad, outcome_good = run_lanes([bad, good])
    reference = run_one(late, ["agno", "ekf"], 3, 1, 0)[0]
    assert reference["status"] in ("diverged", "error")
    assert (outcome_bad.status, outcome_bad.reason) == (reference["status"], reference["reason"])
    assert np.isnan(outcome_bad.rmse["agno"]).all()
    (alone,) = run_lanes([good])
    assert outcome_good.status == "ok"
    np.testing.assert_array_equal(outcome_good.rmse["ekf"], alone.rmse["ekf"])  # the other lane changes nothing
    np.testing.assert_array_equal(outcome_good.truth_rms, alone.truth_rms)
    assert len(CHANNELS) == len(alone.truth_rms)


@pytest.mark.parametrize(("change", "reason"), [
    (lambda runs: runs[1].update(driver="ekf"), r"every run must share 'driver'"),
    (lambda runs: runs[1].update(dt=0.02), r"not for \['dt'\] \(use run_closed_loop\)"),
    (lambda runs: runs[1].update(estimators=["agno"]), r"every run must share 'estimators'"),
])
def test_runs_that_cannot_share_lanes_are_refused(change, reason):
    runs = lane_arguments(STUDY, 2)
    change(runs)
    with pytest.raises(ValueError, match=reason):
        run_lanes(runs)
