"""Controllers: pure, vectorised over robots, backend-agnostic.

A controller sees only :class:`~dwknn_mj.control.base.Observation` (RAB messages,
proximity readings) and returns :class:`~dwknn_mj.control.base.Action` (wheel rim speeds,
selected links, what to broadcast). New controllers are new modules here; register them in
``CONTROLLERS`` below.
"""

from .base import Action, Controller, Observation
from .controller import DWKNNController

CONTROLLERS: dict[str, type] = {"dwknn": DWKNNController, "knn": DWKNNController}

__all__ = ["Action", "Controller", "Observation", "DWKNNController", "CONTROLLERS"]
