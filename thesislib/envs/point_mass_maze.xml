<!-- Point-mass maze of ExORL/URLB (thesis Appendix A, "Point-mass Maze"), written from the
     specification: a 0.6 m square arena (walls at +-0.3 m) split into four rooms by a "+"
     of two boxes through the origin (half-length 0.18 m, thickness 0.04 m), which leaves
     0.12 m doorways next to the outer walls. -->
<mujoco model="point mass maze">
  <include file="./common/skybox.xml"/>
  <include file="./common/visual.xml"/>
  <include file="./common/materials.xml"/>

  <option timestep="0.02"/>

  <default>
    <joint type="slide" limited="true" range="-.29 .29" damping="1"/>
    <motor gear=".1" ctrlrange="-1 1" ctrllimited="true"/>
    <default class="wall">
      <geom type="box" material="decoration" contype="1" conaffinity="1"/>
    </default>
  </default>

  <worldbody>
    <light name="light" pos="0 0 1"/>
    <camera name="fixed" pos="0 0 .75" quat="1 0 0 0"/>
    <geom name="ground" type="plane" pos="0 0 0" size=".3 .3 .1" material="grid" contype="0" conaffinity="0"/>
    <geom name="wall_left" class="wall" pos="-.31 0 .02" size=".01 .32 .02"/>
    <geom name="wall_right" class="wall" pos=".31 0 .02" size=".01 .32 .02"/>
    <geom name="wall_bottom" class="wall" pos="0 -.31 .02" size=".32 .01 .02"/>
    <geom name="wall_top" class="wall" pos="0 .31 .02" size=".32 .01 .02"/>
    <geom name="maze_x" class="wall" pos="0 0 .02" size=".18 .02 .02"/>
    <geom name="maze_y" class="wall" pos="0 0 .02" size=".02 .18 .02"/>

    <body name="pointmass" pos="0 0 .01">
      <camera name="cam0" pos="0 -0.3 0.3" xyaxes="1 0 0 0 0.7 0.7"/>
      <joint name="root_x" pos="0 0 0" axis="1 0 0"/>
      <joint name="root_y" pos="0 0 0" axis="0 1 0"/>
      <geom name="pointmass" type="sphere" size=".01" material="self" mass=".3" contype="1" conaffinity="1"/>
    </body>

    <geom name="target" pos="0 0 .01" material="target" type="sphere" size=".015" contype="0" conaffinity="0"/>
  </worldbody>

  <actuator>
    <motor name="tx" joint="root_x"/>
    <motor name="ty" joint="root_y"/>
  </actuator>
</mujoco>
