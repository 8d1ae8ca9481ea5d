"""Frames of a swarm: the composed MJCF world posed from a trajectory, with overlays.

Robots are coloured by density (a colour bar is drawn in the corner), DW-KNN links are
drawn as thin orange capsules above the robots, trails as fading dots; step and time are
written on the frame. Rays and sensor sites are hidden: drawn, they dominate frame time.
Any run, kinematic or dynamic, is drawn the same way, by posing the same world.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import RunConfig

LINK_RGBA = (1.0, 0.45, 0.0, 1.0)
LINK_RADIUS = 0.012  # m
LINK_Z = 0.16  # m, just above the robots' top plates
TRAIL_RGBA = (0.2, 0.35, 0.9, 0.6)
CAMERAS = ("top", "perspective", "follow")


def density_colours(density: np.ndarray, vmax: float) -> np.ndarray:
    """(N, 4) RGBA from matplotlib's viridis, density 0..vmax."""
    from matplotlib import colormaps

    return colormaps["viridis"](np.clip(np.asarray(density) / vmax, 0.0, 1.0))


class SwarmRenderer:
    """Renders poses (N, 3) + links (N, K) + density (N,) into RGB frames."""

    def __init__(self, cfg: RunConfig, width: int = 640, height: int = 480,
                 cameras: list[str] | tuple[str, ...] = ("top",), density_max: float | None = None,
                 show_rays: bool = False):
        from .gl import select_gl

        select_gl()
        import mujoco

        from ..world import build_spec, robot_prefix, root_qpos_addresses, set_planar_poses

        self._set_poses = set_planar_poses

        for c in cameras:
            if c not in CAMERAS:
                raise ValueError(f"camera {c!r} is not one of {', '.join(CAMERAS)}")
        self.mj = mujoco
        self.cfg = cfg
        self.cameras = list(cameras)
        self.width, self.height = width, height
        spec = build_spec(cfg, np.zeros((cfg.n, 3)))
        spec.visual.global_.offwidth = width
        spec.visual.global_.offheight = height
        # Software GL (llvmpipe) on a server is triangle-bound: no multisampling, coarse
        # tessellation of the cylinders and capsules (invisible at these sizes).
        q = spec.visual.quality
        q.offsamples = 0
        q.numslices = 12
        q.numstacks = 2
        q.numquads = 1
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width, max_geom=20000)
        self.opt = mujoco.MjvOption()
        # Rays and ring sites are off by default: drawn, they dominate frame time.
        self.show_rays = show_rays
        self.opt.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = show_rays
        self.opt.sitegroup[:] = 0
        if show_rays:
            self.opt.sitegroup[4] = 1
        self.opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        m = self.model
        self.qadr = root_qpos_addresses(m, cfg.n)
        self.chassis = np.array([m.geom(robot_prefix(i) + "chassis").id for i in range(cfg.n)])
        # Density scale: the M4 kernel's value at zero distance is sigma; a robot in a
        # crowd reaches a few sigma. Fixed per video so colours mean the same throughout.
        sigma = 10.0 / (7.0 * math.pi * getattr(cfg.controller, "h", 0.75) ** 2)
        self.density_max = density_max or 6.0 * sigma
        self.follow = mujoco.MjvCamera()
        self.follow.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.follow.distance = 3.5
        self.follow.elevation = -55.0
        self.follow.azimuth = 90.0
        self.trail: list[np.ndarray] = []

    def _pose(self, pose: np.ndarray) -> None:
        self._set_poses(self.data.qpos, self.qadr, pose)
        self.mj.mj_kinematics(self.model, self.data)
        self.mj.mj_camlight(self.model, self.data)  # camera frames: not part of kinematics
        if self.show_rays:  # the rangefinders draw from sensordata
            self.mj.mj_sensorPos(self.model, self.data)

    def _add_geom(self, scene, gtype, size, pos, rgba, a=None, b=None, width=0.0) -> None:
        if scene.ngeom >= scene.maxgeom:
            return
        g = scene.geoms[scene.ngeom]
        self.mj.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float),
                             np.eye(3).ravel(), np.asarray(rgba, np.float32))
        if a is not None:
            self.mj.mjv_connector(g, gtype, width, a, b)
        scene.ngeom += 1

    def frame(self, pose: np.ndarray, links: np.ndarray | None, density: np.ndarray | None,
              step: int, trails: int = 0, show_links: bool = True) -> np.ndarray:
        """One RGB frame (H, W * cameras, 3) uint8."""
        mj = self.mj
        self._pose(pose)
        if density is not None:
            self.model.geom_rgba[self.chassis] = density_colours(density, self.density_max)
        if trails:
            self.trail.append(pose[:, :2].copy())
            del self.trail[:-trails]
        images = []
        for cam in self.cameras:
            if cam == "follow":
                self.follow.lookat[:] = [*pose[:, :2].mean(axis=0), 0.0]
                self.renderer.update_scene(self.data, self.follow, self.opt)
            else:
                self.renderer.update_scene(self.data, cam, self.opt)
            scene = self.renderer.scene
            if show_links and links is not None:
                i, kk = np.nonzero(links >= 0)
                j = links[i, kk]
                for a, b in zip(i, j, strict=True):
                    pa = np.array([pose[a, 0], pose[a, 1], LINK_Z])
                    pb = np.array([pose[b, 0], pose[b, 1], LINK_Z])
                    self._add_geom(scene, mj.mjtGeom.mjGEOM_CAPSULE, [LINK_RADIUS, 0, 0], pa,
                                   LINK_RGBA, pa, pb, LINK_RADIUS)
            for age, pts in enumerate(reversed(self.trail[:-1])):
                rgba = (*TRAIL_RGBA[:3], TRAIL_RGBA[3] * (1 - age / max(trails, 1)))
                for p in pts:
                    self._add_geom(scene, mj.mjtGeom.mjGEOM_SPHERE, [0.012, 0, 0],
                                   [p[0], p[1], 0.005], rgba)
            images.append(self.renderer.render())
        img = np.concatenate(images, axis=1) if len(images) > 1 else images[0]
        return annotate(img, step, step * self.cfg.dt, self.density_max if density is not None
                        else None)

    def close(self) -> None:
        self.renderer.close()


def annotate(img: np.ndarray, step: int, t: float, density_max: float | None) -> np.ndarray:
    """Write step and time, and a density colour bar, onto a frame (PIL)."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    d = ImageDraw.Draw(im)
    d.rectangle([4, 4, 168, 22], fill=(255, 255, 255))
    d.text((8, 7), f"step {step}   t = {t:6.1f} s", fill=(0, 0, 0))
    if density_max is not None:
        h, w = img.shape[:2]
        x0, y0, bw, bh = w - 150, h - 30, 120, 8
        cols = (density_colours(np.linspace(0, density_max, bw), density_max)[:, :3] * 255)
        d.rectangle([x0 - 6, y0 - 16, x0 + bw + 6, y0 + bh + 4], fill=(255, 255, 255))
        for k in range(bw):
            d.line([x0 + k, y0, x0 + k, y0 + bh], fill=tuple(int(c) for c in cols[k]))
        d.text((x0, y0 - 14), f"density 0 .. {density_max:.1f} m^-2", fill=(0, 0, 0))
    return np.asarray(im)
