"""The rule policy's two commands: ``swarm-env run`` and ``swarm-env reproduce``.

``swarm_env.cli`` finds both here by name (``run_main``, ``reproduce_main``); each lives in
its own module: ``baselines.run`` (one scenario, its video, figures and metrics) and
``baselines.reproduce`` (the paper's §5, claim by claim). The figures they share are in
``baselines.plots``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from baselines.plots import plot_neighbor_counts, plot_series
from baselines.reproduce import reproduce_main
from baselines.run import run_main

__all__ = ["main", "plot_neighbor_counts", "plot_series", "reproduce_main", "run_main"]


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(argv)


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    sys.exit(cli_main(["run", *sys.argv[1:]]))
