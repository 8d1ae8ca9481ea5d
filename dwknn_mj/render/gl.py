"""Offscreen OpenGL selection for headless servers: EGL by default, OSMesa as fallback.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, so :func:`select_gl` must run
before anything imports mujoco's renderer. An explicit ``MUJOCO_GL`` is respected. Each
candidate is tried in a child process (a failing GL driver can abort the process that
loads it), and the winner is written to ``MUJOCO_GL`` so worker processes inherit it.
"""

from __future__ import annotations

import os
import subprocess
import sys

CANDIDATES = ("egl", "osmesa")
_PROBE = (
    "import os, sys; os.environ['MUJOCO_GL'] = sys.argv[1]; "
    "os.environ['PYOPENGL_PLATFORM'] = sys.argv[1]; import mujoco; "
    "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody></mujoco>'); "
    "r = mujoco.Renderer(m, 8, 8); d = mujoco.MjData(m); r.update_scene(d); r.render()"
)
INSTALL_HINT = (
    "no offscreen OpenGL found: install EGL (Debian: apt-get install libegl1 libgl1, plus a GPU "
    "driver or Mesa's libegl-mesa0) or OSMesa (Debian: apt-get install libosmesa6), or set "
    "MUJOCO_GL to a working backend"
)


class RenderUnavailable(RuntimeError):
    """No offscreen GL backend works on this machine."""


def gl_works(backend: str) -> bool:
    """Whether MuJoCo can render offscreen with ``backend`` (tried in a child process)."""
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE, backend], capture_output=True,
                           timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return p.returncode == 0


def select_gl() -> str:
    """Pick and export the offscreen GL backend; raise RenderUnavailable with what to install."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen if chosen in CANDIDATES else "")
        return chosen
    ctx = sys.modules.get("mujoco.rendering.classic.gl_context")
    if ctx is not None:  # mujoco already chose (at import), from an empty MUJOCO_GL: GLFW
        raise RenderUnavailable(
            "mujoco was imported before an offscreen GL backend was chosen; set MUJOCO_GL=egl "
            "(or osmesa) in the environment, or call dwknn_mj.render.gl.select_gl() first")
    for backend in CANDIDATES:
        if gl_works(backend):
            os.environ["MUJOCO_GL"] = backend
            os.environ["PYOPENGL_PLATFORM"] = backend
            return backend
    raise RenderUnavailable(INSTALL_HINT)
