"""Scenarios: obstacles, start region, goal (light source and axis) and goal line of a task.

A ``Scenario`` is a plain frozen object in world units; the named ones are built by
``get_scenario(name, d_u)`` in units of d_u, so ``parallel_env(scenario="fig7", d_u=2)`` is
fig7 scaled by 2. Users may pass their own ``Scenario`` to ``parallel_env(scenario=...)``: it
is used as given, whatever ``d_u`` (``Scenario.scaled(d_u)`` scales one explicitly).

The goal (paper §5) is a stationary light source. With ``goal_point`` set it is a point,
and each robot i senses its own direction G_i = unit(goal_point − p_i), so robots far apart
see different directions. With ``goal_point`` None the source is at infinity and every
robot senses the same direction ``goal_dir``. Either way ``goal_dir`` is the scenario's
axis G: the goal line {p : p·G = goal_offset}, the metrics ``goal_progress`` and
``arrival_fraction``, the ``frame="goal"`` orientation and the world's ``state()`` use it,
never G_i. See docs/goal.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from swarm_env.checks import as_float, as_pair, did_you_mean, real_array
from swarm_env.obstacles import Obstacle, ObstacleField, Patrol

Box = tuple[float, float, float, float]

# The named scenarios put their light source on their axis, this many d_u beyond the goal
# line: goal_point = goal_dir·(goal_offset + LIGHT_SOURCE_BEYOND_GOAL_LINE·d_u) (the paper's
# "upper center point", §5; ``light_source_point``). The one place the distance is set
# (docs/goal.md); ``Scenario.at_infinity()`` or the env's ``goal="direction"`` drop it.
# 60 d_u (the source ~100 d_u from the start: "located at a long distance", §5) was chosen
# over 10 by measurement (docs/controller.md §12): at 10 the swarm reaches the source within
# 700 steps and the common drift presses it into a heap (0 robots with six at d_u).
LIGHT_SOURCE_BEYOND_GOAL_LINE = 60.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """A flocking task.

    Attributes:
        name: a short name, shown in renders and logs.
        obstacles: polygon obstacles, static or moving (``Obstacle``).
        start_center: centre of the start region (world frame).
        start_area_per_robot: the start region is a square of side sqrt(N * this), so the
            initial density does not depend on N.
        goal_dir: the scenario's axis G (normalised on construction): the direction of
            the goal line's normal, of the metrics ``goal_progress`` and
            ``arrival_fraction``, of the ``frame="goal"`` orientation and of ``state()``;
            and, when ``goal_point`` is None, the direction every robot senses (the light
            source at infinity).
        goal_offset: the goal line is {p : p·G = goal_offset}.
        bounds: xmin, xmax, ymin, ymax of the area to draw (None: fit robots and obstacles).
        min_start_spacing: start positions are at least this far apart (distinct robots).
        description: a sentence for logs and docs (not compared).
        goal_point: the light source as a point (world frame), or None (at infinity along
            ``goal_dir``). When set, each robot i senses G_i = unit(goal_point − p_i) (a
            robot within 1e-9·d_u of the point senses ``goal_dir``), and the reward's
            ``goal_progress`` pays the move along G_i. ``at_infinity()`` drops it.
    """

    name: str
    obstacles: tuple[Obstacle, ...] = ()
    start_center: tuple[float, float] = (0.0, 0.0)
    start_area_per_robot: float = 1.0
    goal_dir: tuple[float, float] = (0.0, 1.0)
    goal_offset: float = 40.0
    bounds: Box | None = None
    min_start_spacing: float = 0.3
    description: str = field(default="", compare=False)
    goal_point: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"scenario name must be a non-empty string, got {self.name!r}")
        where = f"scenario {self.name!r}: "
        obstacles = tuple(self.obstacles)
        for k, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise ValueError(
                    f"{where}obstacles[{k}] must be a swarm_env.obstacles.Obstacle, "
                    f"got {type(ob).__name__}"
                )
        put = object.__setattr__
        put(self, "obstacles", obstacles)
        gx, gy = as_pair(f"{where}goal_dir", self.goal_dir)
        norm = math.hypot(gx, gy)
        if norm == 0:
            raise ValueError(f"{where}goal_dir must be a finite nonzero 2-vector")
        put(self, "goal_dir", (gx / norm, gy / norm))
        put(self, "start_center", as_pair(f"{where}start_center", self.start_center))
        for name in ("start_area_per_robot", "min_start_spacing"):
            put(self, name, as_float(where + name, getattr(self, name), gt=0))
        if self.min_start_spacing**2 > 0.5 * self.start_area_per_robot:
            raise ValueError(
                f"{where}min_start_spacing {self.min_start_spacing} is too large for "
                f"start_area_per_robot {self.start_area_per_robot}"
            )
        put(self, "goal_offset", as_float(where + "goal_offset", self.goal_offset))
        if self.bounds is not None:
            put(self, "bounds", _as_box(where + "bounds", self.bounds))
        if self.goal_point is not None:
            put(self, "goal_point", as_pair(f"{where}goal_point", self.goal_point))

    @property
    def goal(self) -> np.ndarray:
        """The axis G as a (2,) float64 array."""
        return np.array(self.goal_dir)

    @property
    def light_source(self) -> np.ndarray | None:
        """``goal_point`` as a (2,) float64 array, or None (the source at infinity)."""
        return None if self.goal_point is None else np.array(self.goal_point)

    def at_infinity(self) -> Scenario:
        """The same scenario with its light source at infinity along ``goal_dir``
        (``goal_point`` None): every robot senses the one direction G, as before goal
        points existed."""
        return self.with_goal_point(None)

    def with_goal_point(self, point: Sequence[float] | np.ndarray | None) -> Scenario:
        """The same scenario with ``goal_point`` = ``point`` (world frame; None: at
        infinity), validated again."""
        return Scenario(
            name=self.name,
            obstacles=self.obstacles,
            start_center=self.start_center,
            start_area_per_robot=self.start_area_per_robot,
            goal_dir=self.goal_dir,
            goal_offset=self.goal_offset,
            bounds=self.bounds,
            min_start_spacing=self.min_start_spacing,
            description=self.description,
            goal_point=cast("tuple[float, float] | None", point),  # validated by as_pair
        )

    def start_box(self, n_robots: int) -> Box:
        """The square start region for ``n_robots``: xmin, xmax, ymin, ymax."""
        half = 0.5 * math.sqrt(n_robots * self.start_area_per_robot)
        cx, cy = self.start_center
        return (cx - half, cx + half, cy - half, cy + half)

    def extent(self, n_robots: int) -> float:
        """The largest |coordinate| of the task with ``n_robots``: over the obstacles (at
        both ends of their patrols), the start box, the goal line's offset, the goal point
        and ``bounds``."""
        values = [abs(v) for v in self.start_box(n_robots)]
        values.append(abs(self.goal_offset))
        if self.goal_point is not None:
            values += [abs(v) for v in self.goal_point]
        if self.bounds is not None:
            values += [abs(v) for v in self.bounds]
        for ob in self.obstacles:
            ends = [(0.0, 0.0)] if ob.motion is None else [ob.motion.start, ob.motion.end]
            for end in ends:
                values.append(float(np.max(np.abs(ob.vertices + np.asarray(end)))))
        return max(values)

    def scaled(self, factor: float) -> Scenario:
        """The same task with every length multiplied by ``factor`` > 0: obstacles and their
        patrols (speed included), start centre and spacing, start area (by factor²), goal
        offset, goal point and bounds. ``get_scenario(name, d_u)`` equals
        ``get_scenario(name).scaled(d_u)``."""
        s = as_float("factor", factor, gt=0)
        obstacles = []
        for ob in self.obstacles:
            motion = None
            if ob.motion is not None:
                m = ob.motion
                start, end = (m.start[0] * s, m.start[1] * s), (m.end[0] * s, m.end[1] * s)
                motion = Patrol(start, end, m.speed * s)
            obstacles.append(Obstacle(ob.vertices * s, motion))
        cx, cy = self.start_center
        return Scenario(
            name=self.name,
            obstacles=tuple(obstacles),
            start_center=(cx * s, cy * s),
            start_area_per_robot=self.start_area_per_robot * s * s,
            goal_dir=self.goal_dir,
            goal_offset=self.goal_offset * s,
            bounds=None if self.bounds is None else _box_times(self.bounds, s),
            min_start_spacing=self.min_start_spacing * s,
            description=self.description,
            goal_point=None if self.goal_point is None else _pair_times(self.goal_point, s),
        )

    def transformed(self, angle: float = 0.0, offset: Sequence[float] = (0.0, 0.0)) -> Scenario:
        """The same task rotated by ``angle`` (radians, about the origin) and then translated.

        Used to check that the world and the controller have no preferred frame. The goal
        point is moved like a position, the axis G is rotated. The start region stays a
        square aligned with the axes (its centre is moved), so only start positions passed
        explicitly are transformed exactly.
        """
        c, s = math.cos(angle), math.sin(angle)
        rot = np.array([[c, -s], [s, c]])
        off = np.asarray(offset, dtype=float)

        def tf(p: np.ndarray) -> np.ndarray:
            return np.asarray(p, dtype=float) @ rot.T + off

        obstacles = []
        for ob in self.obstacles:
            motion = None
            if ob.motion is not None:
                motion = Patrol(
                    tuple(tf(np.array(ob.motion.start)) - off),
                    tuple(tf(np.array(ob.motion.end)) - off),
                    ob.motion.speed,
                )
            obstacles.append(Obstacle(tf(ob.vertices), motion))
        g = tf(np.array(self.goal_dir)) - off
        center = tf(np.array(self.start_center))
        point = None
        if self.goal_point is not None:
            q = tf(np.array(self.goal_point))
            point = (float(q[0]), float(q[1]))
        # p·G' = (R p + o)·(R G) = p·G + o·RG, so the goal line moves by o·G'.
        return Scenario(
            name=self.name,
            obstacles=tuple(obstacles),
            start_center=(float(center[0]), float(center[1])),
            start_area_per_robot=self.start_area_per_robot,
            goal_dir=(float(g[0]), float(g[1])),
            goal_offset=self.goal_offset + float(off @ g),
            bounds=None,
            min_start_spacing=self.min_start_spacing,
            description=self.description,
            goal_point=point,
        )

    def _key(self) -> tuple[Any, ...]:
        return (
            self.name,
            self.obstacles,
            self.start_center,
            self.start_area_per_robot,
            self.goal_dir,
            self.goal_offset,
            self.bounds,
            self.min_start_spacing,
            self.goal_point,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through __init__ so validation runs again on unpickling.
        return (
            Scenario,
            (
                self.name,
                self.obstacles,
                self.start_center,
                self.start_area_per_robot,
                self.goal_dir,
                self.goal_offset,
                self.bounds,
                self.min_start_spacing,
                self.description,
                self.goal_point,
            ),
        )


def _as_box(name: str, value: object) -> Box:
    """``value`` as (xmin, xmax, ymin, ymax), finite, with xmin < xmax and ymin < ymax."""
    arr = real_array(value)
    if arr is None or arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(
            f"{name} must be four finite numbers (xmin, xmax, ymin, ymax), got {value!r}"
        )
    x0, x1, y0, y1 = (float(v) for v in arr)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"{name} must have xmin < xmax and ymin < ymax, got {value!r}")
    return (x0, x1, y0, y1)


def _box_times(box: Box, s: float) -> Box:
    return (box[0] * s, box[1] * s, box[2] * s, box[3] * s)


def _pair_times(pair: tuple[float, float], s: float) -> tuple[float, float]:
    return (pair[0] * s, pair[1] * s)


def light_source_point(
    goal_dir: tuple[float, float], goal_offset_du: float, d_u: float = 1.0
) -> tuple[float, float]:
    """The named scenarios' light source, the paper's "upper center point" (§5): on the
    axis ``goal_dir`` (a unit vector), ``LIGHT_SOURCE_BEYOND_GOAL_LINE`` d_u beyond the goal
    line at ``goal_offset_du`` d_u. Multiplied by ``d_u`` last, so that
    ``get_scenario(name, d_u) == get_scenario(name).scaled(d_u)`` holds exactly."""
    k = goal_offset_du + LIGHT_SOURCE_BEYOND_GOAL_LINE
    return (goal_dir[0] * k * d_u, goal_dir[1] * k * d_u)


def _poly(points: Sequence[tuple[float, float]], s: float = 1.0) -> Obstacle:
    return Obstacle(np.array(points, dtype=float) * s)


def open_field(d_u: float = 1.0) -> Scenario:
    """No obstacles: the swarm forms its lattice and travels toward the light source."""
    return Scenario(
        name="open",
        goal_offset=40.0 * d_u,
        goal_point=light_source_point((0.0, 1.0), 40.0, d_u),
        start_area_per_robot=d_u**2,
        min_start_spacing=0.3 * d_u,
        bounds=(-15 * d_u, 15 * d_u, -8 * d_u, 45 * d_u),
        description="no obstacles; goal line 40 d_u ahead",
    )


def fig7(d_u: float = 1.0) -> Scenario:
    """Static polygons between start and goal, after the paper's Fig. 7.

    A wide central obstacle (8 d_u across) stands in the way of a ~10 d_u-wide swarm of 100
    robots, flanked by two walls, so the swarm must split into two groups through 5 d_u-wide
    passages; a second row of two obstacles splits the groups again and leaves a wide centre
    gap where they can merge; the goal line lies behind them, and the light source
    ``LIGHT_SOURCE_BEYOND_GOAL_LINE`` d_u beyond it on the axis (the paper's "upper center
    point"). The start square is centred 4 d_u behind the origin, so the swarm has room to
    form its lattice before it sees the first obstacle.
    """
    s = d_u
    obstacles = (
        _poly([(-4, 10), (-2.5, 8.5), (2.5, 8.5), (4, 10), (4, 13), (-4, 13)], s),  # centre
        Obstacle.rectangle(-15 * s, -9 * s, 8 * s, 15 * s),  # left wall
        Obstacle.rectangle(9 * s, 15 * s, 8 * s, 15 * s),  # right wall
        _poly([(-9, 19), (-7, 18), (-5, 19.5), (-6, 22), (-8.5, 22)], s),  # second row, left
        _poly([(9, 19), (7, 18), (5, 19.5), (6, 22), (8.5, 22)], s),  # second row, right
    )
    return Scenario(
        name="fig7",
        obstacles=obstacles,
        start_center=(0.0, -4.0 * s),
        goal_offset=34.0 * s,
        goal_point=light_source_point((0.0, 1.0), 34.0, s),
        start_area_per_robot=d_u**2,
        min_start_spacing=0.3 * d_u,
        bounds=(-18 * s, 18 * s, -12 * s, 38 * s),
        description="static obstacles that split a 100-robot swarm and let it merge again",
    )


def fig9(d_u: float = 1.0) -> Scenario:
    """One obstacle that keeps moving across the swarm's way, after the paper's Fig. 9."""
    s = d_u
    mover = Obstacle(
        np.array([[-2.0, 10.0], [2.0, 10.0], [2.0, 13.0], [-2.0, 13.0]]) * s,
        motion=Patrol(start=(-9.0 * s, 0.0), end=(9.0 * s, 0.0), speed=0.03 * s),
    )
    return Scenario(
        name="fig9",
        obstacles=(mover,),
        start_center=(0.0, -4.0 * s),
        goal_offset=28.0 * s,
        goal_point=light_source_point((0.0, 1.0), 28.0, s),
        start_area_per_robot=d_u**2,
        min_start_spacing=0.3 * d_u,
        bounds=(-15 * s, 15 * s, -12 * s, 32 * s),
        description="a 4x3 d_u block patrolling across the way at 0.03 d_u per step",
    )


def corridor(d_u: float = 1.0) -> Scenario:
    """A narrow passage: two walls leave a gap of 3 d_u that the swarm must thread."""
    s = d_u
    return Scenario(
        name="corridor",
        obstacles=(
            Obstacle.rectangle(-20 * s, -1.5 * s, 10 * s, 13 * s),
            Obstacle.rectangle(1.5 * s, 20 * s, 10 * s, 13 * s),
        ),
        start_center=(0.0, -4.0 * s),
        goal_offset=24.0 * s,
        goal_point=light_source_point((0.0, 1.0), 24.0, s),
        start_area_per_robot=d_u**2,
        min_start_spacing=0.3 * d_u,
        bounds=(-15 * s, 15 * s, -12 * s, 28 * s),
        description="walls with a 3 d_u gap, 3 d_u deep",
    )


SCENARIOS: dict[str, Callable[[float], Scenario]] = {
    "open": open_field,
    "fig7": fig7,
    "fig9": fig9,
    "corridor": corridor,
}
_BUILTIN_SCENARIOS = frozenset(SCENARIOS)


def register_scenario(name: str, factory: Callable[[float], Scenario]) -> None:
    """Add a named scenario: ``factory(d_u) -> Scenario``, in units of ``d_u``. Every reader
    of ``SCENARIOS`` then knows it (``flocking_v0.parallel_env(scenario=name)``, the
    harness, the leaderboard's plan). A name already taken is a ``ValueError``; the factory
    is called once here (at ``d_u`` = 1) so that a broken one fails now."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a scenario name must be a non-empty string, got {name!r}")
    if name in SCENARIOS:
        raise ValueError(f"a scenario {name!r} is already registered: choose another name")
    if not callable(factory):
        raise ValueError(f"scenario {name!r}: factory must be callable(d_u) -> Scenario")
    made = factory(1.0)
    if not isinstance(made, Scenario):
        raise ValueError(
            f"scenario {name!r}: factory(1.0) gave {type(made).__name__}, not a Scenario"
        )
    SCENARIOS[name] = factory


def unregister_scenario(name: str) -> None:
    """Remove a scenario added by ``register_scenario`` (a built-in one is a ``ValueError``)."""
    scenario_name(name)
    if name in _BUILTIN_SCENARIOS:
        raise ValueError(f"{name!r} is a built-in scenario and cannot be removed")
    del SCENARIOS[name]


@contextmanager
def registered_scenario(name: str, factory: Callable[[float], Scenario]) -> Iterator[str]:
    """``register_scenario`` for the length of a ``with`` block (tests)."""
    register_scenario(name, factory)
    try:
        yield name
    finally:
        unregister_scenario(name)


def scenario_name(name: object, what: str = "scenario") -> str:
    """``name`` if it names a scenario of ``SCENARIOS``, else ``ValueError`` with the closest
    name (``what`` names the input in the message). The one check of a scenario name, for
    the env and every command."""
    if isinstance(name, str) and name in SCENARIOS:
        return name
    hint = did_you_mean(name, SCENARIOS) if isinstance(name, str) else ""
    raise ValueError(f"{what}: unknown scenario {name!r}{hint}; known: {list(SCENARIOS)}")


def get_scenario(scenario: str | Scenario, d_u: float = 1.0) -> Scenario:
    """A ``Scenario`` by name (in units of ``d_u``), or the given one unchanged."""
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, str):
        raise ValueError(
            f"scenario must be a Scenario or one of {tuple(SCENARIOS)}, got {scenario!r}"
        )
    if scenario not in SCENARIOS:
        raise ValueError(
            f"scenario must be a Scenario or one of {tuple(SCENARIOS)}, got {scenario!r}"
            f"{did_you_mean(scenario, SCENARIOS)}"
        )
    return SCENARIOS[scenario](as_float("d_u", d_u, gt=0))


def sample_start_positions(
    scenario: Scenario,
    n_robots: int,
    rng: np.random.Generator,
    max_rounds: int = 200,
    obstacle_field: ObstacleField | None = None,
) -> np.ndarray:
    """Distinct start positions, uniform in the start square, outside every obstacle.

    Rejection in batches (no loop over robots): each round draws candidates for the missing
    robots and keeps those at least ``min_start_spacing`` from every robot kept so far.
    ``obstacle_field`` may pass the scenario's obstacles already built as a field at step 0 (the
    world does, to save building one per episode).
    """
    from scipy.spatial import cKDTree

    x0, x1, y0, y1 = scenario.start_box(n_robots)
    spacing = scenario.min_start_spacing
    field_ = ObstacleField(scenario.obstacles) if obstacle_field is None else obstacle_field
    kept = np.empty((0, 2))
    for _ in range(max_rounds):
        need = n_robots - len(kept)
        if need == 0:
            return kept
        cand = np.column_stack([rng.uniform(x0, x1, need), rng.uniform(y0, y1, need)])
        cand = cand[~field_.contains(cand)]
        if len(kept):
            d, _ = cKDTree(kept).query(cand, k=1)
            cand = cand[d >= spacing]
        if len(cand) > 1:
            # Among the new candidates keep a greedy subset that is spaced out too: drop the
            # later one of each close pair.
            pairs = cKDTree(cand).query_pairs(spacing, output_type="ndarray")
            drop = np.zeros(len(cand), dtype=bool)
            drop[pairs.max(axis=1)] = True
            cand = cand[~drop]
        kept = np.concatenate([kept, cand[:need]])
    raise ValueError(
        f"could not place {n_robots} distinct robots in the start region of scenario "
        f"{scenario.name!r} (obstacles overlap it, or it is too small)"
    )
