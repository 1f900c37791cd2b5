"""Flight logs through eval: input alignment check, on-ground support masked and reported per phase, the no-truth
report and figures, and the command line's errors (agno_msgs_free_pkg.evaluation, agno_sim_node.bag)."""

import json

import numpy as np
import pytest
from agno_msgs_free_pkg.cli import results
from agno_msgs_free_pkg.evaluation import RecordedRun, evaluate, flight_report, input_alignment, shifted_inputs
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_msgs_free_pkg.vehicles import load_vehicle
from agno_sim_node.bag import ALIGNMENT_WARNING, estimator_options
from agno_sim_node.bag import main as agno_bag


@pytest.fixture(scope="module")
def noisy_run():
    log = run_closed_loop(get_scenario("paper70").shortened(20.0), ["agno"], noise=MeasurementNoise(),
                          rng=np.random.default_rng(3))
    return RecordedRun(log.t, log.eta_meas, log.eta_dot_meas, log.u, log.truth_world, "noisy")


def test_input_alignment_finds_an_input_logged_a_sample_late_or_early(noisy_run):
    fit = input_alignment(noisy_run, VehicleParams())
    assert min(fit, key=fit.get) == 0 and fit[0] == 1.0 and min(fit[-1], fit[1]) > 1.02  # u[k] fits best
    late = input_alignment(shifted_inputs(noisy_run, -1), VehicleParams())  # u[k] logged as row k + 1's
    early = input_alignment(shifted_inputs(noisy_run, 1), VehicleParams())
    assert min(late, key=late.get) == 1 and late[1] < ALIGNMENT_WARNING
    assert min(early, key=early.get) == -1 and early[-1] < ALIGNMENT_WARNING
    # shifting back restores the logged input exactly (inside the held ends)
    np.testing.assert_array_equal(shifted_inputs(shifted_inputs(noisy_run, -1), 1).u[1:-1], noisy_run.u[1:-1])


def ground_then_hover(seconds=10.0, dt=0.01, mass=3.9, g=9.81):
    """At rest at z = 0 with no thrust for ``seconds`` (on the ground), then the same pose held by T = m g."""
    n = round(2 * seconds / dt)
    t = np.arange(n) * dt
    u = np.zeros((n, 4))
    u[t >= seconds, 0] = mass * g
    phases = ((0.0, seconds, "on_ground"), (seconds, float(t[-1]) + dt, "airborne"))  # [start, end)
    return RecordedRun(t, np.zeros((n, 6)), np.zeros((n, 6)), u, name="ground", phases=phases)


def test_on_the_ground_the_support_force_is_reported_per_phase_and_not_scored():
    params = VehicleParams()
    run = ground_then_hover(mass=params.mass, g=params.g)
    log = evaluate(run, ["agno", "ekf"], params)
    np.testing.assert_array_equal(log.scored, run.t >= 10.0 - 1e-9)  # a boundary sample belongs to the later phase
    report = flight_report(log)
    for name in ("agno", "ekf"):
        ground = report[name]["phases"]["on_ground"]
        # nothing moves with no thrust: the estimate converges to the ground's support, + m g along world z (38.3 N)
        settled = log.estimates_world[name][(run.t > 8.0) & (run.t < 10.0)]
        np.testing.assert_allclose(settled[:, 2], params.mass * params.g, rtol=0.02, err_msg=name)
        assert ground["fz"]["p99_abs"] == pytest.approx(params.mass * params.g, rel=0.05), name
        assert 0.5 * params.mass * params.g < ground["fz"]["mean"] < params.mass * params.g, name
        assert ground["samples"] == 1000 and report[name]["phases"]["airborne"]["samples"] == 1000
        late = log.estimates_world[name][run.t > 19.0]  # hovering: the support is gone (agno: slowly, ~5 s)
        assert np.abs(late[:, 2]).max() < 0.05 * params.mass * params.g, name
        assert 10.0 <= report[name]["largest_event"]["t"]  # only airborne rows can be the largest event
    # the score compares only airborne rows: with truth 0 there, the ground's 38 N does not enter the RMSE
    truth = np.zeros((len(run.t), 4))
    scored = results(evaluate(RecordedRun(run.t, run.eta, run.eta_dot, run.u, truth, phases=run.phases), ["agno"],
                              params))
    everything = results(evaluate(RecordedRun(run.t, run.eta, run.eta_dot, run.u, truth, phases=run.phases),
                                  ["agno"], params, score_ground=True))
    assert scored["agno"]["rmse"]["fz"] < 0.5 * everything["agno"]["rmse"]["fz"]


def test_eval_without_truth_writes_the_report_and_the_flight_figures(noisy_run, tmp_path):
    run = noisy_run
    np.savez(tmp_path / "flight.npz", t=run.t, eta=run.eta, eta_dot=run.eta_dot, u=run.u)
    assert agno_bag(["eval", str(tmp_path / "flight.npz"), "--estimators", "agno,ekf", "--estimator-option",
                     "ekf.r_eta=[1e-6,1e-6,1e-6,1e-6,1e-6,1e-6]", "--out", str(tmp_path / "out")]) == 0
    table = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert table["agno"]["rmse"] is None and table["agno"]["counts"]["samples"] == len(run.t)
    stats = table["ekf"]["phases"]["all"]
    assert stats["samples"] == len(run.t) and set(stats) == {"samples", "fx", "fy", "fz", "mz"}
    assert set(stats["fx"]) == {"mean", "std", "p99_abs"} and table["ekf"]["largest_event"]["force"] > 0
    assert {p.name for p in (tmp_path / "out").iterdir()} >= {"wrench_estimates.png", "input_attitude.png"}


def test_eval_errors_say_what_to_do(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"NAME\.KEY=VALUE"):
        estimator_options(["ekf=1"], ["ekf"])
    with pytest.raises(ValueError, match="'agno' is not one of the estimators"):
        estimator_options(["agno.k0=1"], ["ekf"])
    assert estimator_options(["ekf.r_eta=[1, 2]", "ekf.q_wrench=0.5"], ["ekf"]) == {
        "ekf": {"r_eta": (1, 2), "q_wrench": 0.5}}
    log = tmp_path / "flight.ulg"
    log.write_bytes(b"")
    assert agno_bag(["eval", str(log)]) == 2
    err = capsys.readouterr().err
    assert "needs --vehicle" in err and "jmavsim_iris" in err
    assert load_vehicle("jmavsim_iris").to_params().mass == pytest.approx(0.8, rel=0.1)
