"""The table of built-in policies: each policy a spec can name, declared once.

``POLICIES`` maps a name (``--policies NAME``, a leaderboard controller's spec) to a
``PolicyEntry``: what it is, the class that builds it (``cls(env, **params)``), and whether
it takes parameters on the command line (``NAME:KEY=VALUE,...``, keys of ``cls.DEFAULTS``).
``training.evaluation.specs`` turns specs into policies from this table; a new policy is one
entry::

    from baselines.registry import PolicyEntry, register_policy

    register_policy(PolicyEntry("still", "every robot stays put", ZeroPolicy))

and ``registered_policy(entry)`` adds one for the length of a ``with`` block (tests). Specs
with a prefix (``rules:READING``, ``model:PATH``, ``rllib:PATH``) are read by the specs
module itself.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from baselines.comparators import GoToGoalPolicy, OlfatiSaberPolicy, ReynoldsPolicy
from baselines.lee_chong import LeeChongPolicy
from baselines.simple import RandomPolicy, ZeroPolicy
from swarm_env.registry import Registry


@dataclass(frozen=True)
class PolicyEntry:
    """One built-in policy.

    Attributes:
        name: its spec (``--policies NAME``); not a prefix spec (no ``:``).
        description: one line for ``--help`` and the docs.
        cls: builds the policy for an env: ``cls(env, **params)``.
        tunable: ``NAME:KEY=VALUE,...`` sets the parameters ``cls.DEFAULTS`` names.
    """

    name: str
    description: str
    cls: Callable[..., Any]
    tunable: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or ":" in self.name:
            raise ValueError(
                f"PolicyEntry name must be a non-empty spec without ':', got {self.name!r}"
            )
        if not callable(self.cls):
            raise ValueError(f"PolicyEntry {self.name!r}: cls must be callable")
        if self.tunable and not isinstance(getattr(self.cls, "DEFAULTS", None), Mapping):
            raise ValueError(f"PolicyEntry {self.name!r}: a tunable policy's cls needs DEFAULTS")

    def factory(self, **params: float) -> Callable[[Any], Any]:
        """``factory(env) -> policy``, with ``params`` (a tunable policy's) set."""
        return functools.partial(self.cls, **params) if params else self.cls


class PolicyRegistry(Registry[PolicyEntry]):
    """The built-in policies by name, in the order they were registered
    (``swarm_env.registry.Registry``: the entries it starts with stay)."""

    def __init__(self, builtin: Iterable[PolicyEntry] = ()) -> None:
        super().__init__("built-in policy", PolicyEntry, _entry_name, builtin)


def _entry_name(entry: PolicyEntry) -> str:
    return entry.name


POLICIES = PolicyRegistry(
    (
        PolicyEntry(
            "rules", "the paper's rule controller (baselines.LeeChongPolicy)", LeeChongPolicy
        ),
        PolicyEntry(
            "olfati-saber",
            "Olfati-Saber 2006 flocking, alpha-lattice + lidar beta-agents + gamma along G "
            "(baselines.OlfatiSaberPolicy)",
            OlfatiSaberPolicy,
            tunable=True,
        ),
        PolicyEntry(
            "reynolds",
            "Reynolds boids: separation, cohesion, goal steering, lidar avoidance "
            "(baselines.ReynoldsPolicy)",
            ReynoldsPolicy,
            tunable=True,
        ),
        PolicyEntry(
            "goal", "straight along G at full speed (baselines.GoToGoalPolicy)", GoToGoalPolicy
        ),
        PolicyEntry(
            "random", "uniform random actions in [-1, 1]^2, seeded per episode", RandomPolicy
        ),
        PolicyEntry("zero", "every robot stays put (action (0, 0))", ZeroPolicy),
    )
)
"""Every built-in policy, in ``--help`` order."""


def register_policy(entry: PolicyEntry) -> PolicyEntry:
    """``POLICIES.register(entry)``: a new built-in policy for every spec reader."""
    return POLICIES.register(entry)


def unregister_policy(name: str) -> PolicyEntry:
    """``POLICIES.unregister(name)``: remove a policy added by ``register_policy``."""
    return POLICIES.unregister(name)


@contextmanager
def registered_policy(entry: PolicyEntry) -> Iterator[PolicyEntry]:
    """``register_policy(entry)`` for the length of a ``with`` block (tests)."""
    with POLICIES.registered(entry):
        yield entry
