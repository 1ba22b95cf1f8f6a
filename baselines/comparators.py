"""Classical flocking controllers to compare the rule controller with, acting from the same
observations as every policy here: Olfati-Saber (2006), Reynolds' boids and go-to-goal.

Every robot sees only its own observation (``swarm_env.params.ObservationLayout``): the unit
goal direction G, the K nearest robots within SB as (x, y) in its own frame with a mask, and
L lidar ranges (SB where a ray hits nothing). There are no IDs, no common frame beyond G and
no velocities. So every term of these controllers that needs a neighbour's velocity is
dropped (the docstrings say which), and each controller is a function of one observation:
no state between steps.

All three share the interface of ``LeeChongPolicy``: ``Policy(env)`` or
``Policy(params=FlockingParams(...))``, keyword parameters validated (``ValueError`` naming
the parameter), ``act(batch)`` from (N, obs_dim) observations to (N, 2) float32 actions in
each robot's frame (a fraction of ``max_step``, norm capped at 1), and ``__call__`` over the
PettingZoo dicts. Everything is vectorised over robots. The parameters, the papers' values
and the measured behaviour are in docs/comparators.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.base import BatchPolicy, cap_norm
from swarm_env.checks import as_float, check_known, not_real, real_array
from swarm_env.params import FlockingParams, ObservationLayout, policy_params

FloatArray = NDArray[np.float64]

# The paper's example values (Olfati-Saber 2006, §VIII): d = 7, r = κ·d with κ = 1.2,
# d' = 0.6·d, r' = 1.2·d', ε = 0.1, h = 0.2 for φ_α, h = 0.9 for φ_β, a = b = 5.
PAPER_D = 7.0


class ObservationPolicy(BatchPolicy):
    """What every comparator shares: the constructor's env/params rule and the batch check
    (the PettingZoo dict path and the norm cap are ``BatchPolicy``'s). Subclasses implement
    ``controls(obs)`` -> (N, 2) actions before the norm cap."""

    name: ClassVar[str] = "ObservationPolicy"

    def __init__(self, env: Any = None, *, params: FlockingParams | None = None) -> None:
        params = policy_params(self.name, env, params)
        self.params = params
        self.layout: ObservationLayout = params.layout
        rays = (2.0 * math.pi / params.n_lidar_rays) * np.arange(params.n_lidar_rays)
        # Ray k's unit direction in the robot's frame (angle 2πk/L from its x axis).
        self.ray_directions: FloatArray = np.stack([np.cos(rays), np.sin(rays)], axis=-1)

    def _observations(self, batch: ArrayLike) -> FloatArray:
        """``batch`` as (N, obs_dim) float64, or ``ValueError`` saying what is wrong."""
        obs = real_array(batch)
        if obs is None:
            raise ValueError(f"batch must hold real numbers, got {not_real(batch)}")
        if obs.ndim != 2 or obs.shape[1] != self.layout.size:
            raise ValueError(f"batch must have shape (N, {self.layout.size}), got {obs.shape}")
        return obs

    def _split(self, obs: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """The unit goal direction (N, 2), the neighbour offsets (N, K, 2) (zero in empty
        slots) and the slot mask (N, K) of a checked batch."""
        layout = self.layout
        goal = obs[:, layout.goal]
        goal = goal / np.maximum(np.hypot(goal[:, 0], goal[:, 1]), 1e-12)[:, None]
        visible = obs[:, layout.neighbor_mask] > 0.5
        offsets = obs[:, layout.neighbors].reshape(len(obs), -1, 2) * visible[..., None]
        return goal, offsets, visible

    def _hits(self, obs: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The lidar ranges (N, L) and where a ray hit an obstacle (range below SB)."""
        ranges = obs[:, self.layout.lidar]
        return ranges, ranges < self.params.sensing_radius

    def controls(self, obs: FloatArray) -> FloatArray:
        """The (N, 2) actions of a checked (N, obs_dim) batch, before the norm cap; each
        comparator implements it."""
        raise NotImplementedError

    def act(self, batch: ArrayLike) -> NDArray[np.float32]:
        """(N, obs_dim) observations -> (N, 2) float32 actions (fraction of max_step), each
        of norm at most 1."""
        return cap_norm(self.controls(self._observations(batch)))


class GoToGoalPolicy(ObservationPolicy):
    """Every robot moves straight along G at full speed, blind to robots and obstacles: the
    floor every flocking controller should beat on cohesion (the world cuts its moves at the
    obstacles, so it piles up against them)."""

    name = "GoToGoalPolicy"

    def controls(self, obs: FloatArray) -> FloatArray:
        """Each robot's unit goal direction G, (N, 2): full speed toward the goal."""
        goal, _, _ = self._split(obs)
        return goal


# ---- Olfati-Saber (2006) --------------------------------------------------------------------
def sigma_norm(z: ArrayLike, eps: float) -> FloatArray:
    """The σ-norm of a length ``z``: (√(1 + ε z²) − 1)/ε."""
    z = np.asarray(z, dtype=float)
    return (np.sqrt(1.0 + eps * z * z) - 1.0) / eps


def bump(z: ArrayLike, h: float) -> FloatArray:
    """The bump function ρ_h: 1 on [0, h), ½(1 + cos(π(z − h)/(1 − h))) on
    [h, 1], 0 beyond."""
    z = np.asarray(z, dtype=float)
    out = np.where(z < h, 1.0, 0.5 * (1.0 + np.cos(math.pi * (z - h) / (1.0 - h))))
    return np.where((z >= 0) & (z <= 1.0), out, 0.0)


def sigma_1(z: ArrayLike) -> FloatArray:
    """σ₁(z) = z/√(1 + z²)."""
    z = np.asarray(z, dtype=float)
    return z / np.sqrt(1.0 + z * z)


def phi(z: ArrayLike, a: float, b: float) -> FloatArray:
    """The uneven sigmoid φ: ½[(a + b)σ₁(z + c) + (a − b)], c = |a − b|/√(4ab)."""
    c = abs(a - b) / math.sqrt(4.0 * a * b)
    return 0.5 * ((a + b) * sigma_1(np.asarray(z, dtype=float) + c) + (a - b))


class OlfatiSaberPolicy(ObservationPolicy):
    """Olfati-Saber's flocking with obstacle avoidance (2006, Algorithm 3), as a kinematic
    policy from one observation.

    u_i = u^α + u^β + u^γ, lengths in the paper's units (d_u maps to d = 7, so ε = 0.1 and
    the σ-norm have the paper's shape at any d_u):

    - α (lattice): c1α Σ_j φ_α(‖q_j − q_i‖_σ) n_ij over the visible neighbours, with
      φ_α(z) = ρ_hα(z/r_α) φ(z − d_α), r_α = ‖r‖_σ, d_α = ‖d‖_σ, n_ij = σ_ε(q_j − q_i)
      (the gradient term of u^α).
    - β (obstacles): c1β Σ_k φ_β(‖q̂_k − q_i‖_σ) n̂_k over β-agents q̂_k, with
      φ_β(z) = ρ_hβ(z/d_β)(σ₁(z − d_β) − 1), d_β = ‖d'‖_σ. A β-agent is a lidar hit
      that is a local minimum of the range over the ring of rays (range < SB, strictly below
      the previous ray and not above the next): the point of the obstacle nearest the robot
      on that face, the projection the paper places its β-agent at, to within the
      ray spacing.
    - γ (navigation): c1γ G + c1c σ₁(q̄_i − q_i). The paper's −c1γ σ₁(q_i − q_r) toward a
      γ-agent q_r that every agent knows. The goal here is a far light source seen as a
      direction: σ₁(q_i − q_r) → −G as q_r goes to infinity along G, which gives c1γ G, the
      same for every robot. A common point is what holds the paper's flock together (its
      Algorithm 1, without γ, fragments), and a direction pulls nobody together; so the
      second part pulls a robot that has fewer than ``pull_below`` robots within r (3: a
      robot at the rim of a group, or alone at r) toward the point it can sense, the
      centroid q̄_i of the robots in its K slots (within SB), with σ₁ of a vector
      z/√(1 + ‖z‖²). It is zero for a robot that senses nobody and leaves the robots inside
      a lattice alone. ``c1_centroid=0`` is γ as a direction alone (docs/comparators.md
      measures both).

    Dropped: every velocity-consensus term (c2α Σ a_ij(p_j − p_i), c2β Σ b_ik(p̂_k − p_i),
    −c2γ(p_i − p_r)). They need the robot's own and its neighbours' velocities; the
    observation carries none and has no IDs to difference positions over steps. In the
    world here the action is a displacement (a kinematic robot), so the policy is the
    gradient flow of the paper's potential plus the γ drift: action = ``gain``·u (a
    fraction of max_step), norm capped at 1.

    Args:
        env: a swarm_env env (``env.unwrapped.params`` is read), or None with ``params``.
        params: the ``FlockingParams`` (instead of ``env``).
        d: the desired distance, in units of d_u (default 1: the lattice of d_u).
        kappa: the interaction range r = κ·d (paper κ = 1.2); it is also capped at SB.
        d_beta: the desired distance to an obstacle d' in units of d (paper 0.6).
        eps, h_alpha, h_beta, a, b: the paper's ε = 0.1, h = 0.2 (φ_α), h = 0.9 (φ_β),
            a = b = 5.
        c1_alpha, c1_beta, c1_gamma: the gains of the α, β and γ terms.
        c1_centroid: the gain of γ's pull toward the centroid of the robots in sight
            (0: γ is the goal direction alone).
        pull_below: the pull acts on the robots with fewer than this many robots within r
            (a whole number >= 1; 1: only the robots with no α-neighbour).
        gain: action per unit of u (the kinematic map), so a lone robot moves at
            gain·c1γ of max_step along G.
    """

    name = "OlfatiSaberPolicy"
    DEFAULTS: ClassVar[dict[str, float]] = {
        "d": 1.0,
        "kappa": 1.2,
        "d_beta": 0.6,
        "eps": 0.1,
        "h_alpha": 0.2,
        "h_beta": 0.9,
        "a": 5.0,
        "b": 5.0,
        "c1_alpha": 1.0,
        "c1_beta": 10.0,
        "c1_gamma": 3.0,
        "c1_centroid": 1.0,
        "pull_below": 3.0,
        "gain": 0.25,
    }

    def __init__(self, env: Any = None, *, params: FlockingParams | None = None, **kw: Any):
        super().__init__(env, params=params)
        check_known(self.name, kw, tuple(self.DEFAULTS), noun="parameter")
        v = {**self.DEFAULTS, **kw}
        self.d = as_float("d", v["d"], gt=0, le=1e3)
        self.kappa = as_float("kappa", v["kappa"], gt=1.0, le=1e3)
        self.d_beta = as_float("d_beta", v["d_beta"], gt=0, le=1e3)
        self.eps = as_float("eps", v["eps"], gt=0, le=1e3)
        self.h_alpha = as_float("h_alpha", v["h_alpha"], ge=0, lt=1)
        self.h_beta = as_float("h_beta", v["h_beta"], ge=0, lt=1)
        self.a = as_float("a", v["a"], gt=0, le=1e6)
        self.b = as_float("b", v["b"], ge=self.a, le=1e6, hint="b >= a, paper 0 < a <= b")
        self.c1_alpha = as_float("c1_alpha", v["c1_alpha"], ge=0, le=1e6)
        self.c1_beta = as_float("c1_beta", v["c1_beta"], ge=0, le=1e6)
        self.c1_gamma = as_float("c1_gamma", v["c1_gamma"], ge=0, le=1e6)
        self.c1_centroid = as_float("c1_centroid", v["c1_centroid"], ge=0, le=1e6)
        pull_below = as_float("pull_below", v["pull_below"], ge=1, le=1e6)
        if not pull_below.is_integer():
            raise ValueError(f"pull_below must be a whole number >= 1, got {pull_below!r}")
        self.pull_below = int(pull_below)
        self.gain = as_float("gain", v["gain"], gt=0, le=1e6)
        # Lengths in the paper's units: d_u·d -> PAPER_D.
        self.scale = PAPER_D / (self.d * self.params.d_u)
        d_paper = PAPER_D
        r_paper = min(self.kappa * d_paper, self.params.sensing_radius * self.scale)
        self.r_alpha = float(sigma_norm(r_paper, self.eps))
        self.d_alpha = float(sigma_norm(d_paper, self.eps))
        self.d_beta_sigma = float(sigma_norm(self.d_beta * d_paper, self.eps))
        self.interaction_range = r_paper / self.scale  # world units

    def phi_alpha(self, z: ArrayLike) -> FloatArray:
        """φ_α(z) = ρ_hα(z/r_α) φ(z − d_α), z a σ-norm."""
        z = np.asarray(z, dtype=float)
        return bump(z / self.r_alpha, self.h_alpha) * phi(z - self.d_alpha, self.a, self.b)

    def phi_beta(self, z: ArrayLike) -> FloatArray:
        """φ_β(z) = ρ_hβ(z/d_β)(σ₁(z − d_β) − 1), z a σ-norm (never positive: repulsion)."""
        z = np.asarray(z, dtype=float)
        return bump(z / self.d_beta_sigma, self.h_beta) * (sigma_1(z - self.d_beta_sigma) - 1.0)

    def _gradient(self, q: FloatArray, weight: FloatArray) -> FloatArray:
        """Σ_k weight(‖q_k‖_σ)·σ_ε(q_k) over axis 1 of (N, M, 2) offsets (paper units);
        ``weight`` maps σ-norms to the action function's values, already masked."""
        dist2 = q[..., 0] ** 2 + q[..., 1] ** 2
        n = q / np.sqrt(1.0 + self.eps * dist2)[..., None]  # σ_ε(q)
        return np.einsum("nm,nmc->nc", weight, n)

    def beta_agents(self, obs: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The β-agents each robot sees: (N, L, 2) hit points in its frame (world units) and
        the (N, L) mask of the rays that carry one (local minima of the lidar range)."""
        ranges, hit = self._hits(obs)
        before, after = np.roll(ranges, 1, axis=1), np.roll(ranges, -1, axis=1)
        agent = hit & (ranges < before) & (ranges <= after)
        points = ranges[..., None] * self.ray_directions[None, :, :]
        return points, agent

    def terms(self, obs: FloatArray) -> dict[str, FloatArray]:
        """The three terms u^α, u^β, u^γ (N, 2) of a checked batch, in the paper's units."""
        goal, offsets, visible = self._split(obs)
        q = offsets * self.scale
        z = sigma_norm(np.hypot(q[..., 0], q[..., 1]), self.eps)
        u_alpha = self.c1_alpha * self._gradient(q, np.where(visible, self.phi_alpha(z), 0.0))
        points, agent = self.beta_agents(obs)
        qb = points * self.scale
        zb = sigma_norm(np.hypot(qb[..., 0], qb[..., 1]), self.eps)
        u_beta = self.c1_beta * self._gradient(qb, np.where(agent, self.phi_beta(zb), 0.0))
        # γ's sensed point: the centroid of the robots in sight (offsets are zero in empty
        # slots), σ₁ of the vector toward it, for the robots with fewer than pull_below
        # robots within r; nothing for a robot that sees nobody.
        seen = visible.sum(axis=1)
        centroid = q.sum(axis=1) / np.maximum(seen, 1)[:, None]
        length = np.hypot(centroid[:, 0], centroid[:, 1])
        pull = centroid / np.sqrt(1.0 + length * length)[:, None]
        in_range = (visible & (z < self.r_alpha)).sum(axis=1)
        pull *= (in_range < self.pull_below)[:, None]
        u_gamma = self.c1_gamma * goal + self.c1_centroid * pull
        return {"alpha": u_alpha, "beta": u_beta, "gamma": u_gamma}

    def controls(self, obs: FloatArray) -> FloatArray:
        """The sum of the three terms u^α + u^β + u^γ (``terms``) times ``gain``, (N, 2),
        before the norm cap."""
        t = self.terms(obs)
        return self.gain * (t["alpha"] + t["beta"] + t["gamma"])


# ---- Reynolds (1987, 1999) ------------------------------------------------------------------
class ReynoldsPolicy(ObservationPolicy):
    """Reynolds' boids (1987) with goal seeking and lidar obstacle avoidance (the steering
    behaviours of Reynolds 1999), as a kinematic policy from one observation.

    action = w_sep·separation + w_coh·cohesion + w_goal·steer + w_avoid·avoidance, norm
    capped at 1 (a fraction of max_step), with, in units of d_u:

    - separation: Σ −q̂_j (r_sep/|q_j| − 1) over the neighbours closer than r_sep (zero at
      r_sep, growing as 1/|q| below it);
    - cohesion: the centroid of the visible neighbours, q̄ = mean_j q_j (in d_u);
    - alignment: dropped. It steers toward the neighbours' mean velocity, which the
      observation does not carry (no velocities, no IDs to difference positions). The only
      heading every robot shares is G, which the goal term already steers toward: an
      "alignment to G" would only add its weight to ``w_goal``.
    - steer (goal seeking with steer-to-avoid): G, unless a lidar ray within
      ``ahead_angle`` of G hits an obstacle closer than ``look_ahead``; then the free ray
      (range above ``look_ahead``) nearest in angle to G (the farthest ray if none is free;
      of two free rays equally near G, the counter-clockwise one);
    - avoidance: Σ_k −e_k (r_avoid/R_k − 1) over the lidar rays that hit closer than
      r_avoid (e_k the ray's direction, R_k its range).

    Args:
        env, params: as ``OlfatiSaberPolicy``.
        w_sep, w_coh, w_goal, w_avoid: the weights (>= 0).
        r_sep, r_avoid, look_ahead: the radii, in units of d_u.
        ahead_angle: half-angle of the cone ahead along G, in degrees, in (0, 180].
    """

    name = "ReynoldsPolicy"
    DEFAULTS: ClassVar[dict[str, float]] = {
        "w_sep": 2.0,
        "w_coh": 0.2,
        "w_goal": 0.75,
        "w_avoid": 1.0,
        "r_sep": 1.0,
        "r_avoid": 1.0,
        "look_ahead": 2.0,
        "ahead_angle": 30.0,
    }

    def __init__(self, env: Any = None, *, params: FlockingParams | None = None, **kw: Any):
        super().__init__(env, params=params)
        check_known(self.name, kw, tuple(self.DEFAULTS), noun="parameter")
        v = {**self.DEFAULTS, **kw}
        self.w_sep = as_float("w_sep", v["w_sep"], ge=0, le=1e6)
        self.w_coh = as_float("w_coh", v["w_coh"], ge=0, le=1e6)
        self.w_goal = as_float("w_goal", v["w_goal"], ge=0, le=1e6)
        self.w_avoid = as_float("w_avoid", v["w_avoid"], ge=0, le=1e6)
        self.r_sep = as_float("r_sep", v["r_sep"], gt=0, le=1e3)
        self.r_avoid = as_float("r_avoid", v["r_avoid"], gt=0, le=1e3)
        self.look_ahead = as_float("look_ahead", v["look_ahead"], gt=0, le=1e3)
        self.ahead_angle = as_float("ahead_angle", v["ahead_angle"], gt=0, le=180)

    def terms(self, obs: FloatArray) -> dict[str, FloatArray]:
        """The four steering terms (N, 2) of a checked batch, before their weights."""
        du = self.params.d_u
        goal, offsets, visible = self._split(obs)
        q = offsets / du
        dist = np.hypot(q[..., 0], q[..., 1])
        close = visible & (dist < self.r_sep) & (dist > 0)
        safe = np.where(close, dist, 1.0)
        push = np.where(close, self.r_sep / safe - 1.0, 0.0) / safe  # |q̂|·(r/|q| − 1)/|q|
        separation = -np.einsum("nk,nkc->nc", push, q)
        count = visible.sum(axis=1)
        cohesion = q.sum(axis=1) / np.maximum(count, 1)[:, None]

        ranges, hit = self._hits(obs)
        r = ranges / du
        rays = self.ray_directions
        cos_goal = goal @ rays.T  # (N, L): cosine between G and each ray
        ahead = cos_goal >= math.cos(math.radians(self.ahead_angle))
        blocked: NDArray[np.bool_] = np.any(hit & ahead & (r < self.look_ahead), axis=1)
        free = r > self.look_ahead
        # A tie (two free rays as near G on either side: a wall square to G) goes to the
        # counter-clockwise one in every frame: a 1e-5 bonus by the sine from G to the ray.
        sin_goal = goal[:, :1] * rays[:, 1] - goal[:, 1:] * rays[:, 0]
        score = np.where(free, cos_goal + 1e-5 * sin_goal, -np.inf)
        best = np.where(free.any(axis=1), np.argmax(score, axis=1), np.argmax(r, axis=1))
        steer = np.where(blocked[:, None], rays[best], goal)

        near = hit & (r < self.r_avoid)
        safe_r = np.where(near, np.maximum(r, 1e-9), 1.0)
        weight = np.where(near, self.r_avoid / safe_r - 1.0, 0.0)
        avoidance = -(weight @ rays)
        return {
            "separation": separation,
            "cohesion": cohesion,
            "steer": steer,
            "avoidance": avoidance,
        }

    def controls(self, obs: FloatArray) -> FloatArray:
        """The weighted sum of the four terms (``terms``), w_sep·separation + w_coh·cohesion +
        w_goal·steer + w_avoid·avoidance, (N, 2), before the norm cap."""
        t = self.terms(obs)
        return (
            self.w_sep * t["separation"]
            + self.w_coh * t["cohesion"]
            + self.w_goal * t["steer"]
            + self.w_avoid * t["avoidance"]
        )
