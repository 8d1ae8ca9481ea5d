"""The dynamic backend: MuJoCo rigid-body physics of N foot-bots (docs/model.md#7-two-physics-backends).

Wheel rim speeds become velocity-servo targets (rad/s); MuJoCo advances
``dt / timestep`` substeps with sensors disabled, then the proximity rays are evaluated
once, at the end of the control step. Two ways to evaluate them, same rays:

``raycast`` (default)  MuJoCo ``mj_ray`` from each rangefinder site along its +z, with the
                        rangefinder's semantics (own body excluded), cast only for rays
                        that an analytic broadphase (discs and boxes, 1 cm margin) says
                        may hit something in range. The others cannot hit and read inf.
``rangefinder``        MuJoCo's own 24 x N rangefinder sensors (``mj_sensorPos``). Exact
                        by definition, but every ray tests every geom: at N = 150 this
                        alone costs about 16 ms per control step on this machine.

tests/test_dynamic_physics.py checks that the two agree. Every step is checked for
health: non-finite state, a tipped robot, a robot outside the arena or a MuJoCo warning
raises :class:`PhysicsError` instead of returning a broken state.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

from ..config import RunConfig
from ..geometry import arena_boxes, proximity_candidates
from ..world import build_spec, robot_prefix, root_qpos_addresses, set_planar_poses
from .base import PhysicsError, State

BROADPHASE_MARGIN = 0.01  # m
ESCAPE_MARGIN = 0.05  # m beyond the wall's outer face counts as out of the arena


class DynamicBackend:
    """MuJoCo foot-bots on a floor, inside walls."""

    sensors = frozenset({"proximity", "wheel_speeds"})

    def __init__(self, cfg: RunConfig, sensors: frozenset[str] = frozenset({"proximity"})):
        self.cfg = cfg
        self.wanted = frozenset(sensors) & self.sensors
        self.n = cfg.n
        self.robot = cfg.robot
        self.boxes = arena_boxes(cfg.arena.width, cfg.arena.height, cfg.arena.obstacles)
        self.angles = np.asarray(self.robot.prox_angles())
        self.substeps = int(round(cfg.dt / cfg.dynamic.timestep))
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._geomid = np.zeros(1, dtype=np.int32)
        self._warnings = None

    # -- model -----------------------------------------------------------------------------
    def _compile(self, poses: np.ndarray) -> None:
        spec = build_spec(self.cfg, poses)
        m = spec.compile()
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self.model, self.data = m, mujoco.MjData(m)
        n = self.n
        self.qadr = root_qpos_addresses(m, n)
        self.dadr = np.array([m.joint(robot_prefix(i) + "root").dofadr[0] for i in range(n)])
        self.body = np.array([m.body(robot_prefix(i) + "footbot").id for i in range(n)])
        self.act = np.array([[m.actuator(robot_prefix(i) + s).id for s in ("wheel_left", "wheel_right")]
                             for i in range(n)])
        self.wheel_dof = np.array([[m.joint(robot_prefix(i) + s).dofadr[0]
                                    for s in ("wheel_left", "wheel_right")] for i in range(n)])
        self.sites = np.array([[m.site(f"{robot_prefix(i)}prox_{k:02d}").id
                                for k in range(self.robot.n_prox)] for i in range(n)])
        self.sensadr = np.array([[m.sensor(f"{robot_prefix(i)}prox_{k:02d}").adr[0]
                                  for k in range(self.robot.n_prox)] for i in range(n)])
        chassis = {m.geom(robot_prefix(i) + "bumper").id for i in range(n)}
        self._chassis = np.zeros(m.ngeom, dtype=bool)
        self._chassis[list(chassis)] = True

    # -- interface -------------------------------------------------------------------------
    def reset(self, poses: np.ndarray, seed: int = 0) -> State:
        poses = np.asarray(poses, dtype=float).reshape(self.n, 3)
        if self.model is None:
            self._compile(poses)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        set_planar_poses(d.qpos, self.qadr, poses)
        mujoco.mj_forward(m, d)
        self._warnings = np.array([w.number for w in d.warning])
        self.time = 0.0
        return self._state()

    def step(self, wheels: np.ndarray) -> State:
        m, d = self.model, self.data
        wheels = np.asarray(wheels, dtype=float).reshape(self.n, 2)
        d.ctrl[self.act] = wheels / self.robot.wheel_radius
        mujoco.mj_step(m, d, self.substeps)
        self.time += self.cfg.dt
        return self._state()

    def close(self) -> None:
        self.model = self.data = None

    # -- reading the state -----------------------------------------------------------------
    def poses(self) -> np.ndarray:
        """(N, 3) x, y, yaw from the free joints."""
        q = self.data.qpos
        w, x, y, z = (q[self.qadr + k] for k in (3, 4, 5, 6))
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return np.column_stack([q[self.qadr], q[self.qadr + 1], yaw])

    def tilt_cos(self) -> np.ndarray:
        """(N,) cosine of each body's tilt from upright."""
        q = self.data.qpos
        x, y = q[self.qadr + 4], q[self.qadr + 5]
        return 1 - 2 * (x * x + y * y)

    def _state(self) -> State:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)  # site frames at the post-step state, for the rays
        tilt = self._check_health()
        pose = self.poses()
        v = d.qvel
        speed = v[self.dadr] * np.cos(pose[:, 2]) + v[self.dadr + 1] * np.sin(pose[:, 2])
        t0 = time.perf_counter()
        if "proximity" not in self.wanted:
            prox = None
        elif self.cfg.dynamic.proximity == "rangefinder":
            prox = self._rangefinders()
        else:
            prox = self._raycast(pose)
        t_prox = time.perf_counter() - t0
        rim = v[self.wheel_dof] * self.robot.wheel_radius
        body_contacts, depth = self._body_contacts()
        info = {"contacts": body_contacts, "wheel_rim_speed": rim, "penetration": depth,
                "tilt_deg": float(np.degrees(np.arccos(np.clip(tilt.min(), -1, 1)))),
                "t_proximity": t_prox}
        return State(self.time, pose, speed, prox, info)

    def _body_contacts(self) -> tuple[int, float]:
        """Bumper contacts (robot-robot and robot-wall) now, and the deepest of them (m)."""
        d = self.data
        if d.ncon == 0:
            return 0, 0.0
        c = d.contact
        g1, g2 = c.geom1[: d.ncon], c.geom2[: d.ncon]
        mask = self._chassis[g1] | self._chassis[g2]
        if not np.any(mask):
            return 0, 0.0
        return int(mask.sum()), float(max(0.0, -np.min(c.dist[: d.ncon][mask])))

    def _rangefinders(self) -> np.ndarray:
        m, d = self.model, self.data
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        mujoco.mj_sensorPos(m, d)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        raw = d.sensordata[self.sensadr]
        return np.where((raw < 0) | (raw >= self.robot.prox_range), np.inf, raw)

    def _raycast(self, pose: np.ndarray) -> np.ndarray:
        m, d = self.model, self.data
        rng = self.robot.prox_range
        cand = proximity_candidates(pose, self.angles, self.robot.body_radius, rng, self.boxes,
                                    BROADPHASE_MARGIN)
        out = np.full(cand.shape, np.inf)
        gid = self._geomid
        for i, k in zip(*np.nonzero(cand), strict=True):
            s = self.sites[i, k]
            vec = d.site_xmat[s, [2, 5, 8]]
            dist = mujoco.mj_ray(m, d, d.site_xpos[s], vec, None, 1, int(self.body[i]), gid)
            if 0 <= dist < rng:
                out[i, k] = dist
        return out

    def _check_health(self) -> np.ndarray:
        """Raise PhysicsError on a broken state; return each robot's tilt cosine."""
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise PhysicsError(f"non-finite state at t = {self.time:.2f} s")
        counts = np.array([w.number for w in d.warning])
        new = np.nonzero(counts > self._warnings)[0]
        if len(new):
            names = [mujoco.mjtWarning(int(k)).name for k in new]
            raise PhysicsError(f"MuJoCo warning {', '.join(names)} at t = {self.time:.2f} s")
        limit = math.cos(math.radians(self.cfg.dynamic.tilt_limit_deg))
        tilt = self.tilt_cos()
        if np.any(tilt < limit):
            i = int(np.argmin(tilt))
            raise PhysicsError(f"robot {i} tipped over ({math.degrees(math.acos(max(-1, tilt[i]))):.0f}"
                               f" deg) at t = {self.time:.2f} s")
        q = d.qpos
        bx = self.cfg.arena.width / 2 + ESCAPE_MARGIN
        by = self.cfg.arena.height / 2 + ESCAPE_MARGIN
        out = (np.abs(q[self.qadr]) > bx) | (np.abs(q[self.qadr + 1]) > by)
        if np.any(out):
            raise PhysicsError(f"robot {int(np.argmax(out))} left the arena at t = {self.time:.2f} s")
        return tilt
