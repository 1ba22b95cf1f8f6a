"""Parameters of the flocking world: one frozen, validated dataclass.

Names follow Lee & Chong (2008): ``d_u`` is the uniform distance, ``sensing_radius`` is the
sensing boundary SB, ``d_v`` is the distance of the virtual point p_v (paper §4.1, §5).
Every value is checked on construction with ``swarm_env.checks``; a bad value raises
``ValueError`` naming the parameter and what is allowed, an unknown keyword ``TypeError``
with the closest known one. Derived values are properties, never stored twice.

Bounds. Every parameter is bounded to what the float64 world and the float32 observations
can carry, so that no accepted value gives inf or NaN: lengths are within ``[1e-6, 1e6]``
(``d_u``) and within ``[1e-3, 1e3]·d_u`` (the other lengths), so squared lengths stay far
inside float64 and observations far inside float32; reward weights are at most ``1e6``;
the scenario's extent, explicit start positions and the farthest a robot can travel in an
episode (``max_cycles·max_step``) are each within ``1e9·d_u`` (``coordinate_limit``), so
no coordinate exceeds ``2e9·d_u``, where float64 still resolves ``5e-7·d_u``, far below
the motion margin ``1e-3·d_u``. The
memory a world would need (``estimated_bytes``) must fit ``memory_limit()``.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, cast

from swarm_env.checks import (
    as_choice,
    as_float,
    as_int,
    as_pair,
    check_known,
    did_you_mean,
    is_real,
)
from swarm_env.scenarios import SCENARIOS, Scenario, get_scenario

ACTIVATIONS = ("synchronous", "asynchronous")
FRAMES = ("goal", "random")
RENDER_MODES = ("human", "rgb_array")
FAILED_ROBOTS = ("obstacle", "vanish")
# Bounds of the robustness options (see FlockingParams): a relative range noise of 1 is a
# reading as uncertain as it is long; a bearing noise of π radians knows no direction; an
# action noise of 10 (in units of max_step, before the clip) is all noise.
OBS_NOISE_RANGE_MAX = 1.0
OBS_NOISE_BEARING_MAX = math.pi
ACTION_NOISE_MAX = 10.0

# d_u in [D_U_MIN, D_U_MAX]: d_u² and d_u⁻² stay normal float64 numbers with room to spare
# (the reward divides by d_u², metrics square lengths of up to coordinate_limit).
D_U_MIN, D_U_MAX = 1e-6, 1e6
# The other lengths (SB, d_v, max_step, safety_distance) within these multiples of d_u.
LENGTH_MIN_DU, LENGTH_MAX_DU = 1e-3, 1e3
# Each reward weight at most this: the reward, at most 7 weights in magnitude, stays a
# well-scaled float32 (what SB3's buffers store).
WEIGHT_MAX = 1e6
# Everything the world places or moves stays within ±COORDINATE_LIMIT_DU·d_u.
COORDINATE_LIMIT_DU = 1e9
# Caps on K and L: an observation of 2 + 3K + L floats per robot stays a practical policy
# input, and 4096 rays (0.09° apart) resolve far more than obstacle edges need.
MAX_NEIGHBORS = 4096
# n_neighbors="all": K = N − 1, every other robot (those within SB fill the slots).
NEIGHBORS_ALL = "all"
MAX_LIDAR_RAYS = 4096
# A cap on N that no memory could hold anyway (10^9 robots need terabytes), so that every
# later check computes with ordinary numbers.
MAX_ROBOTS = 10**9
# Defaults of the lengths in units of d_u, as the paper states them (§5).
LENGTH_DEFAULTS_DU = {"sensing_radius": 3.5, "d_v": 1.2, "max_step": 0.1, "safety_distance": 0.5}
# The environment variable that overrides memory_limit() (a number of bytes).
MEMORY_LIMIT_ENV = "SWARM_ENV_MEMORY_LIMIT"

# Memory model of one world and its PettingZoo env at its peak (a step: observations,
# neighbour arrays, reward terms, the per-agent dicts), in bytes. Calibrated on the growth
# of peak RSS over construction, reset, three steps and metrics() of FlockingEnv (fig7,
# fig9 and open, N = 1,000 .. 100,000, K = 16 and 64, L = 32 and 256, both frames): the
# model is within 2 % below and 8 % above what was measured in every case.
_BYTES_PER_ROBOT = 800  # positions, displacements, per-agent names, spaces and dicts
_BYTES_PER_ROBOT_NEIGHBOR = 120  # neighbour indices, distances, offsets, reward triangle
_BYTES_PER_ROBOT_RAY = 16  # lidar slots of the observation and the lidar's temporaries
_BYTES_PER_ROBOT_RAY_RANDOM = 16  # frame="random": each robot's own (L, 2) ray directions
# obs_noise: its float64 temporaries, counted from the code (sensing._noisy_offsets and the
# lidar's noise), not measured: 9 arrays per neighbour slot, 3 and a mask per ray.
_BYTES_PER_ROBOT_NEIGHBOR_NOISE = 72
_BYTES_PER_ROBOT_RAY_NOISE = 25
_BYTES_PER_EDGE = 400  # the obstacle field's per-edge arrays
_BYTES_PER_EDGE_RAY = 8  # the lidar's table of ray-edge denominators


def memory_limit() -> int | None:
    """The most memory (bytes) a world may be estimated to need: the value of the
    environment variable ``SWARM_ENV_MEMORY_LIMIT`` if set, else the machine's physical
    memory; None (no check) where neither is known."""
    text = os.environ.get(MEMORY_LIMIT_ENV)
    if text is not None:
        return _memory_limit_of(text)
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def _memory_limit_of(text: str) -> int:
    """The value of ``SWARM_ENV_MEMORY_LIMIT``: a finite number of bytes >= 1 (``8e9``,
    ``8000000000``), as an int; else ``ValueError`` naming the variable. ``inf``, ``nan``,
    ``1e400`` (inf as a float), zero, negatives, an empty value and words are refused: a
    limit that no world, or every world, passes is a mistake, not a setting."""
    allowed = "a number of bytes, finite and >= 1 (e.g. 8e9; unset it for the physical memory)"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 1):
        raise ValueError(f"{MEMORY_LIMIT_ENV} must be {allowed}, got {text!r}")
    return int(value)


def _gigabytes(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_memory(need: int, what: str, estimate: str) -> None:
    """``ValueError`` if ``need`` bytes exceed ``memory_limit()``: "<what> would need about
    X GB (<estimate>), more than the limit of Y GB (...)". The one wording of the memory
    rule, for one world, several worlds (the VecEnv) and a training run."""
    limit = memory_limit()
    if limit is not None and need > limit:
        raise ValueError(
            f"{what} would need about {_gigabytes(need)} ({estimate}), more than the limit "
            f"of {_gigabytes(limit)} (physical memory, or {MEMORY_LIMIT_ENV})"
        )


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see ``swarm_env.rewards``); 0 switches a term off.

    Every weight is a number in [0, 1e6] (NumPy scalars are accepted); it is stored as a
    Python float.

    Attributes:
        distance_matrix: weight of the Distance-Matrix shaping term (paper eq. 1).
        goal_progress: weight of the progress along the goal direction.
        obstacle_contact: weight of the penalty per obstacle contact.
        safety: weight of the penalty for a robot closer than ``safety_distance``.
        isolation: weight of the penalty for seeing no robot within SB.
        swarm: weight of the penalty for a robot outside its world's largest swarm (0, the
            default: off, and not computed).
    """

    distance_matrix: float = 1.0
    goal_progress: float = 1.0
    obstacle_contact: float = 1.0
    safety: float = 1.0
    isolation: float = 1.0
    swarm: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = as_float(f"reward_weights.{f.name}", getattr(self, f.name), ge=0, le=WEIGHT_MAX)
            object.__setattr__(self, f.name, value)

    @classmethod
    def from_any(cls, value: RewardWeights | Mapping[str, float] | None) -> RewardWeights:
        """Build from a ``RewardWeights``, a mapping of some weights (others default), or
        None (all defaults); an unknown term raises ``ValueError`` with the closest one."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            check_known("reward_weights", value, [f.name for f in dataclasses.fields(cls)])
            return cls(**value)
        raise ValueError(
            "reward_weights must be a RewardWeights, a mapping of weights or None, "
            f"got {type(value).__name__}"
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
        """The slice of the goal direction G in the observation."""
        return slice(0, 2)

    @property
    def neighbors(self) -> slice:
        """The slice of the K neighbours' (x, y) in the observation."""
        return slice(2, 2 + 2 * self.n_neighbors)

    @property
    def neighbor_mask(self) -> slice:
        """The slice of the neighbour mask (K values) in the observation."""
        start = 2 + 2 * self.n_neighbors
        return slice(start, start + self.n_neighbors)

    @property
    def lidar(self) -> slice:
        """The slice of the L lidar ranges in the observation."""
        start = 2 + 3 * self.n_neighbors
        return slice(start, start + self.n_lidar_rays)

    @property
    def size(self) -> int:
        """The observation's length, 2 + 3K + L."""
        return 2 + 3 * self.n_neighbors + self.n_lidar_rays

    def as_dict(self) -> dict[str, slice]:
        """The four slices by name (``goal``, ``neighbors``, ``neighbor_mask``, ``lidar``)."""
        return {
            "goal": self.goal,
            "neighbors": self.neighbors,
            "neighbor_mask": self.neighbor_mask,
            "lidar": self.lidar,
        }


@dataclass(frozen=True, init=False)
class FlockingParams:
    """All parameters of the flocking world and its environment.

    The constructor takes the inputs (below, with their defaults); the attributes hold the
    resolved values, precisely typed: the lengths left None become their default multiple
    of d_u, ``scenario`` is always a ``Scenario`` and ``reward_weights`` a
    ``RewardWeights``. Integers and numbers may be NumPy scalars; they are stored as Python
    ``int``/``float``.

    Attributes:
        n_robots: number of robots N, an int in [1, 1e9]; the world must fit in memory:
            ``estimated_bytes`` <= ``memory_limit()`` (physical memory, or the environment
            variable ``SWARM_ENV_MEMORY_LIMIT`` in bytes).
        d_u: the uniform distance d_u of the lattice (paper §2), in [1e-6, 1e6].
        sensing_radius: the sensing boundary SB (paper §2), in [1e-3, 1e3]·d_u; default
            3.5·d_u (paper §5).
        d_v: distance of the virtual point p_v (paper §4.1), in [1e-3, 1e3]·d_u; default
            1.2·d_u (paper §5).
        max_step: the motion bound per step (v_max·dt) in world units, in [1e-3, 1e3]·d_u;
            an action of norm 1 moves a robot this far. Default 0.1·d_u.
        dt: seconds per step, in (0, 1e6]; used only to label time axes (Fig. 8 is in
            seconds).
        max_cycles: steps per episode before truncation, an int >= 1 with
            max_cycles·max_step <= 1e9·d_u (the farthest a robot can travel).
        scenario: a scenario name (``swarm_env.scenarios.SCENARIOS``), built in units of
            d_u, or a ``Scenario``, used as given, in world units (it is not scaled by d_u:
            pass ``scenario.scaled(d_u)`` for that). Its coordinates must lie within
            ±1e9·d_u and its patrols move at most 1e9·d_u per step.
        activation: ``"synchronous"`` (every robot moves every step) or ``"asynchronous"``
            (each robot is active with probability ``activation_prob`` per step).
        activation_prob: probability that a robot is active in a step (asynchronous only),
            in (0, 1].
        frame: ``"goal"`` (each robot's x axis points along the goal direction) or
            ``"random"`` (each robot's frame is rotated by its own random angle, drawn at
            reset: no common compass).
        n_neighbors: K, the number of nearest visible robots in the observation, an int in
            2 .. 4096, or ``"all"``: K = N − 1 (at least 2), fixed at construction, so every
            robot within SB is observed and the observation keeps a fixed size (``repr``
            shows ``n_neighbors='all' (K=N−1)``; ``replace(n_robots=...)`` derives K again).
        n_lidar_rays: L, the number of lidar rays in the observation, 4 .. 4096.
        safety_distance: robots closer than this are penalised (reward) and counted, in
            [1e-3, 1e3]·d_u; default 0.5·d_u.
        du_tolerance: δ in (0, 0.5); a pair is "at d_u" when |dist - d_u| <= δ·d_u
            (metrics).
        reward_weights: weights of the reward terms: a ``RewardWeights``, a mapping of some
            weights (the others 1.0) or None (all 1.0); each in [0, 1e6].
        render_mode: None, ``"human"`` or ``"rgb_array"``.
        obs_noise: Gaussian noise on what each robot senses: a number σ (range and
            bearing alike) or a pair (σ_range, σ_bearing). A neighbour at range r and
            bearing θ is observed at range r·(1 + σ_range·ε₁), clipped to [0, SB_i] (the
            robot's own sensing radius), and bearing θ + σ_bearing·ε₂ radians; a lidar ray
            that hits an obstacle at r reads r·(1 + σ_range·ε₃), clipped to [0, min(SB_i, SB)]; a
            ray that hits nothing reads SB exactly. ε are independent standard normals,
            fresh every step. Which robots fill the K slots, their order and the mask are
            decided by the true distances; the goal direction is exact; rewards and
            metrics use the true state. σ_range in [0, 1], σ_bearing in [0, π]; 0 is off.
        action_noise: σ of Gaussian noise added to each action component (units: fraction
            of ``max_step``, robot frame) before the clip and the norm cap; in [0, 10];
            0 is off.
        sensing_radius_spread: s in [0, 1): each robot's own sensing radius SB_i is drawn
            at reset uniformly in [SB·(1 − s), SB·(1 + s)] and kept for the episode; it
            limits that robot's neighbours and isolation reward (so sensing need not be
            mutual); its lidar reaches min(SB_i, SB), and a ray with no echo within that
            reach reads SB for every robot (so "range < SB" means a hit). The observation
            bounds become SB·(1 + s). Metrics use SB. 0 is off.
        failure_rate: p in [0, 1], the probability that a live robot fails in a step
            (drawn at the start of the step: a failing robot does not move in it). It
            appears in that step's dicts with ``termination=True``, then leaves
            ``env.agents``; when none is left the episode ends. 0 is off.
        failed_robots: what a failed robot becomes: ``"obstacle"`` (it stays where it
            stopped and never moves again; the others still sense it as a robot, in their
            neighbour slots, and the safety reward counts it) or ``"vanish"`` (removed
            from sensing: no robot sees it). Either way it is out of ``metrics()``.
    """

    n_robots: int
    d_u: float
    sensing_radius: float
    d_v: float
    max_step: float
    dt: float
    max_cycles: int
    scenario: Scenario
    activation: str
    activation_prob: float
    frame: str
    n_neighbors: int
    n_lidar_rays: int
    safety_distance: float
    du_tolerance: float
    reward_weights: RewardWeights
    render_mode: str | None
    obs_noise: tuple[float, float]
    action_noise: float
    sensing_radius_spread: float
    failure_rate: float
    failed_robots: str

    def __init__(
        self,
        n_robots: int = 100,
        d_u: float = 1.0,
        sensing_radius: float | None = None,
        d_v: float | None = None,
        max_step: float | None = None,
        dt: float = 0.1,
        max_cycles: int = 1000,
        scenario: str | Scenario = "fig7",
        activation: str = "synchronous",
        activation_prob: float = 0.5,
        frame: str = "goal",
        n_neighbors: int | str = 16,
        n_lidar_rays: int = 32,
        safety_distance: float | None = None,
        du_tolerance: float = 0.1,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        render_mode: str | None = None,
        obs_noise: float | tuple[float, float] = 0.0,
        action_noise: float = 0.0,
        sensing_radius_spread: float = 0.0,
        failure_rate: float = 0.0,
        failed_robots: str = "obstacle",
    ) -> None:
        put = object.__setattr__
        put(self, "n_robots", as_int("n_robots", n_robots, ge=1, le=MAX_ROBOTS))
        du = as_float("d_u", d_u, ge=D_U_MIN, le=D_U_MAX)
        put(self, "d_u", du)
        lengths = {"sensing_radius": sensing_radius, "d_v": d_v, "max_step": max_step}
        lengths["safety_distance"] = safety_distance
        lo, hi = LENGTH_MIN_DU * du, LENGTH_MAX_DU * du
        for name, value in lengths.items():
            if value is None:
                length = LENGTH_DEFAULTS_DU[name] * du
            else:
                length = as_float(name, value, ge=lo, le=hi, hint=f"[1e-3, 1e3]·d_u, d_u = {du:g}")
            put(self, name, length)
        put(self, "dt", as_float("dt", dt, gt=0, le=1e6))
        put(self, "max_cycles", as_int("max_cycles", max_cycles, ge=1))
        most_cycles = math.floor(self.coordinate_limit / self.max_step)
        if self.max_cycles > most_cycles:  # compared as ints: any int max_cycles is safe
            raise ValueError(
                f"max_cycles must be <= {most_cycles} for max_step = {self.max_step:g} "
                f"(max_cycles·max_step <= 1e9·d_u), got {max_cycles!r}"
            )
        put(self, "activation", as_choice("activation", activation, ACTIVATIONS))
        put(self, "activation_prob", as_float("activation_prob", activation_prob, gt=0, le=1))
        put(self, "frame", as_choice("frame", frame, FRAMES))
        put(self, "n_neighbors", _as_n_neighbors(n_neighbors, self.n_robots))
        put(self, "n_lidar_rays", as_int("n_lidar_rays", n_lidar_rays, ge=4, le=MAX_LIDAR_RAYS))
        put(self, "du_tolerance", as_float("du_tolerance", du_tolerance, gt=0, lt=0.5))
        put(self, "reward_weights", RewardWeights.from_any(reward_weights))
        if render_mode is not None:
            render_mode = as_choice("render_mode", render_mode, RENDER_MODES)
        put(self, "render_mode", render_mode)
        put(self, "obs_noise", _as_obs_noise(obs_noise))
        put(self, "action_noise", as_float("action_noise", action_noise, ge=0, le=ACTION_NOISE_MAX))
        spread = as_float("sensing_radius_spread", sensing_radius_spread, ge=0, lt=1)
        put(self, "sensing_radius_spread", spread)
        put(self, "failure_rate", as_float("failure_rate", failure_rate, ge=0, le=1))
        put(self, "failed_robots", as_choice("failed_robots", failed_robots, FAILED_ROBOTS))
        if isinstance(scenario, Scenario):
            put(self, "scenario", scenario)
        else:
            put(self, "scenario", get_scenario(scenario, du))
        self._check_extent()
        self._check_memory()
        # What replace() builds from: the resolved values, except what depends on d_u and
        # was left to the defaults or given by name, so that it is derived again.
        inputs: dict[str, Any] = {name: getattr(self, name) for name in self.names()}
        inputs.update({name: None for name, value in lengths.items() if value is None})
        if not isinstance(scenario, Scenario):
            inputs["scenario"] = scenario
        if isinstance(n_neighbors, str):  # "all": K derived again from n_robots
            inputs["n_neighbors"] = NEIGHBORS_ALL
        put(self, "_inputs", inputs)

    def __repr__(self) -> str:
        """The dataclass repr, with ``n_neighbors='all' (K=...)`` when K was asked as
        ``"all"``."""
        parts = []
        for name in self.names():
            text = f"{name}={getattr(self, name)!r}"
            if name == "n_neighbors" and self.n_neighbors_spec == NEIGHBORS_ALL:
                text = f"n_neighbors={NEIGHBORS_ALL!r} (K={self.n_neighbors})"
            parts.append(text)
        return f"{type(self).__name__}({', '.join(parts)})"

    @property
    def n_neighbors_spec(self) -> int | str:
        """``n_neighbors`` as asked: ``"all"``, or the int K."""
        inputs = cast("dict[str, Any]", self.__dict__["_inputs"])
        return cast("int | str", inputs["n_neighbors"])

    def _check_extent(self) -> None:
        """Refuse a scenario whose coordinates (or whose start box for N robots) reach
        beyond ``coordinate_limit``, or with an obstacle patrolling faster than that."""
        extent = self.scenario.extent(self.n_robots)
        if extent > self.coordinate_limit:
            raise ValueError(
                f"scenario {self.scenario.name!r} reaches {extent:g} from the origin (its "
                f"obstacles, goal line, bounds or start box for {self.n_robots} robots); "
                f"coordinates must lie within 1e9·d_u = {self.coordinate_limit:g}"
            )
        for k, ob in enumerate(self.scenario.obstacles):
            # The distance travelled, speed·t, must stay finite over any episode.
            if ob.motion is not None and ob.motion.speed > self.coordinate_limit:
                raise ValueError(
                    f"scenario {self.scenario.name!r}: obstacles[{k}].motion.speed must be "
                    f"<= 1e9·d_u = {self.coordinate_limit:g}, got {ob.motion.speed:g}"
                )

    def _check_memory(self) -> None:
        check_memory(
            self.estimated_bytes,
            f"n_robots={self.n_robots}, n_neighbors={self.n_neighbors}, "
            f"n_lidar_rays={self.n_lidar_rays}",
            "FlockingParams.estimated_bytes",
        )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The parameter names, in order (the keywords of ``flocking_v0.parallel_env``)."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> FlockingParams:
        """Build from keyword arguments; an unknown keyword raises ``TypeError`` naming it
        and the closest known one."""
        check_known("FlockingParams", kwargs, cls.names(), error=TypeError, noun="parameter")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> FlockingParams:
        """A copy with some fields changed, validated again. What the original left to its
        defaults is derived again: ``FlockingParams(scenario="fig7").replace(d_u=2)`` has
        SB = 7 and fig7 at d_u = 2. An unknown keyword raises ``TypeError``."""
        check_known(
            "FlockingParams.replace", changes, self.names(), error=TypeError, noun="parameter"
        )
        inputs = cast("dict[str, Any]", self.__dict__["_inputs"])
        return self.from_kwargs(**{**inputs, **changes})

    # ---- derived values -------------------------------------------------------------------
    @property
    def sensing_radius_max(self) -> float:
        """The largest sensing radius a robot can have: SB·(1 + sensing_radius_spread); the
        bound of the neighbour and lidar slots of the observation space."""
        if self.sensing_radius_spread == 0.0:
            return self.sensing_radius
        return self.sensing_radius * (1.0 + self.sensing_radius_spread)

    @property
    def robust_options(self) -> dict[str, Any]:
        """The robustness options that are on (not at their "off" value), by name."""
        on: dict[str, Any] = {}
        if self.obs_noise != (0.0, 0.0):
            on["obs_noise"] = self.obs_noise
        for name in ("action_noise", "sensing_radius_spread", "failure_rate"):
            if getattr(self, name) != 0.0:
                on[name] = getattr(self, name)
        return on

    @property
    def layout(self) -> ObservationLayout:
        """The ``ObservationLayout`` of these parameters (K = ``n_neighbors``,
        L = ``n_lidar_rays``)."""
        return ObservationLayout(self.n_neighbors, self.n_lidar_rays)

    @property
    def obs_dim(self) -> int:
        """The length of a robot's observation, 2 + 3K + L (``layout.size``)."""
        return self.layout.size

    @property
    def d_r(self) -> float:
        """Circumradius of the equilateral triangle of side d_u: d_u/√3 (paper §3)."""
        return self.d_u / math.sqrt(3.0)

    @property
    def link_distance(self) -> float:
        """Longest lattice link, (1+√3)/2·d_u: midway between d_u and the next lattice
        distance √3·d_u (see ``swarm_env.metrics``)."""
        return 0.5 * (1.0 + math.sqrt(3.0)) * self.d_u

    @property
    def coordinate_limit(self) -> float:
        """1e9·d_u: the bound on the scenario's extent, on explicit start positions (each
        coordinate) and on the distance a robot can travel in an episode
        (``max_cycles·max_step``); so no coordinate exceeds 2e9·d_u."""
        return COORDINATE_LIMIT_DU * self.d_u

    @property
    def estimated_bytes(self) -> int:
        """About how much memory (bytes) one world and its PettingZoo env need at their
        peak: ``N·(800 + 120·K + 16·L (+ 16·L with frame="random")) + E·(400 + 8·L)`` with
        E the obstacle edges, calibrated on measured peak RSS; plus ``N·(72·K + 25·L)`` with
        ``obs_noise`` on (its temporaries, counted, not measured). Construction refuses
        parameters whose estimate exceeds ``memory_limit()``. The SB3 VecEnv needs less (no
        per-agent dicts) but holds ``n_worlds`` worlds."""
        k, rays = self.n_neighbors, self.n_lidar_rays
        per_robot = _BYTES_PER_ROBOT + _BYTES_PER_ROBOT_NEIGHBOR * k + _BYTES_PER_ROBOT_RAY * rays
        if self.frame == "random":
            per_robot += _BYTES_PER_ROBOT_RAY_RANDOM * rays
        if self.obs_noise != (0.0, 0.0):
            per_robot += _BYTES_PER_ROBOT_NEIGHBOR_NOISE * k + _BYTES_PER_ROBOT_RAY_NOISE * rays
        edges = sum(len(ob.vertices) for ob in self.scenario.obstacles)
        per_edge = _BYTES_PER_EDGE + _BYTES_PER_EDGE_RAY * rays
        return self.n_robots * per_robot + edges * per_edge


def _as_n_neighbors(value: object, n_robots: int) -> int:
    """K from ``n_neighbors``: an int in [2, MAX_NEIGHBORS], or ``"all"`` for N − 1 (at
    least 2, so that the reward's triangle has its two slots), which must not exceed
    MAX_NEIGHBORS either."""
    allowed = f"an int in [2, {MAX_NEIGHBORS}] or {NEIGHBORS_ALL!r} (K = n_robots − 1)"
    if isinstance(value, str):
        if value != NEIGHBORS_ALL:
            hint = did_you_mean(value.strip().lower(), [NEIGHBORS_ALL]) or did_you_mean(
                value, [NEIGHBORS_ALL]
            )
            raise ValueError(f"n_neighbors must be {allowed}, got {value!r}{hint}")
        k = max(n_robots - 1, 2)
        if k > MAX_NEIGHBORS:
            raise ValueError(
                f"n_neighbors={NEIGHBORS_ALL!r} means K = n_robots − 1 = {k} for n_robots="
                f"{n_robots}, more than {MAX_NEIGHBORS}: give n_neighbors as an int"
            )
        return k
    return as_int("n_neighbors", value, ge=2, le=MAX_NEIGHBORS, hint=f"or {NEIGHBORS_ALL!r}")


def _as_obs_noise(value: object) -> tuple[float, float]:
    """``obs_noise`` as (σ_range, σ_bearing): one number for both, or a pair."""
    hint = f"σ_range in [0, {OBS_NOISE_RANGE_MAX:g}], σ_bearing in [0, π]"
    if is_real(value):
        sigma = as_float("obs_noise", value, ge=0, le=OBS_NOISE_RANGE_MAX, hint=hint)
        return (sigma, sigma)
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ValueError(
            f"obs_noise must be a number or a pair (σ_range, σ_bearing) ({hint}), got {value!r}"
        )
    r, b = as_pair("obs_noise", value)
    as_float("obs_noise[0] (σ_range)", r, ge=0, le=OBS_NOISE_RANGE_MAX)
    as_float("obs_noise[1] (σ_bearing)", b, ge=0, le=OBS_NOISE_BEARING_MAX)
    return (r, b)


# ---- generated documentation ----------------------------------------------------------------
def _attribute_docs(cls: type) -> dict[str, str]:
    """``name -> text`` from the ``Attributes:`` section of a class docstring (Google
    style: ``name: text`` at one indent, continuation lines deeper)."""
    doc = inspect.getdoc(cls) or ""
    out: dict[str, str] = {}
    in_section, name = False, ""
    for line in doc.splitlines():
        if line.strip() == "Attributes:":
            in_section = True
            continue
        if not in_section:
            continue
        if line and not line.startswith(" "):
            break  # the next section
        stripped = line.strip()
        head, sep, text = stripped.partition(": ")
        if line.startswith("    ") and not line.startswith("     ") and sep and head.isidentifier():
            name = head
            out[name] = text
        elif name and stripped:
            out[name] += " " + stripped
    return out


def _default_text(cls: type, name: str, default: object) -> str:
    if cls is FlockingParams and name in LENGTH_DEFAULTS_DU:
        return f"{LENGTH_DEFAULTS_DU[name]:g}·d_u"
    if cls is FlockingParams and name == "reward_weights":
        return "all 1.0"
    if isinstance(default, str):
        return f'`"{default}"`'
    return f"`{default!r}`"


def params_table(cls: type = FlockingParams) -> str:
    """The parameters of ``cls`` (``FlockingParams`` or ``RewardWeights``) as markdown
    table rows: name, default and the docstring's description (bounds included), in field
    order. ``scripts/gen_param_docs.py`` writes it into the README and docs."""
    docs = _attribute_docs(cls)
    signature = inspect.signature(cls)
    rows = ["| parameter | default | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(cls):
        default = signature.parameters[f.name].default
        text = docs.get(f.name, "").replace("``", "`").replace("|", "\\|")
        rows.append(f"| `{f.name}` | {_default_text(cls, f.name, default)} | {text} |")
    if cls is FlockingParams:
        rows.append("")
        rows.append(f"Scenario names: {', '.join(f'`{n}`' for n in SCENARIOS)}.")
    return "\n".join(rows) + "\n"


def policy_params(
    who: str, env: Any = None, params: FlockingParams | None = None
) -> FlockingParams:
    """The ``FlockingParams`` a policy named ``who`` acts under: ``params`` if given, else
    ``env.unwrapped.params``; ``ValueError`` naming ``who`` if there are neither, or if
    they are not ``FlockingParams``."""
    if params is None:
        if env is None:
            raise ValueError(f"{who} needs an env or params=")
        params = getattr(getattr(env, "unwrapped", None), "params", None)
        if params is None:
            raise ValueError(
                "env must be a swarm_env environment (with env.unwrapped.params), "
                f"got {type(env).__name__}"
            )
    if not isinstance(params, FlockingParams):
        raise ValueError(f"params must be a FlockingParams, got {type(params).__name__}")
    return params
