"""The leaderboard's episodes: ``OUT/episodes.jsonl``, keyed by spec, scenario, env, seed and
recording interval; rows read and checked, appended whole (``os.write`` of one line), a
partial tail mended, stale rows of a changed model found, and the pending episodes run."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.fanout import (
    fan_out,
)
from swarm_env.checks import (
    is_int,
    is_real,
)
from swarm_env.registry import episode_metrics
from training.evaluation.harness import (
    EpisodeTask,
    SpecFactory,
    run_episode_task,
)
from training.evaluation.report import source_commit
from training.evaluation.specs import spec_fingerprint
from training.leaderboard.plan import CLAIM_METRICS, Plan, canonical_env, utf8_text

# ---- the episodes --------------------------------------------------------------------------
NEWLINE = b"\n"


def episode_key(spec: str, scenario: str, env: Mapping[str, Any], seed: int, every: int) -> str:
    """The key of one episode in ``episodes.jsonl``: what fixes its result (the env as
    ``canonical_env``)."""
    return json.dumps([spec, scenario, canonical_env(scenario, env), seed, every])


def page_metrics(plan: Plan) -> tuple[str, ...]:
    """The metric keys the page reads from every row: the tables', the curves', the
    frontiers' and, with a claim, those of the claim's rule."""
    keys = [m.key for m in (*plan.metrics, *plan.curve_metrics)]
    for f in plan.frontiers:
        keys += [m.key for m in (f.x, f.y, *f.also)]
    return tuple(dict.fromkeys([*keys, *(CLAIM_METRICS if plan.claims else ())]))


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
        row = json.loads(utf8_text(line, str(path), n))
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


def line_of(row: dict[str, Any]) -> bytes:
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
                line_of(_row_of(task, key, metrics, commit, fingerprints))
                for task, key, metrics in zip(tasks, pending.keys[start:], rows, strict=False)
            ]
            _append(path, lines)
            bar.update(len(tasks))
