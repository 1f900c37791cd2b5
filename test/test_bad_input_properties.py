"""Issue 5, bad input to the estimator: property-based tests with generated malformed messages and streams.

1. The conversions alone (agno_estimator.conversions + the core's screening): any Odometry, control
   WrenchStamped or stamp either converts to finite numbers or is refused with a ValueError of the kind an
   independent oracle (below, from the rules in estimator_node's docstring) predicts.
2. A live EstimatorNode in a private Context fed random streams (random NaN/inf placement, random quaternions
   including zero, random frame ids, stamps with duplicates, backwards jumps, zero, gaps and bursts, random
   controls), mostly by calling its subscription callbacks directly and in a smaller share through real DDS
   publishers; a real subscription captures everything it publishes. Per message: no exception escapes the
   callback and exactly the predicted counter moves. Per stream: every published number is finite, every
   odometry message is accounted for in exactly one counter, nothing published is lost.

Examples are derandomized (the same cases on every run). The number of generated cases is asserted and printed.
"""

from __future__ import annotations

import math
import os
from collections import Counter

import numpy as np
import pytest
from agno_estimator.estimator_node import EstimatorNode
from agno_msgs_free_pkg.model import SingularAttitudeError, pose_twist_from_eta
from agno_msgs_free_pkg.screening import InputLimits, RejectedInput
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import ros_context, spin_until

from agno_estimator import conversions as cv

CASES: Counter = Counter()  # generated examples run, per test
EXAMPLES = {"odometry": 3000, "control": 2000, "stamp": 1000, "node_direct": 3700, "node_dds": 300}
FAST = dict(deadline=None, derandomize=True, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

NAN, INF = math.nan, math.inf
# Hand-derived actuator limits of the default vehicle with the default 10 % margin (see test_bad_input_rules).
LOWER, UPPER = (-7.0, -42.0, -5.25, -1.68), (77.0, 42.0, 5.25, 1.68)
COS_EDGE = 0.1  # |cos(phi)| below which the attitude is singular
HUGE = 1e150  # beyond this, overflow may make a finite field refused: the oracle then accepts several outcomes
BAND = 1e-9  # outcomes within this of a threshold may go either way
MS = 1_000_000

# --------------------------------------------------------------------------- strategies

special = st.sampled_from([NAN, INF, -INF, 1e308, -1e308, 1e200, 5e-324, 0.0, -0.0])
wild = st.one_of(special, st.floats())  # anything a float field can hold
phis = st.one_of(st.floats(-1.3, 1.3), st.floats(1.45, math.pi / 2), st.floats(-math.pi / 2, -1.45),
                 st.sampled_from([math.pi / 2, -math.pi / 2, math.acos(COS_EDGE)]))
etas = st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-100, 100), phis,
                 st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi))
rates = st.tuples(*[st.floats(-5, 5)] * 6)
quaternion_modes = st.one_of(st.just(("unit",)), st.tuples(st.just("scaled"), st.floats(0.99, 1.01)),
                             st.just(("zero",)), st.tuples(st.just("random"), st.tuples(*[st.floats(-2, 2)] * 4)))
corruptions = st.lists(st.tuples(st.integers(0, 12), wild), max_size=3)  # (field index, value)
covariances = st.one_of(st.just(("zero", 0, 0.0)), st.just(("diag", 0, 0.0)),
                        st.tuples(st.sampled_from(["set", "asym"]), st.integers(0, 35), wild))
frames = st.sampled_from(["world"] * 6 + ["", "map", "odom", "World", "world "])
children = st.sampled_from(["base_link"] * 6 + ["", "base_footprint", "uav1/base_link"])
control_frames = st.sampled_from(["base_link"] * 6 + ["", "world", "uav1/base_link"])
plausible = st.tuples(st.floats(20, 60), st.floats(-3, 3), st.floats(-1, 1), st.floats(-0.3, 0.3))
controls_u = st.one_of(plausible, plausible, plausible, st.tuples(wild, wild, wild, wild),
                       st.tuples(st.floats(-100, 150), st.floats(-60, 60), st.floats(-8, 8), st.floats(-3, 3)))
stamps_raw = st.one_of(st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999)),
                       st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1)))


@st.composite
def odometry_specs(draw):
    """Fields of an Odometry (stamp given separately): a plausible state, then random damage."""
    return dict(eta=draw(etas), eta_dot=draw(rates), q=draw(quaternion_modes), corrupt=draw(corruptions),
                cov=draw(covariances), frame=draw(frames), child=draw(children))


def motion(t: float) -> dict:
    """An intact odometry spec for t (s): a smooth made-up flight."""
    eta = (0.2 * math.sin(t), 0.1 * math.cos(t), 1.0, 0.1 * math.sin(2 * t), -0.05 * math.cos(t), 0.3 * t)
    eta_dot = (0.2 * math.cos(t), -0.1 * math.sin(t), 0.0, 0.2 * math.cos(2 * t), 0.05 * math.sin(t), 0.3)
    return dict(eta=eta, eta_dot=eta_dot, q=("unit",), corrupt=[], cov=("zero", 0, 0.0), frame="world",
                child="base_link")


def damaged(spec: dict, damages) -> dict:
    spec = dict(spec)
    for damage in damages:
        if damage[0] == "field":
            spec["corrupt"] = [damage[1:]]
        elif damage[0] == "q":
            spec["q"] = damage[1]
        elif damage[0] == "roll":
            spec["eta"] = (*spec["eta"][:3], damage[1], *spec["eta"][4:])
        elif damage[0] == "cov":
            spec["cov"] = damage[1]
        else:
            spec["frame"], spec["child"] = damage[1:]
    return spec


def build_odometry(spec, sec: int, nanosec: int) -> Odometry:
    position, q, v_body, omega = pose_twist_from_eta(spec["eta"], spec["eta_dot"])
    mode = spec["q"]
    if mode[0] == "scaled":
        q = q * mode[1]
    elif mode[0] == "zero":
        q = np.zeros(4)
    elif mode[0] == "random":
        q = np.array(mode[1])
    fields = [*position.tolist(), q[1], q[2], q[3], q[0], *v_body.tolist(), *omega.tolist()]  # x y z w order
    for index, value in spec["corrupt"]:
        fields[index] = value
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id, msg.child_frame_id = spec["frame"], spec["child"]
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    (p.x, p.y, p.z, o.x, o.y, o.z, o.w, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z) = (float(v) for v in fields)
    kind, index, value = spec["cov"]
    if kind != "zero":
        for cov in (msg.pose.covariance, msg.twist.covariance):
            cov[::7] = 1e-4
    if kind == "set":
        msg.pose.covariance[index] = value
    elif kind == "asym":
        msg.twist.covariance[index] += 1.0 if math.isfinite(value) else value
    return msg


def build_control(u, frame: str, sec: int, nanosec: int, fx: float = 0.0) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame
    msg.wrench.force.x = fx  # not a model input: ignored, whatever it holds
    msg.wrench.force.z, msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in u)
    return msg


# --------------------------------------------------------------------------- the oracle (independent of the code)

def odometry_fields(msg: Odometry) -> list[float]:
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return [p.x, p.y, p.z, o.x, o.y, o.z, o.w, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]


def odometry_outcomes(msg: Odometry) -> set[str]:
    """The possible outcomes of converting msg's pose/twist: refusal kinds, "singular" or "accepted"."""
    values = odometry_fields(msg)
    if not all(math.isfinite(v) for v in values):
        return {"non_finite"}
    if max(abs(v) for v in values) > HUGE:
        return {"non_finite", "bad_quaternion", "singular", "accepted"}
    o = msg.pose.pose.orientation
    q = np.array([o.w, o.x, o.y, o.z])
    off = abs(float(np.linalg.norm(q)) - 1.0)
    if off > 1e-3 + BAND:
        return {"bad_quaternion"}
    out = {"bad_quaternion"} if off > 1e-3 - BAND else set()
    w, x, y, z = q / np.linalg.norm(q)
    r21 = min(1.0, abs(2 * (y * z + w * x)))
    cos_phi = math.sqrt(1.0 - r21 * r21)  # R[2, 1] = sin(phi), so cos(phi) = sqrt(1 - R[2, 1]^2)
    if cos_phi < COS_EDGE + BAND:
        out.add("singular")
    if cos_phi > COS_EDGE - BAND:
        out.add("accepted")
    return out


# Plausibility (screening.StateBounds defaults, from its docstring) and the jump rule (JumpGate: 10 confirmations).
MAX_POSITION, MAX_SPEED, MAX_EULER_RATE, MAX_ACCELERATION = 1e4, 100.0, 350.0, 200.0
POSITION_TOLERANCE, SPEED_TOLERANCE, CONFIRMATIONS, LONE_CONFIRMATIONS = 1.0, 5.0, 10, 2


def world_motion(msg: Odometry) -> tuple[list, list, list]:
    """(position, world velocity, ZXY Euler rates) of a converted odometry, computed here by hand: R from the
    normalized quaternion, v = R v_body, Euler rates from omega_body = Theta(phi, theta) [phi', theta', psi']."""
    f = odometry_fields(msg)
    x, y, z, w = np.array(f[3:7]) / np.linalg.norm(f[3:7])
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    phi, theta = math.asin(max(-1.0, min(1.0, r[2, 1]))), math.atan2(-r[2, 0], r[2, 2])
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    theta_matrix = np.array([[ct, 0.0, -cf * st], [0.0, 1.0, sf], [st, 0.0, cf * ct]])
    with np.errstate(all="ignore"):
        v = (r @ np.array(f[7:10])).tolist()
        rates = np.linalg.solve(theta_matrix, np.array(f[10:13])).tolist()
    return f[:3], v, rates


class OracleGate:
    """The motion plausibility rule, written out from StateBounds' and JumpGate's docstrings."""

    def __init__(self) -> None:
        self.last, self.track, self.lone = None, [], True

    @staticmethod
    def continues(a, b) -> bool:
        dt = b[0] - a[0]
        return dt > 0 and all(abs(x - y) <= MAX_SPEED * dt + POSITION_TOLERANCE for x, y in zip(a[1], b[1])) and \
            all(abs(x - y) <= MAX_ACCELERATION * dt + SPEED_TOLERANCE for x, y in zip(a[2], b[2]))

    def outcomes(self, t: float, msg: Odometry) -> tuple[set[str], tuple]:
        """Possible outcomes of an odometry that converts ("accepted", "implausible", "jump", "relocated") and
        the sample; the caller then tells the gate what happened (:meth:`took`)."""
        p, v, rates = world_motion(msg)
        margin = [max(abs(a) for a in p) - MAX_POSITION, max(abs(a) for a in v) - MAX_SPEED,
                  max(abs(a) for a in rates) - MAX_EULER_RATE]
        sample = (t, p, v)
        if any(m > 1e-6 * (1 + abs(m)) for m in margin):
            return {"implausible"}, sample
        out = {"implausible"} if any(m > -1e-6 * (1 + abs(m)) for m in margin) else set()  # within rounding
        if self.last is None or self.continues(self.last, sample):
            return out | {"accepted"}, sample
        track = self.track if self.track and self.continues(self.track[-1], sample) else []
        needed = LONE_CONFIRMATIONS if self.lone else CONFIRMATIONS
        return out | {"jump" if len(track) + 1 < needed else "relocated"}, sample

    def took(self, sample: tuple, outcome: str) -> None:
        if outcome in ("accepted", "relocated"):
            self.lone = self.last is None and outcome == "accepted"
            self.last, self.track = sample, []
        elif outcome == "jump":
            if not (self.track and self.continues(self.track[-1], sample)):
                self.track = []
            self.track.append(sample)


def covariance_is_garbage(msg: Odometry) -> bool:
    for cov in (msg.pose.covariance, msg.twist.covariance):
        c = np.array(cov).reshape(6, 6)
        if not np.isfinite(c).all() or (np.diagonal(c) < 0).any():
            return True
        if np.abs(c - c.T).max() > 1e-6 * max(1.0, np.abs(c).max()):
            return True
    return False


def control_outcomes(msg: WrenchStamped) -> set[str]:
    """The possible outcomes of screening a control's u = [force.z, torque]: refusal kinds or "accepted"."""
    f, t = msg.wrench.force, msg.wrench.torque
    u = [f.z, t.x, t.y, t.z]
    if not all(math.isfinite(v) for v in u):
        return {"non_finite"}
    if sum(abs(v) for v in u) > 1e300:
        return {"non_finite", "out_of_range"}  # a sum overflow is refused as non-finite
    if any(v < lo - BAND or v > hi + BAND for v, lo, hi in zip(u, LOWER, UPPER)):
        return {"out_of_range"}
    if any(abs(v - b) <= BAND for v, bounds in zip(u, zip(LOWER, UPPER)) for b in bounds):
        return {"out_of_range", "accepted"}
    return {"accepted"}


def stamp_ok(stamp: Time) -> bool:
    return stamp.sec >= 0 and stamp.nanosec < 1_000_000_000


# --------------------------------------------------------------------------- 1. conversions

def run_counted(name: str, inner) -> None:
    CASES[name] = 0
    inner()
    assert CASES[name] == EXAMPLES[name], CASES
    print(f"{name}: {CASES[name]} generated cases")


def test_any_odometry_converts_to_finite_numbers_or_is_refused_with_the_predicted_kind():
    @settings(max_examples=EXAMPLES["odometry"], **FAST)
    @given(odometry_specs(), st.floats(-1e3, 1e3))
    def inner(spec, t):
        CASES["odometry"] += 1
        msg = build_odometry(spec, 12, 340_000_000)
        outcomes = odometry_outcomes(msg)
        try:
            t, eta, eta_dot = cv.odometry_to_state(msg)
        except SingularAttitudeError:
            assert "singular" in outcomes
        except RejectedInput as err:
            assert err.kind in outcomes, (err, outcomes)
        else:
            assert "accepted" in outcomes
            assert t == 12.34 and np.all(np.isfinite(eta)) and np.all(np.isfinite(eta_dot))
            assert abs(math.cos(eta[3])) >= COS_EDGE
        problem = cv.odometry_covariance_problem(msg)
        assert (problem is not None) == covariance_is_garbage(msg), problem

    run_counted("odometry", inner)


def test_any_control_is_used_within_the_actuator_limits_or_refused_with_the_predicted_kind():
    limits = InputLimits()

    @settings(max_examples=EXAMPLES["control"], **FAST)
    @given(controls_u, wild)
    def inner(u, fx):
        CASES["control"] += 1
        msg = build_control(u, "base_link", 1, 0, fx)
        outcomes = control_outcomes(msg)
        try:
            used = limits.check(cv.control_to_input(msg))
        except RejectedInput as err:
            assert err.kind in outcomes, (err, outcomes)
        else:
            assert "accepted" in outcomes
            assert used.tolist() == [float(v) for v in u]  # force.x (any value) is not read
            assert all(lo <= v <= hi for v, lo, hi in zip(used.tolist(), LOWER, UPPER))

    run_counted("control", inner)


def test_any_stamp_gives_its_exact_nanoseconds_or_is_refused():
    @settings(max_examples=EXAMPLES["stamp"], **FAST)
    @given(stamps_raw)
    def inner(raw):
        CASES["stamp"] += 1
        stamp = Time(sec=raw[0], nanosec=raw[1])
        try:
            ns = cv.checked_stamp_ns(stamp)
        except RejectedInput as err:
            assert err.kind == "bad_stamp" and not stamp_ok(stamp)
        else:
            assert stamp_ok(stamp) and ns == raw[0] * 1_000_000_000 + raw[1] and ns >= 0

    run_counted("stamp", inner)


# --------------------------------------------------------------------------- 2. the live node

ARRIVAL_ODOM = ("odometry_bad_stamp", "odometry_wrong_frame", "odometry_far_stamp", "duplicates_ignored",
                "odometry_non_finite", "odometry_bad_quaternion", "odometry_implausible", "odometry_jump",
                "withheld_singular_attitude")
FAR_MARGIN = 4_000_000_000  # ns
ARRIVAL_CONTROL = ("control_bad_stamp", "control_wrong_frame", "control_far_stamp", "stale_controls_dropped",
                   "control_non_finite", "control_out_of_range")
TERMINAL_ODOM = ("samples", "duplicates_ignored", "odometry_bad_stamp", "odometry_far_stamp", "odometry_wrong_frame",
                 "odometry_non_finite", "odometry_bad_quaternion", "odometry_implausible", "odometry_jump",
                 "odometry_missing_field", "estimate_non_finite", "estimate_out_of_range", "estimate_refused",
                 "withheld_no_control", "withheld_stale_control", "withheld_rejected_control",
                 "withheld_singular_attitude", "too_close")
# Stamp moves relative to the newest stamp sent (ns): on time, duplicate, burst, late, gap, backwards, zero, garbage.
STAMP_MOVES = st.one_of(st.just(10 * MS), st.just(10 * MS), st.just(10 * MS), st.just(0), st.just(MS // 2),
                        st.integers(11 * MS, 100 * MS), st.integers(101 * MS, 3000 * MS), st.integers(-2000 * MS, -1),
                        st.just("zero"), st.just("garbage"))
# Odometry in streams: the smooth flight of motion() at the message's stamp, mostly intact, else damaged.
DAMAGE = st.one_of(st.tuples(st.just("field"), st.integers(0, 12), wild), st.tuples(st.just("q"), quaternion_modes),
                   st.tuples(st.just("roll"), phis), st.tuples(st.just("cov"), covariances),
                   st.tuples(st.just("frames"), frames, children))
damages = st.one_of(st.just(()), st.just(()), st.just(()), st.lists(DAMAGE, min_size=1, max_size=2))
events = st.lists(st.one_of(
    st.tuples(st.just("odom"), STAMP_MOVES, damages),
    st.tuples(st.just("control"), st.sampled_from(["answer", "answer", "previous", "ahead", "garbage"]), controls_u,
              control_frames, wild)), min_size=1, max_size=16)


class StreamRig:
    """A node under test, its feed (direct calls, or real publishers) and the oracle's view of its stream."""

    def __init__(self, context, executor, via_dds: bool) -> None:
        self.executor, self.via_dds = executor, via_dds
        # A namespace of its own: no other publisher of odom / control on the domain can reach the node under test
        # (the oracle must see every message the node sees).
        namespace = f"/bad_input_{os.getpid()}_{'dds' if via_dds else 'direct'}"
        self.node = EstimatorNode(context=context, namespace=namespace, parameter_overrides=[
            Parameter("control_timeout", value=5.0), Parameter("queue_depth", value=1000)])
        self.peer = Node("bad_input_stream_peer", context=context, namespace=namespace)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.received: list[WrenchStamped] = []
        self.peer.create_subscription(WrenchStamped, self.node.wrench_topic, self.received.append, qos)
        self.odom_pub = self.peer.create_publisher(Odometry, "odom", qos)
        self.control_pub = self.peer.create_publisher(WrenchStamped, "control", qos)
        for node in (self.node, self.peer):
            executor.add_node(node)
        assert spin_until(executor, lambda: self.node._publisher.get_subscription_count() >= 1 and (
            not via_dds or (self.odom_pub.get_subscription_count() >= 1
                            and self.control_pub.get_subscription_count() >= 1)), 5.0)
        self.clock = 0  # newest stamp sent (ns)
        self.newest: int | None = None  # oracle: newest odometry stamp accepted into the stream
        self.await_loop = False  # oracle: controls ahead of the newest odometry are dropped after a reset
        self.accepted: set[int] = set()  # stamps of odometry that may be estimated
        self.gate = OracleGate()  # oracle: the motion plausibility rule
        self.messages = self.odometry_sent = 0
        self.checked = 0  # published messages checked so far

    def deliver(self, msg, key: str) -> None:
        self.messages += 1
        if not self.via_dds:
            (self.node._on_odometry if isinstance(msg, Odometry) else self.node._on_control)(msg)
            return
        before = self.node.stats()[key]
        (self.odom_pub if isinstance(msg, Odometry) else self.control_pub).publish(msg)
        assert spin_until(self.executor, lambda: self.node.stats()[key] > before, 5.0)

    def stamp_for(self, move) -> tuple[int, int]:
        if move == "garbage":
            return -5, 7
        if move == "zero":
            self.clock = 0
        else:
            self.clock = max(0, self.clock + move)
        if self.newest is not None:
            # Refused odometry moves the sender's clock but not the stream: keep within FAR_MARGIN of the stream's
            # newest stamp, below the node's max_stamp_jump (far stamps and their confirmation: test_hardening).
            self.clock = min(self.clock, self.newest + FAR_MARGIN)
        return divmod(self.clock, 1_000_000_000)

    def odometry(self, move, damages) -> None:
        sec, nanosec = self.stamp_for(move)
        msg = build_odometry(damaged(motion(sec + nanosec / 1e9), damages), sec, nanosec)
        self.odometry_sent += 1
        before = self.node.stats()
        # Oracle: malformed stamp, then foreign frames, then the stamp bookkeeping, then the content.
        reset = zero = garbage_cov = False
        if not stamp_ok(msg.header.stamp):
            outcomes = {"odometry_bad_stamp"}
        elif (msg.header.frame_id, msg.child_frame_id) != ("world", "base_link"):
            outcomes = {"odometry_wrong_frame"}
        else:
            key = cv.stamp_to_ns(msg.header.stamp)
            if self.newest is not None and key == self.newest:
                outcomes = {"duplicates_ignored"}
            else:
                if self.newest is not None and key < self.newest:
                    reset, zero, self.await_loop = True, key == 0, True
                self.newest = key
                if reset:
                    self.gate = OracleGate()
                names = {"non_finite": "odometry_non_finite", "bad_quaternion": "odometry_bad_quaternion",
                         "singular": "withheld_singular_attitude", "accepted": "accepted"}
                outcomes = {names[o] for o in odometry_outcomes(msg)}
                if "accepted" in outcomes:
                    motion_outcomes, sample = self.gate.outcomes(key / 1e9, msg)
                    outcomes = (outcomes - {"accepted"}) | {f"odometry_{o}" if o in ("implausible", "jump") else o
                                                             for o in motion_outcomes}
                garbage_cov = covariance_is_garbage(msg)
        self.deliver(msg, "odometry_received")
        after = self.node.stats()
        moved = [k for k in ARRIVAL_ODOM if after[k] != before[k]]
        assert all(after[k] == before[k] + 1 for k in moved) and len(moved) <= 1, moved
        relocated = after["relocations"] - before["relocations"]
        outcome = moved[0] if moved else "relocated" if relocated else "accepted"
        assert outcome in outcomes, (outcome, outcomes, msg)
        if outcome in ("accepted", "relocated", "odometry_jump"):
            self.gate.took(sample, outcome.removeprefix("odometry_"))
            if outcome != "odometry_jump":
                self.accepted.add(key)
        assert after["resets"] - before["resets"] == reset and after["zero_stamps"] - before["zero_stamps"] == zero
        expect_cov = garbage_cov and outcome in ("accepted", "relocated")
        assert after["covariance_garbage"] - before["covariance_garbage"] == expect_cov

    def control(self, which, u, frame, fx) -> None:
        if which == "garbage":
            sec, nanosec = 3, 1_000_000_000
        else:
            ns = {"answer": self.clock, "previous": self.clock - 10 * MS, "ahead": self.clock + 10 * MS}[which]
            sec, nanosec = divmod(max(0, ns), 1_000_000_000)
        msg = build_control(u, frame, sec, nanosec, fx)
        before = self.node.stats()
        key = cv.stamp_to_ns(msg.header.stamp)
        outcomes = set()
        if not stamp_ok(msg.header.stamp):
            outcomes = {"control_bad_stamp"}
        elif frame != "base_link":  # "" too: a frame is expected (base_link by default)
            outcomes = {"control_wrong_frame"}
        else:
            if self.await_loop and self.newest is not None and key > self.newest:
                outcomes = {"stale_controls_dropped"}
            else:
                self.await_loop = False
                outcomes = {{"non_finite": "control_non_finite", "out_of_range": "control_out_of_range",
                             "accepted": "accepted"}[o] for o in control_outcomes(msg)}
        self.deliver(msg, "controls_received")
        after = self.node.stats()
        moved = [k for k in ARRIVAL_CONTROL if after[k] != before[k]]
        assert all(after[k] == before[k] + 1 for k in moved) and len(moved) <= 1, moved
        assert (moved[0] if moved else "accepted") in outcomes, (moved, outcomes, msg)

    def finish_stream(self) -> None:
        """Release what still waits for a control, then check the books and everything published."""
        self.node._release(math.inf)
        stats = self.node.stats()
        assert stats["pending"] == 0
        expected = stats["samples"] + stats["resent"]
        assert spin_until(self.executor, lambda: len(self.received) >= expected, 5.0), (len(self.received), expected)
        assert len(self.received) == expected  # nothing published is lost, nothing extra
        assert stats["odometry_received"] == self.odometry_sent == sum(stats[k] for k in TERMINAL_ODOM)
        new, self.checked = self.received[self.checked:], len(self.received)
        values = [[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.y,
                   m.wrench.torque.z] for m in new]
        assert all(math.isfinite(v) for row in values for v in row), "a non-finite estimate was published"
        assert {m.header.frame_id for m in new} <= {"world"}
        assert {cv.stamp_to_ns(m.header.stamp) for m in new} <= self.accepted

    def run(self, stream) -> None:
        for event in stream:
            if event[0] == "odom":
                self.odometry(*event[1:])
            else:
                self.control(*event[1:])
        self.finish_stream()


@pytest.mark.parametrize("via_dds", [False, True], ids=["direct_callbacks", "dds"])
def test_live_node_survives_random_streams(via_dds):
    name = "node_dds" if via_dds else "node_direct"
    with ros_context() as (context, executor):
        rig = StreamRig(context, executor, via_dds)

        @settings(max_examples=EXAMPLES[name], **FAST)
        @given(events)
        def inner(stream):
            CASES[name] += 1
            rig.run(stream)

        run_counted(name, inner)
        stats = rig.node.stats()
    # The streams really exercised the bad cases (and the estimator, which published); the smaller DDS share
    # at least the estimator and some refusals.
    exercised = ("samples", "duplicates_ignored", "resets", "zero_stamps", "too_close", "gap_reinits",
                 "odometry_bad_stamp", "odometry_wrong_frame", "odometry_non_finite", "odometry_bad_quaternion",
                 "withheld_singular_attitude", "withheld_stale_control", "withheld_rejected_control",
                 "control_bad_stamp", "control_wrong_frame", "control_non_finite", "control_out_of_range",
                 "covariance_garbage")
    for key in ("samples", "rejected_inputs") if via_dds else exercised:
        assert stats[key] > 0, (key, stats)
    print(f"{name}: {rig.messages} messages; {stats['samples']} estimates published; "
          f"{stats['rejected_inputs']} rejected")
