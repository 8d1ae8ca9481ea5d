"""Compiled (numba) kernels of the controller and the metrics, not yet moved beside them.

The other stages' kernels live beside the stage they serve: cell lists and the slab test
in ``_geometry_kernels.py``, the RAB in ``sensing/_rab_kernels.py``, the backends in
``backends/_kinematic_kernels.py`` and ``backends/_dynamic_kernels.py``. What remains here
(SPH density, K selection, ground-truth density, link components and link metrics) moves
to the controller and metrics modules with their owners.

numba is a hard dependency: ``HAVE_NUMBA`` stays True and remains only for the callers
that still test it.
"""

from __future__ import annotations

import math

import numpy as np

from ._geometry_kernels import neighbours_csr, njit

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


@njit
def select_k(weights, ranges, sender, k):
    """Same contract as control.selection.select_k: per row, the columns of the K messages
    with the smallest (weight, range, sender id), -1 where fewer; O(M K) per row."""
    n, m = sender.shape
    out = np.full((n, k), -1, np.int64)
    for i in range(n):
        filled = 0
        for c in range(m):
            s = sender[i, c]
            if s < 0:
                continue
            w, d = weights[i, c], ranges[i, c]
            # Insert c into the sorted prefix out[i, :filled] (at most k kept).
            pos = filled
            while pos > 0:
                q = out[i, pos - 1]
                wq, dq, sq = weights[i, q], ranges[i, q], sender[i, q]
                if w < wq or (w == wq and (d < dq or (d == dq and s < sq))):
                    pos -= 1
                else:
                    break
            if pos >= k:
                continue
            last = min(filled, k - 1)
            for t in range(last, pos, -1):
                out[i, t] = out[i, t - 1]
            out[i, pos] = c
            if filled < k:
                filled += 1
    return out


@njit
def sph_density(ranges, sender, h):
    """Same as control.sph.sph_density with valid = sender >= 0; (N,)."""
    n, m = sender.shape
    sigma = 10.0 / (7.0 * math.pi * h * h)
    rho = np.zeros(n)
    for i in range(n):
        s = 0.0
        for c in range(m):
            if sender[i, c] < 0:
                continue
            q = abs(ranges[i, c]) / h
            a = max(2.0 - q, 0.0)
            b = max(1.0 - q, 0.0)
            s += 0.25 * a * a * a - b * b * b
        rho[i] = sigma * s
    return rho
