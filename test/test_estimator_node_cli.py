"""The console scripts: entry points declared, a real process comes up with the estimator chosen on the
command line, and invalid parameters make it exit with the reason."""

from __future__ import annotations

import signal
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from agno_estimator.estimator_node import STATE_QOS
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from ros_helpers import ros_context, spin_until

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
SCRIPTS = {"estimator": "agno_estimator.estimator_node:main",
           "agno_estimator": "agno_estimator.estimator_node:main_agno",
           "ekf_estimator": "agno_estimator.estimator_node:main_ekf"}


def test_entry_points_are_declared():
    eps = {ep.name: ep.value for ep in metadata.distribution("agno_estimator").entry_points
           if ep.group == "console_scripts"}
    assert eps == SCRIPTS
    missing = [name for name in SCRIPTS if not (BIN / name).is_file()]
    if missing:
        pytest.skip(f"{missing} not in {BIN}: run `.venv/bin/pip install --no-build-isolation -e ./agno_estimator`")


@pytest.mark.parametrize("script, args, fqn", [
    ("estimator", ["-p", "estimator:=ekf", "-r", "__ns:=/cli_generic"], "/cli_generic/ekf_estimator"),
    ("agno_estimator", ["-r", "__ns:=/cli_named"], "/cli_named/agno_estimator"),
])
def test_script_runs_the_node_named_after_its_estimator(script, args, fqn):
    if not (BIN / script).is_file():
        pytest.skip(f"{script} not installed in {BIN}")
    proc = subprocess.Popen([str(BIN / script), "--ros-args", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        with ros_context() as (context, executor):
            listener = Node("cli_listener", context=context)
            executor.add_node(listener)
            seen = []
            listener.create_subscription(
                DiagnosticArray, "/diagnostics",
                lambda msg: seen.extend(s for s in msg.status if s.hardware_id == fqn), STATE_QOS)
            assert spin_until(executor, lambda: bool(seen) or proc.poll() is not None, 8.0), "no diagnostics"
            assert proc.poll() is None, proc.communicate()
            values = {kv.key: kv.value for kv in seen[-1].values}
            assert values["estimator"] == fqn.rsplit("/", 1)[1].removesuffix("_estimator")
            topics = dict(listener.get_topic_names_and_types())
        assert f"{fqn.rsplit('/', 1)[0]}/wrench/{values['estimator']}" in topics
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, proc.stderr.read()


def test_invalid_parameter_exits_with_the_reason():
    if not (BIN / "agno_estimator").is_file():
        pytest.skip("agno_estimator not installed")
    proc = subprocess.run([str(BIN / "agno_estimator"), "--ros-args", "-p", "wrench_frame:=ned"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "wrench_frame must be one of" in proc.stderr, proc.stderr
