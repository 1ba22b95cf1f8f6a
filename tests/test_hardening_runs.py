"""Issue 23, classes 1, 2, 3 and 11(b): output folders claimed atomically, a checkpoint that
finds its run's config, a resume that refuses an edited config, a policy spec with a key
given twice."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from shared import TINY_TRAIN

from swarm_env.clitools import CommandError, claims_env, output_dir, release

ROOT = Path(__file__).resolve().parents[1]


# ---- class 1: output folders are claimed, not checked then created ---------------------------
CHOOSER = """
import sys, time
from pathlib import Path
start, what, out = float(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
while time.time() < start:
    pass
if what == "output_dir":
    from swarm_env.clitools import output_dir
    chosen = output_dir(out)
else:
    from training.runs.folder import choose_run_dir
    chosen, _ = choose_run_dir(out, overwrite=False)
time.sleep(0.5)  # the command's work, before it writes its first file
chosen.mkdir(parents=True, exist_ok=True)
(chosen / "result.txt").write_text("mine")
print(chosen)
"""


def _choose_together(what: str, out: Path, n: int) -> list[str]:
    """``n`` processes that choose a folder for ``out`` at the same instant, each working a
    while before writing its first file; the folders they chose."""
    start = time.time() + 2.0  # every process is up (imports done) by then
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CHOOSER, str(start), what, str(out)],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(n)
    ]
    chosen = []
    for p in procs:
        stdout, _ = p.communicate(timeout=60)
        assert p.returncode == 0
        chosen.append(stdout.strip())
    return chosen


@pytest.mark.parametrize("what", ["output_dir", "choose_run_dir"])
def test_commands_started_together_claim_distinct_folders(tmp_path: Path, what: str) -> None:
    out = tmp_path / "runs" / "fig7_n4_s0"
    chosen = _choose_together(what, out, 4)
    names = sorted(Path(c).name for c in chosen)
    assert names == ["fig7_n4_s0", "fig7_n4_s0_2", "fig7_n4_s0_3", "fig7_n4_s0_4"]
    for c in chosen:
        assert (Path(c) / "result.txt").read_text() == "mine"


def test_commands_started_together_on_an_existing_empty_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()  # empty: free, but only for one of them
    chosen = _choose_together("output_dir", out, 3)
    assert sorted(Path(c).name for c in chosen) == ["out", "out_2", "out_3"]


HOLDER = """
import sys, time
from pathlib import Path
from swarm_env.clitools import output_dir
print(output_dir(Path(sys.argv[1])), flush=True)
time.sleep(60)
"""


def _holder(out: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == str(out)  # claimed, folder not made yet
    return proc


def test_a_folder_claimed_by_a_live_process_is_not_free(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _holder(out)
    try:
        assert not out.exists()
        assert output_dir(out) == tmp_path / "out_2"
        with pytest.raises(CommandError, match="another swarm-env command is writing it"):
            output_dir(out, overwrite=True)
    finally:
        proc.kill()
        proc.wait()
    # The claim ends with its process: the folder, still absent, is free again.
    release(tmp_path / "out_2")
    assert output_dir(out) == out
    release(out)


def test_a_child_takes_over_the_claims_its_parent_made_for_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert output_dir(out) == out  # this process holds it now
    code = "import sys; from pathlib import Path; from swarm_env.clitools import output_dir; "
    code += "print(output_dir(Path(sys.argv[1])))"

    def child(env: dict[str, str]) -> str:
        return subprocess.run(
            [sys.executable, "-c", code, str(out)],
            cwd=ROOT,
            env={**os.environ, **env},
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()

    assert child({}) == str(tmp_path / "out_2")  # a stranger
    assert child(claims_env([out])) == str(out)  # the child it was claimed for
    release(out)


def test_the_same_process_may_choose_its_own_unused_folder_again(tmp_path: Path) -> None:
    # A command that failed after choosing leaves nothing, and the next one in the same
    # process (a test, a notebook) gets the same folder.
    out = tmp_path / "out"
    assert output_dir(out) == out
    assert output_dir(out) == out
    out.mkdir()
    (out / "f").write_text("x")
    assert output_dir(out) == tmp_path / "out_2"
    assert not list(tmp_path.glob(".*"))  # nothing written beside the output
    release(tmp_path / "out_2")


def test_seeds_in_parallel_children_write_the_folders_their_parent_chose(
    tmp_path: Path,
) -> None:
    from training.commands import train as train_cli

    args = train_cli.build_parser().parse_args(
        ["--seeds", "0", "1", "--jobs", "2", "--output-dir", str(tmp_path), "--n-robots", "4"]
    )
    runs = train_cli.plan_seeds(args)  # this process claims both folders
    code = (
        "import sys; from pathlib import Path; from training.runs.folder import choose_run_dir; "
        "print(choose_run_dir(Path(sys.argv[1]), False)[0])"
    )
    for r in runs:
        base = str(r.plan.run_dir)

        def child(env: dict[str, str], base: str = base) -> str:
            return subprocess.run(
                [sys.executable, "-c", code, base],
                cwd=ROOT,
                env=env,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()

        assert child(dict(os.environ)) == base + "_2"  # a stranger: the folder is taken
        assert child(train_cli.child_env(r)) == base  # the seed's child: its folder
        release(r.plan.run_dir)


# ---- class 11(b): a repeated key in a policy spec --------------------------------------------
@pytest.mark.parametrize(
    "spec",
    [
        "olfati-saber:kappa=1,kappa=2",
        "olfati-saber:kappa=1, kappa=1",
        "reynolds:w_sep=1,w_coh=2,w_sep=3",
    ],
)
def test_a_policy_spec_refuses_a_key_given_twice(spec: str) -> None:
    from training.evaluation.specs import policy_from_spec

    key = spec.split(":")[1].split("=")[0]
    with pytest.raises(ValueError, match=f"{key.strip()!r} given twice"):
        policy_from_spec(spec)


def test_a_policy_spec_with_distinct_keys_still_works() -> None:
    from training.evaluation.specs import policy_from_spec

    assert callable(policy_from_spec("olfati-saber:kappa=1.3,c1_gamma=2"))


# ---- a residual run with checkpoints, for classes 2 and 3 -----------------------------------
@pytest.fixture(scope="module")
def residual_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A residual run of 512 timesteps with checkpoints at 256 and 512."""
    from training.commands.train import main

    out = tmp_path_factory.mktemp("hardening")
    code = main(
        [
            *TINY_TRAIN,
            f"--output-dir={out}",
            "--run-name=res",
            "--total-timesteps=512",
            "--set=residual.base=rules",
            "--set=residual.scale=0.5",
            "--set=residual.critic_timesteps=0",
            "--set=checkpoint_every=256",
        ]
    )
    assert code == 0
    run = out / "res"
    assert (run / "checkpoints" / "model_256_steps.zip").is_file()
    return run


@pytest.fixture
def run_copy(residual_run: Path, tmp_path: Path) -> Path:
    """A copy of the residual run to edit."""
    run = tmp_path / "runs" / "res"
    shutil.copytree(residual_run, run)
    config = run / "config.toml"  # branches go beside the copy (output_dir is resumable)
    text = config.read_text().replace(str(residual_run.parent), str(run.parent))
    config.write_text(text)
    return run


# ---- class 2: a checkpoint acts with its run's config, or is refused -------------------------
def test_a_residual_checkpoint_acts_as_the_rules_plus_its_correction(residual_run: Path) -> None:
    from swarm_env import flocking_v0
    from training.evaluation.specs import policy_from_spec
    from training.sb3.residual import ResidualPolicy

    for spec in (
        f"model:{residual_run / 'checkpoints' / 'model_256_steps.zip'}",
        str(residual_run / "checkpoints" / "model_512_steps.zip"),  # a bare PATH.zip too
    ):
        policy = policy_from_spec(spec)(flocking_v0.parallel_env(scenario="fig7", n_robots=4))
        assert isinstance(policy, ResidualPolicy)
        assert policy.scale == 0.5


def strip_embedded_config(path: Path) -> None:
    """Rewrite the zip at ``path`` without the config it carries: a checkpoint as every one
    saved before the trainer embedded its run's config."""
    import json
    import zipfile

    from training.runs.folder import EMBEDDED_KEY

    with zipfile.ZipFile(path) as z:
        members = {name: z.read(name) for name in z.namelist()}
    data = json.loads(members["data"])
    del data[EMBEDDED_KEY]
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as z:
        for name, blob in members.items():
            z.writestr(name, blob)


@pytest.mark.parametrize(
    "where", ["orphan/checkpoints/model_256_steps.zip", "elsewhere/model_256_steps.zip"]
)
def test_a_checkpoint_without_its_run_config_is_refused(
    residual_run: Path, tmp_path: Path, where: str
) -> None:
    """Out of its run folder, a checkpoint that carries no config (as before the trainer
    embedded it) is refused; one that carries it acts as it was trained."""
    from swarm_env import flocking_v0
    from training.evaluation.specs import policy_from_spec
    from training.sb3.residual import ResidualPolicy

    ckpt = tmp_path / where
    ckpt.parent.mkdir(parents=True)
    shutil.copy(residual_run / "checkpoints" / "model_256_steps.zip", ckpt)
    policy = policy_from_spec(f"model:{ckpt}")(flocking_v0.parallel_env(n_robots=4))
    assert isinstance(policy, ResidualPolicy)  # the config it carries
    strip_embedded_config(ckpt)
    with pytest.raises(ValueError, match="a checkpoint of swarm-env train, but its run folder"):
        policy_from_spec(f"model:{ckpt}")


def test_a_checkpoint_with_its_config_copied_beside_it_works(
    residual_run: Path, tmp_path: Path
) -> None:
    from swarm_env import flocking_v0
    from training.evaluation.specs import policy_from_spec
    from training.sb3.residual import ResidualPolicy

    ckpt = tmp_path / "model_256_steps.zip"
    shutil.copy(residual_run / "checkpoints" / "model_256_steps.zip", ckpt)
    shutil.copy(residual_run / "config.toml", tmp_path / "config.toml")
    policy = policy_from_spec(f"model:{ckpt}")(flocking_v0.parallel_env(n_robots=4))
    assert isinstance(policy, ResidualPolicy)


def test_the_config_files_of_a_checkpoint_are_its_runs(residual_run: Path) -> None:
    # What the leaderboard's fingerprint of a model digests beside the zip.
    from training.evaluation.specs import run_config_files

    ckpt = residual_run / "checkpoints" / "model_256_steps.zip"
    assert run_config_files(ckpt) == [residual_run / "config.toml"]
    assert run_config_files(residual_run / "model.zip") == [residual_run / "config.toml"]


def test_the_interrupted_run_message_names_a_checkpoint_that_acts_as_the_run(
    run_copy: Path,
) -> None:
    from swarm_env import flocking_v0
    from training.evaluation.specs import policy_from_spec
    from training.sb3.residual import ResidualPolicy

    (run_copy / "model.zip").unlink()
    status = json.loads((run_copy / "status.json").read_text())
    status.update(state="interrupted", checkpoint="checkpoints/model_512_steps.zip")
    (run_copy / "status.json").write_text(json.dumps(status))
    with pytest.raises(FileNotFoundError, match=r"evaluate (.*) or resume it") as e:
        policy_from_spec(f"model:{run_copy}")
    named = Path(str(e.value).split("evaluate ")[1].split(" or resume")[0])
    policy = policy_from_spec(f"model:{named}")(flocking_v0.parallel_env(n_robots=4))
    assert isinstance(policy, ResidualPolicy)


# ---- class 3: a resume refuses a config.toml edited since the run started --------------------
def _interrupted_at_512(run: Path) -> Path:
    """Mark the run as interrupted at its last checkpoint (as a signal leaves it)."""
    status = json.loads((run / "status.json").read_text())
    status.update(
        state="interrupted",
        checkpoint="checkpoints/model_512_steps.zip",
        checkpoint_timesteps=512,
        timesteps=512,
    )
    (run / "status.json").write_text(json.dumps(status))
    return run / "checkpoints" / "model_512_steps.zip"


def _plan(argv: list[str]) -> Any:
    """``swarm-env train``'s plan of ``argv`` (a resume): checked, nothing written."""
    from training.commands import train as train_cli

    return train_cli.plan_resume(train_cli.build_parser().parse_args(argv))


EDITS = [
    ('scenario = "fig7"', 'scenario = "corridor"'),
    ("n_robots = 4", "n_robots = 5"),
    ("seed = 0", "seed = 3"),
    ('base = "rules"', 'base = ""'),
    ("[ppo]\nlearning_rate = 0.0003", "[ppo]\nlearning_rate = 0.001"),
]
EDIT_IDS = ["scenario", "n_robots", "seed", "residual.base", "ppo.learning_rate"]


def test_the_status_records_the_digest_of_the_config_the_run_started_with(
    residual_run: Path,
) -> None:
    from training.runs.config import load_config
    from training.runs.folder import config_digest

    status = json.loads((residual_run / "status.json").read_text())
    assert status["config_digest"] == config_digest(load_config(residual_run / "config.toml"))


@pytest.mark.parametrize("edit", EDITS, ids=EDIT_IDS)
@pytest.mark.parametrize("in_place", [True, False], ids=["in-place", "branch"])
def test_a_resume_refuses_an_edited_config(
    run_copy: Path, edit: tuple[str, str], in_place: bool
) -> None:
    ckpt = (
        _interrupted_at_512(run_copy)
        if in_place
        else run_copy / "checkpoints" / "model_256_steps.zip"
    )
    text = (run_copy / "config.toml").read_text()
    assert edit[0] in text
    (run_copy / "config.toml").write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(CommandError, match=r"was edited since the run started") as e:
        _plan(["--resume", str(ckpt), "--total-timesteps=1024"])
    message = str(e.value)
    assert "\n" not in message
    assert f"init_from={ckpt}" in message  # how to branch


def test_a_resume_still_takes_the_resumable_changes(run_copy: Path) -> None:
    ckpt = _interrupted_at_512(run_copy)
    text = (run_copy / "config.toml").read_text()
    # total_timesteps, as a previous in-place resume with --total-timesteps leaves it.
    (run_copy / "config.toml").write_text(
        text.replace("total_timesteps = 512", "total_timesteps = 768")
    )
    plan = _plan(["--resume", str(ckpt), "--total-timesteps=1024", "--torch-threads=1"])
    assert plan.in_place and plan.cfg.total_timesteps == 1024
    release(run_copy)


def test_a_run_without_a_digest_resumes_with_a_warning(
    run_copy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from training.runs.folder import RunRecord, config_digest

    ckpt = _interrupted_at_512(run_copy)
    status = json.loads((run_copy / "status.json").read_text())
    del status["config_digest"]  # a run started before digests were kept
    (run_copy / "status.json").write_text(json.dumps(status))
    plan = _plan(["--resume", str(ckpt), "--total-timesteps=1024"])
    assert plan.in_place
    err = capsys.readouterr().err
    assert "records no config digest" in err and "resuming with it as it is" in err
    # The in-place resume records the digest from now on.
    record = RunRecord.start(run_copy, plan.cfg, 512, ckpt, in_place=True)
    assert record.status["config_digest"] == config_digest(plan.cfg)
    release(run_copy)


def test_the_branch_the_refusal_names_trains_the_edited_config(run_copy: Path) -> None:
    import shlex

    from training.commands.train import main

    ckpt = run_copy / "checkpoints" / "model_256_steps.zip"
    text = (run_copy / "config.toml").read_text()
    (run_copy / "config.toml").write_text(text.replace("n_robots = 4", "n_robots = 5"))
    with pytest.raises(CommandError) as e:
        _plan(["--resume", str(ckpt)])
    command = shlex.split(str(e.value).split("as a new run: ")[1])
    assert command[:2] == ["swarm-env", "train"]
    assert main([*command[2:], "--total-timesteps=256", "--no-progress-bar"]) == 0
    branch = run_copy.parent / "res_2"  # beside it, by the output-folder rule
    assert (branch / "model.zip").is_file()
    assert "n_robots = 5" in (branch / "config.toml").read_text()


def test_a_finished_run_in_this_process_no_longer_holds_its_folder(residual_run: Path) -> None:
    # Trained in this process (the fixture): once the run ended, another process may
    # --overwrite it (a live run's folder is refused: test_a_folder_claimed_by_a_live_...).
    code = (
        "import sys; from pathlib import Path; from training.runs.folder import choose_run_dir; "
        "print(choose_run_dir(Path(sys.argv[1]), True))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(residual_run)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"({residual_run!r}, True)"
