"""Restart recovery, in process: the driving estimator is destroyed mid-run and re-created in the running
executor (the in-process analogue of a killed and restarted process; real processes are not used because
Fast DDS here sometimes fails to discover the last-started participant, see agno_sim_node/launcher.py).

The lockstep system (plant, controller, admittance, agno_tuned driving) runs shortened paper70 during the
steady 3 N push. While the estimator is gone the others keep running and detect the staleness: the
controller runs odometry with the latest reference once reference_timeout (0.05 s wall) passes (stale
pairs), the admittance holds its reference after estimate_timeout (0.1 s sim) without an estimate. After the
restart the new estimator starts from zero; measured: wall and sim time to its first estimate, and sim time
until its error is back within RECOVERED (then stays there to the end of the run).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from agno_controller.admittance_node import AdmittanceNode
from agno_controller.controller_node import ControllerNode
from agno_estimator.estimator_node import EstimatorNode
from agno_sim_node.plant_sim import PlantSimNode
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until

pytestmark = pytest.mark.ros

KILL, RESTART, DURATION = 1.5, 2.0, 4.0  # s of sim time; paper70 pushes f_x = 3 N from 0.8 s to 4 s
RECOVERED = (0.5, 0.5, 0.5, 0.1)  # |error| bound (N, N, N, N m) on fx, fy, fz, mz: above the noisy steady
# error of agno_tuned here (max 0.42 N / 0.065 N m over 1.0-1.5 s), well below the 3 N push
NS = 1_000_000_000


def test_driver_estimator_killed_and_restarted_others_detect_staleness_and_it_recovers():
    sim_time = [Parameter("use_sim_time", value=True)]
    with ros_context() as (context, executor):
        def start_driver() -> EstimatorNode:
            node = EstimatorNode(context=context, default_estimator="agno_tuned", parameter_overrides=sim_time)
            executor.add_node(node)
            return node

        admittance = AdmittanceNode(context=context, parameter_overrides=[
            *sim_time, Parameter("start_pose", value=[0.0, 0.0, 0.0, 0.0])],
            cli_args=["--ros-args", "-r", "wrench_estimate:=wrench/agno_tuned"])
        controller = ControllerNode(context=context, parameter_overrides=sim_time)  # reference_timeout 0.05 s
        probe = Node("probe", context=context)
        got = {"truth": {}, "estimate": {}}
        arrival = {}  # estimate stamp -> wall time it arrived

        def store(msg, key):
            stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            got[key][stamp] = np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z,
                                        msg.wrench.torque.z])
            if key == "estimate":
                arrival.setdefault(stamp, time.monotonic())

        probe.create_subscription(WrenchStamped, "wrench/truth", lambda m: store(m, "truth"), 1000)
        probe.create_subscription(WrenchStamped, "wrench/agno_tuned", lambda m: store(m, "estimate"), 1000)
        for node in (admittance, controller, probe):
            executor.add_node(node)
        driver = start_driver()
        sim = PlantSimNode(context=context, parameter_overrides=[Parameter("duration", value=DURATION)])
        executor.add_node(sim)

        assert spin_until(executor, lambda: sim.sim_time_ns >= KILL * NS, 60)
        executor.remove_node(driver)
        driver.destroy_node()
        killed_ns, stale_before = sim.sim_time_ns, controller.pairing.stale
        assert not admittance.holding
        # The others keep running without it, and notice.
        assert spin_until(executor, lambda: sim.sim_time_ns >= RESTART * NS, 60)
        assert admittance.holding and admittance.counts["hold_updates"] > 0
        assert controller.pairing.stale > stale_before
        restart_wall, restart_ns = time.monotonic(), sim.sim_time_ns
        start_driver()
        assert spin_until(executor, lambda: any(s >= restart_ns for s in got["estimate"]), 10)
        first_ns = min(s for s in got["estimate"] if s >= restart_ns)
        first_wall = arrival[first_ns] - restart_wall
        samples = round(DURATION * 100) + 1
        assert spin_until(executor, lambda: sim.finished and len(got["truth"]) == samples
                          and max(got["estimate"]) == max(got["truth"]), 120)
        assert not admittance.holding and controller.pairing.exact > 0

    after = sorted(s for s in got["estimate"] if s >= restart_ns)
    errors = np.abs(np.array([got["estimate"][s] - got["truth"][s] for s in after]))
    assert np.all(np.isfinite(errors))
    outside = np.nonzero(np.any(errors > RECOVERED, axis=1))[0]
    recovered_ns = after[outside[-1] + 1] if len(outside) else after[0]
    assert recovered_ns < max(after), "never back within the bound"
    gap = [s for s in got["estimate"] if killed_ns < s < restart_ns]
    print(f"restart recovery: killed at {killed_ns / NS:.2f} s, restarted at {restart_ns / NS:.2f} s sim "
          f"({len(gap)} estimates in between); first estimate {first_wall * 1e3:.1f} ms wall after the restart "
          f"(stamp +{(first_ns - restart_ns) / NS:.2f} s sim); error within {RECOVERED} from "
          f"+{(recovered_ns - restart_ns) / NS:.2f} s sim on (max error at the restart {errors[0].round(3)})")
    assert not gap  # nothing was published while it was gone
    assert first_wall < 5.0 and (first_ns - restart_ns) / NS <= 0.05
    assert (recovered_ns - restart_ns) / NS < 1.5
