"""A native Stable-Baselines3 ``VecEnv`` over the flocking world, with parameter sharing.

Every robot is one SB3 sub-env; ``n_worlds`` worlds are stepped together, so
``num_envs = n_worlds * n_robots`` and sub-env ``i`` is robot ``i % n_robots`` of world
``i // n_robots``. One policy (SB3's) acts for every robot: parameter sharing, the usual way
to train a homogeneous swarm with a single-agent algorithm.

Why not the PettingZoo -> SuperSuit route (``training.supersuit_route``)? It works, but
``PPO(seed=...)`` fails on it and its time limits reach SB3 as terminal states, so PPO does
not bootstrap the value of a truncated episode. This class steps the array API of
``swarm_env.world.FlockingWorld`` directly (no dicts per step, no loop over robots) and
follows SB3's ``VecEnv`` contract as ``DummyVecEnv`` does:

- An episode ends only by truncation after ``max_cycles`` steps (the env has no
  termination). Then every robot of that world is ``done`` at once, its info has
  ``"TimeLimit.truncated": True`` and ``"terminal_observation"`` (its observation before
  the reset), and the world is reset at once: the observation returned for it is the
  first one of the next episode.
- ``seed(s)`` makes world ``w`` use ``numpy.random.default_rng(s + w)`` at the next
  ``reset()`` (the seeds are used once, as in SB3); automatic resets continue each world's
  generator, as ``FlockingEnv.reset()`` without a seed does. So world ``w`` replays exactly
  what ``flocking_v0.parallel_env(**same_kwargs)`` does after ``reset(seed=s + w)`` (the
  tests check it), and SuperSuit's ``concat_vec_envs_v1`` uses the same ``seed + i`` rule.
- Rewards are float32 ``(num_envs,)``; dones bool ``(num_envs,)``; ``infos`` a list of
  ``num_envs`` fresh dicts, empty except on truncation.
- Each reward term (``swarm_env.rewards.TERMS``) is reported once per step for the whole
  batch, not per robot, to keep ``infos`` cheap: ``infos[0]["reward_terms"]`` maps each
  term's name to a float32 ``(num_envs,)`` array (``infos[0]["contacts"]`` likewise holds
  the bool obstacle contacts). The same dict is ``FlockingVecEnv.reward_terms``.

``get_attr``/``set_attr``/``env_method`` act on the ``FlockingEnv`` that holds each world
(its ``world``, ``params``, ``positions``, ``t``, ``metrics()``, ``render()``...). The
robots of one world share it: ``env_method`` calls a method once per distinct world and
gives that one result to each requested index of the world, and ``set_attr`` on one robot
sets it for its whole world. Those ``FlockingEnv`` objects serve analysis only; stepping or
resetting them through ``env_method`` bypasses this VecEnv's bookkeeping.
"""

from __future__ import annotations

import secrets
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    tile_images,
)

from swarm_env.env import FlockingEnv
from swarm_env.params import FlockingParams
from swarm_env.rewards import TERMS
from swarm_env.world import FlockingWorld

RESET_OPTIONS = ("positions",)
# What step() returns: observations, rewards, dones, infos (a narrower VecEnvStepReturn).
StepBatch = tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]


class FlockingVecEnv(VecEnv):
    """``n_worlds`` flocking worlds as one SB3 ``VecEnv`` of ``n_worlds * n_robots`` robots.

    Args:
        n_worlds: how many independent worlds to step together (>= 1).
        seed: an int >= 0: world ``w`` is seeded with ``seed + w`` at the first ``reset()``
            (as ``seed(seed)`` would do); None draws fresh entropy at the first reset.
        **env_kwargs: the fields of ``swarm_env.params.FlockingParams`` (``n_robots``,
            ``scenario``, ``max_cycles``, ``reward_weights``, ...), exactly as
            ``flocking_v0.parallel_env`` takes them. A bad value raises ``ValueError``, an
            unknown keyword ``TypeError``.

    Call ``reset()`` before the first ``step()``; SB3's algorithms do.
    """

    def __init__(self, n_worlds: int = 4, seed: int | None = None, **env_kwargs: Any) -> None:
        if isinstance(n_worlds, bool) or not isinstance(n_worlds, int) or n_worlds < 1:
            raise ValueError(f"n_worlds must be an int >= 1, got {n_worlds!r}")
        # One FlockingEnv per world: its spaces are the single definition of the spaces,
        # and its analysis methods (metrics, render, positions) read the world we step.
        self.envs = [FlockingEnv(**env_kwargs) for _ in range(n_worlds)]
        self.worlds: list[FlockingWorld] = [e.world for e in self.envs]
        self.params: FlockingParams = self.envs[0].params
        self.n_worlds = n_worlds
        self.n_robots = self.params.n_robots
        self.max_cycles = self.params.max_cycles
        first = self.envs[0].possible_agents[0]
        super().__init__(
            n_worlds * self.n_robots,
            self.envs[0].observation_space(first),
            self.envs[0].action_space(first),
        )
        self.obs_dim = self.params.obs_dim
        self._rngs: list[np.random.Generator | None] = [None] * n_worlds
        self._world_seeds: list[int | None] = [None] * n_worlds
        self._world_options: list[dict[str, Any]] = [{} for _ in range(n_worlds)]
        self._actions: np.ndarray | None = None
        self._needs_reset = True
        self.reward_terms: dict[str, np.ndarray] = {}
        if seed is not None:
            self.seed(seed)

    # ---- seeding and options ----------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int]:
        """World ``w`` uses ``default_rng(seed + w)`` at the next ``reset()``.

        ``None`` draws one fresh seed from the OS (not from numpy's global state), so the
        worlds still differ from one another. Returns each sub-env's seed (robots of one
        world share it), as SB3's ``VecEnv.seed`` returns one per sub-env.
        """
        if seed is None:
            seed = secrets.randbits(32)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be an int >= 0 or None, got {seed!r}")
        seeds = [seed + w for w in range(self.n_worlds)]
        self._world_seeds = list(seeds)
        return [s for s in seeds for _ in range(self.n_robots)]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next ``reset()`` only (as in SB3); automatic resets use none.

        ``options`` is one dict for every world, or a list with one dict per world
        (``n_worlds`` long) or per sub-env (``num_envs`` long: world ``w`` takes entry
        ``w * n_robots``). Known keys: ``"positions"``, an ``(n_robots, 2)`` array of start
        positions (world frame). Unknown keys raise ``ValueError``.
        """
        if options is None:
            per_world: list[dict[str, Any]] = [{} for _ in range(self.n_worlds)]
        elif isinstance(options, dict):
            per_world = [dict(options) for _ in range(self.n_worlds)]
        else:
            opts = list(options)
            if len(opts) == self.n_worlds:
                per_world = [dict(o or {}) for o in opts]
            elif len(opts) == self.num_envs:
                per_world = [dict(opts[w * self.n_robots] or {}) for w in range(self.n_worlds)]
            else:
                raise ValueError(
                    f"options must be a dict or a list of n_worlds={self.n_worlds} or "
                    f"num_envs={self.num_envs} dicts, got a list of {len(opts)}"
                )
        for w, o in enumerate(per_world):
            unknown = sorted(set(o) - set(RESET_OPTIONS))
            if unknown:
                raise ValueError(
                    f"options of world {w}: unknown key(s) {unknown}; known: {list(RESET_OPTIONS)}"
                )
        self._world_options = per_world

    # ---- the VecEnv API ---------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every world (with pending seeds and options, used once); (num_envs, obs_dim)."""
        obs = np.empty((self.num_envs, self.obs_dim), dtype=np.float32)
        n = self.n_robots
        for w, world in enumerate(self.worlds):
            seed = self._world_seeds[w]
            rng = self._rngs[w]
            if seed is not None or rng is None:
                rng = np.random.default_rng(seed)
                self._rngs[w] = rng
            obs[w * n : (w + 1) * n] = world.reset(rng, self._world_options[w].get("positions"))
        self._world_seeds = [None] * self.n_worlds
        self._world_options = [{} for _ in range(self.n_worlds)]
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self.reward_terms = {}
        self._needs_reset = False
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions, (num_envs, 2) in each robot's own frame, for ``step_wait``."""
        self._actions = actions

    def step(self, actions: np.ndarray) -> StepBatch:
        """``step_async`` then ``step_wait``: one step of every world."""
        self.step_async(actions)
        return self.step_wait()

    def step_wait(self) -> StepBatch:
        """Step every world once; truncated worlds are reset at once (see the module doc)."""
        if self._needs_reset:
            raise RuntimeError("step() called before reset()")
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        # float64 as FlockingEnv.actions_to_array makes it, so both APIs move robots alike.
        actions = np.asarray(self._actions, dtype=np.float64)
        self._actions = None
        if actions.shape != (self.num_envs, 2):
            raise ValueError(
                f"actions must have shape (num_envs, 2) = ({self.num_envs}, 2), got {actions.shape}"
            )
        finite = np.isfinite(actions).all(axis=1)
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            raise ValueError(
                f"action of sub-env {i} (world {i // self.n_robots}, robot "
                f"{i % self.n_robots}) is not finite: {actions[i]}"
            )

        n = self.n_robots
        obs = np.empty((self.num_envs, self.obs_dim), dtype=np.float32)
        rewards = np.empty(self.num_envs, dtype=np.float32)
        terms = np.empty((len(TERMS), self.num_envs), dtype=np.float32)
        contacts = np.empty(self.num_envs, dtype=bool)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for w, world in enumerate(self.worlds):
            block = slice(w * n, (w + 1) * n)
            result = world.step(actions[block])
            rewards[block] = result.rewards
            contacts[block] = result.contacts
            for k, name in enumerate(TERMS):
                terms[k, block] = result.terms[name]
            if world.t >= self.max_cycles:
                # Truncation, not termination: SB3 bootstraps V(terminal_observation).
                dones[block] = True
                # SB3 wants one dict per sub-env; rows of this fresh array stay valid.
                infos[block] = [
                    {"TimeLimit.truncated": True, "terminal_observation": row}
                    for row in result.observations
                ]
                rng = self._rngs[w]
                assert rng is not None
                obs[block] = world.reset(rng)
            else:
                obs[block] = result.observations
        self.reward_terms = dict(zip(TERMS, terms, strict=True))
        infos[0]["reward_terms"] = self.reward_terms
        infos[0]["contacts"] = contacts
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Close every world's viewer, if any."""
        for env in self.envs:
            env.close()

    # ---- attributes and methods of the sub-envs -------------------------------------
    def _worlds_of(self, indices: VecEnvIndices) -> list[int]:
        """The world of each requested sub-env index (negative indices count from the end)."""
        out = []
        for i in self._get_indices(indices):
            if not -self.num_envs <= i < self.num_envs:
                raise IndexError(f"sub-env index {i} out of range for num_envs={self.num_envs}")
            out.append((i % self.num_envs) // self.n_robots)
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of each sub-env's world (its ``FlockingEnv``), one per index."""
        return [getattr(self.envs[w], attr_name) for w in self._worlds_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the attribute on the world of each index (so on all that world's robots)."""
        for w in dict.fromkeys(self._worlds_of(indices)):
            setattr(self.envs[w], attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call the method once per distinct world; each index gets its world's result."""
        worlds = self._worlds_of(indices)
        results = {
            w: getattr(self.envs[w], method_name)(*method_args, **method_kwargs)
            for w in dict.fromkeys(worlds)
        }
        return [results[w] for w in worlds]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """Always False: the sub-envs are robots, not gym envs (wrap with ``VecMonitor``)."""
        return [False for _ in self._worlds_of(indices)]

    # ---- rendering --------------------------------------------------------------------
    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per world (not per robot), with ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return [None for _ in self.envs]
        return [env.render() for env in self.envs]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The worlds' frames tiled into one image (``"rgb_array"``), or world 0's window
        (``"human"``). The mode is the ``render_mode`` the env was made with."""
        mode = mode or self.render_mode
        if mode is None or mode != self.render_mode:
            warnings.warn(
                f"render(mode={mode!r}) needs the env made with render_mode={mode!r}; "
                f"it was made with {self.render_mode!r}",
                stacklevel=2,
            )
            return None
        if mode == "human":
            self.envs[0].render()
            return None
        images = [img for img in self.get_images() if img is not None]
        return tile_images(images)
