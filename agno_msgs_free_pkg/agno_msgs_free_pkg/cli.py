"""``agno-sim``: the closed-loop offline run from the command line.

    agno-sim --scenario paper70 [--noise] [--seed 0] [--driver agno] [--estimators agno,ekf] --out DIR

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
from .metrics import CHANNELS, format_table, metrics_table
from .scenarios import SCENARIOS, MeasurementNoise, get_scenario
from .simulation import SimulationLog, run_closed_loop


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


def write_outputs(log: SimulationLog, out: Path, figures: bool = True) -> dict:
    """metrics.json, log.npz, log.csv and (optionally) the figures; returns the metrics table."""
    out.mkdir(parents=True, exist_ok=True)
    table = metrics_table(log.truth_world, log.estimates_world, log.us_per_step)
    (out / "metrics.json").write_text(json.dumps(table, indent=2) + "\n")
    np.savez_compressed(out / "log.npz", **log.arrays())
    header = ["t"] + [f"truth_{c}" for c in CHANNELS]
    columns = [log.t[:, None], log.truth_world]
    for name, est in log.estimates_world.items():
        header += [f"{name}_{c}" for c in CHANNELS]
        columns.append(est)
    np.savetxt(out / "log.csv", np.hstack(columns), delimiter=",", header=",".join(header), comments="", fmt="%.6g")
    if figures:
        from .plotting import write_figures  # matplotlib only when figures are asked for

        write_figures(log.t, log.eta[:, :3], log.truth_world, log.estimates_world, out, phases=log.phases)
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="agno-sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper70", choices=sorted(SCENARIOS))
    parser.add_argument("--noise", action="store_true", help="motion-capture measurement noise (ERRATA model)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (numpy Generator)")
    parser.add_argument("--driver", default="agno", help="estimator whose output drives the admittance loop")
    parser.add_argument("--estimators", default=",".join(available_estimators()),
                        help="comma-separated estimators to evaluate (default: all registered)")
    parser.add_argument("--duration", type=float, default=None, help="cut the scenario at this time (s)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    args = parser.parse_args(argv)
    names = [n for n in args.estimators.split(",") if n]
    known = available_estimators()
    unknown = [n for n in [args.driver, *names] if n not in known]
    if unknown:
        parser.error(f"unknown estimator(s) {unknown}; available: {', '.join(known)}")
    scenario = get_scenario(args.scenario)
    if args.duration is not None:
        if not 0 < args.duration <= scenario.duration:
            parser.error(f"--duration must be in (0, {scenario.duration}] s")
        scenario = scenario.shortened(args.duration)
    noise = MeasurementNoise() if args.noise else None
    log = run_closed_loop(scenario, names, driver=args.driver, noise=noise, rng=np.random.default_rng(args.seed),
                          progress=_progress_bar(sys.stderr))
    table = write_outputs(log, args.out, figures=not args.no_figures)
    print(f"scenario {scenario.name} ({scenario.duration:g} s), noise {'on' if noise else 'off'}, "
          f"seed {args.seed}, driver {args.driver}")
    print(format_table(table))
    print(f"wrote {args.out}/metrics.json, log.npz, log.csv" + ("" if args.no_figures else " and figures"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
