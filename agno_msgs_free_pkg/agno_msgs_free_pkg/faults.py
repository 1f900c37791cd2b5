"""Unreliable links between the loop and its estimators (ROS-free): message loss, delay jitter, duplicates.

Over ROS an estimator node gets odometry and control on two topics. This module models what reaches it and
what the node then computes, so that :func:`agno_msgs_free_pkg.simulation.run_closed_loop` can measure the
cost of a bad link (test/bench/bench_drop_rate.py), and the ``chaos_relay`` node injects the same faults
between real nodes.

* :class:`LinkFaults`: the faults of one topic. Each message is lost with probability ``drop``; a delivered
  one arrives after an extra latency uniform in [0, ``delay``] s but never before the message sent ahead of
  it (FIFO: a reliable DDS topic delivers one writer's samples in order, so jitter delays, it does not
  reorder), and arrives a second time right after with probability ``duplicate``.
* :class:`FaultyLink`: a queue that applies LinkFaults with an injected Generator. It draws three uniforms
  per message whatever the settings, so for one seed the messages lost at drop rate p are a subset of those
  lost at any higher rate (a drop-rate curve compares nested loss patterns, not unrelated ones).
* :class:`NodeModel`: what agno_estimator.estimator_node does with the messages that reach it.
* :class:`EstimatorLinks`: the odometry and control links of the closed loop's estimators, all of which
  receive the same deliveries (their RMSEs compare on the same losses).
* :class:`OdometryLatency` / :class:`DelayLine`: the odometry pipeline's own delay (a motion-capture or VIO
  pipeline: fixed latency plus per-sample jitter, in order), which every consumer of the odometry sees: the
  estimators and the controller of the closed loop alike.

Times are integer nanoseconds (stamps compare exactly, like the node's); the loop is modelled as running in
real time (sim time = wall time), so ``control_timeout`` is in sim seconds.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from .bounds import Bound, check_fields
from .estimators.base import WrenchEstimator
from .pairing import StampPairing
from .screening import SampleTiming

NS_PER_S = 1_000_000_000
NODE_MAX_PENDING = 10  # the estimator node's max(8, queue_depth) with its default queue_depth 10


@dataclass(frozen=True)
class LinkFaults:
    """drop: probability a message is lost, in [0, 1]; delay: maximum extra latency (s), >= 0 (uniform in
    [0, delay], FIFO); duplicate: probability a delivered message arrives twice, in [0, 1]."""

    drop: float = 0.0
    delay: float = 0.0
    duplicate: float = 0.0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"LinkFaults: {name} must be a probability in [0, 1], got {value!r}")
        if isinstance(self.delay, bool) or not (isinstance(self.delay, int | float) and math.isfinite(self.delay)
                                                and self.delay >= 0):
            raise ValueError(f"LinkFaults: delay must be finite and >= 0 s, got {self.delay!r}")


@dataclass(frozen=True)
class FaultConfig:
    """Faults of the estimators' odometry and control links, and the estimator nodes' control_timeout (s,
    > 0): how long an odometry sample waits for its control before the latest control stamped before it is used."""

    odometry: LinkFaults = LinkFaults()
    control: LinkFaults = LinkFaults()
    control_timeout: float = 0.05

    def __post_init__(self) -> None:
        for name in ("odometry", "control"):
            if not isinstance(getattr(self, name), LinkFaults):
                raise TypeError(f"FaultConfig: {name} must be a LinkFaults, got {getattr(self, name)!r}")
        if not (math.isfinite(self.control_timeout) and self.control_timeout > 0):
            raise ValueError(f"FaultConfig: control_timeout must be finite and > 0 s, got {self.control_timeout}")


class FaultyLink:
    """One topic through :class:`LinkFaults`: ``send(now_ns, msg)``, then ``pop_due(now_ns)`` returns what
    has arrived by now, in order. ``faults`` may be replaced at any time (applies to later messages)."""

    def __init__(self, faults: LinkFaults, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"FaultyLink: rng must be a numpy.random.Generator, got {rng!r}")
        self.faults, self.rng = faults, rng
        self._queue: deque[tuple[int, Any]] = deque()  # (arrival ns, message), arrivals non-decreasing
        self._last_arrival: int | None = None
        self.counts = dict.fromkeys(("sent", "dropped", "duplicated"), 0)

    def send(self, now_ns: int, msg: Any) -> None:
        lost, late, twice = self.rng.random(3).tolist()
        self.counts["sent"] += 1
        if lost < self.faults.drop:
            self.counts["dropped"] += 1
            return
        arrival = now_ns + round(late * self.faults.delay * NS_PER_S)
        if self._last_arrival is not None:
            arrival = max(arrival, self._last_arrival)  # FIFO
        self._last_arrival = arrival
        copies = 2 if twice < self.faults.duplicate else 1
        self.counts["duplicated"] += copies - 1
        self._queue.extend([(arrival, msg)] * copies)

    def next_arrival(self) -> int | None:
        """Arrival time (ns) of the next message in the queue, None if empty."""
        return self._queue[0][0] if self._queue else None

    def pop_due(self, now_ns: int) -> list[Any]:
        out = []
        while self._queue and self._queue[0][0] <= now_ns:
            out.append(self._queue.popleft()[1])
        return out

    @property
    def pending(self) -> int:
        return len(self._queue)


class NodeModel:
    """An estimator node (agno_estimator.estimator_node) on the messages that reach it.

    Odometry at t is paired with the control stamped at the previous odometry *received* (StampPairing
    "previous"): a lost odometry sample gives no update, and the next update integrates over the measured
    stamp difference with that control. A sample whose control has not arrived waits ``control_timeout_ns``,
    then runs with the latest control stamped before it (stale). The node's screening rules apply through the same
    core :class:`~agno_msgs_free_pkg.screening.SampleTiming` (the node's defaults): an update is withheld when
    the control it would use is older than max_control_age or there is none, and a stamp step above max_gap
    since the last update re-initializes the estimator (that sample only initializes it, with the hover
    input). A repeated stamp (duplicate) is not estimated again. ``estimate`` is the last estimate published,
    [f world, M body] (zeros before the first): what a subscriber holds. The node's release timer ticks every
    timeout / 2; here a sample is released exactly when its wait expires.
    """

    def __init__(self, estimator: WrenchEstimator, hover: np.ndarray, control_timeout_ns: int,
                 timing: SampleTiming) -> None:
        self.estimator, self.hover, self.timing = estimator, np.asarray(hover, dtype=float), timing
        self.pairing = StampPairing("previous", timeout=control_timeout_ns, max_pending=NODE_MAX_PENDING)
        self.estimate = np.zeros(6)
        self.counts = dict.fromkeys(("samples", "withheld", "reinits"), 0)
        self.seconds = 0.0  # spent in estimator.update (s, wall)
        self.longest_gap_ns = 0  # longest time between two published estimates
        self._newest: int | None = None
        self._last_update: int | None = None  # stamp (ns) of the estimator's last update; None: fresh
        self._published: int | None = None

    def on_odometry(self, now_ns: int, stamp_ns: int, sample: tuple[float, np.ndarray, np.ndarray]) -> None:
        if stamp_ns == self._newest:
            return
        self._newest = stamp_ns
        self.pairing.add_primary(stamp_ns, sample, now_ns)
        self.release(now_ns)

    def on_control(self, now_ns: int, stamp_ns: int, u: np.ndarray) -> None:
        self.pairing.add_secondary(stamp_ns, (stamp_ns, u))
        self.release(now_ns)

    def release(self, now_ns: int) -> None:
        for pair in self.pairing.ready(now_ns):
            t, eta, eta_dot = pair.primary
            last = self._last_update
            step = self.timing.classify(None if last is None else (pair.stamp - last) / NS_PER_S)
            if step == "gap":
                self.estimator.reset()
                self.counts["reinits"] += 1
            u = self.hover
            if step == "update":
                if pair.secondary is None or not self.timing.control_usable((pair.stamp - pair.secondary[0])
                                                                            / NS_PER_S):
                    self.counts["withheld"] += 1
                    continue
                u = pair.secondary[1]
            start = time.perf_counter()
            self.estimate = self.estimator.update(t, eta, eta_dot, u)
            self.seconds += time.perf_counter() - start
            self.counts["samples"] += 1
            self._last_update = pair.stamp
            if self._published is not None:
                self.longest_gap_ns = max(self.longest_gap_ns, now_ns - self._published)
            self._published = now_ns

    def stats(self) -> dict[str, float]:
        """samples estimated (= estimates published), withheld samples, re-initializations after a gap, exact and
        stale pairs, longest_gap (s, arrival time) between published estimates."""
        return {**self.counts, "exact_pairs": self.pairing.exact, "stale_pairs": self.pairing.stale,
                "longest_gap": self.longest_gap_ns / NS_PER_S}


class EstimatorLinks:
    """The closed loop's estimators behind one odometry and one control :class:`FaultyLink`; dt (s) is the
    nominal sample period of the nodes' SampleTiming.

    Per step k: ``send_odometry(t_k, eta, eta_dot)`` (delivers everything that has arrived by t_k, this
    sample too when it has no delay; then ``nodes[name].estimate`` is what each node has published), and
    after the plant step ``send_control(t_k, u)`` with the input applied over (t_k, t_{k+1}] (the control
    message stamped t_k). Events at one instant are handled controls first, then odometry, then expired waits.
    """

    def __init__(self, config: FaultConfig, rng: np.random.Generator, estimators: dict[str, WrenchEstimator],
                 hover: np.ndarray, dt: float) -> None:
        self.odometry = FaultyLink(config.odometry, rng)
        self.control = FaultyLink(config.control, rng)
        self._timeout = round(config.control_timeout * NS_PER_S)
        timing = SampleTiming(dt)
        self.nodes = {name: NodeModel(est, hover, self._timeout, timing) for name, est in estimators.items()}
        self._waits: deque[int] = deque()  # ns at which an odometry sample's wait for its control expires

    def send_odometry(self, t: float, eta: np.ndarray, eta_dot: np.ndarray) -> None:
        now = round(t * NS_PER_S)
        self.odometry.send(now, (now, (t, eta, eta_dot)))
        self._deliver(now)

    def send_control(self, t: float, u: np.ndarray) -> None:
        now = round(t * NS_PER_S)
        self.control.send(now, (now, u))

    def _deliver(self, now: int) -> None:
        while True:
            due = [(at, kind) for kind, at in enumerate((self.control.next_arrival(), self.odometry.next_arrival(),
                                                         self._waits[0] if self._waits else None))
                   if at is not None and at <= now]
            if not due:
                return
            at, kind = min(due)
            if kind == 2:
                self._waits.popleft()
                for node in self.nodes.values():
                    node.release(at)
                continue
            for stamp, payload in (self.control if kind == 0 else self.odometry).pop_due(at):
                for node in self.nodes.values():
                    (node.on_control if kind == 0 else node.on_odometry)(at, stamp, payload)
                if kind == 1:
                    self._waits.append(at + self._timeout)


LATENCY_BOUNDS = {
    "latency": Bound(0.0, 1.0, "s", "odometry latency (0 = none); 1 s = 100 samples at 100 Hz, far beyond any "
                     "pipeline a loop could fly on"),
    "jitter": Bound(0.0, 1.0, "s", "extra per-sample delay, uniform in [0, jitter] (0 = none)"),
}


@dataclass(frozen=True)
class OdometryLatency:
    """The odometry pipeline's delay: the sample measured at t arrives at t + latency + U(0, jitter) s, never before
    the sample measured ahead of it (FIFO, like a reliable topic: jitter delays, it does not reorder)."""

    latency: float = 0.0
    jitter: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self, LATENCY_BOUNDS)


class DelayLine:
    """Samples k = 0 .. steps-1 measured at t_k = k dt through an :class:`OdometryLatency`: ``arrival[k]`` is the
    step at which sample k has arrived (the first t_s >= its arrival time; ``steps`` = never), non-decreasing, and
    ``arrived(k)`` the indices of the samples that arrive at step k, in order. With an rng it draws one uniform per
    sample whatever the jitter (runs with another jitter see the same stream); jitter > 0 needs one. Times are
    integer nanoseconds, so a latency of n dt arrives exactly n steps later. The whole schedule is drawn at once
    (the same stream as one draw per step), so the Python and the compiled closed loop share it."""

    def __init__(self, config: OdometryLatency, rng: np.random.Generator | None, dt: float, steps: int) -> None:
        if config.jitter > 0 and not isinstance(rng, np.random.Generator):
            raise ValueError(f"DelayLine: a jitter of {config.jitter:g} s needs an rng (numpy.random.Generator)")
        self.config = config
        now = np.round(np.arange(steps) * dt * NS_PER_S).astype(np.int64)
        extra = 0 if rng is None else np.round(rng.random(steps) * (config.jitter * NS_PER_S)).astype(np.int64)
        # FIFO: a sample never arrives before the one measured ahead of it.
        due = np.maximum.accumulate(now + round(config.latency * NS_PER_S) + extra)
        self.arrival = np.searchsorted(now, due, side="left")
        # Samples bounds[k] .. bounds[k + 1] - 1 arrive at step k.
        self.bounds = np.searchsorted(self.arrival, np.arange(steps + 1), side="left")
        self._bounds = self.bounds.tolist()

    def arrived(self, k: int) -> range:
        return range(self._bounds[k], self._bounds[k + 1])
