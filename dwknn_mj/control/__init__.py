"""Controllers: pure, vectorised over robots, backend-agnostic.

A controller sees only :class:`~dwknn_mj.control.base.Observation` (the sensors it
declared) and returns :class:`~dwknn_mj.control.base.Action` (wheel rim speeds, what to
broadcast, telemetry to record). A new controller is a new module, here or anywhere:
``--controller path/to/file.py:Class`` runs it; ``registry.SHIPPED`` names the shipped ones.
"""

from .base import (
    SENSORS,
    Action,
    Controller,
    ControllerError,
    NoParams,
    Observation,
    Requirements,
)
from .dwknn import DWKNNController, DWKNNParams, KNNController
from .registry import available, load_controller

__all__ = ["SENSORS", "Action", "Controller", "ControllerError", "NoParams", "Observation",
           "Requirements", "DWKNNController", "DWKNNParams", "KNNController", "available",
           "load_controller"]
