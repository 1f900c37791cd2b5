"""Restart recovery with real processes: the driving estimator (agno_tuned) is SIGKILLed mid-run (lockstep
paper70), the loop runs on without it (admittance holds), the estimator is started again; prints how long until
its first estimate (wall, from the restart) and until its error is back within 0.5 N / 0.1 N m (sim time).

    python test/bench/bench_restart.py [KILL_S=3] [RESTART_S=4] [DURATION_S=8]

Uses the Fast DDS profile of agno-launch (agno_sim_node/config/fastdds_discovery.xml) unless one is set.
"""
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from agno_sim_node.launcher import dds_profile

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
os.environ.update(dds_profile(os.environ))
os.environ["PYTHONUNBUFFERED"] = "1"
import rclpy  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402

BIN = f"{Path(sys.executable).parent}/"
KILL, RESTART, DURATION = (float(a) for a in (sys.argv[1:] + ["3", "4", "8"][len(sys.argv) - 1:])[:3])
NS = 1_000_000_000
logs = tempfile.TemporaryFile("w")  # the nodes' output

def start(argv):
    return subprocess.Popen(argv, stdout=logs, stderr=subprocess.STDOUT, env=os.environ.copy())

sim_time = ["-p", "use_sim_time:=true"]
est_argv = [BIN + "estimator", "--ros-args", "-p", "estimator:=agno_tuned", *sim_time]
procs = {
    "controller": start([BIN + "controller", "--ros-args", *sim_time]),
    "admittance": start([BIN + "admittance", "--ros-args", *sim_time, "-p", "start_pose:=[0.0, 0.0, 0.0, 0.0]",
                         "-r", "wrench_estimate:=wrench/agno_tuned"]),
    "estimator": start(est_argv),
}
rclpy.init()
probe = Node("restart_probe")
got = {"truth": {}, "est": {}}
arrive = {}
def store(msg, key):
    s = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
    got[key][s] = np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z, msg.wrench.torque.z])
    if key == "est":
        arrive.setdefault(s, time.monotonic())
probe.create_subscription(WrenchStamped, "wrench/truth", lambda m: store(m, "truth"), 1000)
sub = probe.create_subscription(WrenchStamped, "wrench/agno_tuned", lambda m: store(m, "est"), 1000)

def spin_until(cond, timeout):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        rclpy.spin_once(probe, timeout_sec=0.01)
    return cond()

t0 = time.monotonic()
ok = spin_until(lambda: {"controller", "admittance", "agno_tuned_estimator"} <= set(probe.get_node_names())
                and probe.count_publishers("wrench/agno_tuned") == 1, 30)
print(f"graph up: {ok} after {time.monotonic() - t0:.1f} s")
spin_until(lambda: False, 2.0)  # settle, as the launcher does
procs["sim"] = start([BIN + "plant_sim", "--ros-args", "-p", f"duration:={DURATION}"])


def newest() -> int:
    return max(got["truth"], default=-1)


assert spin_until(lambda: newest() >= KILL * NS, 120), "no run"
procs["estimator"].send_signal(signal.SIGKILL)
procs["estimator"].wait()
kill_ns, kill_wall = newest(), time.monotonic()
print(f"SIGKILL estimator at sim {kill_ns / NS:.2f} s")
assert spin_until(lambda: newest() >= RESTART * NS, 120), f"loop stalled at {newest() / NS:.2f} s without it"
print(f"loop ran on without it: sim {kill_ns / NS:.2f} -> {newest() / NS:.2f} s "
      f"in {time.monotonic() - kill_wall:.1f} s wall")
restart_ns, restart_wall = newest(), time.monotonic()
procs["estimator"] = start(est_argv)
ok = spin_until(lambda: any(s > restart_ns for s in got["est"]), 60)
if not ok:
    print("restarted estimator never published")
else:
    first = min(s for s in got["est"] if s > restart_ns)
    print(f"first estimate after restart: {arrive[first] - restart_wall:.2f} s wall, stamp {first / NS:.2f} s "
          f"(+{(first - restart_ns) / NS:.2f} s sim after the restart)")
spin_until(lambda: procs["sim"].poll() is not None, 300)
spin_until(lambda: False, 1.0)
after = sorted(s for s in got["est"] if s > restart_ns and s in got["truth"])
if after:
    err = np.abs(np.array([got["est"][s] - got["truth"][s] for s in after]))
    out = np.nonzero(np.any(err > (0.5, 0.5, 0.5, 0.1), axis=1))[0]
    rec = after[out[-1] + 1] if len(out) and out[-1] + 1 < len(after) else (after[0] if not len(out) else None)
    print(f"error within bound from {'never' if rec is None else f'+{(rec - restart_ns) / NS:.2f} s sim after restart'}"
          f"; estimates after restart {len(after)}, sim ended at {newest() / NS:.2f} s")
for name, p in procs.items():
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
for name, p in procs.items():
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    print(name, "exit", p.returncode)
probe.destroy_node()
rclpy.shutdown()
