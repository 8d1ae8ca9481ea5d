"""dwknn-mj: a physics-faithful MuJoCo testbed for swarm robotics.

Pipeline, one module each: ``config`` -> ``placement`` -> ``world`` (MJCF) ->
``backends`` (dynamic MuJoCo or kinematic) -> ``sensing`` (proximity rays in the backend,
RAB emulator) -> ``control`` (DW-KNN) -> ``simulation`` (the loop) -> ``metrics`` ->
``results`` (run folders) -> ``render`` / ``analysis``. ``cli`` is the ``dwknn`` command.
"""

__version__ = "0.1.0"

_LAZY = {"ConfigError": "config", "RunConfig": "config", "make_config": "config",
         "Run": "simulation", "simulate": "simulation"}


def __getattr__(name: str):
    # Loaded on first use (numpy, numba, MuJoCo), so that ``dwknn`` installs its signal
    # handlers before any heavy import.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'dwknn_mj' has no attribute {name!r}")


__all__ = ["ConfigError", "Run", "RunConfig", "make_config", "simulate", "__version__"]
