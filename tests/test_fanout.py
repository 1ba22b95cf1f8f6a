"""Tests of ``baselines.fanout`` and of ``swarm-env evaluate``/``sweep`` fanned out over local
processes (``--jobs``) and Ray (``--ray-address``): the same seeds, the same files."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import pickle
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from baselines import sweep as S
from baselines.fanout import RAY_EXTRA, FanOutError, TaskError, failure_text, fan_out
from baselines.simple import ZeroPolicy
from swarm_env import flocking_v0
from swarm_env.cli import main as cli_main
from swarm_env.episode import to_jsonable
from tests.shared import run_evaluate
from training.evaluation import harness as H

# ---- fan_out ----------------------------------------------------------------------------------


def draw(seed: int) -> list[float]:
    """A task whose result depends on its seed alone; the first tasks finish last."""
    time.sleep(0.02 * (4 - seed % 5))
    return np.random.default_rng(seed).random(3).tolist()


def fail_on_three(k: int) -> int:
    """Tasks 3 and 5 fail, 5 sooner: 3 is still the one named, as in one process."""
    if k == 3:
        time.sleep(0.5)
    if k in (3, 5):
        raise ValueError(f"bad input {k}")
    return k


def pid(_: int) -> int:
    return os.getpid()


EXPECTED = [draw(s) for s in range(7)]


@pytest.mark.parametrize("jobs", [1, 2, 3])
def test_fan_out_returns_every_result_in_task_order(jobs: int) -> None:
    assert fan_out(draw, range(7), jobs=jobs, progress=False) == EXPECTED
    assert fan_out(draw, [], jobs=jobs, progress=False) == []
    assert fan_out(draw, [5], jobs=jobs, progress=False) == [EXPECTED[5]]


def test_jobs_1_runs_here_and_jobs_2_in_other_processes() -> None:
    assert set(fan_out(pid, range(4), progress=False)) == {os.getpid()}
    assert os.getpid() not in fan_out(pid, range(4), jobs=2, progress=False)


@pytest.mark.parametrize("jobs", [1, 2, 4])
def test_a_failing_task_names_itself(jobs: int) -> None:
    # No ``desc`` in front: the command printing it names itself ("swarm-env sweep: task").
    with pytest.raises(TaskError, match=r"^task #3 failed: ValueError: bad input 3$") as e:
        fan_out(fail_on_three, range(6), jobs=jobs, progress=False, desc="work", label="#{}".format)
    assert e.value.label == "#3"
    assert isinstance(e.value.cause, ValueError)
    assert_traceback_of_the_task(e.value)


def assert_traceback_of_the_task(error: TaskError) -> None:
    """The traceback reaches into the task, wherever it ran; the command prints it, then
    the error's line."""
    assert "in fail_on_three" in error.traceback
    assert 'raise ValueError(f"bad input {k}")' in error.traceback
    text = failure_text("swarm-env x", error).splitlines()
    assert text[-1] == f"swarm-env x: task {error.label} failed: ValueError: bad input 3"
    assert any("Traceback" in line for line in text[:-1])
    # A fault whose message says it all stays one line.
    assert failure_text("swarm-env x", error, (ValueError,)) == text[-1]


def test_a_failing_sweep_episode_prints_its_traceback_and_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    def broken(task: Any) -> Any:
        raise KeyError("a bug")

    monkeypatch.setattr(S, "run_task", broken)
    argv = ["--n-robots", "6", "--seeds", "0", "--scenarios", "open", "--steps", "open=5"]
    out = tmp_path / "s.md"
    assert S.main([*argv, "--no-progress", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("swarm-env sweep: task row 0 ")  # no doubled "sweep: "
    assert err[-1].endswith("failed: KeyError: 'a bug'")
    assert err[0].startswith("Traceback") and any("in broken" in line for line in err)
    assert not out.exists()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"jobs": 0}, r"--jobs 0: expected an int >= 1"),
        ({"jobs": True}, r"--jobs True"),
        ({"jobs": 2, "ray_address": "auto"}, r"--jobs 2 and --ray-address: choose one"),
        ({"ray_address": ""}, r"--ray-address '': expected"),
        ({"ray_address": "host 1:6379"}, r"--ray-address 'host 1:6379'"),
    ],
)
def test_bad_modes_are_refused(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(FanOutError, match=message):
        fan_out(draw, [1], progress=False, **kwargs)


def test_what_cannot_be_sent_to_a_worker_is_refused_before_any_task_runs() -> None:
    with pytest.raises(FanOutError, match=r"task 1 cannot be sent to worker processes"):
        fan_out(len, [[0], [lambda: 0]], jobs=2, progress=False, label=lambda t: str(len(t)))
    with pytest.raises(FanOutError, match=r"function '.*<lambda>' cannot be sent"):
        fan_out(lambda k: k, [1, 2], jobs=2, progress=False)


def test_missing_ray_is_one_line_naming_the_extra(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(FanOutError) as e:
        fan_out(draw, [1], ray_address="local", progress=False)
    assert str(e.value).endswith(f"install it with: {RAY_EXTRA}")
    assert "\n" not in str(e.value)
    # The commands refuse it as a bad input, before any episode.
    assert cli_main(["sweep", "--ray-address", "local", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarm-env sweep: --ray-address needs Ray")
    assert run_evaluate(["--ray-address", "auto", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith(RAY_EXTRA)
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize("command", ["sweep", "evaluate"])
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--jobs", "0"], "--jobs"),
        (["--jobs", "2", "--ray-address", "auto"], "--jobs 2 and --ray-address: choose one"),
        (["--ray-address", " "], "--ray-address ' '"),
    ],
)
def test_the_commands_refuse_bad_combinations_in_one_line(
    command: str,
    argv: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
    no_episodes: None,
) -> None:
    try:
        status = cli_main([command, *argv, "--no-progress"])
    except SystemExit as e:  # argparse's own errors
        status = int(e.code or 0)
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_importing_the_packages_does_not_import_ray() -> None:
    code = (
        "import sys, baselines, training, baselines.fanout, baselines.sweep, "
        "training.commands.evaluate, training.evaluation.harness; "
        "print(sorted(m for m in ('ray', 'torch') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


# ---- evaluate: policies reach the workers as their specs --------------------------------------
class NaNPolicy:
    """Breaks the API: a NaN action for every robot."""

    def __init__(self, env: Any) -> None:
        pass

    def __call__(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: np.full(2, np.nan) for a in obs}


SMALL = {"n_robots": 6, "max_cycles": 20}


def test_a_spec_factory_travels_as_its_spec_and_is_built_once_per_process() -> None:
    built = H.SpecFactory("rules:hybrid", factory=ZeroPolicy)
    data = pickle.dumps(built)
    assert b"ZeroPolicy" not in data  # the built factory stays behind
    a, b = pickle.loads(data), pickle.loads(data)
    assert a.build() is b.build()  # one build per process for one instance
    assert a.build().keywords == {"reading": "hybrid"}  # rebuilt from the spec
    assert pickle.loads(pickle.dumps(H.SpecFactory("rules:hybrid"))).build() is not a.build()


def test_a_spec_factory_sent_to_another_working_folder_loads_the_same_model(
    models: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(models[0].parent)
    spec = f"model:{models[0].name}"  # relative: a run folder holding model.zip
    data = pickle.dumps(H.SpecFactory(spec))
    monkeypatch.chdir(tmp_path)  # a Ray worker runs in the raylet's folder
    sent = pickle.loads(data)
    assert sent.spec == spec and repr(sent) == f"SpecFactory({spec!r})"  # names unchanged
    env = flocking_v0.parallel_env(scenario="open", **SMALL)
    obs, _ = env.reset(seed=0)
    assert set(sent(env)(obs)) == set(obs)  # built: the model was found
    env.close()


def test_absolute_spec_makes_only_paths_absolute(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    absolute = H.SpecFactory.absolute_spec
    assert absolute("rllib:runs/a") == f"rllib:{tmp_path / 'runs' / 'a'}"
    assert absolute("model:m") == f"model:{tmp_path / 'm'}"
    assert absolute("runs/a/model.zip") == str(tmp_path / "runs" / "a" / "model.zip")
    assert absolute("model:~/m") == f"model:{Path.home() / 'm'}"
    assert absolute(f"rllib:{tmp_path}") == f"rllib:{tmp_path}"
    for spec in ("rules", "zero", "rules:hybrid", "rllib:", "model:"):
        assert absolute(spec) == spec


def test_a_policy_breaking_the_api_in_a_worker_is_named_with_its_episode() -> None:
    with pytest.raises(
        H.PolicyError,
        match=r"policy 'nan' returned invalid actions: .*"
        r"\(episode 'nan' on open, seed 0\)",
    ):
        H.evaluate_policies(
            {"zero": "zero", "nan": NaNPolicy}, ["open"], [0, 1], SMALL, progress=False, jobs=2
        )


def test_a_factory_that_cannot_reach_the_workers_is_refused_first(no_episodes: None) -> None:
    with pytest.raises(FanOutError, match=r"task 'z' on open, seed 0 cannot be sent"):
        H.evaluate_policies(
            {"z": lambda env: ZeroPolicy(env)}, ["open"], [0], SMALL, progress=False, jobs=2
        )


# ---- evaluate and sweep: identical outputs whatever the fan-out --------------------------------
@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two untrained SB3 models (seeds 0 and 1) for 6 robots."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from training.sb3.vec_env import FlockingVecEnv

    out = []
    for seed in (0, 1):
        venv = FlockingVecEnv(n_worlds=1, seed=0, scenario="open", **SMALL)
        run = tmp_path_factory.mktemp(f"m_s{seed}")
        PPO("MlpPolicy", venv, n_steps=32, batch_size=32, seed=seed, device="cpu").save(
            run / "model.zip"
        )
        venv.close()
        out.append(run)
    return out


def evaluate_files(out: Path, models: list[Path], fan: list[str]) -> dict[str, bytes]:
    """Every file ``swarm-env evaluate`` writes (no plots: ``evaluate_api`` checks what
    they are drawn from), and its printed table, with ``fan``."""
    argv = [
        *("--policies", *(f"m{k}=model:{m}" for k, m in enumerate(models)), "rules", "random"),
        *("--scenarios", "open", "fig7", "--seeds", "0", "1"),
        *("--n-robots", "6", "--max-cycles", "20", "--resamples", "200"),
        *("--no-plots", "--no-progress", "--out", str(out), *fan),
    ]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert run_evaluate(argv) == 0
    files = {p.name: p.read_bytes() for p in sorted(out.iterdir())}
    # The command line (with its --out and --jobs) heads results.md and results.json: the
    # rest must be the same bytes whatever the fan-out.
    command = shlex.join(["swarm-env", "evaluate", *argv]).encode()
    for name in ("results.md", "results.json"):
        assert files[name].count(command) == 1, name
        files[name] = files[name].replace(command, b"COMMAND")
    return {**files, "stdout": printed.getvalue().replace(str(out), "OUT").encode()}


def evaluate_api(models: list[Path], **fan: Any) -> str:
    """``evaluate_policies`` with specs: its JSON and every episode's per-step record (all
    that the tables and plots are made of), as one text."""
    res = H.evaluate_policies(
        {"m0": f"model:{models[0]}", "rules": "rules:hybrid", "random": "random"},
        ["open", "fig7"],
        [0, 1],
        SMALL,
        n_resamples=50,
        progress=False,
        **fan,
    )
    records = {
        f"{p} {s}": [dataclasses.asdict(r) for r in rs] for (p, s), rs in res.records.items()
    }
    return json.dumps(to_jsonable({"results": res.to_json(), "records": records}))


def sweep_outputs(out: Path, fan: list[str]) -> tuple[str, dict[str, Any]]:
    """The tables (the command line left out) and the JSON (wall time and fan-out left out)."""
    argv = [
        *("--n-robots", "6", "--seeds", "0", "1", "--scenarios", "open", "fig7"),
        *("--steps", "open=25", "--steps", "fig7=25", "--set", "drift=0.5,0.9"),
        *("--no-progress", "--out", str(out), *fan),
    ]
    with contextlib.redirect_stdout(io.StringIO()):
        assert S.main(argv) == 0
    md = out.read_text().split("\n", 1)[1]
    doc = json.loads(out.with_suffix(".json").read_text())
    for key in ("command", "wall_time_s", "jobs", "ray_address"):
        doc.pop(key)
    return md, doc


@pytest.fixture(scope="module")
def evaluate_one(tmp_path_factory: pytest.TempPathFactory, models: list[Path]) -> dict[str, bytes]:
    """The evaluation in one process: what every fan-out must write."""
    return evaluate_files(tmp_path_factory.mktemp("eval") / "one", models, [])


@pytest.fixture(scope="module")
def sweep_one(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, Any]]:
    """The sweep in one process."""
    return sweep_outputs(tmp_path_factory.mktemp("sweep") / "one.md", [])


@pytest.fixture(scope="module")
def evaluate_api_one(models: list[Path]) -> str:
    return evaluate_api(models)


def assert_same_files(got: dict[str, bytes], want: dict[str, bytes]) -> None:
    assert sorted(got) == sorted(want)
    for name in want:
        assert got[name] == want[name], name


def test_evaluate_writes_the_same_files_with_jobs_2(
    tmp_path: Path, models: list[Path], evaluate_one: dict[str, bytes], evaluate_api_one: str
) -> None:
    assert_same_files(evaluate_files(tmp_path / "two", models, ["--jobs", "2"]), evaluate_one)
    assert evaluate_api(models, jobs=2) == evaluate_api_one


def test_sweep_writes_the_same_tables_with_jobs_2(
    tmp_path: Path, sweep_one: tuple[str, dict[str, Any]]
) -> None:
    assert sweep_outputs(tmp_path / "two.md", ["--jobs", "2"]) == sweep_one


# ---- on a local Ray ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ray_local() -> Iterator[Any]:
    """One local Ray for the module (2 CPUs, no dashboard); the fan-out uses it as it is
    (``ray.is_initialized()``) and leaves it running."""
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    # The workers cannot import this test file: its functions travel by value.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def test_fan_out_on_ray_gives_the_same_results_in_order(ray_local: Any) -> None:
    assert fan_out(draw, range(7), ray_address="auto", progress=False) == EXPECTED
    assert os.getpid() not in fan_out(pid, range(4), ray_address="auto", progress=False)
    assert fan_out(abs, [-2, 1], ray_address="auto", progress=False) == [2, 1]  # any callable
    assert ray_local.is_initialized()  # a Ray it did not start is left running
    with pytest.raises(TaskError, match=r"^task 3 failed: ValueError: bad input 3$") as e:
        fan_out(fail_on_three, range(6), ray_address="auto", progress=False)
    assert isinstance(e.value.cause, ValueError)
    assert_traceback_of_the_task(e.value)  # the Ray worker's traceback text


def test_evaluate_on_ray_writes_the_same_files(
    tmp_path: Path,
    models: list[Path],
    evaluate_one: dict[str, bytes],
    evaluate_api_one: str,
    ray_local: Any,
) -> None:
    on_ray = evaluate_files(tmp_path / "ray", models, ["--ray-address", "auto"])
    assert_same_files(on_ray, evaluate_one)
    assert evaluate_api(models, ray_address="auto") == evaluate_api_one


def test_sweep_on_ray_writes_the_same_tables(
    tmp_path: Path, sweep_one: tuple[str, dict[str, Any]], ray_local: Any
) -> None:
    assert sweep_outputs(tmp_path / "ray.md", ["--ray-address", "auto"]) == sweep_one
