"""The frontier of the hand-made controls (``[[frontier]]`` of a leaderboard plan): the
dominance rule, the plan's checks, and the page's plot and verdicts."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from swarm_env.cli import main as cli_main
from swarm_env.registry import EPISODE_METRICS
from training.evaluation.harness import MetricSummary
from training.leaderboard import load_plan, plan_from_dict, read_episodes
from training.leaderboard.frontier import dominated_by, frontier_scores

X, Y = EPISODE_METRICS["final_goal_progress"], EPISODE_METRICS["final_one_swarm"]
DM = EPISODE_METRICS["final_distance_matrix_error"]


def point(x: float, y: float) -> dict[str, MetricSummary]:
    return {
        X.key: MetricSummary(x, x - 1, x + 1, 3),
        Y.key: MetricSummary(y, 0.0, 1.0, 3),
        DM.key: MetricSummary(y, 0.0, 1.0, 3),
    }


def test_a_point_is_beyond_the_frontier_when_no_control_is_as_good_on_both() -> None:
    controls = {"slow": point(50, 1.0), "mid": point(60, 0.8), "fast": point(70, 0.4)}
    assert dominated_by(point(55, 0.9), controls, X, Y) == []  # between: beyond
    assert dominated_by(point(61, 0.8), controls, X, Y) == []  # further at equal cohesion
    assert dominated_by(point(60, 0.85), controls, X, Y) == []  # cohesive at equal speed
    assert dominated_by(point(60, 0.8), controls, X, Y) == ["mid"]  # a tie is not beyond
    assert dominated_by(point(45, 0.5), controls, X, Y) == ["slow", "mid"]
    # A lower-is-better metric counts the other way: DM error 0.5 beats 0.8.
    assert dominated_by(point(60, 0.5), {"mid": point(60, 0.8)}, X, DM) == []
    assert dominated_by(point(60, 0.9), {"mid": point(60, 0.8)}, X, DM) == ["mid"]


def base_plan(tmp_path: Path) -> dict:
    return {
        "page": str(tmp_path / "docs" / "frontier.md"),
        "out": str(tmp_path / "docs" / "frontier"),
        "scenarios": ["open"],
        "seeds": [1, 2],
        "record_every": 4,
        "metrics": ["final_goal_progress", "final_one_swarm"],
        "env": {"n_robots": 6, "max_cycles": 12},
        "controller": [
            {"name": "rules", "specs": ["rules"]},
            {"name": "push", "specs": ["rules+push:0.5"]},
            {"name": "zero", "specs": ["zero"]},
            {"name": "goal", "specs": ["goal"]},
        ],
        "frontier": [{"scenario": "open", "controls": ["rules", "push"], "baseline": "rules"}],
    }


def test_the_plan_reads_a_frontier_with_its_defaults(tmp_path: Path) -> None:
    plan = plan_from_dict(base_plan(tmp_path))
    (f,) = plan.frontiers
    assert (f.x.key, f.y.key) == ("final_goal_progress", "final_one_swarm")
    assert f.judged == ("zero", "goal")  # every controller that is not a control
    assert [m.key for m in f.also] == ["final_distance_matrix_error"]
    assert f.baseline == "rules"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"controls": ["rules", "nosuch"]}, "nosuch"),
        ({"judged": ["rules"]}, "both a control and judged"),
        ({"scenario": "fig7"}, "fig7"),  # not one of the plan's scenarios
        ({"x": "nosuch_metric"}, "nosuch_metric"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_a_bad_frontier_is_refused_by_name(tmp_path: Path, change: dict, match: str) -> None:
    raw = base_plan(tmp_path)
    raw["frontier"] = [{**raw["frontier"][0], **change}]
    with pytest.raises(ValueError, match=match) as info:
        plan_from_dict(raw, "plan.toml")
    assert "frontier 1" in str(info.value)


def write(tmp_path: Path, raw: dict) -> Path:
    import json

    lines = [
        f"{k} = {json.dumps(raw[k])}" for k in raw if k not in ("env", "controller", "frontier")
    ]
    lines += ["[env]", *(f"{k} = {v}" for k, v in raw["env"].items())]
    for table in ("controller", "frontier"):
        for entry in raw[table]:
            lines += [f"[[{table}]]", *(f"{k} = {json.dumps(v)}" for k, v in entry.items())]
    path = tmp_path / "plan.toml"
    path.write_text("\n".join(lines) + "\n")
    tomllib.loads(path.read_text())
    return path


def test_the_page_plots_the_frontier_and_judges_each_controller(tmp_path: Path) -> None:
    config = write(tmp_path, base_plan(tmp_path))
    assert cli_main(["leaderboard", "--config", str(config), "--no-progress"]) == 0
    plan = load_plan(config)
    page = plan.page.read_text()
    assert "## The frontier of the hand-made controls" in page
    assert (plan.out / "frontier_1_open.png").stat().st_size > 0
    episodes = read_episodes(plan.out / "episodes.jsonl")
    (f,) = plan.frontiers
    scores = frontier_scores(plan, f, episodes)
    controls = {n: scores[n] for n in f.controls}
    for name in f.judged:
        s = scores[name]
        assert s is not None and not math.isnan(s[X.key].mean)
        beaten = dominated_by(s, controls, X, Y)
        row = next(line for line in page.splitlines() if line.startswith(f"| {name} | judged"))
        assert ("within:" in row) == bool(beaten), row  # the lattice gate: tested below
    zero = next(line for line in page.splitlines() if line.startswith("| zero | judged"))
    assert "within" in zero  # it does not move: every control goes at least as far
    # Paired against the rules, seed by seed: zero's progress is the rules' minus all of it.
    from training.leaderboard.frontier import paired_difference, seed_values

    diff, p = paired_difference(plan, "zero", "rules", f, episodes)
    rules = seed_values(plan, "rules", "open", X, episodes)
    zeros = seed_values(plan, "zero", "open", X, episodes)
    assert zeros is not None and rules is not None and (zeros == 0).all()
    assert diff.mean == pytest.approx(-rules.mean()) and 0 < p <= 1
    assert "(the baseline)" in next(
        ln for ln in page.splitlines() if ln.startswith("| rules | control")
    )


def test_the_committed_frontier_plan_loads_with_20_seeds_fixed_before_the_runs() -> None:
    plan = load_plan(Path(__file__).resolve().parents[1] / "configs" / "frontier.toml")
    assert len(plan.seeds) == 20 and len(set(plan.seeds)) == 20
    assert plan.env == {"n_robots": 100, "max_cycles": 1000}
    assert [f.scenario for f in plan.frontiers] == ["fig7", "fig9"]
    for f in plan.frontiers:
        specs = [c.specs[0] for c in plan.controllers if c.name in f.controls]
        assert "rules" in specs and any(s.startswith("rules+push:") for s in specs)
        assert any(s.startswith("rules:drift=") for s in specs)


def test_beyond_the_frontier_needs_the_lattice_and_says_where_it_was_not_measured() -> None:
    from training.leaderboard.frontier import _verdict
    from training.leaderboard.plan import Frontier

    f = Frontier("fig7", X, Y, ("rules", "fast"), ("m",), (DM,), "f", baseline="rules")
    controls = {"rules": point(60, 1.0), "fast": point(70, 0.5)}  # DM error 1.0 and 0.5 here
    controls["rules"][DM.key] = MetricSummary(0.01, 0.0, 0.02, 3)
    lattice = {**point(65, 0.9), DM.key: MetricSummary(0.02, 0.01, 0.03, 3)}
    assert _verdict(lattice, controls, f) == "**beyond the frontier**"
    # The bar is max(2 x the baseline's 0.01, 0.05) = 0.05.
    blob = {**point(65, 0.9), DM.key: MetricSummary(0.8, 0.7, 0.9, 3)}
    assert _verdict(blob, controls, f).startswith("beyond in this plane, but no lattice")
    runaway = {**point(90, 0.0), DM.key: MetricSummary(0.02, 0.01, 0.03, 3)}
    assert "past every control" in _verdict(runaway, controls, f)
    assert _verdict(point(55, 0.9), controls, f).startswith("within: `rules`")


def test_the_committed_frontier_page_is_complete_and_is_what_its_episodes_give(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """docs/frontier/episodes.jsonl holds every episode of configs/frontier.toml, each ran the
    model files committed now, and docs/frontier.md's frontier tables are what they give."""
    from training.evaluation.specs import spec_fingerprint
    from training.leaderboard import stale_episodes
    from training.leaderboard.frontier import frontier_table

    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)  # the plan's model paths are relative to the repository
    plan = load_plan(root / "configs" / "frontier.toml")
    episodes = read_episodes(root / plan.out / "episodes.jsonl")
    specs = {s for c in plan.controllers for s in c.specs}
    assert not stale_episodes(episodes, {s: spec_fingerprint(s) for s in specs})
    page = (root / plan.page).read_text()
    assert "Incomplete" not in page
    for f in plan.frontiers:
        table = "\n".join(frontier_table(plan, f, episodes))
        assert "not run yet" not in table and table in page
