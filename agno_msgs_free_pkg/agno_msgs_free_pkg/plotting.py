"""Figures of a run, after the paper's Figs. 3-5: 3-D path with human-force arrows, wrench estimates, errors.

The only module of the core that imports matplotlib. It uses the object-oriented API
(:class:`matplotlib.figure.Figure` + ``savefig``), never pyplot, so it needs no display, sets no global
backend and is safe under ``MPLBACKEND=Agg``.

Conventions: time in s; positions in the world ENU frame (m); wrench channels ``CHANNELS`` are the
world-frame force (N) and the torque about world z (N m).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

CHANNELS = ("fx", "fy", "fz", "mz")  # N, N, N, N m (world frame; mz = torque about world z)
_YLABELS = ("$f_x$ [N]", "$f_y$ [N]", "$f_z$ [N]", "$m_z$ [N m]")
_UNITS = ("N", "N", "N", "N m")
_DPI = 120
_ARROW_MIN_FORCE = 0.05  # N; below this (or 2 % of the peak) the person is not pushing, no arrow
_MIN_HALF_SPAN = 0.5  # N or N m; y-axis cap floor for a (near-)constant true channel
_ARROW_MAX_FRACTION = 0.2  # longest arrow as a fraction of the path's largest extent

Phases = Sequence[tuple[float, float, str]]


def write_figures(
    t: np.ndarray,
    position: np.ndarray,
    truth: np.ndarray,
    estimates: Mapping[str, np.ndarray],
    out_dir: Path,
    *,
    arrow_every: float = 2.0,
    phases: Phases = (),
) -> list[Path]:
    """Write ``path_3d.png``, ``wrench_estimates.png`` and ``wrench_errors.png`` to ``out_dir``.

    t: (N,) sample times (s), finite and non-decreasing. position: (N, 3) CoM position, world ENU (m).
    truth: (N, 4) true wrench [fx, fy, fz (world, N), mz (about world z, N m)], finite.
    estimates: estimator name -> (N, 4) estimate of the same channels; non-finite samples are shown as
    gaps and left out of the RMSE. arrow_every: time between force arrows on the path (s).
    phases: (start s, end s, label) spans shaded on the time-series figures.
    Returns the written paths. Raises ValueError on inconsistent shapes or values.
    """
    t, position, truth, est = _validate(t, position, truth, estimates, arrow_every, phases)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colours = _colours(list(est))
    paths = [out_dir / "path_3d.png", out_dir / "wrench_estimates.png", out_dir / "wrench_errors.png"]
    figures = [
        _path_figure(t, position, truth, arrow_every),
        _estimates_figure(t, truth, est, colours, phases),
        _errors_figure(t, truth, est, colours, phases),
    ]
    for fig, path in zip(figures, paths):
        fig.savefig(path, dpi=_DPI)
    return paths


def rmse(error: np.ndarray) -> float:
    """Root-mean-square of the finite samples of ``error`` (same unit as ``error``); NaN if there are none."""
    e = np.asarray(error, dtype=float)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def _validate(t, position, truth, estimates, arrow_every, phases):
    t = np.asarray(t, dtype=float)
    position = np.asarray(position, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    n = t.size
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ValueError("t must be finite and non-decreasing")
    if t[-1] <= t[0]:
        raise ValueError(f"t must span a positive duration, got [{t[0]}, {t[-1]}] s")
    if position.shape != (n, 3):
        raise ValueError(f"position must have shape ({n}, 3) to match t, got {position.shape}")
    if truth.shape != (n, len(CHANNELS)):
        raise ValueError(f"truth must have shape ({n}, {len(CHANNELS)}) {CHANNELS}, got {truth.shape}")
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(truth))):
        raise ValueError("position and truth must be finite (only estimates may contain NaN/inf)")
    if not (np.isfinite(arrow_every) and arrow_every > 0):
        raise ValueError(f"arrow_every must be a finite time > 0 s, got {arrow_every}")
    est: dict[str, np.ndarray] = {}
    for name, value in estimates.items():
        value = np.asarray(value, dtype=float)
        if value.shape != (n, len(CHANNELS)):
            raise ValueError(f"estimate {name!r} must have shape ({n}, {len(CHANNELS)}), got {value.shape}")
        est[str(name)] = np.where(np.isfinite(value), value, np.nan)  # inf would break autoscaling
    for phase in phases:
        well_formed = len(phase) == 3 and isinstance(phase[2], str)
        if not (well_formed and np.isfinite(phase[0]) and np.isfinite(phase[1]) and phase[0] < phase[1]):
            raise ValueError(f"each phase must be (start s, end s, label) with start < end, got {phase!r}")
    return t, position, truth, est


def _colours(names: list[str]) -> dict[str, str]:
    # tab10 without its grey, so no estimator can be mistaken for the black truth line
    cycle = [c for i, c in enumerate(matplotlib.colormaps["tab10"].colors) if i != 7]
    return {name: matplotlib.colors.to_hex(cycle[i % len(cycle)]) for i, name in enumerate(names)}


def _arrow_indices(t: np.ndarray, every: float) -> np.ndarray:
    marks = np.arange(t[0], t[-1] + 1e-9, every)
    return np.unique(np.clip(np.searchsorted(t, marks), 0, t.size - 1))


def _path_figure(t: np.ndarray, position: np.ndarray, truth: np.ndarray, arrow_every: float) -> Figure:
    fig = Figure(figsize=(7.5, 6.0))
    # no constrained layout: it clips the 3-D z label; the zoom below leaves room for it instead
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=0.95)
    ax = fig.add_subplot(projection="3d")
    x, y, z = position.T
    ax.plot(x, y, z, color="tab:blue", lw=1.5, label="CoM path")
    ax.scatter(*position[0], color="tab:green", s=40, marker="o", label="start", depthshade=False)
    ax.scatter(*position[-1], color="tab:red", s=50, marker="s", label="end", depthshade=False)

    force = truth[:, :3]
    magnitude = np.linalg.norm(force, axis=1)
    extent = max(float(np.ptp(position, axis=0).max()), 1.0)
    peak = float(magnitude.max())
    idx = _arrow_indices(t, arrow_every)
    idx = idx[magnitude[idx] > max(_ARROW_MIN_FORCE, 0.02 * peak)]
    tips = position
    if idx.size and peak > 0:
        scale = _nice_floor(_ARROW_MAX_FRACTION * extent / peak)  # m per N
        vec = force[idx] * scale
        ax.quiver(*position[idx].T, *vec.T, color="tab:orange", lw=1.3, arrow_length_ratio=0.25,
                  label=f"true force every {arrow_every:g} s\n(arrow length: 1 N = {scale:g} m)")
        tips = np.vstack([position, position[idx] + vec])
    _equal_aspect(ax, tips)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"Payload CoM path (world ENU), {t[-1] - t[0]:.3g} s", fontsize=10)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    return fig


def _nice_floor(x: float) -> float:
    """Largest 1, 2 or 5 times a power of ten not above ``x`` (> 0), so the arrow scale reads cleanly."""
    power = 10.0 ** np.floor(np.log10(x))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * power <= x * (1 + 1e-12)) * power)


def _equal_aspect(ax, points: np.ndarray) -> None:
    """Axis limits around ``points`` (world m) with a box aspect close to true metres."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    span = np.maximum(hi - lo, 1e-6)
    # keep metres comparable across axes, but never squash a flat axis to nothing
    span = np.maximum(span, max(0.2 * span.max(), 0.5)) * 1.1
    ax.set_xlim(centre[0] - span[0] / 2, centre[0] + span[0] / 2)
    ax.set_ylim(centre[1] - span[1] / 2, centre[1] + span[1] / 2)
    ax.set_zlim(centre[2] - span[2] / 2, centre[2] + span[2] / 2)
    ax.set_box_aspect(tuple(span / span.max()), zoom=0.9)


# Flight phases (phases.FLIGHT_PHASES) shaded by kind: airborne clear (it is what is scored), the ground greyer.
_FLIGHT_SHADE = {"airborne": 0.0, "on_ground": 0.18, "disarmed": 0.32}


def _time_axes(t: np.ndarray, phases: Phases, title: str) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(10, 8.5), layout="constrained")
    axes = fig.subplots(len(CHANNELS), 1, sharex=True, squeeze=False)[:, 0]
    for i, ax in enumerate(axes):
        ax.set_ylabel(_YLABELS[i])
        ax.grid(True, lw=0.4, alpha=0.5)
        for k, (start, end, label) in enumerate(phases):  # scenario phases alternate, flight phases by kind
            alpha = _FLIGHT_SHADE.get(label, 0.12 if k % 2 == 0 else 0.22)
            ax.axvspan(start, end, color="0.5", alpha=alpha, lw=0)
            mid = (start + end) / 2
            if i == 0 and t[0] <= mid <= t[-1]:
                ax.text(mid, 1.01, label, transform=blended_transform_factory(ax.transData, ax.transAxes),
                        ha="center", va="bottom", fontsize=7)
    axes[-1].set_xlim(t[0], t[-1])
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    return fig, axes


def _bounded_ylim(ax, series: list[np.ndarray], centre: float, half: float, note_xy: tuple[float, float]) -> None:
    """Cap the y range at ``centre +- half`` (channel unit) when data leave it, so one diverging estimator
    does not flatten the others; a note marks the clipped axis."""
    finite = [s[np.isfinite(s)] for s in series]
    finite = [s for s in finite if s.size]
    if not finite:
        return
    lo = min(float(np.min(s)) for s in finite)
    hi = max(float(np.max(s)) for s in finite)
    if centre - half <= lo and hi <= centre + half:
        return  # nothing extreme: matplotlib's own autoscale shows everything
    lo, hi = max(lo, centre - half), min(hi, centre + half)
    pad = 0.05 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)
    ax.text(*note_xy, "some samples off-scale", transform=ax.transAxes, ha="left" if note_xy[0] > 1 else "right",
            va="bottom", fontsize=7, color="0.35")


def _truth_band(truth: np.ndarray) -> tuple[float, float]:
    """Centre and half-span of one true channel (its unit), floored so a near-zero channel keeps a usable axis."""
    lo, hi = float(np.min(truth)), float(np.max(truth))
    return (lo + hi) / 2, max((hi - lo) / 2, _MIN_HALF_SPAN)


def _estimates_figure(t, truth, est, colours, phases) -> Figure:
    fig, axes = _time_axes(t, phases, "External wrench: true vs estimated")
    for i, ax in enumerate(axes):
        # first-named estimator on top; truth dashed above all so close estimates stay visible underneath
        for k, (name, value) in enumerate(est.items()):
            ax.plot(t, value[:, i], color=colours[name], lw=1.0, alpha=0.9, label=name, zorder=3 - k / (len(est) + 1))
        ax.plot(t, truth[:, i], color="black", lw=1.2, ls="--", label="true", zorder=4)
        centre, half = _truth_band(truth[:, i])
        # estimates may overshoot the true signal by twice its own span before the axis stops following them
        _bounded_ylim(ax, [v[:, i] for v in est.values()], centre, 3 * half, note_xy=(0.995, 0.03))
    handles, labels = axes[0].get_legend_handles_labels()
    order = [len(labels) - 1, *range(len(labels) - 1)]  # "true" first
    fig.legend([handles[j] for j in order], [labels[j] for j in order], loc="outside lower center",
               ncol=len(labels), fontsize=8, frameon=False)
    return fig


def _errors_figure(t, truth, est, colours, phases) -> Figure:
    fig, axes = _time_axes(t, phases, "Wrench estimation error (estimate - true)")
    for i, ax in enumerate(axes):
        ax.axhline(0.0, color="black", lw=0.8)
        errors = []
        for k, (name, value) in enumerate(est.items()):
            err = value[:, i] - truth[:, i]
            errors.append(err)
            bad = float(np.mean(~np.isfinite(err)))
            note = f", {100 * bad:.3g}% non-finite" if bad > 0 else ""
            value_rmse = f"{rmse(err):.3g} {_UNITS[i]}" if bad < 1 else "n/a"
            ax.plot(t, err, color=colours[name], lw=1.0, alpha=0.9, zorder=3 - k / (len(est) + 1),
                    label=f"{name} (RMSE {value_rmse}{note})")
        # an error larger than the signal's own half-span is failure; past that, the axis stops following it
        _bounded_ylim(ax, errors, 0.0, _truth_band(truth[:, i])[1], note_xy=(1.01, 0.0))
        if est:
            # outside the axes: the legend carries per-channel numbers and must not hide the traces
            ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False)
    return fig


def write_flight_figures(t: np.ndarray, estimates: Mapping[str, np.ndarray], u: np.ndarray, eta: np.ndarray,
                         out_dir: Path, *, phases: Phases = ()) -> list[Path]:
    """A log without truth: ``wrench_estimates.png`` (each estimate's CHANNELS, flight phases shaded) and
    ``input_attitude.png`` (u = [T (N), tau (N m, body)] and the attitude phi, theta, psi (deg) beneath, same
    phases). t (N,) s; estimates name -> (N, 4); u (N, 4); eta (N, 6). Non-finite samples show as gaps."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colours = _colours(list(estimates))
    fig, axes = _time_axes(t, phases, "External wrench estimated (no truth in this log)")
    for i, ax in enumerate(axes):
        for k, (name, value) in enumerate(estimates.items()):
            ax.plot(t, value[:, i], color=colours[name], lw=1.0, alpha=0.9, label=name,
                    zorder=3 - k / (len(estimates) + 1))
    if estimates:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=len(estimates),
                   fontsize=8, frameon=False)
    paths = [out_dir / "wrench_estimates.png", out_dir / "input_attitude.png"]
    fig.savefig(paths[0], dpi=_DPI)
    fig, axes = _time_axes(t, phases, "Input and attitude")
    for ax, values, labels, unit in ((axes[0], u[:, :1], ("T",), "N"), (axes[1], u[:, 1:], ("tau_x", "tau_y",
                                     "tau_z"), "N m"), (axes[2], np.degrees(eta[:, 3:5]), ("phi", "theta"), "deg"),
                                     (axes[3], np.degrees(eta[:, 5:]), ("psi",), "deg")):
        for j, label in enumerate(labels):
            ax.plot(t, values[:, j], lw=1.0, label=label)
        ax.set_ylabel(unit)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False)
    fig.savefig(paths[1], dpi=_DPI)
    return paths


def write_batch_figures(rows: Sequence[Mapping[str, float]], names: Sequence[str],
                        varied: Mapping[str, Sequence[str]], title: str, out_dir: Path) -> list[Path]:
    """A Monte-Carlo batch (agno_msgs_free_pkg.batch): ``boxplots.png``, each channel's RMSE per estimator (rows'
    ``rmse_<name>_<channel>``, whiskers p1-p99), and ``rmse_vs_<perturbation>.png``: each RMSE against each column of
    the perturbation (``varied``: perturbation -> its columns in the rows). Non-finite RMSEs are left out."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colours = _colours(list(names))
    fig = Figure(figsize=(4 * len(CHANNELS), 4), layout="constrained")
    for ax, c, unit in zip(fig.subplots(1, len(CHANNELS)), CHANNELS, _UNITS):
        data = [np.array([v for v in (row[f"rmse_{n}_{c}"] for row in rows) if np.isfinite(v)]) for n in names]
        ax.boxplot(data, tick_labels=list(names), whis=(1, 99))
        ax.set_title(f"RMSE {c} [{unit}]")
        ax.tick_params(axis="x", labelrotation=30)
    fig.suptitle(f"{title} (whiskers p1-p99)")
    written = [out_dir / "boxplots.png"]
    fig.savefig(written[-1], dpi=110)
    for perturbation, columns in varied.items():
        fig = Figure(figsize=(4 * len(CHANNELS), 3 * len(columns)), layout="constrained")
        axes = fig.subplots(len(columns), len(CHANNELS), squeeze=False)
        for i, column in enumerate(columns):
            x = np.array([row[column] for row in rows], dtype=float)
            for j, (c, unit) in enumerate(zip(CHANNELS, _UNITS)):
                for n in names:
                    axes[i, j].scatter(x, [row[f"rmse_{n}_{c}"] for row in rows], s=8, alpha=0.6, color=colours[n],
                                       label=n)
                axes[i, j].set_xlabel(column)
                axes[i, j].set_ylabel(f"RMSE {c} [{unit}]")
        axes[0, 0].legend(fontsize="small")
        fig.suptitle(f"{title}: RMSE against {perturbation}")
        written.append(out_dir / f"rmse_vs_{perturbation}.png")
        fig.savefig(written[-1], dpi=110)
    return written
