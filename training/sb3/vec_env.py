"""A native Stable-Baselines3 ``VecEnv`` over the flocking world, with parameter sharing.

Every robot is one SB3 sub-env; ``n_worlds`` worlds are stepped together, so
``num_envs = n_worlds * n_robots`` and sub-env ``i`` is robot ``i % n_robots`` of world
``i // n_robots``. One policy (SB3's) acts for every robot: parameter sharing, the usual way
to train a homogeneous swarm with a single-agent algorithm.

Why not the PettingZoo -> SuperSuit route (``training.sb3.supersuit_route``)? It works, but
``PPO(seed=...)`` fails on it and its time limits reach SB3 as terminal states, so PPO does
not bootstrap the value of a truncated episode. This class steps the array API of
``swarm_env.world.FlockingWorld`` directly (no dicts per step, no loop over robots) and
follows SB3's ``VecEnv`` contract as ``DummyVecEnv`` does:

- Without failures (``failure_rate`` = 0, the default) an episode ends only by truncation
  after ``max_cycles`` steps (the env has no other termination). Then every robot of that
  world is ``done`` at once, its info has ``"TimeLimit.truncated": True`` and
  ``"terminal_observation"`` (its observation before the reset), and the world is reset at
  once: the observation returned for it is the first one of the next episode.
- ``seed(s)`` makes world ``w`` use ``numpy.random.default_rng(s + w)`` at the next
  ``reset()`` (the seeds are used once, as in SB3); automatic resets continue each world's
  generator, as ``FlockingEnv.reset()`` without a seed does. So world ``w`` replays exactly
  what ``flocking_v0.parallel_env(**same_kwargs)`` does after ``reset(seed=s + w)`` (the
  tests check it), and SuperSuit's ``concat_vec_envs_v1`` uses the same ``seed + i`` rule.
  Pending seeds and options live in SB3's own ``_seeds`` and ``_options`` (one entry per
  sub-env; the robots of a world share their world's).
- The world owns the episode rules (seed rule, start positions, truncation, action
  validation in ``swarm_env.inputs``); this class only reshapes, so an input is accepted or
  refused exactly as ``FlockingEnv`` does it, and a refused ``reset``, ``set_options`` or
  ``step`` changes nothing (``reset`` checks and draws every world's start before it resets
  any). A step is one step of every world: the automatic resets of the worlds that ended in
  it are drawn only once every world has stepped, and applied only if all of them could be
  drawn; if one cannot (a start region too crowded to place the robots), ``step`` raises
  ``ValueError`` naming the world, every world has taken the step, and ``step`` then
  raises ``RuntimeError`` until ``reset()``, which recovers.
- Robot failures (``failure_rate`` > 0) keep the shapes fixed with frozen rows. A robot
  that fails is ``done`` at its failure step as a termination (``"TimeLimit.truncated":
  False``, so SB3 does not bootstrap; ``"terminal_observation"`` its last observation;
  ``"failed": True``). From then until its world resets, its row is frozen: observation
  zeros (no live robot sees that: the goal slot of a live one is a unit vector), reward 0,
  terms 0, no contact, action ignored (not even checked: a NaN there is accepted, as
  ``FlockingEnv`` ignores an action given for a failed agent), ``done`` False. When the
  world ends (truncation, or its last robot failed) every row is ``done``: a live robot
  truncated as above, a frozen row terminated on its zeros (so the absorbing state's
  value is trained to 0). With failures on, ``infos[0]["alive"]`` is a bool
  ``(num_envs,)`` mask of the rows whose returned observation is a live robot's, for
  learners that mask. A caveat for logs: SB3's ``VecMonitor`` counts a frozen stretch as
  one more episode (return 0).
- Rewards are float32 ``(num_envs,)``; dones bool ``(num_envs,)``; ``infos`` a list of
  ``num_envs`` fresh dicts, empty except on truncation and failure.
- Each reward term (``swarm_env.rewards.TERMS``) is reported once per step for the whole
  batch, not per robot, to keep ``infos`` cheap: ``infos[0]["reward_terms"]`` maps each
  term's name to a float32 ``(num_envs,)`` array (``infos[0]["contacts"]`` likewise holds
  the bool obstacle contacts). The same dict is ``FlockingVecEnv.reward_terms``. After
  ``reset()``, ``reset_infos[0]`` holds the same two keys, zeros and no contact.

- Scoring while training: with ``metrics_worlds = k`` (0 by default), the first ``k`` worlds
  are scored at each episode end, on their last state before the automatic reset, by
  ``FlockingEnv.metrics()`` (the definitions ``swarm-env evaluate`` uses):
  ``infos[0]["final_metrics"]`` maps each such world's index to its metrics dict, only at
  a step where one of them ended (the same dict is ``FlockingVecEnv.final_metrics``).
  ``training.sb3.callbacks.PaperMetricsCallback`` turns it on and logs them. Scoring reads the
  state only: observations, rewards and generators are the same with it on or off.
- torch's threads: see ``torch_threads`` in the class docstring. By default the VecEnv sets
  torch to one thread unless the process chose a count: small MLPs trained by PPO on the
  CPU run no faster with torch's default of one thread per core, and far slower when the
  cores are shared.

``get_attr``/``set_attr``/``env_method`` act on the ``FlockingEnv`` that holds each world
(its ``world``, ``params``, ``positions``, ``t``, ``metrics()``, ``render()``...). The
robots of one world share it: ``env_method`` calls a method once per distinct world and
gives that one result to each requested index of the world, and ``set_attr`` on one robot
sets it for its whole world. Those ``FlockingEnv`` objects serve analysis only; stepping or
resetting them through ``env_method`` bypasses this VecEnv's bookkeeping.
"""

from __future__ import annotations

import os
import secrets
import warnings
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    tile_images,
)

from swarm_env.checks import as_int
from swarm_env.env import FlockingEnv
from swarm_env.inputs import as_actions, as_seed, reset_options
from swarm_env.params import FlockingParams, check_memory
from swarm_env.rewards import TERMS
from swarm_env.world import FlockingWorld, ResetPlan, StepResult

# What step() returns: observations, rewards, dones, infos (a narrower VecEnvStepReturn).
StepBatch = tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]
TorchThreads = int | Literal["auto"] | None
# Environment variables through which a process chooses torch's (OpenMP/MKL) thread count.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def torch_threads_are_default() -> bool:
    """True if torch's intra-op thread count looks like torch's own start-up default.

    torch starts with one thread per physical core unless ``OMP_NUM_THREADS`` or
    ``MKL_NUM_THREADS`` is set; its inter-op pool has the same default and is rarely changed,
    so a count equal to ``torch.get_num_interop_threads()``, with neither variable set, is
    taken as "nobody chose". (A count set by ``torch.set_num_threads`` to exactly the number
    of cores cannot be told from the default: pass ``torch_threads=None`` to keep it.)
    """
    if any(os.environ.get(name) for name in THREAD_VARIABLES):
        return False
    return torch.get_num_threads() == torch.get_num_interop_threads()


def check_torch_threads(torch_threads: object) -> TorchThreads:
    """``torch_threads`` checked: ``"auto"``, ``None`` or an int >= 1, else ``ValueError``."""
    if torch_threads is None:
        return None
    if isinstance(torch_threads, str) and torch_threads == "auto":
        return "auto"
    return as_int("torch_threads", torch_threads, ge=1, hint="or 'auto', or None")


def apply_torch_threads(torch_threads: object = "auto") -> TorchThreads:
    """Set torch's thread count as ``FlockingVecEnv(torch_threads=...)`` documents; returns
    the checked value. A bad value raises ``ValueError`` and changes nothing."""
    checked = check_torch_threads(torch_threads)
    if checked == "auto":
        if torch.get_num_threads() > 1 and torch_threads_are_default():
            torch.set_num_threads(1)
    elif checked is not None:
        torch.set_num_threads(checked)
    return checked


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
        torch_threads: torch's intra-op thread count, which is per process: set once, here.

            - ``"auto"`` (default): set it to 1 if it is still torch's start-up default
              (one thread per core: ``torch_threads_are_default``) and above 1; a count the
              process chose (``torch.set_num_threads``, ``OMP_NUM_THREADS`` or
              ``MKL_NUM_THREADS``) is left as it is.
            - an int >= 1: ``torch.set_num_threads(torch_threads)``.
            - ``None``: leave torch alone.

            Why 1 by default: the policies trained on this env are small MLPs on the CPU,
            whose matrix products are too small to gain from threads, while every parallel
            operation waits at OpenMP's barrier for all its threads; when another process
            holds a core (a second run, a test suite), that wait is for a descheduled
            thread, and a hand-written SB3 script with torch's default ran several times
            slower than with one thread on a shared 2-core machine (docs/training.md gives
            the measurement). ``swarm-env train`` sets its own count (``torch_threads`` of
            the config, 1 by default).
        metrics_worlds: how many worlds (the first ones) are scored at each episode end (see
            the module docstring); 0 (default) scores none. Also settable later as the
            ``metrics_worlds`` attribute, as ``PaperMetricsCallback`` does.

    Call ``reset()`` before the first ``step()``; SB3's algorithms do.
    """

    def __init__(
        self,
        n_worlds: int = 4,
        seed: int | None = None,
        *,
        torch_threads: TorchThreads = "auto",
        metrics_worlds: int = 0,
        **env_kwargs: Any,
    ) -> None:
        n_worlds = as_int("n_worlds", n_worlds, ge=1)
        as_int("metrics_worlds", metrics_worlds, ge=0, le=n_worlds)
        torch_threads = check_torch_threads(torch_threads)
        params = FlockingParams.from_kwargs(**env_kwargs)  # checked before any world is built
        check_memory(
            n_worlds * params.estimated_bytes,
            f"n_worlds={n_worlds} worlds of {params.n_robots} robots",
            "n_worlds × FlockingParams.estimated_bytes",
        )
        # One FlockingEnv per world: its spaces are the single definition of the spaces,
        # and its analysis methods (metrics, render, positions) read the world we step.
        self.envs = [FlockingEnv(**env_kwargs) for _ in range(n_worlds)]
        self.worlds: list[FlockingWorld] = [e.world for e in self.envs]
        self.params: FlockingParams = self.envs[0].params
        self.n_worlds = n_worlds
        self.n_robots = self.params.n_robots
        first = self.envs[0].possible_agents[0]
        super().__init__(
            n_worlds * self.n_robots,
            self.envs[0].observation_space(first),
            self.envs[0].action_space(first),
        )
        self.obs_dim = self.params.obs_dim
        self._actions: np.ndarray | None = None
        # Why the last step's automatic reset failed (step refuses until reset()), or None.
        self._reset_failure: str | None = None
        self.reward_terms: dict[str, np.ndarray] = {}
        self.final_metrics: dict[int, dict[str, Any]] = {}
        self._metrics_worlds = 0
        self.metrics_worlds = metrics_worlds
        if seed is not None:
            self.seed(seed)
        apply_torch_threads(torch_threads)

    @property
    def metrics_worlds(self) -> int:
        """How many worlds (the first ones) are scored at each episode end; 0: none."""
        return self._metrics_worlds

    @metrics_worlds.setter
    def metrics_worlds(self, value: int) -> None:
        self._metrics_worlds = as_int("metrics_worlds", value, ge=0, le=self.n_worlds)

    # ---- seeding and options ----------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int | None]:
        """World ``w`` uses ``default_rng(seed + w)`` at the next ``reset()``.

        ``None`` draws one fresh seed from the OS (not from numpy's global state), so the
        worlds still differ from one another. Returns each sub-env's seed (robots of one
        world share it), as SB3's ``VecEnv.seed`` returns one per sub-env; they are kept in
        SB3's ``_seeds`` until that reset uses them.
        """
        if seed is None:
            seed = secrets.randbits(32)
        seed = as_seed(seed)
        assert seed is not None
        self._seeds = [seed + w for w in range(self.n_worlds) for _ in range(self.n_robots)]
        return list(self._seeds)

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next ``reset()`` only (as in SB3); automatic resets use none.

        ``options`` is one dict for every world, or a list with one dict per world
        (``n_worlds`` long) or per sub-env (``num_envs`` long: world ``w`` takes entry
        ``w * n_robots``). Known keys: ``"positions"``, an ``(n_robots, 2)`` array of start
        positions (world frame, checked at once by the world's rule). Unknown keys are named
        in a warning and ignored, as by ``FlockingEnv.reset`` (``swarm_env.inputs``); bad
        positions raise ``ValueError`` and leave the pending options as they were. They
        are kept in SB3's ``_options`` (the robots of a world share their world's dict).
        """
        if options is None or isinstance(options, Mapping):
            given: list[object] = [options] * self.n_worlds
        elif isinstance(options, (list, tuple)) and len(options) == self.n_worlds:
            given = list(options)
        elif isinstance(options, (list, tuple)) and len(options) == self.num_envs:
            given = [options[w * self.n_robots] for w in range(self.n_worlds)]
        else:
            size = f"a list of {len(options)}" if isinstance(options, (list, tuple)) else options
            raise ValueError(
                f"options must be a dict or a list of n_worlds={self.n_worlds} or "
                f"num_envs={self.num_envs} dicts, got {size!r}"
            )
        per_world: list[dict[str, Any]] = []
        for w, o in enumerate(given):
            positions = reset_options(o, where=f"options of world {w}")
            if positions is None:
                per_world.append({})
                continue
            try:
                per_world.append({"positions": self.worlds[w].check_positions(positions)})
            except ValueError as e:
                raise ValueError(f"options of world {w}: {e}") from None
        self._options = [o for o in per_world for _ in range(self.n_robots)]

    # ---- the VecEnv API ---------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every world (with pending seeds and options, used once); (num_envs, obs_dim).

        Every world's start is validated and drawn before any world is reset, so a refused
        reset (``ValueError``) leaves every world, and the pending seeds and options, as
        they were."""
        n = self.n_robots
        plans: list[ResetPlan] = []
        try:
            for w, world in enumerate(self.worlds):
                try:
                    seed, options = self._seeds[w * n], self._options[w * n]
                    plan = world.plan_reset(seed, options.get("positions"))
                except ValueError as e:
                    raise ValueError(f"reset of world {w}: {e}") from None
                plans.append(plan)
        except BaseException:
            for plan in plans:
                plan.cancel()
            raise
        obs = np.empty((self.num_envs, self.obs_dim), dtype=np.float32)
        for w, (world, plan) in enumerate(zip(self.worlds, plans, strict=True)):
            obs[w * n : (w + 1) * n] = world.apply_reset(plan)
        self._reset_failure = None
        self._reset_seeds()
        self._reset_options()
        # The keys of a step's infos[0], each term 0.0 and no contact: no step has been taken.
        self.reward_terms = {name: np.zeros(self.num_envs, dtype=np.float32) for name in TERMS}
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self.reset_infos[0] = {
            "reward_terms": self.reward_terms,
            "contacts": np.zeros(self.num_envs, dtype=bool),
        }
        self.final_metrics = {}
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Check and store the actions, (num_envs, 2) in each robot's own frame, for
        ``step_wait``. Bad actions raise ``ValueError`` naming the sub-env (the world's
        rule, ``swarm_env.inputs.as_actions``, as ``FlockingEnv`` uses) and change nothing."""
        self._require_running()
        live = None  # the frozen rows of failed robots: their actions are ignored
        if not all(world.all_alive for world in self.worlds):
            live = np.concatenate([world.alive for world in self.worlds])
        self._actions = as_actions(
            actions, self.num_envs, self._sub_env, f"(num_envs, 2) = ({self.num_envs}, 2)", live
        )

    def _require_running(self) -> None:
        """RuntimeError unless every world is under way: before the first ``reset()``, or
        after an automatic reset failed (then the VecEnv waits for ``reset()``)."""
        if self._reset_failure is not None:
            raise RuntimeError(
                f"{self._reset_failure}; the step was taken by every world, the world(s) "
                "that ended wait for a reset: call reset()"
            )
        for world in self.worlds:  # every world is reset together: one check for most
            world.require_running()

    def _sub_env(self, i: int) -> str:
        """Sub-env ``i`` as an error message names it."""
        return f"sub-env {i} (world {i // self.n_robots}, robot {i % self.n_robots})"

    def step(self, actions: np.ndarray) -> StepBatch:
        """``step_async`` then ``step_wait``: one step of every world."""
        self.step_async(actions)
        return self.step_wait()

    def step_wait(self) -> StepBatch:
        """Step every world once; truncated worlds are reset at once (see the module doc)."""
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None

        n = self.n_robots
        obs = np.empty((self.num_envs, self.obs_dim), dtype=np.float32)
        rewards = np.empty(self.num_envs, dtype=np.float32)
        terms = np.empty((len(TERMS), self.num_envs), dtype=np.float32)
        contacts = np.empty(self.num_envs, dtype=bool)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        final: dict[int, dict[str, Any]] = {}
        failures = self.params.failure_rate > 0.0
        alive = np.ones(self.num_envs, dtype=bool) if failures else None
        ended: list[int] = []  # the worlds to reset, once every world has stepped
        for w, world in enumerate(self.worlds):
            block = slice(w * n, (w + 1) * n)
            dead_before = None if world.all_alive else ~world.alive
            result = world.step(actions[block])
            rewards[block] = result.rewards
            contacts[block] = result.contacts
            for k, name in enumerate(TERMS):
                terms[k, block] = result.terms[name]
            if dead_before is not None:  # frozen rows: no reward, no contact
                rewards[block][dead_before] = 0.0
                terms[:, block][:, dead_before] = 0.0
                contacts[block][dead_before] = False
            if result.ended:
                dones[block] = True
                if dead_before is None and not result.failed.any():
                    # Truncation, not termination: SB3 bootstraps V(terminal_observation).
                    # SB3 wants one dict per sub-env; rows of this fresh array stay valid.
                    infos[block] = [
                        {"TimeLimit.truncated": True, "terminal_observation": row}
                        for row in result.observations
                    ]
                else:
                    infos[block] = self._ended_infos(result, dead_before)
                if w < self._metrics_worlds:  # scored before the reset replaces the state
                    final[w] = self.envs[w].metrics()
                ended.append(w)
            else:
                obs[block] = result.observations
                if dead_before is not None:
                    obs[block][dead_before] = 0.0
                if result.failed.any():
                    for i in np.flatnonzero(result.failed).tolist():
                        # A termination: SB3 does not bootstrap; the row is frozen from now.
                        dones[w * n + i] = True
                        infos[w * n + i] = {
                            "TimeLimit.truncated": False,
                            "terminal_observation": result.observations[i],
                            "failed": True,
                        }
                    obs[block][result.failed] = 0.0
                if alive is not None:
                    alive[block] = world.alive
        for w, plan in zip(ended, self._plan_resets(ended), strict=True):
            obs[w * n : (w + 1) * n] = self.worlds[w].apply_reset(plan)
        self.reward_terms = dict(zip(TERMS, terms, strict=True))
        infos[0]["reward_terms"] = self.reward_terms
        infos[0]["contacts"] = contacts
        if alive is not None:
            infos[0]["alive"] = alive
        self.final_metrics = final
        if final:
            infos[0]["final_metrics"] = final
        return obs, rewards, dones, infos

    def _plan_resets(self, ended: list[int]) -> list[ResetPlan]:
        """The automatic resets of the worlds that ended in this step (no seed: each
        world's generator goes on), all drawn before any is applied. If one cannot be
        drawn (a start region too crowded to place the robots), the others' draws are
        given back and ``ValueError`` names the world; every world has then taken the step
        and the ended ones wait: ``step`` raises ``RuntimeError`` until ``reset()``, which
        plans every world again (as ``reset()`` always does) and recovers."""
        plans: list[ResetPlan] = []
        try:
            for w in ended:
                try:
                    plans.append(self.worlds[w].plan_reset())
                except ValueError as e:
                    self._reset_failure = f"the automatic reset of world {w} failed: {e}"
                    raise ValueError(
                        f"{self._reset_failure}; every world took this step, and the "
                        "VecEnv now needs reset()"
                    ) from None
        except BaseException:
            for plan in plans:
                plan.cancel()
            raise
        return plans

    @staticmethod
    def _ended_infos(result: StepResult, dead_before: np.ndarray | None) -> list[dict[str, Any]]:
        """The infos of a world that ended (truncated, or its last robot failed) with
        failures in it: a robot alive at the end is truncated (bootstrapped) if the world
        was truncated; one that failed in this step terminates on its last observation; one
        that failed before terminates on its frozen row of zeros."""
        zeros = np.zeros_like(result.observations[0])
        out = []
        for row, failed, dead in zip(
            result.observations,
            result.failed.tolist(),
            (np.zeros_like(result.failed) if dead_before is None else dead_before).tolist(),
            strict=True,
        ):
            if dead:
                out.append({"TimeLimit.truncated": False, "terminal_observation": zeros})
            elif failed:
                out.append(
                    {"TimeLimit.truncated": False, "terminal_observation": row, "failed": True}
                )
            else:
                out.append({"TimeLimit.truncated": result.truncated, "terminal_observation": row})
        return out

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
