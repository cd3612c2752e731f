<!-- BallBalance, authored for orso-warp after Isaac Gym's BallBalance task: a round tray on three
     actuated telescopic legs (a 3-RPS parallel platform) keeps a ball on its top.
     Each leg is a passive base hinge (tilting in its radial plane) and an actuated slide; its tip is
     joined to the tray (a free body) by a connect equality (a ball joint), closing three loops:
     the platform's 12 DoF - 9 equality rows = the 3 DoF the three leg servos drive (height, roll, pitch).
     MuJoCo-Warp settings: Euler integrator, timestep 5 ms, Newton solver with 4 iterations and
     8 line-search iterations, pyramidal cones.
     Contacts: only the ball collides (with the tray; the floor is visual), so a world has 1 contact
     (2 while the ball rolls over the tray's rim). Per world: nconmax = 8, njmax = 48 (9 equality rows,
     up to 6 joint-limit rows, 4 pyramidal rows per contact). Measured: at most 2 contacts and 13 rows
     in a world in 64-world rollouts of 300 steps (random, random-walk and constant-push actions);
     tests/test_isaac_tasks.py checks no world overflows. -->
<mujoco model="ballbalance">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler" solver="Newton" iterations="4" ls_iterations="8" cone="pyramidal"/>
  <default>
    <joint damping="0.5" armature="0.01"/>
    <geom contype="0" conaffinity="0" friction="1 0.005 0.0001" rgba="0.6 0.6 0.65 1"/>
    <default class="leg_hinge">
      <joint type="hinge" range="-0.6 0.6" damping="0.1"/>
    </default>
    <default class="leg_slide">
      <joint type="slide" axis="0 0 1" range="-0.12 0.12" damping="40"/>
      <position kp="1500" ctrlrange="-0.1 0.1" forcerange="-200 200"/>
    </default>
    <default class="lower_leg">
      <geom type="cylinder" size="0.02" fromto="0 0 0 0 0 0.3" mass="0.2" rgba="0.3 0.3 0.35 1"/>
    </default>
    <default class="upper_leg">
      <geom type="capsule" size="0.012" fromto="0 0 0.1 0 0 0.49" mass="0.1" rgba="0.8 0.5 0.2 1"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.9 0.8 1"/>
    <!-- legs at 90, 210 and 330 degrees, radius 0.2 m; each base hinge axis is tangential -->
    <body name="leg0" pos="0 0.2 0">
      <joint name="leg0_tilt" class="leg_hinge" axis="1 0 0"/>
      <geom class="lower_leg"/>
      <body name="leg0_upper">
        <joint name="leg0" class="leg_slide"/>
        <geom class="upper_leg"/>
      </body>
    </body>
    <body name="leg1" pos="-0.173205 -0.1 0">
      <joint name="leg1_tilt" class="leg_hinge" axis="-0.5 0.866025 0"/>
      <geom class="lower_leg"/>
      <body name="leg1_upper">
        <joint name="leg1" class="leg_slide"/>
        <geom class="upper_leg"/>
      </body>
    </body>
    <body name="leg2" pos="0.173205 -0.1 0">
      <joint name="leg2_tilt" class="leg_hinge" axis="-0.5 -0.866025 0"/>
      <geom class="lower_leg"/>
      <body name="leg2_upper">
        <joint name="leg2" class="leg_slide"/>
        <geom class="upper_leg"/>
      </body>
    </body>
    <body name="tray" pos="0 0 0.5">
      <freejoint name="tray"/>
      <geom name="tray" type="cylinder" size="0.25 0.01" mass="1.0" contype="1" conaffinity="1" rgba="0.2 0.4 0.8 1"/>
    </body>
    <body name="ball" pos="0 0 0.6">
      <freejoint name="ball"/>
      <geom name="ball" type="sphere" size="0.04" mass="0.25" contype="1" conaffinity="1" condim="3" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="tray" body2="leg0_upper"/>
    <exclude body1="tray" body2="leg1_upper"/>
    <exclude body1="tray" body2="leg2_upper"/>
  </contact>
  <equality>
    <connect name="leg0_top" body1="leg0_upper" body2="tray" anchor="0 0 0.49" solref="0.01 1"/>
    <connect name="leg1_top" body1="leg1_upper" body2="tray" anchor="0 0 0.49" solref="0.01 1"/>
    <connect name="leg2_top" body1="leg2_upper" body2="tray" anchor="0 0 0.49" solref="0.01 1"/>
  </equality>
  <actuator>
    <position name="leg0" joint="leg0" class="leg_slide"/>
    <position name="leg1" joint="leg1" class="leg_slide"/>
    <position name="leg2" joint="leg2" class="leg_slide"/>
  </actuator>
</mujoco>
