"""The tables of what an episode measures, each thing declared once.

- ``SERIES``: the per-state series an ``EpisodeRecord`` records, one row per key of
  ``env.metrics()`` it keeps (name, kind, optional). ``EpisodeRecord.append`` loops over it.
- ``EPISODE_METRICS``: the per-episode metrics, one ``EpisodeMetric`` per scalar an
  evaluation reports (key, label, better direction, the function of an ``EpisodeRecord``
  that computes it, and how a value is written). ``episode_metrics(rec)`` computes them
  all; the evaluation harness, the training callbacks, the leaderboard and the docs read
  their keys, labels and directions from this table.

A new per-episode metric is one entry::

    from swarm_env.registry import EpisodeMetric, register_metric, final

    register_metric(EpisodeMetric("final_close_pairs", "close pairs, final", "lower",
                                  final("close_pairs")))

and ``registered_metric(metric)`` adds one for the length of a ``with`` block (tests).
A new per-state series is a row of ``SERIES`` and the ``EpisodeRecord`` field of the same
name (tests/test_metric_registry.py checks that the two agree).

This module sits below ``swarm_env.episode`` (which imports ``SERIES``) and names
``EpisodeRecord`` only for type checking: the metric functions read a record's attributes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np

from swarm_env.checks import did_you_mean
from swarm_env.tables import format_number

if TYPE_CHECKING:
    from swarm_env.episode import EpisodeRecord

T = TypeVar("T")

# ---- per-state series ---------------------------------------------------------------------

SeriesKind = Literal["int", "float", "ints"]
"""How a series stores one state's value: an int, a float, or a list of ints."""

_CONVERT: dict[str, Callable[[Any], Any]] = {
    "int": int,
    "float": float,
    "ints": lambda values: [int(v) for v in values],
}


@dataclass(frozen=True)
class Series:
    """One per-state series: the key ``name`` of ``env.metrics()``, recorded per state by
    ``EpisodeRecord.append`` into the record's list field of the same name.

    Attributes:
        name: the ``env.metrics()`` key and the ``EpisodeRecord`` field.
        kind: ``"int"``, ``"float"`` or ``"ints"`` (a list of ints): how a value is stored.
        optional: a metrics dict without the key records NaN (float series only), as a
            record built from a state measured without the ψ6 keys does.
    """

    name: str
    kind: SeriesKind = "float"
    optional: bool = False

    def __post_init__(self) -> None:
        if self.kind not in _CONVERT:
            raise ValueError(f"Series {self.name!r}: kind must be one of {list(_CONVERT)}")
        if self.optional and self.kind != "float":
            raise ValueError(f"Series {self.name!r}: only a float series can be optional (NaN)")

    def read(self, metrics: Mapping[str, Any]) -> Any:
        """This series' value in one state's ``metrics`` dict, converted to its kind."""
        if self.optional:
            return float(metrics.get(self.name, math.nan))
        return _CONVERT[self.kind](metrics[self.name])


SERIES: tuple[Series, ...] = (
    Series("t", "int"),
    Series("neighbor_histogram", "ints"),
    Series("mean_neighbors_at_du"),
    Series("n_components", "int"),
    Series("six_neighbors", "int"),
    Series("hexatic_order"),  # = psi6_local
    Series("psi6_six_nearest", optional=True),
    Series("psi6_global", optional=True),
    Series("largest_swarm_aspect_ratio"),
    Series("close_pairs", "int"),
    Series("distance_matrix_error"),
    Series("goal_progress"),
    Series("arrival_fraction"),
    Series("min_pair_distance"),
    Series("min_obstacle_clearance"),
    Series("deviation_energy"),
    Series("relative_connectivity"),
    Series("cohesion_radius"),
    # Of the last step's displacements (NaN at the reset, t = 0: nobody has moved yet).
    Series("order_parameter"),
    Series("velocity_mismatch"),
    Series("obstacle_contacts", "int"),
)
"""The series ``EpisodeRecord`` records from each state's ``env.metrics()``, in its field
order. (``failure_swarm_changes`` and ``behavior_counts`` come from the runner, not from
the metrics dict.)"""


# ---- per-episode metrics ------------------------------------------------------------------

Better = Literal["higher", "lower", ""]
"""Which way a metric is better: ``"higher"``, ``"lower"`` or ``""`` (neither)."""

_ARROWS: dict[str, str] = {"higher": "↑", "lower": "↓", "": ""}


@dataclass(frozen=True)
class EpisodeMetric:
    """One per-episode metric: a scalar of one recorded episode.

    Attributes:
        key: its name in every table and JSON row (unique in ``EPISODE_METRICS``).
        label: what a table's row or a plot's title calls it.
        better: ``"higher"``, ``"lower"`` or ``""`` (neither; shown as no arrow).
        fn: computes it from an ``EpisodeRecord`` (NaN where undefined).
        fmt: writes one value in a table cell (``swarm_env.tables.format_number``).
    """

    key: str
    label: str
    better: Better
    fn: Callable[[EpisodeRecord], float]
    fmt: Callable[[float], str] = format_number

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not self.key.isidentifier():
            raise ValueError(f"EpisodeMetric key must be a Python identifier, got {self.key!r}")
        if not isinstance(self.label, str) or not self.label:
            raise ValueError(f"EpisodeMetric {self.key!r}: label must be a non-empty string")
        if self.better not in _ARROWS:
            raise ValueError(
                f"EpisodeMetric {self.key!r}: better must be 'higher', 'lower' or '', "
                f"got {self.better!r}"
            )
        if not callable(self.fn) or not callable(self.fmt):
            raise ValueError(f"EpisodeMetric {self.key!r}: fn and fmt must be callable")

    @property
    def arrow(self) -> str:
        """``"↑"`` (higher is better), ``"↓"`` (lower is better) or ``""``."""
        return _ARROWS[self.better]

    def __call__(self, rec: EpisodeRecord) -> float:
        """This metric of ``rec``, as a float."""
        return float(self.fn(rec))


def finite_mean(values: Sequence[float]) -> float:
    """The mean of the finite values, NaN if there is none."""
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


@dataclass(frozen=True)
class _Final:
    name: str

    def __call__(self, rec: EpisodeRecord) -> float:
        return float(getattr(rec, self.name)[-1])


@dataclass(frozen=True)
class _TimeMean:
    name: str

    def __call__(self, rec: EpisodeRecord) -> float:
        return finite_mean(getattr(rec, self.name)[1:])


def final(name: str) -> Callable[[EpisodeRecord], float]:
    """A metric function: the value of the series ``name`` at the last recorded state."""
    return _Final(name)


def final_series(metric: EpisodeMetric) -> str | None:
    """The per-state series whose last value ``metric`` is (its ``fn`` is ``final(name)``),
    or None for any other metric: what a reader of one final state (the training callbacks,
    ``FlockingEnv.metrics()``) can compute of it."""
    return metric.fn.name if isinstance(metric.fn, _Final) else None


def time_mean(name: str) -> Callable[[EpisodeRecord], float]:
    """A metric function: the mean of the series ``name`` over the recorded states after
    the reset (t >= 1: the start state is the same for every policy, so it is left out),
    skipping the states where it is undefined (NaN); NaN if none is left."""
    return _TimeMean(name)


def _reward_per_robot(rec: EpisodeRecord) -> float:
    return float(rec.episode_reward / rec.n_robots)


def _one_swarm(rec: EpisodeRecord) -> float:
    return float(rec.n_components[-1] == 1)


def _max_swarms(rec: EpisodeRecord) -> float:
    return float(max(rec.n_components))


def _splits(rec: EpisodeRecord) -> float:
    return float(rec.split_merge_events()[0])


def _merges(rec: EpisodeRecord) -> float:
    return float(rec.split_merge_events()[1])


def _raw_splits(rec: EpisodeRecord) -> float:
    return float(rec.split_merge_events(raw=True)[0])


def _raw_merges(rec: EpisodeRecord) -> float:
    return float(rec.split_merge_events(raw=True)[1])


def _inside_obstacle(rec: EpisodeRecord) -> float:
    return float(rec.inside_obstacle)


def _min_pair_distance(rec: EpisodeRecord) -> float:
    return float(np.min(rec.min_pair_distance))


def _finite_or_nan(value: float) -> float:
    """``value``, or NaN where it is infinite (no obstacle, fewer than two robots)."""
    return float(value) if math.isfinite(value) else math.nan


def _step_min_pair_distance(rec: EpisodeRecord) -> float:
    return _finite_or_nan(rec.step_min_pair_distance)


def _step_min_obstacle_clearance(rec: EpisodeRecord) -> float:
    return _finite_or_nan(rec.step_min_obstacle_clearance)


def _reached_90pct(rec: EpisodeRecord) -> float:
    return 0.0 if rec.time_to_arrival() is None else 1.0


def _time_to_90pct(rec: EpisodeRecord) -> float:
    time_to = rec.time_to_arrival()
    return math.nan if time_to is None else float(time_to)


_BUILTIN: tuple[EpisodeMetric, ...] = (
    EpisodeMetric(
        "episode_reward_per_robot", "episode reward per robot", "higher", _reward_per_robot
    ),
    EpisodeMetric(
        "final_mean_neighbors_at_du",
        "neighbours at d_u, final",
        "higher",
        final("mean_neighbors_at_du"),
    ),
    EpisodeMetric(
        "time_mean_neighbors_at_du",
        "neighbours at d_u, time-mean",
        "higher",
        time_mean("mean_neighbors_at_du"),
    ),
    EpisodeMetric(
        "final_distance_matrix_error",
        "Distance-Matrix error, final",
        "lower",
        final("distance_matrix_error"),
    ),
    EpisodeMetric(
        "time_mean_distance_matrix_error",
        "Distance-Matrix error, time-mean",
        "lower",
        time_mean("distance_matrix_error"),
    ),
    EpisodeMetric("final_n_components", "swarms, final", "lower", final("n_components")),
    EpisodeMetric(
        "final_one_swarm", "one swarm at the end (fraction of episodes)", "higher", _one_swarm
    ),
    EpisodeMetric("max_n_components", "swarms, max", "lower", _max_swarms),
    EpisodeMetric("splits", "split events (lasting)", "", _splits),
    EpisodeMetric("merges", "merge events (lasting)", "", _merges),
    EpisodeMetric("raw_splits", "split events, raw", "", _raw_splits),
    EpisodeMetric("raw_merges", "merge events, raw", "", _raw_merges),
    EpisodeMetric(
        "obstacle_contacts", "obstacle contacts (robot-steps)", "lower", final("obstacle_contacts")
    ),
    EpisodeMetric(
        "robot_steps_inside_obstacle",
        "inside an obstacle (robot-steps)",
        "lower",
        _inside_obstacle,
    ),
    EpisodeMetric("min_pair_distance", "min pair distance", "higher", _min_pair_distance),
    EpisodeMetric(
        "final_goal_progress", "goal progress, final (d_u)", "higher", final("goal_progress")
    ),
    EpisodeMetric(
        "final_arrival_fraction",
        "arrival fraction, final",
        "higher",
        final("arrival_fraction"),
    ),
    EpisodeMetric(
        "reached_90pct_arrival", "episodes reaching 90% arrival", "higher", _reached_90pct
    ),
    EpisodeMetric("time_to_90pct_arrival_s", "time to 90% arrival (s)", "lower", _time_to_90pct),
    # The field's standard measures of a flock (Olfati-Saber 2006; docs/metrics.md).
    EpisodeMetric(
        "final_deviation_energy",
        "deviation energy / d_u², final",
        "lower",
        final("deviation_energy"),
    ),
    EpisodeMetric(
        "time_mean_deviation_energy",
        "deviation energy / d_u², time-mean",
        "lower",
        time_mean("deviation_energy"),
    ),
    EpisodeMetric(
        "final_relative_connectivity",
        "relative connectivity, final",
        "higher",
        final("relative_connectivity"),
    ),
    EpisodeMetric(
        "time_mean_relative_connectivity",
        "relative connectivity, time-mean",
        "higher",
        time_mean("relative_connectivity"),
    ),
    EpisodeMetric(
        "final_cohesion_radius", "cohesion radius, final (d_u)", "", final("cohesion_radius")
    ),
    EpisodeMetric(
        "time_mean_order_parameter",
        "order parameter, time-mean",
        "higher",
        time_mean("order_parameter"),
    ),
    EpisodeMetric(
        "time_mean_velocity_mismatch",
        "velocity mismatch, time-mean",
        "lower",
        time_mean("velocity_mismatch"),
    ),
    # Measured at every step after the reset, not only at the recorded states (issue 25):
    # the closest two robots came, and the closest a robot came to an obstacle (NaN with
    # no obstacle). Swarms over time sit beside the final count, so seed noise shows.
    EpisodeMetric(
        "step_min_pair_distance",
        "min pair distance, every step after t = 0",
        "higher",
        _step_min_pair_distance,
    ),
    EpisodeMetric(
        "step_min_obstacle_clearance",
        "min obstacle clearance, every step",
        "higher",
        _step_min_obstacle_clearance,
    ),
    EpisodeMetric(
        "time_mean_n_components", "swarms, time-mean", "lower", time_mean("n_components")
    ),
)


class Registry(Mapping[str, T]):
    """Entries by name, in the order they were registered: the one shape of every table of
    the project that grows at run time (the metrics here, ``baselines.registry.POLICIES``).

    A read-only ``Mapping`` (``registry[name]``, ``name in registry``, iteration over the
    names, ``.values()`` over the entries) that grows by ``register`` and shrinks by
    ``unregister``; the entries it starts with (``builtin``) cannot be removed.

    Args:
        noun: what an entry is called in messages (``"per-episode metric"``).
        kind: the type every entry must have.
        name_of: an entry's name (its key in the table).
        builtin: the entries it starts with.
    """

    def __init__(
        self, noun: str, kind: type[T], name_of: Callable[[T], str], builtin: Iterable[T] = ()
    ) -> None:
        self._noun, self._kind, self._name_of = noun, kind, name_of
        self._entries: dict[str, T] = {}
        for entry in builtin:
            self.register(entry)
        self._builtin = frozenset(self._entries)

    def __getitem__(self, name: str) -> T:
        try:
            return self._entries[name]
        except KeyError:
            hint = did_you_mean(name, self._entries) if isinstance(name, str) else ""
            raise KeyError(f"no {self._noun} {name!r}{hint}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({list(self._entries)})"

    def register(self, entry: T) -> T:
        """Add ``entry`` at the end of the table; returns it. A name already registered is
        refused (``ValueError``), an entry of another type too (``TypeError``)."""
        if not isinstance(entry, self._kind):
            raise TypeError(f"register needs a {self._kind.__name__}, got {type(entry).__name__}")
        name = self._name_of(entry)
        if name in self._entries:
            raise ValueError(f"a {self._noun} {name!r} is already registered: choose another name")
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> T:
        """Remove the entry ``name`` (one added by ``register``); returns it. An unknown
        name is a ``KeyError``, a built-in one a ``ValueError``."""
        entry = self[name]
        if name in self._builtin:
            raise ValueError(f"{name!r} is a built-in {self._noun} and cannot be removed")
        del self._entries[name]
        return entry

    @contextmanager
    def registered(self, entry: T) -> Iterator[T]:
        """``register(entry)`` for the length of a ``with`` block, then ``unregister``."""
        self.register(entry)
        try:
            yield entry
        finally:
            self.unregister(self._name_of(entry))


class MetricRegistry(Registry[EpisodeMetric]):
    """The per-episode metrics by key, in the order they were registered (``Registry``)."""

    def __init__(self, builtin: Iterable[EpisodeMetric] = ()) -> None:
        super().__init__("per-episode metric", EpisodeMetric, _metric_key, builtin)


def _metric_key(metric: EpisodeMetric) -> str:
    return metric.key


EPISODE_METRICS = MetricRegistry(_BUILTIN)
"""The per-episode metrics every evaluation reports, in table order."""


def register_metric(metric: EpisodeMetric) -> EpisodeMetric:
    """``EPISODE_METRICS.register(metric)``: add a per-episode metric to every table."""
    return EPISODE_METRICS.register(metric)


def unregister_metric(key: str) -> EpisodeMetric:
    """``EPISODE_METRICS.unregister(key)``: remove a metric added by ``register_metric``."""
    return EPISODE_METRICS.unregister(key)


@contextmanager
def registered_metric(metric: EpisodeMetric) -> Iterator[EpisodeMetric]:
    """``register_metric(metric)`` for the length of a ``with`` block (tests)."""
    with EPISODE_METRICS.registered(metric):
        yield metric


def episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """Every metric of ``EPISODE_METRICS`` of one recorded episode, by key, in table order.

    Final values are those of the last recorded state; time-means average the recorded
    states after the reset (t >= 1), skipping states where the metric is undefined (NaN);
    split/merge events, lasting and raw, are ``EpisodeRecord.split_merge_events``; the time
    to 90% arrival is the first recorded time with ``arrival_fraction >= 0.9``, NaN if never.
    """
    return {key: metric(rec) for key, metric in EPISODE_METRICS.items()}
