<!-- A single-burner stove: a base housing and a burner plate whose colour and emission show its heat. -->
<mujoco model="stove">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="stove">
      <geom name="base" type="box" size="0.12 0.12 0.02" pos="0 0 0.02" rgba="0.15 0.15 0.16 1"
            friction="0.7 0.005 0.0001"/>
      <!-- The burner is the heat source: the pot is "on the burner" when its bottom rests on this geom. -->
      <geom name="burner" type="cylinder" size="0.09 0.005" pos="0 0 0.045" rgba="0.22 0.22 0.22 1"
            friction="0.7 0.005 0.0001" material="burner_mat"/>
      <site name="burner_center" pos="0 0 0.05" size="0.005" group="4"/>
      <camera name="stove_close" pos="0.3 -0.25 0.3" xyaxes="0.64 0.768 0 -0.426 0.355 0.832" fovy="45"/>
    </body>
  </worldbody>
  <asset>
    <material name="burner_mat" rgba="0.22 0.22 0.22 1" emission="0"/>
  </asset>
</mujoco>
