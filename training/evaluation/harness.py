"""The evaluation harness: every policy on every scenario and seed, summarised over seeds.

Every policy is run through the PettingZoo API only, ``env.reset(seed=...)`` and
``env.step(action_dict)`` on ``swarm_env.flocking_v0.parallel_env``, by
``swarm_env.episode.run_episode``; the true state is read only for scoring, through
``env.unwrapped.metrics()`` (definitions in ``swarm_env.metrics`` and docs/environment.md).

Each (policy, scenario) is run over the same evaluation seeds, so every policy meets the
same start positions. Each per-episode metric (``swarm_env.registry.EPISODE_METRICS``, read
when the evaluation runs, so a metric registered at run time is in it) is summarised over the
evaluation seeds as a mean with a 95% percentile-bootstrap confidence interval
(``bootstrap_ci``: ``scipy.stats.bootstrap``, 10,000 resamples drawn by a seeded
generator, so the interval is reproducible).

The episodes are independent tasks (``baselines.fanout.fan_out``): they run in this
process, in ``jobs`` local processes or as Ray tasks (``ray_address``), with identical
results, since each episode's seed is fixed by the plan and its policy is rebuilt from the
same spec or factory. A policy reaches a worker as its factory, pickled; a
``SpecFactory`` (what a spec string becomes) travels as its spec and is rebuilt there, so
a factory holding a torch model need not pickle.

Several policies can be the training seeds of one method (``methods``): the method is then
summarised as the interquartile mean (IQM) across its training seeds of each seed's mean,
with rliable's stratified bootstrap confidence interval (``iqm_ci``), the way of reporting
of Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice".
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from baselines.fanout import TaskError, check_mode, fan_out
from swarm_env.checks import as_float, as_int
from swarm_env.episode import EpisodeRecord, Policy, PolicyFactory, run_episode, to_jsonable
from swarm_env.params import FlockingParams
from swarm_env.registry import EPISODE_METRICS, EpisodeMetric
from swarm_env.scenarios import scenario_name
from training.evaluation.specs import (
    PolicyError,
    checked_factory,
    policy_from_spec,
    spec_fingerprint,
)

CI_METHOD = "percentile bootstrap of the mean over the evaluation seeds (scipy.stats.bootstrap)"
AGGREGATE_METHOD = (
    "IQM across training seeds of each seed's mean over the evaluation seeds; "
    "stratified bootstrap CI (rliable, percentile)"
)
DEFAULT_SEEDS = (0, 1, 2, 3, 4)
DEFAULT_RESAMPLES = 10_000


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
    """Mean and percentile-bootstrap confidence interval of the mean, over evaluation episodes.

    Definition: drop non-finite values (n left); ``scipy.stats.bootstrap`` of the mean with
    ``method="percentile"``, ``n_resamples`` resamples of size n drawn with replacement by
    ``numpy.random.default_rng(seed)``; the interval is the ``(1 − confidence)/2`` and
    ``(1 + confidence)/2`` percentiles of the resample means (Efron & Tibshirani 1993,
    §13.3). The same seed and data give the same interval. Identical values give a
    zero-width interval; n = 1 gives ``low = high = mean``; n = 0 gives NaN everywhere.

    Args:
        values: per-episode values (1-D).
        confidence: the interval's nominal coverage, in (0, 1).
        n_resamples: bootstrap resamples, >= 1.
        seed: seed of the resampling generator.

    Returns:
        ``MetricSummary(mean, low, high, n)``.
    """
    from scipy.stats import bootstrap

    confidence = as_float("confidence", confidence, gt=0.0, lt=1.0)
    n_resamples = as_int("n_resamples", n_resamples, ge=1)
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return MetricSummary(math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n == 1 or np.all(x == x[0]):
        # Every resample mean equals the mean: no draw (scipy refuses n = 1; and no rounding).
        return MetricSummary(mean, mean, mean, n)
    res = bootstrap(
        (x,),
        np.mean,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return MetricSummary(
        mean, float(res.confidence_interval.low), float(res.confidence_interval.high), n
    )


def iqm(scores: ArrayLike) -> np.ndarray:
    """The interquartile mean of each column of ``scores`` (runs x tasks): the mean of the
    runs left after cutting ``floor(n/4)`` from each end of the sorted column (so with fewer
    than 4 runs it is the mean). This is ``scipy.stats.trim_mean(proportiontocut=0.25)``,
    so on one column ``rliable.metrics.aggregate_iqm``, written with one sort so that the
    bootstrap, which calls it once per resample, does not pay scipy's per-call checks."""
    a = np.sort(np.asarray(scores, dtype=np.float64), axis=0)
    n = a.shape[0]
    cut = n // 4
    return np.atleast_1d(a[cut : n - cut].mean(axis=0))


def iqm_ci(
    scores: ArrayLike,
    *,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> list[MetricSummary]:
    """The IQM across runs of each task (column) of ``scores`` (runs x tasks), with rliable's
    stratified bootstrap confidence interval (Agarwal et al. 2021).

    Here a run is a training seed (its score the mean over evaluation episodes) and a task
    one (scenario, metric). ``rliable.library.get_interval_estimates`` resamples the runs
    of each task independently (stratified by task) ``n_resamples`` times and takes the
    percentile interval of the resampled IQMs. A run without a finite score on a task is left
    out of that task (``n`` counts the runs used); n = 0 gives NaN, n = 1 or identical scores
    a zero-width interval.

    rliable draws its resamples from NumPy's global generator whatever ``random_state`` it is
    given (``StratifiedBootstrap.update_indices`` calls ``np.random.choice``), so the
    global generator is seeded with ``seed`` for the draw and restored after it: the same
    scores and seed give the same intervals, and the caller's random stream is left as it
    was.

    Returns:
        One ``MetricSummary(iqm, low, high, n)`` per column.
    """
    confidence = as_float("confidence", confidence, gt=0.0, lt=1.0)
    n_resamples = as_int("n_resamples", n_resamples, ge=1)
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"scores must be a (runs, tasks) matrix, got shape {s.shape}")
    out: list[MetricSummary | None] = [None] * s.shape[1]
    finite = np.isfinite(s)
    # Columns are bootstrapped together when they use the same runs (usually all of them):
    # one resampling loop for many tasks instead of one each.
    patterns: dict[bytes, list[int]] = {}
    for j in range(s.shape[1]):
        patterns.setdefault(finite[:, j].tobytes(), []).append(j)
    for columns in patterns.values():
        rows = finite[:, columns[0]]
        block = s[rows][:, columns]
        n = block.shape[0]
        if n == 0:
            for j in columns:
                out[j] = MetricSummary(math.nan, math.nan, math.nan, 0)
            continue
        point = iqm(block)
        constant = np.all(block == block[0], axis=0)
        varying = [k for k in range(len(columns)) if n > 1 and not constant[k]]
        low, high = point.copy(), point.copy()
        if varying:
            lo, hi = _stratified_interval(block[:, varying], confidence, n_resamples, seed)
            low[varying], high[varying] = lo, hi
        for k, j in enumerate(columns):
            out[j] = MetricSummary(float(point[k]), float(low[k]), float(high[k]), n)
    return [m for m in out if m is not None]


def require_rliable() -> Any:
    """``rliable.library``, or ``ImportError`` with one line saying how to install it (the
    aggregate over training seeds needs it; an evaluation of single policies does not)."""
    try:
        from rliable import library
    except Exception as e:  # not installed, or a dependency it cannot import
        raise ImportError(
            f"the IQM over training seeds needs rliable ({type(e).__name__}: {e}); "
            "install it with: pip install '.[train]'"
        ) from e
    return library


def _stratified_interval(
    block: np.ndarray, confidence: float, n_resamples: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """The percentile stratified-bootstrap interval (rliable's) of the per-column IQM of
    ``block`` (every entry finite), drawn from the global generator seeded ``seed``."""
    rly = require_rliable()
    # The legacy global generator is what rliable draws from; there is no other way in.
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        _, intervals = rly.get_interval_estimates(
            {"scores": block},
            iqm,
            method="percentile",
            reps=n_resamples,
            confidence_interval_size=confidence,
        )
    finally:
        np.random.set_state(saved)  # noqa: NPY002
    ci = np.asarray(intervals["scores"], dtype=np.float64)
    return ci[0], ci[1]


# ---- the harness ------------------------------------------------------------------------------
@dataclass
class EvaluationResults:
    """What ``evaluate_policies`` measured.

    Attributes:
        policies, scenarios, seeds: what was run, in order (``seeds`` are the evaluation
            seeds: every policy ran every one on every scenario).
        env_kwargs: the env keywords shared by every episode (besides ``scenario``).
        records: the per-step ``EpisodeRecord`` of every episode, per (policy, scenario),
            in seed order.
        episodes: one row per episode: ``policy``, ``scenario``, ``seed`` and the metrics.
        summary: per (policy, scenario, metric) the mean and CI over the evaluation seeds.
        ci: how those intervals were computed (method, confidence, resamples, seed).
        methods: method name -> the policies that are its training seeds (two or more).
        aggregate: per (method, scenario, metric) the IQM across its training seeds of each
            seed's mean (``summary``), with its stratified bootstrap CI (``iqm_ci``).
        aggregate_ci: how those intervals were computed.
        labels: policy or method -> its label in the plots (default: its name).
        metrics: the per-episode metrics measured, in table order: those of
            ``EPISODE_METRICS`` when the results were made (a metric registered later is
            not in them).
    """

    policies: list[str]
    scenarios: list[str]
    seeds: list[int]
    env_kwargs: dict[str, Any]
    records: dict[tuple[str, str], list[EpisodeRecord]] = field(default_factory=dict)
    episodes: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[tuple[str, str, str], MetricSummary] = field(default_factory=dict)
    ci: dict[str, Any] = field(default_factory=dict)
    methods: dict[str, list[str]] = field(default_factory=dict)
    aggregate: dict[tuple[str, str, str], MetricSummary] = field(default_factory=dict)
    aggregate_ci: dict[str, Any] = field(default_factory=dict)
    labels: dict[str, str] = field(default_factory=dict)
    metrics: tuple[EpisodeMetric, ...] = field(
        default_factory=lambda: tuple(EPISODE_METRICS.values())
    )

    def get(self, policy: str, scenario: str, metric: str) -> MetricSummary:
        """The summary of one metric on one scenario: of a policy (mean and CI over the
        evaluation seeds), or of a method (IQM and CI across its training seeds)."""
        if policy in self.methods:
            return self.aggregate[(policy, scenario, metric)]
        return self.summary[(policy, scenario, metric)]

    @property
    def columns(self) -> list[str]:
        """What the report compares, in the order given: each policy that is no method's
        training seed, and each method where its first training seed was."""
        member = {p: m for m, names in self.methods.items() for p in names}
        out: list[str] = []
        for p in self.policies:
            name = member.get(p, p)
            if name not in out:
                out.append(name)
        return out

    def label(self, name: str) -> str:
        """The plot label of a policy or method."""
        return self.labels.get(name, name)

    def summary_rows(self) -> list[dict[str, Any]]:
        """The summary as flat rows (CSV/JSON): policy, scenario, metric, mean, CI, n, and
        the method a policy is a training seed of ("" if none)."""
        member = {p: m for m, names in self.methods.items() for p in names}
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
                "method": member.get(p, ""),
            }
            for (p, s, m), v in self.summary.items()
        ]

    def aggregate_rows(self) -> list[dict[str, Any]]:
        """The aggregate over training seeds as flat rows: method, scenario, metric, IQM, CI,
        n (training seeds with a value), and the training seeds' names."""
        return [
            {
                "method": meth,
                "scenario": s,
                "metric": m,
                "iqm": v.mean,
                "ci_low": v.low,
                "ci_high": v.high,
                "n": v.n,
                "n_training_seeds": len(self.methods[meth]),
                "n_episodes_per_seed": len(self.seeds),
                "training_seeds": " ".join(self.methods[meth]),
            }
            for (meth, s, m), v in self.aggregate.items()
        ]

    def to_json(self) -> dict[str, Any]:
        """Everything but the per-step records, JSON-ready (NaN and inf become null)."""
        data: dict[str, Any] = {
            "policies": self.policies,
            "scenarios": self.scenarios,
            "seeds": self.seeds,
            "env_kwargs": {k: v for k, v in self.env_kwargs.items() if _jsonable(v)},
            "ci": self.ci,
            "metrics": {m.key: {"label": m.label, "better": m.better} for m in self.metrics},
            "summary": self.summary_rows(),
            "episodes": self.episodes,
        }
        if self.methods:
            data["methods"] = self.methods
            data["aggregate_ci"] = self.aggregate_ci
            data["aggregate"] = self.aggregate_rows()
        if self.labels:
            data["labels"] = self.labels
        return to_jsonable(data)


def _jsonable(value: Any) -> bool:
    """Plain data (NumPy scalars too), not objects such as a ``Scenario``."""
    return isinstance(value, (str, int, float, bool, type(None), list, dict, np.generic))


class EvaluationPlan(NamedTuple):
    """What ``evaluate_policies`` will run, validated: nothing here can fail later but a
    policy."""

    names: list[str]
    scenarios: list[str]
    seeds: list[int]
    env_kwargs: dict[str, Any]
    methods: dict[str, list[str]]
    labels: dict[str, str]


def check_methods(
    methods: Mapping[str, Sequence[str]] | None, names: Sequence[str]
) -> dict[str, list[str]]:
    """``methods`` (method name -> its training seeds, policy names) as plain lists, or
    ``ValueError``: a method of fewer than two policies, an unknown policy, a policy in two
    methods (or twice in one), a method named like a policy."""
    out: dict[str, list[str]] = {}
    seen: dict[str, str] = {}
    for method, members in (methods or {}).items():
        members = list(members)
        if method in names:
            raise ValueError(f"method {method!r} has the name of a policy")
        if len(members) < 2:
            raise ValueError(
                f"method {method!r} needs two or more training seeds (policies), got {members}"
            )
        for p in members:
            if p not in names:
                raise ValueError(f"method {method!r}: {p!r} is not one of the policies")
            if p in seen:
                raise ValueError(f"policy {p!r} is a training seed of {seen[p]!r} already")
            seen[p] = method
        out[str(method)] = members
    return out


def check_seeds(seeds: Iterable[object]) -> list[int]:
    """``seeds`` as a non-empty list of ints >= 0 (``reset(seed=)`` takes no other), or
    ``ValueError`` naming the first bad one."""
    out = [as_int("seed", s, ge=0) for s in seeds]
    if not out:
        raise ValueError("no seeds to evaluate")
    return out


def plan_evaluation(
    policies: Mapping[str, PolicyFactory | str],
    scenarios: Iterable[str],
    seeds: Iterable[int],
    env_kwargs: Mapping[str, Any] | None,
    *,
    record_every: int,
    confidence: float,
    n_resamples: int,
    methods: Mapping[str, Sequence[str]] | None = None,
    labels: Mapping[str, str] | None = None,
) -> EvaluationPlan:
    """Check every argument of ``evaluate_policies`` before any episode runs.

    Raises ``ValueError`` (``TypeError`` for an unknown env keyword) naming the bad input.
    """
    names = list(policies)
    scenario_list = list(scenarios)
    kwargs = dict(env_kwargs or {})
    if not names:
        raise ValueError("no policies to evaluate")
    if not scenario_list:
        raise ValueError("no scenarios to evaluate")
    seed_list = check_seeds(seeds)
    if "scenario" in kwargs:
        raise ValueError("pass scenarios in `scenarios`, not in env_kwargs")
    if "render_mode" in kwargs:
        raise ValueError("render_mode is not used by the evaluation; leave it out")
    for s in scenario_list:
        scenario_name(s, "scenarios")
    as_int("record_every", record_every, ge=1)
    for scenario in scenario_list:  # bad env keywords fail here, before any episode runs
        FlockingParams.from_kwargs(**kwargs, scenario=scenario)
    bootstrap_ci([0.0, 1.0], confidence=confidence, n_resamples=n_resamples)  # validates
    method_map = check_methods(methods, names)
    if method_map:
        require_rliable()  # before the episodes, not after them
    label_map = {str(k): str(v) for k, v in (labels or {}).items()}
    unknown = [k for k in label_map if k not in names and k not in method_map]
    if unknown:
        raise ValueError(f"labels of unknown policies or methods: {unknown}")
    return EvaluationPlan(names, scenario_list, seed_list, kwargs, method_map, label_map)


class PolicyFileChanged(ValueError):
    """A policy's file is not the one that was checked when the command started: a worker
    refused to load it (or it changed while it was loaded). The message names the policy,
    the file and both digests, and says to run the command again."""

    def __init__(self, spec: str, where: str, expected: str | None, found: str | None) -> None:
        def short(digest: str | None) -> str:
            if digest is None or digest == _MISSING:
                return "missing"
            return "sha256 " + digest.removeprefix("sha256:")[:12] + "…"

        super().__init__(
            f"policy {spec!r}: {where} changed after it was checked ({short(expected)} "
            f"then, {short(found)} now); nothing is scored from it: run the command again"
        )
        self.spec, self.where, self.expected, self.found = spec, where, expected, found

    def __reduce__(self) -> tuple[Any, ...]:  # raised in a worker, re-raised here
        return (type(self), (self.spec, self.where, self.expected, self.found))


_MISSING = "missing"  # the digest of a file that cannot be read


_BUILT: dict[str, PolicyFactory] = {}
_BUILT_KEEP = 8  # factories a worker process keeps (each may hold a model)


class SpecFactory:
    """A policy factory named by its spec (``training.evaluation.specs.policy_from_spec``:
    ``rules``, ``rules:READING``, ``model:PATH`` ...), sent to worker processes as that spec.

    It is built once where it is first called (or given built, ``factory``), and pickles as
    its spec and a token of this instance only (each task is pickled on its own): a worker
    process rebuilds it at its first episode and keeps it (the last ``_BUILT_KEEP``
    instances) for the other episodes of the same instance, so a model is loaded once per
    worker, from the same file (on a cluster the path must exist on every node).

    The spec sent has its path made absolute where the instance was made
    (``absolute_spec``), so that a worker whose working folder differs (a Ray worker runs
    in the raylet's) loads the same file; ``spec``, its name in ``repr`` and messages, is
    the spec as given.

    A worker loads only the file that was checked here: the instance keeps the SHA-256 of
    what its spec loads (``training.evaluation.specs.spec_fingerprint``: the model and the run
    config beside it, or an RLlib checkpoint's files) as it was when the factory was built
    here (taken before and after the load, so a file that changed during it is refused
    too; for a ``factory`` given built, taken when the instance is made), and a worker
    refuses to build from a file whose digest differs (``PolicyFileChanged``).
    """

    def __init__(self, spec: str, factory: PolicyFactory | None = None) -> None:
        if not isinstance(spec, str) or not spec:
            raise ValueError(f"a policy spec must be a non-empty string, got {spec!r}")
        self.spec = spec
        self._where = self.absolute_spec(spec)  # what a worker builds from
        self._token = uuid.uuid4().hex
        self._factory = factory
        self._sent = False  # an unpickled copy: its builds are shared through ``_BUILT``
        # The digest of the files the factory was built from (None: no file, or not built).
        self.fingerprint: str | None = None
        if factory is not None:
            try:
                self.fingerprint = spec_fingerprint(self.spec)
            except (FileNotFoundError, ValueError):  # a worker then refuses whatever is there
                self.fingerprint = _MISSING

    @staticmethod
    def absolute_spec(spec: str) -> str:
        """``spec`` with the path of ``model:PATH``, ``rllib:PATH`` or ``PATH.zip`` made
        absolute against this process's working folder (``~`` expanded); any other spec
        (a built-in name, ``rules:READING``) as it is. Parsed as ``policy_from_spec``
        parses it."""
        from pathlib import Path

        from training.evaluation.specs import (
            BUILTIN_POLICIES,
            MODEL_PREFIX,
            RLLIB_PREFIX,
            RULES_PREFIX,
        )

        if spec in BUILTIN_POLICIES or spec.startswith(RULES_PREFIX):
            return spec
        for prefix in (RLLIB_PREFIX, MODEL_PREFIX):
            if spec.startswith(prefix):
                raw = spec[len(prefix) :]
                return prefix + str(Path(raw).expanduser().absolute()) if raw else spec
        if spec.endswith(".zip"):
            return str(Path(spec).expanduser().absolute())
        return spec

    def build(self) -> PolicyFactory:
        """The factory itself (``policy_from_spec``'s errors if the spec is bad)."""
        if self._factory is None:
            built = _BUILT.get(self._token) if self._sent else None
            if built is None:
                where = self._where if self._sent else self.spec
                try:
                    before = spec_fingerprint(where)
                except (FileNotFoundError, ValueError):  # policy_from_spec says why
                    before = _MISSING
                if self._sent and self.fingerprint is not None and before != self.fingerprint:
                    raise PolicyFileChanged(self.spec, self._where, self.fingerprint, before)
                built = policy_from_spec(where)
                after = spec_fingerprint(where)
                if after != before:  # changed while it loaded: which version is not known
                    raise PolicyFileChanged(self.spec, self._where, before, after)
                if not self._sent:
                    self.fingerprint = after
                if self._sent:
                    if len(_BUILT) >= _BUILT_KEEP:
                        del _BUILT[next(iter(_BUILT))]  # the oldest
                    _BUILT[self._token] = built
            self._factory = built
        return self._factory

    def __call__(self, env: Any) -> Policy:
        """The policy for ``env``, from the factory (built on the first call, ``build``)."""
        return self.build()(env)

    def __getstate__(self) -> dict[str, str | None]:
        # Never the built factory; the spec to build from has an absolute path, and the
        # digest of the files checked here.
        return {
            "spec": self.spec,
            "where": self._where,
            "token": self._token,
            "fingerprint": self.fingerprint,
        }

    def __setstate__(self, state: dict[str, str | None]) -> None:
        spec, token = state["spec"], state["token"]
        assert spec is not None and token is not None
        self.spec, self._token, self._factory = spec, token, None
        self._where = state.get("where") or self.spec
        self.fingerprint = state.get("fingerprint")
        self._sent = True

    def __repr__(self) -> str:
        return f"SpecFactory({self.spec!r})"


def as_factories(policies: Mapping[str, PolicyFactory | str]) -> dict[str, PolicyFactory]:
    """Each policy as a factory: a spec string becomes a built ``SpecFactory`` (so a bad
    spec fails here: ``ValueError``, or ``FileNotFoundError`` for a missing model)."""
    out: dict[str, PolicyFactory] = {}
    for name, policy in policies.items():
        if isinstance(policy, str):
            factory = SpecFactory(policy)
            factory.build()
            out[name] = factory
        else:
            out[name] = policy
    return out


class EpisodeTask(NamedTuple):
    """One episode of an evaluation: the policy and its factory, the scenario and seed."""

    name: str
    factory: PolicyFactory
    scenario: str
    seed: int
    env_kwargs: dict[str, Any]
    record_every: int

    def label(self) -> str:
        """The episode in messages."""
        return f"{self.name!r} on {self.scenario}, seed {self.seed}"


def run_episode_task(task: EpisodeTask) -> EpisodeRecord:
    """One episode of ``task`` (``swarm_env.episode.run_episode``), its policy seeded with
    the task's seed and checked (``checked_factory``); a worker runs exactly this."""
    rec, _ = run_episode(
        {**task.env_kwargs, "scenario": task.scenario},
        task.seed,
        policy_factory=checked_factory(task.name, task.factory, task.seed),
        record_every=task.record_every,
    )
    return rec


def run_episodes(
    plan: EvaluationPlan,
    policies: Mapping[str, PolicyFactory],
    results: EvaluationResults,
    record_every: int,
    progress: bool,
    jobs: int = 1,
    ray_address: str | None = None,
) -> None:
    """Run every (policy, scenario, seed) of ``plan`` (``fan_out``: here, in ``jobs``
    processes or on Ray); fill ``results.records`` and ``results.episodes`` (one row per
    episode, in plan order whatever the order they finished in). A policy that breaks the
    API is a ``PolicyError`` naming it and the episode."""
    tasks = [
        EpisodeTask(name, policies[name], scenario, seed, plan.env_kwargs, record_every)
        for name in plan.names
        for scenario in plan.scenarios
        for seed in plan.seeds
    ]
    try:
        recs = fan_out(
            run_episode_task,
            tasks,
            jobs=jobs,
            ray_address=ray_address,
            progress=progress,
            desc="evaluate",
            unit="episode",
            label=EpisodeTask.label,
        )
    except TaskError as e:
        if isinstance(e.cause, PolicyError):
            raise PolicyError(f"{e.cause} (episode {e.label})") from e
        if isinstance(e.cause, PolicyFileChanged):
            raise e.cause from e
        raise
    for task, rec in zip(tasks, recs, strict=True):
        results.records.setdefault((task.name, task.scenario), []).append(rec)
        row: dict[str, Any] = {"policy": task.name, "scenario": task.scenario, "seed": task.seed}
        row.update({m.key: m(rec) for m in results.metrics})  # those its tables report
        results.episodes.append(row)


def summarise(
    results: EvaluationResults, *, confidence: float, n_resamples: int, ci_seed: int
) -> None:
    """Fill ``results.summary``: per (policy, scenario, metric) the mean and bootstrap CI
    over the episodes' values."""
    for name in results.policies:
        for scenario in results.scenarios:
            rows = [
                r for r in results.episodes if r["policy"] == name and r["scenario"] == scenario
            ]
            for key in (m.key for m in results.metrics):
                results.summary[(name, scenario, key)] = bootstrap_ci(
                    [r[key] for r in rows],
                    confidence=confidence,
                    n_resamples=n_resamples,
                    seed=ci_seed,
                )


def summarise_methods(
    results: EvaluationResults, *, confidence: float, n_resamples: int, ci_seed: int
) -> None:
    """Fill ``results.aggregate``: per (method, scenario, metric) the IQM across the
    method's training seeds of each seed's mean over the evaluation seeds, with the
    stratified bootstrap CI (``iqm_ci``; scenarios x metrics are its tasks)."""
    tasks = [(s, m.key) for s in results.scenarios for m in results.metrics]
    for method, members in results.methods.items():
        scores = [[results.summary[(p, s, m)].mean for s, m in tasks] for p in members]
        summaries = iqm_ci(scores, confidence=confidence, n_resamples=n_resamples, seed=ci_seed)
        for (s, m), v in zip(tasks, summaries):
            results.aggregate[(method, s, m)] = v


def _empty_results(
    plan: EvaluationPlan, confidence: float, n_resamples: int, ci_seed: int
) -> EvaluationResults:
    """The results of ``plan`` before any episode: what runs, and how its intervals are
    computed (over evaluation seeds, and across training seeds when there are methods)."""
    results = EvaluationResults(
        plan.names,
        plan.scenarios,
        plan.seeds,
        plan.env_kwargs,
        methods=plan.methods,
        labels=plan.labels,
    )
    results.ci = {
        "method": CI_METHOD,
        "confidence": confidence,
        "n_resamples": n_resamples,
        "seed": ci_seed,
        "quantiles": "scipy.stats.bootstrap(method='percentile')",
    }
    if plan.methods:
        results.aggregate_ci = {
            "method": AGGREGATE_METHOD,
            "confidence": confidence,
            "n_resamples": n_resamples,
            "seed": ci_seed,
            "quantiles": "rliable.library.get_interval_estimates(method='percentile')",
        }
    return results


def evaluate_policies(
    policies: Mapping[str, PolicyFactory | str],
    scenarios: Iterable[str],
    seeds: Iterable[int] = DEFAULT_SEEDS,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    record_every: int = 1,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    ci_seed: int = 0,
    progress: bool = True,
    methods: Mapping[str, Sequence[str]] | None = None,
    labels: Mapping[str, str] | None = None,
    jobs: int = 1,
    ray_address: str | None = None,
) -> EvaluationResults:
    """Run every policy on every scenario and seed and summarise the metrics over seeds.

    Each episode makes a fresh env ``flocking_v0.parallel_env(**env_kwargs,
    scenario=scenario)``, builds its policy with ``factory(env)`` (seeded with the episode
    seed if it has ``seed``), resets with ``seed`` and steps until truncation, all through
    the PettingZoo API (``swarm_env.episode.run_episode``); metrics are recorded every
    ``record_every`` steps and at the end. Every argument is checked before the first
    episode (``plan_evaluation``), the policy specs included.

    Args:
        policies: display name -> policy factory (``factory(env) -> policy``) or policy
            spec (``"rules"``, ``"model:PATH"`` ...: ``training.evaluation.specs``; it becomes a
            ``SpecFactory``).
        scenarios: scenario names (``swarm_env.scenarios.SCENARIOS``).
        seeds: episode seeds, ints >= 0; every (policy, scenario) runs all of them.
        env_kwargs: ``FlockingParams`` keywords shared by all episodes (not ``scenario``).
        record_every: record the metrics every k steps (1: every step).
        confidence: CI coverage.
        n_resamples: the bootstrap's resamples (``bootstrap_ci``).
        ci_seed: the seed of the bootstrap's generator (``bootstrap_ci``).
        progress: show a tqdm bar over episodes (on stderr).
        methods: method name -> the names of two or more ``policies`` that are its
            training seeds; each method is also summarised as the IQM across them
            (``EvaluationResults.aggregate``; needs ``rliable``).
        labels: policy or method -> its plot label (default: the name).
        jobs: run the episodes in this many local processes (1: in this one); the
            factories must then pickle (a spec does; a closure over a model does not).
        ray_address: run the episodes as Ray tasks instead (``"auto"``, ``"local"``,
            ``"ray://HOST:PORT"``: ``baselines.fanout``); the model files must exist at
            the same paths on every node.

    Returns:
        ``EvaluationResults``.

    Raises:
        ValueError: bad arguments (no policy, unknown scenario, a negative seed, bad env
            keyword value, ...).
        TypeError: an unknown env keyword.
        PolicyError: a policy broke the API; the message names it and the episode.
        baselines.fanout.FanOutError: ``jobs`` > 1 with ``ray_address``, Ray not installed
            or not reachable, a factory that cannot be sent to the workers.
        baselines.fanout.TaskError: an episode failed otherwise (it names the episode).
    """
    as_int("jobs", jobs, ge=1)
    check_mode(jobs, ray_address)
    plan = plan_evaluation(
        policies,
        scenarios,
        seeds,
        env_kwargs,
        record_every=record_every,
        confidence=confidence,
        n_resamples=n_resamples,
        methods=methods,
        labels=labels,
    )
    results = _empty_results(plan, confidence, n_resamples, ci_seed)
    run_episodes(plan, as_factories(policies), results, record_every, progress, jobs, ray_address)
    summarise(results, confidence=confidence, n_resamples=n_resamples, ci_seed=ci_seed)
    summarise_methods(results, confidence=confidence, n_resamples=n_resamples, ci_seed=ci_seed)
    return results
