"""Shared helpers for the test suite."""

import numpy as np


def drive(backend, wheels, steps):
    """Apply constant wheel rim speeds for ``steps`` control steps; return all states."""
    wheels = np.asarray(wheels, dtype=float).reshape(-1, 2)
    return [backend.step(wheels) for _ in range(steps)]


def crowd(n, seed, spread=1.5, radius=0.085036758):
    """(n, 3) random non-overlapping poses of foot-bot discs in a square of half-side ``spread``."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        p = rng.uniform(-spread, spread, 2)
        if all(np.hypot(*(p - q)) >= 2 * radius for q in pts):
            pts.append(p)
    return np.column_stack([pts, rng.uniform(-np.pi, np.pi, n)])
