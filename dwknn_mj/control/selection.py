"""Neighbour selection: DW-KNN (w = rho_j d_ij) and plain KNN (w = d_ij) (III-B,
docs/model.md#4-controller-dw-knn)."""

from __future__ import annotations

import numpy as np

from . import _dwknn_kernels


def dwknn_weights(ranges: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """w_ij = rho_j d_ij, (N, M)."""
    return rho * ranges


def select_k(weights: np.ndarray, ranges: np.ndarray, sender: np.ndarray, k: int
             ) -> np.ndarray:
    """Column indices (N, K) of the K messages with the smallest weight; -1 where fewer.

    Ties go to the smaller range, then the smaller sender id. Padding (sender -1) is never
    selected. Compiled (``_dwknn_kernels.select_k``); :func:`select_k_reference` is its
    numpy twin.
    """
    return _dwknn_kernels.select_k(np.ascontiguousarray(weights, dtype=float),
                                   np.ascontiguousarray(ranges, dtype=float),
                                   np.ascontiguousarray(sender, dtype=np.int64), int(k))


def select_k_reference(weights: np.ndarray, ranges: np.ndarray, sender: np.ndarray, k: int
                       ) -> np.ndarray:
    """Numpy reference of :func:`select_k` (a lexsort; the tests' oracle)."""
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
