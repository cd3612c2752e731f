<!-- FrankaCabinet for orso-warp, after Isaac Gym's FrankaCabinet: a Franka Emika Panda (7-DoF arm and a
     two-finger gripper, 9 actuated joints) opens the top drawer of a cabinet by its handle.
     The arm is authored from Franka's published kinematics (the modified DH parameters: d1 0.333,
     d3 0.316, a4 0.0825, a5 -0.0825, d5 0.384, a7 0.088, flange 0.107, hand 0.1034 to the grasp point;
     joint ranges from the datasheet) and link masses (as carried into MuJoCo Menagerie's panda model).
     No model file is copied: every link is one capsule (the fingers too), so the repository needs no
     meshes. The cabinet and drawer are authored here (boxes; the handle is a capsule bar standing 4 cm
     off the drawer front, at 0.7 m height, 0.7 m in front of the robot's base).
     Actuators: Isaac Gym drives the joints by position targets that move by speed x action per step;
     here each joint has an integrated-velocity servo (dyntype integrator: the activation is the joint
     target, d(target)/dt = ctrl, clamped to the joint's range) with force kp (target - q) - kv qdot,
     kp as Menagerie's panda (fingers: kp 1000 N/m).
     MuJoCo-Warp settings: implicitfast integrator (the servos' damping is implicit), timestep 5 ms,
     Newton solver with 4 iterations and 8 line-search iterations, pyramidal cones, condim 3.
     Contacts: the robot's geoms collide with the cabinet, drawer and floor (contype 1 / conaffinity 0
     against contype 2 / conaffinity 1), never with each other; the cabinet does not collide with its
     drawer (the slide joint and its range hold the drawer). Capsules against boxes, capsules and the
     plane give at most 2 contacts a pair.
     Per-world sizes: nconmax = 16 contacts, njmax = 80 constraint rows (4 pyramidal rows per contact,
     up to 10 joint-limit rows). Measured: at most 5 contacts and 16 rows in a world in 64-world
     rollouts of 150-300 steps (random, random-walk and constant-push actions), 2 contacts while the
     gripper pulls the handle; the sizes leave room for several links pressed against the cabinet at
     once; tests/test_isaac_tasks.py checks no world overflows. -->
<mujoco model="franka_cabinet">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="4" ls_iterations="8" cone="pyramidal"/>
  <default>
    <joint axis="0 0 1" damping="1" armature="0.1"/>
    <geom condim="3" friction="1 0.005 0.0001"/>
    <default class="robot">
      <geom type="capsule" contype="1" conaffinity="0" rgba="0.95 0.95 0.95 1"/>
    </default>
    <default class="finger">
      <joint type="slide" axis="0 1 0" range="0 0.04" damping="10"/>
    </default>
    <default class="env">
      <geom type="box" contype="2" conaffinity="1" rgba="0.55 0.4 0.3 1"/>
    </default>
    <default class="arm">
      <general dyntype="integrator" biastype="affine" ctrlrange="-2 2"/>
    </default>
    <default class="gripper">
      <general dyntype="integrator" biastype="affine" ctrlrange="-0.2 0.2" gainprm="1000" biasprm="0 -1000 -100"
               forcerange="-20 20" actrange="0 0.04"/>
    </default>
  </default>
  <worldbody>
    <light pos="0.4 0 2" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" contype="2" conaffinity="1" rgba="0.8 0.85 0.8 1"/>
      <body name="link0">
        <geom class="robot" fromto="0 0 0 0 0 0.2" size="0.07" mass="0.63"/>
        <body name="link1" pos="0 0 0.333">
          <joint name="joint1" range="-2.8973 2.8973"/>
          <geom class="robot" fromto="0 0 -0.13 0 0 0" size="0.06" mass="4.97"/>
          <body name="link2" quat="1 -1 0 0">
            <joint name="joint2" range="-1.7628 1.7628"/>
            <geom class="robot" fromto="0 0 0 0 -0.316 0" size="0.06" mass="0.65"/>
            <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
              <joint name="joint3" range="-2.8973 2.8973"/>
              <geom class="robot" fromto="0 0 0 0.0825 0 0" size="0.055" mass="3.23"/>
              <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
                <joint name="joint4" range="-3.0718 -0.0698"/>
                <geom class="robot" fromto="0 0 0 -0.0825 0.1 0" size="0.055" mass="3.59"/>
                <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                  <joint name="joint5" range="-2.8973 2.8973"/>
                  <geom class="robot" fromto="0 0 -0.26 0 0 0" size="0.05" mass="1.23"/>
                  <body name="link6" quat="1 1 0 0">
                    <joint name="joint6" range="-0.0175 3.7525"/>
                    <geom class="robot" fromto="0 0 0 0.088 0 0" size="0.05" mass="1.67"/>
                    <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                      <joint name="joint7" range="-2.8973 2.8973"/>
                      <geom class="robot" fromto="0 0 0 0 0 0.07" size="0.045" mass="0.74"/>
                      <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                        <geom class="robot" fromto="0 -0.08 0.03 0 0.08 0.03" size="0.03" mass="0.73"/>
                        <body name="grasp" pos="0 0 0.1034"/>
                        <body name="left_finger" pos="0 0 0.0584">
                          <joint name="finger_joint1" class="finger"/>
                          <geom class="robot" fromto="0 0.008 0.005 0 0.008 0.05" size="0.008" mass="0.015"/>
                          <body name="left_pad" pos="0 0.008 0.035"/>
                        </body>
                        <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                          <joint name="finger_joint2" class="finger"/>
                          <geom class="robot" fromto="0 0.008 0.005 0 0.008 0.05" size="0.008" mass="0.015"/>
                          <body name="right_pad" pos="0 0.008 0.035"/>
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
    <!-- cabinet: front at x = 0.74, 0.4 m deep, 0.6 m wide, 0.8 m tall; the drawer's opening is z 0.61..0.79 -->
    <body name="cabinet" pos="0.94 0 0">
      <geom class="env" name="cab_left" size="0.2 0.01 0.4" pos="0 0.3 0.4"/>
      <geom class="env" name="cab_right" size="0.2 0.01 0.4" pos="0 -0.3 0.4"/>
      <geom class="env" name="cab_top" size="0.2 0.31 0.01" pos="0 0 0.8"/>
      <geom class="env" name="cab_back" size="0.01 0.31 0.4" pos="0.2 0 0.4"/>
      <geom class="env" name="cab_shelf" size="0.2 0.29 0.01" pos="0 0 0.6"/>
      <geom class="env" name="cab_lower_front" size="0.01 0.29 0.3" pos="-0.19 0 0.3"/>
    </body>
    <!-- drawer: origin on its front face; opens toward the robot (-x) by up to 0.4 m -->
    <body name="drawer" pos="0.74 0 0.7">
      <joint name="drawer" type="slide" axis="-1 0 0" range="0 0.4" damping="2" armature="0.01"/>
      <geom class="env" name="drawer_front" size="0.01 0.28 0.085" pos="0.01 0 0" mass="0.6" rgba="0.7 0.5 0.35 1"/>
      <geom class="env" name="drawer_bottom" size="0.18 0.27 0.005" pos="0.2 0 -0.075" mass="0.4"/>
      <geom class="env" name="drawer_left" size="0.18 0.005 0.06" pos="0.2 0.27 -0.02" mass="0.15"/>
      <geom class="env" name="drawer_right" size="0.18 0.005 0.06" pos="0.2 -0.27 -0.02" mass="0.15"/>
      <geom class="env" name="drawer_back" size="0.005 0.27 0.06" pos="0.375 0 -0.02" mass="0.1"/>
      <geom class="env" name="handle_left" type="capsule" fromto="0 0.1 0 -0.04 0.1 0" size="0.008" mass="0.02" rgba="0.2 0.2 0.2 1"/>
      <geom class="env" name="handle_right" type="capsule" fromto="0 -0.1 0 -0.04 -0.1 0" size="0.008" mass="0.02" rgba="0.2 0.2 0.2 1"/>
      <geom class="env" name="handle" type="capsule" fromto="-0.04 -0.1 0 -0.04 0.1 0" size="0.01" mass="0.05" rgba="0.2 0.2 0.2 1"/>
      <body name="handle" pos="-0.04 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <general name="joint1" joint="joint1" class="arm" gainprm="4500" biasprm="0 -4500 -450" forcerange="-87 87" actrange="-2.8973 2.8973"/>
    <general name="joint2" joint="joint2" class="arm" gainprm="4500" biasprm="0 -4500 -450" forcerange="-87 87" actrange="-1.7628 1.7628"/>
    <general name="joint3" joint="joint3" class="arm" gainprm="3500" biasprm="0 -3500 -350" forcerange="-87 87" actrange="-2.8973 2.8973"/>
    <general name="joint4" joint="joint4" class="arm" gainprm="3500" biasprm="0 -3500 -350" forcerange="-87 87" actrange="-3.0718 -0.0698"/>
    <general name="joint5" joint="joint5" class="arm" gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12" actrange="-2.8973 2.8973"/>
    <general name="joint6" joint="joint6" class="arm" gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12" actrange="-0.0175 3.7525"/>
    <general name="joint7" joint="joint7" class="arm" gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12" actrange="-2.8973 2.8973"/>
    <general name="finger_joint1" joint="finger_joint1" class="gripper"/>
    <general name="finger_joint2" joint="finger_joint2" class="gripper"/>
  </actuator>
</mujoco>
