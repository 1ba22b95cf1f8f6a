"""Shared test inputs and helpers: the tiny training run, the evaluate command."""

from __future__ import annotations

# `swarm-env train` flags of a tiny run: 2 worlds x 4 robots, rollouts of 32 steps x 8
# sub-envs = 256 timesteps.
TINY_TRAIN = [
    "--scenario=fig7",
    "--n-robots=4",
    "--n-worlds=2",
    "--max-cycles=40",
    "--set=ppo.n_steps=32",
    "--set=ppo.batch_size=64",
    "--set=ppo.n_epochs=2",
    "--no-progress-bar",
]


def run_evaluate(argv: list[str]) -> int:
    """``swarm-env evaluate ARGV`` as the console script runs it: its exit status."""
    from swarm_env import cli

    try:
        return cli.main(["evaluate", *argv])
    except SystemExit as e:  # argparse's errors
        return int(e.code or 0)
