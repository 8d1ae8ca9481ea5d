"""Metrics (docs/model.md#6-metrics) on hand-built configurations, the compiled paths against the numpy
definitions, and metrics in real runs (which columns, in which order, from what)."""

import csv
import math

import numpy as np
import pytest

from dwknn_mj import make_config, metrics
from dwknn_mj.config import ConfigError
from dwknn_mj.control import Action, Controller, DWKNNController, DWKNNParams
from dwknn_mj.control import dwknn_metrics as dm
from dwknn_mj.control.sph import m4_kernel
from dwknn_mj.metrics import geometric as geo
from dwknn_mj.simulation import Simulation, simulate

from .helpers import crowd

H, D0, R_S = 0.75, 0.3, 0.085036758
GENERIC = ["clusters", "largest_cluster", "dispersion", "fag", "mean_speed", "contacts"]
DWKNN = ["fw", "amde", "link_clusters", "link_largest"]


# -- DW-KNN's metrics (docs/model.md#6-metrics) -----------------------------------------------
def test_amde_and_awd_on_a_line_of_three():
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [0.8, 0.0]])
    links = np.array([[1], [0], [1]])  # links: 0-1 (0.3), 1-0 (0.3), 2-1 (0.5)
    assert dm.amde(pos, links, D0) == pytest.approx((0 + 0 + 0.2) / 3)
    rho = dm.true_density_numpy(pos, H)
    assert rho[1] == pytest.approx(m4_kernel(0.3, H) + m4_kernel(0.5, H))
    awd = (rho[1] * 0.3 + rho[0] * 0.3 + rho[1] * 0.5) / 3
    assert dm.awd(pos, links, H) == pytest.approx(awd)
    assert dm.fw(pos, links, H) == pytest.approx(1 - 1 / math.sqrt(awd + 1))
    a, e = dm.awd_amde(pos[:, 0].copy(), pos[:, 1].copy(), links.astype(np.int64), H, D0)
    assert a == pytest.approx(awd, rel=1e-12) and e == pytest.approx(0.2 / 3, rel=1e-12)


def test_no_links_gives_nan():
    pos = np.zeros((3, 2))
    links = np.full((3, 2), -1)
    assert math.isnan(dm.amde(pos, links, D0)) and math.isnan(dm.fw(pos, links, H))
    a, e = dm.awd_amde(pos[:, 0].copy(), pos[:, 1].copy(), links.astype(np.int64), H, D0)
    assert math.isnan(a) and math.isnan(e)


def test_components_of_the_link_graph():
    links = np.array([[1], [0], [3], [2], [3], [-1]])
    assert dm.link_components_numpy(links) == (3, pytest.approx(3 / 6))  # {0,1} {2,3,4} {5}
    assert dm.link_components(links.astype(np.int64)) == (3, 3)


def test_compiled_link_metrics_match_the_definitions():
    pose = crowd(70, 5)
    assert np.allclose(dm.true_density(pose[:, 0].copy(), pose[:, 1].copy(), 0.75),
                       dm.true_density_numpy(pose[:, :2], 0.75), atol=1e-12)
    rng = np.random.default_rng(0)
    steps = np.stack([crowd(70, s) for s in range(4)])  # (4, 70, 3)
    links = rng.integers(-1, 70, (4, 70, 2))
    links[links == np.arange(70)[None, :, None]] = -1
    links[:, :30] = -1
    links[0] = -1  # a step without links: NaN F_w and AMDE, 70 singleton components
    cols = dm.link_metrics(steps, {"links": links}, make_config(n=70))
    assert list(cols) == DWKNN
    assert np.isnan(cols["fw"][0]) and np.isnan(cols["amde"][0]) and cols["link_clusters"][0] == 70
    for t in range(1, 4):
        pos = steps[t, :, :2]
        assert cols["fw"][t] == pytest.approx(dm.fw(pos, links[t], 0.75), rel=1e-12)
        assert cols["amde"][t] == pytest.approx(dm.amde(pos, links[t], 0.3), rel=1e-12)
        count, largest = dm.link_components_numpy(links[t])
        assert cols["link_clusters"][t] == count and cols["link_largest"][t] == largest
    assert dm.link_metrics(steps, {}, make_config(n=70)) == {}  # no links recorded: no columns


# -- generic metrics, by hand --------------------------------------------------------------------
def test_fag_compact_spread_and_linear_ramp():
    n = 16
    r_t = R_S * (math.sqrt(n) - 1)  # 0.2551
    assert geo.fag(np.zeros((n, 2)), R_S) == 1.0
    ring = 5.0 * np.column_stack([np.cos(np.arange(n)), np.sin(np.arange(n))])
    assert geo.fag(ring, R_S) == 0.0
    # All at distance c = r~ + 0.25 from the centroid: Ag = (R - c)/(R - r~) = 0.75.
    c = r_t + 0.25
    ang = 2 * np.pi * np.arange(n) / n
    pos = c * np.column_stack([np.cos(ang), np.sin(ang)])
    assert geo.fag(pos, R_S) == pytest.approx(0.75)
    pose = np.stack([crowd(n, s) for s in range(5)])
    series = geo.fag_series(pose, R_S)  # vectorised: the same numbers, bit for bit
    assert series.tolist() == [geo.fag(pose[t, :, :2], R_S) for t in range(5)]


def test_dispersion_of_a_square_of_four():
    # Four touching robots on a square of side 2r: each is sqrt(2) r from the centre, so
    # sum |p - c|^2 = 4 * 2 r^2 and over 4 r^2 that is 2.
    r = R_S
    sq = np.array([[0, 0], [2 * r, 0], [0, 2 * r], [2 * r, 2 * r]]) + [1.3, -0.4]
    assert geo.dispersion(sq, r) == pytest.approx(2.0, rel=1e-12)
    # Side 1 m: each at sqrt(0.5) m, sum 2 m^2, over 4 r^2.
    assert geo.dispersion(sq / (2 * r), r) == pytest.approx(2.0 / (4 * r * r), rel=1e-9)
    pose = np.zeros((2, 4, 3))
    pose[0, :, :2] = sq
    cols = geo.generic_metrics(pose, {}, make_config(n=4))
    assert cols["dispersion"].tolist() == pytest.approx([2.0, 0.0])


def place(*xs):
    pose = np.zeros((1, len(xs), 3))
    pose[0, :, 0] = xs
    return pose


def test_clusters_chain_within_the_distance_and_a_gap_beyond():
    d = 0.20
    eps = 1e-9
    cfg = make_config(n=8, overrides={"metrics.cluster_distance": d})
    # Eight robots on a line, each just within d of the next: one cluster by chaining,
    # though the ends are 1.4 m apart.
    chain = place(*(np.arange(8) * (d - eps)))
    cols = geo.generic_metrics(chain, {}, cfg)
    assert cols["clusters"].tolist() == [1] and cols["largest_cluster"].tolist() == [1.0]
    # Widen the gap after the fifth robot to just beyond d: {0..4} and {5, 6, 7}.
    xs = np.arange(8) * (d - eps)
    xs[5:] += 2 * eps
    cols = geo.generic_metrics(place(*xs), {}, cfg)
    assert cols["clusters"].tolist() == [2] and cols["largest_cluster"].tolist() == [5 / 8]
    # A lone robot far away is a cluster of its own; the grid copes with a wide spread.
    xs = np.append(np.arange(7) * (d - eps), 5000.0)
    cols = geo.generic_metrics(place(*xs), {}, cfg)
    assert cols["clusters"].tolist() == [2] and cols["largest_cluster"].tolist() == [7 / 8]


def test_cluster_distance_is_the_config_parameter():
    pose = place(0.0, 0.3, 0.6)
    assert geo.generic_metrics(pose, {}, make_config(n=3, k=1))["clusters"].tolist() == [3]  # 0.22
    cfg = make_config(n=3, k=1, overrides={"metrics.cluster_distance": 0.4})
    assert geo.generic_metrics(pose, {}, cfg)["clusters"].tolist() == [1]
    # The default: touching bodies, and bodies 4 cm apart, are one cluster; 6 cm apart not.
    pose = place(0.0, 2 * R_S, 4 * R_S + 0.04, 6 * R_S + 0.10)
    cfg = make_config(n=4, k=1)
    assert cfg.metrics.cluster_distance == 0.22
    assert geo.generic_metrics(pose, {}, cfg)["clusters"].tolist() == [2]


@pytest.mark.parametrize("dist", [0.17, 0.2, 0.35, 0.8])
def test_compiled_clusters_match_the_kd_tree(dist):
    for seed in range(5):
        pos = crowd(80, seed, spread=1.2)[:, :2]
        count, largest = geo.proximity_components(pos[:, 0].copy(), pos[:, 1].copy(), dist)
        ref_count, ref_share = geo.clusters_numpy(pos, dist)
        assert (count, largest / 80) == (ref_count, pytest.approx(ref_share))


def test_mean_speed_and_contacts_come_from_the_recorded_ground_truth():
    pose = np.zeros((2, 4, 3))
    pose[:, :, 0] = np.arange(4)
    speed = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, -0.1, 0.05, 0.0]])
    cols = geo.generic_metrics(pose, {"ground_speed": speed, "contacts": np.array([0, 3])},
                               make_config(n=4))
    assert list(cols) == GENERIC
    assert cols["mean_speed"].tolist() == pytest.approx([0.0, 0.0625])  # |-0.1| counts as 0.1
    assert cols["contacts"].tolist() == [0, 3] and cols["contacts"].dtype == np.int64
    assert list(geo.generic_metrics(pose, {}, make_config(n=4))) == GENERIC[:4]


# -- metrics in runs ----------------------------------------------------------------------------
class Drive(Controller):
    """Every robot drives straight at 0.1 m/s; senses nothing, records nothing."""

    name = "drive"

    def step(self, obs):
        n = len(self.robot_ids)
        return Action(np.full((n, 2), 0.1))

    def reset(self, n, rng):
        self.robot_ids = np.arange(n)


@pytest.mark.parametrize("backend", ["kinematic", "dynamic"])
def test_two_robots_driven_together_touch_and_form_one_cluster(backend):
    # Face to face 0.4 m apart (a 0.23 m gap), closing at 0.2 m/s: they touch after about
    # 1.15 s (step 12) and then push against each other.
    cfg = make_config(n=2, k=1, steps=30, backend=backend)
    poses = np.array([[-0.2, 0.0, 0.0], [0.2, 0.0, np.pi]])
    run = simulate(cfg, poses=poses, controller=Drive(None, cfg.robot, cfg.dt))
    m = run.metrics
    assert list(m) == ["step", *GENERIC]  # no links recorded: no DW-KNN columns
    assert m["clusters"][0] == 2 and m["largest_cluster"][0] == 0.5
    assert m["clusters"][-1] == 1 and m["largest_cluster"][-1] == 1.0
    assert np.all(m["contacts"][:9] == 0) and np.all(m["contacts"][15:] >= 1)
    assert np.array_equal(m["contacts"], run.telemetry["contacts"])
    assert m["mean_speed"][5] == pytest.approx(0.1, abs=0.01)  # driving freely
    assert m["mean_speed"][-1] < 0.02  # stalled against each other
    gap = np.hypot(*(run.pose[-1, 0, :2] - run.pose[-1, 1, :2]))
    assert gap == pytest.approx(2 * R_S, abs=0.005)


def test_dwknn_columns_follow_the_generic_ones_and_use_the_controllers_own_d0():
    cfg = make_config(n=10, k=2, steps=20, seed=4)
    ctrl = DWKNNController(DWKNNParams(k=2, d0=0.5), cfg.robot, cfg.dt)  # config says 0.3
    run = simulate(cfg, controller=ctrl)
    assert list(run.metrics) == ["step", *GENERIC, *DWKNN]
    pos, links = run.pose[-1, :, :2], run.links[-1]
    assert run.metrics["amde"][-1] == pytest.approx(dm.amde(pos, links, 0.5), rel=1e-12)
    assert run.metrics["amde"][-1] != pytest.approx(dm.amde(pos, links, 0.3), rel=1e-6)


def test_a_controller_whose_metrics_are_not_functions_is_refused_up_front():
    class Bad(Drive):
        metrics = ("fw",)

    class BadSignature(Drive):
        metrics = (lambda pose: {},)

    cfg = make_config(n=2, k=1, steps=2)
    with pytest.raises(ConfigError, match="controller 'drive' metric '0' is a str"):
        Simulation(cfg, controller=Bad(None, cfg.robot, cfg.dt))
    with pytest.raises(ConfigError, match=r"takes \(pose\); a metric takes"):
        Simulation(cfg, controller=BadSignature(None, cfg.robot, cfg.dt))


def test_metrics_csv_order_generic_controller_user(tmp_path):
    from dwknn_mj.cli import main

    f = tmp_path / "mine.py"
    f.write_text("import numpy as np\n"
                 "def width(pose, telemetry, cfg):\n"
                 "    return {'x_width': np.ptp(pose[:, :, 0], axis=1)}\n")
    out = tmp_path / "r"
    assert main(["run", "-n", "6", "-k", "2", "--steps", "5", "--out", str(out), "--quiet",
                 "--set", f'metrics.extra=["{f}:width"]']) == 0
    rows = list(csv.reader(open(out / "metrics.csv")))
    assert rows[0] == ["step", *GENERIC, *DWKNN, "x_width"]
    from dwknn_mj.results import load_run

    r = load_run(out)
    assert np.array_equal(r["metrics"]["x_width"], np.ptp(r["pose"][:, :, 0], axis=1))


def test_every_built_in_metric_is_a_function_of_one_step(monkeypatch):
    # The loop may compute metrics a block of steps at a time (checkpoints): blocks must
    # give the same columns as the whole run.
    cfg = make_config(n=12, k=2, steps=25, seed=6, backend="dynamic")
    run = simulate(cfg)
    whole = metrics.timeseries(run.pose, run.telemetry, cfg)
    assert list(whole) == list(run.metrics) == ["step", *GENERIC, *DWKNN]
    cut = 11
    head = metrics.timeseries(run.pose[:cut], {k: v[:cut] for k, v in run.telemetry.items()}, cfg)
    tail = metrics.timeseries(run.pose[cut:], {k: v[cut:] for k, v in run.telemetry.items()}, cfg)
    monkeypatch.setattr(metrics, "BLOCK_STEPS", 4)  # what the run does, 4 steps at a time
    blocks = metrics.timeseries(run.pose, run.telemetry, cfg)
    for name in [*GENERIC, *DWKNN]:
        joined = np.concatenate([head[name], tail[name]])
        assert np.array_equal(joined, whole[name], equal_nan=True), name
        assert np.array_equal(whole[name], run.metrics[name], equal_nan=True), name
        assert np.array_equal(blocks[name], whole[name], equal_nan=True), name
        assert blocks[name].dtype == whole[name].dtype
