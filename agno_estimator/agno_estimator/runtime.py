"""The one main() runner of every agno node process, and the one error boundary of every node's callbacks.

rclpy.init, build the node, spin until Ctrl-C / SIGTERM / external shutdown (or until ``done()``), clean up.
Exit status 0 (also when a signal arrives during start-up: the node is built, then stops at once), 2 if the node
refused its start-up parameters (the ParameterTable's reason is printed) or rcl refused the command line, e.g. an
unreadable or malformed ``--params-file`` (rcl's reason, which names the file and line, is printed without a
traceback). Start-up is building the node; once it spins, nothing stops it but a signal or ``done()``: an exception
while spinning (every node callback is already guarded by :class:`GuardedNode`, so only the executor's own) is
logged, throttled, and the spin goes on.

Executor: rclpy's SingleThreadedExecutor by default; ``AGNO_EXECUTOR=events`` (agno-launch's default) selects
rclpy's experimental EventsExecutor, whose C++ event queue is about twice as fast here (the lockstep loop is a chain
of four nodes, so this sets the run's speed). It once crashed (SIGSEGV) while shutting down in our tests, before the
nodes lost their default event handlers; since, 70 of 70 agno-launch start/stop cycles (processes and --compose)
ended clean.
"""

from __future__ import annotations

import functools
import os
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable

import rclpy
from agno_msgs_free_pkg.screening import PeriodPercentiles
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
                       durability=DurabilityPolicy.VOLATILE)
"""Every node's state topics (odom, control, wrench estimates and truth, reference, commands): reliable, because
the lockstep loop must reproduce the offline run sample for sample and a dropped sample would change (or stall) it;
keep-last 10 by default (each node's ``queue_depth`` parameter: :func:`with_depth`), enough for short bursts while
bounding memory and latency; volatile, since an old state sample is useless to a late joiner (it would look like
time going backwards). Subscriptions follow the node's ``qos`` parameter
(:meth:`GuardedNode.create_state_subscription`): a reliable subscription does not match a best-effort publisher
(MAVROS, PX4's uXRCE-DDS bridge and ArduPilot publish sensor data best effort)."""

QOS_MODES = ("auto", "reliable", "best_effort")
QOS_POLL_PERIOD = 0.5  # s (wall): how often "auto" subscriptions look at their publishers


def offered_reliable(offered) -> bool:
    """The one QoS rule (the nodes' ``qos: auto`` and the recorder): reliable only if every publisher offers
    reliable (no publisher yet: reliable), since a reliable subscription never matches a best-effort publisher while
    a best-effort one matches both."""
    return all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)


def with_depth(qos: QoSProfile, depth: int) -> QoSProfile:
    """``qos`` with keep-last ``depth``."""
    return QoSProfile(reliability=qos.reliability, history=qos.history, depth=depth, durability=qos.durability)


ERROR_LOG_THROTTLE = 1.0  # s (wall) between logged errors of one callback, or warnings of one counter (note)


class ReleaseTimer:
    """See GuardedNode.create_release_timer: ``track(waiting)`` after every pairing change starts or stops it."""

    def __init__(self, timer) -> None:
        self.timer, self.running = timer, False

    def track(self, waiting: bool) -> None:
        if waiting != self.running:
            if waiting:
                self.timer.reset()
            else:
                self.timer.cancel()
            self.running = waiting

    def set_timeout(self, timeout: float) -> None:
        self.timer.timer_period_ns = int(timeout / 2 * 1e9)


class GuardedNode(Node):
    """An rclpy Node whose every subscription, timer and service callback (rclpy's parameter services included:
    they are created through ``create_service``) runs inside one boundary: an exception is caught, counted in
    ``callback_errors`` (per callback in ``callback_error_counts``), logged at most once per second per callback
    (with the traceback the first time), and never reaches the executor, where it would stop the process. A
    service then answers with its response, marked failed where the type allows (SetParameters and
    SetParametersAtomically results: ``successful=False`` with the reason), so a malformed request never stops a
    node or leaves its client waiting. Each node reports ``callback_errors`` on /diagnostics, and the p50 / p99
    of its subscription callbacks' durations over the report period (:meth:`callback_latency`): the node's own
    share of a loop's latency, whatever DDS adds."""

    def _guarded(self, what: str, callback: Callable, failed: Callable | None = None, timed: bool = False) -> Callable:
        durations = self.__dict__.setdefault("_callback_durations", PeriodPercentiles()) if timed else None

        @functools.wraps(callback)  # the executor inspects the signature (message-info callbacks)
        def call(*args):
            start = time.perf_counter()
            try:
                return callback(*args)
            except Exception as err:  # the boundary: anything a callback raises stops here
                self._callback_failed(what, err)
                return failed(err, *args) if failed is not None else None
            finally:
                if durations is not None:
                    durations.add(time.perf_counter() - start)

        return call

    def callback_latency(self) -> dict[str, float]:
        """p50 / p99 (ms) and count of the subscription callbacks' durations since the last call."""
        p50, p99, n = self.__dict__.setdefault("_callback_durations", PeriodPercentiles()).report()
        return {"callback_ms_p50": 1e3 * p50, "callback_ms_p99": 1e3 * p99, "callbacks": n}

    def _callback_failed(self, what: str, err: Exception) -> None:
        counts = self.__dict__.setdefault("callback_error_counts", {})
        counts[what] = counts.get(what, 0) + 1
        logged = self.__dict__.setdefault("_error_logged", {})
        now = time.monotonic()
        if now - logged.get(what, -float("inf")) >= ERROR_LOG_THROTTLE:
            first = what not in logged
            logged[what] = now
            detail = "".join(traceback.format_exception(err)) if first else f"{type(err).__name__}: {err}"
            self.get_logger().error(f"{what} failed ({counts[what]} so far; the node goes on): {detail}")

    def note(self, counter: str, text: str) -> None:
        """Count an event in the node's ``counts`` and warn with its count at most once per ERROR_LOG_THROTTLE s
        (wall) per counter: the nodes' one way of reporting bad input (the counters also go to /diagnostics)."""
        counts = self.counts
        counts[counter] = counts.get(counter, 0) + 1
        logged = self.__dict__.setdefault("_note_logged", {})
        now = time.monotonic()
        if now - logged.get(counter, -float("inf")) >= ERROR_LOG_THROTTLE:
            logged[counter] = now
            self.get_logger().warning(f"{text} [{counter}: {counts[counter]} so far]")

    def peek_parameter(self, name: str, default: str) -> str:
        """A string parameter's start-up value (-p, params files, parameter_overrides), read before the node's table
        declares it (it decides that table's defaults: the estimator, the vehicle); the default when malformed."""
        try:
            value = self.declare_parameter(name, default).value
        except Exception:  # a wrong type on the command line: the table reports it
            value = default
        finally:
            if self.has_parameter(name):
                self.undeclare_parameter(name)
        return value if isinstance(value, str) else default

    @property
    def callback_errors(self) -> int:
        return sum(self.__dict__.get("callback_error_counts", {}).values())

    # rclpy gives every publisher and subscription default event handlers (they only log) unless told otherwise;
    # each is a waitable the executor adds to its wait set on every spin. Measured on the in-process system (all
    # nodes, 3 estimators): 98 waitables -> 28 without them, 5 s of lockstep in 3.05 s instead of 4.1 s wall. State
    # subscriptions keep their own incompatible-QoS handler (create_state_subscription).
    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        kwargs.setdefault("event_callbacks", PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(msg_type, topic, qos_profile, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        kwargs.setdefault("event_callbacks", SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(msg_type, topic, self._guarded(f"subscription {topic}", callback,
                                                                          timed=True), qos_profile, **kwargs)

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        what = f"timer {getattr(callback, '__name__', repr(callback))}"  # a functools.partial has no __name__
        return super().create_timer(timer_period_sec, self._guarded(what, callback),
                                    *args, **kwargs)

    def create_release_timer(self, timeout: float, release: Callable[[], None]) -> ReleaseTimer:
        """A steady-clock timer calling ``release`` every timeout / 2 s while samples wait for their partner (the
        node's pairing), stopped while none waits: no wake-ups on an idle or fully paired stream."""
        return ReleaseTimer(self.create_timer(timeout / 2, release, clock=Clock(clock_type=ClockType.STEADY_TIME),
                                              autostart=False))

    def create_state_subscription(self, msg_type, topic: str, callback: Callable, depth: int, mode: str) -> None:
        """A subscription to a state stream with the QoS ``mode`` (the node's ``qos`` parameter): "reliable",
        "best_effort", or "auto": reliable while every publisher offers reliable (our lockstep loop stays lossless),
        subscribed again best-effort as soon as a best-effort publisher appears (the graph is looked at every
        QOS_POLL_PERIOD s) or DDS reports an incompatible offer. An incompatibility that remains (a "reliable"
        subscription and a best-effort publisher) is logged once per topic with what to set, and counted
        (``qos_mismatches`` in ``qos_counts``); re-subscriptions are counted as ``qos_resubscribed``."""
        if mode not in QOS_MODES:
            raise ValueError(f"qos must be one of {list(QOS_MODES)}, got {mode!r}")
        state = self.__dict__.setdefault("_state_subscriptions", {})
        self.__dict__.setdefault("qos_counts", {"qos_mismatches": 0, "qos_resubscribed": 0})
        state[topic] = {"args": (msg_type, callback, depth), "mode": mode, "reliable": mode != "best_effort",
                        "subscription": None, "warned": False}
        if mode == "auto":
            publishers = self.get_publishers_info_by_topic(topic)
            state[topic]["reliable"] = offered_reliable([p.qos_profile for p in publishers])
            if "_qos_timer" not in self.__dict__:
                self._qos_timer = self.create_timer(QOS_POLL_PERIOD, self._adapt_state_qos,
                                                    clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._subscribe_state(topic)

    def _subscribe_state(self, topic: str) -> None:
        entry = self._state_subscriptions[topic]
        msg_type, callback, depth = entry["args"]
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, durability=DurabilityPolicy.VOLATILE,
                         reliability=ReliabilityPolicy.RELIABLE if entry["reliable"] else ReliabilityPolicy.BEST_EFFORT)
        on_incompatible = self._guarded(f"QoS event {topic}", lambda info, t=topic: self._on_incompatible_qos(t, info))
        events = SubscriptionEventCallbacks(incompatible_qos=on_incompatible, use_default_callbacks=False)
        if entry["subscription"] is not None:
            self.destroy_subscription(entry["subscription"])
        entry["subscription"] = self.create_subscription(msg_type, topic, callback, qos, event_callbacks=events)

    def _adapt_state_qos(self) -> None:
        for topic, entry in self._state_subscriptions.items():
            if entry["mode"] == "auto" and entry["reliable"] and not offered_reliable(
                    [p.qos_profile for p in self.get_publishers_info_by_topic(entry["subscription"].topic_name)]):
                self._best_effort(topic, "a publisher offers best effort")

    def _best_effort(self, topic: str, why: str) -> None:
        self._state_subscriptions[topic]["reliable"] = False
        self._subscribe_state(topic)
        self.qos_counts["qos_resubscribed"] += 1
        self.get_logger().info(f"{topic}: {why}: subscribed again best-effort (qos: auto)")

    def _on_incompatible_qos(self, topic: str, info) -> None:
        entry = self._state_subscriptions[topic]
        if entry["mode"] == "auto" and entry["reliable"]:
            self._best_effort(topic, f"a publisher's QoS is incompatible ({info.last_policy_kind})")
            return
        self.qos_counts["qos_mismatches"] += 1
        if not entry["warned"]:
            entry["warned"] = True
            self.get_logger().warning(
                f"{entry['subscription'].topic_name}: a publisher's QoS is incompatible with this node's "
                f"{'reliable' if entry['reliable'] else 'best-effort'} subscription ({info.last_policy_kind}): its "
                "messages never arrive. Set the node's parameter qos:=auto (or best_effort) to match best-effort "
                f"publishers [qos_mismatches: {self.qos_counts['qos_mismatches']}]")

    def create_service(self, srv_type, srv_name, callback, **kwargs):
        return super().create_service(srv_type, srv_name,
                                      self._guarded(f"service {srv_name}", callback, _failed_response), **kwargs)


def _failed_response(err: Exception, request, response):
    """The response of a service whose callback raised: parameter-service results say so, with the reason."""
    from rcl_interfaces.msg import SetParametersResult

    reason = f"request refused: {type(err).__name__}: {err}"
    if hasattr(response, "results") and hasattr(request, "parameters"):  # SetParameters: one result each
        done = len(response.results)
        response.results = list(response.results)[:done] + [SetParametersResult(successful=False, reason=reason)
                                                              for _ in request.parameters[done:]]
    elif isinstance(getattr(response, "result", None), SetParametersResult):  # SetParametersAtomically
        response.result = SetParametersResult(successful=False, reason=reason)
    return response


def make_executor(context=None) -> Executor:
    choice = os.environ.get("AGNO_EXECUTOR", "single")
    if choice == "single":
        return SingleThreadedExecutor(context=context)
    if choice != "events":
        raise ValueError(f"AGNO_EXECUTOR must be 'events' or 'single', got {choice!r}")
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def run(make_node: Callable[[], Node], args: list[str] | None = None, name: str = "node",
        done: Callable[[Node], bool] | None = None, finish: Callable[[Node, Executor], None] | None = None) -> int:
    """Run one node until SIGINT/SIGTERM, an external shutdown or ``done(node)`` (checked every 0.1 s), then
    ``finish(node, executor)`` (while the context is still up, e.g. to close a bag or flush), then tear down."""
    # Our own handlers, not rclpy's: rclpy's run in a C++ thread that triggers guard conditions and shuts the
    # context down while this thread tears the executor down, a race that crashed (SIGSEGV) 2 of 60 admittance
    # SIGINT stops here. A Python handler runs in this thread between spins, so the teardown never races it.
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            rclpy.init(args=args, signal_handler_options=rclpy.SignalHandlerOptions.NO)
        except _rclpy.RCLError as err:
            # Drop rcl's C source locations (", at /project/src/parse.c:782"): file and line of the YAML remain.
            print(f"{name}: cannot start: {re.sub(r', at [^,]+:[0-9]+', '', str(err)).strip()}", file=sys.stderr)
            return 2
        executor = node = None
        try:
            executor = make_executor()
            try:
                node = make_node()
            except ValueError as err:
                print(f"{name}: {err}{_params_files(args)}", file=sys.stderr)
                return 2
            executor.add_node(node)
            last_logged = -float("inf")
            # spin_once in a loop, not spin(): the EventsExecutor's spin() does not return when the context shuts
            # down.
            while not stop.is_set() and rclpy.ok() and not (done is not None and done(node)):
                try:
                    executor.spin_once(timeout_sec=0.1)
                except ExternalShutdownException:
                    break
                except Exception as err:  # running: log and go on (the callbacks are guarded already)
                    if rclpy.ok() and time.monotonic() - last_logged >= ERROR_LOG_THROTTLE:
                        last_logged = time.monotonic()
                        detail = "".join(traceback.format_exception(err))
                        print(f"{name}: error while spinning (the node goes on): {detail}", file=sys.stderr)
            if rclpy.ok() and finish is not None:
                finish(node, executor)
        finally:
            teardown(executor, node)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def teardown(executor: Executor | None, node: Node | None) -> None:
    """Shut the executor down, destroy the node, shut rclpy's default context down (each may be None)."""
    if executor is not None:
        executor.shutdown()
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()


def _params_files(args: list[str] | None) -> str:
    """' (params files: a.yaml, b.yaml)' for the --params-file arguments of the command line, else ''."""
    argv = sys.argv if args is None else args
    files = [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == "--params-file"]
    return f" (params files: {', '.join(files)})" if files else ""
