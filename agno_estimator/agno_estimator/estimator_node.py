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
                     input_age, pair/reject counts.

Stamp contract (the offline loop of agno_msgs_free_pkg.simulation.run_closed_loop)
    Odometry at t_k is processed with the control stamped t_{k-1} (StampPairing mode "previous"): the input
    applied over (t_{k-1}, t_k]. Messages may arrive in any order (each topic in stamp order, one source
    each); an odometry sample waits up to ``control_timeout`` s (wall) for its control, then is processed
    with the latest control received (stamped at or before the newest odometry) and counted stale. Before
    any control has arrived the hover input u = [m g, 0, 0, 0] is used (the offline loop's initial u).
    Odometry stamped like the newest one accepted (the simulator re-sends in lockstep) is not estimated again;
    its estimate, if already published, is re-sent (it may have been lost while the graph connected). Odometry
    whose stamp goes backwards (a bag loop, a restarted simulator) resets the estimator and the pairing and
    is logged; until the control stream has gone back too, controls stamped after the newest odometry are
    dropped as leftovers of the old run.

Bad input
    Non-finite or malformed samples (the core raises ValueError) are counted as rejected, logged
    (throttled) and produce no output; a non-finite estimate is never published (the estimator is reset).

QoS
    odom, control and wrench/<estimator>: reliable, keep-last 10, volatile. Reliable because every sample
    matters in lockstep (a lost control turns a pair stale and the run stops reproducing the offline loop;
    a lost odometry skips an update); keep-last 10 absorbs ~0.1 s of bursts/reordering at 100 Hz with bounded
    memory; volatile so a late joiner is never replayed old stamps (they would look like time going
    backwards). Note that a reliable subscription does not match a best-effort publisher.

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

from agno_msgs_free_pkg.estimators import AgnoConfig, EkfConfig, available_estimators, make_estimator
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.pairing import Pair, StampPairing
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .conversions import WRENCH_FRAMES, control_to_input, fill_wrench_msg, odometry_to_state, stamp_to_ns
from .parameters import ParameterSpec, ParameterTable
from .runtime import run

STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
                       durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_PERIOD = 1.0  # s, wall
LOG_THROTTLE = 1.0  # s between repeated warnings of one kind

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


def _preset_config(estimator: str) -> Any:
    """The resolved config of a registered estimator with no options (its preset), or None."""
    try:
        return getattr(make_estimator(estimator), "config", None)
    except ValueError:
        return None


def parameter_specs(estimator: str = "agno") -> list[ParameterSpec]:
    """The node's one parameter table. Scalar and boolean AGNO defaults are the chosen estimator's preset
    (agno_literal: kappa_rate_compensation false); array options default to [] = the preset's value."""
    preset = _preset_config(estimator)
    agno = preset if isinstance(preset, AgnoConfig) else AgnoConfig()
    array = "double array of 6 (rad/s); [] = not set (the preset's value)"
    variances = "double array of 1 (all channels) or 6; [] = EkfConfig default"
    return [
        ParameterSpec("estimator", estimator, f"registered estimator: {', '.join(available_estimators())}",
                      read_only=True),
        ParameterSpec("wrench_frame", "world", "frame of the published wrench: 'world' (frame_id world; "
                      "torque R M_body) or 'body' (frame_id base_link; force R^T f)"),
        ParameterSpec("dt", 0.01, "nominal sample period (s); each update uses the measured stamp difference"),
        ParameterSpec("control_timeout", 0.05, "wall time (s) an odometry sample waits for its control "
                      "(stamped at the previous odometry) before the latest control is used (counted stale)"),
        ParameterSpec("queue_depth", 10, "keep-last depth of the odom/control subscriptions and the estimate "
                      "publisher; raise it for lockstep runs where this estimator may lag the loop (a full "
                      "queue drops the oldest sample)", range=(1, 100000), read_only=True),
        ParameterSpec("k0", agno.k0, "AGNO minimum gain k0 (eq. 39), > 0"),
        ParameterSpec("k1", agno.k1, "AGNO speed gain k1 (eq. 39), >= 0"),
        ParameterSpec("k2", agno.k2, "AGNO inertia gain k2 (eq. 39), >= 0"),
        ParameterSpec("damping", agno.damping or 0.0, "AGNO integral action damping ratio (needs a bandwidth); "
                      "0 = off (first-order observer)"),
        ParameterSpec("kappa_rate_compensation", agno.kappa_rate_compensation,
                      "AGNO: compensate the gain rate (erratum 8); false = the printed eq. 26"),
        ParameterSpec("semi_implicit", agno.semi_implicit, "AGNO: semi-implicit update (erratum 10)"),
        _ArraySpec("bandwidth", [], f"AGNO per-channel bandwidth B = diag(w), {array}"),
        _ArraySpec("output_filter", [], f"AGNO output low-pass per channel (0 = off), {array}"),
        _ArraySpec("q_eta", [], f"EKF eta spectral density (m^2/s, rad^2/s), {variances}"),
        _ArraySpec("q_eta_dot", [], f"EKF eta_dot spectral density (m^2/s^3, rad^2/s^3), {variances}"),
        _ArraySpec("q_wrench", [], f"EKF wrench random walk (N^2/s, (N m)^2/s), {variances}"),
        _ArraySpec("r_eta", [], f"EKF eta measurement variance (m^2, rad^2), {variances}"),
        _ArraySpec("r_eta_dot", [], f"EKF eta_dot measurement variance ((m/s)^2, (rad/s)^2), {variances}"),
        _ArraySpec("p0_wrench", [], f"EKF initial wrench variance (N^2, (N m)^2), {variances}"),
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

    def make(self, vehicle: VehicleParams):
        return make_estimator(self.estimator, vehicle, self.dt, **dict(self.options))

    def same_estimator(self, other: EstimatorSettings | None) -> bool:
        return other is not None and (self.estimator, self.dt, self.options) == (other.estimator, other.dt,
                                                                                 other.options)


def build_settings(values: dict[str, Any], vehicle: VehicleParams = VehicleParams()) -> EstimatorSettings:
    """Validate parameter values (the core's configs give the reasons); raises ValueError/TypeError."""
    name = values["estimator"]
    preset = getattr(make_estimator(name, vehicle), "config", None)  # raises for an unknown estimator
    if values["wrench_frame"] not in WRENCH_FRAMES:
        raise ValueError(f"wrench_frame must be one of {sorted(WRENCH_FRAMES)}, got {values['wrench_frame']!r}")
    StampPairing("previous", timeout=values["control_timeout"])  # validates control_timeout
    options: dict[str, Any] = {}
    if isinstance(preset, AgnoConfig):
        options.update({key: values[key] for key in AGNO_SCALARS + AGNO_FLAGS})
        options["damping"] = options["damping"] or None  # 0 = off
        arrays = AGNO_ARRAYS
    elif isinstance(preset, EkfConfig):
        arrays = EKF_ARRAYS
    else:
        arrays = ()
    for key in arrays:
        value = _array_option(key, values[key])
        if value is not None:
            options[key] = value[0] if len(value) == 1 and key in EKF_ARRAYS else value
    settings = EstimatorSettings(name, values["wrench_frame"], values["dt"], values["control_timeout"],
                                 tuple(options.items()))
    settings.make(vehicle)  # the core validates dt and every option
    return settings


def _override(overrides: list[Parameter] | None, name: str, default: Any) -> Any:
    for param in overrides or ():
        if param.name == name:
            return param.value
    return default


class EstimatorNode(Node):
    """Wrench estimator node; see the module docstring.

    node_name defaults to "<estimator>_estimator" (the estimator from parameter_overrides, else
    default_estimator). Other keyword arguments go to rclpy's Node (context=, parameter_overrides=, ...).
    Raises ValueError with the reason if the start-up parameters are invalid (the node is destroyed).
    """

    def __init__(self, node_name: str | None = None, *, default_estimator: str = "agno",
                 vehicle: VehicleParams = VehicleParams(), **kwargs) -> None:
        named = _override(kwargs.get("parameter_overrides"), "estimator", default_estimator)
        if named not in available_estimators():
            named = default_estimator if default_estimator in available_estimators() else "agno"
        super().__init__(node_name or f"{named}_estimator", **kwargs)
        try:
            self._setup(default_estimator, vehicle)
        except BaseException:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ setup

    def _setup(self, default_estimator: str, vehicle: VehicleParams) -> None:
        self._vehicle = vehicle
        self._hover = (vehicle.mass * vehicle.g, 0.0, 0.0, 0.0)
        self._settings: EstimatorSettings | None = None
        self._estimator = None
        self._pairing: StampPairing | None = None
        self._pending_timer = None
        self._timer_running = False  # the pending timer (released samples waiting for their control)
        self._newest: int | None = None  # stamp (ns) of the newest odometry accepted
        self._counts = dict.fromkeys(("odometry_received", "controls_received", "samples", "exact_pairs",
                                      "stale_pairs", "rejected_inputs", "duplicates_ignored", "resets",
                                      "stale_controls_dropped", "rebuilds"), 0)
        self._await_control_loop = False
        self._last_out_ns: int | None = None  # stamp of the estimate in self._out
        self._update_seconds = 0.0
        self._input_age = math.nan
        self._input_age_max = math.nan
        self._reported = (0, 0)  # stale, rejected at the last diagnostics report
        # The estimator decides the per-estimator defaults of the table, so read it (overrides included)
        # before declaring the table.
        try:
            estimator = self.declare_parameter("estimator", default_estimator).value
        except Exception:  # wrong type on the command line: the table reports it
            estimator = default_estimator
        finally:
            if self.has_parameter("estimator"):
                self.undeclare_parameter("estimator")
        self._table = ParameterTable(self, parameter_specs(estimator),
                                     lambda values: build_settings(values, vehicle), self._apply)
        name = self._settings.estimator
        depth = self.get_parameter("queue_depth").value
        qos = QoSProfile(reliability=STATE_QOS.reliability, history=STATE_QOS.history, depth=depth,
                         durability=STATE_QOS.durability)
        self._publisher = self.create_publisher(WrenchStamped, f"wrench/{name}", qos)
        self._out = WrenchStamped()  # reused: publish() serializes it at once
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        self.create_subscription(Odometry, "odom", self._on_odometry, qos)
        self.create_subscription(WrenchStamped, "control", self._on_control, qos)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pending_timer = self.create_timer(self._settings.control_timeout / 2, self._on_pending_timer,
                                                clock=steady, autostart=False)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics, clock=steady)

    def _apply(self, settings: EstimatorSettings) -> None:
        """Take a validated config into use: rebuild the estimator if its options changed (state restarts)."""
        old, self._settings = self._settings, settings
        if not settings.same_estimator(old):
            self._estimator = settings.make(self._vehicle)
            if old is not None:
                self._counts["rebuilds"] += 1
                self.get_logger().info(f"estimator {settings.estimator!r} rebuilt with {dict(settings.options)}, "
                                       f"dt {settings.dt}: its state restarts")
        if self._pairing is None:
            # A lagging node may take several odometry samples before their controls: let them all wait.
            depth = self.get_parameter("queue_depth").value
            self._pairing = StampPairing("previous", timeout=settings.control_timeout, max_pending=max(8, depth))
        self._pairing.timeout = settings.control_timeout
        if self._pending_timer is not None:
            self._pending_timer.timer_period_ns = int(settings.control_timeout / 2 * 1e9)

    # ------------------------------------------------------------------ public read-outs

    @property
    def settings(self) -> EstimatorSettings:
        return self._settings

    @property
    def wrench_topic(self) -> str:
        return self._publisher.topic_name

    def stats(self) -> dict[str, float]:
        """Counters since start: received messages, processed samples, exact/stale pairs, rejected inputs,
        ignored duplicates, resets (time went backwards), dropped old-run controls, estimator rebuilds;
        input_age (s) of the last sample (nan before a control was used), pending samples."""
        return {**self._counts, "input_age": self._input_age, "pending": self._pairing.pending}

    # ------------------------------------------------------------------ callbacks

    def _on_odometry(self, msg: Odometry) -> None:
        self._counts["odometry_received"] += 1
        key = stamp_to_ns(msg.header.stamp)
        if self._newest is not None and key <= self._newest:
            if key == self._newest:  # re-sent (lockstep) or duplicated: not estimated twice
                self._counts["duplicates_ignored"] += 1
                if self._last_out_ns == key:  # re-send the answer, in case it was lost while connecting
                    self._publisher.publish(self._out)
                return
            self._restart(self._newest, key)
        self._newest = key
        try:
            t, eta, eta_dot = odometry_to_state(msg)
            sample = (t, eta, eta_dot, msg.header.stamp)
        except ValueError as err:
            self._reject(err)
            sample = None  # still queued, so the next sample pairs with the control it wants
        now = time.monotonic()
        self._pairing.add_primary(key, sample, now)
        self._release(now)

    def _on_control(self, msg: WrenchStamped) -> None:
        self._counts["controls_received"] += 1
        key = stamp_to_ns(msg.header.stamp)
        if self._await_control_loop:
            if self._newest is not None and key > self._newest:  # a leftover of the run before the reset
                self._counts["stale_controls_dropped"] += 1
                return
            self._await_control_loop = False
        self._pairing.add_secondary(key, (key, control_to_input(msg)))
        if self._pairing.pending:
            self._release(time.monotonic())

    def _on_pending_timer(self) -> None:
        self._release(time.monotonic())

    # ------------------------------------------------------------------ processing

    def _release(self, now: float) -> None:
        for pair in self._pairing.ready(now):
            self._process(pair)
        waiting = self._pairing.pending > 0
        if waiting != self._timer_running and self._pending_timer is not None:
            if waiting:
                self._pending_timer.reset()
            else:
                self._pending_timer.cancel()
            self._timer_running = waiting

    def _process(self, pair: Pair) -> None:
        self._counts["exact_pairs" if pair.exact else "stale_pairs"] += 1
        if pair.primary is None:  # rejected at conversion (already counted)
            return
        t, eta, eta_dot, stamp = pair.primary
        if pair.secondary is None:
            u, age = self._hover, math.nan
        else:
            control_key, u = pair.secondary
            age = (pair.stamp - control_key) * 1e-9
        start = time.perf_counter()
        try:
            wrench = self._estimator.update(t, eta, eta_dot, u)
        except ValueError as err:
            self._reject(err)
            return
        self._update_seconds += time.perf_counter() - start
        if not math.isfinite(sum(wrench.tolist())):
            self._reject(f"non-finite estimate at t={t} (eta {eta.tolist()}); estimator reset")
            self._estimator.reset()
            return
        self._counts["samples"] += 1
        self._input_age = age
        if not age <= self._input_age_max:  # also replaces nan
            self._input_age_max = age
        self._publisher.publish(fill_wrench_msg(self._out, stamp, wrench, eta[3:], self._settings.wrench_frame))
        self._last_out_ns = pair.stamp

    def _restart(self, last: int, key: int) -> None:
        """Odometry went back in time: process what is queued, then start the estimator and pairing afresh."""
        self._release(math.inf)
        self._estimator.reset()
        self._pairing.reset()
        self._newest = None
        self._await_control_loop = True
        self._counts["resets"] += 1
        self.get_logger().warning(f"odometry stamp went backwards ({last * 1e-9:.9f} s -> {key * 1e-9:.9f} s): "
                                  "estimator reset (bag loop or restarted source?)",
                                  throttle_duration_sec=LOG_THROTTLE)

    def _reject(self, reason: Any) -> None:
        self._counts["rejected_inputs"] += 1
        self.get_logger().warning(f"rejected input ({self._counts['rejected_inputs']} so far): {reason}",
                                  throttle_duration_sec=LOG_THROTTLE)

    # ------------------------------------------------------------------ diagnostics

    def diagnostic_status(self) -> DiagnosticStatus:
        """The status published on /diagnostics, named "<namespace/node>: wrench estimator": the estimator's
        diagnostics() plus input_age (s, odometry stamp - control stamp used; input_age_max over the report
        period) and the counters of stats(). WARN when pairs went stale or inputs were rejected since the
        last report, else OK."""
        counts = self._counts
        stale, rejected = counts["stale_pairs"], counts["rejected_inputs"]
        level, message = DiagnosticStatus.OK, "ok"
        if counts["samples"] == 0:
            message = "no odometry processed yet"
        if (stale, rejected) != self._reported:
            level = DiagnosticStatus.WARN
            message = (f"{stale - self._reported[0]} stale pairs, {rejected - self._reported[1]} rejected inputs "
                       "since the last report")
        values = {"estimator": self._settings.estimator, "wrench_frame": self._settings.wrench_frame}
        values.update(self._estimator.diagnostics())
        values["us_per_step"] = 1e6 * self._update_seconds / counts["samples"] if counts["samples"] else math.nan
        values.update(input_age=self._input_age, input_age_max=self._input_age_max,
                      **{k: counts[k] for k in ("exact_pairs", "stale_pairs", "rejected_inputs", "samples",
                                                "duplicates_ignored", "resets", "stale_controls_dropped",
                                                "odometry_received", "controls_received")},
                      pending=self._pairing.pending)
        fqn = self.get_fully_qualified_name()
        return DiagnosticStatus(level=level, name=f"{fqn.lstrip('/')}: wrench estimator", message=message,
                                hardware_id=fqn,
                                values=[KeyValue(key=k, value=_format(v)) for k, v in values.items()])

    def publish_diagnostics(self) -> None:
        status = self.diagnostic_status()
        self._reported = (self._counts["stale_pairs"], self._counts["rejected_inputs"])
        self._input_age_max = math.nan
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
