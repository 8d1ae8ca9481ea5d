"""Metrics (docs/model.md#6-metrics) on hand-built configurations."""

import math

import numpy as np
import pytest

from dwknn_mj import metrics
from dwknn_mj.control.sph import m4_kernel

H, D0, R_S = 0.75, 0.3, 0.085036758


def test_amde_and_awd_on_a_line_of_three():
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [0.8, 0.0]])
    links = np.array([[1], [0], [1]])  # links: 0-1 (0.3), 1-0 (0.3), 2-1 (0.5)
    assert metrics.amde(pos, links, D0) == pytest.approx((0 + 0 + 0.2) / 3)
    rho = metrics.true_density(pos, H)
    assert rho[1] == pytest.approx(m4_kernel(0.3, H) + m4_kernel(0.5, H))
    awd = (rho[1] * 0.3 + rho[0] * 0.3 + rho[1] * 0.5) / 3
    assert metrics.awd(pos, links, H) == pytest.approx(awd)
    assert metrics.fw(pos, links, H) == pytest.approx(1 - 1 / math.sqrt(awd + 1))


def test_no_links_gives_nan():
    pos = np.zeros((3, 2))
    links = np.full((3, 2), -1)
    assert math.isnan(metrics.amde(pos, links, D0)) and math.isnan(metrics.fw(pos, links, H))


def test_fag_compact_spread_and_linear_ramp():
    n = 16
    r_t = R_S * (math.sqrt(n) - 1)  # 0.2551
    assert metrics.fag(np.zeros((n, 2)), R_S) == 1.0
    ring = 5.0 * np.column_stack([np.cos(np.arange(n)), np.sin(np.arange(n))])
    assert metrics.fag(ring, R_S) == 0.0
    # All at distance c = r~ + 0.25 from the centroid: Ag = (R - c)/(R - r~) = 0.75.
    c = r_t + 0.25
    ang = 2 * np.pi * np.arange(n) / n
    pos = c * np.column_stack([np.cos(ang), np.sin(ang)])
    assert metrics.fag(pos, R_S) == pytest.approx(0.75)


def test_clusters_of_the_link_graph():
    links = np.array([[1], [0], [3], [2], [3], [-1]])
    count, largest = metrics.clusters(links)
    assert count == 3  # {0,1}, {2,3,4}, {5}
    assert largest == pytest.approx(3 / 6)
