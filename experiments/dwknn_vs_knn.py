"""DW-KNN vs plain KNN, the paper's claim, paired by seed.

    python experiments/dwknn_vs_knn.py [--out sweeps/dwknn-vs-knn] [--workers 2]
"""

import argparse
import sys
from pathlib import Path

from dwknn_mj.analysis import compare
from dwknn_mj.sweep import run_sweep

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(Path(__file__).parent / "dwknn_vs_knn.toml"))
    ap.add_argument("--out", default="sweeps/dwknn-vs-knn")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    rc = run_sweep(a.grid, a.out, workers=a.workers)
    for p in compare(a.out, what="selection"):
        print("wrote", p)
    sys.exit(rc)
