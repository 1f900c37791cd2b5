"""A flight log (core FlightLog: a ULog, a foreign bag, a CSV) -> a rosbag2 bag that ``agno-bag play`` replays into
our live nodes, and ``agno-bag eval`` / :func:`agno_sim_node.bag.read_bag_run` read back.

Topics (``namespace`` default /agno, agno-launch's; the estimator's relative names ``odom``, ``control``,
``rotor_input``):

* ``<ns>/odom`` nav_msgs/Odometry per sample, REP-105 as plant_sim publishes it (conversions.odometry_msg: frame
  ``world``, child ``base_link``, twist in base_link; the estimator's default odom_frame_id / odom_child_frame_id),
  covariances zero (a log has none), stamped t_k.
* ``<ns>/control`` geometry_msgs/WrenchStamped in ``base_link`` (force.z = T, torque; agno_estimator.conversions.
  input_to_control): for sample k, u[k] (the input applied over (t_{k-1}, t_k]) stamped t_{k-1} and written after
  odometry k-1, before odometry k. That is the estimator node's pairing (StampPairing "previous": odometry t_k takes
  the control stamped t_{k-1}, agno_estimator.estimator_node), so a live node pairs every sample as it arrives, with
  no control_timeout wait, and read_bag_run (evaluation.inputs_applied) gives row k its u[k] back. None is written
  for row 0 (no previous stamp), for a row whose stamp does not step forward (a re-send, which the node ignores, or
  a restart, whose first update takes the hover input), nor for the rows before the log's first input
  (run.control_t[k] NaN: the node withholds them after control_timeout, as evaluate does). The log's own control
  stamps (run.control_t) are not kept: replayed, every control is one sample step old, so a row whose logged control
  was older than max_control_age (withheld offline from the log: withheld_stale_control) is estimated from the bag.
* ``<ns>/rotor_input`` sensor_msgs/JointState (``rotor_speeds`` given): the vehicle's rotor names, ``velocity`` in
  rad/s, as the estimator's control_source rotor_speeds reads it.
* ``/clock`` rosgraph_msgs/Clock at each odometry stamp (nodes with use_sim_time follow the log's time).

Each message's bag (receive) time is its stamp (the running maximum, as a recorder's clock never goes back: a log
whose stamps step back is played in its own row order), so playback keeps the log's timing; a control is placed
after the odometry before its row. Rows with NaN are written as they are (a real stream carries them; the nodes
refuse them). Phases and sources have no topic: they are not written.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from agno_estimator.conversions import input_to_control, stamp_from_ns
from agno_estimator.runtime import STATE_QOS
from agno_msgs_free_pkg.evaluation import FlightLog
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from .bagfile import CheckpointWriter
from .conversions import clock_msg, odometry_msg, qos_to_bag
from .plant_sim import CLOCK_QOS

ODOMETRY, WRENCH, JOINTS, CLOCK = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/WrenchStamped",
                                   "sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock")
CLOCK_TOPIC = "/clock"
_NS = 1_000_000_000


def stamps_ns(t: np.ndarray, what: str) -> list[int]:
    """Float seconds -> integer nanoseconds (rounded, as conversions.stamp_from_seconds); ValueError naming the first
    row before time 0 (a ROS stamp cannot be negative)."""
    t = np.asarray(t, dtype=float)
    negative = t < 0
    if negative.any():
        row = int(np.argmax(negative))
        raise ValueError(f"{what}: row {row} at t = {float(t[row])} s is before time 0 (ROS stamps are >= 0)")
    return [round(x * _NS) for x in t.tolist()]


def control_rows(t_ns: Sequence[int], control_t: np.ndarray | None) -> list[int]:
    """The rows k whose u[k] is written as a control stamped t_ns[k-1] (module docstring): k >= 1, stamp stepping
    forward (t_ns[k] > t_ns[k-1]), a control in force (control_t[k] finite; every row without control_t)."""
    in_force = np.ones(len(t_ns), dtype=bool) if control_t is None else np.isfinite(control_t)
    return [k for k in range(1, len(t_ns)) if t_ns[k] > t_ns[k - 1] and in_force[k]]


def rotor_speed_msg(stamp_ns: int, names: Sequence[str], speeds) -> JointState:
    """sensor_msgs/JointState of rotor speeds (rad/s) by rotor name, header.stamp = when they were measured."""
    msg = JointState(name=list(names), velocity=[float(w) for w in speeds])
    msg.header.stamp = stamp_from_ns(stamp_ns)
    return msg


def write_flight_bag(log: FlightLog, out_dir: Path | str, storage: str = "mcap", *, namespace: str = "/agno",
                     rotor_speeds: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, int]:
    """Write ``log`` as a new rosbag2 bag (version 9, ``storage`` mcap or sqlite3) at ``out_dir``; see the module
    docstring. ``rotor_speeds``: optional (stamps s (M,), speeds rad/s (M, n) in the order of log.vehicle's rotors).
    Returns the message count per topic. ValueError for a stamp before time 0 (naming the row) or rotor speeds of
    the wrong shape; the bag is not created then."""
    run = log.run
    ns = namespace.rstrip("/")
    t_ns = stamps_ns(run.t, f"{run.name}: odometry")
    # Bag (receive) times never go back, as a recorder's clock: a log whose stamps step back (a restart) is
    # replayed in its own row order with its stamps as logged.
    bag_ns = np.maximum.accumulate(t_ns).tolist()
    queue = []  # (bag time, 0 = log row / 1 = rotor sample, row, order within the row, topic, message)
    for k, (stamp, eta, eta_dot) in enumerate(zip(t_ns, run.eta, run.eta_dot)):
        queue.append((bag_ns[k], 0, k, 0, f"{ns}/odom", odometry_msg(stamp, eta, eta_dot)))
        queue.append((bag_ns[k], 0, k, 1, CLOCK_TOPIC, clock_msg(stamp)))
    for k in control_rows(t_ns, run.control_t):
        # after odometry k-1 (a controller answers an odometry once it has it), so before odometry k
        queue.append((bag_ns[k - 1], 0, k - 1, 2, f"{ns}/control", input_to_control(stamp_from_ns(t_ns[k - 1]),
                                                                                     run.u[k])))
    if rotor_speeds is not None:
        rotor_t, speeds = np.asarray(rotor_speeds[0], dtype=float), np.asarray(rotor_speeds[1], dtype=float)
        names = [r.name for r in log.vehicle.rotors]
        if rotor_t.ndim != 1 or speeds.shape != (rotor_t.shape[0], len(names)):
            raise ValueError(f"{run.name}: rotor_speeds must be stamps (M,) and speeds (M, {len(names)}) for the "
                             f"rotors {names}, got shapes {rotor_t.shape} and {speeds.shape}")
        rotor_ns = stamps_ns(rotor_t, f"{run.name}: rotor_speeds")
        queue += [(bag, 1, j, 0, f"{ns}/rotor_input", rotor_speed_msg(stamp, names, w))
                  for j, (bag, stamp, w) in enumerate(zip(np.maximum.accumulate(rotor_ns).tolist(), rotor_ns, speeds))]
    queue.sort(key=lambda item: item[:4])
    types = {f"{ns}/odom": ODOMETRY, CLOCK_TOPIC: CLOCK, f"{ns}/control": WRENCH, f"{ns}/rotor_input": JOINTS}
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts = dict.fromkeys((item[4] for item in queue), 0)
    writer = CheckpointWriter(out_dir, storage)
    with writer:
        connections = {
            topic: writer.add_connection(topic, types[topic], typestore=typestore, offered_qos_profiles=[
                qos_to_bag(CLOCK_QOS if topic == CLOCK_TOPIC else STATE_QOS)]) for topic in counts}
        for bag_time, _, _, _, topic, msg in queue:
            writer.write(connections[topic], bag_time, serialize_message(msg))
            counts[topic] += 1
    return counts
