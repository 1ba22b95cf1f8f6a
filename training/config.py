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
import difflib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_env.params import FlockingParams

# Training defaults for the env, smaller than the paper's 100 robots and 1000 cycles so a
# run sees many episodes; the config's [env] table is merged over them.
ENV_DEFAULTS: dict[str, Any] = {"scenario": "fig7", "n_robots": 20, "max_cycles": 300}
# Env keywords a training run may not set (it renders nothing; the TOML cannot hold a
# Scenario object, only a scenario name).
ENV_FORBIDDEN = ("render_mode",)
ACTIVATION_FNS = ("tanh", "relu")


class ConfigError(ValueError):
    """A configuration mistake; the message names the key and what is allowed."""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(ok: bool, key: str, allowed: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{key} must be {allowed}, got {value!r} ({type(value).__name__})")


def _unknown(key: str, allowed: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown key {key!r}{hint}; allowed: {sorted(allowed)}"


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

    def __post_init__(self) -> None:
        def number(name: str, ok: Any, allowed: str) -> None:
            v = getattr(self, name)
            _check(_is_number(v) and ok(v), f"ppo.{name}", allowed, v)
            object.__setattr__(self, name, float(v))

        def integer(name: str, low: int) -> None:
            v = getattr(self, name)
            _check(_is_int(v) and v >= low, f"ppo.{name}", f"an int >= {low}", v)

        number("learning_rate", lambda v: v > 0, "a number > 0")
        integer("n_steps", 1)
        integer("batch_size", 2)
        integer("n_epochs", 1)
        number("gamma", lambda v: 0 < v <= 1, "a number in (0, 1]")
        number("gae_lambda", lambda v: 0 <= v <= 1, "a number in [0, 1]")
        number("clip_range", lambda v: v > 0, "a number > 0")
        number("ent_coef", lambda v: v >= 0, "a number >= 0")
        number("vf_coef", lambda v: v >= 0, "a number >= 0")
        number("max_grad_norm", lambda v: v > 0, "a number > 0")
        number("target_kl", lambda v: v >= 0, "a number >= 0 (0: no early stop)")
        number("log_std_init", lambda v: True, "a finite number")
        arch = self.net_arch
        _check(
            isinstance(arch, (list, tuple)) and all(_is_int(h) and h >= 1 for h in arch),
            "ppo.net_arch",
            "a list of ints >= 1 (e.g. [64, 64])",
            arch,
        )
        object.__setattr__(self, "net_arch", tuple(arch))
        _check(
            self.activation_fn in ACTIVATION_FNS,
            "ppo.activation_fn",
            f"one of {ACTIVATION_FNS}",
            self.activation_fn,
        )


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; ``config.toml`` in the run directory is its copy.

    Attributes:
        env: keywords of ``flocking_v0.parallel_env`` (``scenario``, ``n_robots``,
            ``max_cycles``, ``reward_weights``, ...); merged over ``ENV_DEFAULTS``.
        n_worlds: worlds stepped together; SB3 sees ``n_worlds * n_robots`` sub-envs.
        ppo: PPO hyper-parameters.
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
    """

    env: dict[str, Any] = field(default_factory=lambda: dict(ENV_DEFAULTS))
    n_worlds: int = 8
    ppo: PPOConfig = field(default_factory=PPOConfig)
    seed: int = 0
    total_timesteps: int = 1_000_000
    checkpoint_every: int = 100_000
    output_dir: str = "runs"
    run_name: str = ""
    torch_threads: int = 1
    progress_bar: bool = True
    log_interval: int = 1
    verbose: int = 0

    def __post_init__(self) -> None:
        _check(
            _is_int(self.n_worlds) and self.n_worlds >= 1, "n_worlds", "an int >= 1", self.n_worlds
        )
        _check(_is_int(self.seed) and self.seed >= 0, "seed", "an int >= 0", self.seed)
        _check(
            _is_int(self.total_timesteps) and self.total_timesteps >= 1,
            "total_timesteps",
            "an int >= 1",
            self.total_timesteps,
        )
        _check(
            _is_int(self.checkpoint_every) and self.checkpoint_every >= 0,
            "checkpoint_every",
            "an int >= 0 (0: no checkpoints)",
            self.checkpoint_every,
        )
        _check(
            isinstance(self.output_dir, str) and self.output_dir != "",
            "output_dir",
            "a non-empty string",
            self.output_dir,
        )
        _check(
            isinstance(self.run_name, str) and "/" not in self.run_name and self.run_name != "..",
            "run_name",
            "a string without '/' ('' = automatic)",
            self.run_name,
        )
        _check(
            _is_int(self.torch_threads) and self.torch_threads >= 1,
            "torch_threads",
            "an int >= 1",
            self.torch_threads,
        )
        _check(
            isinstance(self.progress_bar, bool), "progress_bar", "true or false", self.progress_bar
        )
        _check(
            _is_int(self.log_interval) and self.log_interval >= 1,
            "log_interval",
            "an int >= 1",
            self.log_interval,
        )
        _check(
            self.verbose in (0, 1, 2) and _is_int(self.verbose),
            "verbose",
            "0, 1 or 2",
            self.verbose,
        )
        if not isinstance(self.ppo, PPOConfig):
            raise ConfigError(f"ppo must be a PPOConfig, got {type(self.ppo).__name__}")
        object.__setattr__(self, "env", _validated_env(self.env))
        rollout = self.ppo.n_steps * self.n_worlds * self.params.n_robots
        if self.ppo.batch_size > rollout:
            raise ConfigError(
                f"ppo.batch_size must be <= the rollout size ppo.n_steps * n_worlds * "
                f"env.n_robots = {rollout}, got {self.ppo.batch_size}"
            )

    @property
    def params(self) -> FlockingParams:
        """The env's parameters (validated)."""
        return FlockingParams.from_kwargs(**self.env)

    @property
    def num_envs(self) -> int:
        """SB3 sub-envs: one per robot of every world."""
        return self.n_worlds * int(self.env["n_robots"])

    @property
    def default_run_name(self) -> str:
        return f"{self.env['scenario']}_n{self.env['n_robots']}_s{self.seed}"

    # ---- conversions -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain nested dict (lists, not tuples), as the TOML file holds it."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "ppo":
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
        names = [f.name for f in dataclasses.fields(cls)]
        for key in data:
            if key not in names:
                raise ConfigError(_unknown(key, names))
        kwargs = dict(data)
        if "ppo" in kwargs:
            ppo = kwargs["ppo"]
            if not isinstance(ppo, Mapping):
                raise ConfigError(f"ppo must be a table, got {ppo!r}")
            ppo_names = [f.name for f in dataclasses.fields(PPOConfig)]
            for key in ppo:
                if key not in ppo_names:
                    raise ConfigError(f"[ppo] {_unknown(key, ppo_names)}")
            kwargs["ppo"] = PPOConfig(**ppo)
        return cls(**kwargs)

    def to_toml(self) -> str:
        """The config as TOML text that ``load_config`` reads back to an equal config."""
        return dump_toml(self.to_dict())

    def save(self, path: str | Path) -> None:
        """Write ``to_toml()`` to ``path``."""
        Path(path).write_text(self.to_toml(), encoding="utf-8")


def _validated_env(env: Any) -> dict[str, Any]:
    """The env keywords as plain data, checked by building ``FlockingParams`` from them."""
    if not isinstance(env, Mapping):
        raise ConfigError(f"env must be a table of env keywords, got {env!r}")
    env = {**ENV_DEFAULTS, **env}
    for key in ENV_FORBIDDEN:
        if key in env:
            raise ConfigError(f"env.{key} cannot be set for training")
    names = [f.name for f in dataclasses.fields(FlockingParams) if f.name not in ENV_FORBIDDEN]
    for key in env:
        if key not in names:
            raise ConfigError(f"[env] {_unknown(key, names)}")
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
        FlockingParams.from_kwargs(**env)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"[env] {e}") from None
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
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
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
