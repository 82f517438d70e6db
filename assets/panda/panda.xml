<!-- A 7-DoF arm with the Franka Emika Panda's published kinematics and joint limits, built from primitive
     geoms, with a two-finger parallel-jaw gripper. Provenance of every number: README.md beside this file. -->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="panda">
      <joint armature="0.3" damping="1" frictionloss="0"/>
      <geom rgba="0.92 0.92 0.95 1" contype="1" conaffinity="1" condim="3" friction="0.6 0.005 0.0001"
            solref="0.01 1"/>
      <position kp="4500" kv="120" forcerange="-87 87"/>
      <default class="wrist">
        <joint armature="0.1"/>
        <position kp="2000" kv="30" forcerange="-12 12"/>
      </default>
      <default class="dark">
        <geom rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="finger">
        <joint type="slide" armature="0.01" damping="10" range="0 0.04"/>
        <geom rgba="0.25 0.25 0.28 1"/>
        <default class="pad">
          <!-- Rubber pads: high friction, torsional friction (condim 4), stiff, elliptic-cone friendly. -->
          <geom type="box" condim="4" friction="1.2 0.05 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"
                priority="1" rgba="0.1 0.1 0.1 1"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial pos="-0.041 -0.0001 0.05" mass="0.63" diaginertia="0.0032 0.0041 0.0036"/>
      <geom name="link0_base" type="cylinder" size="0.09 0.045" pos="0 0 0.045" class="dark"/>
      <geom name="link0_column" type="capsule" size="0.065" fromto="0 0 0.06 0 0 0.17"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial pos="0.0039 0.0021 -0.0475" mass="4.97" diaginertia="0.0271 0.0266 0.0091"/>
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom name="link1_body" type="capsule" size="0.06" fromto="0 0 -0.12 0 0 -0.02"/>
        <geom name="link1_shoulder" type="capsule" size="0.06" fromto="0 -0.06 0 0 0.06 0"/>
        <body name="link2" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
          <inertial pos="-0.0031 -0.0294 0.0046" mass="0.65" diaginertia="0.0080 0.0028 0.0080"/>
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom name="link2_upper" type="capsule" size="0.06" fromto="0 0 0 0 -0.22 0"/>
          <body name="link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
            <inertial pos="0.0275 0.0393 -0.0666" mass="3.23" diaginertia="0.0372 0.0361 0.0108"/>
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom name="link3_body" type="capsule" size="0.055" fromto="0 0 -0.12 0 0 -0.02"/>
            <geom name="link3_elbow" type="capsule" size="0.055" fromto="0.0825 0 0 0.0825 0 -0.07"/>
            <body name="link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
              <inertial pos="-0.0532 0.1047 0.0275" mass="3.59" diaginertia="0.0259 0.0196 0.0286"/>
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom name="link4_elbow" type="capsule" size="0.055" fromto="0 0 -0.04 0 0 0.04"/>
              <geom name="link4_forearm" type="capsule" size="0.05" fromto="-0.0825 0.08 0 -0.0825 0.25 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
                <inertial pos="-0.011 0.0425 -0.2326" mass="1.23" diaginertia="0.0356 0.0294 0.0087"/>
                <joint name="joint5" class="wrist" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom name="link5_body" type="capsule" size="0.045" fromto="0 0.04 -0.16 0 0.04 -0.08"/>
                <geom name="link5_wrist" type="capsule" size="0.045" fromto="0 0 -0.06 0 0 0.0"/>
                <body name="link6" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                  <inertial pos="0.0601 -0.0141 -0.0104" mass="1.67" diaginertia="0.0020 0.0043 0.0054"/>
                  <joint name="joint6" class="wrist" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom name="link6_body" type="capsule" size="0.045" fromto="0 0 -0.03 0 0 0.02"/>
                  <geom name="link6_arm" type="capsule" size="0.04" fromto="0.0 0 0 0.088 0 0" class="dark"/>
                  <body name="link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                    <inertial pos="0.0105 0.0043 0.0612" mass="0.74" diaginertia="0.0125 0.0100 0.0048"/>
                    <joint name="joint7" class="wrist" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom name="link7_flange" type="cylinder" size="0.045 0.02" pos="0 0 0.06" class="dark"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <inertial pos="0 0 0.03" mass="0.73" diaginertia="0.0025 0.0024 0.0017"/>
                      <geom name="hand_palm" type="box" size="0.02 0.095 0.025" pos="0 0 0.03"/>
                      <geom name="hand_mount" type="cylinder" size="0.04 0.006" pos="0 0 0.004" class="dark"/>
                      <site name="tcp" pos="0 0 0.1034" size="0.006" rgba="1 0.2 0.2 0.6" group="4"/>
                      <body name="left_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial pos="0 0.01 0.025" mass="0.015" diaginertia="2.4e-6 2.4e-6 8e-7"/>
                        <joint name="finger_left" class="finger" axis="0 1 0"/>
                        <geom name="left_finger_body" type="box" size="0.01 0.006 0.02" pos="0 0.012 0.02" class="finger"/>
                        <geom name="left_pad" class="pad" size="0.009 0.003 0.013" pos="0 0.004 0.043"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial pos="0 -0.01 0.025" mass="0.015" diaginertia="2.4e-6 2.4e-6 8e-7"/>
                        <joint name="finger_right" class="finger" axis="0 -1 0"/>
                        <geom name="right_finger_body" type="box" size="0.01 0.006 0.02" pos="0 -0.012 0.02" class="finger"/>
                        <geom name="right_pad" class="pad" size="0.009 0.003 0.013" pos="0 -0.004 0.043"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Gripper opening: the mean finger travel. One actuator drives both fingers through it. -->
    <fixed name="gripper">
      <joint joint="finger_left" coef="0.5"/>
      <joint joint="finger_right" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_coupling" joint1="finger_left" joint2="finger_right" solimp="0.95 0.99 0.001" solref="0.005 1"/>
  </equality>

  <contact>
    <exclude name="exclude_link0_link1" body1="link0" body2="link1"/>
    <exclude name="exclude_link1_link2" body1="link1" body2="link2"/>
    <exclude name="exclude_link2_link3" body1="link2" body2="link3"/>
    <exclude name="exclude_link3_link4" body1="link3" body2="link4"/>
    <exclude name="exclude_link4_link5" body1="link4" body2="link5"/>
    <exclude name="exclude_link5_link6" body1="link5" body2="link6"/>
    <exclude name="exclude_link6_link7" body1="link6" body2="link7"/>
    <exclude name="exclude_link7_hand" body1="link7" body2="hand"/>
    <exclude name="exclude_link5_link7" body1="link5" body2="link7"/>
    <exclude name="exclude_hand_left" body1="hand" body2="left_finger"/>
    <exclude name="exclude_hand_right" body1="hand" body2="right_finger"/>
    <exclude name="exclude_fingers" body1="left_finger" body2="right_finger"/>
  </contact>

  <actuator>
    <position name="actuator1" joint="joint1" class="panda" ctrlrange="-2.8973 2.8973"/>
    <position name="actuator2" joint="joint2" class="panda" ctrlrange="-1.7628 1.7628"/>
    <position name="actuator3" joint="joint3" class="panda" ctrlrange="-2.8973 2.8973"/>
    <position name="actuator4" joint="joint4" class="panda" ctrlrange="-3.0718 -0.0698"/>
    <position name="actuator5" joint="joint5" class="wrist" ctrlrange="-2.8973 2.8973"/>
    <position name="actuator6" joint="joint6" class="wrist" ctrlrange="-0.0175 3.7525"/>
    <position name="actuator7" joint="joint7" class="wrist" ctrlrange="-2.8973 2.8973"/>
    <!-- Franka Hand: 70 N continuous grasp force (datasheet); kp sets the squeeze at a given closing error. -->
    <position name="gripper" tendon="gripper" kp="4000" kv="40" ctrlrange="0 0.04" forcerange="-140 140" class="panda"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.785 0 -2.356 0 1.571 0.785 0.04 0.04" ctrl="0 -0.785 0 -2.356 0 1.571 0.785 0.04"/>
  </keyframe>
</mujoco>
