"""Flight logs from foreign rosbag2 bags, recorded beside PX4 (uXRCE-DDS bridge, px4_msgs) or MAVROS
(mavros_msgs), read with neither package installed.

Types: a rosbag2 bag of version 9 (MCAP schema records, or the sqlite3 ``message_definitions`` table) embeds the
complete definition of every recorded type (rosbag2's ``ros2msg`` / ``ros2idl`` encodings: the type's own text,
then each dependency after a line of 80 ``=`` and ``MSG: pkg/msg/Name``). :func:`bag_typestore` registers them
with ``rosbags`` on top of the standard ROS 2 Jazzy types, so every message of the bag deserializes.

Topics are matched by their ending, so a namespace prefix is allowed (``/uav1/mavros/state``); PX4 >= 1.16 names a
topic whose message has MESSAGE_VERSION N > 0 ``<topic>_vN`` (``/fmu/out/vehicle_status_v1``), which matches too
(the highest N if several). :func:`read_foreign_bag` builds the core FlightLog:

* ``px4``: every uORB topic agno_sim_node.px4 reads (px4.ULOG_TOPICS), bridged as ``fmu/out/<topic>`` (uXRCE-DDS,
  PX4 >= 1.14) or ``fmu/<topic>/out`` (microRTPS, PX4 <= 1.13), becomes a pyulog-style field table (``timestamp``,
  ``timestamp_sample`` in us, arrays flattened to ``name[i]``, nested messages to ``name[i].field``: the names
  pyulog gives the same fields of a ULog) for :func:`agno_sim_node.px4.px4_flight_log`, with no parameters (a bag
  has none: the vehicle's rotors are the preset's, and a normalized thrust setpoint needs the bag's
  ``hover_thrust_estimate`` to be scaled to newtons).
* ``mavros``: odometry ``mavros/local_position/odom`` (nav_msgs/Odometry: pose ENU in ``map``, twist in the child
  frame ``base_link`` FLU, i.e. REP-105: mavros/src/plugins/local_position.cpp rotates the ENU velocity into
  base_link with the attitude, ``transform_frame_enu_baselink``, and the maintainers confirm the twist is in the
  child frame in github.com/mavlink/mavros/issues/541), converted by the one odometry conversion
  (conversions.odometry_rows: agno_estimator.conversions.state_from_pose_twist, enu_flu / child); input from ESC
  telemetry or PX4's actuator controls (:data:`MAVROS_INPUTS`); phases by the core rule (phases.flight_phases: armed
  from ``mavros/state``, ground evidence from ``mavros/extended_state`` landed_state, height, thrust), flag phases
  by the flags alone.

Stamps are the messages' own (PX4: timestamp_sample / timestamp, PX4 boot time or, with UXRCE_DDS_SYNCT, the
agent's; MAVROS: header.stamp, ROS time). The bag's receive time replaces them only where they are missing, and the
sources say so: PX4, on every topic when one topic's timestamps are all zero (one clock for all); MAVROS, on a topic
with a zero header stamp. Rows are kept in bag order. MAVROS odometry goes through conversions.odometry_rows, the
rule of our own bags (conversions.recorded_run): a message the estimator node would refuse (non-finite, not a unit
quaternion) is dropped and counted in the odometry source (``odometry_non_finite`` ...), one in the ZXY singular
band is kept with a NaN eta_dot (withheld as the node withholds it). PX4 rows follow px4.px4_flight_log's rule (NaN
rows kept: the evaluator screens them). An unusable input message stays as a NaN input (the evaluator withholds the
estimate that needs it, as the node would).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from agno_msgs_free_pkg.evaluation import FlightLog, RecordedRun, control_stamps_applied, inputs_applied
from agno_msgs_free_pkg.model import hover_input
from agno_msgs_free_pkg.phases import Phases, flag_phases, flight_phases
from agno_msgs_free_pkg.vehicles import Vehicle, load_vehicle
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype
from rosbags.typesys.store import Typestore

from .conversions import ODOMETRY_DOUBLES, decode_stamped, describe_refused, odometry_rows
from .px4 import ULOG_TOPICS, held, px4_flight_log, px4_motor_thrusts, vehicle_mixer

SOURCES = ("px4", "mavros")
PX4_BRIDGES = ("fmu/out/{}", "fmu/{}/out")
"""ROS 2 topic endings of a uORB topic: uXRCE-DDS (PX4 >= 1.14, dds_topics.yaml), then microRTPS (PX4 <= 1.13)."""

MAVROS_ODOMETRY = ("mavros/local_position/odom",)
MAVROS_STATE = ("mavros/state",)
MAVROS_EXTENDED_STATE = ("mavros/extended_state",)
MAVROS_INPUTS = {
    # ESC telemetry (mavros_extras esc_status plugin: "~/status" on its node, /mavros/esc_status/status in ROS 2;
    # /mavros/esc_status in ROS 1's MAVROS).
    "esc_status": ("mavros/esc_status/status", "mavros/esc_status"),
    # ACTUATOR_CONTROL_TARGET as the FCU reports it applied, then the setpoint MAVROS was asked to send.
    "target_actuator_control": ("mavros/target_actuator_control",),
    "actuator_control": ("mavros/actuator_control",),
}
"""input_source -> topic endings; None = the first input_source whose topic is in the bag, in this order."""

ESC_STATUS_TYPE = "mavros_msgs/msg/ESCStatus"
ACTUATOR_CONTROL_TYPE = "mavros_msgs/msg/ActuatorControl"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
FLIGHT_CONTROL_GROUP = 0  # ActuatorControl.PX4_MIX_FLIGHT_CONTROL: controls = roll, pitch, yaw, thrust, ...
# mavros_msgs/ExtendedState.landed_state
LANDED_STATE_ON_GROUND = 1
LANDED_STATE_AIRBORNE = (2, 3, 4)  # IN_AIR, TAKEOFF, LANDING
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
_NS = 1_000_000_000
# ROS base type -> numpy dtype of the pyulog column (pyulog reads a ULog bool as int8).
_ULOG_DTYPES = {"bool": np.int8, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
                "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
                "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


# --------------------------------------------------------------------------- types

def _definition_types(connection: Connection) -> dict:
    """rosbags parse trees of every type in a connection's embedded definition (ros2msg or ros2idl)."""
    data = connection.msgdef.data
    if connection.msgdef.format == MessageDefinitionFormat.MSG:
        return get_types_from_msg(data, connection.msgtype)
    separator = "=" * 80 + "\n"
    types: dict = {}
    for part in data.split(separator)[1:] if data.startswith(separator + "IDL: ") else [data]:
        types.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part))
    return types


def _undefined(store: Typestore, msgtype: str) -> list[str]:
    """Types msgtype needs (itself or nested at any depth) that store does not define."""
    missing, todo, seen = [], [msgtype], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in store.fielddefs:
            missing.append(name)
            continue
        for _, (kind, spec) in store.fielddefs[name][1]:
            if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                kind, spec = spec[0]
            if kind == Nodetype.NAME:
                todo.append(spec)
    return missing


def bag_typestore(reader: Reader, needed: Iterable[str] = ()) -> Typestore:
    """A typestore of the standard ROS 2 Jazzy types plus every type the open ``reader``'s bag embeds (with their
    nested dependencies); where the bag defines a type, its definition wins (it describes the recorded bytes).

    ``needed``: topics that must deserialize. ValueError naming the topic and type when the bag carries no
    definition of a type (or of a type it nests) that is not a standard one, or when a definition does not parse.
    """
    embedded: dict = {}
    for conn in reader.connections:
        if conn.msgdef.format == MessageDefinitionFormat.NONE or not conn.msgdef.data.strip() \
                or conn.msgtype in embedded:
            continue
        try:
            embedded.update(_definition_types(conn))
        except Exception as err:  # rosbags' parsers raise their own error types
            raise ValueError(f"topic {conn.topic}: the bag's definition of {conn.msgtype} does not parse: "
                             f"{err}") from None
    store = get_typestore(Stores.ROS2_JAZZY)
    try:
        store.register(embedded)  # the bag's own types join; a standard type it defines alike stays as it is
    except TypesysError:  # it defines a standard type otherwise (another distribution): the bag's definitions win
        standard, store = store.fielddefs, get_typestore(Stores.EMPTY)
        store.register({**standard, **embedded})
    types = {c.topic: c.msgtype for c in reader.connections}
    for topic in needed:
        missing = _undefined(store, types[topic])
        if missing:
            what = ("no definition of it" if missing == [types[topic]]
                    else f"no definition of {', '.join(sorted(missing))}, which it needs")
            raise ValueError(f"topic {topic} ({types[topic]}): the bag carries {what}, and it is not a standard "
                             "ROS 2 Jazzy type (bags of rosbag2 before version 9 embed no definitions: record with "
                             "ROS 2 Iron or later)")
    return store


# --------------------------------------------------------------------------- topics

def find_topic(topics: Iterable[str], endings: Sequence[str], versioned: bool = False,
               namespace: str | None = None) -> str | None:
    """The topic ending in one of ``endings`` after a '/' (a namespace prefix allowed: /uav1/mavros/state),
    earlier endings preferred; with ``versioned`` also ``<ending>_vN`` (PX4 message versions), the highest N
    preferred. ``namespace`` (e.g. /uav1): only topics under it. None when nothing matches; ValueError when topics
    in several namespaces match."""
    prefix = "" if namespace is None else namespace.rstrip("/") + "/"
    for ending in endings:
        pattern = re.compile(rf"(.*/){re.escape(ending)}{'(?:_v([0-9]+))?' if versioned else ''}")
        found: dict[str, list[tuple[int, str]]] = {}
        for topic in topics:
            match = pattern.fullmatch(topic)
            if match and topic.startswith(prefix):
                version = int(match.group(2)) if versioned and match.group(2) else 0
                found.setdefault(match.group(1), []).append((version, topic))
        if len(found) > 1:
            raise ValueError(f"topics in {len(found)} namespaces end in {ending}: "
                             f"{sorted(t for v in found.values() for _, t in v)}; name the namespace")
        if found:
            return max(next(iter(found.values())))[1]
    return None


def _required(topics: Sequence[str], endings: Sequence[str], what: str, path: Path, **kw) -> str:
    topic = find_topic(topics, endings, **kw)
    if topic is None:
        raise ValueError(f"{path}: no {what} topic (ending in {' or '.join(endings)}); the bag's topics: "
                         f"{sorted(topics)}")
    return topic


def _messages(reader: Reader, wanted: Iterable[str]) -> dict[str, tuple[np.ndarray, list[bytes]]]:
    """topic -> (receive times ns (N,) int64, raw CDR messages), in bag order, for the wanted topics."""
    wanted = set(wanted)
    out: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in wanted}
    for conn, timestamp, raw in reader.messages([c for c in reader.connections if c.topic in wanted]):
        out[conn.topic][0].append(timestamp)
        out[conn.topic][1].append(bytes(raw))
    return {t: (np.array(times, dtype=np.int64), raws) for t, (times, raws) in out.items()}


# --------------------------------------------------------------------------- PX4

def _ulog_columns(store: Typestore, msgtype: str, prefix: str = "") -> list[tuple[str, str]]:
    """(pyulog column name, ROS base type) of every fixed-size numeric field of msgtype, in message order.
    Strings and sequences are skipped (uORB messages have neither)."""
    columns = []
    for name, (kind, spec) in store.fielddefs[msgtype][1]:
        if kind == Nodetype.BASE and spec[0] in _ULOG_DTYPES:
            columns.append((prefix + name, spec[0]))
        elif kind == Nodetype.NAME:
            columns += _ulog_columns(store, spec, f"{prefix}{name}.")
        elif kind == Nodetype.ARRAY:
            (sub_kind, sub_spec), length = spec
            for i in range(length):
                if sub_kind == Nodetype.BASE and sub_spec[0] in _ULOG_DTYPES:
                    columns.append((f"{prefix}{name}[{i}]", sub_spec[0]))
                elif sub_kind == Nodetype.NAME:
                    columns += _ulog_columns(store, sub_spec, f"{prefix}{name}[{i}].")
    return columns


def _ulog_values(store: Typestore, msgtype: str, msg) -> list:
    """The values of one deserialized message in :func:`_ulog_columns` order."""
    values = []
    for name, (kind, spec) in store.fielddefs[msgtype][1]:
        value = getattr(msg, name)
        if kind == Nodetype.BASE and spec[0] in _ULOG_DTYPES:
            values.append(value)
        elif kind == Nodetype.NAME:
            values += _ulog_values(store, spec, value)
        elif kind == Nodetype.ARRAY:
            (sub_kind, sub_spec), _ = spec
            if sub_kind == Nodetype.BASE and sub_spec[0] in _ULOG_DTYPES:
                values += list(value)
            elif sub_kind == Nodetype.NAME:
                for item in value:
                    values += _ulog_values(store, sub_spec, item)
    return values


def uorb_table(store: Typestore, msgtype: str, raws: Sequence[bytes]) -> dict[str, np.ndarray]:
    """pyulog-style field table of serialized px4_msgs messages: column name -> (N,) array of the field's
    type (bool as int8, as pyulog reads a ULog)."""
    columns = _ulog_columns(store, msgtype)
    rows = [_ulog_values(store, msgtype, store.deserialize_cdr(raw, msgtype)) for raw in raws]
    values = list(zip(*rows)) if rows else [()] * len(columns)
    return {name: np.array(column, dtype=_ULOG_DTYPES[base]) for (name, base), column in zip(columns, values)}


def px4_bag_topics(topics: Sequence[str], namespace: str | None = None) -> dict[str, str]:
    """uORB topic (of px4.ULOG_TOPICS) -> the bag topic that bridges it (PX4_BRIDGES, versioned names too)."""
    found = {uorb: find_topic(topics, [bridge.format(uorb) for bridge in PX4_BRIDGES], versioned=True,
                              namespace=namespace) for uorb in ULOG_TOPICS}
    return {uorb: topic for uorb, topic in found.items() if topic is not None}


def _px4_flight_log(reader: Reader, path: Path, vehicle: Vehicle, input_source: str | None,
                    namespace: str | None) -> FlightLog:
    names = [c.topic for c in reader.connections]
    chosen = px4_bag_topics(names, namespace)
    if not chosen:
        raise ValueError(f"{path}: no PX4 topic (fmu/out/<uORB topic>, e.g. /fmu/out/vehicle_odometry); the bag's "
                         f"topics: {sorted(names)}")
    store = bag_typestore(reader, chosen.values())
    types = {c.topic: c.msgtype for c in reader.connections}
    recorded = _messages(reader, chosen.values())
    tables = {uorb: uorb_table(store, types[topic], recorded[topic][1]) for uorb, topic in chosen.items()}
    # One clock for every topic: PX4's own stamps, or (if a topic has none) the receive times everywhere.
    unstamped = sorted(uorb for uorb, table in tables.items() if "timestamp" not in table
                       or (len(table["timestamp"]) and not table["timestamp"].any()))
    if unstamped:
        for uorb, topic in chosen.items():
            receive_us = (recorded[topic][0] // 1000).astype(np.uint64)
            tables[uorb]["timestamp"] = receive_us
            if "timestamp_sample" in tables[uorb]:
                tables[uorb]["timestamp_sample"] = receive_us
        stamps = (f"stamps: the bag's receive times on every topic ({', '.join(unstamped)} carry no timestamp), "
                  "not the messages' own")
    else:
        stamps = "stamps: the messages' own (PX4 time, us)"
    # Seconds from a whole second before the earliest stamp (PX4 boot time, or ~1.7e9 s of Unix time when the
    # bridge syncs to the agent or receive times are used).
    stamped = [np.asarray(table[f]) for table in tables.values() for f in ("timestamp", "timestamp_sample")
               if f in table and np.asarray(table[f]).any()]
    origin_us = min(int(x[x > 0].min()) for x in stamped) // 1_000_000 * 1_000_000 if stamped else 0
    try:
        log = px4_flight_log(tables, {}, vehicle, path.name, input_source, time_origin_us=origin_us)
    except ValueError as err:
        raise ValueError(f"{path}: {err} (the bag's topics: {sorted(names)})") from None
    sources = (("bag", f"{path}: " + ", ".join(f"{topic} ({types[topic]})" for topic in chosen.values())
                + f"; {stamps}"),
               ("parameters", f"none: a rosbag2 bag carries no PX4 parameters (vehicle {vehicle.name}'s rotors as "
                              "given)"))
    return dataclasses.replace(log, run=dataclasses.replace(log.run, sources=log.run.sources + sources))


# --------------------------------------------------------------------------- MAVROS

def _header_stamps(topic: str, stamps_ns: np.ndarray, receive_ns: np.ndarray) -> tuple[np.ndarray, str]:
    """(stamps ns, how) of a topic: its header stamps, or its receive times if any header stamp is zero."""
    zero = int(np.count_nonzero(stamps_ns == 0))
    if zero:
        return receive_ns, f"{topic}: bag receive times ({zero} of {len(stamps_ns)} header stamps are zero)"
    return stamps_ns, f"{topic}: header stamps"


def esc_input(vehicle: Vehicle, rpm: Sequence[float]) -> np.ndarray:
    """u = [T (N), tau (N m, body FLU)] of one ESC telemetry sample (mavros_msgs/ESCStatus): ESC i is rotor i of the
    vehicle (PX4 motor order), w = |rpm| 2 pi / 60 rad/s (as agno_sim_node.px4 reads PX4's esc_rpm: a sign is the
    ESC's view of the direction, which the vehicle's spin gives), then Vehicle.wrench_from_speeds (k_f w^2, drag
    k_m w^2). ESCs beyond the vehicle's rotors are ignored; fewer ESCs than rotors give NaN (4,)."""
    rpm = np.asarray(rpm, dtype=float)
    n = len(vehicle.rotors)
    if rpm.shape[0] < n:
        return np.full(4, np.nan)
    return vehicle.wrench_from_speeds(np.abs(rpm[:n]) * RPM_TO_RAD_S)


def actuator_control_input(vehicle: Vehicle, mixer: np.ndarray, controls: Sequence[float]) -> np.ndarray:
    """u = [T (N), tau (N m, body FLU)] of one PX4 flight-control group sample (mavros_msgs/ActuatorControl group 0
    = MAVLink ACTUATOR_CONTROL_TARGET = PX4 <= 1.13's actuator_controls_0: controls[0:3] roll, pitch, yaw about
    body FRD in [-1, 1], controls[3] collective thrust in [0, 1]). PX4's mixer (``mixer``: px4.vehicle_mixer)
    and desaturation (px4.px4_motor_thrusts) give each motor's relative thrust, thrust_i = c_i max_thrust_i
    (Vehicle.wrench_from_normalized, factor 0: the thrust curve THR_MDL_FAC comes after the mixer). Unlike
    px4_flight_log, no hover scaling: a MAVROS bag has no hover thrust estimate, so T is as right as the preset's
    max_thrust. NaN controls give NaN."""
    c = np.asarray(controls, dtype=float)
    if c.shape[0] < 4:
        raise ValueError(f"actuator controls: need roll, pitch, yaw, thrust, got {c.shape[0]} values")
    if not np.isfinite(c[:4]).all():
        return np.full(4, np.nan)
    return vehicle.wrench_from_normalized(px4_motor_thrusts(mixer, c[:4]), 0.0)


def landed_flag(landed_state: np.ndarray) -> np.ndarray:
    """mavros_msgs/ExtendedState.landed_state -> the land detector's ground evidence: ON_GROUND 1, IN_AIR /
    TAKEOFF / LANDING 0, UNDEFINED (or anything else) NaN (phases.flight_phases' ``landed``)."""
    state = np.asarray(landed_state)
    return np.where(state == LANDED_STATE_ON_GROUND, 1.0, np.where(np.isin(state, LANDED_STATE_AIRBORNE), 0.0,
                                                                    np.nan))


def _stamped(store: Typestore, msgtype: str, topic: str, recorded: tuple[np.ndarray, list[bytes]]):
    """(stamps ns, messages, how the stamps were taken) of a header-first MAVROS topic."""
    receive_ns, raws = recorded
    messages = [store.deserialize_cdr(raw, msgtype) for raw in raws]
    header = np.array([m.header.stamp.sec * _NS + m.header.stamp.nanosec for m in messages], dtype=np.int64)
    stamps, how = _header_stamps(topic, header, receive_ns)
    return stamps, messages, how


def _mavros_input(store: Typestore, vehicle: Vehicle, source: str, topic: str, msgtype: str,
                  recorded: tuple[np.ndarray, list[bytes]]) -> tuple[np.ndarray, np.ndarray, str]:
    """(control stamps ns sorted, u (M, 4), description) of the MAVROS input topic."""
    stamps, messages, how = _stamped(store, msgtype, topic, recorded)
    if source == "esc_status":
        if msgtype != ESC_STATUS_TYPE:
            raise ValueError(f"topic {topic}: type {msgtype}, expected {ESC_STATUS_TYPE}")
        if any(r.thrust_coefficient is None for r in vehicle.rotors) or not vehicle.rotors:
            raise ValueError(f"topic {topic}: ESC speeds need the rotors' thrust_coefficient, which vehicle "
                             f"{vehicle.name!r} does not give")
        u = np.array([esc_input(vehicle, [item.rpm for item in m.esc_status]) for m in messages]).reshape(-1, 4)
        text = f"{topic} ESC |rpm| -> rad/s -> {vehicle.name} rotors in ESC order (k_f w^2, k_m w^2)"
    else:
        if msgtype != ACTUATOR_CONTROL_TYPE:
            raise ValueError(f"topic {topic}: type {msgtype}, expected {ACTUATOR_CONTROL_TYPE}")
        keep = np.array([m.group_mix == FLIGHT_CONTROL_GROUP for m in messages], dtype=bool)
        stamps, messages = stamps[keep], [m for m, kept in zip(messages, keep) if kept]
        mixer = vehicle_mixer(vehicle)
        u = np.array([actuator_control_input(vehicle, mixer, m.controls) for m in messages]).reshape(-1, 4)
        text = (f"{topic} group {FLIGHT_CONTROL_GROUP} (roll, pitch, yaw FRD, collective; normalized) through PX4's "
                f"mixer to relative motor thrusts x {vehicle.name}'s max_thrust (no hover scaling)")
    if not len(u) or np.isnan(u).all():
        raise ValueError(f"topic {topic}: no usable input message ({len(recorded[1])} messages; ESC counts below "
                         f"the vehicle's {len(vehicle.rotors)} rotors, NaN controls or other control groups)")
    order = np.argsort(stamps, kind="stable")
    unusable = int(np.isnan(u).any(axis=1).sum())
    return stamps[order], u[order], text + f"; {how}" + (f"; {unusable} messages unusable (NaN)" if unusable else "")


def _mavros_flight_log(reader: Reader, path: Path, vehicle: Vehicle, input_source: str | None,
                       namespace: str | None) -> FlightLog:
    names = [c.topic for c in reader.connections]
    types = {c.topic: c.msgtype for c in reader.connections}
    odom = _required(names, MAVROS_ODOMETRY, "MAVROS odometry", path, namespace=namespace)
    if types[odom] != ODOMETRY_TYPE:
        raise ValueError(f"{path}: topic {odom} has type {types[odom]}, expected {ODOMETRY_TYPE}")
    if input_source is None:
        input_source = next((s for s, e in MAVROS_INPUTS.items() if find_topic(names, e, namespace=namespace)), None)
        if input_source is None:
            raise ValueError(f"{path}: no MAVROS input topic (ending in "
                             f"{' or '.join(e for v in MAVROS_INPUTS.values() for e in v)}); the bag's topics: "
                             f"{sorted(names)}")
    elif input_source not in MAVROS_INPUTS:
        raise ValueError(f"input_source for mavros must be one of {list(MAVROS_INPUTS)} or None, got "
                         f"{input_source!r}")
    control = _required(names, MAVROS_INPUTS[input_source], f"MAVROS {input_source}", path, namespace=namespace)
    state = find_topic(names, MAVROS_STATE, namespace=namespace)
    extended = find_topic(names, MAVROS_EXTENDED_STATE, namespace=namespace)
    flags = [t for t in (state, extended) if t is not None]
    store = bag_typestore(reader, [control, *flags])
    recorded = _messages(reader, [odom, control, *flags])

    receive_ns, raws = recorded[odom]
    if len(raws) < 2:
        raise ValueError(f"{path}: topic {odom} has {len(raws)} message(s); at least 2 are needed")
    try:
        header_ns, frames, fields = decode_stamped(raws, ODOMETRY_DOUBLES, 2)
    except ValueError as err:
        raise ValueError(f"{path}: topic {odom}: not the Jazzy nav_msgs/Odometry layout: {err}") from None
    odom_ns, odom_how = _header_stamps(odom, header_ns, receive_ns)
    control_ns, control_u, input_text = _mavros_input(store, vehicle, input_source, control, types[control],
                                                      recorded[control])
    # Seconds from a whole second before the first sample or input: exact, and short (ROS time is ~1.7e9 s, where
    # a float64 resolves only 0.24 us).
    origin_ns = int(min(odom_ns.min(), control_ns.min())) // _NS * _NS
    # MAVROS odometry is REP-105 (module docstring): pose ENU, twist in the child frame FLU
    kept, eta, eta_dot, refused = odometry_rows(fields, "enu_flu", "child")
    if len(kept) < 2:
        raise ValueError(f"{path}: topic {odom} has {len(kept)} convertible message(s); at least 2 are needed "
                         f"({describe_refused(refused)})")
    odom_ns = odom_ns[kept]
    t = (odom_ns - origin_ns) / _NS  # integers first: the origin is subtracted exactly
    u = inputs_applied(odom_ns, control_ns, control_u, hover_input(vehicle.to_params()))

    run_phases: Phases = ()
    flags_only: Phases = ()
    phase_text = "none: no mavros/state topic"
    if state is not None:
        order = np.argsort(t, kind="stable")  # the phase rule walks the samples in time order
        armed_ns, armed_msgs, armed_how = _stamped(store, types[state], state, recorded[state])
        armed = held((armed_ns - origin_ns) / _NS, np.array([m.armed for m in armed_msgs], dtype=float), t[order])
        landed, landed_how = None, "no extended_state topic"
        if extended is not None:
            landed_ns, landed_msgs, landed_how = _stamped(store, types[extended], extended, recorded[extended])
            landed_state = np.array([m.landed_state for m in landed_msgs])
            landed = held((landed_ns - origin_ns) / _NS, landed_flag(landed_state), t[order])
        flags_only = flag_phases(t[order], armed, landed)
        run_phases = flight_phases(t[order], armed, landed, eta[order, 2], u[order, 0], vehicle.mass * vehicle.g)
        phase_text = (f"phases.flight_phases (armed, landed_state, height, thrust): {armed_how}; {landed_how}")
    frame_ids = [", ".join(sorted(set(ids))) for ids in zip(*frames)]
    refused_text = f"; {describe_refused(refused)}" if refused else ""
    sources = (("bag", str(path)),
               ("odometry", f"{odom} nav_msgs/Odometry, frame {frame_ids[0]} / child {frame_ids[1]} (MAVROS: pose "
                            f"ENU, twist in the child frame FLU); {odom_how}{refused_text}"),
               ("input", f"{input_text}; u[k] = the latest input stamped before t_k (hover m g before the first)"),
               ("time", f"s = (header stamp - {origin_ns} ns) * 1e-9: seconds from {origin_ns // _NS} s of ROS time"),
               ("phases", phase_text))
    run = RecordedRun(t, eta, eta_dot, u, name=path.name, phases=run_phases, sources=sources,
                      control_t=control_stamps_applied(t, (control_ns - origin_ns) / _NS))
    return FlightLog(run, vehicle, flags_only)


def bag_source(topics: Iterable[str]) -> str | None:
    """Which stack recorded a bag, by its topic names: "px4" when a topic bridges a uORB topic the PX4 reader reads
    (:func:`px4_bag_topics`: either bridge, versioned, in any namespace), else "mavros" when one is a topic the
    MAVROS reader reads, else None (not a foreign bag). Several vehicles' namespaces are no reason to say None:
    the reader then asks for the namespace."""
    topics = list(topics)
    mavros = [*MAVROS_ODOMETRY, *MAVROS_STATE, *MAVROS_EXTENDED_STATE, *(e for v in MAVROS_INPUTS.values() for e in v)]
    # one topic at a time: find_topic refuses a match in several namespaces, which is a question for the reader
    if any(px4_bag_topics([topic]) for topic in topics):
        return "px4"
    if any(find_topic([topic], mavros) for topic in topics):
        return "mavros"
    return None


def read_foreign_bag(path: Path | str, source: str, vehicle: Vehicle | str, input_source: str | None = None, *,
                     namespace: str | None = None) -> FlightLog:
    """The FlightLog of a rosbag2 bag recorded beside PX4 (``source="px4"``: px4_msgs topics of the uXRCE-DDS
    bridge) or MAVROS (``"mavros"``); see the module docstring. ``vehicle``: a Vehicle, or a preset name / YAML
    file (vehicles.load_vehicle). ``input_source``: px4: passed to px4_flight_log; mavros: a key of
    :data:`MAVROS_INPUTS` (None: the first present). ``namespace``: only topics under it (a bag of several
    vehicles). ValueError naming the file, topic and reason (the bag's topics when a needed one is missing)."""
    path = Path(path)
    if source not in SOURCES:
        raise ValueError(f"source must be one of {list(SOURCES)}, got {source!r}")
    if isinstance(vehicle, str | Path):
        vehicle = load_vehicle(vehicle)
    with Reader(path) as reader:
        if source == "px4":
            return _px4_flight_log(reader, path, vehicle, input_source, namespace)
        return _mavros_flight_log(reader, path, vehicle, input_source, namespace)
