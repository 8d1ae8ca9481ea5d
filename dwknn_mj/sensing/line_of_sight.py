"""The binary line-of-sight sensor of Gauci et al. (2014), analytically in the plane.

One ray per robot along its heading. What the backends report is the distance from the
robot's edge (its disc of radius ``r_s``) to the robot the ray meets FIRST, and ``inf``
where the first thing met is a wall or an obstacle (or nothing). A binary sensor of range
R reads ``distance < R``; with unlimited range (Gauci's simulations) it reads
``isfinite(distance)``. Reporting the distance rather than the bit lets the controller own
the range, as ARGoS configures a sensor in the controller's own block.

The ray is cast from the robot's centre with its own disc excluded, which is the same as
casting from the edge for every robot outside the disc; a neighbour that presses into the
body (a contact in the dynamic backend) reads 0 instead of being missed behind the origin.
Robots are discs, walls and obstacles axis-aligned boxes ``[cx, cy, half_x, half_y]``,
as in :mod:`dwknn_mj.geometry`. ``line_of_sight`` runs compiled (numba), O(N^2 + N B) per
step: 1e6 ray-disc tests at N = 1000, about a millisecond; ``line_of_sight_reference`` is
its readable numpy twin, the tests' oracle.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from ..geometry import ray_box, ray_disc


def line_of_sight_reference(pose: np.ndarray, body_radius: float, boxes: np.ndarray) -> np.ndarray:
    """(N,) distance from each robot's edge along its heading to the first robot hit,
    inf where a box comes first or nothing is hit. ``pose`` (N, 3) x, y, yaw."""
    n = len(pose)
    pos = pose[:, :2]
    dirs = np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])  # (N, 2)
    if n > 1:
        t = ray_disc(pos[:, None, :], dirs[:, None, :], pos[None, :, :], body_radius)  # (N, N)
        np.fill_diagonal(t, np.inf)  # own body excluded
        robot = t.min(axis=1)
    else:
        robot = np.full(n, np.inf)
    if len(boxes):
        wall = ray_box(pos[:, None, :], dirs[:, None, :], boxes[None, :, :]).min(axis=1)
    else:
        wall = np.full(n, np.inf)
    return np.where(robot < wall, np.maximum(robot - body_radius, 0.0), np.inf)


@njit
def _ray_box(ox, oy, ux, uy, bx, by, hx, hy):
    """Slab test of one ray against one box: the distance, inf where missed."""
    tn = -np.inf
    tf = np.inf
    for ax in range(2):
        o, u = (ox, ux) if ax == 0 else (oy, uy)
        lo, hi = (bx - hx, bx + hx) if ax == 0 else (by - hy, by + hy)
        if u == 0.0:
            if o < lo or o > hi:
                return np.inf
        else:
            t1 = (lo - o) / u
            t2 = (hi - o) / u
            if t1 > t2:
                t1, t2 = t2, t1
            tn = max(tn, t1)
            tf = min(tf, t2)
    if tn <= tf and tf >= 0:
        return tn if tn >= 0 else tf
    return np.inf


@njit
def _line_of_sight_kernel(x, y, yaw, radius, boxes):
    n = len(x)
    out = np.empty(n)
    r2 = radius * radius
    for i in range(n):
        ux = np.cos(yaw[i])
        uy = np.sin(yaw[i])
        best = np.inf
        for j in range(n):
            if j == i:
                continue
            fx = x[i] - x[j]
            fy = y[i] - y[j]
            b = fx * ux + fy * uy
            if b > 0.0 and fx * fx + fy * fy > r2:
                continue  # the disc lies behind the ray's origin
            c = fx * fx + fy * fy - r2
            disc = b * b - c
            if disc < 0.0:
                continue
            sq = np.sqrt(disc)
            t = -b - sq
            if t < 0.0:
                t = -b + sq  # origin inside the disc: its exit point, as ray_disc
            if 0.0 <= t < best:
                best = t
        wall = np.inf
        for k in range(len(boxes)):
            t = _ray_box(x[i], y[i], ux, uy, boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3])
            if t < wall:
                wall = t
        out[i] = max(best - radius, 0.0) if best < wall else np.inf
    return out


def line_of_sight(pose: np.ndarray, body_radius: float, boxes: np.ndarray) -> np.ndarray:
    """(N,) distance from each robot's edge along its heading to the first robot hit,
    inf where a box comes first or nothing is hit; compiled. ``pose`` (N, 3) x, y, yaw."""
    pose = np.asarray(pose, dtype=float)
    return _line_of_sight_kernel(np.ascontiguousarray(pose[:, 0]),
                                 np.ascontiguousarray(pose[:, 1]),
                                 np.ascontiguousarray(pose[:, 2]), float(body_radius),
                                 np.ascontiguousarray(boxes, dtype=float).reshape(-1, 4))
