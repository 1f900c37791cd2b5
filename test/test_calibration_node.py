"""Issue 10 section 5 on the live estimator node: ~/calibrate (std_srvs/Trigger), wrench_offset, auto_calibrate and
the `contact` topic. A hovering vehicle whose model is off (thrust m g + 2 N holds it still: the estimate is a
constant -2 N on f_z that nobody applies) is calibrated to zero; a push after that is a contact."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_estimator.estimator_node import EstimatorNode
from agno_estimator.runtime import STATE_QOS
from agno_msgs_free_pkg.model import VehicleParams
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from agno_estimator import conversions as cv

pytestmark = pytest.mark.ros

MS = 1_000_000
P = VehicleParams()
ETA = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


class Rig:
    def __init__(self, context, executor, *overrides):
        self.executor = executor
        self.node = EstimatorNode(context=context, parameter_overrides=[
            Parameter("estimator", value="agno_tuned"), *(Parameter(k, value=v) for k, v in overrides)])
        self.peer = Node("calibration_peer", context=context)
        self.odom = self.peer.create_publisher(Odometry, "odom", STATE_QOS)
        self.control = self.peer.create_publisher(WrenchStamped, "control", STATE_QOS)
        self.got, self.contact = [], []
        self.peer.create_subscription(WrenchStamped, "wrench/agno_tuned", self.got.append, STATE_QOS)
        self.peer.create_subscription(Bool, "contact", lambda m: self.contact.append(m.data), STATE_QOS)
        self.client = self.peer.create_client(Trigger, "/agno_tuned_estimator/calibrate")
        executor.add_node(self.node)
        executor.add_node(self.peer)
        assert spin_until(executor, lambda: self.odom.get_subscription_count() and self.control.get_subscription_count()
                          and self.client.service_is_ready() and self.peer.count_publishers("contact"), 10.0)
        self.k = 0

    def hover(self, seconds: float, thrust: float, velocity=(0.0, 0.0, 0.0)) -> None:
        for _ in range(round(seconds * 100)):
            stamp = cv.stamp_from_ns(10 * MS * self.k)
            eta = ETA.copy()
            eta[:3] += 0.01 * self.k * np.array(velocity)
            self.odom.publish(cv.odometry_from_state(stamp, eta, np.array([*velocity, 0.0, 0.0, 0.0])))
            self.control.publish(cv.input_to_control(stamp, [thrust, 0.0, 0.0, 0.0]))
            self.k += 1
            assert spin_until(self.executor, lambda: len(self.got) >= self.k - 1, 2.0)

    def calibrate(self) -> Trigger.Response:
        future = self.client.call_async(Trigger.Request())
        assert spin_until(self.executor, future.done, 5.0)
        return future.result()

    def fz(self, n: int = 20) -> float:
        return float(np.mean([m.wrench.force.z for m in self.got[-n:]]))


def test_calibrate_removes_a_model_offset_and_a_push_is_then_a_contact():
    with ros_context() as (context, executor):
        rig = Rig(context, executor)
        rig.hover(3.0, P.mass * P.g + 2.0)
        # Uncalibrated, the model error looks like a 2-N push that never ends: a contact.
        assert rig.fz() == pytest.approx(-2.0, abs=0.05) and all(rig.contact[-50:])
        response = rig.calibrate()
        assert response.success, response.message
        offset = list(rig.node.get_parameter("wrench_offset").value)
        assert offset[2] == pytest.approx(-2.0, abs=0.05) and "wrench_offset [" in response.message
        rig.hover(0.5, P.mass * P.g + 2.0)
        assert abs(rig.fz()) < 0.02 and not any(rig.contact[-35:])  # released after release_duration
        # A 2-N push (the thrust drops by 2 N while the vehicle stays put: something holds it up): contact.
        before = len(rig.contact)
        rig.hover(0.5, P.mass * P.g)
        first = rig.contact.index(True, before) - before
        assert first * 0.01 <= 0.3, first  # detected within 0.3 s
        assert rig.fz() == pytest.approx(2.0, abs=0.1)


def test_calibration_is_refused_while_moving_with_the_reason():
    with ros_context() as (context, executor):
        rig = Rig(context, executor)
        rig.hover(3.0, P.mass * P.g, velocity=(0.3, 0.0, 0.0))
        response = rig.calibrate()
        assert not response.success and response.message.startswith("moving: speed 0.3")
        assert list(rig.node.get_parameter("wrench_offset").value) == [0.0] * 6
        # The node's own share of the loop latency is on /diagnostics: its subscription callbacks' p50 / p99.
        values = {kv.key: kv.value for kv in rig.node.diagnostic_status().values}
        # counted per report period (1 s, wall): on a slow machine the 600 callbacks of the hover span several
        assert int(values["callbacks"]) >= 1
        assert 0 < float(values["callback_ms_p50"]) <= float(values["callback_ms_p99"]) < 1e3


def test_auto_calibrate_and_wrench_offset_at_start_up():
    with ros_context() as (context, executor):
        rig = Rig(context, executor, ("auto_calibrate", True))
        rig.hover(4.0, P.mass * P.g + 2.0)
        assert rig.node._supervisor.offset[2] == pytest.approx(-2.0, abs=0.1) and abs(rig.fz()) < 0.1
    with ros_context() as (context, executor):
        rig = Rig(context, executor, ("wrench_offset", [0.0, 0.0, -2.0, 0.0, 0.0, 0.0]))
        rig.hover(3.0, P.mass * P.g + 2.0)
        assert abs(rig.fz()) < 0.05
        assert not math.isnan(rig.fz())
