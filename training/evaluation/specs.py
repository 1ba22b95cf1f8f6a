"""Policies named on the command line, and the guard that names a policy when it breaks.

A policy spec is a built-in name (``BUILTIN_POLICIES``), ``rules:READING`` (the rule
controller under a named reading of ``baselines.READINGS``), ``olfati-saber:KEY=VALUE,...`` or
``reynolds:KEY=VALUE,...`` (a classical comparator of ``baselines.comparators`` with some
of its parameters set, docs/comparators.md), ``model:PATH`` or a path ending in
``.zip`` (a saved Stable-Baselines3 model; ``PATH`` may be a run folder holding
``model.zip``), or ``rllib:PATH`` (an RLlib checkpoint folder of ``swarm-env train --backend
rllib``, or its run folder: ``training.rllib``). ``policy_from_spec`` turns it into a policy
factory, ``factory(env) -> policy``, the contract of ``swarm_env.episode.PolicyFactory``;
every fault of a spec (an unknown name, a missing or unloadable file, Ray not installed for
``rllib:``) is found here, before any episode runs.

``checked_factory`` wraps a factory so that a policy which raises, or returns actions the
env rejects, becomes a ``PolicyError`` naming the policy. ``policy_name`` gives a spec a
short name fit for a folder (``swarm-env run`` names its output after it).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import tomllib
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from baselines.base import PolicyError
from baselines.registry import POLICIES
from swarm_env.checks import did_you_mean
from swarm_env.episode import Policy, PolicyFactory
from swarm_env.params import FlockingParams
from training.runs.config import ConfigError, ResidualConfig
from training.runs.folder import (
    CHECKPOINTS,
    MODEL_FILE,
    STATUS_FILE,
    embedded_config,
    read_status,
    resume_command,
    run_dir_of,
    train_again_command,
)
from training.sb3.policy import SB3Policy, load_sb3_model

BUILTIN_POLICIES = POLICIES
"""The policies a spec names with no prefix: ``baselines.registry.POLICIES`` (name -> entry)."""
MODEL_PREFIX = "model:"
RULES_PREFIX = "rules:"
PUSH_PREFIX = "rules+push:"
RLLIB_PREFIX = "rllib:"
# A run folder's states (``status.json``) that leave no model.zip, as a message says them.
UNFINISHED = {
    "interrupted": "was interrupted at {t} timesteps",
    "failed": "failed at {t} timesteps",
    "running": "was last recorded training at {t} timesteps (still running, or it died)",
}


def tuned_policy(spec: str) -> PolicyFactory:
    """The factory of ``NAME:KEY=VALUE,...`` for a tunable policy of ``POLICIES``: its
    parameters (numbers) set to the values given. A malformed spec, an unknown parameter,
    one given twice or a bad value is a ``ValueError`` naming it, found here (the policy is
    built once on the default env parameters)."""
    name, _, text = spec.partition(":")
    entry = POLICIES[name]
    kwargs: dict[str, float] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not key.strip() or not math.isfinite(number):
            raise ValueError(
                f"policy {spec!r}: give {name}:KEY=VALUE,... with numbers, got {item!r}; "
                f"the parameters are {', '.join(entry.cls.DEFAULTS)}"  # type: ignore[attr-defined]
            )
        if key.strip() in kwargs:  # the last one would win silently
            raise ValueError(
                f"policy {spec!r}: parameter {key.strip()!r} given twice; give each once"
            )
        kwargs[key.strip()] = number
    try:
        entry.cls(params=FlockingParams(), **kwargs)
    except ValueError as e:
        raise ValueError(f"policy {spec!r}: {e}") from None
    return entry.factory(**kwargs)


def builtin_policy(name: str) -> PolicyFactory:
    """The factory of a policy of ``POLICIES`` (``"rules"``, ``"olfati-saber"``,
    ``"reynolds"``, ``"goal"``, ``"random"``, ``"zero"``, and any registered since)."""
    if name not in POLICIES:
        raise ValueError(f"unknown built-in policy {name!r}; known: {sorted(POLICIES)}")
    return POLICIES[name].factory()


def resolve_model_path(spec: str) -> Path:
    """The model zip of a policy spec: ``model:PATH`` or ``PATH.zip``; a run folder holding
    ``model.zip`` also works. Raises ``FileNotFoundError`` if there is no such file; for a
    run folder without ``model.zip``, its message says what ``status.json`` records
    (interrupted, failed, still running) and which checkpoint to evaluate instead."""
    raw = spec[len(MODEL_PREFIX) :] if spec.startswith(MODEL_PREFIX) else spec
    path = Path(raw).expanduser()
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        unfinished = _unfinished_run(path.parent) if path.name == MODEL_FILE else None
        if unfinished:
            raise FileNotFoundError(f"policy {spec!r}: {unfinished}")
        raise FileNotFoundError(f"policy {spec!r}: model file {str(path)!r} does not exist")
    return path


def _unfinished_run(run_dir: Path) -> str | None:
    """Why training run ``run_dir`` has no ``model.zip``, from its ``status.json`` (written by
    ``swarm-env train``), and what to do instead; None if it records no unfinished run."""
    status = read_status(run_dir) or {}
    state = status.get("state")
    if not isinstance(state, str) or state not in UNFINISHED:
        return None
    how = UNFINISHED[state].format(t=status.get("timesteps"))
    where = f"run {run_dir} {how} ({STATUS_FILE})"
    checkpoint = status.get("checkpoint")
    if not checkpoint:
        return (
            f"{where}, before any checkpoint; train it again with: {train_again_command(run_dir)}"
        )
    path = run_dir / str(checkpoint)
    return f"{where}; evaluate {path} or resume it with: {resume_command(path)}"


CONFIG_NAMES = ("config.toml", "config.json")
"""The names of a model's training config, in the order they are looked for."""
_CHECKPOINT_NAME = re.compile(r"model_\d+_steps\.zip")


def is_run_checkpoint(model_path: Path) -> bool:
    """True for a checkpoint of ``swarm-env train``: a zip in a run's ``checkpoints/`` folder,
    or named ``model_<T>_steps.zip`` (``training.runs.folder.checkpoint_path``)."""
    return model_path.parent.name == CHECKPOINTS or bool(
        _CHECKPOINT_NAME.fullmatch(model_path.name)
    )


def run_config_files(model_path: Path) -> list[Path]:
    """The training config a model is loaded with (at most one file): ``config.toml`` or
    ``config.json`` beside the model, else, for a checkpoint in ``RUN/checkpoints/``, its
    run folder's (``training.runs.folder.run_dir_of``). [] if there is none. The files to
    fingerprint with the model: the config says how it acts (the algorithm, ``[residual]``).
    """
    folders = [model_path.parent]
    if model_path.parent.name == CHECKPOINTS:
        folders.append(run_dir_of(model_path))
    for folder in folders:
        for name in CONFIG_NAMES:
            if (folder / name).is_file():
                return [folder / name]
    return []


def read_run_config(model_path: Path) -> dict[str, Any]:
    """The training config of a model (``run_config_files``: beside it, or its run folder's
    for a checkpoint; else the one its zip carries, ``embedded_config``), or {} for a model
    with none.

    Raises ``ValueError`` naming the file if it cannot be read or parsed, and for a
    checkpoint of ``swarm-env train`` (``is_run_checkpoint``) that has no config: it may be
    a residual on the rules, which would act as the bare correction without it."""
    files = run_config_files(model_path)
    if not files:
        embedded = embedded_config(model_path)
        if embedded is not None:
            return embedded
        if is_run_checkpoint(model_path):
            raise ValueError(
                f"{str(model_path)!r} is a checkpoint of swarm-env train, but its run folder "
                f"{str(run_dir_of(model_path))!r} has no {CONFIG_NAMES[0]} (it says how the "
                "model acts, e.g. as a residual on the rules); keep the checkpoint in "
                f"RUN/{CHECKPOINTS}/ beside its run's {CONFIG_NAMES[0]}, or copy that file "
                "beside it"
            )
        return {}
    path = files[0]
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (OSError, ValueError) as e:  # unreadable, not UTF-8, not TOML/JSON
        raise ValueError(f"the run config {str(path)!r} cannot be read: {e}") from e
    return data if isinstance(data, dict) else {}


def _find_key(config: Mapping[str, Any], key: str) -> Any:
    """The first value of ``key`` in a nested config (breadth first), or None."""
    queue: list[Mapping[str, Any]] = [config]
    while queue:
        node = queue.pop(0)
        if key in node and not isinstance(node[key], Mapping):
            return node[key]
        queue.extend(v for v in node.values() if isinstance(v, Mapping))
    return None


def algorithm_name(config: Mapping[str, Any]) -> str:
    """The SB3 algorithm a run config names (key ``algo`` or ``algorithm``; default PPO,
    what ``swarm-env train`` trains)."""
    return str(_find_key(config, "algo") or _find_key(config, "algorithm") or "PPO")


def model_policy(spec: str) -> PolicyFactory:
    """The factory of a saved SB3 model (``model:PATH`` or ``PATH.zip``), loaded once.

    The algorithm class is read from the config beside the model (key ``algo`` or
    ``algorithm``; default PPO, what ``swarm-env train`` trains). The config's ``[env]``
    table is compared with each evaluation env (``observation_mismatch``), with a warning if
    the observations differ. A model trained as a residual on the rules (its config's
    ``[residual] base = "rules"``, ``training.sb3.residual``) acts as the rules plus its
    correction (``ResidualPolicy``). Raises ``FileNotFoundError`` for a missing file and
    ``ValueError`` for a file SB3 cannot load or a bad ``[residual]`` table.
    """
    path = resolve_model_path(spec)
    try:
        config = read_run_config(path)
    except ValueError as e:
        raise ValueError(f"policy {spec!r}: {e}") from None
    model = load_sb3_model(spec, path, algorithm_name(config))
    warn_once = mismatch_warning(spec, config)
    residual = residual_config(spec, config)

    if residual.base:
        model.policy.with_base = True  # a ResidualMlpPolicy acts once the rules are beside it

    def factory(env: Any) -> Policy:
        warn_once(env)
        learned = SB3Policy(model, env, name=spec)
        if not residual.base:
            return learned
        from baselines import LeeChongPolicy
        from training.sb3.residual import ResidualPolicy

        rules = LeeChongPolicy(env, reading=residual.reading)
        return ResidualPolicy(learned, rules, residual.scale)

    return factory


def residual_config(spec: str, config: Mapping[str, Any]) -> ResidualConfig:
    """The ``[residual]`` table of a model's run config as a ``ResidualConfig`` (off if the
    config has none: every model trained before residual policies). A bad table is a
    ``ValueError`` naming the policy: acting without its base would be silently wrong."""
    table = config.get("residual", {})
    try:
        if not isinstance(table, Mapping):
            raise ConfigError(f"[residual] must be a table, got {table!r}")
        return ResidualConfig(**table)
    except (ConfigError, TypeError) as e:
        raise ValueError(f"policy {spec!r}: its run config's [residual] table: {e}") from e


def mismatch_warning(spec: str, config: Mapping[str, Any]) -> Callable[[Any], None]:
    """``warn(env)``: at its first call, a warning if the observation parameters of the run
    ``config``'s ``[env]`` table differ from ``env``'s (``observation_mismatch``)."""
    trained_env = config.get("env", {}) if isinstance(config.get("env"), Mapping) else {}
    warned = False

    def warn(env: Any) -> None:
        nonlocal warned
        if warned:
            return
        warned = True
        differ = observation_mismatch(trained_env, env.unwrapped.params)
        if differ:
            warnings.warn(
                f"policy {spec!r} was trained with {differ}; it sees other observations "
                "here (pass the same --frame/--sensing-radius/... to compare like with like)",
                stacklevel=3,
            )

    return warn


def rllib_run_config(spec: str, checkpoint: Path) -> dict[str, Any]:
    """The config of the run an RLlib checkpoint of ``swarm-env train`` belongs to: the
    ``config.toml`` of its run folder, the parent of ``rllib_model/`` or two levels up from
    ``checkpoints/rllib_<T>_steps/``; {} for a checkpoint elsewhere. ``ValueError`` naming
    ``spec`` if the file cannot be read."""
    from training.rllib import MODEL_DIR

    if checkpoint.name == MODEL_DIR:
        run_dir = checkpoint.parent
    elif checkpoint.parent.name == CHECKPOINTS:
        run_dir = checkpoint.parent.parent
    else:
        return {}
    try:
        return read_run_config(run_dir / MODEL_DIR)  # reads run_dir/config.toml
    except ValueError as e:
        raise ValueError(f"policy {spec!r}: {e}") from None


OBSERVATION_KEYS = ("frame", "sensing_radius", "d_u", "max_step", "n_neighbors", "n_lidar_rays")
"""Env parameters that change what a robot observes or what its action means."""


def observation_mismatch(trained_env: Mapping[str, Any], params: FlockingParams) -> str:
    """The observation parameters (``OBSERVATION_KEYS``) set in a model's training ``[env]``
    table that differ from ``params``, as ``"frame='random' (here 'goal'), ..."``; "" if
    none. Keys the table leaves out are the env defaults, compared as such."""
    defaults = FlockingParams.from_kwargs(
        **{k: v for k, v in trained_env.items() if k in OBSERVATION_KEYS}
    )
    parts = []
    for key in OBSERVATION_KEYS:
        trained, here = getattr(defaults, key), getattr(params, key)
        same = (
            math.isclose(trained, here, rel_tol=1e-9)
            if isinstance(here, float)
            else trained == here
        )
        if not same:
            parts.append(f"{key}={trained!r} (here {here!r})")
    return ", ".join(parts)


def rllib_policy(spec: str) -> PolicyFactory:
    """The factory of an RLlib checkpoint (``rllib:PATH``), its modules loaded once.

    Every fault is found here, before any episode: a missing path, a folder that is not an
    RLlib checkpoint of ``swarm-env train`` (nor a run folder holding one), Ray not
    installed (``FileNotFoundError`` or ``ValueError``, one line naming the spec). The
    policy (``training.rllib.RLlibPolicy``) acts for all robots in one batched forward
    pass, deterministically (the Gaussian's mean), with torch on one thread unless the
    process chose a count. As for a model (``model_policy``), the ``[env]`` table of its
    run's ``config.toml`` is compared with each evaluation env (``observation_mismatch``),
    with a warning if the observations differ.
    """
    from training.rllib import RayMissing, RLlibPolicy, load_modules, resolve_checkpoint

    raw = spec[len(RLLIB_PREFIX) :]
    if not raw:
        raise ValueError(f"policy {spec!r}: give the checkpoint, {RLLIB_PREFIX}PATH")
    checkpoint = resolve_checkpoint(spec, raw)
    warn_once = mismatch_warning(spec, rllib_run_config(spec, checkpoint))
    try:
        modules, info = load_modules(spec, checkpoint)  # sets torch to one thread
    except RayMissing as e:
        raise ValueError(str(e)) from None

    def factory(env: Any) -> Policy:
        warn_once(env)
        return RLlibPolicy(modules, info, env, spec)

    return factory


def reading_policy(reading: str) -> PolicyFactory:
    """The factory of the rule controller under ``reading`` (a key of ``baselines.READINGS``);
    ``ValueError`` naming the readings for an unknown one."""
    from baselines import READINGS, LeeChongPolicy

    if reading not in READINGS:
        raise ValueError(
            f"unknown reading {reading!r}{did_you_mean(reading, READINGS)} in "
            f"'{RULES_PREFIX}{reading}'; the readings are {', '.join(READINGS)}"
        )
    return functools.partial(LeeChongPolicy, reading=reading)


def _choice_values(spec: str, text: str) -> dict[str, Any]:
    """``KEY=VALUE,...`` as keywords: an int, else a float, else the text. A malformed item
    or a key given twice is a ``ValueError`` naming ``spec``."""
    out: dict[str, Any] = {}
    for item in text.split(","):
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not key or not value:
            raise ValueError(f"policy {spec!r}: give KEY=VALUE,..., got {item!r}")
        if key in out:
            raise ValueError(f"policy {spec!r}: {key!r} given twice; give each once")
        for kind in (int, float):
            try:
                out[key] = kind(value)
                break
            except ValueError:
                continue
        else:
            out[key] = value
    return out


def rules_policy(text: str) -> PolicyFactory:
    """``rules:READING`` (``reading_policy``) or ``rules:KEY=VALUE,...``: the rules under
    the default reading with those ``ControllerChoices`` set (``rules:drift=0.5``), checked
    here on the default env parameters."""
    if "=" not in text:
        return reading_policy(text)
    from baselines import LeeChongPolicy

    spec = RULES_PREFIX + text
    choices = _choice_values(spec, text)
    try:
        LeeChongPolicy(params=FlockingParams(), **choices)
    except (TypeError, ValueError) as e:
        raise ValueError(f"policy {spec!r}: {e}") from None
    return functools.partial(LeeChongPolicy, **choices)


def pushed_rules_policy(spec: str) -> PolicyFactory:
    """``rules+push:C``: the rules (default reading) plus a constant push of ``C`` (a
    fraction of max_step, in [0, 1]) along each robot's sensed G (``baselines.push``), or
    ``rules+push:C,KEY=VALUE,...`` with ``ControllerChoices`` set too."""
    from baselines.push import PushedRulesPolicy

    text = spec[len(PUSH_PREFIX) :]
    head, _, rest = text.partition(",")
    try:
        push = float(head)
    except ValueError:
        raise ValueError(
            f"policy {spec!r}: give {PUSH_PREFIX}C with C a number in [0, 1] (a fraction "
            f"of a step), got {head!r}"
        ) from None
    choices = _choice_values(spec, rest) if rest else {}
    try:
        PushedRulesPolicy(params=FlockingParams(), push=push, **choices)
    except (TypeError, ValueError) as e:
        raise ValueError(f"policy {spec!r}: {e}") from None
    return functools.partial(PushedRulesPolicy, push=push, **choices)


def _tunable() -> list[str]:
    """The names of the policies of ``POLICIES`` that take ``NAME:KEY=VALUE,...``."""
    return [name for name, entry in POLICIES.items() if entry.tunable]


def policy_from_spec(spec: str) -> PolicyFactory:
    """The factory of a policy named on the command line: a built-in name,
    ``rules:READING``, ``rules:KEY=VALUE,...``, ``rules+push:C``,
    ``olfati-saber:KEY=VALUE,...``, ``reynolds:KEY=VALUE,...``, ``model:PATH``, a path
    ending in ``.zip`` or ``rllib:PATH``. Unknown names raise ``ValueError``, missing model
    files ``FileNotFoundError``."""
    if spec in BUILTIN_POLICIES:
        return builtin_policy(spec)
    if spec.startswith(RULES_PREFIX):
        return rules_policy(spec[len(RULES_PREFIX) :])
    if spec.startswith(PUSH_PREFIX):
        return pushed_rules_policy(spec)
    if spec.partition(":")[0] in _tunable():
        return tuned_policy(spec)
    if spec.startswith(RLLIB_PREFIX):
        return rllib_policy(spec)
    if spec.startswith(MODEL_PREFIX) or spec.endswith(".zip"):
        return model_policy(spec)
    tuned = "".join(f"'{name}:KEY=VALUE,...', " for name in _tunable())
    raise ValueError(
        f"unknown policy {spec!r}; use one of {sorted(BUILTIN_POLICIES)}, "
        f"'{RULES_PREFIX}READING', '{RULES_PREFIX}KEY=VALUE,...', '{PUSH_PREFIX}C', {tuned}"
        f"'{MODEL_PREFIX}PATH', a path ending in .zip or '{RLLIB_PREFIX}PATH'"
    )


def digest_files(digest: Any, files: Iterable[tuple[str, Path]]) -> None:
    """Feed each (name, file) pair to ``digest``: the name, a NUL, the file's bytes (read in
    blocks), a NUL."""
    for name, path in files:
        digest.update(name.encode() + b"\0")
        with path.open("rb") as f:
            for block in iter(functools.partial(f.read, 1 << 20), b""):
                digest.update(block)
        digest.update(b"\0")


def spec_fingerprint(spec: str) -> str | None:
    """What a file-backed spec loads, as ``sha256:HEX``, or None for a spec that loads no
    file (the rules, the comparators, random, zero), whose code the row's commit fixes.

    - ``model:PATH`` (or a bare ``PATH.zip``): the model zip, and the run config beside it
      (``config.toml`` or ``config.json``: it names the algorithm that loads the zip);
    - ``rllib:PATH``: every file of the checkpoint folder the policy loads (a run folder's
      ``rllib_model/``), by relative name, in name order.

    ``FileNotFoundError``/``ValueError`` naming the spec, as loading it would."""
    digest = hashlib.sha256()
    if spec.startswith(RLLIB_PREFIX):
        from training.rllib import resolve_checkpoint

        root = resolve_checkpoint(spec, spec[len(RLLIB_PREFIX) :])
        files = sorted(p for p in root.rglob("*") if p.is_file())
        digest_files(digest, ((f.relative_to(root).as_posix(), f) for f in files))
    elif spec.startswith(MODEL_PREFIX) or spec.endswith(".zip"):
        model = resolve_model_path(spec)
        configs = run_config_files(model)  # a checkpoint's are its run's (issue 23, class 2)
        digest_files(digest, [("model", model)])
        digest_files(digest, [(c.name, c) for c in configs if c.is_file()])
    else:
        return None
    return "sha256:" + digest.hexdigest()


def policy_name(spec: str) -> str:
    """A short name of a policy spec, fit for a folder name: a built-in's own name,
    ``rules-READING`` for ``rules:READING``, ``NAME-KEY-VALUE_...`` for a tuned comparator
    ``NAME:KEY=VALUE,...``, or ``model-RUN`` for a run's ``model.zip``
    (``model-RUN-model_<T>_steps`` for one of its checkpoints, ``model-STEM`` for any other
    zip), ``rllib-RUN`` (``rllib-RUN-rllib_<T>_steps``) for an RLlib checkpoint. Raises as
    ``resolve_model_path`` (``training.rllib.resolve_checkpoint``)."""
    if spec in BUILTIN_POLICIES:
        return spec
    if spec.startswith((RULES_PREFIX, PUSH_PREFIX)):
        policy_from_spec(spec)  # refuses an unknown reading, choice or push
        head, _, text = spec.partition(":")
        text = text.replace("=", "-").replace(",", "_")
        return f"{head}-" + re.sub(r"[^A-Za-z0-9._-]+", "_", text)
    if spec.partition(":")[0] in _tunable():
        tuned_policy(spec)  # refuses a bad parameter
        name, _, text = spec.partition(":")
        text = text.replace("=", "-").replace(",", "_")
        return f"{name}-" + re.sub(r"[^A-Za-z0-9._-]+", "_", text)
    prefix = "model"
    if spec.startswith(RLLIB_PREFIX):
        from training.rllib import MODEL_DIR, resolve_checkpoint

        prefix = "rllib"
        path = resolve_checkpoint(spec, spec[len(RLLIB_PREFIX) :]).resolve()
        is_final = path.name == MODEL_DIR
    else:
        path = resolve_model_path(spec).resolve()
        is_final = path.name == MODEL_FILE
    if is_final:
        name = path.parent.name
    elif path.parent.name == CHECKPOINTS:
        name = f"{run_dir_of(path).name}-{path.stem if prefix == 'model' else path.name}"
    else:
        name = path.stem if prefix == "model" else path.name
    # Only characters that are safe in a folder name on every system.
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return f"{prefix}-{cleaned}" if cleaned else prefix


class CheckedPolicy:
    """Wraps a policy so that any API break is a ``PolicyError`` naming the policy.

    Each action dict is validated with the env's own check (``actions_to_array``: one
    finite (2,) action per agent) before ``env.step`` sees it, so the message names the
    policy and still gives the env's reason. ``last_behavior`` is passed through, so
    ``run_episode`` still records the rule controller's behaviours.
    """

    def __init__(self, name: str, policy: Policy, env: Any) -> None:
        self.name = name
        self.policy = policy
        self.env = env

    @property
    def behaviors(self) -> tuple[str, ...]:
        """The wrapped policy's ``behaviors`` (empty if it has none)."""
        return tuple(getattr(self.policy, "behaviors", ()))

    @property
    def last_behavior(self) -> Any:
        """The wrapped policy's ``last_behavior`` (None if it has none)."""
        return getattr(self.policy, "last_behavior", None)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, Any]:
        """Call the policy and validate its actions; raise ``PolicyError`` on any fault."""
        try:
            actions = self.policy(observations)
        except Exception as e:
            raise PolicyError(f"policy {self.name!r} raised {type(e).__name__}: {e}") from e
        try:
            self.env.unwrapped.actions_to_array(actions)
        except ValueError as e:
            raise PolicyError(f"policy {self.name!r} returned invalid actions: {e}") from e
        return actions


def checked_factory(name: str, factory: PolicyFactory, seed: int) -> PolicyFactory:
    """``factory`` for an episode seeded ``seed``: its policy seeded (if it has a callable
    ``seed``) and wrapped in ``CheckedPolicy``; a failure to build it is a ``PolicyError``."""

    def make(env: Any) -> Policy:
        try:
            policy = factory(env)
        except PolicyError:
            raise
        except Exception as e:
            raise PolicyError(f"policy {name!r} could not be built: {type(e).__name__}: {e}") from e
        seeder = getattr(policy, "seed", None)
        if callable(seeder):
            seeder(seed)
        return CheckedPolicy(name, policy, env)

    return make
