"""Shared helpers for the test suite."""

import numpy as np


def drive(backend, wheels, steps):
    """Apply constant wheel rim speeds for ``steps`` control steps; return all states."""
    wheels = np.asarray(wheels, dtype=float).reshape(-1, 2)
    return [backend.step(wheels) for _ in range(steps)]
