"""``agno-batch``: a robustness Monte-Carlo study, N seeded closed-loop runs with model mismatch and perturbations.

    agno-batch --runs N --estimators agno,agno_tuned,ekf --vary mass=0.1,inertia=0.2,com=0.02 --out DIR
    agno-batch --study robustness --out DIR [--runs N] [--seed S] ...
      [--workers W] [--engine local|dask] [--scheduler tcp://127.0.0.1:PORT] [--chunk N]
      [--scenario paper70|random] [--vehicle NAME] [--duration S] [--driver NAME] [--no-noise]

Run k draws its perturbations (study.draw_run) and flies study.closed_loop_arguments with run_closed_loop (the paper's
carrier: its compiled loop, loop_kernels), --chunk runs per task; its row holds every drawn value, the RMSE per channel
(metrics.CHANNELS) of every estimator, the truth's own RMS (what an estimate of zero scores), its status ("ok",
"diverged": the loop lost control, "error": anything else raised; with the reason) and the estimators whose estimate
left 1e3 N / N m or was not finite. A failed run is a row, never the end of the batch. Writes DIR/rows.csv,
DIR/aggregate.json and DIR/aggregate.md (:func:`aggregate`), the figures boxplots.png, rmse_vs_<perturbation>.png and
the worst run re-flown in DIR/worst_run/ (cli.write_outputs: truth vs estimates), and prints the aggregate table.

Engines (the table is the same for every engine, worker count and --chunk: run k's streams depend on the seed and k
only):
local = concurrent.futures.ProcessPoolExecutor with W spawned workers (W = 1: in this process); dask = a
distributed.LocalCluster of W single-threaded worker processes on 127.0.0.1 without a dashboard, started and closed
here, or the scheduler at --scheduler (a loopback address only: tunnel a remote one, e.g. ssh -L).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import ipaddress
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from .estimators import available_estimators
from .metrics import CHANNELS, rmse
from .scenarios import read_mapping
from .simulation import ClosedLoopDiverged, SimulationLog, run_closed_loop
from .study import (
    PERTURBATIONS,
    SCENARIO_KINDS,
    RunParameters,
    StudyConfig,
    closed_loop_arguments,
    draw_run,
    run_streams,
    varied_columns,
)

ENGINES = ("local", "dask")
ESTIMATE_LIMIT = 1e3  # N, N m: beyond it an estimate is a fault (the estimator node never publishes one)
MAX_RUNS = 1_000_000
# Runs per task: a task costs ~1 ms to send and collect (dask more), a 70-s run ~0.1 s; fewer runs per task update
# the progress bar more often.
DEFAULT_CHUNK = 16
DEFAULT_ESTIMATORS = ("agno", "agno_tuned", "ekf")
BASELINE = "ekf"  # win rates are against it
STATISTICS = ("median", "p90", "p99")


@dataclass(frozen=True)
class BatchResult:
    """A finished batch: ``rows`` (one dict per run, in run order: the table), and how it ran: per-run wall time
    ``seconds`` and the whole batch's ``wall`` (s, machine-dependent, so not in the table), engine and workers."""

    study: StudyConfig
    estimators: tuple[str, ...]
    seed: int
    rows: tuple[dict, ...]
    seconds: tuple[float, ...]
    wall: float
    engine: str
    workers: int

    @property
    def simulated(self) -> float:
        """Simulated time of all runs (s)."""
        return len(self.rows) * self.study.duration


def reported(study: StudyConfig, estimators: Sequence[str]) -> list[str]:
    """The estimators a row reports: the driver first (run_closed_loop always runs it), then the others."""
    return list(dict.fromkeys([study.driver, *estimators]))


def run_arguments(study: StudyConfig, estimators: Sequence[str], seed: int, runs: int,
                  run: int) -> tuple[RunParameters, dict]:
    """(RunParameters, run_closed_loop keyword arguments) of run ``run``: exactly what the batch flies."""
    streams = run_streams(seed, runs, run)
    parameters = draw_run(study, streams["draw"], streams["push"], run)
    args = closed_loop_arguments(study, parameters, streams["noise"], streams["latency"])
    return parameters, {**args, "estimators": list(estimators)}


def rerun(study: StudyConfig, estimators: Sequence[str], seed: int, runs: int, run: int) -> SimulationLog:
    """Fly run ``run`` of the batch again (its log: for the figures of one run)."""
    return run_closed_loop(**run_arguments(study, estimators, seed, runs, run)[1])


def _metric_columns(names: Sequence[str]) -> list[str]:
    return [f"truth_rms_{c}" for c in CHANNELS] + [f"rmse_{n}_{c}" for n in names for c in CHANNELS]


def _row(parameters: dict, outcome: dict, metrics: dict) -> dict:
    return {**parameters, **outcome, **metrics}


def run_one(study: StudyConfig, estimators: Sequence[str], seed: int, runs: int, run: int) -> tuple[dict, float]:
    """Run ``run`` of the batch with run_closed_loop: (its row, wall seconds). Never raises for what happens in
    the run."""
    start = time.perf_counter()
    names = reported(study, estimators)
    row: dict = {"run": run}
    outcome = {"status": "ok", "reason": "", "estimator_failures": ""}
    metrics = dict.fromkeys(_metric_columns(names), math.nan)
    try:
        parameters, args = run_arguments(study, estimators, seed, runs, run)
        row = parameters.row()
        log = run_closed_loop(**args)
    except ClosedLoopDiverged as err:
        outcome.update(status="diverged", reason=str(err))
    except Exception as err:  # noqa: BLE001 - a run that raises is a failed row, never the end of the batch
        outcome.update(status="error", reason=f"{type(err).__name__}: {err}")
    else:
        truth = log.truth_world
        metrics.update({f"truth_rms_{c}": v for c, v in rmse(np.zeros_like(truth), truth).items()})
        failures = []
        for name in names:
            estimate = log.estimates_world[name]
            metrics.update({f"rmse_{name}_{c}": v for c, v in rmse(estimate, truth).items()})
            if not np.all(np.isfinite(estimate)) or np.abs(estimate).max() > ESTIMATE_LIMIT:
                failures.append(name)
        outcome["estimator_failures"] = ",".join(failures)
    return _row(row, outcome, metrics), time.perf_counter() - start


def run_chunk(study: StudyConfig, estimators: Sequence[str], seed: int, runs: int,
              chunk: Sequence[int]) -> list[tuple[int, dict, float]]:
    """Runs ``chunk`` of the batch, one by one (run_one): (run, row, wall seconds) each. Never raises for what
    happens in a run."""
    return [(k, *run_one(study, estimators, seed, runs, k)) for k in chunk]


def _failed(run: int, names: Sequence[str], reason: str) -> dict:
    """The row of a run whose worker itself failed (a process killed, a lost connection)."""
    return {"run": run, "status": "error", "reason": reason, "estimator_failures": "",
            **dict.fromkeys(_metric_columns(names), math.nan)}


def _progress_bar(total: int, enabled: bool):
    from tqdm import tqdm  # only for a batch (its progress bar)

    return tqdm(total=total, unit="run", desc="agno-batch", disable=not enabled, file=sys.stderr, smoothing=0.1)


def _collect(chunk: Sequence[int], future, done: Callable, fail: Callable) -> None:
    try:
        results = future.result()
    except Exception as err:  # noqa: BLE001 - the worker itself failed (killed, lost): its runs are failed rows
        for k in chunk:
            fail(k, f"worker: {type(err).__name__}: {err}")
    else:
        for k, row, wall in results:
            done(k, row, wall)


def _local(job: Callable, chunks: list[tuple[int, ...]], workers: int, done: Callable, fail: Callable) -> None:
    if workers == 1:
        for chunk in chunks:
            for k, row, wall in job(chunk):
                done(k, row, wall)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: a forked child would inherit whatever threads the parent has (tqdm's monitor, BLAS).
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(job, chunk): chunk for chunk in chunks}
        for future in as_completed(futures):
            _collect(futures[future], future, done, fail)


def check_loopback(address: str) -> str:
    """A dask scheduler address on this machine (tcp://127.0.0.1:PORT, localhost or ::1); ValueError otherwise."""
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    host = parts.hostname or ""
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback or parts.port is None:
        raise ValueError(f"--scheduler {address!r}: agno-batch connects to a scheduler on this machine only "
                         "(tcp://127.0.0.1:PORT); tunnel a remote one (ssh -L PORT:HOST:PORT)")
    return address


def _dask(job: Callable, chunks: list[tuple[int, ...]], workers: int, scheduler: str | None, done: Callable,
          fail: Callable) -> None:
    import logging

    from distributed import Client, LocalCluster, as_completed

    if scheduler is not None:
        client, cluster = Client(check_loopback(scheduler)), None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        futures = client.map(job, chunks, pure=False)
        index = {future.key: chunk for chunk, future in zip(chunks, futures)}
        for future in as_completed(futures):
            _collect(index[future.key], future, done, fail)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class _Job:
    """run_chunk of one batch as a picklable one-argument callable (for the process pool and dask)."""

    def __init__(self, study: StudyConfig, estimators: Sequence[str], seed: int, runs: int) -> None:
        self.study, self.estimators, self.seed, self.runs = study, tuple(estimators), seed, runs

    def __call__(self, chunk: Sequence[int]) -> list[tuple[int, dict, float]]:
        return run_chunk(self.study, self.estimators, self.seed, self.runs, chunk)


def chunks_of(runs: int, workers: int, chunk: int) -> list[tuple[int, ...]]:
    """Runs 0..runs-1 in consecutive chunks of at most ``chunk``, at least one per worker."""
    size = max(1, min(chunk, -(-runs // workers)))
    return [tuple(range(k, min(k + size, runs))) for k in range(0, runs, size)]


def run_batch(study: StudyConfig, runs: int, estimators: Sequence[str], seed: int, workers: int = 1,
              engine: str = "local", scheduler: str | None = None, progress: bool = True,
              chunk: int = DEFAULT_CHUNK) -> BatchResult:
    """``runs`` runs of ``study`` (module docstring), their rows in run order whatever the engine; each task flies
    up to ``chunk`` runs (run_chunk)."""
    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
        raise ValueError(f"run_batch: runs must be an integer in [1, {MAX_RUNS}], got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"run_batch: seed must be an integer >= 0, got {seed!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"run_batch: workers must be an integer >= 1, got {workers!r}")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or not 1 <= chunk <= MAX_RUNS:
        raise ValueError(f"run_batch: chunk must be an integer in [1, {MAX_RUNS}], got {chunk!r}")
    if engine not in ENGINES:
        raise ValueError(f"run_batch: engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if scheduler is not None and engine != "dask":
        raise ValueError(f"run_batch: a scheduler ({scheduler!r}) needs engine 'dask', got {engine!r}")
    estimators = tuple(estimators)
    unknown = [n for n in estimators if n not in available_estimators()]
    if not estimators or unknown:
        raise ValueError(f"run_batch: estimators must be registered ones ({', '.join(available_estimators())}), "
                         f"got {list(estimators)}")
    names = reported(study, estimators)
    rows: list[dict | None] = [None] * runs
    seconds = [math.nan] * runs
    job = _Job(study, estimators, seed, runs)
    start = time.perf_counter()
    with _progress_bar(runs, progress) as bar:
        def done(k: int, row: dict, wall: float) -> None:
            rows[k], seconds[k] = row, wall
            bar.update(1)

        def fail(k: int, reason: str) -> None:
            done(k, _failed(k, names, reason), math.nan)

        chunks = chunks_of(runs, workers, chunk)
        if engine == "local":
            _local(job, chunks, workers, done, fail)
        else:
            _dask(job, chunks, workers, scheduler, done, fail)
    return BatchResult(study, estimators, seed, tuple(rows), tuple(seconds), time.perf_counter() - start, engine,
                       workers)


# --------------------------------------------------------------------------------------------- aggregate

def _finite(values) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    return x[np.isfinite(x)]


def _number(x: float) -> float | None:
    """A float for JSON (NaN has no JSON form: null)."""
    return float(x) if math.isfinite(x) else None


def aggregate(result: BatchResult) -> dict:
    """Per estimator and channel, over the runs that flew ("ok"): n, median, p90, p99 (numpy's linear percentiles)
    and mean of the RMSE; the win rate of each estimator against the EKF per channel (the fraction of ok runs with
    both RMSEs finite where it is strictly lower; when the EKF is in the batch); the failed runs with their drawn
    parameters and reason; and the runs with an estimator failure."""
    names = reported(result.study, result.estimators)
    ok = [row for row in result.rows if row["status"] == "ok"]
    stats: dict = {}
    for name in names:
        stats[name] = {}
        for c in CHANNELS:
            x = _finite([row[f"rmse_{name}_{c}"] for row in ok])
            stats[name][c] = {"n": int(x.size), **({k: None for k in (*STATISTICS, "mean")} if not x.size else {
                "median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "p99": float(np.percentile(x, 99)),
                "mean": float(np.mean(x))})}
    wins = None
    if BASELINE in names:
        wins = {}
        for name in (n for n in names if n != BASELINE):
            wins[name] = {}
            for c in CHANNELS:
                pairs = [(row[f"rmse_{name}_{c}"], row[f"rmse_{BASELINE}_{c}"]) for row in ok]
                pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
                wins[name][c] = _number(sum(a < b for a, b in pairs) / len(pairs)) if pairs else None
    failures = [{k: v for k, v in row.items() if not k.startswith(("rmse_", "truth_rms_"))}
                for row in result.rows if row["status"] != "ok"]
    return {"study": dataclasses.asdict(result.study), "runs": len(result.rows), "seed": result.seed,
            "estimators": names, "ok": len(ok), "failed": len(failures), "rmse": stats,
            "win_rate_vs_ekf": wins, "failures": failures,
            "estimator_failures": [{"run": row["run"], "estimators": row["estimator_failures"]}
                                   for row in ok if row["estimator_failures"]]}


def format_aggregate(summary: dict) -> str:
    """The aggregate as a Markdown table (also readable on a terminal)."""
    unit = {c: "N m" if c == "mz" else "N" for c in CHANNELS}
    study = summary["study"]
    ranges = ", ".join(f"{n} {study[n]:g}" for n in PERTURBATIONS if study[n] != (1.0 if n == "noise" else 0.0))
    lines = [f"# {study['name']}: {summary['runs']} runs, seed {summary['seed']}, {study['scenario']} "
             f"({study['duration']:g} s), driver {study['driver']}, vehicle {study['vehicle'] or 'paper carrier'}, "
             f"noise {'on' if study['measurement_noise'] else 'off'}",
             "", f"varied: {ranges or 'nothing'}; {summary['ok']} ok, {summary['failed']} failed", "",
             "| estimator | channel | n | median | p90 | p99 | win rate vs ekf |",
             "| --- | --- | --- | --- | --- | --- | --- |"]

    def cell(x) -> str:
        return "-" if x is None else f"{x:.4f}"

    for name, channels in summary["rmse"].items():
        for c, s in channels.items():
            win = (summary["win_rate_vs_ekf"] or {}).get(name, {}).get(c)
            lines.append(f"| {name} | {c} [{unit[c]}] | {s['n']} | " + " | ".join(cell(s[k]) for k in STATISTICS)
                         + f" | {'-' if win is None else f'{100 * win:.1f} %'} |")
    if summary["failures"]:
        lines += ["", "| failed run | status | reason |", "| --- | --- | --- |"]
        lines += [f"| {f['run']} | {f['status']} | {f['reason']} |" for f in summary["failures"]]
    if summary["estimator_failures"]:
        lines += ["", f"estimator failures (estimate non-finite or beyond {ESTIMATE_LIMIT:g} N | N m): "
                  + "; ".join(f"run {f['run']}: {f['estimators']}" for f in summary["estimator_failures"])]
    return "\n".join(lines) + "\n"


def write_rows(result: BatchResult, path: Path) -> None:
    """rows.csv: one line per run, every column of every row (floats as repr: they read back bit for bit)."""
    columns = list(dict.fromkeys(k for row in result.rows for k in row))
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, columns, restval="")
        writer.writeheader()
        for row in result.rows:
            writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})


# --------------------------------------------------------------------------------------------- figures

def worst_run(result: BatchResult) -> int | None:
    """The ok run with the largest force RMSE (|(f_x, f_y, f_z)| of the RMSEs) of any estimator; None if none flew."""
    names = reported(result.study, result.estimators)

    def force(row: dict) -> float:
        values = [math.sqrt(sum(row[f"rmse_{n}_{c}"] ** 2 for c in CHANNELS[:3])) for n in names]
        values = [v for v in values if math.isfinite(v)]
        return max(values, default=-math.inf)

    ok = [row for row in result.rows if row["status"] == "ok"]
    return max(ok, key=force)["run"] if ok else None


def write_figures(result: BatchResult, out: Path) -> list[Path]:
    """boxplots.png (RMSE per channel, one box per estimator, ok runs), rmse_vs_<perturbation>.png (RMSE against
    each varied perturbation's columns) and worst_run/ (that run flown again: cli.write_outputs' figures and log).
    Returns the files written."""
    from .cli import write_outputs
    from .plotting import write_batch_figures  # matplotlib only for figures

    ok = [row for row in result.rows if row["status"] == "ok"]
    if not ok:
        return []
    written = write_batch_figures(ok, reported(result.study, result.estimators), varied_columns(result.study),
                                  f"{result.study.name}: {len(ok)} of {len(result.rows)} runs", out)
    worst = worst_run(result)
    log = rerun(result.study, result.estimators, result.seed, len(result.rows), worst)
    write_outputs(log, out / "worst_run")
    return [*written, out / "worst_run"]


def write_outputs(result: BatchResult, out: Path, figures: bool = True) -> dict:
    """rows.csv, aggregate.json, aggregate.md and (optionally) the figures in ``out``; returns the aggregate."""
    out.mkdir(parents=True, exist_ok=True)
    summary = aggregate(result)
    write_rows(result, out / "rows.csv")
    run_info = {"engine": result.engine, "workers": result.workers, "wall_s": result.wall,
                "simulated_s": result.simulated}
    (out / "aggregate.json").write_text(json.dumps({**summary, "batch": run_info}, indent=2) + "\n")
    (out / "aggregate.md").write_text(format_aggregate(summary))
    if figures:
        write_figures(result, out)
    return summary


# --------------------------------------------------------------------------------------------- study files, CLI

STUDY_FILE_FIELDS = {
    "name": "a non-empty string", "runs": "an integer >= 1", "seed": "an integer >= 0",
    "estimators": "a list of estimator names", "scenario": f"one of {', '.join(SCENARIO_KINDS)}",
    "duration": "s", "vehicle": "a preset name or a vehicle file (null: the paper's carrier)",
    "driver": "the estimator driving the admittance", "measurement_noise": "true or false",
    "com_shift_ramp": "s", "vary": f"a mapping of perturbations ({', '.join(PERTURBATIONS)}) to ranges",
}
STUDY_KEYS = ("name", "scenario", "duration", "vehicle", "driver", "measurement_noise", "com_shift_ramp")


def parse_vary(text: str) -> dict[str, float]:
    """``mass=0.1,inertia=0.2,...`` -> {perturbation: range}; ValueError naming a malformed or unknown item."""
    out: dict[str, float] = {}
    for item in (part.strip() for part in text.split(",") if part.strip()):
        name, sep, value = item.partition("=")
        if not sep or name.strip() not in PERTURBATIONS:
            raise ValueError(f"--vary: {item!r} is not NAME=VALUE with NAME one of {', '.join(PERTURBATIONS)}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--vary: {item!r}: {value!r} is not a number") from None
    return out


def study_from_mapping(data: Mapping, vary: Mapping | None = None) -> StudyConfig:
    """A StudyConfig from a study file's mapping (STUDY_KEYS; ``vary`` inside it or given)."""
    vary = dict(data.get("vary") or {}) if vary is None else dict(vary)
    unknown = sorted(str(k) for k in vary if k not in PERTURBATIONS)
    if unknown:
        raise ValueError(f"field 'vary': unknown perturbation(s) {unknown}; known: {', '.join(PERTURBATIONS)}")
    return StudyConfig(**{k: data[k] for k in STUDY_KEYS if k in data}, **vary)


def available_studies() -> list[str]:
    """Names of the studies shipped in the package's studies/ (files <name>.yaml)."""
    return sorted(p.name[:-5] for p in resources.files(__package__).joinpath("studies").iterdir()
                  if p.name.endswith(".yaml"))


def load_study(name_or_path: str | Path) -> tuple[StudyConfig, dict]:
    """(StudyConfig, {runs, seed, estimators} given in the file) from a shipped study's name (available_studies) or a
    YAML study file (fields: STUDY_FILE_FIELDS). Errors name the file and the field."""
    path = Path(name_or_path)
    if str(name_or_path) in available_studies():
        path = Path(str(resources.files(__package__).joinpath("studies", f"{name_or_path}.yaml")))
    try:
        data = read_mapping(path, STUDY_FILE_FIELDS)
        if data.get("vary") is not None and not isinstance(data["vary"], dict):
            raise ValueError(f"field 'vary': expected {STUDY_FILE_FIELDS['vary']}, got {data['vary']!r}")
        estimators = data.get("estimators")
        if estimators is not None and not (isinstance(estimators, list)
                                           and all(isinstance(e, str) for e in estimators)):
            raise ValueError(f"field 'estimators': expected {STUDY_FILE_FIELDS['estimators']}, got {estimators!r}")
        for key in ("runs", "seed"):
            if key in data and (isinstance(data[key], bool) or not isinstance(data[key], int)):
                raise ValueError(f"field {key!r}: expected {STUDY_FILE_FIELDS[key]}, got {data[key]!r}")
        study = study_from_mapping(data)
        return study, {k: data[k] for k in ("runs", "seed", "estimators") if k in data}
    except (TypeError, ValueError) as err:
        raise ValueError(f"study file {str(path)!r}: {err}") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="agno-batch", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--study", default=None, help="a study: a name of the package's studies/ (robustness) or "
                        "a YAML study file; the "
                        "options below override its runs, seed, estimators, scenario, vehicle, duration, driver")
    source.add_argument("--vary", default=None, help="perturbation ranges NAME=VALUE,... with NAME one of "
                        f"{', '.join(PERTURBATIONS)} (units: study.StudyConfig)")
    parser.add_argument("--runs", type=int, default=None, help="number of runs (default: the file's, else 20)")
    parser.add_argument("--estimators", default=None, help="comma-separated estimators (default: the file's, else "
                        f"{','.join(DEFAULT_ESTIMATORS)})")
    parser.add_argument("--seed", type=int, default=None, help="study seed (default: the file's, else 0)")
    parser.add_argument("--scenario", choices=SCENARIO_KINDS, default=None, help="paper70 or random pushes")
    parser.add_argument("--vehicle", default=None, help="vehicle preset or file (default: the paper's carrier)")
    parser.add_argument("--duration", type=float, default=None, help="run length, s (default 70)")
    parser.add_argument("--driver", default=None, help="estimator driving the admittance (default agno)")
    parser.add_argument("--no-noise", action="store_true", help="no measurement noise")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (1: in this process)")
    parser.add_argument("--engine", choices=ENGINES, default="local")
    parser.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help=f"runs per task (default {DEFAULT_CHUNK})")
    parser.add_argument("--scheduler", default=None, help="dask scheduler address (tcp://127.0.0.1:PORT); "
                        "default: a LocalCluster of --workers processes started here")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures and the worst run")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        if args.study is not None:
            study, given = load_study(args.study)
        else:
            study, given = StudyConfig(name="cli"), {}
            if args.vary:
                study = study_from_mapping({"name": "cli"}, parse_vary(args.vary))
        overrides = {k: getattr(args, k) for k in ("scenario", "vehicle", "duration", "driver")
                     if getattr(args, k) is not None}
        if args.no_noise:
            overrides["measurement_noise"] = False
        study = dataclasses.replace(study, **overrides)
        runs = args.runs if args.runs is not None else given.get("runs", 20)
        seed = args.seed if args.seed is not None else given.get("seed", 0)
        estimators = ([n for n in args.estimators.split(",") if n] if args.estimators is not None
                      else given.get("estimators", list(DEFAULT_ESTIMATORS)))
        if args.scheduler is not None:
            check_loopback(args.scheduler)
        result = run_batch(study, runs, estimators, seed, workers=args.workers, engine=args.engine,
                           scheduler=args.scheduler, progress=not args.no_progress, chunk=args.chunk)
    except ValueError as err:
        parser.error(str(err))
    summary = write_outputs(result, args.out, figures=not args.no_figures)
    print(format_aggregate(summary), end="")
    print(f"wall {result.wall:.1f} s for {result.simulated:g} s simulated ({result.simulated / result.wall:.1f}x real "
          f"time, engine {result.engine}, {result.workers} worker(s)); wrote {args.out}/rows.csv, aggregate.json, "
          "aggregate.md" + ("" if args.no_figures else ", figures and worst_run/"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
