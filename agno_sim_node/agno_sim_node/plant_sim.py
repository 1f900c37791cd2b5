"""``plant_sim``: the two-quadrotor beam carrier plant as a ROS 2 node (thin wrapper over the core).

The physics, the noise and the per-step order live in the ROS-free :mod:`agno_sim_node.runner` (which
mirrors :func:`agno_msgs_free_pkg.simulation.run_closed_loop`); this node converts messages
(:mod:`agno_sim_node.conversions`), waits for commands and publishes.

Topics (relative names resolve in the node's namespace)
-------------------------------------------------------
* ``/clock`` (rosgraph_msgs/Clock): simulated time t_k, published with every odom_k.
* ``odom`` (nav_msgs/Odometry): stamp t_k, frame ``world``, child ``base_link``; pose = measured eta
  (noisy unless ``noise`` is false), twist in ``base_link`` (REP-105: linear R^T v_world, angular
  omega_body = Theta(xi) xi_dot); covariances of the noise model (zeros for the true state).
* ``wrench/truth`` (geometry_msgs/WrenchStamped): stamp t_k, frame ``world``: force f_ex and the world-frame
  torque the scenario applies at t_k (= R M_body).
* ``uav1/command``, ``uav2/command`` (geometry_msgs/WrenchStamped, subscribed): frame ``uavJ/base_link``
  (axes of base_link), force.z = T_qj (N), torque = tau_j (N m), header.stamp = the odom stamp answered.
  Together u_q (eq. 7); the plant applies rotor saturation. Until commands arrive: hover
  u_q = allocate([m g, 0, 0, 0]).
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), ~1 Hz wall.

Stepping
--------
* lockstep (default): publish clock/odom/truth of step k; wait until BOTH commands stamped t_k have
  arrived; step the plant by 1/rate; publish step k+1. While waiting, step k (clock, odom, truth: the same
  messages, same stamp) is re-sent every ``republish_period`` wall seconds and whenever a new odom or truth
  subscriber matches, so a late joiner cannot deadlock the run: consumers must treat a repeated stamp as a
  duplicate, and a controller should answer it again with the commands it sent for that stamp. Commands
  stamped otherwise are ignored (counted); a non-finite command is refused (throttled warning) and that
  UAV's previous command stands as its answer for the step. After the last sample (t = duration) has
  been answered the node stops stepping, logs "done" and sets ``finished``.
* real time (lockstep false): a wall timer at rate * real_time_factor steps once per tick with the latest
  commands (zero-order hold). Ticks at which the commands for the current odom had not arrived are
  missed steps; ticks more than 1.5 periods after the previous one are timer overruns. A late command
  (stamped before the current step, newer than the held one) still updates the hold, counted as late.

QoS
---
State topics (odom, wrench/truth) and the command subscriptions are RELIABLE, KEEP_LAST depth 10,
VOLATILE: in lockstep every sample matters (a dropped odom or command would stall the loop until the
republish, or desynchronise estimator and controller), and 10 samples of history absorb a subscriber
that briefly falls behind at 100 Hz without unbounded memory. VOLATILE, not TRANSIENT_LOCAL: a late joiner
must not receive stale steps; the republish gives it the current one. Publishers must therefore publish
commands RELIABLE (the rclpy default). ``/clock`` is RELIABLE, KEEP_LAST 1: only the latest time matters,
and a reliable writer also serves the best-effort ClockQoS subscribers of use_sim_time nodes.
``/diagnostics`` uses the default (reliable, depth 10). All timers of this node run on the steady
(wall) clock, so ``use_sim_time`` never makes the simulator wait on its own clock.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable

import numpy as np
from agno_estimator.conversions import control_to_input, stamp_to_ns
from agno_estimator.parameters import QUEUE_DEPTH, ParameterSpec, ParameterTable
from agno_estimator.runtime import STATE_QOS, GuardedNode, run, with_depth
from agno_msgs_free_pkg.scenarios import Scenario, load_scenario
from agno_msgs_free_pkg.vehicles import in_rotor_order
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from .conversions import (
    clock_msg,
    diagnostic_array,
    odometry_msg,
    truth_msg,
)
from .runner import NS_PER_S, SIM_BOUNDS, PlantRunner, SimConfig

CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                       durability=DurabilityPolicy.VOLATILE)
UAVS = (1, 2)
DIAGNOSTICS_PERIOD = 1.0  # s wall
OVERRUN_FACTOR = 1.5
WAIT_WARN = 2.0  # s wall of waiting in lockstep before diagnostics say WARN

SPECS = (
    ParameterSpec("scenario", "paper70", "human-push scenario of agno_msgs_free_pkg.scenarios (paper70, hover)",
                  read_only=True),
    ParameterSpec("scenario_file", "", "YAML keyframe table of a human-push scenario "
                  "(agno_msgs_free_pkg.scenarios.load_scenario); when set it replaces `scenario`", read_only=True),
    ParameterSpec("noise", True, "motion-capture noise on odom (ERRATA model: 3 mm, 3 mrad, 0.02 m/s, "
                  "0.01 rad/s), drawn as agno-sim does; false publishes the true state"),
    ParameterSpec("seed", 0, "noise seed (numpy default_rng), as agno-sim --seed", range=(0, 2 ** 31 - 1),
                  read_only=True),
    ParameterSpec("rate", 100.0, "step rate of the plant and of odom (Hz); 100 = 1 / t_s of Table I",
                  range=SIM_BOUNDS["rate"]),
    ParameterSpec("lockstep", True, "true: step only when both commands for the current odom have arrived "
                  "(deterministic); false: step on a wall timer (zero-order hold)", read_only=True),
    ParameterSpec("real_time_factor", 1.0, "simulated seconds per wall second when lockstep is false",
                  range=SIM_BOUNDS["real_time_factor"]),
    ParameterSpec("duration", 0.0, "simulated run length (s); 0 = the scenario's duration",
                  range=(0.0, 1.0e6)),
    ParameterSpec("substeps", 2, "RK4 substeps per plant step", range=(1, 1000)),
    ParameterSpec("republish_period", 0.5, "lockstep: wall seconds between re-sends of the unanswered odom "
                  "(same stamp); 0 = never", range=(0.0, 3600.0)),
    ParameterSpec("truth_subscribers", 0, "lockstep: hold the first step until wrench/truth has this many "
                  "matched subscriptions (a scoring monitor must not miss the start)", range=(0, 1000),
                  read_only=True),
    QUEUE_DEPTH,
    ParameterSpec("start_hold", 0.0, "lockstep: wall seconds step 0 is held (and re-sent every republish_period) "
                  "after its expected readers matched, so readers that match later still get it",
                  range=(0.0, 60.0), read_only=True),
    ParameterSpec("vehicle", "paper_carrier", "the simulated vehicle: paper_carrier (the paper's two quadrotors, "
                  "commanded on uav1/command, uav2/command) or any other preset or YAML file with rotors "
                  "(agno_msgs_free_pkg.vehicles), commanded with per-rotor thrusts on rotor_command "
                  "(sensor_msgs/JointState, effort in N, by rotor name); its pushes are scaled to it", read_only=True),
    ParameterSpec("odom_subscribers", 0, "lockstep: hold the first step until odom has this many matched "
                  "subscriptions (estimators outside the lockstep chain, a recorder, must not miss the start)",
                  range=(0, 1000), read_only=True),
)


def build_config(values: dict, load: Callable[[str], Scenario] = load_scenario) -> SimConfig:
    """Parameter values -> SimConfig; a non-empty scenario_file replaces scenario by ``load(scenario_file)``."""
    values = dict(values)
    path = values.pop("scenario_file")
    if path:
        values["scenario"] = load(path)
    values.pop("queue_depth", None)  # a QoS setting of the node, not of the simulation
    return SimConfig(**values)


class PlantSimNode(GuardedNode):
    """See the module docstring. kwargs go to rclpy's Node (context=, parameter_overrides=, namespace=...).

    Raises ValueError (with the reason) for invalid start-up parameters.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__("plant_sim", **kwargs)
        try:
            self._setup()
        except Exception:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        self.finished = False
        self.runner: PlantRunner | None = None
        self.counters = dict.fromkeys(("republished", "steps_waited", "missed_steps", "timer_overruns",
                                       "late_commands", "ignored_commands", "refused_commands"), 0)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._tick_timer = self._republish_timer = None
        self._pending: dict[str, np.ndarray | None] = {}  # per command channel (runner.channels)
        self._held: dict[str, np.ndarray] = {}
        self._held_stamp: dict[str, int] = {}
        self._waited_this_step = False
        self._last_tick_ns: int | None = None
        self._published_ns = self._steady.now().nanoseconds
        self._diag_prev = (self._published_ns, 0, 0)  # wall ns, sim ns, missed steps
        self._odom_msg = self._clock_msg = self._truth_msg = None
        self._readers_since: int | None = None  # steady ns at which step 0 had its expected readers

        # scenario_file is read-only: read the file once; live changes of other parameters reuse it.
        load = functools.lru_cache(maxsize=1)(load_scenario)
        self.parameters = ParameterTable(self, SPECS, lambda values: build_config(values, load), self._apply)
        self.lockstep = self.runner.config.lockstep
        qos = with_depth(STATE_QOS, self.get_parameter("queue_depth").value)
        self._pub_clock = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS)
        self._pub_odom = self.create_publisher(Odometry, "odom", qos,
                                               event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        self._pub_truth = self.create_publisher(WrenchStamped, "wrench/truth", qos,
                                                event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        if self.runner.vehicle is None:
            for j in UAVS:
                self.create_subscription(WrenchStamped, f"uav{j}/command",
                                         lambda msg, j=j: self._on_command(f"uav{j}", msg), qos)
        else:
            self.create_subscription(JointState, "rotor_command", self._on_rotor_command, qos)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=self._steady)
        self._configure_timers()
        self._publish_sample()
        cfg = self.runner.config
        self.get_logger().info(
            f"scenario {cfg.base_scenario.name} ({cfg.end_time:g} s), noise {'on' if cfg.noise else 'off'}, "
            f"seed {cfg.seed}, {cfg.rate:g} Hz, "
            f"{'lockstep' if cfg.lockstep else f'real time x{cfg.real_time_factor:g}'}")

    def _apply(self, config: SimConfig) -> None:
        if self.runner is None:
            self.runner = PlantRunner(config)
            ends = np.cumsum([0, *(n for _, n in self.runner.channels)])
            names = [name for name, _ in self.runner.channels]
            self._held = {name: self.runner.hover[a:b].copy() for name, a, b in zip(names, ends[:-1], ends[1:])}
            self._pending, self._held_stamp = dict.fromkeys(names), dict.fromkeys(names, -1)
            return
        self.runner.reconfigure(config)
        self._configure_timers()

    def _configure_timers(self) -> None:
        cfg = self.runner.config
        if self.finished:
            return
        if cfg.lockstep:
            if cfg.republish_period > 0:
                if self._republish_timer is None:
                    self._republish_timer = self.create_timer(cfg.republish_period, self._republish,
                                                              clock=self._steady)
                else:
                    self._republish_timer.timer_period_ns = round(cfg.republish_period * NS_PER_S)
                    self._republish_timer.reset()
            elif self._republish_timer is not None:
                self._republish_timer.cancel()
        else:
            period = 1.0 / (cfg.rate * cfg.real_time_factor)
            if self._tick_timer is None:
                self._tick_timer = self.create_timer(period, self._tick, clock=self._steady)
            else:
                self._tick_timer.timer_period_ns = round(period * NS_PER_S)
                self._tick_timer.reset()

    # ------------------------------------------------------------------ state
    @property
    def sim_time_ns(self) -> int:
        """Stamp (ns) of the current (last published) sample."""
        return self.runner.sample.stamp_ns

    @property
    def step_index(self) -> int:
        return self.runner.k

    def _publish_sample(self) -> None:
        sample = self.runner.sample
        noise = self.runner.config.noise_model if sample.noisy else None
        self._odom_msg = odometry_msg(sample.stamp_ns, sample.eta_meas, sample.eta_dot_meas, noise)
        self._clock_msg = clock_msg(sample.stamp_ns)
        self._truth_msg = truth_msg(sample.stamp_ns, sample.truth_world)
        self._send()
        self._published_ns = self._steady.now().nanoseconds
        self._waited_this_step = False
        if self._republish_timer is not None and not self._republish_timer.is_canceled():
            self._republish_timer.reset()

    def _send(self) -> None:
        self._pub_clock.publish(self._clock_msg)
        self._pub_odom.publish(self._odom_msg)
        self._pub_truth.publish(self._truth_msg)

    def _republish(self) -> None:
        if self.finished or not self.lockstep:
            return
        self._send()
        self.counters["republished"] += 1
        if not self._waited_this_step:
            self._waited_this_step = True
            self.counters["steps_waited"] += 1

    def _on_matched(self, info) -> None:
        if info.current_count_change > 0 and self.lockstep and not self.finished and self._odom_msg is not None:
            self._send()

    # ------------------------------------------------------------------ commands and stepping
    def _on_command(self, channel: str, msg: WrenchStamped) -> None:
        frame, expected = msg.header.frame_id, f"{channel}/base_link"
        if frame and not (frame == expected or frame.endswith("/" + expected)):
            self.get_logger().warning(f"{channel}/command in frame {frame!r}, expected {expected!r} "
                                      "(axes of base_link); used as is", throttle_duration_sec=5.0)
        # per-UAV [T_qj, tau_j]: the control-input layout
        self._take(channel, stamp_to_ns(msg.header.stamp), control_to_input(msg))

    def _on_rotor_command(self, msg: JointState) -> None:
        """rotor_command: per-rotor thrusts (N) in JointState.effort, by the vehicle's rotor names."""
        try:
            command = in_rotor_order(self.runner.vehicle, msg.name, msg.effort)
        except ValueError as err:
            self.counters["refused_commands"] += 1
            self.get_logger().warning(f"rotor_command refused: {err}", throttle_duration_sec=1.0)
            return
        self._take("rotors", stamp_to_ns(msg.header.stamp), command)

    def _take(self, j: str, stamp: int, command: np.ndarray) -> None:
        """A command of channel j stamped ``stamp`` (ns): held, and in lockstep the step once all channels have
        the current stamp's."""
        if self.finished:
            return
        current = self.runner.sample.stamp_ns
        finite = bool(np.all(np.isfinite(command)))
        if stamp != current:
            if not self.lockstep and finite and self._held_stamp[j] < stamp < current:
                self._held[j], self._held_stamp[j] = command, stamp
                self.counters["late_commands"] += 1
            else:
                self.counters["ignored_commands"] += 1
            return
        if not finite:
            self.counters["refused_commands"] += 1
            self.get_logger().warning(f"{j} command at t = {stamp / NS_PER_S:.3f} s is not finite "
                                      f"({command.tolist()}): refused, previous command kept",
                                      throttle_duration_sec=1.0)
            command = self._held[j]
        else:
            self._held[j], self._held_stamp[j] = command, stamp
        self._pending[j] = command
        if self.lockstep and all(c is not None for c in self._pending.values()):
            if self.runner.k == 0 and not self._may_start():
                return  # re-sends continue; the controller's re-sent answers retry this
            self._advance(np.concatenate(list(self._pending.values())))

    def _may_start(self) -> bool:
        """Lockstep step 0 may be left: odom and wrench/truth have their expected readers, and ``start_hold`` s
        (wall) have passed since (step 0 is re-sent meanwhile): a writer sees a match before the reader does,
        and a volatile reader drops what came before its side of the match (measured: an estimator process
        missed steps 0-2 of a launch although the count was reached)."""
        config = self.runner.config
        if (self._pub_truth.get_subscription_count() < config.truth_subscribers
                or self._pub_odom.get_subscription_count() < config.odom_subscribers):
            self._readers_since = None
            return False
        now = self._steady.now().nanoseconds
        if self._readers_since is None:
            self._readers_since = now
        return now - self._readers_since >= config.start_hold * NS_PER_S

    def _advance(self, u_q: np.ndarray) -> None:
        self._pending = dict.fromkeys(self._pending)
        if self.runner.final:
            self._finish()
            return
        self.runner.step(u_q)
        self._publish_sample()

    def _tick(self) -> None:
        now, period = self._steady.now().nanoseconds, self._tick_timer.timer_period_ns
        if self._last_tick_ns is not None and now - self._last_tick_ns > OVERRUN_FACTOR * period:
            self.counters["timer_overruns"] += 1
        self._last_tick_ns = now
        if self.finished:
            return
        if not all(c is not None for c in self._pending.values()):
            self.counters["missed_steps"] += 1
        self._advance(np.concatenate([self._held[name] for name in self._pending]))

    def _finish(self) -> None:
        self.finished = True
        for timer in (self._tick_timer, self._republish_timer):
            if timer is not None:
                timer.cancel()
        r = self.runner
        self.get_logger().info(f"done: {r.k + 1} samples to t = {r.sample.stamp_ns / NS_PER_S:g} s; "
                               + ", ".join(f"{k} {v}" for k, v in self.counters.items())
                               + f", rotor saturation events {r.saturation_events}")
        self._publish_diagnostics()

    def flush(self, timeout_sec: float = 1.0) -> None:
        """Wait (at most timeout_sec wall in total) until reliable subscribers acknowledged the last samples."""
        deadline = self._steady.now().nanoseconds + round(timeout_sec * NS_PER_S)
        for pub in (self._pub_odom, self._pub_truth, self._pub_clock):
            remaining = deadline - self._steady.now().nanoseconds
            if remaining <= 0 or not pub.wait_for_all_acked(Duration(nanoseconds=remaining)):
                break

    # ------------------------------------------------------------------ diagnostics
    def diagnostics_values(self) -> dict[str, object]:
        r, c = self.runner, self.counters
        now = self._steady.now().nanoseconds
        waiting = [name for name, c in self._pending.items() if c is None] if not self.finished else []
        wall0, sim0, _ = self._diag_prev
        rtf = (r.sample.stamp_ns - sim0) / (now - wall0) if now > wall0 else float("nan")
        return {
            "sim time [s]": f"{r.sample.stamp_ns / NS_PER_S:.6f}",
            "step": r.k,
            "last step": r.final_k,
            "mode": "lockstep" if self.lockstep else f"real time x{r.config.real_time_factor:g}",
            "callback_errors": self.callback_errors,
            **self.callback_latency(),
            "state": "done" if self.finished else ("waiting for commands" if self.lockstep else "running"),
            "waiting for": ", ".join(waiting),
            "waiting for [s wall]": f"{(now - self._published_ns) / NS_PER_S:.3f}" if self.lockstep and waiting
            else "0",
            "steps waiting for commands (republished)": c["steps_waited"],
            "odometry re-sends": c["republished"],
            "missed steps": c["missed_steps"],
            "timer overruns": c["timer_overruns"],
            "late commands": c["late_commands"],
            "ignored commands (stamp not current)": c["ignored_commands"],
            "refused commands (non-finite)": c["refused_commands"],
            "rotor saturation events": r.saturation_events,
            "achieved real-time factor": f"{rtf:.3f}",
        }

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        now = self._steady.now().nanoseconds
        _, _, missed0 = self._diag_prev
        level, message = DiagnosticStatus.OK, "done" if self.finished else "running"
        if not self.finished and self.lockstep and (now - self._published_ns) / NS_PER_S > WAIT_WARN:
            level, message = DiagnosticStatus.WARN, f"waiting for commands ({values['waiting for']})"
        elif not self.finished and self.counters["missed_steps"] > missed0:
            level, message = DiagnosticStatus.WARN, f"{self.counters['missed_steps'] - missed0} missed steps"
        self._diag_prev = (now, self.runner.sample.stamp_ns, self.counters["missed_steps"])
        self._pub_diag.publish(diagnostic_array(self.runner.sample.stamp_ns, f"{self.get_name()}: plant simulation",
                                                "agno_sim", level, message, values))


def main(args: list[str] | None = None) -> int:
    """Run until the scenario is done (exit 0), Ctrl-C / SIGTERM (exit 0) or invalid parameters (exit 2)."""
    return run(PlantSimNode, args, "plant_sim", done=lambda node: node.finished, finish=lambda node, _: node.flush())


if __name__ == "__main__":
    sys.exit(main())
