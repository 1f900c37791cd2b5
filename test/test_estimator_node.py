"""EstimatorNode in process: same estimates as the core on the same samples in any arrival order, stamps and
frames, duplicates, time going backwards, parameters, diagnostics, two estimators side by side.

Every message is published and then spun until the node has received it, so the arrival order is the one
the test chooses (no sleeps; spin_until with timeouts).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from agno_estimator.estimator_node import STATE_QOS, EstimatorNode, parameter_specs
from agno_msgs_free_pkg.estimators import make_estimator
from agno_msgs_free_pkg.model import VehicleParams, rotation_matrix
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until

from agno_estimator import conversions as cv

pytestmark = pytest.mark.ros

P = VehicleParams()
HOVER = np.array([P.mass * P.g, 0.0, 0.0, 0.0])
DT_NS = 10_000_000
LONG = 5.0  # control_timeout (s) for tests that must never see a stale pair


@functools.cache
def closed_loop(duration: float = 1.5):
    """A noisy closed-loop run of the core: what a lockstep simulator would publish."""
    return run_closed_loop(get_scenario("paper70").shortened(duration), ["agno", "ekf"],
                           noise=MeasurementNoise(), rng=np.random.default_rng(4))


def messages(log, first: int = 0, count: int | None = None, stamp0_ns: int = 0):
    """(odometry_k, control_k) for steps k of a log: odometry at t_k, and the control stamped t_k that the
    controller answered with, i.e. the input the plant applied over (t_k, t_{k+1}] (log.u[k + 1])."""
    stop = len(log.t) if count is None else first + count
    out = []
    for k in range(first, stop):
        stamp = cv.stamp_from_ns(stamp0_ns + k * DT_NS)
        odom = cv.odometry_from_state(stamp, log.eta_meas[k], log.eta_dot_meas[k])
        u = log.u[k + 1] if k + 1 < len(log.t) else log.u[k]
        out.append((odom, cv.input_to_control(stamp, u)))
    return out


def reference(name: str, odoms, controls: dict[int, WrenchStamped], frame: str = "world", **options):
    """The core estimator run directly on the same samples: odometry k with the control stamped t_{k-1}."""
    est = make_estimator(name, P, 0.01, **options)
    out, previous = [], None
    for odom in odoms:
        t, eta, eta_dot = cv.odometry_to_state(odom)
        u = HOVER if previous is None else cv.control_to_input(controls[previous])
        w = est.update(t, eta, eta_dot, u)
        r = rotation_matrix(eta[3:])
        out.append(np.concatenate([w[:3], r @ w[3:]]) if frame == "world" else np.concatenate([r.T @ w[:3], w[3:]]))
        previous = cv.stamp_to_ns(odom.header.stamp)
    return np.array(out)


def as_array(msgs: list[WrenchStamped]) -> np.ndarray:
    return np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z,
                      m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z] for m in msgs])


class Rig:
    """A driver node publishing odom/control and collecting every wrench/<name> output and /diagnostics."""

    def __init__(self, executor, context, nodes: list[EstimatorNode], namespace: str = ""):
        self.executor, self.nodes = executor, nodes
        self.driver = Node("estimator_test_driver", namespace=namespace, context=context)
        for node in [*nodes, self.driver]:
            executor.add_node(node)
        self.odom = self.driver.create_publisher(Odometry, "odom", STATE_QOS)
        self.control = self.driver.create_publisher(WrenchStamped, "control", STATE_QOS)
        self.outputs: dict[str, list[WrenchStamped]] = {}
        for node in nodes:
            got = self.outputs.setdefault(node.settings.estimator, [])
            self.driver.create_subscription(WrenchStamped, node.wrench_topic, got.append, STATE_QOS)
        self.diagnostics: list[DiagnosticArray] = []
        self.driver.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, STATE_QOS)
        # >=: participants of the previous test's context may still be visible for a moment.
        assert spin_until(executor, lambda: self.odom.get_subscription_count() >= len(nodes)
                          and self.control.get_subscription_count() >= len(nodes)
                          and all(n._publisher.get_subscription_count() >= 1 for n in nodes), 5.0)

    def send(self, msg) -> None:
        """Publish msg and spin until every node has received it."""
        is_odom = isinstance(msg, Odometry)
        key = "odometry_received" if is_odom else "controls_received"
        before = [n.stats()[key] for n in self.nodes]
        (self.odom if is_odom else self.control).publish(msg)
        assert spin_until(self.executor, lambda: all(n.stats()[key] > b for n, b in zip(self.nodes, before)), 5.0)

    def unique(self, name: str) -> list[WrenchStamped]:
        """Outputs with re-sends (answers to re-sent odometry, right after the original) removed; a re-send
        must equal the original."""
        out = []
        for msg in self.outputs[name]:
            if out and msg.header.stamp == out[-1].header.stamp:
                assert msg == out[-1]
            else:
                out.append(msg)
        return out

    def wait_outputs(self, name: str, count: int) -> list[WrenchStamped]:
        assert spin_until(self.executor, lambda: len(self.unique(name)) >= count, 5.0), len(self.unique(name))
        spin_until(self.executor, lambda: False, 0.0)
        return self.unique(name)


def shuffled(pairs, rng) -> list:
    """Each topic in stamp order, interleaved at random: the control stamped t_j arrives anywhere from just
    before odometry j (the controller got it first) to after odometry j + 2 (late)."""
    n = len(pairs)
    after = np.maximum.accumulate(np.clip(np.arange(n) + rng.integers(-1, 3, n), -1, n - 1))
    lead = after - np.arange(n)
    assert (lead < 0).any() and (lead == 0).any() and (lead > 0).any()  # early, in order, late
    order = [pairs[j][1] for j in range(n) if after[j] == -1]
    for i in range(n):
        order.append(pairs[i][0])
        order += [pairs[j][1] for j in range(n) if after[j] == i]
    return order


# --------------------------------------------------------------------------- estimates

@pytest.mark.parametrize("name, frame", [("agno", "world"), ("ekf", "body"), ("agno_tuned", "world")])
def test_estimates_equal_the_core_on_the_same_samples_in_shuffled_order(name, frame):
    pairs = messages(closed_loop())
    odoms, controls = [o for o, _ in pairs], {cv.stamp_to_ns(c.header.stamp): c for _, c in pairs}
    order = shuffled(pairs, np.random.default_rng(len(name)))
    assert order != [m for pair in pairs for m in pair]  # really shuffled: some controls early, some late
    with ros_context() as (context, executor):
        node = EstimatorNode(context=context, default_estimator=name, parameter_overrides=[
            Parameter("wrench_frame", value=frame), Parameter("control_timeout", value=LONG)])
        assert node.get_name() == f"{name}_estimator" and node.wrench_topic == f"/wrench/{name}"
        rig = Rig(executor, context, [node])
        for msg in order:
            rig.send(msg)
        out = rig.wait_outputs(name, len(odoms))
        stats = node.stats()
    assert len(out) == len(odoms)
    assert stats["exact_pairs"] == len(odoms) and stats["stale_pairs"] == 0 and stats["rejected_inputs"] == 0
    assert [m.header.stamp for m in out] == [o.header.stamp for o in odoms]
    assert {m.header.frame_id for m in out} == {"world" if frame == "world" else "base_link"}
    np.testing.assert_allclose(as_array(out), reference(name, odoms, controls, frame), rtol=0, atol=1e-12)
    assert stats["input_age"] == pytest.approx(0.01)


def test_node_reproduces_the_offline_closed_loop():
    """Fed the loop's own measurements and applied inputs, the node gives the loop's estimates (the only
    difference is the Odometry round trip, ~1e-15)."""
    log = closed_loop()
    pairs = messages(log)
    with ros_context() as (context, executor):
        nodes = [EstimatorNode(context=context, default_estimator=name,
                               parameter_overrides=[Parameter("control_timeout", value=LONG)])
                 for name in ("agno", "ekf")]
        rig = Rig(executor, context, nodes)
        for odom, control in pairs:
            rig.send(odom)
            rig.send(control)
        for name in ("agno", "ekf"):
            out = as_array(rig.wait_outputs(name, len(pairs)))
            expected = np.array([np.concatenate([w[:3], rotation_matrix(x) @ w[3:]])
                                 for w, x in zip(log.estimates[name], log.eta_meas[:, 3:])])
            np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)


def test_two_estimators_side_by_side_publish_their_own_topics():
    pairs = messages(closed_loop(), count=20)
    with ros_context() as (context, executor):
        agno = EstimatorNode(context=context)
        ekf = EstimatorNode(context=context, default_estimator="ekf")
        assert (agno.get_name(), ekf.get_name()) == ("agno_estimator", "ekf_estimator")
        rig = Rig(executor, context, [agno, ekf])
        for odom, control in pairs:
            rig.send(odom)
            rig.send(control)
        out = {name: as_array(rig.wait_outputs(name, 20)) for name in ("agno", "ekf")}
        topics = dict(rig.driver.get_topic_names_and_types())
    assert topics["/wrench/agno"] == topics["/wrench/ekf"] == ["geometry_msgs/msg/WrenchStamped"]
    odoms, controls = [o for o, _ in pairs], {cv.stamp_to_ns(c.header.stamp): c for _, c in pairs}
    for name in ("agno", "ekf"):
        np.testing.assert_allclose(out[name], reference(name, odoms, controls), rtol=0, atol=1e-12)
    assert not np.allclose(out["agno"][5:], out["ekf"][5:])


# --------------------------------------------------------------------------- stamps and pairing

def test_duplicates_ignored_and_time_going_backwards_resets():
    log = closed_loop()
    first = messages(log, count=6)
    again = messages(log, first=20, count=5, stamp0_ns=-20 * DT_NS)  # new data, stamps from 0 again
    with ros_context() as (context, executor):
        node = EstimatorNode(context=context, parameter_overrides=[Parameter("control_timeout", value=LONG)])
        rig = Rig(executor, context, [node])
        for odom, control in first:
            rig.send(odom)
            rig.send(odom)  # the simulator re-sends in lockstep
            rig.send(control)
        assert len(rig.wait_outputs("agno", 6)) == 6
        assert node.stats()["duplicates_ignored"] == 6 and node.stats()["resets"] == 0
        # A duplicate is answered by re-sending its estimate once that estimate exists.
        assert 6 < len(rig.outputs["agno"]) <= 12
        rig.send(again[0][0])  # bag loop: back to t = 0
        rig.send(first[-1][1])  # a control of the old run still in flight: dropped
        for k, (odom, control) in enumerate(again):
            if k:
                rig.send(odom)
            rig.send(control)
        out = rig.wait_outputs("agno", 11)
        stats = node.stats()
    assert len(out) == 11 and stats["resets"] == 1 and stats["stale_controls_dropped"] == 1
    assert stats["stale_pairs"] == 0 and stats["duplicates_ignored"] == 6
    odoms = [o for o, _ in again]
    controls = {cv.stamp_to_ns(c.header.stamp): c for _, c in again}
    assert [m.header.stamp for m in out[6:]] == [o.header.stamp for o in odoms]
    # After the reset the node is a fresh estimator on the new samples (the first only initializes).
    np.testing.assert_allclose(as_array(out[6:]), reference("agno", odoms, controls), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(as_array(out[6:7]), np.zeros((1, 6)))


def test_missing_control_times_out_and_withholds_the_estimate():
    """No control for a sample (beyond the first after a start, which uses hover): after control_timeout the pair
    is released stale and NOT estimated (no stale u); the estimator keeps its state, the next exact pair goes on."""
    pairs = messages(closed_loop(), count=4)
    with ros_context() as (context, executor):
        node = EstimatorNode(context=context, parameter_overrides=[Parameter("control_timeout", value=0.05)])
        rig = Rig(executor, context, [node])
        rig.send(pairs[0][0])
        rig.send(pairs[1][0])  # wants the control stamped t_0, which never comes
        assert node.stats()["pending"] == 1
        assert spin_until(executor, lambda: node.stats()["pending"] == 0, 5.0)  # released by the timeout ...
        assert node.stats()["stale_pairs"] == 1 and node.stats()["withheld_no_control"] == 1  # ... not estimated
        rig.send(pairs[1][1])
        rig.send(pairs[2][0])  # exact again
        out = rig.wait_outputs("agno", 2)
        stats = node.stats()
    assert stats["exact_pairs"] == 2 and stats["stale_pairs"] == 1 and stats["input_age"] == pytest.approx(0.01)
    assert [m.header.stamp for m in out] == [pairs[0][0].header.stamp, pairs[2][0].header.stamp]
    est = make_estimator("agno")
    expected = []
    for odom, u in ((pairs[0][0], HOVER), (pairs[2][0], cv.control_to_input(pairs[1][1]))):
        t, eta, eta_dot = cv.odometry_to_state(odom)
        w = est.update(t, eta, eta_dot, u)
        expected.append(np.concatenate([w[:3], rotation_matrix(eta[3:]) @ w[3:]]))
    np.testing.assert_allclose(as_array(out), expected, rtol=0, atol=1e-12)


def test_bad_input_is_rejected_counted_and_never_published():
    pairs = messages(closed_loop(), count=5)
    with ros_context() as (context, executor):
        node = EstimatorNode(context=context, parameter_overrides=[Parameter("control_timeout", value=LONG)])
        rig = Rig(executor, context, [node])
        for odom, control in pairs[:2]:
            rig.send(odom)
            rig.send(control)
        bad_odom = cv.odometry_from_state(cv.stamp_from_ns(2 * DT_NS), [0, 0, math.nan, 0, 0, 0], np.zeros(6))
        rig.send(bad_odom)  # rejected at conversion
        rig.send(pairs[2][1])
        bad_control = cv.input_to_control(pairs[3][1].header.stamp, [math.inf, 0, 0, 0])
        rig.send(pairs[3][0])  # pairs with the good control stamped t_2
        rig.send(bad_control)
        rig.send(pairs[4][0])  # pairs with the non-finite control: the core rejects the sample
        spin_until(executor, lambda: node.stats()["pending"] == 0, 5.0)
        out = rig.wait_outputs("agno", 3)
        spin_until(executor, lambda: False, 0.05)
        stats = node.stats()
        status = node.diagnostic_status()
    assert stats["rejected_inputs"] == 2 and stats["samples"] == 3 and len(out) == 3
    assert [m.header.stamp for m in out] == [pairs[k][0].header.stamp for k in (0, 1, 3)]
    assert np.all(np.isfinite(as_array(out)))
    assert status.level == DiagnosticStatus.WARN and "2 rejected" in status.message


# --------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("override, reason", [
    (Parameter("estimator", value="nonexistent"), "unknown estimator 'nonexistent'"),
    (Parameter("wrench_frame", value="ned"), "wrench_frame must be one of"),
    (Parameter("k0", value=-1.0), "k0 out of range"),
    (Parameter("bandwidth", value=[4.0] * 5), "bandwidth must be 6"),
    (Parameter("control_timeout", value=0.0), "control_timeout out of range"),
    (Parameter("dt", value=-0.01), "dt out of range"),
])
def test_invalid_startup_parameters_raise_with_the_reason(override, reason):
    with ros_context() as (context, _):
        with pytest.raises(ValueError, match=reason):
            EstimatorNode(context=context, parameter_overrides=[override])
        probe = Node("probe", context=context)
        assert not [n for n in probe.get_node_names() if n.endswith("_estimator")]  # nothing left behind
        probe.destroy_node()


def test_invalid_changes_refused_with_the_core_reason_and_valid_ones_applied_live():
    pairs = messages(closed_loop(), count=20)
    odoms, controls = [o for o, _ in pairs], {cv.stamp_to_ns(c.header.stamp): c for _, c in pairs}
    with ros_context() as (context, executor):
        node = EstimatorNode(context=context, parameter_overrides=[Parameter("control_timeout", value=LONG)])
        before = node.settings
        for param, reason in ((Parameter("wrench_frame", value="ned"), "wrench_frame must be one of"),
                              (Parameter("k0", value=math.nan), "k0 out of range"),
                              (Parameter("bandwidth", value=[4.0] * 5), "AgnoConfig.bandwidth must be 6"),
                              (Parameter("bandwidth", value=[5e-324] * 6), "AgnoConfig.bandwidth[0] must be in"),
                              (Parameter("bandwidth", value=["a"] * 6), "bandwidth must be a double array"),
                              (Parameter("dt", value=0.0), "dt out of range"),
                              (Parameter("control_timeout", value=math.inf), "control_timeout out of range"),
                              (Parameter("control_timeout", value=1e11), "control_timeout out of range"),
                              (Parameter("q_eta", value=[math.nan]), "EkfConfig.q_eta[0] must be in"),
                              (Parameter("bandwidth", value=None), "cannot be deleted")):
            (result,) = node.set_parameters([param])
            assert not result.successful and reason in result.reason, result.reason
        (result,) = node.set_parameters([Parameter("estimator", value="ekf")])
        assert not result.successful  # read-only
        assert node.settings == before and node.get_parameter("k0").value == 0.78
        rig = Rig(executor, context, [node])
        for odom, control in pairs[:10]:
            rig.send(odom)
            rig.send(control)
        rig.wait_outputs("agno", 10)
        (result,) = node.set_parameters([Parameter("k0", value=2.0), ])
        assert result.successful and dict(node.settings.options)["k0"] == 2.0
        for odom, control in pairs[10:15]:
            rig.send(odom)
            rig.send(control)
        rig.wait_outputs("agno", 15)
        (result,) = node.set_parameters([Parameter("wrench_frame", value="body")])  # no rebuild
        assert result.successful
        for odom, control in pairs[15:]:
            rig.send(odom)
            rig.send(control)
        out = rig.wait_outputs("agno", 20)
        stats = node.stats()
    assert stats["rebuilds"] == 1
    np.testing.assert_allclose(as_array(out[:10]), reference("agno", odoms[:10], controls), rtol=0, atol=1e-12)
    # The gain change restarted the estimator at sample 10 (state restarts: that sample initializes it).
    after = reference("agno", odoms[10:], controls, k0=2.0)
    np.testing.assert_allclose(as_array(out[10:15]), after[:5], rtol=0, atol=1e-12)
    body = reference("agno", odoms[10:], controls, "body", k0=2.0)
    np.testing.assert_allclose(as_array(out[15:]), body[5:], rtol=0, atol=1e-12)
    assert {m.header.frame_id for m in out[15:]} == {"base_link"}


def test_presets_keep_their_values_and_only_the_chosen_estimators_options_are_passed():
    with ros_context() as (context, _):
        literal = EstimatorNode(context=context, default_estimator="agno_literal")
        tuned = EstimatorNode(context=context, default_estimator="agno_tuned",
                              parameter_overrides=[Parameter("output_filter", value=[2.0] * 6)])
        ekf = EstimatorNode(context=context, default_estimator="ekf",
                            parameter_overrides=[Parameter("q_wrench", value=[7.0]), Parameter("k0", value=3.0)])
        assert literal.get_parameter("kappa_rate_compensation").value is False
        assert literal._screen.estimator.config == make_estimator("agno_literal").config
        assert list(tuned.get_parameter("bandwidth").value) == []
        preset = make_estimator("agno_tuned").config
        assert tuned._screen.estimator.config.bandwidth == preset.bandwidth  # the preset's, not "none"
        assert tuned._screen.estimator.config.output_filter == (2.0,) * 6
        assert dict(ekf.settings.options) == {"q_wrench": 7.0}  # k0 is not an EKF option
        assert ekf._screen.estimator.config == make_estimator("ekf", q_wrench=7.0).config
        (result,) = ekf.set_parameters([Parameter("q_wrench", value=[1.0, 2.0])])
        assert not result.successful and "EkfConfig.q_wrench must be 6 values (or one)" in result.reason
    names = [s.name for s in parameter_specs()]
    assert len(names) == len(set(names)) and names[0] == "estimator"


def test_yaml_config_applies_in_any_namespace(tmp_path):
    import pathlib

    import rclpy
    import yaml
    from rclpy.context import Context

    path = pathlib.Path(__file__).resolve().parents[1] / "agno_estimator" / "config" / "estimator.yaml"
    text = path.read_text()
    declared = {s.name for s in parameter_specs()}
    for section in yaml.safe_load(text).values():
        assert set(section["ros__parameters"]) <= declared
    # The shipped values are the defaults; a copy with other values shows which sections reach which node.
    variant = tmp_path / "estimator.yaml"
    variant.write_text(text.replace("wrench_frame: world", "wrench_frame: body").replace("k0: 0.78", "k0: 0.9"))
    for file, frame, k0 in ((path, "world", 0.78), (variant, "body", 0.9)):
        context = Context()
        rclpy.init(context=context, args=["--ros-args", "--params-file", str(file)])
        try:
            ekf = EstimatorNode("ekf_estimator", namespace="uav1", context=context)
            agno = EstimatorNode(namespace="uav2", context=context)
            assert ekf.settings.estimator == "ekf" and ekf.wrench_topic == "/uav1/wrench/ekf"
            assert agno.settings.estimator == "agno" and agno.wrench_topic == "/uav2/wrench/agno"
            assert ekf.settings.wrench_frame == agno.settings.wrench_frame == frame  # /** section
            assert agno.get_parameter("k0").value == k0 and ekf.get_parameter("k0").value == 0.78
            assert ekf.settings.control_timeout == agno.settings.control_timeout == 0.05
            ekf.destroy_node()
            agno.destroy_node()
        finally:
            rclpy.shutdown(context=context)


# --------------------------------------------------------------------------- diagnostics

def test_diagnostics_published_with_the_named_keys():
    pairs = messages(closed_loop(), count=5)
    with ros_context() as (context, executor):
        node = EstimatorNode(context=context)
        rig = Rig(executor, context, [node])
        for odom, control in pairs:
            rig.send(odom)
            rig.send(control)
        rig.wait_outputs("agno", 5)
        mine = []

        def ours():
            mine[:] = [s for a in rig.diagnostics for s in a.status if s.name == "agno_estimator: wrench estimator"]
            return bool(mine) and dict((kv.key, kv.value) for kv in mine[-1].values)["samples"] == "5"

        assert spin_until(executor, lambda: node._diagnostics.get_subscription_count() > 0, 5.0)
        assert spin_until(executor, ours, 5.0), [s.values for a in rig.diagnostics for s in a.status]  # ~1 Hz
        values = {kv.key: kv.value for kv in mine[-1].values}
        expected = make_estimator("agno")
        for odom, u in zip([p[0] for p in pairs], [HOVER] + [cv.control_to_input(p[1]) for p in pairs[:4]]):
            expected.update(*cv.odometry_to_state(odom), u)
    for key in ("kappa", "tau_c", "input_age", "exact_pairs", "stale_pairs", "rejected_inputs"):
        assert key in values, values
    assert float(values["kappa"]) == expected.diagnostics()["kappa"]
    assert float(values["tau_c"]) == expected.diagnostics()["tau_c"]
    assert float(values["input_age"]) == pytest.approx(0.01)
    assert (values["exact_pairs"], values["stale_pairs"], values["rejected_inputs"]) == ("5", "0", "0")
    assert values["estimator"] == "agno" and mine[-1].level == DiagnosticStatus.OK
