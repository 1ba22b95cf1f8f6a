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
5. Observations and reward terms are computed for the new state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env import rewards
from swarm_env.obstacles import ObstacleField
from swarm_env.params import FlockingParams
from swarm_env.scenarios import sample_start_positions
from swarm_env.sensing import Neighbors, lidar_directions, observe, to_frame


@dataclass
class StepResult:
    """What one step of the world returns, as arrays over robots."""

    observations: np.ndarray  # (N, obs_dim) float32
    rewards: np.ndarray  # (N,) float64
    terms: dict[str, np.ndarray]  # each (N,) float64, see swarm_env.rewards
    contacts: np.ndarray  # (N,) bool: touched an obstacle this step
    active: np.ndarray  # (N,) bool: moved this step (asynchronous activation)


class FlockingWorld:
    """The world's state and dynamics. See the module docstring for one step."""

    def __init__(self, params: FlockingParams) -> None:
        self.params = params
        self.scenario = params.scenario
        self.goal_dir = self.scenario.goal
        self.field = ObstacleField(self.scenario.obstacles)
        self.n_robots = params.n_robots
        # Robots stop this far short of an obstacle boundary, so they stay strictly outside.
        self.margin = 1e-3 * params.d_u
        self.rng = np.random.default_rng(0)
        self.t = 0
        self.positions = np.zeros((self.n_robots, 2))
        self.start_positions = self.positions.copy()
        self.frame_angles = np.zeros(self.n_robots)
        self._cos, self._sin = np.ones(self.n_robots), np.zeros(self.n_robots)
        self._rays = lidar_directions(self.frame_angles, params.n_lidar_rays)
        self.contact_count = 0
        self.last_displacement = np.zeros((self.n_robots, 2))
        self.neighbors: Neighbors | None = None

    # ---- state ----------------------------------------------------------------------------
    def validate_positions(self, positions: object) -> np.ndarray:
        """Explicit start positions as an (N, 2) float64 array, or a ValueError saying why."""
        try:
            p = np.array(positions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"positions must be a numeric (N, 2) array: {e}") from None
        if p.shape != (self.n_robots, 2):
            raise ValueError(
                f"positions must have shape ({self.n_robots}, 2) for n_robots={self.n_robots}, "
                f"got {p.shape}"
            )
        if not np.all(np.isfinite(p)):
            raise ValueError("positions must be finite (found NaN or inf)")
        if len(np.unique(p, axis=0)) != len(p):
            raise ValueError("positions must be distinct (two robots share a position)")
        self.field.update(0)
        inside = self.field.contains(p)
        if inside.any():
            raise ValueError(
                f"positions must lie outside obstacles; robot(s) {np.flatnonzero(inside)[:10]} "
                "are inside one"
            )
        return p

    def reset(self, rng: np.random.Generator, positions: np.ndarray | None = None) -> np.ndarray:
        """Start an episode; returns the first observations (N, obs_dim)."""
        self.rng = rng
        self.t = 0
        self.field.update(0)
        if positions is None:
            self.positions = sample_start_positions(
                self.scenario, self.n_robots, rng, obstacle_field=self.field
            )
        else:
            self.positions = self.validate_positions(positions)
        if self.params.frame == "goal":
            angle = np.arctan2(self.goal_dir[1], self.goal_dir[0])
            self.frame_angles = np.full(self.n_robots, angle)
        else:
            self.frame_angles = rng.uniform(0.0, 2 * np.pi, self.n_robots)
        self._cos, self._sin = np.cos(self.frame_angles), np.sin(self.frame_angles)
        # Frames are fixed for the episode, so the lidar's ray directions are too.
        self._rays = lidar_directions(self.frame_angles, self.params.n_lidar_rays)
        self.start_positions = self.positions.copy()
        self.contact_count = 0
        self.last_displacement = np.zeros((self.n_robots, 2))
        return self.observe()

    def observe(self) -> np.ndarray:
        """The current observations (N, obs_dim) float32."""
        obs, self.neighbors = observe(
            self.positions,
            self.frame_angles,
            self.goal_dir,
            self.field,
            self.params,
            ray_directions=self._rays,
        )
        return obs

    def state(self) -> np.ndarray:
        """The global state: positions (2N), G (2), current obstacle vertices, float32."""
        parts = [self.positions.ravel(), self.goal_dir]
        parts += [poly.ravel() for poly in self.field.polygons]
        return np.concatenate(parts).astype(np.float32)

    @property
    def state_size(self) -> int:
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
        """Advance one cycle with validated (N, 2) finite actions."""
        displacement = self.to_world(actions)
        if self.params.activation == "asynchronous":
            active = self.rng.random(self.n_robots) < self.params.activation_prob
            displacement[~active] = 0.0
        else:
            active = np.ones(self.n_robots, dtype=bool)

        self.t += 1
        self.field.update(self.t)
        start, end, contacts = self.move(displacement)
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
            self.goal_dir,
            self.params,
        )
        return StepResult(obs, rewards.total_reward(terms), terms, contacts, active)
