"""The PettingZoo ParallelEnv adapter over ``FlockingWorld``: dicts <-> arrays, spaces."""

from __future__ import annotations

import textwrap
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarm_env import metrics as metrics_lib
from swarm_env.checks import as_choice
from swarm_env.inputs import as_actions, reset_options
from swarm_env.params import FlockingParams, params_table
from swarm_env.rewards import TERMS
from swarm_env.world import FlockingWorld, StepResult

# What ParallelEnv.step returns: observations, rewards, terminations, truncations, infos.
StepDicts = tuple[
    dict[str, np.ndarray],
    dict[str, float],
    dict[str, bool],
    dict[str, bool],
    dict[str, dict[str, Any]],
]

INFO_KEYS = (*TERMS, "contact")
"""The keys of each agent's infos: every reward term of ``rewards.TERMS``, in order, and the
contact flag."""


def _infos_builder(keys: tuple[str, ...]) -> Any:
    """``build(agents, *columns) -> {agent: {key: value}}``, generated from ``keys``.

    The per-agent infos are built every step for every agent; a dict literal is about twice
    as fast as ``dict(zip(keys, row))`` (0.45 against 0.91 µs per agent at N = 1,000, timed
    with timeit), so the literal is written from ``keys`` once, at import: a new reward term
    in ``TERMS`` is in the infos with nothing else to edit."""
    names = [f"v{i}" for i in range(len(keys))]
    body = ", ".join(f"{k!r}: {v}" for k, v in zip(keys, names))
    source = (
        f"lambda agents, {', '.join(names)}: "
        f"{{a: {{{body}}} for a, {', '.join(names)} in zip(agents, {', '.join(names)})}}"
    )
    return eval(source, {"zip": zip})  # the source is built from the keys alone


_build_infos = _infos_builder(INFO_KEYS)

# The env's ``goal`` keyword: "point" keeps the scenario's light source as it is (a point
# if the scenario has a ``goal_point``), "direction" puts it at infinity along the
# scenario's axis (``Scenario.at_infinity``).
GOALS = ("point", "direction")


class FlockingEnv(ParallelEnv):
    """Adaptive flocking of a robot swarm (Lee & Chong, IEICE Trans. Commun. 2008).

    N point robots with a limited sensing radius SB, no IDs and no shared frame flock toward
    a light source, past polygon obstacles (static or moving): a point (the scenario's
    ``goal_point``), seen by each robot as its own direction G_i, or a source at infinity
    seen by every robot as one direction G (``goal="direction"``). Each robot is
    one agent (``"robot_0"`` ... ``"robot_{N-1}"``; the names exist for the API only and are
    never observed). All agents act at once (a ParallelEnv); the agent set stays fixed for the
    whole episode, unless robots fail (``failure_rate``, see Robustness).

    ## Action Space
    ``Box(-1, 1, (2,), float32)`` per robot: the displacement in the robot's own frame, as a
    fraction of the motion bound ``max_step``. Finite values outside [-1, 1] are clipped per
    component, then the vector's norm is capped at 1, so no robot moves more than
    ``max_step`` in a step. An action is two real numbers (int, uint or float arrays, or
    Python/NumPy ints and floats; ``[10**20, 0]`` is clipped like ``[1, 0]``). NaN or inf,
    bool, complex, string or object values (in any mix), a wrong shape, or a missing or
    unknown agent raise ``ValueError`` naming the agent, and the world is left unchanged
    (the rule is ``swarm_env.inputs``'s, the same as ``FlockingVecEnv``'s).
    With ``activation="asynchronous"`` an inactive robot's action is ignored for that step.

    ## Observation Space
    ``Box(float32, (2 + 3K + L,))`` per robot, in the robot's own frame (x axis along the
    scenario's axis G with ``frame="goal"``, a random per-robot angle with
    ``frame="random"``); lengths in world
    units. Named slices: ``env.unwrapped.layout`` (``goal``, ``neighbors``,
    ``neighbor_mask``, ``lidar``).

    | index       | content                                                       | range     |
    |-------------|---------------------------------------------------------------|-----------|
    | 0 – 1       | the robot's goal direction G_i, unit vector (G at infinity)   | [-1, 1]   |
    | 2 – 2K+1    | (x, y) of the K nearest robots within SB, nearest first; 0 if | [-SB, SB] |
    |             | the slot is empty                                             |           |
    | 2K+2 – 3K+1 | neighbour mask: 1 where the slot holds a robot                | {0, 1}    |
    | 3K+2 – 3K+L+1 | lidar: range to the nearest obstacle along ray k at angle   | [0, SB]   |
    |             | 2πk/L (counter-clockwise from the x axis); SB where none      |           |

    With ``sensing_radius_spread`` s > 0 the bound SB of the table is SB·(1 + s)
    (``params.sensing_radius_max``), and each robot's own radius SB_i limits its slots.

    G_i = unit(goal_point − p_i), world frame, for a light source at a point; the scenario's
    axis G for every robot when the source is at infinity. The layout is the same either
    way (docs/goal.md).

    Defaults K = 16, L = 32 (obs size 82). ``state()`` is the global state for centralised
    critics: robot positions in the world frame (2N), the axis G (2) and the current
    obstacle vertices, float32 (``state_space``).

    ## Rewards
    Per robot and step, the sum of weighted terms (weights ``reward_weights``), each reported
    in ``infos[agent]`` under its name (see ``swarm_env.rewards``):
    ``distance_matrix`` (Distance Matrix of paper eq. 1 over the robot and its two nearest
    visible robots, each pair error capped at d_u², in [-3w, 0]), ``goal_progress``
    (displacement along the robot's sensed G_i / max_step), ``obstacle_contact``, ``safety``
    (nearest robot closer
    than ``safety_distance``), ``isolation`` (no robot within SB) and ``swarm`` (outside the
    world's largest swarm; weight 0 by default). ``reset()``'s infos
    carry the same keys, each term 0.0 and ``contact`` False: no step, no reward yet.

    ## Starting State
    Distinct positions drawn uniformly in the scenario's start square (side √(N·area per
    robot)), outside obstacles, at least ``min_start_spacing`` apart; or explicit positions
    with ``reset(options={"positions": array (N, 2)})``: real numbers, finite, within
    ``coordinate_limit`` (10⁹·d_u) of the origin per coordinate,
    distinct, outside obstacles. ``reset(seed)`` takes an int >= 0 or None (the generator
    goes on). A refused reset raises ``ValueError`` and changes nothing. ``step()``,
    ``metrics()``, ``state()``, ``positions`` and ``render()`` before the first ``reset()``
    raise ``RuntimeError``.

    ## Episode End
    Truncation after ``max_cycles`` steps (every agent at once). Arrival at the goal line is
    measured (``metrics()["arrival_fraction"]``) but does not end the episode. The only
    termination is a robot's failure (``failure_rate`` > 0, off by default): without it the
    agent set stays fixed, as SB3 and SuperSuit need.

    ## Robustness
    Five keywords, all off by default (then every draw and every number is what it was
    without them); their noise comes from the episode's generator, so ``reset(seed)``
    replays it bit for bit:

    * ``obs_noise``: σ or (σ_range, σ_bearing). A neighbour's range r is observed as
      r·(1 + σ_range·ε) clipped to [0, SB_i], its bearing turned by σ_bearing·ε radians;
      a lidar ray that hits at r reads r·(1 + σ_range·ε) clipped to [0, SB_i], a ray that
      hits nothing SB_i. The slots (which robots, their order, the mask) follow the true
      distances; the goal direction is exact; rewards and metrics use the true state.
    * ``action_noise``: σ·ε added to each action component (units of ``max_step``) before
      the clip and the norm cap.
    * ``sensing_radius_spread`` s: SB_i drawn at reset uniformly in [SB(1−s), SB(1+s)];
      it limits robot i's neighbours, lidar and isolation term.
    * ``failure_rate`` p and ``failed_robots``: at the start of each step each live robot
      fails with probability p. It does not move in that step, appears in that step's
      dicts with ``terminations[agent] = True`` (its reward and infos as usual), and is
      then gone from ``agents``; actions are then needed for the live agents only (an action
    for a failed agent is ignored, so ``step(policy(obs))`` works). With
      ``"obstacle"`` it stays where it stopped, never moves again, and the others still
      see it as a robot in their neighbour slots (no IDs: a dead robot looks like any
      other), so the safety term keeps them off it; it is no wall that cuts moves (robots
      never cut each other's moves). With ``"vanish"`` no robot senses it any more. When
      every robot has failed, ``agents`` is empty and the episode is over. ``metrics()``
      scores the live robots only (both modes) and adds ``n_failed``; ``positions`` and
      ``state()`` still hold all N robots.

    ## Arguments
    ``goal``: ``"point"`` (default: the scenario's light source as it is, a point when the
    scenario has a ``goal_point``) or ``"direction"`` (the light source at infinity along
    the scenario's axis: ``Scenario.at_infinity()``, so every robot senses one G). It is
    handled here, before the parameters are built: ``params.scenario`` is the scenario the
    world runs. A bad value raises ``ValueError`` with the closest name.

    Every field of ``swarm_env.params.FlockingParams`` as a keyword. A bad value raises
    ``ValueError`` naming it, an unknown keyword ``TypeError``. The table is generated from
    the fields (``swarm_env.params.params_table``), as are the README's and
    docs/environment.md's:

    {arguments}

    ## Version History
    * v0: initial release. The named scenarios' light source became a point (their
      ``goal_point``; ``goal="direction"`` keeps the direction at infinity): the goal slot
      holds each robot's own direction to it, in the same layout (docs/goal.md).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "flocking_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, *, goal: str = "point", **kwargs: Any) -> None:
        self.goal = as_choice("goal", goal, GOALS)
        params = FlockingParams.from_kwargs(**kwargs)
        if self.goal == "direction" and params.scenario.goal_point is not None:
            # The scenario as the caller named or gave it, its light source at infinity.
            params = params.replace(scenario=params.scenario.at_infinity())
        self.params = params
        self.render_mode = self.params.render_mode
        self.layout = self.params.layout
        self.world = FlockingWorld(self.params)
        n = self.params.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents = list(self.possible_agents)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}

        sb = self.params.sensing_radius_max
        low = np.zeros(self.layout.size, dtype=np.float32)
        high = np.zeros(self.layout.size, dtype=np.float32)
        low[self.layout.goal], high[self.layout.goal] = -1.0, 1.0
        low[self.layout.neighbors], high[self.layout.neighbors] = -sb, sb
        high[self.layout.neighbor_mask] = 1.0
        high[self.layout.lidar] = sb
        # One space object per agent, the same object on every call (PettingZoo asks this).
        self._observation_space = spaces.Box(low, high, dtype=np.float32)
        self._action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._observation_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._action_space)
        self.state_space = spaces.Box(-np.inf, np.inf, (self.world.state_size,), np.float32)

        self._viewer: Any = None

    # ---- PettingZoo API -------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent`` (one ``Box``, the same object for every agent)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The action space of ``agent`` (one ``Box``, the same object for every agent)."""
        return self.action_spaces[agent]

    @property
    def np_random(self) -> np.random.Generator:
        """The episode's random generator (the world's), made in ``reset(seed)``."""
        return self.world.np_random

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode, seeded by ``seed`` (``options={"positions": ...}`` places the
        robots), and return every agent's observation and infos."""
        positions = reset_options(options)  # the rule of swarm_env.inputs, as the VecEnv's
        obs = self.world.reset(seed, positions)  # validates first: a refusal changes nothing
        self.agents = list(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return dict(zip(self.agents, obs)), self._reset_infos()

    def step(self, actions: dict[str, Any]) -> StepDicts:
        """Move the robots by ``actions`` and return PettingZoo's five per-agent dicts
        (observations, rewards, terminations, truncations, infos)."""
        self.world.require_running()  # before the actions: after truncation agents is empty
        live = self._live_index()  # the agents acting in this step (None: all N)
        result = self.world.step(self.actions_to_array(actions))
        obs, rewards, terminations, truncations, infos = self.outputs(result, live)
        if result.ended:
            self.agents = []
        elif result.failed.any():  # only then does the agent list change
            self.agents = [self.possible_agents[i] for i in np.flatnonzero(self.world.alive)]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _live_index(self) -> np.ndarray | None:
        """Indices of ``self.agents`` (the live robots), or None when all N are."""
        if len(self.agents) == self.params.n_robots:
            return None
        return np.flatnonzero(self.world.alive)

    def outputs(self, result: StepResult, live: np.ndarray | None = None) -> StepDicts:
        """The world's step result as PettingZoo's five per-agent dicts, over the agents that
        acted (``live``: their indices, None for all): ``step``'s adapter from the world's
        arrays, public so that ``swarm-env bench`` times it as ``step`` runs it."""
        agents = self.agents
        truncated = result.truncated
        if live is None:
            obs, rew, terms, contacts = (
                result.observations,
                result.rewards,
                result.terms,
                result.contacts,
            )
            failed = result.failed
        else:
            obs, rew, contacts = (
                result.observations[live],
                result.rewards[live],
                result.contacts[live],
            )
            terms = {name: v[live] for name, v in result.terms.items()}
            failed = result.failed[live]
        if failed.any():
            terminations = dict(zip(agents, failed.tolist()))
            # A robot that fails in the last step ends by its failure: terminated, not
            # also truncated (its value is not bootstrapped).
            truncations = dict(zip(agents, (truncated & ~failed).tolist()))
        else:
            terminations = dict.fromkeys(agents, False)
            truncations = dict.fromkeys(agents, truncated)
        return (
            dict(zip(agents, obs)),
            dict(zip(agents, rew.tolist())),
            terminations,
            truncations,
            self._infos(terms, contacts),
        )

    def _reset_infos(self) -> dict[str, dict]:
        """Per-agent infos at reset: the keys of a step's infos, each term 0.0 and the
        contact flag False (no step has been taken, so no reward has been paid). Wrappers
        that read the infos at reset (TorchRL's, SuperSuit's) see the keys of every step."""
        n = len(self.agents)
        zeros = np.zeros(n)
        return self._infos(dict.fromkeys(TERMS, zeros), np.zeros(n, dtype=bool))

    def _infos(self, terms: dict[str, np.ndarray], contacts: np.ndarray) -> dict[str, dict]:
        """Per-agent infos: every reward term and the contact flag (``INFO_KEYS``)."""
        columns = [terms[name].tolist() for name in TERMS]
        return _build_infos(self.agents, *columns, contacts.tolist())

    def actions_to_array(self, actions: dict[str, Any]) -> np.ndarray:
        """The action dict as an (N, 2) float64 array in agent order, or a ValueError naming
        the agent (the world's rule, ``swarm_env.inputs.as_actions``). Changes nothing."""
        if not isinstance(actions, dict):
            raise ValueError(
                f"actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        n = self.params.n_robots
        full = len(self.agents) == n
        if full:
            ok = len(actions) == n and actions.keys() == self._index.keys()
        else:
            # Actions for agents that failed are ignored (a policy may answer the last
            # observations, which still hold them); every live agent needs one.
            ok = len(actions) >= len(self.agents) and all(map(actions.__contains__, self.agents))
            ok = ok and (
                len(actions) == len(self.agents) or all(map(self._index.__contains__, actions))
            )
        if not ok:
            missing = [a for a in self.agents if a not in actions]
            unknown = [a for a in actions if a not in self._index]
            raise ValueError(
                f"actions must hold exactly one action per agent; missing: {missing[:5]}"
                f"{'...' if len(missing) > 5 else ''}, unknown: {unknown[:5]}"
            )
        values = list(map(actions.__getitem__, self.agents))
        array = as_actions(values, len(values), self.agents.__getitem__, f"({len(values)}, 2)")
        if full:
            return array
        out = np.zeros((n, 2))  # the failed robots' rows: ignored by the world
        out[np.flatnonzero(self.world.alive)] = array
        return out

    def state(self) -> np.ndarray:
        """The global state (see the class docstring); RuntimeError before ``reset()``."""
        return self.world.state()

    # ---- analysis -------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """True robot positions (N, 2), world frame; a copy. RuntimeError before ``reset()``."""
        self.world.require_reset("positions")
        return self.world.positions.copy()

    @property
    def obstacles(self) -> list[np.ndarray]:
        """The current obstacle polygons, each (M, 2) world frame; copies."""
        return self.world.field.polygons

    @property
    def goal_dir(self) -> np.ndarray:
        """The scenario's axis G (2,), world frame: the goal line's normal, the direction of
        the metrics ``goal_progress`` and ``arrival_fraction``; with the light source at
        infinity also what every robot senses. A copy."""
        return self.world.goal_dir.copy()

    @property
    def goal_point(self) -> np.ndarray | None:
        """The light source (2,), world frame, or None when it is at infinity; a copy."""
        point = self.world.goal_point
        return None if point is None else point.copy()

    @property
    def goal_directions(self) -> np.ndarray:
        """(N, 2) world frame: each robot's unit direction to the light source now (every row
        ``goal_dir`` when the source is at infinity); a new array. RuntimeError before
        ``reset()``."""
        return self.world.goal_directions()

    @property
    def t(self) -> int:
        """Steps taken in this episode."""
        return self.world.t

    def metrics(self) -> dict[str, Any]:
        """The metrics of the current state (definitions in swarm_env.metrics and the Metrics
        section of docs/environment.md). RuntimeError before ``reset()``. With failures
        (``failure_rate`` > 0) the live robots only are scored, in either
        ``failed_robots`` mode, and ``n_failed`` counts the others."""
        self.world.require_reset("metrics()")
        p = self.params
        w = self.world
        if w.all_alive:
            positions, starts, moves = w.positions, w.start_positions, w.last_displacement
        else:
            live = w.alive
            positions, starts = w.positions[live], w.start_positions[live]
            moves = w.last_displacement[live]
        out = metrics_lib.summary(
            positions,
            d_u=p.d_u,
            sensing_radius=p.sensing_radius,
            tolerance=p.du_tolerance,
            link_distance=p.link_distance,
            safety_distance=p.safety_distance,
            polygons=w.field.polygons,
            start_positions=starts,
            goal_dir=w.goal_dir,
            goal_offset=w.scenario.goal_offset,
        )
        out["obstacle_contacts"] = w.contact_count
        out["order_parameter"] = metrics_lib.order_parameter(moves)
        out["velocity_mismatch"] = metrics_lib.velocity_mismatch(moves, p.max_step)
        out["t"] = w.t
        if p.failure_rate > 0.0:
            out["n_failed"] = w.failed_count
        return out

    # ---- rendering ------------------------------------------------------------------------
    def render_spec(self, colors: np.ndarray | None = None, caption: str | None = None) -> Any:
        """What a frame of the current state shows (a ``swarm_env.render.RenderSpec``)."""
        from swarm_env.render import RenderSpec, world_bounds

        self.world.require_reset("render()")
        w = self.world
        bounds = w.scenario.bounds
        if bounds is None or not self._inside(w.positions, bounds):
            # Robots that left the scenario's drawing area (past the goal line, say) are
            # still shown: the view grows to hold them and the scenario's area.
            corners = [] if bounds is None else [np.array(bounds).reshape(2, 2).T]
            bounds = world_bounds(w.positions, [*w.field.polygons, *corners])
        if caption is None:
            caption = f"{w.scenario.name}   t = {w.t * self.params.dt:.1f} s"
        return RenderSpec(
            positions=w.positions.copy(),
            polygons=w.field.polygons,
            goal_dir=w.goal_dir.copy(),
            goal_point=None if w.goal_point is None else w.goal_point.copy(),
            bounds=bounds,
            d_u=self.params.d_u,
            link_tolerance=self.params.du_tolerance,
            goal_offset=w.scenario.goal_offset,
            colors=colors,
            caption=caption,
        )

    @staticmethod
    def _inside(points: np.ndarray, bounds: tuple[float, float, float, float]) -> bool:
        x0, x1, y0, y1 = bounds
        x, y = points[:, 0], points[:, 1]
        return bool(np.all((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)))

    def render(self) -> np.ndarray | None:
        """The current frame as an RGB array (``render_mode="rgb_array"``) or shown in a window
        (``"human"``, returning None); without a render mode, a warning and None."""
        self.world.require_reset("render()")  # as the docstring says, whatever the mode
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or 'human'"
            )
            return None
        from swarm_env.render import HumanViewer, render_frame

        frame = render_frame(self.render_spec())
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer(fps=self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def close(self) -> None:
        """Close the render window, if one is open."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __deepcopy__(self, memo: dict[int, Any]) -> FlockingEnv:
        # Copy everything but a live window.
        import copy

        viewer, self._viewer = self._viewer, None
        try:
            cls = self.__class__
            new = cls.__new__(cls)
            memo[id(self)] = new
            for k, v in self.__dict__.items():
                setattr(new, k, copy.deepcopy(v, memo))
        finally:
            self._viewer = viewer
        return new

    def __getstate__(self) -> dict[str, Any]:
        # Pickle the whole state, episode included, but not a live window.
        state = self.__dict__.copy()
        state["_viewer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


if FlockingEnv.__doc__:  # None under python -OO
    FlockingEnv.__doc__ = FlockingEnv.__doc__.replace(
        "    {arguments}", textwrap.indent(params_table(FlockingParams).rstrip(), "    ")
    )
