"""Rendering: offscreen GL selection, MuJoCo scenes with overlays, videos, figures.

Everything here reads run folders (or, for ``dwknn run --video``, the poses the loop hands
over); nothing here runs a controller.
"""
