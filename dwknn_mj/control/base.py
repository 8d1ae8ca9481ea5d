"""The narrow interface every controller honours.

A controller is a class with a ``Params`` dataclass (its parameters, with defaults), a
``requires()`` declaration (which sensors, how many payload bytes, how much RAB range),
``reset(n, rng)`` before a run and ``step(obs) -> Action`` once per control step. It sees
only an :class:`Observation` and never the physics underneath, so the same controller
runs on every backend. Vectorised over robots is the fast path and is allowed, but each
robot's row may depend only on that robot's own row of the observation and its own state
(``tests/test_controller_interface.py`` permutes the robots to check it).

``docs/controllers.md`` walks through writing one; ``experiments/random_walk.py`` is a
complete example.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..config import RobotParams
from ..sensing.rab import Messages

# Sensors a controller may declare. "rab" is the range-and-bearing emulator (shared by all
# backends); the others are computed by the backend, and only when declared.
SENSORS: dict[str, str] = {
    "proximity": "the ring of proximity rays: (N, R) distance from the body surface, inf = no hit",
    "rab": "range-and-bearing messages: sender, range, bearing and payload bytes",
    "wheel_speeds": "(N, 2) wheel rim speeds [left, right] measured by the encoders, m/s",
    "line_of_sight": "(N,) bool: the ray along the heading, from the body's edge, hits a robot",
}


class ControllerError(RuntimeError):
    """A controller failed during a run: it raised, or returned an unusable action."""


@dataclass(frozen=True)
class Requirements:
    """What a controller needs from the run; checked before the first step.

    sensors        names from :data:`SENSORS`
    payload_bytes  bytes each robot broadcasts per step (0: it broadcasts nothing)
    rab_range      least RAB range it needs, m (None: whatever the run has)
    """

    sensors: tuple[str, ...] = ()
    payload_bytes: int = 0
    rab_range: float | None = None


@dataclass
class Observation:
    """What the robots sense at one control step (only what the controller declared).

    messages   RAB messages received this step (None without "rab")
    proximity  (N, R) distances from the body surface, inf where no hit (None without it)
    step       the control step index, 0 at reset
    dt         the control step, s
    sensors    any other declared sensor by name, e.g. "wheel_speeds" (N, 2)
    """

    messages: Messages | None
    proximity: np.ndarray | None
    step: int
    dt: float = 0.1
    sensors: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class Action:
    """What the controller decides at one control step.

    wheels     (N, 2) wheel rim speeds [left, right], m/s
    payload    (N, P) uint8, what each robot broadcasts for the next step (None: nothing)
    telemetry  per-robot arrays (N, ...) the run records under these names, e.g. DW-KNN's
               "links" (N, K), "density" (N,) and "speed" (N,); same names and shapes every step
    """

    wheels: np.ndarray
    payload: np.ndarray | None = None
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        # a.links, a.density, ...: telemetry by attribute, for convenience in tests and scripts
        telemetry = self.__dict__.get("telemetry", {})
        if name in telemetry:
            return telemetry[name]
        raise AttributeError(name)


@dataclass
class NoParams:
    """For controllers without parameters."""


class Controller:
    """Base class of controllers; subclass it, set ``name`` and ``Params``, implement
    ``requires``, ``reset`` and ``step``.

    ``params`` is an instance of ``Params`` (validated), ``robot`` the robot's constants,
    ``dt`` the control step in seconds.
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type] = NoParams

    def __init__(self, params: Any, robot: RobotParams, dt: float):
        self.params = params
        self.robot = robot
        self.dt = dt

    @classmethod
    def check_params(cls, params: Any, n: int) -> None:
        """Raise :class:`~dwknn_mj.config.ConfigError` for a bad parameter (name, value,
        what is allowed); ``n`` is the swarm size. Types are checked before this."""

    def requires(self) -> Requirements:
        """The sensors, payload size and RAB range this controller needs."""
        return Requirements()

    def reset(self, n: int, rng: np.random.Generator) -> None:
        """Forget everything: a new run of ``n`` robots starts; ``rng`` is this run's
        controller stream (seeded from the run's seed)."""

    def step(self, obs: Observation) -> Action:
        """The action for this control step."""
        raise NotImplementedError
