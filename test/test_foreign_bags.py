"""Foreign rosbag2 bags (agno_sim_node.foreign): bags recorded beside MAVROS and PX4, written here with the real
mavros_msgs / px4_msgs definitions (test/data/msgs) embedded as rosbag2 embeds them, read back by a typestore that
has never seen those packages (neither is installed). Numbers are checked against hand-derived values."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from agno_msgs_free_pkg.vehicles import load_vehicle
from agno_sim_node.bag import main as agno_bag
from agno_sim_node.foreign import (
    bag_source,
    bag_typestore,
    esc_input,
    find_topic,
    read_foreign_bag,
    uorb_table,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

MSGS = Path(__file__).parent / "data" / "msgs"
SHARE = Path(sys.prefix) / "share"  # the installed ROS 2 Jazzy interfaces (std_msgs, builtin_interfaces, ...)
FOREIGN = ("px4_msgs", "mavros_msgs")
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
NS = 1_000_000_000
X500 = load_vehicle("x500")
K_F, MOMENT_RATIO, ARM = 8.54858e-06, 0.016, 0.174  # x500.yaml: motorConstant, momentConstant, arm (m)
# x500 rotors (FLU x, y, spin): rotor_0 (+, -, ccw), rotor_1 (-, +, ccw), rotor_2 (+, +, cw), rotor_3 (-, -, cw).
ROTOR_XY_SPIN = ((ARM, -ARM, 1), (-ARM, ARM, 1), (ARM, ARM, -1), (-ARM, -ARM, -1))


# --------------------------------------------------------------------------- writing bags as rosbag2 does

def msg_file(msgtype: str) -> Path:
    pkg, _, name = msgtype.split("/")
    return (MSGS if pkg in FOREIGN else SHARE) / pkg / "msg" / f"{name}.msg"


def writer_store():
    """The recording side: Jazzy plus the real px4_msgs / mavros_msgs definitions."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(MSGS.glob("*/msg/*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{path.parts[-3]}/msg/{path.stem}"))
    store.register(types)
    return store


STORE = writer_store()


def dependencies(msgtype: str) -> list[str]:
    """Every type msgtype nests, depth first, each once."""
    out: list[str] = []

    def walk(name: str) -> None:
        for _, (kind, spec) in STORE.fielddefs[name][1]:
            if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                kind, spec = spec[0]
            if kind == Nodetype.NAME and spec not in out:
                out.append(spec)
                walk(spec)

    walk(msgtype)
    return out


def ros2msg(msgtype: str, with_dependencies: bool = True) -> str:
    """rosbag2's complete ros2msg definition: the type's .msg text, then each dependency after a line of 80 '='
    and 'MSG: pkg/msg/Name' (ros2/rosbag2 docs/message_definition_encoding.md)."""
    text = msg_file(msgtype).read_text()
    for dep in dependencies(msgtype) if with_dependencies else ():
        text = text.rstrip("\n") + "\n" + "=" * 80 + f"\nMSG: {dep}\n" + msg_file(dep).read_text()
    return text


def write_bag(path: Path, storage: str, messages, definitions=None) -> None:
    """messages: (topic, msgtype, receive time ns, message object); definitions: {topic: msgdef text} overrides."""
    definitions = definitions or {}
    writer = Writer(path, version=9, storage_plugin=STORAGES[storage])
    with writer:
        conns = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, msgdef=definitions.get(topic, ros2msg(msgtype)),
                                                     rihs01=STORE.hash_rihs01(msgtype))
        for topic, msgtype, time_ns, msg in messages:
            writer.write(conns[topic], time_ns, STORE.serialize_cdr(msg, msgtype))


def make(msgtype: str, **fields):
    return STORE.types[msgtype](**fields)


def header(ns: int, frame_id: str = ""):
    return make("std_msgs/msg/Header", stamp=make("builtin_interfaces/msg/Time", sec=ns // NS, nanosec=ns % NS),
                frame_id=frame_id)


def vector(x, y, z):
    return make("geometry_msgs/msg/Vector3", x=x, y=y, z=z)


def odometry(ns: int, position, q_xyzw, linear, angular):
    pose = make("geometry_msgs/msg/Pose", position=make("geometry_msgs/msg/Point", x=position[0], y=position[1],
                                                        z=position[2]),
                orientation=make("geometry_msgs/msg/Quaternion", x=q_xyzw[0], y=q_xyzw[1], z=q_xyzw[2], w=q_xyzw[3]))
    twist = make("geometry_msgs/msg/Twist", linear=vector(*linear), angular=vector(*angular))
    return make("nav_msgs/msg/Odometry", header=header(ns, "map"), child_frame_id="base_link",
                pose=make("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)),
                twist=make("geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)))


def esc_status(ns: int, rpms):
    items = [make("mavros_msgs/msg/ESCStatusItem", header=header(ns), rpm=int(r), voltage=16.0, current=2.0)
             for r in rpms]
    return make("mavros_msgs/msg/ESCStatus", header=header(ns), esc_status=items)


def state(ns: int, armed: bool):
    return make("mavros_msgs/msg/State", header=header(ns), connected=True, armed=armed, guided=True,
                manual_input=False, mode="OFFBOARD", system_status=4)


def extended_state(ns: int, landed_state: int):
    return make("mavros_msgs/msg/ExtendedState", header=header(ns), vtol_state=0, landed_state=landed_state)


def actuator_control(ns: int, group: int, controls):
    return make("mavros_msgs/msg/ActuatorControl", header=header(ns), group_mix=group,
                controls=np.array(controls, dtype=np.float32))


def hand_esc_wrench(rpms) -> np.ndarray:
    """[T, tau] of x500 rotor speeds by hand: w = 2 pi |rpm| / 60, f = k_f w^2."""
    return hand_wrench([K_F * (2 * math.pi * r / 60) ** 2 for r in rpms])


def hand_wrench(f) -> np.ndarray:
    """[T, tau FLU] of x500 rotor thrusts f (N) by hand: T = sum f, tau = sum (y f, -x f, -spin k_m/k_f f)."""
    return np.array([sum(f), sum(y * fi for (_, y, _), fi in zip(ROTOR_XY_SPIN, f)),
                     sum(-x * fi for (x, _, _), fi in zip(ROTOR_XY_SPIN, f)),
                     sum(-s * MOMENT_RATIO * fi for (_, _, s), fi in zip(ROTOR_XY_SPIN, f))])


# --------------------------------------------------------------------------- the reading side knows neither package

def test_neither_package_is_installed_nor_in_the_jazzy_store():
    assert importlib.util.find_spec("px4_msgs") is None and importlib.util.find_spec("mavros_msgs") is None
    jazzy = get_typestore(Stores.ROS2_JAZZY).fielddefs
    assert not [t for t in jazzy if t.startswith(FOREIGN)]


def test_the_embedded_definition_is_rosbag2s_ros2msg_text():
    text = ros2msg("mavros_msgs/msg/ESCStatus")
    assert text.startswith("# ESCStatus.msg")
    assert [line for line in text.splitlines() if line.startswith("MSG: ")] == [
        "MSG: std_msgs/msg/Header", "MSG: builtin_interfaces/msg/Time", "MSG: mavros_msgs/msg/ESCStatusItem"]


# --------------------------------------------------------------------------- MAVROS

T0 = 1_700_000_000 * NS  # ROS time (ns) of the first odometry
DT = 20_000_000  # 50 Hz
N = 12
ESC_LOW, ESC_HIGH = (4000, 4100, 4200, 4300), (9000, 9100, 9200, 9300)
NAN_ROW = 4
Q_YAW90 = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))  # x y z w: level, facing +y (ENU north)


def mavros_messages(prefix: str = "/uav1"):
    """A 50-Hz MAVROS run: odometry (row NAN_ROW has a NaN position), ESC telemetry 10 ms before each odometry
    (low rpm before sample 6, lift-off rpm from it), disarmed until sample 2, landed_state ON_GROUND until sample 6,
    IN_AIR from it. Receive times lag the header stamps by 3 ms."""
    out = []
    lag = 3_000_000
    out.append((f"{prefix}/mavros/state", "mavros_msgs/msg/State", T0 - NS + lag, state(T0 - NS, False)))
    out.append((f"{prefix}/mavros/extended_state", "mavros_msgs/msg/ExtendedState", T0 - NS + lag,
                extended_state(T0 - NS, 1)))
    for k in range(N):
        t = T0 + k * DT
        if k == 2:
            out.append((f"{prefix}/mavros/state", "mavros_msgs/msg/State", t + lag, state(t, True)))
        if k == 6:
            out.append((f"{prefix}/mavros/extended_state", "mavros_msgs/msg/ExtendedState", t + lag,
                        extended_state(t, 2)))
        if k >= 1:
            out.append((f"{prefix}/mavros/esc_status/status", "mavros_msgs/msg/ESCStatus", t - DT // 2 + lag,
                        esc_status(t - DT // 2, ESC_HIGH if k >= 6 else ESC_LOW)))
        z = float("nan") if k == NAN_ROW else 3.0 + 0.1 * k
        out.append((f"{prefix}/mavros/local_position/odom", "nav_msgs/msg/Odometry", t + lag,
                    odometry(t, (1.0, 2.0, z), Q_YAW90, (1.0, 0.0, 0.5), (0.0, 0.0, 0.5))))
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_mavros_bag_reads_without_mavros_msgs(tmp_path, storage):
    write_bag(tmp_path / "bag", storage, mavros_messages())
    log = read_foreign_bag(tmp_path / "bag", "mavros", X500)
    run = log.run
    # Header stamps (not the receive times, 3 ms later), from the whole second T0 at or before the first sample;
    # the NaN row is dropped, as the estimator node (and our own bags' reader) drops it.
    good = [k for k in range(N) if k != NAN_ROW]
    t = DT * np.arange(N) / NS
    np.testing.assert_array_equal(run.t, t[good])
    assert dict(run.sources)["time"] == f"s = (header stamp - {T0} ns) * 1e-9: seconds from {T0 // NS} s of ROS time"
    # ENU pose as MAVROS gives it; body velocity (1, 0, 0.5) at yaw 90 deg is world (0, 1, 0.5); body rate z 0.5
    # at level attitude is psi_dot 0.5.
    np.testing.assert_allclose(run.eta, [[1.0, 2.0, 3.0 + 0.1 * k, 0.0, 0.0, math.pi / 2] for k in good],
                               atol=1e-12)
    np.testing.assert_allclose(run.eta_dot, [[0.0, 1.0, 0.5, 0.0, 0.0, 0.5]] * len(good), atol=1e-12)
    # u[k]: the ESC sample 10 ms before odometry k (the latest stamped before t_k); hover m g before the first.
    np.testing.assert_allclose(run.u[0], [2.0643077 * 9.81, 0.0, 0.0, 0.0], rtol=1e-12)
    for row, k in enumerate(good[1:], start=1):
        np.testing.assert_allclose(run.u[row], hand_esc_wrench(ESC_HIGH if k >= 6 else ESC_LOW), rtol=1e-12,
                                   atol=1e-15)
    assert run.u[good.index(6), 0] == pytest.approx(sum(K_F * (2 * math.pi * r / 60) ** 2 for r in ESC_HIGH))
    # The stamp of each row's control (the node's control-age rule): 10 ms before the sample, none for row 0.
    assert math.isnan(run.control_t[0])
    np.testing.assert_allclose(run.control_t[1:], t[good[1:]] - 0.01, rtol=0, atol=1e-6)
    # Flags: disarmed 0-1, armed on the ground 2-5, in the air from 6 (the thrust lifts there too).
    end = t[-1] + DT / NS
    expected = ((t[0], t[2], "disarmed"), (t[2], t[6], "on_ground"), (t[6], end, "airborne"))
    for phases in (log.flag_phases, run.phases):
        assert [p[2] for p in phases] == [p[2] for p in expected]
        np.testing.assert_allclose([p[:2] for p in phases], [p[:2] for p in expected], rtol=0, atol=1e-6)
    sources = dict(run.sources)
    assert "header stamps" in sources["odometry"]
    assert "refused at conversion (dropped, as the estimator node refuses it): 1 odometry_non_finite" in sources[
        "odometry"]
    assert "frame map / child base_link" in sources["odometry"]
    assert sources["input"].startswith("/uav1/mavros/esc_status/status ESC |rpm|")
    assert log.vehicle is X500


def test_mavros_zero_header_stamps_fall_back_to_the_receive_time(tmp_path):
    messages = []
    for k in range(5):
        msg = odometry(0, (1.0, 2.0, 3.0), Q_YAW90, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        messages.append(("/mavros/local_position/odom", "nav_msgs/msg/Odometry", T0 + k * DT, msg))
        messages.append(("/mavros/esc_status/status", "mavros_msgs/msg/ESCStatus", T0 + k * DT - 1000,
                         esc_status(T0 + k * DT - 1000, ESC_LOW)))
    write_bag(tmp_path / "bag", "mcap", messages)
    run = read_foreign_bag(tmp_path / "bag", "mavros", "x500").run
    # Receive times; the first ESC message (1 us before the first odometry) sets the origin's second, T0 - 1 s.
    np.testing.assert_allclose(run.t, 1.0 + DT * np.arange(5) / NS, rtol=0, atol=1e-12)
    assert "bag receive times (5 of 5 header stamps are zero)" in dict(run.sources)["odometry"]
    assert run.phases == () and "no mavros/state" in dict(run.sources)["phases"]


def test_mavros_actuator_control_group_0_goes_through_px4s_mixer(tmp_path):
    controls = [0.1, -0.05, 0.02, 0.5, 0.0, 0.0, 0.0, 0.0]  # roll, pitch, yaw (FRD), collective
    messages = []
    for k in range(4):
        t = T0 + k * DT
        messages.append(("/mavros/target_actuator_control", "mavros_msgs/msg/ActuatorControl", t - 1000,
                         actuator_control(t - 1000, 0, controls)))
        messages.append(("/mavros/target_actuator_control", "mavros_msgs/msg/ActuatorControl", t - 500,
                         actuator_control(t - 500, 2, [1.0] * 8)))  # payload group: not an input
        messages.append(("/mavros/local_position/odom", "nav_msgs/msg/Odometry", t,
                         odometry(t, (0.0, 0.0, 1.0), Q_YAW90, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))))
    write_bag(tmp_path / "bag", "sqlite3", messages)
    run = read_foreign_bag(tmp_path / "bag", "mavros", X500).run
    # PX4's quad-X mix by hand: motor i's relative thrust c_i = collective + 0.7071 (roll sign: +1 on the left,
    # FLU y > 0) roll + 0.7071 (pitch sign: +1 in front) pitch + (yaw sign: +1 for CCW) yaw, no saturation here;
    # thrust c_i * 8.54858 N (k_f 1000^2).
    s = math.sqrt(0.5)
    c = [0.5 + s * (math.copysign(1, y) * 0.1 + math.copysign(1, x) * -0.05) + spin * 0.02
         for x, y, spin in ROTOR_XY_SPIN]
    hand = hand_wrench([ci * K_F * 1000.0 ** 2 for ci in c])
    np.testing.assert_allclose(run.u, [hand] * 4, rtol=1e-6, atol=1e-9)  # controls are float32
    assert hand[1] > 0 and hand[2] > 0 and hand[3] < 0  # FRD roll +, pitch - (nose down), yaw + -> FLU +, +, -
    assert "group 0" in dict(run.sources)["input"]


def test_esc_input_refuses_what_it_cannot_map():
    assert np.isnan(esc_input(X500, [5000, 5000, 5000])).all()  # fewer ESCs than rotors
    np.testing.assert_allclose(esc_input(X500, [5000, -5000, 5000, 5000]), hand_esc_wrench([5000] * 4),
                               atol=1e-12)  # |rpm|: the vehicle's spin gives the direction
    np.testing.assert_allclose(esc_input(X500, [6000] * 4 + [9999] * 4), hand_esc_wrench([6000] * 4),
                               atol=1e-12)  # extra ESCs ignored


def test_errors_name_the_bag_topics_and_the_missing_definitions(tmp_path):
    write_bag(tmp_path / "no_odom", "mcap", [m for m in mavros_messages("") if "odom" not in m[0]])
    with pytest.raises(ValueError, match=r"no MAVROS odometry topic .*the bag's topics: \['/mavros/esc_status/status'"):
        read_foreign_bag(tmp_path / "no_odom", "mavros", X500)
    # ESCStatus embedded without its dependencies: ESCStatusItem is defined nowhere.
    write_bag(tmp_path / "partial", "mcap", mavros_messages(""),
              {"/mavros/esc_status/status": ros2msg("mavros_msgs/msg/ESCStatus", with_dependencies=False)})
    with pytest.raises(ValueError, match=r"topic /mavros/esc_status/status \(mavros_msgs/msg/ESCStatus\): the bag "
                                         r"carries no definition of mavros_msgs/msg/ESCStatusItem, which it needs"):
        read_foreign_bag(tmp_path / "partial", "mavros", X500)
    # No definition at all (an empty schema).
    write_bag(tmp_path / "none", "sqlite3", mavros_messages(""), {"/mavros/state": ""})
    with pytest.raises(ValueError, match=r"topic /mavros/state \(mavros_msgs/msg/State\): the bag carries no "
                                         r"definition of it"):
        read_foreign_bag(tmp_path / "none", "mavros", X500)
    write_bag(tmp_path / "two", "mcap", mavros_messages("/uav1") + mavros_messages("/uav2"))
    with pytest.raises(ValueError, match="topics in 2 namespaces end in mavros/local_position/odom"):
        read_foreign_bag(tmp_path / "two", "mavros", X500)
    assert len(read_foreign_bag(tmp_path / "two", "mavros", X500, namespace="/uav2").run.t) == N - 1  # NaN row
    with pytest.raises(ValueError, match="source must be one of"):
        read_foreign_bag(tmp_path / "two", "ardupilot", X500)


def test_bag_typestore_deserializes_every_embedded_type(tmp_path):
    write_bag(tmp_path / "bag", "mcap", mavros_messages())
    with Reader(tmp_path / "bag") as reader:
        store = bag_typestore(reader, [c.topic for c in reader.connections])
        msgs = {c.topic: store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()}
    assert msgs["/uav1/mavros/esc_status/status"].esc_status[3].rpm == ESC_HIGH[3]
    assert msgs["/uav1/mavros/extended_state"].landed_state == 2
    assert store.types["mavros_msgs/msg/ExtendedState"].LANDED_STATE_IN_AIR == 2  # constants came along


def test_a_standard_type_the_bag_defines_otherwise_is_read_with_the_bags_definition(tmp_path):
    """A Header with a ROS 1 style seq field (as a bridge of another distribution might record it)."""
    header_text = "uint32 seq\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    text = ("std_msgs/Header header\nfloat64 value\n" + "=" * 80 + "\nMSG: std_msgs/msg/Header\n" + header_text
            + "=" * 80 + "\nMSG: builtin_interfaces/msg/Time\nint32 sec\nuint32 nanosec\n")
    other = get_typestore(Stores.EMPTY)
    other.register(get_types_from_msg(text, "my_msgs/msg/Ping"))
    time = other.types["builtin_interfaces/msg/Time"](sec=5, nanosec=7)
    ping = other.types["my_msgs/msg/Ping"](header=other.types["std_msgs/msg/Header"](seq=42, stamp=time,
                                                                                    frame_id="f"), value=2.5)
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        conn = writer.add_connection("/ping", "my_msgs/msg/Ping", msgdef=text, rihs01=other.hash_rihs01(
            "my_msgs/msg/Ping"))
        writer.write(conn, 1, other.serialize_cdr(ping, "my_msgs/msg/Ping"))
    with Reader(tmp_path / "bag") as reader:
        store = bag_typestore(reader, ["/ping"])
        ((c, _, raw),) = list(reader.messages())
        msg = store.deserialize_cdr(raw, c.msgtype)
    assert (msg.header.seq, msg.header.stamp.sec, msg.header.frame_id, msg.value) == (42, 5, "f", 2.5)
    assert "nav_msgs/msg/Odometry" in store.fielddefs  # the other standard types are still there


def test_find_topic_matches_endings_namespaces_and_px4_versions():
    topics = ["/fmu/out/vehicle_status", "/fmu/out/vehicle_status_v1", "/fmu/out/vehicle_status_v4",
              "/fmu/out/vehicle_status_other", "/x/mavros/target_actuator_control"]
    assert find_topic(topics, ["fmu/out/vehicle_status"], versioned=True) == "/fmu/out/vehicle_status_v4"
    assert find_topic(topics, ["fmu/out/vehicle_status"]) == "/fmu/out/vehicle_status"
    assert find_topic(topics, ["mavros/actuator_control"]) is None  # not a suffix after '/'
    assert find_topic(topics, ["mavros/target_actuator_control"], namespace="/y") is None


# --------------------------------------------------------------------------- PX4

def px4_odometry(us: int, position_ned, q_wxyz, velocity_ned, angular_frd):
    f32 = np.float32
    return make("px4_msgs/msg/VehicleOdometry", timestamp=us + 500, timestamp_sample=us, pose_frame=1,
                position=np.array(position_ned, dtype=f32), q=np.array(q_wxyz, dtype=f32), velocity_frame=1,
                velocity=np.array(velocity_ned, dtype=f32), angular_velocity=np.array(angular_frd, dtype=f32),
                position_variance=np.zeros(3, f32), orientation_variance=np.zeros(3, f32),
                velocity_variance=np.zeros(3, f32), reset_counter=0, quality=0)


def px4_esc_status(us: int, rpms):
    reports = [make("px4_msgs/msg/EscReport", timestamp=us, esc_errorcount=0, esc_rpm=int(r), esc_voltage=16.0,
                    esc_current=2.0, esc_temperature=30.0, motor_temperature=0, esc_state=0,
                    actuator_function=101 + i, failures=0, esc_power=50)
               for i, r in enumerate(list(rpms) + [0] * (12 - len(rpms)))]
    return make("px4_msgs/msg/EscStatus", timestamp=us, counter=1, esc_count=len(rpms), esc_connectiontype=5,
                esc_online_flags=(1 << len(rpms)) - 1, esc_armed_flags=(1 << len(rpms)) - 1, esc=reports)


def test_uorb_table_flattens_as_pyulog_names_ulog_fields():
    raws = [STORE.serialize_cdr(px4_esc_status(1000 * k, [5000 + k, 6000, 7000, 8000]), "px4_msgs/msg/EscStatus")
            for k in range(3)]
    table = uorb_table(STORE, "px4_msgs/msg/EscStatus", raws)
    np.testing.assert_array_equal(table["esc[0].esc_rpm"], [5000, 5001, 5002])
    assert table["esc[0].esc_rpm"].dtype == np.int32 and table["timestamp"].dtype == np.uint64
    assert table["esc[11].actuator_function"].tolist() == [112] * 3
    assert list(table)[:6] == ["timestamp", "counter", "esc_count", "esc_connectiontype", "esc_online_flags",
                               "esc_armed_flags"]
    odometry_table = uorb_table(STORE, "px4_msgs/msg/VehicleOdometry", [STORE.serialize_cdr(
        px4_odometry(7, (1, 2, -3), (1, 0, 0, 0), (1, 0, 0), (0, 0, 0.2)), "px4_msgs/msg/VehicleOdometry")])
    assert [odometry_table[f"position[{i}]"][0] for i in range(3)] == [1.0, 2.0, -3.0]
    assert odometry_table["timestamp_sample"].tolist() == [7] and odometry_table["q[0]"].dtype == np.float32


_NUMPY = {"bool": np.bool_, "float32": np.float32, "float64": np.float64, "int8": np.int8, "uint8": np.uint8,
          "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
          "uint64": np.uint64}


def make_default(msgtype: str, **fields):
    """A message with every field zero (False, "", empty) except those given."""
    values = {}
    for name, (kind, spec) in STORE.fielddefs[msgtype][1]:
        if name in fields:
            values[name] = fields[name]
        elif kind == Nodetype.BASE:
            values[name] = "" if spec[0] == "string" else False if spec[0] == "bool" else 0
        elif kind == Nodetype.NAME:
            values[name] = make_default(spec)
        elif kind == Nodetype.ARRAY:
            (sub_kind, sub_spec), length = spec
            values[name] = (np.zeros(length, dtype=_NUMPY[sub_spec[0]]) if sub_kind == Nodetype.BASE
                            else [make_default(sub_spec) for _ in range(length)])
        else:
            values[name] = []
    return make(msgtype, **values)


US0, DT_US, N_PX4 = 10_000_000, 20_000, 12  # PX4 boot time of the first odometry sample (us), 50 Hz
MOTORS = (0.40, 0.45, 0.50, 0.55)  # actuator_motors control[0..3]: relative thrust


def px4_messages(stamped: bool = True, bridge: str = "/fmu/out/{}"):
    """A 50-Hz PX4 run through the uXRCE-DDS bridge: vehicle_odometry (NED (1, 2, -3) facing north, flying north
    at 1 m/s, yaw rate 0.2 rad/s FRD), ESC rpm and actuator_motors 5 ms before each sample, vehicle_status_v4
    (message version 4) armed from sample 3, the land detector's landed until sample 6. Receive times: 1.7e9 s of
    ROS time + PX4 time + 2 ms. ``stamped`` False: every PX4 stamp zero (a bridge that fills none). ``bridge``:
    the ROS 2 name of a uORB topic (a namespace, or PX4 <= 1.13's microRTPS /fmu/{}/out)."""
    f32, out = np.float32, []

    def stamp(us: int) -> int:
        return us if stamped else 0

    def add(topic, msgtype, us, msg):
        out.append((bridge.format(topic), msgtype, T0 + us * 1000 + 2_000_000, msg))

    add("vehicle_status_v4", "px4_msgs/msg/VehicleStatus", US0 - 1000,
        make_default("px4_msgs/msg/VehicleStatus", timestamp=stamp(US0 - 1000), arming_state=1))
    add("vehicle_land_detected", "px4_msgs/msg/VehicleLandDetected", US0 - 1000,
        make_default("px4_msgs/msg/VehicleLandDetected", timestamp=stamp(US0 - 1000), landed=True))
    for k in range(N_PX4):
        us = US0 + k * DT_US
        if k == 3:
            add("vehicle_status_v4", "px4_msgs/msg/VehicleStatus", us,
                make_default("px4_msgs/msg/VehicleStatus", timestamp=stamp(us), arming_state=2))
        if k == 6:
            add("vehicle_land_detected", "px4_msgs/msg/VehicleLandDetected", us,
                make_default("px4_msgs/msg/VehicleLandDetected", timestamp=stamp(us), landed=False))
        add("esc_status", "px4_msgs/msg/EscStatus", us - 5000, px4_esc_status(stamp(us - 5000), ESC_LOW))
        add("actuator_motors", "px4_msgs/msg/ActuatorMotors", us - 5000,
            make_default("px4_msgs/msg/ActuatorMotors", timestamp=stamp(us - 5000), timestamp_sample=stamp(us - 6000),
                         control=np.array(list(MOTORS) + [np.nan] * 8, dtype=f32)))
        msg = px4_odometry(us, (1, 2, -3), (1, 0, 0, 0), (1, 0, 0), (0, 0, 0.2))
        if not stamped:
            msg = make_default("px4_msgs/msg/VehicleOdometry", **{**msg.__dict__, "timestamp": 0,
                                                                  "timestamp_sample": 0})
        add("vehicle_odometry", "px4_msgs/msg/VehicleOdometry", us, msg)
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_px4_bag_reads_without_px4_msgs(tmp_path, storage):
    write_bag(tmp_path / "bag", storage, px4_messages())
    log = read_foreign_bag(tmp_path / "bag", "px4", X500, "esc_rpm")
    run = log.run
    # timestamp_sample (PX4 boot time, the first at 10 s), from the whole second before the earliest stamp (9.999 s).
    t = (US0 - 9_000_000 + DT_US * np.arange(N_PX4)) * 1e-6
    np.testing.assert_allclose(run.t, t, rtol=0, atol=1e-12)
    # NED (1, 2, -3) is ENU (2, 1, 3); FRD facing north is FLU yawed +90 deg; 1 m/s north is ENU +y; a yaw rate
    # of 0.2 rad/s about FRD z (down) is -0.2 about FLU z.
    np.testing.assert_allclose(run.eta, [[2.0, 1.0, 3.0, 0.0, 0.0, math.pi / 2]] * N_PX4, atol=1e-7)
    np.testing.assert_allclose(run.eta_dot, [[0.0, 1.0, 0.0, 0.0, 0.0, -0.2]] * N_PX4, atol=1e-7)
    # ESC rpm R per rotor: k_f (2 pi R / 60)^2; the first sample's ESC message precedes it by 5 ms too.
    np.testing.assert_allclose(run.u, [hand_esc_wrench(ESC_LOW)] * N_PX4, rtol=1e-12, atol=1e-15)
    assert [p[2] for p in log.flag_phases] == ["disarmed", "on_ground", "airborne"]
    np.testing.assert_allclose([p[0] for p in log.flag_phases], t[[0, 3, 6]], rtol=0, atol=1e-9)
    sources = dict(run.sources)
    assert "/fmu/out/vehicle_status_v4 (px4_msgs/msg/VehicleStatus)" in sources["bag"]
    assert "stamps: the messages' own" in sources["bag"] and sources["parameters"].startswith("none: a rosbag2")
    motors = read_foreign_bag(tmp_path / "bag", "px4", X500, "actuator_motors").run
    thrusts = [float(np.float32(c)) * K_F * 1000.0 ** 2 for c in MOTORS]  # the controls travel as float32
    np.testing.assert_allclose(motors.u, [hand_wrench(thrusts)] * N_PX4, rtol=1e-12, atol=1e-12)


def test_px4_stamps_missing_everywhere_fall_back_to_the_receive_times(tmp_path):
    write_bag(tmp_path / "bag", "mcap", px4_messages(stamped=False))
    run = read_foreign_bag(tmp_path / "bag", "px4", X500, "esc_rpm").run
    # Receive times: T0 + PX4 time + 2 ms, from the whole second before the earliest (the first ESC message, at
    # T0 + 9.995 s + 2 ms).
    receive_us = (US0 + DT_US * np.arange(N_PX4)) + 2_000
    np.testing.assert_allclose(run.t, (receive_us - 9_000_000) * 1e-6, rtol=0, atol=1e-12)
    assert "the bag's receive times on every topic" in dict(run.sources)["bag"]
    np.testing.assert_allclose(run.u, [hand_esc_wrench(ESC_LOW)] * N_PX4, rtol=1e-12, atol=1e-15)


def test_px4_errors_list_the_bag_topics(tmp_path):
    write_bag(tmp_path / "mavros", "mcap", mavros_messages(""))
    with pytest.raises(ValueError, match=r"no PX4 topic .*the bag's topics: \['/mavros/esc_status/status'"):
        read_foreign_bag(tmp_path / "mavros", "px4", X500)
    write_bag(tmp_path / "no_odom", "mcap", [m for m in px4_messages() if "odometry" not in m[0]])
    with pytest.raises(ValueError, match=r"no odometry.*the bag's topics: \['/fmu/out/actuator_motors'"):
        read_foreign_bag(tmp_path / "no_odom", "px4", X500)


# --------------------------------------------------------------------------- agno-bag eval tells them apart

def test_bag_source_knows_px4_and_mavros_names_in_any_namespace():
    assert bag_source(["/fmu/out/vehicle_odometry"]) == "px4"
    assert bag_source(["/uav1/fmu/out/vehicle_local_position", "/uav1/fmu/out/vehicle_attitude"]) == "px4"
    assert bag_source(["/fmu/out/vehicle_status_v4"]) == "px4"  # a PX4 >= 1.16 message version
    assert bag_source(["/fmu/vehicle_odometry/out"]) == "px4"  # microRTPS, PX4 <= 1.13
    assert bag_source(["/uav1/fmu/out/vehicle_odometry", "/uav2/fmu/out/vehicle_odometry"]) == "px4"  # 2 vehicles
    assert bag_source(["/uav2/mavros/local_position/odom", "/uav2/mavros/state"]) == "mavros"
    assert bag_source(["/mavros/esc_status/status"]) == "mavros"
    assert bag_source(["/agno/odom", "/agno/control", "/fmu/out/no_such_topic", "/x/mavros_local"]) is None


@pytest.mark.parametrize("bridge", ["/uav1/fmu/out/{}", "/uav1/fmu/{}/out"], ids=["namespaced", "microRTPS"])
def test_eval_reads_a_namespaced_px4_bag_by_its_topics(tmp_path, capsys, bridge):
    write_bag(tmp_path / "bag", "mcap", px4_messages(bridge=bridge))
    assert agno_bag(["eval", str(tmp_path / "bag"), "--vehicle", "x500", "--estimators", "agno", "--no-figures",
                     "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert f"bag: {tmp_path / 'bag'}: {bridge.format('vehicle_odometry')} (px4_msgs/msg/VehicleOdometry)" in text
    assert "input: actuator_motors:" in text and "vehicle x500 (2.06431 kg)" in text
    t = (US0 - 9_000_000 + DT_US * np.arange(N_PX4)) * 1e-6  # timestamp_sample, as read_foreign_bag reads it
    np.testing.assert_allclose(np.load(tmp_path / "out" / "log.npz")["t"], t, rtol=0, atol=1e-12)


def test_eval_reads_a_mavros_bag_and_prints_the_refused_odometry(tmp_path, capsys):
    write_bag(tmp_path / "bag", "sqlite3", mavros_messages())
    assert agno_bag(["eval", str(tmp_path / "bag"), "--vehicle", "x500", "--estimators", "agno", "--no-figures",
                     "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert f"{tmp_path / 'bag'}: {N - 1} samples" in text
    assert "odometry: /uav1/mavros/local_position/odom nav_msgs/Odometry" in text
    assert "odometry refused at conversion (dropped, as the estimator node refuses it): 1 odometry_non_finite" in text
    np.testing.assert_allclose(np.load(tmp_path / "out" / "log.npz")["t"], np.delete(DT * np.arange(N) / NS, NAN_ROW),
                               rtol=0, atol=1e-12)
