"""The env runners' sampling throughput, for ``swarm-env bench``."""

from __future__ import annotations

import statistics
import time
from typing import Any

from swarm_env.checks import as_int
from training.rllib.config import rllib_config
from training.rllib.session import check_runners, start_ray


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
    as_int("n_robots", n_robots, ge=1)
    as_int("iterations", iterations, ge=1)
    as_int("env_steps", env_steps, ge=1)
    cfg = rllib_config(
        num_env_runners=num_env_runners, seed=seed, n_robots=n_robots, scenario=scenario
    )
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
        check_runners(num_env_runners, started, ray_address)
        algo = cfg.build_algo()
        seconds = _timed_batches(algo, env_steps, iterations)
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


def _timed_batches(algo: Any, env_steps: int, iterations: int) -> list[tuple[float, int]]:
    """One warm-up batch of ``env_steps`` env steps from every env runner of ``algo``,
    then ``iterations`` timed ones: each one's (wall seconds, env steps sampled)."""
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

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
    return seconds
