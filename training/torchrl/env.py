"""A batched TorchRL env over the flocking world's array API (the ``torchrl`` extra).

``FlockingTorchRLEnv`` steps ``n_worlds`` ``swarm_env.world.FlockingWorld`` objects as one
TorchRL ``EnvBase`` of batch size ``[n_worlds]``. It reads and writes the worlds' arrays
directly: no per-agent dicts and no loop over robots (one loop over worlds per step, as
``training.sb3.vec_env.FlockingVecEnv`` does). It follows TorchRL's multi-agent conventions (those
of ``torchrl.envs.libs.vmas.VmasEnv``): every robot is an agent of the one group
``"agents"`` (``MarlGroupMapType.ALL_IN_ONE_GROUP``), whose entries have the batch shape
``[n_worlds, n_robots]``.

Keys and shapes (W = n_worlds, N = n_robots, O = obs size, S = state size):

======================================  ==============  =======  ================================
key                                     shape           dtype    content
======================================  ==============  =======  ================================
("agents", "observation")               [W, N, O]       float32  each robot's observation
("agents", "action")                    [W, N, 2]       float32  bounded [-1, 1], robot frame
("agents", "reward")                    [W, N, 1]       float32  the reward of the step
("agents", "info", TERM)                [W, N, 1]       float32  each ``swarm_env.rewards.TERMS``
("agents", "info", "contact")           [W, N, 1]       bool     touched an obstacle this step
("agents", "done" / "terminated" /      [W, N, 1]       bool     the world's flags, per robot
"truncated")
"done" / "terminated" / "truncated"     [W, 1]          bool     per world
"state"                                 [W, S]          float32  ``FlockingWorld.state()``
("metrics", NAME)                       [W] (or [W, k]) float64  ``FlockingEnv.metrics()``
======================================  ==============  =======  ================================

The rules, the same as ``FlockingVecEnv``'s and ``FlockingEnv``'s (the world owns them):

- An episode ends only by truncation after ``max_cycles`` steps: then ``done`` and
  ``truncated`` are True for the world and all its robots, ``terminated`` stays False, and
  ``("next", ...)`` holds the last observation of the episode (TorchRL resets the world at
  the next ``reset`` with ``"_reset"``, as ``rollout`` and the collectors do). Stepping a
  world that has ended, or before the first ``reset``, raises ``RuntimeError`` and changes
  nothing.
- Partial resets: ``reset(td)`` with a ``"_reset"`` entry [W, 1] resets the worlds where it
  is True (or, without the root entry, the worlds where any robot's ``("agents", "_reset")``
  is True: a world's robots are reset together); no ``"_reset"`` resets every world. Every
  reset world's start is validated and drawn before any world is reset.
- Seeds: ``set_seed(s)`` makes world ``w`` use ``numpy.random.default_rng(s + w)`` at its
  next reset (each world's seed is used once); other resets continue each world's
  generator, as ``FlockingEnv.reset()`` without a seed does. So world ``w`` replays exactly
  ``flocking_v0.parallel_env(**same_kwargs)`` after ``reset(seed=s + w)`` (the tests check
  it bit for bit). ``set_seed(None)`` draws one fresh base seed from the OS; with no seed at
  all, each world draws fresh entropy at its first reset.
- Actions are checked by the world's rule (``swarm_env.inputs.as_actions``): a non-finite
  action raises ``ValueError`` naming the world and the robot, and changes nothing. Finite
  values are clipped to [-1, 1] and the norm capped at 1 by the world.
- Rewards are the world's float64 rewards as float32; the reward terms likewise. At reset
  the terms are 0 and the contact flag False (nothing has happened yet).
- Metrics: ``("metrics", NAME)`` holds ``FlockingEnv.metrics()`` (the definitions
  ``swarm-env evaluate`` uses) of a world's last state at the step where its episode ends
  (in ``("next", "metrics")`` of that step), and NaN at every other step and at reset.
  Every metric is stored as float64 (ints exactly); list-valued metrics get a trailing
  dimension (``neighbors_at_du`` [W, N], ``neighbor_histogram`` [W, 7]). Scoring reads the
  state only: it changes no observation, reward or generator.
- Bad keyword values raise swarm_env's one-line ``ValueError``, unknown keywords
  ``TypeError`` (``swarm_env.params.FlockingParams.from_kwargs``).
- Robustness options: ``obs_noise``, ``action_noise`` and ``sensing_radius_spread`` act
  in the world as in ``FlockingEnv`` (the observation bounds follow
  ``sensing_radius_max``); ``failure_rate`` > 0 is refused with a ``ValueError``, since
  the agent group has a fixed size and no per-robot done here.

Import this module only with the ``torchrl`` extra installed (without it, the import is a
``ModuleNotFoundError`` naming the extra); ``import training`` does not import it.
"""

from __future__ import annotations

import secrets
import statistics
import time
from typing import Any, Literal

import numpy as np

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
except ModuleNotFoundError as e:  # the extra is not installed: one line naming it
    raise ModuleNotFoundError(
        f"training.torchrl.env needs the torchrl extra "
        f"({str(e.name).split('.')[0]} is not installed): "
        'pip install -e ".[torchrl]" (docs/torchrl.md: the CPU torch first)',
        name=e.name,
    ) from None

from swarm_env.checks import as_choice, as_int
from swarm_env.env import FlockingEnv
from swarm_env.inputs import as_actions, as_seed
from swarm_env.params import FlockingParams, check_memory
from swarm_env.rewards import TERMS
from swarm_env.world import FlockingWorld, ResetPlan

__all__ = ["GROUP", "Adapter", "FlockingTorchRLEnv", "compare_rates", "rollout_rate"]

GROUP = "agents"
"""The name of the one agent group (TorchRL's ``ALL_IN_ONE_GROUP`` convention)."""
DONE_KEYS = ("done", "terminated", "truncated")


class FlockingTorchRLEnv(EnvBase):
    """``n_worlds`` flocking worlds as one batched TorchRL env (see the module docstring).

    Args:
        n_worlds: how many independent worlds to step together (>= 1): the batch size.
        device: the device of the tensordicts (the worlds step on the CPU in NumPy).
        seed: an int >= 0: as ``set_seed(seed)`` (world ``w`` starts with ``seed + w``);
            None (default) leaves each world to draw fresh entropy at its first reset.
        **env_kwargs: the fields of ``swarm_env.params.FlockingParams`` (``n_robots``,
            ``scenario``, ``max_cycles``, ``reward_weights``, ...), exactly as
            ``flocking_v0.parallel_env`` takes them.

    Attributes:
        envs: one ``FlockingEnv`` per world, holding the world stepped here; for analysis
            (``metrics()``, ``render()``, ``positions``): stepping or resetting them bypasses
            this env's bookkeeping.
        worlds: their ``FlockingWorld`` objects.
        group_map: ``{"agents": ["robot_0", ...]}``, as TorchRL's multi-agent envs give it.
    """

    batch_locked = True

    def __init__(
        self,
        n_worlds: int = 4,
        device: torch.device | str = "cpu",
        *,
        seed: int | None = None,
        **env_kwargs: Any,
    ) -> None:
        n_worlds = as_int("n_worlds", n_worlds, ge=1)
        params = FlockingParams.from_kwargs(**env_kwargs)  # checked before any world is built
        if params.failure_rate > 0.0:
            raise ValueError(
                f"failure_rate must be 0 for the TorchRL env (its agent group has a fixed "
                f"size and no per-robot done), got {params.failure_rate!r}; obs_noise, "
                "action_noise and sensing_radius_spread are supported"
            )
        check_memory(
            n_worlds * params.estimated_bytes,
            f"n_worlds={n_worlds} worlds of {params.n_robots} robots",
            "n_worlds × FlockingParams.estimated_bytes",
        )
        super().__init__(device=device, batch_size=torch.Size([n_worlds]))
        self.envs = [FlockingEnv(**env_kwargs) for _ in range(n_worlds)]
        self.worlds: list[FlockingWorld] = [e.world for e in self.envs]
        self.params: FlockingParams = self.envs[0].params
        self.n_worlds = n_worlds
        self.n_robots = self.params.n_robots
        self.obs_dim = self.params.obs_dim
        self.state_size = self.worlds[0].state_size
        self.group_map = {GROUP: list(self.envs[0].possible_agents)}
        self._metric_shapes = _metric_shapes(env_kwargs)
        # Each metric's columns (lo, hi) in the table that _metrics fills, and its shape.
        self._metric_slices: dict[str, tuple[int, int, tuple[int, ...]]] = {}
        lo = 0
        for name, shape in self._metric_shapes.items():
            hi = lo + int(np.prod(shape, dtype=int))
            self._metric_slices[name] = (lo, hi, shape)
            lo = hi
        self._metric_columns = lo
        self._pending_seeds: list[int | None] = [None] * n_worlds
        # The last observations and states, for the worlds a partial reset leaves alone.
        # Each step and reset makes new arrays, so a tensordict handed out never changes.
        self._obs = np.zeros((n_worlds, self.n_robots, self.obs_dim), dtype=np.float32)
        self._state = np.zeros((n_worlds, self.state_size), dtype=np.float32)
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # ---- specs --------------------------------------------------------------------------
    def _make_specs(self) -> None:
        w, n = self.n_worlds, self.n_robots
        space = self.envs[0].observation_space(self.group_map[GROUP][0])
        low = torch.as_tensor(space.low).expand(w, n, self.obs_dim).clone()
        high = torch.as_tensor(space.high).expand(w, n, self.obs_dim).clone()

        def flags(*shape: int) -> Composite:
            return Composite(
                {k: Categorical(2, shape=(*shape, 1), dtype=torch.bool) for k in DONE_KEYS},
                shape=shape,
            )

        info = Composite(
            {name: Unbounded(shape=(w, n, 1), dtype=torch.float32) for name in TERMS},
            shape=(w, n),
        )
        info["contact"] = Categorical(2, shape=(w, n, 1), dtype=torch.bool)
        metrics = Composite(
            {
                name: Unbounded(shape=(w, *shape), dtype=torch.float64)
                for name, shape in self._metric_shapes.items()
            },
            shape=(w,),
        )
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    {
                        "observation": Bounded(
                            low, high, shape=(w, n, self.obs_dim), dtype=torch.float32
                        ),
                        "info": info,
                    },
                    shape=(w, n),
                ),
                "state": Unbounded(shape=(w, self.state_size), dtype=torch.float32),
                "metrics": metrics,
            },
            shape=(w,),
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    {"action": Bounded(-1.0, 1.0, shape=(w, n, 2), dtype=torch.float32)},
                    shape=(w, n),
                )
            },
            shape=(w,),
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    {"reward": Unbounded(shape=(w, n, 1), dtype=torch.float32)}, shape=(w, n)
                )
            },
            shape=(w,),
        )
        done = flags(w)
        done[GROUP] = flags(w, n)
        self.done_spec = done

    # ---- seeding ------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """World ``w`` uses ``default_rng(seed + w)`` at its next reset (once)."""
        if seed is None:
            seed = secrets.randbits(32)
        checked = as_seed(seed)
        assert checked is not None
        self._pending_seeds = [checked + w for w in range(self.n_worlds)]

    # ---- reset --------------------------------------------------------------------------
    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray:
        """Which worlds to reset, (W,) bool, from ``"_reset"`` (see the module docstring)."""
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
            if reset is None:
                agents = tensordict.get((GROUP, "_reset"), None)
                if agents is not None:
                    reset = agents.reshape(self.n_worlds, -1).any(-1)
            if reset is not None:
                return reset.reshape(self.n_worlds).cpu().numpy().astype(bool)
        return np.ones(self.n_worlds, dtype=bool)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        chosen = np.flatnonzero(self._reset_mask(tensordict)).tolist()
        plans: list[ResetPlan] = []
        try:
            for w in chosen:
                try:
                    plans.append(self.worlds[w].plan_reset(self._pending_seeds[w]))
                except ValueError as e:
                    raise ValueError(f"reset of world {w}: {e}") from None
        except BaseException:
            for plan in plans:
                plan.cancel()
            raise
        obs, state = self._obs.copy(), self._state.copy()
        for w, plan in zip(chosen, plans, strict=True):
            obs[w] = self.worlds[w].apply_reset(plan)
            state[w] = self.worlds[w].state()
            self._pending_seeds[w] = None
        self._obs, self._state = obs, state
        w, n = self.n_worlds, self.n_robots
        terms = np.zeros((w, n, len(TERMS)), dtype=np.float32)
        contacts = np.zeros((w, n), dtype=bool)
        return self._output(obs, None, terms, contacts, np.zeros(w, dtype=bool), state, {})

    # ---- step ---------------------------------------------------------------------------
    def _robot(self, i: int) -> str:
        """Robot ``i`` of the flattened batch as an error message names it."""
        return f"world {i // self.n_robots}, robot {i % self.n_robots}"

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        for w, world in enumerate(self.worlds):
            if not world.running:
                raise RuntimeError(
                    f"step() of world {w} called before reset() or after its episode ended "
                    "(truncated at max_cycles); reset it (reset() with '_reset')"
                )
        w_count, n = self.n_worlds, self.n_robots
        given = tensordict.get((GROUP, "action")).detach().cpu().numpy()
        if given.shape != (w_count, n, 2):
            raise ValueError(
                f"actions must have shape (n_worlds, n_robots, 2) = ({w_count}, {n}, 2), "
                f"got {given.shape}"
            )
        actions = as_actions(
            given.reshape(w_count * n, 2), w_count * n, self._robot, f"({w_count * n}, 2)"
        )
        obs = np.empty((w_count, n, self.obs_dim), dtype=np.float32)
        rewards = np.empty((w_count, n), dtype=np.float32)
        terms = np.empty((w_count, n, len(TERMS)), dtype=np.float32)
        contacts = np.empty((w_count, n), dtype=bool)
        truncated = np.zeros(w_count, dtype=bool)
        state = np.empty((w_count, self.state_size), dtype=np.float32)
        ended: dict[int, dict[str, Any]] = {}
        for w, world in enumerate(self.worlds):
            result = world.step(actions[w * n : (w + 1) * n])
            obs[w] = result.observations
            rewards[w] = result.rewards
            contacts[w] = result.contacts
            for k, name in enumerate(TERMS):
                terms[w, :, k] = result.terms[name]
            state[w] = world.state()
            if result.truncated:
                truncated[w] = True
                ended[w] = self.envs[w].metrics()
        self._obs, self._state = obs, state
        return self._output(obs, rewards, terms, contacts, truncated, state, ended)

    def _output(
        self,
        obs: np.ndarray,
        rewards: np.ndarray | None,
        terms: np.ndarray,
        contacts: np.ndarray,
        truncated: np.ndarray,
        state: np.ndarray,
        ended: dict[int, dict[str, Any]],
    ) -> TensorDictBase:
        """The tensordict of a reset (``rewards`` None) or a step, on ``self.device``.

        Built with ``TensorDict._new_unsafe``, which skips the per-entry checks of the
        public constructor (they cost more than the rest of the adapter): every shape here
        is made to match the specs, and ``check_env_specs`` in the tests holds them to it.
        """
        w, n = self.n_worlds, self.n_robots
        agents_shape = torch.Size((w, n))
        trunc = torch.from_numpy(truncated).reshape(w, 1)
        trunc_agents = trunc.reshape(w, 1, 1).expand(w, n, 1).clone()
        terms_t = torch.from_numpy(terms)
        info: dict[str, torch.Tensor] = {
            name: terms_t[..., k : k + 1] for k, name in enumerate(TERMS)
        }
        info["contact"] = torch.from_numpy(contacts).reshape(w, n, 1)
        group: dict[str, Any] = {
            "observation": torch.from_numpy(obs),
            "info": TensorDict._new_unsafe(info, batch_size=agents_shape),
            "done": trunc_agents,
            "terminated": torch.zeros((w, n, 1), dtype=torch.bool),
            "truncated": trunc_agents.clone(),
        }
        if rewards is not None:
            group["reward"] = torch.from_numpy(rewards).reshape(w, n, 1)
        out = TensorDict._new_unsafe(
            {
                GROUP: TensorDict._new_unsafe(group, batch_size=agents_shape),
                "state": torch.from_numpy(state),
                "metrics": self._metrics(ended),
                "done": trunc,
                "terminated": torch.zeros((w, 1), dtype=torch.bool),
                "truncated": trunc.clone(),
            },
            batch_size=self.batch_size,
        )
        return out if self.device.type == "cpu" else out.to(self.device)

    def _metrics(self, ended: dict[int, dict[str, Any]]) -> TensorDictBase:
        """The metrics sub-tensordict: ``ended[w]`` for the worlds that ended, NaN elsewhere.

        Every metric is a view of one fresh (W, columns) array, which is cheaper than one
        array per metric."""
        table = np.full((self.n_worlds, self._metric_columns), np.nan)
        for world, metrics in ended.items():
            for name, (lo, hi, _) in self._metric_slices.items():
                table[world, lo:hi] = np.ravel(metrics[name])
        values = torch.from_numpy(table)
        return TensorDict._new_unsafe(
            {
                name: values[:, lo:hi].reshape(self.n_worlds, *shape)
                for name, (lo, hi, shape) in self._metric_slices.items()
            },
            batch_size=self.batch_size,
        )

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close every world's viewer, if any."""
        for env in self.envs:
            env.close()
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}(n_worlds={self.n_worlds}, n_robots={self.n_robots}, "
            f"scenario={self.params.scenario.name!r}, device={self.device})"
        )


def _metric_shapes(env_kwargs: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """Each metric's name and per-world shape, read from one probe world's ``metrics()``, so
    that the spec follows ``FlockingEnv.metrics()`` whatever it holds."""
    probe = FlockingEnv(**env_kwargs)
    probe.reset(seed=0)
    return {name: np.shape(value) for name, value in probe.metrics().items()}


Adapter = Literal["torchrl", "vecenv"]


def rollout_rate(
    n_worlds: int,
    n_robots: int,
    *,
    steps: int = 200,
    scenario: str = "fig7",
    seed: int = 0,
    repeats: int = 5,
    adapter: Adapter = "torchrl",
) -> dict[str, Any]:
    """Stepping throughput with random actions through ``FlockingTorchRLEnv`` (or, with
    ``adapter="vecenv"``, the same measurement through the raw SB3 ``FlockingVecEnv``).

    The env is built with ``max_cycles`` above every step taken, so only steps are timed (no
    reset). Actions are drawn before timing; after one warm-up repeat, ``repeats`` timed
    repeats of ``steps`` steps each; the median repeat gives the rates. Returns a dict with
    ``robot_steps_per_s`` (robots × worlds × steps per second), ``env_steps_per_s`` (batched
    steps per second), ``ms_per_step`` and the raw ``repeat_s``.
    """
    n_worlds = as_int("n_worlds", n_worlds, ge=1)
    n_robots = as_int("n_robots", n_robots, ge=1)
    steps = as_int("steps", steps, ge=1)
    repeats = as_int("repeats", repeats, ge=1)
    as_choice("adapter", adapter, ("torchrl", "vecenv"))
    kwargs: dict[str, Any] = {
        "n_robots": n_robots,
        "scenario": scenario,
        "max_cycles": (repeats + 1) * steps,
    }
    rng = np.random.default_rng(seed)
    bank = rng.uniform(-1, 1, (16, n_worlds, n_robots, 2)).astype(np.float32)
    if adapter == "torchrl":
        env = FlockingTorchRLEnv(n_worlds, seed=seed, **kwargs)
        td = env.reset()
        actions = [torch.from_numpy(a) for a in bank]

        def step(i: int) -> None:
            td.set((GROUP, "action"), actions[i % len(actions)])
            env.step(td)

    else:
        from training.sb3.vec_env import FlockingVecEnv

        venv = FlockingVecEnv(n_worlds, seed=seed, torch_threads=None, **kwargs)
        venv.reset()
        flat = [a.reshape(n_worlds * n_robots, 2) for a in bank]

        def step(i: int) -> None:
            venv.step_async(flat[i % len(flat)])
            venv.step_wait()

    times = []
    for r in range(repeats + 1):
        t0 = time.perf_counter()
        for i in range(steps):
            step(i)
        if r:  # the first repeat warms up
            times.append(time.perf_counter() - t0)
    per = statistics.median(times) / steps
    return {
        "adapter": adapter,
        "scenario": scenario,
        "n_worlds": n_worlds,
        "n_robots": n_robots,
        "steps": steps,
        "repeats": repeats,
        "repeat_s": [round(t, 4) for t in times],
        "ms_per_step": round(1e3 * per, 4),
        "env_steps_per_s": round(1.0 / per, 3),
        "robot_steps_per_s": round(n_worlds * n_robots / per, 1),
    }


def compare_rates(
    n_worlds: int, n_robots: int, *, rounds: int = 3, **kwargs: Any
) -> dict[str, Any]:
    """``rollout_rate`` through the raw ``FlockingVecEnv`` and through this env, in
    ``rounds`` interleaved rounds (the machine may be shared: interleaving spreads its noise
    over both); the median of each adapter's rounds and their ratio (TorchRL / raw).
    ``kwargs`` go to ``rollout_rate``."""
    rounds = as_int("rounds", rounds, ge=1)
    adapters: tuple[Adapter, ...] = ("vecenv", "torchrl")
    found: dict[str, list[float]] = {a: [] for a in adapters}
    for _ in range(rounds):
        for adapter in adapters:
            rate = rollout_rate(n_worlds, n_robots, adapter=adapter, **kwargs)
            found[adapter].append(rate["robot_steps_per_s"])
    raw, ours = statistics.median(found["vecenv"]), statistics.median(found["torchrl"])
    return {
        "n_worlds": n_worlds,
        "n_robots": n_robots,
        "vecenv_robot_steps_per_s": raw,
        "torchrl_robot_steps_per_s": ours,
        "ratio": round(ours / raw, 3),
        "rounds": found,
    }


if __name__ == "__main__":  # python -m training.torchrl.env: the two sizes the issue names
    for size in ((16, 20), (4, 100)):
        row = compare_rates(*size, steps=200, repeats=3)
        print(
            f"{row['n_worlds']} worlds x {row['n_robots']} robots: FlockingVecEnv "
            f"{row['vecenv_robot_steps_per_s']:.0f}, FlockingTorchRLEnv "
            f"{row['torchrl_robot_steps_per_s']:.0f} robot-steps/s, ratio {row['ratio']:.2f}",
            flush=True,
        )
