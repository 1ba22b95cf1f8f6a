"""One evaluation harness for any policy (``swarm-env evaluate``).

Every policy (the rule controller, a learned SB3 model, a random or zero comparator, or any
callable a user brings) is run through the PettingZoo API only: ``env.reset(seed=...)`` and
``env.step(action_dict)`` on ``swarm_env.flocking_v0.parallel_env``. The true state is read
only for scoring, through ``env.unwrapped.metrics()`` (definitions in ``swarm_env.metrics``
and docs/environment.md), recorded per step by ``swarm_env.episode.run_episode``.

Each (policy, scenario) is run over the same seeds, so every policy meets the same start
positions. Each per-episode metric is summarised over seeds as a mean with a 95%
percentile-bootstrap confidence interval (``bootstrap_ci``; 10,000 resamples drawn by a
seeded generator, so the interval is reproducible).

Python API::

    from training.evaluate import evaluate_policies, builtin_policy
    results = evaluate_policies(
        {"rules": builtin_policy("rules"), "zero": builtin_policy("zero")},
        scenarios=["open"], seeds=range(5), env_kwargs={"n_robots": 30, "max_cycles": 200},
    )
    results.get("rules", "open", "final_goal_progress")  # MetricSummary(mean, low, high, n)

A policy factory is ``factory(env) -> policy``, ``policy(obs_dict) -> action_dict`` (the
contract of ``LeeChongPolicy``). If the policy has a callable ``seed`` attribute, the
harness calls ``policy.seed(episode_seed)`` before the episode, so a stochastic policy is
reproducible per episode whatever the order the episodes run in.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import tomllib
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from baselines.experiments import plot_neighbor_counts
from swarm_env import flocking_v0
from swarm_env.episode import EpisodeRecord, run_episode, to_jsonable
from swarm_env.params import FlockingParams
from swarm_env.render import save_figure
from swarm_env.scenarios import SCENARIOS

Policy = Callable[[dict[str, np.ndarray]], dict[str, Any]]
PolicyFactory = Callable[[Any], Policy]

BUILTIN_POLICIES: dict[str, str] = {
    "rules": "the paper's rule controller (baselines.LeeChongPolicy)",
    "random": "uniform random actions in [-1, 1]^2, seeded per episode",
    "zero": "every robot stays put (action (0, 0))",
}
MODEL_PREFIX = "model:"
CI_METHOD = "percentile bootstrap of the mean over seeds"
DEFAULT_SEEDS = (0, 1, 2, 3, 4)
DEFAULT_RESAMPLES = 10_000
TB_REWARD_TAG = "rollout/ep_rew_mean"


class PolicyError(ValueError):
    """A policy broke the API (raised, or returned actions the env rejects); names it."""


class MetricSpec(NamedTuple):
    """One reported per-episode metric."""

    key: str
    label: str
    better: str  # "higher", "lower" or "" (neither): shown as an arrow in the tables


METRICS: tuple[MetricSpec, ...] = (
    MetricSpec("episode_reward_per_robot", "episode reward per robot", "higher"),
    MetricSpec("final_mean_neighbors_at_du", "neighbours at d_u, final", "higher"),
    MetricSpec("time_mean_neighbors_at_du", "neighbours at d_u, time-mean", "higher"),
    MetricSpec("final_distance_matrix_error", "Distance-Matrix error, final", "lower"),
    MetricSpec("time_mean_distance_matrix_error", "Distance-Matrix error, time-mean", "lower"),
    MetricSpec("final_n_components", "swarms, final", "lower"),
    MetricSpec("max_n_components", "swarms, max", "lower"),
    MetricSpec("splits", "split events", ""),
    MetricSpec("merges", "merge events", ""),
    MetricSpec("obstacle_contacts", "obstacle contacts (robot-steps)", "lower"),
    MetricSpec("min_pair_distance", "min pair distance", "higher"),
    MetricSpec("final_goal_progress", "goal progress, final (d_u)", "higher"),
    MetricSpec("final_arrival_fraction", "arrival fraction, final", "higher"),
    MetricSpec("reached_90pct_arrival", "episodes reaching 90% arrival", "higher"),
    MetricSpec("time_to_90pct_arrival_s", "time to 90% arrival (s)", "lower"),
)
METRIC_KEYS: tuple[str, ...] = tuple(m.key for m in METRICS)


# ---- confidence intervals -------------------------------------------------------------------
class MetricSummary(NamedTuple):
    """Mean of a metric over episodes with its confidence interval [low, high].

    ``n`` is the number of finite values the summary is over (an episode can lack a value,
    e.g. the time to 90% arrival of an episode that never got there); all NaN if n = 0.
    """

    mean: float
    low: float
    high: float
    n: int


def bootstrap_ci(
    values: ArrayLike,
    *,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> MetricSummary:
    """Mean and percentile-bootstrap confidence interval of the mean.

    Definition: drop non-finite values (n left); draw ``n_resamples`` resamples of size n
    with replacement from them with ``numpy.random.default_rng(seed)``; the interval is the
    ``(1 − confidence)/2`` and ``(1 + confidence)/2`` quantiles (numpy's default linear
    interpolation) of the resample means (Efron & Tibshirani 1993, §13.3). The same seed and
    data give the same interval. Identical values give a zero-width interval; n = 1 gives
    ``low = high = mean``; n = 0 gives NaN everywhere.

    Args:
        values: per-episode values (1-D).
        confidence: the interval's nominal coverage, in (0, 1).
        n_resamples: bootstrap resamples, >= 1.
        seed: seed of the resampling generator.

    Returns:
        ``MetricSummary(mean, low, high, n)``.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 1:
        raise ValueError(f"n_resamples must be an int >= 1, got {n_resamples!r}")
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return MetricSummary(math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n == 1 or np.all(x == x[0]):
        # Every resample mean equals the mean; skip the draw (and its rounding).
        return MetricSummary(mean, mean, mean, n)
    rng = np.random.default_rng(seed)
    # Resample means computed as one (n_resamples, n) gather: no loop over resamples.
    means = x[rng.integers(0, n, size=(n_resamples, n))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return MetricSummary(mean, float(low), float(high), n)


# ---- per-episode metrics --------------------------------------------------------------------
def _finite_mean(values: Sequence[float]) -> float:
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """The scalar metrics of one recorded episode (the keys of ``METRICS``).

    Final values are those of the last recorded state; time-means average the recorded
    states after the reset (t >= 1; the start state is the same for every policy, so it is
    left out), skipping states where the metric is undefined (NaN). The rest comes from
    ``EpisodeRecord.summary`` (split/merge events, min pair distance over the episode, time
    to 90% arrival: the first recorded time with ``arrival_fraction >= 0.9``, NaN if never).
    """
    s = rec.summary()
    time_to = s["time_to_90pct_arrival_s"]
    out: dict[str, float] = {
        "episode_reward_per_robot": float(s["episode_reward_per_robot"]),
        "final_mean_neighbors_at_du": float(s["final_mean_neighbors_at_du"]),
        "time_mean_neighbors_at_du": _finite_mean(rec.mean_neighbors_at_du[1:]),
        "final_distance_matrix_error": float(s["final_distance_matrix_error"]),
        "time_mean_distance_matrix_error": _finite_mean(rec.distance_matrix_error[1:]),
        "final_n_components": float(s["final_n_components"]),
        "max_n_components": float(s["max_n_components"]),
        "splits": float(s["splits"]),
        "merges": float(s["merges"]),
        "obstacle_contacts": float(s["obstacle_contacts"]),
        "min_pair_distance": float(s["min_pair_distance"]),
        "final_goal_progress": float(s["final_goal_progress"]),
        "final_arrival_fraction": float(s["final_arrival_fraction"]),
        "reached_90pct_arrival": 0.0 if time_to is None else 1.0,
        "time_to_90pct_arrival_s": math.nan if time_to is None else float(time_to),
    }
    return out


# ---- policies ---------------------------------------------------------------------------------
class ZeroPolicy:
    """Every robot stays put: action (0, 0)."""

    def __init__(self, env: Any = None) -> None:
        pass

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Observation dict -> action dict of zeros with the same keys."""
        zero = np.zeros(2, dtype=np.float32)
        return dict.fromkeys(observations, zero)


class RandomPolicy:
    """Uniform random actions in [-1, 1]² per robot, from its own seeded generator.

    The generator is seeded from ``(seed, 1)`` (a ``SeedSequence``), not ``seed`` alone, so
    its stream is not the env's ``default_rng(seed)`` stream that drew the start positions.
    """

    def __init__(self, env: Any = None, seed: int = 0) -> None:
        self.seed(seed)

    def seed(self, seed: int) -> None:
        """Restart the action stream for an episode seeded ``seed``."""
        self._rng = np.random.default_rng([int(seed), 1])

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Observation dict -> action dict of uniform random actions, one draw per call."""
        keys = list(observations)
        actions = self._rng.uniform(-1.0, 1.0, size=(len(keys), 2)).astype(np.float32)
        return dict(zip(keys, actions))


def _rules_factory(env: Any) -> Policy:
    from baselines import LeeChongPolicy

    return LeeChongPolicy(env)


def builtin_policy(name: str) -> PolicyFactory:
    """The factory of a built-in policy: ``"rules"``, ``"random"`` or ``"zero"``."""
    factories: dict[str, PolicyFactory] = {
        "rules": _rules_factory,
        "random": RandomPolicy,
        "zero": ZeroPolicy,
    }
    if name not in factories:
        raise ValueError(f"unknown built-in policy {name!r}; known: {sorted(factories)}")
    return factories[name]


class SB3Policy:
    """A Stable-Baselines3 model acting per robot, with parameter sharing.

    All robots' observations are stacked into one ``(N, obs_dim)`` batch and passed to
    ``model.predict(batch, deterministic=True)``, which returns ``(N, 2)`` actions (already
    clipped to the action space by SB3). ``obs_normalizer`` (e.g. a loaded ``VecNormalize``'s
    ``normalize_obs``), if given, is applied first, for a model trained on normalised input.
    """

    def __init__(
        self,
        model: Any,
        env: Any,
        name: str = "model",
        obs_normalizer: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        obs_dim = env.unwrapped.params.obs_dim
        model_shape = tuple(getattr(model.observation_space, "shape", ()) or ())
        if model_shape != (obs_dim,):
            raise PolicyError(
                f"policy {name!r} expects observations of shape {model_shape}, the env gives "
                f"({obs_dim},): match n_neighbors/n_lidar_rays to the model's training config"
            )
        action_shape = tuple(getattr(model.action_space, "shape", ()) or ())
        if action_shape != (2,):
            raise PolicyError(f"policy {name!r} has action shape {action_shape}, not (2,)")
        self.model = model
        self.obs_normalizer = obs_normalizer

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Observation dict -> action dict, one batched ``predict`` for all robots."""
        keys = list(observations)
        if not keys:
            return {}
        batch = np.stack([observations[a] for a in keys])
        if self.obs_normalizer is not None:
            batch = self.obs_normalizer(batch)
        actions, _ = self.model.predict(batch, deterministic=True)
        return dict(zip(keys, np.asarray(actions)))


def resolve_model_path(spec: str) -> Path:
    """The model zip of a policy spec: ``model:PATH`` or ``PATH.zip``; a run folder holding
    ``model.zip`` also works. Raises ``FileNotFoundError`` if there is no such file."""
    raw = spec[len(MODEL_PREFIX) :] if spec.startswith(MODEL_PREFIX) else spec
    path = Path(raw).expanduser()
    if path.is_dir():
        path = path / "model.zip"
    if not path.is_file():
        raise FileNotFoundError(f"policy {spec!r}: model file {str(path)!r} does not exist")
    return path


def read_run_config(model_path: Path) -> dict[str, Any]:
    """The training config saved beside a model (``config.toml`` or ``config.json``), or {}."""
    for name in ("config.toml", "config.json"):
        path = model_path.parent / name
        if path.is_file():
            text = path.read_text()
            data = tomllib.loads(text) if name.endswith(".toml") else json.loads(text)
            return data if isinstance(data, dict) else {}
    return {}


def _find_key(config: Mapping[str, Any], key: str) -> Any:
    """The first value of ``key`` in a nested config (breadth first), or None."""
    queue: list[Mapping[str, Any]] = [config]
    while queue:
        node = queue.pop(0)
        if key in node and not isinstance(node[key], Mapping):
            return node[key]
        queue.extend(v for v in node.values() if isinstance(v, Mapping))
    return None


def model_policy(spec: str) -> PolicyFactory:
    """The factory of a saved SB3 model (``model:PATH`` or ``PATH.zip``), loaded once.

    The algorithm class is read from the config beside the model (key ``algo`` or
    ``algorithm``; default PPO, what ``training/train.py`` trains). The config's ``[env]``
    table is compared with each evaluation env (``observation_mismatch``), with a warning if
    the observations differ. Raises ``FileNotFoundError`` for a missing file and
    ``ValueError`` for a file SB3 cannot load.
    """
    path = resolve_model_path(spec)
    try:
        import stable_baselines3 as sb3
    except ImportError as e:  # the train extra is optional
        raise ValueError(
            f"policy {spec!r}: stable-baselines3 is not installed (pip install '.[train]')"
        ) from e
    config = read_run_config(path)
    algo_name = str(_find_key(config, "algo") or _find_key(config, "algorithm") or "PPO")
    algo = getattr(sb3, algo_name.upper(), None)
    if algo is None:
        raise ValueError(f"policy {spec!r}: unknown SB3 algorithm {algo_name!r} in its config")
    try:
        model = algo.load(str(path), device="cpu")
    except Exception as e:  # a corrupt or foreign zip: any loader error is a bad argument
        raise ValueError(f"policy {spec!r}: cannot load {str(path)!r}: {e}") from e
    trained_env = config.get("env", {}) if isinstance(config.get("env"), Mapping) else {}
    warned = False

    def factory(env: Any) -> Policy:
        nonlocal warned
        if not warned:
            warned = True
            differ = observation_mismatch(trained_env, env.unwrapped.params)
            if differ:
                warnings.warn(
                    f"policy {spec!r} was trained with {differ}; it sees other observations "
                    "here (pass the same --frame/--sensing-radius/... to compare like with like)",
                    stacklevel=2,
                )
        return SB3Policy(model, env, name=spec)

    return factory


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


def policy_from_spec(spec: str) -> PolicyFactory:
    """The factory of a policy named on the command line: a built-in name, ``model:PATH``
    or a path ending in ``.zip``. Unknown names raise ``ValueError``, missing model files
    ``FileNotFoundError``."""
    if spec in BUILTIN_POLICIES:
        return builtin_policy(spec)
    if spec.startswith(MODEL_PREFIX) or spec.endswith(".zip"):
        return model_policy(spec)
    raise ValueError(
        f"unknown policy {spec!r}; use one of {sorted(BUILTIN_POLICIES)}, "
        f"'{MODEL_PREFIX}PATH' or a path ending in .zip"
    )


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


def _checked_factory(name: str, factory: PolicyFactory, seed: int) -> PolicyFactory:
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


# ---- the harness ------------------------------------------------------------------------------
@dataclass
class EvaluationResults:
    """What ``evaluate_policies`` measured.

    Attributes:
        policies, scenarios, seeds: what was run, in order.
        env_kwargs: the env keywords shared by every episode (besides ``scenario``).
        records: the per-step ``EpisodeRecord`` of every episode, per (policy, scenario),
            in seed order.
        episodes: one row per episode: ``policy``, ``scenario``, ``seed`` and the metrics.
        summary: per (policy, scenario, metric) the mean and CI over seeds.
        ci: how the intervals were computed (method, confidence, resamples, seed).
    """

    policies: list[str]
    scenarios: list[str]
    seeds: list[int]
    env_kwargs: dict[str, Any]
    records: dict[tuple[str, str], list[EpisodeRecord]] = field(default_factory=dict)
    episodes: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[tuple[str, str, str], MetricSummary] = field(default_factory=dict)
    ci: dict[str, Any] = field(default_factory=dict)

    def get(self, policy: str, scenario: str, metric: str) -> MetricSummary:
        """The summary of one metric of one policy on one scenario."""
        return self.summary[(policy, scenario, metric)]

    def summary_rows(self) -> list[dict[str, Any]]:
        """The summary as flat rows (CSV/JSON): policy, scenario, metric, mean, CI, n."""
        return [
            {
                "policy": p,
                "scenario": s,
                "metric": m,
                "mean": v.mean,
                "ci_low": v.low,
                "ci_high": v.high,
                "n": v.n,
                "n_episodes": len(self.seeds),
            }
            for (p, s, m), v in self.summary.items()
        ]

    def to_json(self) -> dict[str, Any]:
        """Everything but the per-step records, JSON-ready (NaN and inf become null)."""
        return to_jsonable(
            {
                "policies": self.policies,
                "scenarios": self.scenarios,
                "seeds": self.seeds,
                "env_kwargs": {k: v for k, v in self.env_kwargs.items() if _jsonable(v)},
                "ci": self.ci,
                "metrics": {m.key: {"label": m.label, "better": m.better} for m in METRICS},
                "summary": self.summary_rows(),
                "episodes": self.episodes,
            }
        )


def _jsonable(value: Any) -> bool:
    return isinstance(value, (str, int, float, bool, type(None), list, dict))


def evaluate_policies(
    policies: Mapping[str, PolicyFactory],
    scenarios: Iterable[str],
    seeds: Iterable[int] = DEFAULT_SEEDS,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    record_every: int = 1,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    ci_seed: int = 0,
    progress: bool = True,
) -> EvaluationResults:
    """Run every policy on every scenario and seed and summarise the metrics over seeds.

    Each episode makes a fresh env ``flocking_v0.parallel_env(**env_kwargs,
    scenario=scenario)``, builds its policy with ``factory(env)`` (seeded with the episode
    seed if it has ``seed``), resets with ``seed`` and steps until truncation, all through
    the PettingZoo API (``swarm_env.episode.run_episode``); metrics are recorded every
    ``record_every`` steps and at the end.

    Args:
        policies: display name -> policy factory (``factory(env) -> policy``).
        scenarios: scenario names (``swarm_env.scenarios.SCENARIOS``).
        seeds: episode seeds; every (policy, scenario) runs all of them.
        env_kwargs: ``FlockingParams`` keywords shared by all episodes (not ``scenario``).
        record_every: record the metrics every k steps (1: every step).
        confidence: CI coverage. n_resamples, ci_seed: the bootstrap's (``bootstrap_ci``).
        progress: show a tqdm bar over episodes (on stderr).

    Returns:
        ``EvaluationResults``.

    Raises:
        ValueError: bad arguments (no policy, unknown scenario, bad env keyword value, ...).
        TypeError: an unknown env keyword.
        PolicyError: a policy broke the API; the message names it.
    """
    names = list(policies)
    scenario_list = list(scenarios)
    seed_list = [int(s) for s in seeds]
    kwargs = dict(env_kwargs or {})
    if not names:
        raise ValueError("no policies to evaluate")
    if not scenario_list:
        raise ValueError("no scenarios to evaluate")
    if not seed_list:
        raise ValueError("no seeds to evaluate")
    if "scenario" in kwargs:
        raise ValueError("pass scenarios in `scenarios`, not in env_kwargs")
    if "render_mode" in kwargs:
        raise ValueError("render_mode is not used by the evaluation; leave it out")
    unknown = [s for s in scenario_list if s not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; known: {sorted(SCENARIOS)}")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ValueError(f"record_every must be an int >= 1, got {record_every!r}")
    for scenario in scenario_list:  # bad env keywords fail here, before any episode runs
        FlockingParams.from_kwargs(**kwargs, scenario=scenario)
    bootstrap_ci([0.0, 1.0], confidence=confidence, n_resamples=n_resamples)  # validate

    results = EvaluationResults(names, scenario_list, seed_list, kwargs)
    results.ci = {
        "method": CI_METHOD,
        "confidence": confidence,
        "n_resamples": n_resamples,
        "seed": ci_seed,
        "quantiles": "numpy.quantile, linear interpolation",
    }
    from tqdm import tqdm

    total = len(names) * len(scenario_list) * len(seed_list)
    bar = tqdm(total=total, desc="evaluate", unit="episode", disable=not progress)
    try:
        for name in names:
            for scenario in scenario_list:
                bar.set_postfix_str(f"{name} on {scenario}")
                records: list[EpisodeRecord] = []
                for seed in seed_list:
                    rec, _ = run_episode(
                        {**kwargs, "scenario": scenario},
                        seed,
                        policy_factory=_checked_factory(name, policies[name], seed),
                        record_every=record_every,
                    )
                    records.append(rec)
                    row: dict[str, Any] = {"policy": name, "scenario": scenario, "seed": seed}
                    row.update(episode_metrics(rec))
                    results.episodes.append(row)
                    bar.update(1)
                results.records[(name, scenario)] = records
    finally:
        bar.close()

    for name in names:
        for scenario in scenario_list:
            rows = [
                r for r in results.episodes if r["policy"] == name and r["scenario"] == scenario
            ]
            for key in METRIC_KEYS:
                results.summary[(name, scenario, key)] = bootstrap_ci(
                    [r[key] for r in rows],
                    confidence=confidence,
                    n_resamples=n_resamples,
                    seed=ci_seed,
                )
    return results


# ---- tables -----------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    """A number in a table: about three significant digits, no exponent for usual values."""
    if not math.isfinite(x):
        return "—" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    a = abs(x)
    if a >= 100:
        return f"{x:.1f}"
    if a >= 1 or a == 0:
        return f"{x:.2f}"
    if a >= 0.01:
        return f"{x:.3f}"
    return f"{x:.2e}"


def _cell(v: MetricSummary) -> str:
    if v.n == 0:
        return "—"
    return f"{_fmt(v.mean)} [{_fmt(v.low)}, {_fmt(v.high)}]"


def _metric_label(m: MetricSpec, n_seeds: int, n: set[int]) -> str:
    arrow = {"higher": " ↑", "lower": " ↓"}.get(m.better, "")
    label = m.label + arrow
    if n and n != {n_seeds}:  # some episodes had no value: say over how many
        label += " (n = " + "/".join(str(k) for k in sorted(n)) + f" of {n_seeds})"
    return label


def table_rows(results: EvaluationResults, scenario: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one scenario's table: one row per metric, one column per policy."""
    header = ["metric", *results.policies]
    rows = []
    for m in METRICS:
        values = [results.get(p, scenario, m.key) for p in results.policies]
        ns = {v.n for v in values}
        rows.append([_metric_label(m, len(results.seeds), ns), *(_cell(v) for v in values)])
    return header, rows


def _ci_note(results: EvaluationResults) -> str:
    ci = results.ci
    return (
        f"mean [{ci['confidence']:.0%} CI] over {len(results.seeds)} seeds "
        f"({', '.join(map(str, results.seeds))}); CI: {ci['method']}, "
        f"{ci['n_resamples']} resamples, generator seed {ci['seed']}"
    )


def _env_note(results: EvaluationResults) -> str:
    kw = results.env_kwargs
    return ", ".join(f"{k}={v}" for k, v in sorted(kw.items())) or "env defaults"


def format_text(results: EvaluationResults) -> str:
    """The results as plain-text tables for the terminal, one per scenario."""
    out = io.StringIO()
    for scenario in results.scenarios:
        header, rows = table_rows(results, scenario)
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
        out.write(f"\n== {scenario} ({_env_note(results)})\n")
        line = "  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip()
        out.write(line + "\n" + "-" * len(line) + "\n")
        for r in rows:
            out.write("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() + "\n")
    out.write(f"\n{_ci_note(results)}\n")
    return out.getvalue()


def format_markdown(results: EvaluationResults) -> str:
    """The results as a markdown document, one table per scenario."""
    out = io.StringIO()
    out.write("# Evaluation results\n\n")
    out.write(f"Policies: {', '.join(f'`{p}`' for p in results.policies)}. ")
    out.write(f"Env: {_env_note(results)}.\n\n")
    out.write(f"Each cell: {_ci_note(results)}. ↑/↓: higher/lower is better.\n")
    for scenario in results.scenarios:
        header, rows = table_rows(results, scenario)
        out.write(f"\n## {scenario}\n\n")
        out.write("| " + " | ".join(header) + " |\n")
        out.write("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|\n")
        for r in rows:
            out.write("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |\n")
    return out.getvalue()


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Rows of dicts as CSV (columns from the first row); NaN written as an empty cell."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        if not rows:
            return path
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: "" if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}
            )
    return path


# ---- plots ------------------------------------------------------------------------------------
def mean_record(records: Sequence[EpisodeRecord]) -> EpisodeRecord:
    """An ``EpisodeRecord`` whose neighbour histogram is the mean over ``records`` (same t)."""
    first = records[0]
    if any(r.t != first.t for r in records):
        raise ValueError("records to average must share their recorded steps")
    rec = EpisodeRecord(first.scenario, first.n_robots, first.sensing_radius, -1, first.dt)
    rec.t = list(first.t)
    rec.neighbor_histogram = np.mean([r.neighbor_histogram for r in records], axis=0).tolist()
    return rec


def plot_fig8(results: EvaluationResults, out: Path) -> list[Path]:
    """Per scenario, the paper's Fig. 8 (robots with k = 0…6 neighbours at d_u over time),
    one panel per policy, each the mean over seeds."""
    paths = []
    for scenario in results.scenarios:
        recs = [mean_record(results.records[(p, scenario)]) for p in results.policies]
        n = len(results.seeds)
        labels = [f"{p} (mean of {n} seed{'s' if n > 1 else ''})" for p in results.policies]
        first = recs[0]
        title = f"{scenario}, N = {first.n_robots}, SB = {first.sensing_radius:g} d_u"
        paths.append(plot_neighbor_counts(recs, out / f"fig8_{scenario}.png", title, labels=labels))
    return paths


def plot_metrics(results: EvaluationResults, out: Path) -> list[Path]:
    """Per scenario, one panel per metric: each policy's mean with its CI as an error bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    n_cols = 5
    n_rows = math.ceil(len(METRICS) / n_cols)
    x = np.arange(len(results.policies))
    colors = plt.get_cmap("tab10")
    for scenario in results.scenarios:
        fig, axes = plt.subplots(
            n_rows, n_cols, figsize=(3.4 * n_cols, 2.9 * n_rows), squeeze=False
        )
        for ax, m in zip(axes.flat, METRICS):
            values = [results.get(p, scenario, m.key) for p in results.policies]
            if all(v.n == 0 for v in values):  # e.g. no episode reached 90% arrival
                ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
            for i, v in enumerate(values):
                if v.n == 0:
                    continue
                err = [[v.mean - v.low], [v.high - v.mean]]
                ax.errorbar([i], [v.mean], yerr=err, fmt="o", capsize=4, color=colors(i % 10), ms=5)
            arrow = {"higher": " (↑)", "lower": " (↓)"}.get(m.better, "")
            ax.set_title(m.label + arrow, fontsize=9)
            ax.set_xticks(x, results.policies, rotation=20, fontsize=8)
            ax.set_xlim(-0.6, len(results.policies) - 0.4)
            ax.grid(alpha=0.3, axis="y")
        for ax in list(axes.flat)[len(METRICS) :]:
            ax.set_visible(False)
        fig.suptitle(
            f"{scenario}: mean and {results.ci['confidence']:.0%} bootstrap CI over "
            f"{len(results.seeds)} seeds"
        )
        paths.append(save_figure(fig, out / f"metrics_{scenario}.png", dpi=100))
    return paths


def read_learning_curves(
    logdir: Path, tag: str = TB_REWARD_TAG
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Scalar ``tag`` (default ``rollout/ep_rew_mean``) per TensorBoard run under ``logdir``.

    A run is a folder holding ``events.out.tfevents.*`` files (SB3 writes one per run, e.g.
    ``PPO_1/``); it is read with tensorboard's ``EventAccumulator``, all events kept.
    Returns run name (its path relative to ``logdir``) -> (steps, values), sorted by step;
    runs without the tag are left out.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dirs = sorted({p.parent for p in logdir.rglob("events.out.tfevents.*")})
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for run in run_dirs:
        acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
        acc.Reload()
        if tag not in acc.Tags().get("scalars", []):
            continue
        events = acc.Scalars(tag)
        steps = np.array([e.step for e in events], dtype=np.int64)
        values = np.array([e.value for e in events], dtype=np.float64)
        order = np.argsort(steps, kind="stable")
        name = str(run.relative_to(logdir)) if run != logdir else logdir.name
        curves[name] = (steps[order], values[order])
    return curves


def plot_learning_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]], path: Path, tag: str = TB_REWARD_TAG
) -> Path:
    """Learning curves: ``tag`` against environment timesteps, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for name, (steps, values) in curves.items():
        # Markers where there are few points: a run of one rollout is a single point.
        ax.plot(steps, values, label=name, marker="o" if len(steps) < 30 else None, ms=3)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(tag)
    ax.set_title("learning curves (TensorBoard)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


# ---- writing everything -----------------------------------------------------------------------
def write_outputs(results: EvaluationResults, out: Path, plots: bool = True) -> list[Path]:
    """Write ``results.md``, ``results.csv`` (summary), ``episodes.csv`` (one row per
    episode), ``results.json`` and, with ``plots``, ``fig8_<scenario>.png`` and
    ``metrics_<scenario>.png`` into ``out``. Returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    md = out / "results.md"
    md.write_text(format_markdown(results))
    written.append(md)
    written.append(write_csv(out / "results.csv", results.summary_rows()))
    written.append(write_csv(out / "episodes.csv", results.episodes))
    js = out / "results.json"
    js.write_text(json.dumps(results.to_json(), indent=1, ensure_ascii=False) + "\n")
    written.append(js)
    if plots:
        written += plot_fig8(results, out)
        written += plot_metrics(results, out)
    return written


# ---- swarm-env evaluate -----------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``swarm-env evaluate``."""
    p = argparse.ArgumentParser(
        prog="swarm-env evaluate",
        description=(
            "Score policies on the paper's metrics over several scenarios and seeds: mean and "
            "95% percentile-bootstrap CI over seeds, as a table, markdown, CSV, JSON and plots."
        ),
        epilog=(
            "policies: "
            + "; ".join(f"{k}: {v}" for k, v in BUILTIN_POLICIES.items())
            + f"; {MODEL_PREFIX}PATH or PATH.zip: a saved SB3 model (or a run folder with "
            "model.zip). Exit status: 0 ok; 1 a policy broke the API during an episode; 2 bad "
            "arguments (unknown policy or scenario, missing model file, bad env value, a policy "
            "that cannot be built for the env)."
        ),
    )
    p.add_argument("--policies", nargs="+", default=["rules", "random", "zero"], metavar="POLICY")
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["open", "fig7"],
        metavar="SCENARIO",
        help=f"from {sorted(SCENARIOS)} (default: open fig7)",
    )
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seeds", nargs="+", type=int, default=None, help="default: 0 1 2 3 4")
    seeds.add_argument("--n-seeds", type=int, default=None, help="use seeds 0 .. n-1")
    p.add_argument("--n-robots", type=int, default=100)
    p.add_argument("--max-cycles", type=int, default=1000, help="steps per episode")
    p.add_argument("--sensing-radius", type=float, default=None, help="SB (default 3.5 d_u)")
    p.add_argument("--activation", default=None, choices=["synchronous", "asynchronous"])
    p.add_argument("--frame", default=None, choices=["goal", "random"])
    p.add_argument("--n-neighbors", type=int, default=None, help="K (must match a model's)")
    p.add_argument("--n-lidar-rays", type=int, default=None, help="L (must match a model's)")
    p.add_argument("--record-every", type=int, default=1, help="record metrics every k steps")
    p.add_argument("--resamples", type=int, default=DEFAULT_RESAMPLES, help="bootstrap draws")
    p.add_argument("--confidence", type=float, default=0.95)
    p.add_argument("--ci-seed", type=int, default=0, help="seed of the bootstrap generator")
    p.add_argument("--tb-logdir", type=Path, default=None, help="plot learning curves from it")
    p.add_argument("--out", type=Path, default=Path("runs/evaluate"), help="output folder")
    p.add_argument("--no-plots", action="store_true", help="write tables and data only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _error(message: str) -> int:
    print(f"swarm-env evaluate: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env evaluate``: 0 on success; 1 if a policy broke the API during an episode; 2
    on bad arguments (unknown policy or scenario, missing model file, bad env value, or a
    policy that cannot be built for the env, e.g. a model of another observation size)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse exits 2 on bad arguments, 0 on --help
        return int(e.code or 0)

    if len(set(args.policies)) != len(args.policies):
        return _error(f"a policy is named twice: {args.policies}")
    unknown = [s for s in args.scenarios if s not in SCENARIOS]
    if unknown:
        return _error(f"unknown scenario(s) {unknown}; known: {sorted(SCENARIOS)}")
    if args.n_seeds is not None and args.n_seeds < 1:
        return _error(f"--n-seeds must be >= 1, got {args.n_seeds}")
    seeds = (
        list(range(args.n_seeds))
        if args.n_seeds is not None
        else (args.seeds if args.seeds is not None else list(DEFAULT_SEEDS))
    )
    if args.tb_logdir is not None and not args.tb_logdir.is_dir():
        return _error(f"--tb-logdir {str(args.tb_logdir)!r} is not a folder")

    env_kwargs: dict[str, Any] = {"n_robots": args.n_robots, "max_cycles": args.max_cycles}
    for key in ("sensing_radius", "activation", "frame", "n_neighbors", "n_lidar_rays"):
        value = getattr(args, key)
        if value is not None:
            env_kwargs[key] = value
    try:
        for s in args.scenarios:
            FlockingParams.from_kwargs(**env_kwargs, scenario=s)
        bootstrap_ci([0.0, 1.0], confidence=args.confidence, n_resamples=args.resamples)
    except (TypeError, ValueError) as e:
        return _error(str(e))

    try:
        factories = {spec: policy_from_spec(spec) for spec in args.policies}
        # Build each policy once on the first scenario's env before any episode runs, so a
        # model that does not fit the env (e.g. another observation size) is a bad argument.
        probe = flocking_v0.parallel_env(**env_kwargs, scenario=args.scenarios[0])
        for spec, factory in factories.items():
            _checked_factory(spec, factory, seeds[0])(probe)
    except (FileNotFoundError, ValueError) as e:  # PolicyError is a ValueError
        return _error(str(e))

    try:
        results = evaluate_policies(
            factories,
            args.scenarios,
            seeds,
            env_kwargs,
            record_every=args.record_every,
            confidence=args.confidence,
            n_resamples=args.resamples,
            ci_seed=args.ci_seed,
            progress=not args.no_progress,
        )
    except PolicyError as e:
        print(f"swarm-env evaluate: {e}", file=sys.stderr)
        return 1
    except (TypeError, ValueError) as e:
        return _error(str(e))

    print(format_text(results))
    written = write_outputs(results, args.out, plots=not args.no_plots)
    if args.tb_logdir is not None:
        curves = read_learning_curves(args.tb_logdir)
        if curves:
            written.append(plot_learning_curves(curves, args.out / "learning_curves.png"))
        else:
            print(
                f"swarm-env evaluate: no '{TB_REWARD_TAG}' scalars under {args.tb_logdir}; "
                "no learning-curve plot",
                file=sys.stderr,
            )
    print(f"wrote {args.out}/: " + ", ".join(p.name for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
