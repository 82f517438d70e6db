<!-- A pat of butter: a 3 cm cube, 25 g (density ~920 kg/m^3). The body frame is at its centre. -->
<mujoco model="butter">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="butter">
      <geom name="block" type="box" size="0.015 0.015 0.015" mass="0.025" rgba="0.98 0.90 0.45 1"
            friction="0.8 0.005 0.0001"/>
    </body>
  </worldbody>
</mujoco>
