"""ALGORITHM-1 (paper §3): the target p_ti of a robot from its two chosen neighbours."""

from __future__ import annotations

import numpy as np

from baselines.lee_chong.geometry import EPS, SQRT3, ComplexArray, unit_or


def phi_interaction(
    p_s1: ComplexArray,
    p_s2: ComplexArray,
    p_i: ComplexArray | complex,
    d_u: float,
    fallback: ComplexArray | complex,
) -> ComplexArray:
    """ALGORITHM-1: the target p_ti of a robot at p_i with neighbours p_s1, p_s2 (complex
    points x + iy, any common frame, broadcast together).

    p_ti = centroid(p_i, p_s1, p_s2) + (d_u/√3)·n̂, n̂ the unit normal to the line p_s1p_s2.
    The paper's lines 3–4 take n̂ at angle φ + π/2, φ the angle of the line, which leaves the
    side of the line open (a line has two normals, and φ of an undirected line depends on the
    robot's axes). We take the normal **on p_i's side** of the line: it is the only choice
    that does not depend on the frame and makes the equilateral configuration a fixed point
    (centroid + circumradius d_u/√3 = apex). For fixed neighbours the fixed point is the
    apex at height (√3/2)·d_u over the midpoint of p_s1p_s2: an isosceles triangle (§3).

    Degenerate input stays finite: when p_i lies on the line we take the paper's literal
    normal (the direction p_s1→p_s2 turned by +π/2); when p_s1 = p_s2 the normal is the
    direction from them to p_i, and when all three coincide it is ``fallback`` (a unit
    direction; the policy passes the x axis of its area frame, G or f_max).
    """
    eps = EPS * d_u
    edge = p_s2 - p_s1
    normal = 1j * edge  # the paper's φ + π/2: the line direction p_s1→p_s2 turned ccw
    midpoint = 0.5 * (p_s1 + p_s2)
    away = p_i - midpoint
    normal = np.where((away * np.conj(normal)).real < 0, -normal, normal)  # toward p_i
    length = np.abs(edge)
    ok = length > eps
    if ok.all():  # the usual case: no coincident neighbours, so no fallback direction needed
        unit_normal = normal / length
    else:
        unit_normal = np.where(ok, normal / np.where(ok, length, 1.0), unit_or(away, fallback, eps))
    return (p_i + p_s1 + p_s2) / 3.0 + (d_u / SQRT3) * unit_normal
