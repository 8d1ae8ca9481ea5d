"""Metrics for every run and every controller, from ground truth (issue 10).

Columns, each (S+1,), row t from the poses sensed at step t:

``clusters``         clusters of robots whose centres lie within ``cfg.metrics.cluster_distance``
                     (default 0.22 m, bodies less than 5 cm apart) of each other, chained:
                     a robot within the distance of any member joins; a lone robot is a
                     cluster of one
``largest_cluster``  share of the robots in the largest of them (Gauci et al. 2014's
                     aggregation measure; 1 = one cluster)
``dispersion``       Gauci et al. 2014's second moment about the centroid,
                     sum_i |p_i - centroid|^2 / (4 r^2), r the body radius; it falls as
                     the swarm gathers (the tightest packing of N discs bounds it below)
``fag``              F_ag (docs/model.md#6-metrics), compactness around the centroid, 1 = compact
``mean_speed``       mean over robots of |measured forward speed| (``ground_speed``), m/s
``contacts``         body contacts the backend reported at that step (where it reports
                     them): dynamic, MuJoCo bumper contacts (robot-robot and robot-wall)
                     after the step; kinematic, overlaps its collision pass resolved

Clusters are found on a cell grid (cells one cluster distance wide, so only the 3 x 3
cells around a robot are searched), compiled with numba, never all pairs; the numpy
versions (``clusters_numpy``, ``fag``, ``dispersion``) are the readable definitions and
the test oracles.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .._geometry_kernels import cell_grid as _cell_grid
from .._jit import njit

COLUMNS = ("clusters", "largest_cluster", "dispersion", "fag", "mean_speed", "contacts")


# -- compiled: what a run uses ----------------------------------------------------------------
@njit
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit
def proximity_components(x, y, dist):
    """Components of the graph joining robots whose centres are within ``dist`` (<=):
    (count, size of the largest). Cell grid plus union-find."""
    n = len(x)
    if n == 0:
        return 0, 0
    # A hair wider than ``dist``, so that a pair at exactly ``dist`` never lands two cells
    # apart through rounding.
    cell = max(dist * (1.0 + 1e-9), 1e-9)
    ext = max(np.max(x) - np.min(x), np.max(y) - np.min(y))
    cell = max(cell, ext / 2048.0)  # keep the grid small when robots are spread far apart
    order, start, nx, ny, x0, y0 = _cell_grid(x, y, cell)
    d2 = dist * dist
    parent = np.arange(n)
    for i in range(n):
        cx = int((x[i] - x0) / cell)
        cy = int((y[i] - y0) / cell)
        for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
            for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                c = gy * nx + gx
                for s in range(start[c], start[c + 1]):
                    j = order[s]
                    if j <= i:
                        continue
                    dx = x[j] - x[i]
                    dy = y[j] - y[i]
                    if dx * dx + dy * dy <= d2:
                        a = _find(parent, i)
                        b = _find(parent, j)
                        if a != b:
                            parent[max(a, b)] = min(a, b)
    size = np.zeros(n, np.int64)
    count = 0
    for i in range(n):
        a = _find(parent, i)
        if size[a] == 0:
            count += 1
        size[a] += 1
    return count, np.max(size)


@njit
def cluster_series(xs, ys, dist):
    """:func:`proximity_components` at every step of (S+1, N) positions: (count, largest)."""
    steps = xs.shape[0]
    count = np.empty(steps, np.int64)
    largest = np.empty(steps, np.int64)
    for t in range(steps):
        count[t], largest[t] = proximity_components(xs[t], ys[t], dist)
    return count, largest


def generic_metrics(pose: np.ndarray, telemetry: dict[str, np.ndarray], cfg: Any
                    ) -> dict[str, np.ndarray]:
    """The generic columns for a run (see the module docstring); ``mean_speed`` and
    ``contacts`` only where ``ground_speed`` and ``contacts`` were recorded."""
    n = pose.shape[1]
    r = cfg.robot.body_radius
    count, largest = cluster_series(np.ascontiguousarray(pose[:, :, 0]),
                                    np.ascontiguousarray(pose[:, :, 1]),
                                    float(cfg.metrics.cluster_distance))
    xy = pose[:, :, :2]
    spread = xy - xy.mean(axis=1, keepdims=True)
    out = {"clusters": count, "largest_cluster": largest / max(n, 1),
           "dispersion": np.sum(spread * spread, axis=(1, 2)) / (4.0 * r * r),
           "fag": fag_series(pose, r)}
    if "ground_speed" in telemetry:
        out["mean_speed"] = np.mean(np.abs(telemetry["ground_speed"]), axis=1)
    if "contacts" in telemetry:
        out["contacts"] = np.asarray(telemetry["contacts"]).astype(np.int64)
    return out


def fag_series(pose: np.ndarray, body_radius: float) -> np.ndarray:
    """:func:`fag` at every step of ``pose`` (S+1, N, 3), vectorised; the same numbers."""
    n = pose.shape[1]
    xy = pose[:, :, :2]
    c = np.linalg.norm(xy - xy.mean(axis=1, keepdims=True), axis=2)
    r_t = body_radius * (np.sqrt(n) - 1.0)
    big_r = r_t + 1.0
    return np.mean(np.clip((big_r - c) / (big_r - r_t), 0.0, 1.0), axis=1)


# -- numpy: the definitions, as test oracles ---------------------------------------------------
def fag(pos: np.ndarray, body_radius: float) -> float:
    """F_ag = mean of Ag_i: 1 inside r~ = r_s (sqrt(N) - 1), falling linearly to 0 at
    R = r~ + 1 m, from the centroid; ``pos`` (N, 2)."""
    n = len(pos)
    c = np.linalg.norm(pos - pos.mean(axis=0), axis=1)
    r_t = body_radius * (np.sqrt(n) - 1.0)
    big_r = r_t + 1.0
    ag = np.clip((big_r - c) / (big_r - r_t), 0.0, 1.0)
    return float(np.mean(ag))


def dispersion(pos: np.ndarray, body_radius: float) -> float:
    """sum_i |p_i - centroid|^2 / (4 r^2) for ``pos`` (N, 2) (Gauci et al. 2014)."""
    d = pos - pos.mean(axis=0)
    return float(np.sum(d * d) / (4.0 * body_radius ** 2))


def clusters_numpy(pos: np.ndarray, dist: float) -> tuple[int, float]:
    """Components of the within-``dist`` graph of ``pos`` (N, 2) by k-d tree and scipy:
    (count, share of the robots in the largest)."""
    n = len(pos)
    pairs = cKDTree(pos).query_pairs(dist, output_type="ndarray")  # d <= dist
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    count, labels = connected_components(g, directed=False)
    return int(count), float(np.bincount(labels).max() / n)
