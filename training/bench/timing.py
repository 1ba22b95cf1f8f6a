"""Timing helpers shared by ``swarm-env bench`` and the peers' timer (``training.bench.peers``).

This module imports only the standard library (SB3 lazily, for PPO), so ``training.bench.peers``
can import it in the peers' interpreter, which has vmas and mpe2 but need not have
swarm_env's own dependencies.

The method: a warm-up, then ``repeats`` timed repeats of about ``target_s`` seconds each;
the median. Actions are drawn before timing (``cycling``), so the timed loop holds only the
step.
"""

from __future__ import annotations

import itertools
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any


def timed(
    step: Callable[[], object], target_s: float, repeats: int, warm_s: float = 0.3
) -> tuple[float, list[float], int]:
    """Median seconds per call of ``step``, the raw repeat times, and calls per repeat."""
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < warm_s:
        step()
        n += 1
    per = (time.perf_counter() - t0) / n
    calls = max(3, min(200_000, int(target_s / per)))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / calls, times, calls


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cycling(step: Callable[[Any], object], bank: Sequence[Any]) -> Callable[[], object]:
    """A no-argument step feeding ``bank``'s pre-drawn joint actions to ``step`` in turn, so
    the timed loop holds only the step itself."""
    actions = itertools.cycle(bank)
    return lambda: step(next(actions))


def rates(n_robots: int, per: float, times: Sequence[float], calls: int) -> dict[str, Any]:
    """The common fields of a throughput measurement: median seconds ``per`` step."""
    return {
        "steps_per_repeat": calls,
        "repeat_s": [round(t, 4) for t in times],
        "ms_per_step": round(1e3 * per, 4),
        "env_steps_per_s": round(1.0 / per, 3),
        "robot_steps_per_s": round(n_robots / per, 1),
        "peak_rss_mb": round(peak_rss_mb(), 1),
    }


def rollout_timer() -> Any:
    """An SB3 callback adding up the time spent collecting rollouts (env + policy forward)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class RolloutTimer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.seconds = 0.0
            self._t0 = 0.0

        def _on_rollout_start(self) -> None:
            self._t0 = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.seconds += time.perf_counter() - self._t0

        def _on_step(self) -> bool:
            return True

    return RolloutTimer()


def time_step_wait(venv: Any) -> list[float]:
    """Make ``venv.step_wait`` add its time to the returned one-item list (SB3's
    ``VecEnv.step`` calls ``self.step_wait()``, so the instance attribute is what runs)."""
    total = [0.0]
    step_wait = venv.step_wait

    def timed() -> Any:
        t0 = time.perf_counter()
        out = step_wait()
        total[0] += time.perf_counter() - t0
        return out

    venv.step_wait = timed
    return total


def time_ppo_learn(
    make_env: Callable[[], Any],
    n_envs: int,
    total_timesteps: int,
    repeats: int,
    seed: int,
    n_steps: int = 2048,
    batch_size: int = 64,
) -> dict[str, Any]:
    """Wall and rollout times of ``repeats`` fresh PPO ``learn()`` runs (after a short
    warm-up run), as the result fields of a PPO measurement; SB3's defaults but for
    ``n_steps`` and ``batch_size`` (SB3's own defaults: 2048 and 64). ``env_s`` is the part
    of the rollout spent in the VecEnv's ``step_wait`` (auto-resets included), the rest of
    the rollout being SB3's own per-step work."""
    from stable_baselines3 import PPO

    PPO("MlpPolicy", make_env(), n_steps=64, seed=seed, device="cpu").learn(64 * n_envs * 2)
    walls, rollouts, envs, counts = [], [], [], []
    for _ in range(repeats):
        venv = make_env()
        env_s = time_step_wait(venv)
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=n_steps,
            batch_size=batch_size,
            seed=seed,
            device="cpu",
            verbose=0,
        )
        timer = rollout_timer()
        t0 = time.perf_counter()
        model.learn(total_timesteps=total_timesteps, callback=timer)
        walls.append(time.perf_counter() - t0)
        rollouts.append(timer.seconds)
        envs.append(env_s[0])
        counts.append(model.num_timesteps)
    return {
        "n_steps": n_steps,
        "batch_size": batch_size,
        "env_s": [round(x, 3) for x in envs],
        "sb3_timesteps": counts[0],
        "wall_s": [round(x, 3) for x in walls],
        "timesteps_per_s": round(counts[0] / statistics.median(walls), 1),
        "rollout_s": [round(x, 3) for x in rollouts],
        "rollout_timesteps_per_s": round(counts[0] / statistics.median(rollouts), 1),
    }
