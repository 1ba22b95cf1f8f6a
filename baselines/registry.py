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
from swarm_env.checks import did_you_mean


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


class PolicyRegistry(Mapping[str, PolicyEntry]):
    """The built-in policies by name, in the order they were registered; grows by
    ``register`` and shrinks by ``unregister`` (the entries it starts with stay)."""

    def __init__(self, builtin: Iterable[PolicyEntry] = ()) -> None:
        self._entries: dict[str, PolicyEntry] = {}
        for entry in builtin:
            self.register(entry)
        self._builtin = frozenset(self._entries)

    def __getitem__(self, name: str) -> PolicyEntry:
        try:
            return self._entries[name]
        except KeyError:
            hint = did_you_mean(name, self._entries) if isinstance(name, str) else ""
            raise KeyError(f"no built-in policy {name!r}{hint}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"PolicyRegistry({list(self._entries)})"

    def register(self, entry: PolicyEntry) -> PolicyEntry:
        """Add ``entry``; a name already taken is a ``ValueError``."""
        if not isinstance(entry, PolicyEntry):
            raise TypeError(f"register needs a PolicyEntry, got {type(entry).__name__}")
        if entry.name in self._entries:
            raise ValueError(f"a policy {entry.name!r} is already registered: choose another name")
        self._entries[entry.name] = entry
        return entry

    def unregister(self, name: str) -> PolicyEntry:
        """Remove a policy added by ``register``; a built-in one is a ``ValueError``."""
        entry = self[name]
        if name in self._builtin:
            raise ValueError(f"{name!r} is a built-in policy and cannot be removed")
        del self._entries[name]
        return entry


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
    register_policy(entry)
    try:
        yield entry
    finally:
        unregister_policy(entry.name)
