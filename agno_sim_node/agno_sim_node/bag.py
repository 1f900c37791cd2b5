"""``agno-bag``: record, replay, inspect, repair, evaluate and convert rosbag2 bags (real rosbag2 v9 bags, written
with ``rosbags``: ``ros2 bag``, Foxglove and PlotJuggler open them).

    agno-bag record [TOPIC[:TYPE] ...] [--all] -o DIR [--storage mcap|sqlite3] [--flush-interval 1.0]
    agno-bag play DIR [--rate R | --fast] [--loop] [--topics T ...] [--remap FROM:=TO ...] [--clock]
                      [--wait-for-subscribers N] [--delay S]
    agno-bag eval SOURCE [--estimators agno,ekf,...] [--out DIR2] [--no-figures] [--vehicle V]
                      [--source auto|agno|px4|mavros] [--input-source S] [--odom T] [--control T] [--truth T]
                      [--columns eta=eta_meas,...] [--estimator-option NAME.KEY=VALUE ...] [--dt S]
                      [--max-gap S] [--max-control-age S] [--input-shift N] [--score-ground]
    agno-bag convert SOURCE -o DIR2 --vehicle V [--storage mcap|sqlite3] [--namespace /agno]
                      [--source auto|px4|mavros] [--input-source S]
    agno-bag info DIR
    agno-bag reindex DIR

record: :class:`agno_sim_node.recorder.BagRecorder` until SIGINT/SIGTERM, then the queued messages are
written, the bag is closed and the counts are printed. play: :class:`agno_sim_node.player.BagPlayer`.
eval (offline, no DDS): SOURCE is a bag of ours (odometry nav_msgs/Odometry, control and truth
geometry_msgs/WrenchStamped; by default the one Odometry topic, the WrenchStamped topic named .../control and the one
named .../wrench/truth), a PX4 .ulg flight log, a bag recorded beside PX4 or MAVROS (``--source auto`` tells them by
their topics: :func:`source_kind`), or a .csv/.npz log (:mod:`agno_msgs_free_pkg.evaluation`); every
estimator runs over the samples under the estimator node's rules (dt: the log's median step to the nanosecond
unless --dt; max_gap, max_control_age: evaluation.default_timing(dt) unless given) and ``agno-sim``'s outputs
(metrics.json, log.npz, log.csv, figures) go to --out. convert: a .ulg or a PX4 / MAVROS bag (read as eval reads
it) -> a bag of ours that ``play`` replays into the live nodes and ``eval`` reads back
(:func:`agno_sim_node.convert.write_flight_bag`; the topics and counts are printed). reindex: make a bag left by a
killed recorder complete again (:func:`agno_sim_node.bagfile.reindex`). Arguments after ``--ros-args`` go to
rclpy (record, play). DDS discovery stays on this machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import yaml
from agno_msgs_free_pkg.cli import results, write_outputs
from agno_msgs_free_pkg.estimators import available_estimators
from agno_msgs_free_pkg.evaluation import (
    FlightLog,
    RecordedRun,
    default_timing,
    evaluate,
    flight_report,
    format_flight_report,
    input_alignment,
    nominal_period,
    read_log,
    shifted_inputs,
)
from agno_msgs_free_pkg.metrics import format_table
from agno_msgs_free_pkg.model import VehicleParams, hover_input
from agno_msgs_free_pkg.screening import SampleTiming, StampRate
from agno_msgs_free_pkg.vehicles import available_vehicles, load_vehicle
from rosbags.rosbag2 import Reader

from .bagfile import reindex
from .conversions import describe_refused, recorded_run
from .convert import write_flight_bag
from .foreign import SOURCES as FOREIGN_SOURCES
from .foreign import bag_source, read_foreign_bag
from .px4 import read_ulog

# An input shift is suggested when it lowers the momentum-balance residual below this fraction of u[k]'s: with
# motion-capture noise the true alignment wins by 5-10 %, a shifted log loses by as much (test_flight_logs).
ALIGNMENT_WARNING = 0.97

ODOMETRY = "nav_msgs/msg/Odometry"
WRENCH = "geometry_msgs/msg/WrenchStamped"


def _topic(connections, wanted: str | None, msgtype: str, suffix: str | None, role: str, required: bool):
    """The bag topic for ``role``: ``wanted`` if given, else the one of msgtype (ending in suffix, if given)."""
    typed = sorted({c.topic for c in connections if c.msgtype == msgtype})
    if wanted is not None:
        if wanted not in typed:
            raise ValueError(f"--{role} {wanted}: no {msgtype} topic of that name; {msgtype} topics: {typed}")
        return wanted
    found = [t for t in typed if suffix is None or t.endswith(suffix)]
    if len(found) == 1:
        return found[0]
    if not found and not required:
        return None
    raise ValueError(f"cannot tell the {role} topic ({msgtype}{f' ending in {suffix}' if suffix else ''}: "
                     f"{found or 'none'}); name it with --{role}")


def read_bag_run(path: Path, odom: str | None = None, control: str | None = None, truth: str | None = None,
                 vehicle: VehicleParams = VehicleParams()):
    """(core RecordedRun, {role: topic}, {reason: odometry samples refused}) of a bag (see the module docstring
    for the topic defaults)."""
    with Reader(path) as reader:
        connections = reader.connections
        topics = {"odom": _topic(connections, odom, ODOMETRY, None, "odom", True),
                  "control": _topic(connections, control, WRENCH, "/control", "control", True),
                  "truth": _topic(connections, truth, WRENCH, "/wrench/truth", "truth", False)}
        role_of = {topic: role for role, topic in topics.items() if topic is not None}
        data: dict[str, list[bytes]] = {role: [] for role in role_of.values()}
        chosen = [c for c in connections if c.topic in role_of]
        for conn, _, raw in reader.messages(chosen):
            data[role_of[conn.topic]].append(raw)
    run, refused = recorded_run(data["odom"], data["control"], data.get("truth"), hover_input(vehicle),
                                name=path.name)
    return run, topics, refused


def _columns(text: str | None) -> dict[str, str]:
    pairs = [item.split("=", 1) for item in (text or "").split(",") if item]
    if any(len(p) != 2 for p in pairs):
        raise ValueError(f"--columns wants group=name[,group=name...], got {text!r}")
    return dict(pairs)


def _option_value(text: str):
    """An --estimator-option value: a number, a bool or a [list] (YAML scalars), else the string."""
    value = yaml.safe_load(text)
    return tuple(value) if isinstance(value, list) else value


def estimator_options(items: list[str], names: list[str]) -> dict[str, dict]:
    """{estimator: {key: value}} from NAME.KEY=VALUE items (make_estimator checks the keys and values)."""
    options: dict[str, dict] = {}
    for item in items:
        target, sep, value = item.partition("=")
        name, dot, key = target.partition(".")
        if not (sep and dot and key):
            raise ValueError(f"--estimator-option wants NAME.KEY=VALUE (e.g. ekf.r_velocity=0.01), got {item!r}")
        if name not in names:
            raise ValueError(f"--estimator-option {item!r}: {name!r} is not one of the estimators {names}")
        options.setdefault(name, {})[key] = _option_value(value)
    return options


SOURCES = ("auto", "agno", *FOREIGN_SOURCES)
FLIGHT_LOGS = ("ulog", *FOREIGN_SOURCES)  # what read_flight_log reads


def source_kind(path: Path, wanted: str) -> str:
    """What SOURCE is: "ulog" (a .ulg file), the stack that recorded a bag directory (``wanted``, or with "auto"
    what its topic names say, foreign.bag_source: PX4's bridges in any namespace, versioned or old-style names,
    MAVROS; else "agno", ours), or "log" (a CSV/NPZ file)."""
    if path.suffix.lower() == ".ulg":
        return "ulog"
    if not path.is_dir():
        return "log"
    if wanted != "auto":
        return wanted
    with Reader(path) as reader:
        return bag_source([c.topic for c in reader.connections]) or "agno"


def read_flight_log(path: Path, kind: str, vehicle: str | None, input_source: str | None) -> FlightLog:
    """The FlightLog of a flight log of another stack, ``kind`` one of FLIGHT_LOGS (:func:`source_kind`): a ULog
    file (px4.read_ulog) or a PX4 / MAVROS bag (foreign.read_foreign_bag), for the vehicle preset or file
    ``vehicle`` (required: the estimators' model)."""
    if vehicle is None:
        raise ValueError(f"{path}: a flight log needs --vehicle NAME|FILE, the estimators' model (presets: "
                         f"{', '.join(available_vehicles())})")
    if kind == "ulog":
        return read_ulog(path, load_vehicle(vehicle), input_source)
    return read_foreign_bag(path, kind, load_vehicle(vehicle), input_source)


def read_source(args: argparse.Namespace) -> tuple[RecordedRun, object, list[str]]:
    """(run, the estimators' vehicle, what was read) for eval's SOURCE: a ULog file, a bag (ours, px4 or mavros),
    or a CSV/NPZ log."""
    path = args.source
    kind = source_kind(path, args.source_kind)
    if kind in FLIGHT_LOGS:
        flight = read_flight_log(path, kind, args.vehicle, args.input_source)
        return flight.run, flight.vehicle, _flight_notes(flight)
    vehicle = load_vehicle(args.vehicle or "paper_carrier")
    if kind == "agno":
        run, topics, refused = read_bag_run(path, args.odom, args.control, args.truth, vehicle.to_params())
        notes = [", ".join(f"{role} {topic}" for role, topic in topics.items() if topic)]
        if refused:
            notes.append(describe_refused(refused))
        return run, vehicle, notes
    return read_log(path, _columns(args.columns)), vehicle, [f"columns {args.columns or 'default'}"]


def _flight_notes(flight: FlightLog) -> list[str]:
    """What a flight log was read from (its run's sources) and its own flags' phases, one line each."""
    notes = [f"{role}: {text}" for role, text in flight.run.sources]
    if flight.flag_phases:
        notes.append("phases by the log's own flags: " + _phases_text(flight.flag_phases))
    return notes


def _phases_text(phases) -> str:
    return ", ".join(f"{label} {start:.2f}-{end:.2f} s" for start, end, label in phases)


def cmd_eval(args: argparse.Namespace) -> int:
    names = [n for n in args.estimators.split(",") if n]
    unknown = [n for n in names if n not in available_estimators()]
    if unknown or not names:
        raise ValueError(f"unknown estimator(s) {unknown or names}; available: {', '.join(available_estimators())}")
    options = estimator_options(args.estimator_option, names)
    start = time.perf_counter()
    run, vehicle, notes = read_source(args)
    run = shifted_inputs(run, args.input_shift)
    read = time.perf_counter() - start
    # the stamps are whole nanoseconds: a median step of 0.019999999999999574 s is 0.02 s (and 5 dt exactly 0.1 s)
    dt = nominal_period(run.t) if args.dt is None else args.dt
    timing = default_timing(dt)
    timing = SampleTiming(dt, max_gap=args.max_gap or timing.max_gap,
                          max_control_age=args.max_control_age or timing.max_control_age)
    log = evaluate(run, names, vehicle, dt, options, timing, score_ground=args.score_ground)
    evaluated = time.perf_counter() - start
    table = write_outputs(log, args.out, figures=not args.no_figures) if args.out is not None else results(log)
    print(f"{args.source}: {len(run.t)} samples, {run.duration:.2f} s, vehicle {vehicle.name} "
          f"({vehicle.to_params().mass:g} kg), dt {dt:g} s, max_gap {timing.max_gap:g} s, "
          f"max_control_age {timing.max_control_age:g} s")
    for note in notes:
        print(f"  {note}")
    rate = StampRate()
    for stamp in run.t.tolist():
        rate.add(stamp)
    hz, largest = rate.measured()
    print(f"  rate: {hz:.4g} Hz measured (nominal {1 / dt:.4g} Hz), largest step {largest:.4g} s"
          + ("" if timing.rate_plausible(hz) else "; WARNING: the measured rate is off the nominal period: set --dt"))
    if run.phases:
        print(f"  phases: {_phases_text(run.phases)}; scored: {int(log.scored.sum())} of {len(run.t)} samples "
              + ("(every phase: --score-ground)" if args.score_ground else "(airborne; --score-ground for all)"))
    _print_alignment(run, vehicle, args.input_shift)
    for name in names:
        counts = {k: v for k, v in log.counts[name].items() if v and k != "samples"}
        print(f"  {name}: {log.counts[name].get('samples', 0)} estimates"
              + (f"; {', '.join(f'{k} {v}' for k, v in counts.items())}" if counts else ""))
    if run.truth is not None:
        print(format_table(table))
    else:
        print("no truth in this source: no RMSE; the estimates per phase:")
        print(format_flight_report(flight_report(log)))
    print(f"read {read:.3f} s, evaluated in {evaluated:.3f} s = {run.duration / evaluated:.0f}x real time"
          + (f"; wrote {args.out}" if args.out is not None else ""))
    return 0


def _print_alignment(run: RecordedRun, vehicle, shift: int) -> None:
    """Warn when u[k-1] or u[k+1] explains the motion better than u[k] (evaluation.input_alignment)."""
    try:
        fit = input_alignment(run, vehicle)
    except ValueError as err:
        print(f"  input alignment: not checked ({err})")
        return
    best = min(fit, key=fit.get)
    text = ", ".join(f"u[k{s:+d}] {v:.3f}" if s else f"u[k] {v:.3f}" for s, v in fit.items())
    if best != 0 and fit[best] < ALIGNMENT_WARNING:
        print(f"  WARNING input alignment: momentum-balance residual relative to u[k]: {text}; the input looks "
              f"shifted by {best:+d} sample(s): try --input-shift {shift + best}")
    else:
        print(f"  input alignment: residual relative to u[k]: {text} (u[k] fits)")


def cmd_convert(args: argparse.Namespace) -> int:
    """SOURCE (a .ulg or a PX4 / MAVROS bag) -> a bag of ours at --output (convert.write_flight_bag)."""
    if args.output.exists():
        raise ValueError(f"--output {args.output} exists: a new bag needs a new directory")
    kind = source_kind(args.source, args.source_kind)
    if kind not in FLIGHT_LOGS:
        raise ValueError(f"{args.source}: neither a .ulg file nor a bag recorded beside PX4 or MAVROS (no "
                         f"fmu/out/<uORB topic> or mavros/... topic); --source px4|mavros says which a bag is")
    flight = read_flight_log(args.source, kind, args.vehicle, args.input_source)
    counts = write_flight_bag(flight, args.output, args.storage, namespace=args.namespace)
    print(f"agno-bag convert: {args.source} -> {args.output} ({args.storage}): {sum(counts.values())} messages, "
          f"{len(flight.run.t)} samples, {flight.run.duration:.2f} s, vehicle {flight.vehicle.name}")
    for note in _flight_notes(flight):
        print(f"  {note}")
    for topic, n in counts.items():
        print(f"  {topic}: {n}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    with Reader(args.bag) as reader:
        print(f"{args.bag}: {reader.message_count} messages, {reader.duration * 1e-9:.3f} s, "
              f"storage {sorted(p.suffix for p in args.bag.iterdir() if p.suffix in ('.mcap', '.db3'))}")
        for conn in reader.connections:
            qos = conn.ext.offered_qos_profiles
            print(f"  {conn.topic}  {conn.msgtype}  {conn.msgcount} msgs  {len(qos)} publisher QoS  {conn.digest}")
    return 0


def cmd_reindex(args: argparse.Namespace) -> int:
    counts = reindex(args.bag)
    print(f"{args.bag}: reindexed, {sum(counts.values())} messages: "
          + ", ".join(f"{t} {n}" for t, n in counts.items()))
    return 0


def _spin(command: str, make_node, ros_args: list[str], done, finish) -> int:
    """Spin the node (agno_estimator's one runner) until done() or a signal, then finish(node, executor): the
    bag gets closed either way. DDS stays on this machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise."""
    from agno_estimator.runtime import run

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return run(make_node, ["agno-bag", *ros_args], f"agno-bag {command}", done, finish)


def cmd_record(args: argparse.Namespace, ros_args: list[str]) -> int:
    from .recorder import BagRecorder

    def finish(node, executor) -> None:
        counts = node.close(executor)
        lost = sum(node.lost.values())
        failed = sum(node.write_errors.values())
        print(f"agno-bag record: {args.output}: {sum(counts.values())} messages on {len(counts)} topics"
              + "".join(f"\n  {t}: {n}" for t, n in sorted(counts.items()))
              + f"\nDDS-reported lost: {lost}; failed writes: {failed}", flush=True)

    return _spin("record", lambda: BagRecorder(args.output, args.topics, all_topics=args.all, storage=args.storage,
                                     flush_interval=args.flush_interval), ros_args, lambda node: False, finish)


def cmd_play(args: argparse.Namespace, ros_args: list[str]) -> int:
    from .player import BagPlayer

    remaps = {}
    for item in args.remap:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ValueError(f"--remap wants FROM:=TO, got {item!r}")
        remaps[src] = dst

    def finish(node, executor) -> None:
        print(f"agno-bag play: {sum(node.published.values())} messages published, {node.loops} loop(s)", flush=True)

    return _spin("play", lambda: BagPlayer(args.bag, rate=args.rate, fast=args.fast, loop=args.loop, topics=args.topics,
                                   remaps=remaps, clock=args.clock, wait_for_subscribers=args.wait_for_subscribers,
                                   delay=args.delay), ros_args, lambda node: node.finished, finish)


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="agno-bag", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="record topics to a new bag")
    rec.add_argument("topics", nargs="*", help="TOPIC or TOPIC:pkg/msg/Type (typed: subscribed at once)")
    rec.add_argument("--all", action="store_true", help="every topic that appears")
    rec.add_argument("-o", "--output", type=Path, required=True, help="bag directory to create")
    rec.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    rec.add_argument("--flush-interval", type=float, default=1.0, help="s between checkpoints (bounds SIGKILL loss)")
    play = sub.add_parser("play", help="publish a bag")
    play.add_argument("bag", type=Path)
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor of the recorded timing")
    play.add_argument("--fast", action="store_true", help="as fast as reliable subscribers acknowledge")
    play.add_argument("--loop", action="store_true")
    play.add_argument("--topics", nargs="+", default=None, help="play only these (recorded names)")
    play.add_argument("--remap", nargs="+", default=[], help="FROM:=TO topic renames")
    play.add_argument("--clock", action="store_true", help="publish /clock from the recorded times")
    play.add_argument("--wait-for-subscribers", type=int, default=0, help="start once every topic has N")
    play.add_argument("--delay", type=float, default=0.0, help="s to wait before the first message")
    ev = sub.add_parser("eval", help="run estimators offline on a PX4 ULog, a bag or a CSV/NPZ log")
    ev.add_argument("source", type=Path, help="PX4 .ulg file, bag directory (ours, PX4 or MAVROS), or .csv / .npz")
    ev.add_argument("--source", dest="source_kind", choices=SOURCES, default="auto",
                    help="who recorded the bag: agno (our topics), px4 (/fmu/out/...), mavros (/mavros/...); "
                    "auto tells them by their topics")
    ev.add_argument("--input-source", default=None, help="a flight log's input: actuator_motors, "
                    "thrust_torque_setpoint, actuator_controls, esc_rpm (default: the best the log has)")
    ev.add_argument("--estimator-option", action="append", default=[], metavar="NAME.KEY=VALUE",
                    help="an estimator option (make_estimator), e.g. ekf.r_velocity=0.01; repeatable")
    ev.add_argument("--dt", type=float, default=None, help="the estimators' nominal period (s; default: the "
                    "log's median sample step)")
    ev.add_argument("--max-gap", type=float, default=None, help="s; a longer step re-initializes (the node's "
                    "max_gap; default 0.1 s, 10 dt for a slower log)")
    ev.add_argument("--max-control-age", type=float, default=None, help="s; an older control withholds the "
                    "estimate (the node's max_control_age; default 0.05 s, 5 dt for a slower log)")
    ev.add_argument("--input-shift", type=int, default=0, help="use u[k + N] for sample k (a log whose input is "
                    "stamped a sample late or early; eval's alignment check suggests N)")
    ev.add_argument("--score-ground", action="store_true", help="score every flight phase, not only airborne")
    ev.add_argument("--estimators", default=",".join(available_estimators()))
    ev.add_argument("--out", type=Path, default=None, help="write metrics.json, logs and figures here")
    ev.add_argument("--odom", default=None)
    ev.add_argument("--control", default=None)
    ev.add_argument("--truth", default=None)
    ev.add_argument("--columns", default=None, help="CSV/NPZ group renames, e.g. eta=eta_meas,truth=truth_world")
    ev.add_argument("--no-figures", action="store_true")
    ev.add_argument("--vehicle", default=None, help="the estimators' model: a vehicle preset or YAML file "
                    "(agno_msgs_free_pkg.vehicles; default the paper's carrier for our own logs; required for a "
                    "flight log)")
    conv = sub.add_parser("convert", help="a PX4 ULog or a PX4 / MAVROS bag -> a bag of ours (play, eval)")
    conv.add_argument("source", type=Path, help="PX4 .ulg file or bag directory recorded beside PX4 or MAVROS")
    conv.add_argument("-o", "--output", type=Path, required=True, help="bag directory to create")
    conv.add_argument("--vehicle", required=True, help="the vehicle preset or YAML file the log flew "
                      "(agno_msgs_free_pkg.vehicles)")
    conv.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    conv.add_argument("--namespace", default="/agno", help="of the written topics (agno-launch's: /agno)")
    conv.add_argument("--source", dest="source_kind", choices=("auto", *FOREIGN_SOURCES), default="auto",
                      help="who recorded the bag: px4 (/fmu/...), mavros (/mavros/...); auto tells them by their "
                      "topics")
    conv.add_argument("--input-source", default=None, help="as eval's --input-source")
    for name, text in (("info", "summarize a bag"), ("reindex", "repair a bag left by a killed recorder")):
        sub.add_parser(name, help=text).add_argument("bag", type=Path)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = parse(argv[:len(argv) - len(ros_args)])
    try:
        if args.command == "record":
            return cmd_record(args, ros_args)
        if args.command == "play":
            return cmd_play(args, ros_args)
        return {"eval": cmd_eval, "convert": cmd_convert, "info": cmd_info, "reindex": cmd_reindex}[args.command](args)
    except (ValueError, FileNotFoundError) as err:
        print(f"agno-bag {args.command}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
