"""Points as complex numbers, the neighbour frame, and the tie-breaking order.

Points are handled as complex numbers x + iy: a rotation is one multiply, and each of |z|
and arg z is one ufunc call. Every rule of the controller sees the neighbours in the frame
of its area direction (G, or f_max near an obstacle), built once per step by
``neighbor_frame``, and picks among them with ``pick_least``, which breaks near-ties by a
fixed order on directions so that no choice depends on the order of the neighbour slots.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]
ComplexArray = NDArray[np.complex128]

EPS = 1e-9
"""Lengths below this (times d_u) are zero: coincident points have no direction."""
TIE = 1e-5
"""Costs within this (times d_u) of the best are ties, broken by ``tie_key``. float32
observations of a rotated world differ by ~1e-7 d_u, well inside this."""
ANGLE_TIE = 1e-6
"""Angles within this (radians) are equal: float32 observations carry ~1e-7 of noise."""
TIE_CUT = 2.5
"""Where the tie-breaking order on directions wraps (radians from the reference direction)."""
SQRT3 = math.sqrt(3.0)


def as_complex(points: ArrayLike) -> ComplexArray:
    """(..., 2) real points -> (...) complex x + iy."""
    a = np.ascontiguousarray(points, dtype=np.float64)
    if a.shape[-1:] != (2,):
        raise ValueError(f"points must have a last axis of size 2, got shape {a.shape}")
    return a.view(np.complex128)[..., 0]


def as_points(z: ComplexArray) -> FloatArray:
    """(...) complex -> (..., 2) real points; a view of ``z`` when it is contiguous
    complex128 (callers pass fresh temporaries), else of a converted copy."""
    # A complex array already is its (x, y) pairs in memory: viewing it is exact and cheaper
    # than stacking .real and .imag.
    shape = np.shape(z)  # ascontiguousarray makes a 0-d input 1-d
    return np.ascontiguousarray(z, dtype=np.complex128).view(np.float64).reshape((*shape, 2))


def unit_or(z: ComplexArray, fallback: ComplexArray | complex, eps: float) -> ComplexArray:
    """The unit vector z / |z|, or ``fallback`` where |z| <= eps (a zero vector has no
    direction)."""
    length = np.abs(z)
    ok = length > eps
    if ok.all():  # the usual case: the same quotient, without the two selections
        return z / length
    return np.where(ok, z / np.where(ok, length, 1.0), fallback)


def unit_directions(z: ComplexArray) -> ComplexArray:
    """Complex directions scaled to length 1; the x axis where (nearly) zero."""
    return unit_or(z, 1.0 + 0j, 1e-12)


def as_neighbors(neighbors: ArrayLike, mask: ArrayLike) -> tuple[ComplexArray, BoolArray]:
    """Neighbours as (N, K) complex and the mask as (N, K) bool, from (N, K, 2) or (N, 2K)."""
    rel = np.asarray(neighbors, dtype=np.float64)
    if rel.ndim == 2:  # flat (N, 2K) as in the observation
        rel = rel.reshape(len(rel), -1, 2)
    visible = np.asarray(mask) > 0.5
    if rel.ndim != 3 or rel.shape[:2] != visible.shape or rel.shape[-1] != 2:
        raise ValueError(
            f"neighbors {rel.shape} and mask {visible.shape} do not match (N, K, 2)/(N, K)"
        )
    return as_complex(rel), visible


def tie_key(angle: FloatArray) -> FloatArray:
    """A fixed order on directions (signed angles from the reference direction), used only
    to break exact ties. Its one discontinuity is at a generic angle (``TIE_CUT``), not at
    0 or ±π where mirror-symmetric or lattice configurations put candidates, so float
    rounding never flips it; mirror pairs ±a (a < 143°) go to the clockwise one, -a."""
    a = angle - TIE_CUT
    # = np.mod(a, 2π) bit for bit (see mod_2pi): here -2π < a < 2π and a is never -0
    return a + np.where(a < 0, 2 * math.pi, 0.0)


def mod_2pi(a: FloatArray) -> FloatArray:
    """``np.mod(a, 2π)`` bit for bit, for |a| <= 2π (e.g. a difference of two angles).

    There fmod(a, 2π) is a itself, so numpy's remainder only adds 2π to a negative a and
    turns a zero result (a = -0, or a = 2π) into +0; written out, that is a few elementwise
    operations instead of a divmod per element.
    """
    two_pi = 2 * math.pi
    out = a + np.where(a < 0, two_pi, 0.0)  # a + 0.0 also turns -0 into +0, as np.mod does
    out[a == two_pi] = 0.0
    return out


def pick_least(
    cost: FloatArray, eligible: BoolArray, key: FloatArray, tol: float
) -> tuple[IntArray, BoolArray]:
    """Per row, the eligible slot of least cost; near-ties (within ``tol``) are broken by
    ``key``, the ``tie_key`` of the slots' angles (``NeighborFrame.tie_key``).

    Returns (slot index (N,), found (N,)). Rows with no eligible slot get found False (and
    the slot of least key). Breaking ties by a geometric key (not by slot order) keeps the
    policy invariant under permutations of the slots and equivariant under rotations.
    """
    c = np.where(eligible, cost, np.inf)
    # The least cost, read at its argmin: the same number as c.min(axis=1), and a row-wise
    # argmin over a short axis is cheaper than the min reduction. (The ndarray methods skip
    # the Python wrapper of np.argmin & co.)
    best = c[np.arange(len(c)), c.argmin(axis=1)]
    near = c <= (best + tol)[:, None]
    return np.where(near, key, np.inf).argmin(axis=1), np.isfinite(best)


class NeighborFrame(NamedTuple):
    """The visible robots seen in the frame whose x axis is a reference direction (G or
    f_max), one row per robot and one column per neighbour slot (N, K)."""

    positions: ComplexArray
    """Neighbour positions in that frame (robot at the origin)."""
    distance: FloatArray
    """|positions|."""
    angle: FloatArray
    """Signed angle from the reference direction, (-π, π], counter-clockwise > 0."""
    valid: BoolArray
    """Visible and not coincident with p_i (a coincident robot has no direction)."""
    tie_key: FloatArray
    """``tie_key(angle)``, shared by every ``pick_least`` in this frame."""

    def take(self, rows: IntArray) -> NeighborFrame:
        """The same frame for a subset of the robots."""
        return NeighborFrame(
            self.positions[rows],
            self.distance[rows],
            self.angle[rows],
            self.valid[rows],
            self.tie_key[rows],
        )


def neighbor_frame(
    neighbors: ComplexArray, visible: BoolArray, direction: ComplexArray, eps: float
) -> NeighborFrame:
    """The frame of ``direction`` (N,) unit complex: neighbours (N, K) rotated so that it is
    the x axis; slots closer than ``eps`` to p_i are not ``valid``."""
    positions = neighbors * np.conj(direction)[:, None]
    distance = np.abs(positions)
    angle = np.arctan2(positions.imag, positions.real)  # np.angle, without its Python wrapper
    return NeighborFrame(positions, distance, angle, visible & (distance > eps), tie_key(angle))
