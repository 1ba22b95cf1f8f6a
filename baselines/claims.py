"""The paper's §5 claims, and the measures a reader checks, as functions of episode records.

``swarm-env reproduce`` (``baselines.reproduce``) runs every experiment of §5 under every
named reading of the rule controller (``baselines.READINGS``) and hands this module the
records of one reading at a time: ``Records`` maps an experiment name (``"fig7-n100"``,
``"fig9-n100"``, ``"sb100"`` ...) to its episodes, one per seed, in seed order.

- ``CLAIMS``: one function per claim of ``PAPER_CLAIMS``, each returning a ``Row`` (what was
  measured, the values per seed, holds or not). A claim holds for a reading when it holds
  for every seed. The threshold of each is stated in its row's text: the plainest reading of
  the paper's sentence.
- ``MEASURES``: the quantities a reader of the paper checks beside the claims (hexatic
  order, robots with six neighbours, the shape of the swarm, the time to re-merge in fig9,
  close pairs), each a ``Measure`` with one value per seed.
- ``rank_readings``: the rule that picks the default reading (docs/controller.md, "How the
  default reading is chosen"), applied to the results.

Swarm counts are read from the debounced series (``EpisodeRecord.n_components_smoothed``:
a change counts once it has lasted ``swarm_env.metrics.SPLIT_HOLD_STEPS`` steps), so that
link flicker of one or two steps is not read as a split.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.episode import EpisodeRecord, last_or_nan

Records = Mapping[str, Sequence[EpisodeRecord]]

# The paper's lattice forms "during the first 10 sec."; the claims about splits and
# fluctuation are read from then on, so an episode must last longer than that.
LATTICE_S = 10.0
# Fig. 8: "from 10 sec. to 40 sec., the number of robots accompanied by 6 neighboring
# robots decreased".
SIX_UNTIL_S = 40.0
# A swarm count that has settled after unification must hold this long to be judged.
STEADY_MIN_S = 10.0
# "No changes in the number of neighboring robots at d_u": no bin of the neighbour histogram
# moves by more than this share of the robots after unification.
STEADY_SHARE = 0.05
SB_NAMES = ("sb2", "sb3.5", "sb6", "sb100")

PAPER_CLAIMS = {
    "lattice": (
        '§5, Fig. 8: "during the first 10 sec., each robot generated an equilateral triangle '
        "of a side length of d_u with their neighbors, which resulted in a significant "
        'increase of the number of neighbors at a distance of d_u"'
    ),
    "six": (
        '§5, Fig. 8: "from 10 sec. to 40 sec., the number of robots accompanied by 6 '
        'neighboring robots decreased"'
    ),
    "split": (
        '§5, Fig. 7(b): "some of the robots detect an obstacle that forces the swarm split '
        'into two groups"'
    ),
    "merge": ('§5, Fig. 8: "the multiple groups were re-united ... maintaining a single swarm"'),
    "steady": (
        '§5, Fig. 8: "after the unification period, there were no changes in the number of '
        'neighboring robots at d_u"'
    ),
    "pass": '§5, Fig. 7(f): "the robots successfully pass through the obstacles"',
    "scale": (
        '§5: "the proposed algorithm is scalable" (Fig. 8 with 80, 100 and 120 robots over '
        "the same environment)"
    ),
    "fig9": (
        '§5, Fig. 9: "Due to one continuously moving obstacle, two swarms traded robots '
        'with each other"'
    ),
    "sb_small": (
        '§5, Fig. 10(a), SB = 2 d_u: "only the leading edge of the swarm detected the '
        'obstacles ... Other robots were split into three swarms"'
    ),
    "sb_large": (
        '§5, Fig. 10(d), SB = 100 d_u: "a single swarm was maintained, since all the robots '
        'were able to observe the obstacles from a long distance"'
    ),
    "fluctuation": (
        '§5, Fig. 11: "The larger SB has each robot, the less fluctuation occurs in the '
        'number of neighbor robots at d_u"'
    ),
}


@dataclass(frozen=True)
class Row:
    """One claim under one reading: what was measured, the values, whether it holds."""

    key: str
    what: str
    values: str
    holds: bool
    why: str = ""
    """Which condition failed, from the values (made empty when the claim holds)."""

    def __post_init__(self) -> None:
        if self.holds:
            object.__setattr__(self, "why", "")


# ---- series helpers ------------------------------------------------------------------------
def times(rec: EpisodeRecord) -> np.ndarray:
    """The recorded times in seconds."""
    return np.asarray(rec.t, dtype=float) * rec.dt


def swarms(rec: EpisodeRecord) -> np.ndarray:
    """The debounced swarm count at each recorded step."""
    return np.asarray(rec.n_components_smoothed, dtype=np.int64)


def at_time(rec: EpisodeRecord, series: Sequence[Any], seconds: float) -> Any:
    """``series`` at the first record at or after ``seconds`` (the last if none)."""
    i = int(np.searchsorted(times(rec), seconds - 1e-9))
    return series[min(i, len(rec.t) - 1)]


def max_swarms_after(rec: EpisodeRecord, seconds: float = LATTICE_S) -> int:
    """The largest debounced number of swarms from ``seconds`` on."""
    keep = times(rec) >= seconds - 1e-9
    counts = swarms(rec)[keep]
    return int(counts.max()) if len(counts) else 0


def final_swarms(rec: EpisodeRecord) -> int:
    """The debounced number of swarms at the end."""
    return int(swarms(rec)[-1])


def fluctuation(rec: EpisodeRecord, after_s: float = LATTICE_S) -> float:
    """Fluctuation of the neighbour counts (Fig. 11): the mean over k = 0..6 of the standard
    deviation over time (t >= ``after_s``, once the lattice has formed) of the number of
    robots with k neighbours at d_u, divided by N."""
    hist = np.asarray(rec.neighbor_histogram, dtype=float)
    keep = times(rec) >= after_s - 1e-9
    return float(hist[keep].std(axis=0).mean() / rec.n_robots)


def unified_since(rec: EpisodeRecord, after_s: float = LATTICE_S) -> float | None:
    """The time (s) from which the debounced count is 1 to the end, once the swarm has
    split after ``after_s``; None if it never splits then, or does not end as one swarm."""
    t, count = times(rec), swarms(rec)
    late = t >= after_s - 1e-9
    if count[-1] != 1 or not (count[late] >= 2).any():
        return None
    last_split = int(np.flatnonzero(count >= 2)[-1])
    return float(t[last_split + 1])


def remerge_time(rec: EpisodeRecord, after_s: float = LATTICE_S) -> float | None:
    """The first time (s) after ``after_s`` at which the debounced count returns to 1 after
    having been 2 or more then; None if it does not within the episode."""
    t, count = times(rec), swarms(rec)
    late = np.flatnonzero(t >= after_s - 1e-9)
    split = late[count[late] >= 2]
    if not len(split):
        return None
    back = late[(late > split[0]) & (count[late] == 1)]
    return float(t[back[0]]) if len(back) else None


def histogram_drift(rec: EpisodeRecord, since_s: float) -> float:
    """The largest move of any bin of the neighbour histogram over t >= ``since_s``, as a
    share of the robots: max over k of (max − min of the count with k neighbours) / N."""
    hist = np.asarray(rec.neighbor_histogram, dtype=float)[times(rec) >= since_s - 1e-9]
    return float((hist.max(axis=0) - hist.min(axis=0)).max() / rec.n_robots)


def close_pair_steps(rec: EpisodeRecord, after_s: float = LATTICE_S) -> int:
    """Pair-steps under the safety distance from ``after_s`` on: the sum over recorded steps
    of the number of robot pairs closer than the safety distance."""
    keep = times(rec) >= after_s - 1e-9
    return int(np.asarray(rec.close_pairs, dtype=np.int64)[keep].sum())


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values))


def _text(values: Sequence[Any], fmt: str = "{:.3g}") -> str:
    return ", ".join(fmt.format(v) if isinstance(v, float) else str(v) for v in values)


# ---- the claims ----------------------------------------------------------------------------
def claim_lattice(records: Records) -> Row:
    """The ``Row`` of the ``lattice`` claim (Fig. 8): holds if the mean neighbours at d_u
    gain more than 1 from t = 0 to t = 10 s in every seed of fig7, N = 100."""
    recs = records["fig7-n100"]
    gain = [at_time(r, r.mean_neighbors_at_du, LATTICE_S) - r.mean_neighbors_at_du[0] for r in recs]
    what = (
        "gain in mean neighbours at d_u from t = 0 to t = 10 s "
        "(fig7, N = 100; holds if > 1 for every seed)"
    )
    worst = int(np.argmin(gain))
    why = f"the gain is {gain[worst]:.2f} in seed {recs[worst].seed}"
    return Row("lattice", what, _text(gain), min(gain) > 1.0, why)


def claim_six(records: Records) -> Row:
    """The ``Row`` of the ``six`` claim (Fig. 8): holds if at 10 s at least a tenth of the
    robots have 6 neighbours at d_u and fewer do at 40 s, in every seed of fig7, N = 100."""
    recs = records["fig7-n100"]
    what = (
        "robots with exactly 6 neighbours at d_u at t = 10 s → 40 s (fig7, N = 100; holds if "
        "at 10 s at least a tenth of the robots have 6 and fewer do at 40 s)"
    )
    if any(times(r)[-1] < SIX_UNTIL_S - 1e-9 for r in recs):
        short = f"episodes end before {SIX_UNTIL_S:g} s"
        return Row("six", what, short, False, short)
    pairs = [
        (int(at_time(r, r.six_neighbors, LATTICE_S)), int(at_time(r, r.six_neighbors, SIX_UNTIL_S)))
        for r in recs
    ]
    few = [f"{a} in seed {r.seed}" for (a, _), r in zip(pairs, recs) if a < 0.1 * r.n_robots]
    flat = [f"{a} → {b} in seed {r.seed}" for (a, b), r in zip(pairs, recs) if b >= a]
    why = "; ".join(
        ([f"fewer than a tenth have 6 at 10 s ({', '.join(few)})"] if few else [])
        + ([f"no fall by 40 s ({', '.join(flat)})"] if flat else [])
    )
    return Row("six", what, _text([f"{a} → {b}" for a, b in pairs]), not why, why)


def claim_split(records: Records) -> Row:
    """The ``Row`` of the ``split`` claim (Fig. 7(b)): holds if there are two or more swarms
    after t = 10 s in every seed of fig7, N = 100."""
    split = [max_swarms_after(r) for r in records["fig7-n100"]]
    what = "largest number of swarms after t = 10 s (fig7, N = 100; holds if ≥ 2)"
    why = f"at most {min(split)} swarm(s) after 10 s in some seed"
    return Row("split", what, _text(split), min(split) >= 2, why)


def claim_merge(records: Records) -> Row:
    """The ``Row`` of the ``merge`` claim (Fig. 8): holds if every seed of fig7, N = 100 ends
    as one swarm."""
    final = [final_swarms(r) for r in records["fig7-n100"]]
    what = "number of swarms at the end (fig7, N = 100; holds if 1)"
    why = f"ends as {max(final)} swarms in some seed"
    return Row("merge", what, _text(final), max(final) == 1, why)


def claim_steady(records: Records) -> Row:
    """The ``Row`` of the ``steady`` claim (Fig. 8): holds if, in every seed of fig7,
    N = 100, the swarm is one again at least ``STEADY_MIN_S`` before the end and no bin of the
    neighbour histogram then moves by more than ``STEADY_SHARE`` of N (``histogram_drift``)."""
    recs = records["fig7-n100"]
    texts, failed = [], []
    for r in recs:
        since = unified_since(r)
        end = float(times(r)[-1])
        if since is None or end - since < STEADY_MIN_S:
            if since is not None:
                texts.append(f"re-united at {since:.0f} s")
            elif final_swarms(r) != 1:
                texts.append(f"ends as {final_swarms(r)} swarms")
            else:
                texts.append("no split after 10 s")
            failed.append(f"seed {r.seed}: {texts[-1]}")
            continue
        drift = histogram_drift(r, since + 1.0)
        texts.append(f"from {since:.0f} s: {drift:.2f}")
        if drift > STEADY_SHARE:
            failed.append(f"seed {r.seed}: a bin moves by {drift:.2f} of N")
    what = (
        "after the swarm is one again (fig7, N = 100): the largest move of any bin of the "
        "neighbour histogram, as a share of N, from 1 s after the last split ends (holds if "
        f"it re-unites at least {STEADY_MIN_S:g} s before the end and the move is ≤ "
        f"{STEADY_SHARE:g})"
    )
    return Row("steady", what, "; ".join(texts), not failed, "; ".join(failed))


def claim_pass(records: Records) -> Row:
    """The ``Row`` of the ``pass`` claim (Fig. 7(f)): holds if at least 0.9 of the robots are
    past the goal line at the end and no robot is ever inside an obstacle (fig7, N = 100)."""
    recs = records["fig7-n100"]
    arrived = [r.arrival_fraction[-1] for r in recs]
    inside = [r.inside_obstacle for r in recs]
    what = (
        "fraction of robots past the goal line at the end, and robot-steps inside an "
        "obstacle (holds if ≥ 0.9 and no robot ever inside an obstacle)"
    )
    text = ", ".join(f"{a:.3g} (inside {k})" for a, k in zip(arrived, inside))
    why = "; ".join(
        ([f"only {min(arrived):.2f} arrive in some seed"] if min(arrived) < 0.9 else [])
        + ([f"{sum(inside)} robot-steps inside an obstacle"] if sum(inside) else [])
    )
    return Row("pass", what, text, not why, why)


def claim_scale(records: Records) -> Row:
    """The ``Row`` of the ``scale`` claim (§5): holds if fig7 with 80, 100 and 120 robots
    arrives (≥ 0.9) as one swarm in every seed."""
    texts, failed = [], []
    for n in (80, 100, 120):
        recs = records[f"fig7-n{n}"]
        arr = [r.arrival_fraction[-1] for r in recs]
        final = [final_swarms(r) for r in recs]
        if min(arr) < 0.9 or max(final) != 1:
            failed.append(f"N={n}: worst arrival {min(arr):.2f}, most final swarms {max(final)}")
        texts.append(
            f"N={n}: arrived {_mean(arr):.2f}, final swarms {_mean(final):.1f}, final mean "
            f"neighbours {_mean([r.mean_neighbors_at_du[-1] for r in recs]):.2f}"
        )
    what = (
        "fig7 with 80 / 100 / 120 robots, means over seeds (holds if every "
        "run arrives (≥ 0.9) as one swarm)"
    )
    return Row("scale", what, "; ".join(texts), not failed, "; ".join(failed))


def claim_fig9(records: Records) -> Row:
    """The ``Row`` of the ``fig9`` claim (Fig. 9): holds if the swarm splits (two or more
    swarms after t = 10 s) and at least 0.9 of the robots arrive, in every seed."""
    recs = records["fig9-n100"]
    traded = [
        f"max {max_swarms_after(r)}, end {final_swarms(r)}, arrived {r.arrival_fraction[-1]:.2f}"
        for r in recs
    ]
    what = (
        "fig9: largest number of swarms after 10 s, swarms and arrival at "
        "the end (holds if it splits (≥ 2) and ≥ 0.9 arrive)"
    )
    failed = [
        f"seed {r.seed}: "
        + ("no split" if max_swarms_after(r) < 2 else "arrival")
        + f" (max {max_swarms_after(r)}, arrived {r.arrival_fraction[-1]:.2f})"
        for r in recs
        if max_swarms_after(r) < 2 or r.arrival_fraction[-1] < 0.9
    ]
    return Row("fig9", what, "; ".join(traded), not failed, "; ".join(failed))


def claim_sb_small(records: Records) -> Row:
    """The ``Row`` of the ``sb_small`` claim (Fig. 10(a)): holds if with SB = 2 d_u there are
    three or more swarms after t = 10 s in every seed."""
    small = [max_swarms_after(r) for r in records["sb2"]]
    what = "SB = 2: largest number of swarms after t = 10 s (holds if ≥ 3)"
    why = f"at most {min(small)} swarm(s) after 10 s in some seed"
    return Row("sb_small", what, _text(small), min(small) >= 3, why)


def claim_sb_large(records: Records) -> Row:
    """The ``Row`` of the ``sb_large`` claim (Fig. 10(d)): holds if with SB = 100 d_u there
    is never more than one swarm after t = 10 s, in any seed."""
    large = [max_swarms_after(r) for r in records["sb100"]]
    what = "SB = 100: largest number of swarms after t = 10 s (holds if 1)"
    why = f"up to {max(large)} swarms after 10 s"
    return Row("sb_large", what, _text(large), max(large) == 1, why)


def claim_fluctuation(records: Records) -> Row:
    """The ``Row`` of the ``fluctuation`` claim (Fig. 11): holds if the ``fluctuation``,
    averaged over seeds, falls from SB = 2 to 3.5, 6 and 100 d_u."""
    fl = [_mean([fluctuation(r) for r in records[n]]) for n in SB_NAMES]
    what = (
        "fluctuation of the k-neighbour counts (std over t ≥ 10 s / N, "
        "mean over k and seeds) for SB = 2 / 3.5 / 6 / 100 (holds if it falls "
        "with SB)"
    )
    rises = [
        f"{SB_NAMES[i]} → {SB_NAMES[i + 1]}"
        for i, (a, b) in enumerate(itertools.pairwise(fl))
        if not a > b
    ]
    why = f"it does not fall from {', '.join(rises)}"
    return Row("fluctuation", what, _text(fl, "{:.4f}"), not rises, why)


CLAIMS: tuple[Callable[[Records], Row], ...] = (
    claim_lattice,
    claim_six,
    claim_split,
    claim_merge,
    claim_steady,
    claim_pass,
    claim_scale,
    claim_fig9,
    claim_sb_small,
    claim_sb_large,
    claim_fluctuation,
)
"""One function per claim of ``PAPER_CLAIMS``, in the table's order."""


def claim_rows(records: Records) -> list[Row]:
    """Every claim under one reading, in ``CLAIMS`` order."""
    return [claim(records) for claim in CLAIMS]


# ---- the measures a reader checks ----------------------------------------------------------
@dataclass(frozen=True)
class Measure:
    """A quantity a reader checks, per seed, and how it was read."""

    key: str
    what: str
    values: tuple[Any, ...]

    def text(self) -> str:
        """The values per seed as one line: floats to two decimals, ``never`` for None."""
        return _text(
            ["never" if v is None else v for v in self.values],
            "{:.2f}",
        )


def _per_seed(records: Records, name: str, fn: Callable[[EpisodeRecord], Any]) -> tuple[Any, ...]:
    return tuple(fn(r) for r in records[name])


def _hexatic(rec: EpisodeRecord) -> float:
    return float(rec.hexatic_order[-1])  # NaN if no robot has 3 neighbours within 1.2 d_u


def _psi6_six(rec: EpisodeRecord) -> float:
    return last_or_nan(rec.psi6_six_nearest)


def _psi6_global(rec: EpisodeRecord) -> float:
    return last_or_nan(rec.psi6_global)


MEASURES: tuple[tuple[str, str, str, Callable[[EpisodeRecord], Any]], ...] = (
    (
        "open_six_10s",
        "open field: robots with 6 neighbours at d_u at 10 s",
        "open-n100",
        lambda r: int(at_time(r, r.six_neighbors, LATTICE_S)),
    ),
    (
        "open_six_end",
        "open field: robots with 6 neighbours at d_u at the end",
        "open-n100",
        lambda r: int(r.six_neighbors[-1]),
    ),
    (
        "open_hexatic",
        "open field: ψ6 over the neighbours within 1.2 d_u at the end",
        "open-n100",
        _hexatic,
    ),
    ("open_psi6_six", "open field: ψ6 over the six nearest at the end", "open-n100", _psi6_six),
    ("open_psi6_global", "open field: global |⟨ψ6⟩| at the end", "open-n100", _psi6_global),
    (
        "open_aspect",
        "open field: aspect ratio of the largest swarm at the end",
        "open-n100",
        lambda r: float(r.largest_swarm_aspect_ratio[-1]),
    ),
    (
        "fig7_hexatic",
        "fig7: ψ6 over the neighbours within 1.2 d_u at the end",
        "fig7-n100",
        _hexatic,
    ),
    ("fig7_psi6_six", "fig7: ψ6 over the six nearest at the end", "fig7-n100", _psi6_six),
    (
        "fig7_aspect",
        "fig7: aspect ratio of the largest swarm at the end",
        "fig7-n100",
        lambda r: float(r.largest_swarm_aspect_ratio[-1]),
    ),
    (
        "fig7_splits",
        "fig7: splits / merges, debounced (raw)",
        "fig7-n100",
        lambda r: "{splits}/{merges} ({raw_splits}/{raw_merges})".format(**r.summary()),
    ),
    (
        "fig9_remerge",
        "fig9: first return to one swarm after a split after 10 s (s)",
        "fig9-n100",
        remerge_time,
    ),
    (
        "fig9_unified",
        "fig9: one swarm for good from (s)",
        "fig9-n100",
        unified_since,
    ),
    ("fig9_final", "fig9: swarms at the end", "fig9-n100", final_swarms),
    ("sb100_final", "SB = 100: swarms at the end", "sb100", final_swarms),
    ("sb3.5_final", "SB = 3.5: swarms at the end", "sb3.5", final_swarms),
)
"""(key, what, experiment, per-episode function) of each measure."""


def reader_measures(records: Records) -> list[Measure]:
    """Every measure of ``MEASURES`` under one reading, plus the close pair-steps of each
    experiment summed over seeds."""
    out = [Measure(k, what, _per_seed(records, exp, fn)) for k, what, exp, fn in MEASURES]
    out.append(
        Measure(
            "close_pairs",
            "close pair-steps after 10 s (pairs under the safety distance, summed over steps; "
            "all experiments, per seed)",
            tuple(
                sum(close_pair_steps(recs[i]) for recs in records.values())
                for i in range(len(next(iter(records.values()))))
            ),
        )
    )
    return out


def total_close_pairs(records: Records) -> int:
    """Close pair-steps after 10 s over every experiment and seed of one reading."""
    return sum(close_pair_steps(r) for recs in records.values() for r in recs)


# ---- the rule that picks the default -------------------------------------------------------
@dataclass(frozen=True)
class Standing:
    """A reading's place under the rule of docs/controller.md."""

    reading: str
    claims_held: int
    close_pairs: int
    was_default: bool


def rank_readings(
    rows: Mapping[str, Sequence[Row]], close_pairs: Mapping[str, int], previous_default: str
) -> list[Standing]:
    """The readings best first by the rule of docs/controller.md ("How the default reading
    is chosen"): most claims held (a claim holds when it holds for every seed), then fewest
    close pair-steps after 10 s over every experiment and seed, then the reading that was
    the default before. Any tie left goes by name."""
    standings = [
        Standing(
            name, sum(r.holds for r in rows[name]), close_pairs[name], name == previous_default
        )
        for name in rows
    ]
    return sorted(
        standings, key=lambda s: (-s.claims_held, s.close_pairs, not s.was_default, s.reading)
    )
