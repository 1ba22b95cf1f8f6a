"""training.torchrl.benchmarl: the BenchMARL task over FlockingTorchRLEnv, and the fig7 example."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

pytest.importorskip("torchrl")
pytest.importorskip("benchmarl")

import torch
from benchmarl.experiment import Callback
from tensordict import TensorDictBase

from training.torchrl.benchmarl import FlockingTask, FlockingTaskClass, FlockingTaskConfig
from training.torchrl.env import GROUP, FlockingTorchRLEnv

ROOT = Path(__file__).resolve().parents[1]


def example() -> ModuleType:
    """examples/benchmarl_fig7.py as a module."""
    spec = importlib.util.spec_from_file_location(
        "benchmarl_fig7", ROOT / "examples/benchmarl_fig7.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Losses(Callback):
    """Keeps each group's training tensordict (the losses) of every iteration."""

    def __init__(self) -> None:
        super().__init__()
        self.trained: list[TensorDictBase] = []
        self.batches: list[TensorDictBase] = []

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        self.batches.append(batch)

    def on_train_end(self, training_td: TensorDictBase, group: str) -> None:
        self.trained.append(training_td)


def test_task_builds_the_batched_env_with_its_specs() -> None:
    task = FlockingTask.FIG7.get_task({"n_robots": 5, "max_cycles": 7})
    assert isinstance(task, FlockingTaskClass)
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=4, device="cpu")()
    assert isinstance(env, FlockingTorchRLEnv)
    assert env.batch_size == torch.Size([3]) and env.params.scenario.name == "fig7"
    assert task.max_steps(env) == 7
    assert task.group_map(env) == {GROUP: [f"robot_{i}" for i in range(5)]}
    obs = task.observation_spec(env)
    assert list(obs.keys(True, True)) == [(GROUP, "observation")]
    assert obs[GROUP, "observation"].shape == (5, env.params.obs_dim)
    state = task.state_spec(env)
    assert state is not None and list(state.keys()) == ["state"]
    info = task.info_spec(env)
    assert info is not None and (GROUP, "info", "distance_matrix") in info.keys(True, True)
    assert task.action_spec(env)[GROUP, "action"].shape == (5, 2)
    assert task.supports_continuous_actions() and not task.supports_discrete_actions()
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")
    # The seed reaches the env: world w starts as seed + w.
    again = task.get_env_fun(num_envs=3, continuous_actions=True, seed=4, device="cpu")()
    assert torch.equal(env.reset()[GROUP, "observation"], again.reset()[GROUP, "observation"])


def test_every_scenario_is_a_task_and_the_config_dataclass() -> None:
    from swarm_env.scenarios import SCENARIOS

    assert {t.name.lower() for t in FlockingTask} == set(SCENARIOS)
    default = FlockingTask.FIG7.get_task()
    assert default.config == FlockingTaskConfig().to_config()
    assert FlockingTask.FIG9.get_from_yaml().config == default.config
    cfg = FlockingTaskConfig(n_robots=6, max_cycles=9, env_kwargs={"frame": "random"})
    task = FlockingTask.CORRIDOR.get_task(cfg)
    assert task.config == {"n_robots": 6, "max_cycles": 9, "frame": "random"}
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    assert env.params.scenario.name == "corridor" and env.params.frame == "random"


def test_a_partial_dict_config_takes_the_task_config_defaults() -> None:
    # As get_task() does: n_robots 10 and max_cycles 200, not FlockingParams' 100 and 1000.
    default = FlockingTaskConfig()
    task = FlockingTask.FIG7.get_task({"frame": "random"})
    assert task.config == {
        "n_robots": default.n_robots,
        "max_cycles": default.max_cycles,
        "frame": "random",
    }
    assert FlockingTask.FIG7.get_task({}).config == FlockingTask.FIG7.get_task().config
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    assert env.params.n_robots == default.n_robots and task.max_steps(env) == default.max_cycles


def test_bad_task_configs_raise_one_line_errors() -> None:
    with pytest.raises(ValueError, match="n_robots") as e:
        FlockingTask.FIG7.get_task({"n_robots": 0})
    assert "\n" not in str(e.value)
    with pytest.raises(TypeError, match="n_robot"):
        FlockingTask.FIG7.get_task({"n_robot": 5})
    with pytest.raises(ValueError, match="scenario"):
        FlockingTask.FIG7.get_task({"scenario": "fig9"})
    with pytest.raises(ValueError, match="repeat"):
        FlockingTaskConfig(env_kwargs={"n_robots": 3}).to_config()
    with pytest.raises(ValueError, match="max_cycles"):
        FlockingTaskConfig(max_cycles=-1).to_config()


def test_log_info_means_the_metrics_of_ended_episodes() -> None:
    env = FlockingTorchRLEnv(2, seed=0, n_robots=5, max_cycles=3)
    data = env.rollout(4, break_when_any_done=False)
    logged = FlockingTaskClass.log_info(data)
    t = data["next", "metrics", "t"]
    assert logged["collection/metrics/t"] == 3.0
    assert "collection/metrics/neighbors_at_du" not in logged  # per-robot: not a scalar
    want = data["next", "metrics", "min_pair_distance"][:, 2].mean().item()
    assert math.isclose(logged["collection/metrics/min_pair_distance"], want)
    assert torch.isnan(t[:, 0]).all()
    assert FlockingTaskClass.log_info(env.rollout(2, break_when_any_done=False)) == {}


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_one_iteration_of_the_example_gives_finite_losses(algorithm: str, tmp_path: Path) -> None:
    ex = example()
    losses = Losses()
    experiment: Any = ex.build_experiment(
        algorithm,
        n_robots=5,
        max_cycles=10,
        worlds=2,
        frames=20,
        iterations=1,
        out=str(tmp_path),
        callbacks=[losses],
    )
    experiment.run()
    assert experiment.n_iters_performed == 1 and experiment.total_frames == 20
    assert losses.trained
    for td in losses.trained:
        for key in ("loss_objective", "loss_critic", "loss_entropy"):
            assert torch.isfinite(td[key]).all(), key
    batch = losses.batches[0]
    assert batch[GROUP, "observation"].shape[-2:] == (5, batch[GROUP, "observation"].shape[-1])
    assert batch["next", "done"].any()  # 10 steps per world: each world ended once
    # MAPPO's centralised critic reads the state, all of it; IPPO's each robot's observation.
    critic = experiment.losses[GROUP].critic_network
    first = next(m for m in critic.modules() if isinstance(m, torch.nn.Linear))
    if algorithm == "mappo":
        assert list(critic.in_keys) == ["state"]
        assert (
            first.in_features == batch["state"].shape[-1]
        )  # the state (60 at 5 robots), not an observation (82)
    else:
        assert list(critic.in_keys) == [(GROUP, "observation")]
        assert first.in_features == batch[GROUP, "observation"].shape[-1]
