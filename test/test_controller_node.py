"""ControllerNode in-process (private Context, no sleeps): commands equal FlightController + allocate_within run
directly on the same odometry/reference pairs in shuffled arrival order, duplicates ignored, control = the
saturated total, frames and stamps, hold before any reference, stale release, parameters; main() exits cleanly."""

import math
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from agno_controller.controller_node import SPECS, ControllerNode
from agno_estimator.runtime import STATE_QOS
from agno_msgs_free_pkg.allocation import ControlAllocator, RotorLimits
from agno_msgs_free_pkg.control import AttitudeGains, FlightController, PositionGains, Reference
from agno_msgs_free_pkg.model import VehicleParams, pose_twist_from_eta
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until
from trajectory_msgs.msg import MultiDOFJointTrajectory

from agno_controller import conversions as cv

pytestmark = pytest.mark.ros

INPUTS = {"odom": Odometry, "reference": MultiDOFJointTrajectory}
OUTPUTS = {"uav1/command": WrenchStamped, "uav2/command": WrenchStamped, "control": WrenchStamped,
           "/diagnostics": DiagnosticArray}
DT_NS = 10_000_000
LIMITS = RotorLimits(VehicleParams())


class Peer:
    def __init__(self, context):
        self.node = Node("controller_peer", context=context)
        self.pub = {topic: self.node.create_publisher(kind, topic, STATE_QOS) for topic, kind in INPUTS.items()}
        self.got = {topic: [] for topic in OUTPUTS}
        for topic, kind in OUTPUTS.items():
            self.node.create_subscription(kind, topic, self.got[topic].append, STATE_QOS)

    def outputs(self, k):
        return tuple(self.got[t][k] for t in ("uav1/command", "uav2/command", "control"))

    def n_out(self):
        return min(len(self.got[t]) for t in ("uav1/command", "uav2/command", "control"))


def start(context, executor, *overrides):
    node = ControllerNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides])
    peer = Peer(context)
    executor.add_node(node)
    executor.add_node(peer.node)
    wanted = {"/odom", "/reference", "/uav1/command", "/uav2/command", "/control"}

    def matched():
        pubs = [p for n in (node, peer.node) for p in n.publishers if p.topic_name in wanted]
        return len(pubs) == len(wanted) and all(p.get_subscription_count() > 0 for p in pubs)

    assert spin_until(executor, matched, 5.0), "discovery did not complete"
    return node, peer


def odometry(k, eta, eta_dot):
    pos, quat, v, w = pose_twist_from_eta(eta, eta_dot)
    msg = Odometry()
    msg.header.stamp = cv.stamp_from_ns(k * DT_NS)
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = pos.tolist()
    msg.pose.pose.orientation = cv.quaternion_from_wxyz(quat)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = v.tolist()
    msg.twist.twist.angular.x, msg.twist.twist.angular.y, msg.twist.twist.angular.z = w.tolist()
    return msg


def random_odometry(rng, k):
    eta = np.array([*rng.normal(0, 0.2, 2), 1.0 + rng.normal(0, 0.1), *rng.normal(0, 0.05, 2), rng.normal(0, 0.3)])
    return odometry(k, eta, rng.normal(0, 0.1, 6))


def random_reference(rng, k, lift=0.0):
    eta, eta_dot, eta_ddot = np.zeros(6), np.zeros(6), np.zeros(6)
    idx = [0, 1, 2, 5]
    eta[idx] = [*rng.normal(0, 0.3, 2), 1.0 + lift + rng.normal(0, 0.1), rng.normal(0, 0.3)]
    eta_dot[idx], eta_ddot[idx] = rng.normal(0, 0.2, 4), rng.normal(0, 0.2, 4)
    return cv.trajectory_from_reference(Reference(eta, eta_dot, eta_ddot), cv.stamp_from_ns(k * DT_NS))


def send(executor, node, peer, topic, msg):
    key = "odometry" if topic == "odom" else "references"
    before = node.counts[key]
    peer.pub[topic].publish(msg)
    assert spin_until(executor, lambda: node.counts[key] > before, 5.0), f"{topic} not delivered"


def expect_outputs(executor, peer, n):
    assert spin_until(executor, lambda: peer.n_out() >= n, 5.0), f"got {peer.n_out()} outputs, want {n}"
    assert peer.n_out() == n


class Direct:
    """The same computation without ROS, on the same messages."""

    def __init__(self, controller=None, allocator=None):
        self.controller = controller or FlightController()
        self.allocator = allocator or ControlAllocator()

    def step(self, odom, ref):
        _, eta, eta_dot = cv.odometry_to_state(odom)
        stamp = odom.header.stamp
        desired = self.controller.update(cv.stamp_to_seconds(stamp), eta, eta_dot, ref)
        u_q = self.allocator.allocate_within(desired)
        total = self.allocator.total(LIMITS.produced(u_q))
        return (*cv.command_messages(u_q, stamp), cv.control_message(total, stamp)), desired, u_q


def shuffled_merge(rng, n):
    """A random interleaving of odometry 0..n-1 and reference 0..n-1 (each stream in stamp order); a reference
    leads its odometry by at most one step (StampPairing keeps only the newest reference when no odometry waits)."""
    order, o, r = [], 0, 0
    while o < n or r < n:
        can_ref = r < n and r <= o
        if can_ref and (o == n or rng.random() < 0.5):
            order.append(("reference", r))
            r += 1
        else:
            order.append(("odom", o))
            o += 1
    return order


@pytest.mark.parametrize("seed", [0, 1])
def test_commands_equal_direct_computation_in_shuffled_order(seed):
    rng = np.random.default_rng(seed)
    n = 25
    odoms = [random_odometry(rng, k) for k in range(n)]
    refs = [random_reference(rng, k, lift=8.0 if k in (10, 11) else 0.0) for k in range(n)]  # 10, 11 saturate
    order = shuffled_merge(rng, n)
    with ros_context() as (context, executor):
        node, peer = start(context, executor, ("reference_timeout", 10.0))
        for topic, k in order:
            send(executor, node, peer, topic, odoms[k] if topic == "odom" else refs[k])
        expect_outputs(executor, peer, n)
        assert (node.pairing.exact, node.pairing.stale, node.counts["updates"]) == (n, 0, n)
        direct = Direct()
        for k in range(n):
            want, desired, u_q = direct.step(odoms[k], cv.reference_from_trajectory(refs[k]))
            got = peer.outputs(k)
            assert got == want, f"step {k}"
            uav1, uav2, control = got
            assert [m.header.frame_id for m in got] == ["uav1/base_link", "uav2/base_link", "base_link"]
            assert all(m.header.stamp == odoms[k].header.stamp for m in got)
            assert cv.u_q_from_command_messages(uav1, uav2).tolist() == u_q.tolist()
            # control: the total after allocation and rotor saturation, what the plant will apply.
            total = ControlAllocator().total(LIMITS.produced(u_q))
            c = control.wrench
            assert [c.force.z, c.torque.x, c.torque.y, c.torque.z] == total.tolist()
            if k in (10, 11):  # 8 m below the reference: the thrust demand is cut to what the rotors give
                assert desired[0] > 2 * 35.0 and c.force.z == pytest.approx(70.0, abs=1e-9)
                assert LIMITS.rotor_forces(u_q).max() == pytest.approx(35.0 / 4)


def test_duplicate_odometry_is_not_run_again_but_answered_again():
    rng = np.random.default_rng(7)
    odom0, odom1, odom2 = (random_odometry(rng, k) for k in range(3))
    refs = [random_reference(rng, k) for k in range(3)]
    with ros_context() as (context, executor):
        node, peer = start(context, executor, ("reference_timeout", 10.0))
        send(executor, node, peer, "reference", refs[0])
        send(executor, node, peer, "odom", odom0)
        expect_outputs(executor, peer, 1)
        # The simulator re-sends odom_0 (same stamp; content irrelevant): the controller does not run again
        # but re-publishes exactly what it answered for t_0.
        send(executor, node, peer, "odom", random_odometry(rng, 0))
        expect_outputs(executor, peer, 2)
        assert peer.outputs(1) == peer.outputs(0)
        assert (node.counts["duplicates"], node.counts["reanswered"], node.counts["updates"]) == (1, 1, 1)
        # A duplicate of an odometry still waiting for its reference is just dropped (no answer exists yet).
        send(executor, node, peer, "odom", odom1)
        send(executor, node, peer, "odom", odom1)
        assert (node.counts["duplicates"], node.counts["reanswered"], node.counts["updates"]) == (2, 1, 1)
        send(executor, node, peer, "reference", refs[1])
        send(executor, node, peer, "reference", refs[2])
        send(executor, node, peer, "odom", odom2)
        expect_outputs(executor, peer, 4)  # in-order delivery per topic: nothing else came from the duplicates
        direct = Direct()
        for k, odom, ref in ((0, odom0, refs[0]), (2, odom1, refs[1]), (3, odom2, refs[2])):
            assert peer.outputs(k) == direct.step(odom, cv.reference_from_trajectory(ref))[0]
        assert node.counts["updates"] == 3
        older = random_odometry(rng, 0)
        older.header.stamp.nanosec = 15_000_000  # between t_1 and t_2: time went back (a restarted source)
        send(executor, node, peer, "odom", older)
        # The controller and pairing restart; the sample waits for its own reference (none: reference_timeout).
        assert node.counts["restarts"] == 1 and node.counts["updates"] == 3 and node.counts["reanswered"] == 1
        assert node.pairing.pending == 1 and node.controller.disturbance.tolist() == [0.0, 0.0, 0.0]
        far = random_odometry(rng, 0)
        far.header.stamp.sec = 2**31 - 1  # a clock glitch: refused, not the stream's new time
        send(executor, node, peer, "odom", far)
        assert node.counts["far_stamps"] == 1 and node.pairing.pending == 1


def test_hold_before_any_reference_then_stale_release_with_latest():
    rng = np.random.default_rng(11)
    odoms = [random_odometry(rng, k) for k in range(3)]
    ref1 = random_reference(rng, 1)
    with ros_context() as (context, executor):
        node, peer = start(context, executor, ("reference_timeout", 0.05))
        # No reference at all: after the timeout it runs with Reference.hold(first eta).
        send(executor, node, peer, "odom", odoms[0])
        expect_outputs(executor, peer, 1)
        assert (node.pairing.exact, node.pairing.stale) == (0, 1)
        direct = Direct()
        eta0 = cv.odometry_to_state(odoms[0])[1]
        assert peer.outputs(0) == direct.step(odoms[0], Reference.hold(eta0))[0]
        # Exact pair.
        send(executor, node, peer, "reference", ref1)
        send(executor, node, peer, "odom", odoms[1])
        expect_outputs(executor, peer, 2)
        assert peer.outputs(1) == direct.step(odoms[1], cv.reference_from_trajectory(ref1))[0]
        # Odometry 2 never gets its reference: released with the latest (ref 1), counted stale.
        send(executor, node, peer, "odom", odoms[2])
        expect_outputs(executor, peer, 3)
        assert peer.outputs(2) == direct.step(odoms[2], cv.reference_from_trajectory(ref1))[0]
        assert (node.pairing.exact, node.pairing.stale) == (1, 2)
        # A malformed reference is dropped and counted.
        send(executor, node, peer, "reference", MultiDOFJointTrajectory(joint_names=["arm"]))
        assert node.counts["bad_references"] == 1
        assert spin_until(executor, lambda: peer.got["/diagnostics"], 5.0)
        (status,) = peer.got["/diagnostics"][-1].status
        values = {kv.key: kv.value for kv in status.values}
        assert status.name == "controller: controller"
        assert (values["exact_pairs"], values["stale_pairs"]) == ("1", "2")
        thrust = peer.got["control"][-1].wrench.force.z
        assert float(values["last_thrust_commanded_N"]) == pytest.approx(thrust, rel=1e-8)


REFUSED = [
    ("g2", 2.5, "out of range"),  # the declared range: refused by rclpy
    ("g1", 1.1, "g1 > g2"),
    ("rho", 1.0, "out of range"),
    ("weights", [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0], "weights[3] must be in [0.001, 1000]"),
    ("weights", [5e-324] * 8, "weights[0] must be in [0.001, 1000]"),
    ("weights", [1.0] * 7, "weights must be 8"),
    ("c1", [1.0, 1.0], "c1 must be 3 values"),
    ("k1", [1.0, 0.0, 1.0], "k1[1] must be in [0.001, 10000]"),
    ("max_tilt", 2.0, "out of range"),
    ("sigma", -0.1, "out of range"),
    ("gamma", 0.0, "out of range"),
    ("filter_bandwidth", math.inf, "filter_bandwidth"),
    ("filter_bandwidth", 1e308, "filter_bandwidth"),
    ("alpha", [math.nan] * 3, "alpha[0] must be in"),
    ("max_stamp_jump", math.inf, "max_stamp_jump"),
    ("reference_timeout", 0.0, ""),  # outside the declared range: refused by rclpy
]


def test_parameter_refusal_and_live_change():
    rng = np.random.default_rng(13)
    with ros_context() as (context, executor):
        node, peer = start(context, executor, ("reference_timeout", 10.0))
        before = node.table.config
        for name, value, reason in REFUSED:
            (result,) = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful, name
            assert reason in result.reason, (name, result.reason)
        assert node.table.config is before and node.get_parameter("g2").value == 1.2

        direct = Direct()
        for k in range(12):
            if k == 6:
                weights = [2.0, 1.0, 1.0, 1.0, 0.5, 1.0, 1.0, 1.0]
                result = node.set_parameters_atomically([Parameter("weights", value=weights),
                                                         Parameter("k1", value=[20.0, 80.0, 2.0]),
                                                         Parameter("d_max", value=10.0)])
                assert result.successful, result.reason
                position, attitude = PositionGains(d_max=10.0), AttitudeGains(k1=(20.0, 80.0, 2.0))
                assert node.controller.position_gains == position and node.controller.attitude_gains == attitude
                assert node.settings.allocator.weights == tuple(weights)
                # The adapted state is carried over, not restarted.
                assert node.controller.disturbance.tolist() == direct.controller.disturbance.tolist()
                assert node.controller.disturbance.any()
                direct = Direct(direct.controller.with_gains(position, attitude),
                                ControlAllocator(weights=tuple(weights)))
            odom, ref = random_odometry(rng, k), random_reference(rng, k)
            send(executor, node, peer, "reference", ref)
            send(executor, node, peer, "odom", odom)
            expect_outputs(executor, peer, k + 1)
            assert peer.outputs(k) == direct.step(odom, cv.reference_from_trajectory(ref))[0], k
        (result,) = node.set_parameters([Parameter("reference_timeout", value=0.2)])
        assert result.successful and node.pairing.timeout == 0.2


def test_specs_cover_every_gain_with_core_defaults():
    names = [s.name for s in SPECS]
    assert len(names) == len(set(names))
    p, a = PositionGains(), AttitudeGains()
    defaults = {s.name: s.default for s in SPECS}
    for name in ("c1", "c2", "gamma", "sigma", "d_max", "max_tilt"):
        assert defaults[name] == (list(getattr(p, name)) if isinstance(getattr(p, name), tuple) else getattr(p, name))
    for name in ("alpha", "beta", "g1", "g2", "k1", "k2", "rho", "filter_bandwidth", "max_angular_acceleration"):
        assert defaults[name] == (list(getattr(a, name)) if isinstance(getattr(a, name), tuple) else getattr(a, name))
    assert defaults["weights"] == [1.0] * 8 and defaults["reference_timeout"] == 0.05


def test_invalid_startup_parameters_raise_with_reason():
    with ros_context() as (context, _):
        with pytest.raises(ValueError, match="g2"):
            ControllerNode(context=context, parameter_overrides=[Parameter("g2", value=2.5)])


# --------------------------------------------------------------------------- YAML and main()

CONFIG = Path(__file__).resolve().parents[1] / "agno_controller" / "config"


@pytest.mark.parametrize("script", ["admittance", "controller"])
def test_yaml_matches_the_table(script):
    """Every key of config/<script>.yaml is a table parameter holding its default; through rcl's
    --params-file parser the node starts with exactly those values."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import parameter_dict_from_yaml_file

    from agno_controller import admittance_node, controller_node

    module = admittance_node if script == "admittance" else controller_node
    cls = admittance_node.AdmittanceNode if script == "admittance" else controller_node.ControllerNode
    path = CONFIG / f"{script}.yaml"
    keys = set(parameter_dict_from_yaml_file(str(path), use_wildcard=True))
    optional = {"start_pose"} if script == "admittance" else set()  # its default needs .nan
    assert keys == {s.name for s in module.SPECS} - optional
    context = Context()
    rclpy.init(context=context, args=["x", "--ros-args", "--params-file", str(path)])
    try:
        node = cls(context=context)
        for spec in module.SPECS:
            value = node.get_parameter(spec.name).value
            if isinstance(spec.default, str):
                assert value == spec.default, spec.name
                continue
            assert np.array_equal(np.asarray(value, dtype=float), np.asarray(spec.default, dtype=float),
                                  equal_nan=True), spec.name
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.parametrize("script, sig", [("admittance", signal.SIGINT), ("controller", signal.SIGTERM)])
def test_main_shuts_down_cleanly(script, sig):
    exe = Path(sys.executable).parent / script
    if not exe.is_file():
        pytest.skip(f"{exe} missing: pip install --no-build-isolation -e ./agno_controller")
    proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(CONFIG / f"{script}.yaml")],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            env=dict(os.environ, PYTHONFAULTHANDLER="1"))  # a crash prints where it was
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stderr, selectors.EVENT_READ)
        deadline, lines = time.monotonic() + 8.0, []
        while time.monotonic() < deadline and not any("ready" in line for line in lines):
            if sel.select(timeout=deadline - time.monotonic()):
                line = proc.stderr.readline()
                if not line:
                    break
                lines.append(line)
        assert any("ready" in line for line in lines), lines
        proc.send_signal(sig)
        assert proc.wait(timeout=8.0) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
