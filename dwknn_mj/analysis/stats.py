"""Paired statistics: the mean paired difference, its bootstrap interval, the Wilcoxon
signed-rank p, and what a small number of pairs does to both.

The two answer different questions and can disagree, most of all at small n:

- the percentile-bootstrap 95 % interval is for the *mean* difference and resamples only
  the n differences observed, so at small n it is too narrow (it never reaches past the
  observed values; its real coverage falls well below 95 %) and can exclude 0 when the
  evidence is thin;
- the Wilcoxon signed-rank test uses only the signs and *ranks* of the differences (a
  median-like statement, insensitive to one large value). With n pairs and no ties its
  smallest possible two-sided p is 2 / 2^n: 0.0625 at n = 5, so with 5 pairs or fewer it
  can never reach p < 0.05, whatever the data.
"""

from __future__ import annotations

import numpy as np

BOOTSTRAP_RESAMPLES = 10_000
MIN_PAIRS_TEST = 6  # below this, Wilcoxon cannot reach p < 0.05 (2 / 2^5 = 0.0625)
MIN_PAIRS_RELIABLE = 10  # below this, the percentile bootstrap interval under-covers

WHY_THEY_DISAGREE = (
    "The bootstrap interval is for the mean difference and resamples only the observed "
    "pairs, so at small n it is too narrow and can exclude 0 on thin evidence; the Wilcoxon "
    "signed-rank p uses only signs and ranks (a median-like test, blind to the size of one "
    "large difference) and with n pairs cannot fall below 2/2^n (0.0625 at n = 5). With few "
    "pairs an interval that excludes 0 beside p > 0.05, or the reverse, is expected, not a "
    "contradiction.")


def min_wilcoxon_p(n: int) -> float:
    """Smallest two-sided exact Wilcoxon signed-rank p with ``n`` non-zero, untied pairs."""
    return min(1.0, 2.0 / 2.0 ** n) if n >= 1 else 1.0


def small_sample_note(n: int) -> str:
    """'' when ``n`` pairs are enough for both statistics, else why they are not."""
    if n < 2:
        return f"{n} pair(s): no interval or test is possible"
    if n < MIN_PAIRS_TEST:
        return (f"only {n} pairs: Wilcoxon p cannot fall below {min_wilcoxon_p(n):.3g}, so no "
                f"difference can be significant at 5 %; the bootstrap interval is too narrow")
    if n < MIN_PAIRS_RELIABLE:
        return (f"only {n} pairs: the bootstrap interval under-covers (fewer than "
                f"{MIN_PAIRS_RELIABLE} pairs); read it and p with caution")
    return ""


def paired_stats(diff: np.ndarray, rng_seed: int = 0) -> dict[str, float | int | str]:
    """Mean and median paired difference, the percentile-bootstrap 95 % CI of the mean
    (10,000 resamples from a seeded Generator), the Wilcoxon signed-rank p (NaN when
    every difference is zero or n < 2), the smallest p that n pairs allow, and a note
    when n is too small for these to mean much."""
    from scipy import stats

    diff = np.asarray(diff, dtype=float)
    diff = diff[np.isfinite(diff)]
    n = len(diff)
    out: dict[str, float | int | str] = {
        "n_pairs": int(n), "mean_diff": float(np.mean(diff)) if n else np.nan,
        "median_diff": float(np.median(diff)) if n else np.nan,
        "ci_low": np.nan, "ci_high": np.nan, "wilcoxon_p": np.nan,
        "min_possible_p": min_wilcoxon_p(int(np.count_nonzero(diff))),
        "note": small_sample_note(n)}
    if n >= 2:
        rng = np.random.default_rng(rng_seed)
        idx = rng.integers(0, n, (BOOTSTRAP_RESAMPLES, n))
        means = diff[idx].mean(axis=1)
        out["ci_low"], out["ci_high"] = (float(x) for x in np.percentile(means, [2.5, 97.5]))
        if np.any(diff != 0):
            out["wilcoxon_p"] = float(stats.wilcoxon(diff).pvalue)
    return out
