"""Planar geometry shared by the kinematic backend, the RAB emulator and the metrics.

Robots are discs of radius ``r_s`` (upright cylinders seen from above); walls and
obstacles are axis-aligned boxes ``[cx, cy, half_x, half_y]``. Neighbour search uses a
k-d tree (``scipy.spatial.cKDTree``), so every function here costs O(N log N) plus the
number of close pairs, never O(N^2). These numpy versions are the readable reference; the
per-step hot paths run their compiled twins (``_geometry_kernels.py``, the RAB's and the
backends' ``_*_kernels.py``), which tests/test_kernels.py checks against them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

WALL_THICKNESS = 0.05  # m, as in models/arena.xml
WALL_HEIGHT = 0.30  # m


def arena_boxes(width: float, height: float, obstacles: list[list[float]] | None = None
                ) -> np.ndarray:
    """Boxes (B, 4) as [cx, cy, half_x, half_y]: the four walls, then the obstacles."""
    t = WALL_THICKNESS
    w2, h2 = width / 2, height / 2
    walls = [
        [w2 + t / 2, 0.0, t / 2, h2 + t],  # east
        [-w2 - t / 2, 0.0, t / 2, h2 + t],  # west
        [0.0, h2 + t / 2, w2 + t, t / 2],  # north
        [0.0, -h2 - t / 2, w2 + t, t / 2],  # south
    ]
    walls.extend(list(map(float, ob)) for ob in (obstacles or []))
    return np.asarray(walls, dtype=float).reshape(-1, 4)


def pairs_within(pos: np.ndarray, r: float) -> np.ndarray:
    """Unordered index pairs (P, 2), i < j, with centre distance < r. ``pos`` is (N, 2)."""
    if len(pos) < 2:
        return np.empty((0, 2), dtype=np.intp)
    tree = cKDTree(pos)
    pairs = tree.query_pairs(r, output_type="ndarray")
    if len(pairs) == 0:
        return pairs.reshape(0, 2).astype(np.intp)
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    return pairs[d < r].astype(np.intp)  # query_pairs is "<=": make it strict


def ray_disc(origins: np.ndarray, dirs: np.ndarray, centres: np.ndarray, radius: float
             ) -> np.ndarray:
    """Distance along unit rays to a disc's boundary, inf where missed.

    Shapes broadcast: ``origins`` and ``dirs`` (..., 2), ``centres`` (..., 2). As in
    MuJoCo's ray cast, an origin inside the disc reports the exit point.
    """
    f = origins - centres
    b = np.sum(f * dirs, axis=-1)
    c = np.sum(f * f, axis=-1) - radius * radius
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    t0 = -b - sq
    t1 = -b + sq
    t = np.where(t0 >= 0, t0, t1)
    return np.where((disc >= 0) & (t >= 0), t, np.inf)


def ray_box(origins: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distance along unit rays to axis-aligned boxes (slab test), inf where missed.

    ``origins``/``dirs`` (..., 2) broadcast against ``boxes`` (..., 4).
    """
    lo = boxes[..., :2] - boxes[..., 2:]
    hi = boxes[..., :2] + boxes[..., 2:]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t1 = (lo - origins) * inv
        t2 = (hi - origins) * inv
    # A ray parallel to a slab: inside the slab it never exits (-inf, inf); outside, miss.
    par = dirs == 0
    inside = (origins >= lo) & (origins <= hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    tn = np.max(tmin, axis=-1)
    tf = np.min(tmax, axis=-1)
    hit = (tn <= tf) & (tf >= 0)
    t = np.where(tn >= 0, tn, tf)
    return np.where(hit, t, np.inf)


def proximity(pose: np.ndarray, angles: np.ndarray, body_radius: float, max_range: float,
              boxes: np.ndarray) -> np.ndarray:
    """Analytic proximity readings (N, R): distance from the body surface to the first
    obstacle along each ring ray, inf where nothing lies within ``max_range``.

    ``pose`` (N, 3) as x, y, yaw; ``angles`` (R,) in the robot frame.
    """
    n = len(pose)
    pos = pose[:, :2]
    a = pose[:, 2:3] + angles[None, :]  # (N, R)
    dirs = np.stack([np.cos(a), np.sin(a)], axis=-1)  # (N, R, 2)
    origins = pos[:, None, :] + body_radius * dirs
    out = np.full((n, len(angles)), np.inf)

    # Other robots: only discs whose centres are within reach of the ring.
    pairs = pairs_within(pos, 2 * body_radius + max_range)
    if len(pairs):
        i = np.concatenate([pairs[:, 0], pairs[:, 1]])
        j = np.concatenate([pairs[:, 1], pairs[:, 0]])
        t = ray_disc(origins[i], dirs[i], pos[j][:, None, :], body_radius)  # (2P, R)
        np.minimum.at(out, i, t)

    # Walls and obstacles: only robots close to a box.
    if len(boxes):
        gap = np.abs(pos[:, None, :] - boxes[None, :, :2]) - boxes[None, :, 2:]
        dist = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)  # (N, B)
        ri, bi = np.nonzero(dist < body_radius + max_range)
        if len(ri):
            t = ray_box(origins[ri], dirs[ri], boxes[bi][:, None, :])  # (M, R)
            np.minimum.at(out, ri, t)

    out[out >= max_range] = np.inf
    return out


def segments_blocked(ia: np.ndarray, ib: np.ndarray, pos: np.ndarray, radius: float,
                     boxes: np.ndarray, blockers: np.ndarray) -> np.ndarray:
    """Whether each segment between robot centres ``ia`` -> ``ib`` (P,) crosses another
    robot's disc or a box; (P,) bool.

    ``blockers`` (P, M) lists candidate disc indices for each segment (-1 pads), e.g. the
    neighbours of ``ia``. A disc blocks when its centre projects inside the segment and lies
    closer than ``radius`` to it. (A disc whose centre projects beyond an end would have to
    overlap that end's own disc to reach the segment: bodies do not overlap.)
    """
    p = len(ia)
    if p == 0:
        return np.zeros(0, dtype=bool)
    x, y = pos[:, 0], pos[:, 1]
    ax, ay = x[ia], y[ia]
    sx, sy = x[ib] - ax, y[ib] - ay
    length = np.sqrt(sx * sx + sy * sy)
    inv = 1.0 / np.maximum(length, 1e-12)
    ux, uy = sx * inv, sy * inv
    blocked = np.zeros(p, dtype=bool)
    if blockers.shape[1]:
        k = blockers
        rx = x[k] - ax[:, None]
        ry = y[k] - ay[:, None]
        proj = rx * ux[:, None] + ry * uy[:, None]
        perp = rx * uy[:, None] - ry * ux[:, None]
        hit = (np.abs(perp) < radius) & (proj > 0) & (proj < length[:, None])
        hit &= (k >= 0) & (k != ib[:, None]) & (k != ia[:, None])
        blocked = hit.any(axis=1)
    if len(boxes):
        t = ray_box(np.column_stack([ax, ay])[:, None, :], np.column_stack([ux, uy])[:, None, :],
                    boxes[None, :, :])  # (P, B)
        blocked |= np.any(t < length[:, None], axis=1)
    return blocked


def neighbour_table(pos: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directed pairs within ``r`` (strict), sorted by (i, j), and a padded table.

    Returns ``(i, j, table)`` where ``i``, ``j`` (P,) list every ordered pair and
    ``table`` (N, M) holds, row by row, the neighbours of each robot (-1 pads).
    """
    n = len(pos)
    pairs = pairs_within(pos, r)
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    counts = np.bincount(i, minlength=n)
    m = int(counts.max()) if n and len(i) else 0
    table = np.full((n, m), -1, dtype=np.intp)
    if len(i):
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        col = np.arange(len(i)) - starts[i]
        table[i, col] = j
    return i, j, table


def clear_of_boxes(pos: np.ndarray, radius: float, boxes: np.ndarray) -> np.ndarray:
    """Signed gap (N, B) between each disc and each box (negative: overlap)."""
    gap = np.abs(pos[:, None, :] - boxes[None, :, :2]) - boxes[None, :, 2:]
    outside = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
    inside = np.minimum(np.max(gap, axis=-1), 0.0)
    return outside + inside - radius
