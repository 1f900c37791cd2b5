"""PX4 topic tables and ULog files -> FlightLog (agno_sim_node.px4): hand-derived conversions on synthetic tables,
and the three public ULogs in test/data/ulog (phases against the logs' own flags and GPS, hover thrust vs m g)."""

import math
import time
from pathlib import Path

import numpy as np
import pytest
from agno_msgs_free_pkg.model import body_rates_to_euler_rates
from agno_msgs_free_pkg.phases import phase_at
from agno_msgs_free_pkg.vehicles import load_vehicle
from agno_sim_node.px4 import (
    held,
    px4_flight_log,
    px4_mixer,
    px4_motor_thrusts,
    read_ulog,
    ulog_tables,
    vehicle_mixer,
)

DATA = Path(__file__).parent / "data" / "ulog"
JMAVSIM = DATA / "sample_px4_events.ulg"
IRIS = load_vehicle("jmavsim_iris")  # 0.8 kg, 4 x 4.0 N, rotors at (+-0.1166726, +-0.1166726) m, moment ratio 0.0125 m
MG = IRIS.mass * IRIS.g
L = 0.1166726
S = math.sqrt(0.5)


BOOT_US = 1_000_000  # PX4 stamps count from boot, and 0 means "never published": the tables start 1 s after boot


def _us(t):
    return (np.round(np.asarray(t, dtype=float) * 1e6) + BOOT_US).astype(np.uint64)


def odometry(t, position=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
             angular=(0.0, 0.0, 0.0), pose_frame=1, velocity_frame=1, old=False):
    """A vehicle_odometry table (rows broadcast from one value or given per row)."""
    n = len(t)
    cols = {name: np.broadcast_to(np.asarray(v, dtype=float), (n, len(v) if np.ndim(v) == 1 else np.shape(v)[1]))
            for name, v in (("position", position), ("q", q), ("velocity", velocity), ("angular", angular))}
    table = {"timestamp": _us(t), "timestamp_sample": _us(t)}
    if old:  # PX4 <= 1.13 layout
        table.update({"local_frame": np.full(n, pose_frame, np.uint8), "velocity_frame": np.full(n, velocity_frame,
                                                                                                  np.uint8)})
        for i, key in enumerate("xyz"):
            table[key] = cols["position"][:, i]
            table[f"v{key}"] = cols["velocity"][:, i]
        for i, key in enumerate(("rollspeed", "pitchspeed", "yawspeed")):
            table[key] = cols["angular"][:, i]
    else:
        table.update({"pose_frame": np.full(n, pose_frame, np.uint8),
                      "velocity_frame": np.full(n, velocity_frame, np.uint8)})
        for i in range(3):
            table[f"position[{i}]"] = cols["position"][:, i]
            table[f"velocity[{i}]"] = cols["velocity"][:, i]
            table[f"angular_velocity[{i}]"] = cols["angular"][:, i]
    for i in range(4):
        table[f"q[{i}]"] = cols["q"][:, i]
    return table


def motors(t, controls):
    controls = np.broadcast_to(np.asarray(controls, dtype=float), (len(t), 4))
    return {"timestamp": _us(t), "timestamp_sample": _us(t), **{f"control[{i}]": controls[:, i] for i in range(4)},
            **{f"control[{i}]": np.full(len(t), np.nan) for i in range(4, 12)}}


def log_of(topics, parameters=None, vehicle=IRIS, **kw):
    return px4_flight_log(topics, parameters or {}, vehicle, "synthetic", time_origin_us=BOOT_US, **kw)


T5 = [0.0, 0.1, 0.2, 0.3, 0.4]


# ---------------------------------------------------------------------------------------- frames, by hand

def test_level_north_facing_ned_is_psi_half_pi_in_enu():
    # q = identity: body FRD = NED, i.e. level, nose north. ENU/FLU: yaw +90 deg (x east, north is +y).
    log = log_of({"vehicle_odometry": odometry(T5, position=(1.0, 2.0, -3.0), velocity=(1.0, 0.0, 0.0),
                                               angular=(0.0, 0.0, 0.1)), "actuator_motors": motors(T5, 0.5)})
    eta, eta_dot = log.run.eta, log.run.eta_dot
    np.testing.assert_allclose(eta, np.tile([2.0, 1.0, 3.0, 0.0, 0.0, math.pi / 2], (5, 1)), atol=1e-12)
    # north at 1 m/s is ENU +y; yaw rate +0.1 rad/s about FRD z (down: clockwise from above) is psi_dot = -0.1
    np.testing.assert_allclose(eta_dot, np.tile([0.0, 1.0, 0.0, 0.0, 0.0, -0.1], (5, 1)), atol=1e-12)


def test_east_facing_with_body_frame_velocity():
    # yaw +90 deg about NED down: nose east, ENU psi = 0; 1 m/s forward in body FRD (velocity_frame 3) is ENU +x
    log = log_of({"vehicle_odometry": odometry(T5, q=(S, 0.0, 0.0, S), velocity=(1.0, 0.0, 0.0), velocity_frame=3),
                  "actuator_motors": motors(T5, 0.5)})
    np.testing.assert_allclose(log.run.eta[0, 3:], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(log.run.eta_dot[0, :3], [1.0, 0.0, 0.0], atol=1e-12)
    assert "velocity body FRD" in dict(log.run.sources)["odometry"]


@pytest.mark.parametrize("q, expected", [
    ((math.cos(0.1), math.sin(0.1), 0.0, 0.0), (0.2, 0.0)),    # FRD roll +0.2 (right wing down) = FLU roll +0.2
    ((math.cos(0.05), 0.0, math.sin(0.05), 0.0), (0.0, -0.1)),  # FRD pitch +0.1 (nose up) = FLU pitch -0.1
])
def test_roll_and_pitch_signs(q, expected):
    log = log_of({"vehicle_odometry": odometry(T5, q=q), "actuator_motors": motors(T5, 0.5)})
    np.testing.assert_allclose(log.run.eta[0, 3:], [*expected, math.pi / 2], atol=1e-12)


def test_old_layout_and_absent_frame_fields_give_the_same_samples():
    args = {"position": (1.0, -2.0, -0.5), "q": (0.9, 0.1, -0.2, 0.3873), "velocity": (0.3, -0.1, 0.2),
            "angular": (0.05, -0.02, 0.1)}
    new = log_of({"vehicle_odometry": odometry(T5, **args), "actuator_motors": motors(T5, 0.5)}).run
    old = log_of({"vehicle_odometry": odometry(T5, old=True, pose_frame=0, velocity_frame=0, **args),
                  "actuator_motors": motors(T5, 0.5)}).run
    bare_table = {k: v for k, v in odometry(T5, **args).items() if not k.endswith("_frame")}
    bare = log_of({"vehicle_odometry": bare_table, "actuator_motors": motors(T5, 0.5)}).run
    np.testing.assert_array_equal(old.eta, new.eta)
    np.testing.assert_array_equal(old.eta_dot, new.eta_dot)
    np.testing.assert_array_equal(bare.eta_dot, new.eta_dot)
    assert "pose_frame absent: NED assumed" in dict(bare.sources)["odometry"]


def test_unknown_frame_is_refused_naming_the_row():
    table = odometry(T5)
    table["pose_frame"] = np.array([1, 1, 0, 1, 1], np.uint8)
    with pytest.raises(ValueError, match=r"vehicle_odometry: pose_frame = 0 at row 2 is not a frame"):
        log_of({"vehicle_odometry": table, "actuator_motors": motors(T5, 0.5)})


def test_nan_rows_are_kept():
    position = np.zeros((5, 3))
    position[2] = np.nan  # PX4: invalid position
    log = log_of({"vehicle_odometry": odometry(T5, position=position, velocity=(1.0, 0.0, 0.0)),
                  "actuator_motors": motors(T5, 0.5)})
    run = log.run
    assert run.t.size == 5
    assert np.isnan(run.eta[2, :3]).all() and np.isnan(run.eta_dot[2]).all()
    np.testing.assert_allclose(run.eta[2, 3:], [0.0, 0.0, math.pi / 2], atol=1e-12)  # the attitude is still known
    assert np.isfinite(np.delete(run.eta, 2, axis=0)).all() and np.isfinite(np.delete(run.eta_dot, 2, axis=0)).all()
    assert "5 rows, 1 with NaN" in dict(run.sources)["odometry"]


def test_singular_roll_keeps_eta_and_euler_rates():
    roll = math.radians(88.0)  # |cos| = 0.035 < 0.1: eta_from_pose_twist refuses it
    q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    log = log_of({"vehicle_odometry": odometry(T5, q=q, angular=(0.1, 0.0, 0.0)), "actuator_motors": motors(T5, 0.5)})
    run = log.run
    np.testing.assert_allclose(run.eta[:, 3:], np.tile([roll, 0.0, math.pi / 2], (5, 1)), atol=1e-9)
    # omega FLU (0.1, 0, 0) at theta = 0: Theta^-1 omega = (0.1, 0, 0), the roll rate itself
    np.testing.assert_allclose(run.eta_dot[:, 3:], np.tile([0.1, 0.0, 0.0], (5, 1)), atol=1e-9)
    np.testing.assert_allclose(run.eta_dot[0, 3:], body_rates_to_euler_rates(run.eta[0, 3:], [0.1, 0.0, 0.0]))
    assert "5 in the singular roll band" in dict(run.sources)["odometry"]


# ---------------------------------------------------------------------------------------- the other odometry

def test_local_position_route_uses_the_fastest_clock_and_interpolates():
    t_pos = np.arange(0.1, 1.01, 0.1)   # 10 Hz, starts later than the rates
    t_att = np.r_[np.arange(9), np.arange(15, 21)] * 0.05  # 20 Hz, with a gap from 0.40 to 0.75 s
    t_rates = np.arange(0.0, 1.001, 0.02)  # 50 Hz: the clock
    topics = {
        "vehicle_local_position": {"timestamp": _us(t_pos), "timestamp_sample": _us(t_pos), "x": 2.0 * t_pos,
                                   "y": np.zeros(t_pos.size), "z": -t_pos, "vx": np.full(t_pos.size, 2.0),
                                   "vy": np.zeros(t_pos.size), "vz": np.full(t_pos.size, -1.0)},
        "vehicle_attitude": {"timestamp": _us(t_att), "timestamp_sample": _us(t_att),
                             **{f"q[{i}]": np.full(t_att.size, float(i == 0)) for i in range(4)}},
        "vehicle_angular_velocity": {"timestamp": _us(t_rates), "timestamp_sample": _us(t_rates),
                                     **{f"xyz[{i}]": np.zeros(t_rates.size) for i in range(3)}},
        "actuator_motors": motors(t_rates, 0.5),
    }
    run = log_of(topics).run
    np.testing.assert_allclose(run.t, t_rates, atol=1e-12)
    # NaN before the first position and between the attitude samples 0.40 and 0.75 s (7 steps > 3 x 0.05 s)
    inside = (run.t >= 0.1 - 1e-9) & ~((run.t > 0.4 + 1e-9) & (run.t < 0.75 - 1e-9))
    # x = 2 t (north) is linear: interpolated exactly; ENU y = north, z = up = t
    np.testing.assert_allclose(run.eta[inside, 1], 2.0 * run.t[inside], atol=1e-9)
    np.testing.assert_allclose(run.eta[inside, 2], run.t[inside], atol=1e-9)
    np.testing.assert_allclose(run.eta_dot[inside, :3], np.tile([0.0, 2.0, 1.0], (inside.sum(), 1)), atol=1e-9)
    assert np.isnan(run.eta[~inside]).any(axis=1).all()  # before the first position, across the attitude gap
    text = dict(run.sources)["odometry"]
    assert "sample clock vehicle_angular_velocity (the fastest)" in text
    assert f"{run.t.size} rows, {int((~inside).sum())} with NaN" in text


def test_missing_odometry_and_input_name_what_would_do():
    with pytest.raises(ValueError, match=r"synthetic: no odometry; needs one of: vehicle_odometry; "
                                         r"vehicle_local_position \+ vehicle_attitude .*the log has: "
                                         r"\['actuator_motors', 'vehicle_local_position'\]"):
        log_of({"vehicle_local_position": {"timestamp": _us(T5)}, "actuator_motors": motors(T5, 0.5)})
    with pytest.raises(ValueError, match=r"no input; needs one of: actuator_motors; vehicle_thrust_setpoint \+ "
                                         r"vehicle_torque_setpoint; actuator_controls_0; esc_status .*the log has: "
                                         r"\['vehicle_odometry', 'vehicle_thrust_setpoint'\]"):
        log_of({"vehicle_odometry": odometry(T5), "vehicle_thrust_setpoint": {"timestamp": _us(T5)}})
    with pytest.raises(ValueError, match=r"input_source 'esc_rpm' needs \['esc_status'\], not in the log"):
        log_of({"vehicle_odometry": odometry(T5), "actuator_motors": motors(T5, 0.5)}, input_source="esc_rpm")
    with pytest.raises(ValueError, match="input_source must be one of"):
        log_of({"vehicle_odometry": odometry(T5), "actuator_motors": motors(T5, 0.5)}, input_source="pwm")


def test_stamps_going_back_are_refused_in_plain_numbers():
    table = odometry(T5)
    table["timestamp_sample"] = _us([0.0, 0.1, 0.3, 0.2, 0.4])
    with pytest.raises(ValueError, match=r"vehicle_odometry: timestamp_sample goes back at row 3 \(0.200000 s "
                                         r"after 0.300000 s\)") as err:
        log_of({"vehicle_odometry": table, "actuator_motors": motors(T5, 0.5)})
    assert "np.float64" not in str(err.value)


# ---------------------------------------------------------------------------------------- inputs, by hand

def test_actuator_motors_thrust_by_hand_and_thr_mdl_fac_not_applied_twice():
    # actuator_motors is relative thrust: PX4 inverts THR_MDL_FAC after it, so 0.5 means 0.5 x 4.0 N per motor
    # (not 0.3 * 0.25 + 0.7 * 0.5 = 0.425 x 4.0 N)
    t = [0.0, 0.1, 0.2]
    log = log_of({"vehicle_odometry": odometry(T5), "actuator_motors": motors(t, [[0.5] * 4, [0.6, 0.5, 0.5, 0.5],
                                                                                   [np.nan] * 4])},
                 {"THR_MDL_FAC": 0.3})
    u = log.run.u
    np.testing.assert_allclose(u[0], [MG, 0, 0, 0])                # before any input stamped strictly before t
    np.testing.assert_allclose(u[1], [8.0, 0.0, 0.0, 0.0], atol=1e-12)
    # motor 1 (front right, FLU (L, -L), CCW) 0.4 N more: tau = (y f, -x f, -ratio f) = (-0.4 L, -0.4 L, -0.005)
    np.testing.assert_allclose(u[2], [8.4, -0.4 * L, -0.4 * L, -0.4 * 0.0125], atol=1e-12)
    np.testing.assert_allclose(u[3:], 0.0, atol=1e-12)             # NaN: PX4's stopped motors
    assert "THR_MDL_FAC 0.3 is PX4's curve applied after this topic" in dict(log.run.sources)["input"]


def test_input_stamped_at_a_sample_applies_after_it():
    log = log_of({"vehicle_odometry": odometry(T5), "actuator_motors": motors([0.1, 0.25], [[0.25] * 4, [0.5] * 4])})
    np.testing.assert_allclose(log.run.u[:, 0], [MG, MG, 4.0, 8.0, 8.0])
    # control_t: the stamp of each row's input (NaN: none yet), so the control-age rule sees 0.1, 0.05, 0.15 s
    np.testing.assert_allclose(log.run.control_t, [np.nan, np.nan, 0.1, 0.25, 0.25], rtol=0, atol=1e-12)


def test_held_is_the_latest_value_stamped_at_or_before():
    stamps = [0.3, 0.1, 0.2, 0.2]  # any order (a bag's receive order); of equal stamps the later in order wins
    values = [3.0, 1.0, 2.0, 2.5]
    np.testing.assert_array_equal(held(stamps, values, [0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 9.0]),
                                  [np.nan, 1.0, 1.0, 2.5, 2.5, 3.0, 3.0])
    rows = held([0.0, 1.0], [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [-1.0, 0.5, 1.0])  # (M, k) rows
    np.testing.assert_array_equal(rows, [[np.nan] * 3, [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])


def test_vehicle_mixer_of_the_iris_is_px4s_quad_x():
    # jmavsim_iris in PX4's numbering: FLU (L, -L) CCW, (-L, L) CCW, (L, L) CW, (-L, -L) CW, i.e. FRD (L, L), (-L, -L),
    # (L, -L), (-L, L): the quad X of test_px4_mixer_of_a_symmetric_quad_x_by_hand
    expected = np.array([[-S, S, 1, 1], [S, -S, 1, 1], [S, S, -1, 1], [-S, -S, -1, 1]])
    np.testing.assert_allclose(vehicle_mixer(IRIS), expected, atol=1e-6)


def test_px4_mixer_of_a_symmetric_quad_x_by_hand():
    # PX4 numbering, FRD: 0 front right CCW, 1 back left CCW, 2 front left CW, 3 back right CW
    positions = [(1.0, 1.0, 0.0), (-1.0, -1.0, 0.0), (1.0, -1.0, 0.0), (-1.0, 1.0, 0.0)]
    mix = px4_mixer(positions, [0.05, 0.05, -0.05, -0.05], [6.5] * 4)
    # roll right (+x FRD): less thrust on the right; pitch up: more in front; yaw +z FRD: more on the CCW rotors
    expected = np.array([[-S, S, 1, 1], [S, -S, 1, 1], [S, S, -1, 1], [-S, -S, -1, 1]])
    np.testing.assert_allclose(mix, expected, atol=1e-6)


def test_motor_thrusts_keep_the_collective_and_give_way_in_yaw():
    mix = px4_mixer([(1, 1, 0), (-1, -1, 0), (1, -1, 0), (-1, 1, 0)], [1, 1, -1, -1], [1] * 4)
    thrusts = [px4_motor_thrusts(mix, sp) for sp in ([0.3, 0.2, -0.7, 0.0], [0.0, 0.0, 1.0, 0.5], [0.0, 0.0, 0.2, 0.5],
                                                      [0.5, 0.0, 0.0, 0.9])]
    np.testing.assert_allclose(thrusts[0], 0.0, atol=1e-12)  # nothing without collective (a wound-up yaw)
    np.testing.assert_allclose(thrusts[1], [1.0, 1.0, 0.0, 0.0], atol=1e-12)  # yaw 1.0 halved to fit [0, 1]
    np.testing.assert_allclose(thrusts[2], [0.7, 0.7, 0.3, 0.3], atol=1e-12)  # fits: unchanged
    # roll 0.5 x 0.707 = +-0.354 on 0.9 would leave [0, 1]: scaled to +-0.1 (thrust kept)
    np.testing.assert_allclose(thrusts[3], [0.8, 1.0, 1.0, 0.8], atol=1e-12)


def _setpoints(t, thrust_z, torque):
    torque = np.broadcast_to(np.asarray(torque, dtype=float), (len(t), 3))
    return {"vehicle_thrust_setpoint": {"timestamp": _us(t), "xyz[0]": np.zeros(len(t)), "xyz[1]": np.zeros(len(t)),
                                        "xyz[2]": np.asarray(thrust_z, dtype=float)},
            "vehicle_torque_setpoint": {"timestamp": _us(t), **{f"xyz[{i}]": torque[:, i] for i in range(3)}}}


def test_thrust_and_torque_setpoints_scaled_by_hover_by_hand():
    t = [0.0, 0.1, 0.2, 0.3]
    topics = {"vehicle_odometry": odometry([0.05, 0.15, 0.25, 0.35]),
              **_setpoints(t, [-0.25, -0.5, -0.5, -0.5], [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])}
    log = log_of(topics, {"MPC_THR_HOVER": 0.5})
    u = log.run.u
    s = MG / (0.5 * 16.0)  # hover 0.5 on 4 x 4.0 N gives m g
    np.testing.assert_allclose(u[:, 0], [0.5 * MG, MG, MG, MG], atol=1e-12)
    roll = 0.1 * S * 4 * L * 4.0 * s  # +-0.0707 per motor, times its arm L
    yaw = 0.1 * 4 * 0.0125 * 4.0 * s
    np.testing.assert_allclose(u[1, 1:], [roll, 0, 0], atol=1e-12)   # FRD roll right = FLU roll +
    np.testing.assert_allclose(u[2, 1:], [0, -roll, 0], atol=1e-12)  # FRD pitch up = FLU -y
    np.testing.assert_allclose(u[3, 1:], [0, 0, -yaw], atol=1e-12)   # FRD yaw +z (down) = FLU -z
    # hover_thrust_estimate (valid rows) wins over MPC_THR_HOVER
    topics["hover_thrust_estimate"] = {"timestamp": _us([0.0, 0.1]), "hover_thrust": np.array([0.9, 0.4]),
                                       "valid": np.array([0, 1])}
    u2 = log_of(topics, {"MPC_THR_HOVER": 0.5}).run.u
    np.testing.assert_allclose(u2[1, 0], MG * 0.5 / 0.4)
    assert "hover collective 0.4000 (hover_thrust_estimate median of 1 valid)" in dict(log_of(topics).run.sources)[
        "input"]


def test_esc_rpm_by_hand_and_refused_without_thrust_coefficient():
    x500 = load_vehicle("x500")
    esc = {"timestamp": _us([0.0]), "esc_count": np.array([4])}
    for i, rpm in enumerate([6000.0, 6000.0, 6000.0, -6000.0]):  # a reversed ESC reports a negative rpm
        esc[f"esc[{i}].esc_rpm"] = np.array([rpm])
    topics = {"vehicle_odometry": odometry(T5), "esc_status": esc}
    u = log_of(topics, vehicle=x500).run.u
    w = 6000.0 * 2 * math.pi / 60
    np.testing.assert_allclose(u[1], [4 * 8.54858e-06 * w * w, 0, 0, 0], atol=1e-9)
    with pytest.raises(ValueError, match="esc_status rpm needs rotors with thrust_coefficient"):
        log_of(topics)


# ---------------------------------------------------------------------------------------- geometry, phases

CA = {"CA_ROTOR_COUNT": 4, **{f"CA_ROTOR{i}_{k}": v for i, (px, py, km) in enumerate(
    [(0.15, 0.25, 0.05), (-0.15, -0.19, 0.05), (0.15, -0.25, -0.05), (-0.15, 0.19, -0.05)])
    for k, v in (("PX", px), ("PY", py), ("PZ", 0.0), ("KM", km), ("CT", 6.5))}}


def test_rotor_geometry_from_ca_parameters():
    topics = {"vehicle_odometry": odometry(T5), "actuator_motors": motors(T5, 0.5)}
    vehicle = log_of(topics, CA).vehicle
    assert [r.position for r in vehicle.rotors] == [(0.15, -0.25, -0.0), (-0.15, 0.19, -0.0), (0.15, 0.25, -0.0),
                                                    (-0.15, -0.19, -0.0)]
    assert [r.spin for r in vehicle.rotors] == [1, 1, -1, -1] and {r.moment_ratio for r in vehicle.rotors} == {0.05}
    assert [r.max_thrust for r in vehicle.rotors] == [4.0] * 4 and vehicle.mass == IRIS.mass
    assert log_of(topics, CA, rotor_geometry="preset").vehicle.rotors == IRIS.rotors
    with pytest.raises(ValueError, match="the log has CA_ROTOR_COUNT 6 but vehicle 'jmavsim_iris' has 4 rotors"):
        log_of(topics, {**CA, "CA_ROTOR_COUNT": 6, **{f"CA_ROTOR{i}_{k}": 0.1 for i in (4, 5) for k in
                                                       ("PX", "PY", "KM")}})


def test_phases_from_status_and_land_detector_tables():
    t = np.arange(0.0, 10.0, 0.5)
    topics = {
        "vehicle_odometry": odometry(t),
        "actuator_motors": motors([0.0, 4.0, 8.0], [[0.0] * 4, [0.5] * 4, [0.0] * 4]),
        "vehicle_status": {"timestamp": _us([0.0, 2.0, 9.0]), "arming_state": np.array([1, 2, 1], np.uint8)},
        "vehicle_land_detected": {"timestamp": _us([0.0, 3.0, 8.6]), "landed": np.array([1, 0, 1]),
                                  "maybe_landed": np.array([1, 0, 1]), "ground_contact": np.array([1, 0, 1])},
    }
    log = log_of(topics)
    # thrust 8 N >= 0.9 m g from the input stamped 4.0 (applies from the sample at 4.5); the detector says
    # "not landed" from 3.0 but the vehicle lifts only then; the thrust cut at 8.0 lands it at 8.5 (at ground level)
    assert log.run.phases == ((0.0, 2.0, "disarmed"), (2.0, 4.5, "on_ground"), (4.5, 8.5, "airborne"),
                              (8.5, 9.0, "on_ground"), (9.0, 10.0, "disarmed"))
    assert log.flag_phases == ((0.0, 2.0, "disarmed"), (2.0, 3.0, "on_ground"), (3.0, 9.0, "airborne"),
                               (9.0, 10.0, "disarmed"))
    del topics["vehicle_status"]
    assert log_of(topics).run.phases == () and "no arming topic" in dict(log_of(topics).run.sources)["phases"]


# ---------------------------------------------------------------------------------------- the public ULogs

@pytest.fixture(scope="module")
def jmavsim():
    start = time.perf_counter()
    log = read_ulog(JMAVSIM, IRIS)
    print(f"\nread_ulog {JMAVSIM.name}: {time.perf_counter() - start:.3f} s wall")
    return log


def _change_time(path, topic, field, value):
    """The log's own time (s from its start) of the first message with field == value (pyulog directly)."""
    topics, _, start = ulog_tables(path)
    table = topics[topic]
    k = int(np.argmax(np.asarray(table[field]) == value))
    return (int(table["timestamp"][k]) - start) * 1e-6


def test_jmavsim_log_sources(jmavsim):
    sources = dict(jmavsim.run.sources)
    assert set(sources) == {"odometry", "input", "time", "phases", "vehicle"}
    assert sources["odometry"].startswith("vehicle_local_position x..vz NED")
    assert "sample clock vehicle_angular_velocity" in sources["odometry"]
    assert sources["input"].startswith("actuator_motors:")
    assert sources["time"].startswith("odometry timestamp_sample")
    assert "CA_ROTOR0..3" in sources["vehicle"] and "spin differs on no rotor" in sources["vehicle"]
    assert jmavsim.run.t.size == 1558 and 0.0 < jmavsim.run.t[0] < 0.1 and 31.0 < jmavsim.run.t[-1] < 31.2


def test_jmavsim_yaw_and_height_match_px4s_own_heading_and_z(jmavsim):
    # PX4's heading (from its q, NED: 0 = north, clockwise) is ENU psi = pi/2 - heading; ENU z = -NED z
    topics, _, start = ulog_tables(JMAVSIM)
    position = topics["vehicle_local_position"]
    t = (position["timestamp_sample"].astype(np.int64) - start) * 1e-6
    run = jmavsim.run
    ok = np.isfinite(run.eta).all(axis=1)
    psi = np.pi / 2 - np.interp(run.t[ok], t, position["heading"])
    assert np.max(np.abs(np.angle(np.exp(1j * (run.eta[ok, 5] - psi))))) < 0.01
    np.testing.assert_allclose(run.eta[ok, 2], -np.interp(run.t[ok], t, position["z"]), atol=1e-6)
    assert 2.0 < run.eta[ok, 2].max() < 2.3  # the climb to ~2.2 m


def test_jmavsim_log_phases_against_its_flags(jmavsim):
    armed_at = _change_time(JMAVSIM, "vehicle_status", "arming_state", 2)           # 14.936 s
    flying_at = _change_time(JMAVSIM, "vehicle_land_detected", "landed", 0)         # 16.74 s
    flags = jmavsim.flag_phases
    assert [p[2] for p in flags] == ["disarmed", "on_ground", "airborne", "on_ground", "disarmed"]
    assert 0.0 <= flags[1][0] - armed_at <= 0.021 and 0.0 <= flags[2][0] - flying_at <= 0.021  # next 50 Hz sample
    phases = jmavsim.run.phases
    print("flags ", [(round(a, 2), round(b, 2), c) for a, b, c in flags])
    print("phases", [(round(a, 2), round(b, 2), c) for a, b, c in phases])
    assert [p[2] for p in phases] == ["disarmed", "on_ground", "airborne", "on_ground", "disarmed"]
    assert phases[1][0] == flags[1][0] and phases[4][0] == flags[4][0]  # arming is the log's
    # GPS (jMAVSim) shows lift-off at ~18.9 s and touchdown at ~25.7 s; the land detector 16.74 s and 28.13 s
    take_off, touch_down = phases[2][0], phases[2][1]
    assert 18.0 < take_off < 18.9 and flags[2][0] < take_off
    assert 25.7 < touch_down < 27.5 and touch_down < flags[2][1]


def test_jmavsim_hover_thrust_is_m_g(jmavsim):
    run = jmavsim.run
    steady = (run.t > 23.2) & (run.t < 25.5)  # RTL descent at a constant 0.74 m/s: no vertical acceleration
    tilt = np.cos(run.eta[steady, 3]) * np.cos(run.eta[steady, 4])  # R33 of ZXY
    vertical = float(np.mean(run.u[steady, 0] * tilt))
    print(f"steady descent: T R33 = {vertical:.4f} N, m g = {MG:.4f} N ({vertical / MG:.4f})")
    assert abs(vertical / MG - 1) < 0.01
    airborne = phase_at(run.phases, run.t) == "airborne"
    assert abs(float(np.mean(run.u[airborne, 0])) / MG - 1) < 0.05


def test_jmavsim_setpoint_input_agrees_with_the_motors(jmavsim):
    setpoints = read_ulog(JMAVSIM, IRIS, "thrust_torque_setpoint").run
    airborne = phase_at(jmavsim.run.phases, jmavsim.run.t) == "airborne"
    gap = setpoints.u[airborne, 0] - jmavsim.run.u[airborne, 0]
    assert abs(float(np.mean(gap))) < 0.02 * MG and float(np.std(gap)) < 0.05 * MG
    assert "hover_thrust_estimate" in dict(setpoints.sources)["input"]
    with pytest.raises(ValueError, match="sample_px4_events.ulg: esc_status rpm needs rotors with thrust_coeff"):
        read_ulog(JMAVSIM, IRIS, "esc_rpm")
    assert read_ulog(JMAVSIM, IRIS, rotor_geometry="preset").vehicle.rotors == IRIS.rotors


@pytest.mark.parametrize("name, vehicle", [("sample_logging_tagged_and_default_params", "jmavsim_iris"),
                                           ("sample_appended_multiple", "x500")])
def test_on_ground_logs_are_disarmed_throughout(name, vehicle):
    log = read_ulog(DATA / f"{name}.ulg", load_vehicle(vehicle))
    run = log.run
    assert dict(run.sources)["input"].startswith("actuator_controls: actuator_controls_0")
    assert run.phases == log.flag_phases == ((float(run.t[0]), float(2 * run.t[-1] - run.t[-2]), "disarmed"),)
    # NaN rows only where the attitude clock runs past the position stream's ends (no extrapolation)
    nan_rows = np.flatnonzero(~np.isfinite(run.eta).all(axis=1))
    print(f"{name}: {run.t.size} rows, NaN rows {nan_rows.tolist()}")
    assert nan_rows.size <= 10 and np.all((nan_rows < 5) | (nan_rows >= run.t.size - 5))
    finite = np.isfinite(run.eta).all(axis=1)
    assert np.all(np.abs(run.eta[finite, 2]) < 0.5) and np.all(np.abs(run.eta[finite, 3:5]) < 0.1)  # resting, level
    np.testing.assert_allclose(run.u[:, 0], 0.0, atol=0.1)  # zero collective: no thrust, whatever the yaw integrator


def test_unreadable_file_is_named(tmp_path):
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog")
    with pytest.raises(ValueError, match="bad.ulg: not a readable ULog file"):
        read_ulog(bad, IRIS)
