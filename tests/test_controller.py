"""Controller maths against values worked by hand (docs/model.md#4-controller-dw-knn)."""

import math

import numpy as np
import pytest

from dwknn_mj.config import RobotParams
from dwknn_mj.control import DWKNNController, DWKNNParams, Observation
from dwknn_mj.control.links import link_vector, repulsion_vector
from dwknn_mj.control.motion import wheel_speeds
from dwknn_mj.control.selection import dwknn_weights, select_k
from dwknn_mj.control.sph import m4_kernel, sph_density
from dwknn_mj.sensing.payload import encode
from dwknn_mj.sensing.rab import Messages

H = 0.75
SIGMA = 10 / (7 * math.pi * H * H)  # 0.808406...


def test_kernel_sigma_and_values_by_hand():
    assert SIGMA == pytest.approx(0.8084061, rel=1e-6)
    # q = 0: 1/4 * 8 - 1 = 1;  q = 0.5: 1/4 * 1.5^3 - 0.5^3 = 0.71875
    # q = 1: 1/4;  q = 1.5: 1/4 * 0.5^3 = 0.03125;  q = 2 and beyond: 0
    d = np.array([0.0, 0.375, 0.75, 1.125, 1.5, 2.0])
    expect = SIGMA * np.array([1.0, 0.71875, 0.25, 0.03125, 0.0, 0.0])
    assert np.allclose(m4_kernel(d, H), expect, rtol=1e-12)


def test_kernel_integrates_to_one_over_the_plane():
    r = np.linspace(0, 2 * H, 20001)
    integral = np.trapezoid(2 * np.pi * r * m4_kernel(r, H), r)
    assert integral == pytest.approx(1.0, rel=1e-4)


def test_density_sums_received_messages_only():
    ranges = np.array([[0.375, 0.75, 9.0]])
    valid = np.array([[True, True, False]])
    assert sph_density(ranges, valid, H)[0] == pytest.approx(SIGMA * (0.71875 + 0.25))


def test_density_reorders_plain_knn():
    # Robot 0 hears three robots. By distance the nearest two are 1 and 2; but robot 1
    # sits in a crowd (rho 3.0), so DW-KNN weights are 0.4*3.0 = 1.2, 0.5*1.0 = 0.5,
    # 0.6*1.0 = 0.6: it picks 2 and 3.
    ranges = np.array([[0.4, 0.5, 0.6]])
    sender = np.array([[1, 2, 3]])
    rho = np.array([[3.0, 1.0, 1.0]])
    knn = select_k(ranges, ranges, sender, 2)
    dw = select_k(dwknn_weights(ranges, rho), ranges, sender, 2)
    assert sender[0, knn[0]].tolist() == [1, 2]
    assert sender[0, dw[0]].tolist() == [2, 3]


def test_selection_ties_fewer_than_k_and_padding():
    w = np.array([[1.0, 1.0, 1.0, 0.0]])
    d = np.array([[0.5, 0.4, 0.4, 0.0]])
    s = np.array([[7, 9, 3, -1]])
    cols = select_k(w, d, s, 3)
    # Equal weights: smaller range first (3 and 9 at 0.4), then smaller id (3 before 9).
    assert s[0, cols[0]].tolist() == [3, 9, 7]
    cols = select_k(w, d, s, 5)
    assert cols[0, 3:].tolist() == [-1, -1]
    assert select_k(np.zeros((2, 0)), np.zeros((2, 0)), np.zeros((2, 0), int), 2).tolist() == \
        [[-1, -1], [-1, -1]]


def test_link_vector_magnitude_and_direction():
    # One link at d = 0.49 (stretched by 0.19), bearing 90 deg, v_ij = 0.02.
    d, v = 0.49, 0.02
    ks = 1.9 / math.sqrt(d)
    kd = 1.25 * math.sqrt(ks)
    mag = ks * (d - 0.3) + kd * v
    p = link_vector(np.array([[d]]), np.array([[math.pi / 2]]), np.array([[v]]),
                    np.array([[True]]), 1.9, 1.25, 0.3)
    assert p[0] == pytest.approx([0.0, mag], abs=1e-12)
    # Compressed link pushes away; unselected links count for nothing.
    p = link_vector(np.array([[0.2, 0.5]]), np.array([[0.0, 1.0]]), np.zeros((1, 2)),
                    np.array([[True, False]]), 1.9, 1.25, 0.3)
    assert p[0, 0] < 0 and p[0, 1] == 0.0


def test_repulsion_points_away_from_the_obstacle():
    angles = np.asarray(RobotParams().prox_angles())
    prox = np.full((1, 24), np.inf)
    prox[0, 0] = 0.05  # ray at +7.5 deg
    r = repulsion_vector(prox, angles, 1.75, 0.1)
    mag = 1.75 * (1 / 0.05 - 1 / 0.1) / 0.05**2  # = 7000
    assert r[0] == pytest.approx([-mag * math.cos(angles[0]), -mag * math.sin(angles[0])])
    prox[0, 0] = 0.1  # at L0 exactly: zero force
    assert np.allclose(repulsion_vector(prox, angles, 1.75, 0.1), 0.0)


def test_motion_law_by_hand():
    # a at 30 deg: omega = 1.5 * 30 = 45 deg/s, v = 0.1 / sqrt(46).
    a = np.array([[math.cos(math.radians(30)), math.sin(math.radians(30))]])
    wheels, v, w = wheel_speeds(a, 0.1, 180.0, 1.5, 0.14)
    v_exp = 0.1 / math.sqrt(46)
    w_exp = math.radians(45)
    assert v[0] == pytest.approx(v_exp)
    assert wheels[0] == pytest.approx([v_exp - 0.07 * w_exp, v_exp + 0.07 * w_exp])
    # Behind the robot: alpha = 180 deg -> 270 deg/s clipped to 180.
    wheels, v, w = wheel_speeds(np.array([[-1.0, 1e-9]]), 0.1, 180.0, 1.5, 0.14)
    assert math.degrees(w[0]) == pytest.approx(180.0)
    assert v[0] == pytest.approx(0.1 / math.sqrt(181))
    # To the right: turns clockwise (negative omega), left wheel faster.
    wheels, v, w = wheel_speeds(np.array([[1.0, -1.0]]), 0.1, 180.0, 1.5, 0.14)
    assert w[0] < 0 and wheels[0, 0] > wheels[0, 1]
    # Zero vector: straight at v_max.
    wheels, v, w = wheel_speeds(np.zeros((1, 2)), 0.1, 180.0, 1.5, 0.14)
    assert wheels[0].tolist() == [0.1, 0.1]


def _messages(sender, ranges, bearings, rho, speed):
    """Messages from robots whose broadcast density/speed are ``rho``/``speed`` (per robot)."""
    sender = np.asarray(sender)
    sent = encode(np.asarray(rho, float).ravel(), np.asarray(speed, float).ravel())
    return Messages(sender, np.asarray(ranges, float), np.asarray(bearings, float), sent)


def test_controller_step_zero_senses_only_then_acts():
    c = DWKNNController(DWKNNParams(k=1), RobotParams(), 0.1)
    c.reset(2)
    msgs = _messages([[1], [0]], [[0.6], [0.6]], [[0.0], [math.pi]], [[0, 0]], [[0, 0]])
    prox = np.full((2, 24), np.inf)
    a0 = c.step(Observation(msgs, prox, 0))
    assert np.all(a0.wheels == 0) and np.all(a0.links == -1)
    assert a0.density == pytest.approx(m4_kernel(np.array([0.6, 0.6]), H))
    a1 = c.step(Observation(msgs, prox, 1))
    assert a1.links.tolist() == [[1], [0]]
    # Robot 0's neighbour is dead ahead and the link is stretched: it drives straight on.
    assert a1.wheels[0] == pytest.approx([0.1, 0.1])


def test_range_rate_mode_uses_measured_rate():
    p = DWKNNParams(k=1, v_mode="range_rate")
    c = DWKNNController(p, RobotParams(), 0.1)
    c.reset(2)
    rates = []
    for d in (0.5, 0.52, 0.55):
        m = _messages([[1], [-1]], [[d], [0.0]], [[0.0], [0.0]], [[0, 0]], [[0, 0]])
        rates.append(c.relative_speed(m.range, m.sender, np.zeros((2, 1)))[0, 0])
    assert rates == pytest.approx([0.0, 0.2, 0.3])


def test_compiled_selection_and_density_match_their_numpy_references():
    from dwknn_mj.control.selection import select_k_reference
    from dwknn_mj.control.sph import sph_density_reference

    rng = np.random.default_rng(3)
    for trial in range(50):
        n, m, k = rng.integers(1, 12), rng.integers(0, 15), rng.integers(1, 6)
        sender = rng.integers(-1, 30, (n, m)).astype(np.int64)
        # Coarse values so that ties in weight and range really occur.
        w = rng.integers(0, 4, (n, m)).astype(float)
        d = rng.integers(0, 3, (n, m)).astype(float) * 0.5
        assert np.array_equal(select_k(w, d, sender, int(k)),
                              select_k_reference(w, d, sender, int(k))), trial
        r = rng.uniform(0, 2, (n, m))
        assert np.allclose(sph_density(r, sender >= 0, 0.75),
                           sph_density_reference(r, sender >= 0, 0.75), atol=1e-12)
