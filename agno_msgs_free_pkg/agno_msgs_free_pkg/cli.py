"""``agno-sim``: the closed-loop offline run from the command line.

    agno-sim --scenario paper70 [--noise] [--seed 0] [--driver agno] [--estimators agno,ekf] --out DIR
    agno-sim --scenario-file my_push.yaml ... (a YAML keyframe table, see scenarios.load_scenario)

Writes DIR/metrics.json ({estimator: {"rmse": {fx, fy, fz, mz}, "us_per_step": ...}}, m_z about world z),
DIR/log.npz (every array of the run), DIR/log.csv (t, truth and estimates in the four channels) and the
figures DIR/path_3d.png, wrench_estimates.png, wrench_errors.png; prints the RMSE table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .estimators import available_estimators
from .evaluation import EvaluationLog, flight_report
from .metrics import CHANNELS, format_table, metrics_table
from .scenarios import SCENARIOS, MeasurementNoise, get_scenario, load_scenario
from .simulation import run_closed_loop
from .vehicles import load_vehicle, push_scale


def _progress_bar(stream):
    state = {"shown": -1}

    def show(fraction: float) -> None:
        percent = int(fraction * 100)
        if percent != state["shown"] and stream.isatty():
            filled = percent // 4
            stream.write(f"\r[{'#' * filled}{'.' * (25 - filled)}] {percent:3d}%")
            stream.flush()
            if percent == 100:
                stream.write("\n")
        state["shown"] = percent

    return show


def results(log) -> dict:
    """The metrics table of a run's log (a simulation.SimulationLog or an evaluation.EvaluationLog: over its scored
    rows); without truth (truth_world None) the RMSEs are null."""
    if log.truth_world is not None:
        rows = getattr(log, "scored", None)
        rows = slice(None) if rows is None else rows
        return metrics_table(log.truth_world[rows], {n: e[rows] for n, e in log.estimates_world.items()},
                             log.us_per_step)
    return {name: {"rmse": None, "us_per_step": log.us_per_step[name]} for name in log.estimates_world}


def write_outputs(log, out: Path, figures: bool = True) -> dict:
    """metrics.json, log.npz, log.csv and (optionally) the figures; returns the metrics table.

    log: a simulation.SimulationLog or an evaluation.EvaluationLog. An EvaluationLog's metrics.json entries also
    carry its evaluation.flight_report (per-phase statistics, the largest event, the node's counters). Without
    truth (truth_world None) the RMSEs are null and the figures show the estimates with the input and attitude
    (plotting.write_flight_figures)."""
    out.mkdir(parents=True, exist_ok=True)
    truth, table = log.truth_world, results(log)
    if isinstance(log, EvaluationLog):
        for name, entry in flight_report(log).items():
            table[name].update(entry)
    (out / "metrics.json").write_text(json.dumps(table, indent=2) + "\n")
    np.savez_compressed(out / "log.npz", **log.arrays())
    header, columns = ["t"], [log.t[:, None]]
    if truth is not None:
        header += [f"truth_{c}" for c in CHANNELS]
        columns.append(truth)
    for name, est in log.estimates_world.items():
        header += [f"{name}_{c}" for c in CHANNELS]
        columns.append(est)
    np.savetxt(out / "log.csv", np.hstack(columns), delimiter=",", header=",".join(header), comments="", fmt="%.6g")
    if figures:
        from . import plotting  # matplotlib only when figures are asked for

        if truth is not None:
            plotting.write_figures(log.t, log.eta[:, :3], truth, log.estimates_world, out, phases=log.phases)
        else:
            plotting.write_flight_figures(log.t, log.estimates_world, log.u, log.eta, out, phases=log.phases)
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="agno-sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper70", choices=sorted(SCENARIOS))
    parser.add_argument("--scenario-file", type=Path, default=None,
                        help="YAML keyframe table (scenarios.load_scenario) to run instead of --scenario")
    parser.add_argument("--noise", action="store_true", help="motion-capture measurement noise (ERRATA model)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (numpy Generator)")
    parser.add_argument("--driver", default="agno", help="estimator whose output drives the admittance loop")
    parser.add_argument("--estimators", default=",".join(available_estimators()),
                        help="comma-separated estimators to evaluate (default: all registered)")
    parser.add_argument("--duration", type=float, default=None, help="cut the scenario at this time (s)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--vehicle", default=None, help="fly this vehicle (preset or YAML file, "
                        "agno_msgs_free_pkg.vehicles) instead of the paper's carrier; the scenario's pushes are scaled "
                        "to it (vehicles.push_scale: the same fraction of its weight and yaw-torque authority)")
    parser.add_argument("--model-vehicle", default=None, help="what the estimators, controller and allocator assume "
                        "(default: --vehicle): the simulator flies one vehicle, the estimators assume another")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    args = parser.parse_args(argv)
    names = [n for n in args.estimators.split(",") if n]
    known = available_estimators()
    unknown = [n for n in [args.driver, *names] if n not in known]
    if unknown:
        parser.error(f"unknown estimator(s) {unknown}; available: {', '.join(known)}")
    try:
        scenario = load_scenario(args.scenario_file) if args.scenario_file else get_scenario(args.scenario)
    except ValueError as err:
        parser.error(str(err))
    if args.duration is not None:
        if not 0 < args.duration <= scenario.duration:
            parser.error(f"--duration must be in (0, {scenario.duration}] s")
        scenario = scenario.shortened(args.duration)
    plant = model = None
    if args.vehicle or args.model_vehicle:
        try:
            plant = load_vehicle(args.vehicle or "paper_carrier")
            model = load_vehicle(args.model_vehicle) if args.model_vehicle else plant
            scenario = scenario.scaled(*push_scale(plant), name=f"{scenario.name}@{plant.name}")
        except (ValueError, OSError) as err:
            parser.error(str(err))
    noise = MeasurementNoise() if args.noise else None
    vehicles = {} if plant is None else {"params": plant, "model": model}
    log = run_closed_loop(scenario, names, driver=args.driver, noise=noise, rng=np.random.default_rng(args.seed),
                          progress=_progress_bar(sys.stderr), **vehicles)
    table = write_outputs(log, args.out, figures=not args.no_figures)
    print(f"scenario {scenario.name} ({scenario.duration:g} s), noise {'on' if noise else 'off'}, "
          f"seed {args.seed}, driver {args.driver}")
    print(format_table(table))
    print(f"wrote {args.out}/metrics.json, log.npz, log.csv" + ("" if args.no_figures else " and figures"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
