"""``swarm-env train --backend rllib``: the training run, in the run folder of the SB3 backend."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from baselines.fanout import FanOutError
from swarm_env.clitools import CommandError, release
from training.runs.folder import RunRecord, first_line, open_run_dir
from training.runs.interrupts import failed, second_signal, stop_if_signalled
from training.runs.signals import ForcedStop, SignalStop

if TYPE_CHECKING:
    from ray.rllib.algorithms.algorithm import Algorithm

    from training.runs.config import TrainConfig

from training.rllib.checkpoints import checkpoint_dir, read_info, save_checkpoint
from training.rllib.common import MODEL_DIR, PROGRESS_FILE
from training.rllib.config import config_of, module_ids
from training.rllib.session import check_runners, start_ray


# ---- training --------------------------------------------------------------------------------
class _Run:
    """One session of ``train_rllib``: the algorithm, its timestep count, its records."""

    def __init__(self, algo: Algorithm, cfg: TrainConfig, timesteps: int) -> None:
        self.algo = algo
        self.cfg = cfg
        self.start = self.timesteps = timesteps  # where this session started, and is now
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
    except ValueError as e:  # RLlib's own validation; training.runs.config should catch it first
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

    torch.set_num_threads(cfg.torch_threads)
    started = _start_ray(ray_address)
    algo: Algorithm | None = None
    try:
        try:
            check_runners(cfg.rllib.num_env_runners, started, ray_address)
        except ValueError as e:
            raise CommandError(str(e)) from None
        with SignalStop(armed=False):
            algo, start = build_algo(cfg, resume)
        run = _Run(algo, cfg, start)
        _train_in_folder(run, run_dir, resume, replace=replace, in_place=in_place)
        return run.timesteps
    finally:
        if algo is not None:
            algo.stop()
        if started:
            import ray

            ray.shutdown()
        # The run folder was claimed when it was chosen (training.runs.folder.choose_run_dir);
        # once its run has ended another process may take it (--overwrite, --resume).
        release(run_dir)


def _start_ray(ray_address: str | None) -> bool:
    """``start_ray(ray_address)``, with a signal held off meanwhile; whether a session was
    started here. No Ray at the address, or a local one that cannot start, is a
    ``CommandError`` naming it."""
    with SignalStop(armed=False):
        try:
            return start_ray(ray_address)
        except FanOutError as e:  # no Ray answers at the address: the message names it
            raise CommandError(str(e)) from None
        except (ConnectionError, RuntimeError, ValueError) as e:  # a local Ray that cannot start
            raise CommandError(f"--ray-address {ray_address}: {first_line(e)}") from None


def _train_in_folder(
    run: _Run, run_dir: Path, resume: Path | None, *, replace: bool, in_place: bool
) -> None:
    """Open ``run_dir``, train ``run`` to its total, save ``rllib_model/`` and record how the
    run ended in ``status.json`` (finished, interrupted by a signal, failed)."""
    with SignalStop(armed=True) as stop:
        record: RunRecord | None = None
        try:
            open_run_dir(run_dir, run.cfg, replace, in_place)
            record = RunRecord.start(run_dir, run.cfg, run.start, resume, in_place)
            finished = _loop(run, record, stop, in_place)
        except ForcedStop as e:
            raise second_signal(record, e.signum, run.timesteps, run_dir) from None
        except Exception as e:
            failed(stop, record, run.timesteps, e)
            raise
        stop_if_signalled(stop, record, finished, run.timesteps, lambda: run.save(record))
        save_checkpoint(run.algo, run_dir / MODEL_DIR, {"timesteps": run.timesteps, **run.info})
        record.end_session("finished")
        record.write(state="finished", timesteps=run.timesteps, model=MODEL_DIR)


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
