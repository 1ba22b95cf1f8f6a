"""A BenchMARL task for the flocking env (the ``benchmarl`` extra), backed by
``training.torchrl.env.FlockingTorchRLEnv``.

One task per scenario (``FlockingTask.FIG7``, ``OPEN``, ``FIG9``, ``CORRIDOR``): the
task name is the scenario, the task config the other keyword arguments of
``flocking_v0.parallel_env`` (``FlockingTaskConfig``). BenchMARL's vectorised collection uses
the env's batch directly: ``num_envs`` worlds per env, seeded ``seed + w``.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from training.torchrl.benchmarl import FlockingTask

    task = FlockingTask.FIG7.get_task({"n_robots": 10, "max_cycles": 200})
    Experiment(task, MappoConfig.get_from_yaml(), MlpConfig.get_from_yaml(), seed=0,
               config=ExperimentConfig.get_from_yaml()).run()

``examples/benchmarl_fig7.py`` is the whole example. The actor reads
``("agents", "observation")``; MAPPO's centralised critic reads ``"state"``
(``FlockingWorld.state()``); the reward terms (``("agents", "info", ...)``) and, at episode
ends, the paper's metrics (``"metrics"``) are in every collected batch, and ``log_info``
logs the mean of each metric over the episodes that ended in a batch.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

try:
    import torch
    from benchmarl.environments.common import Task, TaskClass
    from tensordict import TensorDictBase
    from torchrl.data import Composite
    from torchrl.envs import EnvBase
except ModuleNotFoundError as e:  # the extra is not installed: one line naming it
    raise ModuleNotFoundError(
        f"training.torchrl.benchmarl needs the benchmarl extra "
        f"({str(e.name).split('.')[0]} is not installed): "
        'pip install -e ".[benchmarl]" and pip install --no-deps "benchmarl==1.5.2" '
        "(docs/torchrl.md)",
        name=e.name,
    ) from None

from swarm_env.params import FlockingParams
from training.torchrl.env import GROUP, FlockingTorchRLEnv

__all__ = ["FlockingTask", "FlockingTaskClass", "FlockingTaskConfig"]


@dataclass
class FlockingTaskConfig:
    """The env keywords of a flocking task (the scenario is the task's name).

    ``n_robots`` and ``max_cycles`` default to a small swarm and short episodes for
    BenchMARL's many parallel envs; ``env_kwargs`` takes any other field of
    ``swarm_env.params.FlockingParams`` (``reward_weights``, ``frame``, ...).
    ``to_config()`` gives the flat dict BenchMARL keeps as ``TaskClass.config``.
    """

    n_robots: int = 10
    max_cycles: int = 200
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def to_config(self) -> dict[str, Any]:
        """The flat keyword dict (``env_kwargs`` merged in), checked now: a bad value raises
        swarm_env's ``ValueError``, an unknown keyword ``TypeError``; ``scenario`` is refused
        since it is the task's name."""
        config = {k: v for k, v in asdict(self).items() if k != "env_kwargs"}
        clash = sorted(set(config) & set(self.env_kwargs)) + (
            ["scenario"] if "scenario" in self.env_kwargs else []
        )
        if clash:
            raise ValueError(
                f"env_kwargs must not repeat {clash}: set n_robots and max_cycles as fields, "
                "and the scenario by the task (FlockingTask.FIG7, ...)"
            )
        config.update(self.env_kwargs)
        FlockingParams.from_kwargs(**config)
        return config


class FlockingTaskClass(TaskClass):
    """A flocking task: its ``name`` is the scenario (upper case, as BenchMARL's enums),
    its ``config`` the env keywords (``FlockingTaskConfig.to_config()``)."""

    @property
    def scenario(self) -> str:
        """The scenario's name: the task's name in lower case."""
        return self.name.lower()

    def env_kwargs(self) -> dict[str, Any]:
        """The keywords of ``flocking_v0.parallel_env`` for this task."""
        config = dict(self.config)
        if "scenario" in config:
            raise ValueError(f"task config must not hold 'scenario' (the task {self.name} sets it)")
        return {"scenario": self.scenario, **config}

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], EnvBase]:
        """A function making the TorchRL env of ``num_envs`` worlds, seeded ``seed + w``; the
        config is checked now. Continuous actions only."""
        if not continuous_actions:
            raise ValueError("the flocking env has continuous actions only")
        kwargs = copy.deepcopy(self.env_kwargs())
        FlockingParams.from_kwargs(**kwargs)  # a bad config fails here, not in a worker
        return lambda: FlockingTorchRLEnv(num_envs, device=device, seed=seed, **kwargs)

    def supports_continuous_actions(self) -> bool:
        """True: the robots' actions are continuous."""
        return True

    def supports_discrete_actions(self) -> bool:
        """False: the robots have no discrete actions."""
        return False

    def has_render(self, env: EnvBase) -> bool:
        """False: BenchMARL is offered no rendering of these tasks."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The episode length: the config's ``max_cycles`` (else ``FlockingParams``' default)."""
        return int(self.env_kwargs().get("max_cycles", FlockingParams.from_kwargs().max_cycles))

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """The env's agent groups: one, ``GROUP``, of every robot."""
        return dict(_base(env).group_map)

    def observation_spec(self, env: EnvBase) -> Composite:
        """The spec of what the actor reads, ``(GROUP, "observation")``."""
        spec = env.full_observation_spec_unbatched
        group = spec[GROUP]
        return Composite(
            {GROUP: Composite({"observation": group["observation"]}, shape=group.shape)}
        )

    def info_spec(self, env: EnvBase) -> Composite | None:
        """The spec of the per-robot infos (reward terms and contact flag), ``(GROUP, "info")``."""
        spec = env.full_observation_spec_unbatched
        group = spec[GROUP]
        return Composite({GROUP: Composite({"info": group["info"]}, shape=group.shape)})

    def state_spec(self, env: EnvBase) -> Composite | None:
        """The spec of the global state MAPPO's critic reads, ``"state"``."""
        return Composite({"state": env.full_observation_spec_unbatched["state"]})

    def action_spec(self, env: EnvBase) -> Composite:
        """The env's full action spec (unbatched)."""
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """None: no action is ever masked."""
        return None

    @staticmethod
    def env_name() -> str:
        """BenchMARL's name for this environment, ``"swarm_env"``."""
        return "swarm_env"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """The mean of each scalar metric over the episodes that ended in ``batch``
        (``"collection/metrics/NAME"``); nothing if none ended."""
        metrics = batch.get(("next", "metrics"), None)
        if metrics is None:
            return {}
        ended = batch.get(("next", "done")).squeeze(-1)
        if not ended.any():
            return {}
        out = {}
        for name, value in metrics.items():
            if value.ndim == ended.ndim:  # scalar metrics only
                out[f"collection/metrics/{name}"] = float(torch.nanmean(value[ended]))
        return out


def _base(env: EnvBase) -> FlockingTorchRLEnv:
    """The ``FlockingTorchRLEnv`` under BenchMARL's transforms."""
    base = getattr(env, "base_env", env)
    if not isinstance(base, FlockingTorchRLEnv):
        raise TypeError(f"expected a FlockingTorchRLEnv, got {type(base).__name__}")
    return base


class FlockingTask(Task):
    """The flocking tasks, one per scenario of ``swarm_env.scenarios.SCENARIOS``.

    ``get_task(config)`` takes a dict of env keywords or a ``FlockingTaskConfig``; without
    one it uses ``FlockingTaskConfig()`` (there is no BenchMARL yaml for these tasks). The
    keys a dict leaves out take ``FlockingTaskConfig``'s defaults too (``n_robots`` 10,
    ``max_cycles`` 200), not ``FlockingParams``'.
    """

    OPEN = None
    FIG7 = None
    FIG9 = None
    CORRIDOR = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        """The ``TaskClass`` these tasks make: ``FlockingTaskClass``."""
        return FlockingTaskClass

    def get_task(self, config: dict[str, Any] | FlockingTaskConfig | None = None) -> TaskClass:
        """This scenario's ``FlockingTaskClass`` with ``config`` (see the class docstring),
        checked now."""
        if config is None:
            config = FlockingTaskConfig()
        if isinstance(config, FlockingTaskConfig):
            config = config.to_config()
        else:
            config = dict(config)
            if "scenario" in config:
                raise ValueError(
                    f"task config must not hold 'scenario' (the task {self.name} sets it)"
                )
            # The keys left out take FlockingTaskConfig's defaults, as get_task() does.
            fields = {k: config.pop(k) for k in ("n_robots", "max_cycles") if k in config}
            config = FlockingTaskConfig(**fields, env_kwargs=config).to_config()
            FlockingParams.from_kwargs(scenario=self.name.lower(), **config)
        return self.associated_class()(name=self.name, config=config)

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """From a yaml file of env keywords at ``path``; without one, the defaults of
        ``FlockingTaskConfig`` (BenchMARL's own task folder has no file for these tasks)."""
        if path is None:
            return self.get_task()
        from benchmarl.utils import _read_yaml_config

        return self.get_task(_read_yaml_config(path))
