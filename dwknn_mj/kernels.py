"""Compiled (numba) kernels of the metrics, not yet moved beside them.

The other stages' kernels live beside the stage they serve: cell lists and the slab test
in ``_geometry_kernels.py``, the RAB in ``sensing/_rab_kernels.py``, the backends in
``backends/_kinematic_kernels.py`` and ``backends/_dynamic_kernels.py``, DW-KNN's in
``control/_dwknn_kernels.py``. What remains here (ground-truth density, link components
and link metrics) moves beside the metrics with their owner.

numba is a hard dependency: ``HAVE_NUMBA`` stays True and remains only for the callers
that still test it.
"""

from __future__ import annotations

import math

import numpy as np

from ._geometry_kernels import neighbours_csr
from ._jit import njit

HAVE_NUMBA = True


@njit
def true_density(x, y, h):
    """SPH density from true distances to all robots within 2h (M4 kernel); (N,)."""
    indptr, idx, dist = neighbours_csr(x, y, 2 * h, False)
    n = len(x)
    sigma = 10.0 / (7.0 * math.pi * h * h)
    rho = np.zeros(n)
    for i in range(n):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            q = dist[p] / h
            if q < 1.0:
                s += 0.25 * (2.0 - q) ** 3 - (1.0 - q) ** 3
            elif q < 2.0:
                s += 0.25 * (2.0 - q) ** 3
        rho[i] = sigma * s
    return rho


@njit
def link_components(links):
    """Connected components of the undirected graph of selected links (N, K), -1 ignored:
    (count, size of the largest)."""
    n = links.shape[0]
    parent = np.arange(n)
    for i in range(n):
        for kk in range(links.shape[1]):
            j = links[i, kk]
            if j < 0:
                continue
            a = i
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            b = j
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a != b:
                parent[max(a, b)] = min(a, b)
    size = np.zeros(n, np.int64)
    count = 0
    for i in range(n):
        a = i
        while parent[a] != a:
            a = parent[a]
        if size[a] == 0:
            count += 1
        size[a] += 1
    return count, np.max(size) if n else 0


@njit
def link_metrics(x, y, links, h, d0):
    """(AWD, AMDE) over the selected links (N, K), -1 ignored; NaN when there is none.
    Same definitions as metrics.awd and metrics.amde (true densities, true distances)."""
    rho = true_density(x, y, h)
    s_w = 0.0
    s_e = 0.0
    count = 0
    for i in range(links.shape[0]):
        for kk in range(links.shape[1]):
            j = links[i, kk]
            if j < 0:
                continue
            d = math.sqrt((x[j] - x[i]) ** 2 + (y[j] - y[i]) ** 2)
            s_w += rho[j] * d
            s_e += abs(d - d0)
            count += 1
    if count == 0:
        return np.nan, np.nan
    return s_w / count, s_e / count
