<!-- One point machine beside a stretch of track (for viewing; the generator builds its own many-machine models). -->
<mujoco model="point_machine scene">
  <include file="point_machine.xml"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="2 2 0.05" pos="0 0 -0.1" rgba="0.35 0.35 0.3 1" contype="0" conaffinity="0"/>
    <geom name="rail_left" type="box" size="1.5 0.036 0.09" pos="0.4 0.76 -0.01" rgba="0.6 0.6 0.6 1" contype="0"
          conaffinity="0"/>
    <geom name="rail_right" type="box" size="1.5 0.036 0.09" pos="0.4 -0.76 -0.01" rgba="0.6 0.6 0.6 1" contype="0"
          conaffinity="0"/>
    <geom name="housing" type="box" size="0.3 0.2 0.12" pos="-0.4 0 0.02" rgba="0.2 0.3 0.5 1" contype="0"
          conaffinity="0"/>
  </worldbody>
</mujoco>
