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

What it checks, before any episode runs or any file is written (a mistake is one line
naming the plan file, the entry and the key, or the episodes file and its line; exit 2):

- the plan's values (``plan_from_dict``: a table of keys per section, each read with
  ``swarm_env.checks``): types, NaN, a bool for a number, thresholds out of range;
- its outputs (``check_outputs``): ``out`` a folder that can be written, the episodes
  file and the plots no folders, the page a file of its own in a folder that can be made;
- every row on file (``read_episodes``): UTF-8, a JSON object with a string key, each
  metric the page reads present, every metric a finite number or null. It checks them
  again after the episodes run, before the first plot is written.

Each row is appended by one ``os.write`` of its whole line. A process killed inside that
write leaves a partial last line: it is left out and said; the next command that runs
episodes removes it (``mend_tail``) and runs that episode again.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import math
import os
import sys
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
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
from swarm_env.checks import (
    as_choice,
    as_float,
    as_int,
    as_known,
    as_list,
    as_str,
    check_known,
    fail,
    is_int,
    is_real,
)
from swarm_env.clitools import CommandError, Parser, check_writable, positive_int
from swarm_env.params import FlockingParams
from swarm_env.scenarios import SCENARIOS
from swarm_env.tables import format_interval, format_number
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
    run_config_files,
)
from training.report import source_commit

EPISODES_FILE = "episodes.jsonl"
NEWLINE = b"\n"
_METRIC_BY_KEY = {m.key: m for m in METRICS}
# What judge_claim reads from the rows, with or without these in the plan's metrics.
_CLAIM_METRICS = ("final_distance_matrix_error", "final_one_swarm", "robot_steps_inside_obstacle")
# Env keywords a robustness curve may sweep: those of FlockingParams that are numbers or
# choices of the env (the scenario and render mode are the plan's to set).
_SET_BY_PLAN = ("scenario", "render_mode")
_OPTIONS = tuple(f.name for f in dataclasses.fields(FlockingParams) if f.name not in _SET_BY_PLAN)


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


# The plan's keys, each with its check (``swarm_env.checks``: called as ``check(name,
# value)``, it returns the value kept or raises ValueError naming ``name``) and its default
# (_REQUIRED: the key must be given; None: derived from other keys). Each message names the
# plan file, the entry (``claim 2``) and the key.
Check = Callable[[str, Any], Any]
_REQUIRED = object()
_TABLES = ("controller", "robustness", "claim")
_line = functools.partial(as_str, one_line=True)


def _path(name: str, value: object) -> Path:
    return Path(as_str(name, value, one_line=True))


def _scenario(name: str, value: object) -> str:
    return as_known(name, value, SCENARIOS, noun="scenario")


def _scenarios(name: str, value: object) -> tuple[str, ...]:
    return tuple(as_list(name, value, _scenario, unique=True))


def _seeds(name: str, value: object) -> tuple[int, ...]:
    seed = functools.partial(as_int, ge=0)
    return tuple(as_list(name, value, seed, unique=True, allowed="a non-empty list of ints >= 0"))


def _metrics(name: str, value: object) -> tuple[MetricSpec, ...]:
    def metric(name: str, value: object) -> str:
        return as_known(name, value, _METRIC_BY_KEY, noun="metric")

    keys = as_list(name, value, metric, unique=True, allowed="a non-empty list of metric keys")
    return tuple(_METRIC_BY_KEY[k] for k in keys)


def _env(name: str, value: object) -> dict[str, Any]:
    """A table of env keywords, kept as written (``FlockingParams`` checks them)."""
    if not isinstance(value, dict):
        fail(name, "a table of env keywords", value)
    for bad in _SET_BY_PLAN:
        if bad in value:
            raise ValueError(f"{name}: {bad!r} is set by the plan, not in the env keywords")
    return dict(value)


def _specs(name: str, value: object) -> tuple[str, ...]:
    allowed = "a non-empty list of policy specs"
    return tuple(as_list(name, value, _line, unique=True, allowed=allowed))


def _level(name: str, value: object) -> object:
    """A level as written (an int stays an int: it is part of the episode key)."""
    if not is_real(value) or not math.isfinite(value):  # type: ignore[arg-type]
        fail(f"{name}: a level", "a number (finite, not a bool)", value)
    return value


def _levels(name: str, value: object) -> tuple[object, ...]:
    allowed = "a list of two or more numbers"
    return tuple(as_list(name, value, _level, min_len=2, unique=True, allowed=allowed))


def _option(name: str, value: object) -> str:
    if value in _SET_BY_PLAN:
        raise ValueError(f"{name}: {value!r} is set by the plan; a curve sweeps an env keyword")
    return as_known(name, value, _OPTIONS, noun="env keyword")


_PLAN_KEYS: dict[str, tuple[Check, Any]] = {
    "page": (_path, "docs/leaderboard.md"),
    "out": (_path, "docs/leaderboard"),
    "scenarios": (_scenarios, ["open", "fig7", "fig9", "corridor"]),
    "seeds": (_seeds, [101, 202, 303]),
    "record_every": (functools.partial(as_int, ge=1), 10),
    "metrics": (_metrics, [m.key for m in METRICS]),
    "curve_metrics": (
        _metrics,
        ["final_distance_matrix_error", "final_one_swarm", "final_goal_progress"],
    ),
    "env": (_env, {}),
}
_CONTROLLER_KEYS: dict[str, tuple[Check, Any]] = {
    "name": (_line, _REQUIRED),
    "specs": (_specs, _REQUIRED),
    "label": (functools.partial(as_str, one_line=True, forbid="|"), None),  # a table's cell
}
_AXIS_KEYS: dict[str, tuple[Check, Any]] = {
    "option": (_option, _REQUIRED),
    "levels": (_levels, _REQUIRED),
    "scenario": (_scenario, "fig7"),
    "seeds": (_seeds, None),  # the plan's
    "env": (_env, {}),
    "label": (_line, None),  # the option
}


def _claim_keys(names: Sequence[str], options: Sequence[str]) -> dict[str, tuple[Check, Any]]:
    return {
        "text": (functools.partial(as_str, empty=True, one_line=True), ""),
        "controller": (functools.partial(as_choice, choices=names), _REQUIRED),
        "option": (functools.partial(as_choice, choices=options), _REQUIRED),
        "max_dm_error": (functools.partial(as_float, ge=0), 0.05),
        "max_one_swarm_drop": (functools.partial(as_float, ge=0, le=1), 1 / 3),
    }


def _read(
    where: str, table: object, keys: Mapping[str, tuple[Check, Any]], tables: Sequence[str] = ()
) -> dict[str, Any]:
    """Every key of ``keys`` from ``table``, checked (a default is checked too, None stays
    None), or ValueError naming ``where`` and the key; ``tables`` are read elsewhere."""
    if not isinstance(table, dict):
        fail(where, "a table", table)
    check_known(where, table, [*keys, *tables])
    out = {}
    for key, (check, default) in keys.items():
        if key not in table and default is _REQUIRED:
            raise ValueError(f"{where}: {key} is missing")
        value = table.get(key, default)
        out[key] = None if value is None else check(f"{where}: {key}", value)
    return out


def _entries(
    raw: Mapping[str, Any], key: str, source: str, keys: Mapping[str, tuple[Check, Any]]
) -> list[dict[str, Any]]:
    """Each ``[[key]]`` entry of the plan, read by ``_read`` as ``"<source>: <key> <i>"``."""
    tables = raw.get(key, [])
    if not isinstance(tables, list):
        fail(f"{source}: {key}", f"an array of tables ([[{key}]])", tables)
    return [_read(f"{source}: {key} {i + 1}", t, keys) for i, t in enumerate(tables)]


def _unique(source: str, what: str, values: Sequence[str]) -> None:
    if len(set(values)) != len(values):
        raise ValueError(f"{source}: a {what} is given twice: {list(values)}")


def _controllers(raw: Mapping[str, Any], source: str) -> tuple[Controller, ...]:
    entries = _entries(raw, "controller", source, _CONTROLLER_KEYS)
    if not entries:
        raise ValueError(f"{source}: no [[controller]] to run")
    _unique(source, "controller name", [c["name"] for c in entries])
    return tuple(Controller(c["name"], c["specs"], c["label"] or c["name"]) for c in entries)


def _axes(raw: Mapping[str, Any], source: str, seeds: tuple[int, ...]) -> tuple[Axis, ...]:
    axes = []
    for i, a in enumerate(_entries(raw, "robustness", source, _AXIS_KEYS)):
        if a["option"] in a["env"]:
            raise ValueError(
                f"{source}: robustness {i + 1}: {a['option']!r} is the swept option; "
                "leave it out of env"
            )
        axes.append(
            Axis(
                a["option"],
                a["levels"],
                a["scenario"],
                a["seeds"] or seeds,
                a["env"],
                a["label"] or a["option"],
            )
        )
    _unique(source, "robustness option", [a.option for a in axes])
    return tuple(axes)


def _check_envs(plan: Plan) -> None:
    """Every env of every cell built as ``FlockingParams``; its error (``ValueError``, or
    ``TypeError`` for an unknown keyword) names the plan's entry."""
    cells = [(f"env ({s})", s, plan.env) for s in plan.scenarios]
    for i, a in enumerate(plan.axes):
        where = f"robustness {i + 1} ({a.option} = {{}})"
        cells += [(where.format(v), a.scenario, {**a.env, a.option: v}) for v in a.levels]
    for where, scenario, env in cells:
        try:
            FlockingParams.from_kwargs(**env, scenario=scenario)
        except (TypeError, ValueError) as e:
            raise type(e)(f"{plan.source}: {where}: {e}") from None


def plan_from_dict(raw: Mapping[str, Any], source: str = "<dict>") -> Plan:
    """A ``Plan`` from the TOML's tables, or ``ValueError`` (``TypeError`` for an unknown env
    keyword) naming the plan, the entry and the key of the first bad value. Every env of
    every cell is built as ``FlockingParams`` here, before any episode runs."""
    top = _read(source, raw, _PLAN_KEYS, _TABLES)
    controllers = _controllers(raw, source)
    axes = _axes(raw, source, top["seeds"])
    keys = _claim_keys([c.name for c in controllers], [a.option for a in axes])
    claims = tuple(Claim(**c) for c in _entries(raw, "claim", source, keys))
    plan = Plan(source=source, controllers=controllers, axes=axes, claims=claims, **top)
    _check_envs(plan)
    return plan


def load_plan(path: Path) -> Plan:
    """``plan_from_dict`` of the TOML file at ``path`` (``ValueError`` naming the file, and
    the line if it can, if it cannot be read, is not UTF-8 or does not parse)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror or e})") from None
    try:
        raw = tomllib.loads(_utf8(data, str(path)))
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: {e}") from None
    return plan_from_dict(raw, str(path))


def _utf8(data: bytes, where: str, line: int | None = None) -> str:
    """``data`` decoded, or ``ValueError`` naming ``where``, the line and column of the first
    byte that is not UTF-8 (``line``: the line ``data`` is, else counted in it)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        before = data[: e.start]
        n = line if line is not None else before.count(b"\n") + 1
        column = e.start - (before.rfind(b"\n") + 1) + 1
        raise ValueError(
            f"{where}:{n}: not UTF-8 text (byte {data[e.start]:#04x} at column {column})"
        ) from None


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


def page_metrics(plan: Plan) -> tuple[str, ...]:
    """The metric keys the page reads from every row: the tables', the curves' and, with a
    claim, those of the claim's rule."""
    keys = [m.key for m in (*plan.metrics, *plan.curve_metrics)]
    return tuple(dict.fromkeys([*keys, *(_CLAIM_METRICS if plan.claims else ())]))


# The fields of a row besides its key and metrics: each optional, of this type when given.
_ROW_FIELDS: dict[str, tuple[Callable[[object], bool], str]] = {
    "spec": (lambda v: isinstance(v, str), "a string"),
    "scenario": (lambda v: isinstance(v, str), "a string"),
    "env": (lambda v: isinstance(v, dict), "a JSON object"),
    "seed": (is_int, "an int"),
    "record_every": (is_int, "an int"),
    "commit": (lambda v: isinstance(v, str), "a string"),
    "fingerprint": (lambda v: isinstance(v, str), "a string"),
}


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _row_problem(row: object, required: Sequence[str]) -> str | None:
    """What makes ``row`` (parsed JSON) no episode row, or None."""
    if not isinstance(row, dict):
        return f"a JSON object is expected, got {_short(row)}"
    if not isinstance(row.get("key"), str):
        return f"key must be a string, got {_short(row.get('key'))}"
    for name, (ok, what) in _ROW_FIELDS.items():
        if name in row and not ok(row[name]):
            return f"{name} must be {what}, got {_short(row[name])}"
    if "fingerprint" in row and "spec" not in row:
        return "a fingerprint without its spec"
    metrics = row.get("metrics")
    if not isinstance(metrics, dict):
        return f"metrics must be a JSON object of metric values, got {_short(metrics)}"
    missing = [k for k in required if k not in metrics]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        return f"metric {missing[0]!r} is missing{more}"
    for name, v in metrics.items():
        if v is not None and not (is_real(v) and math.isfinite(v)):
            return f"metric {name!r} must be a finite number or null, got {_short(v)}"
    return None


def _row(line: bytes, path: Path, n: int, required: Sequence[str]) -> dict[str, Any]:
    """Line ``n`` of the episodes file as a row, or ``ValueError`` naming the file and line."""
    where = f"{path}:{n}"
    try:
        row = json.loads(_utf8(line, str(path), n))
    except json.JSONDecodeError as e:
        raise ValueError(
            f"{where}: not an episode row (no JSON: {e.msg}, column {e.colno})"
        ) from None
    problem = _row_problem(row, required)
    if problem:
        raise ValueError(f"{where}: not an episode row ({problem})")
    return row


def _file_bytes(path: Path) -> bytes | None:
    """The bytes of the episodes file, None if there is none; ``ValueError`` naming it."""
    if not path.exists():
        return None
    try:
        return path.read_bytes()
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder, not an episodes file") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror or e})") from None


def _split_tail(data: bytes) -> tuple[bytes, bytes]:
    """``data`` as (its rows, a partial last line): the last line when it has no newline at
    its end and is no JSON (a process killed while appending it), else ``b""``."""
    start = data.rfind(b"\n") + 1
    tail = data[start:]
    if not tail.strip():
        return data, b""
    try:
        json.loads(tail.decode("utf-8"))
    except ValueError:  # no JSON, or a character cut in two
        return data[:start], tail
    return data, b""


def read_episodes(path: Path, required: Iterable[str] = ()) -> dict[str, dict[str, Any]]:
    """The episodes on file, by key (a later line replaces an earlier one). Every row is
    checked (``ValueError`` naming the file and line): a JSON object with a string key, a
    metric for each of ``required``, and every metric a finite number or null (a NaN). A
    partial last line (``mend_tail``) is left out."""
    data = _file_bytes(path)
    if data is None:
        return {}
    required = tuple(required)
    out: dict[str, dict[str, Any]] = {}
    for n, line in enumerate(_split_tail(data)[0].split(b"\n"), 1):
        if line.strip():
            row = _row(line, path, n, required)
            out[row["key"]] = row
    return out


def mend_tail(path: Path, *, repair: bool) -> str | None:
    """What to say of the end of the episodes file, or None if it ends whole.

    A partial last line (no newline at its end, no JSON: a process killed while appending
    it) is left out by ``read_episodes``; with ``repair`` it is removed, and its episode runs
    again. A whole last row without its newline (a hand edit) gets one with ``repair``, so
    the next row starts a line of its own."""
    data = _file_bytes(path)
    if not data or data.endswith(b"\n"):
        return None
    rows, tail = _split_tail(data)
    where = f"{path}:{data.count(NEWLINE) + 1}"
    if not tail:
        if repair:
            _append(path, [NEWLINE])
        return None
    if not repair:
        return f"{where}: a partial row (a run stopped while writing it) is left out"
    os.truncate(path, len(rows))
    return f"{where}: removed a partial row (a run stopped while writing it); it runs again"


def _append(path: Path, lines: Iterable[bytes]) -> None:
    """Append each line to ``path`` by one ``os.write`` (O_APPEND): a process killed between
    two leaves whole rows, one killed inside a write a partial last line (``mend_tail``)."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        for line in lines:
            done = os.write(fd, line)
            while done < len(line):  # a short write (a full disk raises at the next)
                done += os.write(fd, line[done:])
    finally:
        os.close(fd)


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
        configs = run_config_files(model)  # a checkpoint's are its run's (issue 23, class 2)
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


def _nan_to_none(row: dict[str, Any]) -> dict[str, Any]:
    """The row with each NaN metric as None: the file stays strict JSON (null)."""
    metrics = {
        k: (None if isinstance(v, float) and math.isnan(v) else v)
        for k, v in row["metrics"].items()
    }
    return {**row, "metrics": metrics}


def _row_of(
    task: EpisodeTask,
    key: str,
    metrics: dict[str, float],
    commit: str,
    fingerprints: Mapping[str, str | None],
) -> dict[str, Any]:
    """The row of one finished episode (its spec's fingerprint if it has one)."""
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
    return row


def _line_of(row: dict[str, Any]) -> bytes:
    """A row as one line of strict JSON (a NaN as null), with its newline."""
    return (json.dumps(_nan_to_none(row), allow_nan=False) + "\n").encode()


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


def _check_unchanged(tasks: Sequence[EpisodeTask], fingerprints: Mapping[str, str | None]) -> None:
    """``ModelChanged`` if the file of a spec of ``tasks`` is not the one fingerprinted: the
    workers loaded each model from its path, and a file changed during the run would be
    scored under the digest taken before it."""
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
    commit = source_commit()
    path.parent.mkdir(parents=True, exist_ok=True)
    note = mend_tail(path, repair=True)  # the rows below start a line of their own
    if note:
        print(f"swarm-env leaderboard: {note}")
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
            _check_unchanged(tasks, fingerprints)
            lines = [  # all made before the first is written
                _line_of(_row_of(task, key, metrics, commit, fingerprints))
                for task, key, metrics in zip(tasks, pending.keys[start:], rows, strict=False)
            ]
            _append(path, lines)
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


def cell_text(v: MetricSummary) -> str:
    """``mean [low, high]``, or the mean alone when the interval has no width
    (``swarm_env.tables.format_interval``)."""
    return format_interval(v.mean, v.low, v.high, v.n)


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
    keys = [_METRIC_BY_KEY[k] for k in _CLAIM_METRICS]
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
            f"{axis.option} = {level}: DM error {format_number(dm)}, "
            f"one swarm {format_number(one)}, "
            f"inside an obstacle {format_number(inside)}: {'ok' if ok else 'fails'}"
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
            f"{format_number(claim.max_one_swarm_drop)} below its value at `{claim.option}` = "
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


def plot_paths(plan: Plan) -> list[Path]:
    """The robustness plots the command writes, one per axis, in ``out``."""
    return [plan.out / f"robustness_{a.option}.png" for a in plan.axes]


def _writable_folder(folder: Path, what: str) -> None:
    try:
        check_writable(folder, what)
    except CommandError as e:
        raise ValueError(str(e)) from None


def check_outputs(plan: Plan) -> None:
    """``ValueError`` naming the plan's key unless the page, the episodes file and every plot
    can be written: ``out`` a folder (or one that can be made), none of its files a folder,
    the page a file of its own in a folder that can be made. Run before the first
    episode; creates nothing."""
    where, page = plan.source, plan.page
    files = [plan.out / EPISODES_FILE, *plot_paths(plan)]
    for f in (plan.out, *files):
        if page.resolve() == f.resolve():
            raise ValueError(f"{where}: page {page} is {f}, which the command writes in out")
    for key, f in [("page", page), *(("out", f) for f in files)]:
        if f.resolve() == Path(where).resolve():
            raise ValueError(f"{where}: {key}: {f} is the plan itself; it would be overwritten")
    _writable_folder(plan.out, f"{where}: out")
    for f in files:
        if f.is_dir():
            raise ValueError(f"{where}: out: {f} is a folder; the command writes a file there")
    if page.is_dir():
        raise ValueError(f"{where}: page {page} is a folder; the page is a file")
    _writable_folder(page.parent, f"{where}: page {page}: its folder")


def _inputs(args: argparse.Namespace) -> Plan:
    """The plan, checked with its outputs before anything runs; ``CommandError``."""
    try:
        check_mode(args.jobs, args.ray_address)
        plan = load_plan(args.config)
        check_outputs(plan)
    except (FanOutError, TypeError, ValueError) as e:
        raise CommandError(str(e)) from None
    if args.fresh and args.page_only:
        raise CommandError("--fresh and --page-only contradict each other")
    return plan


def _on_file(plan: Plan, args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The episodes on file (none with ``--fresh``), every row checked; a partial last line
    left by a stopped run is said, and removed unless the command only reads."""
    if args.fresh:
        return {}
    path = plan.out / EPISODES_FILE
    try:
        note = mend_tail(path, repair=not (args.dry_run or args.page_only))
        done = read_episodes(path, page_metrics(plan))
    except ValueError as e:
        raise CommandError(str(e)) from None
    if note:
        print(f"swarm-env leaderboard: {note}")
    return done


def _resolved(plan: Plan) -> tuple[dict[str, SpecFactory], dict[str, str | None]]:
    """Every spec's policy factory and fingerprint; ``CommandError`` for a bad spec."""
    specs = sorted({s for c in plan.controllers for s in c.specs})
    try:
        factories = {s: SpecFactory(s, policy_from_spec(s)) for s in specs}
        fingerprints = {s: spec_fingerprint(s) for s in specs}
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None
    return factories, fingerprints


def _fresh_rows(
    done: dict[str, dict[str, Any]], fingerprints: Mapping[str, str | None], page_only: bool
) -> dict[str, dict[str, Any]]:
    """``done`` without the stale rows (``stale_episodes``), saying how many were dropped."""
    stale = stale_episodes(done, fingerprints)
    if stale:
        names = sorted({done[k]["spec"] for k in stale})
        then = "left out of the page" if page_only else "left out and run again"
        print(
            f"swarm-env leaderboard: {len(stale)} episodes on file ran another file than "
            f"{', '.join(names)} holds now: they are {then}"
        )
    return {k: v for k, v in done.items() if k not in stale}


def _write_page(
    plan: Plan, args: argparse.Namespace, fingerprints: Mapping[str, str | None]
) -> None:
    """The plots and the page, from the episodes on file (read and checked again first)."""
    try:
        episodes = read_episodes(plan.out / EPISODES_FILE, page_metrics(plan))
    except ValueError as e:
        raise CommandError(str(e)) from None
    stale = stale_episodes(episodes, fingerprints)  # left so by a --page-only run
    episodes = {k: v for k, v in episodes.items() if k not in stale}
    plots = [
        plot_axis(plan, a, episodes, p) for a, p in zip(plan.axes, plot_paths(plan), strict=True)
    ]
    command = "swarm-env leaderboard " + " ".join(
        ["--config", str(args.config)] + (["--jobs", str(args.jobs)] if args.jobs > 1 else [])
    )
    text = format_page(plan, episodes, command, plots)
    plan.page.parent.mkdir(parents=True, exist_ok=True)
    plan.page.write_text(text, encoding="utf-8")
    print(f"wrote {plan.page} and {plan.out}/ ({len(plots)} robustness plots)")


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env leaderboard``: 0 on success, 1 if an episode failed (one line for a
    policy that broke the API, else the traceback and one line; the episodes finished
    before it stay on file); ``CommandError`` for a bad input, found before any episode
    runs or any file is written (the plan, its outputs, every row on file, every spec)."""
    args = build_parser().parse_args(argv)
    plan = _inputs(args)
    path = plan.out / EPISODES_FILE
    done = _on_file(plan, args)
    factories, fingerprints = _resolved(plan)
    done = _fresh_rows(done, fingerprints, args.page_only)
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
    _write_page(plan, args, fingerprints)
    return 0


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    sys.exit(cli_main(["leaderboard", *sys.argv[1:]]))
