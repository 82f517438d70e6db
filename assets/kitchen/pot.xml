<!-- A small pot: a flat bottom, a ring of 16 wall segments and one straight handle along +x.
     Total mass about 0.35 kg (README.md). The body frame is at the centre of the bottom's underside. -->
<mujoco model="pot">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="pot_wall">
      <geom type="box" size="0.0165 0.003 0.032" rgba="0.62 0.64 0.68 1" mass="0.012"
            friction="0.6 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <body name="pot">
      <geom name="bottom" type="cylinder" size="0.08 0.004" pos="0 0 0.004" rgba="0.5 0.52 0.56 1" mass="0.1"
            friction="0.6 0.005 0.0001"/>
      <geom name="wall00" class="pot_wall" pos="0.07700 0.00000 0.036" euler="0 0 1.57080"/>
      <geom name="wall01" class="pot_wall" pos="0.07114 0.02947 0.036" euler="0 0 1.96350"/>
      <geom name="wall02" class="pot_wall" pos="0.05445 0.05445 0.036" euler="0 0 2.35619"/>
      <geom name="wall03" class="pot_wall" pos="0.02947 0.07114 0.036" euler="0 0 2.74889"/>
      <geom name="wall04" class="pot_wall" pos="0.00000 0.07700 0.036" euler="0 0 3.14159"/>
      <geom name="wall05" class="pot_wall" pos="-0.02947 0.07114 0.036" euler="0 0 3.53429"/>
      <geom name="wall06" class="pot_wall" pos="-0.05445 0.05445 0.036" euler="0 0 3.92699"/>
      <geom name="wall07" class="pot_wall" pos="-0.07114 0.02947 0.036" euler="0 0 4.31969"/>
      <geom name="wall08" class="pot_wall" pos="-0.07700 0.00000 0.036" euler="0 0 4.71239"/>
      <geom name="wall09" class="pot_wall" pos="-0.07114 -0.02947 0.036" euler="0 0 5.10509"/>
      <geom name="wall10" class="pot_wall" pos="-0.05445 -0.05445 0.036" euler="0 0 5.49779"/>
      <geom name="wall11" class="pot_wall" pos="-0.02947 -0.07114 0.036" euler="0 0 5.89049"/>
      <geom name="wall12" class="pot_wall" pos="-0.00000 -0.07700 0.036" euler="0 0 6.28319"/>
      <geom name="wall13" class="pot_wall" pos="0.02947 -0.07114 0.036" euler="0 0 6.67588"/>
      <geom name="wall14" class="pot_wall" pos="0.05445 -0.05445 0.036" euler="0 0 7.06858"/>
      <geom name="wall15" class="pot_wall" pos="0.07114 -0.02947 0.036" euler="0 0 7.46128"/>
      <geom name="handle" type="box" size="0.05 0.011 0.008" pos="0.13 0 0.055" rgba="0.12 0.12 0.12 1"
            mass="0.05" friction="1.0 0.01 0.0001"/>
      <site name="center" pos="0 0 0.008" size="0.005" group="4"/>
      <site name="handle_grip" pos="0.135 0 0.055" size="0.005" group="4"/>
    </body>
  </worldbody>
</mujoco>
