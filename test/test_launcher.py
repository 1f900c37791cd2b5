"""agno-launch: a short real multi-process run (every topic publishes, scores match agno-sim, the process
tree ends clean) and a SIGTERM mid-run (clean stop, no orphans)."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from agno_msgs_free_pkg.cli import main as agno_sim
from agno_sim_node.bag import main as agno_bag
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import ros_context, spin_until
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

BIN = Path(sys.executable).parent
TOPICS = {"odom": Odometry, "control": WrenchStamped, "reference": MultiDOFJointTrajectory,
          "uav1/command": WrenchStamped, "uav2/command": WrenchStamped, "wrench/truth": WrenchStamped,
          "wrench/agno": WrenchStamped, "wrench/ekf": WrenchStamped}

pytestmark = pytest.mark.skipif(not (BIN / "agno-launch").is_file(), reason="agno-launch not installed")


def processes_with(marker: str) -> list[int]:
    """PIDs whose command line contains marker (the test's unique namespace)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if marker in (entry / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(entry.name))
            except OSError:
                pass
    return pids


def launch(namespace: str, *args: str, domain: int | None = None) -> tuple[subprocess.Popen, list[str]]:
    """Start agno-launch (in DDS domain ``domain``, default the session's); returns once its controller is up
    (the simulator starts seconds later, after the graph is connected), with the output read so far."""
    env = dict(os.environ, **({} if domain is None else {"ROS_DOMAIN_ID": str(domain)}))
    proc = subprocess.Popen([str(BIN / "agno-launch"), "--namespace", namespace, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True, env=env)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("[controller]") and "ready" in line:
            break
    return proc, lines


def listen(context, executor, namespace):
    node = Node("launch_test_listener", namespace=namespace, context=context)
    executor.add_node(node)
    seen = dict.fromkeys([*TOPICS, "/clock", "/diagnostics"], 0)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    for topic, kind in [*TOPICS.items(), ("/clock", Clock), ("/diagnostics", DiagnosticArray)]:
        node.create_subscription(kind, topic, lambda _m, t=topic: seen.__setitem__(t, seen[t] + 1),
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
                                 if topic == "/clock" else qos)
    return seen


def recorded_steps(bag: Path) -> dict[str, int]:
    """Distinct stamps of odom and control in a recorded run (lockstep re-sends repeat a stamp)."""
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    stamps = {"/odom": set(), "/control": set()}
    with Reader(bag) as reader:
        for conn, _, data in reader.messages():
            suffix = "/" + conn.topic.rsplit("/", 1)[-1]
            if suffix in stamps:
                msg = deserialize_message(data, Odometry if suffix == "/odom" else WrenchStamped)
                stamps[suffix].add((msg.header.stamp.sec, msg.header.stamp.nanosec))
    return {topic: len(s) for topic, s in stamps.items()}


def attempt_domain(attempt: int) -> int:
    """A DDS domain of its own for each attempt of the short run (102..221, clear of the sessions' 1..101), so
    an attempt never meets what an earlier test or attempt left in the graph."""
    return 102 + (3 * (os.getpid() % 40) + attempt) % 120


def short_run(tmp_path, namespace, domain: int):
    """One 2-s lockstep run with agno and ekf in DDS domain ``domain``, recorded to tmp_path/bag: (exit status,
    output, messages seen per topic)."""
    proc, head = launch(namespace, "--duration", "2", "--estimators", "agno,ekf", "--out", str(tmp_path),
                        "--record", str(tmp_path / "bag"), domain=domain)
    try:
        with ros_context(domain_id=domain) as (context, executor):
            seen = listen(context, executor, namespace)
            spin_until(executor, lambda: proc.poll() is not None, timeout=120)
        out, _ = proc.communicate(timeout=30)
        out = "".join(head) + out
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, out, seen


def test_short_run_publishes_everything_scores_like_agno_sim_and_ends_clean(tmp_path):
    assert agno_sim(["--noise", "--duration", "2", "--estimators", "agno,ekf", "--no-figures",
                     "--out", str(tmp_path / "offline")]) == 0
    offline = json.loads((tmp_path / "offline" / "metrics.json").read_text())

    def reproduces(ros):  # lockstep over ROS reproduces the offline run
        return all(name in ros and ros[name]["rmse"][c] == pytest.approx(v, rel=1e-9, abs=1e-12)
                   for name in ("agno", "ekf") for c, v in offline[name]["rmse"].items())

    # Known issue: on these machines Fast DDS now and then does not connect the participant started last (the
    # simulator) in time, so a run loses or inexactly answers its first samples, or a listener sees none of its
    # topics (or the recorder misses a publisher's first samples). Up to 3 attempts, each reported; every attempt
    # must still end clean.
    for attempt in range(3):
        namespace = f"/launch_test_{os.getpid()}_{attempt}"
        status, out, seen = short_run(tmp_path / f"ros{attempt}", namespace, attempt_domain(attempt))
        assert status == 0, out
        assert processes_with(namespace) == []  # the launcher waited for (and reaped) every node
        ros = json.loads((tmp_path / f"ros{attempt}" / "metrics.json").read_text())
        complete = "samples paired: agno 201, ekf 201; truth 201" in out
        bag = tmp_path / f"ros{attempt}" / "bag"
        if all(count > 0 for count in seen.values()) and complete and reproduces(ros) and recorded_steps(bag) == {
                "/odom": 201, "/control": 201}:
            break
        summary = [line for line in out.splitlines() if not line.startswith("[") or "WARN" in line
                   or "] done" in line or "recorded" in line]
        steps = recorded_steps(bag) if (bag / "metadata.yaml").exists() else None
        print(f"attempt {attempt}: incomplete: seen {seen}; bag {steps}\n" + "\n".join(summary))
    assert all(count > 0 for count in seen.values()), seen
    assert "samples paired: agno 201, ekf 201; truth 201" in out, out
    assert any(line.startswith("[plant_sim]") for line in out.splitlines())  # logs forwarded with prefixes
    assert reproduces(ros), (ros, offline)
    # --record: the recorder lost nothing, and the bag evaluated offline scores like the run itself.
    assert "DDS-reported lost: 0; failed writes: 0" in out, out
    assert recorded_steps(bag) == {"/odom": 201, "/control": 201}
    assert agno_bag(["eval", str(bag), "--estimators", "agno,ekf", "--no-figures",
                     "--out", str(tmp_path / "eval")]) == 0
    assert reproduces(json.loads((tmp_path / "eval" / "metrics.json").read_text()))


def test_sigterm_stops_every_node(tmp_path):
    namespace = f"/launch_term_{os.getpid()}"
    proc, _ = launch(namespace, "--estimators", "agno")
    try:
        with ros_context() as (context, executor):
            seen = listen(context, executor, namespace)
            assert spin_until(executor, lambda: seen["wrench/agno"] > 20 or proc.poll() is not None, timeout=60)
        assert proc.poll() is None
        children = processes_with(namespace)
        assert len(children) >= 5  # launcher + simulator, estimator, admittance, controller
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, out
    assert "ended abnormally" not in out, out
    assert processes_with(namespace) == []


def test_ros2_launch_file_names_installed_executables_and_configs():
    """launch/agno_system.launch.py needs the `launch` package (not a wheel) to run; check what it can be
    checked for here: it compiles, and every executable and YAML it names exists."""
    import ast
    import re

    source = (Path(__file__).parents[1] / "agno_sim_node" / "launch" / "agno_system.launch.py").read_text()
    tree = ast.parse(source)
    executables = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
                   for kw in node.keywords if kw.arg == "executable"}
    assert executables == {"estimator", "admittance", "controller", "plant_sim"}
    assert all((BIN / exe).is_file() for exe in executables)
    root = Path(__file__).parents[1]
    for package, name in re.findall(r'_config\("(\w+)", "([\w.]+)"\)', source):
        assert (root / package / "config" / name).is_file(), (package, name)


def test_another_vehicle_flies_through_the_node_suite_with_progress_and_health(tmp_path):
    """--vehicle x500: the simulator, controller and estimators take it (per-rotor thrusts on rotor_command); the
    run ends clean, every sample is answered, and metrics.json carries the run's health."""
    namespace = f"/launch_x500_{os.getpid()}"
    for attempt in range(3):  # the DDS discovery flake of the test above
        proc, head = launch(namespace + f"_{attempt}", "--duration", "1", "--vehicle", "x500", "--estimators",
                            "agno_tuned", "--driver", "agno_tuned", "--out", str(tmp_path),
                            domain=attempt_domain(attempt))
        out, _ = proc.communicate(timeout=120)
        out = "".join(head) + out
        if "samples paired: agno_tuned 101; truth 101" in out:
            break
    assert proc.returncode == 0, out
    assert "samples paired: agno_tuned 101; truth 101" in out, out
    assert "agno-launch: t " in out  # the progress report
    health = json.loads((tmp_path / "metrics.json").read_text())["health"]
    assert health["simulated_s"] == pytest.approx(1.0) and health["real_time_factor"] > 0
    assert health["simulator"]["missed steps"] == 0
    assert health["estimators"]["agno_tuned"] == {"samples_paired": 101, "withheld": 0, "reinitialized": 0,
                                                  "us_per_step": health["estimators"]["agno_tuned"]["us_per_step"]}
    latency = {node: v for node, v in health["loop_latency_ms"].items() if "agno_tuned_estimator" in node}
    assert len(latency) == 1 and all(0 < v["p50"] <= v["p99_worst"] for v in latency.values()), health
    assert processes_with(namespace) == []  # every node reaped


def test_compose_runs_every_node_in_one_process_and_reproduces_agno_sim(tmp_path):
    assert agno_sim(["--noise", "--duration", "2", "--estimators", "agno,ekf", "--no-figures",
                     "--out", str(tmp_path / "offline")]) == 0
    offline = json.loads((tmp_path / "offline" / "metrics.json").read_text())
    for attempt in range(3):  # the DDS discovery flake of the tests above
        env = dict(os.environ, ROS_DOMAIN_ID=str(attempt_domain(attempt)))
        proc = subprocess.run([str(BIN / "agno-launch"), "--compose", "--namespace", f"/compose_{os.getpid()}",
                               "--duration", "2", "--estimators", "agno,ekf", "--out", str(tmp_path / "ros")],
                              capture_output=True, text=True, timeout=120, env=env)
        if "samples paired: agno 201, ekf 201; truth 201" in proc.stdout:
            break
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "samples paired: agno 201, ekf 201; truth 201" in proc.stdout, proc.stdout
    ros = json.loads((tmp_path / "ros" / "metrics.json").read_text())
    for name in ("agno", "ekf"):
        for channel, value in offline[name]["rmse"].items():
            assert ros[name]["rmse"][channel] == pytest.approx(value, rel=1e-9, abs=1e-12)
    assert processes_with(f"/compose_{os.getpid()}") == []  # nothing but the launcher ran
