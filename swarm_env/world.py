"""The flocking world of Lee & Chong (2008) §2 as arrays: no gymnasium or pettingzoo here.

``FlockingWorld`` owns the true state (positions in the world frame, each robot's frame
angle, the obstacles, the step count) and advances it one Look-Compute-Move cycle per
``step``. All robots are stepped as arrays; there is no loop over robots.

One step, in order:
1. Each action (robot frame, fraction of ``max_step``) is clipped to [-1, 1] per component,
   its norm capped at 1, rotated into the world frame and scaled by ``max_step``.
2. Asynchronous activation: each robot is active with probability ``activation_prob``;
   inactive robots do not move this step.
3. Moving obstacles advance to the new time; a robot they reach is pushed out to just
   beyond the nearest boundary point (a contact).
4. Each robot moves along its displacement; a move that would cross an obstacle boundary is
   cut ``margin`` before it (a contact). So no robot ever ends a step inside an obstacle.
5. Observations and reward terms are computed for the new state. Each robot senses its
   goal direction: the scenario's one G when its light source is at infinity, or its own
   G_i = unit(goal_point − p_i) when the source is a point (recomputed every step from the
   positions); the reward's ``goal_progress`` pays the move along the G_i the robot sensed
   before it moved.
6. The episode is truncated after ``max_cycles`` steps; the world then refuses to step until
   it is reset.

The robustness options (``FlockingParams``) hook into this cycle, each drawing from the
episode's generator only when it is on, so the default configuration draws exactly what it
always did:
- ``sensing_radius_spread``: each robot's own SB_i, drawn at reset after the frame angles.
- ``action_noise``: (N, 2) normals added to the actions before step 1.
- ``failure_rate``: (N,) uniforms after the activation draw; a robot that fails stops where
  it stands (its displacement is 0), is flagged in ``StepResult.failed`` and is dead
  (``alive`` False) for the rest of the episode: it never moves again, even if a moving
  obstacle reaches it, and has no contacts. In ``failed_robots="vanish"`` mode no robot
  senses it. When no robot is alive the episode ends (``StepResult.ended``).
- ``obs_noise``: drawn in step 5 (and in the first observation at reset) by
  ``sensing.observe``; every call of ``observe()`` draws afresh.

The world owns every episode rule, so the adapters (``FlockingEnv``, ``FlockingVecEnv``)
only reshape: the seed rule, start positions and their validation (``reset``), action
validation (``swarm_env.inputs.as_actions``, which both adapters call), truncation
(``StepResult.truncated``) and "reset first" (``RuntimeError``). A refused ``reset`` or
``step`` changes nothing: everything is validated and drawn before any state is written.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env import inputs, rewards
from swarm_env.obstacles import ObstacleField
from swarm_env.params import FlockingParams
from swarm_env.scenarios import sample_start_positions
from swarm_env.sensing import Neighbors, goal_directions, lidar_directions, observe, to_frame


@dataclass
class StepResult:
    """What one step of the world returns, as arrays over robots."""

    observations: np.ndarray  # (N, obs_dim) float32
    rewards: np.ndarray  # (N,) float64
    terms: dict[str, np.ndarray]  # each (N,) float64, see swarm_env.rewards
    contacts: np.ndarray  # (N,) bool: touched an obstacle this step
    truncated: bool  # the episode reached max_cycles with this step
    # (N,) bool: robots that failed in this step (failure_rate); all False without failures.
    failed: np.ndarray
    ended: bool  # truncated, or no robot is alive any more


@dataclass(frozen=True)
class ResetPlan:
    """A validated episode start, drawn but not yet applied (``FlockingWorld.plan_reset``)."""

    rng: np.random.Generator  # the episode's generator, after the start's draws
    positions: np.ndarray  # (N, 2) start positions
    frame_angles: np.ndarray  # (N,) each robot's frame angle
    # The world's own generator's state before the draws (None for a new generator), so that
    # a plan that is not applied can give the draws back.
    rng_state: Mapping[str, Any] | None
    # (N,) each robot's own sensing radius (sensing_radius_spread > 0), else None.
    sensing_radii: np.ndarray | None = None

    def cancel(self) -> None:
        """Undo the plan's draws on the world's generator (a plan never applied)."""
        if self.rng_state is not None:
            self.rng.bit_generator.state = self.rng_state


class FlockingWorld:
    """The world's state and dynamics. See the module docstring for one step.

    ``goal_dir`` (2,) is the scenario's axis G (goal line, metrics, ``frame="goal"``,
    ``state()``); ``goal_point`` (2,) is its light source, or None when the source is at
    infinity along G; ``goal_directions()`` gives the (N, 2) directions the robots sense now.
    """

    def __init__(self, params: FlockingParams) -> None:
        self.params = params
        self.scenario = params.scenario
        self.goal_dir = self.scenario.goal
        self.goal_point = self.scenario.light_source
        # Closer than this to the light source a robot's direction is undefined: it senses G.
        self._goal_tiny = 1e-9 * params.d_u
        # (positions, directions) of the last sensed_goal() with a goal point.
        self._goal_seen: tuple[np.ndarray, np.ndarray] | None = None
        self.field = ObstacleField(self.scenario.obstacles)
        self.n_robots = params.n_robots
        # Robots stop this far short of an obstacle boundary, so they stay strictly outside.
        self.margin = 1e-3 * params.d_u
        # The episode's generator: made by the first reset (or a reset with a seed), then
        # continued by every reset without one.
        self.rng: np.random.Generator | None = None
        self.t = 0
        self.started = False  # reset() has been called
        self.running = False  # an episode is under way: started and not truncated
        self.positions = np.zeros((self.n_robots, 2))
        self.start_positions = self.positions.copy()
        self.frame_angles = np.zeros(self.n_robots)
        self._cos, self._sin = np.ones(self.n_robots), np.zeros(self.n_robots)
        self._rays = lidar_directions(self.frame_angles, params.n_lidar_rays)
        self.contact_count = 0
        self.last_displacement = np.zeros((self.n_robots, 2))
        self.neighbors: Neighbors | None = None
        # Robustness options: each robot's own SB (None: all SB), who is alive.
        self.sensing_radii: np.ndarray | None = None
        self.alive = np.ones(self.n_robots, dtype=bool)
        self.all_alive = True
        self.failed_count = 0

    # ---- state ----------------------------------------------------------------------------
    def check_positions(self, positions: object) -> np.ndarray:
        """Explicit start positions as an (N, 2) float64 array, or a ValueError saying why
        (rules in ``swarm_env.inputs``; also outside every obstacle at step 0). Changes
        nothing."""
        p = inputs.as_positions(positions, self.n_robots, self.params.coordinate_limit)
        self.field.update(0)
        try:
            inside = self.field.contains(p)
        finally:
            self.field.update(self.t)
        if inside.any():
            raise ValueError(
                f"positions must lie outside obstacles; robot(s) {np.flatnonzero(inside)[:10]} "
                "are inside one"
            )
        return p

    @property
    def np_random(self) -> np.random.Generator:
        """The episode's generator; made unseeded if no reset has made one yet."""
        if self.rng is None:
            self.rng = np.random.default_rng()
        return self.rng

    def plan_reset(self, seed: object = None, positions: object = None) -> ResetPlan:
        """Validate a reset and draw its start, changing nothing (see ``reset``)."""
        seed = inputs.as_seed(seed)
        start = None if positions is None else self.check_positions(positions)
        own = seed is None and self.rng is not None
        rng = self.rng if own else np.random.default_rng(seed)
        assert rng is not None
        state = rng.bit_generator.state if own else None
        try:
            if start is None:
                self.field.update(0)
                try:
                    start = sample_start_positions(
                        self.scenario, self.n_robots, rng, obstacle_field=self.field
                    )
                finally:
                    self.field.update(self.t)
            if self.params.frame == "goal":
                angle = np.arctan2(self.goal_dir[1], self.goal_dir[0])
                angles = np.full(self.n_robots, angle)
            else:
                angles = rng.uniform(0.0, 2 * np.pi, self.n_robots)
            radii = None
            spread = self.params.sensing_radius_spread
            if spread > 0.0:
                sb = self.params.sensing_radius
                radii = rng.uniform(sb * (1.0 - spread), sb * (1.0 + spread), self.n_robots)
                np.minimum(radii, self.params.sensing_radius_max, out=radii)
        except BaseException:
            if state is not None:
                rng.bit_generator.state = state
            raise
        return ResetPlan(rng, start, angles, state, radii)

    def apply_reset(self, plan: ResetPlan) -> np.ndarray:
        """Start the episode of ``plan``; returns the first observations (N, obs_dim)."""
        self.rng = plan.rng
        self.t = 0
        self.field.update(0)
        self.positions = plan.positions
        self.frame_angles = plan.frame_angles
        self._cos, self._sin = np.cos(self.frame_angles), np.sin(self.frame_angles)
        # Frames are fixed for the episode, so the lidar's ray directions are too.
        self._rays = lidar_directions(self.frame_angles, self.params.n_lidar_rays)
        self.start_positions = self.positions.copy()
        self.contact_count = 0
        self.last_displacement = np.zeros((self.n_robots, 2))
        self.sensing_radii = plan.sensing_radii
        self.alive = np.ones(self.n_robots, dtype=bool)
        self.all_alive = True
        self.failed_count = 0
        self.started = self.running = True
        return self.observe()

    def reset(self, seed: object = None, positions: object = None) -> np.ndarray:
        """Start an episode; returns the first observations (N, obs_dim).

        The seed rule: a ``seed`` (an int >= 0), or no generator yet, makes a new generator
        ``numpy.random.default_rng(seed)``; otherwise the episode continues the world's
        generator. ``positions`` are explicit start positions (``check_positions``); else
        they are drawn from the scenario's start square. A refused reset (bad seed or
        positions, or no room to place the robots) raises ``ValueError`` and changes
        nothing: not the step count, the obstacles, the generator or the robots.
        """
        return self.apply_reset(self.plan_reset(seed, positions))

    def require_running(self) -> None:
        """Raise RuntimeError unless an episode is under way (reset, not yet truncated)."""
        if not self.running:
            raise RuntimeError(
                "step() called before reset() or after the episode ended (truncated at "
                "max_cycles, or every robot failed); call reset()"
            )

    def require_reset(self, what: str) -> None:
        """Raise RuntimeError if no episode was ever started: ``what`` would read a world
        that does not exist yet."""
        if not self.started:
            raise RuntimeError(f"{what} called before reset()")

    def sensed_goal(self) -> np.ndarray:
        """The goal direction the robots sense at their current positions, world frame: G
        (2,) when the light source is at infinity, else each robot's own (N, 2) G_i. What
        ``observe`` and the reward use; do not write to it."""
        if self.goal_point is None:
            return self.goal_dir
        # The last observation's directions, if they were taken at these very positions
        # (the world replaces ``positions`` at every move, never writes into it).
        seen = self._goal_seen
        if seen is not None and seen[0] is self.positions:
            return seen[1]
        g = goal_directions(self.positions, self.goal_point, self.goal_dir, self._goal_tiny)
        self._goal_seen = (self.positions, g)
        return g

    def goal_directions(self) -> np.ndarray:
        """(N, 2) float64, world frame: each robot's unit direction to the light source at
        its current position (every row G when the source is at infinity); a new array.
        RuntimeError before ``reset()``."""
        self.require_reset("goal_directions()")
        g = self.sensed_goal()
        return np.tile(g, (self.n_robots, 1)) if g.ndim == 1 else g.copy()

    def observe(self) -> np.ndarray:
        """The current observations (N, obs_dim) float32 (dead robots' rows too: they are
        computed, not used). With ``obs_noise`` each call draws fresh noise."""
        visible = None
        if not self.all_alive and self.params.failed_robots == "vanish":
            visible = self.alive
        rng = self.rng if self.params.obs_noise != (0.0, 0.0) else None
        obs, self.neighbors = observe(
            self.positions,
            self.frame_angles,
            self.sensed_goal(),
            self.field,
            self.params,
            ray_directions=self._rays,
            radii=self.sensing_radii,
            visible=visible,
            rng=rng,
        )
        return obs

    def state(self) -> np.ndarray:
        """The global state: positions (2N), the axis G (2), current obstacle vertices,
        float32. The light source (``goal_point``), fixed for the scenario, is not in it."""
        self.require_reset("state()")
        parts = [self.positions.ravel(), self.goal_dir]
        parts += [poly.ravel() for poly in self.field.polygons]
        return np.concatenate(parts).astype(np.float32)

    @property
    def state_size(self) -> int:
        """The length of ``state()``: the positions (2N), the axis G (2) and two per obstacle
        vertex."""
        return 2 * self.n_robots + 2 + sum(2 * len(ob.vertices) for ob in self.scenario.obstacles)

    # ---- dynamics -------------------------------------------------------------------------
    def to_world(self, actions: np.ndarray) -> np.ndarray:
        """Actions (robot frame, fraction of max_step) -> world displacements (step 1)."""
        a = np.clip(actions, -1.0, 1.0)
        scale = self.params.max_step / np.maximum(np.hypot(a[:, 0], a[:, 1]), 1.0)
        out = np.empty((len(a), 2))
        # From each robot's frame to the world: rotate by +angle.
        out[:, 0], out[:, 1] = to_frame(a[:, 0] * scale, a[:, 1] * scale, self._cos, -self._sin)
        return out

    def move(self, displacement: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the robots go for world ``displacement`` (N, 2) against the obstacles as they
        stand now (step 3); changes nothing. Returns (start, end, contacts): start is after
        moving obstacles pushed robots out, end after cutting the moves at the obstacles."""
        if self.field.has_moving:
            start, pushed = self.field.push_out(self.positions, self.margin)
        else:
            # Static obstacles: robots start outside (validated) and cut_motion keeps them
            # there, so push_out would find nothing (tests check both over long rollouts).
            start, pushed = self.positions, np.zeros(self.n_robots, dtype=bool)
        end, cut = self.field.cut_motion(start, start + displacement, self.margin)
        return start, end, pushed | cut

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance one cycle with (N, 2) float64 actions checked by ``inputs.as_actions``.

        Raises RuntimeError before the first ``reset`` and after truncation."""
        self.require_running()
        p = self.params
        if p.action_noise > 0.0:
            assert self.rng is not None
            actions = actions + p.action_noise * self.rng.standard_normal(actions.shape)
        displacement = self.to_world(actions)
        if p.activation == "asynchronous":
            assert self.rng is not None  # running implies reset made it
            active = self.rng.random(self.n_robots) < p.activation_prob
            displacement[~active] = 0.0
        failed = np.zeros(self.n_robots, dtype=bool)
        if p.failure_rate > 0.0:
            assert self.rng is not None
            failed = self.alive & (self.rng.random(self.n_robots) < p.failure_rate)
            if failed.any():
                self.alive = self.alive & ~failed
                self.failed_count += int(failed.sum())
                self.all_alive = False
        dead = None if self.all_alive else ~self.alive
        if dead is not None:
            displacement[dead] = 0.0

        # The direction each robot sensed before its move (what it acted on), for the reward.
        sensed = self.sensed_goal()
        self.t += 1
        self.field.update(self.t)
        start, end, contacts = self.move(displacement)
        if dead is not None:  # the dead stay put, whatever pushes them
            end = np.where(dead[:, None], self.positions, end)
            start = np.where(dead[:, None], self.positions, start)
            contacts = contacts & ~dead
        self.contact_count += int(contacts.sum())
        self.last_displacement = end - start
        self.positions = end

        obs = self.observe()
        assert self.neighbors is not None
        terms = rewards.reward_terms(
            self.positions,
            self.last_displacement,
            contacts,
            self.neighbors,
            sensed,
            self.params,
            None if self.all_alive else self.alive,
        )
        truncated = self.t >= self.params.max_cycles
        ended = truncated or not self.alive.any()
        self.running = not ended
        total = rewards.total_reward(terms)
        return StepResult(obs, total, terms, contacts, truncated, failed, ended)
