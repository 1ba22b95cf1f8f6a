"""The training configuration: one frozen dataclass, loaded from TOML and flags, validated.

A config file holds top-level keys, an ``[env]`` table (the keywords of
``flocking_v0.parallel_env``, i.e. the fields of ``swarm_env.params.FlockingParams``, with
``[env.reward_weights]`` for the weights) and a ``[ppo]`` table (SB3 PPO's
hyper-parameters). Every key is optional; see ``configs/*.toml``. Any mistake raises
``ConfigError`` naming the key and what is allowed: an unknown key (with the closest known
one), a value of the wrong type or out of range, a bad scenario name.

This module imports neither torch nor SB3, so a config can be checked without them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.lee_chong.readings import READINGS
from swarm_env.checks import as_choice, as_float, as_int, check_known, fail, is_int
from swarm_env.params import FlockingParams, check_memory
from training.runs.backends import BACKENDS

# Training defaults for the env, smaller than the paper's 100 robots and 1000 cycles so a
# run sees many episodes; the config's [env] table is merged over them.
ENV_DEFAULTS: dict[str, Any] = {"scenario": "fig7", "n_robots": 20, "max_cycles": 300}
# Env keywords a training run may not set (it renders nothing; the TOML cannot hold a
# Scenario object, only a scenario name).
ENV_FORBIDDEN = ("render_mode",)
ACTIVATION_FNS = ("tanh", "relu")
POLICIES = ("mlp", "attention")
TEACHERS = ("", "rules")
RLLIB_POLICIES = ("shared", "independent")


class ConfigError(ValueError):
    """A configuration mistake; the message names the key and what is allowed."""


def _int(key: str, value: object, low: int, hint: str = "") -> int:
    return as_int(key, value, ge=low, error=ConfigError, hint=hint)


def _float(
    key: str,
    value: object,
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
) -> float:
    return as_float(key, value, gt=gt, ge=ge, le=le, error=ConfigError)


@dataclass(frozen=True)
class PPOConfig:
    """SB3 PPO hyper-parameters (names as ``stable_baselines3.PPO`` takes them).

    Attributes:
        learning_rate: Adam step size, > 0.
        n_steps: steps per sub-env (robot) per rollout; a rollout holds
            ``n_steps * n_worlds * n_robots`` timesteps.
        batch_size: minibatch size, 2 .. rollout size.
        n_epochs: passes over each rollout, >= 1.
        gamma: discount, in (0, 1].
        gae_lambda: GAE λ, in [0, 1].
        clip_range: PPO clip ε, > 0.
        ent_coef: entropy bonus weight, >= 0.
        vf_coef: value loss weight, >= 0.
        max_grad_norm: gradient clipping norm, > 0.
        target_kl: stop an update's epochs early past this KL; 0 means never (TOML has no
            null).
        net_arch: hidden layer sizes of the policy and value MLPs (separate networks).
        activation_fn: ``"tanh"`` or ``"relu"``.
        log_std_init: initial log standard deviation of the Gaussian policy.
        exploration_share: the part of each robot's exploration noise variance that is
            common to the robots of its world, in [0, 1] (``training.sb3.exploration``); 0 is
            SB3's independent noise. Each robot's action stays N(mean, std²). SB3 only, and
            only with ``env.frame = "goal"``, where a robot's frame is a world direction.
    """

    learning_rate: float = 3e-4
    n_steps: int = 128
    batch_size: int = 1024
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)
    activation_fn: str = "tanh"
    log_std_init: float = 0.0
    exploration_share: float = 0.0

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "learning_rate", _float("ppo.learning_rate", self.learning_rate, gt=0))
        put(self, "n_steps", _int("ppo.n_steps", self.n_steps, 1))
        put(self, "batch_size", _int("ppo.batch_size", self.batch_size, 2))
        put(self, "n_epochs", _int("ppo.n_epochs", self.n_epochs, 1))
        put(self, "gamma", _float("ppo.gamma", self.gamma, gt=0, le=1))
        put(self, "gae_lambda", _float("ppo.gae_lambda", self.gae_lambda, ge=0, le=1))
        put(self, "clip_range", _float("ppo.clip_range", self.clip_range, gt=0))
        put(self, "ent_coef", _float("ppo.ent_coef", self.ent_coef, ge=0))
        put(self, "vf_coef", _float("ppo.vf_coef", self.vf_coef, ge=0))
        put(self, "max_grad_norm", _float("ppo.max_grad_norm", self.max_grad_norm, gt=0))
        put(self, "target_kl", _float("ppo.target_kl", self.target_kl, ge=0))
        put(self, "log_std_init", _float("ppo.log_std_init", self.log_std_init))
        put(
            self,
            "exploration_share",
            _float("ppo.exploration_share", self.exploration_share, ge=0, le=1),
        )
        arch = self.net_arch
        if not isinstance(arch, (list, tuple)) or not all(is_int(h) and h >= 1 for h in arch):
            fail("ppo.net_arch", "a list of ints >= 1 (e.g. [64, 64])", arch, ConfigError)
        put(self, "net_arch", tuple(int(h) for h in arch))
        put(
            self,
            "activation_fn",
            as_choice("ppo.activation_fn", self.activation_fn, ACTIVATION_FNS, ConfigError),
        )


@dataclass(frozen=True)
class AttentionConfig:
    """Sizes of the ``"attention"`` policy's extractor (``training.sb3.features``).

    Attributes:
        embed_dim: token width E, >= 4; the features are 4E wide.
        n_heads: attention heads, >= 1, dividing ``embed_dim``.
    """

    embed_dim: int = 32
    n_heads: int = 4

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "embed_dim", _int("attention.embed_dim", self.embed_dim, 4))
        put(self, "n_heads", _int("attention.n_heads", self.n_heads, 1))
        if self.embed_dim % self.n_heads:
            raise ConfigError(
                f"attention.embed_dim ({self.embed_dim}) must be a multiple of "
                f"attention.n_heads ({self.n_heads})"
            )


@dataclass(frozen=True)
class PretrainConfig:
    """Imitation of a teacher before PPO (``training.sb3.imitation``): DAgger rounds, then a
    critic warm-up with the actor frozen. Off unless ``teacher`` is set.

    Attributes:
        teacher: ``""`` (no pretraining) or ``"rules"`` (the paper's rule controller,
            ``baselines.lee_chong.LeeChongPolicy``, acting from the same observations).
        rounds: DAgger rounds, >= 1. Round 0 rolls out the teacher; round r the student,
            with the teacher's action taken for a world with probability ``0.5**r``.
            Every visited observation is labelled with the teacher's action and kept.
        steps: env steps per world per round, >= 1.
        epochs: passes over the aggregated data after each round, >= 1.
        batch_size: minibatch of the regression, >= 1.
        learning_rate: Adam step size of the regression, > 0.
        log_std: the actor's log standard deviation after imitation (the start of PPO's
            exploration); a small value keeps PPO's first rollouts near the teacher.
        critic_timesteps: PPO timesteps with the actor frozen, to fit the value function to
            the imitated policy before its gradient moves the actor; >= 0.
        bc_epochs: after each PPO update (once the actor is free), epochs of the same
            least-squares fit to the teacher's actions on that rollout's observations
            (``training.sb3.imitation.TeacherRegulariser``); 0 (the default): none, >= 0.
        bc_learning_rate: Adam step size of that fit, > 0.
        reading: the teacher's reading of the paper, a key of ``baselines.READINGS``
            (default ``"default"``; the committed imitation runs used ``"gated"``, the
            default when they were trained).
    """

    teacher: str = ""
    rounds: int = 6
    steps: int = 200
    epochs: int = 4
    batch_size: int = 256
    learning_rate: float = 1e-3
    log_std: float = -1.5
    critic_timesteps: int = 500_000
    bc_epochs: int = 0
    bc_learning_rate: float = 3e-4
    reading: str = "default"

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "teacher", as_choice("pretrain.teacher", self.teacher, TEACHERS, ConfigError))
        put(self, "rounds", _int("pretrain.rounds", self.rounds, 1))
        put(self, "steps", _int("pretrain.steps", self.steps, 1))
        put(self, "epochs", _int("pretrain.epochs", self.epochs, 1))
        put(self, "batch_size", _int("pretrain.batch_size", self.batch_size, 1))
        put(
            self,
            "learning_rate",
            _float("pretrain.learning_rate", self.learning_rate, gt=0),
        )
        put(self, "log_std", _float("pretrain.log_std", self.log_std, ge=-20, le=2))
        put(self, "critic_timesteps", _int("pretrain.critic_timesteps", self.critic_timesteps, 0))
        put(self, "bc_epochs", _int("pretrain.bc_epochs", self.bc_epochs, 0))
        put(
            self,
            "reading",
            as_choice("pretrain.reading", self.reading, tuple(READINGS), ConfigError),
        )
        put(
            self,
            "bc_learning_rate",
            _float("pretrain.bc_learning_rate", self.bc_learning_rate, gt=0),
        )


@dataclass(frozen=True)
class RLlibConfig:
    """The RLlib backend's own settings (``backend = "rllib"``; ``training.rllib``).

    Attributes:
        policies: ``"shared"`` (one RLModule for every robot: parameter sharing, as the
            SB3 backend) or ``"independent"`` (one module per robot).
        num_env_runners: RLlib's remote env runners (Ray actors, one CPU each) sampling in
            parallel; 0 (the default) samples in the training process itself, which is
            fastest on one machine with few cores (no actor start-up, no transfers).
    """

    policies: str = "shared"
    num_env_runners: int = 0

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(
            self,
            "policies",
            as_choice("rllib.policies", self.policies, RLLIB_POLICIES, ConfigError),
        )
        put(self, "num_env_runners", _int("rllib.num_env_runners", self.num_env_runners, 0))


@dataclass(frozen=True)
class ResidualConfig:
    """A residual policy on the rule controller (``training.sb3.residual``): the learned action
    is a correction added to the rules', ``a = cap(rules(o) + scale * clip(r(o), -1, 1))``.
    Off unless ``base`` is set. The saved model is then the residual ``r``; ``model:PATH``
    reads this table from the config beside it and acts with ``a``.

    Attributes:
        base: ``""`` (off: the model's action is the action) or ``"rules"`` (the paper's
            rule controller, ``baselines.lee_chong.LeeChongPolicy``).
        reading: the base controller's reading of the paper, a key of ``baselines.READINGS``.
        scale: the largest correction per action component, as a fraction of ``max_step``;
            in (0, 2].
        critic_timesteps: PPO timesteps with the actor frozen at the start of a new run
            (``training.sb3.imitation.FreezeActor``), so that the value function is fitted to
            the rules' returns before its advantages move the residual; >= 0.
    """

    base: str = ""
    reading: str = "default"
    scale: float = 0.25
    critic_timesteps: int = 0

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "base", as_choice("residual.base", self.base, TEACHERS, ConfigError))
        put(
            self,
            "reading",
            as_choice("residual.reading", self.reading, tuple(READINGS), ConfigError),
        )
        put(self, "scale", _float("residual.scale", self.scale, gt=0, le=2))
        put(
            self,
            "critic_timesteps",
            _int("residual.critic_timesteps", self.critic_timesteps, 0),
        )


TABLES: dict[str, type] = {
    "ppo": PPOConfig,
    "attention": AttentionConfig,
    "pretrain": PretrainConfig,
    "rllib": RLlibConfig,
    "residual": ResidualConfig,
}
"""The config's sub-tables (besides ``[env]``) and the dataclass each becomes."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; ``config.toml`` in the run directory is its copy.

    Attributes:
        backend: ``"sb3"`` (Stable-Baselines3 PPO on ``FlockingVecEnv``, the default) or
            ``"rllib"`` (RLlib PPO on Ray through PettingZoo, ``training.rllib``; only
            ``policy = "mlp"``, no ``[pretrain]``).
        env: keywords of ``flocking_v0.parallel_env`` (``scenario``, ``n_robots``,
            ``max_cycles``, ``reward_weights``, ...); merged over ``ENV_DEFAULTS``.
        n_worlds: worlds stepped together; SB3 sees ``n_worlds * n_robots`` sub-envs.
        policy: ``"mlp"`` (SB3's MlpPolicy on the flat observation) or ``"attention"``
            (``training.sb3.features.NeighborAttentionExtractor``: permutation-invariant over
            the neighbour slots, runs at any N and K up to the trained one).
        attention: sizes of the attention extractor (used when ``policy = "attention"``).
        pretrain: imitation of a teacher before PPO (off by default).
        ppo: PPO hyper-parameters (for RLlib mapped by ``training.rllib.PPO_KEYS``).
        rllib: the RLlib backend's settings; left at their defaults with ``backend = "sb3"``.
        residual: a residual policy on the rule controller (off by default; SB3 only, and
            not with ``[pretrain] teacher``, whose fit targets the rules' action itself).
        seed: seeds torch, numpy, the action space and world ``w`` (``seed + w``).
        total_timesteps: SB3 timesteps (one per robot per step) to train for.
        checkpoint_every: save a checkpoint every this many timesteps; 0 = never.
        output_dir: where run directories are made.
        run_name: the run directory's name; "" = ``{scenario}_n{n_robots}_s{seed}``.
        torch_threads: ``torch.set_num_threads``; 1 is fastest for small MLPs on CPU and
            keeps runs reproducible.
        progress_bar: show a tqdm progress bar.
        log_interval: write logs every this many PPO iterations.
        verbose: SB3 verbosity (0, 1 or 2).
        init_from: a finished SB3 model (``model.zip`` or its run folder) whose policy
            weights (actor, critic, log std) start PPO instead of fresh ones; ``{seed}`` in
            it becomes the run's seed, so that each seed starts from its own model. Its
            spaces and architecture must be this config's. It replaces ``[pretrain]``'s
            DAgger rounds; the critic warm-up and the regulariser still apply. A resumed run
            starts from its checkpoint and never reads it. "" = off. SB3 only.
    """

    backend: str = "sb3"
    env: dict[str, Any] = field(default_factory=lambda: dict(ENV_DEFAULTS))
    n_worlds: int = 8
    policy: str = "mlp"
    attention: AttentionConfig = field(default_factory=AttentionConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    rllib: RLlibConfig = field(default_factory=RLlibConfig)
    residual: ResidualConfig = field(default_factory=ResidualConfig)
    seed: int = 0
    total_timesteps: int = 1_000_000
    checkpoint_every: int = 100_000
    output_dir: str = "runs"
    run_name: str = ""
    torch_threads: int = 1
    progress_bar: bool = True
    log_interval: int = 1
    verbose: int = 0
    init_from: str = ""

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "n_worlds", _int("n_worlds", self.n_worlds, 1))
        put(self, "policy", as_choice("policy", self.policy, POLICIES, ConfigError))
        put(self, "seed", _int("seed", self.seed, 0))
        put(self, "total_timesteps", _int("total_timesteps", self.total_timesteps, 1))
        put(
            self,
            "checkpoint_every",
            _int("checkpoint_every", self.checkpoint_every, 0, "0: no checkpoints"),
        )
        if not isinstance(self.output_dir, str) or self.output_dir == "":
            fail("output_dir", "a non-empty string", self.output_dir, ConfigError)
        if not isinstance(self.run_name, str) or "/" in self.run_name or self.run_name == "..":
            fail("run_name", "a string without '/' ('' = automatic)", self.run_name, ConfigError)
        put(self, "torch_threads", _int("torch_threads", self.torch_threads, 1))
        if not isinstance(self.progress_bar, (bool, np.bool_)):
            fail("progress_bar", "true or false", self.progress_bar, ConfigError)
        put(self, "progress_bar", bool(self.progress_bar))
        put(self, "log_interval", _int("log_interval", self.log_interval, 1))
        put(self, "verbose", as_int("verbose", self.verbose, ge=0, le=2, error=ConfigError))
        if not isinstance(self.init_from, str):
            fail("init_from", 'a path string ("" = off)', self.init_from, ConfigError)
        for name, table in TABLES.items():
            value = getattr(self, name)
            if not isinstance(value, table):
                raise ConfigError(f"{name} must be a {table.__name__}, got {type(value).__name__}")
        put(self, "env", _validated_env(self.env))
        self._check_backend()
        params = self.params
        if self.ppo.exploration_share > 0 and params.frame != "goal":
            raise ConfigError(
                "ppo.exploration_share > 0 draws the common noise in each robot's own frame, "
                'one world direction only with env.frame = "goal"; this config\'s frame is '
                f"{params.frame!r}"
            )
        if self.residual.base and self.pretrain.teacher:
            raise ConfigError(
                "residual.base and pretrain.teacher cannot be combined: the residual model's "
                "action is a correction to the rules' (0 = the rules), while imitation and the "
                "teacher fit fit the model's action to the rules' action itself"
            )
        rollout = self.ppo.n_steps * self.n_worlds * params.n_robots
        if self.ppo.batch_size > rollout:
            raise ConfigError(
                f"ppo.batch_size must be <= the rollout size ppo.n_steps * n_worlds * "
                f"env.n_robots = {rollout}, got {self.ppo.batch_size}"
            )
        try:
            check_memory(
                self.estimated_bytes,
                f"n_worlds={self.n_worlds} worlds of {params.n_robots} robots and a rollout of "
                f"{rollout} observations",
                "TrainConfig.estimated_bytes",
            )
        except ValueError as e:
            raise ConfigError(str(e)) from None

    def _check_backend(self) -> None:
        """Settings of one backend are refused with the other, never silently dropped."""
        put = object.__setattr__
        put(self, "backend", as_choice("backend", self.backend, tuple(BACKENDS), ConfigError))
        if self.backend == "sb3":
            default = RLlibConfig()
            for key in ("policies", "num_env_runners"):
                if getattr(self.rllib, key) != getattr(default, key):
                    raise ConfigError(
                        f'rllib.{key} applies to backend = "rllib" only; this config\'s '
                        'backend is "sb3"'
                    )
            return
        for key, value in (
            ("ppo.exploration_share", self.ppo.exploration_share),
            ("init_from", self.init_from),
            ("residual.base", self.residual.base),
        ):
            if value:
                raise ConfigError(f'{key} is SB3 only; this config\'s backend is "rllib"')
        if self.policy != "mlp":
            raise ConfigError(
                f'policy = "{self.policy}" is an SB3 policy; backend = "rllib" trains RLlib\'s '
                'default MLP (policy = "mlp")'
            )
        if self.pretrain.teacher:
            raise ConfigError(
                'pretrain.teacher (imitation before PPO) is SB3 only; backend = "rllib" '
                "cannot pretrain"
            )

    @property
    def estimated_bytes(self) -> int:
        """About how much memory (bytes) the run's worlds and SB3's rollout buffer need:
        ``n_worlds`` times ``FlockingParams.estimated_bytes`` plus the buffer's float32
        observations, actions and six per-sample scalars."""
        params = self.params
        samples = self.ppo.n_steps * self.n_worlds * params.n_robots
        return self.n_worlds * params.estimated_bytes + samples * 4 * (params.obs_dim + 2 + 6)

    @property
    def params(self) -> FlockingParams:
        """The env's parameters (validated)."""
        return FlockingParams.from_kwargs(**self.env)

    @property
    def init_path(self) -> Path | None:
        """``init_from`` for this run's seed (a folder means its ``model.zip``); None if off."""
        if not self.init_from:
            return None
        path = Path(self.init_from.replace("{seed}", str(self.seed)))
        return path / "model.zip" if path.is_dir() else path

    @property
    def num_envs(self) -> int:
        """SB3 sub-envs: one per robot of every world."""
        return self.n_worlds * self.params.n_robots

    def budget(self, timesteps: int | None = None) -> str:
        """``timesteps`` (default ``total_timesteps``) stated three ways: robot-steps (SB3's
        and RLlib's timesteps: one per robot per step), steps of each world, and episodes."""
        t = self.total_timesteps if timesteps is None else int(timesteps)
        robots, worlds = self.params.n_robots, self.n_worlds
        world_steps = t / (robots * worlds)
        episodes = world_steps * worlds / self.params.max_cycles
        return (
            f"{t:,} robot-steps = {world_steps:,.0f} steps of each of {worlds} worlds of "
            f"{robots} robots = {episodes:,.1f} episodes of {self.params.max_cycles} steps"
        )

    @property
    def default_run_name(self) -> str:
        """The run's folder name when ``run_name`` is not set: ``SCENARIO_nN_sSEED``."""
        return f"{self.env['scenario']}_n{self.env['n_robots']}_s{self.seed}"

    # ---- conversions -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain nested dict (lists, not tuples), as the TOML file holds it."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in TABLES:
                v = {k: list(x) if isinstance(x, tuple) else x for k, x in vars(v).items()}
            elif f.name == "env":
                v = json.loads(json.dumps(v))  # a deep copy of plain data
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "config") -> TrainConfig:
        """Build from a nested dict (a parsed TOML file); errors start with ``source``."""
        try:
            return cls._from_dict(data)
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None

    @classmethod
    def _from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        if not isinstance(data, Mapping):
            raise ConfigError(f"a config must be a table, got {type(data).__name__}")
        check_known("config", data, [f.name for f in dataclasses.fields(cls)], ConfigError)
        kwargs = dict(data)
        for name, table in TABLES.items():
            if name not in kwargs:
                continue
            value = kwargs[name]
            if not isinstance(value, Mapping):
                raise ConfigError(f"{name} must be a table, got {value!r}")
            known = [f.name for f in dataclasses.fields(table)]
            check_known(f"[{name}]", value, known, ConfigError)
            kwargs[name] = table(**value)
        return cls(**kwargs)

    def to_toml(self) -> str:
        """The config as TOML text that ``load_config`` reads back to an equal config."""
        return dump_toml(self.to_dict())


def _validated_env(env: Any) -> dict[str, Any]:
    """The env keywords as plain data, checked by building ``FlockingParams`` from them."""
    if not isinstance(env, Mapping):
        raise ConfigError(f"env must be a table of env keywords, got {env!r}")
    env = {**ENV_DEFAULTS, **env}
    for key in ENV_FORBIDDEN:
        if key in env:
            raise ConfigError(f"env.{key} cannot be set for training")
    names = [name for name in FlockingParams.names() if name not in ENV_FORBIDDEN]
    check_known("[env]", env, names, ConfigError)
    if not isinstance(env.get("scenario"), str):
        raise ConfigError(
            f"env.scenario must be a scenario name (a string), got {env.get('scenario')!r}"
        )
    weights = env.get("reward_weights")
    if weights is not None and not isinstance(weights, Mapping):
        raise ConfigError(f"env.reward_weights must be a table of weights, got {weights!r}")
    if weights is not None:
        env["reward_weights"] = dict(weights)
    try:
        params = FlockingParams.from_kwargs(**env)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"[env] {e}") from None
    # Store what FlockingParams stored (Python ints and floats for NumPy scalars), so the
    # config writes back to TOML.
    for key, value in env.items():
        if key == "reward_weights":
            resolved = params.reward_weights
            env[key] = {k: getattr(resolved, k) for k in value}
        elif key != "scenario" and value is not None:
            env[key] = getattr(params, key)
    return env


# ---- TOML ------------------------------------------------------------------------------
def _toml_value(v: Any, key: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ConfigError(f"{key}: cannot write a non-finite number {v!r}")
        return repr(v)  # shortest text that reads back to the same float
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: JSON's escapes are valid TOML
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x, key) for x in v) + "]"
    raise ConfigError(f"{key}: cannot write a value of type {type(v).__name__}")


def dump_toml(data: Mapping[str, Any], prefix: str = "") -> str:
    """Nested dicts of scalars and lists as TOML: the scalars of a table, then its sub-tables."""
    lines = []
    tables = []
    for k, v in data.items():
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v, prefix + k)}")
    for k, v in tables:
        lines.append(f"\n[{prefix}{k}]")
        lines.append(dump_toml(v, f"{prefix}{k}.").rstrip("\n"))
    return "\n".join(line for line in lines if line != "") + "\n"


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict, or a ``ConfigError`` naming the file (and line) on failure."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a config file") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the config file: {e.strerror}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None


def load_config(
    path: str | Path | None = None,
    overrides: Sequence[str] = (),
    values: Mapping[str, Any] | None = None,
) -> TrainConfig:
    """The config of a TOML file (or the defaults), then ``overrides``, then ``values``.

    An override is ``"key=value"`` with a dotted key (``ppo.learning_rate=1e-4``,
    ``env.reward_weights.safety=2``) and a value read as a TOML value, or as a plain string
    if it is not one (``env.scenario=corridor``). ``values`` maps dotted keys to Python
    values (what command-line flags give).
    """
    data: dict[str, Any] = read_toml(path) if path is not None else {}
    source = str(path) if path is not None else "config"
    items = [parse_override(item) for item in overrides] + list((values or {}).items())
    for key, value in items:
        set_dotted(data, key, value)
    if items:
        source += " + overrides"
    return TrainConfig.from_dict(data, source=source)


def parse_override(item: str) -> tuple[str, Any]:
    """``"a.b=value"`` -> ``("a.b", value)`` with the value parsed as TOML (or a string)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override {item!r} must look like key=value (e.g. seed=3)")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    return key, value


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """``data[a][b] = value`` for ``key = "a.b"``, making tables as needed."""
    *parents, last = key.split(".")
    node = data
    for i, part in enumerate(parents):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(parents[: i + 1])} is not a table, cannot set {key}")
        node = child
    node[last] = value
