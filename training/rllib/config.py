"""The env as RLlib sees it and the PPO config: ``rllib_config`` and ``config_of``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from swarm_env.checks import as_int
from swarm_env.params import FlockingParams

if TYPE_CHECKING:
    from ray.rllib.algorithms.ppo import PPOConfig as RLlibPPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from training.runs.config import TrainConfig

from training.rllib.common import CPUS_PER_ENV_RUNNER, ENV_NAME, POLICY_MODES, SHARED, require_ray
from training.runs.config import PPOConfig


# ---- the env and the config -------------------------------------------------------------------
def make_env(env_config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """The env creator registered as ``ENV_NAME``: ``flocking_v0.parallel_env(**env_config)``
    in RLlib's ``ParallelPettingZooEnv``."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from swarm_env import flocking_v0

    return ParallelPettingZooEnv(flocking_v0.parallel_env(**dict(env_config)))


def register() -> str:
    """Register ``make_env`` as ``ENV_NAME`` (again is harmless); the name."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    return ENV_NAME


def map_to_shared(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    """``policy_mapping_fn`` of parameter sharing: every robot to the ``"shared"`` module."""
    return SHARED


def map_to_own(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    """``policy_mapping_fn`` of independent policies: each robot to its own module."""
    return str(agent_id)


def module_ids(policies: str, n_robots: int) -> list[str]:
    """The module ids: ``["shared"]``, or one per robot (``robot_0`` ...) for independent."""
    return [SHARED] if policies == "shared" else [f"robot_{i}" for i in range(n_robots)]


def check_policies(policies: object, what: str = "policies") -> str:
    """``policies`` if it is ``"shared"`` or ``"independent"``, else ``ValueError``."""
    if policies not in POLICY_MODES:
        raise ValueError(f"{what} must be one of {list(POLICY_MODES)}, got {policies!r}")
    return str(policies)


def _training_settings(p: PPOConfig, robots: int, policies: str, n_modules: int) -> dict[str, Any]:
    """``PPOConfig.training`` keywords: SB3's PPO in RLlib's names. The rollout is counted in
    robot-steps (RLlib's agent steps), as SB3's: ``n_steps`` per robot of every world
    (``robots`` = worlds x robots). Each module's minibatch is in its own rows: with one
    module per robot each sees 1/N of the rollout, so an epoch takes as many gradient steps
    as shared."""
    minibatch = p.batch_size if policies == "shared" else max(1, p.batch_size // n_modules)
    return dict(
        train_batch_size_per_learner=p.n_steps * robots,
        minibatch_size=minibatch,
        num_epochs=p.n_epochs,
        lr=p.learning_rate,
        gamma=p.gamma,
        lambda_=p.gae_lambda,
        clip_param=p.clip_range,
        entropy_coeff=p.ent_coef,
        vf_loss_coeff=p.vf_coef,
        grad_clip=p.max_grad_norm,
        grad_clip_by="global_norm",  # SB3's clip_grad_norm_ over all parameters
        use_kl_loss=False,  # SB3's PPO has no KL penalty
        vf_clip_param=float("inf"),  # nor a clipped value loss (clip_range_vf=None)
    )


def _module_settings(ids: list[str], p: PPOConfig) -> dict[str, Any]:
    """``PPOConfig.rl_module`` keywords: one default torch module per id, SB3's MlpPolicy
    layers, separate actor and critic."""
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    return dict(
        rl_module_spec=MultiRLModuleSpec(rl_module_specs={m: RLModuleSpec() for m in ids}),
        model_config=DefaultModelConfig(
            fcnet_hiddens=list(p.net_arch),
            fcnet_activation=p.activation_fn,
            vf_share_layers=False,  # separate actor and critic, as SB3's MlpPolicy
        ),
    )


def rllib_config(
    *,
    policies: str = "shared",
    num_env_runners: int = 0,
    n_worlds: int = 1,
    seed: int = 0,
    ppo: PPOConfig | None = None,
    torch_threads: int = 1,
    **env_kwargs: Any,
) -> RLlibPPOConfig:
    """RLlib's ``PPOConfig`` for the flocking env (new API stack, torch, CPU).

    The env keywords are checked by ``FlockingParams`` before Ray or RLlib is imported: a
    bad keyword is a one-line ``TypeError``/``ValueError``. ``ppo`` (``training.runs.config.
    PPOConfig``, default its defaults) is mapped to RLlib's names (``PPO_KEYS``); the
    rollout is ``ppo.n_steps * n_worlds * n_robots`` robot-steps (RLlib's agent steps,
    ``count_steps_by="agent_steps"``), as SB3's.

    Args:
        policies: ``"shared"`` (one module for every robot) or ``"independent"`` (one per
            robot, ``robot_i``).
        num_env_runners: remote env runners (Ray actors) sampling in parallel; 0 samples
            in the driver's own env runner.
        n_worlds: worlds (envs) per env runner, stepped one after another.
        seed: ``config.debugging(seed=)``: torch, the env runners and their envs.
        ppo: the PPO hyper-parameters.
        torch_threads: torch threads of each remote env runner (``OMP_NUM_THREADS``).
        **env_kwargs: ``flocking_v0.parallel_env`` keywords (``FlockingParams`` fields).
    """
    check_policies(policies)
    for name, value, least in (
        ("num_env_runners", num_env_runners, 0),
        ("n_worlds", n_worlds, 1),
        ("seed", seed, 0),
        ("torch_threads", torch_threads, 1),
    ):
        as_int(name, value, ge=least)
    params = FlockingParams.from_kwargs(**env_kwargs)  # before Ray: a one-line error
    p = ppo if ppo is not None else PPOConfig()
    if not isinstance(p, PPOConfig):
        raise TypeError(f"ppo must be a training.runs.config.PPOConfig, got {type(p).__name__}")
    require_ray("training.rllib.rllib_config")

    from ray.rllib.algorithms.ppo import PPOConfig as RLlibPPOConfig

    ids = module_ids(policies, params.n_robots)
    return (
        RLlibPPOConfig()
        .environment(register(), env_config=dict(env_kwargs))
        .framework("torch")
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=n_worlds,
            num_cpus_per_env_runner=CPUS_PER_ENV_RUNNER,
        )
        .python_environment(
            extra_python_environs_for_worker={"OMP_NUM_THREADS": str(torch_threads)}
        )
        .learners(num_learners=0)
        .training(**_training_settings(p, n_worlds * params.n_robots, policies, len(ids)))
        .multi_agent(
            count_steps_by="agent_steps",
            policies=set(ids),
            policy_mapping_fn=map_to_shared if policies == "shared" else map_to_own,
        )
        .rl_module(**_module_settings(ids, p))
        .debugging(seed=seed, log_level="ERROR")
    )


PPO_KEYS: dict[str, str] = {
    "learning_rate": "lr",
    "n_steps": "train_batch_size_per_learner = n_steps * n_worlds * n_robots agent steps",
    "batch_size": "minibatch_size (independent: batch_size // n_robots per module)",
    "n_epochs": "num_epochs",
    "gamma": "gamma",
    "gae_lambda": "lambda_",
    "clip_range": "clip_param",
    "ent_coef": "entropy_coeff",
    "vf_coef": "vf_loss_coeff",
    "max_grad_norm": "grad_clip (grad_clip_by='global_norm')",
    "net_arch": "DefaultModelConfig.fcnet_hiddens",
    "activation_fn": "DefaultModelConfig.fcnet_activation",
}
"""The ``[ppo]`` keys ``rllib_config`` maps, and to what."""
PPO_IGNORED = ("target_kl", "log_std_init")
"""``[ppo]`` keys with no RLlib equivalent: RLlib's PPO has no early stop on KL, and its
Gaussian's log std is an output of the policy network, not a free parameter."""


def ignored_settings(cfg: TrainConfig) -> list[str]:
    """The ``[ppo]`` keys of ``cfg`` set away from their defaults that RLlib ignores."""
    from training.runs.config import PPOConfig

    default = PPOConfig()
    return [k for k in PPO_IGNORED if getattr(cfg.ppo, k) != getattr(default, k)]


def config_of(cfg: TrainConfig) -> RLlibPPOConfig:
    """``rllib_config`` of a training config (``backend = "rllib"``)."""
    return rllib_config(
        policies=cfg.rllib.policies,
        num_env_runners=cfg.rllib.num_env_runners,
        n_worlds=cfg.n_worlds,
        seed=cfg.seed,
        ppo=cfg.ppo,
        torch_threads=cfg.torch_threads,
        **cfg.env,
    )
