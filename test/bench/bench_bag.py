"""agno-bag benchmarks (issue 4 targets), measured in one run:

1. ``agno-bag record`` (its own process) of nav_msgs/Odometry published at 1 kHz for --seconds (default 60) from
   this process: published vs recorded vs DDS-reported lost, achieved publish rate.
2. SIGKILL of a recorder after --kill-after s of 1 kHz: messages in the bag as left, after ``agno-bag reindex``,
   and lost (published - recovered), against the bound rate x flush interval.
3. ``agno-bag eval`` on a 70-s paper70 bag (--bag, e.g. one from ``agno-launch --record``; default: the offline
   noisy closed loop written to a bag here): wall time and real-time factor, agno alone and all estimators.

    python test/bench/bench_bag.py [--seconds 60] [--kill-after 5] [--bag DIR]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from agno_estimator.conversions import input_to_control, odometry_from_state, stamp_from_seconds  # noqa: E402
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario  # noqa: E402
from agno_msgs_free_pkg.simulation import run_closed_loop  # noqa: E402
from agno_sim_node.bagfile import CheckpointWriter, reindex  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

BIN = Path(sys.executable).parent
TOPIC = "/agno_bench/odom"
FLUSH = 1.0  # s, the recorder's default checkpoint interval


def bag_count(bag: Path) -> int:
    with Reader(bag) as reader:
        return sum(1 for _ in reader.messages())


def publish_1khz(seconds: float, proc: subprocess.Popen, kill_at: float | None = None) -> tuple[int, float]:
    """Publish Odometry at 1 kHz (reliable, depth 1000) once the recorder is subscribed; SIGKILL proc after
    kill_at s if given. Returns (published, achieved rate Hz)."""
    context = Context()
    rclpy.init(context=context)
    node = Node("bench_bag_source", context=context)
    pub = node.create_publisher(Odometry, TOPIC, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            raise RuntimeError("the recorder never subscribed")
        time.sleep(0.01)
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.orientation.w = 1.0
    count, start = 0, time.monotonic()
    while True:
        elapsed = time.monotonic() - start
        if kill_at is not None and elapsed >= kill_at:
            os.killpg(proc.pid, signal.SIGKILL)
            break
        if elapsed >= seconds:
            break
        wait = start + count * 1e-3 - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        msg.header.stamp = stamp_from_seconds(count * 1e-3)
        pub.publish(msg)
        count += 1
    rate = count / (time.monotonic() - start)
    if kill_at is None:
        pub.wait_for_all_acked()
    node.destroy_node()
    rclpy.shutdown(context=context)
    return count, rate


def record(bag: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "agno-bag"), "record", f"{TOPIC}:nav_msgs/msg/Odometry", "-o", str(bag),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def bench_record(tmp: Path, seconds: float) -> None:
    bag = tmp / "rate"
    proc = record(bag)
    published, rate = publish_1khz(seconds, proc)
    time.sleep(2 * FLUSH)  # let the recorder take the tail before it is stopped
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=60)[0]
    recorded = int(re.search(r"(\d+) messages on", out).group(1))
    lost = int(re.search(r"DDS-reported lost: (\d+)", out).group(1))
    print(f"1 kHz record, {seconds:g} s: published {published} (at {rate:.1f} Hz), recorder wrote {recorded}, "
          f"in the bag {bag_count(bag)}, DDS-reported lost {lost}, missing {published - recorded}")


def bench_kill(tmp: Path, kill_after: float) -> None:
    bag = tmp / "killed"
    proc = record(bag)
    published, _ = publish_1khz(kill_after + 1, proc, kill_at=kill_after)
    proc.wait(timeout=30)
    try:
        as_left = bag_count(bag)
    except Exception as err:  # a kill inside a chunk write: only reindex reads it
        as_left = f"unreadable ({type(err).__name__})"
    recovered = sum(reindex(bag).values())
    print(f"SIGKILL after {kill_after:g} s at 1 kHz: published {published}; bag as left {as_left}; after reindex "
          f"{recovered}; lost {published - recovered} (bound: 1 kHz x {FLUSH:g} s flush interval = {1000 * FLUSH:.0f},"
          " plus what DDS still held)")


def synthetic_bag(path: Path) -> Path:
    """The offline noisy paper70 run (seed 0) as a bag: odom, control, truth at 100 Hz (no other topics)."""
    log = run_closed_loop(get_scenario("paper70"), ["agno"], noise=MeasurementNoise(), rng=np.random.default_rng(0))
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with CheckpointWriter(path) as writer:
        conns = {name: writer.add_connection(f"/agno/{name}", msgtype, typestore=typestore) for name, msgtype in
                 (("odom", "nav_msgs/msg/Odometry"), ("control", "geometry_msgs/msg/WrenchStamped"),
                  ("wrench/truth", "geometry_msgs/msg/WrenchStamped"))}
        for k, t in enumerate(log.t):
            stamp, ns = stamp_from_seconds(t), int(round(t * 1e9))
            writer.write(conns["odom"], ns, serialize_message(odometry_from_state(stamp, log.eta_meas[k],
                                                                                  log.eta_dot_meas[k])))
            truth = WrenchStamped()
            truth.header.stamp, truth.header.frame_id = stamp, "world"
            f, m = log.truth_world[k], truth.wrench
            m.force.x, m.force.y, m.force.z, m.torque.z = (float(v) for v in f)
            writer.write(conns["wrench/truth"], ns, serialize_message(truth))
            if k + 1 < len(log.t):  # the input applied over (t_k, t_k+1], stamped t_k
                writer.write(conns["control"], ns + 1, serialize_message(input_to_control(stamp, log.u[k + 1])))
    return path


def bench_eval(tmp: Path, bag: Path | None) -> None:
    bag = bag or synthetic_bag(tmp / "paper70")
    for estimators in ("agno", "agno,agno_tuned,ekf"):
        start = time.perf_counter()
        out = subprocess.run([str(BIN / "agno-bag"), "eval", str(bag), "--estimators", estimators, "--no-figures"],
                             capture_output=True, text=True, check=True).stdout
        wall = time.perf_counter() - start
        inner = re.search(r"evaluated in ([\d.]+) s = (\d+)x", out)
        print(f"eval {bag.name} [{estimators}]: in-process {inner.group(1)} s = {inner.group(2)}x real time; "
              f"whole command (Python start-up, imports) {wall:.2f} s = {70 / wall:.0f}x")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--kill-after", type=float, default=5.0)
    parser.add_argument("--bag", type=Path, default=None, help="a 70-s paper70 bag to evaluate")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bench_eval(tmp, args.bag)
        bench_kill(tmp, args.kill_after)
        bench_record(tmp, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
