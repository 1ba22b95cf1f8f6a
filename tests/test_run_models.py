"""``swarm-env run --policy model:PATH``: a learned model filmed and scored like the rules.

Two tiny models are trained here (256 timesteps each, 4 robots): one for the env's default
observations, one with 3 neighbour slots, which no default env can feed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from shared import TINY_TRAIN

from swarm_env.cli import main
from swarm_env.episode import run_episode, to_jsonable
from swarm_env.render import PALETTE, ROBOT_COLOR
from training.evaluation.specs import checked_factory, model_policy
from training.sb3.vec_env import THREAD_VARIABLES

TRAIN = [
    "train",
    *TINY_TRAIN,
    "--set=ppo.n_epochs=1",  # the later --set wins
    "--total-timesteps=256",
    "--checkpoint-every=0",
]
TINY = ["--n-robots", "6", "--max-cycles", "10", "--no-progress"]
FILES = {"episode.gif", "fig8_neighbors_at_du.png", "swarms.png", "metrics.json"}
FRAME_SIZE = 640


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Run folders of two finished tiny trainings: "default" and "k3" (3 neighbour slots)."""
    out = tmp_path_factory.mktemp("models")
    assert main([*TRAIN, f"--output-dir={out}", "--run-name=default"]) == 0
    assert main([*TRAIN, f"--output-dir={out}", "--run-name=k3", "--set=env.n_neighbors=3"]) == 0
    return {"default": out / "default", "k3": out / "k3"}


def metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def test_a_model_gets_the_rules_files_in_a_folder_named_after_its_run(
    runs: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import imageio.v3 as iio
    import torch

    monkeypatch.chdir(tmp_path)
    spec = f"model:{runs['default']}"
    threads = torch.get_num_threads()
    # What a fresh process has: torch's default count (one per core, as its inter-op pool)
    # and no thread variable; the model's loading sets it to one (apply_torch_threads).
    for name in THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    torch.set_num_threads(torch.get_num_interop_threads())
    try:
        assert main(["run", "--policy", spec, *TINY, "--frame-every", "5"]) == 0
        assert torch.get_num_threads() == 1  # as in training: a thread per core is slower
    finally:
        torch.set_num_threads(threads)
    out = Path("runs") / "run-model-default-fig7-n6-seed0"
    assert {p.name for p in out.iterdir()} == FILES
    assert all((out / name).stat().st_size > 0 for name in FILES)
    printed = capsys.readouterr().out
    assert f"policy {spec}: fig7, N = 6" in printed and f"wrote {out}/" in printed
    doc = metrics(out)
    assert doc["policy"] == spec and doc["behaviors"] == []
    assert doc["summary"]["steps"] == 10 and sum(doc["summary"]["final_neighbor_histogram"]) == 6
    # The model's episode, not the rules': the same as running the model directly.
    env_kwargs = {"scenario": "fig7", "n_robots": 6, "max_cycles": 10}
    rec, _ = run_episode(env_kwargs, 0, checked_factory(spec, model_policy(spec), 0))
    assert doc["summary"] == to_jsonable(rec.summary())
    assert doc["series"]["final_positions"] == to_jsonable(rec.final_positions)
    # Robots in one colour, under a legend that names the model and shows no swatch.
    frames = np.asarray(iio.imread(out / "episode.gif", index=None))[..., :3]
    assert frames.shape[1] > FRAME_SIZE
    assert np.all(frames[:, :FRAME_SIZE] == ROBOT_COLOR, axis=-1).sum() > 0
    for code in (1, 3):  # partition and isolated (unification's green is the goal's too)
        assert np.all(frames == PALETTE[code], axis=-1).sum() == 0
    assert np.all(frames[0, FRAME_SIZE:] == ROBOT_COLOR, axis=-1).sum() == 0


def test_a_run_folder_its_model_zip_and_a_bare_zip_path_are_the_same_model(
    runs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    zip_path = runs["default"] / "model.zip"
    specs = [f"model:{runs['default']}", f"model:{zip_path}", str(zip_path)]
    for spec in specs:
        assert main(["run", "--policy", spec, *TINY, "--video", "none", "--overwrite"]) == 0
    # One folder name for the one model; --overwrite wrote each run into it.
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["run-model-default-fig7-n6-seed0"]
    assert metrics(tmp_path / "runs" / "run-model-default-fig7-n6-seed0")["policy"] == specs[-1]


def test_a_model_trained_for_other_observations_is_refused_before_any_work(
    runs: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    spec = f"model:{runs['k3']}"
    with pytest.warns(UserWarning, match=r"n_neighbors=3 \(here 16\)"):
        assert main(["run", "--policy", spec, *TINY]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("swarm-env run: "), err
    assert f"policy {spec!r} expects observations of shape" in err
    assert list(tmp_path.iterdir()) == []  # no run folder
