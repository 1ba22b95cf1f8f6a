"""Named readings of the paper: whole sets of ``ControllerChoices`` that each follow one
sentence of it (``docs/controller.md``, "Named readings").

``READINGS[name]`` is the ``ControllerChoices`` of a reading; ``LeeChongPolicy(env,
reading=name, **choices)`` starts from it and overrides single fields. ``DEFAULT_READING``
names the reading ``LeeChongPolicy(env)`` runs; how it is chosen is stated in
``docs/controller.md`` ("How the default reading is chosen").
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from baselines.lee_chong.choices import ControllerChoices
from swarm_env.checks import as_choice

DEFAULT_READING = "default"
"""The name of the reading ``LeeChongPolicy(env)`` runs."""

READINGS: Mapping[str, ControllerChoices] = MappingProxyType(
    {
        # The choices settled one by one in docs/controller.md §1–§10, with A(U) read as
        # the paper writes it (any robot of A(U) may be s1). Measured as "literal_au", it
        # held the most claims of the matrix, so the rule of docs/controller.md made it the
        # default ("How the default reading is chosen").
        "default": ControllerChoices(),
        # The default before the matrix: s1 of unification only from the other swarm. It and
        # the three readings defined on it below keep one triangle per robot (objective
        # "triangle", the rule before §4.3's objective, issue 22), so they stay the readings
        # that were measured.
        "gated": ControllerChoices(unification_gate="other_swarm", objective="triangle"),
        # §4.1 and §4.3 word for word: the target is p_ti alone (no drift), and s1 of
        # unification is any robot of A(U).
        "literal": ControllerChoices(navigation="literal", unification_gate="area"),
        # §5 "The rest of the robots just follow their neighbors" and §4.2 "|f|max forces
        # r_i move": only p_v users are driven in maintenance, every robot in partition.
        # A(G) of 60°: with 95° the robots of a lattice row see each other abreast, nobody
        # uses p_v, and the swarm does not move (docs/controller.md, "Named readings").
        # This and the next two were defined on the gated default, and are kept as measured.
        "hybrid": ControllerChoices(
            navigation="hybrid",
            area_half_angle=60.0,
            unification_gate="other_swarm",
            objective="triangle",
        ),
        # §4.2 "detects an obstacle in its path": partition fires for a blocked ray near G.
        "path_trigger": ControllerChoices(
            partition_trigger="path", unification_gate="other_swarm", objective="triangle"
        ),
        # §4.2 Fig. 5(a): a passageway s_j of width w_j between obstacles.
        "bounded_passageways": ControllerChoices(
            passageway_bounds="obstacles", unification_gate="other_swarm", objective="triangle"
        ),
    }
)
"""Every named reading, by name (read-only)."""


def reading_choices(name: object) -> ControllerChoices:
    """``READINGS[name]``, or ``ValueError`` naming the readings (with a did-you-mean)."""
    return READINGS[as_choice("reading", name, tuple(READINGS))]
