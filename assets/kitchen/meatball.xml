<!-- A meatball: a 4 cm sphere, 35 g. Rolling friction (condim 6) stands for its uneven surface, so it
     settles instead of rolling for ever. The body frame is at its centre. -->
<mujoco model="meatball">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="meatball">
      <geom name="ball" type="sphere" size="0.02" mass="0.035" rgba="0.85 0.45 0.45 1" condim="6"
            friction="0.9 0.005 0.002"/>
    </body>
  </worldbody>
</mujoco>
