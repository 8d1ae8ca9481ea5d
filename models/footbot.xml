<!--
  One foot-bot (docs/model.md#1-robot-the-foot-bot), composed N times into a world by dwknn_mj/world.py.

  Frame: origin on the floor under the body axis, x forward, y left, z up.
  Dimensions are the ARGoS foot-bot entity's; total mass 1.6 kg
  (chassis 1.49 + casters 2 x 0.005 + wheels 2 x 0.05).

  Collision bits (contype / conaffinity):
    ground contact  1: wheels and casters touch the floor (floor: contype 1) and nothing else;
    body contact    2: bumper against other bumpers and against walls (walls: contype 2).
  So wheels never rub other robots, and the body never drags on the floor. The chassis
  cylinder itself is visual and the target of other robots' rays; it collides with nothing.

  Contact choices, and why:
    wheels  friction 1.0 (rubber on a hard floor), condim 3: they must carry traction. Each
            wheel touches the floor through an invisible sphere of the wheel's radius: a
            single point contact, as for a thin tyre, with no scrub when turning in place and
            one contact instead of a cylinder's two (N = 150 steps 1.5x faster). The black
            tyre cylinder is visual only.
    casters frictionless, condim 1: passive ball supports; one constraint row each keeps
            N = 150 cheap, and rolling resistance of a ball caster is negligible here.
    bumper  frictionless, condim 1: bumpers push along the contact normal only. With friction,
            two spinning robots in contact drag each other upwards (the tangent plane of a
            side contact includes the vertical) and tip over under hard random commands.
  Wheel servo: velocity actuator, kv 0.05 N m s/rad, torque limit 0.06 N m.
    Each wheel carries 2.39 N at rest (measured, tests/test_physical.py), not a quarter of
    the 15.7 N weight: MuJoCo's pyramidal-cone solution shares the weight of this statically
    indeterminate body unevenly between wheels and casters, and the share moves with the
    friction (dwknn_mj/physical.py). With friction 1 a wheel can then transmit about
    2.39 N x 0.0291 m = 0.070 N m before it slips; the limit sits 15 % below that, so the
    servo saturates before the tyre does and the wheels do not spin at the paper's settings
    (tests/test_dynamic_physics.py measures slip below 2 %). 0.06 N m still accelerates the
    robot to 0.1 m/s in well under one 0.1 s control step.
  Proximity: 24 rangefinders on ring sites at radius r_s, elevation 0.06 m, first at +7.5 deg,
    then every 15 deg counter-clockwise, each ray along its site's +z (outward). A rangefinder
    ignores geoms of its own body; the wheels are inside the ring and behind every ray, so a
    ray never sees its own robot. cutoff 0.1 m = L0; the backend turns "no hit" into inf.
-->
<mujoco model="footbot">
  <compiler angle="radian"/>

  <default>
    <default class="footbot">
      <geom contype="0" conaffinity="0" group="2"/>
      <default class="chassis">
        <geom type="cylinder" rgba="0.75 0.75 0.78 1"/>
      </default>
      <default class="bumper">
        <geom type="sphere" contype="2" conaffinity="2" condim="1" friction="0 0 0" rgba="0 0 0 0"/>
      </default>
      <default class="wheel">
        <geom type="sphere" contype="0" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
              rgba="0 0 0 0"/>
        <joint type="hinge" axis="0 1 0" damping="0" armature="0.001"/>
      </default>
      <default class="tyre">
        <geom type="cylinder" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1" group="1"/>
      </default>
      <default class="caster">
        <geom type="sphere" contype="0" conaffinity="1" condim="1" friction="0 0 0"
              rgba="0.3 0.3 0.3 1"/>
      </default>
      <default class="prox">
        <site type="sphere" size="0.004" group="4" rgba="1 0.2 0.2 0.6"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="footbot" childclass="footbot">
      <freejoint name="root"/>
      <!-- body radius r_s = 0.085036758 m, height 0.146899733 m; bottom 0.01 m above the floor -->
      <geom name="chassis" class="chassis" size="0.085036758 0.068449867" pos="0 0 0.078449867" mass="1.49"/>
      <!-- collision bumper: a sphere of radius r_s at mid-height. Two upright robots touch at
           the equator, so contacts are horizontal and exact; sphere-sphere and sphere-box
           collisions are analytic. (Cylinder-cylinder goes through the general convex
           solver, which now and then reports centimetre depths with tilted normals.) The
           bumper is invisible (alpha 0), so rangefinders see the cylinder, not the sphere. -->
      <geom name="bumper" class="bumper" size="0.085036758" pos="0 0 0.078449867" mass="0"/>
      <!-- heading marker (visual only): a small box on the top plate, pointing forward -->
      <geom name="nose" type="box" size="0.02 0.008 0.002" pos="0.055 0 0.1469" rgba="0.9 0.2 0.1 1"
            contype="0" conaffinity="0" mass="0" group="1"/>
      <!-- passive support: ball casters front and back -->
      <geom name="caster_front" class="caster" size="0.015" pos="0.06 0 0.015" mass="0.005"/>
      <geom name="caster_back" class="caster" size="0.015" pos="-0.06 0 0.015" mass="0.005"/>
      <!-- wheels: radius 0.029112741 m, inter-wheel distance b = 0.14 m; the sphere is the
           contact, the tyre what you see -->
      <body name="wheel_left" pos="0 0.07 0.029112741">
        <joint name="wheel_left" class="wheel"/>
        <geom name="wheel_left" class="wheel" size="0.029112741" mass="0.05"/>
        <geom name="tyre_left" class="tyre" size="0.029112741 0.008" zaxis="0 1 0" mass="0"/>
      </body>
      <body name="wheel_right" pos="0 -0.07 0.029112741">
        <joint name="wheel_right" class="wheel"/>
        <geom name="wheel_right" class="wheel" size="0.029112741" mass="0.05"/>
        <geom name="tyre_right" class="tyre" size="0.029112741 0.008" zaxis="0 1 0" mass="0"/>
      </body>
      <!-- range-and-bearing emitter/receiver on the body axis -->
      <site name="rab" pos="0 0 0.10" size="0.005" group="4"/>
      <!-- 24 proximity sensors; the site's +z is the ray -->
      <site name="prox_00" class="prox" pos="0.084309257 0.011099524 0.06" zaxis="0.991444861 0.130526192 0"/>  <!--   7.5 deg -->
      <site name="prox_01" class="prox" pos="0.078563720 0.032542158 0.06" zaxis="0.923879533 0.382683432 0"/>  <!--  22.5 deg -->
      <site name="prox_02" class="prox" pos="0.067464196 0.051767098 0.06" zaxis="0.793353340 0.608761429 0"/>  <!--  37.5 deg -->
      <site name="prox_03" class="prox" pos="0.051767098 0.067464196 0.06" zaxis="0.608761429 0.793353340 0"/>  <!--  52.5 deg -->
      <site name="prox_04" class="prox" pos="0.032542158 0.078563720 0.06" zaxis="0.382683432 0.923879533 0"/>  <!--  67.5 deg -->
      <site name="prox_05" class="prox" pos="0.011099524 0.084309257 0.06" zaxis="0.130526192 0.991444861 0"/>  <!--  82.5 deg -->
      <site name="prox_06" class="prox" pos="-0.011099524 0.084309257 0.06" zaxis="-0.130526192 0.991444861 0"/>  <!--  97.5 deg -->
      <site name="prox_07" class="prox" pos="-0.032542158 0.078563720 0.06" zaxis="-0.382683432 0.923879533 0"/>  <!-- 112.5 deg -->
      <site name="prox_08" class="prox" pos="-0.051767098 0.067464196 0.06" zaxis="-0.608761429 0.793353340 0"/>  <!-- 127.5 deg -->
      <site name="prox_09" class="prox" pos="-0.067464196 0.051767098 0.06" zaxis="-0.793353340 0.608761429 0"/>  <!-- 142.5 deg -->
      <site name="prox_10" class="prox" pos="-0.078563720 0.032542158 0.06" zaxis="-0.923879533 0.382683432 0"/>  <!-- 157.5 deg -->
      <site name="prox_11" class="prox" pos="-0.084309257 0.011099524 0.06" zaxis="-0.991444861 0.130526192 0"/>  <!-- 172.5 deg -->
      <site name="prox_12" class="prox" pos="-0.084309257 -0.011099524 0.06" zaxis="-0.991444861 -0.130526192 0"/>  <!-- 187.5 deg -->
      <site name="prox_13" class="prox" pos="-0.078563720 -0.032542158 0.06" zaxis="-0.923879533 -0.382683432 0"/>  <!-- 202.5 deg -->
      <site name="prox_14" class="prox" pos="-0.067464196 -0.051767098 0.06" zaxis="-0.793353340 -0.608761429 0"/>  <!-- 217.5 deg -->
      <site name="prox_15" class="prox" pos="-0.051767098 -0.067464196 0.06" zaxis="-0.608761429 -0.793353340 0"/>  <!-- 232.5 deg -->
      <site name="prox_16" class="prox" pos="-0.032542158 -0.078563720 0.06" zaxis="-0.382683432 -0.923879533 0"/>  <!-- 247.5 deg -->
      <site name="prox_17" class="prox" pos="-0.011099524 -0.084309257 0.06" zaxis="-0.130526192 -0.991444861 0"/>  <!-- 262.5 deg -->
      <site name="prox_18" class="prox" pos="0.011099524 -0.084309257 0.06" zaxis="0.130526192 -0.991444861 0"/>  <!-- 277.5 deg -->
      <site name="prox_19" class="prox" pos="0.032542158 -0.078563720 0.06" zaxis="0.382683432 -0.923879533 0"/>  <!-- 292.5 deg -->
      <site name="prox_20" class="prox" pos="0.051767098 -0.067464196 0.06" zaxis="0.608761429 -0.793353340 0"/>  <!-- 307.5 deg -->
      <site name="prox_21" class="prox" pos="0.067464196 -0.051767098 0.06" zaxis="0.793353340 -0.608761429 0"/>  <!-- 322.5 deg -->
      <site name="prox_22" class="prox" pos="0.078563720 -0.032542158 0.06" zaxis="0.923879533 -0.382683432 0"/>  <!-- 337.5 deg -->
      <site name="prox_23" class="prox" pos="0.084309257 -0.011099524 0.06" zaxis="0.991444861 -0.130526192 0"/>  <!-- 352.5 deg -->
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="0.05" forcelimited="true" forcerange="-0.06 0.06"/>
    <velocity name="wheel_right" joint="wheel_right" kv="0.05" forcelimited="true" forcerange="-0.06 0.06"/>
  </actuator>

  <sensor>
    <rangefinder name="prox_00" site="prox_00" cutoff="0.1"/>
    <rangefinder name="prox_01" site="prox_01" cutoff="0.1"/>
    <rangefinder name="prox_02" site="prox_02" cutoff="0.1"/>
    <rangefinder name="prox_03" site="prox_03" cutoff="0.1"/>
    <rangefinder name="prox_04" site="prox_04" cutoff="0.1"/>
    <rangefinder name="prox_05" site="prox_05" cutoff="0.1"/>
    <rangefinder name="prox_06" site="prox_06" cutoff="0.1"/>
    <rangefinder name="prox_07" site="prox_07" cutoff="0.1"/>
    <rangefinder name="prox_08" site="prox_08" cutoff="0.1"/>
    <rangefinder name="prox_09" site="prox_09" cutoff="0.1"/>
    <rangefinder name="prox_10" site="prox_10" cutoff="0.1"/>
    <rangefinder name="prox_11" site="prox_11" cutoff="0.1"/>
    <rangefinder name="prox_12" site="prox_12" cutoff="0.1"/>
    <rangefinder name="prox_13" site="prox_13" cutoff="0.1"/>
    <rangefinder name="prox_14" site="prox_14" cutoff="0.1"/>
    <rangefinder name="prox_15" site="prox_15" cutoff="0.1"/>
    <rangefinder name="prox_16" site="prox_16" cutoff="0.1"/>
    <rangefinder name="prox_17" site="prox_17" cutoff="0.1"/>
    <rangefinder name="prox_18" site="prox_18" cutoff="0.1"/>
    <rangefinder name="prox_19" site="prox_19" cutoff="0.1"/>
    <rangefinder name="prox_20" site="prox_20" cutoff="0.1"/>
    <rangefinder name="prox_21" site="prox_21" cutoff="0.1"/>
    <rangefinder name="prox_22" site="prox_22" cutoff="0.1"/>
    <rangefinder name="prox_23" site="prox_23" cutoff="0.1"/>
  </sensor>
</mujoco>
