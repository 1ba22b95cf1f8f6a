"""Parameters of the flocking world: one frozen, validated dataclass.

Names follow Lee & Chong (2008): ``d_u`` is the uniform distance, ``sensing_radius`` is the
sensing boundary SB, ``d_v`` is the distance of the virtual point p_v (paper §4.1, §5).
Every value is checked in ``__post_init__``; a bad value raises ``ValueError`` naming the
parameter and what is allowed. Derived values are properties, never stored twice.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

ACTIVATIONS = ("synchronous", "asynchronous")
FRAMES = ("goal", "random")
RENDER_MODES = ("human", "rgb_array")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see ``swarm_env.rewards``); 0 switches a term off.

    Attributes:
        distance_matrix: weight of the Distance-Matrix shaping term (paper eq. 1).
        goal_progress: weight of the progress along the goal direction.
        obstacle_contact: weight of the penalty per obstacle contact.
        safety: weight of the penalty for a robot closer than ``safety_distance``.
        isolation: weight of the penalty for seeing no robot within SB.
    """

    distance_matrix: float = 1.0
    goal_progress: float = 1.0
    obstacle_contact: float = 1.0
    safety: float = 1.0
    isolation: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"reward weight {f.name!r} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"reward weight {f.name!r} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_any(cls, value: RewardWeights | dict[str, float] | None) -> RewardWeights:
        """Build from a ``RewardWeights``, a dict of some weights (others default), or None."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            names = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ValueError(
                    f"reward_weights: unknown term(s) {unknown}; allowed: {sorted(names)}"
                )
            return cls(**value)
        raise ValueError(
            f"reward_weights must be a RewardWeights, a dict or None, got {type(value).__name__}"
        )


@dataclass(frozen=True)
class ObservationLayout:
    """Where each part of a robot's observation lies in its flat float32 vector.

    All quantities are in the robot's own frame (see ``FlockingParams.frame``); lengths are
    in world units (d_u = 1 by default).

    | slice            | size | content                                                  |
    |------------------|------|----------------------------------------------------------|
    | ``goal``         | 2    | unit goal direction G                                    |
    | ``neighbors``    | 2K   | (x, y) of the K nearest robots within SB, nearest first; |
    |                  |      | zeros in unused slots                                    |
    | ``neighbor_mask``| K    | 1 where the slot holds a robot, else 0                   |
    | ``lidar``        | L    | range to the nearest obstacle along ray k (angle 2πk/L   |
    |                  |      | from the frame's x axis, counter-clockwise); SB if none  |
    """

    n_neighbors: int
    n_lidar_rays: int

    @property
    def goal(self) -> slice:
        return slice(0, 2)

    @property
    def neighbors(self) -> slice:
        return slice(2, 2 + 2 * self.n_neighbors)

    @property
    def neighbor_mask(self) -> slice:
        start = 2 + 2 * self.n_neighbors
        return slice(start, start + self.n_neighbors)

    @property
    def lidar(self) -> slice:
        start = 2 + 3 * self.n_neighbors
        return slice(start, start + self.n_lidar_rays)

    @property
    def size(self) -> int:
        return 2 + 3 * self.n_neighbors + self.n_lidar_rays

    def as_dict(self) -> dict[str, slice]:
        return {
            "goal": self.goal,
            "neighbors": self.neighbors,
            "neighbor_mask": self.neighbor_mask,
            "lidar": self.lidar,
        }


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class FlockingParams:
    """All parameters of the flocking world and its environment.

    Attributes:
        n_robots: number of robots N (>= 1).
        d_u: the uniform distance d_u of the lattice (paper §2), > 0.
        sensing_radius: the sensing boundary SB (paper §2); default 3.5·d_u (paper §5).
        d_v: distance of the virtual point p_v (paper §4.1); default 1.2·d_u (paper §5).
        max_step: the motion bound per step (v_max·dt) in world units; an action of norm 1
            moves a robot this far. Default 0.1·d_u.
        dt: seconds per step, used only to label time axes (Fig. 8 is in seconds).
        max_cycles: steps per episode before truncation.
        scenario: a scenario name (``swarm_env.scenarios.SCENARIOS``) or a ``Scenario``.
        activation: ``"synchronous"`` (every robot moves every step) or ``"asynchronous"``
            (each robot is active with probability ``activation_prob`` per step).
        activation_prob: probability that a robot is active in a step (asynchronous only).
        frame: ``"goal"`` (each robot's x axis points along the goal direction) or
            ``"random"`` (each robot's frame is rotated by its own random angle, drawn at
            reset: no common compass).
        n_neighbors: K, the number of nearest visible robots in the observation.
        n_lidar_rays: L, the number of lidar rays in the observation.
        safety_distance: robots closer than this are penalised (reward) and counted.
        du_tolerance: δ, a pair is "at d_u" when |dist - d_u| <= δ·d_u (metrics).
        reward_weights: weights of the reward terms (a ``RewardWeights`` or a dict).
        render_mode: None, ``"human"`` or ``"rgb_array"``.
    """

    n_robots: int = 100
    d_u: float = 1.0
    # None means "the paper's default in units of d_u", filled in by __post_init__.
    sensing_radius: float = None  # type: ignore[assignment]
    d_v: float = None  # type: ignore[assignment]
    max_step: float = None  # type: ignore[assignment]
    dt: float = 0.1
    max_cycles: int = 1000
    scenario: Any = "fig7"
    activation: str = "synchronous"
    activation_prob: float = 0.5
    frame: str = "goal"
    n_neighbors: int = 16
    n_lidar_rays: int = 32
    safety_distance: float = None  # type: ignore[assignment]
    du_tolerance: float = 0.1
    reward_weights: Any = field(default_factory=RewardWeights)
    render_mode: str | None = None

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ValueError(f"{name} must be {allowed}, got {getattr(self, name)!r}")

        def positive(name: str) -> None:
            v = getattr(self, name)
            check(name, _is_number(v) and math.isfinite(v) and v > 0, "a finite number > 0")
            object.__setattr__(self, name, float(v))

        check("n_robots", _is_int(self.n_robots) and self.n_robots >= 1, "an int >= 1")
        positive("d_u")
        # Defaults in units of d_u, as the paper states them (§5).
        for name, factor in (
            ("sensing_radius", 3.5),
            ("d_v", 1.2),
            ("max_step", 0.1),
            ("safety_distance", 0.5),
        ):
            if getattr(self, name) is None:
                object.__setattr__(self, name, factor * self.d_u)
            positive(name)
        positive("dt")
        check("max_cycles", _is_int(self.max_cycles) and self.max_cycles >= 1, "an int >= 1")
        check("activation", self.activation in ACTIVATIONS, f"one of {ACTIVATIONS}")
        check(
            "activation_prob",
            _is_number(self.activation_prob) and 0 < self.activation_prob <= 1,
            "a number in (0, 1]",
        )
        object.__setattr__(self, "activation_prob", float(self.activation_prob))
        check("frame", self.frame in FRAMES, f"one of {FRAMES}")
        check("n_neighbors", _is_int(self.n_neighbors) and self.n_neighbors >= 2, "an int >= 2")
        check("n_lidar_rays", _is_int(self.n_lidar_rays) and self.n_lidar_rays >= 4, "an int >= 4")
        check(
            "du_tolerance",
            _is_number(self.du_tolerance) and 0 < self.du_tolerance < 0.5,
            "a number in (0, 0.5)",
        )
        check(
            "render_mode",
            self.render_mode is None or self.render_mode in RENDER_MODES,
            f"None or one of {RENDER_MODES}",
        )
        object.__setattr__(self, "reward_weights", RewardWeights.from_any(self.reward_weights))
        # Imported here: scenarios imports this module for nothing, but keeps params light.
        from swarm_env.scenarios import Scenario, get_scenario

        if not isinstance(self.scenario, Scenario):
            object.__setattr__(self, "scenario", get_scenario(self.scenario))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> FlockingParams:
        """Build from keyword arguments; an unknown keyword raises ``TypeError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise TypeError(f"unknown parameter(s) {unknown}; allowed: {sorted(names)}")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> FlockingParams:
        """A copy with some fields changed (validated again)."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise TypeError(f"unknown parameter(s) {unknown}; allowed: {sorted(names)}")
        return dataclasses.replace(self, **changes)

    # ---- derived values -------------------------------------------------------------------
    @property
    def layout(self) -> ObservationLayout:
        return ObservationLayout(self.n_neighbors, self.n_lidar_rays)

    @property
    def obs_dim(self) -> int:
        return self.layout.size

    @property
    def d_r(self) -> float:
        """Circumradius of the equilateral triangle of side d_u: d_u/√3 (paper §3)."""
        return self.d_u / math.sqrt(3.0)

    @property
    def link_distance(self) -> float:
        """Longest lattice link, (1+√3)/2·d_u: midway between d_u and the next lattice
        distance √3·d_u (DESIGN.md, metrics)."""
        return 0.5 * (1.0 + math.sqrt(3.0)) * self.d_u
