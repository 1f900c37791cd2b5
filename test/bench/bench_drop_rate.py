"""Drop-rate curve: estimator RMSE on noisy paper70 when the estimators' odometry and control links lose messages.

    python test/bench/bench_drop_rate.py [--seed 0] [--fault-seed 0] [--duration 70]

Each drop rate p loses each odometry and each control message with probability p (both links; the same
losses for every estimator, and for one fault seed the losses at p are a subset of those at any higher p),
modelled as the ROS estimator node reacts (agno_msgs_free_pkg.faults): a lost odometry sample gives no
update, a lost control makes the sample wait control_timeout (0.05 s) and run with the latest control, and
the node's screening (SampleTiming defaults) withholds an update whose control is older than 0.05 s and
re-initializes after a stamp step above 0.1 s; every consumer (the admittance too) holds the last estimate
published. RMSE is over every step of the held estimate against the truth. Printed: RMSE per channel, its
ratio to the 0 % row of the same estimator (the issue's target: <= 2 at 20 %), stale pairs, withheld
updates, re-initializations and the longest gap between published estimates (the admittance node holds
its reference after estimate_timeout = 0.1 s without one). A last block adds delay
jitter (0-20 ms, FIFO) and 5 % duplicates to the 20 % drops.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from agno_msgs_free_pkg.faults import FaultConfig, LinkFaults
from agno_msgs_free_pkg.metrics import CHANNELS, rmse
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop

ESTIMATORS = ("agno", "agno_tuned", "ekf")
DROP_RATES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


def run(scenario, seed: int, fault_seed: int, link: LinkFaults):
    log = run_closed_loop(scenario, list(ESTIMATORS), noise=MeasurementNoise(), rng=np.random.default_rng(seed),
                          faults=FaultConfig(link, link), fault_rng=np.random.default_rng(fault_seed))
    finite = all(np.all(np.isfinite(log.estimates[n])) for n in ESTIMATORS)
    return {n: rmse(log.estimates_world[n], log.truth_world) for n in ESTIMATORS}, log.link_stats, finite


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="measurement-noise seed")
    parser.add_argument("--fault-seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=70.0, help="s of paper70 (70 = all)")
    args = parser.parse_args()
    base = get_scenario("paper70")
    scenario = base.shortened(args.duration) if args.duration < base.duration else base
    header = (f"{'drop':>5} {'estimator':<11}" + "".join(f"{c + ' RMSE':>10}" for c in CHANNELS)
              + "".join(f"{c + ' x0':>8}" for c in CHANNELS) + f"{'max x0':>8}{'stale':>7}{'withheld':>9}{'reinit':>7}"
              f"{'gap [s]':>9}")
    print(f"paper70 ({scenario.duration:g} s), noise seed {args.seed}, fault seed {args.fault_seed}; drops on "
          "odometry and control")
    print(header)
    nominal = None
    cases = [(f"{100 * p:.0f}%", LinkFaults(drop=p)) for p in DROP_RATES]
    cases.append(("20%+j", LinkFaults(drop=0.2, delay=0.02, duplicate=0.05)))
    worst_at_20 = 0.0
    for label, link in cases:
        start = time.perf_counter()
        table, stats, finite = run(scenario, args.seed, args.fault_seed, link)
        nominal = nominal or table
        for name in ESTIMATORS:
            ratios = [table[name][c] / nominal[name][c] for c in CHANNELS]
            if label.startswith("20%"):
                worst_at_20 = max(worst_at_20, max(ratios))
            print(f"{label:>5} {name:<11}" + "".join(f"{table[name][c]:>10.4f}" for c in CHANNELS)
                  + "".join(f"{r:>8.3f}" for r in ratios) + f"{max(ratios):>8.3f}"
                  + "".join(f"{stats[name][key]:>{width}}" for key, width in (("stale_pairs", 7), ("withheld", 9),
                                                                               ("reinits", 7)))
                  + f"{stats[name]['longest_gap']:>9.3f}")
        print(f"{'':>5} ({'finite' if finite else 'NON-FINITE'}; {time.perf_counter() - start:.1f} s wall; "
              f"{stats[ESTIMATORS[0]]['samples']} samples estimated)")
    print(f"worst RMSE ratio to 0 % at 20 % drops (with and without jitter/duplicates): {worst_at_20:.3f} "
          f"(target <= 2: {'met' if worst_at_20 <= 2 else 'MISSED'})")


if __name__ == "__main__":
    main()
