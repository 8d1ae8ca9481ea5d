"""dwknn export: long-form tables whose values are the run folder's arrays, row for row."""

import csv
import json

import numpy as np
import pytest

from dwknn_mj.cli import main
from dwknn_mj.results import load_run

N, S = 4, 6


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A sweep-shaped folder: two complete runs and one that failed."""
    root = tmp_path_factory.mktemp("exp") / "sweep"
    for seed in (0, 1):
        assert main(["run", "-n", str(N), "-k", "2", "--steps", str(S), "--seed", str(seed),
                     "--out", str(root / "runs" / f"seed{seed}"), "--quiet"]) == 0
    bad = root / "runs" / "seed2"
    bad.mkdir()
    (bad / "status.json").write_text(json.dumps({"status": "failed", "error": "tipped over"}))
    return root


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows


def test_a_run_exports_every_robot_at_every_step(tmp_path, sweep):
    run_dir = sweep / "runs" / "seed1"
    out = tmp_path / "x"
    assert main(["export", str(run_dir), "--out", str(out), "--quiet"]) == 0
    run = load_run(run_dir)
    rows = read_csv(out / "robots.csv")
    assert len(rows) == (S + 1) * N
    r = rows[3 * N + 2]  # step 3, robot 2
    assert (r["run"], r["step"], r["robot"], r["time_s"]) == ("seed1", "3", "2", "0.3")
    assert float(r["x"]) == run["pose"][3, 2, 0] and float(r["yaw"]) == run["pose"][3, 2, 2]
    assert float(r["density"]) == run["density"][3, 2]
    assert [int(r[f"links_{k}"]) for k in range(2)] == list(run["links"][3, 2])
    assert float(r["speed"]) == run["speed"][3, 2]
    m = read_csv(out / "metrics.csv")
    assert len(m) == S + 1 and m[0]["fw"] == "nan" and m[2]["step"] == "2"
    got = np.array([float(r["amde"]) for r in m])
    assert np.array_equal(got, run["metrics"]["amde"], equal_nan=True)
    assert m[0]["clusters"].isdigit()  # counts stay integers
    params = read_csv(out / "runs.csv")
    assert params[0]["seed"] == "1" and params[0]["controller.k"] == "2"


def test_a_sweep_exports_its_complete_runs_and_lists_the_failed_one(tmp_path, sweep):
    out = tmp_path / "x"
    assert main(["export", str(sweep), "--out", str(out), "--quiet"]) == 0
    rows = read_csv(out / "robots.csv")
    assert len(rows) == 2 * (S + 1) * N
    assert {r["run"] for r in rows} == {"seed0", "seed1"}
    status = {r["run"]: r["status"] for r in read_csv(out / "runs.csv")}
    assert status == {"seed0": "complete", "seed1": "complete", "seed2": "failed"}


def test_parquet_holds_the_same_table(tmp_path, sweep):
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "p"
    assert main(["export", str(sweep), "--out", str(out), "--format", "parquet", "--quiet"]) == 0
    t = pq.read_table(out / "robots.parquet").to_pydict()
    run = load_run(sweep / "runs" / "seed0")
    assert len(t["x"]) == 2 * (S + 1) * N
    assert np.array_equal(np.array(t["x"][: (S + 1) * N]), run["pose"][:, :, 0].ravel())
    assert np.array_equal(np.array(t["links_1"][: (S + 1) * N]), run["links"][:, :, 1].ravel())


def test_bad_exports_are_one_line_and_touch_nothing(tmp_path, sweep, capsys):
    out = tmp_path / "x"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["export", str(sweep), "--out", str(out)]) == 2
    assert "not empty; pass --overwrite" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert main(["export", str(tmp_path / "nothing"), "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is not a folder" in err
    assert not (tmp_path / "y").exists()
