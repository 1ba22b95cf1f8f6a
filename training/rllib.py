"""RLlib (Ray, new API stack) on the flocking env: PPO config, training run, policy, sampling rate.

The env reaches RLlib through its stock PettingZoo adapter, ``ParallelPettingZooEnv``,
registered under ``ENV_NAME``. PPO trains either one shared RLModule for every robot
(parameter sharing, the default: ``policy_mapping_fn`` maps each robot to ``"shared"``) or
one module per robot (``policies="independent"``).

- ``rllib_config(**env_kwargs) -> PPOConfig``: the Python entry point.
- ``train_rllib``: ``swarm-env train --backend rllib``, in the run folder of the SB3 backend
  (``training.run_folder``): ``config.toml``, ``status.json``, ``checkpoints/`` and the
  same signal and resume rules (``training.train``).
- ``RLlibPolicy`` / ``rllib_policy``: a checkpoint acting in ``swarm-env evaluate`` / ``run``
  (the ``rllib:PATH`` policy spec, ``training.policy_specs``).
- ``sampling_rate``: the env runners' sampling throughput (``swarm-env bench``).

Timesteps (``total_timesteps``, ``checkpoint_every``, ``status.json``) are robot-steps, as
in the SB3 backend: one per robot per env step, i.e. env steps times ``n_robots`` (every
robot steps every env step; the agent set never changes).

Ray, torch and RLlib are imported inside the functions that need them: importing this
module costs nothing, and a missing extra is a one-line error (``require_ray``).
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import shutil
import signal
import statistics
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from baselines.base import BatchPolicy, observation_batch
from swarm_env.params import FlockingParams
from training.run_folder import RUN_FILES

if TYPE_CHECKING:
    from ray.rllib.algorithms.algorithm import Algorithm
    from ray.rllib.algorithms.ppo import PPOConfig as RLlibPPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from training.config import PPOConfig, TrainConfig
    from training.run_folder import RunRecord
    from training.signals import SignalStop

ENV_NAME = "swarm_env_flocking_v0"
"""The name ``rllib_config`` registers the env under (``ray.tune.registry.register_env``)."""
SHARED = "shared"
"""The module id of the shared policy."""
POLICY_MODES = ("shared", "independent")
CHECKPOINT_FILE = "rllib_checkpoint.json"  # RLlib's own marker of an Algorithm checkpoint
INFO_FILE = "swarm_env.json"  # ours, beside it: timesteps, robots, policies
MODEL_DIR = "rllib_model"  # the final checkpoint of a finished run, in the run folder
PROGRESS_FILE = "progress.jsonl"  # one line of metrics per PPO iteration
assert {MODEL_DIR, PROGRESS_FILE} <= set(RUN_FILES), "--overwrite must remove them"
EXTRA_HINT = "pip install 'swarm-env[rllib]'"
CPUS_PER_ENV_RUNNER = 1
"""The CPUs of Ray each remote env runner reserves (``num_cpus_per_env_runner``)."""


class RayMissing(ImportError):
    """``ray[rllib]`` is not installed; the message says how to install it."""


def require_ray(what: str) -> None:
    """Raise ``RayMissing`` naming ``what`` if ``ray.rllib`` cannot be imported."""
    try:
        found = importlib.util.find_spec("ray") is not None
        found = found and importlib.util.find_spec("ray.rllib") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise RayMissing(f"{what} needs ray[rllib], which is not installed ({EXTRA_HINT})")


# ---- the env and the config -------------------------------------------------------------------
def make_env(env_config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """The env creator registered as ``ENV_NAME``: ``flocking_v0.parallel_env(**env_config)``
    in RLlib's ``ParallelPettingZooEnv``."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from swarm_env import flocking_v0

    return ParallelPettingZooEnv(flocking_v0.parallel_env(**dict(env_config)))


def register() -> str:
    """Register ``make_env`` as ``ENV_NAME`` (again is harmless); the name."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    return ENV_NAME


def map_to_shared(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    """``policy_mapping_fn`` of parameter sharing: every robot to the ``"shared"`` module."""
    return SHARED


def map_to_own(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    """``policy_mapping_fn`` of independent policies: each robot to its own module."""
    return str(agent_id)


def module_ids(policies: str, n_robots: int) -> list[str]:
    """The module ids: ``["shared"]``, or one per robot (``robot_0`` ...) for independent."""
    return [SHARED] if policies == "shared" else [f"robot_{i}" for i in range(n_robots)]


def check_policies(policies: object, what: str = "policies") -> str:
    """``policies`` if it is ``"shared"`` or ``"independent"``, else ``ValueError``."""
    if policies not in POLICY_MODES:
        raise ValueError(f"{what} must be one of {list(POLICY_MODES)}, got {policies!r}")
    return str(policies)


def rllib_config(
    *,
    policies: str = "shared",
    num_env_runners: int = 0,
    n_worlds: int = 1,
    seed: int = 0,
    ppo: PPOConfig | None = None,
    torch_threads: int = 1,
    **env_kwargs: Any,
) -> RLlibPPOConfig:
    """RLlib's ``PPOConfig`` for the flocking env (new API stack, torch, CPU).

    The env keywords are checked by ``FlockingParams`` before Ray or RLlib is imported: a
    bad keyword is a one-line ``TypeError``/``ValueError``. ``ppo`` (``training.config.
    PPOConfig``, default its defaults) is mapped to RLlib's names (``PPO_KEYS``); the
    rollout is ``ppo.n_steps * n_worlds * n_robots`` robot-steps (RLlib's agent steps,
    ``count_steps_by="agent_steps"``), as SB3's.

    Args:
        policies: ``"shared"`` (one module for every robot) or ``"independent"`` (one per
            robot, ``robot_i``).
        num_env_runners: remote env runners (Ray actors) sampling in parallel; 0 samples
            in the driver's own env runner.
        n_worlds: worlds (envs) per env runner, stepped one after another.
        seed: ``config.debugging(seed=)``: torch, the env runners and their envs.
        ppo: the PPO hyper-parameters.
        torch_threads: torch threads of each remote env runner (``OMP_NUM_THREADS``).
        **env_kwargs: ``flocking_v0.parallel_env`` keywords (``FlockingParams`` fields).
    """
    from swarm_env.checks import as_int
    from training.config import PPOConfig

    check_policies(policies)
    as_int("num_env_runners", num_env_runners, ge=0)
    as_int("n_worlds", n_worlds, ge=1)
    as_int("seed", seed, ge=0)
    as_int("torch_threads", torch_threads, ge=1)
    params = FlockingParams.from_kwargs(**env_kwargs)  # before Ray: a one-line error
    p = ppo if ppo is not None else PPOConfig()
    if not isinstance(p, PPOConfig):
        raise TypeError(f"ppo must be a training.config.PPOConfig, got {type(p).__name__}")
    require_ray("training.rllib.rllib_config")

    from ray.rllib.algorithms.ppo import PPOConfig as RLlibPPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    ids = module_ids(policies, params.n_robots)
    # Counted in robot-steps (RLlib's agent steps), as SB3's rollout: n_steps per robot of
    # every world. Each module's minibatch is in its own rows: with one module per robot
    # each sees 1/N of the rollout, so an epoch takes as many gradient steps as shared.
    rollout = p.n_steps * n_worlds * params.n_robots
    minibatch = p.batch_size if policies == "shared" else max(1, p.batch_size // len(ids))
    return (
        RLlibPPOConfig()
        .environment(register(), env_config=dict(env_kwargs))
        .framework("torch")
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=n_worlds,
            num_cpus_per_env_runner=CPUS_PER_ENV_RUNNER,
        )
        .python_environment(
            extra_python_environs_for_worker={"OMP_NUM_THREADS": str(torch_threads)}
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=rollout,
            minibatch_size=minibatch,
            num_epochs=p.n_epochs,
            lr=p.learning_rate,
            gamma=p.gamma,
            lambda_=p.gae_lambda,
            clip_param=p.clip_range,
            entropy_coeff=p.ent_coef,
            vf_loss_coeff=p.vf_coef,
            grad_clip=p.max_grad_norm,
            grad_clip_by="global_norm",  # SB3's clip_grad_norm_ over all parameters
            use_kl_loss=False,  # SB3's PPO has no KL penalty
            vf_clip_param=float("inf"),  # nor a clipped value loss (clip_range_vf=None)
        )
        .multi_agent(
            count_steps_by="agent_steps",
            policies=set(ids),
            policy_mapping_fn=map_to_shared if policies == "shared" else map_to_own,
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={m: RLModuleSpec() for m in ids}),
            model_config=DefaultModelConfig(
                fcnet_hiddens=list(p.net_arch),
                fcnet_activation=p.activation_fn,
                vf_share_layers=False,  # separate actor and critic, as SB3's MlpPolicy
            ),
        )
        .debugging(seed=seed, log_level="ERROR")
    )


PPO_KEYS: dict[str, str] = {
    "learning_rate": "lr",
    "n_steps": "train_batch_size_per_learner = n_steps * n_worlds * n_robots agent steps",
    "batch_size": "minibatch_size (independent: batch_size // n_robots per module)",
    "n_epochs": "num_epochs",
    "gamma": "gamma",
    "gae_lambda": "lambda_",
    "clip_range": "clip_param",
    "ent_coef": "entropy_coeff",
    "vf_coef": "vf_loss_coeff",
    "max_grad_norm": "grad_clip (grad_clip_by='global_norm')",
    "net_arch": "DefaultModelConfig.fcnet_hiddens",
    "activation_fn": "DefaultModelConfig.fcnet_activation",
}
"""The ``[ppo]`` keys ``rllib_config`` maps, and to what."""
PPO_IGNORED = ("target_kl", "log_std_init")
"""``[ppo]`` keys with no RLlib equivalent: RLlib's PPO has no early stop on KL, and its
Gaussian's log std is an output of the policy network, not a free parameter."""


def ignored_settings(cfg: TrainConfig) -> list[str]:
    """The ``[ppo]`` keys of ``cfg`` set away from their defaults that RLlib ignores."""
    from training.config import PPOConfig

    default = PPOConfig()
    return [k for k in PPO_IGNORED if getattr(cfg.ppo, k) != getattr(default, k)]


def config_of(cfg: TrainConfig) -> RLlibPPOConfig:
    """``rllib_config`` of a training config (``backend = "rllib"``)."""
    return rllib_config(
        policies=cfg.rllib.policies,
        num_env_runners=cfg.rllib.num_env_runners,
        n_worlds=cfg.n_worlds,
        seed=cfg.seed,
        ppo=cfg.ppo,
        torch_threads=cfg.torch_threads,
        **cfg.env,
    )


# ---- Ray sessions -----------------------------------------------------------------------------
def start_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Connect to the cluster at ``address``, or start a local Ray; reuse a running session.

    Returns True if this call started (or connected) the session, which its caller then
    shuts down; False if one was running already. An ``address`` is reached as
    ``baselines.fanout.connect_ray`` reaches it, with a timeout: where no Ray answers,
    ``FanOutError`` (one line naming the address) in seconds, not a wait of minutes."""
    import ray

    from baselines.fanout import connect_ray

    # RLlib warns at every build that PPO runs on the new API stack, which is what is meant.
    logging.getLogger("ray.rllib.algorithms.algorithm_config").setLevel(logging.ERROR)
    if ray.is_initialized():
        return False
    if address is not None:
        connect_ray(address, logging_level=logging.ERROR, log_to_driver=False)
    else:
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            logging_level=logging.ERROR,
            log_to_driver=False,
        )
    return True


def check_runner_cpus(num_env_runners: int, cpus: float, *, started_here: bool) -> str | None:
    """Whether Ray has the CPUs for ``num_env_runners`` remote env runners.

    Each remote env runner is an actor that reserves ``CPUS_PER_ENV_RUNNER`` CPU; the
    driver (its own env runner, and the learner: ``num_learners=0``) is not an actor and
    reserves none of Ray's CPUs (``build_algo`` outside Tune asks for no placement group).
    So ``num_env_runners * CPUS_PER_ENV_RUNNER`` must not exceed the cluster's CPUs, or
    ``build_algo`` waits for actors that never start. ``ValueError`` naming
    ``num_env_runners`` if Ray was started here (its CPUs are all it has); for a cluster
    started elsewhere (which may autoscale) the warning to print, else None."""
    need = num_env_runners * CPUS_PER_ENV_RUNNER
    if need <= cpus:
        return None
    message = (
        f"num_env_runners={num_env_runners} needs {need} CPUs of Ray (one per remote env "
        f"runner; the driver needs none), but Ray has {cpus:g}"
    )
    if started_here:
        raise ValueError(f"{message}: give num_env_runners <= {int(cpus // CPUS_PER_ENV_RUNNER)}")
    return f"{message}: the env runners wait until the cluster has the CPUs"


def ray_cpus() -> float:
    """The CPUs of the running Ray session (``ray.cluster_resources()``)."""
    import ray

    return float(ray.cluster_resources().get("CPU", 0.0))


def _check_runners(num_env_runners: int, started: bool, address: str | None) -> None:
    """``check_runner_cpus`` in the running session: raise if Ray was started here on this
    machine, print the warning for a cluster started elsewhere (or a session this process
    was already running, whose origin is not known here)."""
    if num_env_runners == 0:
        return
    here = started and address in (None, "local")
    warning = check_runner_cpus(num_env_runners, ray_cpus(), started_here=here)
    if warning is not None:
        print(f"warning: {warning}", file=sys.stderr, flush=True)


# ---- checkpoints ----------------------------------------------------------------------------
def checkpoint_dir(run_dir: Path, timesteps: int) -> Path:
    """``run_dir/checkpoints/rllib_<T>_steps`` (a folder: RLlib checkpoints are folders)."""
    from training.run_folder import CHECKPOINTS

    return run_dir / CHECKPOINTS / f"rllib_{timesteps}_steps"


def is_checkpoint(path: Path) -> bool:
    """True if ``path`` is a folder holding an RLlib Algorithm checkpoint."""
    return path.is_dir() and (path / CHECKPOINT_FILE).is_file()


def read_info(path: Path, what: str) -> dict[str, Any]:
    """The ``swarm_env.json`` of a checkpoint written by ``train_rllib``: ``timesteps``,
    ``n_robots``, ``policies``, ``modules``, ``obs_dim``. ``ValueError`` naming ``what`` if
    ``path`` is no such checkpoint."""
    if not path.exists():
        raise ValueError(f"{what}: no such checkpoint folder")
    if not is_checkpoint(path):
        raise ValueError(
            f"{what}: not an RLlib checkpoint (a folder with {CHECKPOINT_FILE}, as "
            "algo.save() writes)"
        )
    try:
        info = json.loads((path / INFO_FILE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(
            f"{what}: an RLlib checkpoint, but not one of swarm-env train (no {INFO_FILE})"
        ) from None
    except (OSError, ValueError) as e:
        raise ValueError(f"{what}: its {INFO_FILE} cannot be read: {e}") from None
    keys = ("timesteps", "n_robots", "policies", "modules", "obs_dim")
    if not isinstance(info, dict) or any(k not in info for k in keys):
        raise ValueError(f"{what}: its {INFO_FILE} lacks one of {list(keys)}")
    return info


def save_checkpoint(algo: Algorithm, path: Path, info: Mapping[str, Any]) -> Path:
    """``algo.save_to_path`` into ``path`` (written beside it, then renamed into place, so a
    kill leaves no half checkpoint under the final name) with ``INFO_FILE``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    (tmp / INFO_FILE).write_text(json.dumps(dict(info), indent=2) + "\n", encoding="utf-8")
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path


# ---- training --------------------------------------------------------------------------------
class _Run:
    """One session of ``train_rllib``: the algorithm, its timestep count, its records."""

    def __init__(self, algo: Algorithm, cfg: TrainConfig, timesteps: int) -> None:
        self.algo = algo
        self.cfg = cfg
        self.timesteps = timesteps
        params = cfg.params
        self.info = {
            "n_robots": params.n_robots,
            "obs_dim": params.obs_dim,
            "policies": cfg.rllib.policies,
            "modules": module_ids(cfg.rllib.policies, params.n_robots),
        }

    def save(self, record: RunRecord) -> Path:
        path = save_checkpoint(
            self.algo,
            checkpoint_dir(record.run_dir, self.timesteps),
            {"timesteps": self.timesteps, **self.info},
        )
        record.write(
            timesteps=self.timesteps,
            checkpoint=str(path.relative_to(record.run_dir)),
            checkpoint_timesteps=self.timesteps,
        )
        return path


def env_steps_of(result: Mapping[str, Any]) -> int:
    """The env steps an ``algo.train()`` result sampled in its iteration."""
    runners = result.get("env_runners", {})
    value = runners.get("num_env_steps_sampled")
    if value is None:
        raise RuntimeError("RLlib's result has no env_runners/num_env_steps_sampled")
    return int(value)


def progress_row(result: Mapping[str, Any], timesteps: int, seconds: float) -> dict[str, Any]:
    """The metrics of one iteration that ``progress.jsonl`` keeps (plain floats)."""
    runners = result.get("env_runners", {})
    row: dict[str, Any] = {
        "iteration": int(result.get("training_iteration", 0)),
        "timesteps": timesteps,
        "seconds": round(seconds, 3),
    }
    for key in ("episode_return_mean", "episode_len_mean"):
        if key in runners:
            row[key] = float(runners[key])
    for module, stats in result.get("learners", {}).items():
        if module == "__all_modules__" or not isinstance(stats, Mapping):
            continue
        for key in ("total_loss", "policy_loss", "vf_loss", "entropy"):
            if key in stats:
                row[f"{module}/{key}"] = float(stats[key])
    return row


def trim_progress(path: Path, timesteps: int) -> None:
    """Keep the rows of ``progress.jsonl`` up to ``timesteps`` (those of the checkpoint a
    run resumes in place from): the iterations after it are trained again, and the file
    stays in timestep order. A line that is not a row (a kill mid-write) goes too."""
    if not path.is_file():
        return
    kept = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
            t = int(row["timesteps"])
        except (ValueError, TypeError, KeyError):
            continue
        if t <= timesteps:
            kept.append(line + "\n")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("".join(kept), encoding="utf-8")
    os.replace(tmp, path)


def build_algo(cfg: TrainConfig, resume: Path | None) -> tuple[Algorithm, int]:
    """The algorithm of ``cfg``, restored from ``resume`` if given; its timesteps."""
    try:
        algo = config_of(cfg).build_algo()
    except ValueError as e:  # RLlib's own validation; training.config should catch it first
        from swarm_env.clitools import CommandError
        from training.checkpoints import first_line

        raise CommandError(f"RLlib refuses the config: {first_line(e)}") from None
    if resume is None:
        return algo, 0
    try:
        info = read_info(resume, f"--resume {resume}")
        algo.restore_from_path(str(resume.resolve()))
    except BaseException:
        algo.stop()
        raise
    return algo, int(info["timesteps"])


def train_rllib(
    cfg: TrainConfig,
    run_dir: Path,
    resume: Path | None = None,
    *,
    in_place: bool = False,
    replace: bool = False,
    ray_address: str | None = None,
) -> int:
    """Train ``cfg`` (``backend = "rllib"``) to ``cfg.total_timesteps`` robot-steps in
    ``run_dir``; the timesteps trained to.

    Ray starts locally (``ray_address`` None) or connects to ``ray_address``; a session
    already running in this process is used as it is. The algorithm is built (or restored)
    before anything is written. Each PPO iteration is one ``algo.train()``; after it, a
    checkpoint is saved into ``checkpoints/rllib_<T>_steps`` when the count passed a
    multiple of ``checkpoint_every``, and a signal (SIGINT/SIGTERM) stops the run there: a
    checkpoint, "interrupted" in ``status.json``, ``TrainingInterrupted``. A second signal
    stops at once without saving. The final checkpoint goes to ``rllib_model/``.
    """
    import torch

    from training.run_folder import RunRecord, open_run_dir, train_again_command
    from training.signals import ForcedStop, SignalStop, TrainingInterrupted

    torch.set_num_threads(cfg.torch_threads)
    with SignalStop(armed=False):
        from baselines.fanout import FanOutError

        try:
            started = start_ray(ray_address)
        except FanOutError as e:  # no Ray answers at the address: the message names it
            from swarm_env.clitools import CommandError

            raise CommandError(str(e)) from None
        except (ConnectionError, RuntimeError, ValueError) as e:  # a local Ray that cannot start
            from swarm_env.clitools import CommandError
            from training.checkpoints import first_line

            raise CommandError(f"--ray-address {ray_address}: {first_line(e)}") from None
    algo: Algorithm | None = None
    try:
        try:
            _check_runners(cfg.rllib.num_env_runners, started, ray_address)
        except ValueError as e:
            from swarm_env.clitools import CommandError

            raise CommandError(str(e)) from None
        with SignalStop(armed=False):
            algo, start = build_algo(cfg, resume)
        run = _Run(algo, cfg, start)
        with SignalStop(armed=True) as stop:
            record: RunRecord | None = None
            try:
                open_run_dir(run_dir, cfg, replace, in_place)
                record = RunRecord.start(run_dir, cfg, start, resume, in_place)
                finished = _loop(run, record, stop, in_place)
            except ForcedStop as e:
                name = signal.Signals(e.signum).name
                if record is None:
                    raise TrainingInterrupted(
                        e.signum, f"interrupted by {name} while making {run_dir}; nothing trained"
                    ) from None
                raise _forced(run, record, e.signum, train_again_command(run_dir)) from None
            except Exception as e:
                stop.hold()
                if record is not None:
                    from training.checkpoints import first_line

                    record.end_session("failed")
                    record.write(state="failed", timesteps=run.timesteps, error=first_line(e))
                raise
            stop.hold()
            if not finished:
                assert stop.signum is not None
                raise _interrupted(run, record, stop.signum)
            save_checkpoint(algo, run_dir / MODEL_DIR, {"timesteps": run.timesteps, **run.info})
            record.end_session("finished")
            record.write(state="finished", timesteps=run.timesteps, model=MODEL_DIR)
        return run.timesteps
    finally:
        if algo is not None:
            algo.stop()
        if started:
            import ray

            ray.shutdown()
        # The run folder was claimed when it was chosen (training.run_folder.choose_run_dir);
        # once its run has ended another process may take it (--overwrite, --resume).
        from swarm_env.clitools import release

        release(run_dir)


def _loop(run: _Run, record: RunRecord, stop: SignalStop, in_place: bool) -> bool:
    """PPO iterations to ``total_timesteps``; True if finished, False if signalled."""
    cfg = run.cfg
    n_robots = cfg.params.n_robots
    every = cfg.checkpoint_every
    path = record.run_dir / PROGRESS_FILE
    if in_place:
        trim_progress(path, run.timesteps)
    mode = "a" if in_place else "w"
    t_start = time.perf_counter()
    done_start = run.timesteps
    with open(path, mode, encoding="utf-8") as log:
        while run.timesteps < cfg.total_timesteps:
            if stop.signum is not None:
                return False
            t0 = time.perf_counter()
            result = run.algo.train()
            before = run.timesteps
            run.timesteps += env_steps_of(result) * n_robots
            row = progress_row(result, run.timesteps, time.perf_counter() - t0)
            log.write(json.dumps(row) + "\n")
            log.flush()
            if cfg.verbose >= 1 or cfg.progress_bar:
                ret = row.get("episode_return_mean", float("nan"))
                print(
                    f"iteration {row['iteration']}: {run.timesteps}/{cfg.total_timesteps} "
                    f"timesteps, episode return {ret:.2f}, {row['seconds']:.1f} s",
                    flush=True,
                )
            if every > 0 and run.timesteps // every > before // every:
                run.save(record)
            else:
                record.write(timesteps=run.timesteps)
    seconds = time.perf_counter() - t_start
    done = run.timesteps - done_start
    print(
        f"trained {done} timesteps (now {run.timesteps}) in {seconds:.1f} s "
        f"({done / max(seconds, 1e-9):,.0f} timesteps/s)"
    )
    return True


def _interrupted(run: _Run, record: RunRecord, signum: int) -> Exception:
    from training.run_folder import resume_command
    from training.signals import TrainingInterrupted

    name = signal.Signals(signum).name
    path = run.save(record)
    command = resume_command(path)
    record.end_session("interrupted")
    record.write(state="interrupted", signal=name, resume_command=command)
    return TrainingInterrupted(
        signum,
        f"interrupted by {name} at {run.timesteps} timesteps; checkpoint {path}; "
        f"resume with: {command}",
        path,
    )


def _forced(run: _Run, record: RunRecord, signum: int, again: str) -> Exception:
    from training.run_folder import resume_command
    from training.signals import TrainingInterrupted

    name = signal.Signals(signum).name
    ckpt = record.checkpoint
    record.end_session("interrupted")
    if ckpt is None:
        record.write(state="interrupted", signal=name, timesteps=run.timesteps)
        return TrainingInterrupted(
            signum,
            f"stopped at once by a second {name} at {run.timesteps} timesteps, before any "
            f"checkpoint; start again with: {again}",
        )
    command = resume_command(ckpt)
    record.write(state="interrupted", signal=name, timesteps=run.timesteps, resume_command=command)
    return TrainingInterrupted(
        signum,
        f"stopped at once by a second {name} at {run.timesteps} timesteps, without saving; "
        f"latest checkpoint {ckpt}; resume with: {command}",
        ckpt,
    )


# ---- the policy of a checkpoint ---------------------------------------------------------------
def module_dir(checkpoint: Path, module_id: str) -> Path:
    """Where an Algorithm checkpoint keeps the RLModule ``module_id``."""
    return checkpoint / "learner_group" / "learner" / "rl_module" / module_id


class RLlibPolicy(BatchPolicy):
    """The deterministic policy of RLlib PPO modules, acting for every robot at once.

    The robots' observations are stacked into one ``(N, obs_dim)`` tensor; the actor
    (encoder and policy head) maps it to the Gaussian's inputs in one batched pass: the
    module's own ``forward_inference`` for a shared module; for one module per robot, the
    modules' actor layers stacked into ``(N, out, in)`` weights, so that robot ``i``'s row
    goes through module ``i``'s layers in the same pass. The action is the Gaussian's mean,
    mapped to the action space as RLlib's env runners do (``normalize_actions``:
    ``low + (a + 1) (high - low) / 2``, clipped to the bounds).
    """

    def __init__(self, modules: Mapping[str, Any], info: Mapping[str, Any], env: Any, name: str):
        params = env.unwrapped.params
        if params.obs_dim != int(info["obs_dim"]):
            raise ValueError(
                f"policy {name!r} expects observations of size {info['obs_dim']}, the env gives "
                f"{params.obs_dim}: match n_neighbors/n_lidar_rays to its training config"
            )
        if info["policies"] == "independent" and params.n_robots != int(info["n_robots"]):
            raise ValueError(
                f"policy {name!r} has one module per robot for {info['n_robots']} robots; the "
                f"env has {params.n_robots}"
            )
        space = env.action_space(env.possible_agents[0])
        self.low = np.asarray(space.low, dtype=np.float64)
        self.high = np.asarray(space.high, dtype=np.float64)
        self.act_dim = int(np.prod(space.shape))
        self.modules = modules
        self.shared = info["policies"] == "shared"
        self.name = name
        # One module per robot: the module ids, in the order of the stacked layers' rows.
        self.names: list[str] | None = None if self.shared else [str(m) for m in info["modules"]]
        self.layers = None if self.shared else _stack_actors([modules[m] for m in info["modules"]])

    def act(self, observations: np.ndarray) -> np.ndarray:
        """``(N, obs_dim)`` observations -> ``(N, act_dim)`` actions (float64)."""
        import torch

        x = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        with torch.no_grad():
            if self.layers is None:
                out = self.modules[SHARED].forward_inference({"obs": x})["action_dist_inputs"]
            else:
                out = x
                for layer in self.layers:
                    out = layer(out)
        mean = out[..., : self.act_dim].double().numpy()
        action = self.low + (mean + 1.0) * (self.high - self.low) / 2.0
        return np.clip(action, self.low, self.high)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        """Observation dict -> action dict, one batched pass for all robots.

        With one module per robot, the rows are stacked in the modules' order and each
        action goes back to its robot by name, whatever the order of the dict's keys;
        ``ValueError`` if the robots are not the modules'."""
        if self.names is None:
            return super().__call__(observations)
        keys = list(observations)
        if not keys:
            return {}
        if set(keys) != set(self.names) or len(keys) != len(self.names):
            raise ValueError(
                f"policy {self.name!r} has one module per robot for {self.names[0]}.."
                f"{self.names[-1]}; the observations are of {sorted(keys)}"
            )
        _, batch = observation_batch({m: observations[m] for m in self.names})
        actions = self.act(batch)
        row = {m: i for i, m in enumerate(self.names)}
        return {a: actions[row[a]] for a in keys}


def _actor_layers(module: Any) -> list[Any]:
    """The actor's layers of a default PPO module (``vf_share_layers=False``), in order."""
    try:
        encoder = module.encoder.actor_encoder.net.mlp
        head = module.pi.net.mlp
    except AttributeError:
        raise ValueError(
            "independent policies: only RLlib's default PPO module with separate actor "
            "and critic layers is supported"
        ) from None
    return [*encoder, *head]


def _stack_actors(modules: list[Any]) -> list[Any]:
    """The actors of ``modules`` as one batched network: row i through module i's layers."""
    import torch

    per_module = [_actor_layers(m) for m in modules]
    shapes = {tuple(type(layer).__name__ for layer in layers) for layers in per_module}
    if len(shapes) != 1:
        raise ValueError("independent policies: the modules' actors differ in their layers")
    stacked: list[Any] = []
    for column in zip(*per_module):
        if isinstance(column[0], torch.nn.Linear):
            weight = torch.stack([layer.weight.detach() for layer in column])  # (N, out, in)
            bias = torch.stack([layer.bias.detach() for layer in column])  # (N, out)
            stacked.append(_BatchedLinear(weight, bias))
        else:  # an activation, elementwise: the same for every row
            stacked.append(column[0])
    return stacked


class _BatchedLinear:
    """``N`` linear layers applied row-wise: ``y[i] = W[i] x[i] + b[i]``."""

    def __init__(self, weight: Any, bias: Any) -> None:
        self.weight = weight
        self.bias = bias

    def __call__(self, x: Any) -> Any:
        import torch

        return torch.einsum("noi,ni->no", self.weight, x) + self.bias


def resolve_checkpoint(spec: str, raw: str) -> Path:
    """The checkpoint folder of ``rllib:PATH``: PATH itself, or a run folder's
    ``rllib_model/`` (a run that did not finish: what its ``status.json`` says, and the
    checkpoint to use instead). ``FileNotFoundError``/``ValueError`` naming ``spec``."""
    from training.run_folder import STATUS_FILE, read_status

    path = Path(raw).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"policy {spec!r}: {str(path)!r} does not exist")
    if is_checkpoint(path):
        return path
    if path.is_dir() and is_checkpoint(path / MODEL_DIR):
        return path / MODEL_DIR
    status = read_status(path) if path.is_dir() else None
    if status is not None:
        state = status.get("state")
        ckpt = status.get("checkpoint")
        where = f"run {path} is {state!r} ({STATUS_FILE}) and has no {MODEL_DIR}/"
        if ckpt:
            raise FileNotFoundError(f"policy {spec!r}: {where}; evaluate rllib:{path / ckpt}")
        raise FileNotFoundError(f"policy {spec!r}: {where} and no checkpoint")
    raise ValueError(
        f"policy {spec!r}: {str(path)!r} is not an RLlib checkpoint (a folder with "
        f"{CHECKPOINT_FILE}) nor a run folder holding {MODEL_DIR}/"
    )


def load_modules(spec: str, checkpoint: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The RLModules of a checkpoint (no Ray session needed) and its ``swarm_env.json``."""
    info = read_info(checkpoint, f"policy {spec!r}")
    require_ray(f"policy {spec!r}")
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModule

    # One small forward pass per step: torch's default of a thread per core only makes the
    # threads fight over the cores the env steps on; a count the process chose is kept
    # (training.vec_env.torch_threads_are_default, without importing SB3).
    chosen = any(os.environ.get(v) for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"))
    if not chosen and torch.get_num_threads() == torch.get_num_interop_threads():
        torch.set_num_threads(1)
    modules: dict[str, Any] = {}
    for module_id in info["modules"]:
        where = module_dir(checkpoint, module_id)
        try:
            module: Any = RLModule.from_checkpoint(str(where.resolve()))
        except Exception as e:  # a missing or foreign module: the checkpoint is unusable
            from training.checkpoints import first_line

            raise ValueError(
                f"policy {spec!r}: cannot load module {module_id!r} from {where}: {first_line(e)}"
            ) from None
        module.eval()
        modules[module_id] = module
    return modules, info


# ---- sampling rate ------------------------------------------------------------------------
def sampling_rate(
    n_robots: int,
    num_env_runners: int,
    *,
    scenario: str = "fig7",
    iterations: int = 3,
    seed: int = 0,
    ray_address: str | None = None,
    env_steps: int = 500,
) -> dict[str, Any]:
    """The sampling throughput of RLlib's env runners on the flocking env.

    It times sampling only, apart from learning: ``synchronous_parallel_sample`` of
    ``env_steps`` env steps over every env runner (the driver's own one if
    ``num_env_runners`` is 0), as PPO's ``training_step`` samples, with the untrained
    shared policy exploring; no learner update. One batch first as a warm-up (env resets,
    torch's first calls), then ``iterations`` timed batches; the rates are their median.
    Ray: as ``start_ray`` (a running session is used; one started here is shut down).

    Returns:
        ``env_steps_per_s``, ``robot_steps_per_s`` (env steps times ``n_robots``),
        ``num_env_runners``, ``n_robots``, ``iterations``, ``env_steps`` (the env steps
        each timed batch sampled: at least the ``env_steps`` asked for, RLlib samples whole
        rounds of every env runner), ``scenario``, and ``seconds`` (each timed batch's wall
        time). ``ValueError`` if Ray was started here with fewer CPUs than env runners.
    """
    from swarm_env.checks import as_int

    as_int("n_robots", n_robots, ge=1)
    as_int("iterations", iterations, ge=1)
    as_int("env_steps", env_steps, ge=1)
    cfg = rllib_config(
        num_env_runners=num_env_runners, seed=seed, n_robots=n_robots, scenario=scenario
    )
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

    batch = env_steps * n_robots  # agent steps, as rllib_config counts them
    cfg = cfg.training(train_batch_size_per_learner=batch, minibatch_size=batch)
    import torch

    # The driver's env runner (0 remote runners) gets one torch thread, as remote runners
    # do (OMP_NUM_THREADS=1) and as train_rllib sets by default: like is timed with like.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    started = start_ray(ray_address, num_cpus=None)
    algo = None
    try:
        _check_runners(num_env_runners, started, ray_address)
        algo = cfg.build_algo()
        group = algo.env_runner_group
        assert group is not None  # build_algo makes it
        seconds = []
        for i in range(iterations + 1):
            t0 = time.perf_counter()
            episodes: Any = synchronous_parallel_sample(
                worker_set=group,
                max_env_steps=env_steps,
                _uses_new_env_runners=True,
            )
            elapsed = time.perf_counter() - t0
            steps = sum(len(e) for e in episodes)  # env steps of each episode chunk
            if i > 0:
                seconds.append((elapsed, steps))
    finally:
        if algo is not None:
            algo.stop()
        if started:
            import ray

            ray.shutdown()
        torch.set_num_threads(threads)
    rates = [steps / t for t, steps in seconds]
    rate = statistics.median(rates)
    return {
        "env_steps_per_s": rate,
        "robot_steps_per_s": rate * n_robots,
        "num_env_runners": num_env_runners,
        "n_robots": n_robots,
        "iterations": iterations,
        "env_steps": [steps for _, steps in seconds],
        "scenario": scenario,
        "seconds": [round(t, 4) for t, _ in seconds],
    }
