"""The physics-matters study driver on a tiny grid: sweeps, comparisons, figure, table."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_tiny_study_writes_figure_table_and_divergence(tmp_path):
    out = tmp_path / "pm"
    cmd = [sys.executable, str(ROOT / "experiments" / "physics_matters.py"), "--quick",
           "--seeds", "2", "--steps", "20", "--only", "floor_friction", "gauci",
           "--workers", "1", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}  # this checkout's package
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr
    for name in ("physics_matters.png", "physics_matters.pdf", "physics_matters.md",
                 "physics_matters.csv", "divergence.png"):
        assert (out / name).is_file(), name
    assert (out / "baseline" / "grid.toml").read_text().startswith("[base]\nn = 50\nk = 3\n")
    rows = list(csv.DictReader(open(out / "physics_matters.csv")))
    fw = {r["value"]: r for r in rows if r["condition"] == "floor_friction" and r["metric"] == "fw"}
    assert set(fw) == {"1.0", "0.05"}  # the paper's value (baseline sweep) and the extreme
    # The table's gap is the paired difference of the runs' last rows.
    def last_fw(backend, seed, extra):
        f = out / ("floor_friction" if extra else "baseline") / "runs" / \
            f"{backend}-n50-k3-seed{seed}{extra}" / "metrics.csv"
        return float(list(csv.DictReader(open(f)))[-1]["fw"])

    diff = [last_fw("dynamic", s, "-floor_friction=0.05") - last_fw("kinematic", s,
                                                                   "-floor_friction=0.05")
            for s in range(2)]
    assert float(fw["0.05"]["mean_gap"]) == pytest.approx(np.mean(diff), abs=1e-12)
    assert float(fw["0.05"]["slip_mean_pct"]) > float(fw["1.0"]["slip_mean_pct"])
    assert fw["0.05"]["dynamic_failed"] == "0/2" and fw["1.0"]["dynamic_failed"] == "0/2"
    # The largest cluster is DW-KNN's largest link component and Gauci's touching group.
    def last_col(kind, name, col):
        f = out / kind / "runs" / name / "metrics.csv"
        return float(list(csv.DictReader(open(f)))[-1][col])

    big = {(r["condition"], r["value"]): r for r in rows if r["metric"] == "largest"}
    want = np.mean([last_col("floor_friction", f"dynamic-n50-k3-seed{s}-floor_friction=0.05",
                             "link_largest")
                    - last_col("floor_friction", f"kinematic-n50-k3-seed{s}-floor_friction=0.05",
                               "link_largest") for s in range(2)])
    assert float(big[("floor_friction", "0.05")]["mean_gap"]) == pytest.approx(want, abs=1e-12)
    assert not any(r["metric"] in ("largest_cluster", "link_largest") for r in rows)
    if ("gauci", "gauci") in big:
        runs = sorted((out / "gauci" / "runs").iterdir())
        dyn = [r for r in runs if r.name.startswith("dynamic")]
        kin = [r for r in runs if r.name.startswith("kinematic")]
        want = np.mean([last_col("gauci", d.name, "largest_cluster")
                        - last_col("gauci", k.name, "largest_cluster")
                        for d, k in zip(dyn, kin, strict=True)])
        assert float(big[("gauci", "gauci")]["mean_gap"]) == pytest.approx(want, abs=1e-12)
    # Gauci: run where the install has it, otherwise skipped with a message that says why.
    if not any(r["condition"] == "gauci" for r in rows):
        assert "skipping condition 'gauci'" in p.stderr
    assert "wall time" in p.stdout


def test_seed_capped_values_are_their_own_sweeps_of_the_same_condition():
    import importlib.util

    spec = importlib.util.spec_from_file_location("pm", ROOT / "experiments" / "physics_matters.py")
    pm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pm)
    sweeps = pm.plan(25, 2000, False, ["crowding"])
    assert list(sweeps) == ["baseline", "crowding", "crowding_n200", "crowding_n400", "crowding_n800"]
    assert sweeps["crowding"][1]["n"] == [100] and sweeps["crowding"][1]["seeds"] == 25
    assert sweeps["crowding_n400"][1] == {"backend": ["kinematic", "dynamic"], "n": [400], "seeds": 8}
    assert sweeps["crowding_n800"][1]["seeds"] == 6
    assert pm.plan(3, 20, False, ["crowding"])["crowding_n800"][1]["seeds"] == 3  # a cap, not a floor
    assert {pm.condition_of(s) for s in sweeps} == {"baseline", "crowding"}
    # --quick keeps the extreme value only: a capped sweep alone, no empty uncapped one.
    assert list(pm.plan(3, 20, True, ["crowding"])) == ["baseline", "crowding_n800"]
    # --skip leaves a costly sweep out by name; a name the plan lacks is refused.
    assert pm.main(["--skip", "crowding_n800", "--only", "crowding", "--plan"]) == 0
    assert pm.main(["--skip", "crowding_n900", "--plan"]) == 2
