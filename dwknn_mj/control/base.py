"""The narrow interface every controller honours."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..sensing.rab import Messages


@dataclass
class Observation:
    """What the robots sense at one control step.

    messages   RAB messages received this step
    proximity  (N, R) distances from the body surface, inf where no hit
    step       the control step index
    """

    messages: Messages
    proximity: np.ndarray
    step: int


@dataclass
class Action:
    """What the controller decides at one control step.

    wheels   (N, 2) wheel rim speeds [left, right], m/s
    links    (N, K) sender ids of the selected neighbours, -1 where fewer than K
    payload  (N, 10) uint8, what each robot broadcasts for the next step
    density  (N,) own SPH density estimate
    speed    (N,) commanded forward speed, m/s
    """

    wheels: np.ndarray
    links: np.ndarray
    payload: np.ndarray
    density: np.ndarray
    speed: np.ndarray


class Controller(Protocol):
    """``reset`` before a run, then ``step`` once per control step."""

    def reset(self, n: int) -> None: ...

    def step(self, obs: Observation) -> Action: ...
