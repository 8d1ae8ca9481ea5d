"""The user's own metrics: from a file, a module or an installed entry point; bad ones
refused up front (exit 2, nothing written) or after the run (exit 3, status.json says so)."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from dwknn_mj import make_config
from dwknn_mj.cli import main
from dwknn_mj.config import ConfigError
from dwknn_mj.metrics import MetricError, load_metric, timeseries

PY = [sys.executable, "-m", "dwknn_mj.cli"]
RUN = ["run", "-n", "6", "-k", "2", "--steps", "4", "--quiet"]

METRICS_PY = '''
import numpy as np

def spread(pose, telemetry, cfg):
    """Largest distance along x between two robots, and a flag at step 2."""
    steps = np.arange(len(pose))
    return {"x_spread": np.ptp(pose[:, :, 0], axis=1), "at_two": steps == 2}

def undefined_first(pose, telemetry, cfg):
    v = np.ones(len(pose))
    v[0] = np.nan
    return {"half_undefined": v}

def wrong_shape(pose, telemetry, cfg):
    return {"bad": np.zeros((len(pose), 2))}

def fickle(pose, telemetry, cfg):
    return {"early": np.zeros(len(pose))} if len(pose) > 3 else {"late": np.zeros(len(pose))}

def not_a_dict(pose, telemetry, cfg):
    return [1, 2, 3]

def raises(pose, telemetry, cfg):
    raise ZeroDivisionError("oops")

def infinite(pose, telemetry, cfg):
    v = np.zeros(len(pose))
    v[3] = np.inf
    return {"blows_up": v}

def clash(pose, telemetry, cfg):
    return {"fag": np.zeros(len(pose))}

def bad_name(pose, telemetry, cfg):
    return {"two words": np.zeros(len(pose))}

def text(pose, telemetry, cfg):
    return {"label": np.array(["a"] * len(pose))}

def vandal(pose, telemetry, cfg):
    pose[:] = 0.0
    return {}

def one_argument(pose):
    return {}

not_callable = 3
'''


@pytest.fixture
def user_file(tmp_path):
    f = tmp_path / "my_metrics.py"
    f.write_text(METRICS_PY)
    return f


def extra(*specs):
    return ["--set", "metrics.extra=" + json.dumps(list(specs))]


def test_a_metric_from_a_file_lands_in_metrics_csv(tmp_path, user_file):
    out = tmp_path / "r"
    assert main([*RUN, "--out", str(out), *extra(f"{user_file}:spread",
                                                 f"{user_file}:undefined_first")]) == 0
    rows = list(csv.reader(open(out / "metrics.csv")))
    assert rows[0][-3:] == ["x_spread", "at_two", "half_undefined"]
    pose = np.load(out / "trajectory.npz")["pose"]
    body = np.array(rows[1:])
    assert body[:, -3].astype(float).tolist() == np.ptp(pose[:, :, 0], axis=1).tolist()
    assert body[:, -2].tolist() == ["0", "0", "1", "0", "0"]  # bool written as 0/1
    assert body[:, -1].tolist() == ["nan", "1.0", "1.0", "1.0", "1.0"]  # NaN is allowed
    meta = json.loads((out / "config.json").read_text())
    assert meta["config"]["metrics"]["extra"] == [f"{user_file}:spread",
                                                  f"{user_file}:undefined_first"]


def test_a_metric_from_a_module_and_from_a_toml_file(tmp_path, monkeypatch):
    (tmp_path / "swarm_extras.py").write_text(METRICS_PY)
    monkeypatch.syspath_prepend(str(tmp_path))
    toml = tmp_path / "run.toml"
    toml.write_text('[metrics]\nextra = ["swarm_extras:spread"]\ncluster_distance = 0.5\n')
    cfg = make_config(toml, n=6, k=2)
    assert cfg.metrics.cluster_distance == 0.5
    pose = np.zeros((3, 6, 3))
    pose[:, :, 0] = np.arange(6) * 0.4
    cols = timeseries(pose, {}, cfg)
    assert cols["x_spread"].tolist() == pytest.approx([2.0] * 3)
    assert cols["clusters"].tolist() == [1, 1, 1]  # 0.4 m apart, within 0.5 m


def test_an_installed_entry_point_is_a_metric_name(tmp_path, monkeypatch):
    pkg = tmp_path / "site"
    pkg.mkdir()
    (pkg / "swarm_plugin.py").write_text(METRICS_PY)
    dist = pkg / "swarm_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: swarm-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[dwknn_mj.metrics]\nspread = swarm_plugin:spread\n")
    monkeypatch.syspath_prepend(str(pkg))
    load_metric.cache_clear()
    try:
        cfg = make_config(n=6, k=2, overrides={"metrics.extra": '["spread"]'})
        cols = timeseries(np.zeros((2, 6, 3)), {}, cfg)
        assert cols["x_spread"].tolist() == [0.0, 0.0]
        with pytest.raises(ConfigError, match=r"unknown metric 'sprad'.*installed metric \(spread\)"):
            make_config(n=6, k=2, overrides={"metrics.extra": '["sprad"]'})
    finally:
        load_metric.cache_clear()


@pytest.mark.parametrize("spec, needle", [
    ("missing.py:spread", "metric 'missing.py:spread': file 'missing.py' does not exist"),
    ("{f}:nothing", "has no 'nothing'"),
    ("{f}:not_callable", "is a int, not a function of (pose, telemetry, cfg)"),
    ("{f}:one_argument", "takes (pose); a metric takes (pose, telemetry, cfg)"),
    ("no_such_module_xyz:f", "cannot import module 'no_such_module_xyz'"),
    ("nonexistent_name", "unknown metric 'nonexistent_name'; allowed: path/to/file.py:function"),
])
def test_a_bad_metric_name_exits_2_before_anything_is_written(tmp_path, user_file, spec, needle):
    out = tmp_path / "r"
    p = subprocess.run(PY + [*RUN, "--out", str(out), *extra(spec.format(f=user_file))],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_extra_must_be_a_list_of_distinct_names(user_file):
    with pytest.raises(ConfigError, match="names metric .* twice"):
        make_config(overrides={"metrics.extra": json.dumps([f"{user_file}:spread"] * 2)})
    with pytest.raises(ConfigError, match="cannot read"):
        make_config(overrides={"metrics.extra": "spread"})
    with pytest.raises(ConfigError, match="'cluster_distance' = 0.0"):
        make_config(overrides={"metrics.cluster_distance": 0})


@pytest.mark.parametrize("func, needle", [
    ("wrong_shape", "column 'bad' has shape (5, 2); expected (5,), one value per step"),
    ("not_a_dict", "returned list; expected a dict"),
    ("raises", "raised ZeroDivisionError: oops"),
    ("infinite", "column 'blows_up' is infinite at step 3; NaN (undefined) is allowed"),
    ("clash", "returned column 'fag', which the generic metrics already gives"),
    ("bad_name", "column names must be identifiers"),
    ("text", "holds <U1 values; expected numbers"),
    ("vandal", "raised ValueError"),  # the recorded arrays are read-only
])
def test_a_metric_that_fails_after_the_run_is_a_clean_failure(tmp_path, user_file, func, needle):
    cfg = make_config(n=6, k=2, steps=4, overrides={"metrics.extra": json.dumps([f"{user_file}:{func}"])})
    pose = np.random.default_rng(0).uniform(-1, 1, (5, 6, 3))
    keep = pose.copy()
    with pytest.raises(MetricError, match=f"metric '{user_file}:{func}'") as exc:
        timeseries(pose, {}, cfg)
    assert needle in str(exc.value)
    assert np.array_equal(pose, keep)


def test_a_metric_must_give_the_same_columns_at_every_step(user_file, monkeypatch):
    import dwknn_mj.metrics as m

    monkeypatch.setattr(m, "BLOCK_STEPS", 4)  # steps 0-3, then 4
    cfg = make_config(n=6, k=2, steps=4, overrides={"metrics.extra": json.dumps([f"{user_file}:fickle"])})
    with pytest.raises(MetricError, match=r"changed at step 4: \['late'\] from there on, \['early'\] before"):
        timeseries(np.zeros((5, 6, 3)), {}, cfg)


def test_cli_reports_a_failing_metric_with_exit_3_and_no_metrics(tmp_path, user_file):
    out = tmp_path / "r"
    p = subprocess.run(PY + [*RUN, "--out", str(out), *extra(f"{user_file}:raises")],
                       capture_output=True, text=True)
    assert p.returncode == 3
    assert "metric failure" in p.stderr and "ZeroDivisionError: oops" in p.stderr
    assert "Traceback" not in p.stderr
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "failed" and "ZeroDivisionError" in status["error"]
    assert not (out / "metrics.csv").exists() and not (out / "trajectory.npz").exists()
