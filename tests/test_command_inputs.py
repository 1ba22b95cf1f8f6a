"""Bad input to ``swarm-env run``, ``reproduce`` and ``sweep``: one line, exit 2, no work.

Every bad value of every argument is refused before the first episode runs: stderr is one
line ``swarm-env CMD: ...`` naming the input, the exit status is 2, there is no traceback,
and nothing is left on disk (no run folder, no ``figures/``, no table).
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

from swarm_env.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY_RUN = ["--n-robots", "6", "--max-cycles", "10", "--video", "none", "--no-progress"]
TINY_SWEEP = ["--n-robots", "6", "--scenarios", "open", "--steps", "open=8", "--seeds", "0"]


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``swarm-env ARGV`` in this process: (exit status, stdout, stderr)."""
    try:
        code = main(argv)
    except SystemExit as e:  # the parser's errors and --help
        code = e.code if isinstance(e.code, int) else 2
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def tree(root: Path) -> set[Path]:
    return {p.relative_to(root) for p in root.rglob("*")}


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """Run in an empty folder, and fail the test if any episode starts."""

    def boom(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("an episode started before the input was checked")

    for name in (
        "baselines.run",
        "baselines.reproduce",
        "baselines.sweep",
    ):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        if hasattr(module, "run_episode"):
            monkeypatch.setattr(module, "run_episode", boom)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("not a folder\n")
    return tmp_path


def assert_refused(argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    root = Path.cwd()
    before = tree(root)
    code, _, err = cli(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"swarm-env {argv[0]}: "), err
    assert needle in lines[0], err
    assert tree(root) == before  # nothing half-written


BAD_RUN = [
    (["--n-robots", "0"], "--n-robots"),
    (["--n-robots", "many"], "--n-robots"),
    (["--sensing-radius", "-1"], "--sensing-radius"),
    (["--sensing-radius", "nan"], "--sensing-radius"),
    (["--seed", "-1"], "--seed"),
    (["--max-cycles", "0"], "--max-cycles"),
    (["--frame-every", "0"], "--frame-every"),
    (["--frame-every", "-3"], "--frame-every"),
    (["--scenario", "moon"], "--scenario"),
    (["--video", "avi"], "--video"),
    (["--out", "afile"], "--out afile: exists and is not a folder"),
    (["--out", "afile/run"], "--out afile/run"),
]
BAD_REPRODUCE = [
    (["--seeds", "-1", "--quick"], "--seeds"),
    (["--seeds", "-1"], "--seeds"),
    (["--seeds", "1", "1"], "--seeds: 1 given twice"),
    (["--quick", "--seeds", "0", "1"], "--quick runs one seed"),
    (["--max-cycles", "-1"], "--max-cycles"),
    (["--max-cycles", "0"], "--max-cycles"),
    (["--max-cycles", "50"], "--max-cycles 50"),  # shorter than the 10 s the claims need
    (["--out", "afile"], "--out afile: exists and is not a folder"),
    (["--out", "afile/docs"], "--out afile/docs"),
    (["--readings", "hybird"], "--readings: unknown reading 'hybird' (did you mean 'hybrid'?)"),
    (["--readings", "hybrid", "hybrid"], "--readings: hybrid given twice"),
    (["--jobs", "0"], "--jobs"),
]
BAD_SWEEP = [
    (["--seeds", "-1"], "--seeds"),
    (["--seeds", "0", "0"], "--seeds: 0 given twice"),
    (["--scenarios", "open", "open"], "--scenarios: open given twice"),
    (["--n-robots", "0"], "--n-robots"),
    (["--record-every", "0"], "--record-every"),
    (["--jobs", "0"], "--jobs"),
    (["--steps", "open=0"], "--steps 'open=0'"),
    (["--steps", "open=x"], "--steps 'open=x'"),
    (["--steps", "open=5", "--steps", "open=6"], "open given twice"),
    (["--steps", "fig9=5"], "fig9 is not in --scenarios"),
    (["--set", "drift=0.5,0.5"], "drift=0.5 given twice"),
    (["--set", "drift=0.7", "--or", "--set", "drift=default"], "make the same choices"),
    (["--set", "drift=0.5", "--or"], "--or: every group needs a --set"),
    (["--set", "drift=nan"], "drift"),
    (["--env", "d_u=2", "--env", "d_u=3"], "--env d_u: given twice"),
    (["--env", "d_u=-1"], "d_u"),
    (["--env", "render_mode=human"], "--env render_mode"),
    (["--env", "max_cycles=5"], "--env max_cycles: set it with --steps"),
    (["--out", "afile/t.md"], "--out afile/t.md"),
    (["--out", "t.txt"], "--out t.txt"),
    (["--out", "."], "--out .: is a folder"),
]


@pytest.mark.parametrize(("argv", "needle"), BAD_RUN)
def test_run_refuses_a_bad_input_before_any_work(
    argv: list[str], needle: str, no_work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert_refused(["run", *TINY_RUN, *argv], needle, capsys)


@pytest.mark.parametrize(("argv", "needle"), BAD_REPRODUCE)
def test_reproduce_refuses_a_bad_input_before_any_work(
    argv: list[str], needle: str, no_work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert_refused(["reproduce", "--no-progress", "--out", "rep", *argv], needle, capsys)


@pytest.mark.parametrize(("argv", "needle"), BAD_SWEEP)
def test_sweep_refuses_a_bad_input_before_any_work(
    argv: list[str], needle: str, no_work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert_refused(["sweep", "--no-progress", *TINY_SWEEP, *argv], needle, capsys)


def test_run_checks_the_env_parameters_before_making_its_folder(
    no_work: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A value the parser passes but FlockingParams refuses (a bound of the env's own)."""
    from swarm_env.params import FlockingParams

    def refuse(cls: type, **kwargs: Any) -> Any:
        raise ValueError(f"n_robots={kwargs['n_robots']} would need too much memory")

    monkeypatch.setattr(FlockingParams, "from_kwargs", classmethod(refuse))
    assert_refused(["run", *TINY_RUN, "--out", "r"], "n_robots=6 would need", capsys)
    assert_refused(["reproduce", "--quick", "--out", "r"], "experiment fig7-n80: n_robots", capsys)
    assert_refused(["sweep", *TINY_SWEEP], "scenario open: n_robots=6", capsys)


def test_run_n_robots_0_leaves_no_folder(no_work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(["run", "--n-robots", "0", "--out", "r", "--no-progress"], "--n-robots", capsys)
    assert_refused(["run", "--n-robots", "0", "--no-progress"], "--n-robots", capsys)
    assert not (no_work / "r").exists() and not (no_work / "runs").exists()


def test_mp4_without_imageio_ffmpeg_is_refused_before_the_episode(
    no_work: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a),
    )
    argv = ["run", "--n-robots", "6", "--max-cycles", "10", "--video", "mp4", "--out", "r"]
    assert_refused(argv, "--video mp4 needs imageio-ffmpeg", capsys)


def _root_can_write(folder: str) -> bool:
    try:
        fd, probe = tempfile.mkstemp(dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


@pytest.mark.skipif(
    not Path("/sys").is_dir() or _root_can_write("/sys"),
    reason="needs a folder that even root cannot write (Linux /sys)",
)
@pytest.mark.parametrize(
    "argv",
    [
        ["run", *TINY_RUN, "--out", "/sys/swarm-env-run"],
        ["reproduce", "--quick", "--out", "/sys/swarm-env-reproduce"],
        ["sweep", *TINY_SWEEP, "--out", "/sys/swarm-env-sweep.md"],
    ],
)
def test_an_unwritable_out_is_refused_before_any_work(
    argv: list[str], no_work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert_refused(argv, "not writable", capsys)


def test_overwrite_into_a_folder_whose_targets_are_the_wrong_kind_is_refused(
    no_work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (no_work / "r" / "metrics.json").mkdir(parents=True)  # a folder where a file goes
    argv = ["run", *TINY_RUN, "--out", "r", "--overwrite"]
    assert_refused(argv, "metrics.json is a folder, where a file goes", capsys)
    (no_work / "d").mkdir()
    (no_work / "d" / "figures").write_text("")  # a file where a folder goes
    argv = ["reproduce", "--quick", "--out", "d", "--overwrite"]
    assert_refused(argv, "figures is a file, where a folder goes", capsys)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["sweep", "--seeds", "-1"], "--seeds"),
        (["reproduce", "--seeds", "-1", "--quick"], "--seeds"),
        (["reproduce", "--max-cycles", "-1"], "--max-cycles"),
        (["run", "--out", "afile"], "--out afile"),
    ],
)
def test_the_installed_command_prints_one_line_and_exits_2(
    argv: list[str], needle: str, tmp_path: Path
) -> None:
    """The same as above through a real process: the exit status and stderr as a user sees
    them (no traceback), and nothing left in the working folder."""
    (tmp_path / "afile").write_text("")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [sys.executable, "-m", "swarm_env.cli", *argv],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert needle in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
