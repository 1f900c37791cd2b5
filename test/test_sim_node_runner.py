"""agno_sim_node.runner (ROS-free): the simulator's stepping reproduces simulation.run_closed_loop exactly."""

import numpy as np
import pytest
from agno_msgs_free_pkg.admittance import AdmittanceConfig, AdmittanceFilter
from agno_msgs_free_pkg.allocation import ControlAllocator
from agno_msgs_free_pkg.control import FlightController
from agno_msgs_free_pkg.estimators import make_estimator
from agno_msgs_free_pkg.metrics import world_channels
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.plant import PlantState, RigidBodyPlant
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_sim_node.runner import PlantRunner, SimConfig

PARAMS = VehicleParams()


@pytest.mark.parametrize("noise", [True, False])
def test_runner_driven_like_the_offline_loop_is_bit_identical(noise):
    duration = 2.0
    log = run_closed_loop(get_scenario("paper70").shortened(duration), ["agno"], driver="agno",
                          noise=MeasurementNoise() if noise else None, rng=np.random.default_rng(0))
    runner = PlantRunner(SimConfig(duration=duration, noise=noise))
    est, ctl, alloc = make_estimator("agno", PARAMS, 0.01), FlightController(PARAMS), ControlAllocator(PARAMS)
    filt = AdmittanceFilter(AdmittanceConfig(), runner.plant.state.eta())
    u = np.array([PARAMS.mass * PARAMS.g, 0.0, 0.0, 0.0])
    rows = []
    while True:
        s = runner.sample
        t = s.k * 0.01
        estimate = est.update(t, s.eta_meas, s.eta_dot_meas, u)
        ref = filt.update(t, world_channels(estimate, s.eta_meas[3:]))
        u_q = alloc.allocate_within(ctl.update(t, s.eta_meas, s.eta_dot_meas, ref))
        rows.append((s.stamp_ns, s.eta, s.eta_meas, s.eta_dot_meas, estimate, s.truth_world))
        if runner.final:
            break
        runner.step(u_q)
        u = runner.last_applied
    assert len(rows) == len(log.t) == 201
    assert [r[0] for r in rows] == [k * 10_000_000 for k in range(201)]
    for i, name in ((1, "eta"), (2, "eta_meas"), (3, "eta_dot_meas")):
        np.testing.assert_array_equal(np.array([r[i] for r in rows]), getattr(log, name), err_msg=name)
    np.testing.assert_array_equal(np.array([r[4] for r in rows]), log.estimates["agno"])
    truth = np.array([r[5] for r in rows])
    np.testing.assert_array_equal(truth[:, :3], log.truth[:, :3])


def test_hover_without_noise_matches_a_directly_stepped_plant():
    runner = PlantRunner(SimConfig(scenario="hover", noise=False, duration=0.5, substeps=3))
    plant = RigidBodyPlant(PARAMS, PlantState.at_rest(), substeps=3)
    hover = ControlAllocator(PARAMS).allocate(np.array([PARAMS.mass * PARAMS.g, 0, 0, 0]))
    np.testing.assert_array_equal(runner.hover, hover)
    while not runner.final:
        runner.step(hover)
        plant.step(hover, 0.01, get_scenario("hover").wrench)
        np.testing.assert_array_equal(runner.sample.eta, plant.state.eta())
        np.testing.assert_array_equal(runner.sample.eta_meas, plant.state.eta())
    assert runner.k == 50 and runner.saturation_events == 0
    with pytest.raises(RuntimeError, match="ended"):
        runner.step(hover)


def test_rate_change_rebases_stamps_and_duration_counts_samples():
    runner = PlantRunner(SimConfig(scenario="hover", rate=100.0, duration=1.0))
    assert runner.final_k == 100
    for _ in range(3):
        runner.step(runner.hover)
    assert runner.sample.stamp_ns == 30_000_000
    runner.reconfigure(SimConfig(scenario="hover", rate=300.0, duration=1.0))
    assert runner.sample.stamp_ns == 30_000_000  # the current sample keeps its stamp
    stamps = [runner.step(runner.hover).stamp_ns for _ in range(3)]
    assert stamps == [30_000_000 + round(i * 1e9 / 300) for i in (1, 2, 3)]
    assert runner.final_k == 3 + round((1.0 - 0.03) * 300)  # rebased at k = 3, t = 0.03 s
    runner.reconfigure(SimConfig(scenario="hover", rate=300.0, duration=0.02))  # already past: final now
    assert runner.final
    with pytest.raises(ValueError, match="seed cannot change"):
        runner.reconfigure(SimConfig(scenario="hover", rate=300.0, seed=3))


def test_saturation_events_are_counted():
    runner = PlantRunner(SimConfig(scenario="hover", noise=False))
    runner.step(runner.hover)
    assert runner.saturation_events == 0
    runner.step(np.array([100.0, 0, 0, 0, 100.0, 0, 0, 0]))  # more than 35 N per UAV
    runner.step(np.array([-1.0, 0, 0, 0, 10.0, 0, 0, 0]))  # negative thrust
    assert runner.saturation_events == 2
    with pytest.raises(ValueError, match="finite"):
        runner.step(np.full(8, np.nan))


@pytest.mark.parametrize(("changes", "reason"), [
    ({"scenario": "nope"}, "unknown scenario 'nope'"),
    ({"rate": 0.0}, "rate must be"),
    ({"rate": float("nan")}, "rate must be"),
    ({"real_time_factor": 0.0}, "real_time_factor must be"),
    ({"duration": 71.0}, r"duration must be in \[0, 70\]"),
    ({"duration": -1.0}, "duration must be"),
    ({"substeps": 0}, "substeps must be >= 1"),
    ({"republish_period": -0.1}, "republish_period must be"),
    ({"seed": -1}, "seed must be"),
])
def test_config_refuses_invalid_values_with_reason(changes, reason):
    with pytest.raises(ValueError, match=reason):
        SimConfig(**changes)


def test_config_types_and_defaults():
    cfg = SimConfig()
    assert (cfg.scenario, cfg.noise, cfg.seed, cfg.rate, cfg.lockstep, cfg.real_time_factor, cfg.duration,
            cfg.substeps, cfg.republish_period) == ("paper70", True, 0, 100.0, True, 1.0, 0.0, 2, 0.5)
    assert cfg.dt == 0.01 and cfg.end_time == 70.0 and cfg.scenario_model() is get_scenario("paper70")
    assert SimConfig(duration=5.0).scenario_model().duration == 5.0
    with pytest.raises(TypeError, match="substeps must be an integer"):
        SimConfig(substeps=2.0)
    with pytest.raises(TypeError, match="noise must be a bool"):
        SimConfig(noise=1)
