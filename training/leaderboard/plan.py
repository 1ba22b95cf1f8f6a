"""The leaderboard's plan: ``configs/leaderboard.toml`` read into a ``Plan``, every value checked
(``plan_from_dict``: a table of keys per section, each read with ``swarm_env.checks``)."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_env.checks import (
    as_choice,
    as_float,
    as_int,
    as_known,
    as_list,
    as_str,
    check_known,
    fail,
    is_real,
)
from swarm_env.params import FlockingParams
from swarm_env.registry import EPISODE_METRICS, EpisodeMetric
from swarm_env.scenarios import SCENARIOS

EPISODES_FILE = "episodes.jsonl"
# What judge_claim reads from the rows, with or without these in the plan's metrics.
CLAIM_METRICS = ("final_distance_matrix_error", "final_one_swarm", "robot_steps_inside_obstacle")
# Env keywords a robustness curve may sweep: those of FlockingParams that are numbers or
# choices of the env (the scenario and render mode are the plan's to set).
_SET_BY_PLAN = ("scenario", "render_mode")
_OPTIONS = tuple(f.name for f in dataclasses.fields(FlockingParams) if f.name not in _SET_BY_PLAN)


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


# ---- the plan ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Controller:
    """A row of the leaderboard: one policy, or the training seeds of one method."""

    name: str
    specs: tuple[str, ...]
    label: str

    @property
    def is_method(self) -> bool:
        """Whether the row is a method (the specs of two or more training seeds), not one policy."""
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
class Frontier:
    """The hand-made controls' frontier on ``scenario``, in the plane of metrics ``x`` and
    ``y``, with the ``judged`` controllers placed on it (``training.leaderboard.frontier``)."""

    scenario: str
    x: EpisodeMetric
    y: EpisodeMetric
    controls: tuple[str, ...]
    judged: tuple[str, ...]
    also: tuple[EpisodeMetric, ...]
    label: str
    baseline: str | None = None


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
    metrics: tuple[EpisodeMetric, ...]
    curve_metrics: tuple[EpisodeMetric, ...]
    axes: tuple[Axis, ...] = ()
    claims: tuple[Claim, ...] = ()
    frontiers: tuple[Frontier, ...] = ()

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
_TABLES = ("controller", "robustness", "claim", "frontier")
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


def _metrics(name: str, value: object) -> tuple[EpisodeMetric, ...]:
    """Keys of ``swarm_env.registry.EPISODE_METRICS`` (as registered when the plan is read)."""

    def metric(name: str, value: object) -> str:
        return as_known(name, value, EPISODE_METRICS, noun="metric")

    keys = as_list(name, value, metric, unique=True, allowed="a non-empty list of metric keys")
    return tuple(EPISODE_METRICS[k] for k in keys)


def _all_metrics() -> list[str]:
    """The default of ``metrics``: every registered per-episode metric, in table order."""
    return list(EPISODE_METRICS)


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
    "metrics": (_metrics, _all_metrics),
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


def _metric(name: str, value: object) -> EpisodeMetric:
    return EPISODE_METRICS[as_known(name, value, EPISODE_METRICS, noun="metric")]


def _frontier_keys(names: Sequence[str], scenarios: Sequence[str]) -> dict[str, tuple[Check, Any]]:
    def controllers(name: str, value: object) -> tuple[str, ...]:
        choice = functools.partial(as_choice, choices=names)
        return tuple(as_list(name, value, choice, unique=True, allowed="controller names"))

    return {
        "scenario": (functools.partial(as_choice, choices=scenarios), _REQUIRED),
        "x": (_metric, "final_goal_progress"),
        "y": (_metric, "final_one_swarm"),
        "controls": (controllers, _REQUIRED),
        "judged": (controllers, None),  # every controller that is not a control
        "also": (_metrics, ["final_distance_matrix_error"]),
        "label": (_line, None),
        "baseline": (functools.partial(as_choice, choices=names), None),
    }


def _frontiers(
    raw: Mapping[str, Any], source: str, controllers: Sequence[Controller], scenarios: Sequence[str]
) -> tuple[Frontier, ...]:
    names = [c.name for c in controllers]
    out = []
    for i, f in enumerate(_entries(raw, "frontier", source, _frontier_keys(names, scenarios))):
        judged = f["judged"] or tuple(n for n in names if n not in f["controls"])
        both = sorted(set(judged) & set(f["controls"]))
        if both:
            raise ValueError(f"{source}: frontier {i + 1}: {both} both a control and judged")
        label = f["label"] or f"the frontier on {f['scenario']}"
        out.append(
            Frontier(
                f["scenario"],
                f["x"],
                f["y"],
                f["controls"],
                judged,
                f["also"],
                label,
                f["baseline"],
            )
        )
    return tuple(out)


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
    None; a callable default is called when the table is read), or ValueError naming
    ``where`` and the key; ``tables`` are read elsewhere."""
    if not isinstance(table, dict):
        fail(where, "a table", table)
    check_known(where, table, [*keys, *tables])
    out = {}
    for key, (check, default) in keys.items():
        if key not in table and default is _REQUIRED:
            raise ValueError(f"{where}: {key} is missing")
        value = table.get(key, default() if callable(default) else default)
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
    frontiers = _frontiers(raw, source, controllers, top["scenarios"])
    plan = Plan(
        source=source,
        controllers=controllers,
        axes=axes,
        claims=claims,
        frontiers=frontiers,
        **top,
    )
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
        raw = tomllib.loads(utf8_text(data, str(path)))
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: {e}") from None
    return plan_from_dict(raw, str(path))


def utf8_text(data: bytes, where: str, line: int | None = None) -> str:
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
