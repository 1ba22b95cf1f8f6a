"""``swarm-env train`` as a command: run folders, resume branches, bad inputs, signals.

Every run here is tiny (2 worlds x 4 robots, rollouts of 256 timesteps), so the file stays
quick; the signal tests start a real process and send it SIGINT or SIGTERM.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import pytest
from shared import TINY_TRAIN as TINY
from stable_baselines3 import PPO

import training.sb3.trainer as trainer_module
from swarm_env.cli import main as cli_main
from training.runs.folder import can_continue_in_place
from training.runs.signals import ForcedStop, SignalStop, TrainingInterrupted
from training.sb3.callbacks import RewardTermsCallback
from training.sb3.vec_env import FlockingVecEnv

ROOT = Path(__file__).resolve().parents[1]
RUN = "fig7_n4_s0"


def train(*args: str) -> int:
    return cli_main(["train", *args])


def digest(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` and its SHA-256: to show a run was left untouched."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def status(run: Path) -> dict:
    return json.loads((run / "status.json").read_text())


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("swarm-env train: ")
    return lines[0]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 1,024-timestep run with checkpoints at 512 and 1,024 (read-only use)."""
    out = tmp_path_factory.mktemp("finished") / "runs"
    argv = [*TINY, "--total-timesteps=1024", "--checkpoint-every=512", f"--output-dir={out}"]
    assert train(*argv) == 0
    return out / RUN


# ---- the run folder ------------------------------------------------------------------------
def test_a_finished_run_has_a_finished_status_and_its_files(finished_run: Path) -> None:
    names = {p.name for p in finished_run.iterdir()}
    assert names == {"config.toml", "status.json", "model.zip", "checkpoints", "tb"}
    st = status(finished_run)
    assert st["state"] == "finished" and st["timesteps"] == 1024 and st["model"] == "model.zip"
    assert st["checkpoint"] == "checkpoints/model_1024_steps.zip"
    assert st["resumed_from"] is None
    assert [s["outcome"] for s in st["sessions"]] == ["finished"]


def test_an_existing_run_folder_gets_the_next_free_name_or_is_overwritten(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "runs"
    argv = [*TINY, "--total-timesteps=256", "--checkpoint-every=0", f"--output-dir={out}"]
    assert train(*argv) == 0
    first = digest(out / RUN)
    assert train(*argv) == 0  # the shared rule: NAME_2 beside a folder that holds files
    assert digest(out / RUN) == first and (out / f"{RUN}_2" / "model.zip").is_file()

    # --overwrite replaces the previous run's files and keeps the user's own.
    (out / RUN / "notes.txt").write_text("mine")
    (out / RUN / "checkpoints").mkdir()
    (out / RUN / "checkpoints" / "model_9999_steps.zip").write_bytes(b"stale")
    assert train(*argv, "--overwrite") == 0
    assert (out / RUN / "notes.txt").read_text() == "mine"
    assert not (out / RUN / "checkpoints").exists()
    assert status(out / RUN)["state"] == "finished"
    assert not (out / f"{RUN}_3").exists()

    # ... but never removes anything from a folder that holds no run.
    other = tmp_path / "other"
    other.mkdir()
    (other / "tb").mkdir()
    capsys.readouterr()
    assert train(*argv, f"--output-dir={tmp_path}", "--run-name=other", "--overwrite") == 2
    assert "holds files but no run" in one_error_line(capsys)
    assert (other / "tb").is_dir()


# ---- resume: a branch never replaces a newer result (fault 1) ----------------------------
def test_resuming_an_older_checkpoint_of_a_finished_run_makes_a_branch(
    finished_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = digest(finished_run)
    ckpt = finished_run / "checkpoints" / "model_512_steps.zip"
    assert train("--resume", str(ckpt), "--total-timesteps=1536") == 0
    assert digest(finished_run) == before  # the parent run is left exactly as it was
    branch = finished_run.with_name(f"{RUN}_from512")
    assert f"as a new run in {branch}" in capsys.readouterr().out
    assert PPO.load(branch / "model.zip", device="cpu").num_timesteps == 1536
    st = status(branch)
    assert st["state"] == "finished" and st["resumed_from"] == str(ckpt.resolve())
    assert sorted(p.name for p in (branch / "checkpoints").iterdir()) == [
        "model_1024_steps.zip",
        "model_1536_steps.zip",
    ]
    # The branch's curve starts at the checkpoint, in its own tb/PPO_1.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    assert [p.name for p in (branch / "tb").iterdir()] == ["PPO_1"]
    acc = EventAccumulator(str(branch / "tb" / "PPO_1"))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("rollout/ep_rew_mean")]
    assert steps and min(steps) > 512 and max(steps) == 1536

    # The same checkpoint again: the next free name, the first branch untouched.
    first_branch = digest(branch)
    assert train("--resume", str(ckpt), "--total-timesteps=768") == 0
    assert digest(branch) == first_branch
    assert status(branch.with_name(f"{RUN}_from512_2"))["state"] == "finished"


def test_resuming_a_finished_runs_model_extends_it_as_a_branch(
    finished_run: Path, tmp_path: Path
) -> None:
    before = digest(finished_run)
    argv = ["--resume", str(finished_run / "model.zip"), "--total-timesteps=1280"]
    assert train(*argv, f"--output-dir={tmp_path}", "--run-name=longer") == 0
    assert digest(finished_run) == before
    assert PPO.load(tmp_path / "longer" / "model.zip", device="cpu").num_timesteps == 1280


def test_resume_refusals_are_one_line_and_write_nothing(
    finished_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    runs = finished_run.parent
    before = sorted(p.name for p in runs.iterdir())
    ckpt = finished_run / "checkpoints" / "model_1024_steps.zip"
    cases = [
        (["--resume", str(ckpt)], "already at 1024 timesteps, total_timesteps is 1024"),
        (["--resume", str(ckpt), "--n-robots=5"], "cannot change ['env']"),
        (["--resume", str(ckpt), "--config", "x.toml"], "drop --config"),
        (["--resume", str(finished_run / "nope.zip")], "no such checkpoint"),
        (
            ["--resume", str(ckpt), "--total-timesteps=2048", f"--run-name={RUN}", "--overwrite"],
            "that is the run of the checkpoint being resumed",
        ),
    ]
    for argv, message in cases:
        assert train(*argv) == 2, argv
        assert message in one_error_line(capsys)
    assert sorted(p.name for p in runs.iterdir()) == before


# ---- bad inputs: one line naming the input, exit 2, nothing written (fault 9) -----------
def _other_spaces_model(path: Path) -> None:
    venv = FlockingVecEnv(n_worlds=1, seed=0, n_robots=4, scenario="fig7", n_neighbors=3)
    PPO("MlpPolicy", venv, n_steps=8, batch_size=8, device="cpu").save(path)


def _flip(data: bytes, at: int) -> bytes:
    """``data`` with one byte changed (SB3 stores its members uncompressed)."""
    return data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1 :]


def _no_data_zip(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("readme.txt", "not a model")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p, good: p.write_text("not a zip at all"), "not a zip file"),
        (lambda p, good: p.write_bytes(good.read_bytes()[:-200]), ""),
        (lambda p, good: p.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2]), ""),
        (lambda p, good: p.write_bytes(_flip(good.read_bytes(), 200)), "fails its CRC check"),
        (lambda p, good: _no_data_zip(p), "not an SB3 model"),
        (lambda p, good: _other_spaces_model(p), "observation space differs from the run's env"),
    ],
    ids=["not-a-zip", "cut-end", "cut-half", "flipped-byte", "zip-without-model", "other-spaces"],
)
def test_a_corrupt_checkpoint_is_one_line_naming_it(
    finished_run: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    make: object,
    message: str,
) -> None:
    # A copy of the run with a bad checkpoint in it, so that only the checkpoint is wrong.
    run = finished_run.parent / "copy_for_bad_ckpt"
    run.mkdir(exist_ok=True)
    (run / "config.toml").write_bytes((finished_run / "config.toml").read_bytes())
    (run / "checkpoints").mkdir(exist_ok=True)
    bad = run / "checkpoints" / "model_1_steps.zip"
    make(bad, finished_run / "model.zip")  # type: ignore[operator]
    before = sorted(p.name for p in finished_run.parent.iterdir())
    capsys.readouterr()
    assert train("--resume", str(bad), "--total-timesteps=4096") == 2
    line = one_error_line(capsys)
    assert f"--resume {bad}: " in line and message in line
    assert sorted(p.name for p in finished_run.parent.iterdir()) == before


def _never(*args: object, **kwargs: object) -> None:
    raise AssertionError("the model was built before the output folder was checked")


@pytest.mark.parametrize("where", ["output-dir-is-a-file", "run-name-is-a-file", "unwritable"])
def test_a_bad_output_folder_is_found_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    monkeypatch.setattr(trainer_module, "make_model", _never)
    monkeypatch.setattr(trainer_module, "make_training_env", _never)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    if where == "output-dir-is-a-file":
        argv, named = [f"--output-dir={a_file}"], str(a_file)
    elif where == "run-name-is-a-file":
        argv, named = [f"--output-dir={tmp_path}", "--run-name=a_file"], str(a_file)
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        if os.access(locked, os.W_OK):  # root ignores permission bits: use a read-only fs
            if not Path("/proc").is_dir():
                pytest.skip("no unwritable folder available")
            locked = Path("/proc")
        argv, named = [f"--output-dir={locked / 'runs'}"], str(locked)
    assert train(*TINY, *argv) == 2
    line = one_error_line(capsys)
    assert "run folder" in line and named in line
    assert sorted(p.name for p in tmp_path.iterdir()) in (["a_file"], ["a_file", "locked"])


@pytest.mark.parametrize("kind", ["a-folder", "not-utf-8"])
def test_a_config_that_cannot_be_read_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    # The rule lives in training.runs.config.read_toml: any unreadable file is a ConfigError.
    path = tmp_path / "cfg.toml"
    if kind == "a-folder":
        path.mkdir()
    else:
        path.write_bytes(b"seed = 1\n# caf\xe9 in Latin-1\n")
    assert train("--config", str(path), f"--output-dir={tmp_path / 'runs'}") == 2
    assert str(path) in one_error_line(capsys)
    assert not (tmp_path / "runs").exists()


# ---- signals (fault 10) ------------------------------------------------------------------
def test_a_second_signal_stops_at_once_and_later_ones_are_ignored() -> None:
    stop = SignalStop(armed=True)
    stop._handle(signal.SIGINT, None)
    assert stop.signum == signal.SIGINT  # recorded: learn() ends at the next step
    with pytest.raises(ForcedStop):
        stop._handle(signal.SIGINT, None)
    stop._handle(signal.SIGTERM, None)  # the clean-up is not cut short
    with pytest.raises(TrainingInterrupted) as e:
        SignalStop(armed=False)._handle(signal.SIGTERM, None)
    assert e.value.exit_code == 143 and "nothing was written" in str(e.value)


def test_only_the_checkpoint_an_interrupted_run_stopped_at_continues_in_place(
    tmp_path: Path,
) -> None:
    run = tmp_path / "r"
    (run / "checkpoints").mkdir(parents=True)
    ckpt = run / "checkpoints" / "model_512_steps.zip"
    older = run / "checkpoints" / "model_256_steps.zip"

    def write(**fields: object) -> None:
        base = {"state": "interrupted", "timesteps": 512, "checkpoint_timesteps": 512}
        base["checkpoint"] = "checkpoints/model_512_steps.zip"
        (run / "status.json").write_text(json.dumps({**base, **fields}))

    write()
    assert can_continue_in_place(run, ckpt)
    assert not can_continue_in_place(run, older)
    write(state="finished")
    assert not can_continue_in_place(run, ckpt)
    write(state="running")  # crashed, or training now: its curve may be past the checkpoint
    assert not can_continue_in_place(run, ckpt)
    write(timesteps=700)  # a forced stop trained past its latest checkpoint
    assert not can_continue_in_place(run, ckpt)
    (run / "status.json").unlink()  # a run folder of an older version
    assert not can_continue_in_place(run, ckpt)


def test_an_interrupt_saves_a_checkpoint_and_resumes_in_place(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The signal path in this process: SIGINT arrives while training steps (no sleeps)."""
    original = RewardTermsCallback._on_step

    def step_then_signal(self: RewardTermsCallback) -> bool:
        if self.model.num_timesteps == 520:  # mid-rollout, past the checkpoint at 512
            os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(RewardTermsCallback, "_on_step", step_then_signal)
    monkeypatch.chdir(tmp_path)
    argv = [*TINY, "--total-timesteps=4096", "--checkpoint-every=512", "--output-dir=runs"]
    assert train(*argv) == 130
    line = one_error_line(capsys)
    run = Path("runs") / RUN
    ckpt = run / "checkpoints" / "model_528_steps.zip"  # the step after the signal
    assert line == (
        f"swarm-env train: interrupted by SIGINT at 528 timesteps; checkpoint {ckpt}; "
        f"resume with: swarm-env train --resume {ckpt}"
    )
    st = status(run)
    assert (st["state"], st["timesteps"], st["checkpoint"]) == (
        "interrupted",
        528,
        str(ckpt.relative_to(run)),
    )
    assert not (run / "model.zip").exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored

    monkeypatch.setattr(RewardTermsCallback, "_on_step", original)
    assert train("--resume", str(ckpt), "--total-timesteps=1024") == 0
    assert f"continuing the interrupted run in {run}" in capsys.readouterr().out
    done = status(run)
    assert done["state"] == "finished" and done["timesteps"] == 1040
    assert [s["outcome"] for s in done["sessions"]] == ["interrupted", "finished"]
    assert sorted(p.name for p in Path("runs").iterdir()) == [RUN]
    assert [p.name for p in (run / "tb").iterdir()] == ["PPO_1"]


def _start(out: Path, name: str) -> subprocess.Popen[str]:
    argv = [*TINY, "--total-timesteps=1000000", "--checkpoint-every=256"]
    cmd = [sys.executable, "-m", "swarm_env.cli", "train", *argv]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [*cmd, f"--output-dir={out.name}", f"--run-name={name}"],
        cwd=out.parent,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A test run as a background job inherits SIGINT ignored; the user's shell would not.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_until_stepping(proc: subprocess.Popen[str], run: Path) -> None:
    """Until the first periodic checkpoint exists: training is past set-up, stepping."""
    deadline = time.monotonic() + 300
    while not (run / "checkpoints" / "model_256_steps.zip").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "training did not start"
        time.sleep(0.05)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_a_signal_saves_a_checkpoint_marks_the_run_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: int, code: int
) -> None:
    out = tmp_path / "runs"
    out.mkdir()
    run = out / "r"
    proc = _start(out, "r")
    _wait_until_stepping(proc, run)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    line = stderr.strip().splitlines()[-1]
    assert len(stderr.strip().splitlines()) == 1, stderr
    name = signal.Signals(sig).name
    assert line.startswith(f"swarm-env train: interrupted by {name} at ")

    st = status(run)
    assert st["state"] == "interrupted" and st["signal"] == name
    assert not (run / "model.zip").exists()  # never mistaken for a finished run
    ckpt = run / st["checkpoint"]
    assert st["checkpoint_timesteps"] == st["timesteps"] >= 256
    assert f"checkpoint {Path('runs') / 'r' / st['checkpoint']}" in line
    assert PPO.load(ckpt, device="cpu").num_timesteps == st["timesteps"]

    # The printed command resumes it in place; the run then finishes in its own folder.
    command = line.split("resume with: ")[1]
    assert command == st["resume_command"]
    args = shlex.split(command)[2:]
    monkeypatch.chdir(out.parent)
    assert train(*args, f"--total-timesteps={st['timesteps'] + 256}") == 0
    done = status(run)
    assert done["state"] == "finished" and (run / "model.zip").is_file()
    assert [s["outcome"] for s in done["sessions"]] == ["interrupted", "finished"]
    assert sorted(p.name for p in out.iterdir()) == ["r"]  # no branch folder
    assert [p.name for p in (run / "tb").iterdir()] == ["PPO_1"]  # one curve goes on


# ---- several seeds: --seeds, --jobs ---------------------------------------------------------
SHORT = [*TINY, "--total-timesteps=256", "--checkpoint-every=0"]


def _config_without_output_dir(run: Path) -> str:
    return "\n".join(
        line
        for line in (run / "config.toml").read_text().splitlines()
        if not line.startswith("output_dir")
    )


def _policy_weights(run: Path) -> dict[str, Any]:
    return PPO.load(run / "model.zip", device="cpu").policy.state_dict()


def test_seeds_train_each_seed_as_its_single_seed_run_would(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    multi, single = tmp_path / "multi", tmp_path / "single"
    assert train(*SHORT, f"--output-dir={multi}", "--seeds", "0", "1") == 0
    assert train(*SHORT, f"--output-dir={single}", "--seed=1") == 0
    assert sorted(p.name for p in multi.iterdir()) == ["fig7_n4_s0", "fig7_n4_s1"]
    for seed in (0, 1):
        st = status(multi / f"fig7_n4_s{seed}")
        assert st["state"] == "finished" and st["timesteps"] == 256
    # The same config (run_name stays automatic) and the same training as `--seed 1`.
    assert _config_without_output_dir(multi / "fig7_n4_s1") == _config_without_output_dir(
        single / "fig7_n4_s1"
    )
    a, b = _policy_weights(multi / "fig7_n4_s1"), _policy_weights(single / "fig7_n4_s1")
    assert all(a[k].equal(b[k]) for k in a)
    assert not all(a[k].equal(v) for k, v in _policy_weights(multi / "fig7_n4_s0").items())
    out = capsys.readouterr().out
    assert "seeds 0 1: 2 finished" in out
    assert f"  seed 1: finished     {multi / 'fig7_n4_s1'}" in out

    # A run name gets the seed as a suffix; an existing folder the next free name, as always.
    assert train(*SHORT, f"--output-dir={multi}", "--run-name=exp", "--seeds", "3", "4") == 0
    assert 'run_name = "exp_s3"' in (multi / "exp_s3" / "config.toml").read_text()
    assert train(*SHORT, f"--output-dir={multi}", "--seeds", "0", "1") == 0
    assert status(multi / "fig7_n4_s1_2")["state"] == "finished"
    assert sorted(p.name for p in multi.iterdir()) == [
        "exp_s3",
        "exp_s4",
        "fig7_n4_s0",
        "fig7_n4_s0_2",
        "fig7_n4_s1",
        "fig7_n4_s1_2",
    ]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--seeds", "0", "1", "--seed=2"], "--seeds and --seed: give one of them"),
        (["--seeds", "0", "--resume=x.zip"], "--seeds starts new runs; --resume continues one"),
        (["--seeds", "0", "0"], "--seeds: 0 given twice"),
        (["--jobs=2"], "--jobs runs several --seeds at once: give --seeds"),
        (["--seeds", "0", "--print-config"], "--print-config prints one run's config"),
        (["--seeds", "0", "1", "--set=ppo.n_epochs=0"], "ppo.n_epochs"),
        (["--seeds", "0", "--jobs=0"], "--jobs: '0' is not an int >= 1"),
    ],
)
def test_seeds_refusals_are_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    out = tmp_path / "runs"
    try:
        code = train(*SHORT, f"--output-dir={out}", *extra)
    except SystemExit as e:  # argparse's own errors
        code = int(e.code or 0)
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_seed_whose_folder_cannot_be_written_stops_all_before_any_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "runs"
    out.mkdir()
    (out / "fig7_n4_s1").write_text("a file where seed 1's folder goes")
    assert train(*SHORT, f"--output-dir={out}", "--seeds", "0", "1") == 2
    assert "fig7_n4_s1: exists and is not a folder" in one_error_line(capsys)
    assert sorted(p.name for p in out.iterdir()) == ["fig7_n4_s1"]


def test_a_failing_seed_does_not_hide_the_others(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import training.sb3.trainer as trainer_module

    real = trainer_module.train

    def fail_seed_1(cfg: Any, *args: Any, **kwargs: Any) -> Any:
        if cfg.seed == 1:
            raise RuntimeError("boom")
        return real(cfg, *args, **kwargs)

    monkeypatch.setattr(trainer_module, "train", fail_seed_1)
    out = tmp_path / "runs"
    assert train(*SHORT, f"--output-dir={out}", "--seeds", "0", "1", "2") == 1
    assert status(out / "fig7_n4_s0")["state"] == "finished"
    assert status(out / "fig7_n4_s2")["state"] == "finished"  # trained after the failure
    captured = capsys.readouterr()
    assert "swarm-env train: seed 1 failed: RuntimeError: boom" in captured.err
    assert "seeds 0 1 2: 2 finished, 1 failed" in captured.out
    assert f"  seed 1: failed       {out / 'fig7_n4_s1'}  (RuntimeError: boom)" in captured.out


def test_an_interrupt_stops_this_seed_with_a_checkpoint_and_starts_no_other(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    original = RewardTermsCallback._on_step

    def step_then_signal(self: RewardTermsCallback) -> bool:
        if self.model.num_timesteps == 520:
            os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(RewardTermsCallback, "_on_step", step_then_signal)
    out = tmp_path / "runs"
    argv = [*TINY, "--total-timesteps=4096", "--checkpoint-every=512", f"--output-dir={out}"]
    assert train(*argv, "--seeds", "5", "6") == 130
    assert sorted(p.name for p in out.iterdir()) == ["fig7_n4_s5"]  # seed 6 never started
    st = status(out / "fig7_n4_s5")
    assert st["state"] == "interrupted" and st["timesteps"] == 528
    printed = capsys.readouterr().out
    assert "seeds 5 6: 1 interrupted, 1 not started" in printed
    assert f"resume with: {st['resume_command']}" in printed
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_jobs_train_seeds_in_child_processes_and_report_a_failed_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import training.commands.train as train_module

    real = train_module.child_command

    def fail_seed_1(run: Any) -> list[str]:
        if run.seed == 1:
            return [sys.executable, "-c", "print('seed 1 broke'); raise SystemExit(1)"]
        return real(run)

    monkeypatch.setattr(train_module, "child_command", fail_seed_1)
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    out = tmp_path / "runs"
    assert train(*SHORT, f"--output-dir={out}", "--seeds", "0", "1", "--jobs=2") == 1
    assert status(out / "fig7_n4_s0")["state"] == "finished"
    assert not (out / "fig7_n4_s1").exists()
    printed = capsys.readouterr().out
    assert f"[seed 0] run directory: {out / 'fig7_n4_s0'}" in printed
    assert "[seed 1] seed 1 broke" in printed
    assert "seeds 0 1: 1 finished, 1 failed" in printed
    assert f"  seed 1: failed       {out / 'fig7_n4_s1'}  (exit status 1: seed 1 broke)" in printed
    # The child is the single-seed command: its folder and config are the ones `--seed 0` makes.
    assert train(*SHORT, f"--output-dir={tmp_path / 'single'}", "--seed=0") == 0
    assert _config_without_output_dir(out / "fig7_n4_s0") == _config_without_output_dir(
        tmp_path / "single" / "fig7_n4_s0"
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_ctrl_c_with_jobs_checkpoints_every_running_seed_and_starts_no_other(
    tmp_path: Path, sig: int, code: int
) -> None:
    out = tmp_path / "runs"
    argv = [*TINY, "--total-timesteps=1000000", "--checkpoint-every=256", f"--output-dir={out}"]
    argv += ["--seeds", "0", "1", "2", "--jobs=2"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm_env.cli", "train", *argv],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A test run as a background job inherits SIGINT ignored; the user's shell would not.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    for seed in (0, 1):
        _wait_until_stepping(proc, out / f"fig7_n4_s{seed}")
    proc.send_signal(sig)  # SIGINT: what Ctrl-C sends to the command's process
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == code, stdout + stderr
    assert "Traceback" not in stdout + stderr
    assert sorted(p.name for p in out.iterdir()) == ["fig7_n4_s0", "fig7_n4_s1"]
    for seed in (0, 1):
        st = status(out / f"fig7_n4_s{seed}")
        name = signal.Signals(sig).name
        assert st["state"] == "interrupted" and st["signal"] == name
        assert (out / f"fig7_n4_s{seed}" / st["checkpoint"]).is_file()
        assert f"[seed {seed}] swarm-env train: interrupted by {name} at " in stdout
        assert f"resume with: {st['resume_command']}" in stdout
    assert "seeds 0 1 2: 2 interrupted, 1 not started" in stdout


def test_a_child_stopped_or_killed_from_outside_makes_the_exit_status_one() -> None:
    import argparse

    from training.commands.train import SeedRun, _record_exit, exit_status

    def ended(code: int) -> SeedRun:
        run = SeedRun(seed=0, plan=None, args=argparse.Namespace())  # type: ignore[arg-type]
        _record_exit(run, code)
        return run

    finished = ended(0)
    assert finished.outcome == "finished"
    for code in (-signal.SIGTERM, 128 + signal.SIGTERM):  # SIGTERM sent to the child alone
        run = ended(code)
        assert (run.outcome, run.signum) == ("interrupted", signal.SIGTERM)
        assert exit_status([finished, run], stopped_by=None) == 1
    killed = ended(-signal.SIGKILL)  # the OOM killer: no checkpoint, not resumable
    assert killed.outcome == "failed" and "killed by SIGKILL" in killed.detail
    assert exit_status([finished, killed], stopped_by=None) == 1
    assert exit_status([finished, finished], stopped_by=None) == 0
    assert exit_status([finished, killed], stopped_by=signal.SIGINT) == 130


def test_the_budget_is_stated_three_ways() -> None:
    from training.runs.config import TrainConfig

    cfg = TrainConfig(
        total_timesteps=1_000_000, n_worlds=8, env={"n_robots": 20, "max_cycles": 500}
    )
    assert cfg.budget() == (
        "1,000,000 robot-steps = 6,250 steps of each of 8 worlds of 20 robots "
        "= 100.0 episodes of 500 steps"
    )
    assert cfg.budget(16_000).startswith("16,000 robot-steps = 100 steps of each")
