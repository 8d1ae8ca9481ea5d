"""Physics backends behind one interface: ``reset(poses, seed)`` and ``step(wheels)``.

``make_backend(cfg)`` picks one by ``cfg.backend``. A new physics engine is a new module
here implementing :class:`~dwknn_mj.backends.base.Backend`.
"""

from __future__ import annotations

from ..config import RunConfig
from .base import Backend, PhysicsError, State


def make_backend(cfg: RunConfig) -> Backend:
    """The backend named by ``cfg.backend``."""
    if cfg.backend == "kinematic":
        from .kinematic import KinematicBackend

        return KinematicBackend(cfg)
    if cfg.backend == "dynamic":
        from .dynamic import DynamicBackend

        return DynamicBackend(cfg)
    raise ValueError(f"unknown backend {cfg.backend!r}")


__all__ = ["Backend", "PhysicsError", "State", "make_backend"]
