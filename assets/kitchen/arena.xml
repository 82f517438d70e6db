<!-- The arena: floor, kitchen counter, lights and cameras. Physics options live here, never in the
     attached asset files (an attach "conflict" on <option> makes MuJoCo write MUJOCO_LOG.TXT). -->
<mujoco model="kitchen">
  <compiler angle="radian" autolimits="true"/>
  <!-- timestep and solver: see README.md ("Physics settings"). -->
  <option timestep="0.004" integrator="implicitfast" cone="elliptic" impratio="10" iterations="100"
          ls_iterations="50">
    <flag multiccd="enable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="960" azimuth="160" elevation="-30"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.55 0.5 0.45" rgb2="0.45 0.4 0.35" width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="8 8"/>
    <material name="counter_mat" rgba="0.82 0.80 0.76 1" specular="0.2"/>
    <material name="cabinet_mat" rgba="0.35 0.27 0.2 1"/>
  </asset>
  <worldbody>
    <light name="key_light" pos="0.4 -0.6 2.6" dir="0 0.3 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill_light" pos="1.4 0.8 2.2" dir="-0.6 -0.3 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor_mat"/>
    <body name="counter">
      <!-- Counter top at z = 0.9 m (a standard kitchen counter); the arm is mounted on it at the origin's xy. -->
      <geom name="counter_top" type="box" size="0.55 0.7 0.02" pos="0.35 0 0.88" material="counter_mat"
            friction="0.7 0.005 0.0001"/>
      <geom name="counter_cabinet" type="box" size="0.53 0.68 0.43" pos="0.35 0 0.43" material="cabinet_mat"/>
      <site name="arm_mount" pos="0 0 0.9" size="0.01" group="4"/>
    </body>
    <!-- Both cameras frame the whole counter top and the arm at its home pose with a few % margin
         (tests/test_render.py projects them): the overview from the front right, 35 deg down; the front
         view from the far side of the counter, facing the arm, 28 deg down. -->
    <camera name="overview" pos="1.78 -1.074 2.245" xyaxes="0.643 0.766 0 -0.439 0.369 0.819" fovy="45"/>
    <camera name="front" pos="1.754 0 1.917" xyaxes="0 1 0 -0.469 0 0.883" fovy="50"/>
  </worldbody>
  <equality>
    <!-- Melted butter: switched on at run time by elden_kitchen/sim.py, which sets its relative pose, so the
         puddle stays where it melted, in the pot. Inactive until then. The bodies are the attached objects'
         inner bodies (fixed to their free frames), resolved when the scene is composed. -->
    <weld name="butter_melted" body1="butter/butter" body2="pot/pot" active="false" solref="0.008 1"
          solimp="0.95 0.99 0.001"/>
  </equality>
</mujoco>
