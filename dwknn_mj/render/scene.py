"""Frames of a swarm: the composed MJCF world posed from a trajectory, with overlays.

Controller-agnostic: a frame is drawn from poses plus whatever the run recorded. Links
are drawn when a ``links`` array (N, K) of neighbour ids is given; robots are coloured by
any per-robot scalar (N,) through a :class:`ColourScale` (``density`` by default when the
run has it), or drawn in one plain colour.

Layout of a frame of ``width x height`` pixels (the whole frame, tiles included): a
header strip across the top holds step and time and, when robots are coloured, the
colour bar; below it one tile per camera, side by side, each named when there are
several. Overlays live in the strips, so they never cover the arena.

Cameras: ``top`` is a true overhead orthographic view sized to the arena (cylinders
show as discs, no perspective crescents); ``perspective`` looks at the whole arena from
the south at 50 degrees; ``follow`` looks down at the swarm's centroid from close enough
to keep every robot in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..config import RunConfig

CAMERAS = ("top", "perspective", "follow")
CAMERA_TITLES = {"top": "top (orthographic)", "perspective": "perspective", "follow": "follow"}
LINK_RGBA = (0.93, 0.42, 0.0, 1.0)
RAY_RGBA = (0.85, 0.1, 0.1, 1.0)
RAY_HIT_RGBA = (1.0, 0.85, 0.0, 1.0)
TRAIL_RGBA = (0.2, 0.35, 0.9, 0.6)
PLAIN_RGBA = (0.55, 0.62, 0.75, 1.0)  # robots when no scalar colours them
OBSTACLE_RGBA = (0.16, 0.19, 0.26, 1.0)  # dark slate: far from the light floor from above
HEADING_RGBA = (1.0, 1.0, 1.0, 1.0)
HEADING_EDGE_RGBA = (0.05, 0.05, 0.05, 1.0)
ROBOT_TOP = 0.146899733  # m, the chassis' top plate
LINK_Z = ROBOT_TOP - 0.03  # m, inside the bodies: links show between robots, never over them
MARGIN = 0.25  # m of floor shown around the walls
BACKGROUND = (255, 255, 255)
UNITS = {"density": "m\u207b\u00b2", "speed": "m/s", "ground_speed": "m/s"}


def nice_ceil(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k that is >= x (x > 0): a readable scale end."""
    if not x > 0 or not math.isfinite(x):
        return 1.0
    e = math.floor(math.log10(x))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * 10 ** e >= x * (1 - 1e-12):
            return m * 10 ** e
    return 10.0 ** (e + 1)


@dataclass
class ColourScale:
    """A per-robot scalar mapped through a colour map over [vmin, vmax], fixed per video."""

    name: str
    vmin: float
    vmax: float
    unit: str = ""
    cmap: str = "viridis"

    @classmethod
    def for_values(cls, name: str, values: np.ndarray, unit: str | None = None,
                   percentile: float = 99.0) -> ColourScale:
        """A scale from 0 (or the data's minimum when negative) to a round number just
        above the ``percentile`` of ``values``: the colours use their whole range for this
        run, at any N, and a few outliers saturate rather than wash the rest out."""
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        hi = float(np.percentile(v, percentile)) if v.size else 1.0
        lo = float(v.min()) if v.size else 0.0
        vmin = 0.0 if lo >= 0 else -nice_ceil(-lo)
        return cls(name, vmin, nice_ceil(hi) if hi > vmin else vmin + 1.0,
                   UNITS.get(name, "") if unit is None else unit)

    def rgba(self, values: np.ndarray) -> np.ndarray:
        """(N, 4) RGBA of ``values``."""
        from matplotlib import colormaps

        span = self.vmax - self.vmin
        return colormaps[self.cmap](np.clip((np.asarray(values, float) - self.vmin) / span, 0, 1))

    @property
    def label(self) -> str:
        return f"{self.name} [{self.unit}]" if self.unit else self.name

    def ticks(self) -> np.ndarray:
        from matplotlib.ticker import MaxNLocator

        t = MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]).tick_values(self.vmin, self.vmax)
        return t[(t >= self.vmin - 1e-9) & (t <= self.vmax + 1e-9)]


@lru_cache(maxsize=8)
def font(size: int):
    """DejaVu Sans (shipped with matplotlib: superscripts and Greek render) at ``size`` px."""
    from matplotlib import font_manager
    from PIL import ImageFont

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)


def format_tick(v: float) -> str:
    return f"{v:g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.1e}"


class SwarmRenderer:
    """Renders poses (N, 3), optional links (N, K) and a per-robot scalar into RGB frames."""

    def __init__(self, cfg: RunConfig, width: int = 640, height: int = 480,
                 cameras: list[str] | tuple[str, ...] = ("top",),
                 colour: ColourScale | None = None, show_rays: bool = False,
                 labels: bool = False):
        from .gl import select_gl

        for c in cameras:
            if c not in CAMERAS:
                raise ValueError(f"camera {c!r} is not one of {', '.join(CAMERAS)}")
        if not cameras:
            raise ValueError("at least one camera is needed")
        select_gl()
        import mujoco

        from ..world import build_spec, robot_prefix, root_qpos_addresses, set_planar_poses

        self._set_poses = set_planar_poses
        self.mj = mujoco
        self.cfg = cfg
        self.cameras = list(cameras)
        self.width, self.height = width, height
        self.colour = colour
        self.show_rays = show_rays
        self.labels = labels
        self.fs = max(10, round(min(height, 1.3 * width / len(self.cameras)) / 38))
        self.header_h = int(3.4 * self.fs)
        self.title_h = int(1.6 * self.fs) if len(self.cameras) > 1 else 0
        self.tile_w = width // len(self.cameras)
        self.tile_h = height - self.header_h - self.title_h
        if self.tile_w < 16 or self.tile_h < 16:
            raise ValueError(f"a {width}x{height} frame leaves no room for {len(self.cameras)} "
                             "camera tiles; allowed: at least 16x16 pixels per tile")

        r_s = cfg.robot.body_radius
        spec = build_spec(cfg, np.zeros((cfg.n, 3)))
        spec.visual.global_.offwidth = max(self.tile_w, 16)
        spec.visual.global_.offheight = max(self.tile_h, 16)
        # Heading: a white bar from the centre to the rim, edged in black, on the top
        # plate; it scales with the robot, so it stays readable whatever the zoom.
        for i in range(cfg.n):
            body = spec.body(robot_prefix(i) + "footbot")
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.47 * r_s, 0.24 * r_s, 0.001],
                          pos=[0.46 * r_s, 0, ROBOT_TOP + 0.001], rgba=list(HEADING_EDGE_RGBA),
                          contype=0, conaffinity=0, group=1, mass=0)
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.41 * r_s, 0.13 * r_s, 0.001],
                          pos=[0.48 * r_s, 0, ROBOT_TOP + 0.003], rgba=list(HEADING_RGBA),
                          contype=0, conaffinity=0, group=1, mass=0)
        for k in range(len(cfg.arena.obstacles)):
            spec.geom(f"obstacle_{k}").rgba = list(OBSTACLE_RGBA)
        top = spec.camera("top")
        top.proj = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
        aspect = self.tile_w / self.tile_h
        self.extent_x = cfg.arena.width + 2 * (0.05 + MARGIN)
        self.extent_y = cfg.arena.height + 2 * (0.05 + MARGIN)
        top.fovy = max(self.extent_y, self.extent_x / aspect)  # ortho: the view's height in m
        top.pos = [0, 0, 5.0]
        # Software GL (llvmpipe) on a server is bound by triangles and pixels: 4x
        # multisampling keeps edges and links clean (it doubles frame time, and without it
        # thin links alias into dashes); cylinders and capsules get 24 facets when a robot is
        # large on screen, 12 when it is a few pixels wide (the facets are invisible there
        # and 12 takes 40 % off a frame at N = 500: experiments/render_benchmark.py).
        robot_px = r_s / (top.fovy / self.tile_h)
        q = spec.visual.quality
        q.offsamples = 4
        q.numslices = 24 if robot_px >= 6 else 12
        q.numstacks = 2
        q.numquads = 1
        floor_tex = spec.texture("grid")
        floor_tex.rgb1 = [0.96, 0.96, 0.96]
        floor_tex.rgb2 = [0.92, 0.92, 0.92]
        self.model = spec.compile()
        # No specular highlights: a robot's colour on screen is the colour bar's colour.
        self.model.light_specular[:] = 0.0
        self.model.vis.headlight.specular[:] = 0.0
        self.model.vis.map.zfar = 200.0
        self.model.vis.map.znear = 0.01
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, self.tile_h, self.tile_w, max_geom=60000)
        self.opt = mujoco.MjvOption()
        self.opt.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False
        self.opt.sitegroup[:] = 0
        self.opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        m = self.model
        self.qadr = root_qpos_addresses(m, cfg.n)
        self.chassis = np.array([m.geom(robot_prefix(i) + "chassis").id for i in range(cfg.n)])
        self.model.geom_rgba[self.chassis] = PLAIN_RGBA
        self.nose = np.array([m.geom(robot_prefix(i) + "nose").id for i in range(cfg.n)])
        self.model.geom_rgba[self.nose, 3] = 0.0  # replaced by the heading bar above
        self.free = {}
        persp = mujoco.MjvCamera()
        persp.type = mujoco.mjtCamera.mjCAMERA_FREE
        persp.lookat[:] = [0.0, 0.0, 0.0]
        persp.azimuth, persp.elevation = 90.0, -50.0
        persp.distance = self._fit_distance(self.extent_x / 2, self.extent_y / 2, -50.0)
        self.free["perspective"] = persp
        follow = mujoco.MjvCamera()
        follow.type = mujoco.mjtCamera.mjCAMERA_FREE
        follow.azimuth, follow.elevation = 90.0, -60.0
        self.free["follow"] = follow
        if show_rays:
            self.ray_sensors = np.array([i for i in range(m.nsensor)
                                         if m.sensor_type[i] == mujoco.mjtSensor.mjSENS_RANGEFINDER])
            self.ray_sites = m.sensor_objid[self.ray_sensors]
            self.ray_cutoff = m.sensor_cutoff[self.ray_sensors]
            self.ray_adr = m.sensor_adr[self.ray_sensors]
        self.trail: list[np.ndarray] = []

    def _fit_distance(self, half_x: float, half_y: float, elevation: float,
                      margin: float = 1.08) -> float:
        """Camera distance at which a floor rectangle of half sizes (half_x, half_y) fills
        the tile, seen from ``elevation`` degrees (free camera, vertical fov 45 deg)."""
        tan_v = math.tan(math.radians(self.model.vis.global_.fovy / 2))
        tan_h = tan_v * self.tile_w / self.tile_h
        s = math.sin(math.radians(-elevation))
        # The rectangle's far-to-near extent foreshortens by sin(elevation); its near
        # edge comes closer, so allow for the depth it spans too.
        near = half_y * math.cos(math.radians(-elevation))  # the near edge is this much closer
        d_x = half_x / tan_h + near
        d_y = (half_y * s) / tan_v + near
        return margin * max(d_x, d_y)

    def _pose(self, pose: np.ndarray) -> None:
        self._set_poses(self.data.qpos, self.qadr, pose)
        self.mj.mj_kinematics(self.model, self.data)
        self.mj.mj_camlight(self.model, self.data)  # camera frames: not part of kinematics
        if self.show_rays:  # rangefinder readings, for the rays' lengths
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

    def _pixel_size(self, cam: str, pose: np.ndarray) -> float:
        """Metres per pixel near the floor for camera ``cam`` (for widths that must stay
        visible: links at least 2 px wide)."""
        if cam == "top":
            return self.model.cam_fovy[self.model.camera("top").id] / self.tile_h
        c = self.free[cam]
        return 2 * c.distance * math.tan(math.radians(self.model.vis.global_.fovy / 2)) / self.tile_h

    def _overlays(self, scene, cam: str, pose: np.ndarray, links: np.ndarray | None,
                  trails: int) -> None:
        mj = self.mj
        px = self._pixel_size(cam, pose)
        if links is not None:
            width = max(0.008, 0.8 * px)  # capsule radius: >= 1.6 px wide, never dotted
            i, kk = np.nonzero(links >= 0)
            j = links[i, kk]
            for a, b in zip(i, j, strict=True):
                pa = np.array([pose[a, 0], pose[a, 1], LINK_Z])
                pb = np.array([pose[b, 0], pose[b, 1], LINK_Z])
                self._add_geom(scene, mj.mjtGeom.mjGEOM_CAPSULE, [width, 0, 0], pa, LINK_RGBA,
                               pa, pb, width)
        if self.show_rays:
            self._rays(scene, px)
        for age, pts in enumerate(reversed(self.trail[:-1])):
            rgba = (*TRAIL_RGBA[:3], TRAIL_RGBA[3] * (1 - age / max(trails, 1)))
            for p in pts:
                self._add_geom(scene, mj.mjtGeom.mjGEOM_SPHERE, [max(0.012, px), 0, 0],
                               [p[0], p[1], 0.005], rgba)

    def _rays(self, scene, px: float) -> None:
        """Each proximity ray as a segment from its sensor site: red up to the cutoff
        (0.1 m) when it sees nothing, yellow up to the hit when it does."""
        mj = self.mj
        d = self.data
        reading = d.sensordata[self.ray_adr]
        origin = d.site_xpos[self.ray_sites]
        direction = d.site_xmat[self.ray_sites].reshape(-1, 3, 3)[:, :, 2]
        hit = (reading >= 0) & (reading < self.ray_cutoff)  # no hit reads -1 or the cutoff
        length = np.where(hit, reading, self.ray_cutoff)
        ends = origin + direction * length[:, None]
        width = max(0.002, 0.6 * px)
        for a, b, h in zip(origin, ends, hit, strict=True):
            self._add_geom(scene, mj.mjtGeom.mjGEOM_CAPSULE, [width, 0, 0], a,
                           RAY_HIT_RGBA if h else RAY_RGBA, a, b, width)

    def frame(self, pose: np.ndarray, step: int, links: np.ndarray | None = None,
              colour_values: np.ndarray | None = None, trails: int = 0) -> np.ndarray:
        """One RGB frame (height, width, 3) uint8: header, then a tile per camera.

        ``trails``: how many earlier frames' positions to draw behind the robots, fading."""
        self._pose(pose)
        if self.colour is not None and colour_values is not None:
            self.model.geom_rgba[self.chassis] = self.colour.rgba(colour_values)
        if trails:
            self.trail.append(pose[:, :2].copy())
            del self.trail[:-trails]
        tiles = []
        for cam in self.cameras:
            self._light(cam)
            if cam == "top":
                self.renderer.update_scene(self.data, "top", self.opt)
            else:
                c = self.free[cam]
                if cam == "follow":
                    centre = pose[:, :2].mean(axis=0)
                    reach = np.abs(pose[:, :2] - centre).max(axis=0) + 3 * self.cfg.robot.body_radius
                    c.lookat[:] = [*centre, 0.0]
                    c.distance = self._fit_distance(max(reach[0], 0.5), max(reach[1], 0.5),
                                                    c.elevation, margin=1.2)
                self.renderer.update_scene(self.data, c, self.opt)
            self._overlays(self.renderer.scene, cam, pose, links, trails)
            img = self.renderer.render()
            if self.labels:
                img = self._label_robots(img, pose)
            tiles.append(img)
        return self._compose(tiles, step)

    def _light(self, cam: str) -> None:
        """Overhead, the sun alone lights the top plates to their true colour (0.8 +
        0.2 ambient); at an angle a headlight also lights the walls' and robots' sides."""
        hl = self.model.vis.headlight
        if cam == "top":
            hl.ambient[:] = 0.2
            hl.diffuse[:] = 0.0
        else:
            hl.ambient[:] = 0.15
            hl.diffuse[:] = 0.35

    def _project(self, points: np.ndarray) -> np.ndarray:
        """Pixel (col, row) in the current tile of world points (M, 3), from the scene's
        own GL camera (either projection)."""
        cam = self.renderer.scene.camera[0]
        fwd = np.asarray(cam.forward)
        up = np.asarray(cam.up)
        right = np.cross(fwd, up)
        rel = points - np.asarray(cam.pos)
        x, y, z = rel @ right, rel @ up, rel @ fwd
        if not self.renderer.scene.camera[0].orthographic:
            x, y = cam.frustum_near * x / z, cam.frustum_near * y / z
        half_w = cam.frustum_width if cam.frustum_width else \
            (cam.frustum_top - cam.frustum_bottom) / 2 * self.tile_w / self.tile_h
        col = (x - (cam.frustum_center - half_w)) / (2 * half_w) * self.tile_w
        row = (cam.frustum_top - y) / (cam.frustum_top - cam.frustum_bottom) * self.tile_h
        return np.column_stack([col, row])

    def _label_robots(self, img: np.ndarray, pose: np.ndarray) -> np.ndarray:
        from PIL import Image, ImageDraw

        pts = np.column_stack([pose[:, :2], np.full(len(pose), ROBOT_TOP)])
        pix = self._project(pts)
        im = Image.fromarray(img)
        d = ImageDraw.Draw(im)
        f = font(max(9, self.fs - 1))
        off = 0.9 * self.cfg.robot.body_radius / self._pixel_size(self.cameras[0], pose)
        for i, (c, r) in enumerate(pix):
            if 0 <= c < self.tile_w and 0 <= r < self.tile_h:
                d.text((c + off, r - off), str(i), fill=(0, 0, 0), font=f, anchor="lb",
                       stroke_width=2, stroke_fill=(255, 255, 255))
        return np.asarray(im)

    def _compose(self, tiles: list[np.ndarray], step: int) -> np.ndarray:
        """Header (step, time, colour bar), tile titles and tiles in one frame."""
        from PIL import Image, ImageDraw

        frame = Image.new("RGB", (self.width, self.height), BACKGROUND)
        d = ImageDraw.Draw(frame)
        f = font(self.fs)
        top = self.header_h + self.title_h
        for k, (cam, img) in enumerate(zip(self.cameras, tiles, strict=True)):
            x0 = k * self.tile_w
            frame.paste(Image.fromarray(img), (x0, top))
            if k:  # a white gutter between tiles
                d.rectangle([x0 - 1, top, x0 + 1, self.height], fill=BACKGROUND)
            if self.title_h:
                d.text((x0 + self.tile_w / 2, self.header_h + self.title_h / 2),
                       CAMERA_TITLES[cam], fill=(40, 40, 40), font=f, anchor="mm")
        t = step * self.cfg.dt
        d.text((0.6 * self.fs, self.header_h / 2), f"step {step}   t = {t:.1f} s",
               fill=(0, 0, 0), font=font(self.fs + 1), anchor="lm")
        if self.colour is not None:
            self._colour_bar(d)
        return np.asarray(frame)

    def _colour_bar(self, d) -> None:
        """A horizontal colour bar at the header's right: label, bar, tick values."""
        s = self.colour
        f = font(max(8, self.fs - 2))
        bw = int(min(0.3 * self.width, 16 * self.fs))
        bh = max(6, int(0.7 * self.fs))
        x1 = self.width - int(1.2 * self.fs)
        x0 = x1 - bw
        y0 = int(0.55 * self.fs)
        cols = (s.rgba(np.linspace(s.vmin, s.vmax, bw))[:, :3] * 255).astype(int)
        for k in range(bw):
            d.line([x0 + k, y0, x0 + k, y0 + bh], fill=tuple(int(c) for c in cols[k]))
        d.rectangle([x0 - 1, y0 - 1, x1, y0 + bh], outline=(0, 0, 0))
        for v in s.ticks():
            x = x0 + (v - s.vmin) / (s.vmax - s.vmin) * (bw - 1)
            d.line([x, y0 + bh, x, y0 + bh + 3], fill=(0, 0, 0))
            d.text((x, y0 + bh + 4), format_tick(v), fill=(0, 0, 0), font=f, anchor="ma")
        d.text((x0 - 0.6 * self.fs, y0 + bh / 2), s.label, fill=(0, 0, 0), font=font(self.fs),
               anchor="rm")

    def close(self) -> None:
        self.renderer.close()
