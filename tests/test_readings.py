"""The named readings of the rule controller (``baselines.READINGS``).

Each reading is checked for the one thing it claims to change, on a hand-made observation
where that change shows (and where the default does otherwise), and every reading is run on
real fig7 and fig9 observation batches.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import baselines
from baselines import lee_chong as lc
from baselines.lee_chong import (
    DEFAULT_READING,
    MAINTENANCE,
    PARTITION,
    READINGS,
    UNIFICATION,
    ControllerChoices,
    LeeChongPolicy,
)
from baselines.lee_chong.algorithm1 import phi_interaction
from baselines.lee_chong.geometry import as_complex, neighbor_frame, unit_directions
from baselines.lee_chong.partition import find_passageways
from baselines.lee_chong.unification import other_swarm_slots, unification_rule
from swarm_env import flocking_v0
from swarm_env.params import FlockingParams

PARAMS = FlockingParams(scenario="open")
K, L, SB = PARAMS.n_neighbors, PARAMS.n_lidar_rays, PARAMS.sensing_radius
RAY = 2 * math.pi / L
SQ3 = math.sqrt(3.0)
DOCS = Path(__file__).resolve().parents[1] / "docs" / "controller.md"


def obs_row(others: list[tuple[float, float]], lidar: np.ndarray | None = None) -> np.ndarray:
    """One observation, G = +x, robot at the origin in its own frame (x axis = world x)."""
    layout = PARAMS.layout
    row = np.zeros(layout.size, dtype=np.float32)
    row[layout.goal] = (1.0, 0.0)
    pts = np.asarray(others, dtype=float).reshape(-1, 2)
    pts = pts[np.argsort(np.hypot(pts[:, 0], pts[:, 1]), kind="stable")][:K]
    nb = np.zeros(2 * K, dtype=np.float32)
    nb[: pts.size] = pts.ravel()
    row[layout.neighbors] = nb
    row[layout.neighbor_mask] = (np.arange(K) < len(pts)).astype(np.float32)
    row[layout.lidar] = SB if lidar is None else lidar
    return row


def lidar_with(blocked: dict[int, float]) -> np.ndarray:
    """A ring free everywhere except rays ``k`` (angle 2πk/L, k may be negative) at range r."""
    ring = np.full(L, SB, dtype=np.float32)
    for k, r in blocked.items():
        ring[k % L] = r
    return ring


def policy(reading: str = DEFAULT_READING, **choices: Any) -> LeeChongPolicy:
    return LeeChongPolicy(params=PARAMS, reading=reading, **choices)


# An equilateral triangle with an edge across G: a fixed point of ALGORITHM-1 whose s1 is a
# real robot (the one at +60° is in A(G)), so any motion is drift alone.
TRIANGLE = [(0.5, SQ3 / 2), (1.0, 0.0)]
# Under the default objective (§4.3's configurations, test_configurations.py) a robot that
# sees no obstacle and sits at its site holds it, with no motion but the drift, and is coded
# UNIFICATION; under objective="triangle" (the gated, hybrid, path_trigger and
# bounded_passageways readings) the same robot is in maintenance.
HELD = UNIFICATION
# An obstacle ray 60° off G: in the forward field (90°), outside the path cone (15°).
SIDE_OBSTACLE = lidar_with({round(math.radians(60) / RAY): 2.0})


# ---- the table itself ---------------------------------------------------------------------
def test_readings_table_names_and_exports() -> None:
    assert baselines.READINGS is READINGS is lc.READINGS
    assert DEFAULT_READING == baselines.DEFAULT_READING == "default"
    names = set(READINGS)
    assert {"default", "literal", "hybrid", "path_trigger", "bounded_passageways"} <= names
    assert READINGS["default"] == ControllerChoices()
    assert all(isinstance(c, ControllerChoices) for c in READINGS.values())
    # Every reading but the default differs from it, and no two readings are the same.
    assert len({dataclasses.astuple(c) for c in READINGS.values()}) == len(READINGS)
    table: Any = READINGS
    with pytest.raises(TypeError):
        table["mine"] = ControllerChoices()  # read-only


def test_every_reading_has_a_docs_row() -> None:
    text = DOCS.read_text()
    section = text.split("## Named readings", 1)[1].split("\n## ", 1)[0]
    rows = set(re.findall(r"^\| `([a-z_0-9]+)` \|", section, flags=re.M))
    assert rows == set(READINGS)


@pytest.fixture(scope="module")
def batches() -> dict[str, np.ndarray]:
    """fig7 and fig9 observation batches (30 robots) at the reset and after 300 steps of the
    "gated" reading (the default when these batches were chosen), when robots see the
    obstacles. Together they exercise every reading's difference."""
    out: dict[str, np.ndarray] = {}
    for scenario in ("fig7", "fig9"):
        env = flocking_v0.parallel_env(scenario=scenario, n_robots=30)
        obs, _ = env.reset(seed=0)
        out[f"{scenario}@0"] = np.array(list(obs.values()))
        driver = LeeChongPolicy(env, reading="gated")
        for _ in range(300):
            obs, *_ = env.step(driver(obs))
        out[f"{scenario}@300"] = np.array(list(obs.values()))
        env.close()
    return out


@pytest.mark.parametrize("name", list(READINGS))
def test_every_reading_acts_on_fig7_and_fig9(name: str, batches: dict[str, np.ndarray]) -> None:
    env = flocking_v0.parallel_env(scenario="fig7", n_robots=30)
    pol = LeeChongPolicy(env, reading=name)
    assert pol.reading == name
    assert pol.choices == READINGS[name]
    seen_partition = False
    for batch in batches.values():
        action = pol.act(batch)
        assert action.shape == (len(batch), 2) and action.dtype == np.float32
        assert np.isfinite(action).all()
        assert (np.hypot(action[:, 0], action[:, 1]) <= 1 + 1e-6).all()
        seen_partition |= bool((pol.last_behavior == PARTITION).any())
    assert seen_partition  # the batches exercise partition


def test_default_reading_is_the_policy_of_before(batches: dict[str, np.ndarray]) -> None:
    env = flocking_v0.parallel_env(scenario="fig9", n_robots=30)
    plain, named = LeeChongPolicy(env), LeeChongPolicy(env, reading="default")
    assert plain.reading == "default"
    assert plain.choices == named.choices == ControllerChoices()
    for batch in batches.values():
        assert plain.act(batch).tobytes() == named.act(batch).tobytes()
        assert plain.last_behavior.tobytes() == named.last_behavior.tobytes()


def test_readings_differ_from_default_on_the_env_batches(batches: dict[str, np.ndarray]) -> None:
    """Each reading changes some action on real batches (else it would be a mere alias)."""
    # Every batch: under the light-source goal no robot sees a bounded passageway at step
    # 300, so bounded_passageways shows on the reset batches alone (7 robots of each).
    batch = np.concatenate(list(batches.values()))
    # "gated" differs from the default in unification's s1 alone, which these batches do
    # not exercise; test_gated_and_ungated_unification_differ shows it on a hand-made
    # observation. Each other reading is compared with the default under the reading's own
    # objective, so that what differs is the reading's own field, not the objective.
    for name in READINGS:
        if name not in ("default", "gated"):
            base = policy(objective=READINGS[name].objective).act(batch)
            assert not np.array_equal(policy(name).act(batch), base), name


# ---- each reading does what it says -------------------------------------------------------
def test_path_trigger_ignores_an_obstacle_off_the_path() -> None:
    side = obs_row(TRIANGLE, SIDE_OBSTACLE)
    ahead = obs_row(TRIANGLE, lidar_with({0: 2.0}))  # blocked along G: in the path
    batch = np.stack([side, ahead])
    _, forward_codes = policy().targets(batch)
    _, path_codes = policy("path_trigger").targets(batch)
    assert forward_codes.tolist() == [PARTITION, PARTITION]
    assert path_codes.tolist() == [MAINTENANCE, PARTITION]
    # The cone is the field: 70° takes the 60° ray in again.
    _, wide_codes = policy("path_trigger", path_half_angle=70.0).targets(batch)
    assert wide_codes.tolist() == [PARTITION, PARTITION]


def test_corridor_trigger_is_the_strip_the_robot_sweeps() -> None:
    """ "corridor": a hit point within path_half_width·d_u of the line along G triggers,
    however far off G its ray points; the 15° cone of "path" does not see it."""
    k60 = round(math.radians(60) / RAY)
    near = obs_row(TRIANGLE, lidar_with({k60: 1.0}))  # lateral offset 0.87 d_u
    far = obs_row(TRIANGLE, lidar_with({k60: 2.0}))  # lateral offset 1.73 d_u
    ahead = obs_row(TRIANGLE, lidar_with({0: 3.0}))  # on the line, near the SB edge
    batch = np.stack([near, far, ahead])
    _, corridor = policy(partition_trigger="corridor").targets(batch)
    _, narrow = policy(partition_trigger="corridor", path_half_width=0.5).targets(batch)
    _, path = policy("path_trigger").targets(batch)
    assert corridor.tolist() == [PARTITION, HELD, PARTITION]
    assert narrow.tolist() == [HELD, HELD, PARTITION]
    assert path.tolist() == [MAINTENANCE, MAINTENANCE, PARTITION]
    # Behind the robot nothing triggers, however close to the line.
    behind = obs_row(TRIANGLE, lidar_with({L // 2: 0.5}))[None]
    assert policy(partition_trigger="corridor").targets(behind)[1].tolist() == [HELD]


def test_partition_range_counts_only_near_obstacles() -> None:
    far = obs_row(TRIANGLE, lidar_with({0: 3.0}))
    near = obs_row(TRIANGLE, lidar_with(GAPS))  # obstacles at 2 d_u
    batch = np.stack([far, near])
    assert policy().targets(batch)[1].tolist() == [PARTITION, PARTITION]
    assert policy(partition_range=2.5).targets(batch)[1].tolist() == [HELD, PARTITION]
    # Once triggered, the passageways are those of the whole SB: the same as the default's.
    lidar = lidar_with(GAPS).astype(float)[None]
    goal = np.ones(1, dtype=np.complex128)
    full = find_passageways(lidar, goal, SB, math.pi / 2, 1.0)
    ranged = find_passageways(lidar, goal, SB, math.pi / 2, 1.0, trigger_range=2.5)
    assert np.array_equal(full.direction, ranged.direction)
    assert np.array_equal(full.width, ranged.width)


def test_partition_range_at_sb_is_the_default(batches: dict[str, np.ndarray]) -> None:
    for batch in batches.values():
        assert policy(partition_range=SB).act(batch).tobytes() == policy().act(batch).tobytes()


# A near narrow gap (rays 0..2, between hits at 0.8 d_u: 45° wide) and a far wide one
# (rays 5..6, between hits at 3 d_u: 34° wide); the rest of the forward field is blocked.
TWO_GAPS = {**{k: 3.0 for k in range(-8, 0)}, -1: 0.8, 3: 0.8, 4: 3.0, 7: 3.0, 8: 3.0}


def test_favourite_by_width() -> None:
    lidar = lidar_with(TWO_GAPS).astype(float)[None]
    goal = np.ones(1, dtype=np.complex128)
    by_f = find_passageways(lidar, goal, SB, math.pi / 2, 1.0)
    by_w = find_passageways(lidar, goal, SB, math.pi / 2, 1.0, favourite_by="width")
    assert np.array_equal(by_f.width, by_w.width) and len(by_f.width) == 2
    assert by_f.magnitude[by_f.favourite[0]] == by_f.magnitude.max()
    assert by_w.width[by_w.favourite[0]] == by_w.width.max()
    assert math.degrees(np.angle(by_f.direction[0])) == pytest.approx(11.25, abs=1e-6)
    assert math.degrees(np.angle(by_w.direction[0])) == pytest.approx(61.875, abs=1e-6)
    row = obs_row([(-1.0, 0.0)], lidar_with(TWO_GAPS))[None]
    assert not np.allclose(policy().act(row), policy(favourite_by="width").act(row))
    with pytest.raises(ValueError, match="favourite_by must be"):
        find_passageways(lidar, goal, SB, math.pi / 2, 1.0, favourite_by="w")


def test_path_cone_kernel() -> None:
    lidar = np.stack([SIDE_OBSTACLE.astype(float)] * 2)
    goal = np.ones(2, dtype=np.complex128)
    forward = find_passageways(lidar, goal, SB, math.pi / 2, 1.0)
    path = find_passageways(lidar, goal, SB, math.pi / 2, 1.0, trigger_half_angle=0.26)
    assert forward.obstacle_ahead.tolist() == [True, True]
    assert path.obstacle_ahead.tolist() == [False, False]
    assert np.array_equal(path.direction, goal)


# Blocked rays -3, +1, +2 (range 2): the run -2..0 lies between two obstacles; the runs
# +3..+8 and -8..-4 are closed by the SB edge on their outer side (rays ±9 are free), and
# are favoured by eq. 8 because the SB edge makes them wide.
GAPS = {-3: 2.0, 1: 2.0, 2: 2.0}


def test_bounded_passageways_drop_gaps_closed_by_the_sb_edge() -> None:
    lidar = lidar_with(GAPS).astype(float)[None]
    goal = np.ones(1, dtype=np.complex128)
    edge = find_passageways(lidar, goal, SB, math.pi / 2, 1.0)
    bounded = find_passageways(lidar, goal, SB, math.pi / 2, 1.0, bounds="obstacles")
    assert len(edge.owner) == 3  # three runs in the forward field
    assert len(bounded.owner) == 1  # only the one between obstacles
    # The default favours an SB-edge gap to the left; the bounded reading the gap between
    # the obstacles at -33.75° and +11.25°, whose centre is at -11.25°.
    assert math.degrees(np.angle(edge.direction[0])) > 40
    assert math.degrees(np.angle(bounded.direction[0])) == pytest.approx(-11.25, abs=1e-6)
    assert bounded.width[0] == pytest.approx(2 * 2.0 * math.sin(math.radians(22.5)))
    # In the policy, the partition area follows the same direction.
    row = obs_row([(-1.0, 0.0)], lidar_with(GAPS))[None]
    assert not np.allclose(policy().act(row), policy("bounded_passageways").act(row))


def test_bounded_passageways_fall_back_when_no_gap_is_bounded() -> None:
    """With only SB-edge gaps in view, the bounded reading keeps the default rule."""
    lidar = np.stack([lidar_with({1: 2.0, 2: 2.0}), SIDE_OBSTACLE]).astype(float)
    goal = np.ones(2, dtype=np.complex128)
    edge = find_passageways(lidar, goal, SB, math.pi / 2, 1.0)
    bounded = find_passageways(lidar, goal, SB, math.pi / 2, 1.0, bounds="obstacles")
    assert bounded.found.all()
    assert np.array_equal(edge.direction, bounded.direction)
    assert np.array_equal(edge.magnitude, bounded.magnitude)


def test_bounded_only_per_robot() -> None:
    """One robot with a bounded gap, one without: each is treated on its own."""
    lidar = np.stack([lidar_with(GAPS), lidar_with({1: 2.0, 2: 2.0})]).astype(float)
    goal = np.ones(2, dtype=np.complex128)
    edge = find_passageways(lidar, goal, SB, math.pi / 2, 1.0)
    bounded = find_passageways(lidar, goal, SB, math.pi / 2, 1.0, bounds="obstacles")
    assert bounded.direction[1] == edge.direction[1]
    assert bounded.direction[0] != edge.direction[0]
    assert np.bincount(bounded.owner).tolist() == [1, 2]


def test_hybrid_drives_partition_robots_and_leaders_only() -> None:
    settled = obs_row(TRIANGLE)  # maintenance, s1 a real robot: at its fixed point
    leader = obs_row([(-1.0, 0.0), (-0.5, -SQ3 / 2)])  # nobody in A(G): s1 = p_v
    partition = obs_row(TRIANGLE, SIDE_OBSTACLE)
    batch = np.stack([settled, leader, partition])
    # hybrid keeps one triangle per robot (objective "triangle"): it is compared with the
    # drift under the same objective. (Under §4.3's objective the leader here holds its
    # site instead of heading for p_v.)
    drift = policy(objective="triangle").act(batch)
    hybrid = policy("hybrid").act(batch)
    leader_drift = policy(navigation="leader_drift", objective="triangle").act(batch)
    assert policy("hybrid").targets(batch)[1].tolist() == [MAINTENANCE, MAINTENANCE, PARTITION]
    # Settled: the default drifts it at 0.7·max_step along G, hybrid leaves it where it is.
    assert drift[0] == pytest.approx([0.7, 0.0], abs=1e-6)
    assert hybrid[0] == pytest.approx([0.0, 0.0], abs=1e-6)
    # The leader (s1 = p_v) is driven in both.
    assert hybrid[1] == pytest.approx(drift[1], abs=1e-6)
    # In partition f_max drives every robot: hybrid moves it as the default does, while
    # leader_drift (which drives p_v users only) does not add the drift there.
    assert hybrid[2] == pytest.approx(drift[2], abs=1e-6)
    assert not np.allclose(leader_drift[2], drift[2])


def test_literal_has_no_drift_at_all() -> None:
    settled = obs_row(TRIANGLE)
    partition = obs_row(TRIANGLE, SIDE_OBSTACLE)
    batch = np.stack([settled, partition])
    literal = policy("literal")
    targets, codes = literal.targets(batch)
    assert codes.tolist() == [HELD, PARTITION]
    assert targets[0] == pytest.approx([0.0, 0.0], abs=1e-6)  # float32 input
    # The same under one triangle per robot, where the settled robot is in maintenance.
    targets, codes = policy("literal", objective="triangle").targets(batch)
    assert codes.tolist() == [MAINTENANCE, PARTITION]
    assert targets[0] == pytest.approx([0.0, 0.0], abs=1e-6)
    # In partition the literal target is the ALGORITHM-1 target alone: the default's
    # target less its drift along f_max.
    drifted, _ = policy().targets(batch)
    assert np.hypot(*(drifted[1] - targets[1])) == pytest.approx(0.7 * PARAMS.max_step)


# Own swarm: r_i at the origin with lattice neighbours at d_u at 0°, -60°, -120°, 180° (its
# arc covers the lower half) and a second-shell robot at √3·d_u, 30°, linked to the robot at
# 0°. Another swarm of three, farther than the link distance from every own robot, up
# ahead. The second-shell robot is in A(U) and is nearer than the other swarm.
OWN = [(1.0, 0.0), (0.5, -SQ3 / 2), (-0.5, -SQ3 / 2), (-1.0, 0.0), (1.5, SQ3 / 2)]
OTHER = [(0.3, 2.2), (1.3, 2.4), (-0.7, 2.4)]


def test_au_gate_kernel() -> None:
    row = obs_row(OWN + OTHER)
    layout = PARAMS.layout
    neighbors = as_complex(row[layout.neighbors].astype(float).reshape(1, -1, 2))
    visible = row[layout.neighbor_mask][None] > 0.5
    seen, other = other_swarm_slots(neighbors, visible, 0.5 * (1 + SQ3), 3)
    assert seen.tolist() == [True]
    assert sorted(neighbors[other].tolist(), key=abs) == pytest.approx(
        [complex(*p) for p in sorted(OTHER, key=lambda p: math.hypot(*p))]
    )
    frame = neighbor_frame(neighbors, visible, unit_directions(np.ones(1, complex)), 1e-9)
    args = (frame, math.radians(95), 1.0, 0.3, math.radians(15))
    gated = unification_rule(*args, other)
    literal = unification_rule(*args, None)
    assert gated.ok.all() and literal.ok.all()
    assert gated.triangle.p_s1[0] == pytest.approx(0.3 + 2.2j)  # the other swarm's nearest
    assert literal.triangle.p_s1[0] == pytest.approx(1.5 + SQ3 / 2 * 1j)  # its own swarm


@pytest.mark.parametrize("name", ["literal", "default"])
def test_gated_and_ungated_unification_differ(name: str) -> None:
    """Ungated (the default, and literal) s1 is the robot's own second-shell robot; gated,
    the other swarm's nearest."""
    batch = obs_row(OWN + OTHER)[None]
    gated_target, gated_code = policy("gated").targets(batch)
    target, code = policy(name).targets(batch)
    assert gated_code.tolist() == code.tolist() == [UNIFICATION]
    assert not np.allclose(target, gated_target)
    # s2 is p_ln = p_ref = the robot at 0° (the shorter path from s1) in both; s1 is the
    # other swarm's nearest robot when gated, the own second-shell robot when not.
    drift = 0.0 if name == "literal" else 0.7 * PARAMS.max_step
    own = phi_interaction(np.array([1.5 + SQ3 / 2 * 1j]), np.array([1 + 0j]), 0.0, 1.0, 1.0)
    other = phi_interaction(np.array([0.3 + 2.2j]), np.array([1 + 0j]), 0.0, 1.0, 1.0)
    assert complex(*target[0]) == pytest.approx(own[0] + drift, abs=1e-6)
    assert complex(*gated_target[0]) == pytest.approx(other[0] + 0.7 * PARAMS.max_step, abs=1e-6)


def test_unification_trigger_always_acts_inside_one_swarm() -> None:
    edge = obs_row(OWN)  # one swarm only: r_i on its upper edge, a robot of it in A(U)
    ring = [(math.cos(a), math.sin(a)) for a in np.radians(np.arange(0, 360, 60))]
    interior = obs_row(ring)  # six neighbours at d_u: the chain is closed all round
    batch = np.stack([edge, interior])
    # The trigger is that of ALGORITHM-1's unification (one triangle per robot); §4.3's
    # objective, which acts whatever the trigger, is test_configurations.py's subject.
    assert policy(objective="triangle").targets(batch)[1].tolist() == [MAINTENANCE, MAINTENANCE]
    always = policy(unification_trigger="always", objective="triangle")
    target, codes = always.targets(batch)
    assert codes.tolist() == [UNIFICATION, MAINTENANCE]
    own = phi_interaction(np.array([1.5 + SQ3 / 2 * 1j]), np.array([1 + 0j]), 0.0, 1.0, 1.0)
    assert complex(*target[0]) == pytest.approx(own[0] + 0.7 * PARAMS.max_step, abs=1e-6)


# ---- refusals and overrides ---------------------------------------------------------------
def test_unknown_reading_is_refused_with_a_suggestion() -> None:
    with pytest.raises(
        ValueError, match=r"reading must be one of .*got 'hybird' \(did you mean 'hybrid'\?\)"
    ):
        policy("hybird")
    reading_number: Any = 3
    with pytest.raises(ValueError, match=r"reading must be one of .*got 3"):
        policy(reading_number)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("partition_trigger", "paths", r"partition_trigger must be one of .*did you mean 'path'"),
        (
            "path_half_angle",
            0.0,
            r"path_half_angle must be a finite number > 0 and <= 180, got 0.0",
        ),
        ("path_half_angle", 181, r"path_half_angle must be"),
        ("path_half_angle", True, r"path_half_angle must be"),
        ("path_half_width", 0, r"path_half_width must be a finite number > 0, got 0"),
        ("path_half_width", float("inf"), r"path_half_width must be"),
        ("partition_range", 0, r"partition_range must be a finite number > 0, got 0"),
        ("partition_range", True, r"partition_range must be"),
        ("favourite_by", "widths", r"favourite_by must be one of .*did you mean 'width'"),
        ("unification_trigger", "alway", r"unification_trigger must be one of .*'always'"),
        ("passageway_bounds", "obstacle", r"passageway_bounds must be one of .*'obstacles'"),
        ("unification_gate", "areas", r"unification_gate must be one of .*did you mean 'area'"),
        ("navigation", "hybrd", r"navigation must be one of .*did you mean 'hybrid'"),
    ],
)
def test_bad_choice_values_are_refused(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerChoices(**{field: value})
    with pytest.raises(ValueError, match=message):
        policy("hybrid", **{field: value})


def test_unknown_field_still_refused_with_a_reading() -> None:
    with pytest.raises(ValueError, match=r"unknown key 'drfit' \(did you mean 'drift'\?\)"):
        policy("hybrid", drfit=0.5)


def test_bad_bounds_refused_by_the_kernel() -> None:
    lidar = np.full((1, L), SB)
    with pytest.raises(ValueError, match="bounds must be"):
        find_passageways(lidar, np.ones(1, complex), SB, math.pi / 2, 1.0, bounds="edge")


def test_overrides_change_single_fields_of_the_reading() -> None:
    pol = policy("hybrid", drift=0.5)
    assert pol.reading == "hybrid"
    assert pol.choices == dataclasses.replace(READINGS["hybrid"], drift=0.5)
    assert READINGS["hybrid"].drift == 0.7  # the table is not changed
    assert policy("path_trigger", path_half_angle=30).choices.path_half_angle == 30.0
    # An override back to the default value gives the default reading's choices.
    assert policy("literal", navigation="drift").choices == READINGS["default"]
    gated = policy("default", unification_gate="other_swarm", objective="triangle")
    assert gated.choices == READINGS["gated"]
    # The drift override acts: a settled maintenance robot under "drift" moves at drift.
    settled = obs_row(TRIANGLE)[None]
    assert policy(drift=0.5).act(settled)[0] == pytest.approx([0.5, 0.0], abs=1e-6)
