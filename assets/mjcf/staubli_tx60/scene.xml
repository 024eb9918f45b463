<!-- TX60 on the floor beside a work table. The arm's geoms do not collide (contype 0); the table marks the work area
     of the square trajectories (tool 0.45-0.60 m above the floor, table top at 0.30 m). -->
<mujoco model="staubli_tx60 scene">
  <include file="staubli_tx60.xml"/>
  <statistic center="0.3 0 0.5" extent="1.0"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="140" elevation="-25"/>
  </visual>
  <asset>
    <texture type="2d" name="grid" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="5 5" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="grid"/>
    <body name="table" pos="0.65 0 0">
      <geom name="table_top" type="box" size="0.25 0.4 0.015" pos="0 0 0.285" rgba="0.55 0.4 0.25 1"/>
      <geom name="table_leg" type="box" size="0.2 0.35 0.135" pos="0 0 0.135" rgba="0.4 0.3 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
