"""A permutation-invariant, mask-aware features extractor for the flocking observation.

A robot sees its K nearest robots as K (x, y) slots, nearest first, with a mask, plus the
goal direction and L lidar ranges (``swarm_env.params.ObservationLayout``). An MLP over the
flat vector ties each weight to a slot rank and cannot be used with another K. This
extractor reads the observation through its layout instead:

- each occupied slot becomes a token ``phi(x/SB, y/SB, r/SB)`` (r the distance);
- the robot's own token ``psi(G, lidar/SB)`` attends over the neighbour tokens, twice (the
  second round sees the first's result, see ``NeighborAttentionExtractor``), and a masked
  mean of the tokens is taken beside it (attention and DeepSets pooling);
- a learned "null" token is always present, so a robot that sees no one still gets a
  defined output (attention over an empty set is undefined).

Masked (empty) slots are excluded as keys and from the mean, so their content changes
nothing, and any permutation of the slots (with their mask) gives the same features. The
weights do not depend on K or N: the same model runs for any number of robots, and at any
K up to the one it was trained with once the observation is padded with empty slots
(``pad_observations``).

Chosen in the training config with ``policy = "attention"`` (``"mlp"`` is SB3's MlpPolicy
on the flat vector); its sizes are the ``[attention]`` table (``training.runs.config``).
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from swarm_env.params import ObservationLayout


def _mlp(n_in: int, width: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())


def _attend(
    query: torch.Tensor, keys: torch.Tensor, values: torch.Tensor, bias: torch.Tensor, n_heads: int
) -> torch.Tensor:
    """Multi-head scaled dot-product attention of one query per row: (B, E) over (B, T, E);
    ``bias`` (B, T) is 0 where a token counts and -inf where it is masked."""
    b, t, e = keys.shape
    d = e // n_heads
    q = query.view(b, n_heads, 1, d)
    k = keys.view(b, t, n_heads, d).transpose(1, 2)
    v = values.view(b, t, n_heads, d).transpose(1, 2)
    weights = (q @ k.transpose(-1, -2)) * d**-0.5 + bias.view(b, 1, 1, t)
    return (weights.softmax(dim=-1) @ v).reshape(b, e)


class NeighborAttentionExtractor(BaseFeaturesExtractor):
    """SB3 features extractor: neighbour slots as a set, lidar and goal as the robot's token.

    Two rounds of attention pooling: the robot's token (goal and lidar) attends over the
    neighbour tokens, giving a context c1 (attention over a learned function of position
    and distance can single out, e.g., the nearest robot); every token is then re-encoded
    with c1 and attended again by a query made of the robot's token and c1, giving c2 (so a
    second neighbour can be chosen relative to the first, as the paper's triangle rule
    chooses s2 relative to s1). The features are [own token, c1, c2, masked mean of the
    tokens]. The cost is linear in K (no attention among all pairs of slots).

    Args:
        observation_space: the per-robot ``Box`` of size ``2 + 3K + L``.
        n_neighbors: K, the neighbour slots of the observation.
        n_lidar_rays: L, the lidar rays.
        scale: lengths are divided by this (the sensing radius SB), so inputs are O(1).
        embed_dim: token width E; the features are ``4E`` wide.
        n_heads: attention heads (must divide ``embed_dim``).
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        n_neighbors: int,
        n_lidar_rays: int,
        scale: float,
        embed_dim: int = 64,
        n_heads: int = 4,
    ) -> None:
        layout = ObservationLayout(n_neighbors, n_lidar_rays)
        size = layout.size
        shape = tuple(observation_space.shape or ())
        if shape != (size,):
            raise ValueError(
                f"NeighborAttentionExtractor: observations of shape {shape} do not match "
                f"n_neighbors={n_neighbors}, n_lidar_rays={n_lidar_rays} (size {size})"
            )
        if embed_dim % n_heads:
            raise ValueError(f"embed_dim={embed_dim} must be a multiple of n_heads={n_heads}")
        if not scale > 0:
            raise ValueError(f"scale must be > 0, got {scale}")
        super().__init__(observation_space, features_dim=4 * embed_dim)
        self.n_neighbors = n_neighbors
        self.n_lidar_rays = n_lidar_rays
        self.layout = layout
        self.n_heads = n_heads
        self.scale = float(scale)
        e = embed_dim
        self.slot_encoder = _mlp(3, e)
        self.ego_encoder = _mlp(2 + n_lidar_rays, e)
        self.null_token = nn.Parameter(torch.zeros(1, 1, e))
        self.query1 = nn.Linear(e, e)
        self.keys_values1 = nn.Linear(e, 2 * e)
        self.reencode = nn.Sequential(nn.Linear(2 * e, e), nn.ReLU())
        self.query2 = nn.Linear(2 * e, e)
        self.keys_values2 = nn.Linear(e, 2 * e)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """The (batch, 4E) features [own token, c1, c2, masked mean of the tokens] of a batch
        of observations."""
        k, at = self.n_neighbors, self.layout
        batch = observations.shape[0]
        goal = observations[:, at.goal]
        slots = observations[:, at.neighbors].reshape(batch, k, 2) / self.scale
        occupied = observations[:, at.neighbor_mask] > 0.5
        lidar = observations[:, at.lidar] / self.scale
        # Replace the empty slots' content by zeros: they are masked out below, and this keeps
        # whatever an empty slot holds (even NaN, which a product by 0 would keep) out of the
        # arithmetic altogether.
        slots = torch.where(occupied.unsqueeze(-1), slots, torch.zeros_like(slots))
        radius = torch.linalg.vector_norm(slots, dim=-1, keepdim=True)
        tokens = self.slot_encoder(torch.cat([slots, radius], dim=-1))
        tokens = torch.cat([self.null_token.expand(batch, 1, -1), tokens], dim=1)
        keep = torch.cat([occupied.new_ones(batch, 1), occupied], dim=1)
        bias = torch.zeros(keep.shape, dtype=tokens.dtype).masked_fill(~keep, float("-inf"))
        ego = self.ego_encoder(torch.cat([goal, lidar], dim=-1))
        keys, values = self.keys_values1(tokens).chunk(2, dim=-1)
        c1 = _attend(self.query1(ego), keys, values, bias, self.n_heads)
        tokens2 = self.reencode(torch.cat([tokens, c1.unsqueeze(1).expand_as(tokens)], dim=-1))
        keys, values = self.keys_values2(tokens2).chunk(2, dim=-1)
        c2 = _attend(self.query2(torch.cat([ego, c1], dim=-1)), keys, values, bias, self.n_heads)
        weight = keep.unsqueeze(-1).to(tokens.dtype)
        mean = (tokens2 * weight).sum(dim=1) / weight.sum(dim=1)
        return torch.cat([ego, c1, c2, mean], dim=-1)


def pad_observations(
    batch: np.ndarray, n_neighbors: int, n_lidar_rays: int, to_neighbors: int
) -> np.ndarray:
    """(B, 2 + 3K + L) observations with K slots -> (B, 2 + 3K' + L) with K' >= K slots,
    the new slots empty (zero position, mask 0), for a model trained with K' slots."""
    k, at = n_neighbors, ObservationLayout(n_neighbors, n_lidar_rays)
    if to_neighbors < k:
        raise ValueError(
            f"cannot pad {k} neighbour slots down to {to_neighbors}: a model trained with "
            f"K={to_neighbors} slots sees fewer neighbours; run the env with "
            f"n_neighbors <= {to_neighbors}"
        )
    b = batch.shape[0]
    if batch.shape[1] != at.size:
        raise ValueError(
            f"observations of width {batch.shape[1]} do not match K={k}, L={n_lidar_rays}"
        )
    extra = to_neighbors - k
    if extra == 0:
        return batch
    zeros2, zeros1 = np.zeros((b, 2 * extra), batch.dtype), np.zeros((b, extra), batch.dtype)
    return np.concatenate(
        [
            batch[:, at.goal],
            batch[:, at.neighbors],
            zeros2,
            batch[:, at.neighbor_mask],
            zeros1,
            batch[:, at.lidar],
        ],
        axis=1,
    )
