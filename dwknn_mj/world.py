"""World model: compose N foot-bots and the arena into one MuJoCo model with MjSpec.

``models/footbot.xml`` is one robot, attached N times with the prefix ``fbNNNN/``;
``models/arena.xml`` holds the floor, walls, lights, cameras and physics options. The
walls are resized here to the configured arena; obstacles are added as boxes.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from .config import RunConfig
from .geometry import WALL_HEIGHT, arena_boxes
from .physical import apply_physical_conditions


def models_dir() -> Path:
    """The folder holding footbot.xml and arena.xml (repo checkout or installed package)."""
    here = Path(__file__).resolve().parent
    for cand in (here.parent / "models", here / "models"):
        if (cand / "footbot.xml").is_file():
            return cand
    raise FileNotFoundError("models/footbot.xml not found next to the dwknn_mj package")


GROUP = 32  # robots per intermediate spec (see build_spec)
GROUP_PREFIX = "fb"


def robot_prefix(i: int) -> str:
    """Name prefix of robot ``i`` inside the composed world."""
    return f"fb{i:04d}/"


def yaw_quat(yaw: float) -> list[float]:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def build_spec(cfg: RunConfig, poses: np.ndarray, sensors: bool = True) -> mujoco.MjSpec:
    """The world as an MjSpec: arena sized to ``cfg.arena`` and one robot per pose.

    ``sensors=False`` leaves out the 24 proximity sites and rangefinders of each robot:
    they change nothing in the dynamics, but MuJoCo computes every site's frame at every
    substep (3600 frames at N = 150). The dynamic backend's own ray caster needs only
    their body-frame offsets (:func:`prox_ring`)."""
    mdir = models_dir()
    spec = mujoco.MjSpec.from_file(str(mdir / "arena.xml"))
    spec.option.timestep = cfg.dynamic.timestep
    boxes = arena_boxes(cfg.arena.width, cfg.arena.height, cfg.arena.obstacles)
    names = ["wall_east", "wall_west", "wall_north", "wall_south"]
    for name, box in zip(names, boxes[:4], strict=True):
        g = spec.geom(name)
        g.pos = [box[0], box[1], WALL_HEIGHT / 2]
        g.size = [box[2], box[3], WALL_HEIGHT / 2]
    for k, box in enumerate(boxes[4:]):
        spec.worldbody.add_geom(
            name=f"obstacle_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[box[0], box[1], WALL_HEIGHT / 2], size=[box[2], box[3], WALL_HEIGHT / 2],
            contype=2, conaffinity=0, condim=1, rgba=[0.35, 0.35, 0.4, 1])
    spec.material("floor").texrepeat = [cfg.arena.width, cfg.arena.height]
    # Top camera high enough to see the whole arena at 4:3 with fovy 45 deg.
    half = max(cfg.arena.width / 2 / (4 / 3), cfg.arena.height / 2) + 0.3
    spec.camera("top").pos = [0, 0, half / math.tan(math.radians(22.5))]

    # Each attach costs time in proportion to what the parent already holds, so attaching
    # N robots one by one is quadratic (30 s for N = 1000). Robots are attached in groups of
    # GROUP into small specs, and the groups into the arena: 1.6 s for N = 1000. Names come
    # out as fbNNNN/<element>: the robot's prefix is "NNNN/", its group's "fb".
    robot = mujoco.MjSpec.from_file(str(mdir / "footbot.xml"))
    if not sensors:
        for sensor in list(robot.sensors):
            robot.delete(sensor)
        for site in list(robot.sites):
            if site.name.startswith("prox_"):
                robot.delete(site)
    body = robot.body("footbot")
    spec.copy_during_attach = True  # one robot spec, attached as independent copies
    poses = np.asarray(poses, dtype=float)
    for g0 in range(0, len(poses), GROUP):
        group = mujoco.MjSpec()
        group.copy_during_attach = True
        group.default.name = f"group{g0 // GROUP}"  # unique, so the exported MJCF loads
        for i in range(g0, min(g0 + GROUP, len(poses))):
            x, y, yaw = poses[i]
            frame = group.worldbody.add_frame(pos=[x, y, 0.0], quat=yaw_quat(yaw))
            frame.attach_body(body, robot_prefix(i)[len(GROUP_PREFIX):], "")
        spec.attach(group, frame=spec.worldbody.add_frame(), prefix=GROUP_PREFIX)
    apply_physical_conditions(spec, cfg.dynamic)  # friction, torque limit, payload
    return spec


def model_xml(cfg: RunConfig, poses: np.ndarray) -> str:
    """The composed world as standalone MJCF text (loads in stock MuJoCo)."""
    spec = build_spec(cfg, poses)
    spec.compile()
    return spec.to_xml()


def write_mjcf(cfg: RunConfig, poses: np.ndarray, path: str | Path) -> Path:
    """Write the composed world as a standalone MJCF file (loads in stock MuJoCo)."""
    xml = model_xml(cfg, poses)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(xml)
    tmp.replace(path)
    return path


def prox_ring() -> tuple[np.ndarray, np.ndarray]:
    """Body-frame origins (R, 3) and unit directions (R, 3) of the proximity rays: the
    positions and +z axes of the ``prox_NN`` sites of models/footbot.xml, in order."""
    m = mujoco.MjModel.from_xml_path(str(models_dir() / "footbot.xml"))
    ids = sorted((m.site(k).name, k) for k in range(m.nsite) if m.site(k).name.startswith("prox_"))
    pos = np.array([m.site_pos[k] for _, k in ids])
    mat = np.empty((len(ids), 9))
    for row, (_, k) in enumerate(ids):
        mujoco.mju_quat2Mat(mat[row], m.site_quat[k])
    return pos, np.ascontiguousarray(mat[:, [2, 5, 8]])


def root_qpos_addresses(model: mujoco.MjModel, n: int) -> np.ndarray:
    """(N,) qpos address of each robot's free joint."""
    return np.array([model.joint(robot_prefix(i) + "root").qposadr[0] for i in range(n)])


def set_planar_poses(qpos: np.ndarray, qadr: np.ndarray, poses: np.ndarray) -> None:
    """Write poses (N, 3) x, y, yaw into the free joints: on the floor, upright."""
    qpos[qadr] = poses[:, 0]
    qpos[qadr + 1] = poses[:, 1]
    qpos[qadr + 2] = 0.0
    qpos[qadr + 3] = np.cos(poses[:, 2] / 2)
    qpos[qadr + 4] = 0.0
    qpos[qadr + 5] = 0.0
    qpos[qadr + 6] = np.sin(poses[:, 2] / 2)
