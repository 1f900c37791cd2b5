"""``agno-launch``: start the whole agno system, one process per node, and score it from the topics.

    agno-launch [--scenario paper70 | --scenario-file F.yaml] [--no-noise] [--seed 0]
                [--real-time [--real-time-factor 1]] [--duration S] [--namespace /agno]
                [--estimators agno,ekf,...] [--driver agno] [--out DIR] [--vehicle paper_carrier]
                [--record BAG [--record-storage mcap|sqlite3]]

Processes: plant_sim (agno_sim_node), one estimator per name (agno_estimator; node "<name>_estimator",
publishing wrench/<name>), admittance (its wrench_estimate remapped to wrench/<driver>) and controller
(agno_controller), each with its package's YAML file, in one namespace, use_sim_time on everything but
the simulator (which owns /clock). Logs are forwarded with a ``[node]`` prefix. The simulator exits when the
scenario (or --duration) is done; then every other node is stopped with SIGINT (SIGTERM, SIGKILL after a
grace period). Ctrl-C / SIGTERM to the launcher does the same. Exit status: 0 if every node ended cleanly,
1 if any node died before the end.

A monitor node inside the launcher subscribes wrench/truth and every wrench/<name>, pairs them by stamp,
prints the RMSE table (f_x, f_y, f_z world N; m_z about world z N m) and with --out writes metrics.json in
the schema of ``agno-sim`` plus a "health" entry (wall time, simulated time, real-time factor, the simulator's
counters: missed steps, late commands, timer overruns, ...; per estimator samples paired, withheld and
re-initialized, us_per_step: the nodes' last /diagnostics reports); us_per_step is the estimator node's mean update
cost from /diagnostics. While it runs it reports simulated time, real-time factor and samples per estimator (one
updating line on a terminal, a line every 10 s in a log), and while the graph connects which node it waits for.
With --record, a BagRecorder (agno_sim_node.recorder, the node of ``agno-bag record``) beside the monitor records
every topic of the loop (odom, control, wrench/truth, each wrench/<name>, reference, uavJ/command, /clock,
/diagnostics) to BAG; the simulator starts only once it is subscribed, and the bag is closed after every node has
stopped, so it holds every message of the run. In the launcher's process, not its own: one DDS participant
fewer (participant discovery on these machines gets less reliable with every participant).
DDS discovery stays on this machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise; every process gets the
Fast DDS profile config/fastdds_discovery.xml (faster participant discovery) unless a profile is already set.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from agno_msgs_free_pkg.estimators import available_estimators
from agno_msgs_free_pkg.metrics import format_table, metrics_table
from agno_msgs_free_pkg.scenarios import SCENARIOS, get_scenario, load_scenario

GRACE_S = 5.0  # s per stop signal before the next, stronger one
GRAPH_TIMEOUT_S = 30.0  # s to wait for the nodes to discover each other before starting the simulator
SETTLE_S = 2.0  # s between a connected graph and the simulator's start (endpoint matching completes)
START_HOLD_S = 1.0  # s the simulator holds and re-sends step 0 once its readers matched (their side may lag)
DRAIN_S = 3.0  # s without a new sample after which the end-of-run drain gives up
REAL_TIME_REFERENCE_WAIT_S = 1e-3  # s a real-time controller waits for the reference stamped like its odometry
CARRIER = "paper_carrier"  # the default vehicle (agno_msgs_free_pkg.vehicles preset)
PROGRESS_TTY_S, PROGRESS_LOG_S = 0.5, 10.0  # s (wall) between progress reports on a terminal / in a log
WAIT_REPORT_S = 2.0  # s (wall) between "waiting for ..." lines while the graph connects
DDS_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")  # Fast DDS 2.x, 3.x


def config_file(package: str, name: str) -> Path:
    """The installed YAML of ``package`` (ament index), or the source tree's when installed editable."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            path = Path(get_package_share_directory(package)) / "config" / name
            if path.is_file():
                return path
        except (PackageNotFoundError, OSError):  # not in the index, or no AMENT_PREFIX_PATH (pip install)
            pass
    except ImportError:
        pass
    module = __import__(package)
    path = Path(module.__file__).resolve().parent.parent / "config" / name
    if not path.is_file():
        raise FileNotFoundError(f"no config/{name} for package {package}")
    return path


def dds_profile(env) -> dict[str, str]:
    """The variables that give a process agno's Fast DDS profile (config/fastdds_discovery.xml: faster participant
    discovery), or {} if ``env`` already names a profile (the user's wins)."""
    if any(env.get(var) for var in DDS_PROFILE_VARS):
        return {}
    return dict.fromkeys(DDS_PROFILE_VARS, str(config_file("agno_sim_node", "fastdds_discovery.xml")))


@dataclass
class Child:
    name: str
    argv: list[str]
    process: subprocess.Popen | None = None
    stopping: bool = False
    threads: list[threading.Thread] = field(default_factory=list)


def _ros_args(node: str, namespace: str, params: list[Path], overrides: dict, remaps: dict) -> list[str]:
    args = ["--ros-args", "-r", f"__node:={node}", "-r", f"__ns:={namespace}"]
    for path in params:
        args += ["--params-file", str(path)]
    for key, value in overrides.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        args += ["-p", f"{key}:={text}"]
    for src, dst in remaps.items():
        args += ["-r", f"{src}:={dst}"]
    return args


def command_topics(vehicle: str) -> list[str]:
    """The simulator's command topics (relative): per UAV for the paper's carrier, per rotor otherwise."""
    return ["uav1/command", "uav2/command"] if vehicle == CARRIER else ["rotor_command"]


def recorded_topics(namespace: str, estimators: list[str], vehicle: str = "paper_carrier") -> list[str]:
    """The recorder's typed topic list for a run (typed: subscribed before the publishers exist)."""
    ns = namespace.rstrip("/")
    wrench, odom = "geometry_msgs/msg/WrenchStamped", "nav_msgs/msg/Odometry"
    command = wrench if vehicle == CARRIER else "sensor_msgs/msg/JointState"
    topics = [f"{ns}/odom:{odom}", f"{ns}/control:{wrench}", f"{ns}/wrench/truth:{wrench}",
              *[f"{ns}/wrench/{name}:{wrench}" for name in estimators],
              f"{ns}/reference:trajectory_msgs/msg/MultiDOFJointTrajectory",
              *[f"{ns}/{topic}:{command}" for topic in command_topics(vehicle)],
              "/clock:rosgraph_msgs/msg/Clock", "/diagnostics:diagnostic_msgs/msg/DiagnosticArray"]
    return topics


def plan(args: argparse.Namespace) -> list[Child]:
    """The processes to start, in start order (the simulator last, so subscribers are up first)."""
    bindir = Path(sys.executable).parent
    # Lockstep waits for exact pairs (a wall-time hiccup must not make one stale); real time must not wait.
    pairing_timeout = 2.0 if args.lockstep else 0.05
    # In real time the controller is the vehicle's: it must command every tick with the reference it has (the
    # admittance's answer to this sample comes a chain of callbacks later), as a flight stack holds its setpoint.
    reference_timeout = pairing_timeout if args.lockstep else REAL_TIME_REFERENCE_WAIT_S
    # Only the driver is in the lockstep chain; other estimators (and the recorder) may lag and must not lose
    # samples: deep histories on every state publisher and subscription (a publisher's keep-last 10 overwrote
    # samples a loaded non-driver estimator had not taken yet).
    queue_depth = 20000 if args.lockstep else 10
    sim_overrides = {"scenario": args.scenario, "noise": args.noise, "seed": args.seed, "lockstep": args.lockstep,
                     "real_time_factor": args.real_time_factor,
                     "truth_subscribers": 1 + (args.record is not None),  # our monitor (and recorder)
                     # every odometry reader: a non-driver estimator or the recorder missing step 0 would
                     # start from step 1 (DDS discovery of the simulator can lag here)
                     "odom_subscribers": len(args.estimators) + 1 + (args.record is not None),
                     "start_hold": START_HOLD_S if args.lockstep else 0.0, "queue_depth": queue_depth,
                     "vehicle": args.vehicle}
    if args.duration is not None:
        sim_overrides["duration"] = float(args.duration)
    if args.scenario_file is not None:
        sim_overrides["scenario_file"] = str(args.scenario_file.resolve())
    # The YAML files hold the carrier's gains; another vehicle's defaults are its own (or scaled) gains.
    carrier = args.vehicle == CARRIER
    estimator_yaml = [config_file("agno_estimator", "estimator.yaml")] if carrier else []
    controller_yaml = [config_file("agno_controller", "controller.yaml")] if carrier else []
    children = []
    for name in args.estimators:
        children.append(Child(f"{name}_estimator", [str(bindir / "estimator"), *_ros_args(
            f"{name}_estimator", args.namespace, estimator_yaml,
            {"estimator": name, "use_sim_time": True, "control_timeout": pairing_timeout,
             "queue_depth": queue_depth, "vehicle": args.vehicle}, {})]))
    children.append(Child("admittance", [str(bindir / "admittance"), *_ros_args(
        "admittance", args.namespace, [config_file("agno_controller", "admittance.yaml")],
        {"use_sim_time": True, "start_pose": "[0.0,0.0,0.0,0.0]", "queue_depth": queue_depth},
        {"wrench_estimate": f"wrench/{args.driver}"})]))
    children.append(Child("controller", [str(bindir / "controller"), *_ros_args(
        "controller", args.namespace, controller_yaml,
        {"use_sim_time": True, "reference_timeout": reference_timeout, "queue_depth": queue_depth,
         "vehicle": args.vehicle}, {})]))
    children.append(Child("plant_sim", [str(bindir / "plant_sim"), *_ros_args(
        "plant_sim", args.namespace, [config_file("agno_sim_node", "plant_sim.yaml")], sim_overrides, {})]))
    return children


def _forward(child: Child, stream, out) -> None:
    for line in iter(stream.readline, ""):
        out.write(f"[{child.name}] {line}")
        out.flush()
    stream.close()


def start(child: Child, env: dict) -> None:
    # A new session per child: stop() signals the whole group, so nothing a node spawned outlives us.
    child.process = subprocess.Popen(child.argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1, start_new_session=True)
    for stream, out in ((child.process.stdout, sys.stdout), (child.process.stderr, sys.stderr)):
        thread = threading.Thread(target=_forward, args=(child, stream, out), daemon=True)
        thread.start()
        child.threads.append(thread)


class InProcess:
    """``--compose``: a node class instantiated in the launcher's process, on the monitor's context and executor,
    with the very command-line arguments its process would get (rclpy has no component container). Looks like the
    Popen of a child to the launcher: poll() is None while it runs, 0 once the simulator is done."""

    def __init__(self, child: Child, monitor: Monitor) -> None:
        from agno_controller.admittance_node import AdmittanceNode
        from agno_controller.controller_node import ControllerNode
        from agno_estimator.estimator_node import EstimatorNode

        from .plant_sim import PlantSimNode

        kinds = {"admittance": AdmittanceNode, "controller": ControllerNode, "plant_sim": PlantSimNode}
        make = kinds.get(child.name, EstimatorNode)
        self.monitor, self.returncode = monitor, None
        self.node = make(context=monitor.context, cli_args=child.argv[1:])
        monitor.executor.add_node(self.node)

    def poll(self) -> int | None:
        if self.returncode is None and getattr(self.node, "finished", False):
            self.node.flush()
            self.returncode = 0
        return self.returncode

    def stop(self) -> None:
        self.monitor.executor.remove_node(self.node)
        self.node.destroy_node()
        if self.returncode is None:
            self.returncode = -signal.SIGINT


def stop(children: list[Child]) -> None:
    """SIGINT every running child's process group, then SIGTERM and SIGKILL after grace periods (--compose: the
    in-process nodes are destroyed)."""
    for c in children:
        if isinstance(c.process, InProcess):
            c.stopping = True
            c.process.stop()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [c for c in children if c.process is not None and c.process.poll() is None]
        if not alive:
            break
        for c in alive:
            c.stopping = True
            try:
                os.killpg(c.process.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + GRACE_S
        while time.monotonic() < deadline and any(c.process.poll() is None for c in alive):
            time.sleep(0.05)
    for c in children:
        for thread in c.threads:
            thread.join(timeout=1.0)


class Ticker:
    """due() is true at most once per period (s, wall)."""

    def __init__(self, period: float) -> None:
        self.period, self._next = period, time.monotonic()

    def due(self) -> bool:
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self.period
        return True


class Monitor:
    """In-launcher rclpy node collecting truth and estimates by stamp (see the module docstring)."""

    def __init__(self, namespace: str, estimators: list[str]) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = Node("agno_launch_monitor", namespace=namespace, context=self.context)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # never drop a sample to score
        self.samples: dict[str, dict[float, list[float]]] = {name: {} for name in ["truth", *estimators]}
        self.cost: dict[str, float] = {}
        self.health: dict[str, dict[str, str]] = {}  # latest /diagnostics values: "simulator", estimator names
        self.latency: dict[str, list[tuple[float, float]]] = {}  # node -> per report (callback p50, p99 ms)
        for name in self.samples:
            self.node.create_subscription(WrenchStamped, f"wrench/{name}", self._store(name), qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _store(self, name: str):
        def callback(msg) -> None:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            f, m = msg.wrench.force, msg.wrench.torque
            self.samples[name][round(stamp, 9)] = [f.x, f.y, f.z, m.z]
        return callback

    def _diagnostics(self, msg) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            p50, p99 = _number(values.get("callback_ms_p50")), _number(values.get("callback_ms_p99"))
            if p50 is not None and p99 is not None and math.isfinite(p50 + p99):  # nan: no callback that period
                self.latency.setdefault(status.name, []).append((p50, p99))
            if "estimator" in values and "us_per_step" in values:
                cost = _number(values["us_per_step"])  # a foreign node's malformed value must not stop the run
                if cost is not None:
                    self.cost[values["estimator"]] = cost
                self.health[values["estimator"]] = values
            elif status.name.endswith("plant simulation"):
                self.health["simulator"] = values

    def spin_once(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def graph_missing(self, namespace: str, estimators: list[str], recorder: bool = False,
                      vehicle: str = "paper_carrier") -> list[str]:
        """The links of the loop not visible yet (empty: ready): odometry readers (the controller, the estimators,
        the recorder), estimate, reference and command writers, each named by the node that makes it."""
        ns = namespace.rstrip("/")
        node = self.node
        readers = node.count_subscribers(f"{ns}/odom")
        missing = [f"{len(estimators) + 1 + recorder - readers} odom reader(s) (controller, estimators"
                   f"{', recorder' if recorder else ''})"] if readers < len(estimators) + 1 + recorder else []
        missing += [f"{name}_estimator (wrench/{name})" for name in estimators
                    if node.count_publishers(f"{ns}/wrench/{name}") < 1]
        if node.count_subscribers(f"{ns}/control") < len(estimators):
            missing.append("estimators' control subscriptions")
        if node.count_publishers(f"{ns}/reference") < 1:
            missing.append("admittance (reference)")
        missing += [f"controller ({topic})" for topic in command_topics(vehicle)
                    if node.count_publishers(f"{ns}/{topic}") < 1]
        return missing

    def graph_ready(self, namespace: str, estimators: list[str], recorder: bool = False,
                    vehicle: str = "paper_carrier") -> bool:
        return not self.graph_missing(namespace, estimators, recorder, vehicle)

    def progress(self, wall: float, duration: float) -> str:
        """One line: simulated time, real-time factor, samples received per estimator."""
        truth = self.samples["truth"]
        simulated = max(truth) if truth else 0.0
        counts = ", ".join(f"{name} {len(series)}" for name, series in self.samples.items() if name != "truth")
        rtf = simulated / wall if wall > 0 else float("nan")
        return f"agno-launch: t {simulated:6.2f} / {duration:g} s simulated, {rtf:.2f}x real time; samples {counts}"

    def health_report(self, wall: float, run_wall: float, counts: dict[str, int]) -> dict:
        """The run's health for metrics.json: wall time (all, and from the simulator's start: run_wall_s),
        real-time factor (simulated / run_wall_s), the simulator's counters, per estimator samples paired /
        withheld / re-initialized (the nodes' last /diagnostics reports), and per node its loop latency
        (subscription callbacks' duration, ms: median of the per-period p50, worst per-period p99)."""
        truth = self.samples["truth"]
        simulated = max(truth) if truth else 0.0
        sim = self.health.get("simulator", {})
        report = {"wall_s": round(wall, 3), "run_wall_s": round(run_wall, 3), "simulated_s": simulated,
                  "real_time_factor": round(simulated / run_wall, 3) if run_wall > 0 else None,
                  "simulator": {key: _number(sim.get(key)) for key in (
                      "missed steps", "late commands", "timer overruns", "steps waiting for commands (republished)",
                      "odometry re-sends", "rotor saturation events")},
                  "estimators": {}}
        for name, paired in counts.items():
            values = self.health.get(name, {})
            withheld = sum(_number(v) or 0 for k, v in values.items() if k.startswith("withheld_"))
            report["estimators"][name] = {
                "samples_paired": paired, "withheld": withheld if values else None,
                "reinitialized": (_number(values.get("gap_reinits")) or 0) + (_number(values.get("resets")) or 0)
                if values else None, "us_per_step": _number(values.get("us_per_step"))}
        # per node, over its /diagnostics periods: the median period's p50 and the worst period's p99
        report["loop_latency_ms"] = {node: {"p50": round(float(np.median([p for p, _ in reports])), 3),
                                            "p99_worst": round(max(q for _, q in reports), 3), "periods": len(reports)}
                                     for node, reports in sorted(self.latency.items())}
        return report

    def wait(self, condition, children: list[Child], interrupted: threading.Event) -> bool:
        """Spin until condition() (or GRAPH_TIMEOUT_S, a signal, or one of children exiting)."""
        deadline = time.monotonic() + GRAPH_TIMEOUT_S
        while not condition():
            if interrupted.is_set() or time.monotonic() > deadline or any(c.process.poll() is not None
                                                                          for c in children):
                return False
            self.spin_once(0.05)
        return True

    def caught_up(self) -> bool:
        """Every estimator has answered the last truth sample."""
        truth = self.samples["truth"]
        last = max(truth) if truth else None
        return last is not None and all(last in series for series in self.samples.values())

    def table(self) -> tuple[dict, dict[str, int]]:
        """(metrics table of every estimator with samples, number of stamps paired with truth per estimator)."""
        truth = self.samples["truth"]
        tables, counts = {}, {}
        for name, series in self.samples.items():
            if name == "truth":
                continue
            stamps = sorted(set(series) & set(truth))
            counts[name] = len(stamps)
            if stamps:
                pairs = np.array([truth[s] for s in stamps]), {name: np.array([series[s] for s in stamps])}
                tables.update(metrics_table(*pairs, self.cost))
        return tables, counts

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)


def _number(text: str | None) -> float | int | None:
    """A diagnostics value as a number (None when missing or not a number)."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return int(value) if value.is_integer() else value


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="agno-launch", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper70", choices=sorted(SCENARIOS))
    parser.add_argument("--scenario-file", type=Path, default=None,
                        help="YAML keyframe table (agno_msgs_free_pkg.scenarios.load_scenario) instead of --scenario")
    parser.add_argument("--no-noise", dest="noise", action="store_false", help="no measurement noise")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--real-time", dest="lockstep", action="store_false",
                        help="run against the wall clock instead of lockstep")
    parser.add_argument("--real-time-factor", type=float, default=1.0)
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario)")
    parser.add_argument("--namespace", default="/agno")
    parser.add_argument("--estimators", default="agno,ekf", help="comma-separated estimator names")
    parser.add_argument("--driver", default="agno", help="estimator that drives the admittance loop")
    parser.add_argument("--out", type=Path, default=None, help="write metrics.json here")
    parser.add_argument("--vehicle", default=CARRIER, help="the vehicle of every node: a preset or YAML file "
                        "(agno_msgs_free_pkg.vehicles; the simulator flies it with its pushes scaled to it)")
    parser.add_argument("--record", type=Path, default=None, help="record the run to this new bag directory")
    parser.add_argument("--record-storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--executor", choices=("single", "events"), default="events",
                        help="rclpy executor of every node and the monitor: events (default) = rclpy's EventsExecutor "
                        "(experimental in Jazzy; 70 of 70 start/stop cycles clean here, 1.7x faster lockstep, 17x "
                        "fewer missed real-time steps), single = the SingleThreadedExecutor")
    parser.add_argument("--compose", action="store_true", help="every node in the launcher's process, on one "
                        "executor (--executor's kind), instead of one process each")
    args = parser.parse_args(argv)
    args.estimators = list(dict.fromkeys([args.driver, *[n for n in args.estimators.split(",") if n]]))
    unknown = [n for n in args.estimators if n not in available_estimators()]
    if unknown:
        parser.error(f"unknown estimator(s) {unknown}; available: {', '.join(available_estimators())}")
    if args.duration is not None and args.duration <= 0:
        parser.error("--duration must be > 0 s")
    if args.record is not None and args.record.exists():
        parser.error(f"--record {args.record}: exists already (a bag is never overwritten)")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE=env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    profile = dds_profile(env)
    env.update(profile)
    os.environ.update(profile)
    env["PYTHONUNBUFFERED"] = "1"
    env["AGNO_EXECUTOR"] = args.executor
    children = plan(args)
    interrupted = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: interrupted.set())
    monitor = Monitor(args.namespace, args.estimators)
    if args.executor == "events":  # the monitor too (and the one executor of a composed process)
        from rclpy.experimental import EventsExecutor

        monitor.executor.remove_node(monitor.node)
        monitor.executor.shutdown()
        monitor.executor = EventsExecutor(context=monitor.context)
        monitor.executor.add_node(monitor.node)
    recorder = None
    if args.record is not None:
        from .recorder import BagRecorder

        recorder = BagRecorder(args.record, recorded_topics(args.namespace, args.estimators, args.vehicle),
                               storage=args.record_storage, context=monitor.context)
        monitor.executor.add_node(recorder)
    started = run_start = time.monotonic()
    *nodes, sim = children
    launch = (lambda child, _env: setattr(child, "process", InProcess(child, monitor))) if args.compose else start
    try:
        for child in nodes:
            launch(child, env)
        # Start the simulator once the loop is connected (as the monitor sees the graph) and every pair of
        # endpoints had SETTLE_S to match, so the first samples are answered exactly.
        recording = recorder is not None
        waiting = Ticker(WAIT_REPORT_S)

        def ready() -> bool:
            missing = monitor.graph_missing(args.namespace, args.estimators, recording, args.vehicle)
            if missing and waiting.due():
                print(f"agno-launch: waiting for {'; '.join(missing)}", flush=True)
            return not missing

        if monitor.wait(ready, nodes, interrupted):
            settle = time.monotonic() + SETTLE_S
            monitor.wait(lambda: time.monotonic() > settle, nodes, interrupted)
        if not interrupted.is_set():
            launch(sim, env)
        tty = sys.stdout.isatty()
        report = Ticker(PROGRESS_TTY_S if tty else PROGRESS_LOG_S)
        duration = args.duration or (load_scenario(args.scenario_file) if args.scenario_file
                                     else get_scenario(args.scenario)).duration
        run_start = time.monotonic()
        while not interrupted.is_set() and all(c.process.poll() is None for c in children):
            monitor.spin_once(0.05)
            if report.due():
                line = monitor.progress(time.monotonic() - run_start, duration)
                status = monitor.health.get("simulator", {})
                if status.get("waiting for"):
                    line += (f"; simulator waiting for {status['waiting for']} "
                             f"({status.get('waiting for [s wall]')} s)")
                print(f"\r{line}\033[K" if tty else line, end="" if tty else "\n", flush=True)
        if tty:
            print()
        # Let lagging estimators finish the samples already sent (no new sample for DRAIN_S: give up).
        last_count, last_change = -1, time.monotonic()
        while not interrupted.is_set() and not monitor.caught_up() and time.monotonic() - last_change < DRAIN_S:
            monitor.spin_once(0.05)
            count = sum(len(v) for v in monitor.samples.values())
            if count != last_count:
                last_count, last_change = count, time.monotonic()
    finally:
        stop(children)
        if recorder is not None:  # after the nodes: it takes what they sent last, then closes the bag
            written = recorder.close(monitor.executor)
            print(f"agno-launch: recorded {sum(written.values())} messages to {args.record} ("
                  + ", ".join(f"{t} {n}" for t, n in sorted(written.items()))
                  + f"); DDS-reported lost: {sum(recorder.lost.values())}; "
                  f"failed writes: {sum(recorder.write_errors.values())}")
    wall, run_wall = time.monotonic() - started, time.monotonic() - run_start
    # Abnormal: any node other than the simulator that ended on its own, the simulator ending non-zero,
    # or a node that crashed while being stopped.
    died = [c.name for c in children if c.process is not None and (
            (not c.stopping and (c is not sim or c.process.returncode != 0))
            or (c.stopping and c.process.returncode not in (0, -signal.SIGINT, -signal.SIGTERM, -signal.SIGKILL)))]
    tables, counts = monitor.table()
    health = monitor.health_report(wall, run_wall, counts)
    monitor.close()
    print(f"agno-launch: {args.scenario_file or args.scenario}, {'lockstep' if args.lockstep else 'real time'}, "
          f"noise {'on' if args.noise else 'off'}, seed {args.seed}, driver {args.driver}; wall {wall:.1f} s")
    print(format_table(tables) if tables else "no estimates paired with truth")
    print("samples paired: " + ", ".join(f"{n} {c}" for n, c in counts.items()) +
          f"; truth {len(monitor.samples['truth'])}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        tables["health"] = health
        (args.out / "metrics.json").write_text(json.dumps(tables, indent=2) + "\n")
        print(f"wrote {args.out / 'metrics.json'}")
    if interrupted.is_set():
        return 130
    if died:
        print(f"agno-launch: node(s) ended abnormally: {', '.join(died)}", file=sys.stderr)
        return 1
    return 0

if __name__ == "__main__":
    sys.exit(main())
