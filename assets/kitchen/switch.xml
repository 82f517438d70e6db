<!-- The stove switch: a rocker on a hinge. Pressing its raised end down flips it; joint friction holds it
     where it is left, and the cooking logic reads its angle with hysteresis (on above +on_angle, off below
     -off_angle). Negative angles are off. -->
<mujoco model="switch">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="switch">
      <geom name="housing" type="box" size="0.03 0.05 0.007" pos="0 0 0.007" rgba="0.9 0.9 0.88 1"/>
      <body name="rocker" pos="0 0 0.035">
        <joint name="hinge" type="hinge" axis="1 0 0" range="-0.3 0.3" damping="0.02" frictionloss="0.02"
               armature="0.0005" limited="true"/>
        <inertial pos="0 0 0" mass="0.02" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="rocker_plate" type="box" size="0.02 0.045 0.006" rgba="0.75 0.1 0.1 1"
              friction="0.9 0.005 0.0001"/>
        <geom name="rocker_pivot" type="cylinder" size="0.006 0.02" euler="0 1.5707963 0" rgba="0.3 0.3 0.3 1"
              contype="0" conaffinity="0"/>
        <!-- Pressing the +y end down turns the switch off; pressing the -y end turns it on. -->
        <site name="press_off" pos="0 0.034 0.006" size="0.004" group="4"/>
        <site name="press_on" pos="0 -0.034 0.006" size="0.004" group="4"/>
      </body>
    </body>
  </worldbody>
</mujoco>
