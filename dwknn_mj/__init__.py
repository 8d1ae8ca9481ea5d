"""dwknn-mj: a physics-faithful MuJoCo testbed for swarm robotics.

Pipeline, one module each: ``config`` -> ``placement`` -> ``world`` (MJCF) ->
``backends`` (dynamic MuJoCo or kinematic) -> ``sensing`` (proximity rays in the backend,
RAB emulator) -> ``control`` (DW-KNN) -> ``simulation`` (the loop) -> ``metrics`` ->
``results`` (run folders) -> ``render`` / ``analysis``. ``cli`` is the ``dwknn`` command.
"""

__version__ = "0.1.0"

from .config import ConfigError, RunConfig, make_config  # noqa: E402
from .simulation import Run, simulate  # noqa: E402

__all__ = ["ConfigError", "Run", "RunConfig", "make_config", "simulate", "__version__"]
