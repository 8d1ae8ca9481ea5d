"""The run loop: backend -> sensing -> controller -> backend, then metrics.

``simulate(cfg)`` is the whole Python API of a run: it places the robots, runs the
configured backend, and returns a :class:`Run` holding the trajectory, the links, the
metrics and the timings. Nothing here knows which physics is underneath.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import metrics
from .backends import make_backend
from .config import RunConfig, validate
from .control import CONTROLLERS, Observation
from .geometry import arena_boxes
from .placement import random_poses
from .sensing.rab import RabEmulator

PLACEMENT_STREAM = 0x504C_4143  # "PLAC"


@dataclass
class Run:
    """A finished run, as arrays.

    pose     (S+1, N, 3) x, y, yaw sensed at each step
    links    (S+1, N, K) selected neighbour ids, -1 where fewer than K
    density  (S+1, N) each robot's own density estimate
    speed    (S+1, N) commanded forward speed
    metrics  columns of metrics.csv, each (S+1,)
    timing   seconds spent per stage over the whole run (setup: model build and reset)
    health   counters from the backend (contacts, penetration, slip, tilt)
    """

    config: RunConfig
    pose: np.ndarray
    links: np.ndarray
    density: np.ndarray
    speed: np.ndarray
    metrics: dict[str, np.ndarray]
    timing: dict[str, float] = field(default_factory=dict)
    health: dict[str, float] = field(default_factory=dict)


def initial_poses(cfg: RunConfig) -> np.ndarray:
    """The seed's initial poses (same for every backend)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([cfg.seed, PLACEMENT_STREAM])))
    return random_poses(cfg, rng)


def simulate(cfg: RunConfig, progress: Callable[[int, int], None] | None = None,
             on_step: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
             poses: np.ndarray | None = None) -> Run:
    """Run ``cfg`` to the end and return the :class:`Run`.

    ``progress(step, steps)`` is called after each step; ``on_step(step, pose, links,
    density)`` lets a caller (the live video writer) see each step as it happens.
    ``poses`` overrides the seeded initial placement.
    """
    validate(cfg)
    n, steps, k = cfg.n, cfg.steps, cfg.controller.k
    poses = initial_poses(cfg) if poses is None else np.asarray(poses, dtype=float)
    backend = make_backend(cfg)
    rab = RabEmulator(cfg.rab, cfg.robot.body_radius,
                      arena_boxes(cfg.arena.width, cfg.arena.height, cfg.arena.obstacles),
                      cfg.seed)
    controller = CONTROLLERS[cfg.controller.selection](cfg.controller, cfg.robot, cfg.dt)
    rab.reset(n)
    controller.reset(n)

    pose = np.empty((steps + 1, n, 3))
    links = np.full((steps + 1, n, k), -1, dtype=np.int32)
    density = np.empty((steps + 1, n))
    speed = np.empty((steps + 1, n))
    t = {"setup": 0.0, "physics": 0.0, "proximity": 0.0, "rab": 0.0, "controller": 0.0,
         "metrics": 0.0}
    health = {"max_penetration": 0.0, "max_tilt_deg": 0.0, "contacts": 0, "slip_samples": 0,
              "slip_sum": 0.0, "slip_max": 0.0}
    try:
        t0 = time.perf_counter()
        state = backend.reset(poses, cfg.seed)  # builds and compiles the MuJoCo model
        t["setup"] = time.perf_counter() - t0
        t["proximity"] -= state.info.get("t_proximity", 0.0)  # the reset's rays are setup too
        for step in range(steps + 1):
            t["proximity"] += state.info.get("t_proximity", 0.0)
            t0 = time.perf_counter()
            msgs = rab.receive(state.pose, step)
            t1 = time.perf_counter()
            action = controller.step(Observation(msgs, state.proximity, step))
            t2 = time.perf_counter()
            rab.broadcast(action.payload)
            t["rab"] += t1 - t0
            t["controller"] += t2 - t1
            pose[step] = state.pose
            links[step] = action.links
            density[step] = action.density
            speed[step] = action.speed
            if on_step is not None:
                on_step(step, state.pose, action.links, action.density)
            if step < steps:
                t0 = time.perf_counter()
                state = backend.step(action.wheels)
                t["physics"] += time.perf_counter() - t0
                _account(health, state, action.wheels)
            if progress is not None:
                progress(step, steps)
    finally:
        backend.close()
    t["physics"] -= t["proximity"]
    t0 = time.perf_counter()
    series = metrics.timeseries(pose, links, cfg.controller.h, cfg.controller.d0,
                                cfg.robot.body_radius)
    t["metrics"] = time.perf_counter() - t0
    if health["slip_samples"]:
        health["slip_mean"] = health["slip_sum"] / health["slip_samples"]
    health.pop("slip_sum")
    return Run(cfg, pose, links, density, speed, series, t, health)


def _account(health: dict, state, wheels: np.ndarray) -> None:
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
