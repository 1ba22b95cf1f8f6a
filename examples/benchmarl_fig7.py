"""MAPPO (or IPPO) from BenchMARL on the fig7 flocking task, on the CPU.

Needs the ``benchmarl`` extra (torchrl, tensordict, hydra-core, av<14, and
``pip install --no-deps benchmarl==1.5.2``). From the repository root:

    python examples/benchmarl_fig7.py                  # MAPPO, 10 robots, 4 iterations
    python examples/benchmarl_fig7.py --algorithm ippo --iterations 2 --n-robots 5

Each iteration collects ``--frames`` env-steps (one frame is one step of one world, i.e. of
all its robots) from ``--worlds`` worlds stepped as one batch, then trains. BenchMARL writes
its CSV logs (episode rewards, the losses and the paper's metrics at episode ends) under
``--out``. The defaults are small, to show the path end to end in a minute or two, not to
learn to flock.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.experiment import Callback, Experiment, ExperimentConfig
from benchmarl.models import MlpConfig

from training.torchrl.benchmarl import FlockingTask, FlockingTaskConfig


def build_experiment(
    algorithm: str = "mappo",
    *,
    n_robots: int = 10,
    max_cycles: int = 100,
    worlds: int = 4,
    frames: int = 400,
    iterations: int = 4,
    seed: int = 0,
    out: str = "runs/benchmarl",
    callbacks: list[Callback] | None = None,
) -> Experiment:
    """A BenchMARL ``Experiment`` of ``algorithm`` ("mappo" or "ippo") on fig7, on the CPU,
    with no evaluation, no rendering and CSV logs only; ``callbacks`` are BenchMARL's."""
    task = FlockingTask.FIG7.get_task(FlockingTaskConfig(n_robots=n_robots, max_cycles=max_cycles))
    algorithms = {"mappo": MappoConfig, "ippo": IppoConfig}
    if algorithm not in algorithms:
        raise ValueError(f"algorithm must be 'mappo' or 'ippo', got {algorithm!r}")
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.max_n_iters = iterations
    config.max_n_frames = None
    config.on_policy_collected_frames_per_batch = frames
    config.on_policy_n_envs_per_worker = worlds
    config.on_policy_minibatch_size = min(frames, 200)
    config.on_policy_n_minibatch_iters = 4
    config.evaluation = False
    config.render = False
    config.loggers = ["csv"]
    config.create_json = False
    config.checkpoint_at_end = False
    Path(out).mkdir(parents=True, exist_ok=True)
    config.save_folder = out
    return Experiment(
        task=task,
        algorithm_config=algorithms[algorithm].get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=seed,
        config=config,
        callbacks=callbacks,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", choices=("mappo", "ippo"), default="mappo")
    parser.add_argument("--n-robots", type=int, default=10)
    parser.add_argument("--max-cycles", type=int, default=100)
    parser.add_argument("--worlds", type=int, default=4, help="worlds stepped as one batch")
    parser.add_argument("--frames", type=int, default=400, help="env-steps per iteration")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/benchmarl", help="BenchMARL's save folder")
    args = parser.parse_args(argv)
    experiment = build_experiment(
        args.algorithm,
        n_robots=args.n_robots,
        max_cycles=args.max_cycles,
        worlds=args.worlds,
        frames=args.frames,
        iterations=args.iterations,
        seed=args.seed,
        out=args.out,
    )
    experiment.run()
    print(
        f"{args.algorithm}: {experiment.n_iters_performed} iterations, "
        f"{experiment.total_frames} frames, logs in {experiment.folder_name}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
