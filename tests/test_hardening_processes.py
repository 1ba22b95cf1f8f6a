"""Issue 23, classes 7, 8 and 11(c): what the fan-out leaves behind and what it connects to.

- 7: no pool worker outlives the process that started it, on SIGTERM, SIGINT or SIGKILL
  of that process (``baselines.fanout``), for ``fan_out`` itself and for the commands that
  fan out (``swarm-env evaluate``, ``swarm-env sweep``).
- 8: a ``--ray-address`` where nothing listens is one line and exit status 2, in seconds
  (``evaluate``, ``sweep``, ``train --backend rllib``). Only loopback addresses are used.
- 11(c): a worker refuses a model file that changed after the command checked it.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from baselines import fanout as F
from tests.shared import run_evaluate
from training.evaluation import harness as H

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="reads /proc to find the workers"
)


# ---- processes ------------------------------------------------------------------------------
def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name, or None if there is no such
    process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return text[text.rindex(")") + 2 :].split()


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by whoever adopted it, does
    not count)."""
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"


def group(pgid: int) -> set[int]:
    """The live processes of process group ``pgid``."""
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields is not None and fields[0] != "Z" and int(fields[2]) == pgid:
                out.add(int(entry.name))
    return out


def wait_for(condition: Callable[[], object], timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step)
    return bool(condition())


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}


@pytest.fixture
def started() -> Iterator[list[subprocess.Popen[str]]]:
    """The processes a test starts; whatever is left of their groups is killed after."""
    procs: list[subprocess.Popen[str]] = []
    yield procs
    for p in procs:
        for pid in group(p.pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
        p.wait(5)


def start(argv: list[str], procs: list[subprocess.Popen[str]], cwd: Path) -> subprocess.Popen[str]:
    """``argv`` in a new session (its own process group, so its workers can be found, and
    signalled as a terminal signals a foreground job)."""
    proc = subprocess.Popen(
        argv,
        cwd=cwd,
        env=env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    procs.append(proc)
    return proc


FAN_OUT_SCRIPT = """
import os, sys, time
from baselines.fanout import fan_out

def work(k):
    open(os.path.join(sys.argv[1], f"worker-{os.getpid()}"), "w").close()
    time.sleep(120)  # blocked, as a long episode is
    return k

if __name__ == "__main__":
    fan_out(work, range(6), jobs=2, progress=False)
"""


def fan_out_running(tmp_path: Path, procs: list[subprocess.Popen[str]]) -> tuple[Any, set[int]]:
    """A ``fan_out(jobs=2)`` in a subprocess whose two workers have each begun a task."""
    script = tmp_path / "fan.py"
    script.write_text(FAN_OUT_SCRIPT)
    marks = tmp_path / "marks"
    marks.mkdir()
    proc = start([sys.executable, str(script), str(marks)], procs, tmp_path)
    assert wait_for(lambda: len(list(marks.iterdir())) == 2, 30), proc.stderr
    workers = {int(p.name.split("-")[1]) for p in marks.iterdir()}
    assert all(alive(w) for w in workers)
    return proc, workers


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_a_fan_out_stops_its_workers_and_it(
    tmp_path: Path, started: list[subprocess.Popen[str]], signum: int
) -> None:
    proc, workers = fan_out_running(tmp_path, started)
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signum)  # Ctrl-C in a terminal: the whole foreground group
    else:
        os.kill(proc.pid, signum)  # `kill PID`, a job scheduler, systemd: the parent only
    proc.wait(10)  # not waiting for the 120 s tasks
    assert proc.returncode != 0
    assert wait_for(lambda: not any(alive(w) for w in workers), 5), "workers outlived it"


def test_a_fan_out_killed_outright_leaves_no_worker(
    tmp_path: Path, started: list[subprocess.Popen[str]]
) -> None:
    """SIGKILL (or a crash) runs no clean-up in the parent: the workers watch it."""
    proc, workers = fan_out_running(tmp_path, started)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(5)
    assert wait_for(lambda: not any(alive(w) for w in workers), 5), "workers outlived it"


def test_a_worker_whose_parent_died_before_its_watch_began_exits() -> None:
    """The window between fork and the watch: a parent already gone ends the worker."""
    child = os.fork()
    if child == 0:  # pragma: no cover (the child)
        try:
            F._die_with_parent(2**22 + 12345)  # not this process's parent, not alive
        finally:
            os._exit(0)
    _, status = os.waitpid(child, 0)
    assert os.waitstatus_to_exitcode(status) == 1


def term_self(k: int) -> int:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)
    return k


def test_sigterm_in_one_process_fan_out_is_interrupted() -> None:
    """SIGTERM during a fan-out raises ``Interrupted`` (a KeyboardInterrupt, exit code
    143) and puts the previous handler back."""
    before = signal.getsignal(signal.SIGTERM)
    if before is not signal.SIG_DFL:  # a runner's own handler: the fan-out leaves it be
        pytest.skip("SIGTERM has a handler in this test process")
    t0 = time.monotonic()
    with pytest.raises(F.Interrupted) as info:
        F.fan_out(term_self, [1], progress=False)
    assert time.monotonic() - t0 < 4
    assert info.value.exit_code == 143 and "SIGTERM" in str(info.value)
    assert isinstance(info.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_callers_own_sigterm_handler_is_left_in_place() -> None:
    """A caller that handles SIGTERM itself (train's SignalStop, say) keeps its handler
    during a fan-out; the workers still die with the process."""

    def mine(signum: int, frame: object) -> None:
        pass

    previous = signal.signal(signal.SIGTERM, mine)
    try:
        seen = F.fan_out(lambda k: signal.getsignal(signal.SIGTERM), [0], progress=False)
        assert seen == [mine] and signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, previous)


def evaluate_argv(out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "swarm_env.cli",
        "evaluate",
        "--policies",
        "zero",
        "--n-seeds",
        "4",
        "--n-robots",
        "4",
        "--max-cycles",
        "100000000",
        "--record-every",
        "100000000",
        "--no-plots",
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]


def command_workers(proc: subprocess.Popen[str], n: int) -> set[int]:
    """The ``n`` pool workers of a command in its own process group, once they run."""
    found = wait_for(lambda: proc.poll() is not None or len(group(proc.pid) - {proc.pid}) >= n, 60)
    assert found and proc.poll() is None, proc.communicate(timeout=5)[1] if found else "no workers"
    time.sleep(0.5)  # into their first episode
    return group(proc.pid) - {proc.pid}


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_evaluate_jobs_2_leaves_no_worker(
    tmp_path: Path, started: list[subprocess.Popen[str]], signum: int
) -> None:
    proc = start(evaluate_argv(tmp_path / "ev", "--jobs", "2"), started, tmp_path)
    workers = command_workers(proc, 2)
    os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 128 + signum, err
    name = signal.Signals(signum).name
    assert err.strip().splitlines()[-1].startswith("swarm-env evaluate: interrupted"), err
    if signum == signal.SIGTERM:
        assert name in err
    assert wait_for(lambda: not any(alive(w) for w in workers), 5), "workers outlived it"
    assert "Traceback" not in err


def test_sigterm_to_sweep_jobs_2_leaves_no_worker(
    tmp_path: Path, started: list[subprocess.Popen[str]]
) -> None:
    argv = [sys.executable, "-m", "swarm_env.cli", "sweep", "--scenarios", "open"]
    argv += ["--seeds", "0", "1", "2", "--n-robots", "6", "--steps", "open=100000000"]
    argv += ["--record-every", "100000000", "--jobs", "2", "--no-progress"]
    proc = start(argv, started, tmp_path)
    workers = command_workers(proc, 2)
    os.kill(proc.pid, signal.SIGTERM)
    proc.communicate(timeout=15)
    assert proc.returncode != 0
    assert wait_for(lambda: not any(alive(w) for w in workers), 5), "workers outlived it"


def test_evaluate_jobs_2_killed_outright_leaves_no_worker(
    tmp_path: Path, started: list[subprocess.Popen[str]]
) -> None:
    proc = start(evaluate_argv(tmp_path / "ev", "--jobs", "2"), started, tmp_path)
    workers = command_workers(proc, 2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(5)
    assert wait_for(lambda: not any(alive(w) for w in workers), 5), "workers outlived it"


# ---- an unreachable --ray-address -----------------------------------------------------------
def free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def dead_address(monkeypatch: pytest.MonkeyPatch) -> str:
    """127.0.0.1:PORT where nothing listens. Ray's token authentication is off, as on a
    cluster started with RAY_AUTH_MODE=disabled: with it on and no token here, Ray refuses
    at once, and the wait for the cluster, the case to test, is never reached."""
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    return f"127.0.0.1:{free_loopback_port()}"


def run_command(
    argv: list[str], cwd: Path, timeout: float = 60
) -> subprocess.CompletedProcess[str]:
    e = {**env(), "RAY_AUTH_MODE": "disabled"}
    return subprocess.run(argv, cwd=cwd, env=e, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("scheme", ["", "ray://"])
def test_connect_ray_refuses_an_address_where_nothing_listens_in_seconds(
    dead_address: str, scheme: str
) -> None:
    pytest.importorskip("ray")
    t0 = time.monotonic()
    with pytest.raises(
        F.FanOutError, match=r"cannot reach Ray at 127\.0\.0\.1:\d+ \(Connection refused\)"
    ):
        F.connect_ray(scheme + dead_address)
    assert time.monotonic() - t0 < 5


def test_connect_ray_gives_up_on_a_silent_address_after_its_timeout() -> None:
    """A host that drops the connection (a firewall, a machine that is off) is simulated on
    loopback by a listening socket whose queue is full: its SYNs go unanswered."""
    pytest.importorskip("ray")
    with contextlib.ExitStack() as stack:
        server = stack.enter_context(socket.socket())
        server.bind(("127.0.0.1", 0))
        server.listen(0)
        port = server.getsockname()[1]
        full = False
        for _ in range(4):
            c = stack.enter_context(socket.socket())
            c.settimeout(0.3)
            try:
                c.connect(("127.0.0.1", port))
            except TimeoutError:
                full = True
                break
        if not full:
            pytest.skip("this kernel answers a full listen queue")
        t0 = time.monotonic()
        with pytest.raises(F.FanOutError, match=r"no answer within 0\.5 s"):
            F.connect_ray(f"127.0.0.1:{port}", timeout=0.5)
        assert time.monotonic() - t0 < 3


def test_auto_is_checked_at_the_address_ray_would_use(
    dead_address: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("ray")
    monkeypatch.setenv("RAY_ADDRESS", dead_address)
    t0 = time.monotonic()
    with pytest.raises(F.FanOutError, match=r"--ray-address auto: cannot reach Ray at 127\.0"):
        F.connect_ray("auto")
    assert time.monotonic() - t0 < 5


def test_fan_out_on_an_unreachable_ray_address_is_one_error(dead_address: str) -> None:
    pytest.importorskip("ray")
    with pytest.raises(F.FanOutError, match=r"--ray-address 127\.0\.0\.1"):
        F.fan_out(abs, [1, 2], ray_address=dead_address, progress=False)


def test_ray_endpoint_reads_each_kind_of_address(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert F.ray_endpoint("127.0.0.1:6379") == ("127.0.0.1", 6379)
    assert F.ray_endpoint("ray://127.0.0.1:10001") == ("127.0.0.1", 10001)
    assert F.ray_endpoint("[::1]:6379") == ("::1", 6379)
    assert F.ray_endpoint("local") is None
    assert F.ray_endpoint("127.0.0.1") is None  # Ray says what is wrong with it
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:6390")
    assert F.ray_endpoint("auto") == ("127.0.0.1", 6390)


def test_ray_gets_one_attempt_at_the_gcs_and_the_user_setting_stands(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Past the TCP check (something listens), ``ray.init`` tries the GCS once, with the
    variable set only around it."""
    ray = pytest.importorskip("ray")
    seen = []
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kw: seen.append(os.environ.get(F.RAY_GCS_WAIT)))
    monkeypatch.setattr(F, "check_reachable", lambda address, timeout: None)
    monkeypatch.delenv(F.RAY_GCS_WAIT, raising=False)
    assert F.connect_ray("127.0.0.1:6379") is True
    assert seen == ["1"] and F.RAY_GCS_WAIT not in os.environ
    monkeypatch.setenv(F.RAY_GCS_WAIT, "30")
    F.connect_ray("127.0.0.1:6379")
    assert seen[-1] == "30"


@pytest.mark.parametrize("command", ["evaluate", "sweep"])
def test_an_unreachable_ray_address_is_one_line_and_exit_2(
    tmp_path: Path, dead_address: str, command: str
) -> None:
    pytest.importorskip("ray")
    if command == "evaluate":
        argv = ["--policies", "zero", "--n-seeds", "2", "--n-robots", "4", "--max-cycles", "5"]
        argv += ["--no-plots", "--no-progress", "--out", str(tmp_path / "ev")]
    else:
        argv = ["--scenarios", "open", "--seeds", "0", "--n-robots", "4", "--steps", "open=5"]
        argv += ["--no-progress"]
    t0 = time.monotonic()
    done = run_command(
        [sys.executable, "-m", "swarm_env.cli", command, *argv, "--ray-address", dead_address],
        tmp_path,
    )
    assert time.monotonic() - t0 < 30
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"swarm-env {command}: --ray-address "), lines
    assert "cannot reach Ray" in lines[0]


@pytest.mark.slow  # about 20 s, most of it importing RLlib
def test_train_rllib_on_an_unreachable_ray_address_is_one_line_and_exit_2(
    tmp_path: Path, dead_address: str
) -> None:
    pytest.importorskip("ray.rllib")
    argv = [sys.executable, "-m", "swarm_env.cli", "train", "--backend=rllib", "--n-robots=4"]
    argv += [
        "--total-timesteps=64",
        f"--output-dir={tmp_path}",
        "--run-name=r",
        "--no-progress-bar",
    ]
    argv += ["--ray-address", dead_address]
    t0 = time.monotonic()
    done = run_command(argv, tmp_path, timeout=120)
    assert time.monotonic() - t0 < 60
    assert done.returncode == 2, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("swarm-env train: --ray-address ") and "cannot reach Ray" in last


# ---- a model file changed after the check ---------------------------------------------------
@pytest.fixture(scope="module")
def model_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder of an untrained SB3 model for 4 robots: ``model.zip``, ``config.toml``."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from training.sb3.vec_env import FlockingVecEnv

    run = tmp_path_factory.mktemp("model") / "run"
    run.mkdir()
    venv = FlockingVecEnv(n_worlds=1, seed=0, scenario="open", n_robots=4, max_cycles=10)
    PPO("MlpPolicy", venv, n_steps=32, batch_size=32, seed=0, device="cpu").save(run / "model.zip")
    venv.close()
    (run / "config.toml").write_text('algo = "PPO"\n')
    return run


def test_a_sent_spec_factory_refuses_a_model_changed_after_the_check(
    model_run: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    shutil.copytree(model_run, run)
    factory = H.SpecFactory(f"model:{run}")
    factory.build()
    assert factory.fingerprint is not None and factory.fingerprint.startswith("sha256:")
    data = pickle.dumps(factory)
    pickle.loads(data).build()  # unchanged: the worker builds it
    H._BUILT.clear()  # another worker, which has not built it yet
    with (run / "model.zip").open("ab") as f:
        f.write(b"\0")  # another file now
    with pytest.raises(H.PolicyFileChanged, match=r"changed after it was checked.*sha256"):
        pickle.loads(data).build()
    (run / "model.zip").unlink()
    with pytest.raises(H.PolicyFileChanged, match="missing now"):
        pickle.loads(data).build()


def test_the_run_config_beside_the_model_is_checked_too(model_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(model_run, run)
    factory = H.SpecFactory(f"model:{run}", H.policy_from_spec(f"model:{run}"))  # given built
    data = pickle.dumps(factory)
    config = run / "config.toml"
    config.write_text(config.read_text() + "\n# edited\n")
    with pytest.raises(H.PolicyFileChanged):
        pickle.loads(data).build()


def test_a_spec_without_a_file_has_no_fingerprint() -> None:
    factory = H.SpecFactory("rules")
    factory.build()
    assert factory.fingerprint is None
    pickle.loads(pickle.dumps(factory)).build()


def test_evaluate_jobs_2_refuses_a_model_changed_after_the_check(
    model_run: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The file is replaced between the check (in ``check_inputs``) and the episodes: the
    workers refuse it, and nothing is written."""
    run = tmp_path / "run"
    shutil.copytree(model_run, run)
    from training.commands import evaluate as evaluate_cmd

    checked = evaluate_cmd.check_inputs

    def check_then_edit(args: Any) -> Any:
        inputs = checked(args)
        with (run / "model.zip").open("ab") as f:
            f.write(b"\0")
        return inputs

    monkeypatch.setattr(evaluate_cmd, "check_inputs", check_then_edit)
    out = tmp_path / "ev"
    argv = ["--policies", f"model:{run}", "--n-seeds", "2", "--n-robots", "4"]
    argv += ["--max-cycles", "5", "--jobs", "2", "--no-plots", "--no-progress", "--out", str(out)]
    code = run_evaluate(argv)
    err = capsys.readouterr().err
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("swarm-env evaluate: policy ") and "changed after it was checked" in last
    assert "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize(
    ("error", "status", "line"),
    [
        (F.Interrupted(signal.SIGTERM), 143, "interrupted by SIGTERM"),
        (KeyboardInterrupt(), 130, "interrupted"),
    ],
)
def test_the_cli_exits_with_the_status_of_the_signal_that_stopped_a_command(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    error: KeyboardInterrupt,
    status: int,
    line: str,
) -> None:
    """A fan-out stopped by SIGTERM (sweep, reproduce) ends ``swarm-env`` with 143, the
    shell's 128 + signum; Ctrl-C anywhere else with 130. One line, no traceback."""
    import types

    from swarm_env import cli

    def main(argv: list[str]) -> int:
        raise error

    module = types.ModuleType("fake_command")
    module.main = main  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fake_command", module)
    monkeypatch.setitem(cli.COMMANDS, "fake", ("fake_command", "raises"))
    assert cli.main(["fake"]) == status
    assert capsys.readouterr().err == f"swarm-env fake: {line}\n"
