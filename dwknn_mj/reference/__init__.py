"""Reference results shipped with the package, to validate a sweep against.

``argos/`` holds a reference run of the same DW-KNN controller in ARGoS 3 (see its
``README.md`` and ``PROVENANCE.md``): for each of the paper's 12 (N, K) cases, the median
and quartiles over 25 seeds of F_w, F_ag and AMDE every 10th control step. The files are
read through :mod:`importlib.resources`, so this works from a checkout, an editable
install or a wheel alike.
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
from dataclasses import dataclass
from importlib import resources

import numpy as np

REFERENCES = ("argos",)
REFERENCE_METRICS = ("fw", "fag", "amde")
_CASE_FILE = re.compile(r"^n(\d+)_k(\d+)\.csv$")


@dataclass(frozen=True)
class ReferenceCase:
    """One (N, K) case of a reference: per-step median and quartiles over its seeds.

    ``step`` (M,) control steps (0-based); ``median``, ``q25``, ``q75`` map a metric
    column name of ``metrics.csv`` (fw, fag, amde) to an (M,) array; ``nseeds`` (M,).
    """

    name: str
    n: int
    k: int
    step: np.ndarray
    median: dict[str, np.ndarray]
    q25: dict[str, np.ndarray]
    q75: dict[str, np.ndarray]
    nseeds: np.ndarray

    def at(self, step: int) -> dict[str, tuple[float, float, float]]:
        """(q25, median, q75) of every metric at ``step``; KeyError if the reference does
        not hold that step (it has every 10th)."""
        idx = np.nonzero(self.step == step)[0]
        if not len(idx):
            raise KeyError(f"reference '{self.name}' has no row for step {step} "
                           f"(it holds steps {int(self.step[0])}..{int(self.step[-1])} "
                           f"every {int(self.step[1] - self.step[0])})")
        i = int(idx[0])
        return {m: (float(self.q25[m][i]), float(self.median[m][i]), float(self.q75[m][i]))
                for m in REFERENCE_METRICS}


def _folder(name: str):
    if name not in REFERENCES:
        raise ValueError(f"unknown reference '{name}'; allowed: {', '.join(REFERENCES)}")
    return resources.files(__name__).joinpath(name)


def verify_checksums(name: str = "argos") -> list[str]:
    """Names of the data files whose SHA-256 differs from ``SHA256SUMS`` (empty: all intact)."""
    folder = _folder(name)
    bad = []
    for line in folder.joinpath("SHA256SUMS").read_text().splitlines():
        digest, fname = line.split()
        if hashlib.sha256(folder.joinpath(fname).read_bytes()).hexdigest() != digest:
            bad.append(fname)
    return bad


def _parse_case(name: str, n: int, k: int, text: str) -> ReferenceCase:
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    cols = {h: np.array([float(r[j]) for r in body]) for j, h in enumerate(header)}
    return ReferenceCase(
        name=name, n=n, k=k, step=cols["step"].astype(int),
        median={m: cols[f"{m}_median"] for m in REFERENCE_METRICS},
        q25={m: cols[f"{m}_q25"] for m in REFERENCE_METRICS},
        q75={m: cols[f"{m}_q75"] for m in REFERENCE_METRICS},
        nseeds=cols["nseeds"].astype(int))


def load_reference(name: str = "argos") -> dict[tuple[int, int], ReferenceCase]:
    """Every case of reference ``name``, keyed by (N, K)."""
    folder = _folder(name)
    cases = {}
    for entry in folder.iterdir():
        m = _CASE_FILE.match(entry.name)
        if m:
            n, k = int(m.group(1)), int(m.group(2))
            cases[(n, k)] = _parse_case(name, n, k, entry.read_text())
    if not cases:
        raise FileNotFoundError(f"reference '{name}' holds no n<N>_k<K>.csv files")
    return dict(sorted(cases.items()))
