"""The shipped ARGoS reference: intact, complete, read back as written."""

import fnmatch
import tomllib
from pathlib import Path

import numpy as np
import pytest

from dwknn_mj.reference import load_reference, verify_checksums

ROOT = Path(__file__).resolve().parents[1]


def test_reference_files_are_unaltered_copies():
    assert verify_checksums("argos") == []


def test_all_twelve_cases_every_tenth_step_with_ordered_quartiles():
    ref = load_reference("argos")
    assert sorted(ref) == [(n, k) for n in (50, 100, 150) for k in (2, 3, 4, 5)]
    for case in ref.values():
        assert np.array_equal(case.step, np.arange(0, 2001, 10))
        assert np.all(case.nseeds == 25)
        for m in ("fw", "fag", "amde"):
            lo, med, hi = case.q25[m][1:], case.median[m][1:], case.q75[m][1:]
            assert np.all(np.isfinite(med))
            assert np.all(lo <= med) and np.all(med <= hi)
        # F_w and AMDE are undefined at step 0 (no links yet); F_ag is the initial spread.
        assert np.isnan(case.median["fw"][0]) and np.isnan(case.median["amde"][0])
        assert np.isfinite(case.median["fag"][0])


def test_values_match_the_csv_text():
    # n100_k2.csv, row "10,0.219313,0.094858,0.408953,0.214960,0.230082,...".
    case = load_reference("argos")[(100, 2)]
    q = case.at(10)
    assert q["fw"] == (0.214960, 0.219313, 0.230082)
    assert q["fag"][1] == 0.094858
    assert q["amde"][1] == 0.408953
    with pytest.raises(KeyError, match="every 10"):
        case.at(15)


def test_unknown_reference_is_refused():
    with pytest.raises(ValueError, match="allowed: argos"):
        load_reference("webots")


def test_package_data_patterns_ship_every_reference_file():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "dwknn_mj.reference" in cfg["packages"]
    patterns = cfg["package-data"]["dwknn_mj.reference"]
    folder = ROOT / "dwknn_mj" / "reference"
    for f in (folder / "argos").iterdir():
        rel = f.relative_to(folder).as_posix()
        assert any(fnmatch.fnmatch(rel, p) for p in patterns), rel
