"""Compiled DW-KNN kernels: neighbour selection and the SPH density, one pass per row.

Same contracts as the numpy references ``selection.select_k_reference`` and
``sph.sph_density_reference`` (tests/test_kernels.py checks that they agree, ties included).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit


@njit
def select_k(weights, ranges, sender, k):
    """Per row, the columns of the K messages with the smallest (weight, range, sender id),
    -1 where fewer; O(M K) per row."""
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
def sph_density(ranges, valid, h):
    """rho_i = sum_j W(d_ij, h) over the valid messages of row i; (N,)."""
    n, m = ranges.shape
    sigma = 10.0 / (7.0 * math.pi * h * h)
    rho = np.zeros(n)
    for i in range(n):
        s = 0.0
        for c in range(m):
            if not valid[i, c]:
                continue
            q = abs(ranges[i, c]) / h
            a = max(2.0 - q, 0.0)
            b = max(1.0 - q, 0.0)
            s += 0.25 * a * a * a - b * b * b
        rho[i] = sigma * s
    return rho
