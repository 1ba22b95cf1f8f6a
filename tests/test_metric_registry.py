"""The metric registry (swarm_env.registry): one table of per-state series and per-episode
metrics, equal bit for bit to what the evaluation harness computed by hand before it (that
code is frozen below as the reference)."""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from baselines import LeeChongPolicy
from swarm_env import registry
from swarm_env.episode import EpisodeRecord, run_episode
from swarm_env.registry import (
    EPISODE_METRICS,
    SERIES,
    EpisodeMetric,
    Series,
    episode_metrics,
    final,
    register_metric,
    registered_metric,
    time_mean,
    unregister_metric,
)

# ---- the hand-written table and function this registry replaced (training/harness.py
# before issue 24), frozen as the reference the registry must equal bit for bit.
_HAND_WRITTEN_TABLE: tuple[tuple[str, str, str], ...] = (
    ("episode_reward_per_robot", "episode reward per robot", "higher"),
    ("final_mean_neighbors_at_du", "neighbours at d_u, final", "higher"),
    ("time_mean_neighbors_at_du", "neighbours at d_u, time-mean", "higher"),
    ("final_distance_matrix_error", "Distance-Matrix error, final", "lower"),
    ("time_mean_distance_matrix_error", "Distance-Matrix error, time-mean", "lower"),
    ("final_n_components", "swarms, final", "lower"),
    ("final_one_swarm", "one swarm at the end (fraction of episodes)", "higher"),
    ("max_n_components", "swarms, max", "lower"),
    ("splits", "split events (lasting)", ""),
    ("merges", "merge events (lasting)", ""),
    ("raw_splits", "split events, raw", ""),
    ("raw_merges", "merge events, raw", ""),
    ("obstacle_contacts", "obstacle contacts (robot-steps)", "lower"),
    ("robot_steps_inside_obstacle", "inside an obstacle (robot-steps)", "lower"),
    ("min_pair_distance", "min pair distance", "higher"),
    ("final_goal_progress", "goal progress, final (d_u)", "higher"),
    ("final_arrival_fraction", "arrival fraction, final", "higher"),
    ("reached_90pct_arrival", "episodes reaching 90% arrival", "higher"),
    ("time_to_90pct_arrival_s", "time to 90% arrival (s)", "lower"),
    # The field's standard measures of a flock (Olfati-Saber 2006; docs/metrics.md).
    ("final_deviation_energy", "deviation energy / d_u², final", "lower"),
    ("time_mean_deviation_energy", "deviation energy / d_u², time-mean", "lower"),
    ("final_relative_connectivity", "relative connectivity, final", "higher"),
    ("time_mean_relative_connectivity", "relative connectivity, time-mean", "higher"),
    ("final_cohesion_radius", "cohesion radius, final (d_u)", ""),
    ("time_mean_order_parameter", "order parameter, time-mean", "higher"),
    ("time_mean_velocity_mismatch", "velocity mismatch, time-mean", "lower"),
)


def _finite_mean(values: Sequence[float]) -> float:
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def _hand_written_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """The harness's hand-written metrics before the registry (frozen here as the reference).

    Final values are those of the last recorded state; time-means average the recorded
    states after the reset (t >= 1; the start state is the same for every policy, so it is
    left out), skipping states where the metric is undefined (NaN). The rest comes from
    ``EpisodeRecord.summary`` (split/merge events, lasting and raw, min pair distance over
    the episode, time to 90% arrival: the first recorded time with
    ``arrival_fraction >= 0.9``, NaN if never).
    """
    s = rec.summary()
    time_to = s["time_to_90pct_arrival_s"]
    out: dict[str, float] = {
        "episode_reward_per_robot": float(s["episode_reward_per_robot"]),
        "final_mean_neighbors_at_du": float(s["final_mean_neighbors_at_du"]),
        "time_mean_neighbors_at_du": _finite_mean(rec.mean_neighbors_at_du[1:]),
        "final_distance_matrix_error": float(s["final_distance_matrix_error"]),
        "time_mean_distance_matrix_error": _finite_mean(rec.distance_matrix_error[1:]),
        "final_n_components": float(s["final_n_components"]),
        "final_one_swarm": float(s["final_n_components"] == 1),
        "max_n_components": float(s["max_n_components"]),
        "splits": float(s["splits"]),
        "merges": float(s["merges"]),
        "raw_splits": float(s["raw_splits"]),
        "raw_merges": float(s["raw_merges"]),
        "obstacle_contacts": float(s["obstacle_contacts"]),
        "robot_steps_inside_obstacle": float(s["robot_steps_inside_obstacle"]),
        "min_pair_distance": float(s["min_pair_distance"]),
        "final_goal_progress": float(s["final_goal_progress"]),
        "final_arrival_fraction": float(s["final_arrival_fraction"]),
        "reached_90pct_arrival": 0.0 if time_to is None else 1.0,
        "time_to_90pct_arrival_s": math.nan if time_to is None else float(time_to),
        "final_deviation_energy": float(s["final_deviation_energy"]),
        "time_mean_deviation_energy": _finite_mean(rec.deviation_energy[1:]),
        "final_relative_connectivity": float(s["final_relative_connectivity"]),
        "time_mean_relative_connectivity": _finite_mean(rec.relative_connectivity[1:]),
        "final_cohesion_radius": float(s["final_cohesion_radius"]),
        "time_mean_order_parameter": _finite_mean(rec.order_parameter[1:]),
        "time_mean_velocity_mismatch": _finite_mean(rec.velocity_mismatch[1:]),
    }
    return out


def _zero(env: Any) -> Any:
    return lambda obs: {a: np.zeros(2, dtype=np.float32) for a in obs}


EPISODES = {
    # name: (env keywords, record_every, policy factory)
    "open rules": (dict(scenario="open", n_robots=12, max_cycles=40), 1, LeeChongPolicy),
    "fig7 rules": (dict(scenario="fig7", n_robots=30, max_cycles=60), 5, LeeChongPolicy),
    "fig9 zero": (dict(scenario="fig9", n_robots=20, max_cycles=30), 3, _zero),
    "corridor failures": (
        dict(scenario="corridor", n_robots=25, max_cycles=60, failure_rate=0.03),
        4,
        LeeChongPolicy,
    ),
}


@pytest.fixture(scope="module", params=list(EPISODES))
def record(request: pytest.FixtureRequest) -> EpisodeRecord:
    env_kwargs, every, factory = EPISODES[request.param]
    rec, _ = run_episode(env_kwargs, 3, factory, record_every=every)
    return rec


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def test_episode_metrics_equal_the_harness_bit_for_bit(record: EpisodeRecord) -> None:
    mine = episode_metrics(record)
    theirs = _hand_written_episode_metrics(record)
    assert list(mine) == [*theirs, *ADDED]
    assert all(type(v) is float for v in mine.values())
    mine = {k: v for k, v in mine.items() if k in theirs}
    assert {k: _bits(v) for k, v in mine.items()} == {k: _bits(v) for k, v in theirs.items()}


def test_the_minima_are_over_every_step_after_the_reset() -> None:
    """Recording every step, the per-step minima are the minima of the recorded states
    after t = 0; recording every 10th, they see the steps in between too (never more)."""
    env_kwargs = dict(scenario="fig7", n_robots=30, max_cycles=60)
    every, _ = run_episode(env_kwargs, 3, LeeChongPolicy, record_every=1)
    sparse, _ = run_episode(env_kwargs, 3, LeeChongPolicy, record_every=10)
    assert every.step_min_pair_distance == min(every.min_pair_distance[1:])
    assert every.step_min_obstacle_clearance == min(every.min_obstacle_clearance[1:])
    assert sparse.step_min_pair_distance == every.step_min_pair_distance
    assert sparse.step_min_pair_distance <= min(sparse.min_pair_distance[1:])
    assert sparse.step_min_obstacle_clearance == every.step_min_obstacle_clearance
    values = episode_metrics(sparse)
    assert values["step_min_pair_distance"] == sparse.step_min_pair_distance
    assert values["time_mean_n_components"] == np.mean(sparse.n_components[1:])
    open_field, _ = run_episode(dict(scenario="open", n_robots=10, max_cycles=5), 0, _zero)
    assert math.isnan(episode_metrics(open_field)["step_min_obstacle_clearance"])  # none


def test_the_episodes_exercise_nan_and_both_arrival_branches() -> None:
    """The comparison above is not vacuous: some values are NaN (never reached 90%)."""
    env_kwargs, _, _ = EPISODES["fig9 zero"]
    rec, _ = run_episode(env_kwargs, 3, _zero)
    values = episode_metrics(rec)
    assert math.isnan(values["time_to_90pct_arrival_s"])
    assert values["reached_90pct_arrival"] == 0.0


def test_arrival_time_matches_the_harness_when_reached() -> None:
    rec = _hand_record(arrival=[0.0, 0.5, 0.95, 1.0])
    assert episode_metrics(rec)["time_to_90pct_arrival_s"] == 2 * rec.dt
    assert episode_metrics(rec)["reached_90pct_arrival"] == 1.0
    assert _bits(episode_metrics(rec)["time_to_90pct_arrival_s"]) == _bits(
        _hand_written_episode_metrics(rec)["time_to_90pct_arrival_s"]
    )


# The metrics added since the hand-written table (issue 25): measured at every step.
ADDED = ("step_min_pair_distance", "step_min_obstacle_clearance", "time_mean_n_components")


def test_the_table_is_the_harness_table() -> None:
    """The hand-written table, then the metrics added since, in that order."""
    rows = [(m.key, m.label, m.better) for m in EPISODE_METRICS.values()]
    assert rows[: len(_HAND_WRITTEN_TABLE)] == list(_HAND_WRITTEN_TABLE)
    assert tuple(EPISODE_METRICS)[len(_HAND_WRITTEN_TABLE) :] == ADDED


def test_series_are_the_record_fields() -> None:
    """Every series is a list field of EpisodeRecord; the other list fields are the ones the
    runner fills itself."""
    list_fields = {f.name for f in dataclasses.fields(EpisodeRecord) if f.default_factory is list}
    runner = {"failure_swarm_changes", "behavior_counts", "behavior_totals"}
    assert {s.name for s in SERIES} == list_fields - runner
    order = [
        f.name for f in dataclasses.fields(EpisodeRecord) if f.name in {s.name for s in SERIES}
    ]
    assert [s.name for s in SERIES] == order


def test_series_are_env_metrics_keys() -> None:
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=5, max_cycles=2)
    env.reset(seed=0)
    assert {s.name for s in SERIES} <= set(env.unwrapped.metrics())


def _state(t: int = 0, **overrides: Any) -> dict[str, Any]:
    state: dict[str, Any] = {s.name: 0.5 for s in SERIES if s.kind == "float"}
    state.update({s.name: 1 for s in SERIES if s.kind == "int"})
    state.update(t=t, neighbor_histogram=[1, 2, 0, 0, 0, 0, 0])
    state.update(overrides)
    return state


def _hand_record(arrival: list[float]) -> EpisodeRecord:
    rec = EpisodeRecord("open", 4, 3.5, 0, 0.1)
    for t, a in enumerate(arrival):
        rec.append(_state(t, arrival_fraction=a), [])
    return rec


def test_append_reads_every_series_and_nan_for_the_optional_ones() -> None:
    rec = EpisodeRecord("open", 4, 3.5, 0, 0.1)
    state = _state(7, distance_matrix_error=np.float32(0.25), n_components=np.int64(2))
    for s in SERIES:
        if s.optional:
            del state[s.name]
    rec.append(state, (3, 1), failure_swarm_change=-1)
    assert rec.t == [7] and type(rec.t[0]) is int
    assert rec.distance_matrix_error == [0.25] and type(rec.distance_matrix_error[0]) is float
    assert rec.n_components == [2] and type(rec.n_components[0]) is int
    assert rec.neighbor_histogram == [[1, 2, 0, 0, 0, 0, 0]]
    assert math.isnan(rec.psi6_six_nearest[0]) and math.isnan(rec.psi6_global[0])
    assert rec.behavior_counts == [[3, 1]] and rec.failure_swarm_changes == [-1]


def test_append_needs_every_required_series() -> None:
    state = _state()
    del state["velocity_mismatch"]
    with pytest.raises(KeyError, match="velocity_mismatch"):
        EpisodeRecord("open", 4, 3.5, 0, 0.1).append(state, [])


def test_a_series_checks_its_kind() -> None:
    with pytest.raises(ValueError, match="kind"):
        Series("x", "str")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="float series"):
        Series("x", "int", optional=True)


def _close_pairs_final() -> EpisodeMetric:
    return EpisodeMetric("final_close_pairs", "close pairs, final", "lower", final("close_pairs"))


def test_a_registered_metric_is_in_the_table_and_the_results(record: EpisodeRecord) -> None:
    before = episode_metrics(record)
    with registered_metric(_close_pairs_final()) as metric:
        assert list(EPISODE_METRICS)[-1] == "final_close_pairs"
        assert EPISODE_METRICS["final_close_pairs"] is metric
        values = episode_metrics(record)
        assert values["final_close_pairs"] == float(record.close_pairs[-1])
        assert {k: v for k, v in values.items() if k != "final_close_pairs"}.keys() == before.keys()
    assert "final_close_pairs" not in EPISODE_METRICS
    assert list(episode_metrics(record)) == list(before)


def test_register_and_unregister() -> None:
    metric = register_metric(
        EpisodeMetric(
            "time_mean_close_pairs", "close pairs, time-mean", "", time_mean("close_pairs")
        )
    )
    try:
        assert "time_mean_close_pairs" in EPISODE_METRICS
        assert metric.arrow == ""
    finally:
        assert unregister_metric("time_mean_close_pairs") is metric
    assert "time_mean_close_pairs" not in EPISODE_METRICS


def test_a_duplicate_key_is_refused() -> None:
    n = len(EPISODE_METRICS)
    dup = EpisodeMetric("splits", "splits again", "", final("n_components"))
    with pytest.raises(ValueError, match="'splits' is already registered"):
        register_metric(dup)
    with registered_metric(_close_pairs_final()):
        with pytest.raises(ValueError, match="already registered"):
            register_metric(_close_pairs_final())
        assert "final_close_pairs" in EPISODE_METRICS  # the failed second one removed nothing
    assert len(EPISODE_METRICS) == n


def test_unknown_and_builtin_keys() -> None:
    with pytest.raises(KeyError, match="did you mean 'splits'"):
        EPISODE_METRICS["splitz"]
    with pytest.raises(KeyError, match="no per-episode metric"):
        unregister_metric("nope")
    with pytest.raises(ValueError, match="built-in"):
        unregister_metric("splits")
    assert "splits" in EPISODE_METRICS


def test_a_metric_is_checked_on_construction() -> None:
    fn = final("close_pairs")
    with pytest.raises(ValueError, match="better"):
        EpisodeMetric("x", "x", "up", fn)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="identifier"):
        EpisodeMetric("a key", "x", "", fn)
    with pytest.raises(ValueError, match="label"):
        EpisodeMetric("x", "", "", fn)
    with pytest.raises(ValueError, match="callable"):
        EpisodeMetric("x", "x", "", "close_pairs")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="EpisodeMetric"):
        register_metric(("x", "x", ""))  # type: ignore[arg-type]


def test_arrows_and_format() -> None:
    arrows = {m.key: m.arrow for m in EPISODE_METRICS.values()}
    assert arrows["final_distance_matrix_error"] == "↓"
    assert arrows["final_one_swarm"] == "↑"
    assert arrows["splits"] == ""
    assert EPISODE_METRICS["min_pair_distance"].fmt(math.nan) == "—"


def test_finite_mean() -> None:
    assert registry.finite_mean([1.0, math.nan, 3.0, math.inf]) == 2.0
    assert math.isnan(registry.finite_mean([math.nan]))
    assert math.isnan(registry.finite_mean([]))


def test_every_metric_of_the_table_is_documented() -> None:
    """docs/evaluation.md's table of metrics names every key of the registry."""
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "evaluation.md").read_text()
    table = page[page.index("## Metrics") :]
    missing = [k for k in EPISODE_METRICS if f"`{k}`" not in table]
    assert not missing, f"docs/evaluation.md does not define {missing}"
