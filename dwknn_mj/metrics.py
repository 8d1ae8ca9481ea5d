"""Swarm metrics (docs/model.md#6-metrics), from ground truth poses and the links the robots chose.

All functions take true positions (N, 2) and selected links (N, K) (sender ids, -1 where
fewer than K were heard) for one step; :func:`timeseries` maps them over a whole run.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from . import kernels
from .control.sph import m4_kernel
from .geometry import pairs_within

COLUMNS = ("step", "fw", "fag", "amde", "clusters", "largest_cluster")


def true_density(pos: np.ndarray, h: float) -> np.ndarray:
    """rho*_i: the SPH density from true distances to every robot within 2h; (N,)."""
    if kernels.HAVE_NUMBA:
        return kernels.true_density(np.ascontiguousarray(pos[:, 0]),
                                    np.ascontiguousarray(pos[:, 1]), h)
    return true_density_numpy(pos, h)


def true_density_numpy(pos: np.ndarray, h: float) -> np.ndarray:
    """Reference implementation of :func:`true_density`."""
    rho = np.zeros(len(pos))
    pairs = pairs_within(pos, 2 * h)
    if len(pairs):
        w = m4_kernel(np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1), h)
        np.add.at(rho, pairs[:, 0], w)
        np.add.at(rho, pairs[:, 1], w)
    return rho


def _link_pairs(links: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i, kk = np.nonzero(links >= 0)
    return i, links[i, kk]


def awd(pos: np.ndarray, links: np.ndarray, h: float) -> float:
    """Average weighted distance (1/L) sum rho*_j d*_ij over selected links; NaN if none."""
    i, j = _link_pairs(links)
    if len(i) == 0:
        return float("nan")
    rho = true_density(pos, h)
    d = np.linalg.norm(pos[j] - pos[i], axis=1)
    return float(np.mean(rho[j] * d))


def fw(pos: np.ndarray, links: np.ndarray, h: float) -> float:
    """F_w = 1 - 1 / sqrt(AWD + 1)."""
    return float(1.0 - 1.0 / np.sqrt(awd(pos, links, h) + 1.0))


def amde(pos: np.ndarray, links: np.ndarray, d0: float) -> float:
    """(1/L) sum |d*_ij - d0| over selected links; NaN if none."""
    i, j = _link_pairs(links)
    if len(i) == 0:
        return float("nan")
    return float(np.mean(np.abs(np.linalg.norm(pos[j] - pos[i], axis=1) - d0)))


def fag(pos: np.ndarray, body_radius: float) -> float:
    """F_ag = mean of Ag_i: 1 inside r~ = r_s (sqrt(N) - 1), falling linearly to 0 at
    R = r~ + 1 m, from the centroid."""
    n = len(pos)
    c = np.linalg.norm(pos - pos.mean(axis=0), axis=1)
    r_t = body_radius * (np.sqrt(n) - 1.0)
    big_r = r_t + 1.0
    ag = np.clip((big_r - c) / (big_r - r_t), 0.0, 1.0)
    return float(np.mean(ag))


def clusters(links: np.ndarray) -> tuple[int, float]:
    """Connected components of the undirected selected-links graph: (count, share of the
    robots in the largest). A robot with no link is a cluster of its own."""
    n = len(links)
    if kernels.HAVE_NUMBA:
        count, largest = kernels.link_components(np.ascontiguousarray(links, dtype=np.int64))
        return int(count), float(largest / n)
    return clusters_numpy(links)


def clusters_numpy(links: np.ndarray) -> tuple[int, float]:
    """Reference implementation of :func:`clusters` (scipy connected components)."""
    n = len(links)
    i, j = _link_pairs(links)
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    count, labels = connected_components(g, directed=True, connection="weak")
    return int(count), float(np.bincount(labels).max() / n)


def step_metrics(pos: np.ndarray, links: np.ndarray, h: float, d0: float, body_radius: float
                 ) -> tuple[float, float, float, int, float]:
    """(fw, fag, amde, clusters, largest_cluster) for one step."""
    c, largest = clusters(links)
    if kernels.HAVE_NUMBA:  # one pass for AWD and AMDE (the per-step cost of the metrics)
        a, e = kernels.link_metrics(np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]),
                                    np.ascontiguousarray(links, dtype=np.int64), h, d0)
        return float(1.0 - 1.0 / np.sqrt(a + 1.0)), fag(pos, body_radius), float(e), c, largest
    return fw(pos, links, h), fag(pos, body_radius), amde(pos, links, d0), c, largest


def link_timeseries(pose: np.ndarray, links: np.ndarray, h: float, d0: float,
                    body_radius: float) -> dict[str, np.ndarray]:
    """DW-KNN's metrics for every step: ``pose`` (S+1, N, 3), ``links`` (S+1, N, K)."""
    rows = [step_metrics(pose[t, :, :2], links[t], h, d0, body_radius)
            for t in range(len(pose))]
    arr = np.array(rows, dtype=float).reshape(-1, 5)
    return {"step": np.arange(len(pose)), "fw": arr[:, 0], "fag": arr[:, 1], "amde": arr[:, 2],
            "clusters": arr[:, 3].astype(int), "largest_cluster": arr[:, 4]}


def timeseries(pose: np.ndarray, telemetry: dict[str, np.ndarray], cfg) -> dict[str, np.ndarray]:
    """Every metric column for a run: ``pose`` (S+1, N, 3) and the recorded telemetry."""
    r = cfg.robot.body_radius
    if "links" in telemetry:
        return link_timeseries(pose, telemetry["links"], getattr(cfg.controller, "h", 0.75),
                               getattr(cfg.controller, "d0", 0.30), r)
    return {"step": np.arange(len(pose)),
            "fag": np.array([fag(pose[t, :, :2], r) for t in range(len(pose))])}
