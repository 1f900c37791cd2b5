"""The one main() runner of every agno node process.

rclpy.init, build the node, spin until Ctrl-C / SIGTERM / external shutdown (or until ``done()``), clean up.
Exit status 0 (also when a signal arrives during start-up), 2 if the node refused its start-up parameters
(the ParameterTable's reason is printed) or rcl refused the command line, e.g. an unreadable or malformed
``--params-file`` (rcl's reason, which names the file and line, is printed without a traceback).

Executor: rclpy's SingleThreadedExecutor by default; ``AGNO_EXECUTOR=events`` selects rclpy's experimental
EventsExecutor, whose C++ event queue is about twice as fast here (the lockstep loop is a chain of four
nodes, so this sets the run's speed) but which once crashed (SIGSEGV) while shutting down in our tests.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable

import rclpy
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
time going backwards). A best-effort publisher does not match these subscriptions, by design."""


def with_depth(qos: QoSProfile, depth: int) -> QoSProfile:
    """``qos`` with keep-last ``depth``."""
    return QoSProfile(reliability=qos.reliability, history=qos.history, depth=depth, durability=qos.durability)


def make_executor(context=None) -> Executor:
    choice = os.environ.get("AGNO_EXECUTOR", "single")
    if choice == "single":
        return SingleThreadedExecutor(context=context)
    if choice != "events":
        raise ValueError(f"AGNO_EXECUTOR must be 'events' or 'single', got {choice!r}")
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def run(make_node: Callable[[], Node], args: list[str] | None = None, name: str = "node",
        done: Callable[[Node], bool] | None = None, finish: Callable[[Node], None] | None = None) -> int:
    """Run one node; ``done(node)`` ends the spin early (checked every 0.1 s), then ``finish(node)`` runs."""
    try:
        rclpy.init(args=args)  # installs rclpy's SIGINT/SIGTERM handlers: they shut the context down
    except _rclpy.RCLError as err:
        # Drop rcl's C source locations (", at /project/src/parse.c:782"): file and line of the YAML remain.
        print(f"{name}: cannot start: {re.sub(r', at [^,]+:[0-9]+', '', str(err)).strip()}", file=sys.stderr)
        return 2
    executor = node = None
    status = 0
    try:
        executor = make_executor()
        node = make_node()
        executor.add_node(node)
        # spin_once in a loop, not spin(): the EventsExecutor's spin() does not return when a signal shuts
        # the context down.
        while rclpy.ok() and not (done is not None and done(node)):
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok() and finish is not None:
            finish(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as err:
        if not rclpy.ok():
            pass  # the context was shut down (a signal) mid-way: a clean stop
        elif isinstance(err, ValueError):
            print(f"{name}: {err}{_params_files(args)}", file=sys.stderr)
            status = 2
        else:
            raise
    finally:
        teardown(executor, node)
    return status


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
