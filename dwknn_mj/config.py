"""Run configuration as plain dataclasses: Table I, the foot-bot, the arena, the run.

Every number a run depends on lives here, with its default (docs/model.md), so that a run folder's
``config.json`` is the whole story. ``validate`` checks every field and raises
:class:`ConfigError`, whose message names the parameter, its value and the allowed range.
Overrides come as ``name=value`` strings (``--set d0=0.25``) or a TOML file; names may be
bare (``d0``) or dotted (``controller.d0``).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A parameter is missing, unknown or outside its allowed range."""


@dataclass(frozen=True)
class RobotParams:
    """Foot-bot constants (docs/model.md#1-robot-the-foot-bot). SI units."""

    body_radius: float = 0.085036758
    body_height: float = 0.146899733
    wheel_base: float = 0.14
    wheel_radius: float = 0.029112741
    mass: float = 1.6
    n_prox: int = 24
    prox_first_deg: float = 7.5
    prox_step_deg: float = 15.0
    prox_range: float = 0.10
    prox_elevation: float = 0.06
    rab_elevation: float = 0.10

    def prox_angles(self) -> list[float]:
        """Ray angles in the robot frame (rad), counter-clockwise from the heading."""
        return [math.radians(self.prox_first_deg + k * self.prox_step_deg) for k in range(self.n_prox)]


def _default_controller_params() -> Any:
    from .control.registry import load_controller

    return load_controller("dwknn").Params()


@dataclass
class ControllerConfig:
    """Which controller runs (``name``: a shipped name, ``path/file.py:Class``,
    ``package.module:Class`` or an installed plug-in) and its parameters (an instance of
    that controller's ``Params`` dataclass). Read as one table: ``[controller] name = ...``
    plus the parameters; ``cfg.controller.k`` reads a parameter directly."""

    name: str = "dwknn"
    params: Any = field(default_factory=_default_controller_params)

    def __getattr__(self, attr: str) -> Any:
        params = self.__dict__.get("params")
        if attr.startswith("__") or params is None:
            raise AttributeError(attr)
        return getattr(params, attr)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **dataclasses.asdict(self.params)}


@dataclass
class RabParams:
    """Range-and-bearing emulator (docs/model.md#3-range-and-bearing-rab)."""

    range: float = 1.5  # Dr, m, strict: d < range
    noise_std: float = 0.01  # m
    loss: float = 0.03  # probability a message is dropped
    occlusion: bool = True
    payload_bytes: int = 10  # bytes a message can carry (the foot-bot RAB's 10)


@dataclass
class ArenaParams:
    """The arena: a free area centred on the origin, closed by walls
    (docs/model.md#2-arena-and-initial-state)."""

    width: float = 10.0  # m, along x
    height: float = 6.0  # m, along y
    wall_clearance: float = 0.05  # m, least gap body-wall at placement
    body_clearance: float = 0.02  # m, least gap body-body at placement
    # Placement sub-rectangle [xmin, xmax, ymin, ymax]; empty means the whole arena.
    region: list[float] = field(default_factory=list)
    # Interior obstacles, each an axis-aligned box [cx, cy, half_x, half_y]; they block
    # motion, proximity rays and RAB line of sight like the walls do.
    obstacles: list[list[float]] = field(default_factory=list)


@dataclass
class DynamicParams:
    """MuJoCo backend settings (the physics choices themselves are in models/*.xml)."""

    timestep: float = 0.01  # s, physics step; the control step must be a whole multiple
    proximity: str = "raycast"  # "raycast" (MuJoCo rays, broadphase-culled) or "rangefinder"
    tilt_limit_deg: float = 45.0  # a robot tilted more than this has tipped over
    # Physical conditions (dwknn_mj/physical.py); the defaults are the model files' values.
    floor_friction: float = 1.0  # sliding friction of the tyre-floor contact
    torque_limit: float = 0.06  # N m, each wheel servo's torque limit
    payload_mass: float = 0.0  # kg added to each robot, on its top plate


@dataclass
class MetricsParams:
    """What metrics.csv holds beyond the built-in columns, and how clusters are counted."""

    # m: robots whose centres are this close (or closer) are in one cluster. Two touching
    # foot-bots sit 2 r_s = 0.170 m apart; 0.22 m (bodies up to 5 cm apart) also takes in
    # the robots turning on the spot at a cluster's rim, not quite touching, while staying
    # under the 0.26 m or more that DW-KNN's repulsion (L0 = 0.1 m) and links (d0 = 0.3 m)
    # keep between robots: set it to about 0.4 m to count DW-KNN's lattices as clusters.
    cluster_distance: float = 0.22
    # The user's metric functions: "path/to/file.py:func", "package.module:func" or the
    # name of an installed entry point (group "dwknn_mj.metrics"); see dwknn_mj.metrics.
    extra: list[str] = field(default_factory=list)


@dataclass
class RunConfig:
    """Everything a run needs. ``n``, ``steps``, ``seed`` and ``backend`` are the usual knobs."""

    n: int = 50
    steps: int = 2000
    seed: int = 0
    backend: str = "kinematic"
    dt: float = 0.1  # s, control step (ARGoS tick)
    # trajectory.npz keeps steps 0, K, 2K, ... and the last; metrics.csv has every step
    record_every: int = 1
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    rab: RabParams = field(default_factory=RabParams)
    arena: ArenaParams = field(default_factory=ArenaParams)
    dynamic: DynamicParams = field(default_factory=DynamicParams)
    metrics: MetricsParams = field(default_factory=MetricsParams)
    robot: RobotParams = field(default_factory=RobotParams)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict, JSON-ready; the controller as ``{"name": ..., **params}``."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if f.name == "controller" else dataclasses.asdict(value) \
                if dataclasses.is_dataclass(value) else value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict`; unknown keys are errors. The robot section must hold
        the foot-bot constants (it is recorded, not settable)."""
        data = dict(data)
        robot = data.pop("robot", None)
        if robot is not None and robot != dataclasses.asdict(RobotParams()):
            raise ConfigError("section 'robot' differs from the foot-bot constants "
                              "(docs/model.md#1-robot-the-foot-bot)")
        cfg = cls()
        apply_overrides(cfg, flatten(data))
        return cfg


BACKENDS = ("kinematic", "dynamic")
# Settable sections (robot constants are not overridable).
_SECTIONS = ("controller", "rab", "arena", "dynamic", "metrics")
# Names that choose the controller (``selection`` is the name it had before controllers
# were plug-ins, when DW-KNN and KNN were one controller).
_CONTROLLER_NAME_KEYS = ("controller", "controller.name", "run.controller", "selection",
                         "controller.selection")


def _field_index(cfg: RunConfig) -> dict[str, tuple[object, str]]:
    """Map every settable name (bare and dotted) to (owner object, attribute)."""
    index: dict[str, tuple[object, str]] = {}
    for key in _CONTROLLER_NAME_KEYS:
        index[key] = (cfg.controller, "name")
    for f in dataclasses.fields(cfg):
        if f.name in _SECTIONS:
            sub = getattr(cfg, f.name)
            if f.name == "controller":
                sub = sub.params
            for g in dataclasses.fields(sub):
                index[f"{f.name}.{g.name}"] = (sub, g.name)
                index.setdefault(g.name, (sub, g.name))
        elif f.name != "robot":
            index[f.name] = (cfg, f.name)
            index[f"run.{f.name}"] = (cfg, f.name)
    # "range" alone is ambiguous with Python's builtin in user minds; also accept "Dr".
    index["Dr"] = (cfg.rab, "range")
    if "k" in index and index["k"][0] is cfg.controller.params:
        index["K"] = (cfg.controller.params, "k")
    index["N"] = (cfg, "n")
    return index


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested TOML/JSON sections into dotted names."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _coerce(name: str, current: Any, value: Any) -> Any:
    """Convert ``value`` (str from --set, or TOML value) to the type of ``current``."""
    try:
        if isinstance(current, bool):
            if isinstance(value, str):
                low = value.strip().lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
        if isinstance(current, int):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value) if not isinstance(value, str) else int(value.strip())
        if isinstance(current, float):
            return float(value)
        if isinstance(current, list):
            if isinstance(value, str):
                import json

                value = json.loads(value)
            if not isinstance(value, list):
                raise ValueError(value)
            return value
        return str(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"parameter '{name}': cannot read {value!r} as {type(current).__name__}"
        ) from exc


def set_controller(cfg: RunConfig, name: str) -> None:
    """Choose the controller by name; its parameters reset to its defaults unless the new
    controller takes the same parameters (``dwknn`` and ``knn`` do)."""
    from .control.registry import load_controller

    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"parameter 'controller' = {name!r} is not allowed; allowed: a "
                          "controller name, path/to/file.py:Class or package.module:Class")
    cls = load_controller(name.strip())
    if not isinstance(cfg.controller.params, cls.Params):
        cfg.controller.params = cls.Params()
    cfg.controller.name = name.strip()


def apply_overrides(cfg: RunConfig, overrides: dict[str, Any]) -> RunConfig:
    """Set ``name -> value`` pairs on ``cfg`` in place; unknown names suggest the closest.
    The controller's name is applied first, so that its parameters are known."""
    overrides = dict(overrides)
    for key in _CONTROLLER_NAME_KEYS:
        if key in overrides:
            set_controller(cfg, overrides.pop(key))
    index = _field_index(cfg)
    for name, value in overrides.items():
        if name not in index:
            if name.startswith("robot.") or name in {f.name for f in dataclasses.fields(RobotParams)}:
                raise ConfigError(
                    f"parameter '{name}' is a foot-bot constant "
                    "(docs/model.md#1-robot-the-foot-bot) and cannot be set"
                )
            close = difflib.get_close_matches(name, list(index), n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            if name.startswith("controller.") and not close:
                own = [g.name for g in dataclasses.fields(cfg.controller.params)]
                hint = (f"; controller '{cfg.controller.name}' takes "
                        f"{', '.join(own) if own else 'no parameters'}")
            raise ConfigError(f"unknown parameter '{name}'{hint}")
        owner, attr = index[name]
        setattr(owner, attr, _coerce(name, getattr(owner, attr), value))
    return cfg


def parse_set(items: list[str]) -> dict[str, str]:
    """Parse ``--set name=value`` strings."""
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects name=value, got {item!r}")
        name, value = item.split("=", 1)
        out[name.strip()] = value.strip()
    return out


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file into flat dotted overrides (sections [run], [controller], ...)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file '{p}' does not exist")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file '{p}' is not valid TOML: {exc}") from exc
    return flatten(data)


def require(ok: bool, name: str, value: Any, allowed: str) -> None:
    """Raise :class:`ConfigError` naming the parameter, its value and what is allowed,
    unless ``ok``. Controllers use it in their ``check_params``."""
    if not ok:
        raise ConfigError(f"parameter '{name}' = {value!r} is not allowed; allowed: {allowed}")


def _number(value: object) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


_check = require


def _finite_pos(name: str, value: float) -> None:
    _check(isinstance(value, (int, float)) and math.isfinite(value) and value > 0, name, value,
           "a finite number > 0")


def _finite_nonneg(name: str, value: float) -> None:
    _check(isinstance(value, (int, float)) and math.isfinite(value) and value >= 0, name, value,
           "a finite number >= 0")


def validate(cfg: RunConfig) -> RunConfig:
    """Check every parameter; raise :class:`ConfigError` naming the first bad one."""
    _check(isinstance(cfg.n, int) and cfg.n >= 1, "n", cfg.n, "an integer >= 1")
    _check(isinstance(cfg.steps, int) and cfg.steps >= 0, "steps", cfg.steps, "an integer >= 0")
    _check(isinstance(cfg.seed, int) and 0 <= cfg.seed < 2**63, "seed", cfg.seed,
           "an integer in [0, 2^63)")
    _check(cfg.backend in BACKENDS, "backend", cfg.backend, " or ".join(BACKENDS))
    _finite_pos("dt", cfg.dt)
    _check(isinstance(cfg.record_every, int) and not isinstance(cfg.record_every, bool)
           and cfg.record_every >= 1, "record_every", cfg.record_every, "an integer >= 1")

    from .control.registry import load_controller

    load_controller(cfg.controller.name).check_params(cfg.controller.params, cfg.n)

    r = cfg.rab
    _finite_pos("range", r.range)
    _finite_nonneg("noise_std", r.noise_std)
    _check(isinstance(r.loss, (int, float)) and 0.0 <= r.loss <= 1.0, "loss", r.loss,
           "a probability in [0, 1]")

    a = cfg.arena
    _finite_pos("width", a.width)
    _finite_pos("height", a.height)
    _finite_nonneg("wall_clearance", a.wall_clearance)
    _finite_nonneg("body_clearance", a.body_clearance)
    _check(len(a.region) in (0, 4), "region", a.region, "[] or [xmin, xmax, ymin, ymax]")
    if a.region:
        x0, x1, y0, y1 = a.region
        _check(-a.width / 2 <= x0 < x1 <= a.width / 2 and -a.height / 2 <= y0 < y1 <= a.height / 2,
               "region", a.region, f"xmin < xmax within +-{a.width / 2}, ymin < ymax within "
               f"+-{a.height / 2}")
    for ob in a.obstacles:
        _check(len(ob) == 4 and ob[2] > 0 and ob[3] > 0, "obstacles", ob,
               "boxes [cx, cy, half_x, half_y] with positive half sizes")

    d = cfg.dynamic
    _finite_pos("timestep", d.timestep)
    ratio = cfg.dt / d.timestep
    _check(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1, "timestep", d.timestep,
           f"a value that divides the control step dt = {cfg.dt} s a whole number of times")
    _check(d.proximity in ("raycast", "rangefinder"), "proximity", d.proximity,
           "'raycast' or 'rangefinder'")
    _check(0 < d.tilt_limit_deg < 90, "tilt_limit_deg", d.tilt_limit_deg, "0 < value < 90")
    # Below about 0.05 MuJoCo's pyramidal friction cones become ill-conditioned.
    _check(_number(d.floor_friction) and 0.05 <= d.floor_friction <= 5.0, "floor_friction",
           d.floor_friction, "a friction coefficient in [0.05, 5]")
    _check(_number(d.torque_limit) and 0 < d.torque_limit <= 10.0, "torque_limit",
           d.torque_limit, "a torque in (0, 10] N m")
    _check(_number(d.payload_mass) and 0 <= d.payload_mass <= 20.0, "payload_mass",
           d.payload_mass, "a mass in [0, 20] kg")

    from .metrics.plugins import check_extra

    _finite_pos("cluster_distance", cfg.metrics.cluster_distance)
    check_extra(cfg.metrics.extra)
    return cfg


def make_config(toml: str | Path | None = None, overrides: dict[str, Any] | None = None,
                **kwargs: Any) -> RunConfig:
    """Defaults, then a TOML file, then ``overrides``, then keyword arguments; validated."""
    sources = [load_toml(toml) if toml is not None else {}, overrides or {}, kwargs]
    return validate(apply_sources(RunConfig(), sources))


def apply_sources(cfg: RunConfig, sources: list[dict[str, Any]]) -> RunConfig:
    """Apply override dicts in order of precedence (later wins). The controller is chosen
    first, by the last source that names one, so every source's controller parameters
    are read as that controller's."""
    names = [s[k] for s in sources for k in _CONTROLLER_NAME_KEYS if k in s]
    if names:
        set_controller(cfg, names[-1])
    for source in sources:
        apply_overrides(cfg, {k: v for k, v in source.items() if k not in _CONTROLLER_NAME_KEYS})
    return cfg
