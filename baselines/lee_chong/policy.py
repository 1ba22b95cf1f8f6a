"""``LeeChongPolicy``: the dispatch of paper Fig. 2 over the rules, per robot and step."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.base import BatchPolicy, cap_norm
from baselines.lee_chong.choices import ControllerChoices
from baselines.lee_chong.configurations import configuration_sites
from baselines.lee_chong.geometry import (
    EPS,
    BoolArray,
    ComplexArray,
    FloatArray,
    IntArray,
    NeighborFrame,
    as_complex,
    as_points,
    neighbor_frame,
    unit_directions,
)
from baselines.lee_chong.maintenance import VIRTUAL, sector_rule
from baselines.lee_chong.partition import find_passageways
from baselines.lee_chong.readings import DEFAULT_READING, reading_choices
from baselines.lee_chong.unification import other_swarm_slots, unification_rule
from swarm_env.checks import check_known, not_real, real_array
from swarm_env.params import FlockingParams, ObservationLayout, policy_params

BEHAVIORS: tuple[str, ...] = ("maintenance", "partition", "unification", "isolated")
"""Names of the behaviour codes in ``LeeChongPolicy.last_behavior`` (index = code)."""
MAINTENANCE, PARTITION, UNIFICATION, ISOLATED = 0, 1, 2, 3

_CHOICE_NAMES = tuple(f.name for f in dataclasses.fields(ControllerChoices))


def _yield_fraction(
    neighbors: ComplexArray, visible: BoolArray, advance: ComplexArray, keep: float
) -> FloatArray:
    """The fraction t in [0, 1] of each robot's ``advance`` (N,) it may make without coming
    nearer than ``keep`` to a robot it sees (or nearer than it already is, if that is
    less): the largest t with |r_j − t·v| >= min(keep, |r_j|) for every visible r_j (N, K).

    |r − t v|² = |r|² − 2t (r·v) + t²|v|² first reaches c = min(keep, |r|)² at the smaller
    root of that quadratic; robots behind (r·v <= 0), or that the move passes by, never
    limit it.
    """
    v = advance[:, None]
    speed2 = np.square(np.abs(advance))[:, None]
    ahead = (neighbors * np.conj(v)).real  # r·v
    dist2 = np.square(np.abs(neighbors))
    room = dist2 - np.minimum(dist2, keep * keep)  # |r|² − c >= 0
    disc = np.square(ahead) - speed2 * room
    limits = visible & (ahead > 0) & (disc >= 0) & (speed2 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ahead - np.sqrt(np.maximum(disc, 0.0))) / speed2
    t = np.where(limits, np.clip(t, 0.0, 1.0), 1.0)
    return t.min(axis=1, initial=1.0)


class LeeChongPolicy(BatchPolicy):
    """The paper's rule controller as a policy: observation in, action out, per robot.

    Reads ``d_u``, SB, ``d_v``, ``max_step`` and the observation layout from
    ``env.unwrapped.params`` (or ``params=``). ``reading`` names the base choices, an entry
    of ``READINGS`` (``"default"``: ``ControllerChoices()``); keyword ``choices`` are fields
    of ``ControllerChoices`` that override single fields of it (validated: a bad value, an
    unknown field or an unknown reading raises ``ValueError`` naming it). ``policy.reading``
    is the reading's name, ``policy.choices`` the ``ControllerChoices`` in force.

    ``act(batch)`` maps (N, obs_dim) observations to (N, 2) float32 actions in each robot's
    frame: (p_ti − p_i)/max_step, norm capped at 1. ``__call__`` does the same on the
    PettingZoo dicts. After each call ``last_behavior`` holds the (N,) int8 behaviour codes
    (index into ``BEHAVIORS``, also ``policy.behaviors``). The policy has no state between
    calls besides that record.

    Example:
        >>> env = flocking_v0.parallel_env(scenario="fig7")
        >>> policy = LeeChongPolicy(env)
        >>> obs, _ = env.reset(seed=0)
        >>> obs, *_ = env.step(policy(obs))
    """

    behaviors: tuple[str, ...] = BEHAVIORS

    def __init__(
        self,
        env: Any = None,
        *,
        reading: str = DEFAULT_READING,
        params: FlockingParams | None = None,
        **choices: Any,
    ) -> None:
        params = policy_params("LeeChongPolicy", env, params)
        base = reading_choices(reading)
        check_known("LeeChongPolicy choices", choices, _CHOICE_NAMES)
        self.params = params
        self.reading: str = str(reading)
        self.choices = dataclasses.replace(base, **choices) if choices else base
        self.layout: ObservationLayout = params.layout
        self.last_behavior = np.zeros(0, dtype=np.int8)

    def targets(self, batch: ArrayLike) -> tuple[FloatArray, NDArray[np.int8]]:
        """Each robot's target p_ti (robot frame, (N, 2)) and its behaviour code (N,)."""
        obs = self._observations(batch)
        params, choices, layout = self.params, self.choices, self.layout
        n = len(obs)
        neighbors = as_complex(obs[:, layout.neighbors].reshape(n, -1, 2))
        visible = obs[:, layout.neighbor_mask] > 0.5
        goal = unit_directions(as_complex(obs[:, layout.goal]))
        passageways = find_passageways(
            obs[:, layout.lidar],
            # G normalised a second time, which changes its last bit for about a third of
            # the float32 directions: kept so the policy's results stay bit-identical to
            # those of earlier versions (all frames of this step are built on it).
            unit_directions(goal),
            float(params.sensing_radius),
            math.radians(choices.forward_half_angle),
            choices.free_fraction,
            trigger_half_angle=(
                math.radians(choices.path_half_angle)
                if choices.partition_trigger == "path"
                else None
            ),
            bounds=choices.passageway_bounds,
            trigger_half_width=(
                choices.path_half_width * params.d_u
                if choices.partition_trigger == "corridor"
                else None
            ),
            trigger_range=(
                None if choices.partition_range is None else choices.partition_range * params.d_u
            ),
            favourite_by=choices.favourite_by,
        )
        obstacle_ahead = passageways.obstacle_ahead
        # The area direction: f_max for robots that see an obstacle ahead, else G (Fig. 2).
        direction = passageways.direction
        frame = neighbor_frame(neighbors, visible, direction, EPS * params.d_u)
        assert choices.partition_half_angle is not None  # filled in by ControllerChoices
        half_angles = np.where(
            obstacle_ahead,
            math.radians(choices.partition_half_angle),
            math.radians(choices.area_half_angle),
        )
        triangle = sector_rule(frame, half_angles, params.d_u, params.d_v)
        target = triangle.target * direction
        has_robot = visible.any(axis=1)
        codes = np.where(obstacle_ahead, PARTITION, MAINTENANCE).astype(np.int8)

        # Unification only where no obstacle is seen and another swarm is (Fig. 2).
        unified, unified_target = self._unify(
            neighbors, visible, frame, ~obstacle_ahead & has_robot
        )
        target[unified] = unified_target * goal[unified]
        codes[unified] = UNIFICATION
        if choices.objective == "configurations":
            # §4.3's objective for every robot that sees no obstacle and no other swarm.
            free = ~obstacle_ahead & has_robot
            free[unified] = False
            self._configurations(frame, free, direction, target, codes)

        if choices.navigation != "literal" and choices.drift > 0:
            # §2 "maintenance while navigating toward a goal": a common advance along the
            # area direction (docs/controller.md, "How the swarm navigates").
            if choices.navigation == "drift":
                pushed = has_robot
            elif choices.navigation == "leader_drift":
                pushed = has_robot & (triangle.s1 == VIRTUAL)
            else:  # "hybrid": f_max moves every robot in partition, p_v the leaders elsewhere
                pushed = has_robot & (obstacle_ahead | (triangle.s1 == VIRTUAL))
            advance = np.where(pushed, (choices.drift * params.max_step) * direction, 0.0)
            if choices.drift_yields is not None:
                keep = choices.drift_yields * params.d_u
                advance = advance * _yield_fraction(neighbors, visible, advance, keep)
            target = target + advance

        isolated = ~has_robot
        codes[isolated] = ISOLATED
        # An isolated robot heads for p_v (along G, or f_max near an obstacle) or stays.
        target[isolated] = 0.0 if choices.isolated == "stay" else params.d_v * direction[isolated]
        return as_points(target), codes

    def _observations(self, batch: ArrayLike) -> FloatArray:
        """``batch`` as (N, obs_dim) float64, or ``ValueError`` saying what is wrong."""
        # Complex, bool, string or object observations are refused, not cast: a cast would
        # drop an imaginary part or read text as numbers silently (swarm_env.checks' rule).
        obs = real_array(batch)
        if obs is None:
            raise ValueError(f"batch must hold real numbers, got {not_real(batch)}")
        if obs.ndim != 2 or obs.shape[1] != self.layout.size:
            raise ValueError(f"batch must have shape (N, {self.layout.size}), got {obs.shape}")
        return obs

    def _unify(
        self,
        neighbors: ComplexArray,
        visible: BoolArray,
        frame: NeighborFrame,
        candidates: BoolArray,
    ) -> tuple[IntArray, ComplexArray]:
        """The robots among ``candidates`` that see another swarm and for which the
        unification rule applies (§4.3), and their targets in the goal frame."""
        params, choices = self.params, self.choices
        rows = candidates.nonzero()[0]
        other: BoolArray | None = None
        if choices.unification_trigger == "always":
            pass  # every candidate tries unification; s1 may be any robot of A(U)
        elif len(rows):
            seen, other = other_swarm_slots(
                neighbors[rows],
                visible[rows],
                choices.link_factor * params.d_u,
                choices.min_other_swarm,
            )
            rows, other = rows[seen], other[seen]
        if not len(rows):
            return rows, np.zeros(0, dtype=np.complex128)
        # For these robots the area direction is G, so ``frame`` is already their goal frame.
        result = unification_rule(
            frame.take(rows),
            math.radians(choices.area_half_angle),
            params.d_u,
            choices.du_tolerance,
            math.radians(choices.step_tolerance),
            other if choices.unification_gate == "other_swarm" else None,
        )
        return rows[result.ok], result.triangle.target[result.ok]

    def _configurations(
        self,
        frame: NeighborFrame,
        rows_mask: BoolArray,
        direction: ComplexArray,
        target: ComplexArray,
        codes: NDArray[np.int8],
    ) -> None:
        """§4.3's objective (``configurations.py``) for the robots of ``rows_mask``, and the
        separation of eq. 7 for those of them that hold no site: written into ``target``
        (robot frame) and ``codes`` in place."""
        params, choices = self.params, self.choices
        rows = rows_mask.nonzero()[0]
        if not len(rows):
            return
        sub = frame.take(rows)
        sites = configuration_sites(
            sub,
            params.d_u,
            choices.site_tolerance,
            choices.site_reach,
            choices.site_gain,
        )
        held = rows[sites.ok]
        target[held] = sites.target[sites.ok] * direction[held]
        codes[held] = UNIFICATION
        if choices.separation is None:
            return
        nearest = np.where(sub.valid, sub.distance, np.inf).min(axis=1)
        close = ~sites.ok & (nearest < choices.separation * params.d_u)
        if close.any():
            # The triangle with the nearest robot, from any side (half-angle π).
            pushed = sector_rule(sub.take(close.nonzero()[0]), math.pi, params.d_u, params.d_v)
            target[rows[close]] = pushed.target * direction[rows[close]]
            codes[rows[close]] = MAINTENANCE

    def act(self, batch: ArrayLike) -> NDArray[np.float32]:
        """(N, obs_dim) observations -> (N, 2) float32 actions (fraction of max_step)."""
        target, codes = self.targets(batch)
        self.last_behavior = codes
        return cap_norm(target / self.params.max_step)

    def no_agents(self) -> None:
        """No robot left: no behaviour codes either."""
        self.last_behavior = np.zeros(0, dtype=np.int8)
