"""The kinematic backend: the ideal differential drive (docs/model.md#7-two-physics-backends).

Each control step the pose follows the exact arc of the commanded wheel speeds; then
bodies (discs) that overlap each other, a wall or an obstacle are pushed apart along the
line of centres (or the wall normal) until no overlap is left. Proximity rays are
intersected with discs and boxes analytically. No inertia, no slip: what the controller
commands is what happens, except where bodies touch.
"""

from __future__ import annotations

import time

import numpy as np

from .. import kernels
from ..config import RunConfig
from ..geometry import arena_boxes, pairs_within, proximity
from .base import State

MAX_RESOLVE_ITERATIONS = 50
OVERLAP_TOLERANCE = 1e-9  # m


def integrate_arc(pose: np.ndarray, wheels: np.ndarray, wheel_base: float, dt: float
                  ) -> np.ndarray:
    """Exact differential-drive motion over ``dt`` for constant rim speeds; (N, 3)."""
    x, y, th = pose[:, 0], pose[:, 1], pose[:, 2]
    v = 0.5 * (wheels[:, 0] + wheels[:, 1])
    w = (wheels[:, 1] - wheels[:, 0]) / wheel_base
    th1 = th + w * dt
    straight = np.abs(w * dt) < 1e-9
    w_safe = np.where(straight, 1.0, w)
    dx = np.where(straight, v * dt * np.cos(th + 0.5 * w * dt),
                  v / w_safe * (np.sin(th1) - np.sin(th)))
    dy = np.where(straight, v * dt * np.sin(th + 0.5 * w * dt),
                  -v / w_safe * (np.cos(th1) - np.cos(th)))
    yaw = np.mod(th1 + np.pi, 2 * np.pi) - np.pi
    return np.column_stack([x + dx, y + dy, yaw])


def resolve_overlaps(pos: np.ndarray, radius: float, boxes: np.ndarray) -> tuple[np.ndarray, int]:
    """Push discs (N, 2) apart and out of boxes; returns (positions, contacts seen)."""
    pos = pos.copy()
    contacts = 0
    lo = boxes[:, :2] - boxes[:, 2:]
    hi = boxes[:, :2] + boxes[:, 2:]
    for it in range(MAX_RESOLVE_ITERATIONS):
        moved = False
        pairs = pairs_within(pos, 2 * radius - OVERLAP_TOLERANCE)
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            d = pos[j] - pos[i]
            dist = np.linalg.norm(d, axis=1)
            # Coincident centres: separate along x, deterministically.
            normal = np.where(dist[:, None] > 1e-12, d / np.maximum(dist, 1e-12)[:, None],
                              np.array([1.0, 0.0]))
            push = 0.5 * (2 * radius - dist)[:, None] * normal
            np.add.at(pos, i, -push)
            np.add.at(pos, j, push)
            moved = True
            if it == 0:
                contacts += len(pairs)
        if len(boxes):
            q = np.clip(pos[:, None, :], lo[None], hi[None])  # closest box point (N, B, 2)
            d = pos[:, None, :] - q
            dist = np.linalg.norm(d, axis=-1)
            ri, bi = np.nonzero(dist < radius - OVERLAP_TOLERANCE)
            if len(ri):
                dd, dist_rb = d[ri, bi], dist[ri, bi]
                outside = dist_rb > 1e-12
                normal = np.zeros((len(ri), 2))
                normal[outside] = dd[outside] / dist_rb[outside, None]
                depth = radius - dist_rb
                # Centre inside a box: leave by the nearest face.
                inside = ~outside
                if np.any(inside):
                    c = pos[ri[inside]]
                    faces = np.stack([c[:, 0] - lo[bi[inside], 0], hi[bi[inside], 0] - c[:, 0],
                                      c[:, 1] - lo[bi[inside], 1], hi[bi[inside], 1] - c[:, 1]], 1)
                    f = np.argmin(faces, axis=1)
                    dirs = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
                    normal[inside] = dirs[f]
                    depth[inside] = faces[np.arange(len(f)), f] + radius
                np.add.at(pos, ri, normal * depth[:, None])
                moved = True
                if it == 0:
                    contacts += len(ri)
        if not moved:
            break
    return pos, contacts


class KinematicBackend:
    """Ideal differential drive with disc collisions and analytic rays."""

    sensors = frozenset({"proximity", "wheel_speeds"})

    def __init__(self, cfg: RunConfig, sensors: frozenset[str] = frozenset({"proximity"})):
        self.cfg = cfg
        self.wanted = frozenset(sensors) & self.sensors
        self.n = cfg.n
        self.robot = cfg.robot
        self.boxes = arena_boxes(cfg.arena.width, cfg.arena.height, cfg.arena.obstacles)
        self.angles = np.asarray(self.robot.prox_angles())
        self.pose = np.zeros((self.n, 3))
        self.time = 0.0

    def _state(self, speed: np.ndarray, info: dict) -> State:
        t0 = time.perf_counter()
        if "proximity" not in self.wanted:
            prox = None
        elif kernels.HAVE_NUMBA:
            prox = kernels.proximity_rays(np.ascontiguousarray(self.pose[:, 0]),
                                          np.ascontiguousarray(self.pose[:, 1]),
                                          np.ascontiguousarray(self.pose[:, 2]), self.angles,
                                          self.robot.body_radius, self.robot.prox_range,
                                          self.boxes)
        else:
            prox = proximity(self.pose, self.angles, self.robot.body_radius,
                             self.robot.prox_range, self.boxes)
        info["t_proximity"] = time.perf_counter() - t0
        return State(self.time, self.pose.copy(), speed, prox, info)

    def reset(self, poses: np.ndarray, seed: int = 0) -> State:
        self.pose = np.array(poses, dtype=float).reshape(self.n, 3)
        self.time = 0.0
        return self._state(np.zeros(self.n), {"contacts": 0})

    def step(self, wheels: np.ndarray) -> State:
        wheels = np.asarray(wheels, dtype=float).reshape(self.n, 2)
        dt = self.cfg.dt
        planned = integrate_arc(self.pose, wheels, self.robot.wheel_base, dt)
        if kernels.HAVE_NUMBA:
            x, y = planned[:, 0].copy(), planned[:, 1].copy()
            contacts = kernels.resolve_overlaps(x, y, self.robot.body_radius, self.boxes,
                                                OVERLAP_TOLERANCE, MAX_RESOLVE_ITERATIONS)
            pos = np.column_stack([x, y])
        else:
            pos, contacts = resolve_overlaps(planned[:, :2], self.robot.body_radius, self.boxes)
        # Forward speed: the commanded one, scaled down where a collision cut the motion.
        want = np.linalg.norm(planned[:, :2] - self.pose[:, :2], axis=1)
        got = np.linalg.norm(pos - self.pose[:, :2], axis=1)
        v_cmd = 0.5 * (wheels[:, 0] + wheels[:, 1])
        scale = np.where(want > 1e-12, np.minimum(got / np.maximum(want, 1e-12), 1.0), 1.0)
        self.pose = np.column_stack([pos, planned[:, 2]])
        self.time += dt
        return self._state(v_cmd * scale, {"contacts": contacts})

    def close(self) -> None:
        pass
