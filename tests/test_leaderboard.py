"""``swarm-env leaderboard``: the plan's checks, resuming from the episodes on file, the
scores, the claim's rule and the page."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from swarm_env.cli import main as cli_main
from swarm_env.registry import EPISODE_METRICS
from training.evaluation.harness import MetricSummary, SpecFactory, bootstrap_ci, iqm_ci
from training.evaluation.specs import policy_from_spec
from training.leaderboard import (
    EPISODES_FILE,
    ModelChanged,
    best_rows,
    canonical_env,
    cell_text,
    episode_key,
    judge_claim,
    load_plan,
    pending_episodes,
    plan_from_dict,
    read_episodes,
    run_pending,
    score,
    spec_fingerprint,
    stale_episodes,
)

ENV = {"n_robots": 6, "max_cycles": 12}


def tiny_plan(tmp_path: Path, **extra: object) -> dict:
    plan = {
        "page": str(tmp_path / "docs" / "leaderboard.md"),
        "out": str(tmp_path / "docs" / "lb"),
        "scenarios": ["open", "fig7"],
        "seeds": [1, 2],
        "record_every": 4,
        "metrics": [
            "final_distance_matrix_error",
            "final_one_swarm",
            "final_goal_progress",
            "robot_steps_inside_obstacle",
        ],
        "env": dict(ENV),
        "controller": [
            {"name": "rules", "specs": ["rules"]},
            {"name": "both", "specs": ["random", "zero"], "label": "random and zero"},
        ],
        "robustness": [
            {"option": "sensing_radius", "levels": [2.5, 3.5], "scenario": "open", "env": ENV}
        ],
        "claim": [{"text": "robust", "controller": "rules", "option": "sensing_radius"}],
    }
    plan.update(extra)
    return plan


def write_plan(tmp_path: Path, plan: dict) -> Path:
    lines = []
    for key in ("page", "out", "scenarios", "seeds", "record_every", "metrics"):
        lines.append(f"{key} = {json.dumps(plan[key])}")
    lines += ["[env]", *(f"{k} = {v}" for k, v in plan["env"].items())]
    for c in plan["controller"]:
        lines += ["[[controller]]", *(f"{k} = {json.dumps(v)}" for k, v in c.items())]
    for a in plan["robustness"]:
        lines += ["[[robustness]]"]
        lines += [f"{k} = {json.dumps(v)}" for k, v in a.items() if k != "env"]
        lines += ["[robustness.env]", *(f"{k} = {v}" for k, v in a["env"].items())]
    for c in plan["claim"]:
        lines += ["[[claim]]", *(f"{k} = {json.dumps(v)}" for k, v in c.items())]
    path = tmp_path / "plan.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"colour": 1}, "unknown key 'colour'"),
        ({"scenarios": ["moon"]}, "unknown scenario 'moon'"),
        ({"scenarios": ["open", "open"]}, "given twice"),
        ({"seeds": [1, -1]}, "int >= 0"),
        ({"seeds": []}, "non-empty"),
        ({"metrics": ["final_dm"]}, "unknown metric 'final_dm'"),
        ({"record_every": 0}, "record_every"),
        ({"controller": []}, "no [[controller]]"),
        ({"controller": [{"name": "a", "specs": []}]}, "non-empty list of policy specs"),
        (
            {"controller": [{"name": "a", "specs": ["rules"]}, {"name": "a", "specs": ["zero"]}]},
            "controller name is given twice",
        ),
        ({"env": {"n_robots": 0}}, "n_robots"),
        ({"env": {"scenario": "open"}}, "set by the plan"),
        ({"robustness": [{"option": "sensing_radius", "levels": [1.0]}]}, "two or more"),
        (
            {"robustness": [{"option": "sensing_radius", "levels": [-1.0, 3.5]}]},
            "sensing_radius",
        ),
        ({"claim": [{"controller": "nobody", "option": "sensing_radius"}]}, "controller must"),
        (
            {"robustness": [{"option": "obs_noise", "levels": [0.0, [0.1, 0.2]]}]},
            "a level must be a number",
        ),
        ({"robustness": [{"option": "obs_noise", "levels": [0.1, 0.1]}]}, "given twice"),
        ({"claim": [{"controller": "rules", "option": "obs"}]}, "option must be one of"),
    ],
)
def test_bad_plans_are_refused_naming_the_entry(tmp_path, change, message):
    with pytest.raises((ValueError, TypeError), match=message.replace("[", r"\[")):
        plan_from_dict(tiny_plan(tmp_path, **change))


def test_an_unknown_env_keyword_is_refused(tmp_path):
    with pytest.raises(TypeError, match="n_robot"):
        plan_from_dict(tiny_plan(tmp_path, env={"n_robot": 5}))


def test_cells_are_the_scenarios_then_each_level_of_each_axis(tmp_path):
    plan = plan_from_dict(tiny_plan(tmp_path))
    assert plan.cells() == [
        ("open", ENV, (1, 2)),
        ("fig7", ENV, (1, 2)),
        ("open", {**ENV, "sensing_radius": 2.5}, (1, 2)),  # the plan's seeds by default
        ("open", ENV, (1, 2)),  # SB 3.5 is the default: the main table's cell
    ]


def test_the_key_does_not_depend_on_the_order_of_the_env_keywords_or_on_defaults():
    a = episode_key("rules", "open", {"n_robots": 5, "max_cycles": 9}, 3, 1)
    b = episode_key("rules", "open", {"max_cycles": 9, "obs_noise": 0.0, "n_robots": 5}, 3, 1)
    assert a == b
    assert a != episode_key("rules", "open", {"max_cycles": 9, "n_robots": 5}, 4, 1)
    assert a != episode_key(
        "rules", "open", {"max_cycles": 9, "n_robots": 5, "obs_noise": 0.1}, 3, 1
    )
    assert canonical_env("open", {"n_robots": 100, "sensing_radius": 3.5, "d_u": 2.0}) == {
        "d_u": 2.0,  # SB 3.5 is not the default at d_u = 2 (7.0 is)
        "sensing_radius": 3.5,
    }


def _fake_episodes(plan, values):
    """Episodes on file (env: the plan's) whose metrics are ``values[(spec, scenario, seed)]``."""
    out = {}
    for (spec, scenario, seed), v in values.items():
        key = episode_key(spec, scenario, plan.env, seed, plan.record_every)
        out[key] = {"key": key, "metrics": {m.key: v for m in plan.metrics}}
    return out


def test_a_policy_scores_its_mean_and_bootstrap_and_a_method_the_iqm(tmp_path):
    plan = plan_from_dict(tiny_plan(tmp_path))
    rules, both = plan.controllers
    values = {
        ("rules", "open", 1): 1.0,
        ("rules", "open", 2): 3.0,
        ("random", "open", 1): 10.0,
        ("random", "open", 2): 20.0,
        ("zero", "open", 1): 0.0,
        ("zero", "open", 2): 2.0,
    }
    episodes = _fake_episodes(plan, values)
    m = plan.metrics[0]
    got = score(plan, rules, "open", plan.env, plan.seeds, episodes, [m])[m.key]
    assert got == bootstrap_ci([1.0, 3.0], seed=0)
    assert got.mean == 2.0
    got = score(plan, both, "open", plan.env, plan.seeds, episodes, [m])[m.key]
    assert got == iqm_ci([[15.0], [1.0]], seed=0)[0]
    assert score(plan, rules, "fig7", plan.env, plan.seeds, episodes, [m]) is None


def test_the_best_mean_of_a_column_is_picked_by_its_direction():
    lower = next(m for m in plan_metrics() if m.better == "lower")
    higher = next(m for m in plan_metrics() if m.better == "higher")
    vals = [MetricSummary(x, x, x, 1) for x in (3.0, 1.0, 1.0, math.nan)]
    assert best_rows(vals, lower) == {1, 2}
    assert best_rows(vals, higher) == {0}
    assert cell_text(MetricSummary(2.0, 1.0, 3.0, 3)) == "2.00 [1.00, 3.00]"
    assert cell_text(MetricSummary(2.0, 2.0, 2.0, 3)) == "2.00"
    assert cell_text(MetricSummary(math.nan, math.nan, math.nan, 0)) == "—"


def plan_metrics():
    return tuple(EPISODE_METRICS.values())


def test_the_claim_fails_when_the_lattice_or_the_swarm_is_lost_at_a_level(tmp_path):
    plan = plan_from_dict(tiny_plan(tmp_path, metrics=["final_distance_matrix_error"]))
    claim = plan.claims[0]
    axis = plan.axes[0]

    def episodes(dm_at_high, one_at_high):
        out = {}
        for level, dm, one in ((2.5, 0.01, 1.0), (3.5, dm_at_high, one_at_high)):
            for seed in axis.seeds:
                env = {**axis.env, axis.option: level}
                key = episode_key("rules", axis.scenario, env, seed, plan.record_every)
                out[key] = {
                    "key": key,
                    "metrics": {
                        "final_distance_matrix_error": dm,
                        "final_one_swarm": one,
                        "robot_steps_inside_obstacle": 0.0,
                    },
                }
        return out

    holds, evidence = judge_claim(plan, claim, episodes(0.02, 1.0))
    assert holds and len(evidence) == 2 and all(e.endswith("ok") for e in evidence)
    holds, evidence = judge_claim(plan, claim, episodes(0.2, 1.0))
    assert not holds and evidence[1].endswith("fails")
    holds, _ = judge_claim(plan, claim, episodes(0.02, 0.0))  # one swarm 1.0 -> 0.0
    assert not holds
    # A drop of exactly the allowance (one episode in three: 1 -> 2/3) holds; more fails.
    holds, _ = judge_claim(plan, claim, episodes(0.02, 2 / 3))
    assert holds
    holds, _ = judge_claim(plan, claim, episodes(0.02, 0.6))
    assert not holds


def test_read_episodes_names_a_bad_line(tmp_path):
    path = tmp_path / EPISODES_FILE
    path.write_text('{"key": "a", "metrics": {}}\nnot json\n')
    with pytest.raises(ValueError, match=r":2: not an episode row"):
        read_episodes(path)


@pytest.mark.slow
def test_the_command_writes_the_page_and_resumes_from_the_episodes_on_file(tmp_path, capsys):
    config = write_plan(tmp_path, tiny_plan(tmp_path))
    plan = load_plan(config)
    assert cli_main(["leaderboard", "--config", str(config), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "18 episodes in the plan, 0 on file, 18 to run" in out
    page = plan.page.read_text()
    for text in (
        "## open",
        "## fig7",
        "random and zero (2 training seeds, IQM)",
        "### The claim: robust",
    ):
        assert text in page
    assert (plan.out / "robustness_sensing_radius.png").stat().st_size > 0
    path = plan.out / EPISODES_FILE
    rows = path.read_text().splitlines()
    assert len(rows) == 18

    # A second run runs nothing and writes the same page.
    assert cli_main(["leaderboard", "--config", str(config), "--no-progress"]) == 0
    assert "18 on file, 0 to run" in capsys.readouterr().out
    assert plan.page.read_text() == page

    # Episodes lost (a run stopped midway): only those run again, to the same numbers.
    path.write_text("\n".join(rows[:10]) + "\n")
    assert cli_main(["leaderboard", "--config", str(config), "--no-progress", "--jobs", "2"]) == 0
    assert "8 to run" in capsys.readouterr().out
    before = {json.loads(r)["key"]: json.loads(r)["metrics"] for r in rows}
    after = {k: r["metrics"] for k, r in read_episodes(path).items()}
    assert after == before
    assert plan.page.read_text() == page.replace(
        f"--config {config}", f"--config {config} --jobs 2"
    )


def test_a_page_of_a_partial_run_says_what_is_missing(tmp_path, capsys):
    config = write_plan(tmp_path, tiny_plan(tmp_path))
    plan = load_plan(config)
    assert cli_main(["leaderboard", "--config", str(config), "--dry-run"]) == 0
    assert "18 to run" in capsys.readouterr().out
    assert not (tmp_path / "docs").exists()
    # One cell on file: the rules on open (2 seeds), as a stopped run leaves it.
    path = plan.out / EPISODES_FILE
    path.parent.mkdir(parents=True)
    rows = []
    for seed in plan.seeds:
        key = episode_key("rules", "open", plan.env, seed, plan.record_every)
        rows.append(
            json.dumps({"key": key, "metrics": {m.key: 0.5 for m in EPISODE_METRICS.values()}})
        )
    path.write_text("\n".join(rows) + "\n")
    assert cli_main(["leaderboard", "--config", str(config), "--page-only"]) == 0
    page = plan.page.read_text()
    assert "Incomplete: 16 of the plan's 18 episodes are not run yet" in page
    open_table = page.split("## open")[1].split("## fig7")[0]
    assert "| rules | **0.500** |" in open_table
    assert "| random and zero (2 training seeds, IQM) | not run yet |" in open_table
    assert "**Not judged yet** for `rules`" in page


def test_a_bad_spec_is_one_line_before_any_episode(tmp_path, capsys):
    plan = tiny_plan(tmp_path)
    plan["controller"] = [{"name": "x", "specs": ["model:/nonexistent/model.zip"]}]
    plan["claim"] = []
    config = write_plan(tmp_path, plan)
    assert cli_main(["leaderboard", "--config", str(config)]) == 2
    assert "nonexistent" in capsys.readouterr().err
    assert not (tmp_path / "docs").exists()


def test_a_row_of_a_model_whose_file_has_changed_runs_again(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import shutil

    models = Path(__file__).resolve().parents[1] / "docs" / "results" / "models"
    model = tmp_path / "m.zip"
    shutil.copyfile(models / "fig7_imitation" / "model.zip", model)
    spec = f"model:{model}"
    plan = tiny_plan(tmp_path, scenarios=["open"], seeds=[1], robustness=[], claim=[])
    plan["controller"] = [{"name": "m", "specs": [spec]}, {"name": "rules", "specs": ["rules"]}]
    config = write_plan(tmp_path, plan)
    assert cli_main(["leaderboard", "--config", str(config), "--no-progress"]) == 0
    path = load_plan(config).out / EPISODES_FILE
    first = read_episodes(path)
    prints = {r["spec"]: r.get("fingerprint") for r in first.values()}
    assert prints == {spec: spec_fingerprint(spec), "rules": None}
    assert prints[spec].startswith("sha256:") and len(prints[spec]) == 7 + 64
    page = load_plan(config).page.read_text()
    assert f"`{spec}` (sha256 {prints[spec][7:19]}…)" in page
    capsys.readouterr()

    # Another model in the same place: its row is stale, and the page leaves it out ...
    shutil.copyfile(models / "fig7_imitation_s1" / "model.zip", model)
    assert stale_episodes(first, {spec: spec_fingerprint(spec)}) == {
        k for k, r in first.items() if r["spec"] == spec
    }
    assert cli_main(["leaderboard", "--config", str(config), "--page-only"]) == 0
    out = capsys.readouterr().out
    assert f"1 episodes on file ran another file than {spec} holds now" in out
    assert "Incomplete: 1 of the plan's 2 episodes" in load_plan(config).page.read_text()
    # ... until it runs again, with the new file's fingerprint; the rules' row stays.
    assert cli_main(["leaderboard", "--config", str(config), "--no-progress"]) == 0
    assert "2 episodes in the plan, 1 on file, 1 to run" in capsys.readouterr().out
    again = read_episodes(path)
    assert {r["spec"]: r.get("fingerprint") for r in again.values()} == {
        spec: spec_fingerprint(spec),
        "rules": None,
    }
    assert spec_fingerprint(spec) != prints[spec]
    rules_key = next(k for k, r in first.items() if r["spec"] == "rules")
    assert again[rules_key] == first[rules_key]

    # A model file that changes while its episodes run: the chunk is not written.
    plan_obj = load_plan(config)
    factories = {s: SpecFactory(s, policy_from_spec(s)) for s in (spec, "rules")}
    pending = pending_episodes(plan_obj, {}, factories)
    with pytest.raises(ModelChanged, match="changed during the run"):
        run_pending(
            pending,
            tmp_path / "new.jsonl",
            jobs=1,
            ray_address=None,
            progress=False,
            fingerprints={spec: "sha256:" + "0" * 64, "rules": None},
        )
    assert not (tmp_path / "new.jsonl").exists() or not (tmp_path / "new.jsonl").read_text()

    # A run config beside the model is part of what it loads.
    alone = spec_fingerprint(spec)
    (tmp_path / "config.toml").write_text('algorithm = "ppo"\n')
    with_config = spec_fingerprint(spec)
    assert with_config != alone
    (tmp_path / "config.toml").write_text('algorithm = "a2c"\n')
    assert spec_fingerprint(spec) != with_config


def test_an_rllib_fingerprint_is_the_checkpoint_a_run_folder_loads(tmp_path):
    # A run folder: its final checkpoint in rllib_model/, and logs beside it that change as
    # the run goes on. Only the checkpoint's files, by name and bytes, make the fingerprint.
    run = tmp_path / "run"
    ckpt = run / "rllib_model"
    (ckpt / "policies").mkdir(parents=True)
    (ckpt / "rllib_checkpoint.json").write_text("{}")
    (ckpt / "policies" / "w.pt").write_bytes(b"weights")
    (run / "progress.jsonl").write_text("{}\n")
    first = spec_fingerprint(f"rllib:{run}")
    assert first == spec_fingerprint(f"rllib:{ckpt}")
    (run / "progress.jsonl").write_text("{}\n{}\n")
    assert spec_fingerprint(f"rllib:{run}") == first
    (ckpt / "policies" / "w.pt").write_bytes(b"weights, trained on")
    assert spec_fingerprint(f"rllib:{run}") != first
    assert spec_fingerprint("rules") is None and spec_fingerprint("olfati-saber") is None
    with pytest.raises(FileNotFoundError, match="does not exist"):
        spec_fingerprint(f"rllib:{tmp_path / 'nowhere'}")


def test_the_committed_plan_loads_and_its_page_is_complete(monkeypatch):
    """configs/leaderboard.toml is valid (every spec, env and option), and the committed
    docs/leaderboard/episodes.jsonl holds every episode of it."""
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)  # the plan's model paths are relative to the repository
    plan = load_plan(root / "configs" / "leaderboard.toml")
    assert {"olfati-saber", "reynolds", "goal", "rules", "random", "zero"} <= {
        c.name for c in plan.controllers
    }
    assert set(plan.scenarios) == {"open", "fig7", "fig9", "corridor"}
    episodes = read_episodes(root / plan.out / EPISODES_FILE)
    # Every learned model's rows ran the file committed now.
    specs = {s for c in plan.controllers for s in c.specs}
    assert not stale_episodes(episodes, {s: spec_fingerprint(s) for s in specs})
    for scenario, env, seeds in plan.cells():
        for c in plan.controllers:
            assert score(plan, c, scenario, env, seeds, episodes, plan.metrics) is not None
