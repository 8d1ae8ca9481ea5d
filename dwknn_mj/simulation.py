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
from .results import recorded_steps
from .sensing.rab import RabEmulator, step_rng

PLACEMENT_STREAM = 0x504C_4143  # "PLAC"
CONTROLLER_STREAM = 0x4354_524C  # "CTRL"
# Arrays the loop itself records; telemetry may not take these names. ``contacts`` (S+1,)
# is the backend's per-step body contact count, where the backend reports one.
LOOP_ARRAYS = ("pose", "ground_speed", "contacts")
METRICS_BLOCK = 256  # full-rate steps kept in memory before their metrics are computed


class RowStore:
    """Named arrays filled one row (or block of rows) at a time, up to ``capacity`` rows.

    Each name's array is allocated at its first row, with that row's shape and dtype, so
    a store holds whatever is recorded (pose, any controller's telemetry, metric columns).
    ``rows`` is how many rows are filled. Checkpoints write only the rows added since the
    last one (:mod:`dwknn_mj.checkpoint`), so a store's cost on disk grows with the run,
    not with the number of checkpoints.
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.rows = 0
        self.arrays: dict[str, np.ndarray] = {}

    def append(self, row: dict[str, np.ndarray]) -> None:
        """Add one row: each value is that name's row (any shape, same every time)."""
        arrays = self.arrays
        if arrays and self.rows < self.capacity and row.keys() == arrays.keys():
            # Once allocated, a row is one assignment per name (extend's checks, once per
            # step, cost more than the copies themselves).
            r = self.rows
            for name, value in row.items():
                arrays[name][r] = value
            self.rows = r + 1
            return
        self.extend({k: np.asarray(v)[None] for k, v in row.items()})

    def extend(self, block: dict[str, np.ndarray]) -> None:
        """Add a block of rows: each value is (B, ...) for the same B."""
        if not block:
            return
        lengths = {len(v) for v in block.values()}
        if len(lengths) != 1:
            raise ValueError(f"blocks of different lengths {sorted(lengths)}")
        b = lengths.pop()
        if self.rows + b > self.capacity:
            raise ValueError(f"{self.rows + b} rows exceed the capacity {self.capacity}")
        if self.arrays and set(block) != set(self.arrays):
            raise ValueError(f"names {sorted(block)} differ from {sorted(self.arrays)}")
        for name, value in block.items():
            value = np.asarray(value)
            if name not in self.arrays:
                self.arrays[name] = np.zeros((self.capacity, *value.shape[1:]), dtype=value.dtype)
            self.arrays[name][self.rows:self.rows + b] = value
        self.rows += b

    def view(self) -> dict[str, np.ndarray]:
        """The filled rows of each array (views, no copy), in the order first recorded."""
        return {k: v[:self.rows] for k, v in self.arrays.items()}

    def since(self, start: int) -> dict[str, np.ndarray]:
        """Rows ``start:rows`` of each array (views)."""
        return {k: v[start:self.rows] for k, v in self.arrays.items()}


@dataclass
class Run:
    """A finished run, as arrays.

    pose       (R, N, 3) x, y, yaw sensed at each recorded step (R = S+1 unless thinned)
    telemetry  what the loop and the controller recorded, each (R, N, ...): the loop's
               ``ground_speed`` (measured forward speed, m/s) and ``contacts`` (R,) (body
               contacts the backend reported per step), and the controller's own
               (DW-KNN: ``links`` (S+1, N, K) neighbour ids, -1 where fewer than K;
               ``density`` (S+1, N); ``speed`` (S+1, N) commanded forward speed)
    metrics    columns of metrics.csv, each (S+1,)
    timing     seconds spent per stage over the whole run (setup: model build and reset)
    health     counters from the backend (contacts, penetration, slip, tilt)
    steps      the step of each row of ``pose`` and the telemetry: every step, or with
               ``record_every = K`` steps 0, K, 2K, ... and the last (metrics: every step)

    Telemetry reads as attributes too: ``run.links`` is ``run.telemetry["links"]``.
    """

    config: RunConfig
    pose: np.ndarray
    telemetry: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    timing: dict[str, float] = field(default_factory=dict)
    health: dict[str, float] = field(default_factory=dict)
    steps: np.ndarray | None = None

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


# Simulation attributes built from the configuration, not saved in a checkpoint.
REBUILT = frozenset({"cfg", "controller", "backend", "rab", "requires", "name", "poses0"})


def controller_state(controller: Any) -> Any:
    """What a checkpoint saves of a controller: its ``state_dict()`` if it has one, else
    its instance attributes (``vars``), which must then pickle."""
    hook = getattr(controller, "state_dict", None)
    return hook() if callable(hook) else dict(vars(controller))


def load_controller_state(controller: Any, state: Any) -> None:
    """Inverse of :func:`controller_state` on a controller freshly built and reset."""
    hook = getattr(controller, "load_state_dict", None)
    if callable(hook):
        hook(state)
    else:
        vars(controller).update(state)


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
        metrics.check_controller_metrics(controller, self.name)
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
        # What trajectory.npz keeps (every record_every-th step and the last), the metric
        # columns (every step), and the full-rate steps whose metrics are not computed yet.
        self.recorded = RowStore(len(recorded_steps(steps, cfg.record_every)))
        self.metric_rows = RowStore(steps + 1)
        self._block: list[dict[str, np.ndarray]] = []
        self._block_start = 0
        self._has_contacts = "contacts" in self.state.info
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
        own = self._record(action.telemetry, step)
        row = {"pose": self.state.pose, **own, "ground_speed": self.state.speed}
        if self._has_contacts:
            row["contacts"] = np.int64(self.state.info.get("contacts", 0))
        if step % cfg.record_every == 0 or step == cfg.steps:
            self.recorded.append(row)
        # Full-rate rows wait (copied: a controller may reuse its arrays) until a block's
        # metrics are computed, so memory stays bounded however long the run.
        self._block.append({k: np.array(v, copy=True) for k, v in row.items()})
        if len(self._block) >= METRICS_BLOCK or step == cfg.steps:
            self._flush_metrics()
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

    def _record(self, telemetry: dict[str, np.ndarray], step: int) -> dict[str, np.ndarray]:
        """The controller's telemetry for this step as arrays, checked against its first."""
        who = f"controller '{self.name}'"
        if not isinstance(telemetry, dict):
            raise ControllerError(f"{who} returned telemetry that is not a dict at step {step}")
        shapes = self.__dict__.setdefault("_telemetry_shapes", {})
        own: dict[str, np.ndarray] = {}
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
            if key not in shapes:
                shapes[key] = (arr.shape, arr.dtype)
            elif shapes[key][0] != arr.shape:
                raise ControllerError(f"{who} telemetry '{key}' changed shape to {arr.shape} at "
                                      f"step {step}; it was {shapes[key][0]}")
            own[key] = arr.astype(shapes[key][1], copy=False)
        return own

    def _flush_metrics(self) -> None:
        """Compute the metrics of the full-rate steps held back, append them, drop the rows.

        Every metric is a function of one step's data, so computing them a block at a time
        gives the same columns as computing them over the whole run at once."""
        if not self._block:
            return
        t0 = time.perf_counter()
        block = {k: np.stack([row[k] for row in self._block]) for k in self._block[0]}
        pose = block.pop("pose")
        series = metrics.timeseries(pose, block, self.cfg, self.controller)
        series["step"] = np.arange(self._block_start, self._block_start + len(pose))
        self.metric_rows.extend(series)
        self._block_start += len(pose)
        self._block = []
        self.timing["metrics"] += time.perf_counter() - t0

    # -- checkpoints -------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything that changes during the run, to continue it later: the backend's and
        the RAB's state, the controller's (:func:`controller_state`), and every attribute of
        this object except those rebuilt from the configuration (:data:`REBUILT`) - the
        recorded rows, metric columns, counters, timings, the current step and state.
        Held back metric rows are computed first, so the state holds none.

        The values are the live objects (no copies): serialise them before stepping on."""
        if self.step_index < 0:
            raise RuntimeError("state_dict() needs reset() first")
        self._flush_metrics()
        state = {k: v for k, v in vars(self).items() if k not in REBUILT}
        state["backend"] = self.backend.get_state()
        state["rab"] = None if self.rab is None else self.rab.get_state()
        state["controller"] = controller_state(self.controller)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> Observation | None:
        """Continue from :meth:`state_dict` of a run of the same configuration: restore it
        (building the physics first if :meth:`reset` was not called) and return the
        observation of the step to decide next (None if that run was done)."""
        if self.step_index < 0:
            self.reset()
        state = dict(state)
        self.backend.set_state(state.pop("backend"))
        rab = state.pop("rab")
        if (rab is None) != (self.rab is None):
            raise ValueError("the state's RAB does not match this run's controller")
        if rab is not None:
            self.rab.set_state(rab)
        load_controller_state(self.controller, state.pop("controller"))
        vars(self).update(state)
        return None if self.done else self._observe(count_rays=False)

    def close(self) -> None:
        """Release the backend."""
        self.backend.close()

    def result(self, partial: bool = False) -> Run:
        """The :class:`Run`, with its metrics, once the run is done; with ``partial``, the
        steps done so far (a run stopped early, e.g. a viewer window closed), recorded as a
        run of that many steps."""
        if partial and not self.done and self.step_index > 0:
            self._flush_metrics()
            self.cfg = dataclasses.replace(self.cfg, steps=self.step_index - 1)
            kept = len(recorded_steps(self.cfg.steps, self.cfg.record_every))
            if kept != self.recorded.rows:  # the last step done was not a recorded one
                self.cfg = dataclasses.replace(self.cfg, record_every=1)
                raise RuntimeError("a thinned run can only be cut at a recorded step")
            self.step_index = self.cfg.steps + 1
        if not self.done:
            raise RuntimeError("result() needs a finished run")
        t = dict(self.timing)
        t["physics"] -= t["proximity"]
        series = self.metric_rows.view()
        series = {"step": series.pop("step"), **series}
        health = dict(self.health)
        if health["slip_samples"]:
            health["slip_mean"] = health["slip_sum"] / health["slip_samples"]
        health.pop("slip_sum")
        recorded = self.recorded.view()
        pose = recorded.pop("pose")
        return Run(self.cfg, pose, recorded, series, t, health,
                   recorded_steps(self.cfg.steps, self.cfg.record_every))


def simulate(cfg: RunConfig, progress: Callable[[int, int], None] | None = None,
             on_step: Callable[[int, np.ndarray, dict[str, np.ndarray]], None] | None = None,
             poses: np.ndarray | None = None, controller: Controller | None = None) -> Run:
    """Run ``cfg`` to the end and return the :class:`Run`.

    ``progress(step, steps)`` is called after each step; ``on_step(step, pose,
    telemetry)`` lets a caller (the live video writer) see each step as it happens, with
    this step's telemetry. ``poses`` overrides the seeded initial placement;
    ``controller`` (an instance) replaces the configured one.
    """
    from .checkpoint import drive  # the one step loop; without a checkpointer here

    sim = Simulation(cfg, controller=controller, poses=poses)
    try:
        obs = sim.reset()
    except BaseException:
        sim.close()
        raise
    return drive(sim, obs, None, progress=progress, on_step=on_step)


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
