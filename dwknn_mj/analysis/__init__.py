"""Reading a sweep back: Figure 3 (optionally over the ARGoS band), summary tables, the
validation against a reference, and paired comparisons along any grid key.

``sweepdata``  loading a sweep generically (grid keys, metric columns), time points
``figures``    Figure 3, the reference overlay, ``plot_sweep``
``tables``     summary tables at times the runs have
``validate``   where each backend's median falls against the reference quartiles
``compare``    paired differences (bootstrap CI, Wilcoxon p), divergence, health
``stats``      the paired statistics and what small n does to them
"""

from .compare import compare, divergence, pair_runs
from .figures import figure3, figure3_panel, figure3_reference, plot_sweep
from .stats import paired_stats
from .sweepdata import band, load_sweep, metric_columns, resolve_steps
from .tables import summary_table
from .validate import validate_sweep

__all__ = ["band", "compare", "divergence", "figure3", "figure3_panel", "figure3_reference",
           "load_sweep", "metric_columns", "pair_runs", "paired_stats", "plot_sweep",
           "resolve_steps", "summary_table", "validate_sweep"]
