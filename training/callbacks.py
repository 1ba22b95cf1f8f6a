"""The SB3 callbacks of ``swarm-env train``: reward terms, progress bar, checkpoints, stops."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from swarm_env.rewards import TERMS
from training.run_folder import RunRecord
from training.signals import SignalStop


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
