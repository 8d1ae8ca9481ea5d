"""The narrow interface every controller honours.

A controller is a class with a ``Params`` dataclass (its parameters, with defaults), a
``requires()`` declaration (which sensors, how many payload bytes, how much RAB range),
``reset(n, rng)`` before a run and ``step(obs) -> Action`` once per control step. It sees
only an :class:`Observation` and never the physics underneath, so the same controller
runs on every backend. Vectorised over robots is the fast path and is allowed, but each
robot's row may depend only on that robot's own row of the observation and its own state
(``tests/test_controller_interface.py`` permutes the robots to check it).

Checkpoints (``dwknn run --checkpoint-every``, ``--resume``) save a controller between two
steps with ``state_dict()`` and restore it with ``load_state_dict()``; the defaults pickle
its instance attributes, so a controller whose state is plain data needs nothing more. Its
randomness must come from the ``rng`` given to ``reset`` (a numpy Generator pickles with
its position), never from global state.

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
    "line_of_sight": "(N,) distance along the heading from the body's edge to the robot the ray "
                     "meets first, inf where a wall comes first; a binary sensor of range R "
                     "reads distance < R",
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
    """Base class of controllers; subclass it, set ``name`` and ``Params`` (and
    ``metrics``, if it has its own), implement ``requires``, ``reset`` and ``step``.

    ``params`` is an instance of ``Params`` (validated), ``robot`` the robot's constants,
    ``dt`` the control step in seconds.
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type] = NoParams
    # The controller's own metrics.csv columns: functions (pose, telemetry, cfg) ->
    # {column: (S+1,) array}, given the run's config with this controller's parameters
    # (see dwknn_mj.metrics; DW-KNN's F_w and AMDE are in control/dwknn_metrics.py).
    metrics: ClassVar[tuple] = ()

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

    def state_dict(self) -> Any:
        """What a checkpoint saves of this controller between two steps, so that a resumed
        run continues bit for bit. The default is every instance attribute (``vars``), which
        must then pickle: numpy arrays, numbers, lists, dicts, dataclasses, generators.
        Override it together with :meth:`load_state_dict` when some state does not pickle
        (an open file, a handle to a compiled model) or is rebuilt from the parameters."""
        return dict(vars(self))

    def load_state_dict(self, state: Any) -> None:
        """Restore :meth:`state_dict` into a controller built with the same parameters and
        ``reset`` for the same ``n``."""
        vars(self).update(state)
