"""chaos_relay in process: parameters, and relays between the lockstep system and two extra estimators.

One run of the whole system (plant, controller, admittance, driver estimator) on shortened paper70, beside
which a second agno estimator in namespace ``clean`` gets odom and control through transparent relays (its
estimates must equal the driver's, stamp for stamp, bit for bit) and a third in ``chaos`` through relays that
drop, delay and duplicate (every estimate it publishes must be finite, and its counters must account for
what the relays did).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from agno_controller.admittance_node import AdmittanceNode
from agno_controller.controller_node import ControllerNode
from agno_estimator.estimator_node import EstimatorNode
from agno_msgs_free_pkg.metrics import rmse
from agno_sim_node.chaos_relay import ChaosRelayNode
from agno_sim_node.plant_sim import PlantSimNode
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until

pytestmark = pytest.mark.ros

DURATION = 2.5
FAULTS = {"drop": 0.2, "delay": 0.02, "duplicate": 0.1}
LONG = 5.0  # s: control/reference timeouts of the lockstep nodes that must never see a stale pair


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def relay(context, name: str, namespace: str, kind: str, seed: int, faults: dict[str, float]) -> ChaosRelayNode:
    msg_type = "nav_msgs/msg/Odometry" if kind == "odom" else "geometry_msgs/msg/WrenchStamped"
    params = [Parameter("message_type", value=msg_type), Parameter("input_topic", value=f"/{kind}"),
              Parameter("output_topic", value=kind), Parameter("seed", value=seed),
              *(Parameter(key, value=value) for key, value in faults.items())]
    return ChaosRelayNode(name, namespace=namespace, context=context, parameter_overrides=params)


@pytest.mark.parametrize("override, reason", [
    (Parameter("message_type", value="nav_msgs/Odometry"), "must look like pkg/msg/Name"),
    (Parameter("message_type", value="nav_msgs/msg/NoSuchType"), "is not installed"),
    (Parameter("output_topic", value="/in"), "output_topic must differ from input_topic"),
    (Parameter("output_topic", value=""), "must be non-empty"),
    (Parameter("drop", value=1.5), "drop"),
    (Parameter("delay", value=-0.1), "delay"),
    (Parameter("seed", value=-1), "seed"),
])
def test_invalid_parameters_are_refused_with_the_reason(override, reason):
    with ros_context() as (context, _):
        with pytest.raises(ValueError, match=reason):
            ChaosRelayNode(context=context, parameter_overrides=[override])
        node = ChaosRelayNode(context=context)
        for param, why in ((Parameter("duplicate", value=2.0), "duplicate"),
                           (Parameter("drop", value=math.nan), "drop"),
                           (Parameter("seed", value=3), "read-only")):
            (result,) = node.set_parameters([param])
            assert not result.successful and why in result.reason, result.reason
        (result,) = node.set_parameters([Parameter("drop", value=0.5)])
        assert result.successful and node.settings.faults.drop == 0.5


@pytest.mark.parametrize("faults", [{"delay": 0.03}, {"duplicate": 1.0}, {"drop": 1.0}])
def test_relay_delays_in_order_duplicates_and_drops_as_drawn(faults):
    """20 odometry messages through one relay: each arrives no earlier than its drawn delay after it was sent
    (the draws of an independent default_rng(seed)), in the order sent, as often as drawn."""
    seed, n = 11, 20
    with ros_context() as (context, executor):
        node = relay(context, "odom_relay", "chaos", "odom", seed, faults)
        driver = Node("driver", context=context)
        pub = driver.create_publisher(Odometry, "/odom", 10)
        got = []
        driver.create_subscription(Odometry, "/chaos/odom", lambda m: got.append((stamp_of(m), time.monotonic())), 100)
        for n_ in (node, driver):
            executor.add_node(n_)
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1
                          and node._pub.get_subscription_count() >= 1, 5.0)
        sent = {}
        for k in range(n):
            msg = Odometry()
            msg.header.stamp.nanosec = k
            sent[k] = time.monotonic()
            pub.publish(msg)
            assert spin_until(executor, lambda: node.stats()["received"] == k + 1, 5.0)  # no bursts past the depth
        draws = np.random.default_rng(seed).random((n, 3))
        copies = [0 if lost < faults.get("drop", 0) else 2 if twice < faults.get("duplicate", 0) else 1
                  for lost, _, twice in draws]
        assert spin_until(executor, lambda: len(got) == sum(copies), 5.0)
        spin_until(executor, lambda: False, 0.1)  # nothing more comes
        stats = node.stats()
    assert [k for k, _ in got] == [k for k in range(n) for _ in range(copies[k])]  # in order, as often as drawn
    assert stats == {"received": n, "published": sum(copies), "dropped": copies.count(0),
                     "duplicated": copies.count(2), "held": 0}
    for k, at in got:
        assert at - sent[k] >= draws[k, 1] * faults.get("delay", 0.0)
    if "delay" in faults:
        assert max(at - sent[k] for k, at in got) > 0.01  # really held back


def run_system(context, executor):
    """The lockstep system plus the clean and chaos estimators behind relays; spins until everything arrived."""
    sim_time = [Parameter("use_sim_time", value=True)]
    lockstep = Parameter("control_timeout", value=LONG)
    nodes = {
        "driver": EstimatorNode(context=context, parameter_overrides=[*sim_time, lockstep]),
        "clean": EstimatorNode(namespace="clean", context=context, parameter_overrides=[*sim_time, lockstep]),
        # default control_timeout (0.05 s wall): a lost control makes the pair stale after that wait
        "chaos": EstimatorNode(namespace="chaos", context=context, parameter_overrides=sim_time),
        "admittance": AdmittanceNode(context=context, parameter_overrides=[
            *sim_time, Parameter("start_pose", value=[0.0, 0.0, 0.0, 0.0])],
            cli_args=["--ros-args", "-r", "wrench_estimate:=wrench/agno"]),
        "controller": ControllerNode(context=context, parameter_overrides=[
            *sim_time, Parameter("reference_timeout", value=LONG)]),
    }
    relays = {(ns, kind): relay(context, f"{kind}_relay", ns, kind, seed, FAULTS if ns == "chaos" else {})
              for ns in ("clean", "chaos") for seed, kind in enumerate(("odom", "control"), start=1)}
    probe = Node("probe", context=context)
    got = {topic: [] for topic in ("/wrench/truth", "/wrench/agno", "/clean/wrench/agno", "/chaos/wrench/agno")}
    for topic, store in got.items():
        probe.create_subscription(WrenchStamped, topic, store.append, 1000)
    delivered = []
    probe.create_subscription(Odometry, "/chaos/odom", delivered.append, 1000)
    diagnostics = []
    probe.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 100)
    for node in [*nodes.values(), *relays.values(), probe]:
        executor.add_node(node)
    # Relays matched on both sides before the run starts (the simulator's odom re-sends cover late joiners).
    assert spin_until(executor, lambda: all(r._pub.get_subscription_count() >= 1 for r in relays.values())
                      and nodes["controller"]._control_pub.get_subscription_count() >= 3, 10.0)
    sim = PlantSimNode(context=context, parameter_overrides=[Parameter("duration", value=DURATION)])
    executor.add_node(sim)
    samples = round(DURATION / 0.01) + 1

    def done():
        unique = {topic: {stamp_of(m) for m in msgs} for topic, msgs in got.items()}
        return (sim.finished and all(len(unique[t]) == samples for t in ("/wrench/truth", "/wrench/agno",
                                                                         "/clean/wrench/agno"))
                and all(r.stats()["held"] == 0 for r in relays.values()) and nodes["chaos"].stats()["pending"] == 0
                and nodes["chaos"].stats()["odometry_received"] == relays["chaos", "odom"].stats()["published"]
                and nodes["chaos"].stats()["controls_received"] == relays["chaos", "control"].stats()["published"]
                and len({stamp_of(m) for m in got["/chaos/wrench/agno"]}) == nodes["chaos"].stats()["samples"])

    assert spin_until(executor, done, timeout=120), {t: len(m) for t, m in got.items()}
    return nodes, relays, got, delivered, diagnostics, probe


def by_stamp(msgs) -> dict[int, list[float]]:
    return {stamp_of(m): [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.z] for m in msgs}


def test_relays_between_real_nodes_transparent_and_faulty():
    with ros_context() as (context, executor):
        nodes, relays, got, delivered, diagnostics, probe = run_system(context, executor)
        stats = {name: nodes[name].stats() for name in ("clean", "chaos")}
        relay_stats = {key: r.stats() for key, r in relays.items()}
        for r in relays.values():
            r.publish_diagnostics()
        mine = {}

        def reported():
            for array in diagnostics:
                for status in array.status:
                    if status.name.endswith(": chaos relay"):
                        mine[status.name] = {kv.key: kv.value for kv in status.values}
            return len(mine) == 4 and all(v["received"] == str(relay_stats[k]["received"]) for k, v in
                                          zip(sorted(relays), (mine[f"{ns}/{kind}_relay: chaos relay"]
                                                               for ns, kind in sorted(relays))))

        assert spin_until(executor, reported, 5.0), mine
    truth, driver, clean = (by_stamp(got[t]) for t in ("/wrench/truth", "/wrench/agno", "/clean/wrench/agno"))
    chaos = by_stamp(got["/chaos/wrench/agno"])

    # Transparent relays: the same estimates as the direct wiring, every stamp, bit for bit.
    assert driver == clean and len(clean) == len(truth)
    for key in (("clean", "odom"), ("clean", "control")):
        assert relay_stats[key]["dropped"] == relay_stats[key]["duplicated"] == 0
        assert relay_stats[key]["published"] == relay_stats[key]["received"] > 0
    assert stats["clean"]["stale_pairs"] == 0 and stats["clean"]["samples"] == len(truth)

    # Faulty relays: every estimate published is finite; the counters account for the relays' work.
    values = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.y,
                        m.wrench.torque.z] for m in got["/chaos/wrench/agno"]])
    assert values.size and np.all(np.isfinite(values))
    odom, control, chaos_stats = relay_stats["chaos", "odom"], relay_stats["chaos", "control"], stats["chaos"]
    for counts in (odom, control):
        assert counts["published"] == counts["received"] - counts["dropped"] + counts["duplicated"]
        assert 0.1 * counts["received"] < counts["dropped"] < 0.3 * counts["received"] and counts["duplicated"] > 0
    assert chaos_stats["rejected_inputs"] == 0 and chaos_stats["resets"] == 0  # FIFO: never time going back
    # Each distinct stamp delivered is estimated (published once) or withheld (its control too old or missing).
    withheld = sum(v for k, v in chaos_stats.items() if k.startswith("withheld_"))
    assert chaos_stats["samples"] + withheld == len({stamp_of(m) for m in delivered})
    assert chaos_stats["samples"] == len(chaos) and chaos_stats["duplicates_ignored"] >= odom["duplicated"]
    assert chaos_stats["exact_pairs"] + chaos_stats["stale_pairs"] == chaos_stats["samples"] + withheld
    assert chaos_stats["stale_pairs"] > 0 and chaos_stats["exact_pairs"] > 0  # lost controls went stale
    stamps = sorted(chaos)
    errors = {name: rmse(np.array([est[s] for s in stamps]), np.array([truth[s] for s in stamps]))
              for name, est in (("driver", driver), ("chaos", chaos))}
    print(f"chaos relays: odom {odom}, control {control}; estimator {chaos_stats}; RMSE over the chaos stamps "
          f"{errors}")
    assert all(errors["chaos"][c] <= 2.0 * errors["driver"][c] + 0.05 for c in errors["chaos"]), errors
