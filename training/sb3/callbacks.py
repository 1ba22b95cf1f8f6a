"""The SB3 callbacks of ``swarm-env train``: reward terms, the paper's measures, progress
bar, checkpoints, stops."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from swarm_env.checks import as_int
from swarm_env.registry import EPISODE_METRICS, final_series
from swarm_env.rewards import TERMS
from training.runs.folder import RunRecord
from training.runs.signals import SignalStop
from training.sb3.vec_env import FlockingVecEnv

PAPER_PREFIX = "paper/"


def paper_metrics() -> dict[str, str]:
    """TensorBoard key (under ``PAPER_PREFIX``) -> the ``FlockingEnv.metrics()`` key it
    averages over the episodes that end in a rollout: every per-episode metric of
    ``swarm_env.registry.EPISODE_METRICS`` that is the final value of a per-state series
    (``final_series``), under its own key, and the final state's min pair distance
    (``final_min_pair_distance``: ``swarm-env evaluate``'s ``min_pair_distance`` is the
    minimum over the episode, which one final state cannot give)."""
    table = {m.key: final_series(m) for m in EPISODE_METRICS.values()}
    out = {key: name for key, name in table.items() if name is not None}
    out["final_min_pair_distance"] = "min_pair_distance"
    return out


PAPER_METRICS: Mapping[str, str] = paper_metrics()
"""``paper_metrics()`` of the built-in table (a metric registered later is logged too:
the callback reads ``paper_metrics()`` when training starts)."""
# 1 for an episode that ends as one swarm, else 0: its mean is the fraction of such episodes.
ONE_SWARM = "final_one_swarm"
PAPER_KEYS: tuple[str, ...] = tuple(PAPER_PREFIX + k for k in (*PAPER_METRICS, ONE_SWARM))


class RewardTermsCallback(BaseCallback):
    """Logs each reward term's mean per robot-step over a rollout as ``reward_terms/<name>``.

    Reads the batch arrays ``FlockingVecEnv`` puts in ``infos[0]["reward_terms"]``: a few
    means per step, no per-robot work.
    """

    def __init__(self) -> None:
        super().__init__()
        self._sums = np.zeros(len(TERMS))
        self._count = 0

    def _on_rollout_start(self) -> None:
        self._sums[:] = 0.0
        self._count = 0

    def _on_step(self) -> bool:
        terms = self.locals["infos"][0].get("reward_terms")
        if terms:
            self._sums += [float(terms[name].mean()) for name in TERMS]
            self._count += 1
        return True

    def _on_rollout_end(self) -> None:
        if self._count == 0:
            return
        means = self._sums / self._count
        for name, value in zip(TERMS, means, strict=True):
            self.logger.record(f"reward_terms/{name}", float(value))
        self.logger.record("reward_terms/total", float(means.sum()))


class PaperMetricsCallback(BaseCallback):
    """Logs the paper's measures of the episodes that end while training, as ``paper/<key>``.

    At each episode end ``FlockingVecEnv`` scores the last state of its first
    ``metrics_worlds`` worlds with ``FlockingEnv.metrics()`` (the definitions of
    ``swarm_env.metrics`` that ``swarm-env evaluate`` uses), before the automatic reset; this
    callback sets ``metrics_worlds`` for the run (restored when training ends) and passes each
    scored episode to ``logger.record_mean``. So every SB3 log (every ``log_interval``
    rollouts) shows, per key of ``PAPER_KEYS``, the mean over the episodes that ended since the
    previous log, and nothing in a log without such an episode. A value undefined for a
    state (NaN or inf, e.g. the DM error of robots that all lost their neighbours) is left out
    of that key's mean.

    Keys (``paper_metrics()``, read when training starts): every per-episode metric of
    ``swarm_env.registry.EPISODE_METRICS`` that is a final state's value
    (``final_distance_matrix_error``, ``final_mean_neighbors_at_du``, ``final_n_components``,
    ``obstacle_contacts`` (robot-steps in contact over the episode), ``final_goal_progress``,
    ``final_arrival_fraction``, the final flock measures ...), ``final_min_pair_distance``, and
    ``final_one_swarm`` (the fraction of episodes that end as one swarm). docs/training.md
    has the table.

    Cost: one ``metrics()`` per scored world per episode, nothing per step but a dict lookup.

    Args:
        n_worlds: score the first ``n_worlds`` worlds; None (default) scores every world.
            More than the env has raises ``ValueError`` when training starts.
    """

    def __init__(self, n_worlds: int | None = None) -> None:
        super().__init__()
        self.n_worlds = None if n_worlds is None else as_int("n_worlds", n_worlds, ge=1)
        self._venv: FlockingVecEnv | None = None
        self._previous = 0
        self._n = 0
        self._keys: Mapping[str, str] = PAPER_METRICS

    def _on_training_start(self) -> None:
        venv = self.training_env.unwrapped
        if not isinstance(venv, FlockingVecEnv):
            raise TypeError(
                "PaperMetricsCallback needs a FlockingVecEnv (wrapped or not), got "
                f"{type(venv).__name__}"
            )
        n = venv.n_worlds if self.n_worlds is None else self.n_worlds
        if n > venv.n_worlds:
            raise ValueError(
                f"PaperMetricsCallback(n_worlds={n}): the env has only {venv.n_worlds} worlds"
            )
        self._n = n
        self._keys = paper_metrics()
        self._venv, self._previous = venv, venv.metrics_worlds
        venv.metrics_worlds = max(n, self._previous)

    def _on_step(self) -> bool:
        final = self.locals["infos"][0].get("final_metrics")
        if final:
            for world, metrics in final.items():
                if world < self._n:  # the env may score more worlds for someone else
                    self.record_episode(metrics)
        return True

    def record_episode(self, metrics: Mapping[str, Any]) -> None:
        """Add one episode's final metrics (a ``FlockingEnv.metrics()`` dict) to the means."""
        for key, name in self._keys.items():
            value = float(metrics[name])
            if math.isfinite(value):
                self.logger.record_mean(PAPER_PREFIX + key, value)
        self.logger.record_mean(PAPER_PREFIX + ONE_SWARM, float(metrics["n_components"] == 1))

    def _on_training_end(self) -> None:
        if self._venv is not None:
            self._venv.metrics_worlds = self._previous
            self._venv = None


class ProgressBarCallback(BaseCallback):
    """A tqdm bar over timesteps, with the mean episode return of recent episodes.

    SB3's own ``progress_bar=True`` needs ``rich`` as well as tqdm; this needs tqdm only
    (a dependency of swarm_env).
    """

    def __init__(self) -> None:
        super().__init__()
        self.pbar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        # PPO collects whole rollouts, so it stops at the first multiple of the rollout
        # size past the request: make that the bar's end.
        start = self.model.num_timesteps
        rollout = getattr(self.model, "n_steps", 1) * self.training_env.num_envs
        total = start + -(-(int(self.locals["total_timesteps"]) - start) // rollout) * rollout
        self.pbar = tqdm(
            total=total,
            initial=self.model.num_timesteps,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
        )

    def _on_step(self) -> bool:
        self.pbar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.ep_info_buffer
        if buf:
            self.pbar.set_postfix(ep_rew_mean=f"{np.mean([e['r'] for e in buf]):.1f}")

    def _on_training_end(self) -> None:
        self.close()

    def close(self) -> None:
        """Close the bar, if it is open (done at the end of training too)."""
        if self.pbar is not None:
            self.pbar.close()
            self.pbar = None


class CheckpointEvery(BaseCallback):
    """A checkpoint every ``every`` env steps, written atomically and named in the status."""

    def __init__(self, record: RunRecord, every: int) -> None:
        super().__init__()
        self.record = record
        self.every = every

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.record.save_checkpoint(self.model)
        return True


class StopOnSignal(BaseCallback):
    """Ends ``learn()`` at the first env step after ``stop`` caught a signal."""

    def __init__(self, stop: SignalStop) -> None:
        super().__init__()
        self.stop = stop
        self.stopped = False

    def _on_step(self) -> bool:
        self.stopped = self.stop.signum is not None
        return not self.stopped
