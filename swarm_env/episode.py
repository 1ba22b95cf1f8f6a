"""The episode runner: any policy, through the PettingZoo API, with the paper's metrics.

One policy-agnostic rollout serves ``swarm-env run``, the paper's experiments, the sweeps
and the evaluation harness, so every policy (the rules, a learned model, random, zero) is
scored by the same loop. It lives in ``swarm_env`` (not in ``baselines`` or ``training``)
because it needs nothing above the environment: a policy is anything that satisfies
``Policy``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from swarm_env import metrics as M
from swarm_env.registry import SERIES


@runtime_checkable
class Policy(Protocol):
    """What the runner needs of a policy: observations in, actions out, as PettingZoo dicts.

    A policy may also have ``behaviors`` (the names of its behaviour codes) and
    ``last_behavior`` (an (N,) int array of the codes it used in its last call); the runner
    then counts them per step (the rule controller has both).
    """

    def __call__(self, observations: dict[str, np.ndarray], /) -> dict[str, Any]:
        """The actions for the agents of ``observations``, keyed by agent."""


PolicyFactory = Callable[[Any], Policy]
"""Makes a policy for an env (the PettingZoo env it will act in)."""


@dataclass
class EpisodeRecord:
    """Time series of one episode, one entry per recorded step (t = 0 is the reset)."""

    scenario: str
    n_robots: int
    sensing_radius: float
    seed: int
    dt: float
    t: list[int] = field(default_factory=list)
    neighbor_histogram: list[list[int]] = field(default_factory=list)
    mean_neighbors_at_du: list[float] = field(default_factory=list)
    n_components: list[int] = field(default_factory=list)
    # Per record, the change of the swarm count explained by the robots that failed since the
    # previous record (0 at the reset and without failures; see n_components_motion).
    failure_swarm_changes: list[int] = field(default_factory=list)
    six_neighbors: list[int] = field(default_factory=list)
    hexatic_order: list[float] = field(default_factory=list)  # = psi6_local
    psi6_six_nearest: list[float] = field(default_factory=list)
    psi6_global: list[float] = field(default_factory=list)
    largest_swarm_aspect_ratio: list[float] = field(default_factory=list)
    close_pairs: list[int] = field(default_factory=list)
    distance_matrix_error: list[float] = field(default_factory=list)
    goal_progress: list[float] = field(default_factory=list)
    arrival_fraction: list[float] = field(default_factory=list)
    min_pair_distance: list[float] = field(default_factory=list)
    min_obstacle_clearance: list[float] = field(default_factory=list)
    deviation_energy: list[float] = field(default_factory=list)
    relative_connectivity: list[float] = field(default_factory=list)
    cohesion_radius: list[float] = field(default_factory=list)
    # Of the last step's displacements (NaN at the reset, t = 0: nobody has moved yet).
    order_parameter: list[float] = field(default_factory=list)
    velocity_mismatch: list[float] = field(default_factory=list)
    obstacle_contacts: list[int] = field(default_factory=list)
    behavior_counts: list[list[int]] = field(default_factory=list)
    # Robot-steps per behaviour over every step (behavior_counts holds recorded steps only).
    behavior_totals: list[int] = field(default_factory=list)
    episode_reward: float = 0.0
    inside_obstacle: int = 0
    # Over every step after the reset (not only the recorded ones), of the live robots:
    # the smallest distance between two robots, and from a robot to an obstacle.
    step_min_pair_distance: float = math.inf
    step_min_obstacle_clearance: float = math.inf
    final_positions: np.ndarray | None = None  # world positions after the last step

    def append(
        self,
        metrics: dict[str, Any],
        behavior_counts: Sequence[int],
        failure_swarm_change: int = 0,
    ) -> None:
        """Record one state: its ``metrics()`` dict, the policy's behaviour counts, and the
        change of the swarm count the failures since the last record explain (``run_episode``
        computes it; 0 without failures). Each series of ``registry.SERIES`` is read from
        ``metrics``; a metrics dict without the ψ6 keys of ``psi6_six_nearest`` and
        ``psi6_global`` (the optional series) records NaN for them."""
        values = [(series.name, series.read(metrics)) for series in SERIES]
        for name, value in values:
            getattr(self, name).append(value)
        self.failure_swarm_changes.append(int(failure_swarm_change))
        self.behavior_counts.append([int(v) for v in behavior_counts])

    @property
    def psi6_local(self) -> list[float]:
        """ψ6 over the neighbours within 1.2·d_u per record: ``hexatic_order`` (the same
        numbers, ``metrics.psi6_local``), under the ψ6 family's name."""
        return self.hexatic_order

    @property
    def n_components_smoothed(self) -> list[int]:
        """The swarm count with hysteresis: ``metrics.debounced_counts(n_components, t,
        metrics.SPLIT_HOLD_STEPS)``, a change accepted once it has held 10 steps."""
        return M.debounced_counts(self.n_components, self.t, M.SPLIT_HOLD_STEPS).tolist()

    @property
    def n_components_motion(self) -> list[int]:
        """The swarm count with the changes explained by failures taken out: record k holds
        ``n_components[k] − Σ_{m <= k} failure_swarm_changes[m]``, so it changes only where
        the live robots' motion changes the count. Between two records, the change of the
        count is split in two: first the robots that failed in between are removed where
        they stood at the earlier record (``failure_swarm_changes``: a failed robot that
        bridged two groups leaves two swarms, one that was alone leaves one fewer), then the
        survivors move (what is left). ``split_merge_events`` of this series are the splits
        and merges of the live swarm; it equals ``n_components`` when no robot failed."""
        if not any(self.failure_swarm_changes):
            return list(self.n_components)
        explained = np.cumsum(self.failure_swarm_changes, dtype=np.int64)
        return (np.asarray(self.n_components, dtype=np.int64) - explained).tolist()

    def split_merge_events(self, raw: bool = False) -> tuple[int, int]:
        """(splits, merges) of ``n_components_motion``: the lasting ones
        (``metrics.split_merge_events_debounced`` with ``SPLIT_HOLD_STEPS`` over the recorded
        ``t``), or with ``raw`` every change of the count (``metrics.split_merge_events``)."""
        motion = self.n_components_motion
        if raw:
            return M.split_merge_events(motion)
        return M.split_merge_events_debounced(motion, self.t, M.SPLIT_HOLD_STEPS)

    def time_to_arrival(self, fraction: float = 0.9) -> float | None:
        """The first recorded time (s) with ``arrival_fraction >= fraction``, None if never."""
        reached = np.flatnonzero(np.asarray(self.arrival_fraction) >= fraction)
        return float(self.t[reached[0]] * self.dt) if len(reached) else None

    def summary(self) -> dict[str, Any]:
        """Scalar results of the episode.

        ``splits`` and ``merges`` count the changes of the smoothed swarm count
        (``metrics.split_merge_events_debounced`` with ``SPLIT_HOLD_STEPS`` = 10 steps over
        the recorded ``t``): a split that re-joins within 10 steps (link flicker) counts
        nothing. ``raw_splits`` and ``raw_merges`` count every change of the recorded count
        (``metrics.split_merge_events``). Both are of ``n_components_motion``: a change of
        the count that robot failures explain (a failed robot leaving is no split, nor its
        removal a merge) is not an event; without failures that series is
        ``n_components``. ``final_n_components`` and ``max_n_components`` are of the raw
        count, ``final_n_components_smoothed`` of the smoothed one (failures included: the
        swarms there are); the other ``final_*`` values are those of the last recorded
        state (``final_order_parameter`` and ``final_velocity_mismatch`` of its last step's
        displacements; ``final_psi6_local`` is ``final_hexatic_order``).
        """
        raw_splits, raw_merges = self.split_merge_events(raw=True)
        smoothed = self.n_components_smoothed
        splits, merges = self.split_merge_events()
        final_hist = self.neighbor_histogram[-1]
        return {
            "scenario": self.scenario,
            "n_robots": self.n_robots,
            "sensing_radius": self.sensing_radius,
            "seed": self.seed,
            "steps": self.t[-1],
            "episode_reward_per_robot": self.episode_reward / self.n_robots,
            "final_mean_neighbors_at_du": self.mean_neighbors_at_du[-1],
            "final_neighbor_histogram": final_hist,
            "final_distance_matrix_error": self.distance_matrix_error[-1],
            "final_n_components": self.n_components[-1],
            "max_n_components": max(self.n_components),
            "final_n_components_smoothed": smoothed[-1],
            "splits": splits,
            "merges": merges,
            "raw_splits": raw_splits,
            "raw_merges": raw_merges,
            "final_six_neighbors": self.six_neighbors[-1],
            "final_hexatic_order": self.hexatic_order[-1],
            "final_psi6_local": self.hexatic_order[-1],
            "final_psi6_six_nearest": last_or_nan(self.psi6_six_nearest),
            "final_psi6_global": last_or_nan(self.psi6_global),
            "final_largest_swarm_aspect_ratio": self.largest_swarm_aspect_ratio[-1],
            "final_close_pairs": self.close_pairs[-1],
            "final_deviation_energy": self.deviation_energy[-1],
            "final_relative_connectivity": self.relative_connectivity[-1],
            "final_cohesion_radius": self.cohesion_radius[-1],
            "final_order_parameter": self.order_parameter[-1],
            "final_velocity_mismatch": self.velocity_mismatch[-1],
            "obstacle_contacts": self.obstacle_contacts[-1],
            "robot_steps_inside_obstacle": self.inside_obstacle,
            "min_pair_distance": float(np.min(self.min_pair_distance)),
            "min_obstacle_clearance": float(np.min(self.min_obstacle_clearance)),
            "final_goal_progress": self.goal_progress[-1],
            "final_arrival_fraction": self.arrival_fraction[-1],
            "time_to_90pct_arrival_s": self.time_to_arrival(0.9),
        }


def last_or_nan(series: Sequence[float]) -> float:
    """The last value of a series, NaN if it is empty (a record built by hand without it)."""
    return float(series[-1]) if len(series) else math.nan


def run_episode(
    env_kwargs: dict[str, Any],
    seed: int,
    policy_factory: PolicyFactory,
    record_every: int = 1,
    frame_every: int = 0,
    progress: bool = False,
    positions: np.ndarray | None = None,
    record_at: Collection[int] = (),
) -> tuple[EpisodeRecord, list[np.ndarray]]:
    """Run one episode of ``policy_factory(env)`` and record its metrics.

    Uses only the PettingZoo API for acting; the true positions are read for the metrics.
    Metrics are recorded at the reset, every ``record_every`` steps, at the steps in
    ``record_at`` and at the end. Frames are rendered every ``frame_every`` steps (0: none).
    """
    from swarm_env import flocking_v0

    kwargs = dict(env_kwargs)
    if frame_every:
        kwargs["render_mode"] = "rgb_array"
    env = flocking_v0.parallel_env(**kwargs)
    policy = policy_factory(env)
    options = {"positions": positions} if positions is not None else None
    obs, _ = env.reset(seed=seed, options=options)
    raw = env.unwrapped
    n_behaviors = len(getattr(policy, "behaviors", ()))
    recorder = _Recorder(raw, seed, n_behaviors, record_every, record_at)
    film = _Film(raw, env.possible_agents, frame_every)
    bar = _progress_bar(raw.params) if progress else None
    while env.agents:
        acting = film.acting(obs)
        actions = policy(obs)
        obs, rewards, _, _, _ = env.step(actions)
        behavior = getattr(policy, "last_behavior", None)
        recorder.step(rewards, _behavior_counts(behavior, n_behaviors), done=not env.agents)
        film.step(behavior, acting, recorder.rec.n_components[-1], done=not env.agents)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    rec = recorder.finish()
    env.close()
    return rec, film.frames


def _behavior_counts(behavior: Any, n_behaviors: int) -> np.ndarray:
    """Robots per behaviour code in one step (zeros for a policy without codes)."""
    if behavior is None:
        return np.zeros(n_behaviors, dtype=np.int64)
    return np.bincount(np.asarray(behavior), minlength=n_behaviors)


def _progress_bar(p: Any) -> Any:
    """A tqdm bar over the episode's steps."""
    from tqdm import tqdm

    return tqdm(total=p.max_cycles, desc=f"{p.scenario.name} N={p.n_robots}", unit="step")


class _Recorder:
    """``run_episode``'s record: the reset's state on construction, then per step the
    reward, the robot-steps inside an obstacle, the behaviour totals and the state at the
    steps it records (every ``record_every``, those in ``record_at`` and the last)."""

    def __init__(
        self, raw: Any, seed: int, n_behaviors: int, record_every: int, record_at: Collection[int]
    ) -> None:
        p = raw.params
        self.raw = raw
        self.rec = EpisodeRecord(p.scenario.name, p.n_robots, p.sensing_radius, seed, p.dt)
        self.rec.append(raw.metrics(), [0] * n_behaviors)
        self.totals = np.zeros(n_behaviors, dtype=np.int64)
        self.every = record_every
        self.extra = set(record_at)
        # With failures: who was alive, and where every robot stood, at the last record.
        self.was: tuple[np.ndarray, np.ndarray] | None = None
        if p.failure_rate > 0.0:
            self.was = (raw.world.alive.copy(), raw.world.positions.copy())

    def step(self, rewards: dict[str, float], counts: np.ndarray, done: bool) -> None:
        """Account for the step just taken, and record its state if it is one to record."""
        raw, rec = self.raw, self.rec
        rec.episode_reward += float(sum(rewards.values()))
        world = raw.world  # live robots only: a failed one is out of the episode's measures
        live = world.positions if world.all_alive else world.positions[world.alive]
        rec.inside_obstacle += int(world.field.contains(live).sum())
        rec.step_min_pair_distance = min(rec.step_min_pair_distance, M.min_pair_distance(live))
        rec.step_min_obstacle_clearance = min(
            rec.step_min_obstacle_clearance, M.obstacle_clearance(live, world.field.polygons)
        )
        self.totals += counts
        if raw.t % self.every == 0 or raw.t in self.extra or done:
            rec.append(raw.metrics(), counts.tolist(), self._failure_change())
            if self.was is not None:
                self.was = (world.alive.copy(), world.positions.copy())

    def _failure_change(self) -> int:
        """The swarms the survivors formed where they stood at the last record, less the
        count then: the change of the count the failures since then explain
        (``EpisodeRecord.n_components_motion``); 0 if no robot failed."""
        world = self.raw.world
        if self.was is None or np.array_equal(world.alive, self.was[0]):
            return 0
        before = M.n_components(self.was[1][world.alive], self.raw.params.link_distance)
        return before - self.rec.n_components[-1]

    def finish(self) -> EpisodeRecord:
        """The record, with the behaviour totals and the final positions."""
        self.rec.behavior_totals = self.totals.tolist()
        self.rec.final_positions = self.raw.world.positions.copy()
        return self.rec


class _Film:
    """``run_episode``'s frames: the reset's, then one every ``every`` steps and the last
    (none if ``every`` is 0), each robot in the colour of its last behaviour code."""

    def __init__(self, raw: Any, agents: Sequence[str], every: int) -> None:
        self.raw = raw
        self.every = every
        self.frames: list[np.ndarray] = []
        if every:
            self.frames.append(raw.render())
        # Each robot's last behaviour code: a robot out of the episode (failed) keeps its
        # last colour, so a policy's codes (one per robot it acted for) fit the N robots.
        self.index_of = {a: i for i, a in enumerate(agents)}
        self.colours = np.zeros(raw.params.n_robots, dtype=np.int64)

    def acting(self, obs: dict[str, Any]) -> list[int]:
        """The robot indices a policy acts for on ``obs`` (only needed with frames)."""
        return [self.index_of[a] for a in obs] if self.every else []

    def step(self, behavior: Any, acting: list[int], n_swarms: int, done: bool) -> None:
        """Render the step just taken if it is one to show."""
        if not self.every or not (self.raw.t % self.every == 0 or done):
            return
        colors = None
        if behavior is not None:
            self.colours[acting] = np.asarray(behavior)
            colors = self.colours.copy()
        p = self.raw.params
        caption = f"{p.scenario.name}  t = {self.raw.t * p.dt:5.1f} s   swarms: {n_swarms}"
        self.frames.append(render_with(self.raw, colors, caption))


def render_with(raw: Any, colors: np.ndarray | None, caption: str) -> np.ndarray:
    """A frame of ``raw``'s current state (``raw.render_spec``), robots coloured by ``colors``,
    captioned ``caption``."""
    from swarm_env.render import render_frame

    return render_frame(raw.render_spec(colors=colors, caption=caption))


# ---- JSON ----------------------------------------------------------------------------------


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data from records: arrays become (nested) lists, NumPy scalars Python
    numbers, and non-finite floats None (JSON has no NaN or inf)."""
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):  # a NumPy scalar: its Python twin
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    return obj


def write_json(path: Path, obj: Any) -> Path:
    """``obj`` as indented UTF-8 JSON in ``path`` (through ``to_jsonable``); returns
    ``path``. The one way every command writes its JSON."""
    text = json.dumps(to_jsonable(obj), indent=1, ensure_ascii=False) + "\n"
    path.write_text(text, encoding="utf-8")
    return path
