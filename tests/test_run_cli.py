"""``swarm-env run`` (the quick start's main job) end to end on a small swarm, for the rules
and the built-in comparators (learned models: ``test_run_models.py``), the legend of its
video, the output rule of ``run``, ``reproduce`` and ``sweep``, and ``reproduce --quick``
(slow)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines import BEHAVIORS
from baselines import reproduce as R
from baselines.simple import RandomPolicy
from swarm_env.cli import main
from swarm_env.episode import run_episode, to_jsonable
from swarm_env.render import PALETTE, ROBOT_COLOR
from training.evaluation.specs import policy_name

ROOT = Path(__file__).resolve().parents[1]
FRAME_SIZE = 640  # the env's rgb_array frames are 640 x 640; the legend goes below

TINY = ["--n-robots", "6", "--max-cycles", "10", "--video", "none", "--no-progress"]


def test_run_writes_its_figures_video_and_a_loadable_metrics_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = ["run", "--n-robots", "12", "--max-cycles", "30", "--out", str(out)]
    assert main([*argv, "--video", "gif", "--frame-every", "10", "--no-progress"]) == 0
    for name in ("episode.gif", "fig8_neighbors_at_du.png", "swarms.png", "metrics.json"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "metrics.json").read_text())
    series = doc["series"]
    assert series["n_robots"] == 12
    assert len(series["final_positions"]) == 12  # (N, 2) array, as a list of pairs
    assert all(len(p) == 2 and all(math.isfinite(v) for v in p) for p in series["final_positions"])
    summary = doc["summary"]
    assert summary["steps"] == 30 and summary["n_robots"] == 12
    assert summary["final_n_components"] >= 1
    assert sum(summary["final_neighbor_histogram"]) == 12
    printed = capsys.readouterr().out
    assert "Lee-Chong rule policy" in printed and "metrics.json" in printed
    psi6 = " / ".join(
        f"{summary[k]:.2f}"
        for k in ("final_psi6_local", "final_psi6_six_nearest", "final_psi6_global")
    )
    assert f"ψ6: within 1.2 d_u / six nearest / global (final)  {psi6}" in printed


def gif_frames(path: Path) -> np.ndarray:
    import imageio.v3 as iio

    return np.asarray(iio.imread(path, index=None))[..., :3]


def pixels_of(frames: np.ndarray, colour: tuple[int, int, int] | np.ndarray) -> int:
    return int(np.all(frames == np.asarray(colour, dtype=np.uint8), axis=-1).sum())


def test_the_rules_video_colours_robots_by_behaviour_under_a_legend_of_the_colours(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    argv = ["run", "--n-robots", "12", "--max-cycles", "20", "--frame-every", "10"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    frames = gif_frames(out / "episode.gif")
    assert frames.shape[1] > FRAME_SIZE and frames.shape[2] == FRAME_SIZE
    picture, legend = frames[:, :FRAME_SIZE], frames[:, FRAME_SIZE:]
    # One swatch per behaviour, in the colour its robots are drawn in (exact: a GIF keeps
    # these few colours), and the legend is the same under every frame.
    for code in range(len(BEHAVIORS)):
        assert pixels_of(legend[0], PALETTE[code]) > 20, BEHAVIORS[code]
    assert all(np.array_equal(legend[0], other) for other in legend[1:])
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["policy"] == "rules" and doc["behaviors"] == list(BEHAVIORS)
    # Robots of a behaviour used in the last frame's step are drawn in its colour.
    used = [code for code, n in enumerate(doc["series"]["behavior_counts"][-1]) if n]
    assert used and all(pixels_of(picture[-1], PALETTE[code]) > 0 for code in used)


@pytest.mark.parametrize("policy", ["zero", "random"])
def test_a_comparator_gets_the_same_files_in_a_folder_named_after_it(
    policy: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["run", "--policy", policy, "--n-robots", "6", "--max-cycles", "10"]
    assert main([*argv, "--seed", "3", "--frame-every", "5", "--no-progress"]) == 0
    out = Path("runs") / f"run-{policy}-fig7-n6-seed3"
    names = {"episode.gif", "fig8_neighbors_at_du.png", "swarms.png", "metrics.json"}
    assert {p.name for p in out.iterdir()} == names
    assert all((out / name).stat().st_size > 0 for name in names)
    printed = capsys.readouterr().out
    assert f"policy {policy}: fig7, N = 6" in printed and f"wrote {out}/" in printed
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["policy"] == policy and doc["behaviors"] == []
    assert doc["summary"]["steps"] == 10 and sum(doc["summary"]["final_neighbor_histogram"]) == 6
    # Robots in one colour, a legend that names the policy and shows no behaviour swatch.
    frames = gif_frames(out / "episode.gif")
    assert pixels_of(frames[:, :FRAME_SIZE], ROBOT_COLOR) > 0
    for code in (1, 3):  # partition and isolated (unification's green is the goal's too)
        assert pixels_of(frames, PALETTE[code]) == 0
    legend = frames[0, FRAME_SIZE:]
    assert pixels_of(legend, ROBOT_COLOR) == 0 and np.all(legend < 60, axis=-1).sum() > 30
    # The episode is the policy's, seeded by --seed: the same as run directly.
    env_kwargs = {"scenario": "fig7", "n_robots": 6, "max_cycles": 10}
    if policy == "random":
        rec, _ = run_episode(env_kwargs, 3, lambda env: RandomPolicy(env, seed=3))
        assert doc["summary"] == to_jsonable(rec.summary())
    else:
        assert doc["series"]["goal_progress"] == [0.0] * len(doc["series"]["t"])


def test_rules_under_a_reading_run_that_reading(tmp_path: Path) -> None:
    """``--policy rules:hybrid`` acts as ``LeeChongPolicy(env, reading="hybrid")``, in a folder
    of its own name; the reading matters (its episode differs from the default's)."""
    from baselines import LeeChongPolicy

    env_kwargs = {"scenario": "open", "n_robots": 6, "max_cycles": 10}
    argv = ["run", "--scenario", "open", *TINY, "--out"]
    assert main([*argv, str(tmp_path / "h"), "--policy", "rules:hybrid"]) == 0
    assert main([*argv, str(tmp_path / "d"), "--policy", "rules"]) == 0
    hybrid = json.loads((tmp_path / "h" / "metrics.json").read_text())["summary"]
    default = json.loads((tmp_path / "d" / "metrics.json").read_text())["summary"]
    rec, _ = run_episode(env_kwargs, 0, lambda env: LeeChongPolicy(env, reading="hybrid"))
    assert hybrid == to_jsonable(rec.summary())
    assert hybrid["final_goal_progress"] != default["final_goal_progress"]


def test_policy_name_names_the_run_a_model_comes_from(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Only the files' existence is read here, so empty files stand in for models."""
    run = tmp_path / "my run"
    (run / "checkpoints").mkdir(parents=True)
    for file in (run / "model.zip", run / "checkpoints" / "model_512_steps.zip"):
        file.write_bytes(b"")
    (tmp_path / "loose.zip").write_bytes(b"")
    assert [policy_name(p) for p in ("rules", "random", "zero")] == ["rules", "random", "zero"]
    assert policy_name("rules:hybrid") == "rules-hybrid"
    assert policy_name(f"model:{run}") == "model-my_run"
    assert policy_name(f"model:{run}/model.zip") == "model-my_run"
    assert policy_name(str(run / "model.zip")) == "model-my_run"
    checkpoint = f"model:{run}/checkpoints/model_512_steps.zip"
    assert policy_name(checkpoint) == "model-my_run-model_512_steps"
    assert policy_name(f"model:{tmp_path / 'loose.zip'}") == "model-loose"
    monkeypatch.chdir(run)
    assert policy_name("model:.") == "model-my_run"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        policy_name(f"model:{tmp_path / 'absent'}")


def test_a_bad_policy_is_one_line_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty_run").mkdir()
    cases = [
        ("rulez", "unknown policy 'rulez'"),
        ("rules:hybird", "unknown reading 'hybird' (did you mean 'hybrid'?)"),
        ("rules:", "unknown reading ''"),
        ("model:nowhere", "model file 'nowhere' does not exist"),
        ("nowhere.zip", "model file 'nowhere.zip' does not exist"),
        ("model:empty_run", "empty_run/model.zip' does not exist"),
    ]
    for spec, needle in cases:
        assert main(["run", "--policy", spec, *TINY]) == 2, spec
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("swarm-env run: ") and needle in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty_run"]  # no run folder


def test_a_model_without_the_train_extra_says_what_to_install_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "model.zip").write_bytes(b"")  # found, so the next check is SB3's import
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails, as uninstalled
    assert main(["run", "--policy", "model:model.zip", *TINY]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "stable-baselines3 is not installed" in err and "[train]" in err
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]


def test_run_works_without_torch_and_sb3_and_never_imports_them(tmp_path: Path) -> None:
    """What a user has after ``pip install -e .`` alone: torch and SB3 cannot be imported."""
    code = (
        "import sys\n"
        "for name in ('torch', 'stable_baselines3', 'supersuit', 'tensorboard'):\n"
        "    sys.modules[name] = None\n"
        "from swarm_env.cli import main\n"
        f"rc = main(['run', *{TINY!r}, '--out', {str(tmp_path / 'run')!r}])\n"
        "print('rc', rc)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert done.returncode == 0 and "rc 0" in done.stdout, done.stderr
    assert (tmp_path / "run" / "metrics.json").is_file()


def test_to_jsonable_turns_arrays_and_numpy_scalars_into_plain_json() -> None:
    doc = {
        "a": np.array([[1.0, np.nan], [np.inf, 2.5]]),
        "b": (np.int64(3), np.float32(0.5), np.bool_(True)),
        "c": [np.arange(2)],
    }
    plain = to_jsonable(doc)
    assert plain == {"a": [[1.0, None], [None, 2.5]], "b": [3, 0.5, True], "c": [[0, 1]]}
    json.dumps(plain, allow_nan=False)  # strict JSON: no NaN or inf left


def test_a_second_run_writes_a_fresh_folder_and_says_where(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The rule of every output folder: never overwritten silently (NAME_2 ...), and the
    summary names the folder it wrote; --overwrite writes into the folder as it is."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", *TINY]) == 0
    first = tmp_path / "runs" / "run-fig7-n6-seed0"
    assert f"wrote {Path('runs') / 'run-fig7-n6-seed0'}/" in capsys.readouterr().out
    before = (first / "metrics.json").read_bytes()
    (first / "metrics.json").write_text("{}")  # marks the first run's file
    assert main(["run", *TINY]) == 0
    assert f"wrote {Path('runs') / 'run-fig7-n6-seed0_2'}/" in capsys.readouterr().out
    assert (first / "metrics.json").read_text() == "{}"  # untouched
    assert (first.with_name("run-fig7-n6-seed0_2") / "metrics.json").read_bytes() == before
    assert main(["run", *TINY, "--overwrite"]) == 0
    assert f"wrote {Path('runs') / 'run-fig7-n6-seed0'}/" in capsys.readouterr().out
    assert (first / "metrics.json").read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "run-fig7-n6-seed0",
        "run-fig7-n6-seed0_2",
    ]


def test_reproduce_follows_the_same_rule_and_records_its_regeneration_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The committed report is regenerated by ``--out docs --overwrite``; without
    --overwrite a folder that holds files gets a fresh ``_2`` beside it (checked without
    running the episodes)."""
    monkeypatch.chdir(tmp_path)
    parse = R.reproduce_parser().parse_args
    plan = R.plan_reproduce(parse([]))
    assert plan.out == Path("runs") / "reproduce"
    assert plan.seeds == R.DEFAULT_SEEDS == (0, 1, 2, 79412, 42971)
    assert plan.steps == 1000 and plan.command == "swarm-env reproduce"
    assert len(plan.jobs) == len(R.READINGS) * len(R.experiments(1000, 3000)) * len(R.DEFAULT_SEEDS)
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "environment.md").write_text("")
    assert R.plan_reproduce(parse(["--out", "docs"])).out == Path("docs_2")
    plan = R.plan_reproduce(parse(["--out", "docs", "--overwrite"]))
    assert plan.out == Path("docs")
    assert plan.command == "swarm-env reproduce --out docs --overwrite"
    quick = R.plan_reproduce(parse(["--quick", "--seeds", "4", "--max-cycles", "150"]))
    assert quick.seeds == (4,) and quick.steps == 150
    assert quick.command == "swarm-env reproduce --quick --seeds 4 --max-cycles 150"
    # "." has no name to add _2 to: the fresh folder goes beside the working folder.
    assert R.plan_reproduce(parse(["--out", "."])).out == tmp_path.with_name(f"{tmp_path.name}_2")
    assert R.plan_reproduce(parse(["--out", "docs/.."])).out.name == f"{tmp_path.name}_2"
    assert not any(tmp_path.glob("runs*")) and not any(tmp_path.glob("docs_*"))  # creates nothing


@pytest.mark.slow
def test_reproduce_quick_writes_the_report_and_its_figures(tmp_path: Path) -> None:
    # One seed, 300 steps of every §5 experiment (about 15 s).
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    report = (tmp_path / "reproduction.md").read_text()
    assert "Fig. 11" in report and "**yes**" in report
    figures = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert "fig8_neighbors_n80_100_120.png" in figures and "fig7_n100.gif" in figures
    for name in figures:
        assert (tmp_path / "figures" / name).stat().st_size > 0, name


def test_a_long_policy_name_puts_the_title_on_two_lines() -> None:
    from baselines.run import TITLE_WIDTH, run_title
    from swarm_env.episode import EpisodeRecord

    rec = EpisodeRecord("fig7", 100, 3.5, 101, 0.1)
    assert run_title(rec) == "fig7, N = 100, SB = 3.5 d_u, seed 101"
    assert run_title(rec, "rules") == "rules: fig7, N = 100, SB = 3.5 d_u, seed 101"
    long = "model-fig7_residual_swarm_scale0.1_s0"
    title = run_title(rec, long)
    assert title == f"{long}\nfig7, N = 100, SB = 3.5 d_u, seed 101"
    assert all(len(line) <= TITLE_WIDTH for line in title.splitlines())
