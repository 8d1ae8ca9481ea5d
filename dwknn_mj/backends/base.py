"""The backend interface, shared by the dynamic (MuJoCo) and kinematic physics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class PhysicsError(RuntimeError):
    """The simulation reached a state that cannot be trusted (NaN, tipped robot, ...)."""


@dataclass
class State:
    """What a backend reports after reset or a step.

    time       simulated time, s
    pose       (N, 3) x, y, yaw (m, m, rad)
    speed      (N,) measured forward speed, m/s
    proximity  (N, R) distance from the body surface along each ring ray, inf = no hit;
               None when no controller asked for it
    info       backend-specific counters (contacts, slip, ...)
    sensors    other sensors asked for, by name (e.g. "line_of_sight")
    """

    time: float
    pose: np.ndarray
    speed: np.ndarray
    proximity: np.ndarray | None
    info: dict = field(default_factory=dict)
    sensors: dict = field(default_factory=dict)


class Backend(Protocol):
    """Both physics honour this: the same poses and commands give comparable runs.

    A backend is built for the sensors a controller declared (``make_backend(cfg,
    sensors)``) and computes only those; ``sensors`` lists all it can provide.
    """

    n: int
    sensors: frozenset[str]

    def reset(self, poses: np.ndarray, seed: int) -> State:
        """Place the robots at ``poses`` (N, 3), at rest; return the first state."""
        ...

    def step(self, wheels: np.ndarray) -> State:
        """Apply wheel rim speeds (N, 2) [left, right] m/s for one control step."""
        ...

    def close(self) -> None:
        """Release resources."""
        ...
