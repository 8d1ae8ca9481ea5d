"""Neighbour selection: DW-KNN (w = rho_j d_ij) and plain KNN (w = d_ij) (SPEC 4, step 3)."""

from __future__ import annotations

import numpy as np

from .. import kernels


def dwknn_weights(ranges: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """w_ij = rho_j d_ij, (N, M)."""
    return rho * ranges


def select_k(weights: np.ndarray, ranges: np.ndarray, sender: np.ndarray, k: int
             ) -> np.ndarray:
    """Column indices (N, K) of the K messages with the smallest weight; -1 where fewer.

    Ties go to the smaller range, then the smaller sender id. Padding (sender -1) is never
    selected. (A compiled version with the same contract runs when numba is present.)
    """
    if kernels.HAVE_NUMBA:
        return kernels.select_k(np.ascontiguousarray(weights, dtype=float),
                                np.ascontiguousarray(ranges, dtype=float),
                                np.ascontiguousarray(sender, dtype=np.int64), int(k))
    return select_k_numpy(weights, ranges, sender, k)


def select_k_numpy(weights: np.ndarray, ranges: np.ndarray, sender: np.ndarray, k: int
                   ) -> np.ndarray:
    """Reference implementation of :func:`select_k` (a lexsort)."""
    n, m = sender.shape
    out = np.full((n, k), -1, dtype=np.intp)
    if m == 0:
        return out
    valid = sender >= 0
    w = np.where(valid, weights, np.inf)
    d = np.where(valid, ranges, np.inf)
    s = np.where(valid, sender, np.iinfo(np.intp).max)
    order = np.lexsort((s, d, w), axis=-1)[:, :k]  # last key is primary
    taken = np.take_along_axis(valid, order, axis=1)
    kk = order.shape[1]
    out[:, :kk] = np.where(taken, order, -1)
    return out
