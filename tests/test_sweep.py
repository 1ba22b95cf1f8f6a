"""Tests of ``baselines.sweep`` (``swarm-env sweep``): grid, errors, --jobs, metrics, --out."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from baselines import LeeChongPolicy
from baselines import sweep as S
from swarm_env import flocking_v0
from swarm_env.cli import main

TINY = ["--n-robots", "10", "--seeds", "0", "--no-progress", "--steps", "open=30"]


def _run(tmp_path: Path, *argv: str, name: str = "t") -> dict[str, Any]:
    out = tmp_path / f"{name}.md"
    assert S.main([*argv, "--out", str(out)]) == 0
    doc = json.loads(out.with_suffix(".json").read_text())
    assert out.read_text().startswith("`python -m baselines.sweep ")
    return doc


def _table_rows(md: str) -> int:
    return sum(1 for line in md.splitlines() if line.startswith("| ") and "speed" not in line)


def test_rows_are_the_product_of_the_set_lists(tmp_path: Path) -> None:
    doc = _run(
        tmp_path,
        *TINY,
        "--scenarios",
        "open",
        "--set",
        "area_half_angle=60,95",
        "--set",
        "navigation=literal,leader_drift,drift",
    )
    assert len(doc["rows"]) == 6
    assert doc["rows"][1]["choices"] == {"area_half_angle": 60.0, "navigation": "leader_drift"}
    assert _table_rows((tmp_path / "t.md").read_text()) == 6
    # No --set: one row, the defaults; --or: a union of products.
    assert len(_run(tmp_path, *TINY, "--scenarios", "open", name="d")["rows"]) == 1
    doc = _run(
        tmp_path,
        *TINY,
        "--scenarios",
        "open",
        "--set",
        "drift=0.5,0.9",
        "--or",
        "--set",
        "navigation=literal",
        "--set",
        "min_other_swarm=1,3",
        name="u",
    )
    assert [r["choices"] for r in doc["rows"]] == [
        {"drift": 0.5},
        {"drift": 0.9},
        {"navigation": "literal", "min_other_swarm": 1},
        {"navigation": "literal", "min_other_swarm": 3},
    ]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--set", "nope=1"], "unknown field 'nope'"),
        (["--set", "drift=2"], "drift must be a finite number >= 0 and <= 1"),
        (["--set", "drift=fast"], "drift must be a number"),
        (["--set", "min_other_swarm=1.5"], "min_other_swarm must be an int"),
        (["--set", "navigation=walk"], "navigation must be one of"),
        (["--set", "drift"], "expected FIELD=V1,V2"),
        (["--env", "activation=sometimes"], "activation must be one of"),
        (["--env", "no_such_param=1"], "unknown parameter"),
        (["--steps", "moon=3"], "scenario must be one of"),
    ],
)
def test_bad_field_or_value_is_a_clear_error(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sweep", *argv, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
    if argv[0] == "--set":
        assert "allowed fields: area_half_angle" in err  # names what is allowed


def test_results_do_not_depend_on_jobs(tmp_path: Path) -> None:
    argv = [*TINY, "--scenarios", "open", "fig9", "--steps", "fig9=30", "--set", "drift=0.5,0.9"]
    one = _run(tmp_path, *argv, "--jobs", "1", name="j1")
    two = _run(tmp_path, *argv, "--jobs", "2", name="j2")
    assert one["rows"] == two["rows"]
    assert (tmp_path / "j1.md").read_text().split("\n", 1)[1] == (
        (tmp_path / "j2.md").read_text().split("\n", 1)[1]
    )


def _centroid_speed(n: int, steps: int, seed: int, **choices: Any) -> float:
    """The centroid's advance along G per step over steps T/4..3T/4, measured here."""
    env = flocking_v0.parallel_env(n_robots=n, scenario="open", max_cycles=steps)
    policy = LeeChongPolicy(env, **choices)
    obs, _ = env.reset(seed=seed)
    raw = env.unwrapped
    g = raw.goal_dir
    at: dict[int, float] = {}
    while env.agents:
        obs, *_ = env.step(policy(obs))
        at[raw.t] = float(raw.positions.mean(axis=0) @ g)
    a, b = steps // 4, 3 * steps // 4
    return (at[b] - at[a]) / (b - a)


def test_speed_is_the_measured_centroid_advance(tmp_path: Path) -> None:
    """drift: the swarm moves at drift·max_step (docs/controller.md: 0.75-1.05 × that);
    literal: it does not move; and both equal an independent measurement."""
    n, steps = 20, 200
    doc = _run(
        tmp_path,
        "--n-robots",
        str(n),
        "--seeds",
        "0",
        "--no-progress",
        "--scenarios",
        "open",
        "--steps",
        f"open={steps}",
        "--record-every",
        "7",  # speed must not depend on the recording grid
        "--set",
        "navigation=drift,literal",
    )
    drift, literal = (r["scenarios"]["open"]["mean"]["speed"] for r in doc["rows"])
    max_step = 0.1  # FlockingParams default, d_u = 1
    assert 0.75 * 0.7 * max_step <= drift <= 1.05 * 0.7 * max_step
    assert abs(literal) < 0.1 * max_step
    assert drift == pytest.approx(_centroid_speed(n, steps, 0), abs=1e-9)
    assert literal == pytest.approx(_centroid_speed(n, steps, 0, navigation="literal"), abs=1e-9)


def test_out_writes_every_episode_and_the_means(tmp_path: Path) -> None:
    doc = _run(tmp_path, *TINY, "--seeds", "0", "1", "--scenarios", "open", "fig7", "--steps",
               "fig7=20", "--set", "isolated=goal,stay")  # fmt: skip
    assert doc["settings"]["steps"] == {"open": 30, "fig7": 20}
    assert doc["settings"]["record_every"] == 10
    keys = {k for k, _ in S.METRICS}
    for row in doc["rows"]:
        for scen in ("open", "fig7"):
            s = row["scenarios"][scen]
            assert [e["seed"] for e in s["episodes"]] == [0, 1]
            for e in s["episodes"]:
                assert keys <= set(e)
                assert e["steps"] == doc["settings"]["steps"][scen]
                assert 0 <= e["out"] < 10 and 0 <= e["isolated"] <= 10
                assert e["end_comps"] >= 1 and 0.0 <= e["arrived"] <= 1.0
            assert s["mean"]["nbr"] == pytest.approx(np.mean([e["nbr"] for e in s["episodes"]]))
            assert s["t90_reached"] == 0 and s["mean"]["t90"] is None  # 30 steps: nobody arrives
    md = (tmp_path / "t.md").read_text()
    assert "recorded every 10 steps" in md and "**fig7** (20 steps)" in md
    assert "| isolated | speed |" in md and "never" in md


def test_t90_is_shown_with_the_seeds_that_reach_it() -> None:
    rows = [{"drift": 0.7}]
    eps = [
        {"row": 0, "scenario": "fig7", "seed": s, "t90": t, **dict.fromkeys(
            ("speed", "nbr", "arrived", "end_comps", "max_comps", "out", "contacts", "isolated"),
            1.0)}
        for s, t in ((0, 850), (1, None), (2, 870))
    ]  # fmt: skip
    res = S.aggregate(rows, eps, ["fig7"], [0, 1, 2])[0]["scenarios"]["fig7"]
    assert res["mean"]["t90"] == 860 and res["t90_reached"] == 2
    assert S._fmt("t90", res["mean"], 2, 3) == "860 (2/3)"
    assert S._fmt("t90", {"t90": None}, 0, 3) == "never"
    assert S._fmt("arrived", {"arrived": 1.0}, 0, 3) == "100 %"


def test_the_header_states_the_tolerance_the_episodes_used(tmp_path: Path) -> None:
    doc = _run(tmp_path, *TINY, "--scenarios", "open", "--env", "du_tolerance=0.2", name="tol")
    assert "d_u ± 0.2 d_u" in doc["definitions"]
    assert "d_u ± 0.2 d_u" in (tmp_path / "tol.md").read_text()


def test_out_never_replaces_a_table_silently(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--out follows the rule of every output: an existing table (or its .json) sends both
    files to the next free PATH_2; --overwrite replaces them; the command says where."""
    argv = [*TINY, "--scenarios", "open", "--out", str(tmp_path / "t.md")]
    (tmp_path / "t.json").write_text("{}")  # only the .json of an earlier table
    assert S.main(argv) == 0
    assert f"wrote {tmp_path / 't_2.md'} and {tmp_path / 't_2.json'}" in capsys.readouterr().err
    assert (tmp_path / "t.json").read_text() == "{}" and not (tmp_path / "t.md").exists()
    assert S.main(argv) == 0
    assert (tmp_path / "t_3.md").exists() and (tmp_path / "t_3.json").exists()
    table = (tmp_path / "t_2.md").read_text()
    assert S.main([*argv, "--overwrite"]) == 0
    assert json.loads((tmp_path / "t.json").read_text())["rows"]
    assert (tmp_path / "t.md").read_text().split("\n", 1)[1] == table.split("\n", 1)[1]
    # A name without a suffix gets .md, as before.
    assert S.main([*TINY, "--scenarios", "open", "--out", str(tmp_path / "plain")]) == 0
    assert (tmp_path / "plain.md").exists() and (tmp_path / "plain.json").exists()
