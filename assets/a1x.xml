<!--
  Galaxea A1X, 6-DoF arm with a two-finger gripper, on a table.

  Written for pact from the A1X's kinematic table (the vendor URDF's joint
  origins, axes, limits, efforts and masses). Geometry is capsules and boxes sized to the link
  offsets; inertias are estimated from those shapes. All joint-origin rotations are zero, as in
  the URDF, so every body frame is parallel to its parent at q = 0.

  Frames: the world frame is the arm's base frame (base_link); +x forward, +z up, the table top
  at z = 0. The TCP site sits 0.045 m along +x of gripper_link, between the fingertips.

  Collision groups (MuJoCo collides two geoms when either's contype shares a bit with the
  other's conaffinity):
    arm     contype 1 / conaffinity 0   the arm and gripper (and a payload held rigidly)
    world   contype 2 / conaffinity 1   the table and fixed fixtures
    object  contype 2 / conaffinity 3   movable objects (condim 6: rolling friction too,
                                        so a released round object comes to rest)
  so the arm collides with the world and with objects but never with itself, objects collide
  with the world, the arm and each other, and fixed world geoms never with each other.

  Gripper: the finger pads are high-friction boxes (condim 4 with elliptic cones and
  impratio 10, and noslip_iterations 4 against the soft contacts' slow creep). The gripper servo acts on a tendon that pushes
  both fingers equally and closes to the joints' closed end with a bounded force (40 N on
  the tendon, 20 N per finger, well under the URDF's 100 N effort; kv limits the closing
  speed to about 0.25 m/s per finger, the URDF's velocity limit), so a closed gripper
  squeezes a 30-45 mm object with 7-18 N per finger.

  Task scenes are made by replacing the two markers below (see src/task/scene.rs):
    TASK_WORLD    bodies added to the world (boards, objects, cameras)
    TASK_PAYLOAD  bodies rigidly held by the gripper (the insertion peg)
-->
<mujoco model="a1x">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="4"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
  </visual>

  <default>
    <default class="arm">
      <geom type="capsule" contype="1" conaffinity="0" condim="4" friction="0.6 0.01 0.001"
            rgba="0.75 0.75 0.78 1"/>
      <joint damping="0.5" frictionloss="0.05"/>
    </default>
    <default class="world">
      <geom contype="2" conaffinity="1" condim="4" friction="0.6 0.01 0.001" rgba="0.55 0.45 0.35 1"/>
    </default>
    <default class="object">
      <geom contype="2" conaffinity="3" condim="6" friction="0.9 0.01 0.003" rgba="0.9 0.8 0.2 1"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0.3 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="table" class="world" type="box" pos="0.25 0 -0.02" size="0.5 0.5 0.02"/>
    <camera name="side" pos="0.3 -0.75 0.35" xyaxes="1 0 0 0 0.42 0.91"/>

    <body name="base_link" childclass="arm">
      <inertial pos="0 0 0.03" mass="0.786" diaginertia="0.0012 0.0012 0.0010"/>
      <geom name="base" type="cylinder" pos="0 0 0.04" size="0.05 0.04"/>

      <body name="arm_link1" pos="0 0 0.08605" gravcomp="1">
        <joint name="arm_joint1" type="hinge" axis="0 0 1" range="-2.8798 2.8798" armature="0.05"/>
        <inertial pos="0 -0.002 0.047" mass="0.839" diaginertia="0.0011 0.0011 0.0008"/>
        <geom name="link1" fromto="0 0 0 0 0 0.045" size="0.04"/>

        <body name="arm_link2" pos="0 0.03075 0.04925" gravcomp="1">
          <joint name="arm_joint2" type="hinge" axis="0 1 0" range="0 3.1416" armature="0.05"/>
          <inertial pos="-0.123 -0.030 0.004" mass="1.090" diaginertia="0.0008 0.0090 0.0090"/>
          <geom name="link2" fromto="0 -0.03 0 -0.3 -0.03 0" size="0.032"/>

          <body name="arm_link3" pos="-0.3 0.00025 0" gravcomp="1">
            <joint name="arm_joint3" type="hinge" axis="0 1 0" range="-3.3161 0" armature="0.05"/>
            <inertial pos="0.057 -0.029 0.057" mass="0.739" diaginertia="0.0006 0.0025 0.0025"/>
            <geom name="link3" fromto="0 -0.029 0 0.1747 -0.029 0.075485" size="0.028"/>

            <body name="arm_link4" pos="0.1747 0.0005 0.075485" gravcomp="1">
              <joint name="arm_joint4" type="hinge" axis="0 1 0" range="-1.5708 1.5708" armature="0.02"/>
              <inertial pos="0.070 -0.029 0.054" mass="0.419" diaginertia="0.0004 0.0006 0.0006"/>
              <geom name="link4" fromto="0 -0.029 0 0.08 -0.029 0.0405" size="0.025"/>

              <body name="arm_link5" pos="0.08 -0.031498 0.0405" gravcomp="1">
                <joint name="arm_joint5" type="hinge" axis="0 0 1" range="-1.5708 1.5708" armature="0.01"/>
                <inertial pos="-0.001 0 -0.040" mass="0.054" diaginertia="0.00003 0.00003 0.00002"/>
                <geom name="link5" fromto="0 0 0 0 0 -0.0405" size="0.022"/>

                <body name="arm_link6" pos="0.022503 0 -0.0405" gravcomp="1">
                  <joint name="arm_joint6" type="hinge" axis="1 0 0" range="-2.8798 2.8798" armature="0.01"/>
                  <inertial pos="0.007 0 0" mass="0.031" diaginertia="0.00001 0.00001 0.00001"/>
                  <geom name="link6" fromto="0 0 0 0.06 0 0" size="0.022"/>

                  <body name="gripper_link" pos="0.08165 0 0" gravcomp="1">
                    <inertial pos="-0.031 0 0" mass="0.604" diaginertia="0.0006 0.0008 0.0008"/>
                    <geom name="gripper_body" type="box" pos="-0.01 0 0" size="0.025 0.035 0.025"/>
                    <site name="tcp" pos="0.045 0 0" size="0.004" rgba="1 0.2 0.2 1"/>
                    <camera name="wrist" pos="0 0 0.08" xyaxes="0 -1 0 0.82 0 0.57" fovy="58"/>

                    <body name="gripper_finger1" pos="0.03689 0.013453 0.00012" gravcomp="1">
                      <joint name="gripper_finger_joint1" type="slide" axis="0 1 0" range="0 0.05" damping="2"/>
                      <inertial pos="0.01 0.0035 0" mass="0.027" diaginertia="0.000005 0.000005 0.000005"/>
                      <geom name="finger1" type="box" friction="1.5 0.02 0.002" solref="0.004 1" solimp="0.95 0.99 0.001" pos="0.008 0.0005 0" size="0.016 0.0035 0.012"
                            rgba="0.2 0.2 0.22 1"/>
                    </body>
                    <body name="gripper_finger2" pos="0.03689 -0.013453 -0.00012" gravcomp="1">
                      <joint name="gripper_finger_joint2" type="slide" axis="0 1 0" range="-0.05 0" damping="2"/>
                      <inertial pos="0.01 -0.0035 0" mass="0.027" diaginertia="0.000005 0.000005 0.000005"/>
                      <geom name="finger2" type="box" friction="1.5 0.02 0.002" solref="0.004 1" solimp="0.95 0.99 0.001" pos="0.008 -0.0005 0" size="0.016 0.0035 0.012"
                            rgba="0.2 0.2 0.22 1"/>
                    </body>
                    <!-- TASK_PAYLOAD -->
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <!-- TASK_WORLD -->
  </worldbody>

  <!-- Both fingers move together, as on the real gripper: a fixed tendon whose length is each
       finger's opening (half the width) carries the one gripper actuator, so both fingers
       are pushed with the same force, and the equality keeps them mirrored. -->
  <tendon>
    <fixed name="gripper_opening">
      <joint joint="gripper_finger_joint1" coef="0.5"/>
      <joint joint="gripper_finger_joint2" coef="-0.5"/>
    </fixed>
  </tendon>
  <equality>
    <joint name="finger_coupling" joint1="gripper_finger_joint2" joint2="gripper_finger_joint1"
           polycoef="0 -1 0 0 0" solref="0.005 1"/>
  </equality>

  <!-- Joint-space position servos, force limits = the URDF efforts. -->
  <actuator>
    <position name="act_joint1" joint="arm_joint1" kp="1500" kv="25" forcerange="-27 27" ctrlrange="-2.8798 2.8798"/>
    <position name="act_joint2" joint="arm_joint2" kp="2000" kv="35" forcerange="-50 50" ctrlrange="0 3.1416"/>
    <position name="act_joint3" joint="arm_joint3" kp="1500" kv="18" forcerange="-27 27" ctrlrange="-3.3161 0"/>
    <position name="act_joint4" joint="arm_joint4" kp="400" kv="6" forcerange="-14 14" ctrlrange="-1.5708 1.5708"/>
    <position name="act_joint5" joint="arm_joint5" kp="300" kv="4" forcerange="-14 14" ctrlrange="-1.5708 1.5708"/>
    <position name="act_joint6" joint="arm_joint6" kp="300" kv="3" forcerange="-14 14" ctrlrange="-2.8798 2.8798"/>
    <position name="act_gripper" tendon="gripper_opening" kp="6000" kv="150" forcerange="-40 40" ctrlrange="0 0.05"/>
  </actuator>
</mujoco>
