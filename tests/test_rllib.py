"""RLlib on Ray (``training.rllib``): PPO with shared and independent policies, the
``--backend rllib`` training run, the ``rllib:PATH`` policy spec, the sampling rate.

Skipped without the ``rllib`` extra. One local Ray session (2 CPUs, no dashboard) serves
the whole file; every run is tiny (5 robots, episodes of 20-50 steps, rollouts of 200
robot-steps). The checks that need no Ray (imports, bad inputs) run without starting it.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import signal
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")
torch = pytest.importorskip("torch")

from swarm_env import flocking_v0  # noqa: E402
from swarm_env.cli import main as cli_main  # noqa: E402
from training import rllib as rl  # noqa: E402
from training.commands.evaluate import evaluate_policies  # noqa: E402
from training.evaluation.specs import policy_from_spec, policy_name  # noqa: E402
from training.rllib import train as rl_train  # noqa: E402
from training.runs.config import PPOConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
N = 5
TINY_PPO = PPOConfig(n_steps=40, batch_size=50, n_epochs=1, net_arch=(16, 16))
# A CLI run: 200 robot-steps per iteration (40 steps x 5 robots), two iterations.
TINY_CLI = [
    "--backend=rllib",
    f"--n-robots={N}",
    "--max-cycles=50",
    "--n-worlds=1",
    "--set=ppo.n_steps=40",
    "--set=ppo.batch_size=50",
    "--set=ppo.n_epochs=1",
    "--set=ppo.net_arch=[16, 16]",
    "--no-progress-bar",
]


@pytest.fixture(scope="module")
def ray_session() -> Iterator[str]:
    """One local Ray for the file; its address (for a child process's --ray-address)."""
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


def cli(*argv: str) -> int:
    """``swarm-env ARGV``'s exit status (argparse's own errors exit through SystemExit)."""
    try:
        return cli_main(list(argv))
    except SystemExit as e:
        return int(e.code or 0)


def one_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"swarm-env {command}: ")
    return lines[0]


# ---- without Ray running ------------------------------------------------------------------
def test_import_training_and_swarm_env_do_not_import_ray() -> None:
    code = (
        "import sys, swarm_env, training, training.rllib, training.evaluation.specs, "
        "training.commands.train, training.runs.config\n"
        "from training.rllib import rllib_config\n"
        "try:\n"
        "    rllib_config(n_robots=0)\n"
        "except ValueError as e:\n"
        "    print('error:', e)\n"
        "heavy = [m for m in ('ray', 'torchrl', 'benchmarl') if m in sys.modules]\n"
        "print('heavy:', heavy)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    assert "heavy: []" in out.stdout, out.stdout
    # A bad env keyword is FlockingParams' one-line error, found before Ray is imported.
    assert "error: n_robots" in out.stdout, out.stdout


def test_rllib_config_refuses_bad_env_kwargs_before_ray() -> None:
    with pytest.raises(TypeError, match="n_robot"):
        rl.rllib_config(n_robot=5)
    with pytest.raises(ValueError, match="scenario"):
        rl.rllib_config(scenario="nowhere")
    with pytest.raises(ValueError, match="policies"):
        rl.rllib_config(policies="mixed")
    with pytest.raises(ValueError, match="num_env_runners"):
        rl.rllib_config(num_env_runners=-1)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--num-env-runners=2"], "--num-env-runners applies to --backend rllib only"),
        (["--num-env-runners=0"], "--num-env-runners applies to --backend rllib only"),
        (["--ray-address=127.0.0.1:6379"], "--ray-address applies to --backend rllib only"),
        (["--rllib-policies=independent"], "--rllib-policies applies to --backend rllib only"),
        (["--set=rllib.num_env_runners=2"], 'rllib.num_env_runners applies to backend = "rllib"'),
        (["--backend=rllib", "--set=policy=attention"], 'policy = "attention" is an SB3'),
        (["--backend=rllib", "--set=pretrain.teacher=rules"], "pretrain.teacher"),
        (["--backend=rllib", "--set=rllib.policies=mixed"], "rllib.policies must be one of"),
        (["--backend=torch"], "--backend: invalid choice"),
    ],
)
def test_train_bad_backend_inputs_are_one_line_exit_2(
    args: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli("train", f"--output-dir={tmp_path}", *args) == 2
    assert needle in one_line(capsys, "train")
    assert not any(tmp_path.iterdir())  # nothing written


def test_train_resume_of_a_foreign_folder_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "run" / "checkpoints" / "rllib_10_steps"
    folder.mkdir(parents=True)
    assert cli_main(["train", f"--resume={folder}"]) == 2
    assert "not an RLlib checkpoint" in one_line(capsys, "train")
    (folder / rl.CHECKPOINT_FILE).write_text("{}")
    assert cli_main(["train", f"--resume={folder}"]) == 2
    assert f"no {rl.INFO_FILE}" in one_line(capsys, "train")
    info = {"timesteps": 10, "n_robots": N, "policies": "shared", "modules": ["shared"]}
    (folder / rl.INFO_FILE).write_text(json.dumps({**info, "obs_dim": 82}))
    assert cli_main(["train", f"--resume={folder}"]) == 2
    assert "no config.toml in its run folder" in one_line(capsys, "train")
    # A config without `backend` (every run before the RLlib backend) is an SB3 run.
    (folder.parents[1] / "config.toml").write_text("seed = 0\n[env]\nn_robots = 5\n")
    assert cli_main(["train", f"--resume={folder}", "--total-timesteps=20"]) == 2
    assert "an RLlib checkpoint, but its run's config.toml says backend = 'sb3'" in one_line(
        capsys, "train"
    )


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda p: f"rllib:{p / 'missing'}", "does not exist"),
        (lambda p: f"rllib:{p}", "is not an RLlib checkpoint"),
        (lambda p: "rllib:", "give the checkpoint"),
    ],
)
def test_evaluate_bad_rllib_spec_is_one_line_before_any_episode(
    make: Any,
    needle: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_episodes: None,
) -> None:
    out = tmp_path / "ev"
    argv = ["evaluate", "--policies", make(tmp_path), "--seeds", "0", "--out", str(out)]
    assert cli_main(argv) == 2
    assert needle in one_line(capsys, "evaluate")
    assert not out.exists()


def test_rllib_spec_without_ray_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ckpt = tmp_path / "ck"
    ckpt.mkdir()
    (ckpt / rl.CHECKPOINT_FILE).write_text("{}")
    info = {"timesteps": 0, "n_robots": N, "policies": "shared", "modules": ["shared"]}
    (ckpt / rl.INFO_FILE).write_text(json.dumps({**info, "obs_dim": 82}))
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name)
    )
    with pytest.raises(ValueError, match=r"needs ray\[rllib\], which is not installed"):
        policy_from_spec(f"rllib:{ckpt}")


def test_check_runner_cpus_refuses_more_runners_than_cpus_of_a_ray_started_here() -> None:
    # One CPU per remote env runner, none for the driver: 2 runners fit on 2 CPUs.
    assert rl.check_runner_cpus(2, 2.0, started_here=True) is None
    assert rl.check_runner_cpus(0, 0.0, started_here=True) is None
    with pytest.raises(ValueError, match=r"num_env_runners=3 needs 3 CPUs .* Ray has 2: give"):
        rl.check_runner_cpus(3, 2.0, started_here=True)
    # A cluster started elsewhere may autoscale: a warning, not a refusal.
    warning = rl.check_runner_cpus(3, 2.0, started_here=False)
    assert warning is not None and "wait until the cluster has the CPUs" in warning


class _FakeAlgo:
    """``train()`` results of 200 robot-steps (40 env steps x 5 robots) each."""

    def __init__(self) -> None:
        self.iteration = 0

    def train(self) -> dict[str, Any]:
        self.iteration += 1
        runners = {"num_env_steps_sampled": 40, "episode_return_mean": 1.0}
        return {"training_iteration": self.iteration, "env_runners": runners}


class _FakeRecord:
    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir

    def write(self, **fields: Any) -> None:
        pass


def test_in_place_resume_drops_the_progress_rows_after_its_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from types import SimpleNamespace

    progress = tmp_path / rl.PROGRESS_FILE
    # A run checkpointed at 400, trained on to 800, then killed mid-line.
    rows = [json.dumps({"iteration": i, "timesteps": 200 * i}) for i in range(1, 5)]
    progress.write_text("\n".join(rows) + '\n{"iteration": 5, "timest')
    cfg = SimpleNamespace(
        params=SimpleNamespace(n_robots=N),
        checkpoint_every=0,
        total_timesteps=800,
        verbose=0,
        progress_bar=False,
    )
    run = SimpleNamespace(algo=_FakeAlgo(), cfg=cfg, timesteps=400)
    stop = SimpleNamespace(signum=None)
    assert rl_train._loop(run, _FakeRecord(tmp_path), stop, in_place=True)  # type: ignore[arg-type]
    got = [json.loads(line)["timesteps"] for line in progress.read_text().splitlines()]
    assert got == [200, 400, 600, 800]  # in order: the rows after 400 were trained again
    capsys.readouterr()


@pytest.mark.slow
def test_train_refuses_more_env_runners_than_cpus_of_its_own_ray(tmp_path: Path) -> None:
    # In a child process: it starts its own Ray (this file's session would be reused).
    argv = [
        sys.executable,
        "-m",
        "swarm_env.cli",
        "train",
        *TINY_CLI,
        "--num-env-runners=512",
        "--total-timesteps=200",
        f"--output-dir={tmp_path}",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm-env train: "), proc.stderr
    assert "num_env_runners=512 needs 512 CPUs" in lines[0]
    assert not any(tmp_path.iterdir())  # nothing written


def test_train_rllib_gives_up_its_claim_on_the_run_folder_when_it_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run that ends (here: the algorithm cannot be built) releases the folder it was
    given, so that another process may take it (--overwrite, --resume), as SB3's does."""
    from swarm_env import clitools
    from training.runs.config import TrainConfig

    def no_algo(cfg: Any, resume: Any) -> Any:
        raise RuntimeError("no algorithm")

    monkeypatch.setattr(rl_train, "start_ray", lambda address=None, num_cpus=None: False)
    monkeypatch.setattr(rl_train, "build_algo", no_algo)
    run_dir = tmp_path / "run"
    clitools.claim(run_dir)
    assert clitools.claim_key(run_dir) in clitools._HELD
    with pytest.raises(RuntimeError, match="no algorithm"):
        rl.train_rllib(TrainConfig(backend="rllib", env={"n_robots": N}), run_dir)
    assert clitools.claim_key(run_dir) not in clitools._HELD
    assert not run_dir.exists()  # nothing written


# ---- PPO on a local Ray -------------------------------------------------------------------
def _tiny_algo(policies: str) -> Any:
    cfg = rl.rllib_config(
        policies=policies, n_robots=N, max_cycles=20, scenario="fig7", ppo=TINY_PPO, seed=1
    )
    return cfg.build_algo()


def test_shared_policy_trains_one_module_with_finite_loss(ray_session: str) -> None:
    algo = _tiny_algo("shared")
    try:
        for _ in range(2):
            result = algo.train()
        learners = result["learners"]
        assert set(learners) - {"__all_modules__"} == {"shared"}
        assert np.isfinite(float(learners["shared"]["total_loss"]))
        # Counted in robot-steps: 40 steps x 5 robots per iteration, all by one module.
        assert rl.env_steps_of(result) * N == TINY_PPO.n_steps * N
        assert set(algo.env_runner.module.keys()) == {"shared"}  # one module acts for all
    finally:
        algo.stop()


def test_independent_policies_one_module_per_robot_acting_in_one_pass(
    ray_session: str, tmp_path: Path
) -> None:
    algo = _tiny_algo("independent")
    try:
        result = algo.train()
        modules = set(result["learners"]) - {"__all_modules__"}
        assert modules == {f"robot_{i}" for i in range(N)}
        assert set(algo.env_runner.module.keys()) == modules
        assert all(np.isfinite(float(result["learners"][m]["total_loss"])) for m in modules)
        ckpt = rl.save_checkpoint(
            algo,
            tmp_path / "ck",
            {
                "timesteps": 1,
                "n_robots": N,
                "obs_dim": 82,
                "policies": "independent",
                "modules": rl.module_ids("independent", N),
            },
        )
        live = {m: algo.get_module(m) for m in rl.module_ids("independent", N)}
    finally:
        algo.stop()
    factory = policy_from_spec(f"rllib:{ckpt}")
    env = flocking_v0.parallel_env(n_robots=N, max_cycles=20)
    obs, _ = env.reset(seed=3)
    policy = factory(env)
    # The stacked pass gives each robot its own module's mean action (the module's own
    # forward pass, row by row, is the reference).
    batch = np.stack([obs[a] for a in env.agents]).astype(np.float32)
    got = policy.act(batch)
    for i, agent in enumerate(env.agents):
        with torch.no_grad():
            out = live[agent].forward_inference({"obs": torch.as_tensor(batch[i : i + 1])})
        mean = out["action_dist_inputs"][0, :2].double().numpy()
        np.testing.assert_allclose(got[i], np.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)
    # The observation dict's key order does not matter: each robot gets its own module's
    # action, matched by name (reversed keys once sent robot_0's row to robot_4's module).
    forward = policy(obs)
    backward = policy(dict(reversed(list(obs.items()))))
    assert list(backward) == list(reversed(list(obs)))
    for i, agent in enumerate(env.agents):
        np.testing.assert_array_equal(forward[agent], got[i])
        np.testing.assert_array_equal(backward[agent], got[i])
    assert not np.allclose(got[0], got[-1])  # the modules differ: the check above bites
    with pytest.raises(ValueError, match="one module per robot"):
        policy({k: v for k, v in obs.items() if k != "robot_0"})
    # Another robot count has no module for each robot: refused when the policy is built.
    with pytest.raises(ValueError, match="one module per robot for 5 robots"):
        factory(flocking_v0.parallel_env(n_robots=N + 1, max_cycles=20))


@pytest.fixture(scope="module")
def trained_run(ray_session: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``swarm-env train --backend rllib``: 400 robot-steps, a checkpoint every 200."""
    out = tmp_path_factory.mktemp("runs")
    argv = [
        "train",
        *TINY_CLI,
        "--total-timesteps=400",
        "--checkpoint-every=200",
        f"--output-dir={out}",
    ]
    assert cli_main(argv) == 0
    return out / f"fig7_n{N}_s0"


def test_train_cli_writes_the_run_folder(trained_run: Path) -> None:
    config = tomllib.loads((trained_run / "config.toml").read_text())
    assert config["backend"] == "rllib"
    assert config["rllib"] == {"policies": "shared", "num_env_runners": 0}
    status = json.loads((trained_run / "status.json").read_text())
    assert status["state"] == "finished"
    assert status["timesteps"] == 400
    assert status["model"] == rl.MODEL_DIR
    assert status["checkpoint"] == "checkpoints/rllib_400_steps"
    for name in ("checkpoints/rllib_200_steps", "checkpoints/rllib_400_steps", rl.MODEL_DIR):
        assert rl.is_checkpoint(trained_run / name), name
    assert rl.read_info(trained_run / "checkpoints/rllib_200_steps", "x")["timesteps"] == 200
    rows = [json.loads(line) for line in (trained_run / rl.PROGRESS_FILE).read_text().splitlines()]
    assert [r["timesteps"] for r in rows] == [200, 400]


def test_train_cli_resumes_an_rllib_checkpoint_as_a_branch(
    trained_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = trained_run / "checkpoints" / "rllib_200_steps"
    assert cli_main(["train", f"--resume={ckpt}", "--total-timesteps=600"]) == 0
    branch = trained_run.parent / f"{trained_run.name}_from200"
    status = json.loads((branch / "status.json").read_text())
    assert status["state"] == "finished"
    assert status["timesteps"] == 600
    assert status["resumed_from"] == str(ckpt.resolve())
    assert rl.is_checkpoint(branch / "checkpoints" / "rllib_400_steps")
    assert rl.read_info(branch / rl.MODEL_DIR, "x")["timesteps"] == 600
    # The parent run is left as it was.
    assert json.loads((trained_run / "status.json").read_text())["timesteps"] == 400
    # The experiment cannot change on resume; the number of env runners can.
    capsys.readouterr()
    assert cli_main(["train", f"--resume={ckpt}", "--rllib-policies=independent"]) == 2
    assert "--resume cannot change ['rllib.policies']" in one_line(capsys, "train")
    argv = ["train", f"--resume={ckpt}", "--num-env-runners=1", "--print-config"]
    assert cli_main(argv) == 0
    assert "num_env_runners = 1" in capsys.readouterr().out


def test_rllib_spec_scores_a_checkpoint_through_the_harness(trained_run: Path) -> None:
    spec = f"rllib:{trained_run}"
    assert policy_name(spec) == f"rllib-{trained_run.name}"
    ckpt_spec = f"rllib:{trained_run / 'checkpoints' / 'rllib_200_steps'}"
    assert policy_name(ckpt_spec) == f"rllib-{trained_run.name}-rllib_200_steps"

    def scores() -> list[dict[str, Any]]:
        results = evaluate_policies(
            {"ppo": policy_from_spec(spec), "early": policy_from_spec(ckpt_spec)},
            ["fig7"],
            seeds=[0, 1],
            env_kwargs={"n_robots": N, "max_cycles": 30},
            n_resamples=100,
            progress=False,
        )
        return results.episodes

    first, second = scores(), scores()
    assert first == second  # deterministic policy, seeded episodes
    by_policy = {r["policy"]: r for r in first if r["seed"] == 0}
    assert set(by_policy) == {"ppo", "early"} and len(first) == 4
    # Two checkpoints of one run are two policies: their episodes differ.
    ppo, early = ({k: v for k, v in by_policy[p].items() if k != "policy"} for p in by_policy)
    assert ppo != early


def test_rllib_spec_warns_when_the_env_observes_otherwise_than_its_run(trained_run: Path) -> None:
    from training.evaluation import specs as policy_specs

    if not hasattr(policy_specs, "rllib_run_config"):  # the change to policy_specs.py pending
        pytest.skip("training.evaluation.specs does not read an RLlib run's [env] yet")
    for spec in (f"rllib:{trained_run}", f"rllib:{trained_run / 'checkpoints/rllib_200_steps'}"):
        with pytest.warns(UserWarning, match=r"trained with frame='goal' \(here 'random'\)"):
            policy_from_spec(spec)(flocking_v0.parallel_env(n_robots=N, frame="random"))


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_saves_a_checkpoint_and_resume_continues_in_place(
    ray_session: str, tmp_path: Path, signum: int
) -> None:
    argv = [
        sys.executable,
        "-m",
        "training.commands.train",
        *TINY_CLI,
        "--total-timesteps=1000000",
        "--checkpoint-every=0",
        f"--output-dir={tmp_path}",
        f"--ray-address={ray_session}",
        "--verbose=1",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )
    assert proc.stdout is not None
    for line in proc.stdout:  # the first iteration is done: the run is training
        if line.startswith("iteration 1:"):
            break
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signum, err
    run = tmp_path / f"fig7_n{N}_s0"
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "interrupted"
    assert status["signal"] == signal.Signals(signum).name
    ckpt = run / status["checkpoint"]
    assert rl.is_checkpoint(ckpt)
    assert status["checkpoint_timesteps"] == status["timesteps"] > 0
    assert "resume with: swarm-env train --resume" in err
    t = status["timesteps"]
    assert cli_main(["train", f"--resume={ckpt}", f"--total-timesteps={t + 200}"]) == 0
    after = json.loads((run / "status.json").read_text())  # in place: the same folder
    assert after["state"] == "finished" and after["timesteps"] == t + 200
    assert [s["outcome"] for s in after["sessions"]] == ["interrupted", "finished"]


@pytest.mark.slow
@pytest.mark.parametrize("runners", [0, 1])
def test_sampling_rate(ray_session: str, runners: int) -> None:
    rate = rl.sampling_rate(N, runners, iterations=2, env_steps=50)
    assert rate["num_env_runners"] == runners and rate["n_robots"] == N
    assert rate["iterations"] == 2 and len(rate["seconds"]) == 2
    # What was sampled, not what was asked: whole rounds of the env runners, at least 50.
    assert len(rate["env_steps"]) == 2 and all(s >= 50 for s in rate["env_steps"])
    assert rate["env_steps_per_s"] > 0
    assert rate["robot_steps_per_s"] == pytest.approx(rate["env_steps_per_s"] * N)
