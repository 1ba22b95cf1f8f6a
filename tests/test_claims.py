"""The claims × readings matrix of ``swarm-env reproduce``: the claim and measure functions
of ``baselines.claims`` on hand-made episode records with known answers, the rule that
ranks the readings, the plan of the command, and that ``--jobs`` changes no result."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

from baselines import READINGS
from baselines import claims as C
from baselines import reproduce as R
from swarm_env.episode import EpisodeRecord


def record(
    counts: Sequence[int],
    *,
    every: int = 10,
    n: int = 10,
    hist: Sequence[Sequence[int]] | None = None,
    close: Sequence[int] | None = None,
) -> EpisodeRecord:
    """A record of ``len(counts)`` states ``every`` steps apart (dt = 0.1 s)."""
    rec = EpisodeRecord("fig7", n, 3.5, 0, 0.1)
    m = len(counts)
    for f in dataclasses.fields(rec):  # every series filled, so summary() works
        if isinstance(getattr(rec, f.name), list):
            setattr(rec, f.name, [0] * m)
    rec.t = [every * i for i in range(m)]
    rec.n_components = list(counts)
    rec.neighbor_histogram = [list(h) for h in hist] if hist else [[n, 0, 0, 0, 0, 0, 0]] * m
    rec.close_pairs = list(close) if close is not None else [0] * m
    return rec


def test_histogram_drift_is_the_largest_move_of_a_bin_over_the_window() -> None:
    hist = [[10, 0, 0, 0, 0, 0, 0], [4, 6, 0, 0, 0, 0, 0], [4, 5, 1, 0, 0, 0, 0]]
    rec = record([1, 1, 1], hist=hist)
    assert C.histogram_drift(rec, 0.0) == pytest.approx(0.6)  # bin 0: 10 -> 4 of 10 robots
    assert C.histogram_drift(rec, 1.0) == pytest.approx(0.1)  # from t = 1 s: bins 1 and 2 move 1
    assert C.histogram_drift(rec, 2.0) == 0.0


def test_fluctuation_reads_only_after_the_lattice_time() -> None:
    # 10 s at 1 record per second: the wild first 10 s are not read.
    hist = [[0, 10, 0, 0, 0, 0, 0] if i % 2 else [10, 0, 0, 0, 0, 0, 0] for i in range(10)]
    hist += [[5, 5, 0, 0, 0, 0, 0]] * 5
    rec = record([1] * 15, hist=hist)
    assert C.fluctuation(rec) == 0.0
    assert C.fluctuation(rec, after_s=0.0) > 0.1


def test_close_pair_steps_sum_after_ten_seconds() -> None:
    rec = record([1] * 13, close=[5] * 10 + [1, 2, 3])
    assert C.close_pair_steps(rec) == 6
    assert C.close_pair_steps(rec, after_s=0.0) == 56


def test_at_time_takes_the_first_record_at_or_after() -> None:
    rec = record([1, 2, 3, 4])  # t = 0, 1, 2, 3 s
    assert C.at_time(rec, rec.n_components, 1.0) == 2
    assert C.at_time(rec, rec.n_components, 1.5) == 3
    assert C.at_time(rec, rec.n_components, 99.0) == 4


# Records 1 s apart: a count is accepted by the hysteresis (10 steps) at its second record.
SPLIT = [1] * 12 + [3] * 5 + [1] * 20  # split at 12 s, one swarm again at 17 s
BLIP = [1] * 12 + [2] + [1] * 20  # one record of two swarms: link flicker


def test_swarm_counts_are_read_through_the_hysteresis() -> None:
    split, blip = record(SPLIT), record(BLIP)
    assert C.max_swarms_after(split) == 3 and C.max_swarms_after(blip) == 1
    assert C.max_swarms_after(record([3] * 5 + [1] * 20)) == 1  # before 10 s: not read
    assert C.final_swarms(record([1] * 20 + [2])) == 1  # a last-record split has not lasted


def test_remerge_and_unified_since_times() -> None:
    # Accepted one record late: 3 swarms from 13 s, one swarm again from 18 s.
    assert C.remerge_time(record(SPLIT)) == 18.0
    assert C.unified_since(record(SPLIT)) == 18.0
    assert C.remerge_time(record(BLIP)) is None and C.unified_since(record(BLIP)) is None
    never = [1] * 12 + [2] * 20
    assert C.remerge_time(record(never)) is None and C.unified_since(record(never)) is None


def fig7(rec: EpisodeRecord) -> dict[str, list[EpisodeRecord]]:
    return {"fig7-n100": [rec]}


def test_claim_steady_holds_only_for_a_still_histogram_after_reuniting() -> None:
    n = len(SPLIT)
    still = [[4, 6, 0, 0, 0, 0, 0]] * n
    assert C.claim_steady(fig7(record(SPLIT, hist=still))).holds
    moving = [[4, 6, 0, 0, 0, 0, 0]] * 30 + [[0, 10, 0, 0, 0, 0, 0]] * (n - 30)
    row = C.claim_steady(fig7(record(SPLIT, hist=moving)))
    assert not row.holds and row.values == "from 18 s: 0.40"
    late = C.claim_steady(fig7(record([1] * 12 + [3] * 20 + [1] * 5)))
    assert not late.holds and late.values == "re-united at 33 s"  # < 10 s before the end
    assert C.claim_steady(fig7(record(BLIP))).values == "no split after 10 s"
    ends_split = C.claim_steady(fig7(record([1] * 12 + [2] * 30)))
    assert ends_split.values == "ends as 2 swarms" and ends_split.why == "seed 0: ends as 2 swarms"
    assert "moves by 0.40" in row.why


def test_claim_six_wants_a_tenth_with_six_at_10_s_and_fewer_at_40_s() -> None:
    def six(at_10: int, at_40: int, steps: int = 50) -> EpisodeRecord:
        rec = record([1] * steps)
        rec.six_neighbors = [0] * steps
        rec.six_neighbors[10], rec.six_neighbors[min(40, steps - 1)] = at_10, at_40
        return rec

    assert C.claim_six(fig7(six(3, 1))).holds
    assert C.claim_six(fig7(six(3, 1))).values == "3 → 1"
    flat = C.claim_six(fig7(six(3, 3)))
    assert not flat.holds and flat.why == "no fall by 40 s (3 → 3 in seed 0)"
    none = C.claim_six(fig7(six(0, 0)))
    assert not none.holds and none.why.startswith("fewer than a tenth have 6 at 10 s (0 in seed 0)")
    short = C.claim_six(fig7(six(3, 1, steps=30)))  # the records end at 29 s
    assert not short.holds and short.values == "episodes end before 40 s"


def row(key: str, holds: bool) -> C.Row:
    return C.Row(key, "", "", holds, f"{key} failed")


def test_rank_readings_most_claims_then_fewest_close_pairs_then_the_former_default() -> None:
    rows = {
        "a": [row("x", True), row("y", False)],
        "b": [row("x", True), row("y", True)],
        "c": [row("x", False), row("y", True)],
        "d": [row("x", True), row("y", False)],
    }
    close = {"a": 10, "b": 500, "c": 0, "d": 10}
    order = [s.reading for s in C.rank_readings(rows, close, previous_default="d")]
    # b holds two claims; a, c, d one each: c has fewest close pairs, a and d tie, d was the
    # default.
    assert order == ["b", "c", "d", "a"]
    first = C.rank_readings(rows, close, "d")[0]
    assert (first.claims_held, first.close_pairs, first.was_default) == (2, 500, False)


def test_failing_everywhere_lists_the_claims_no_reading_holds() -> None:
    rows = {
        "a": [row("x", True), row("y", False), row("z", False)],
        "b": [row("x", False), row("y", False), row("z", True)],
    }
    assert R.failing_everywhere(rows) == ["y"]
    text = "\n".join(R._report_failures(rows))
    assert "**y**" in text and "**x**" not in text and "**z**" not in text
    assert "`a`: y failed" in text and "`b`: y failed" in text
    assert C.Row("x", "", "", True, "ignored").why == ""  # a claim that holds has no reason


def test_every_claim_has_its_sentence() -> None:
    assert len(C.CLAIMS) == len(C.PAPER_CLAIMS)


def parse(argv: list[str]) -> Any:
    return R.plan_reproduce(R.reproduce_parser().parse_args(argv))


def test_the_plan_runs_every_reading_the_default_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    plan = parse([])
    assert plan.readings[0] == "default" and set(plan.readings) == set(READINGS)
    n_experiments = len(R.experiments(1000, 3000))
    assert len(plan.jobs) == len(READINGS) * n_experiments * len(R.DEFAULT_SEEDS)
    assert {j.env_kwargs["max_cycles"] for j in plan.jobs if j.name == "fig9-n100"} == {3000}
    assert {j.env_kwargs["max_cycles"] for j in plan.jobs if j.name != "fig9-n100"} == {1000}
    framed = [j for j in plan.jobs if j.frames]
    assert {j.reading for j in framed} == {"default"} and {j.seed for j in framed} == {0}
    assert {j.name for j in framed} == set(R.WITH_FRAMES)
    some = parse(["--readings", "hybrid", "--jobs", "2"])
    assert some.readings == ("default", "hybrid") and some.n_jobs == 2
    assert some.command == "swarm-env reproduce --readings hybrid --jobs 2"
    quick = parse(["--quick"])
    assert quick.readings == ("default",) and quick.fig9_steps == quick.steps == 300
    assert not any(tmp_path.iterdir())  # planning creates nothing


def test_jobs_change_no_result() -> None:
    """Two processes give the same records as one, in the same order."""
    jobs = [
        R.Job(reading, "open-n6", {"scenario": "open", "n_robots": 6, "max_cycles": 15}, s, False)
        for reading in ("default", "hybrid")
        for s in (0, 1)
    ]
    one, _ = R.run_jobs(jobs, 1, progress=False)
    two, _ = R.run_jobs(jobs, 2, progress=False)
    assert list(one) == list(two) == ["default", "hybrid"]
    for reading in one:
        a = [r.summary() for r in one[reading]["open-n6"]]
        b = [r.summary() for r in two[reading]["open-n6"]]
        assert a == b and len(a) == 2
    # The readings differ (the test would pass trivially if the reading were ignored).
    assert one["default"]["open-n6"][0].goal_progress != one["hybrid"]["open-n6"][0].goal_progress


def test_reader_measures_read_the_right_experiment_and_time() -> None:
    def rec(counts: list[int], six: list[int], hexatic: float, aspect: float) -> EpisodeRecord:
        r = record(counts, close=[1] * len(counts))  # 1 close pair at every record
        r.six_neighbors = six
        r.hexatic_order = [0.0] * (len(counts) - 1) + [hexatic]
        r.largest_swarm_aspect_ratio = [1.0] * (len(counts) - 1) + [aspect]
        r.psi6_six_nearest = [0.0] * (len(counts) - 1) + [hexatic - 0.1]
        r.psi6_global = [0.0] * (len(counts) - 1) + [hexatic - 0.2]
        return r

    ones = [1] * 20
    records = {
        "open-n100": [rec(ones, [0] * 10 + [7] + [2] * 9, 0.9, 1.2)],
        "fig7-n100": [rec(ones, [0] * 20, 0.8, 4.5)],
        "fig9-n100": [rec(SPLIT, [0] * len(SPLIT), 0.7, 2.0)],
        "sb100": [rec([1] * 12 + [2] * 8, [0] * 20, 0.5, 1.0)],
        "sb3.5": [rec(ones, [0] * 20, 0.5, 1.0)],
    }
    got = {m.key: m.values for m in C.reader_measures(records)}
    assert got["open_six_10s"] == (7,) and got["open_six_end"] == (2,)
    assert got["open_hexatic"] == (0.9,) and got["open_aspect"] == (1.2,)
    assert got["fig7_hexatic"] == (0.8,) and got["fig7_aspect"] == (4.5,)
    assert got["open_psi6_six"] == pytest.approx((0.8,))
    assert got["fig7_psi6_six"] == pytest.approx((0.7,))
    assert got["open_psi6_global"] == pytest.approx((0.7,))
    assert got["fig9_remerge"] == (18.0,) and got["fig9_final"] == (1,)
    assert got["sb100_final"] == (2,) and got["sb3.5_final"] == (1,)
    # Records at 10 s and later: 10 in four experiments, 27 in fig9.
    assert got["close_pairs"] == (4 * 10 + len(SPLIT) - 10,)
    texts = {m.key: m.text() for m in C.reader_measures(records)}
    assert texts["fig9_remerge"] == "18.00"
    assert texts["fig7_splits"] == "0/0 (0/0)"  # debounced (raw)
    never = C.reader_measures({**records, "fig9-n100": [rec(BLIP, [0] * len(BLIP), 0.7, 2.0)]})
    assert {m.key: m.text() for m in never}["fig9_remerge"] == "never"
    assert C.total_close_pairs(records) == got["close_pairs"][0]


def synthetic(inside: int) -> dict[str, list[EpisodeRecord]]:
    """Every experiment of the matrix as one seed of ``SPLIT`` (3 swarms from 13 s, one again
    from 18 s), every robot arrived, ``inside`` robot-steps inside an obstacle in each."""
    out = {}
    for name, _ in R.experiments(1000, 3000):
        rec = record(SPLIT)
        rec.arrival_fraction = [0.0] * (len(SPLIT) - 1) + [1.0]
        rec.inside_obstacle = inside
        out[name] = [rec]
    return out


def test_claims_on_a_known_episode_and_the_tables_show_each_readings_own_values() -> None:
    rows = {"clean": C.claim_rows(synthetic(0)), "inside": C.claim_rows(synthetic(7))}
    by_key = {name: {r.key: r for r in rs} for name, rs in rows.items()}
    clean = by_key["clean"]
    assert clean["split"].holds and clean["merge"].holds and clean["sb_small"].holds
    assert clean["pass"].holds and clean["scale"].holds and clean["fig9"].holds
    assert not clean["sb_large"].holds and clean["sb_large"].why == "up to 3 swarms after 10 s"
    fl = clean["fluctuation"]  # the same (still) histogram at every SB: no fall
    assert not fl.holds and fl.why == (
        "it does not fall from sb2 → sb3.5, sb3.5 → sb6, sb6 → sb100"
    )
    inside = by_key["inside"]["pass"]
    assert not inside.holds and inside.why == "7 robot-steps inside an obstacle"
    # Each reading's row of the per-claim table shows its own values.
    text = "\n".join(R.claim_tables(rows, ["clean", "inside"]))
    assert "| `clean` | 1 (inside 0) | **yes** |" in text
    assert "| `inside` | 1 (inside 7) | no |" in text
    standings = C.rank_readings(rows, {"clean": 0, "inside": 0}, "inside")
    assert [s.reading for s in standings] == ["clean", "inside"]  # more claims held
    matrix = R.matrix_table(rows, standings)
    assert matrix.splitlines()[0] == "| claim | `clean` | `inside` |"
    assert "| pass | **yes** | no |" in matrix


def test_the_matrix_runs_five_seeds_two_of_them_drawn_by_the_stated_rule() -> None:
    import numpy as np

    from baselines import reproduce as R

    fresh = eval(R.FRESH_SEED_RULE, {"numpy": np})  # the rule as the docs state it
    assert (0, 1, 2, *map(int, fresh)) == R.DEFAULT_SEEDS
