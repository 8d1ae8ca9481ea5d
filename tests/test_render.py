"""Rendering on a headless machine: pixels where they belong, videos that decode."""

import math

import imageio.v2 as iio
import numpy as np
import pytest

from dwknn_mj.config import ConfigError, make_config

from .conftest import GL_BACKEND

needs_gl = pytest.mark.skipif(GL_BACKEND is None, reason="no offscreen GL on this machine")
W, H = 320, 240


def project(cfg, x, y, z):
    """Pixel (col, row) of a world point in the top camera (see world.build_spec)."""
    half = max(cfg.arena.width / 2 / (4 / 3), cfg.arena.height / 2) + 0.3
    zc = half / math.tan(math.radians(22.5))
    scale = (H / 2) / ((zc - z) * math.tan(math.radians(22.5)))
    return int(round(W / 2 + x * scale)), int(round(H / 2 - y * scale))


@needs_gl
def test_robots_links_and_background_where_they_belong():
    from dwknn_mj.render.scene import SwarmRenderer

    cfg = make_config(n=3, k=1, width=4.0, height=3.0)
    pose = np.array([[-0.6, 0.0, 0.0], [0.6, 0.0, 1.0], [0.0, 1.0, 2.0]])
    links = np.array([[1], [0], [-1]])
    r = SwarmRenderer(cfg, W, H, ["top"])
    img = r.frame(pose, links, np.zeros(3), step=7).astype(int)
    assert img.shape == (H, W, 3)
    for x, y, _ in pose:  # robot bodies: viridis(0) purple, blue well above green
        c, rr = project(cfg, x + 0.04, y - 0.04, 0.147)
        px = img[rr, c]
        assert px[2] - px[1] > 30 and px[0] - px[1] > 10, px
    c, rr = project(cfg, 0.0, 0.0, 0.16)  # midpoint of link 0-1: orange
    px = img[rr, c]
    assert px[0] > 150 and px[0] - px[2] > 100, px
    c, rr = project(cfg, 0.0, -0.9, 0.0)  # empty floor: light grey
    px = img[rr, c]
    assert np.ptp(px) < 25 and px.mean() > 150, px
    # Without links the midpoint is floor again.
    img2 = r.frame(pose, links, np.zeros(3), step=7, show_links=False).astype(int)
    c, rr = project(cfg, 0.0, 0.0, 0.16)
    assert np.ptp(img2[rr, c]) < 25
    r.close()


@needs_gl
@pytest.mark.parametrize("ext", ["mp4", "gif"])
def test_video_of_a_run_decodes_to_the_expected_frames(tmp_path, ext):
    from dwknn_mj.cli import main

    run = tmp_path / "run"
    assert main(["run", "-n", "8", "-k", "2", "--steps", "12", "--out", str(run), "--quiet"]) == 0
    out = tmp_path / f"v.{ext}"
    assert main(["render", str(run), "--out", str(out), "--every", "3", "--width", "160",
                 "--height", "128", "--camera", "top", "--camera", "follow"]) == 0
    frames = iio.mimread(out)
    assert len(frames) == 5  # steps 0, 3, 6, 9, 12
    assert frames[0].shape[:2] == (128, 320)  # two cameras side by side


@needs_gl
def test_live_video_while_running(tmp_path):
    from dwknn_mj.cli import main

    out = tmp_path / "live.mp4"
    assert main(["run", "--backend", "dynamic", "-n", "5", "-k", "2", "--steps", "10",
                 "--out", str(tmp_path / "r"), "--video", str(out), "--every", "2", "--width", "160",
                 "--height", "128", "--quiet"]) == 0
    assert len(iio.mimread(out)) == 6


@needs_gl
def test_bad_video_requests_are_clear_errors(tmp_path):
    from dwknn_mj.render.video import render_run

    with pytest.raises(ConfigError, match="must end in .mp4 or .gif"):
        render_run(tmp_path, tmp_path / "x.avi")
    from dwknn_mj.render.scene import SwarmRenderer

    with pytest.raises(ValueError, match="camera 'side'"):
        SwarmRenderer(make_config(n=2, k=1), 64, 64, ["side"])


def test_figure2_png_and_pdf_need_no_gl(tmp_path):
    from dwknn_mj.cli import main

    run = tmp_path / "run"
    main(["run", "-n", "10", "-k", "2", "--steps", "20", "--out", str(run), "--quiet"])
    assert main(["figure2", str(run), str(run), "--out", str(tmp_path / "fig2"),
                 "--steps-at", "0", "10", "20"]) == 0
    img = iio.imread(tmp_path / "fig2.png")
    assert img.shape[0] > 300 and img.shape[1] > 1000
    assert (tmp_path / "fig2.pdf").read_bytes()[:4] == b"%PDF"


def test_no_gl_gives_one_message_saying_what_to_install(monkeypatch):
    from dwknn_mj.render import gl

    assert gl.gl_works("no-such-backend") is False
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl, "gl_works", lambda backend: False)
    monkeypatch.delitem(__import__("sys").modules, "mujoco.rendering.classic.gl_context",
                        raising=False)
    with pytest.raises(gl.RenderUnavailable, match="libegl1.*libosmesa6"):
        gl.select_gl()
