"""``swarm-env sweep``: the rule controller over a grid of ``ControllerChoices``, as one table.

This is the committed command behind the tables of docs/controller.md's "Interpretation
choices". It runs ``LeeChongPolicy(env, **choices)`` for every row of a grid of choices, on
every scenario and seed, and prints one markdown table per scenario (mean over seeds):

    python -m baselines.sweep --set area_half_angle=45,60,95 --scenarios open fig7

Grid: ``--set FIELD=V1,V2,...`` (repeatable) gives a ``ControllerChoices`` field and its
values (angles in degrees, as the fields take them; ``default`` is the field's default);
the rows are the cartesian product of all ``--set`` lists (none: one row, the defaults).
A grid that is not a product is a union of products separated by ``--or``:
``--set navigation=literal --set area_half_angle=95,60 --or --set navigation=drift``.
Every group needs a ``--set`` (``--set FIELD=default`` is a row of defaults). A row, a seed,
a scenario, an ``--env`` key or a ``--steps`` scenario given twice is refused rather than
run (or weighed) twice. ``--env KEY=VALUE`` (repeatable) overrides ``FlockingParams``
fields (validated by the env before the first episode).

Metrics of one episode of T steps (each from ``swarm_env.metrics``, via the env's
``metrics()``); the table shows their mean over seeds:

- **speed**: centroid advance along G per step over the middle half of the run, i.e.
  (``goal_progress`` at step 3T/4 − at step T/4) / (3T/4 − T/4), in d_u per step (measured at
  exactly those steps, whatever ``--record-every``);
- **nbr**: mean number of robots at d_u ± δ·d_u per robot (``neighbors_at_du``, δ the env's
  ``du_tolerance``, 0.1 by default) at the end;
- **t90**: first recorded step with ≥ 90 % of the robots past the goal line
  (``arrival_fraction``); mean over the seeds that reach it, shown with how many did,
  e.g. "858 (3/3)"; "never" if none. Metrics are recorded every ``--record-every`` steps
  (default 10) and at the end, so t90 has that resolution;
- **arrived**: fraction of robots past the goal line at the end;
- **end comps**: swarms at the end (``n_components``, link (1+√3)/2·d_u);
- **max comps**: the largest number of swarms over the recorded steps after the reset (the
  random start itself is left out);
- **out**: robots not in the largest swarm at the end (``swarm_labels``);
- **contacts**: obstacle contacts over the episode (robot-steps whose move the env cut or
  that a moving obstacle pushed);
- **isolated**: robots at the end with no robot within 1.22 d_u (``pair_distances_within``).

``--out PATH.md`` writes the table (markdown) and ``PATH.json``: the settings, every
episode's scalars (also the share of robot-steps per behaviour) and each row's means. An
output is never replaced silently (the rule of every ``swarm-env`` command): if either
file exists, both go to the next free ``PATH_2.md``/``.json``, ``PATH_3`` ..., unless
``--overwrite``; the command says where it wrote. Every input, and the files, are checked
before the first episode runs.

``--jobs N`` runs episodes in N local processes, ``--ray-address ADDR`` as Ray tasks
(``baselines.fanout``: ``auto`` for a cluster started with ``ray start --head``, ``local``
for a new Ray on this machine); the tables do not depend on where the episodes ran (each
episode is determined by its seed).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from baselines.commands import env_params
from baselines.fanout import (
    RAY_ADDRESS_HELP,
    FanOutError,
    TaskError,
    check_mode,
    failure_text,
    fan_out,
)
from baselines.lee_chong import BEHAVIORS, ControllerChoices, LeeChongPolicy
from swarm_env import metrics as M
from swarm_env.clitools import (
    CommandError,
    Parser,
    check_targets,
    check_writable,
    claim,
    claim_if_free,
    distinct,
    nonnegative_int,
    positive_int,
)
from swarm_env.episode import run_episode, write_json
from swarm_env.params import FlockingParams
from swarm_env.scenarios import SCENARIOS

DEFAULT_SCENARIOS = ("open", "fig7", "fig9")
DEFAULT_STEPS = {"open": 800, "fig7": 1500, "fig9": 1200, "corridor": 1500}
ISOLATION_RADIUS = 1.22  # times d_u: a robot with nobody this close is "isolated"
OR = "--or"
# FlockingParams fields that --env may not set: their own options set them (or, for
# render_mode, nothing here would use it).
_RESERVED_ENV = {
    "scenario": "set it with --scenarios",
    "n_robots": "set it with --n-robots",
    "max_cycles": "set it with --steps",
    "render_mode": "the sweep renders nothing",
}
CHOICE_FIELDS: dict[str, dataclasses.Field[Any]] = {
    f.name: f for f in dataclasses.fields(ControllerChoices)
}
_DEFAULTS = ControllerChoices()

METRICS = (
    ("speed", "speed"),
    ("nbr", "nbr"),
    ("t90", "t90"),
    ("arrived", "arrived"),
    ("end_comps", "end comps"),
    ("max_comps", "max comps"),
    ("out", "out"),
    ("contacts", "contacts"),
    ("isolated", "isolated"),
)
DEFINITIONS = (
    "speed = centroid advance along G per step over steps T/4..3T/4 (d_u/step); "
    "nbr = mean robots at d_u ± 0.1 d_u per robot at the end (metrics.neighbors_at_du); "
    "t90 = first recorded step with ≥ 90 % of the robots past the goal line, mean over the "
    "seeds that reach it (how many did); arrived = fraction past the goal line at the end; "
    "end comps = swarms at the end (link (1+√3)/2 d_u, metrics.n_components); max comps = "
    "most swarms over the recorded steps after the reset; out = robots not in the largest "
    "swarm at the end; contacts = obstacle contacts over the episode; isolated = robots at "
    "the end with no robot within 1.22 d_u"
)


def definitions(env_kw: dict[str, Any]) -> str:
    """``DEFINITIONS`` with the d_u tolerance the episodes actually used."""
    tol = env_kw.get("du_tolerance", FlockingParams().du_tolerance)
    return DEFINITIONS.replace("d_u ± 0.1 d_u", f"d_u ± {tol:g} d_u")


# ---- one episode ---------------------------------------------------------------------------
class Task(NamedTuple):
    """One episode of the sweep: grid row, scenario and seed, and everything to run it."""

    row: int
    scenario: str
    seed: int
    choices: dict[str, Any]
    env_kwargs: dict[str, Any]
    record_every: int


def run_task(task: Task) -> dict[str, Any]:
    """Run one episode of ``LeeChongPolicy(env, **task.choices)``; its scalar metrics.

    The episode is ``swarm_env.episode.run_episode``'s (acting through the PettingZoo API,
    metrics from the true positions), recorded every ``task.record_every`` steps and at
    steps T/4 and 3T/4 for the speed.
    """
    steps = task.env_kwargs["max_cycles"]
    marks = (steps // 4, (3 * steps) // 4)
    rec, _ = run_episode(
        task.env_kwargs,
        task.seed,
        policy_factory=lambda env: LeeChongPolicy(env, **task.choices),
        record_every=task.record_every,
        record_at=marks,
    )
    p = FlockingParams.from_kwargs(**task.env_kwargs)
    progress = dict(zip(rec.t, rec.goal_progress, strict=True))
    pos = rec.final_positions
    assert pos is not None
    _, labels = M.swarm_labels(pos, p.link_distance)
    i, j, _ = M.pair_distances_within(pos, ISOLATION_RADIUS * p.d_u)
    has_close = np.zeros(len(pos), dtype=bool)
    has_close[i] = True
    has_close[j] = True
    t = np.asarray(rec.t)
    arrival = np.asarray(rec.arrival_fraction)
    reached = np.flatnonzero(arrival >= 0.9)
    span = marks[1] - marks[0]
    speed = (progress[marks[1]] - progress[marks[0]]) / span / p.d_u if span > 0 else math.nan
    return {
        "row": task.row,
        "scenario": task.scenario,
        "seed": task.seed,
        "steps": rec.t[-1],
        "speed": float(speed),
        "nbr": rec.mean_neighbors_at_du[-1],
        "t90": int(t[reached[0]]) if len(reached) else None,
        "arrived": rec.arrival_fraction[-1],
        "end_comps": rec.n_components[-1],
        "max_comps": max(rec.n_components[1:], default=rec.n_components[0]),
        "out": int(len(pos) - np.bincount(labels).max()) if len(pos) else 0,
        "contacts": rec.obstacle_contacts[-1],
        "isolated": int(np.count_nonzero(~has_close)),
        "final_goal_progress": rec.goal_progress[-1],
        "final_distance_matrix_error": rec.distance_matrix_error[-1],
        "min_pair_distance": float(np.min(rec.min_pair_distance)),
        "behavior_share": {
            name: c / max(1, sum(rec.behavior_totals))
            for name, c in zip(BEHAVIORS, rec.behavior_totals, strict=True)
        },
    }


# ---- the grid ------------------------------------------------------------------------------
def _field_error(message: str) -> str:
    return f"{message}; allowed fields: {', '.join(CHOICE_FIELDS)}"


def parse_choice_value(name: str, text: str) -> Any:
    """One ``--set`` value as the field takes it (float, int or str); ValueError if bad."""
    text = text.strip()
    default = getattr(_DEFAULTS, name)
    if text == "default":
        value: Any = CHOICE_FIELDS[name].default
    elif isinstance(default, bool) or not isinstance(default, (int, float)):
        value = text
    elif name == "partition_half_angle" and text.lower() == "none":
        value = None  # the same as area_half_angle
    else:
        number = text.removesuffix("°").removesuffix("deg")
        try:
            value = int(number) if isinstance(default, int) else float(number)
        except ValueError:
            kind = "an int" if isinstance(default, int) else "a number"
            raise ValueError(f"{name} must be {kind}, got {text!r}") from None
    ControllerChoices(**{name: value})  # the field's own check (ValueError naming it)
    return value


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``FIELD=V1,V2,...`` -> (field, values); ValueError naming the field if bad, or if a
    value is given twice (``default`` counts as the default's value)."""
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not values.strip():
        raise ValueError(_field_error(f"--set {text!r}: expected FIELD=V1,V2,..."))
    if name not in CHOICE_FIELDS:
        raise ValueError(_field_error(f"--set {text!r}: unknown field {name!r}"))
    try:
        parsed = [parse_choice_value(name, v) for v in values.split(",")]
    except ValueError as e:
        raise ValueError(_field_error(f"--set {text!r}: {e}")) from None
    twice = [v for k, v in enumerate(parsed) if v in parsed[:k]]
    if twice:
        raise ValueError(f"--set {text!r}: {name}={twice[0]} given twice")
    return name, parsed


def product_rows(sets: Sequence[tuple[str, list[Any]]]) -> list[dict[str, Any]]:
    """The cartesian product of ``--set`` lists, in the order given (one empty row if none)."""
    names = [name for name, _ in sets]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(_field_error(f"--set: field(s) {dup} given twice in one grid"))
    return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in sets))]


def grid_rows(groups: Sequence[Sequence[str]]) -> list[dict[str, Any]]:
    """The union of the products of each ``--or`` group's ``--set`` texts; ValueError if a
    group is empty or two rows make the same choices (each row would be run twice)."""
    if len(groups) > 1 and not all(groups):
        raise ValueError(
            f"{OR}: every group needs a --set (a row of defaults: --set FIELD=default)"
        )
    rows = [r for texts in groups for r in product_rows([parse_set(t) for t in texts])]
    made = [ControllerChoices(**r) for r in rows]
    for k, choices in enumerate(made):
        if choices in made[:k]:
            first = rows[made.index(choices)]
            raise ValueError(f"--set: rows {first} and {rows[k]} make the same choices")
    return rows


def parse_env_value(text: str) -> Any:
    """A ``--env`` value: int, else float, else None/true/false, else the string."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"none": None, "true": True, "false": False}.get(text.lower(), text)


def env_overrides(texts: Sequence[str]) -> dict[str, Any]:
    """``--env KEY=VALUE`` texts as keyword arguments; ValueError if malformed, reserved
    (set by another option) or given twice."""
    out: dict[str, Any] = {}
    for text in texts:
        key, sep, value = text.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--env {text!r}: expected KEY=VALUE")
        if key in _RESERVED_ENV:
            raise ValueError(f"--env {key}: {_RESERVED_ENV[key]}")
        if key in out:
            raise ValueError(f"--env {key}: given twice")
        out[key] = parse_env_value(value.strip())
    return out


def episode_steps(texts: Sequence[str], scenarios: Sequence[str]) -> dict[str, int]:
    """Steps per scenario: ``DEFAULT_STEPS`` with the ``--steps SCEN=N`` overrides;
    ValueError if malformed, given twice, or for a scenario not swept (it would be ignored)."""
    out: dict[str, int] = {}
    for text in texts:
        scen, _, n = text.partition("=")
        if scen not in SCENARIOS:
            raise ValueError(f"--steps {text!r}: scenario must be one of {sorted(SCENARIOS)}")
        if scen not in scenarios:
            raise ValueError(f"--steps {text!r}: {scen} is not in --scenarios")
        if scen in out:
            raise ValueError(f"--steps {text!r}: {scen} given twice")
        try:
            out[scen] = positive_int(n)
        except argparse.ArgumentTypeError:
            raise ValueError(f"--steps {text!r}: N must be an int >= 1") from None
    return {scen: out.get(scen, DEFAULT_STEPS[scen]) for scen in scenarios}


# ---- command line --------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    """The argument parser of ``swarm-env sweep`` (one-line errors, exit status 2)."""
    p = Parser(
        prog="swarm-env sweep",
        description="Run the rule controller over a grid of ControllerChoices and print one "
        "markdown table per scenario (means over seeds). Rows: the cartesian product of the "
        f"--set lists; '{OR}' starts another product (the rows are the union). --out PATH.md "
        "also writes the table and PATH.json; if either exists, they go to the next free "
        "PATH_2.md/.json, PATH_3 ... (--overwrite: replace them).",
        epilog="Metrics: " + DEFINITIONS + ". Fields: " + ", ".join(CHOICE_FIELDS) + ".",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="FIELD=V1,V2,...",
        help="a ControllerChoices field and its values (angles in degrees; 'default' for "
        "the field's default); repeatable",
    )
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a FlockingParams override, e.g. activation=asynchronous; repeatable",
    )
    p.add_argument(
        "--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), choices=sorted(SCENARIOS)
    )
    p.add_argument("--seeds", nargs="+", type=nonnegative_int, default=[0, 1, 2])
    p.add_argument("--n-robots", type=positive_int, default=100)
    p.add_argument(
        "--steps",
        action="append",
        default=[],
        metavar="SCEN=N",
        help="episode length per scenario (defaults: "
        + ", ".join(f"{k} {v}" for k, v in DEFAULT_STEPS.items())
        + ")",
    )
    p.add_argument(
        "--record-every", type=positive_int, default=10, help="record metrics every k steps"
    )
    p.add_argument(
        "--jobs", type=positive_int, default=1, help="episodes run in this many local processes"
    )
    p.add_argument("--ray-address", default=None, metavar="ADDR", help=RAY_ADDRESS_HELP)
    p.add_argument(
        "--out", type=Path, default=None, help="write the table here (PATH.md) and PATH.json"
    )
    p.add_argument("--overwrite", action="store_true", help="replace the --out files if they exist")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _split_or(argv: Sequence[str]) -> list[list[str]]:
    groups: list[list[str]] = [[]]
    for a in argv:
        if a == OR:
            groups.append([])
        else:
            groups[-1].append(a)
    return groups


def _command(argv: Sequence[str]) -> str:
    prog = "swarm-env sweep" if Path(sys.argv[0]).name == "swarm-env" else None
    return (prog or "python -m baselines.sweep") + (" " + shlex.join(argv) if argv else "")


def output_files(path: Path, overwrite: bool = False) -> tuple[Path, Path]:
    """The table and JSON files ``--out PATH`` writes: ``PATH.md`` and ``PATH.json``, or the
    next free ``PATH_2``, ``PATH_3`` ... if either exists, unless ``overwrite``.

    The rule of every ``swarm-env`` output (``swarm_env.clitools``), for a pair of files.
    Checks that they can be written and claims the pair for this process (a second sweep
    started at the same time takes ``PATH_2``); creates nothing. ``CommandError`` if not.
    """
    if path.is_dir():
        raise CommandError(f"--out {path}: is a folder; give a file name PATH.md")
    if path.suffix not in ("", ".md"):
        raise CommandError(
            f"--out {path}: the table is markdown: give a name ending in .md "
            "(the .json goes beside it)"
        )
    md = path.with_suffix(".md")
    check_writable(md.parent, what=f"--out {path}: folder")
    k = 1

    def free(md: Path) -> bool:
        return not md.exists() and not md.with_suffix(".json").exists()

    if overwrite:
        claim(md, what="--out")
    else:  # claimed, so that two sweeps started together never write one pair
        while not claim_if_free(md, free):
            k += 1
            md = path.with_name(f"{path.stem}_{k}.md")
    pair = (md, md.with_suffix(".json"))
    check_targets(md.parent, [p.name for p in pair], what=f"--out {path}:")
    return pair


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: its grid, its episodes' envs and where its files go."""

    command: str
    args: argparse.Namespace
    rows: list[dict[str, Any]]
    env_kw: dict[str, Any]  # the --env overrides
    env_of: dict[str, dict[str, Any]]  # every scenario's env keyword arguments
    out: tuple[Path, Path] | None  # the table's .md and .json, if --out

    @property
    def steps(self) -> dict[str, int]:
        """Each scenario's episode length (``max_cycles``), by scenario name."""
        return {s: kw["max_cycles"] for s, kw in self.env_of.items()}


def plan_sweep(argv: Sequence[str]) -> SweepPlan:
    """Check every input and the output files, before any work; ``CommandError`` if bad
    (the parser's own errors exit 2 with one line)."""
    args = parser().parse_args([a for a in argv if a != OR])
    # Each --or group's own --set lists (the other options may stand in any group).
    only_sets = Parser(prog="swarm-env sweep", add_help=False, allow_abbrev=False)
    only_sets.add_argument("--set", dest="sets", action="append", default=[])
    groups = [only_sets.parse_known_args(g)[0].sets for g in _split_or(argv)]
    try:
        check_mode(args.jobs, args.ray_address)
    except FanOutError as e:
        raise CommandError(str(e)) from None
    try:
        scenarios = distinct(args.scenarios, "--scenarios")
        distinct(args.seeds, "--seeds")
        rows = grid_rows(groups)
        env_kw = env_overrides(args.env)
        steps = episode_steps(args.steps, scenarios)
    except ValueError as e:
        raise CommandError(str(e)) from None
    env_of: dict[str, dict[str, Any]] = {}
    for scen in scenarios:
        kw = {**env_kw, "scenario": scen, "n_robots": args.n_robots, "max_cycles": steps[scen]}
        env_params(kw, f"scenario {scen}")
        env_of[scen] = kw
    out = None if args.out is None else output_files(args.out, args.overwrite)
    return SweepPlan(_command(argv), args, rows, env_kw, env_of, out)


def where(args: argparse.Namespace) -> str:
    """Where the episodes ran, as the command line said it."""
    if args.ray_address is not None:
        return f"--ray-address {args.ray_address}"
    return f"--jobs {args.jobs}"


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env sweep``: plan (all checks), run every episode, print, write. Returns 1
    if an episode failed (its traceback, then one line naming it; nothing written)."""
    plan = plan_sweep(list(sys.argv[1:] if argv is None else argv))
    args = plan.args
    tasks = [
        Task(k, scen, seed, row, plan.env_of[scen], args.record_every)
        for k, row in enumerate(plan.rows)
        for scen in args.scenarios
        for seed in args.seeds
    ]
    start = time.perf_counter()
    try:
        episodes = run_tasks(
            tasks, args.jobs, progress=not args.no_progress, ray_address=args.ray_address
        )
    except TaskError as e:
        print(failure_text("swarm-env sweep", e), file=sys.stderr)
        return 1
    except FanOutError as e:  # Ray could not be reached: nothing ran
        raise CommandError(str(e)) from None
    wall = time.perf_counter() - start
    result = aggregate(plan.rows, episodes, args.scenarios, args.seeds)
    fields = list(dict.fromkeys(name for row in plan.rows for name in row))
    md = render(plan.command, result, fields, args, plan.env_kw, plan.steps)
    print(md, end="")
    print(f"{len(tasks)} episodes in {wall:.1f} s with {where(args)}", file=sys.stderr)
    if plan.out is not None:
        write_outputs(plan, md, result, wall)
    return 0


def write_outputs(plan: SweepPlan, md: str, result: list[dict[str, Any]], wall: float) -> None:
    """The table (markdown) and its JSON: the settings, every episode and each row's means."""
    assert plan.out is not None
    md_path, json_path = plan.out
    args = plan.args
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text(md)
    doc = {
        "command": plan.command,
        "definitions": definitions(plan.env_kw),
        "settings": {
            "scenarios": args.scenarios,
            "seeds": args.seeds,
            "n_robots": args.n_robots,
            "steps": plan.steps,
            "record_every": args.record_every,
            "env": plan.env_kw,
            "isolation_radius_du": ISOLATION_RADIUS,
        },
        "wall_time_s": wall,
        "jobs": args.jobs,
        "ray_address": args.ray_address,
        "rows": result,
    }
    write_json(json_path, doc)
    print(f"wrote {md_path} and {json_path}", file=sys.stderr)


def task_label(task: Task) -> str:
    """A task in messages: its row, scenario and seed."""
    return f"row {task.row} {task.choices or 'defaults'} on {task.scenario}, seed {task.seed}"


def run_tasks(
    tasks: Sequence[Task], jobs: int, progress: bool = True, ray_address: str | None = None
) -> list[dict[str, Any]]:
    """Every task's episode scalars, in task order, with a progress bar over episodes: in
    this process, in ``jobs`` processes or as Ray tasks (``baselines.fanout.fan_out``)."""
    return fan_out(
        run_task,
        tasks,
        jobs=jobs,
        ray_address=ray_address,
        progress=progress,
        desc="sweep",
        unit="episode",
        label=task_label,
    )


# ---- aggregation and table -----------------------------------------------------------------
def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def aggregate(
    rows: Sequence[dict[str, Any]],
    episodes: Sequence[dict[str, Any]],
    scenarios: Sequence[str],
    seeds: Sequence[int],
) -> list[dict[str, Any]]:
    """Per row: its choices, and per scenario the episodes and their means over seeds."""
    result = []
    for k, row in enumerate(rows):
        per: dict[str, Any] = {}
        for scen in scenarios:
            eps = [e for e in episodes if e["row"] == k and e["scenario"] == scen]
            reached = [e["t90"] for e in eps if e["t90"] is not None]
            means: dict[str, float | None] = {
                key: _mean([e[key] for e in eps]) for key, _ in METRICS if key != "t90"
            }
            means["t90"] = _mean(reached) if reached else None
            per[scen] = {
                "mean": means,
                "t90_reached": len(reached),
                "n_seeds": len(eps),
                "episodes": eps,
            }
        result.append({"choices": dict(row), "scenarios": per})
    return result


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _fmt(key: str, means: dict[str, Any], reached: int, n: int) -> str:
    v = means[key]
    if key == "t90":
        return "never" if v is None else f"{v:.0f} ({reached}/{n})"
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if key == "arrived":
        return f"{100 * v:.1f}".removesuffix(".0") + " %"
    digits = {"speed": 3, "nbr": 2, "end_comps": 2, "max_comps": 2, "contacts": 0}.get(key, 1)
    text = f"{v:.{digits}f}"
    return text.lstrip("-") if float(text) == 0 else text  # no "-0.000"


def render(
    command: str,
    result: Sequence[dict[str, Any]],
    fields: Sequence[str],
    args: argparse.Namespace,
    env_kw: dict[str, Any],
    steps: dict[str, int],
) -> str:
    """The markdown: the command, the definitions, then one table per scenario."""
    env_text = ", ".join(f"{k}={v}" for k, v in env_kw.items()) or "defaults"
    lines = [
        f"`{command}`",
        "",
        f"LeeChongPolicy over {len(result)} row(s) of ControllerChoices (other fields at "
        f"their defaults); {args.n_robots} robots, env {env_text}; seeds "
        f"{' '.join(map(str, args.seeds))}; values are means over seeds. Metrics are "
        f"recorded every {args.record_every} steps and at the end (t90 has that "
        f"resolution). {definitions(env_kw)}.",
    ]
    header_fields = list(fields) or ["choices"]
    for scen in args.scenarios:
        lines += ["", f"**{scen}** ({steps[scen]} steps)", ""]
        lines.append("| " + " | ".join([*header_fields, *(h for _, h in METRICS)]) + " |")
        lines.append("|" + "---|" * (len(header_fields) + len(METRICS)))
        for row in result:
            choices = row["choices"]
            if fields:
                cells = [_value_text(choices.get(f, getattr(_DEFAULTS, f))) for f in fields]
            else:
                cells = ["defaults"]
            s = row["scenarios"][scen]
            cells += [_fmt(key, s["mean"], s["t90_reached"], s["n_seeds"]) for key, _ in METRICS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    sys.exit(cli_main(["sweep", *sys.argv[1:]]))
