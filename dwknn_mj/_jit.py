"""The one numba decorator every compiled kernel uses: cached to disk, GIL released.

Kernels live beside the stage they serve (``control/_dwknn_kernels.py``, ...); each has a
plain numpy twin kept as the readable reference that the tests compare it with.
"""

import numba

njit = numba.njit(cache=True, nogil=True)
