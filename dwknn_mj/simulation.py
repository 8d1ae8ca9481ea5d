"""The run loop: backend -> sensing -> controller -> backend, then metrics.

:class:`Simulation` is one run, step by step (``reset``, then ``advance(action)`` until
``done``); ``simulate(cfg)`` runs one to the end with the configured controller and
returns a :class:`Run` holding the trajectory, the controller's telemetry, the metrics and
the timings. Nothing here knows which physics is underneath or which controller is on top:
what the controller declared it needs (``Controller.requires``) is what it is given.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import metrics
from .backends import make_backend
from .config import ConfigError, ControllerConfig, RunConfig, validate
from .control import (
    Action,
    Controller,
    ControllerError,
    NoParams,
    Observation,
    load_controller,
)
from .control.registry import check_controller_class, check_requirements
from .geometry import arena_boxes
from .placement import random_poses
from .sensing.rab import RabEmulator, step_rng

PLACEMENT_STREAM = 0x504C_4143  # "PLAC"
CONTROLLER_STREAM = 0x4354_524C  # "CTRL"
# Arrays the loop itself records; telemetry may not take these names.
LOOP_ARRAYS = ("pose", "ground_speed")


@dataclass
class Run:
    """A finished run, as arrays.

    pose       (S+1, N, 3) x, y, yaw sensed at each step
    telemetry  what the loop and the controller recorded, each (S+1, N, ...): the loop's
               ``ground_speed`` (measured forward speed, m/s), and the controller's own
               (DW-KNN: ``links`` (S+1, N, K) neighbour ids, -1 where fewer than K;
               ``density`` (S+1, N); ``speed`` (S+1, N) commanded forward speed)
    metrics    columns of metrics.csv, each (S+1,)
    timing     seconds spent per stage over the whole run (setup: model build and reset)
    health     counters from the backend (contacts, penetration, slip, tilt)

    Telemetry reads as attributes too: ``run.links`` is ``run.telemetry["links"]``.
    """

    config: RunConfig
    pose: np.ndarray
    telemetry: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    timing: dict[str, float] = field(default_factory=dict)
    health: dict[str, float] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        telemetry = self.__dict__.get("telemetry", {})
        if name in telemetry:
            return telemetry[name]
        raise AttributeError(name)


def initial_poses(cfg: RunConfig) -> np.ndarray:
    """The seed's initial poses (same for every backend)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([cfg.seed, PLACEMENT_STREAM])))
    return random_poses(cfg, rng)


def make_controller(cfg: RunConfig) -> Controller:
    """The configured controller, built from its validated parameters."""
    cls = load_controller(cfg.controller.name)
    try:
        return cls(cfg.controller.params, cfg.robot, cfg.dt)
    except Exception as exc:  # the user's constructor: a bad spec, reported as such
        raise ConfigError(f"controller '{cfg.controller.name}' could not be built: "
                          f"{type(exc).__name__}: {exc}") from exc


class Simulation:
    """One run, step by step.

    ``reset()`` places the robots and returns the first :class:`Observation`; then, for
    each step, the caller decides an :class:`Action` (``simulate`` asks the controller) and
    ``advance(action)`` records it, moves the physics one control step and returns the
    next observation, until ``done``. ``result()`` computes the metrics and returns the
    :class:`Run`. ``controller`` may be an instance (its own parameters), else the
    configured one is built; ``poses`` overrides the seeded initial placement.
    """

    def __init__(self, cfg: RunConfig, controller: Controller | None = None,
                 poses: np.ndarray | None = None):
        validate(cfg)
        if controller is None:
            controller = make_controller(cfg)
        else:  # record what actually runs: the instance's class and parameters
            cls = type(controller)
            check_controller_class(cls, cls.__name__)
            params = getattr(controller, "params", None)
            cfg = copy.deepcopy(cfg)
            cfg.controller = ControllerConfig(
                name=f"{cls.__module__}:{cls.__qualname__}",
                params=params if dataclasses.is_dataclass(params) else NoParams())
        self.cfg = cfg
        self.controller = controller
        self.name = getattr(controller, "name", "") or type(controller).__name__
        try:
            self.requires = controller.requires()
        except Exception as exc:
            raise ConfigError(f"controller '{self.name}': requires() raised "
                              f"{type(exc).__name__}: {exc}") from exc
        sensors = set(self.requires.sensors)
        self.backend = make_backend(cfg, frozenset(sensors - {"rab"}))
        provided = set(self.backend.sensors) | {"rab"}
        check_requirements(self.requires, self.name, provided, cfg.backend, cfg.rab.range,
                           cfg.rab.payload_bytes)
        self.rab = None
        if "rab" in sensors:
            self.rab = RabEmulator(cfg.rab, cfg.robot.body_radius,
                                   arena_boxes(cfg.arena.width, cfg.arena.height,
                                               cfg.arena.obstacles),
                                   cfg.seed, payload_bytes=self.requires.payload_bytes)
        self.poses0 = initial_poses(cfg) if poses is None else np.asarray(poses, dtype=float)
        self.step_index = -1
        self.state = None
        self.timing = {"setup": 0.0, "physics": 0.0, "proximity": 0.0, "rab": 0.0,
                       "controller": 0.0, "metrics": 0.0}
        self.health = {"max_penetration": 0.0, "max_tilt_deg": 0.0, "contacts": 0,
                       "slip_samples": 0, "slip_sum": 0.0, "slip_max": 0.0}

    @property
    def done(self) -> bool:
        """True once the last step (``cfg.steps``) has been recorded."""
        return self.step_index > self.cfg.steps

    # -- the loop ----------------------------------------------------------------------
    def reset(self) -> Observation:
        """Place the robots at rest and return the step-0 observation."""
        cfg, n = self.cfg, self.cfg.n
        t0 = time.perf_counter()
        self.state = self.backend.reset(self.poses0, cfg.seed)  # builds the MuJoCo model
        self.timing["setup"] = time.perf_counter() - t0
        if self.rab is not None:
            self.rab.reset(n)
        rng = step_rng(cfg.seed, 0, CONTROLLER_STREAM)
        try:
            self.controller.reset(n, rng)
        except Exception as exc:
            raise ControllerError(f"controller '{self.name}' raised {type(exc).__name__} in "
                                  f"reset: {exc}") from exc
        steps = cfg.steps
        self.pose = np.empty((steps + 1, n, 3))
        self.telemetry: dict[str, np.ndarray] = {"ground_speed": np.empty((steps + 1, n))}
        self.last_wheels = np.zeros((n, 2))
        self.step_index = 0
        return self._observe(count_rays=False)

    def _observe(self, count_rays: bool = True) -> Observation:
        state, step = self.state, self.step_index
        if count_rays:  # the reset's rays belong to setup
            self.timing["proximity"] += state.info.get("t_proximity", 0.0)
        msgs = None
        if self.rab is not None:
            t0 = time.perf_counter()
            msgs = self.rab.receive(state.pose, step)
            self.timing["rab"] += time.perf_counter() - t0
        sensors = dict(state.sensors)
        if "wheel_speeds" in self.requires.sensors:
            rim = state.info.get("wheel_rim_speed")
            sensors["wheel_speeds"] = self.last_wheels.copy() if rim is None else rim
        return Observation(msgs, state.proximity, step, self.cfg.dt, sensors)

    def decide(self, obs: Observation) -> Action:
        """Ask the controller for this step's action, timing it and checking what it gives."""
        t0 = time.perf_counter()
        try:
            action = self.controller.step(obs)
        except Exception as exc:
            raise ControllerError(f"controller '{self.name}' raised {type(exc).__name__} at "
                                  f"step {obs.step}: {exc}") from exc
        self.timing["controller"] += time.perf_counter() - t0
        return action

    def advance(self, action: Action) -> Observation | None:
        """Record ``action`` for the current step, then (unless it was the last) move the
        physics one control step; the next observation, or None when the run is done."""
        if self.step_index < 0 or self.done:
            raise RuntimeError("advance() needs reset() first and a run that is not done")
        cfg, step = self.cfg, self.step_index
        wheels, payload = self._check_action(action, step)
        if self.rab is not None:
            t0 = time.perf_counter()
            self.rab.broadcast(payload)
            self.timing["rab"] += time.perf_counter() - t0
        self.pose[step] = self.state.pose
        self.telemetry["ground_speed"][step] = self.state.speed
        self._record(action.telemetry, step)
        self.step_index += 1
        if step >= cfg.steps:
            return None
        t0 = time.perf_counter()
        self.state = self.backend.step(wheels)
        self.timing["physics"] += time.perf_counter() - t0
        self.last_wheels = wheels
        _account(self.health, self.state)
        return self._observe()

    def _check_action(self, action: Action, step: int) -> tuple[np.ndarray, np.ndarray | None]:
        n, who = self.cfg.n, f"controller '{self.name}'"
        if not isinstance(action, Action):
            raise ControllerError(f"{who} returned {type(action).__name__} at step {step}; "
                                  "expected an Action")
        try:
            wheels = np.asarray(action.wheels, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ControllerError(f"{who} returned wheel speeds that are not numbers at "
                                  f"step {step}") from exc
        if wheels.shape != (n, 2):
            raise ControllerError(f"{who} returned wheel speeds of shape {wheels.shape} at "
                                  f"step {step}; expected (N, 2) = ({n}, 2)")
        if not np.all(np.isfinite(wheels)):
            bad = int(np.argwhere(~np.isfinite(wheels))[0, 0])
            raise ControllerError(f"{who} returned a non-finite wheel speed for robot {bad} at "
                                  f"step {step}")
        payload = None
        size = self.requires.payload_bytes
        if self.rab is not None:
            if size == 0:
                payload = np.zeros((n, 0), dtype=np.uint8)
            else:
                p = action.payload
                if p is None or np.shape(p) != (n, size):
                    raise ControllerError(f"{who} returned a payload of shape "
                                          f"{None if p is None else np.shape(p)} at step {step}; "
                                          f"expected (N, {size}) = ({n}, {size}) uint8")
                payload = np.asarray(p)
                if payload.dtype != np.uint8:
                    raise ControllerError(f"{who} returned a {payload.dtype} payload at step "
                                          f"{step}; expected uint8 bytes")
        return wheels, payload

    def _record(self, telemetry: dict[str, np.ndarray], step: int) -> None:
        who = f"controller '{self.name}'"
        if not isinstance(telemetry, dict):
            raise ControllerError(f"{who} returned telemetry that is not a dict at step {step}")
        own = self.telemetry
        expected = getattr(self, "_telemetry_keys", None)
        if expected is None:
            for key in telemetry:
                if not isinstance(key, str) or not key.isidentifier() or key in LOOP_ARRAYS:
                    raise ControllerError(f"{who} records telemetry '{key}'; names must be "
                                          f"identifiers other than {', '.join(LOOP_ARRAYS)}")
            self._telemetry_keys = expected = tuple(telemetry)
        elif tuple(telemetry) != expected:
            raise ControllerError(f"{who} recorded telemetry {sorted(telemetry)} at step {step}; "
                                  f"it recorded {sorted(expected)} before")
        for key, value in telemetry.items():
            arr = np.asarray(value)
            if arr.ndim < 1 or arr.shape[0] != self.cfg.n:
                raise ControllerError(f"{who} telemetry '{key}' has shape {arr.shape} at step "
                                      f"{step}; expected one row per robot (N = {self.cfg.n})")
            if key not in own:
                own[key] = np.zeros((self.cfg.steps + 1, *arr.shape), dtype=arr.dtype)
            elif own[key].shape[1:] != arr.shape:
                raise ControllerError(f"{who} telemetry '{key}' changed shape to {arr.shape} at "
                                      f"step {step}; it was {own[key].shape[1:]}")
            own[key][step] = arr

    def close(self) -> None:
        """Release the backend."""
        self.backend.close()

    def result(self) -> Run:
        """The :class:`Run`, with its metrics, once the run is done."""
        if not self.done:
            raise RuntimeError("result() needs a finished run")
        t = dict(self.timing)
        t["physics"] -= t["proximity"]
        t0 = time.perf_counter()
        series = metrics.timeseries(self.pose, self.telemetry, self.cfg)
        t["metrics"] = time.perf_counter() - t0
        health = dict(self.health)
        if health["slip_samples"]:
            health["slip_mean"] = health["slip_sum"] / health["slip_samples"]
        health.pop("slip_sum")
        return Run(self.cfg, self.pose, self.telemetry, series, t, health)


def simulate(cfg: RunConfig, progress: Callable[[int, int], None] | None = None,
             on_step: Callable[[int, np.ndarray, dict[str, np.ndarray]], None] | None = None,
             poses: np.ndarray | None = None, controller: Controller | None = None) -> Run:
    """Run ``cfg`` to the end and return the :class:`Run`.

    ``progress(step, steps)`` is called after each step; ``on_step(step, pose,
    telemetry)`` lets a caller (the live video writer) see each step as it happens, with
    this step's telemetry. ``poses`` overrides the seeded initial placement;
    ``controller`` (an instance) replaces the configured one.
    """
    sim = Simulation(cfg, controller=controller, poses=poses)
    try:
        obs = sim.reset()
        while obs is not None:
            step = obs.step
            action = sim.decide(obs)
            pose = sim.state.pose
            obs = sim.advance(action)
            if on_step is not None:
                on_step(step, pose, action.telemetry)
            if progress is not None:
                progress(step, cfg.steps)
    finally:
        sim.close()
    return sim.result()


def _account(health: dict, state) -> None:
    """Fold one step's backend counters into the run's health summary."""
    info = state.info
    health["contacts"] += int(info.get("contacts", 0))
    health["max_penetration"] = max(health["max_penetration"], info.get("penetration", 0.0))
    health["max_tilt_deg"] = max(health["max_tilt_deg"], info.get("tilt_deg", 0.0))
    rim = info.get("wheel_rim_speed")
    if rim is not None:
        # Slip: how far the ground speed falls short of the wheels' mean rim speed.
        v_rim = rim.mean(axis=1)
        moving = np.abs(v_rim) > 0.01
        if np.any(moving):
            slip = np.abs(1.0 - state.speed[moving] / v_rim[moving])
            health["slip_samples"] += int(moving.sum())
            health["slip_sum"] += float(slip.sum())
            health["slip_max"] = max(health["slip_max"], float(slip.max()))
