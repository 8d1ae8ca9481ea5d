"""Physical conditions of the dynamic backend that the kinematic model ignores.

``DynamicParams`` holds three of them, with defaults equal to the model files:

``floor_friction``  sliding friction of the tyre-floor contact. MuJoCo gives a contact the
                    element-wise *maximum* of its two geoms' friction, so setting the
                    floor alone could only ever raise it; both the floor and every wheel
                    get the value, and the wheel-floor pair then has exactly it. Casters
                    and bumpers stay frictionless (condim 1), as in the model.
                    Note: how the robot's weight splits between wheels and casters (a
                    statically indeterminate support) depends on mu in MuJoCo's
                    pyramidal-cone solution: per wheel 2.39 N at mu = 1, 5.78 N at 0.5,
                    7.76 N at 0.1, so traction is not proportional to mu.
``torque_limit``    the wheel servos' force range, +-limit N m.
``payload_mass``    a payload on each robot's top plate: a cylinder of radius 0.035 m and
                    height 0.02 m, with no collision (it sits above every ray and bumper),
                    so a robot weighs 1.6 kg + payload and its centre of mass rises.

:func:`apply_physical_conditions` writes them into a composed world spec; it is the
last call of :func:`dwknn_mj.world.build_spec`, and touches the spec only where a value
differs from the model's own, so the paper's case builds exactly as before.
"""

from __future__ import annotations

import mujoco

# The model files' values (models/footbot.xml, models/arena.xml); tests/test_physical.py
# checks these against the files, so the skip below is exact.
MODEL_FRICTION = 1.0
MODEL_TORQUE_LIMIT = 0.06
PAYLOAD_RADIUS = 0.035  # m; leaves the heading marker (x >= 0.035 m) visible from above
PAYLOAD_HALF_HEIGHT = 0.01  # m
TOP_PLATE_Z = 0.146899733  # m, the chassis top (body height)
WHEELS = ("/wheel_left", "/wheel_right")


def apply_physical_conditions(spec: mujoco.MjSpec, params) -> None:
    """Set floor/wheel friction, wheel torque limits and per-robot payload in ``spec``
    from ``params`` (a :class:`~dwknn_mj.config.DynamicParams`)."""
    if params.floor_friction != MODEL_FRICTION:
        for g in spec.geoms:
            if g.name == "floor" or g.name.endswith(WHEELS):
                g.friction = [params.floor_friction, g.friction[1], g.friction[2]]
    if params.torque_limit != MODEL_TORQUE_LIMIT:
        for a in spec.actuators:
            if a.name.endswith(WHEELS):
                a.forcerange = [-params.torque_limit, params.torque_limit]
    if params.payload_mass > 0:
        for b in spec.bodies:
            if b.name.endswith("/footbot"):
                b.add_geom(name=b.name[: -len("footbot")] + "payload",
                           type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                           size=[PAYLOAD_RADIUS, PAYLOAD_HALF_HEIGHT, 0],
                           pos=[0, 0, TOP_PLATE_Z + PAYLOAD_HALF_HEIGHT],
                           mass=params.payload_mass, contype=0, conaffinity=0, group=1,
                           rgba=[0.2, 0.3, 0.7, 1])
