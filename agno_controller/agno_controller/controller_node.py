"""``controller`` node: flight control + allocation (core FlightController, ControlAllocator).

Topics (relative; state topics reliable, keep-last 10, volatile: see ``agno_estimator.runtime.STATE_QOS``):

* sub ``odom`` nav_msgs/Odometry (pose in world, twist in base_link; ``conversions.odometry_to_state``,
  i.e. agno_estimator's; non-finite or non-unit-quaternion odometry is dropped and counted).
* sub ``reference`` trajectory_msgs/MultiDOFJointTrajectory (``conversions.reference_from_trajectory``).
* pub ``uav1/command``, ``uav2/command`` geometry_msgs/WrenchStamped, frames "uav1/base_link",
  "uav2/base_link" (axes of base_link): force.z = T_qj (N), torque = tau_j (N m); header.stamp = the
  odometry stamp.
* pub ``control`` geometry_msgs/WrenchStamped, frame "base_link": the total [T, tau] actually applied,
  ``allocator.total(RotorLimits(params).produced(u_q))`` (after allocation and rotor saturation); same stamp.
* pub ``/diagnostics`` diagnostic_msgs/DiagnosticArray at ~1 Hz (wall clock).

Pairing: odometry stamped t_k runs with the reference stamped t_k (core StampPairing, mode "same"). An
odometry waits at most ``reference_timeout`` s of wall time for its reference, then runs with the latest
reference stamped at or before t_k (counted stale); before any has arrived it runs with Reference.hold(first
eta). Per pair: ``u_q = allocator.allocate_within(controller.update(t_k, eta, eta_dot, ref))``.

Bad input and time (the estimator's rules, from the core: screening.StreamClock, StateBounds, MotionGate;
each case counted on /diagnostics and logged at most once per second):

* malformed stamps (negative, nanosec >= 1e9) are refused (``bad_odometry`` / ``bad_references``), as is
  odometry or a reference that is non-finite, out of the plausible bounds (position, speed, rates,
  accelerations) or an odometry jump no vehicle can make (a one-sample glitch would wind up the adaptive
  disturbance);
* an odometry stamp equal to the last is a duplicate: if it was answered (the lockstep simulator re-sends
  odom_k until it has both commands for t_k) the very messages sent for it are re-published, so commands
  lost before the simulator's subscriptions matched cannot deadlock the run; time going backwards (a restarted
  source, a bag loop), or a forward jump confirmed by consistent samples, restarts the controller and the
  pairing (``restarts``); a stamp more than ``max_stamp_jump`` ahead is refused (``far_stamps``), as is a
  reference stamped that far ahead of the odometry;
* state guard: a command or controller state that is not finite (an input the screening let through, an
  overflow) resets the controller (``state_resets``) and the sample is run again from the fresh state; a command
  that is still not finite is not published (``withheld_commands``).

Parameters: ``SPECS`` (one table). A live change rebuilds the controller and allocator; the controller's
running state (adapted disturbance, tilt command filter, last time) is carried over, not restarted.
The vehicle model is ``VehicleParams()`` (Table I), the simulator's default.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from agno_estimator.parameters import (
    MAX_STAMP_JUMP,
    ODOM_CONVENTION,
    ODOM_TWIST_FRAME,
    QOS,
    QUEUE_DEPTH,
    ParameterSpec,
    ParameterTable,
    odometry_convention,
)
from agno_estimator.runtime import STATE_QOS, GuardedNode, run, with_depth
from agno_msgs_free_pkg.allocation import WEIGHT_BOUND, ControlAllocator, RotorLimits
from agno_msgs_free_pkg.control import (
    ATTITUDE_BOUNDS,
    POSITION_BOUNDS,
    AttitudeGains,
    FlightController,
    PositionGains,
    Reference,
)
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.pairing import TIMEOUT_BOUND, StampPairing
from agno_msgs_free_pkg.screening import TIMING_BOUNDS, MotionGate, StateBounds, StreamClock
from agno_msgs_free_pkg.vehicles import RotorAllocator, cached_vehicle, scaled_controller_gains
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory

from .conversions import (
    checked_stamp_ns,
    command_messages,
    control_message,
    diagnostic_status,
    odometry_to_state,
    reference_from_trajectory,
)
from .node_support import DIAGNOSTICS_PERIOD, steady_clock

NODE_NAME = "controller"
_W = ControlAllocator().weights
CARRIER = "paper_carrier"
_XYZ, _RPY = "(x, y, z)", "(phi, theta, psi)"

POSITION_NAMES = ("c1", "c2", "gamma", "sigma", "d_max", "max_tilt")
ATTITUDE_NAMES = ("alpha", "beta", "g1", "g2", "k1", "k2", "rho", "filter_bandwidth", "max_angular_acceleration")
VECTOR_NAMES = {"c1", "c2", "alpha", "beta", "k1", "k2", "max_angular_acceleration"}

def controller_specs(vehicle: str = CARRIER) -> tuple[ParameterSpec, ...]:
    """The node's one parameter table; d_max and max_angular_acceleration default to the vehicle's scaled gains
    (vehicles.scaled_controller_gains: the carrier's own on the carrier)."""
    p, a = (PositionGains(), AttitudeGains()) if vehicle == CARRIER else scaled_controller_gains(
        cached_vehicle(vehicle))
    return (
        ParameterSpec("vehicle", vehicle, "the controlled vehicle: paper_carrier (commands per UAV on uav1/command, "
                      "uav2/command) or any preset or YAML file with rotors (per-rotor thrusts on rotor_command, "
                      "sensor_msgs/JointState effort in N by rotor name; weights unused)", read_only=True),
        ParameterSpec("c1", list(p.c1), f"position gain c1 {_XYZ} (1/s)", range=POSITION_BOUNDS["c1"]),
        ParameterSpec("c2", list(p.c2), f"position gain c2 {_XYZ} (1/s)", range=POSITION_BOUNDS["c2"]),
        ParameterSpec("gamma", p.gamma, "disturbance adaptation rate gamma", range=POSITION_BOUNDS["gamma"]),
        ParameterSpec("sigma", p.sigma, "adaptation leakage sigma (1/s)", range=POSITION_BOUNDS["sigma"]),
        ParameterSpec("d_max", p.d_max, "bound on each adapted disturbance component (N)",
                      range=POSITION_BOUNDS["d_max"]),
        ParameterSpec("max_tilt", p.max_tilt, "tilt limit of the commanded force (rad)",
                      range=POSITION_BOUNDS["max_tilt"]),
        ParameterSpec("alpha", list(a.alpha), f"NFTSMC alpha {_RPY}", range=ATTITUDE_BOUNDS["alpha"]),
        ParameterSpec("beta", list(a.beta), f"NFTSMC beta {_RPY}", range=ATTITUDE_BOUNDS["beta"]),
        ParameterSpec("g1", a.g1, "NFTSMC exponent g1; > g2", range=ATTITUDE_BOUNDS["g1"]),
        ParameterSpec("g2", a.g2, "NFTSMC exponent g2; in (1, 2)", range=ATTITUDE_BOUNDS["g2"]),
        ParameterSpec("k1", list(a.k1), f"NFTSMC reaching gain k1 {_RPY}", range=ATTITUDE_BOUNDS["k1"]),
        ParameterSpec("k2", list(a.k2), f"NFTSMC reaching gain k2 {_RPY}", range=ATTITUDE_BOUNDS["k2"]),
        ParameterSpec("rho", a.rho, "NFTSMC reaching exponent rho; in (0, 1)", range=ATTITUDE_BOUNDS["rho"]),
        ParameterSpec("filter_bandwidth", a.filter_bandwidth, "tilt command filter natural frequency (rad/s)",
                      range=ATTITUDE_BOUNDS["filter_bandwidth"]),
        ParameterSpec("max_angular_acceleration", list(a.max_angular_acceleration),
                      f"bound on the commanded Euler accelerations {_RPY} (rad/s^2)",
                      range=ATTITUDE_BOUNDS["max_angular_acceleration"]),
        ParameterSpec("weights", [float(w) for w in _W],
                      "allocation weights d_ji (eq. 10), ordered like u_q [T_q1, tau_1 (3), T_q2, tau_2 (3)]",
                      range=WEIGHT_BOUND),
        ParameterSpec("reference_timeout", 0.05,
                      "wall time (s) an odometry waits for the reference of its stamp before using the latest",
                      range=TIMEOUT_BOUND),
        MAX_STAMP_JUMP,
        ODOM_CONVENTION,
        ODOM_TWIST_FRAME,
        QOS,
        QUEUE_DEPTH,
    )


SPECS = controller_specs()


@dataclass(frozen=True, eq=False)
class ControllerSettings:
    position: PositionGains
    attitude: AttitudeGains
    allocator: ControlAllocator | RotorAllocator
    reference_timeout: float
    max_stamp_jump: float
    convention: tuple[str, str]  # odom_convention, odom_twist_frame


def _value(name: str, values: dict):
    v = values[name]
    return tuple(float(x) for x in v) if name in VECTOR_NAMES else float(v)


def build_settings(values: dict) -> ControllerSettings:
    """Parameter values -> settings; raises ValueError with the core's reason."""
    position = PositionGains(**{n: _value(n, values) for n in POSITION_NAMES})
    attitude = AttitudeGains(**{n: _value(n, values) for n in ATTITUDE_NAMES})
    weights = tuple(float(w) for w in values["weights"])
    ControlAllocator(VehicleParams(), weights)  # validates the weights whatever the vehicle
    allocator = (ControlAllocator(VehicleParams(), weights) if values["vehicle"] == CARRIER
                 else RotorAllocator(cached_vehicle(values["vehicle"])))
    timeout = TIMEOUT_BOUND.check("reference_timeout", values["reference_timeout"])
    jump = TIMING_BOUNDS["max_stamp_jump"].check("max_stamp_jump", values["max_stamp_jump"])
    return ControllerSettings(position, attitude, allocator, timeout, jump, odometry_convention(values))


class ControllerNode(GuardedNode):
    """See the module docstring. ``kwargs`` go to rclpy's Node (context=, parameter_overrides=, ...)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.controller: FlightController | None = None
        self.settings: ControllerSettings | None = None
        self.pairing: StampPairing | None = None
        self._release_timer = None
        self._first_eta: np.ndarray | None = None
        self._stream: StreamClock | None = None  # time rule of the odometry stream
        self._motion = MotionGate()
        self._reference_bounds = StateBounds()
        self.counts = dict.fromkeys(("odometry", "references", "duplicates", "reanswered", "restarts", "far_stamps",
                                     "bad_odometry", "bad_references", "updates", "state_resets",
                                     "withheld_commands", "callback_errors"), 0)
        self._answered: tuple[int, tuple] | None = None  # (stamp ns, messages) of the last published answer
        self.last = {"desired": np.full(4, math.nan), "commanded": np.full(4, math.nan),
                     "scale": np.full(4, math.nan), "reference_exact": None}
        vehicle = self._peek_vehicle()
        self.table = ParameterTable(self, controller_specs(vehicle), build_settings, self._apply)
        qos = with_depth(STATE_QOS, self.get_parameter("queue_depth").value)
        if self.vehicle is None:
            self._pubs = (self.create_publisher(WrenchStamped, "uav1/command", qos),
                          self.create_publisher(WrenchStamped, "uav2/command", qos))
        else:
            self._pubs = (self.create_publisher(JointState, "rotor_command", qos),)
            self._rotor_names = [r.name for r in self.vehicle.rotors]
        self._control_pub = self.create_publisher(WrenchStamped, "control", qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        depth, mode = self.get_parameter("queue_depth").value, self.get_parameter("qos").value
        self.create_state_subscription(Odometry, "odom", self._on_odom, depth, mode)
        self.create_state_subscription(MultiDOFJointTrajectory, "reference", self._on_reference, depth, mode)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady_clock())
        self.get_logger().info("ready")

    # ----------------------------------------------------------------------------------- parameters

    def _peek_vehicle(self) -> str:
        """The vehicle parameter's start-up value, which decides the table's defaults; sets the vehicle model."""
        value = self.peek_parameter("vehicle", CARRIER)
        self.vehicle = None if value == CARRIER else cached_vehicle(value)
        self.params = VehicleParams() if self.vehicle is None else self.vehicle.to_params()
        self.limits = RotorLimits(self.params) if self.vehicle is None else None
        return value

    def _apply(self, settings: ControllerSettings) -> None:
        self.settings = settings
        if self.controller is None:
            self.controller = FlightController(self.params, settings.position, settings.attitude)
        elif (settings.position, settings.attitude) != (self.controller.position_gains, self.controller.attitude_gains):
            self.controller = self.controller.with_gains(settings.position, settings.attitude)
        if self.pairing is None:
            self.pairing = StampPairing("same", timeout=settings.reference_timeout)
        self.pairing.timeout = settings.reference_timeout
        if self._stream is None or self._stream.max_jump_ns != round(settings.max_stamp_jump * 1e9):
            newest = None if self._stream is None else self._stream.newest
            self._stream = StreamClock(settings.max_stamp_jump)
            self._stream.newest = newest
        if self._release_timer is None:
            self._release_timer = self.create_release_timer(settings.reference_timeout, self._release)
        self._release_timer.set_timeout(settings.reference_timeout)

    # ----------------------------------------------------------------------------------- inputs

    def _on_odom(self, msg: Odometry) -> None:
        self.counts["odometry"] += 1
        try:
            key = checked_stamp_ns(msg.header.stamp)
        except ValueError as err:
            self.note("bad_odometry", f"odometry ignored: {err}")
            return
        last = self._stream.newest
        verdict = self._stream.classify(key)
        if verdict == "duplicate":
            self.counts["duplicates"] += 1
            if self._answered is not None and self._answered[0] == key:
                self.counts["reanswered"] += 1
                for pub, answer in zip((*self._pubs, self._control_pub), self._answered[1]):
                    pub.publish(answer)
            return
        if verdict == "far":
            self.note("far_stamps", self._stream.describe("odometry", verdict, key, last))
            return
        if verdict in StreamClock.RESTART:
            self._restart(self._stream.describe("odometry", verdict, key, last))
        try:
            t, eta, eta_dot = odometry_to_state(msg, *self.settings.convention)
            if self._motion.check(t, eta, eta_dot) == "jumped":
                self._restart(f"odometry at {t:.6f} s moved further than a vehicle can, confirmed by consistent "
                              "samples (a re-origin?)")
        except ValueError as err:
            self.note("bad_odometry", f"odometry ignored: {err}")
            return
        if self._first_eta is None:
            self._first_eta = eta
        self.pairing.add_primary(key, (t, msg.header.stamp, eta, eta_dot), now=time.monotonic())
        self._release()

    def _on_reference(self, msg: MultiDOFJointTrajectory) -> None:
        self.counts["references"] += 1
        try:
            key = checked_stamp_ns(msg.header.stamp)
            if self._stream.far_ahead(key):
                raise ValueError(f"stamped {key / 1e9:.6f} s, more than max_stamp_jump "
                                 f"{self.settings.max_stamp_jump:g} s after the newest odometry")
            ref = reference_from_trajectory(msg)
            self._reference_bounds.check("reference", ref.eta, ref.eta_dot, ref.eta_ddot)
        except ValueError as err:
            self.note("bad_references", f"reference ignored: {err}")
            return
        self.pairing.add_secondary(key, ref)
        self._release()

    def _restart(self, why: str) -> None:
        """Time went back or the source jumped for good: run what is queued, then start afresh."""
        self._release(flush=True)
        self.controller.reset()
        self.pairing.reset()
        self._motion.reset()
        self._answered = None
        self.note("restarts", f"{why}: controller and pairing restarted")

    def _release(self, flush: bool = False) -> None:
        for pair in self.pairing.ready(math.inf if flush else time.monotonic()):
            if not pair.exact:
                self.get_logger().warning(f"no reference stamped {pair.stamp / 1e9:.6f} s within "
                                          f"{self.settings.reference_timeout} s: using the latest before it",
                                          throttle_duration_sec=1.0)
            self._control(pair.stamp, *pair.primary, pair.secondary, pair.exact)
        if self._release_timer is not None:
            self._release_timer.track(self.pairing.pending > 0)

    def _control(self, key: int, t: float, stamp, eta, eta_dot, ref: Reference | None, exact: bool) -> None:
        if ref is None:
            ref = Reference.hold(self._first_eta)
        allocator = self.settings.allocator
        desired = self._desired(t, eta, eta_dot, ref)
        if desired is None:
            return
        u_q = allocator.allocate_within(desired)
        commanded = allocator.total(self.limits.produced(u_q)) if self.vehicle is None else allocator.produced(u_q)
        if not math.isfinite(sum(u_q.tolist()) + sum(commanded.tolist())):
            self.note("withheld_commands", f"non-finite allocation of {desired.tolist()} at t={t:.6f} s: "
                      "not published")
            return
        commands = command_messages(u_q, stamp) if self.vehicle is None else (
            JointState(header=Header(stamp=stamp), name=self._rotor_names, effort=u_q.tolist()),)
        answer = (*commands, control_message(commanded, stamp))
        for pub, msg in zip((*self._pubs, self._control_pub), answer):
            pub.publish(msg)
        self._answered = (key, answer)
        self.counts["updates"] += 1
        allocated = allocator.total(u_q)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(np.abs(desired) > 1e-12, allocated / desired, 1.0)
        self.last.update(desired=desired, commanded=commanded, scale=scale, reference_exact=exact)

    def _desired(self, t: float, eta, eta_dot, ref: Reference) -> np.ndarray | None:
        """The controller's demand, from a healthy state: a non-finite demand or state (or an arithmetic error)
        resets the controller and the sample runs again from the fresh state; None if that fails too."""
        for attempt in range(2):
            try:
                desired = self.controller.update(t, eta, eta_dot, ref)
                if math.isfinite(sum(desired.tolist())) and self.controller.healthy():
                    return desired
                problem = f"non-finite demand {desired.tolist()} or state"
            except ArithmeticError as err:
                problem = f"{type(err).__name__}: {err}"
            if attempt == 0:
                self.note("state_resets", f"controller at t={t:.6f} s: {problem}: controller reset")
                self.controller.reset()
        self.note("withheld_commands", f"controller at t={t:.6f} s: {problem} from a fresh state: not published")
        return None

    # ----------------------------------------------------------------------------------- diagnostics

    def _publish_diagnostics(self) -> None:
        p = self.pairing
        self.counts["callback_errors"] = self.callback_errors
        self.counts.update(self.qos_counts)
        scale = self.last["scale"]
        saturated = bool(np.nanmin(scale) < 1.0 - 1e-9) if np.any(np.isfinite(scale)) else False
        if self.counts["updates"] == 0:
            level, message = DiagnosticStatus.WARN, "waiting for odometry"
        elif self.last["reference_exact"] is False:
            level, message = DiagnosticStatus.WARN, "last reference was stale (no reference of the same stamp)"
        elif saturated:
            level, message = DiagnosticStatus.WARN, "allocation scaled the demand to keep rotors in range"
        else:
            level, message = DiagnosticStatus.OK, "tracking"
        values = {"exact_pairs": p.exact, "stale_pairs": p.stale, "pending_odometry": p.pending, **self.counts,
                  "last_thrust_desired_N": float(self.last["desired"][0]),
                  "last_thrust_commanded_N": float(self.last["commanded"][0]),
                  "last_torque_commanded_Nm": np.round(self.last["commanded"][1:], 6).tolist(),
                  "allocation_scale_thrust_roll_pitch_yaw": np.round(scale, 6).tolist(),
                  "adapted_disturbance_N": np.round(self.controller.disturbance, 6).tolist(), **self.callback_latency()}
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [diagnostic_status(f"{self.get_name()}: controller", level, message, values)]
        self._diag_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run(ControllerNode, args, "controller")


if __name__ == "__main__":
    raise SystemExit(main())
