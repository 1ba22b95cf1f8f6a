"""The ``swarm-env`` command: one entry point, one module per subcommand.

Each subcommand lives in its own module with a ``main(argv) -> int`` and is imported only
when called, so ``swarm-env run`` imports torch only to run a learned model. The commands
are named here by module path and imported by name, so ``swarm_env`` itself imports nothing
from ``baselines`` or ``training`` (the layers contract in ``pyproject.toml`` checks it).

A command reports a bad input by raising ``swarm_env.clitools.CommandError``: it is
printed as one line, ``swarm-env CMD: message``, and the exit status is 2. Ctrl-C outside a
command's own handling is one line too, with exit status 130 (143 when a fan-out
was stopped by SIGTERM).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from swarm_env.checks import did_you_mean
from swarm_env.clitools import CommandError

COMMANDS: dict[str, tuple[str, str]] = {
    "run": (
        "training.commands.run",
        "film and score one policy (default: the rules) on one scenario",
    ),
    "reproduce": ("baselines.reproduce", "rerun the paper's experiments (§5)"),
    "sweep": ("baselines.sweep", "run the rule controller over a grid of its choices"),
    "bench": ("training.commands.bench", "measure speed; --peers times VMAS and MPE2 too"),
    "train": ("training.commands.train", "train PPO with Stable-Baselines3"),
    "evaluate": ("training.commands.evaluate", "score policies on the paper's metrics"),
    "leaderboard": (
        "training.commands.leaderboard",
        "every controller, scenario, noise level: docs/leaderboard.md",
    ),
}

USAGE = "usage: swarm-env {" + ",".join(COMMANDS) + "} [options]   (swarm-env CMD --help)"


def main(argv: Sequence[str] | None = None) -> int:
    """The ``swarm-env`` entry point: run the subcommand ``argv`` names (default
    ``sys.argv[1:]``) and return its exit status (2 for a bad input or an unknown command)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:<10} {text}")
        return 0 if args else 2
    if args[0] in ("-V", "--version"):
        from swarm_env import __version__

        print(f"swarm-env {__version__}")
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        hint = did_you_mean(name, COMMANDS)
        print(f"swarm-env: unknown command {name!r}{hint}\n{USAGE}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(COMMANDS[name][0])
        entry = getattr(module, f"{name}_main", None) or module.main
        return int(entry(rest) or 0)
    except CommandError as e:
        print(f"swarm-env {name}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        # A command with work worth saving (train) handles the signal itself; anywhere
        # else (importing torch, say) Ctrl-C ends the command with one line, not a trace.
        # A fan-out stopped by SIGTERM raises a KeyboardInterrupt that carries the shell's
        # 128 + signum (143): that is the status, not Ctrl-C's 130.
        print(f"swarm-env {name}: {str(e) or 'interrupted'}", file=sys.stderr)
        code = getattr(e, "exit_code", 130)
        return code if isinstance(code, int) else 130


if __name__ == "__main__":
    sys.exit(main())
