"""Choose an offscreen GL backend before any test module imports mujoco."""

from dwknn_mj.render.gl import RenderUnavailable, select_gl

try:
    GL_BACKEND = select_gl()
except RenderUnavailable:
    GL_BACKEND = None
