#!/usr/bin/env python3
"""Tuning sweep: EKF process noise vs. the AGNO family on the noisy paper70 run (a script, not a test).

    python test/bench/sweep_estimators.py            # full grids (~5 min on 2 shared cores)
    python test/bench/sweep_estimators.py --quick    # coarse EKF grids, AGNO window around TUNED (~40 s)

Every estimate here comes from the package's own estimators, replayed through ``make_estimator``; nothing
of an observer or filter is re-implemented in this script.

Protocol
--------
* Data. One closed loop per seed, driven by "agno" (Table I) as in ``agno-sim --noise``: ``run_closed_loop(
  paper70, ["agno"], noise=MeasurementNoise(), rng=np.random.default_rng(seed))``. Only the driver acts on
  the loop, so every other estimator is a pure function of the logged (t, eta_meas, eta_dot_meas, u): the
  sweep replays those through ``make_estimator(name, **options).update`` and scores
  ``metrics.rmse(world_channels(estimate, eta_true[3:]), truth_world)`` over fx, fy, fz (N) and mz (N m,
  world z). The script checks once (seed 0) that the replay reproduces the closed-loop estimates of the
  non-driver estimators bit for bit, and that ``make_estimator("agno", **TUNED)`` is the registered
  "agno_tuned".
* Seeds 1 and 2 tune (mean RMSE over the two, per channel); seed 0 and the held-out profile only evaluate.
  A noise-free run ("clean") splits the error into lag (deterministic) and noise.
* EKF (q_wrench, q_eta_dot; R stays at the measurement-noise truth, P0 at its default). q_wrench =
  (qf, qf, qf, qt, qt, qt): qf is the force random-walk density (N^2/s) shared by the three force
  channels, qt the torque density ((N m)^2/s). The force and torque groups are decoupled in the EKF to
  ~1e-5 (checked below), so a paired sweep (run i uses qf_i and qt_i) tunes both at once: qf by the mean
  force RMSE, qt by the mz RMSE. (a) q_wrench over the full grids at the default q_eta_dot; (b) q_eta_dot x
  a q_wrench window around (a)'s optima, picked jointly per group (the linear part of q_eta_dot by the
  forces, the rotational part by mz). "split" tunes qf separately for xy and z, like the AGNO preset's
  groups; it is the registered ``EkfConfig`` default (q_wrench (1, 1, 0.1, 0.01, 0.01, 0.01), q_eta_dot
  1e-8; any q_eta_dot <= 1e-6 scores the same). A diagnostic run ignores the position measurements.
* AGNO family: ``make_estimator("agno", bandwidth=w, damping=zeta, output_filter=wf)``, the momentum
  (bandwidth) form with integral action (``damping``; none = the first-order form) and the output low-pass
  (see the agno module). With ``bandwidth`` set, the observer is diagonal in the generalized channels
  (x, y, z, phi, theta, psi): channel i depends on (w_i, wf_i) and the one damping only. So a run with all
  six channels at one (w, wf) scores every channel at once, and the grid is damping x w x wf/w
  (quarter-octave in w and in the ratio wf/w; ratio 0 = no output filter). mz is the psi channel
  (erratum 7); phi/theta enter mz only through Theta^-T and the measured-vs-true attitude (checked below:
  < 2e-4 N m). Per damping, each group picks its (w, wf/w): xy (mean of fx, fy), fz, mz (psi). Structures:
  "shared" (one (w, wf) for x, y, z), "xy|z" (horizontal vs vertical: z differs physically, because
  attitude noise leaks into x and y through the 38 N thrust but not into z), "per-channel" (x, y, z apart;
  x vs y only differ by the push profile, so that split tunes to the profile). The chosen structure is
  "xy|z", with phi/theta = psi. (On the held-out profile "shared" scores better than "xy|z" on fx, fy and
  worse on fz.)
* Damping: one value for all channels, picked by the mean over the three groups of the RMSE relative to
  each group's best damping. The lowest is 0.4 (full grid 0.3 ... 1). The registered TUNED keeps that
  optimum's bandwidths and output filters (xy 9.51 / 11.31, z 5.66 / 6.73, psi 4.76 / 5.66 rad/s, i.e.
  wf/w = 2^(1/4)) but takes damping 0.5: the overshoot of a 1 N step push (noise-free, through the real
  estimator: vehicle held at rest, thrust dropped by 1 N) falls from ~22-23% to ~17-18% for < 1% RMSE on
  the tuning seeds (0.7% on the worst group; re-picking (w, wf) at 0.5, i.e. w_xy = 8, would recover
  0.5% of it on xy).
* Registered vs sweep. Section 3 prints whether TUNED and the EkfConfig defaults equal the sweep's best
  (to the registry's two decimals) and flags any sweep result more than 2% better than them on a group
  (tuning seeds); the registry is never edited here. Section 4 holds the final tables, seed 0 and the
  held-out profile: the registered estimators as ``make_estimator(name)`` gives them (agno, agno_literal,
  agno_tuned, ekf) and the sweep's best values, with the ratios agno_tuned / ekf per channel.
* Held-out profile: a random push profile (``heldout_scenario``, profile seed 100, noise seed 10) of
  paper70's magnitudes, never used for tuning: a check that the presets are not tuned to paper70's shape
  (all paper70 seeds share one push profile and differ only in noise).
* --quick: the EKF on coarse (decade) grids; the AGNO family on a quarter-octave window around TUNED
  (w 4 ... 11.3 rad/s, wf/w 0, 1 ... 2, damping 0.4, 0.5, 0.7, 1; no first-order row), which finds the
  same optimum as the full grid but is a check of the registered values rather than a search.

Runtime on 2 shared cores: full ~5 min, --quick ~40 s. Everything random comes from numpy Generators
seeded per run; nothing touches the global RNG.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

try:
    import agno_msgs_free_pkg  # noqa: F401
except ImportError:  # not installed: use the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "agno_msgs_free_pkg"))

from agno_msgs_free_pkg.estimators import TUNED, make_estimator
from agno_msgs_free_pkg.estimators.agno import AgnoConfig
from agno_msgs_free_pkg.estimators.ekf import EkfConfig
from agno_msgs_free_pkg.metrics import CHANNELS, rmse, world_channels
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.scenarios import MeasurementNoise, Scenario, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop

DT = 0.01
PARAMS = VehicleParams()
TUNE_SEEDS = (1, 2)
EVAL_SEED = 0
CLEAN = "clean"  # the noise-free run
HELDOUT = "heldout"  # a random push profile (not paper70), noisy: a check that the tuning is not profile-specific
HELDOUT_PROFILE_SEED, HELDOUT_NOISE_SEED = 100, 10
FORCE, XY, Z, MZ = [0, 1, 2], [0, 1], [2], [3]  # column groups of the (fx, fy, fz, mz) score
BETTER = 0.02  # a sweep result "clearly better" than a registered preset: > 2% lower group RMSE (tuning seeds)

# ----------------------------------------------------------------------------------------------- grids


def grids(quick: bool) -> dict:
    if quick:
        return {
            "qf": np.geomspace(1e-3, 1e2, 6), "qt": np.geomspace(1e-4, 1e1, 6),
            "q_eta_dot": (1e-8, 1e-6, 1e-4), "resweep_radius": 0, "coupling_check": False,
            # AGNO: quarter-octave, but only a window around the registered preset (a smoke test of it)
            "zeta": (0.4, 0.5, 0.7, 1.0), "w": 2.0 ** np.arange(2, 3.6, 0.25),
            "ratio": np.array([0.0, 1.0, 2.0 ** 0.25, 2.0 ** 0.5, 2.0]),
        }
    return {
        # quarter-decade; the torque grid sits ~1.5 decades lower (mz ~ 0.4 N m vs forces ~ 3 N)
        "qf": np.geomspace(1e-3, 1e2, 21), "qt": np.geomspace(1e-4, 1e1, 21),
        "q_eta_dot": (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3), "resweep_radius": 3, "coupling_check": True,
        # AGNO: damping None = first-order form; w and wf/w quarter-octave
        "zeta": (None, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0), "w": 2.0 ** np.arange(1, 5.1, 0.25),
        "ratio": np.concatenate([[0.0], 2.0 ** np.arange(-0.5, 2.1, 0.25)]),
    }


# ------------------------------------------------------------------------------------ worker functions

_LOGS: dict = {}


def heldout_scenario(seed: int = HELDOUT_PROFILE_SEED, duration: float = 70.0) -> Scenario:
    """Random pushes of paper70's size: holds of 1-4 s joined by 0.3-1 s ramps; at each change every channel
    keeps its level or draws a new one (|f_xy| <= 3 N, |f_z| <= 2 N, |m_z| <= 0.4 N m); sometimes all release."""
    rng = np.random.default_rng(seed)
    limits = np.array([3.0, 3.0, 2.0, 0.4])
    level, t = np.zeros(4), 0.5
    keys = [(0.0, 0.0, 0.0, 0.0, 0.0), (t, 0.0, 0.0, 0.0, 0.0)]
    while True:
        ramp, hold = rng.uniform(0.3, 1.0), rng.uniform(1.0, 4.0)
        if t + ramp + hold > duration - 3.0:
            break
        if rng.random() < 0.15:
            level = np.zeros(4)
        else:
            change = rng.random(4) < 0.5
            level = np.where(change, rng.uniform(-limits, limits) * (rng.random(4) < 0.8), level)
        keys += [(t + ramp, *level), (t + ramp + hold, *level)]
        t += ramp + hold
    keys += [(t + 1.0, 0.0, 0.0, 0.0, 0.0), (duration, 0.0, 0.0, 0.0, 0.0)]
    return Scenario(HELDOUT, tuple(tuple(float(v) for v in k) for k in keys))


def _closed_loop(key) -> tuple:
    """key = (label, estimator names): seeds run paper70 with noise, CLEAN without, HELDOUT the random profile."""
    label, names = key
    scenario = heldout_scenario() if label == HELDOUT else get_scenario("paper70")
    noise_seed = {CLEAN: None, HELDOUT: HELDOUT_NOISE_SEED}.get(label, label)
    log = run_closed_loop(scenario, list(names), noise=None if noise_seed is None else MeasurementNoise(),
                          rng=None if noise_seed is None else np.random.default_rng(noise_seed), dt=DT)
    arrays = {k: getattr(log, k) for k in ("t", "eta", "eta_meas", "eta_dot_meas", "u", "truth_world")}
    arrays["estimates"] = dict(log.estimates)
    return label, arrays


def _init_worker(logs: dict) -> None:
    _LOGS.update(logs)


def replay(log: dict, name: str, options: dict) -> np.ndarray:
    """Estimates [f world, M body] (N, 6) of a fresh estimator fed the logged measurements."""
    est = make_estimator(name, PARAMS, DT, **options)
    return np.array([est.update(t, a, b, u) for t, a, b, u in
                     zip(log["t"], log["eta_meas"], log["eta_dot_meas"], log["u"])])


def score(log: dict, estimates: np.ndarray) -> np.ndarray:
    """RMSE (fx, fy, fz, mz) as in metrics: world channels at the true attitude vs truth_world."""
    world = np.array([world_channels(e, x) for e, x in zip(estimates, log["eta"][:, 3:])])
    r = rmse(world, log["truth_world"])
    return np.array([r[c] for c in CHANNELS])


def _job(job) -> tuple:
    seed, name, opts, keep = job
    est = replay(_LOGS[seed], name, dict(opts))
    return job, score(_LOGS[seed], est), (est if keep else None)


def key_of(options: dict) -> tuple:
    return tuple(sorted((k, tuple(float(x) for x in v) if isinstance(v, (tuple, list, np.ndarray)) else float(v))
                        for k, v in options.items()))


class Bench:
    """Runs replay jobs on a process pool and memoizes their scores."""

    def __init__(self, pool, logs: dict) -> None:
        self.pool, self.logs, self.cache = pool, logs, {}

    def run(self, specs) -> list[np.ndarray]:
        """specs: (seed, name, options) -> RMSE arrays, in order."""
        jobs = [(seed, name, key_of(opts), False) for seed, name, opts in specs]
        todo = list(dict.fromkeys(j for j in jobs if j not in self.cache))
        for job, value, _ in self.pool.imap_unordered(_job, todo, chunksize=max(1, len(todo) // 64)):
            self.cache[job] = value
        return [self.cache[j] for j in jobs]

    def mean(self, name: str, options_list, seeds=TUNE_SEEDS) -> np.ndarray:
        """(len(options_list), 4): per-channel RMSE averaged over seeds."""
        specs = [(s, name, o) for o in options_list for s in seeds]
        flat = np.array(self.run(specs)).reshape(len(options_list), len(seeds), 4)
        return flat.mean(axis=1)

    def estimates(self, seed, name: str, options: dict) -> np.ndarray:
        job = (seed, name, key_of(options), True)
        return self.pool.apply(_job, (job,))[2]


# ---------------------------------------------------------------------------------------------- output


def fmt_row(label: str, values, width: int = 10, prec: int = 4) -> str:
    return f"{label:<44}" + "".join(f"{v:>{width}.{prec}f}" for v in values)


_START = time.perf_counter()


def header(title: str) -> None:
    print(f"\n{'=' * 100}\n{title}   [t = {time.perf_counter() - _START:.0f} s]\n{'=' * 100}", flush=True)


def chan_header(label: str = "", extra: tuple = ()) -> str:
    return f"{label:<44}" + "".join(f"{c:>10}" for c in (*CHANNELS, *extra))


def tup(values, digits: int = 4) -> str:
    return "(" + ", ".join(f"{v:.{digits}g}" for v in values) + ")"


# ------------------------------------------------------------------------------------------------- EKF


def ekf_options(qf, qt, qed_lin=1e-4, qed_rot=1e-4, qz=None, qed_z=None) -> dict:
    qz = qf if qz is None else qz
    qed_z = qed_lin if qed_z is None else qed_z
    return {"q_wrench": (qf, qf, qz, qt, qt, qt), "q_eta_dot": (qed_lin, qed_lin, qed_z) + (qed_rot,) * 3}


def sweep_ekf(bench: Bench, g: dict) -> dict:
    header("1. EKF process-noise sweep (R = measurement-noise truth); tuning seeds 1, 2 (mean RMSE)")
    qf_grid, qt_grid, qed_grid = g["qf"], g["qt"], g["q_eta_dot"]
    n = len(qf_grid)
    assert len(qt_grid) == n, "paired sweep needs grids of one length"
    qed0 = EkfConfig().q_eta_dot[0]

    def paired(f_idx, t_idx, qed) -> np.ndarray:
        """Run i uses (qf[f_idx[i]], qt[t_idx[i]]) and q_eta_dot = qed on all six rate states."""
        return bench.mean("ekf", [ekf_options(qf_grid[i], qt_grid[j], qed, qed) for i, j in zip(f_idx, t_idx)])

    # (a) q_wrench over the full grids at the default q_eta_dot.
    full = np.arange(n)
    res = paired(full, full, qed0)
    print(f"\n(a) paired q_wrench sweep at the default q_eta_dot = {qed0:g}: run i uses (qf_i, qt_i)")
    print(f"{'qf [N^2/s]':>12}{'fx':>10}{'fy':>10}{'fz':>10}{'mean f':>10}   |{'qt [(Nm)^2/s]':>15}{'mz':>10}")
    for qf, qt, r in zip(qf_grid, qt_grid, res):
        print(f"{qf:>12.4g}" + "".join(f"{v:>10.4f}" for v in (*r[:3], r[:3].mean())) + f"   |{qt:>15.4g}{r[3]:>10.4f}")
    i_f, i_xy, i_z, i_t = (int(np.argmin(res[:, c].mean(axis=1))) for c in (FORCE, XY, Z, MZ))
    print(f"-> qf = {qf_grid[i_f]:.4g} (mean force), qf_xy = {qf_grid[i_xy]:.4g}, qf_z = {qf_grid[i_z]:.4g}, "
          f"qt = {qt_grid[i_t]:.4g} (mz)")

    # (b) q_eta_dot x q_wrench near the optima (a smaller q_eta_dot moves the best q_wrench).
    r = g["resweep_radius"]
    lo, hi = min(i_f, i_xy, i_z) - r, max(i_f, i_xy, i_z) + r
    f_idx = window(lo, hi, n)
    t_idx = window(i_t - (len(f_idx) - 1) // 2, i_t - (len(f_idx) - 1) // 2 + len(f_idx) - 1, n)
    grid = np.array([paired(f_idx, t_idx, q) for q in qed_grid])  # (q_eta_dot, window, 4)
    print("\n(b) q_eta_dot (columns; one value on all 6 rate states) x q_wrench window (rows), "
          "paired as in (a)")
    picks = {}
    for name, cols, idx, qgrid in (("mean f", FORCE, f_idx, qf_grid), ("fx, fy", XY, f_idx, qf_grid),
                                   ("fz", Z, f_idx, qf_grid), ("mz", MZ, t_idx, qt_grid)):
        obj = grid[:, :, cols].mean(axis=2)
        print(f"\n{name + ' RMSE':<14}" + "".join(f"{q:>10.0e}" for q in qed_grid))
        for k, i in enumerate(idx):
            print(f"{('qt' if name == 'mz' else 'qf') + f'={qgrid[i]:.4g}':<14}"
                  + "".join(f"{v:>10.4f}" for v in obj[:, k]))
        j, k = np.unravel_index(int(np.argmin(obj)), obj.shape)
        picks[name] = (float(qgrid[idx[k]]), float(qed_grid[j]))
        edge = " (q_wrench at the grid edge)" if idx[k] in (0, n - 1) else ""
        if j in (0, len(qed_grid) - 1):
            other = obj[1 if j == 0 else j - 1, k]
            edge += f" (q_eta_dot at the grid edge; next value: {other:.4f})"
        print(f"-> {name}: q = {qgrid[idx[k]]:.4g}, q_eta_dot = {qed_grid[j]:g}, rmse {obj[j, k]:.4f}{edge}")

    (qf, qed_lin), (qxy, qed_xy), (qz, qed_z), (qt, qed_rot) = (picks[k] for k in ("mean f", "fx, fy", "fz", "mz"))
    best = ekf_options(qf, qt, qed_lin, qed_rot)
    split = ekf_options(qxy, qt, qed_xy, qed_rot, qz=qz, qed_z=qed_z)
    # The picks came from runs with other values in the other group: confirm the combination.
    # Diagnostic: the shared-qf fz error is not from the position measurements (ignoring them barely helps).
    no_pos = {**best, "r_eta": (1e4,) * 3 + (0.003**2,) * 3}
    combined = bench.mean("ekf", [best, split, no_pos])
    print("\ncombined configurations (tuning-seed mean; the first two should repeat the group optima above)")
    print(chan_header("", ("mean f",)))
    for label, rr in zip(("ekf best (shared qf)", "ekf best (qf split xy|z)",
                          "ekf best (shared qf), r_eta = 1e4 m^2"), combined):
        print(fmt_row(label, [*rr, rr[:3].mean()]))
    if g["coupling_check"]:
        coupling_check(bench, qf_grid, qt_grid, qf, qt, qed_lin, qed_rot)
    else:
        print("\n(coupling check skipped in --quick)")
    for label, opts in (("ekf best (shared qf)", best), ("ekf best (qf split xy|z)", split)):
        print(f"{label}: q_wrench = {tup(opts['q_wrench'])}, q_eta_dot = {tup(opts['q_eta_dot'])}")
    return {"best": best, "split": split}


def window(lo: int, hi: int, n: int) -> np.ndarray:
    """The indices lo..hi of range(n), shifted (keeping the width if possible) to stay inside."""
    width = min(hi - lo + 1, n)
    lo = min(max(0, lo), n - width)
    return np.arange(lo, lo + width)


def coupling_check(bench: Bench, qf_grid, qt_grid, qf, qt, qed_lin, qed_rot) -> None:
    """Move the other group's density to the grid ends and look at the change."""
    lo_f, hi_f, lo_t, hi_t = qf_grid[0], qf_grid[-1], qt_grid[0], qt_grid[-1]
    base, *others = bench.mean("ekf", [ekf_options(*a, qed_lin, qed_rot) for a in
                                       ((qf, qt), (qf, lo_t), (qf, hi_t), (lo_f, qt), (hi_f, qt))])
    print("\ncoupling check (tuning-seed mean RMSE)")
    print(chan_header("", ("mean f",)))
    for label, r in zip((f"qf={qf:.3g}, qt={qt:.3g} (chosen)", f"qf={qf:.3g}, qt={lo_t:.3g}",
                         f"qf={qf:.3g}, qt={hi_t:.3g}", f"qf={lo_f:.3g}, qt={qt:.3g}", f"qf={hi_f:.3g}, qt={qt:.3g}"),
                        (base, *others)):
        print(fmt_row(label, [*r, r[:3].mean()]))
    d_force = max(np.abs(r[:3] - base[:3]).max() for r in others[:2])
    d_mz = max(abs(r[3] - base[3]) for r in others[2:])
    print(f"-> max |change| of a force RMSE when qt spans {lo_t:g}..{hi_t:g}: {d_force:.2e} N; "
          f"of mz when qf spans {lo_f:g}..{hi_f:g}: {d_mz:.2e} N m")


# ------------------------------------------------------------------------------------------------ AGNO

PRESET_GROUPS = {"xy": XY, "fz": Z, "mz (psi)": MZ}  # the preset's groups: x = y, z, psi (phi = theta = psi)
GROUPS = {**PRESET_GROUPS, "force (x,y,z)": FORCE, "fx": [0], "fy": [1]}  # the last three: other structures
XY_Z = ("xy", "xy", "fz")  # the groups of the x, y, z channels in the chosen structure


def agno_options(w, wf, zeta=None) -> dict:
    """Options of make_estimator("agno"): momentum form, bandwidth w, output filter wf, damping (None: first order)."""
    opts = {"bandwidth": tuple(float(v) for v in w), "output_filter": tuple(float(v) for v in wf)}
    if zeta is not None:
        opts["damping"] = float(zeta)
    return opts


def zeta_label(zeta) -> str:
    return "none" if zeta is None else f"{zeta:g}"


def pick(res: np.ndarray, cols: list) -> tuple[int, int, float]:
    """argmin over a (w, ratio, 4) grid of the mean over cols."""
    obj = res[:, :, cols].mean(axis=2)
    i, j = np.unravel_index(int(np.argmin(obj)), obj.shape)
    return int(i), int(j), float(obj[i, j])


def step_overshoot(w: float, ratio: float, zeta) -> float:
    """Overshoot (fraction of the step) of the estimate of a 1 N step push, every channel at (w, ratio w, zeta).

    Exact, noise-free data: the vehicle is held at rest at zero attitude and its thrust drops by 1 N at t = 1 s,
    so the observer has to attribute the missing thrust to an external +1 N f_z."""
    est = make_estimator("agno", PARAMS, DT, **agno_options([w] * 6, [ratio * w] * 6, zeta))
    rest, hover = np.zeros(6), PARAMS.mass * PARAMS.g
    fz = [est.update(k * DT, rest, rest, np.array([hover - (1.0 if k >= 100 else 0.0), 0.0, 0.0, 0.0]))[2]
          for k in range(600)]
    return max(0.0, max(fz) - 1.0)


def group_rmse(r: np.ndarray) -> np.ndarray:
    """(fx, fy, fz, mz) -> the preset groups' objectives (mean of fx, fy; fz; mz)."""
    return np.array([r[cols].mean() for cols in PRESET_GROUPS.values()])


def sweep_agno(bench: Bench, g: dict) -> dict:
    header('2. AGNO family: make_estimator("agno", bandwidth=w, damping=zeta, output_filter=(wf/w) w); '
           "tuning seeds 1, 2")
    zetas, w_grid, r_grid = list(g["zeta"]), g["w"], g["ratio"]
    assert r_grid[0] == 0.0 and TUNED["damping"] in zetas, "grid: ratio 0 first, the registered damping included"
    opts = [agno_options([w] * 6, [r * w] * 6, z) for z in zetas for w in w_grid for r in r_grid]
    first = " (none = first-order form)" if None in zetas else ""
    print(f"grid: damping {', '.join(map(zeta_label, zetas))}{first}; w = {tup(w_grid, 3)} rad/s;\n"
          f"      wf/w = {tup(r_grid, 3)} (0 = no output filter); {len(opts)} configurations x {len(TUNE_SEEDS)} "
          "seeds; all six channels at one (w, wf) per run")
    res = bench.mean("agno", opts).reshape(len(zetas), len(w_grid), len(r_grid), 4)

    picks: list[dict] = []  # per damping: group -> (w, wf/w, rmse, at a grid edge, best rmse without output filter)
    for a in range(len(zetas)):
        picks.append({})
        for name, cols in GROUPS.items():
            i, j, v = pick(res[a], cols)
            v0 = pick(res[a][:, :1], cols)[2]
            edge = i in (0, len(w_grid) - 1) or j in (1, len(r_grid) - 1)
            picks[a][name] = (float(w_grid[i]), float(r_grid[j]), v, edge, v0)

    print("\n(a) best (w, wf/w) per group and damping (tuning-seed mean RMSE, N or N m; * = at a grid edge;\n"
          "    'no wf': the best RMSE without output filter)")
    print(f"{'':>8}" + "".join(f"{name:^30}" for name in PRESET_GROUPS))
    print(f"{'damping':>8}" + "".join(f"{'w':>7}{'wf/w':>7}{'rmse':>8}{'no wf':>8}" for _ in PRESET_GROUPS))
    for a, z in enumerate(zetas):
        print(f"{zeta_label(z):>8}" + "".join(f"{w:>7.3g}{r:>6.3g}{'*' if e else ' '}{v:>8.4f}{v0:>8.4f}"
                                             for w, r, v, e, v0 in (picks[a][n] for n in PRESET_GROUPS)))

    # One damping for all channels: pick it by the mean over the groups of the RMSE relative to the group's best.
    v = np.array([[picks[a][n][2] for n in PRESET_GROUPS] for a in range(len(zetas))])
    rel = (v / v.min(axis=0)).mean(axis=1) - 1.0
    over = np.array([[step_overshoot(picks[a][n][0], picks[a][n][1], z) for n in PRESET_GROUPS]
                     for a, z in enumerate(zetas)])
    print("\n(b) damping trade-off, each group at its best (w, wf/w) for that damping: RMSE (mean over the groups,\n"
          "    relative to each group's best damping) and overshoot of a 1 N step push (noise-free)")
    print(f"{'damping':>8}{'RMSE':>10}" + "".join(f"{'overshoot ' + n:>22}" for n in PRESET_GROUPS))
    for a, z in enumerate(zetas):
        print(f"{zeta_label(z):>8}{100 * rel[a]:>+9.1f}%" + "".join(f"{100 * o:>21.1f}%" for o in over[a]))
    a_best, a_reg = int(np.argmin(rel)), zetas.index(TUNED["damping"])
    cost = (v[a_reg] / v[a_best]).mean() - 1.0
    print(f"-> lowest RMSE: damping {zeta_label(zetas[a_best])}. The registered damping {TUNED['damping']:g}: RMSE "
          f"{100 * cost:+.1f}% vs that, step overshoot {tup(100 * over[a_reg], 3)} % instead of "
          f"{tup(100 * over[a_best], 3)} % (xy, z, psi picks)")

    def preset(a: int, names, rot=None) -> dict:
        """x, y, z channels from the picks of the groups `names`, psi from mz (psi), phi = theta = rot or psi."""
        psi = picks[a]["mz (psi)"][:2]
        ch = [picks[a][n][:2] for n in names] + [rot or psi] * 2 + [psi]
        return agno_options([w for w, _ in ch], [w * r for w, r in ch], zetas[a])

    structures = {"shared (one x, y, z)": preset(a_best, ["force (x,y,z)"] * 3), "xy|z (chosen)": preset(a_best, XY_Z),
                  "per-channel (x, y, z apart)": preset(a_best, ["fx", "fy", "fz"])}
    tune = bench.mean("agno", list(structures.values()))
    held = bench.run([(HELDOUT, "agno", o) for o in structures.values()])
    print(f"\n(c) preset structure at damping {zeta_label(zetas[a_best])}: tuning-seed mean | held-out profile "
          "(the xy|z row repeats the group optima of (a))")
    print(f"{'':<32}" + "".join(f"{c:>9}" for c in CHANNELS) + "   |" + "".join(f"{c:>9}" for c in CHANNELS))
    for label, rt, rh in zip(structures, tune, held):
        print(f"{label:<32}" + "".join(f"{x:>9.4f}" for x in rt) + "   |" + "".join(f"{x:>9.4f}" for x in rh))

    # phi/theta only reach mz through Theta^-T at the measured attitude vs R at the true one.
    variants = [("phi/theta = psi (chosen)", None)] + [(f"phi/theta = (w {w:g}, wf/w {r:g})", (w, r)) for w, r in
                                                       ((1.0, 0.0), (4.0, 2.0), (45.0, 0.0), (45.0, 2.0))]
    res_rot = bench.mean("agno", [preset(a_best, XY_Z, rot) for _, rot in variants])
    print("\n(d) phi/theta channels vs mz (the psi channel at its optimum), tuning-seed mean")
    print(chan_header())
    for (label, _), r in zip(variants, res_rot):
        print(fmt_row(label, r))
    print(f"-> mz spread over phi/theta settings: {np.ptp(res_rot[:, 3]):.2e} N m "
          f"(forces unchanged: {np.ptp(res_rot[:, :3], axis=0).max():.1e} N)")

    found = {"best": preset(a_best, XY_Z), "at_registered_damping": preset(a_reg, XY_Z),
             "first_order": preset(zetas.index(None), XY_Z) if None in zetas else None}
    for name, p in found.items():
        if p is not None:
            print(f"{name:<22} damping = {zeta_label(p.get('damping'))}, bandwidth = {tup(p['bandwidth'])}, "
                  f"output_filter = {tup(p['output_filter'])}")
    return found


# ------------------------------------------------------------------------------------------------ main


def agno_match(p: dict, registered: dict) -> str:
    """Which of damping, bandwidth, output_filter of p equal the registered preset's (the registry rounds the
    grid values to two decimals)."""
    same = {k: np.array_equal(np.round(p[k], 2), np.round(registered[k], 2)) for k in ("bandwidth", "output_filter")}
    same["damping"] = p.get("damping") == registered.get("damping")
    if all(same.values()):
        return "EQUAL to TUNED (to 2 decimals)"
    return ("DIFFERS from TUNED in " + ", ".join(k for k, v in same.items() if not v)
            + ("; equal in " + ", ".join(k for k, v in same.items() if v) if any(same.values()) else ""))


def overshoots(p: dict) -> np.ndarray:
    """Step overshoot of a preset's x, z and psi channels (see step_overshoot)."""
    return np.array([step_overshoot(p["bandwidth"][i], p["output_filter"][i] / p["bandwidth"][i], p.get("damping"))
                     for i in (0, 2, 5)])


def same_ekf(a: EkfConfig, b: EkfConfig) -> bool:
    return all(np.allclose(getattr(a, k), getattr(b, k), rtol=1e-6, atol=0) for k in ("q_wrench", "q_eta_dot"))


def agno_text(p: dict) -> str:
    return (f"bandwidth {tup(p['bandwidth'])}, damping {zeta_label(p.get('damping'))}, "
            f"output_filter {tup(p['output_filter'])}")


def versus(label: str, registered: np.ndarray, best: np.ndarray) -> None:
    """Tuning-seed RMSE of a registered preset vs the sweep's best; flags > BETTER on a group objective."""
    print(f"  tuning-seed mean RMSE{'':<24}" + "".join(f"{c:>9}" for c in CHANNELS)
          + "".join(f"{n:>10}" for n in PRESET_GROUPS))
    for name, r in (("registered", registered), ("sweep's best", best)):
        print(f"  {name:<45}" + "".join(f"{x:>9.4f}" for x in r) + "".join(f"{x:>10.4f}" for x in group_rmse(r)))
    worse = group_rmse(registered) / group_rmse(best) - 1.0
    print(f"  {'registered / sweep best - 1':<45}" + "".join(f"{100 * x:>+8.1f}%" for x in registered / best - 1.0)
          + "".join(f"{100 * x:>+9.1f}%" for x in worse))
    flagged = [n for n, x in zip(PRESET_GROUPS, worse) if x > BETTER]
    if flagged:
        print(f"  !! THE SWEEP FINDS A CLEARLY BETTER {label}: lower RMSE by more than {BETTER:.0%} on {flagged} "
              "(tuning seeds). The registry is not edited here.")
    else:
        print(f"  -> no group is more than {BETTER:.0%} better with the sweep's best than with the registered {label} "
              f"(largest: {100 * worse.max():+.1f}%)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--quick", action="store_true", help="coarse grids (< 1 min)")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    args = parser.parse_args()
    g = grids(args.quick)
    start = time.perf_counter()
    ctx = mp.get_context("fork")

    mode = "quick" if args.quick else "full"
    header(f"0. Closed-loop runs (paper70, driver agno, MeasurementNoise()); mode = {mode}")
    registered = ("agno", "agno_literal", "agno_tuned", "ekf")
    keys = [(EVAL_SEED, registered), *((s, ("agno",)) for s in TUNE_SEEDS), (CLEAN, ("agno",)), (HELDOUT, ("agno",))]
    with ctx.Pool(args.jobs) as pool:
        logs = dict(pool.map(_closed_loop, keys))
    print(f"{len(keys)} closed loops (paper70 seeds {EVAL_SEED}, {', '.join(map(str, TUNE_SEEDS))}, noise-free; "
          f"held-out random profile {HELDOUT_PROFILE_SEED} with noise seed {HELDOUT_NOISE_SEED}) "
          f"in {time.perf_counter() - start:.1f} s")

    with ctx.Pool(args.jobs, initializer=_init_worker, initargs=(logs,)) as pool:
        bench = Bench(pool, logs)
        ref = logs[EVAL_SEED]["estimates"]
        for name in registered:
            est = bench.estimates(EVAL_SEED, name, {})
            print(f"replay check seed {EVAL_SEED}, {name:<12}: identical = {np.array_equal(est, ref[name])} "
                  f"(max |diff| {np.abs(est - ref[name]).max():.1e})")
        est = bench.estimates(EVAL_SEED, "agno", TUNED)
        print(f'check: make_estimator("agno", **TUNED) == registry "agno_tuned" (seed {EVAL_SEED}): '
              f"{np.array_equal(est, ref['agno_tuned'])}")

        ekf = sweep_ekf(bench, g)
        agno = sweep_agno(bench, g)

        zeta_best = agno["best"].get("damping")
        rows = {
            "agno (registry: Table I)": ("agno", {}),
            "agno_literal (registry)": ("agno_literal", {}),
            "agno_tuned (registry: TUNED)": ("agno_tuned", {}),
            "ekf (registry: EkfConfig defaults)": ("ekf", {}),
            f"sweep agno best (damping {zeta_label(zeta_best)}, xy|z)": ("agno", agno["best"]),
        }
        if agno["at_registered_damping"] != agno["best"]:
            rows[f"sweep agno best at damping {TUNED['damping']:g}"] = ("agno", agno["at_registered_damping"])
        if agno["first_order"] is not None:
            rows["sweep agno best first order (no damping)"] = ("agno", agno["first_order"])
        rows["sweep ekf best (qf split xy|z)"] = ("ekf", ekf["split"])
        rows["sweep ekf best (one qf for x, y, z)"] = ("ekf", ekf["best"])
        runs = (EVAL_SEED, *TUNE_SEEDS, CLEAN, HELDOUT)
        flat = bench.run([(s, n, o) for n, o in rows.values() for s in runs])
        table = {label: dict(zip(runs, flat[k * len(runs):(k + 1) * len(runs)])) for k, label in enumerate(rows)}
        for by_run in table.values():
            by_run["tune"] = np.mean([by_run[s] for s in TUNE_SEEDS], axis=0)
        tuned, ekf_reg, agno_best, ekf_best = (list(rows)[i] for i in (2, 3, 4, -2))

        header("3. Registered presets vs the sweep's best (tuned on seeds 1, 2)")
        print("agno_tuned")
        print(f"  registered TUNED:              {agno_text(TUNED)}")
        for label, p in ((f"sweep best at damping {TUNED['damping']:g}:", agno["at_registered_damping"]),
                         ("sweep best (any damping):", agno["best"])):
            print(f"  {label:<30} {agno_text(p)}\n  {'':<30} -> {agno_match(p, TUNED)}")
        for label, p in (("registered TUNED", TUNED), ("sweep best at the registered damping",
                                                       agno["at_registered_damping"]), ("sweep best", agno["best"])):
            print(f"  step overshoot (x, z, psi channels), {label + ':':<38}{tup(100 * overshoots(p), 3)} %")
        if zeta_best != TUNED["damping"]:
            print(f"  (the registry's damping {TUNED['damping']:g} rather than {zeta_label(zeta_best)} is deliberate: "
                  "less step overshoot for a small RMSE cost; see 2(b))")
        versus("agno_tuned", table[tuned]["tune"], table[agno_best]["tune"])
        print("ekf")
        reg_cfg, best_cfg = EkfConfig(), EkfConfig(**ekf["split"])
        for label, cfg in (("registered EkfConfig():", reg_cfg), ("sweep best (qf split xy|z):", best_cfg)):
            print(f"  {label:<30} q_wrench {tup(cfg.q_wrench)}, q_eta_dot {tup(cfg.q_eta_dot)}")
        verdict = "EQUAL to" if same_ekf(reg_cfg, best_cfg) else "DIFFERS from"
        print(f"  {'':<30} -> {verdict} the registered defaults")
        versus("ekf", table[ekf_reg]["tune"], table[ekf_best]["tune"])

        header("4. Final tables: RMSE fx, fy, fz [N], mz [N m] (registered = what make_estimator(name) gives)")
        ratios = ((tuned, ekf_reg, "ratio agno_tuned / ekf (registered)"),
                  (agno_best, ekf_best, "ratio sweep agno best / sweep ekf best"))
        for run, title in ((EVAL_SEED, f"seed {EVAL_SEED} (evaluation; paper70, noisy)"),
                           (HELDOUT, f"held-out random push profile {HELDOUT_PROFILE_SEED}, noise seed "
                                     f"{HELDOUT_NOISE_SEED} (never used for tuning)")):
            print(f"\n{title}")
            print(chan_header("estimator"))
            for label, by_run in table.items():
                print(fmt_row(label, by_run[run]))
            for num, den, label in ratios:
                print(fmt_row(label, table[num][run] / table[den][run], prec=3))
        print(f"\nper run (seed {EVAL_SEED} = evaluation; tune = mean of seeds 1, 2; clean = noise-free paper70, "
              "lag error only; heldout = noisy random push profile)")
        print(f"{'estimator':<44}{'run':>8}" + "".join(f"{c:>10}" for c in CHANNELS))
        for label in (tuned, ekf_reg, agno_best, ekf_best):
            for s in (EVAL_SEED, "tune", CLEAN, HELDOUT):
                print(f"{label:<44}{s!s:>8}" + "".join(f"{v:>10.4f}" for v in table[label][s]))
        for s in (EVAL_SEED, "tune", CLEAN, HELDOUT):
            print(f"{'ratio agno_tuned / ekf (registered)':<44}{s!s:>8}"
                  + "".join(f"{v:>10.3f}" for v in table[tuned][s] / table[ekf_reg][s]))
        print("\nverdict, registered agno_tuned vs registered ekf (ratio < 1: beats the EKF)")
        for s in (EVAL_SEED, HELDOUT):
            ratio = table[tuned][s] / table[ekf_reg][s]
            wins = [c for c, v in zip(CHANNELS, ratio) if v < 1]
            print(f"  run {s!s:<8}: beats it on {len(wins)}/4 channels {wins}, worst ratio {ratio.max():.3f} "
                  f"({CHANNELS[int(np.argmax(ratio))]})")

        print("\nSWEEP'S BEST VALUES (the registry is not changed by this script)")
        for label, p in (("best", agno["best"]), (f"at damping {TUNED['damping']:g}", agno["at_registered_damping"])):
            print(f"  {label:<16} AgnoConfig(bandwidth={tup(p['bandwidth'], 6)}, "
                  f"damping={zeta_label(p.get('damping'))},\n  {'':<16}            "
                  f"output_filter={tup(p['output_filter'], 6)})")
        print(f"  {'ekf':<16} EkfConfig(q_wrench={tup(ekf['split']['q_wrench'], 6)}, "
              f"q_eta_dot={tup(ekf['split']['q_eta_dot'])})  # r_eta, r_eta_dot, p0_wrench: defaults")
    AgnoConfig(**agno["best"])  # the found values are valid configs
    EkfConfig(**ekf["best"])
    print(f"\ntotal runtime {time.perf_counter() - start:.1f} s ({args.jobs} workers)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
