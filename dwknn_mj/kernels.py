"""Compatibility shim: the compiled kernels now live beside the stage they serve.

Cell lists and the slab test are in ``_geometry_kernels.py``, the RAB's kernels in
``sensing/_rab_kernels.py``, the backends' in ``backends/_kinematic_kernels.py`` and
``backends/_dynamic_kernels.py``, DW-KNN's in ``control/``, the metrics' in ``metrics/``.
This module only re-exports the cell-list helpers for code not yet updated; delete it
once nothing imports it.
"""

from ._geometry_kernels import cell_grid as _cell_grid
from ._geometry_kernels import neighbours_csr

HAVE_NUMBA = True  # numba is a hard dependency

__all__ = ["HAVE_NUMBA", "_cell_grid", "neighbours_csr"]
