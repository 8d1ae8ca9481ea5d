"""The compiled kernels agree with the numpy reference implementations."""

import numpy as np
import pytest

from dwknn_mj import kernels, metrics
from dwknn_mj.config import RabParams
from dwknn_mj.geometry import arena_boxes, proximity
from dwknn_mj.sensing.rab import RabEmulator

R_S = 0.085036758
pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")


def crowd(n, seed, spread=1.5):
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        p = rng.uniform(-spread, spread, 2)
        if all(np.hypot(*(p - q)) >= 2 * R_S for q in pts):
            pts.append(p)
    return np.column_stack([pts, rng.uniform(-np.pi, np.pi, n)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rab_visibility_and_messages(seed):
    pose = crowd(60, seed)
    boxes = arena_boxes(10, 6, [[0.2, 0.1, 0.1, 0.6]])
    e = RabEmulator(RabParams(), R_S, boxes, seed)
    i, j = e.links_in_range(pose[:, :2])
    ni, nj = e.links_in_range_numpy(pose[:, :2])
    assert np.array_equal(i, ni) and np.array_equal(j, nj)
    assert len(i) > 200
    rng = np.random.default_rng(seed)
    p = len(i)
    args = (rng.random(p) < 0.1, rng.normal(0, 0.01, p), rng.uniform(0, np.pi, p),
            rng.uniform(0, 2 * np.pi, p))
    a = kernels.rab_messages(pose[:, 0].copy(), pose[:, 1].copy(), pose[:, 2].copy(), i, j,
                             *args, len(pose))
    b = RabEmulator._messages_numpy(pose, i, j, *args)
    assert np.array_equal(a[0], b[0])
    assert np.allclose(a[1], b[1], atol=1e-12) and np.allclose(a[2], b[2], atol=1e-12)


def test_proximity_rays():
    pose = crowd(80, 4, spread=1.0)
    pose[:5, :2] = [[4.9, 0], [-4.9, 1], [0, 2.9], [0.5, -2.9], [4.85, 2.85]]
    angles = np.radians(7.5 + 15 * np.arange(24))
    boxes = arena_boxes(10, 6)
    a = kernels.proximity_rays(pose[:, 0].copy(), pose[:, 1].copy(), pose[:, 2].copy(), angles,
                               R_S, 0.1, boxes)
    b = proximity(pose, angles, R_S, 0.1, boxes)
    assert np.array_equal(np.isinf(a), np.isinf(b))
    assert np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], atol=1e-12)
    assert np.isfinite(a).sum() > 100


def test_density_and_clusters():
    pose = crowd(70, 5)
    assert np.allclose(metrics.true_density(pose[:, :2], 0.75),
                       metrics.true_density_numpy(pose[:, :2], 0.75), atol=1e-12)
    rng = np.random.default_rng(0)
    links = rng.integers(-1, 70, (70, 2))
    links[links == np.arange(70)[:, None]] = -1
    links[:30] = -1
    assert metrics.clusters(links) == metrics.clusters_numpy(links)
    a, e = kernels.link_metrics(pose[:, 0].copy(), pose[:, 1].copy(), links.astype(np.int64), 0.75,
                                0.3)
    assert a == pytest.approx(metrics.awd(pose[:, :2], links, 0.75), rel=1e-12)
    assert e == pytest.approx(metrics.amde(pose[:, :2], links, 0.3), rel=1e-12)
    assert np.isnan(kernels.link_metrics(pose[:, 0].copy(), pose[:, 1].copy(),
                                         np.full((70, 2), -1, np.int64), 0.75, 0.3)[0])


def test_overlap_resolution_matches_numpy():
    from dwknn_mj.backends.kinematic import MAX_RESOLVE_ITERATIONS, OVERLAP_TOLERANCE
    from dwknn_mj.backends.kinematic import resolve_overlaps as resolve_numpy

    rng = np.random.default_rng(2)
    pos = rng.uniform(-0.8, 0.8, (60, 2))
    pos[:4] = [[4.99, 0.0], [-5.02, 0.3], [0.0, 3.0], [0.0, 0.0]]
    pos[4] = pos[3]  # coincident centres
    boxes = arena_boxes(10, 6, [[2.0, 2.0, 0.3, 0.3]])
    pos[5] = [2.0, 2.05]  # centre inside an obstacle
    ref, c_ref = resolve_numpy(pos, R_S, boxes)
    x, y = pos[:, 0].copy(), pos[:, 1].copy()
    c = kernels.resolve_overlaps(x, y, R_S, boxes, OVERLAP_TOLERANCE, MAX_RESOLVE_ITERATIONS)
    assert c == c_ref
    assert np.allclose(np.column_stack([x, y]), ref, atol=1e-12)
