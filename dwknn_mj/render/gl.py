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
HOW_TO_INSTALL = (
    "install EGL (Debian: apt-get install libegl1 libgl1, plus a GPU driver or Mesa's "
    "libegl-mesa0) or OSMesa (Debian: apt-get install libosmesa6)"
)
INSTALL_HINT = f"no offscreen OpenGL found: {HOW_TO_INSTALL}, or set MUJOCO_GL to a working backend"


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


KNOWN = (*CANDIDATES, "glfw")  # what MuJoCo's Python bindings accept for MUJOCO_GL
_CHECKED = "DWKNN_GL_CHECKED"  # set once an explicit MUJOCO_GL was probed (children skip it)


def check_gl_name() -> None:
    """Refuse a ``MUJOCO_GL`` that MuJoCo does not know (``import mujoco`` would raise)."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen and chosen not in KNOWN:
        raise RenderUnavailable(f"MUJOCO_GL={chosen!r} is not a GL backend; allowed: "
                                f"{', '.join(KNOWN)} (or unset, to choose automatically)")


def select_gl() -> str:
    """Pick and export the offscreen GL backend; raise RenderUnavailable with what to install.

    An explicit ``MUJOCO_GL`` must name a backend MuJoCo knows and that works here (probed
    once in a child process), so that a typo or a library that is not installed is one
    clear message rather than a crash deep inside the first frame.
    """
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        check_gl_name()
        if os.environ.get(_CHECKED) != chosen:
            if not gl_works(chosen):
                raise RenderUnavailable(f"MUJOCO_GL={chosen} does not work on this machine "
                                        f"(library missing or no display): {HOW_TO_INSTALL}, "
                                        "or unset MUJOCO_GL to choose automatically")
            os.environ[_CHECKED] = chosen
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
            os.environ[_CHECKED] = backend
            return backend
    raise RenderUnavailable(INSTALL_HINT)
