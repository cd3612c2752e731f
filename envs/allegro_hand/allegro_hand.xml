<!-- Allegro Hand (Wonik Robotics, v4, right hand) for orso-warp, authored from the hand's published
     kinematics: the link frames, joint axes and joint ranges of Wonik's Allegro URDF, as carried over into
     MuJoCo Menagerie's wonik_allegro model. No model file was copied: Menagerie's mesh-based model is not
     in any package that installs offline (mujoco-menagerie's pip package downloads it at run time), so
     every link is a primitive here (capsules; the palm and the thumb's base are boxes), with masses close
     to the URDF's (1.1 kg in all). Palm up, fingers along +x, as in Isaac Gym's AllegroHand task; the
     cube (6 cm, 100 g) rests on the palm.
     Actuators: one position servo per joint, kp = 3 N m/rad, written as general actuators whose
     ctrl in [-1, 1] maps onto the joint's range (force = kp (mid + half_range ctrl - q)), forces
     clipped to +-0.7 N m.
     MuJoCo-Warp settings: implicitfast integrator (implicit joint damping), timestep 5 ms, Newton solver
     with 6 iterations and 10 line-search iterations, pyramidal cones, condim 3 everywhere. The hand's
     geoms collide only with the cube (contype 1 / conaffinity 0), never with each other; no floor (a
     dropped cube ends the episode), so contacts are cube-hand only: capsule-box pairs give at most 2
     contacts and the palm-cube box-box pair at most 8.
     Per-world sizes: nconmax = 32 contacts, njmax = 160 constraint rows (4 pyramidal rows per contact,
     up to 16 joint-limit rows). Measured in 64-world rollouts of 100 steps (random, random-walk and
     open/close-the-hand actions): at most 17 contacts and 70 rows in a world, so about 2x headroom for
     a policy that grasps the cube with every link; tests/test_isaac_tasks.py checks no world overflows. -->
<mujoco model="allegro_hand">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="6" ls_iterations="10" cone="pyramidal"/>
  <default>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
    <joint type="hinge" axis="0 1 0" damping="0.1" armature="0.001"/>
    <general ctrlrange="-1 1" biastype="affine" forcerange="-0.7 0.7"/>
    <default class="link">
      <geom type="capsule" size="0.012"/>
    </default>
    <default class="tip">
      <geom type="capsule" size="0.012" rgba="0.9 0.9 0.9 1"/>
    </default>
    <default class="base">
      <joint axis="0 0 1" range="-0.47 0.47"/>
    </default>
    <default class="proximal">
      <joint range="-0.196 1.61"/>
    </default>
    <default class="medial">
      <joint range="-0.174 1.709"/>
    </default>
    <default class="distal">
      <joint range="-0.227 1.618"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <body name="palm" pos="0 0 0.5" quat="0 1 0 1">
      <geom name="palm" type="box" size="0.0204 0.0565 0.0475" pos="-0.0093 0 -0.0475" mass="0.4"/>
      <!-- index (first) finger -->
      <body name="ff_base" pos="0 0.0435 -0.001542" quat="0.999048 -0.0436194 0 0">
        <joint name="ffj0" class="base"/>
        <geom class="link" fromto="0 0 0 0 0 0.0164" mass="0.012"/>
        <body name="ff_proximal" pos="0 0 0.0164">
          <joint name="ffj1" class="proximal"/>
          <geom class="link" fromto="0 0 0 0 0 0.054" mass="0.065"/>
          <body name="ff_medial" pos="0 0 0.054">
            <joint name="ffj2" class="medial"/>
            <geom class="link" fromto="0 0 0 0 0 0.0384" mass="0.036"/>
            <body name="ff_distal" pos="0 0 0.0384">
              <joint name="ffj3" class="distal"/>
              <geom class="tip" fromto="0 0 0 0 0 0.03" mass="0.026"/>
              <body name="ff_tip" pos="0 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
      <!-- middle finger -->
      <body name="mf_base" pos="0 0 0.0007">
        <joint name="mfj0" class="base"/>
        <geom class="link" fromto="0 0 0 0 0 0.0164" mass="0.012"/>
        <body name="mf_proximal" pos="0 0 0.0164">
          <joint name="mfj1" class="proximal"/>
          <geom class="link" fromto="0 0 0 0 0 0.054" mass="0.065"/>
          <body name="mf_medial" pos="0 0 0.054">
            <joint name="mfj2" class="medial"/>
            <geom class="link" fromto="0 0 0 0 0 0.0384" mass="0.036"/>
            <body name="mf_distal" pos="0 0 0.0384">
              <joint name="mfj3" class="distal"/>
              <geom class="tip" fromto="0 0 0 0 0 0.03" mass="0.026"/>
              <body name="mf_tip" pos="0 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
      <!-- ring finger -->
      <body name="rf_base" pos="0 -0.0435 -0.001542" quat="0.999048 0.0436194 0 0">
        <joint name="rfj0" class="base"/>
        <geom class="link" fromto="0 0 0 0 0 0.0164" mass="0.012"/>
        <body name="rf_proximal" pos="0 0 0.0164">
          <joint name="rfj1" class="proximal"/>
          <geom class="link" fromto="0 0 0 0 0 0.054" mass="0.065"/>
          <body name="rf_medial" pos="0 0 0.054">
            <joint name="rfj2" class="medial"/>
            <geom class="link" fromto="0 0 0 0 0 0.0384" mass="0.036"/>
            <body name="rf_distal" pos="0 0 0.0384">
              <joint name="rfj3" class="distal"/>
              <geom class="tip" fromto="0 0 0 0 0 0.03" mass="0.026"/>
              <body name="rf_tip" pos="0 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
      <!-- thumb -->
      <body name="th_base" pos="-0.0182 0.019333 -0.045987" quat="0.477714 -0.521334 -0.521334 -0.477714">
        <joint name="thj0" axis="-1 0 0" range="0.263 1.396"/>
        <geom type="box" size="0.0179 0.017 0.02275" pos="-0.0179 0.009 0.0145" mass="0.018"/>
        <body name="th_proximal" pos="-0.027 0.005 0.0399">
          <joint name="thj1" axis="0 0 1" range="-0.105 1.163"/>
          <geom class="link" fromto="0 0 0 0 0 0.0177" mass="0.012"/>
          <body name="th_medial" pos="0 0 0.0177">
            <joint name="thj2" range="-0.189 1.644"/>
            <geom class="link" fromto="0 0 0 0 0 0.0514" mass="0.038"/>
            <body name="th_distal" pos="0 0 0.0514">
              <joint name="thj3" range="-0.162 1.719"/>
              <geom class="tip" fromto="0 0 0 0 0 0.0423" mass="0.028"/>
              <body name="th_tip" pos="0 0 0.0423"/>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="object" pos="-0.04 0.01 0.55">
      <freejoint name="object"/>
      <geom name="object" type="box" size="0.03 0.03 0.03" mass="0.1" contype="1" conaffinity="1" rgba="0.9 0.4 0.1 1"/>
    </body>
  </worldbody>
  <actuator>
    <general name="ffa0" joint="ffj0" gainprm="1.41" biasprm="0 -3 0"/>
    <general name="ffa1" joint="ffj1" gainprm="2.709" biasprm="2.121 -3 0"/>
    <general name="ffa2" joint="ffj2" gainprm="2.8245" biasprm="2.3025 -3 0"/>
    <general name="ffa3" joint="ffj3" gainprm="2.7675" biasprm="2.0865 -3 0"/>
    <general name="mfa0" joint="mfj0" gainprm="1.41" biasprm="0 -3 0"/>
    <general name="mfa1" joint="mfj1" gainprm="2.709" biasprm="2.121 -3 0"/>
    <general name="mfa2" joint="mfj2" gainprm="2.8245" biasprm="2.3025 -3 0"/>
    <general name="mfa3" joint="mfj3" gainprm="2.7675" biasprm="2.0865 -3 0"/>
    <general name="rfa0" joint="rfj0" gainprm="1.41" biasprm="0 -3 0"/>
    <general name="rfa1" joint="rfj1" gainprm="2.709" biasprm="2.121 -3 0"/>
    <general name="rfa2" joint="rfj2" gainprm="2.8245" biasprm="2.3025 -3 0"/>
    <general name="rfa3" joint="rfj3" gainprm="2.7675" biasprm="2.0865 -3 0"/>
    <general name="tha0" joint="thj0" gainprm="1.6995" biasprm="2.4885 -3 0"/>
    <general name="tha1" joint="thj1" gainprm="1.902" biasprm="1.587 -3 0"/>
    <general name="tha2" joint="thj2" gainprm="2.7495" biasprm="2.1825 -3 0"/>
    <general name="tha3" joint="thj3" gainprm="2.8215" biasprm="2.3355 -3 0"/>
  </actuator>
</mujoco>
