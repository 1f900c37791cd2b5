"""Human-push scenarios (as data) and the measurement-noise model.

A scenario is a table of keyframes (t [s], f_x, f_y, f_z [N, world ENU], m_z [N m, about world z]),
linearly interpolated: a level is two keyframes with the same values, a push onset is a short ramp.
Built in: ``SCENARIOS``; seeded random paper70-like tables: :func:`random_pushes` (within :class:`PushBounds`);
from a YAML file: :func:`load_scenario`, in this shape::

    name: side_push                  # optional (default: the file name without extension)
    keyframes:                       # required: [t, f_x, f_y, f_z, m_z]; t from 0 s, increasing
      - [0.0, 0.0, 0.0, 0.0, 0.0]
      - [1.0, 2.0, 0.0, 0.0, 0.0]
      - [5.0, 2.0, 0.0, 0.0, 0.0]
    phases:                          # optional: [t_start, t_end, label], shaded in the figures
      - [1.0, 5.0, side push]
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# paper70: the paper's 70-s run (Sec. V, Fig. 5) gives only its phases; this profile has them (erratum 16):
#   rapid start 0-2 s, direction reversals 8-12 s, bidirectional motion 32-36 s,
#   coupled force-torque 43-56 s; plus vertical pushes and releases in between.
PAPER70_KEYFRAMES: tuple[tuple[float, float, float, float, float], ...] = (
    # t     fx     fy     fz     mz
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (0.3, 0.0, 0.0, 0.0, 0.0),
    (0.8, 3.0, 0.0, 0.0, 0.0),     # rapid start
    (4.0, 3.0, 0.0, 0.0, 0.0),
    (5.0, 1.5, 1.5, 0.0, 0.0),
    (8.0, 1.5, 1.5, 0.0, 0.0),
    (8.6, -3.0, 1.5, 0.0, 0.0),    # reversal in x
    (10.0, -3.0, 1.5, 0.0, 0.0),
    (10.6, 2.0, 1.5, 0.0, 0.0),    # reversal back
    (11.0, 2.0, 1.5, 0.0, 0.0),
    (11.5, 2.0, -1.5, 0.0, 0.0),   # reversal in y
    (12.5, 2.0, -1.5, 0.0, 0.0),
    (13.0, 0.0, 0.0, 0.0, 0.0),    # release
    (15.0, 0.0, 0.0, 0.0, 0.0),
    (15.8, 0.0, 0.0, 2.0, 0.0),    # lift
    (18.0, 0.0, 0.0, 2.0, 0.0),
    (19.0, 0.0, 0.0, 0.0, 0.0),
    (20.0, 0.0, 0.0, 0.0, 0.0),
    (21.0, 0.0, 2.0, 0.0, 0.0),
    (25.0, 0.0, 2.0, 0.0, 0.0),
    (26.0, -2.0, 0.5, 0.0, 0.0),
    (30.0, -2.0, 0.5, 0.0, 0.0),
    (31.0, 0.0, 0.0, 0.0, 0.0),
    (32.0, 0.0, 0.0, 0.0, 0.0),
    (32.4, 2.5, -2.0, 0.0, 0.0),   # bidirectional: x and y reverse together, twice
    (33.4, 2.5, -2.0, 0.0, 0.0),
    (34.0, -2.5, 2.0, 0.0, 0.0),
    (35.0, -2.5, 2.0, 0.0, 0.0),
    (35.6, 2.5, -2.0, 0.0, 0.0),
    (36.0, 2.5, -2.0, 0.0, 0.0),
    (36.8, 0.0, 0.0, 0.0, 0.0),
    (38.0, 0.0, 0.0, 0.0, 0.0),
    (38.8, 0.0, 0.0, -1.5, 0.0),   # push down
    (41.0, 0.0, 0.0, -1.5, 0.0),
    (42.0, 0.0, 0.0, 0.0, 0.0),
    (43.0, 0.0, 0.0, 0.0, 0.0),
    (43.8, 2.0, 0.0, 0.0, 0.4),    # coupled force-torque
    (46.5, 2.0, 0.0, 0.0, 0.4),
    (47.5, 0.0, 1.5, 0.0, -0.4),
    (50.5, 0.0, 1.5, 0.0, -0.4),
    (51.5, -2.0, 0.0, 1.0, 0.3),
    (54.5, -2.0, 0.0, 1.0, 0.3),
    (56.0, 0.0, 0.0, 0.0, 0.0),
    (58.0, 0.0, 0.0, 0.0, 0.0),
    (59.0, 0.0, -1.0, 0.0, 0.0),
    (63.0, 0.0, -1.0, 0.0, 0.0),
    (64.0, 0.0, 0.0, 0.0, 0.0),
    (70.0, 0.0, 0.0, 0.0, 0.0),
)

PAPER70_PHASES: tuple[tuple[float, float, str], ...] = (
    (0.0, 2.0, "rapid start"),
    (8.0, 12.0, "reversals"),
    (32.0, 36.0, "bidirectional"),
    (43.0, 56.0, "coupled force-torque"),
)


@dataclass(frozen=True)
class Scenario:
    """A timed human-wrench profile; ``wrench(t)`` is the plant's HumanWrench (world frame)."""

    name: str
    keyframes: tuple[tuple[float, float, float, float, float], ...]
    phases: tuple[tuple[float, float, str], ...] = ()

    def __post_init__(self) -> None:
        table = np.asarray(self.keyframes, dtype=float)
        if table.ndim != 2 or table.shape[1] != 5 or len(table) < 2:
            raise ValueError(f"scenario {self.name!r}: field 'keyframes': expected at least two rows "
                             f"{KEYFRAME_ROW}, got an array of shape {table.shape}")
        times = table[:, 0].tolist()
        for i, row in enumerate(table.tolist()):
            if not all(math.isfinite(v) for v in row):
                what = "values must be finite"
            elif i == 0 and row[0] != 0:
                what = "the first keyframe must be at t = 0 s"
            elif i and row[0] <= times[i - 1]:
                what = f"t = {row[0]:g} s is not after the previous keyframe's {times[i - 1]:g} s"
            else:
                continue
            raise ValueError(f"scenario {self.name!r}: field 'keyframes[{i}]': {what}, got {row}")
        for i, (start, end, _label) in enumerate(self.phases):
            if not start < end:
                raise ValueError(f"scenario {self.name!r}: field 'phases[{i}]': need t_start < t_end, "
                                 f"got {start}, {end}")
        object.__setattr__(self, "_table", table)

    @property
    def duration(self) -> float:
        return float(self._table[-1, 0])

    def wrench(self, t: float) -> np.ndarray:
        """[f_x, f_y, f_z, 0, 0, m_z] at time t (s): world force (N) and world torque (N m)."""
        out = np.empty(6)
        _kernels().push(*self.push_table, float(t), out)
        return out

    @functools.cached_property
    def push_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The keyframes as scenario_kernels.push takes them: times (n,) and rows [f_x, f_y, f_z, m_z] (n, 4) (built
        at the first push; loop_kernels.run reads them too)."""
        return np.ascontiguousarray(self._table[:, 0]), np.ascontiguousarray(self._table[:, 1:])

    def scaled(self, force: float, torque: float, name: str | None = None) -> Scenario:
        """The same profile with the forces times ``force`` and the torque times ``torque`` (> 0): paper70's pushes
        carried over to another vehicle (e.g. by its weight and yaw-torque authority relative to the carrier)."""
        if not (force > 0 and torque > 0 and math.isfinite(force + torque)):
            raise ValueError(f"Scenario.scaled: factors must be finite and > 0, got {force}, {torque}")
        rows = tuple((t, fx * force, fy * force, fz * force, mz * torque) for t, fx, fy, fz, mz in self.keyframes)
        return Scenario(name or f"{self.name}_scaled", rows, self.phases)

    def shortened(self, duration: float) -> Scenario:
        """The same profile cut at ``duration`` s (for quick tests)."""
        table = self._table
        keep = [tuple(row) for row in table if row[0] < duration]
        last = (duration, *(np.interp(duration, table[:, 0], table[:, i]) for i in range(1, 5)))
        return Scenario(f"{self.name}[:{duration:g}s]", tuple(keep) + (tuple(float(v) for v in last),),
                        tuple(p for p in self.phases if p[0] < duration))


@functools.cache
def _kernels():
    """The compiled push (scenario_kernels), imported and loaded when the first scenario is built (~0.01 s with
    numba's cache, ~1 s on a fresh install, which compiles it)."""
    from . import scenario_kernels
    scenario_kernels.warm_up()
    return scenario_kernels


HUMAN_MARGIN = 1.5
"""random_pushes' default bounds are paper70's extremes times this: pushes a little beyond the profile the paper
flew, still a hand's (a few newtons, rising within tenths of a second)."""


@dataclass(frozen=True)
class PushBounds:
    """Limits of a random push table: per-axis |f_x|, |f_y|, |f_z| (N) and |f| (N, world), |m_z| (N m), how fast the
    force and the torque may change (|df/dt| N/s, |dm_z/dt| N m/s, over every ramp) and the shortest ramp (s).
    :meth:`paper70` derives them from PAPER70_KEYFRAMES (default: HUMAN_MARGIN times its extremes; the shortest ramp
    is half of its shortest, 0.4 s: a hand can rise within 0.2 s)."""

    force: tuple[float, float, float]
    force_norm: float
    torque: float
    force_rate: float
    torque_rate: float
    min_ramp: float

    def __post_init__(self) -> None:
        values = (*self.force, self.force_norm, self.torque, self.force_rate, self.torque_rate, self.min_ramp)
        if len(self.force) != 3 or not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"PushBounds: every bound must be finite and > 0, got {self}")

    @classmethod
    def paper70(cls, margin: float = HUMAN_MARGIN) -> PushBounds:
        table = np.asarray(PAPER70_KEYFRAMES)
        step = np.diff(table, axis=0)
        moving = np.any(step[:, 1:] != 0, axis=1)
        rates = np.abs(step[moving, 1:]) / step[moving, :1]
        def clean(x) -> float:  # keyframe times in binary: 32.4 - 32.0 is 0.39999999999999858
            return round(float(x), 9)

        return cls(force=tuple(clean(margin * v) for v in np.abs(table[:, 1:4]).max(axis=0)),
                   force_norm=clean(margin * np.linalg.norm(table[:, 1:4], axis=1).max()),
                   torque=clean(margin * np.abs(table[:, 4]).max()),
                   force_rate=clean(margin * np.linalg.norm(rates[:, :3], axis=1).max()),
                   torque_rate=clean(margin * rates[:, 3].max()),
                   min_ramp=clean(step[moving, 0].min() / 2))


PUSH_KINDS = ("step", "ramp", "reversal", "burst")
"""random_pushes' segments: step (1-2 force axes, a fast onset), ramp (one force axis, a slow 1.5-3 s rise),
reversal (a level, then its opposite: the current level if there is one), burst (coupled force-torque: force on
1-2 horizontal axes with m_z, then a release)."""


def random_pushes(rng: np.random.Generator, duration: float = 70.0, bounds: PushBounds | None = None,
                  name: str = "random") -> Scenario:
    """A seeded paper70-like keyframe table of ``duration`` s (>= 2): a quiet start (0.3-1 s), then PUSH_KINDS
    segments chosen at random (levels held 0.5-4 s, a reversal's 0.5-1.5 s), after each one a release to zero half
    the time (then 0.5-3 s quiet), and a quiet tail (the last min(2, duration / 5) s). Every level and ramp keeps
    ``bounds`` (default PushBounds.paper70()): levels are uniform within the per-axis bounds, scaled down into
    |f| <= force_norm; a ramp lasts at least min_ramp and long enough for the rate bounds. Each segment is a phase
    labelled with its kind."""
    if not (math.isfinite(duration) and duration >= 2.0):
        raise ValueError(f"random_pushes: duration must be finite and >= 2 s, got {duration}")
    b = PushBounds.paper70() if bounds is None else bounds
    zero = (0.0, 0.0, 0.0, 0.0)
    end = duration - min(2.0, duration / 5)
    t = float(rng.uniform(0.3, 1.0))
    rows, phases, level, release = [(0.0, *zero), (t, *zero)], [], zero, 0.0

    def draw_level(axes: int, horizontal: bool, torque: bool) -> tuple[float, ...]:
        chosen = rng.choice(2 if horizontal else 3, size=axes, replace=False).tolist()
        f = [float(rng.uniform(-b.force[i], b.force[i])) if i in chosen else 0.0 for i in range(3)]
        norm = math.sqrt(sum(v * v for v in f))
        if norm > b.force_norm:
            f = [v * b.force_norm / norm for v in f]
        return (*f, float(rng.uniform(-b.torque, b.torque)) if torque else 0.0)

    def ramp(old: tuple[float, ...], new: tuple[float, ...], low: float, high: float) -> float:
        df = math.sqrt(sum((x - y) ** 2 for x, y in zip(new[:3], old[:3])))
        return max(b.min_ramp, df / b.force_rate, abs(new[3] - old[3]) / b.torque_rate, float(rng.uniform(low, high)))

    def targets(kind: str) -> list[tuple[tuple[float, ...], tuple[float, float], float]]:
        """(level, ramp range s, longest hold s; 0 = not held) in order."""
        fast = (b.min_ramp, max(b.min_ramp, 0.4))
        if kind == "step":
            return [(draw_level(int(rng.integers(1, 3)), False, False), fast, 4.0)]
        if kind == "ramp":
            return [(draw_level(1, False, False), (1.5, 3.0), 2.0)]
        if kind == "reversal":
            first = [] if any(level[:3]) else [(draw_level(int(rng.integers(1, 3)), True, False), fast, 1.5)]
            reverse = first[0][0] if first else level
            return first + [(tuple(-v for v in reverse), (0.4, 0.8), 1.5)]
        return [(draw_level(int(rng.integers(1, 3)), True, True), (0.4, 1.0), 3.0), (zero, (0.4, 1.0), 0.0)]

    while True:
        kind = PUSH_KINDS[int(rng.integers(len(PUSH_KINDS)))]
        segment, t_end, current = [], t, level
        for target, (low, high), hold in targets(kind):
            t_end += ramp(current, target, low, high)
            segment.append((t_end, *target))
            if hold:
                t_end += float(rng.uniform(0.5, hold))
                segment.append((t_end, *target))
            current = target
        next_release = 0.0 if current == zero else ramp(current, zero, 0.4, 1.0)
        if t_end + next_release > end:  # the segment and its release must end before the quiet tail
            break
        rows.extend(segment)
        phases.append((t, t_end, kind))
        t, level, release = t_end, current, next_release
        if level != zero and rng.random() < 0.5:
            t += release
            rows.append((t, *zero))
            level, quiet = zero, min(float(rng.uniform(0.5, 3.0)), end - t)
            if quiet > 0:
                t += quiet
                rows.append((t, *zero))
    if level != zero:
        rows.append((t + release, *zero))
    rows.append((duration, *zero))
    return Scenario(name, tuple(rows), tuple(phases))


SCENARIOS: dict[str, Scenario] = {
    "paper70": Scenario("paper70", PAPER70_KEYFRAMES, PAPER70_PHASES),
    "hover": Scenario("hover", ((0.0, 0.0, 0.0, 0.0, 0.0), (10.0, 0.0, 0.0, 0.0, 0.0))),
}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; available: {', '.join(SCENARIOS)}") from None


KEYFRAME_ROW = "[t (s), f_x, f_y, f_z (N, world), m_z (N m, world z)]"
_FIELDS = {"name": "a string (optional)", "keyframes": f"rows {KEYFRAME_ROW}",
           "phases": "rows [t_start (s), t_end (s), label] (optional)"}


def _numbers(field: str, row, size: int, expected: str) -> tuple[float, ...]:
    if not (isinstance(row, list) and len(row) == size
            and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in row)):
        raise ValueError(f"field {field!r}: expected {size} numbers {expected}, got {row!r}")
    return tuple(float(v) for v in row)


def read_mapping(path: Path, fields: dict[str, str]) -> dict:
    """The YAML mapping in ``path`` whose keys are all among ``fields`` (name -> what it holds); ValueError with
    the reason (unreadable, not YAML with the line and column, not a mapping, unknown fields and what is expected)."""
    import yaml  # PyYAML only when a file is loaded: the built-in scenarios need no parser

    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"cannot read it ({err.strerror})") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ValueError(f"not valid YAML{where}: {getattr(err, 'problem', None) or err}") from None
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise ValueError(f"expected a mapping with the fields {', '.join(fields)}, got {got}")
    unknown = sorted(str(k) for k in data if k not in fields)
    if unknown:
        raise ValueError(f"unknown field(s) {unknown}; expected: " + "; ".join(f"{k}: {v}" for k, v in fields.items()))
    return data


def load_scenario(path: str | Path) -> Scenario:
    """The scenario in the YAML file ``path`` (shape: the module docstring). Raises ValueError naming the
    file, the field (e.g. ``keyframes[3]``) and what was expected."""
    path = Path(path)
    try:
        data = read_mapping(path, _FIELDS)
        if "keyframes" not in data:
            raise ValueError(f"missing field 'keyframes': expected {_FIELDS['keyframes']}")
        name = data.get("name", path.stem)
        if not isinstance(name, str) or not name:
            raise ValueError(f"field 'name': expected a non-empty string, got {name!r}")
        rows, phases = data["keyframes"], data.get("phases", [])
        for field, value in (("keyframes", rows), ("phases", phases)):
            if not isinstance(value, list):
                raise ValueError(f"field {field!r}: expected a list of {_FIELDS[field]}, got {value!r}")
        keyframes = tuple(_numbers(f"keyframes[{i}]", row, 5, KEYFRAME_ROW) for i, row in enumerate(rows))
        spans = []
        for i, row in enumerate(phases):
            if not (isinstance(row, list) and len(row) == 3 and isinstance(row[2], str)):
                raise ValueError(f"field 'phases[{i}]': expected [t_start (s), t_end (s), label], got {row!r}")
            spans.append((*_numbers(f"phases[{i}]", row[:2], 2, "[t_start (s), t_end (s)]"), row[2]))
        return Scenario(name, keyframes, tuple(spans))
    except ValueError as err:
        raise ValueError(f"scenario file {str(path)!r}: {err}") from None


@dataclass(frozen=True)
class MeasurementNoise:
    """White Gaussian noise on the measurements (motion-capture-like, ERRATA "Measurement noise"):
    position (m), attitude (rad, on each ZXY angle), linear velocity (m/s), Euler rates (rad/s)."""

    position: float = 0.003
    attitude: float = 0.003
    velocity: float = 0.02
    euler_rate: float = 0.01

    def __post_init__(self) -> None:
        if not all(np.isfinite(v) and v >= 0 for v in self.sigmas()):
            raise ValueError(f"MeasurementNoise: sigmas must be finite and >= 0, got {self}")
        object.__setattr__(self, "_sigmas", self.sigmas())  # sample() runs every step: no np.repeat there

    def sigmas(self) -> np.ndarray:
        """Standard deviations of [eta (6), eta_dot (6)]."""
        return np.repeat([self.position, self.attitude, self.velocity, self.euler_rate], 3)

    def sample(self, eta: np.ndarray, eta_dot: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Noisy copies of (eta, eta_dot); draws 12 normals from rng."""
        return add_noise(eta, eta_dot, rng.standard_normal(12), self._sigmas)


def add_noise(eta: np.ndarray, eta_dot: np.ndarray, normals: np.ndarray,
              sigmas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eta, eta_dot) plus standard normals (12,) scaled by sigmas (12,) (loop_kernels.run has the same)."""
    noise = normals * sigmas
    return eta + noise[:6], eta_dot + noise[6:]
