"""All agno nodes in one executor on a shortened paper70 (lockstep): the estimates track the truth and the
run reproduces the offline closed loop (agno-sim) exactly."""

import time

import numpy as np
from agno_controller.admittance_node import AdmittanceNode
from agno_controller.controller_node import ControllerNode
from agno_estimator.estimator_node import EstimatorNode
from agno_msgs_free_pkg.metrics import metrics_table
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_sim_node.plant_sim import PlantSimNode
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until

DURATION = 3.0
ESTIMATORS = ("agno", "agno_tuned", "ekf")


def run_system(context, executor, estimators=ESTIMATORS, extra=(), duration=DURATION):
    """Every node in ``executor`` (plus the ``extra`` nodes, added before the simulator starts) on
    paper70[:duration]; returns ({"truth" or estimator: {stamp s: [fx, fy, fz, mz]}}, wall s)."""
    sim_time = [Parameter("use_sim_time", value=True)]
    lockstep = [Parameter("control_timeout", value=5.0)]
    nodes = [EstimatorNode(context=context, parameter_overrides=[Parameter("estimator", value=name), *sim_time,
                                                                 *lockstep]) for name in estimators]
    nodes.append(AdmittanceNode(context=context, parameter_overrides=[
        *sim_time, Parameter("start_pose", value=[0.0, 0.0, 0.0, 0.0])],
        cli_args=["--ros-args", "-r", "wrench_estimate:=wrench/agno"]))
    nodes.append(ControllerNode(context=context, parameter_overrides=[
        *sim_time, Parameter("reference_timeout", value=5.0)]))
    probe = Node("probe", context=context)
    got = {name: {} for name in ("truth", *estimators)}
    for name in got:
        def store(msg, name=name):
            stamp = round(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, 9)
            got[name][stamp] = [msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z, msg.wrench.torque.z]
        probe.create_subscription(WrenchStamped, f"wrench/{name}", store, 100)
    sim = PlantSimNode(context=context, parameter_overrides=[Parameter("duration", value=duration)])
    for node in [*nodes, *extra, sim, probe]:
        executor.add_node(node)
    start = time.monotonic()
    samples = round(duration / 0.01) + 1
    ok = spin_until(executor, lambda: sim.finished and all(len(v) == samples for v in got.values()), timeout=120)
    assert ok, {name: len(v) for name, v in got.items()}
    return got, time.monotonic() - start


def test_lockstep_system_reproduces_the_offline_closed_loop():
    with ros_context() as (context, executor):
        got, wall = run_system(context, executor)
    stamps = sorted(got["truth"])
    truth = np.array([got["truth"][s] for s in stamps])
    offline = run_closed_loop(get_scenario("paper70").shortened(DURATION), list(ESTIMATORS),
                              noise=MeasurementNoise(), rng=np.random.default_rng(0))
    np.testing.assert_allclose(truth, offline.truth_world, atol=1e-12)
    for name in ESTIMATORS:
        ros = np.array([got[name][s] for s in stamps])
        np.testing.assert_allclose(ros, offline.estimates_world[name], rtol=0, atol=1e-9)
        # Tracks the truth: the tuned preset within 0.5 N / 0.1 N m RMSE over this stretch.
        if name == "agno_tuned":
            rmse = metrics_table(truth, {name: ros}, {})[name]["rmse"]
            assert max(rmse["fx"], rmse["fy"], rmse["fz"]) < 0.5 and rmse["mz"] < 0.1
    print(f"in-process lockstep: {DURATION} s simulated in {wall:.1f} s wall")
