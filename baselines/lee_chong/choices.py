"""The points the paper leaves open, settled as parameters of the rule controller."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_env.checks import as_choice, as_float, as_int

NAVIGATION_READINGS = ("literal", "leader_drift", "drift", "hybrid")
ISOLATED_MODES = ("goal", "stay")
UNIFICATION_GATES = ("other_swarm", "area")
UNIFICATION_TRIGGERS = ("other_swarm", "always")
PARTITION_TRIGGERS = ("forward", "path", "corridor")
PASSAGEWAY_BOUNDS = ("obstacle_or_edge", "obstacles")
FAVOURITE_KEYS = ("magnitude", "width")
OBJECTIVES = ("configurations", "triangle")


@dataclass(frozen=True)
class ControllerChoices:
    """The open points of the paper, settled as parameters (``docs/controller.md``).

    Numbers may be Python or NumPy scalars (never bools); they are stored as Python
    ``float``/``int``. A bad value raises ``ValueError`` naming the field.

    Attributes:
        area_half_angle: half-angle of A(G) (and of A(U)), degrees, in (0, 180].
        partition_half_angle: half-angle of A(|f|max), degrees, in (0, 180]; None: the
            same as ``area_half_angle``.
        forward_half_angle: half-angle of the forward field in which passageways are
            sought (and, with ``partition_trigger="forward"``, obstacles trigger
            partition), degrees, in (0, 180].
        partition_trigger: which obstacles trigger partition: "forward" (a blocked ray in
            the forward field: the default), "path" (a blocked ray within
            ``path_half_angle`` of G: "an obstacle in its path", §4.2) or "corridor" (a
            blocked ray in the forward field whose hit point lies within
            ``path_half_width``·d_u of the line through the robot along G: the strip it
            would sweep).
        path_half_angle: half-angle of the path cone of ``partition_trigger="path"``,
            degrees, in (0, 180].
        path_half_width: half-width of the strip of ``partition_trigger="corridor"``, in
            units of d_u, > 0.
        partition_range: only obstacles nearer than partition_range·d_u trigger partition
            (passageways are still measured over the whole SB), > 0; None: SB.
        free_fraction: a lidar ray is free when its range >= free_fraction·SB, in (0, 1].
        passageway_bounds: what may close a passageway: "obstacle_or_edge" (an obstacle,
            or the SB edge: the default) or "obstacles" (an obstacle on both sides; a
            robot that sees no such gap ahead falls back to the default rule).
        favourite_by: which passageway is the favourite: "magnitude" (largest |f_j| =
            w_j/d_j, eq. 8: the default) or "width" (largest w_j, §5).
        du_tolerance: a robot is "at d_u" (D_u of unification) when |dist − d_u| <=
            du_tolerance·d_u, in (0, 0.5).
        step_tolerance: slack on unification's 60° steps, degrees, in [0, 30).
        link_factor: robots at most link_factor·d_u apart are linked when recognising
            another swarm, > 0.
        min_other_swarm: robots of another component needed to recognise another swarm,
            an int >= 1.
        unification_gate: which robots of A(U) may be unification's s1: "area" (any robot
            in A(U), as the paper's text reads: the default, chosen by the claims × readings
            matrix, docs/controller.md §8) or "other_swarm" (only the robots of the other
            swarm that made the robot unify: the default before that matrix, reading
            "gated").
        unification_trigger: who tries unification: "other_swarm" (a robot that sees
            another swarm and no obstacle: Fig. 2, the default) or "always" (every robot
            that sees no obstacle; the rule applies where it has a free side and a robot
            in A(U), whose s1 may then be any robot of A(U)).
        isolated: what a robot that sees nobody does: "goal" (move toward p_v at full speed,
            i.e. along G or f_max) or "stay".
        navigation: how the swarm advances toward the goal: "literal" (p_ti only: measured,
            the swarm stops or retreats), "leader_drift" (only robots whose s1 is the
            virtual point add ``drift`` along their area direction: deadlocks in
            passages) or "drift" (every robot adds it: the default).
        drift: the added motion along G (or f_max), as a fraction of max_step, in [0, 1].
        drift_yields: the drift of a robot is cut short where it would bring the robot
            nearer than drift_yields·d_u to a robot it sees (nearer than it already is, if
            less), meant to keep robots gathering at a light source from pressing into
            each other, in (0, 1]; None (the default: 0.9 was measured worse, docs/
            controller.md §12): the drift is made in full.
        objective: what a robot that sees no obstacle aims at: "configurations" (§4.3's
            max Σ E_i: the free site with the most robots at d_u, ``configurations.py``;
            the default, docs/controller.md §11) or "triangle" (one triangle with the
            (s1, s2) of §4.1, and §4.3's rule only on another swarm: the default before).
        site_tolerance: a robot is at d_u from a site, and a pair is a lattice edge, when
            the distance is within site_tolerance·d_u of d_u, in (0, 0.5).
        site_reach: the pairs of a site lie within site_reach·d_u of the robot, > 0.
        site_gain: how many more configurations another site must offer before a robot
            leaves its own, an int >= 0.
        separation: a robot that sees a robot nearer than separation·d_u (and holds no
            site) forms its triangle with its nearest robot, from any side (§4.1's
            Σ_T (d_k − d_u)², eq. 7), in (0, 1]; None: never.
    """

    area_half_angle: float = 95.0
    partition_half_angle: float | None = 60.0
    forward_half_angle: float = 90.0
    partition_trigger: str = "forward"
    path_half_angle: float = 15.0
    path_half_width: float = 1.0
    partition_range: float | None = None
    free_fraction: float = 1.0
    passageway_bounds: str = "obstacle_or_edge"
    favourite_by: str = "magnitude"
    du_tolerance: float = 0.3
    step_tolerance: float = 15.0
    link_factor: float = 0.5 * (1.0 + math.sqrt(3.0))
    min_other_swarm: int = 3
    unification_gate: str = "area"
    unification_trigger: str = "other_swarm"
    isolated: str = "goal"
    navigation: str = "drift"
    drift: float = 0.7
    drift_yields: float | None = None
    objective: str = "configurations"
    site_tolerance: float = 0.1
    site_reach: float = 1.6
    site_gain: int = 1
    separation: float | None = 0.9

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)  # the dataclass is frozen

        put("area_half_angle", as_float("area_half_angle", self.area_half_angle, gt=0, le=180))
        if self.partition_half_angle is None:
            put("partition_half_angle", self.area_half_angle)
        put(
            "partition_half_angle",
            as_float("partition_half_angle", self.partition_half_angle, gt=0, le=180),
        )
        put(
            "forward_half_angle",
            as_float("forward_half_angle", self.forward_half_angle, gt=0, le=180),
        )
        put(
            "partition_trigger",
            as_choice("partition_trigger", self.partition_trigger, PARTITION_TRIGGERS),
        )
        put("path_half_angle", as_float("path_half_angle", self.path_half_angle, gt=0, le=180))
        put("path_half_width", as_float("path_half_width", self.path_half_width, gt=0))
        if self.partition_range is not None:
            put("partition_range", as_float("partition_range", self.partition_range, gt=0))
        put("free_fraction", as_float("free_fraction", self.free_fraction, gt=0, le=1))
        put(
            "passageway_bounds",
            as_choice("passageway_bounds", self.passageway_bounds, PASSAGEWAY_BOUNDS),
        )
        put("favourite_by", as_choice("favourite_by", self.favourite_by, FAVOURITE_KEYS))
        put("du_tolerance", as_float("du_tolerance", self.du_tolerance, gt=0, lt=0.5))
        put("step_tolerance", as_float("step_tolerance", self.step_tolerance, ge=0, lt=30))
        put("link_factor", as_float("link_factor", self.link_factor, gt=0))
        put("drift", as_float("drift", self.drift, ge=0, le=1))
        put("min_other_swarm", as_int("min_other_swarm", self.min_other_swarm, ge=1))
        put(
            "unification_gate",
            as_choice("unification_gate", self.unification_gate, UNIFICATION_GATES),
        )
        put(
            "unification_trigger",
            as_choice("unification_trigger", self.unification_trigger, UNIFICATION_TRIGGERS),
        )
        put("isolated", as_choice("isolated", self.isolated, ISOLATED_MODES))
        put("navigation", as_choice("navigation", self.navigation, NAVIGATION_READINGS))
        if self.drift_yields is not None:
            put("drift_yields", as_float("drift_yields", self.drift_yields, gt=0, le=1))
        put("objective", as_choice("objective", self.objective, OBJECTIVES))
        put("site_tolerance", as_float("site_tolerance", self.site_tolerance, gt=0, lt=0.5))
        put("site_reach", as_float("site_reach", self.site_reach, gt=0))
        put("site_gain", as_int("site_gain", self.site_gain, ge=0))
        if self.separation is not None:
            put("separation", as_float("separation", self.separation, gt=0, le=1))
