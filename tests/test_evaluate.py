"""Tests of the evaluation harness (``swarm-env evaluate``): CIs, ordering, errors, CLI files."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shared import run_evaluate as run_cli

from swarm_env.episode import EpisodeRecord
from training import evaluation as ev
from training.commands import evaluate as evaluate_cmd

# Small and short, so that the many episodes of these tests stay quick.
SMALL = {"n_robots": 8, "max_cycles": 20}
FAST_CI = 2000  # fewer resamples where the exact interval does not matter


class GoalPolicy:
    """Every robot moves at full speed along G: action (1, 0) in the goal frame."""

    def __init__(self, env: Any = None) -> None:
        pass

    def __call__(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: np.array([1.0, 0.0], dtype=np.float32) for a in obs}


def _const_policy(action: Any) -> ev.PolicyFactory:
    def factory(env: Any) -> ev.Policy:
        return lambda obs: {a: action for a in obs}

    return factory


# ---- bootstrap CI ---------------------------------------------------------------------------
def test_bootstrap_ci_of_two_points_spans_them():
    # Resample means of {0, 1} take 0, 0.5, 1 with probability 1/4, 1/2, 1/4, so the 2.5% and
    # 97.5% quantiles of 10,000 draws are 0 and 1.
    s = ev.bootstrap_ci([0.0, 1.0], n_resamples=10_000, seed=0)
    assert s == ev.MetricSummary(0.5, 0.0, 1.0, 2)


def test_bootstrap_ci_matches_normal_theory_on_a_large_sample():
    x = np.random.default_rng(1).normal(3.0, 2.0, size=400)
    s = ev.bootstrap_ci(x, seed=0)
    half = 1.96 * x.std(ddof=1) / math.sqrt(len(x))
    assert s.mean == pytest.approx(x.mean())
    assert s.low == pytest.approx(x.mean() - half, abs=0.1 * half)
    assert s.high == pytest.approx(x.mean() + half, abs=0.1 * half)
    # A 50% interval is inside the 95% one.
    narrow = ev.bootstrap_ci(x, confidence=0.5, seed=0)
    assert s.low < narrow.low < narrow.high < s.high


def test_bootstrap_ci_is_reproducible_and_seeded():
    x = [0.3, 1.7, 2.2, 0.9, 5.0]
    assert ev.bootstrap_ci(x, seed=7) == ev.bootstrap_ci(x, seed=7)
    assert ev.bootstrap_ci(x, seed=7) != ev.bootstrap_ci(x, seed=8)


def test_bootstrap_ci_degenerate_inputs():
    assert ev.bootstrap_ci([2.5, 2.5, 2.5]) == ev.MetricSummary(2.5, 2.5, 2.5, 3)
    assert ev.bootstrap_ci([4.0]) == ev.MetricSummary(4.0, 4.0, 4.0, 1)
    # Non-finite values are left out and counted out of n.
    assert ev.bootstrap_ci([1.0, math.nan, 1.0, math.inf]) == ev.MetricSummary(1.0, 1.0, 1.0, 2)
    empty = ev.bootstrap_ci([math.nan, math.nan])
    assert empty.n == 0 and all(math.isnan(v) for v in empty[:3])
    with pytest.raises(ValueError, match="confidence"):
        ev.bootstrap_ci([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError, match="n_resamples"):
        ev.bootstrap_ci([1.0, 2.0], n_resamples=0)


# ---- per-episode metrics ----------------------------------------------------------------------
def _state(t: int, mean_nb: float, dm: float, comps: int, arrival: float) -> dict[str, Any]:
    return {
        "t": t,
        "neighbor_histogram": [0] * 7,
        "mean_neighbors_at_du": mean_nb,
        "distance_matrix_error": dm,
        "goal_progress": 0.1 * t,
        "arrival_fraction": arrival,
        "min_pair_distance": 1.0 - 0.1 * t,
        "min_obstacle_clearance": math.inf,
        "n_components": comps,
        "six_neighbors": 0,
        "hexatic_order": math.nan,
        "largest_swarm_aspect_ratio": 1.0,
        "close_pairs": 0,
        "deviation_energy": 0.01 * t,
        "relative_connectivity": 1.0 / comps,
        "cohesion_radius": 3.0 + t,
        "order_parameter": math.nan if t == 0 else 1.0 - 0.1 * t,
        "velocity_mismatch": math.nan if t == 0 else 0.1 * t,
        "obstacle_contacts": 2 * t,
    }


def test_episode_metrics_on_a_hand_built_record():
    rec = EpisodeRecord("open", 4, 3.5, 0, 0.5)
    states = [  # t, mean neighbours, DM error, swarms, arrival
        (0, 9.0, 9.0, 1, 0.0),  # the reset state: left out of the time-means
        (1, 1.0, math.nan, 2, 0.5),  # undefined DM error: left out of its time-mean
        (2, 2.0, 0.2, 1, 0.75),
        (3, 3.0, 0.4, 3, 1.0),  # 90% arrival first reached at t = 3
    ]
    for s in states:
        rec.append(_state(*s), [0, 0, 0, 0])
    rec.episode_reward = -8.0
    rec.inside_obstacle = 5
    m = ev.episode_metrics(rec)
    assert tuple(m) == tuple(ev.EPISODE_METRICS)
    assert m["episode_reward_per_robot"] == -2.0
    assert m["final_mean_neighbors_at_du"] == 3.0
    assert m["time_mean_neighbors_at_du"] == pytest.approx(2.0)
    assert m["final_distance_matrix_error"] == 0.4
    assert m["time_mean_distance_matrix_error"] == pytest.approx(0.3)
    assert (m["final_n_components"], m["max_n_components"]) == (3.0, 3.0)
    assert m["final_one_swarm"] == 0.0  # 3 swarms at the end
    assert m["robot_steps_inside_obstacle"] == 5.0
    assert (m["raw_splits"], m["raw_merges"]) == (3.0, 1.0)  # 1 -> 2 -> 1 -> 3
    # None of those counts lasts the 10 steps of the hysteresis (one step each).
    assert (m["splits"], m["merges"]) == (0.0, 0.0)
    assert m["obstacle_contacts"] == 6.0
    assert m["min_pair_distance"] == pytest.approx(0.7)
    assert m["final_goal_progress"] == pytest.approx(0.3)
    assert m["final_arrival_fraction"] == 1.0
    assert m["reached_90pct_arrival"] == 1.0
    assert m["time_to_90pct_arrival_s"] == pytest.approx(1.5)  # t = 3 at dt = 0.5 s
    assert m["final_deviation_energy"] == pytest.approx(0.03)
    assert m["time_mean_deviation_energy"] == pytest.approx(0.02)  # t = 1, 2, 3
    assert m["final_relative_connectivity"] == pytest.approx(1 / 3)
    assert m["time_mean_relative_connectivity"] == pytest.approx((1 / 2 + 1 + 1 / 3) / 3)
    assert m["final_cohesion_radius"] == 6.0
    assert m["time_mean_order_parameter"] == pytest.approx(0.8)
    assert m["time_mean_velocity_mismatch"] == pytest.approx(0.2)


# ---- the harness ------------------------------------------------------------------------------
def test_goal_policy_beats_zero_on_goal_progress_and_its_ci_collapses():
    res = ev.evaluate_policies(
        {"goal": GoalPolicy, "zero": ev.builtin_policy("zero")},
        ["open"],
        seeds=[0, 1, 2],
        env_kwargs=SMALL,
        progress=False,
    )
    goal = res.get("goal", "open", "final_goal_progress")
    zero = res.get("zero", "open", "final_goal_progress")
    # No obstacles in "open": every robot moves max_step = 0.1 d_u along G per step.
    assert goal.mean == pytest.approx(0.1 * SMALL["max_cycles"])
    assert goal.low == pytest.approx(goal.mean) and goal.high == pytest.approx(goal.mean)
    assert zero == ev.MetricSummary(0.0, 0.0, 0.0, 3)
    assert goal.low > zero.high
    # The lattice does not change when everyone moves alike or stands still.
    for key in ("splits", "merges", "raw_splits", "raw_merges"):
        assert res.get("goal", "open", key).mean == 0.0
    assert len(res.episodes) == 6 and len(res.records[("goal", "open")]) == 3
    assert [r["seed"] for r in res.episodes if r["policy"] == "zero"] == [0, 1, 2]


def test_identical_seeds_give_identical_episodes_and_zero_width_cis():
    # The random policy is stochastic but seeded per episode: the same seed replays the
    # same episode, so every CI over identical seeds collapses to a point.
    res = ev.evaluate_policies(
        {"random": ev.builtin_policy("random")}, ["open"], [5, 5, 5], SMALL, progress=False
    )
    for key in tuple(ev.EPISODE_METRICS):
        s = res.get("random", "open", key)
        if s.n:
            assert s.low == s.mean == s.high, key
    assert res.get("random", "open", "final_goal_progress").mean != 0.0  # the robots moved
    # Different seeds give different episodes.
    other = ev.evaluate_policies(
        {"random": ev.builtin_policy("random")}, ["open"], [5, 6], SMALL, progress=False
    )
    ep = other.episodes
    assert ep[0]["episode_reward_per_robot"] != ep[1]["episode_reward_per_robot"]


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.array([np.nan, 0.0]), "returned invalid actions: action of robot_0 is not finite"),
        (np.zeros(3), r"returned invalid actions: action of robot_0 must have shape \(2,\)"),
        ("go", "returned invalid actions: action of robot_0 must"),
    ],
)
def test_a_broken_policy_gets_an_error_naming_it(action: Any, message: str):
    with pytest.raises(ev.PolicyError, match="policy 'model:x.zip' " + message):
        ev.evaluate_policies(
            {"model:x.zip": _const_policy(action)}, ["open"], [0], SMALL, progress=False
        )


def test_missing_agents_raising_policies_and_factories_are_named():
    def missing(env: Any) -> ev.Policy:
        return lambda obs: {a: np.zeros(2) for a in list(obs)[1:]}

    def raises(env: Any) -> ev.Policy:
        def act(obs: dict[str, np.ndarray]) -> dict[str, Any]:
            raise RuntimeError("boom")

        return act

    def bad_factory(env: Any) -> ev.Policy:
        raise KeyError("weights")

    cases = [
        (missing, "policy 'missing' returned invalid actions: .*missing: \\['robot_0'\\]"),
        (raises, "policy 'raises' raised RuntimeError: boom"),
        (bad_factory, "policy 'bad_factory' could not be built: KeyError"),
    ]
    for factory, message in cases:
        with pytest.raises(ev.PolicyError, match=message):
            ev.evaluate_policies({factory.__name__: factory}, ["open"], [0], SMALL, progress=False)


def test_bad_arguments_of_the_python_api():
    zero = {"zero": ev.builtin_policy("zero")}
    with pytest.raises(ValueError, match="unknown scenario"):
        ev.evaluate_policies(zero, ["nowhere"], [0], SMALL, progress=False)
    with pytest.raises(ValueError, match="n_robots"):
        ev.evaluate_policies(zero, ["open"], [0], {"n_robots": 0}, progress=False)
    with pytest.raises(TypeError, match="unknown parameter"):
        ev.evaluate_policies(zero, ["open"], [0], {"robots": 3}, progress=False)
    with pytest.raises(ValueError, match="no policies"):
        ev.evaluate_policies({}, ["open"], [0], SMALL, progress=False)
    with pytest.raises(ValueError, match="unknown policy"):
        ev.policy_from_spec("greedy")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ev.policy_from_spec("model:/nonexistent/m.zip")


# ---- the CLI ----------------------------------------------------------------------------------
def _cli_args(out: Path, *extra: str) -> list[str]:
    return [
        "--scenarios", "open", "fig9",
        "--seeds", "0", "1",
        "--n-robots", "6",
        "--max-cycles", "12",
        "--resamples", str(FAST_CI),
        "--no-progress",
        "--out", str(out),
        *extra,
    ]  # fmt: skip


def _write_tb_events(run_dir: Path, points: list[tuple[int, float]]) -> None:
    from tensorboard.compat.proto import event_pb2, summary_pb2
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    writer = EventFileWriter(str(run_dir))
    for step, value in points:
        value_pb = summary_pb2.Summary.Value(tag=ev.TB_REWARD_TAG, simple_value=value)
        summary = summary_pb2.Summary(value=[value_pb])
        writer.add_event(event_pb2.Event(wall_time=time.time(), step=step, summary=summary))
    writer.close()


def test_cli_writes_table_files_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    tb = tmp_path / "tb"
    _write_tb_events(tb / "PPO_1", [(300, 2.0), (100, -1.0), (200, 0.5)])
    out = tmp_path / "eval"
    argv = _cli_args(out, "--policies", "zero", "random", "--tb-logdir", str(tb))
    assert evaluate_cmd.main(argv) == 0
    printed = capsys.readouterr().out
    assert "== open" in printed and "== fig9" in printed
    assert "percentile bootstrap" in printed and f"{FAST_CI} resamples" in printed

    names = {p.name for p in out.iterdir()}
    assert {"results.md", "results.csv", "episodes.csv", "results.json"} <= names
    assert {"fig8_open.png", "fig8_fig9.png", "metrics_open.png", "metrics_fig9.png"} <= names
    assert "learning_curves.png" in names

    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 2 * len(ev.EPISODE_METRICS)  # policies x scenarios x metrics
    zero_progress = next(
        r
        for r in rows
        if (r["policy"], r["scenario"], r["metric"]) == ("zero", "fig9", "final_goal_progress")
    )
    assert float(zero_progress["mean"]) == 0.0 and zero_progress["n"] == "2"
    with (out / "episodes.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 2 * 2 * 2  # policies x scenarios x seeds

    data = json.loads((out / "results.json").read_text())
    assert data["ci"]["method"] == ev.CI_METHOD and data["ci"]["n_resamples"] == FAST_CI
    assert data["seeds"] == [0, 1] and data["env_kwargs"]["n_robots"] == 6
    assert len(data["summary"]) == len(rows)
    md = (out / "results.md").read_text()
    assert "| metric | zero | random |" in md and "## fig9" in md

    curves = ev.read_learning_curves(tb)
    steps, values = curves["PPO_1"]
    assert steps.tolist() == [100, 200, 300] and values.tolist() == [-1.0, 0.5, 2.0]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--policies", "greedy"], "unknown policy 'greedy'"),
        (["--policies", "model:/nonexistent/m.zip"], "does not exist"),
        (["--policies", "/nonexistent/m.zip"], "does not exist"),
        (["--policies", "zero", "zero"], "named twice"),
        (["--scenarios", "nowhere"], "--scenarios: unknown scenario 'nowhere'"),
        (["--scenarios", "open", "fig8"], "'fig8' (did you mean 'fig9'?)"),
        (["--n-robots", "0"], "--n-robots: '0' is not an int >= 1"),
        (["--max-cycles", "-1"], "--max-cycles: '-1' is not an int >= 1"),
        (["--seeds", "0", "-1"], "--seeds: '-1' is not an int >= 0"),
        (["--seeds", "0", "0"], "--seeds: 0 given twice"),
        (["--scenarios", "open", "open"], "--scenarios: open given twice"),
        (["--seeds", "x"], "--seeds: 'x' is not an int >= 0"),
        (["--n-seeds", "0"], "--n-seeds"),
        (["--record-every", "0"], "--record-every"),
        (["--resamples", "0"], "--resamples"),
        (["--ci-seed", "-1"], "--ci-seed"),
        (["--sensing-radius", "nan"], "--sensing-radius"),
        (["--tb-logdir", "/nonexistent/tb"], "not a folder"),
        (["--no-such-flag"], "unrecognized arguments"),
        (["--confidence", "2"], "--confidence: '2' is not a number in (0, 1)"),
        (["--confidence", "0"], "--confidence"),
    ],
)
def test_cli_bad_arguments_exit_2_before_any_episode(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_episodes: None,
    extra: list[str],
    message: str,
):
    argv = _cli_args(tmp_path / "eval", *extra)
    assert run_cli(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1, err  # one line, no traceback
    assert not (tmp_path / "eval").exists()  # nothing written


def test_cli_out_that_cannot_be_a_folder_exits_2_before_any_episode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_episodes: None
):
    a_file = tmp_path / "taken"
    a_file.write_text("not a folder")
    for out in (a_file, a_file / "eval"):
        assert run_cli(_cli_args(out, "--policies", "zero")) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"swarm-env evaluate: --out {out}") and len(err.splitlines()) == 1
    assert a_file.read_text() == "not a folder"


def test_cli_overwrite_checks_the_files_it_will_write_before_any_episode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_episodes: None
):
    out = tmp_path / "eval"
    (out / "results.md").mkdir(parents=True)  # a folder where the report goes
    argv = _cli_args(out, "--policies", "zero", "--scenarios", "open", "--overwrite")
    assert run_cli(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "results.md is a folder, where a file goes" in err
    assert sorted(p.name for p in out.iterdir()) == ["results.md"]


def test_cli_never_overwrites_an_output_folder_silently(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "results.md").write_text("an earlier result")
    argv = _cli_args(out, "--policies", "zero", "--scenarios", "open", "--no-plots")
    assert run_cli(argv) == 0
    assert (out / "results.md").read_text() == "an earlier result"
    second = tmp_path / "eval_2"
    assert (second / "results.md").is_file()
    assert f"wrote {second}/" in capsys.readouterr().out
    # --overwrite writes into the folder asked for.
    assert run_cli([*argv, "--overwrite"]) == 0
    assert (out / "results.md").read_text().startswith("# Evaluation results")
    assert f"wrote {out}/" in capsys.readouterr().out
    assert not (tmp_path / "eval_3").exists()


def test_python_api_refuses_bad_seeds_before_any_episode(no_episodes: None):
    zero = {"zero": ev.builtin_policy("zero")}
    for seeds, message in (([0, -1], "seed must be an int >= 0, got -1"), ([1.5], "got 1.5")):
        with pytest.raises(ValueError, match=message):
            ev.evaluate_policies(zero, ["open"], seeds, SMALL, progress=False)
    with pytest.raises(ValueError, match="no seeds"):
        ev.evaluate_policies(zero, ["open"], [], SMALL, progress=False)


def test_numpy_integer_seeds_are_seeds():
    zero = {"zero": ev.builtin_policy("zero")}
    res = ev.evaluate_policies(zero, ["open"], np.arange(2), SMALL, progress=False)
    assert res.seeds == [0, 1] and all(type(s) is int for s in res.seeds)


def test_an_interrupted_run_folder_names_its_checkpoint_and_resume_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_episodes: None
):
    # A run folder as swarm-env train leaves it after Ctrl-C: no model.zip, and a
    # status.json (the keys training.runs.folder.RunRecord writes) naming the checkpoint.
    run = tmp_path / "runs" / "fig7_n4_s0"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.toml").write_text('[env]\nscenario = "fig7"\nn_robots = 4\n')
    (run / "checkpoints" / "model_528_steps.zip").write_bytes(b"")
    status = {
        "state": "interrupted",
        "timesteps": 528,
        "total_timesteps": 4096,
        "checkpoint": "checkpoints/model_528_steps.zip",
        "checkpoint_timesteps": 528,
        "model": None,
        "resumed_from": None,
        "signal": "SIGINT",
        "resume_command": "swarm-env train --resume runs/fig7_n4_s0/checkpoints/"
        "model_528_steps.zip",
        "error": None,
        "pid": 1234,
        "updated": "2026-01-01T00:00:00Z",
        "sessions": [{"started": "2026-01-01T00:00:00Z", "start_timesteps": 0}],
    }
    (run / "status.json").write_text(json.dumps(status, indent=2))
    ckpt = run / "checkpoints" / "model_528_steps.zip"
    out = tmp_path / "eval"
    for spec in (f"model:{run}", f"model:{run / 'model.zip'}"):
        assert run_cli(["--policies", spec, "--seeds", "0", "--out", str(out)]) == 2
        assert capsys.readouterr().err.strip().splitlines() == [
            f"swarm-env evaluate: policy {spec!r}: run {run} was interrupted at 528 timesteps "
            f"(status.json); evaluate {ckpt} or resume it with: swarm-env train --resume {ckpt}"
        ]
    assert not out.exists()


def test_module_entry_point_prints_one_line(tmp_path: Path):
    a_file = tmp_path / "taken"
    a_file.write_text("")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "training.commands.evaluate",
            "--policies",
            "zero",
            "--out",
            str(a_file),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"swarm-env evaluate: --out {a_file}: exists and is not a folder"
    ]


# ---- a saved SB3 model ------------------------------------------------------------------------
def test_a_saved_sb3_model_is_evaluated_from_its_zip(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    pytest.importorskip("stable_baselines3")
    vec_env = pytest.importorskip("training.sb3.vec_env")
    from stable_baselines3 import PPO

    env_kwargs = {"scenario": "open", "n_robots": 4, "max_cycles": 16}
    venv = vec_env.FlockingVecEnv(n_worlds=1, seed=0, **env_kwargs)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    run = tmp_path / "run"
    run.mkdir()
    model.save(run / "model.zip")
    venv.close()
    # The training config beside the model, as swarm-env train writes it (env table only).
    (run / "config.toml").write_text('[env]\nscenario = "open"\nn_robots = 4\nframe = "goal"\n')

    spec = f"model:{run / 'model.zip'}"
    res = ev.evaluate_policies(
        {spec: ev.policy_from_spec(spec), "zip": ev.policy_from_spec(str(run / "model.zip"))},
        ["open"],
        [3, 3],
        {"n_robots": 4, "max_cycles": 16},
        progress=False,
        n_resamples=FAST_CI,
    )
    # Deterministic predictions: the same model by either name gives the same episodes,
    # and identical seeds give a zero-width CI.
    a = res.get(spec, "open", "final_goal_progress")
    b = res.get("zip", "open", "final_goal_progress")
    assert a == b and a.low == a.high and a.n == 2
    assert math.isfinite(res.get(spec, "open", "episode_reward_per_robot").mean)

    # Evaluating in another observation frame than the model was trained in is flagged.
    with pytest.warns(UserWarning, match=r"trained with frame='goal' \(here 'random'\)"):
        ev.evaluate_policies(
            {spec: ev.policy_from_spec(spec)},
            ["open"],
            [0],
            {"n_robots": 4, "max_cycles": 4, "frame": "random"},
            progress=False,
        )

    # Through the CLI, a run folder works too; an env that does not fit the model is exit 2.
    out = tmp_path / "eval"
    base = ["--scenarios", "open", "--seeds", "0", "--n-robots", "4", "--max-cycles", "8"]
    base += ["--no-progress", "--no-plots", "--resamples", "100", "--out", str(out)]
    assert evaluate_cmd.main([*base, "--policies", f"model:{run}", "zero"]) == 0
    assert (out / "results.csv").is_file()
    with pytest.warns(UserWarning, match=r"n_neighbors=16 \(here 4\)"):
        assert run_cli([*base, "--policies", spec, "--n-neighbors", "4"]) == 2
    assert f"policy {spec!r} expects observations of shape" in capsys.readouterr().err


def test_observation_mismatch_names_the_differing_parameters():
    from swarm_env.params import FlockingParams

    here = FlockingParams(n_robots=5, frame="goal", sensing_radius=3.5)
    assert ev.observation_mismatch({"n_robots": 50, "scenario": "fig9"}, here) == ""
    assert ev.observation_mismatch({"sensing_radius": 3.5}, here) == ""
    differ = ev.observation_mismatch({"frame": "random", "sensing_radius": 6}, here)
    assert differ == "frame='random' (here 'goal'), sensing_radius=6.0 (here 3.5)"


def test_n_neighbors_all_reaches_the_env_and_a_typo_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--n-neighbors all`` is the env's ``n_neighbors="all"`` (K = n_robots − 1); any other
    word is one line naming both forms."""
    parser = evaluate_cmd.build_parser()
    assert parser.parse_args(["--n-neighbors", " ALL "]).n_neighbors == "all"
    assert parser.parse_args(["--n-neighbors", "6"]).n_neighbors == 6
    with pytest.raises(SystemExit):
        parser.parse_args(["--n-neighbors", "al"])
    assert "'al' is not an int >= 1 or 'all'" in capsys.readouterr().err
    out = tmp_path / "eval"
    argv = ["--scenarios", "open", "--seeds", "0", "--n-robots", "4", "--max-cycles", "4"]
    argv += ["--no-progress", "--no-plots", "--resamples", "100", "--out", str(out)]
    assert evaluate_cmd.main([*argv, "--policies", "rules", "--n-neighbors", "all"]) == 0
    assert '"n_neighbors": "all"' in (out / "results.json").read_text()


def test_evaluate_records_its_command_and_commit(tmp_path: Path) -> None:
    """The output folder says what wrote it, as the leaderboard's page does."""
    from training.evaluation.report import source_commit

    out = tmp_path / "eval"
    argv = ["--scenarios", "open", "--seeds", "0", "--n-robots", "4", "--max-cycles", "4"]
    argv += ["--no-progress", "--no-plots", "--resamples", "100", "--out", str(out)]
    assert evaluate_cmd.main([*argv, "--policies", "zero"]) == 0
    doc = json.loads((out / "results.json").read_text())
    command = "swarm-env evaluate " + " ".join(argv) + " --policies zero"
    assert doc["command"] == command
    assert doc["commit"] == source_commit() != ""
    head = (out / "results.md").read_text().split("\n")[2]
    assert head == f"Written by `{command}` at commit {doc['commit']}."
