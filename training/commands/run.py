"""``swarm-env run``: film and score one policy on one scenario.

The command of ``baselines.run`` (where the episode, the video, the figures and the metrics
are made) with the policy named by ``--policy`` resolved here, as ``swarm-env evaluate``
resolves its policies (``training.evaluation.specs``): ``rules``, ``random``, ``zero`` or
``model:PATH``. It lives in ``training`` because a learned model is loaded by this layer;
it imports neither torch nor SB3 unless ``--policy`` names a model, so ``swarm-env run``
works with the package alone, and a model without the train extra is one line saying what
to install. A model runs with one torch thread unless the process chose a count
(``training.evaluation.specs.model_policy``).
"""

from __future__ import annotations

from collections.abc import Sequence

from baselines.run import ResolvedPolicy, run_command
from training.evaluation.specs import (
    checked_factory,
    policy_from_spec,
    policy_name,
)


def resolve_policy(spec: str, seed: int) -> ResolvedPolicy:
    """The policy of ``spec`` for an episode seeded ``seed``, checked (a policy that breaks
    the API is a ``PolicyError`` naming it) and named for the run's folder. For a model,
    torch is set to one thread."""
    factory = policy_from_spec(spec)  # a model sets torch's threads (model_policy)
    return ResolvedPolicy(checked_factory(spec, factory, seed), policy_name(spec))


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env run``; a bad input raises ``CommandError`` (one line, exit 2)."""
    return run_command(argv, resolve_policy)
