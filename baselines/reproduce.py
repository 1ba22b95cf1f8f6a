"""``swarm-env reproduce``: the paper's simulations (§5, Figs. 7-11), claim by claim, under
every named reading of the rule controller.

It runs the rule policy on every experiment of §5 and every seed, once per reading of
``baselines.READINGS`` (``--readings`` picks some), then writes, into one output folder,
``reproduction.md`` and ``figures/`` (panels, plots and two videos of the default reading,
and ``reproduction.json``, every episode's summary by reading). The report holds:

- the claims × readings matrix: every §5 claim (``baselines.claims``), holds or fails, under
  every reading, and the readings ranked by the rule of docs/controller.md ("How the
  default reading is chosen");
- per claim, the values per seed under every reading;
- the measures a reader checks (hexatic order, robots with six neighbours, the swarm's
  aspect ratio, the time to re-merge in fig9, close pairs), per reading and seed;
- for each claim that fails under every reading, a short reason;
- the figures of the default reading.

The fig9 episodes last ``FIG9_STEPS`` (3,000) steps, or ``--max-cycles`` if longer, so that
a re-merge behind the moving obstacle has time to happen; the other experiments last
``--max-cycles`` (default 1,000). ``--jobs N`` runs the episodes in N processes: each
episode is determined by its seed, so the report does not depend on N.

The folder follows the rule of every ``swarm-env`` command (``swarm_env.clitools``):
``--out`` (default ``runs/reproduce``) if it is absent or empty, else the next free ``_2``,
``_3`` ... beside it, unless ``--overwrite``. The committed report is regenerated in place
by ``swarm-env reproduce --out docs --overwrite --jobs 2``; it records that command in its
header. So a trial run, or the ``--quick`` smoke test, never replaces the committed report
by accident.
"""

from __future__ import annotations

import argparse
import functools
import shlex
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.claims import (
    CLAIMS,
    LATTICE_S,
    PAPER_CLAIMS,
    SB_NAMES,
    Records,
    Row,
    Standing,
    claim_rows,
    rank_readings,
    reader_measures,
    total_close_pairs,
)
from baselines.commands import env_params
from baselines.lee_chong import DEFAULT_READING, READINGS, LeeChongPolicy
from baselines.plots import plot_neighbor_counts, plot_series, smoothed_swarms_label
from swarm_env.checks import did_you_mean
from swarm_env.clitools import (
    CommandError,
    Parser,
    add_output_arguments,
    check_targets,
    distinct,
    nonnegative_int,
    output_dir,
    positive_int,
)
from swarm_env.episode import EpisodeRecord, run_episode, write_json
from swarm_env.params import FlockingParams

DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_STEPS = 1000
QUICK_STEPS = 300
FIG9_STEPS = 3000
DEFAULT_OUT = Path("runs") / "reproduce"
REPORT = "reproduction.md"
FIGURES = "figures"
FIGURE_FILES = (
    "fig7-n100_panels.png",
    "fig9-n100_panels.png",
    "sb2_panels.png",
    "sb100_panels.png",
    "fig7_n100.gif",
    "fig9_n100.gif",
    "fig8_neighbors_n80_100_120.png",
    "fig7_swarms.png",
    "fig9_neighbors.png",
    "fig9_swarms.png",
    "fig11_neighbors_by_sb.png",
    "fig10_swarms_by_sb.png",
    "reproduction.json",
)
FRAME_EVERY = 10  # a frame per second of the episodes that get panels and videos
WITH_FRAMES = ("fig7-n100", "fig9-n100", "sb2", "sb100")
SB_LABELS = ("SB = 2 d_u", "SB = 3.5 d_u", "SB = 6 d_u", "SB = 100 d_u")

# Why a claim fails under every reading, when it does: the mechanism, as measured in
# docs/reproduction_notes.md. Printed only for a claim that no reading holds.
FAIL_REASONS = {
    "six": (
        "the square starting patch relaxes into triangles locally but is never rebuilt into "
        "a hexagonal lattice: the sector rule keeps two neighbours per robot, and nothing "
        "pulls a robot toward a sixth one"
    ),
    "steady": (
        "robots keep exchanging neighbours at the edge of the swarm after it re-unites, "
        "or the swarm does not re-unite early enough to be judged"
    ),
    "sb_large": (
        "with SB = 100 every robot sees the obstacles from the start and turns toward its own "
        "favourite passageway, so the swarm parts before it reaches them"
    ),
    "fluctuation": (
        "a larger SB makes more robots partition at once, so neighbour counts change more, not less"
    ),
    "merge": (
        "the groups leave the obstacles on parallel tracks farther apart than SB, and the "
        "common drift moves them at the same speed, so none can see the other to rejoin"
    ),
}


# ---- the plan ------------------------------------------------------------------------------
def reproduce_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="swarm-env reproduce",
        description="Rerun the paper's simulations (§5: Figs. 7-11) with the rule policy "
        "under every named reading (baselines.READINGS) and write "
        f"{REPORT} (the claims × readings matrix, the measures a reader checks, the figures "
        f"of the default reading) and {FIGURES}/ into one folder: --out (default "
        f"{DEFAULT_OUT}) if it is absent or empty, else the next free --out_2, _3 ... beside "
        "it; --overwrite writes into --out as it is. The committed report is regenerated by: "
        "swarm-env reproduce --out docs --overwrite --jobs 2.",
    )
    p.add_argument(
        "--seeds",
        type=nonnegative_int,
        nargs="+",
        default=None,
        help=f"default: {' '.join(map(str, DEFAULT_SEEDS))} (--quick: 0)",
    )
    p.add_argument(
        "--max-cycles",
        type=positive_int,
        default=None,
        help=f"steps per episode (default {DEFAULT_STEPS}; --quick: {QUICK_STEPS}); fig9 "
        f"runs max(this, {FIG9_STEPS}) steps, or this under --quick",
    )
    p.add_argument(
        "--readings",
        nargs="+",
        default=None,
        metavar="NAME",
        help=f"readings of the rule controller to run (default: all of {', '.join(READINGS)}; "
        f"--quick: {DEFAULT_READING}); {DEFAULT_READING!r} is always run, for the figures",
    )
    p.add_argument(
        "--jobs", type=positive_int, default=1, help="episodes run in this many processes"
    )
    add_output_arguments(p, str(DEFAULT_OUT))
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"a smoke test: one seed, the default reading, {QUICK_STEPS} steps unless "
        "--max-cycles",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@dataclass(frozen=True)
class Job:
    """One episode of the reproduction: its reading, experiment, env and seed."""

    reading: str
    name: str
    env_kwargs: dict[str, Any]
    seed: int
    frames: bool


@dataclass(frozen=True)
class ReproducePlan:
    """A validated ``swarm-env reproduce``: its episodes and where the report goes."""

    seeds: tuple[int, ...]
    steps: int
    fig9_steps: int
    readings: tuple[str, ...]
    dt: float
    out: Path
    command: str  # the command line that writes this report, for its header
    jobs: tuple[Job, ...]
    n_jobs: int
    progress: bool

    @property
    def figdir(self) -> Path:
        return self.out / FIGURES


def _readings(names: Sequence[str] | None, quick: bool) -> tuple[str, ...]:
    """The readings to run, the default first; ``CommandError`` for an unknown name."""
    if names is None:
        return (
            (DEFAULT_READING,)
            if quick
            else (DEFAULT_READING, *[r for r in READINGS if r != DEFAULT_READING])
        )
    for name in names:
        if name not in READINGS:
            raise CommandError(
                f"--readings: unknown reading {name!r}{did_you_mean(name, READINGS)}; the "
                f"readings are {', '.join(READINGS)}"
            )
    chosen = distinct(names, "--readings")
    return (DEFAULT_READING, *[r for r in chosen if r != DEFAULT_READING])


def plan_reproduce(args: argparse.Namespace) -> ReproducePlan:
    """Check every input and the output folder, before any work; ``CommandError`` if bad."""
    if args.quick and args.seeds is not None and len(args.seeds) > 1:
        raise CommandError(f"--quick runs one seed; got --seeds {' '.join(map(str, args.seeds))}")
    seeds = tuple(distinct(args.seeds or ((0,) if args.quick else DEFAULT_SEEDS), "--seeds"))
    steps = args.max_cycles or (QUICK_STEPS if args.quick else DEFAULT_STEPS)
    fig9_steps = steps if args.quick else max(steps, FIG9_STEPS)
    dt = FlockingParams().dt
    min_steps = round(LATTICE_S / dt) + 1
    if steps < min_steps:
        raise CommandError(
            f"--max-cycles {steps}: the claims are measured after t = {LATTICE_S:g} s, so an "
            f"episode needs at least {min_steps} steps"
        )
    readings = _readings(args.readings, args.quick)
    jobs = tuple(experiment_jobs(seeds, steps, fig9_steps, readings))
    for job in jobs:
        env_params(job.env_kwargs, f"experiment {job.name}")  # e.g. an env bound on max_cycles
    out = output_dir(args.out or DEFAULT_OUT, overwrite=args.overwrite)
    check_targets(out, [REPORT], [FIGURES])
    check_targets(out / FIGURES, FIGURE_FILES)
    return ReproducePlan(
        seeds=seeds,
        steps=steps,
        fig9_steps=fig9_steps,
        readings=readings,
        dt=dt,
        out=out,
        command=report_command(args),
        jobs=jobs,
        n_jobs=args.jobs,
        progress=not args.no_progress,
    )


def report_command(args: argparse.Namespace) -> str:
    """The command line that writes this report (``--no-progress`` left out)."""
    words = ["swarm-env", "reproduce"]
    if args.quick:
        words.append("--quick")
    if args.seeds is not None and list(args.seeds) != list((0,) if args.quick else DEFAULT_SEEDS):
        words += ["--seeds", *map(str, args.seeds)]
    if args.max_cycles is not None:
        words += ["--max-cycles", str(args.max_cycles)]
    if args.readings is not None:
        words += ["--readings", *args.readings]
    if args.out is not None:
        words += ["--out", str(args.out)]
    if args.overwrite:
        words.append("--overwrite")
    if args.jobs != 1:
        words += ["--jobs", str(args.jobs)]
    return shlex.join(words)


def experiments(steps: int, fig9_steps: int) -> list[tuple[str, dict[str, Any]]]:
    """Every experiment of §5 (fig7 with 80/100/120 robots, fig9, fig7 at four SBs) and the
    open field, as (name, env keywords)."""
    out: list[tuple[str, dict[str, Any]]] = [
        (f"fig7-n{n}", {"scenario": "fig7", "n_robots": n, "max_cycles": steps})
        for n in (80, 100, 120)
    ]
    out.append(("fig9-n100", {"scenario": "fig9", "n_robots": 100, "max_cycles": fig9_steps}))
    out += [
        (
            f"sb{sb:g}",
            {"scenario": "fig7", "n_robots": 100, "sensing_radius": sb, "max_cycles": steps},
        )
        for sb in (2.0, 3.5, 6.0, 100.0)
    ]
    out.append(("open-n100", {"scenario": "open", "n_robots": 100, "max_cycles": steps}))
    return out


def experiment_jobs(
    seeds: Sequence[int], steps: int, fig9_steps: int, readings: Sequence[str]
) -> list[Job]:
    """Every episode: each reading × experiment × seed; frames for the first seed of the
    default reading's experiments that get panels."""
    return [
        Job(
            reading,
            name,
            kw,
            s,
            reading == DEFAULT_READING and s == seeds[0] and name in WITH_FRAMES,
        )
        for reading in readings
        for name, kw in experiments(steps, fig9_steps)
        for s in seeds
    ]


# ---- the work ------------------------------------------------------------------------------
def run_job(job: Job) -> tuple[EpisodeRecord, list[np.ndarray]]:
    """One episode of the rule policy under ``job.reading``, and its frames if it has any."""
    policy = functools.partial(LeeChongPolicy, reading=job.reading)
    return run_episode(
        job.env_kwargs, job.seed, policy, frame_every=FRAME_EVERY if job.frames else 0
    )


def run_jobs(
    jobs: Sequence[Job], n_jobs: int, progress: bool
) -> tuple[dict[str, dict[str, list[EpisodeRecord]]], dict[str, list[np.ndarray]]]:
    """Every job's record (by reading, then experiment, in seed order) and the frames of
    those with frames (by experiment), in ``n_jobs`` processes."""
    from tqdm import tqdm

    records: dict[str, dict[str, list[EpisodeRecord]]] = {}
    frames_of: dict[str, list[np.ndarray]] = {}
    bar = tqdm(total=len(jobs), desc="paper experiments", unit="episode", disable=not progress)
    pool: ProcessPoolExecutor | None = None
    try:
        if n_jobs == 1 or len(jobs) <= 1:
            results: Iterator[tuple[EpisodeRecord, list[np.ndarray]]] = map(run_job, jobs)
        else:
            # No more processes than episodes: the others would only start and idle.
            pool = ProcessPoolExecutor(max_workers=min(n_jobs, len(jobs)))
            results = pool.map(run_job, jobs)  # in job order
        for job, (rec, frames) in zip(jobs, results):
            records.setdefault(job.reading, {}).setdefault(job.name, []).append(rec)
            if job.frames:
                frames_of[job.name] = frames
            bar.update(1)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return records, frames_of


def montage(frames: Sequence[np.ndarray], path: Path, columns: int = 3) -> Path:
    """Frames side by side in a grid (like the panels (a)-(f) of the paper's Fig. 7)."""
    import imageio.v3 as iio

    h, w, _ = frames[0].shape
    rows = -(-len(frames) // columns)
    grid = np.full((rows * h, columns * w, 3), 255, dtype=np.uint8)
    for k, f in enumerate(frames):
        r, c = divmod(k, columns)
        grid[r * h : (r + 1) * h, c * w : (c + 1) * w] = f
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, grid)
    return path


def panel_frames(frames: Sequence[np.ndarray], n: int = 6) -> list[np.ndarray]:
    """``n`` frames evenly spaced over an episode."""
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    return [frames[i] for i in idx]


def write_figures(
    records: dict[str, list[EpisodeRecord]],
    frames_of: dict[str, list[np.ndarray]],
    figdir: Path,
    seed: int,
) -> dict[str, Path]:
    """The panels, videos and plots of the first seed's episodes; their paths by key."""
    from swarm_env.render import save_video

    figures: dict[str, Path] = {}
    for name, frames in frames_of.items():
        figures[f"{name}-panels"] = montage(panel_frames(frames), figdir / f"{name}_panels.png")
    save_video(frames_of["fig7-n100"], figdir / "fig7_n100.gif", fps=10)
    save_video(frames_of["fig9-n100"], figdir / "fig9_n100.gif", fps=10)
    first = {name: recs[0] for name, recs in records.items()}
    by_n = [first["fig7-n80"], first["fig7-n100"], first["fig7-n120"]]
    n_labels = ["N = 80", "N = 100", "N = 120"]
    by_sb = [first[n] for n in SB_NAMES]
    swarms = ("n_components", "number of swarms")
    # Raw counts thin, the counts through the hysteresis bold (the ones the claims read).
    smoothed = {
        "smoothed": "n_components_smoothed",
        "smoothed_label": smoothed_swarms_label(first["fig7-n100"].dt),
    }
    figures["fig8"] = plot_neighbor_counts(
        by_n,
        figdir / "fig8_neighbors_n80_100_120.png",
        f"Fig. 8: neighbours at d_u in fig7 (seed {seed})",
        labels=n_labels,
    )
    figures["fig7-swarms"] = plot_series(
        by_n,
        *swarms,
        figdir / "fig7_swarms.png",
        "Fig. 7: number of swarms over time",
        n_labels,
        **smoothed,
    )
    figures["fig9"] = plot_neighbor_counts(
        [first["fig9-n100"]],
        figdir / "fig9_neighbors.png",
        f"Fig. 9: moving obstacle, N = 100 (seed {seed})",
    )
    figures["fig9-swarms"] = plot_series(
        [first["fig9-n100"]],
        *swarms,
        figdir / "fig9_swarms.png",
        "Fig. 9: number of swarms over time",
        labels=["N = 100"],
        **smoothed,
    )
    figures["fig11"] = plot_neighbor_counts(
        by_sb,
        figdir / "fig11_neighbors_by_sb.png",
        f"Fig. 11: neighbours at d_u by sensing boundary (seed {seed})",
        labels=SB_LABELS,
    )
    figures["fig10-swarms"] = plot_series(
        by_sb,
        *swarms,
        figdir / "fig10_swarms_by_sb.png",
        "Fig. 10: number of swarms by SB",
        SB_LABELS,
        **smoothed,
    )
    return figures


# ---- the report ----------------------------------------------------------------------------
def _cell(holds: bool) -> str:
    return "**yes**" if holds else "no"


def matrix_table(rows: dict[str, list[Row]], standings: Sequence[Standing]) -> str:
    """Claims down, readings across (in ranking order): holds or not."""
    order = [s.reading for s in standings]
    out = [
        "| claim | " + " | ".join(f"`{r}`" for r in order) + " |",
        "|---|" + "---|" * len(order),
    ]
    for i in range(len(CLAIMS)):
        key = rows[order[0]][i].key
        out.append(f"| {key} | " + " | ".join(_cell(rows[r][i].holds) for r in order) + " |")
    out.append(
        "| **claims held** | " + " | ".join(f"**{s.claims_held}**" for s in standings) + " |"
    )
    out.append(
        "| close pair-steps after 10 s | "
        + " | ".join(f"{s.close_pairs:,}" for s in standings)
        + " |"
    )
    return "\n".join(out)


def claim_tables(rows: dict[str, list[Row]], order: Sequence[str]) -> list[str]:
    """Per claim: the paper's sentence, what was measured, and one row per reading."""
    lines: list[str] = []
    for i in range(len(CLAIMS)):
        first = rows[order[0]][i]
        lines += [
            f"### {first.key}",
            "",
            f"{PAPER_CLAIMS[first.key]}. Measured: {first.what}.",
            "",
            "| reading | values (per seed) | holds? |",
            "|---|---|---|",
        ]
        lines += [f"| `{r}` | {rows[r][i].values} | {_cell(rows[r][i].holds)} |" for r in order]
        lines.append("")
    return lines


def measures_table(records: Mapping[str, Records], order: Sequence[str]) -> list[str]:
    """The measures a reader checks: one row per measure, one column per reading."""
    measures = {r: reader_measures(records[r]) for r in order}
    first = measures[order[0]]
    lines = [
        "| measure (per seed) | " + " | ".join(f"`{r}`" for r in order) + " |",
        "|---|" + "---|" * len(order),
    ]
    for i, m in enumerate(first):
        lines.append(f"| {m.what} | " + " | ".join(measures[r][i].text() for r in order) + " |")
    return lines


def failing_everywhere(rows: dict[str, list[Row]]) -> list[str]:
    """The claims that no reading holds, in ``CLAIMS`` order."""
    keys = [row.key for row in next(iter(rows.values()))]
    return [k for i, k in enumerate(keys) if not any(rs[i].holds for rs in rows.values())]


def _report_intro(plan: ReproducePlan) -> list[str]:
    return [
        "# Reproduction of the paper's simulations (Lee & Chong 2008, §5)",
        "",
        f"Written by `{plan.command}`: the rule policy `baselines.LeeChongPolicy` under each "
        f"named reading of `baselines.READINGS` ({', '.join(f'`{r}`' for r in plan.readings)};"
        ' docs/controller.md, "Named readings"), '
        f"{plan.steps} steps = {plan.steps * plan.dt:g} s per episode ({plan.fig9_steps} "
        f"steps for fig9), seeds {list(plan.seeds)}. Nothing here is edited by hand: rerun "
        "the command to regenerate it. The paper's figures are not in its text; the text "
        "describes what they show, and that is what is measured. A claim that does not hold "
        "is reported as such: the world was not tuned to the story.",
        "",
        "Scenarios: `fig7` (static obstacles), `fig9` (one patrolling obstacle), `open` (no "
        "obstacle), see docs/environment.md. For Figs. 10-11 the paper's goal lies to the "
        "right; we use `fig7` (goal up) with SB = 2, 3.5, 6 and 100 d_u: the world has no "
        "preferred direction (tested), so this changes nothing but the picture's orientation. "
        "Swarm counts are debounced: a change counts once it has lasted 1 s "
        "(`swarm_env.metrics.SPLIT_HOLD_STEPS`), so link flicker is not read as a split.",
        "",
    ]


def _report_matrix(
    plan: ReproducePlan, rows: dict[str, list[Row]], standings: Sequence[Standing]
) -> list[str]:
    best = standings[0]
    verdict = (
        f"By that rule `{best.reading}` ranks first ({best.claims_held} claims held, "
        f"{best.close_pairs:,} close pair-steps)"
    )
    if best.reading == DEFAULT_READING:
        verdict += ", and it is the package's default reading."
    else:
        verdict += (
            f"; the package's default reading is `{DEFAULT_READING}`, so the default is not "
            "the one this rule picks from these runs."
        )
    return [
        "## Claims × readings",
        "",
        "A claim holds for a reading when it holds for every seed. Readings are ranked by the "
        'rule stated in docs/controller.md ("How the default reading is chosen") before '
        "these runs: most claims held, then fewest close pair-steps after 10 s (robot pairs "
        "under the safety distance, summed over steps, experiments and seeds), then the "
        "former default.",
        "",
        matrix_table(rows, standings),
        "",
        verdict,
        "",
    ]


def _report_failures(rows: dict[str, list[Row]]) -> list[str]:
    failing = failing_everywhere(rows)
    if not failing:
        return ["Every claim holds under at least one reading.", ""]
    lines = ["## Claims that fail under every reading", ""]
    for key in failing:
        reason = FAIL_REASONS.get(key, "no mechanism written down yet: see the values above")
        lines.append(f"- **{key}**: {reason}.")
    lines += [
        "",
        "These reasons are written by hand from the runs "
        "([reproduction_notes.md](reproduction_notes.md)); the values above are the "
        "command's.",
        "",
    ]
    return lines


def _report_figures(plan: ReproducePlan, figures: dict[str, Path]) -> list[str]:
    def image(alt: str, key: str) -> list[str]:
        return [f"![{alt}]({figures[key].relative_to(plan.out)})", ""]

    return [
        f"## Figures (reading `{DEFAULT_READING}`)",
        "",
        f"Fig. 7, N = 100 (seed {plan.seeds[0]}), six moments of the episode (robots coloured "
        "by behaviour: blue maintenance, orange partition, green unification, red isolated):",
        "",
        *image("fig7 panels", "fig7-n100-panels"),
        *image("Fig. 8", "fig8"),
        *image("swarms", "fig7-swarms"),
        "Fig. 9, the moving obstacle:",
        "",
        *image("fig9 panels", "fig9-n100-panels"),
        *image("fig9", "fig9"),
        *image("fig9 swarms", "fig9-swarms"),
        "Figs. 10-11, the sensing boundary SB:",
        "",
        *image("SB = 2", "sb2-panels"),
        *image("SB = 100", "sb100-panels"),
        *image("Fig. 10 swarms", "fig10-swarms"),
        *image("Fig. 11", "fig11"),
        f"Videos: `{FIGURES}/fig7_n100.gif`, `{FIGURES}/fig9_n100.gif`. Per-episode summaries "
        f"by reading: `{FIGURES}/reproduction.json`.",
        "",
    ]


def reproduction_markdown(
    plan: ReproducePlan,
    records: Mapping[str, Records],
    rows: dict[str, list[Row]],
    standings: Sequence[Standing],
    figures: dict[str, Path],
) -> str:
    """The report: how it was made, the matrix, the claims per seed, the measures, the
    failures, the figures."""
    order = [s.reading for s in standings]
    lines = [
        *_report_intro(plan),
        *_report_matrix(plan, rows, standings),
        "## The claims, per seed",
        "",
        *claim_tables(rows, order),
        "## The measures a reader checks",
        "",
        "Hexatic order: mean |ψ6| over robots with at least 3 neighbours within 1.2 d_u; six "
        "neighbours: at d_u (±10 %); aspect ratio: of the largest swarm's principal axes; "
        "definitions in `swarm_env.metrics`. 'never': no re-merge within the episode.",
        "",
        *measures_table(records, order),
        "",
        *_report_failures(rows),
        "Why the claims fail, and what else the runs show: "
        "[reproduction_notes.md](reproduction_notes.md) (written by hand from these runs).",
        "",
        *_report_figures(plan, figures),
    ]
    return "\n".join(lines)


def reproduce_main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env reproduce``: plan (all checks), run every episode, write, print."""
    plan = plan_reproduce(reproduce_parser().parse_args(argv))
    records, frames_of = run_jobs(plan.jobs, plan.n_jobs, plan.progress)
    figures = write_figures(records[DEFAULT_READING], frames_of, plan.figdir, plan.seeds[0])
    summaries = {
        reading: {name: [r.summary() for r in recs] for name, recs in by_name.items()}
        for reading, by_name in records.items()
    }
    write_json(plan.figdir / "reproduction.json", summaries)
    rows = {reading: claim_rows(recs) for reading, recs in records.items()}
    close = {reading: total_close_pairs(recs) for reading, recs in records.items()}
    standings = rank_readings(rows, close, DEFAULT_READING)
    text = reproduction_markdown(plan, records, rows, standings, figures)
    (plan.out / REPORT).write_text(text)
    print(matrix_table(rows, standings))
    print(f"\nwrote {plan.out / REPORT} and {plan.figdir}/")
    return 0
