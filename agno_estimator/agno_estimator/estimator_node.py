"""EstimatorNode: one registered wrench estimator of the core, run on odometry + applied control.

Topics (relative names, so a namespace applies; QoS below)
    sub ``odom``     nav_msgs/Odometry: pose in world, twist in base_link (REP-105).
    sub ``control``  geometry_msgs/WrenchStamped in base_link: the total [T (force.z), tau] actually applied
                     after allocation and saturation; header.stamp = the odometry stamp it answered.
    pub ``wrench/<estimator>``  geometry_msgs/WrenchStamped: the estimate; header.stamp = the odometry
                     stamp it answers; frame_id "world" (force world, torque R M_body) or "base_link"
                     (force R^T f, torque M_body) per ``wrench_frame``.
    pub ``/diagnostics``  diagnostic_msgs/DiagnosticArray at ~1 Hz (wall): the estimator's diagnostics()
                     (agno: kappa, tau_c = time constant of eq. 34), us_per_step (mean update cost),
                     input_age, the measured odometry rate and largest stamp step, and every counter of stats().

Stamp contract (the offline loop of agno_msgs_free_pkg.simulation.run_closed_loop)
    Odometry at t_k is processed with the control stamped t_{k-1} (StampPairing mode "previous"): the input
    applied over (t_{k-1}, t_k]. Messages may arrive in any order (each topic in stamp order, one source
    each); an odometry sample waits up to ``control_timeout`` s (wall) for its control, then is processed
    with the latest control received (stamped at or before the newest odometry) and counted stale. The first
    update after a (re)start only initializes the estimator and is given the hover input u = [m g, 0, 0, 0]
    (the offline loop's initial u, which the initialization does not use).
    Odometry stamped like the newest one accepted (the simulator re-sends in lockstep) is not estimated again;
    its estimate, if already published, is re-sent (it may have been lost while the graph connected). Odometry
    whose stamp goes backwards (a bag loop, a restarted simulator) resets the estimator and the pairing and
    is logged; until the control stream has gone back too, controls stamped after the newest odometry are
    dropped as leftovers of the old run.

Bad input (agno_msgs_free_pkg.screening and model.check_attitude decide; each case has a counter in stats()
and on /diagnostics, which turns WARN when one grew since the last report, and a warning logged at most once
per second per counter, with its count)
    Refused messages (counted per kind and in rejected_inputs; no output for them):
      * malformed stamp (negative, nanosec >= 1e9) or wrong frame (``odom_frame_id``, ``odom_child_frame_id``,
        ``control_frame_id``; "" = not checked): ``odometry_bad_stamp``, ``odometry_wrong_frame``,
        ``control_bad_stamp``, ``control_wrong_frame``. Such a message is foreign to the stream: it is dropped
        before the stamp bookkeeping (it cannot reset the estimator or pose as a duplicate).
      * odometry with non-finite (or overflowing) pose/twist or a quaternion whose norm is off 1 by more than
        1e-3 (zero included; nearer ones are normalized): ``odometry_non_finite``, ``odometry_bad_quaternion``.
        It still takes its place in the pairing, so the next sample pairs with the control it wants.
      * control non-finite or beyond the actuator limits (screening.InputLimits: T in [0, 2 max_thrust_per_uav]
        and the torques the rotors can make, widened by ``control_limit_margin`` of each range):
        ``control_non_finite``, ``control_out_of_range``. The odometry waiting for it is withheld at once.
      * a non-finite estimate (never published; the estimator is reset): ``estimate_non_finite``; a sample the
        core estimator refuses (ValueError; the screening above leaves none): ``estimate_refused``.
    Withheld estimates (the sample is not estimated and nothing is published; the estimator keeps its state):
      * no control received yet after the first update, or a control older than ``max_control_age`` (stamp
        time; a stale pair within it is used): ``withheld_no_control``, ``withheld_stale_control``; a refused
        control: ``withheld_rejected_control``. Publishing resumes with the next sample that has a usable control.
      * roll in the ZXY singular band |cos phi| < model.SINGULAR_COS_PHI (|phi| > 84.3 deg), where Euler rates
        do not exist: ``withheld_singular_attitude``.
      * a sample stamped less than ``min_period_fraction`` dt after the last update (rate far above nominal):
        ``too_close``; the next update integrates over the whole interval.
    Re-initialized: a stamp step between two updates above ``max_gap`` (odometry gap, or a long withheld
    stretch) resets the estimator instead of integrating the huge dt (``gap_reinits``); that sample initializes
    it (its estimate is the initial zero). Time going backwards resets as described above (``resets``;
    ``zero_stamps`` counts the resets to a zero stamp: an unset header, or a source restarted at t = 0).
    Reported only: covariance garbage (non-finite, negative variance, asymmetric): the estimators use no
    covariance, so the sample is estimated (``covariance_garbage``); and an odometry rate measured from the stamps
    off the nominal 1/dt by more than a factor 2 (``odometry_rate``, ``max_stamp_step`` on /diagnostics).

QoS
    odom, control and wrench/<estimator>: reliable, keep-last 10, volatile. Reliable because every sample
    matters in lockstep (a lost control turns a pair stale and the run stops reproducing the offline loop;
    a lost odometry skips an update); keep-last 10 absorbs ~0.1 s of bursts/reordering at 100 Hz with bounded
    memory; volatile so a late joiner is never replayed old stamps (they would look like time going
    backwards). The subscriptions (odom, control or rotor_input) follow the ``qos`` parameter: "auto" (default)
    is reliable while every publisher is and best effort once one is (MAVROS, PX4's bridge), see
    runtime.GuardedNode.create_state_subscription.

Parameters: see :func:`parameter_specs` (one table; validated by the core's configs). A valid change of an
estimator option (gains, dt, noise settings) rebuilds the estimator with the new config at once: its state
restarts (the next sample only initializes it and the estimate re-converges from zero).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Any

from agno_msgs_free_pkg.bounds import Bound
from agno_msgs_free_pkg.contact import (
    CALIBRATION_BOUNDS,
    CONTACT_BOUNDS,
    OFFSET_BOUND,
    CalibrationConfig,
    ContactConfig,
    WrenchSupervisor,
)
from agno_msgs_free_pkg.estimators import AgnoConfig, EkfConfig, available_estimators, make_estimator
from agno_msgs_free_pkg.estimators.agno import AGNO_BOUNDS
from agno_msgs_free_pkg.estimators.ekf import VARIANCE_BOUND
from agno_msgs_free_pkg.model import SingularAttitudeError, hover_input
from agno_msgs_free_pkg.online import ScreenedEstimator
from agno_msgs_free_pkg.pairing import TIMEOUT_BOUND, Pair, StampPairing
from agno_msgs_free_pkg.screening import (
    TIMING_BOUNDS,
    InputLimits,
    RejectedInput,
    SampleTiming,
    StampRate,
    StreamClock,
)
from agno_msgs_free_pkg.vehicles import CONTROL_SOURCES, RotorInput, Vehicle, available_vehicles, cached_vehicle
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from .conversions import (
    BODY_FRAME,
    WORLD_FRAME,
    WRENCH_FRAMES,
    CovarianceScreen,
    check_frame,
    checked_stamp_ns,
    control_to_input,
    fill_wrench_msg,
    odometry_to_state,
)
from .parameters import (
    MAX_STAMP_JUMP,
    ODOM_CONVENTION,
    ODOM_TWIST_FRAME,
    QOS,
    QUEUE_DEPTH,
    ParameterSpec,
    ParameterTable,
    odometry_convention,
)
from .runtime import STATE_QOS, GuardedNode, run, with_depth

DIAGNOSTICS_PERIOD = 1.0  # s, wall
# Refused messages per stream and kind (screening.RejectedInput.kind; "refused" for another ValueError); their sum is
# rejected_inputs.
REJECTION_COUNTS = ("odometry_bad_stamp", "odometry_far_stamp", "odometry_wrong_frame", "odometry_non_finite",
                    "odometry_bad_quaternion", "odometry_implausible", "odometry_jump", "odometry_missing_field",
                    "control_bad_stamp", "control_far_stamp", "control_wrong_frame", "control_non_finite",
                    "control_out_of_range", "control_refused",
                    "estimate_non_finite", "estimate_out_of_range", "estimate_refused")
# Counters of bad input: growth of any since the last report turns the diagnostics status WARN.
BAD_INPUT_COUNTS = ("rejected_inputs", "stale_pairs", "withheld_no_control", "withheld_stale_control",
                    "withheld_rejected_control", "withheld_singular_attitude", "too_close", "gap_reinits", "resets",
                    "zero_stamps", "stale_controls_dropped", "covariance_garbage", "relocations", "callback_errors")

_CAL, _CON = CalibrationConfig(), ContactConfig()
AGNO_SCALARS = ("k0", "k1", "k2", "damping")
AGNO_FLAGS = ("kappa_rate_compensation", "semi_implicit")
AGNO_ARRAYS = ("bandwidth", "output_filter")
EKF_ARRAYS = ("q_eta", "q_eta_dot", "q_wrench", "r_eta", "r_eta_dot", "p0_wrench")


@dataclass(frozen=True)
class _ArraySpec(ParameterSpec):
    """A double-array parameter whose default is [] ("not set"). rclpy cannot type an empty list (it
    would become a byte array), so it is declared with dynamic typing and the build checks the type."""

    def descriptor(self):
        desc = super().descriptor()
        desc.dynamic_typing = True
        return desc


def _preset_config(estimator: str, vehicle: str) -> Any:
    """The resolved config of a registered estimator with no options on the vehicle (its preset, with the vehicle's
    gains or Table I's scaled to it), or None."""
    try:
        return getattr(make_estimator(estimator, cached_vehicle(vehicle)), "config", None)
    except ValueError:
        return getattr(make_estimator(estimator), "config", None) if estimator in available_estimators() else None


def parameter_specs(estimator: str = "agno", vehicle: str = "paper_carrier") -> list[ParameterSpec]:
    """The node's one parameter table. Scalar and boolean AGNO defaults are the chosen estimator's preset on the
    vehicle (agno_literal: kappa_rate_compensation false; k0, k1 scaled to a vehicle without gains of its own);
    array options default to [] = the preset's value."""
    preset = _preset_config(estimator, vehicle)
    agno = preset if isinstance(preset, AgnoConfig) else AgnoConfig()
    array = "double array of 6 (rad/s); [] = not set (the preset's value)"
    variances = "double array of 1 (all channels) or 6; [] = EkfConfig default"
    return [
        ParameterSpec("estimator", estimator, f"registered estimator: {', '.join(available_estimators())}",
                      read_only=True),
        ParameterSpec("vehicle", vehicle, "vehicle description: a preset "
                      f"({', '.join(available_vehicles())}) or a YAML file (agno_msgs_free_pkg.vehicles); its mass "
                      "and inertia are the estimator's model, its rotors the control screening's range; gains not "
                      "set here are its own or Table I's scaled to it", read_only=True),
        ParameterSpec("control_source", "wrench", "the control input: 'wrench' (`control`, WrenchStamped [T, tau]) or "
                      "per rotor on `rotor_input` (sensor_msgs/JointState, names = the vehicle's rotor names): "
                      "'rotor_speeds' (velocity, rad/s), 'normalized_thrust' (effort in [0, 1]: PX4 actuator_motors), "
                      "'normalized_signal' (effort in [0, 1] through thrust_model_factor)", read_only=True),
        ParameterSpec("thrust_model_factor", 0.0, "PX4's THR_MDL_FAC f of normalized_signal: rel thrust = f s^2 + "
                      "(1 - f) s", range=Bound(0.0, 1.0, "", "PX4's THR_MDL_FAC is defined on [0, 1]")),
        ParameterSpec("motor_lag", False, "per-rotor input through the vehicle's first-order motor lag "
                      "(Rotor.time_constant): for commands, not for measured speeds"),
        ParameterSpec("wrench_frame", "world", "frame of the published wrench: 'world' (frame_id world; "
                      "torque R M_body) or 'body' (frame_id base_link; force R^T f)"),
        ParameterSpec("dt", 0.01, "nominal sample period (s); each update uses the measured stamp difference",
                      range=TIMING_BOUNDS["dt"]),
        ParameterSpec("control_timeout", 0.05, "wall time (s) an odometry sample waits for its control "
                      "(stamped at the previous odometry) before the latest control is used (counted stale)",
                      range=TIMEOUT_BOUND),
        ParameterSpec("max_control_age", 0.05, "oldest control (s, odometry stamp - control stamp) an update may "
                      "use; with an older one, or none, the estimate is withheld (not published); >= dt",
                      range=TIMING_BOUNDS["max_control_age"]),
        ParameterSpec("max_gap", 0.1, "stamp step (s) between two updates beyond which the estimator is "
                      "re-initialized instead of integrating it; > dt", range=TIMING_BOUNDS["max_gap"]),
        ParameterSpec("min_period_fraction", 0.1, "a sample stamped less than this fraction of dt after the last "
                      "update is skipped (rate far above nominal); in (0, 1)",
                      range=TIMING_BOUNDS["min_period_fraction"]),
        ParameterSpec("control_limit_margin", 0.1, "controls beyond the rotors' range (T in [0, 2 "
                      "max_thrust_per_uav], torques likewise) widened by this fraction of each range are refused; "
                      ">= 0", range=TIMING_BOUNDS["control_limit_margin"]),
        MAX_STAMP_JUMP,
        ParameterSpec("odom_frame_id", WORLD_FRAME, "expected header.frame_id of odom ('' = not checked)"),
        ParameterSpec("odom_child_frame_id", BODY_FRAME, "expected child_frame_id of odom ('' = not checked)"),
        ParameterSpec("control_frame_id", BODY_FRAME, "expected header.frame_id of control ('' = not checked)"),
        ODOM_CONVENTION,
        ODOM_TWIST_FRAME,
        QOS,
        QUEUE_DEPTH,
        ParameterSpec("wrench_offset", [0.0] * 6, "bias subtracted from every estimate, [f_x, f_y, f_z (world, N), "
                      "M_x, M_y, M_z (body, N m)]: what ~/calibrate measured (it sets this parameter and logs the "
                      "line to persist it)", range=OFFSET_BOUND),
        ParameterSpec("auto_calibrate", False, "take wrench_offset at the first still, settled hover (as ~/calibrate)"),
        ParameterSpec("calibration_window", _CAL.window, "~/calibrate averages the estimate over this window (s) of "
                      "stillness", range=CALIBRATION_BOUNDS["window"]),
        ParameterSpec("calibration_max_speed", _CAL.max_speed, "still: mean speed (m/s) below this",
                      range=CALIBRATION_BOUNDS["max_speed"]),
        ParameterSpec("calibration_max_rate", _CAL.max_rate, "still: mean Euler rate (rad/s) below this",
                      range=CALIBRATION_BOUNDS["max_rate"]),
        ParameterSpec("contact_threshold", list(_CON.threshold), "contact when |estimate - wrench_offset| exceeds "
                      "this per channel (N, N m) for contact_min_duration", range=CONTACT_BOUNDS["threshold"]),
        ParameterSpec("contact_min_duration", _CON.min_duration, "s above the threshold before contact is declared",
                      range=CONTACT_BOUNDS["min_duration"]),
        ParameterSpec("contact_release_duration", _CON.release_duration, "s below the release level before contact "
                      "ends", range=CONTACT_BOUNDS["release_duration"]),
        ParameterSpec("contact_release_fraction", _CON.release_fraction, "release level = this x threshold "
                      "(hysteresis)", range=CONTACT_BOUNDS["release_fraction"]),
        ParameterSpec("k0", agno.k0, "AGNO minimum gain k0 (eq. 39), > 0", range=AGNO_BOUNDS["k0"]),
        ParameterSpec("k1", agno.k1, "AGNO speed gain k1 (eq. 39), >= 0", range=AGNO_BOUNDS["k1"]),
        ParameterSpec("k2", agno.k2, "AGNO inertia gain k2 (eq. 39), >= 0", range=AGNO_BOUNDS["k2"]),
        ParameterSpec("damping", agno.damping or 0.0, "AGNO integral action damping ratio (needs a bandwidth); "
                      "0 = off (first-order observer)",
                      range=Bound(0.0, AGNO_BOUNDS["damping"].hi, "", f"0 = off; else {AGNO_BOUNDS['damping']}: "
                                  f"{AGNO_BOUNDS['damping'].why}")),
        ParameterSpec("kappa_rate_compensation", agno.kappa_rate_compensation,
                      "AGNO: compensate the gain rate (erratum 8); false = the printed eq. 26"),
        ParameterSpec("semi_implicit", agno.semi_implicit, "AGNO: semi-implicit update (erratum 10)"),
        _ArraySpec("bandwidth", [], f"AGNO per-channel bandwidth B = diag(w), {array}",
                   range=AGNO_BOUNDS["bandwidth"]),
        _ArraySpec("output_filter", [], f"AGNO output low-pass per channel (0 = off), {array}",
                   range=AGNO_BOUNDS["output_filter"]),
        _ArraySpec("q_eta", [], f"EKF eta spectral density (m^2/s, rad^2/s), {variances}", range=VARIANCE_BOUND),
        _ArraySpec("q_eta_dot", [], f"EKF eta_dot spectral density (m^2/s^3, rad^2/s^3), {variances}",
                   range=VARIANCE_BOUND),
        _ArraySpec("q_wrench", [], f"EKF wrench random walk (N^2/s, (N m)^2/s), {variances}", range=VARIANCE_BOUND),
        _ArraySpec("r_eta", [], f"EKF eta measurement variance (m^2, rad^2), {variances}", range=VARIANCE_BOUND),
        _ArraySpec("r_eta_dot", [], f"EKF eta_dot measurement variance ((m/s)^2, (rad/s)^2), {variances}",
                   range=VARIANCE_BOUND),
        _ArraySpec("p0_wrench", [], f"EKF initial wrench variance (N^2, (N m)^2), {variances}", range=VARIANCE_BOUND),
    ]


def _array_option(name: str, value: Any) -> tuple[float, ...] | None:
    """A double-array parameter value -> tuple of floats, or None when not set ([] or NOT_SET)."""
    if value is None or (not isinstance(value, str) and hasattr(value, "__len__") and len(value) == 0):
        return None
    if isinstance(value, str | bytes | bool | int | float) or any(isinstance(v, bool | bytes | str) for v in value):
        raise ValueError(f"{name} must be a double array, got {value!r}")
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class EstimatorSettings:
    """The node's validated configuration (built from the parameter table)."""

    estimator: str
    wrench_frame: str
    dt: float
    control_timeout: float
    options: tuple[tuple[str, Any], ...]  # passed to make_estimator: only the chosen estimator's options
    timing: SampleTiming
    limits: InputLimits
    frames: tuple[str, str, str]  # expected odom frame_id, odom child_frame_id, control frame_id ("" = any)
    max_stamp_jump: float  # s (screening.StreamClock)
    convention: tuple[str, str]  # odom_convention, odom_twist_frame (core conventions)
    supervision: tuple[CalibrationConfig, ContactConfig, bool]  # calibration, contact, auto_calibrate
    offset: tuple[float, ...]  # wrench_offset
    vehicle: Vehicle
    control_source: str
    rotor_input: tuple[float, bool]  # thrust_model_factor, motor_lag

    def make(self):
        return make_estimator(self.estimator, self.vehicle, self.dt, **dict(self.options))

    def same_estimator(self, other: EstimatorSettings | None) -> bool:
        return other is not None and (self.estimator, self.dt, self.options) == (other.estimator, other.dt,
                                                                                 other.options)


def build_settings(values: dict[str, Any]) -> EstimatorSettings:
    """Validate parameter values (the core's configs give the reasons); raises ValueError/TypeError."""
    name = values["estimator"]
    vehicle = cached_vehicle(values["vehicle"])
    preset = getattr(make_estimator(name, vehicle), "config", None)  # raises for an unknown estimator
    if values["wrench_frame"] not in WRENCH_FRAMES:
        raise ValueError(f"wrench_frame must be one of {sorted(WRENCH_FRAMES)}, got {values['wrench_frame']!r}")
    TIMEOUT_BOUND.check("control_timeout", values["control_timeout"])
    # One params file often serves every estimator node: every option is validated whichever estimator this node
    # runs (the core configs give the reasons), but only the chosen estimator's are passed to it.
    agno = {key: values[key] for key in AGNO_SCALARS + AGNO_FLAGS}
    agno["damping"] = agno["damping"] or None  # 0 = off
    agno.update({key: _array_option(key, values[key]) for key in AGNO_ARRAYS})
    ekf = {key: _array_option(key, values[key]) for key in EKF_ARRAYS}
    ekf = {key: v[0] if len(v) == 1 else v for key, v in ekf.items() if v is not None}
    AgnoConfig(**{key: v for key, v in agno.items() if key != "damping" or agno["bandwidth"] is not None})
    EkfConfig(**ekf)
    options: dict[str, Any] = {}
    if isinstance(preset, AgnoConfig):
        options = {key: v for key, v in agno.items() if v is not None or key == "damping"}
    elif isinstance(preset, EkfConfig):
        options = ekf
    frames = (values["odom_frame_id"], values["odom_child_frame_id"], values["control_frame_id"])
    settings = EstimatorSettings(name, values["wrench_frame"], values["dt"], values["control_timeout"],
                                 tuple(options.items()),
                                 SampleTiming(values["dt"], values["max_gap"], values["min_period_fraction"],
                                              values["max_control_age"]),
                                 InputLimits(margin=values["control_limit_margin"], vehicle=vehicle), frames,
                                 TIMING_BOUNDS["max_stamp_jump"].check("max_stamp_jump", values["max_stamp_jump"]),
                                 odometry_convention(values), _supervision(values),
                                 OFFSET_BOUND.check_all("wrench_offset", values["wrench_offset"], 6), vehicle,
                                 values["control_source"], (values["thrust_model_factor"], values["motor_lag"]))
    if settings.control_source not in CONTROL_SOURCES:
        raise ValueError(f"control_source must be one of {list(CONTROL_SOURCES)}, got {settings.control_source!r}")
    if settings.control_source != "wrench":
        RotorInput(vehicle, settings.control_source, *settings.rotor_input)  # validates vehicle and factor
    settings.make()  # the core validates every option
    return settings


def _supervision(values: dict[str, Any]) -> tuple[CalibrationConfig, ContactConfig, bool]:
    calibration = CalibrationConfig(window=values["calibration_window"], max_speed=values["calibration_max_speed"],
                                    max_rate=values["calibration_max_rate"])
    contact = ContactConfig(threshold=tuple(values["contact_threshold"]), min_duration=values["contact_min_duration"],
                            release_duration=values["contact_release_duration"],
                            release_fraction=values["contact_release_fraction"])
    if not isinstance(values["auto_calibrate"], bool):
        raise ValueError(f"auto_calibrate must be a bool, got {values['auto_calibrate']!r}")
    return calibration, contact, values["auto_calibrate"]


def _override(overrides: list[Parameter] | None, name: str, default: Any) -> Any:
    for param in overrides or ():
        if param.name == name:
            return param.value
    return default


class EstimatorNode(GuardedNode):
    """Wrench estimator node; see the module docstring.

    node_name defaults to "<estimator>_estimator" (the estimator from parameter_overrides, else
    default_estimator). Other keyword arguments go to rclpy's Node (context=, parameter_overrides=, ...).
    Raises ValueError with the reason if the start-up parameters are invalid (the node is destroyed).
    """

    def __init__(self, node_name: str | None = None, *, default_estimator: str = "agno", **kwargs) -> None:
        named = _override(kwargs.get("parameter_overrides"), "estimator", default_estimator)
        if named not in available_estimators():
            named = default_estimator if default_estimator in available_estimators() else "agno"
        super().__init__(node_name or f"{named}_estimator", **kwargs)
        try:
            self._setup(default_estimator)
        except BaseException:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ setup

    def _setup(self, default_estimator: str) -> None:
        self._settings: EstimatorSettings | None = None
        self._screen: ScreenedEstimator | None = None  # the estimator behind the core's screening rules
        self._pairing: StampPairing | None = None
        self._pending_timer = None  # runs while odometry waits for its control
        self._stream: StreamClock | None = None  # the odometry stream's time rule (newest accepted stamp)
        self.counts = dict.fromkeys((
            "odometry_received", "controls_received", "samples", "resent", "exact_pairs", "stale_pairs",
            "rejected_inputs", "duplicates_ignored", "resets", "stale_controls_dropped", "rebuilds",
            *REJECTION_COUNTS, "withheld_no_control", "withheld_stale_control", "withheld_rejected_control",
            "withheld_singular_attitude", "too_close", "gap_reinits", "zero_stamps", "covariance_garbage",
            "relocations", "callback_errors"), 0)
        self._await_control_loop = False
        self._last_out_ns: int | None = None  # stamp of the estimate in self._out
        self._update_seconds = 0.0
        self._input_age = math.nan
        self._input_age_max = math.nan
        self._rate = StampRate()  # of the accepted odometry stamps, per diagnostics period
        self._covariance = CovarianceScreen()
        self._reported = dict(self.counts)  # counts at the last diagnostics report
        # The estimator and the vehicle decide the per-estimator defaults of the table, so read them (overrides
        # included) before declaring the table.
        estimator = self.peek_parameter("estimator", default_estimator)
        vehicle = self.peek_parameter("vehicle", "paper_carrier")
        self._table = ParameterTable(self, parameter_specs(estimator, vehicle),
                                     build_settings, self._apply)
        name = self._settings.estimator
        depth = self.get_parameter("queue_depth").value
        qos = with_depth(STATE_QOS, depth)
        self._publisher = self.create_publisher(WrenchStamped, f"wrench/{name}", qos)
        self._out = WrenchStamped()  # reused: publish() serializes it at once
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        self._contact_pub = self.create_publisher(Bool, "contact", qos)
        self._contact = Bool()
        self.create_service(Trigger, "~/calibrate", self._on_calibrate)
        mode = self.get_parameter("qos").value
        self.create_state_subscription(Odometry, "odom", self._on_odometry, depth, mode)
        if self._settings.control_source == "wrench":
            self.create_state_subscription(WrenchStamped, "control", self._on_control, depth, mode)
        else:
            self.create_state_subscription(JointState, "rotor_input", self._on_rotor_input, depth, mode)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pending_timer = self.create_release_timer(self._settings.control_timeout, self._on_pending_timer)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics, clock=steady)

    def _apply(self, settings: EstimatorSettings) -> None:
        """Take a validated config into use: rebuild the estimator if its options changed (state restarts)."""
        old, self._settings = self._settings, settings
        if not settings.same_estimator(old):
            self._screen = ScreenedEstimator(settings.make(), hover_input(settings.vehicle.to_params()), self.note,
                                             self._reject)
            if old is not None:
                self.counts["rebuilds"] += 1
                self.get_logger().info(f"estimator {settings.estimator!r} rebuilt with {dict(settings.options)}, "
                                       f"dt {settings.dt}: its state restarts")
        if old is None or settings.supervision != old.supervision:
            self._supervisor = WrenchSupervisor(*settings.supervision[:2], settings.offset, settings.supervision[2])
        elif settings.offset != old.offset:
            self._supervisor.detector.set_offset(settings.offset)
        if settings.control_source != "wrench" and (old is None or settings.rotor_input != old.rotor_input):
            self._rotor_input = RotorInput(settings.vehicle, settings.control_source, *settings.rotor_input)
        if self._stream is None or self._stream.max_jump_ns != round(settings.max_stamp_jump * 1e9):
            newest = None if self._stream is None else self._stream.newest
            self._stream = StreamClock(settings.max_stamp_jump)
            self._stream.newest = newest
        if self._pairing is None:
            # A lagging node may take several odometry samples before their controls: let them all wait.
            depth = self.get_parameter("queue_depth").value
            self._pairing = StampPairing("previous", timeout=settings.control_timeout, max_pending=max(8, depth))
        self._pairing.timeout = settings.control_timeout
        if self._pending_timer is not None:
            self._pending_timer.set_timeout(settings.control_timeout)

    # ------------------------------------------------------------------ public read-outs

    @property
    def settings(self) -> EstimatorSettings:
        return self._settings

    @property
    def wrench_topic(self) -> str:
        return self._publisher.topic_name

    def stats(self) -> dict[str, float]:
        """Counters since start: received messages, published estimates (samples) and re-sends, exact/stale
        pairs, rejected inputs (in total and per kind), ignored duplicates, resets (time went backwards), dropped
        old-run controls, estimator rebuilds, withheld samples per reason, too_close, gap_reinits, zero_stamps,
        covariance_garbage (see the module docstring); input_age (s) of the last update (nan when it used no
        control), pending samples. Every odometry message ends in exactly one of samples, duplicates_ignored,
        odometry_* rejections, estimate_non_finite, withheld_*, too_close, or is still pending."""
        self.counts["callback_errors"] = self.callback_errors
        return {**self.counts, **self.qos_counts, "input_age": self._input_age, "pending": self._pairing.pending}

    # ------------------------------------------------------------------ callbacks

    def _on_odometry(self, msg: Odometry) -> None:
        self.counts["odometry_received"] += 1
        odom_frame, child_frame, _ = self._settings.frames
        try:
            key = checked_stamp_ns(msg.header.stamp)
            check_frame("odometry frame_id", msg.header.frame_id, odom_frame)
            check_frame("odometry child_frame_id", msg.child_frame_id, child_frame)
        except RejectedInput as err:
            self._reject("odometry", err)
            return
        last = self._stream.newest
        verdict = self._stream.classify(key)
        if verdict == "duplicate":  # re-sent (lockstep) or duplicated: not estimated twice
            self.counts["duplicates_ignored"] += 1
            if self._last_out_ns == key:  # re-send the answer, in case it was lost while connecting
                self.counts["resent"] += 1
                self._publisher.publish(self._out)
            return
        if verdict == "far":
            self._reject("odometry", RejectedInput("far_stamp", self._stream.describe("odometry", verdict, key, last)))
            return
        if verdict in StreamClock.RESTART:
            if key == 0:
                self.note("zero_stamps", f"odometry stamped 0 after t = {last / 1e9:.9f} s (an unset "
                          "header, or a source restarted at t = 0): treated as time going backwards")
            self._restart(last, key)
        self._rate.add(key / 1e9)
        try:
            t, eta, eta_dot = odometry_to_state(msg, *self._settings.convention)
        except SingularAttitudeError as err:
            self._screen.withhold_singular(key, err)
            sample = None
        except ValueError as err:
            self._reject("odometry", err)
            sample = None  # still queued, so the next sample pairs with the control it wants
        else:
            sample = self._screen.admit(key, t, eta, eta_dot, finite_checked=True)
            problem = self._covariance.problem(msg)
            if sample is not None and problem is not None:
                self.note("covariance_garbage", f"{problem} (not used by the estimator: sample estimated)")
        now = time.monotonic()
        self._pairing.add_primary(key, None if sample is None else (sample, msg.header.stamp), now)
        self._release(now)

    def _on_control(self, msg: WrenchStamped) -> None:
        self.counts["controls_received"] += 1
        try:
            key = checked_stamp_ns(msg.header.stamp)
            check_frame("control frame_id", msg.header.frame_id, self._settings.frames[2])
        except RejectedInput as err:
            self._reject("control", err)
            return
        self._take_control(key, lambda: control_to_input(msg))

    def _on_rotor_input(self, msg: JointState) -> None:
        """control_source rotor_speeds (msg.velocity, rad/s) or normalized_* (msg.effort, [0, 1]), by rotor name."""
        self.counts["controls_received"] += 1
        try:
            key = checked_stamp_ns(msg.header.stamp)
        except RejectedInput as err:
            self._reject("control", err)
            return
        values = msg.velocity if self._settings.control_source == "rotor_speeds" else msg.effort
        self._take_control(key, lambda: self._rotor_input.total(key / 1e9, msg.name, values))

    def _take_control(self, key: int, total) -> None:
        """The stamp rules of a control stamped ``key`` (ns), then ``total()`` -> u screened and paired."""
        if self._stream.far_ahead(key):
            self._reject("control", RejectedInput("far_stamp", self._stream.describe("control", "far", key, None)))
            return
        newest = self._stream.newest
        if self._await_control_loop:
            if newest is not None and key > newest:  # a leftover of the run before the reset
                self.counts["stale_controls_dropped"] += 1
                return
            self._await_control_loop = False
        try:
            u = self._settings.limits.check(total())
        except ValueError as err:
            self._reject("control", err)
            u = None  # still paired: the odometry waiting for it is withheld at once, not after a timeout
        self._pairing.add_secondary(key, (key, u))
        if self._pairing.pending:
            self._release(time.monotonic())

    def _on_pending_timer(self) -> None:
        self._release(time.monotonic())

    # ------------------------------------------------------------------ processing

    def _release(self, now: float) -> None:
        for pair in self._pairing.ready(now):
            self._process(pair)
        if self._pending_timer is not None:
            self._pending_timer.track(self._pairing.pending > 0)

    def _process(self, pair: Pair) -> None:
        self.counts["exact_pairs" if pair.exact else "stale_pairs"] += 1
        if pair.primary is None:  # refused at conversion (already counted)
            return
        sample, stamp = pair.primary
        start = time.perf_counter()
        wrench = self._screen.estimate(pair.stamp, sample, pair.secondary, self._settings.timing)
        self._update_seconds += time.perf_counter() - start
        if wrench is None:
            return
        self.counts["samples"] += 1
        age = self._input_age = self._screen.input_age
        if not age <= self._input_age_max:  # also replaces nan
            self._input_age_max = age
        t, eta, eta_dot = sample
        wrench, self._contact.data = self._supervisor.update(t, wrench, eta_dot)
        self._publisher.publish(fill_wrench_msg(self._out, stamp, wrench, eta[3:], self._settings.wrench_frame))
        self._contact_pub.publish(self._contact)
        self._last_out_ns = pair.stamp

    def _restart(self, last: int, key: int) -> None:
        """Odometry went back in time, or jumped ahead for good (screening.StreamClock): process what is queued,
        then start the estimator and pairing afresh."""
        self._release(math.inf)
        self._screen.restart()
        self._pairing.reset()
        self._supervisor.restart()
        if self._settings.control_source != "wrench":
            self._rotor_input.reset()
        self._await_control_loop = key < last
        self.note("resets", f"{self._stream.describe('odometry', 'backwards', key, last)}: estimator reset "
                  "(bag loop, restarted source or clock jump?)")

    def _reject(self, stream: str, err: ValueError) -> None:
        """Count a refused message of stream (odometry, control, estimate) by the kind of its RejectedInput."""
        self.counts["rejected_inputs"] += 1
        kind = err.kind if isinstance(err, RejectedInput) else "refused"
        self.note(f"{stream}_{kind}", f"rejected {stream}: {err}")

    def _on_calibrate(self, _request, response):
        """~/calibrate: the offset of the last still, settled window becomes wrench_offset (refused with the reason
        when moving or not settled)."""
        result = self._supervisor.calibrate()
        response.success, response.message = result.ok, result.reason
        if result.ok:
            offset = [round(v, 6) for v in result.offset]
            self.set_parameters([Parameter("wrench_offset", value=[float(v) for v in result.offset])])
            response.message = f"wrench_offset {offset}: {result.reason}"
            self.get_logger().info(f"calibrated: to keep it, add to the params file `wrench_offset: {offset}` "
                                   f"({result.reason})")
        else:
            self.get_logger().warning(f"calibration refused: {result.reason}")
        return response

    # ------------------------------------------------------------------ diagnostics

    def diagnostic_status(self) -> DiagnosticStatus:
        """The status published on /diagnostics, named "<namespace/node>: wrench estimator": the estimator's
        diagnostics() plus input_age (s, odometry stamp - control stamp used; input_age_max over the report
        period), odometry_rate (Hz) and max_stamp_step (s) measured from the stamps over the report period, and
        the counters of stats(). WARN when a bad-input counter (BAD_INPUT_COUNTS) grew since the last report or
        the measured rate is off nominal (the message says which), else OK."""
        self.counts["callback_errors"] = self.callback_errors
        counts, before = self.counts, self._reported
        rate, largest = self._rate.measured()
        problems = []
        for key in BAD_INPUT_COUNTS:
            if counts[key] != before.get(key, 0):
                text = f"{counts[key] - before.get(key, 0)} {key.replace('_', ' ')}"
                if key == "rejected_inputs":
                    kinds = [f"{k} {counts[k] - before.get(k, 0)}" for k in REJECTION_COUNTS
                             if counts[k] != before.get(k, 0)]
                    text += f" ({', '.join(kinds)})"
                problems.append(text)
        if not self._settings.timing.rate_plausible(rate):
            problems.append(f"odometry rate {rate:.3g} Hz, nominal {1 / self._settings.dt:.3g} Hz")
        level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        if problems:
            message = f"since the last report: {', '.join(problems)}"
        else:
            message = "ok" if counts["samples"] else "no odometry processed yet"
        values = {"estimator": self._settings.estimator, "wrench_frame": self._settings.wrench_frame}
        values.update(self._screen.estimator.diagnostics())
        values["us_per_step"] = 1e6 * self._update_seconds / counts["samples"] if counts["samples"] else math.nan
        detector = self._supervisor.detector
        values.update(contact=detector.contact, contact_channels=",".join(detector.active_channels) or "none",
                      wrench_offset=[round(v, 6) for v in self._supervisor.offset.tolist()],
                      calibration=self._supervisor.status())
        values.update(input_age=self._input_age, input_age_max=self._input_age_max, odometry_rate=rate,
                      max_stamp_step=largest, **counts, **self.qos_counts, pending=self._pairing.pending,
                      **self.callback_latency())
        fqn = self.get_fully_qualified_name()
        return DiagnosticStatus(level=level, name=f"{fqn.lstrip('/')}: wrench estimator", message=message,
                                hardware_id=fqn,
                                values=[KeyValue(key=k, value=_format(v)) for k, v in values.items()])

    def publish_diagnostics(self) -> None:
        status = self.diagnostic_status()
        self._reported = dict(self.counts)
        self._input_age_max = math.nan
        self._rate.new_period()
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(msg)


def _format(value: Any) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


# ---------------------------------------------------------------------- entry points

def _estimator_from_arguments(default: str) -> str:
    """The estimator parameter as the command line / parameter files set it ('/**' sections and -p; the
    node name depends on it, so it is read by a short-lived hidden node before the real one exists)."""
    probe = Node("_agno_estimator_probe", start_parameter_services=False, enable_rosout=False)
    try:
        value = probe.declare_parameter("estimator", default).value
        return value if isinstance(value, str) else default
    except Exception:
        return default
    finally:
        probe.destroy_node()


def main(args: list[str] | None = None, default_estimator: str = "agno") -> int:
    """`estimator`: the node with the estimator chosen by parameter (default agno)."""
    return run(lambda: EstimatorNode(default_estimator=_estimator_from_arguments(default_estimator)), args,
               "estimator")


def main_agno(args: list[str] | None = None) -> int:
    """`agno_estimator`: the node with estimator defaulted to agno."""
    return main(args, "agno")


def main_ekf(args: list[str] | None = None) -> int:
    """`ekf_estimator`: the node with estimator defaulted to ekf."""
    return main(args, "ekf")


if __name__ == "__main__":
    sys.exit(main())
