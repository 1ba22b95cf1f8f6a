"""``swarm-env leaderboard``: every controller on every scenario, and under noise and failures.

One committed command writes ``docs/leaderboard.md``. What it runs is a TOML plan
(``configs/leaderboard.toml``):

- ``[[controller]]``: a name and its policy specs (``training.policy_specs``: ``rules``,
  ``rules:READING``, ``olfati-saber``, ``model:PATH`` ...). One spec is one policy, scored by
  its mean over the evaluation seeds with a percentile-bootstrap interval; two or more specs
  are the training seeds of one method, scored by the IQM across them with rliable's
  stratified bootstrap interval (``training.harness``, as ``swarm-env evaluate`` does);
- ``scenarios``, ``seeds`` and ``[env]``: the main table, every controller on every scenario;
- ``[[robustness]]``: one env option (``obs_noise``, ``failure_rate`` ...) swept over
  ``levels`` on one scenario, with its own ``[robustness.env]``; each gives a plot of every
  curve metric against the level, one line per controller;
- ``[[claim]]``: a claim of the paper, judged from a robustness curve of one controller
  (``judge_claim`` says the rule).

Every episode is one ``EpisodeTask`` of the evaluation harness (a fresh env, the policy
acting through the PettingZoo API, ``episode_metrics`` of its record). Each finished
episode is appended to ``OUT/episodes.jsonl``, keyed by its spec, scenario, env keywords,
seed and recording interval, so a run stopped by the end of a session goes on where it
stopped when the same command runs again: the episodes on file are not run twice
(``--fresh`` ignores them). A learned model's row also records the SHA-256 of the file it
loaded (``spec_fingerprint``): a row whose model file has changed since is stale, is left
out of the page and runs again. The page is built from that file alone, so ``--page-only``
rebuilds it without running anything. The episodes run here, in ``--jobs`` local processes
or on Ray (``--ray-address``, ``baselines.fanout``); the seeds fix every episode, so the file
is the same whichever way they ran.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
import subprocess
import sys
import tomllib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.fanout import (
    RAY_ADDRESS_HELP,
    FanOutError,
    TaskError,
    check_mode,
    failure_text,
    fan_out,
)
from swarm_env.checks import did_you_mean
from swarm_env.clitools import CommandError, Parser, positive_int
from swarm_env.params import FlockingParams
from swarm_env.scenarios import SCENARIOS
from training.harness import (
    METRICS,
    EpisodeTask,
    MetricSpec,
    MetricSummary,
    SpecFactory,
    _finite_mean,
    bootstrap_ci,
    episode_metrics,
    iqm_ci,
    run_episode_task,
)
from training.policy_specs import (
    MODEL_PREFIX,
    RLLIB_PREFIX,
    PolicyError,
    policy_from_spec,
    resolve_model_path,
)

EPISODES_FILE = "episodes.jsonl"
_PLAN_KEYS = {
    "page",
    "out",
    "scenarios",
    "seeds",
    "record_every",
    "metrics",
    "curve_metrics",
    "env",
    "controller",
    "robustness",
    "claim",
}
_CONTROLLER_KEYS = {"name", "specs", "label"}
_AXIS_KEYS = {"option", "levels", "scenario", "seeds", "env", "label"}
_CLAIM_KEYS = {"text", "controller", "option", "max_dm_error", "max_one_swarm_drop"}
_METRIC_BY_KEY = {m.key: m for m in METRICS}


# ---- the plan ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Controller:
    """A row of the leaderboard: one policy, or the training seeds of one method."""

    name: str
    specs: tuple[str, ...]
    label: str

    @property
    def is_method(self) -> bool:
        return len(self.specs) > 1


@dataclass(frozen=True)
class Axis:
    """A robustness curve: env ``option`` at each of ``levels`` on ``scenario``."""

    option: str
    levels: tuple[Any, ...]
    scenario: str
    seeds: tuple[int, ...]
    env: dict[str, Any]
    label: str


@dataclass(frozen=True)
class Claim:
    """A claim of the paper, judged on the curve of ``option`` for ``controller``."""

    text: str
    controller: str
    option: str
    max_dm_error: float
    max_one_swarm_drop: float


@dataclass(frozen=True)
class Plan:
    """A validated leaderboard plan (``load_plan``)."""

    source: str
    page: Path
    out: Path
    controllers: tuple[Controller, ...]
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    env: dict[str, Any]
    record_every: int
    metrics: tuple[MetricSpec, ...]
    curve_metrics: tuple[MetricSpec, ...]
    axes: tuple[Axis, ...] = ()
    claims: tuple[Claim, ...] = ()

    def cells(self) -> list[tuple[str, dict[str, Any], tuple[int, ...]]]:
        """Every (scenario, env keywords, seeds) the plan runs each controller on."""
        out = [(s, canonical_env(s, self.env), self.seeds) for s in self.scenarios]
        for axis in self.axes:
            for level in axis.levels:
                env = canonical_env(axis.scenario, {**axis.env, axis.option: level})
                out.append((axis.scenario, env, axis.seeds))
        return out


def _unknown(where: str, got: Iterable[str], known: set[str]) -> None:
    for key in got:
        if key not in known:
            raise ValueError(f"{where}: unknown key {key!r}{did_you_mean(key, known)}")


def _entries(
    raw: Mapping[str, Any], key: str, source: str, known: set[str]
) -> Iterator[tuple[str, dict[str, Any]]]:
    """``(where, table)`` for each ``[[key]]`` entry of the plan: a table of known keys, or
    ``ValueError`` naming the entry."""
    for i, table in enumerate(raw.get(key, [])):
        where = f"{source}: {key} {i + 1}"
        if not isinstance(table, dict):
            raise ValueError(f"{where} must be a table")
        _unknown(where, table, known)
        yield where, table


def _seeds(value: object, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where}: seeds must be a non-empty list of ints >= 0, got {value!r}")
    for s in value:
        if not isinstance(s, int) or isinstance(s, bool) or s < 0:
            raise ValueError(f"{where}: a seed must be an int >= 0, got {s!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"{where}: a seed is given twice: {value}")
    return tuple(value)


def _metrics(value: object, where: str) -> tuple[MetricSpec, ...]:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where} must be a non-empty list of metric keys, got {value!r}")
    out = []
    for key in value:
        if key not in _METRIC_BY_KEY:
            raise ValueError(
                f"{where}: unknown metric {key!r}{did_you_mean(str(key), _METRIC_BY_KEY)}"
            )
        out.append(_METRIC_BY_KEY[key])
    return tuple(out)


def _scenario(value: object, where: str) -> str:
    if value not in SCENARIOS:
        raise ValueError(f"{where}: unknown scenario {value!r}; known: {sorted(SCENARIOS)}")
    return str(value)


def _env(value: object, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table of env keywords, got {value!r}")
    for bad in ("scenario", "render_mode"):
        if bad in value:
            raise ValueError(f"{where}: {bad!r} is set by the plan, not in the env keywords")
    return dict(value)


def plan_from_dict(raw: Mapping[str, Any], source: str = "<dict>") -> Plan:
    """A ``Plan`` from the TOML's tables, or ``ValueError`` (``TypeError`` for an unknown env
    keyword) naming the first bad entry. Every env of every cell is built as
    ``FlockingParams`` and every spec resolved here, before any episode runs."""
    _unknown(source, raw, _PLAN_KEYS)
    scenarios = raw.get("scenarios", ["open", "fig7", "fig9", "corridor"])
    if not isinstance(scenarios, list) or not scenarios:
        raise ValueError(f"{source}: scenarios must be a non-empty list")
    scenario_t = tuple(_scenario(s, f"{source}: scenarios") for s in scenarios)
    if len(set(scenario_t)) != len(scenario_t):
        raise ValueError(f"{source}: a scenario is given twice: {list(scenario_t)}")
    record_every = raw.get("record_every", 10)
    if not isinstance(record_every, int) or isinstance(record_every, bool) or record_every < 1:
        raise ValueError(f"{source}: record_every must be an int >= 1, got {record_every!r}")
    controllers: list[Controller] = []
    for where, c in _entries(raw, "controller", source, _CONTROLLER_KEYS):
        name, specs = c.get("name"), c.get("specs")
        if not isinstance(name, str) or not name:
            raise ValueError(f"{where}: name must be a non-empty string")
        if (
            not isinstance(specs, list)
            or not specs
            or not all(isinstance(s, str) and s for s in specs)
        ):
            raise ValueError(f"{where} ({name}): specs must be a non-empty list of policy specs")
        if len(set(specs)) != len(specs):
            raise ValueError(f"{where} ({name}): a spec is given twice")
        controllers.append(Controller(name, tuple(specs), str(c.get("label", name))))
    if not controllers:
        raise ValueError(f"{source}: no [[controller]] to run")
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise ValueError(f"{source}: a controller name is given twice: {names}")
    axes: list[Axis] = []
    for where, a in _entries(raw, "robustness", source, _AXIS_KEYS):
        option, levels = a.get("option"), a.get("levels")
        if not isinstance(option, str):
            raise ValueError(f"{where}: option must be the name of an env keyword")
        if not isinstance(levels, list) or len(levels) < 2:
            raise ValueError(f"{where} ({option}): levels must be a list of two or more values")
        for v in levels:  # a curve has a number on its x axis
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{where} ({option}): a level must be a number, got {v!r}")
        if len(set(levels)) != len(levels):
            raise ValueError(f"{where} ({option}): a level is given twice: {levels}")
        env = _env(a.get("env", {}), f"{where} ({option}) env")
        if option in env:
            raise ValueError(f"{where}: {option!r} is the swept option; leave it out of env")
        axes.append(
            Axis(
                option,
                tuple(levels),
                _scenario(a.get("scenario", "fig7"), where),
                _seeds(a.get("seeds", raw.get("seeds", [101, 202, 303])), where),
                env,
                str(a.get("label", option)),
            )
        )
    options = [a.option for a in axes]
    if len(set(options)) != len(options):
        raise ValueError(f"{source}: a robustness option is swept twice: {options}")
    claims: list[Claim] = []
    for where, c in _entries(raw, "claim", source, _CLAIM_KEYS):
        if c.get("controller") not in names:
            raise ValueError(f"{where}: controller must be one of {names}")
        if c.get("option") not in options:
            raise ValueError(f"{where}: option must be one of the robustness options {options}")
        claims.append(
            Claim(
                str(c.get("text", "")),
                str(c["controller"]),
                str(c["option"]),
                float(c.get("max_dm_error", 0.05)),
                float(c.get("max_one_swarm_drop", 1 / 3)),
            )
        )
    plan = Plan(
        source=source,
        page=Path(raw.get("page", "docs/leaderboard.md")),
        out=Path(raw.get("out", "docs/leaderboard")),
        controllers=tuple(controllers),
        scenarios=scenario_t,
        seeds=_seeds(raw.get("seeds", [101, 202, 303]), source),
        env=_env(raw.get("env", {}), f"{source}: env"),
        record_every=record_every,
        metrics=_metrics(raw.get("metrics", [m.key for m in METRICS]), f"{source}: metrics"),
        curve_metrics=_metrics(
            raw.get(
                "curve_metrics",
                ["final_distance_matrix_error", "final_one_swarm", "final_goal_progress"],
            ),
            f"{source}: curve_metrics",
        ),
        axes=tuple(axes),
        claims=tuple(claims),
    )
    for scenario, env, _ in plan.cells():
        FlockingParams.from_kwargs(**env, scenario=scenario)
    return plan


def load_plan(path: Path) -> Plan:
    """``plan_from_dict`` of the TOML file at ``path`` (``ValueError`` if it does not parse)."""
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"{path}: {e}") from None
    return plan_from_dict(raw, str(path))


# ---- the episodes --------------------------------------------------------------------------
def canonical_env(scenario: str, env: Mapping[str, Any]) -> dict[str, Any]:
    """``env`` sorted by name, without the keywords that change nothing (set to what the
    env would take without them: ``obs_noise = 0.0``, ``n_robots = 100`` ...): the level 0 of
    every robustness option is then one cell, run once, and the same as the main table's
    cell when the env keywords agree."""
    return json.loads(_canonical(scenario, json.dumps(dict(sorted(env.items())))))


@functools.lru_cache(maxsize=4096)
def _canonical(scenario: str, env_json: str) -> str:
    env = json.loads(env_json)
    full = FlockingParams.from_kwargs(**env, scenario=scenario)
    out = {}
    for k, v in env.items():
        rest = {key: val for key, val in env.items() if key != k}
        if FlockingParams.from_kwargs(**rest, scenario=scenario) != full:
            out[k] = v
    return json.dumps(out)


def episode_key(spec: str, scenario: str, env: Mapping[str, Any], seed: int, every: int) -> str:
    """The key of one episode in ``episodes.jsonl``: what fixes its result (the env as
    ``canonical_env``)."""
    return json.dumps([spec, scenario, canonical_env(scenario, env), seed, every])


def read_episodes(path: Path) -> dict[str, dict[str, Any]]:
    """The episodes on file, by key (a later line replaces an earlier one); ``ValueError``
    naming the line if one does not parse."""
    out: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return out
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            out[row["key"]] = row
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ValueError(f"{path}:{n}: not an episode row ({e})") from None
    return out


class ModelChanged(RuntimeError):
    """A model file changed while the leaderboard ran episodes of it."""


def _digest_files(digest: Any, files: Iterable[tuple[str, Path]]) -> None:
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
        _digest_files(digest, ((f.relative_to(root).as_posix(), f) for f in files))
    elif spec.startswith(MODEL_PREFIX) or spec.endswith(".zip"):
        model = resolve_model_path(spec)
        configs = [model.parent / n for n in ("config.toml", "config.json")]
        _digest_files(digest, [("model", model)])
        _digest_files(digest, [(c.name, c) for c in configs if c.is_file()])
    else:
        return None
    return "sha256:" + digest.hexdigest()


def stale_episodes(episodes: Mapping[str, Any], fingerprints: Mapping[str, str | None]) -> set[str]:
    """The keys of the rows on file whose spec now loads another file than the row records
    (``fingerprint``; a row that records none, for a spec that has one, is stale too)."""
    return {
        key
        for key, row in episodes.items()
        if fingerprints.get(row.get("spec", "")) is not None
        and row.get("fingerprint") != fingerprints[row["spec"]]
    }


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _nan_to_none(row: dict[str, Any]) -> dict[str, Any]:
    """The row with each NaN metric as None: the file stays strict JSON (null)."""
    metrics = {
        k: (None if isinstance(v, float) and math.isnan(v) else v)
        for k, v in row["metrics"].items()
    }
    return {**row, "metrics": metrics}


def leaderboard_episode(task: EpisodeTask) -> dict[str, float]:
    """One episode's metrics (``episode_metrics``): what a worker runs and sends back."""
    return episode_metrics(run_episode_task(task))


@dataclass
class Pending:
    """The episodes a plan still needs, in plan order."""

    tasks: list[EpisodeTask] = field(default_factory=list)
    keys: list[str] = field(default_factory=list)
    total: int = 0


def pending_episodes(
    plan: Plan, done: Mapping[str, Any], factories: Mapping[str, SpecFactory]
) -> Pending:
    """The plan's episodes not in ``done``, cell by cell (the main table's scenarios
    first, then each robustness level), every controller's in each: a run stopped midway
    leaves whole cells for the page."""
    out = Pending()
    seen: set[str] = set()
    for scenario, env, seeds in plan.cells():
        for c in plan.controllers:
            for spec in c.specs:
                for seed in seeds:
                    key = episode_key(spec, scenario, env, seed, plan.record_every)
                    if key in seen:
                        continue
                    seen.add(key)
                    out.total += 1
                    if key not in done:
                        task = EpisodeTask(
                            spec, factories[spec], scenario, seed, env, plan.record_every
                        )
                        out.tasks.append(task)
                        out.keys.append(key)
    return out


def run_pending(
    pending: Pending,
    path: Path,
    *,
    jobs: int,
    ray_address: str | None,
    progress: bool,
    fingerprints: Mapping[str, str | None] | None = None,
) -> None:
    """Run the pending episodes in chunks, appending each chunk's rows to ``path`` as it
    finishes (so a stop loses one chunk at most: 12 episodes per job). A spec with a
    fingerprint in ``fingerprints`` has it recorded in its rows."""
    fingerprints = fingerprints or {}
    from tqdm.auto import tqdm

    chunk = 12 * jobs  # a new pool per chunk: big enough that its start-up does not count
    commit = _commit()
    path.parent.mkdir(parents=True, exist_ok=True)
    with tqdm(
        total=len(pending.tasks), desc="leaderboard", unit="episode", disable=not progress
    ) as bar:
        for start in range(0, len(pending.tasks), chunk):
            tasks = pending.tasks[start : start + chunk]
            rows = fan_out(
                leaderboard_episode,
                tasks,
                jobs=jobs,
                ray_address=ray_address,
                progress=False,
                desc="leaderboard",
                unit="episode",
                label=EpisodeTask.label,
            )
            # The workers loaded each model from its path: a file changed during the run
            # would be scored under the digest taken before it, so stop instead.
            for spec in sorted({t.name for t in tasks}):
                before = fingerprints.get(spec)
                if before is None:
                    continue
                try:
                    now = spec_fingerprint(spec)
                except (FileNotFoundError, ValueError):  # the file is gone
                    now = None
                if now != before:
                    raise ModelChanged(
                        f"the file of {spec} changed during the run; the {len(tasks)} "
                        "episodes of the last chunk are not written: run the command again"
                    )
            with path.open("a") as f:
                for task, key, metrics in zip(tasks, pending.keys[start:], rows, strict=False):
                    row = {
                        "key": key,
                        "spec": task.name,
                        "scenario": task.scenario,
                        "env": task.env_kwargs,
                        "seed": task.seed,
                        "record_every": task.record_every,
                        "commit": commit,
                        "metrics": metrics,
                    }
                    if fingerprints.get(task.name) is not None:
                        row["fingerprint"] = fingerprints[task.name]
                    f.write(json.dumps(_nan_to_none(row), allow_nan=False) + "\n")
            bar.update(len(tasks))


# ---- the scores ----------------------------------------------------------------------------
def score(
    plan: Plan,
    controller: Controller,
    scenario: str,
    env: Mapping[str, Any],
    seeds: Sequence[int],
    episodes: Mapping[str, Mapping[str, Any]],
    metrics: Sequence[MetricSpec],
) -> dict[str, MetricSummary] | None:
    """The controller's score on one cell, per metric: mean [bootstrap CI] over the seeds of
    one policy, or the IQM [stratified bootstrap CI] across a method's training seeds of each
    seed's mean; ``None`` until every episode of the cell is on file."""
    rows: dict[str, list[Mapping[str, Any]]] = {}
    for spec in controller.specs:
        keys = [episode_key(spec, scenario, env, s, plan.record_every) for s in seeds]
        if any(k not in episodes for k in keys):
            return None
        rows[spec] = [episodes[k] for k in keys]

    def values(spec: str, key: str) -> list[float]:
        return [
            math.nan if r["metrics"][key] is None else float(r["metrics"][key]) for r in rows[spec]
        ]

    if not controller.is_method:
        return {m.key: bootstrap_ci(values(controller.specs[0], m.key), seed=0) for m in metrics}
    scores = [[_finite_mean(values(spec, m.key)) for m in metrics] for spec in controller.specs]
    return dict(zip((m.key for m in metrics), iqm_ci(scores, seed=0), strict=True))


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "—" if math.isnan(x) else ("∞" if x > 0 else "−∞")
    if x == 0:
        return "0"
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 1:
        return f"{x:.2f}"
    if abs(x) >= 0.01:
        return f"{x:.3f}"
    return f"{x:.1e}"


def cell_text(v: MetricSummary) -> str:
    """``mean [low, high]``, or the mean alone when the interval has no width."""
    if v.n == 0:
        return "—"
    if v.low == v.high:
        return _fmt(v.mean)
    return f"{_fmt(v.mean)} [{_fmt(v.low)}, {_fmt(v.high)}]"


def _arrow(m: MetricSpec) -> str:
    return {"higher": " ↑", "lower": " ↓"}.get(m.better, "")


def best_rows(values: Sequence[MetricSummary], m: MetricSpec) -> set[int]:
    """The rows holding the best mean of a column (all ties), none if neither is better."""
    finite = [(i, v.mean) for i, v in enumerate(values) if math.isfinite(v.mean)]
    if not m.better or not finite:
        return set()
    pick = max if m.better == "higher" else min
    best = pick(x for _, x in finite)
    return {i for i, x in finite if x == best}


def scenario_table(plan: Plan, scenario: str, episodes: Mapping[str, Any]) -> str:
    """The markdown table of every controller on one scenario; the best mean of each
    column in bold."""
    scores = [
        score(plan, c, scenario, plan.env, plan.seeds, episodes, plan.metrics)
        for c in plan.controllers
    ]
    header = ["controller", *(m.label + _arrow(m) for m in plan.metrics)]
    lines = ["| " + " | ".join(header) + " |", "|---" + "|---:" * len(plan.metrics) + "|"]
    missing = MetricSummary(math.nan, math.nan, math.nan, 0)
    best = {
        m.key: best_rows([missing if s is None else s[m.key] for s in scores], m)
        for m in plan.metrics
    }
    for i, (c, s) in enumerate(zip(plan.controllers, scores, strict=True)):
        cells = []
        expected = len(c.specs) if c.is_method else len(plan.seeds)
        for m in plan.metrics:
            text = "not run yet" if s is None else cell_text(s[m.key])
            if s is not None and 0 < s[m.key].n < expected:
                text += f" ({s[m.key].n} of {expected})"  # the others have no value
            cells.append(f"**{text}**" if i in best[m.key] else text)
        name = c.label + (f" ({len(c.specs)} training seeds, IQM)" if c.is_method else "")
        lines.append("| " + " | ".join([name, *cells]) + " |")
    return "\n".join(lines)


def curve(
    plan: Plan,
    axis: Axis,
    controller: Controller,
    episodes: Mapping[str, Any],
    metrics: Sequence[MetricSpec] | None = None,
) -> list[dict[str, MetricSummary] | None]:
    """The controller's ``metrics`` (default: the plan's curve metrics) at each level of
    ``axis`` (``None``: not run yet)."""
    return [
        score(
            plan,
            controller,
            axis.scenario,
            {**axis.env, axis.option: level},
            axis.seeds,
            episodes,
            plan.curve_metrics if metrics is None else metrics,
        )
        for level in axis.levels
    ]


def plot_axis(plan: Plan, axis: Axis, episodes: Mapping[str, Any], path: Path) -> Path:
    """One figure per robustness axis: a panel per curve metric, a line per controller,
    its interval as a band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = [float(v) for v in axis.levels]
    n = len(plan.curve_metrics)
    cols = min(n, 4)
    grid_rows = math.ceil(n / cols)
    fig, grid = plt.subplots(grid_rows, cols, figsize=(4.2 * cols, 3.3 * grid_rows + 1.0))
    panels = np.atleast_1d(grid).ravel()
    for extra in panels[n:]:
        extra.set_visible(False)
    cmap = plt.get_cmap("tab10")
    for k, c in enumerate(plan.controllers):
        pairs = sorted(zip(levels, curve(plan, axis, c, episodes)), key=lambda xp: xp[0])
        found = [(x, p) for x, p in pairs if p is not None]
        if not found:
            continue
        xs, points = [x for x, _ in found], [p for _, p in found]
        style = "-" if k < 10 else "--"
        for j, m in enumerate(plan.curve_metrics):
            ax = panels[j]
            mean = [p[m.key].mean for p in points]
            ax.plot(xs, mean, style, marker="o", ms=3, color=cmap(k % 10), label=c.label)
            ax.fill_between(
                xs,
                [p[m.key].low for p in points],
                [p[m.key].high for p in points],
                color=cmap(k % 10),
                alpha=0.12,
                linewidth=0,
            )
    for j, m in enumerate(plan.curve_metrics):
        ax = panels[j]
        ax.set_xlabel(axis.label)
        ax.set_title(m.label + _arrow(m), fontsize=9)
        ax.grid(alpha=0.3)
    handles, labels = panels[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8)
    n_rows = math.ceil(len(labels) / 6)
    env = ", ".join(f"{k}={v}" for k, v in axis.env.items())
    fig.suptitle(
        f"{axis.option} on {axis.scenario} ({env}; {len(axis.seeds)} seeds per point)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, (0.25 * n_rows + 0.2) / fig.get_figheight(), 1, 0.96))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def judge_claim(
    plan: Plan, claim: Claim, episodes: Mapping[str, Any]
) -> tuple[bool | None, list[str]]:
    """Whether the claim holds on its curve (``None`` until the curve is complete), and the
    evidence per level.

    It holds when, at every level, the controller keeps the lattice (final Distance-Matrix
    error at most ``max_dm_error``), ends as one swarm in a fraction of the episodes at
    most ``max_one_swarm_drop`` below its fraction at the first level (the unperturbed
    one), and never enters an obstacle.
    """
    axis = _axis(plan, claim.option)
    controller = next(c for c in plan.controllers if c.name == claim.controller)
    keys = [
        _METRIC_BY_KEY[k]
        for k in ("final_distance_matrix_error", "final_one_swarm", "robot_steps_inside_obstacle")
    ]
    points = curve(plan, axis, controller, episodes, keys)
    if any(p is None for p in points):
        return None, [f"{sum(p is None for p in points)} of {len(points)} levels not run yet"]
    done = [p for p in points if p is not None]
    base = done[0]["final_one_swarm"].mean
    holds, evidence = True, []
    for level, p in zip(axis.levels, done, strict=True):
        dm = p["final_distance_matrix_error"].mean
        one = p["final_one_swarm"].mean
        inside = p["robot_steps_inside_obstacle"].mean
        # 1e-9: a drop of exactly max_one_swarm_drop (1 − 1/3 in floats) is allowed.
        ok = (
            dm <= claim.max_dm_error
            and one >= base - claim.max_one_swarm_drop - 1e-9
            and inside == 0
        )
        holds &= ok
        evidence.append(
            f"{axis.option} = {level}: DM error {_fmt(dm)}, one swarm {_fmt(one)}, "
            f"inside an obstacle {_fmt(inside)}: {'ok' if ok else 'fails'}"
        )
    return holds, evidence


def _verdict(holds: bool | None) -> str:
    return "Not judged yet" if holds is None else ("Holds" if holds else "Fails")


def _axis(plan: Plan, option: str) -> Axis:
    return next(a for a in plan.axes if a.option == option)


def _env_text(env: Mapping[str, Any]) -> str:
    return ", ".join(f"`{k}={v}`" for k, v in env.items()) or "the defaults"


def format_page(
    plan: Plan, episodes: Mapping[str, Any], command: str, plots: Sequence[Path]
) -> str:
    """The markdown page (``docs/leaderboard.md``)."""
    commits = sorted({str(r.get("commit", "unknown")) for r in episodes.values()})
    lines = [
        "# Leaderboard",
        "",
        f"Written by `{command}` from the plan `{plan.source}`; the episodes are in "
        f"[`{plan.out / EPISODES_FILE}`]({_rel(plan.page, plan.out / EPISODES_FILE)}) "
        f"(run at commit {', '.join(commits)}). Do not edit by hand: change the plan and rerun.",
        "",
        "Each cell: one policy, mean [95 % percentile-bootstrap CI] over the evaluation seeds; "
        "a method of several training seeds, the IQM across them of each seed's mean, "
        "[95 % stratified bootstrap CI] (rliable). The best mean of each column is in bold. "
        "Every episode runs the policy through the PettingZoo API, from the same observations "
        "(no IDs, no shared frame but the goal direction). Metric definitions: "
        f"[evaluation.md]({_rel(plan.page, Path('docs/evaluation.md'))}#metrics).",
        "",
        *_completeness(plan, episodes),
        "Controllers:",
        "",
    ]
    loaded: dict[str, set[str]] = {}  # spec -> the fingerprints of the files its rows loaded
    for row in episodes.values():
        if row.get("fingerprint"):
            loaded.setdefault(row["spec"], set()).add(str(row["fingerprint"]))

    def spec_text(spec: str) -> str:
        files = sorted(f.removeprefix("sha256:")[:12] for f in loaded.get(spec, ()))
        return f"`{spec}`" + (f" (sha256 {', '.join(files)}…)" if files else "")

    for c in plan.controllers:
        lines.append(f"- **{c.label}**: " + ", ".join(spec_text(s) for s in c.specs))
    for scenario in plan.scenarios:
        lines += [
            "",
            f"## {scenario}",
            "",
            f"{_env_text(plan.env)}; evaluation seeds {', '.join(map(str, plan.seeds))}.",
            "",
            scenario_table(plan, scenario, episodes),
        ]
    if plan.axes:
        lines += ["", "## Robustness", ""]
        for axis, plot in zip(plan.axes, plots, strict=True):
            lines += [
                f"### {axis.label}",
                "",
                f"`{axis.option}` at {', '.join(map(str, axis.levels))} on `{axis.scenario}`, "
                f"{_env_text(axis.env)}, seeds {', '.join(map(str, axis.seeds))}.",
                "",
                f"![{axis.option}]({_rel(plan.page, plot)})",
                "",
            ]
    for claim in plan.claims:
        holds, evidence = judge_claim(plan, claim, episodes)
        lines += [
            f"### The claim: {claim.text}" if claim.text else "### A claim",
            "",
            f"**{_verdict(holds)}** for `{claim.controller}` over `{claim.option}`. "
            f"Rule (`training.leaderboard.judge_claim`): at every level, final Distance-Matrix "
            f"error ≤ {claim.max_dm_error}, a fraction of episodes ending as one swarm at most "
            f"{_fmt(claim.max_one_swarm_drop)} below its value at `{claim.option}` = "
            f"{_axis(plan, claim.option).levels[0]}, and no robot-step inside an obstacle.",
            "",
            *(f"- {e}" for e in evidence),
            "",
        ]
    return "\n".join(lines).rstrip() + "\n"


def _completeness(plan: Plan, episodes: Mapping[str, Any]) -> list[str]:
    keys = {
        episode_key(spec, sc, env, seed, plan.record_every)
        for sc, env, seeds in plan.cells()
        for c in plan.controllers
        for spec in c.specs
        for seed in seeds
    }
    missing = len(keys - set(episodes))
    if not missing:
        return []
    return [
        f"**Incomplete: {missing} of the plan's {len(keys)} episodes are not run yet** (the "
        "command goes on where it stopped when run again); their cells say so.",
        "",
    ]


def _rel(page: Path, target: Path) -> str:
    try:
        return str(target.resolve().relative_to(page.resolve().parent))
    except ValueError:
        return str(target)


# ---- the command ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="swarm-env leaderboard",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument(
        "--config",
        type=Path,
        default=Path("configs/leaderboard.toml"),
        help="the plan (default configs/leaderboard.toml)",
    )
    p.add_argument("--jobs", type=positive_int, default=1, help="local processes (default 1)")
    p.add_argument("--ray-address", default=None, help=RAY_ADDRESS_HELP)
    p.add_argument(
        "--fresh",
        action="store_true",
        help="run every episode again, ignoring those on file (the file is rewritten)",
    )
    p.add_argument(
        "--page-only",
        action="store_true",
        help="write the page from the episodes on file, run nothing (a cell not on file says so)",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print how many episodes the plan has and how many are on file; run nothing",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env leaderboard``: 0 on success, 1 if an episode failed (one line for a
    policy that broke the API, else the traceback and one line; the episodes finished
    before it stay on file); ``CommandError`` for a bad input."""
    args = build_parser().parse_args(argv)
    try:
        check_mode(args.jobs, args.ray_address)
        plan = load_plan(args.config)
    except (FanOutError, TypeError, ValueError) as e:
        raise CommandError(str(e)) from None
    if args.fresh and args.page_only:
        raise CommandError("--fresh and --page-only contradict each other")
    path = plan.out / EPISODES_FILE
    try:
        done = {} if args.fresh else read_episodes(path)
    except ValueError as e:
        raise CommandError(str(e)) from None
    specs = sorted({s for c in plan.controllers for s in c.specs})
    try:
        factories = {s: SpecFactory(s, policy_from_spec(s)) for s in specs}
        fingerprints = {s: spec_fingerprint(s) for s in specs}
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None
    stale = stale_episodes(done, fingerprints)
    if stale:
        names = sorted({done[k]["spec"] for k in stale})
        then = "left out of the page" if args.page_only else "left out and run again"
        print(
            f"swarm-env leaderboard: {len(stale)} episodes on file ran another file than "
            f"{', '.join(names)} holds now: they are {then}"
        )
        done = {k: v for k, v in done.items() if k not in stale}
    pending = pending_episodes(plan, done, factories)
    print(
        f"swarm-env leaderboard: {pending.total} episodes in the plan, "
        f"{pending.total - len(pending.tasks)} on file, {len(pending.tasks)} to run"
    )
    if args.dry_run:
        return 0
    if args.fresh and path.exists():
        path.unlink()
    if pending.tasks and not args.page_only:
        try:
            run_pending(
                pending,
                path,
                jobs=args.jobs,
                ray_address=args.ray_address,
                progress=not args.no_progress,
                fingerprints=fingerprints,
            )
        except TaskError as e:  # the episodes finished before it are on file
            print(failure_text("swarm-env leaderboard", e, (PolicyError,)), file=sys.stderr)
            return 1
        except (FanOutError, ModelChanged) as e:
            raise CommandError(str(e)) from None
    episodes = read_episodes(path)
    stale = stale_episodes(episodes, fingerprints)  # left so by a --page-only run
    episodes = {k: v for k, v in episodes.items() if k not in stale}
    plots = [
        plot_axis(plan, a, episodes, plan.out / f"robustness_{a.option}.png") for a in plan.axes
    ]
    command = "swarm-env leaderboard " + " ".join(
        ["--config", str(args.config)] + (["--jobs", str(args.jobs)] if args.jobs > 1 else [])
    )
    plan.page.parent.mkdir(parents=True, exist_ok=True)
    plan.page.write_text(format_page(plan, episodes, command, plots))
    print(f"wrote {plan.page} and {plan.out}/ ({len(plots)} robustness plots)")
    return 0


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    sys.exit(cli_main(["leaderboard", *sys.argv[1:]]))
