"""Videos of runs: MP4 (H.264 through imageio-ffmpeg) or GIF, written atomically.

``render_run`` draws a finished run folder; ``LiveVideo`` is the ``dwknn run --video``
hook that draws each k-th step as the simulation produces it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..config import ConfigError, RunConfig
from ..results import load_run
from .scene import SwarmRenderer

FORMATS = (".mp4", ".gif")


def check_video_path(path: str | Path, overwrite: bool) -> Path:
    """Validate the output name before any work is done."""
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise ConfigError(f"video '{p}': the file name must end in .mp4 or .gif")
    if p.exists() and not overwrite:
        raise ConfigError(f"video '{p}' exists; pass --overwrite to replace it")
    return p


class VideoWriter:
    """Frames in, a finished file out; the file appears only when ``close`` succeeds."""

    def __init__(self, path: str | Path, fps: float):
        import imageio.v2 as iio

        if not fps > 0:
            raise ConfigError(f"parameter 'fps' = {fps} is not allowed; allowed: > 0")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.stem}.partial-{os.getpid()}{self.path.suffix}")
        if self.path.suffix.lower() == ".mp4":
            self.w = iio.get_writer(self.tmp, fps=fps, codec="libx264", quality=7,
                                    pixelformat="yuv420p", macro_block_size=16,
                                    ffmpeg_log_level="error")
        else:
            self.w = iio.get_writer(self.tmp, mode="I", duration=1000.0 / fps, loop=0)
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        self.w.append_data(frame)
        self.frames += 1

    def close(self) -> None:
        self.w.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        try:
            self.w.close()
        finally:
            self.tmp.unlink(missing_ok=True)


def _check_size(width: int, height: int, every: int) -> None:
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ConfigError(f"parameter 'width'/'height' = {width}x{height} is not allowed; "
                          "allowed: 16 .. 4096 pixels")
    if every < 1:
        raise ConfigError(f"parameter 'every' = {every} is not allowed; allowed: an integer >= 1")


def render_run(run_dir: str | Path, out: str | Path, fps: float = 20.0, every: int = 5,
               width: int = 640, height: int = 480, cameras: list[str] | None = None,
               trails: int = 0, links: bool = True, overwrite: bool = False,
               show_rays: bool = False) -> int:
    """Render a finished run folder to ``out``; returns the number of frames."""
    out = check_video_path(out, overwrite)
    _check_size(width, height, every)
    run = load_run(run_dir)
    cfg = RunConfig.from_dict(run["meta"]["config"])
    r = SwarmRenderer(cfg, width, height, cameras or ["top"], show_rays=show_rays)
    writer = VideoWriter(out, fps)
    try:
        for t in range(0, len(run["pose"]), every):
            links_t = run["links"][t] if "links" in run else None
            density_t = run["density"][t] if "density" in run else None
            writer.add(r.frame(run["pose"][t], links_t, density_t, t,
                               trails=trails, show_links=links))
    except BaseException:
        writer.abort()
        raise
    finally:
        r.close()
    writer.close()
    return writer.frames


class LiveVideo:
    """``simulate(..., on_step=video.on_step)`` renders every ``every``-th step."""

    def __init__(self, cfg: RunConfig, path: str | Path, fps: float = 20.0, every: int = 5,
                 width: int = 640, height: int = 480, cameras: list[str] | None = None):
        _check_size(width, height, every)
        self.every = every
        self.renderer = SwarmRenderer(cfg, width, height, cameras or ["top"])
        self.writer = VideoWriter(path, fps)

    def on_step(self, step: int, pose: np.ndarray, telemetry: dict[str, np.ndarray]) -> None:
        if step % self.every == 0:
            self.writer.add(self.renderer.frame(pose, telemetry.get("links"),
                                                telemetry.get("density"), step))

    def close(self) -> None:
        self.renderer.close()
        self.writer.close()

    def abort(self) -> None:
        self.renderer.close()
        self.writer.abort()
