"""``swarm-env leaderboard``: the flags, the checks of the outputs before any episode runs,
and ``main`` (docs/leaderboard.md; the plan, episodes and page are ``training.leaderboard``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.fanout import (
    RAY_ADDRESS_HELP,
    FanOutError,
    TaskError,
    check_mode,
    failure_text,
)
from swarm_env.clitools import CommandError, Parser, check_writable, positive_int
from training.evaluation.harness import (
    SpecFactory,
)
from training.evaluation.specs import (
    PolicyError,
    policy_from_spec,
)
from training.leaderboard.episodes import (
    ModelChanged,
    mend_tail,
    page_metrics,
    pending_episodes,
    read_episodes,
    run_pending,
    spec_fingerprint,
    stale_episodes,
)
from training.leaderboard.frontier import plot_frontier
from training.leaderboard.page import format_page, plot_axis
from training.leaderboard.plan import EPISODES_FILE, Plan, load_plan


# ---- the command ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``swarm-env leaderboard`` (one-line errors, exit status 2)."""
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


def frontier_paths(plan: Plan) -> list[Path]:
    """The frontier plots the command writes, one per ``[[frontier]]``, in ``out``."""
    return [plan.out / f"frontier_{i + 1}_{f.scenario}.png" for i, f in enumerate(plan.frontiers)]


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
    files = [plan.out / EPISODES_FILE, *plot_paths(plan), *frontier_paths(plan)]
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
    frontiers = [
        plot_frontier(plan, f, episodes, p)
        for f, p in zip(plan.frontiers, frontier_paths(plan), strict=True)
    ]
    command = "swarm-env leaderboard " + " ".join(
        ["--config", str(args.config)] + (["--jobs", str(args.jobs)] if args.jobs > 1 else [])
    )
    text = format_page(plan, episodes, command, plots, frontiers)
    plan.page.parent.mkdir(parents=True, exist_ok=True)
    plan.page.write_text(text, encoding="utf-8")
    also = f", {len(frontiers)} frontier plots" if frontiers else ""
    print(f"wrote {plan.page} and {plan.out}/ ({len(plots)} robustness plots{also})")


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
