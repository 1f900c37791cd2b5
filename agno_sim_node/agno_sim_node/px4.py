"""PX4 flight data (ULog files, or px4_msgs topics read from a bag) -> the core's FlightLog, ROS-free.

:func:`px4_flight_log` is the one conversion: it takes PX4 uORB topics as tables, ``{topic: {field: array}}`` with
the field names pyulog gives (``timestamp``, ``timestamp_sample``, ``position[0]``, ``q[3]``, ``esc[2].esc_rpm``;
stamps uint64 microseconds), plus the log's parameters. :func:`read_ulog` reads a ULog file into that form with
pyulog; a px4_msgs bag reader builds the same tables from messages. No rclpy and no rosbags here.

Odometry (the samples), first source found:

* ``vehicle_odometry``: position and q (FRD body -> world) in ``pose_frame`` (1 NED, 2 FRD world; PX4 <= 1.13:
  ``local_frame`` 0 NED, 1 FRD world), velocity in ``velocity_frame`` (1 NED, 2 FRD world, 3 body FRD; <= 1.13:
  0, 1, 3), angular velocity in body FRD. A log without the frame fields is taken as NED with world velocity. A
  FRD world frame (arbitrary heading) is z down like NED and converted as NED: the estimator needs gravity along
  -z, not north.
* else ``vehicle_local_position`` (x, y, z, vx, vy, vz: NED) + attitude q from ``vehicle_attitude`` (else
  ``control_state``) + body FRD rates from ``vehicle_angular_velocity`` xyz (else ``vehicle_attitude``
  rollspeed/pitchspeed/yawspeed, else ``control_state`` roll_rate/pitch_rate/yaw_rate). These are separate streams
  at their own rates (10, 20 and 50 Hz in PX4's default SITL log). The sample clock is the stamps of the fastest
  of them (the largest 1 / median step): decimating the fastest would throw measured samples away (the torque
  channel needs the rates), while the slower ones are linearly interpolated onto it (q by normalized linear
  interpolation, the shorter way round), which adds no information but loses none. A stream is never extrapolated
  past its first/last stamp nor bridged across a step longer than INTERPOLATION_GAP of its median steps: NaN there.

Each row goes through ``conventions.to_rep105`` (``ned_frd``, twist ``parent`` or ``child``) and
``model.eta_from_pose_twist``. Rows with NaN (PX4 publishes NaN for invalid fields) are kept with NaN (the
evaluator screens and counts them). A row whose roll is in the ZXY singular band keeps its eta and its Euler rates
Theta^-1 omega (NaN only where cos(phi) = 0).

Times: ``timestamp_sample`` (when the data was measured) where the topic has it, else ``timestamp``; inputs use
``timestamp`` (their publication, i.e. when they start to apply: an actuator topic's ``timestamp_sample`` is the
gyro sample it answers, before the command existed). Seconds = (us - time_origin_us) * 1e-6 (read_ulog: the log's
start). Rows stamped 0 (never published) are dropped.

Input ``u = [T (N, body z up), tau (N m, body FLU)]``, first found of INPUT_SOURCES (or the one named):

* ``actuator_motors``: ``control[i]`` is motor i's relative *thrust* in [0, 1] (PX4 src/lib/mixer_module/functions/
  FunctionMotors.hpp applies the thrust curve THR_MDL_FAC after this topic, inverting rel_thrust = f s^2 + (1-f) s
  into the motor signal s), so thrust_i = control_i max_thrust_i (Vehicle.wrench_from_normalized with factor 0);
  applying THR_MDL_FAC here would count the curve twice. NaN (PX4: disarmed, motor stopped) is 0 thrust; values
  are clipped to [0, 1].
* ``thrust_torque_setpoint``: ``vehicle_thrust_setpoint`` xyz[2] (FRD, negative up) + ``vehicle_torque_setpoint``
  xyz (FRD; the latest at or before each thrust stamp), both normalized. They are mixed to per-motor relative
  thrusts as PX4's allocator does (:func:`px4_mixer`, :func:`px4_motor_thrusts`) and the thrusts scaled so that the
  hover collective thrust (median of the valid ``hover_thrust_estimate``, else MPC_THR_HOVER) gives m g: by
  construction, hover T = m g is then no check of this source.
* ``actuator_controls`` (``actuator_controls_0``, PX4 <= 1.13): control[0..2] roll/pitch/yaw (FRD), control[3]
  collective thrust, the same mixing and scale (the old multirotor mixer's quad-X scales, 0.707 roll/pitch and 1
  yaw, are what px4_mixer gives).
* ``esc_rpm``: ``esc_status`` esc[i].esc_rpm -> w = |rpm| 2 pi / 60, Vehicle.wrench_from_speeds (k_f w^2; needs
  rotors with thrust_coefficient). ESC i is motor i unless its actuator_function (101 = motor 1) says otherwise.

Then u[k] is the latest input stamped strictly before t_k (evaluation.inputs_applied; the hover input before the
first) and the run's control_t[k] its stamp (NaN before the first), so eval's control-age rule sees the input's real
age (test/data/ulog/sample_px4_events.ulg logs actuator_motors at 10 Hz: up to 0.1 s old). Rotors: where the log has
CA_ROTOR_COUNT and CA_ROTOR<i>_PX/PY/PZ/KM (PX4 >= 1.13), the vehicle's rotors take PX4's numbering and geometry
from them (position FRD -> FLU, spin +1 for KM > 0, PX4's "positive for CCW", moment ratio |KM|; thrust limits and
coefficients stay the preset's, CA_ROTOR<i>_CT being PX4's allocator scale, not newtons) and the count must equal
the preset's; ``rotor_geometry="preset"`` keeps the preset's rotors (PX4's mixer still uses the log's geometry).
Phases (phases.flight_phases): armed = ``vehicle_status`` arming_state == 2 (else ``actuator_armed`` armed), the
land detector's ground evidence = ``vehicle_land_detected`` landed or maybe_landed or ground_contact (its ``landed``
alone for FlightLog.flag_phases), height = odometry z, thrust = T.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from agno_msgs_free_pkg.allocation import feasible_scale
from agno_msgs_free_pkg.conventions import to_rep105
from agno_msgs_free_pkg.evaluation import FlightLog, RecordedRun, control_stamps_applied, inputs_applied
from agno_msgs_free_pkg.model import (
    SingularAttitudeError,
    body_rates_to_euler_rates,
    eta_from_pose_twist,
    euler_from_quaternion,
    hover_input,
    rotation_from_quaternion,
)
from agno_msgs_free_pkg.phases import flag_phases, flight_phases
from agno_msgs_free_pkg.vehicles import Vehicle

Topics = Mapping[str, Mapping[str, np.ndarray]]

INPUT_SOURCES = ("actuator_motors", "thrust_torque_setpoint", "actuator_controls", "esc_rpm")
ROTOR_GEOMETRIES = ("log", "preset")
INTERPOLATION_GAP = 3.0
"""A stream is interpolated between two samples at most this many of its median steps apart (else NaN)."""
ARMING_STATE_ARMED = 2  # vehicle_status.arming_state: ARMED = 2 in every PX4 version (1.x: INIT 0, STANDBY 1)
MOTOR1_FUNCTION = 101  # esc_report.actuator_function / actuator_motors.ACTUATOR_FUNCTION_MOTOR1

_INPUT_TOPICS = {
    "actuator_motors": ("actuator_motors",),
    "thrust_torque_setpoint": ("vehicle_thrust_setpoint", "vehicle_torque_setpoint"),
    "actuator_controls": ("actuator_controls_0",),
    "esc_rpm": ("esc_status",),
}
_ODOMETRY_NEEDS = ("vehicle_odometry; vehicle_local_position + vehicle_attitude (q, and rates from "
                   "vehicle_angular_velocity or its own rollspeed/pitchspeed/yawspeed); vehicle_local_position + "
                   "control_state")
ULOG_TOPICS = ("vehicle_odometry", "vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity",
               "control_state", *(t for ts in _INPUT_TOPICS.values() for t in ts), "hover_thrust_estimate",
               "vehicle_status", "actuator_armed", "vehicle_land_detected")
"""The topics read_ulog reads (pyulog's message_name_filter_list)."""


# ----------------------------------------------------------------------------------------------- tables

def _has(topics: Topics, topic: str, *fields: str) -> bool:
    """The topic has a published row (timestamp not 0) and the fields."""
    table = topics.get(topic)
    return (table is not None and "timestamp" in table and bool(np.any(np.asarray(table["timestamp"]) != 0))
            and all(f in table for f in fields))


def _column(topics: Topics, topic: str, field: str) -> np.ndarray:
    table = topics[topic]
    if field not in table:
        raise ValueError(f"{topic}: no field {field!r}; fields: {sorted(table)}")
    return np.asarray(table[field], dtype=float)


def _columns(topics: Topics, topic: str, fields) -> np.ndarray:
    return np.stack([_column(topics, topic, f) for f in fields], axis=1)


def _stamps_us(topics: Topics, topic: str, sample: bool = True) -> tuple[np.ndarray, str]:
    """(stamps us int64, field name): timestamp_sample where present and non-zero (if sample), else timestamp."""
    table = topics[topic]
    us = np.asarray(table["timestamp"]).astype(np.int64)
    if sample and "timestamp_sample" in table:
        measured = np.asarray(table["timestamp_sample"]).astype(np.int64)
        return np.where(measured > 0, measured, us), "timestamp_sample"
    return us, "timestamp"


def _stream(topics: Topics, topic: str, origin_us: int, sample: bool = True) -> tuple[np.ndarray, np.ndarray, str]:
    """(rows kept, seconds, field): rows stamped 0 (never published) dropped, stamps checked non-decreasing."""
    us, field = _stamps_us(topics, topic, sample)
    rows = np.flatnonzero(us != 0)
    t = (us[rows] - origin_us) * 1e-6
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        k = int(rows[back[0] + 1])
        raise ValueError(f"{topic}: {field} goes back at row {k} ({float(t[back[0] + 1]):.6f} s after "
                         f"{float(t[back[0]]):.6f} s)")
    return rows, t, field


def _median_step(t: np.ndarray) -> float:
    steps = np.diff(t)
    steps = steps[steps > 0]
    return float(np.median(steps)) if steps.size else math.inf


def _rate(t: np.ndarray) -> float:
    return 1.0 / _median_step(t)


def _interpolate(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, quaternions: bool = False) -> np.ndarray:
    """values (M, k) stamped t_src, linearly interpolated at t (N,) -> (N, k); NaN before the first / after the last
    stamp and between two samples more than INTERPOLATION_GAP median steps apart. quaternions: [w, x, y, z] rows by
    normalized lerp, the shorter way round (q and -q are one rotation)."""
    last = t_src.size - 1
    index = np.searchsorted(t_src, t, side="right") - 1  # the last sample at or before t
    i0, i1 = np.clip(index, 0, last), np.clip(index + 1, 0, last)
    step = t_src[i1] - t_src[i0]
    exact = (index >= 0) & (t == t_src[i0])
    ok = exact | ((index >= 0) & (index < last) & (step <= INTERPOLATION_GAP * _median_step(t_src)))
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(exact | (step <= 0), 0.0, (t - t_src[i0]) / step)[:, None]
    v0, v1 = values[i0], values[i1]
    if quaternions:
        v1 = np.where((np.sum(v0 * v1, axis=1) < 0)[:, None], -v1, v1)
    out = np.where(w == 0.0, v0, v0 + w * (v1 - v0))  # w = 0: v0 itself, even next to a NaN sample
    return np.where(ok[:, None], _unit(out) if quaternions else out, np.nan)


def _unit(q: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(norm > 0, q / norm, np.nan)


def held(stamps: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Zero-order hold of a stamped stream onto sample times: per time in ``t`` (s), the value of the latest sample
    stamped at or before it (``stamps`` s, any order; of equal stamps the later in order wins), NaN before the
    first. ``values`` (M,) or (M, k) -> (N,) or (N, k) floats (flags as 1/0)."""
    stamps, values = np.asarray(stamps, dtype=float), np.asarray(values, dtype=float)
    order = np.argsort(stamps, kind="stable")  # a bag's messages come in receive order, not stamp order
    table = np.concatenate([np.full((1, *values.shape[1:]), np.nan), values[order]])
    return table[np.searchsorted(stamps[order], np.asarray(t, dtype=float), side="right")]


# ----------------------------------------------------------------------------------------------- odometry

@dataclasses.dataclass(frozen=True)
class _Odometry:
    """Odometry on the sample clock, PX4 frames: position NED (m), q FRD -> NED [w, x, y, z], velocity (m/s) in
    NED (world rows) or body FRD, angular velocity body FRD (rad/s)."""

    t: np.ndarray
    position: np.ndarray
    q: np.ndarray
    velocity: np.ndarray
    velocity_in_body: np.ndarray  # (N,) bool
    angular: np.ndarray
    time_field: str
    description: str


def _vehicle_odometry(topics: Topics, origin_us: int) -> _Odometry:
    topic = "vehicle_odometry"
    rows, t, field = _stream(topics, topic, origin_us)
    table = topics[topic]
    new = "position[0]" in table  # PX4 >= 1.14 layout; older: x, y, z, vx, vy, vz, rollspeed, ...
    position = _columns(topics, topic, [f"position[{i}]" for i in range(3)] if new else ["x", "y", "z"])
    velocity = _columns(topics, topic, [f"velocity[{i}]" for i in range(3)] if new else ["vx", "vy", "vz"])
    angular = _columns(topics, topic, [f"angular_velocity[{i}]" for i in range(3)] if new
                       else ["rollspeed", "pitchspeed", "yawspeed"])
    q = _columns(topics, topic, [f"q[{i}]" for i in range(4)])
    # frame constants: (world frames, body frame) per layout
    pose_field, world, body = ("pose_frame", (1, 2), 3) if new else ("local_frame", (0, 1), 3)
    frames = []
    for name, allowed in ((pose_field, world), ("velocity_frame", (*world, body))):
        if name not in table:
            frames.append(f"{name} absent: NED assumed")
            continue
        value = np.asarray(table[name]).astype(np.int64)[rows]
        bad = np.flatnonzero(~np.isin(value, allowed))
        if bad.size:
            raise ValueError(f"{topic}: {name} = {int(value[bad[0]])} at row {int(rows[bad[0]])} is not a frame "
                             f"this reader converts (allowed: {list(allowed)}: NED, FRD world"
                             f"{', body FRD' if body in allowed else ''})")
    in_body = (np.asarray(table["velocity_frame"]).astype(np.int64)[rows] == body if "velocity_frame" in table
               else np.zeros(rows.size, dtype=bool))
    how = "body FRD" if in_body.all() else "world NED" if not in_body.any() else "world NED / body FRD by row"
    text = (f"vehicle_odometry ({'position[], velocity[], angular_velocity[]' if new else 'x..z, vx..vz, rates'}, "
            f"q FRD -> world, velocity {how}{'; ' + '; '.join(frames) if frames else ''}), {_rate(t):.1f} Hz")
    return _Odometry(t, position[rows], _unit(q[rows]), velocity[rows], in_body, angular[rows], field, text)


def _attitude_and_rates(topics: Topics) -> tuple[tuple[str, list[str]], tuple[str, list[str]]] | None:
    q_fields = [f"q[{i}]" for i in range(4)]
    attitude = next((topic for topic in ("vehicle_attitude", "control_state") if _has(topics, topic, *q_fields)), None)
    rates = next(((topic, fields) for topic, fields in (
        ("vehicle_angular_velocity", ["xyz[0]", "xyz[1]", "xyz[2]"]),
        ("vehicle_attitude", ["rollspeed", "pitchspeed", "yawspeed"]),
        ("control_state", ["roll_rate", "pitch_rate", "yaw_rate"])) if _has(topics, topic, *fields)), None)
    if attitude is None or rates is None:
        return None
    return (attitude, q_fields), rates


def _local_position_odometry(topics: Topics, origin_us: int, sources) -> _Odometry:
    (q_topic, q_fields), (w_topic, w_fields) = sources
    p_topic = "vehicle_local_position"
    streams = {}
    for role, topic, fields in (("position", p_topic, ["x", "y", "z", "vx", "vy", "vz"]),
                                ("attitude", q_topic, q_fields), ("rates", w_topic, w_fields)):
        rows, t, field = _stream(topics, topic, origin_us)
        streams[role] = (topic, t, _columns(topics, topic, fields)[rows], field)
    clock_role = max(streams, key=lambda role: _rate(streams[role][1]))  # ties: position, then attitude
    clock_topic, t, _, time_field = streams[clock_role]
    pv = _interpolate(streams["position"][1], streams["position"][2], t)
    q = _interpolate(streams["attitude"][1], _unit(streams["attitude"][2]), t, quaternions=True)
    w = _interpolate(streams["rates"][1], streams["rates"][2], t)
    rates = {role: f"{_rate(ts):.1f} Hz" for role, (_, ts, _, _) in streams.items()}
    text = (f"{p_topic} x..vz NED {rates['position']} + {q_topic} q FRD -> NED {rates['attitude']} + {w_topic} "
            f"{w_fields[0]}.. FRD {rates['rates']}; sample clock {clock_topic} (the fastest), the others linearly "
            f"interpolated onto it (q: normalized lerp), not beyond their ends nor across steps > "
            f"{INTERPOLATION_GAP:g} median steps")
    return _Odometry(t, pv[:, :3], q, pv[:, 3:], np.zeros(t.size, dtype=bool), w, time_field, text)


def _odometry(topics: Topics, origin_us: int, name: str) -> _Odometry:
    if _has(topics, "vehicle_odometry"):
        return _vehicle_odometry(topics, origin_us)
    sources = _attitude_and_rates(topics)
    if _has(topics, "vehicle_local_position") and sources is not None:
        return _local_position_odometry(topics, origin_us, sources)
    raise ValueError(f"{name}: no odometry; needs one of: {_ODOMETRY_NEEDS}; the log has: {_found(topics)}")


def _found(topics: Topics) -> list[str]:
    return sorted(topic for topic in topics if _has(topics, topic))


def _eta_row(position, q, velocity, angular, in_body: bool) -> tuple[np.ndarray, np.ndarray, bool]:
    """(eta, eta_dot, singular) of one PX4 odometry row (NED/FRD) through to_rep105 and eta_from_pose_twist."""
    p, q, v, w = to_rep105(position, q, velocity, angular, "ned_frd", "child" if in_body else "parent")
    if not (np.isfinite(p).all() and np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(w).all()):
        xi = euler_from_quaternion(q) if np.isfinite(q).all() else np.full(3, np.nan)
        return np.concatenate([p, xi]), np.full(6, np.nan), False
    try:
        eta, eta_dot = eta_from_pose_twist(p, q, v, w)
        return eta, eta_dot, False
    except SingularAttitudeError:
        xi = euler_from_quaternion(q)
        try:
            xi_dot = body_rates_to_euler_rates(xi, w)
        except ZeroDivisionError:  # cos(phi) = 0 exactly: no Euler rates exist
            xi_dot = np.full(3, np.nan)
        return np.concatenate([p, xi]), np.concatenate([rotation_from_quaternion(q) @ v, xi_dot]), True


def _eta(odometry: _Odometry) -> tuple[np.ndarray, np.ndarray, int]:
    rows = [_eta_row(*row) for row in zip(odometry.position, odometry.q, odometry.velocity, odometry.angular,
                                           odometry.velocity_in_body.tolist())]
    eta = np.array([r[0] for r in rows]).reshape(-1, 6)
    eta_dot = np.array([r[1] for r in rows]).reshape(-1, 6)
    return eta, eta_dot, sum(r[2] for r in rows)


# ----------------------------------------------------------------------------------------------- rotors

def _px4_geometry(parameters: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(positions FRD (n, 3) m, KM (n,) m, CT (n,)) from CA_ROTOR_COUNT / CA_ROTOR<i>_*, or None if absent."""
    count = parameters.get("CA_ROTOR_COUNT")
    if count is None or int(count) < 1:
        return None
    n = int(count)
    names = [f"CA_ROTOR{i}_{axis}" for i in range(n) for axis in ("PX", "PY", "KM")]
    if any(key not in parameters for key in names):
        return None
    positions = np.array([[parameters[f"CA_ROTOR{i}_PX"], parameters[f"CA_ROTOR{i}_PY"],
                           parameters.get(f"CA_ROTOR{i}_PZ", 0.0)] for i in range(n)], dtype=float)
    km = np.array([parameters[f"CA_ROTOR{i}_KM"] for i in range(n)], dtype=float)
    ct = np.array([parameters.get(f"CA_ROTOR{i}_CT", 1.0) for i in range(n)], dtype=float)  # equal CTs cancel
    return positions, km, ct


def px4_mixer(positions_frd, moment_ratios, thrust_coefficients) -> np.ndarray:
    """PX4's normalized multirotor mixer: (n, 4) M with per-motor relative thrusts c = M @ [roll, pitch, yaw,
    collective] for PX4's normalized torque setpoint (body FRD, [-1, 1]) and collective thrust (up, [0, 1]).

    As control_allocator's ActuatorEffectivenessRotors + ControlAllocationPseudoInverse (upward rotors): rotor i at
    p_i (m, FRD) with axis a = (0, 0, -1), thrust coefficient CT_i and moment ratio KM_i (> 0: CCW) has the
    effectiveness column [CT_i (p_i x a) - CT_i KM_i a; CT_i a]; M is its pseudo-inverse with PX4's normalization:
    roll and pitch columns divided by sqrt(max(|col_roll|^2, |col_pitch|^2) / (n / 2)), yaw by its largest entry,
    thrust by the mean |thrust entry|; entries below 1e-3 are zeroed. For a symmetric quad X this is +-0.707
    roll/pitch, +-1 yaw, 1 thrust per motor. Saturation: :func:`px4_motor_thrusts`."""
    p = np.asarray(positions_frd, dtype=float).reshape(-1, 3)
    km, ct = np.asarray(moment_ratios, dtype=float), np.asarray(thrust_coefficients, dtype=float)
    n = p.shape[0]
    if km.shape != (n,) or ct.shape != (n,):
        raise ValueError(f"px4_mixer: {n} positions but {km.size} moment ratios and {ct.size} thrust coefficients")
    # p x (0, 0, -1) = (-p_y, p_x, 0); - KM (0, 0, -1) = (0, 0, KM); thrust along FRD z: -CT
    effectiveness = np.stack([-ct * p[:, 1], ct * p[:, 0], ct * km, -ct])  # rows roll, pitch, yaw, thrust z
    mix = np.linalg.pinv(effectiveness)  # (n, 4)
    roll_pitch = math.sqrt(max(np.sum(mix[:, 0] ** 2), np.sum(mix[:, 1] ** 2)) / (n / 2))
    scale = np.array([roll_pitch, roll_pitch, mix[:, 2].max(), np.mean(np.abs(mix[:, 3]))])
    mix = mix / np.where(scale > 1.1920929e-07, scale, 1.0)  # FLT_EPSILON: PX4 leaves a zero scale alone
    mix[np.abs(mix) < 1e-3] = 0.0
    mix[:, 3] *= -1.0  # collective thrust up = -thrust z
    return mix


def px4_motor_thrusts(mixer: np.ndarray, setpoint) -> np.ndarray:
    """Relative motor thrusts (n,) in [0, 1] for one normalized [roll, pitch, yaw, collective] setpoint through
    :func:`px4_mixer`'s matrix, desaturated in PX4's priority without airmode: the collective (clipped to [0, 1])
    is kept, then roll/pitch and then yaw are scaled down until every motor is within [0, 1]; so a zero collective
    gives no thrust whatever the torque setpoint (a disarmed controller's wound-up yaw is not a yaw torque)."""
    roll, pitch, yaw, collective = (float(x) for x in setpoint)
    base = (mixer[:, 3] * min(max(collective, 0.0), 1.0)).tolist()
    tilt = (mixer[:, 0] * roll + mixer[:, 1] * pitch).tolist()
    base = [b + feasible_scale(base, tilt, 1.0) * d for b, d in zip(base, tilt)]
    turn = (mixer[:, 2] * yaw).tolist()
    scale = feasible_scale(base, turn, 1.0)
    return np.clip([b + scale * d for b, d in zip(base, turn)], 0.0, 1.0)  # clip: rounding only


def vehicle_mixer(vehicle: Vehicle) -> np.ndarray:
    """PX4's normalized mixer (:func:`px4_mixer`) of the vehicle's rotors: positions FLU -> FRD, KM = spin
    moment_ratio (PX4: positive for CCW), CT = max_thrust. What PX4 would use for this airframe when a log has no
    CA_ROTOR* parameters (a PX4 <= 1.12 log, any bag)."""
    return px4_mixer([(r.position[0], -r.position[1], -r.position[2]) for r in vehicle.rotors],
                     [r.spin * r.moment_ratio for r in vehicle.rotors], [r.max_thrust for r in vehicle.rotors])


def _log_vehicle(vehicle: Vehicle, geometry, rotor_geometry: str) -> tuple[Vehicle, str]:
    """The vehicle with the log's rotor geometry applied (module docstring), and what was done."""
    if geometry is None:
        return vehicle, f"{vehicle.name}: the preset's {len(vehicle.rotors)} rotors (the log has no CA_ROTOR* geometry)"
    if rotor_geometry == "preset":
        return vehicle, f"{vehicle.name}: the preset's {len(vehicle.rotors)} rotors (rotor_geometry='preset')"
    positions, km, _ = geometry
    if positions.shape[0] != len(vehicle.rotors):
        raise ValueError(f"the log has CA_ROTOR_COUNT {positions.shape[0]} but vehicle {vehicle.name!r} has "
                         f"{len(vehicle.rotors)} rotors: choose the matching preset or rotor_geometry='preset'")
    rotors = tuple(dataclasses.replace(r, position=(float(x), -float(y), -float(z)), spin=1 if k >= 0 else -1,
                                       moment_ratio=abs(float(k)), moment_coefficient=None)
                   for r, (x, y, z), k in zip(vehicle.rotors, positions.tolist(), km.tolist()))
    try:
        applied = dataclasses.replace(vehicle, rotors=rotors)
    except ValueError as err:
        raise ValueError(f"the log's CA_ROTOR* geometry does not make a vehicle: {err}") from None
    moved = max(float(np.max(np.abs(np.subtract(a.position, b.position)))) for a, b in zip(rotors, vehicle.rotors))
    flipped = [r.name for r, b in zip(rotors, vehicle.rotors) if r.spin != b.spin]
    ratios = ", ".join(f"{x:.4g}" for x in sorted({r.moment_ratio for r in rotors}))
    preset_ratios = ", ".join(f"{x:.4g}" for x in sorted({r.moment_ratio for r in vehicle.rotors}))
    return applied, (f"{vehicle.name} with the log's CA_ROTOR0..{len(rotors) - 1} geometry (PX/PY/PZ FRD -> FLU, "
                     f"spin from KM sign, moment ratio |KM| {ratios} m; thrust limits from the preset); vs the "
                     f"preset: positions up to {moved:.4f} m apart, moment ratio {preset_ratios} m, spin differs on "
                     f"{flipped or 'no rotor'}")


# ----------------------------------------------------------------------------------------------- input

def _hover_collective(topics: Topics, parameters: Mapping[str, float]) -> tuple[float, str]:
    if _has(topics, "hover_thrust_estimate", "hover_thrust"):
        h = _column(topics, "hover_thrust_estimate", "hover_thrust")
        valid = (_column(topics, "hover_thrust_estimate", "valid") > 0 if "valid" in topics["hover_thrust_estimate"]
                 else np.ones(h.size, dtype=bool)) & np.isfinite(h) & (h > 0)
        if valid.any():
            return float(np.median(h[valid])), f"hover_thrust_estimate median of {int(valid.sum())} valid"
    hover = parameters.get("MPC_THR_HOVER")
    if hover is None or not 0 < float(hover) <= 1:
        raise ValueError("normalized thrust needs a hover thrust to scale it to newtons: no valid "
                         f"hover_thrust_estimate and MPC_THR_HOVER is {'absent' if hover is None else float(hover)} "
                         "(expected in (0, 1])")
    return float(hover), "MPC_THR_HOVER"


def _normalized_setpoints(vehicle: Vehicle, mixer: np.ndarray, setpoints: np.ndarray, hover: float) -> tuple[
        np.ndarray, float]:
    """[T, tau FLU] rows for normalized [roll, pitch, yaw (FRD), collective] rows, and the thrust scale s."""
    def wrench(row: np.ndarray) -> np.ndarray:
        if not np.isfinite(row).all():
            return np.full(4, np.nan)
        return vehicle.wrench_from_normalized(px4_motor_thrusts(mixer, row), 0.0)

    s = vehicle.mass * vehicle.g / float(wrench(np.array([0.0, 0.0, 0.0, hover]))[0])
    # torques FRD -> FLU happen in the rotor matrix (the mixer's motor thrusts are frame free)
    return s * np.array([wrench(row) for row in setpoints]).reshape(-1, 4), s


def _esc_wrench(topics: Topics, vehicle: Vehicle, rows: np.ndarray) -> tuple[np.ndarray, str]:
    n = len(vehicle.rotors)
    missing = [r.name for r in vehicle.rotors if r.thrust_coefficient is None]
    if missing:
        raise ValueError(f"esc_status rpm needs rotors with thrust_coefficient; vehicle {vehicle.name!r} has none "
                         f"on {missing}")
    table = topics["esc_status"]
    count = np.asarray(table["esc_count"], dtype=np.int64)[rows] if "esc_count" in table else np.full(rows.size, n)
    speeds = np.full((rows.size, n), np.nan)
    for i in range(n):
        rpm = _column(topics, "esc_status", f"esc[{i}].esc_rpm")[rows]
        key = f"esc[{i}].actuator_function"
        function = np.asarray(table[key], dtype=np.int64)[rows] if key in table else np.zeros(rows.size, np.int64)
        motor = np.where(function >= MOTOR1_FUNCTION, function - MOTOR1_FUNCTION, i)
        ok = np.flatnonzero((motor < n) & (i < count))  # an ESC of another function, or beyond esc_count: none
        speeds[ok, motor[ok]] = np.abs(rpm[ok]) * 2 * math.pi / 60
    u = np.array([vehicle.wrench_from_speeds(w) if np.isfinite(w).all() else np.full(4, np.nan) for w in speeds])
    return u.reshape(-1, 4), "esc_status esc[i].esc_rpm -> |rpm| 2 pi / 60 rad/s, k_f w^2 (wrench_from_speeds)"


def _input(topics: Topics, parameters: Mapping[str, float], vehicle: Vehicle, mixer: np.ndarray, source: str,
           origin_us: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(stamps s, u rows [T, tau FLU], description) of one input source."""
    n = len(vehicle.rotors)
    topic = _INPUT_TOPICS[source][0]
    rows, t, _ = _stream(topics, topic, origin_us, sample=False)
    if source == "actuator_motors":
        c = _columns(topics, topic, [f"control[{i}]" for i in range(n)])[rows]
        stopped = int(np.isnan(c).any(axis=1).sum())
        c = np.clip(np.nan_to_num(c, nan=0.0), 0.0, 1.0)  # NaN: PX4's disarmed / stopped motor
        u = np.array([vehicle.wrench_from_normalized(row, 0.0) for row in c]).reshape(-1, 4)
        text = (f"actuator_motors control[0..{n - 1}] (relative thrust, thrust = c max_thrust; NaN = stopped, "
                f"{stopped} rows; THR_MDL_FAC {parameters.get('THR_MDL_FAC', 'absent')} is PX4's curve applied after "
                "this topic, not here)")
    elif source == "esc_rpm":
        u, text = _esc_wrench(topics, vehicle, rows)
    else:
        hover, hover_from = _hover_collective(topics, parameters)
        if source == "thrust_torque_setpoint":
            torque_rows, torque_t, _ = _stream(topics, "vehicle_torque_setpoint", origin_us, sample=False)
            torque = _columns(topics, "vehicle_torque_setpoint", ["xyz[0]", "xyz[1]", "xyz[2]"])[torque_rows]
            tau = held(torque_t, torque, t)
            # xyz[0], xyz[1] (forward / lateral thrust) are 0 for a multirotor: not used
            setpoints = np.column_stack([tau, -_column(topics, topic, "xyz[2]")[rows]])
            what = "vehicle_thrust_setpoint -xyz[2] + vehicle_torque_setpoint xyz (held)"
        else:
            setpoints = _columns(topics, topic, [f"control[{i}]" for i in range(4)])[rows]
            what = "actuator_controls_0 control[0..2] roll/pitch/yaw, control[3] thrust"
        u, s = _normalized_setpoints(vehicle, mixer, setpoints, hover)
        text = (f"{what}, normalized, through PX4's normalized mixer (px4_mixer) to motor thrusts x {s:.4f} so that "
                f"hover collective {hover:.4f} ({hover_from}) gives m g = {vehicle.mass * vehicle.g:.4f} N")
    return t, u, f"{text}; {t.size} messages at {_rate(t):.1f} Hz, stamped by timestamp"


def _input_source(topics: Topics, input_source: str | None, name: str) -> str:
    if input_source is not None:
        if input_source not in INPUT_SOURCES:
            raise ValueError(f"input_source must be one of {list(INPUT_SOURCES)}, got {input_source!r}")
        missing = [topic for topic in _INPUT_TOPICS[input_source] if not _has(topics, topic)]
        if missing:
            raise ValueError(f"{name}: input_source {input_source!r} needs {missing}, not in the log; the log has: "
                             f"{_found(topics)}")
        return input_source
    for source in INPUT_SOURCES:
        if all(_has(topics, topic) for topic in _INPUT_TOPICS[source]):
            return source
    needs = "; ".join(" + ".join(topics_) for topics_ in _INPUT_TOPICS.values())
    raise ValueError(f"{name}: no input; needs one of: {needs} (esc_status: rotors with thrust_coefficient); "
                     f"the log has: {_found(topics)}")


# ----------------------------------------------------------------------------------------------- phases

def _flags(topics: Topics, t: np.ndarray, origin_us: int) -> tuple[np.ndarray | None, np.ndarray | None,
                                                                     np.ndarray | None, str]:
    """(armed, landed, ground evidence) per sample (1/0/NaN; None if the log has no such topic), description."""
    armed = landed = evidence = None
    parts = []
    for topic, field, value in (("vehicle_status", "arming_state", ARMING_STATE_ARMED),
                                ("actuator_armed", "armed", 1)):
        if _has(topics, topic, field):
            rows, ts, _ = _stream(topics, topic, origin_us, sample=False)
            armed = held(ts, (_column(topics, topic, field)[rows] == value).astype(float), t)
            parts.append(f"armed: {topic} {field} == {value}")
            break
    if _has(topics, "vehicle_land_detected", "landed"):
        topic = "vehicle_land_detected"
        rows, ts, _ = _stream(topics, topic, origin_us, sample=False)
        fields = [f for f in ("landed", "maybe_landed", "ground_contact") if f in topics[topic]]
        flags = _columns(topics, topic, fields)[rows] > 0
        landed = held(ts, flags[:, 0].astype(float), t)
        evidence = held(ts, flags.any(axis=1).astype(float), t)
        parts.append(f"land detector: {topic} landed (flags), {' or '.join(fields)} (ground evidence)")
    if armed is None:
        parts.insert(0, "no arming topic (vehicle_status, actuator_armed): no phases")
    return armed, landed, evidence, "; ".join(parts)


# ----------------------------------------------------------------------------------------------- public

def px4_flight_log(topics: Topics, parameters: Mapping[str, float], vehicle: Vehicle, name: str,
                   input_source: str | None = None, *, time_origin_us: int = 0,
                   rotor_geometry: str = "log") -> FlightLog:
    """A FlightLog from PX4 topic tables (see the module docstring for every rule).

    topics: ``{topic: {field: array}}`` with pyulog's field names (uint64 us stamps). parameters: PX4 parameter
    name -> value (the log's). vehicle: the preset (or file) the log flew, with rotors. name: the run's name.
    input_source: one of INPUT_SOURCES, or None for the first present. time_origin_us: subtracted from every stamp
    (s = (us - origin) 1e-6). rotor_geometry: "log" (CA_ROTOR* where present) or "preset".
    Returns FlightLog(run, vehicle with the log's geometry, flag_phases). ValueError names what is missing or
    wrong (topic, field, row)."""
    if rotor_geometry not in ROTOR_GEOMETRIES:
        raise ValueError(f"rotor_geometry must be one of {list(ROTOR_GEOMETRIES)}, got {rotor_geometry!r}")
    if not vehicle.rotors:
        raise ValueError(f"vehicle {vehicle.name!r} has no rotors: PX4's inputs are per motor or normalized")
    origin = int(time_origin_us)
    odometry = _odometry(topics, origin, name)
    source = _input_source(topics, input_source, name)
    geometry = _px4_geometry(parameters)
    applied, vehicle_text = _log_vehicle(vehicle, geometry, rotor_geometry)
    # PX4 without CA_ROTOR*: its mixer of the same airframe, from the vehicle's rotors
    mixer = px4_mixer(*geometry) if geometry is not None else vehicle_mixer(applied)
    control_t, control_u, input_text = _input(topics, parameters, applied, mixer, source, origin)
    if odometry.t.size < 2:
        raise ValueError(f"{name}: the odometry has {odometry.t.size} samples; need at least 2")
    eta, eta_dot, singular = _eta(odometry)
    u = inputs_applied(odometry.t, control_t, control_u, hover_input(applied.to_params()))
    armed, landed, evidence, flags_text = _flags(topics, odometry.t, origin)
    weight = applied.mass * applied.g
    if armed is None:
        phases = flags = ()
    else:
        phases = flight_phases(odometry.t, armed, evidence, eta[:, 2], u[:, 0], weight)
        flags = flag_phases(odometry.t, armed, landed)
    nan_rows = int((~np.isfinite(eta).all(axis=1) | ~np.isfinite(eta_dot).all(axis=1)).sum())
    sources = (
        ("odometry", f"{odometry.description}; {odometry.t.size} rows, {nan_rows} with NaN, {singular} in the "
                     "singular roll band; to_rep105 ned_frd -> eta_from_pose_twist"),
        ("input", f"{source}: {input_text}; u[k] = the latest input stamped before t_k (hover m g before the first)"),
        ("time", f"odometry {odometry.time_field}, inputs and flags timestamp; s = (us - {origin}) * 1e-6"),
        ("phases", f"{flags_text}; flight_phases: height = odometry z, thrust = u T, weight {weight:.4f} N"),
        ("vehicle", vehicle_text),
    )
    # control_t: the stamp of each row's input, so the node's control-age rule sees how old it really is
    run = RecordedRun(odometry.t, eta, eta_dot, u, name=name, phases=phases, sources=sources,
                      control_t=control_stamps_applied(odometry.t, control_t))
    return FlightLog(run=run, vehicle=applied, flag_phases=flags)


def ulog_tables(path: Path | str) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, float], int]:
    """(topics of ULOG_TOPICS, multi_id 0; parameters: initial, then each change in log order; the log's start
    timestamp in us) of a ULog file; ValueError naming the file if pyulog cannot read it."""
    from pyulog import ULog  # pyulog only where a ULog file is read (the bag path has none)
    from pyulog.exceptions import ULogException

    try:
        ulog = ULog(str(path), list(ULOG_TOPICS))
    except (ULogException, OSError) as err:
        raise ValueError(f"{path}: not a readable ULog file ({type(err).__name__}: {err})") from None
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    parameters = dict(ulog.initial_parameters)
    for _, key, value in ulog.changed_parameters:
        parameters[key] = value
    return topics, parameters, int(ulog.start_timestamp)


def read_ulog(path: Path | str, vehicle: Vehicle, input_source: str | None = None, *,
              rotor_geometry: str = "log") -> FlightLog:
    """A FlightLog from a PX4 ULog file: :func:`ulog_tables` -> :func:`px4_flight_log` with times from the log's
    start; the run is named after the file. ValueError names the file and what is missing."""
    topics, parameters, start = ulog_tables(path)
    try:
        return px4_flight_log(topics, parameters, vehicle, Path(path).stem, input_source, time_origin_us=start,
                              rotor_geometry=rotor_geometry)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


__all__ = ["INPUT_SOURCES", "INTERPOLATION_GAP", "ROTOR_GEOMETRIES", "ULOG_TOPICS", "held", "px4_flight_log",
           "px4_mixer", "px4_motor_thrusts", "read_ulog", "ulog_tables", "vehicle_mixer"]
