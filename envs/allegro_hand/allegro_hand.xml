<!-- Allegro Hand (Wonik Robotics, v4, right hand) for orso-warp, authored from the hand's published
     kinematics: the link frames, joint axes and joint ranges of Wonik's Allegro URDF, as carried over into
     MuJoCo Menagerie's wonik_allegro model. No model file was copied: Menagerie's mesh-based model is not
     in any package that installs offline (mujoco-menagerie's pip package downloads it at run time), so
     every link is a primitive here (capsules; the palm and the thumb's base are boxes), with masses close
     to the URDF's (1.1 kg in all).
     Pose: palm up, fingers along +x, as in Isaac Gym's AllegroHand task, with the palm pitched 15 degrees
     fingers-down (about y through the finger bases) and rolled 10 degrees thumb-side-down (about x): the
     palm normal is (0.255, -0.174, 0.951). Isaac's hand is pitched 5.4 degrees and its cube starts about
     6.5 cm out on the fingers; here a cube started there is thrown back by the fingers' mid-range (action 0)
     curl, to about where it starts now: centred over the finger base joints, half on the palm and half on
     the proximal phalanges, where the curled fingers and the thumb's base cradle it and the pitch leans it
     into them. The roll keeps the thumb's side lower, so that random finger motion does not push the cube
     off the ring finger's side. The cube's start (its free joint's qpos0, the goal position) is 5.6 cm
     above the palm's top face along its normal, clear of the hand for any orientation with the joints
     at 0 (checked over 1000 random orientations).
     The cube is Isaac's (cube_multicolor_allegro.urdf): 6 cm, 86.4 g, inertia 1e-4 kg m^2 about each axis.
     The finger and thumb links have gravity compensation (gravcomp 1), as Isaac disables the hand's gravity.
     Actuators: one position servo per joint, kp = 3 N m/rad, written as general actuators whose
     ctrl in [-1, 1] maps onto the joint's range (force = kp (mid + half_range ctrl - q)), forces
     clipped to +-0.5 N m (Isaac's effort limit). Isaac's joint friction (0.01) is left out: each
     frictionloss would add a constraint row per joint in every world.
     Measured with native MuJoCo (64 episodes of 500 steps of 8 x 5 ms per test; resets as the task's: joints
     at 0 + U(+-0.1 range), cube at qpos0 + U(+-1 cm), uniform orientation; "in hand" = centre within 5 cm
     of its start). Gaussian actions with sigma 0.3 (clipped): 16% of episodes drop the cube, the rest hold
     it for all 500 steps; in hand, a finger touches the cube in 90% of steps (middle 75%, thumb 30%, ring
     14%, index 13%; the palm 75%) and the cube turns 0.056 rad per step (the Shadow port: 0.066 rad and
     94%; this model with the cube on the flat palm: 0.006 rad and 20%). Constant action 0 holds the cube
     in every episode; constant action -1 (the hand open) drops it in 94% of episodes, after 56 steps on
     average. A reset starts the cube interpenetrating the hand in 4% of resets (at most 3.7 mm: a
     finger raised by the joint noise).
     MuJoCo-Warp settings: implicitfast integrator (implicit joint damping), timestep 5 ms, Newton solver
     with 6 iterations and 10 line-search iterations, pyramidal cones, condim 3 everywhere. The hand's
     geoms collide only with the cube (contype 1 / conaffinity 0), never with each other; no floor (a
     dropped cube ends the episode), so contacts are cube-hand only: capsule-box pairs give at most 2
     contacts and the palm-cube box-box pair at most 8.
     Per-world sizes: nconmax = 32 contacts, njmax = 160 constraint rows (4 pyramidal rows per contact,
     up to 16 joint-limit rows). Measured in the native-MuJoCo rollouts above plus Gaussian sigma 1,
     random-walk (step 0.3) and constant +1 actions (64 episodes each): at most 20 contacts and 83 rows
     in a world; tests/test_isaac_tasks.py checks no world overflows. -->
<mujoco model="allegro_hand">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="6" ls_iterations="10" cone="pyramidal"/>
  <default>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
    <joint type="hinge" axis="0 1 0" damping="0.1" armature="0.001"/>
    <general ctrlrange="-1 1" biastype="affine" forcerange="-0.5 0.5"/>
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
    <body name="palm" pos="0 0 0.5" quat="0.053057 -0.790334 0.069145 -0.606445">
      <geom name="palm" type="box" size="0.0204 0.0565 0.0475" pos="-0.0093 0 -0.0475" mass="0.4"/>
      <!-- index (first) finger -->
      <body name="ff_base" gravcomp="1" pos="0 0.0435 -0.001542" quat="0.999048 -0.0436194 0 0">
        <joint name="ffj0" class="base"/>
        <geom class="link" fromto="0 0 0 0 0 0.0164" mass="0.012"/>
        <body name="ff_proximal" gravcomp="1" pos="0 0 0.0164">
          <joint name="ffj1" class="proximal"/>
          <geom class="link" fromto="0 0 0 0 0 0.054" mass="0.065"/>
          <body name="ff_medial" gravcomp="1" pos="0 0 0.054">
            <joint name="ffj2" class="medial"/>
            <geom class="link" fromto="0 0 0 0 0 0.0384" mass="0.036"/>
            <body name="ff_distal" gravcomp="1" pos="0 0 0.0384">
              <joint name="ffj3" class="distal"/>
              <geom class="tip" fromto="0 0 0 0 0 0.03" mass="0.026"/>
              <body name="ff_tip" pos="0 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
      <!-- middle finger -->
      <body name="mf_base" gravcomp="1" pos="0 0 0.0007">
        <joint name="mfj0" class="base"/>
        <geom class="link" fromto="0 0 0 0 0 0.0164" mass="0.012"/>
        <body name="mf_proximal" gravcomp="1" pos="0 0 0.0164">
          <joint name="mfj1" class="proximal"/>
          <geom class="link" fromto="0 0 0 0 0 0.054" mass="0.065"/>
          <body name="mf_medial" gravcomp="1" pos="0 0 0.054">
            <joint name="mfj2" class="medial"/>
            <geom class="link" fromto="0 0 0 0 0 0.0384" mass="0.036"/>
            <body name="mf_distal" gravcomp="1" pos="0 0 0.0384">
              <joint name="mfj3" class="distal"/>
              <geom class="tip" fromto="0 0 0 0 0 0.03" mass="0.026"/>
              <body name="mf_tip" pos="0 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
      <!-- ring finger -->
      <body name="rf_base" gravcomp="1" pos="0 -0.0435 -0.001542" quat="0.999048 0.0436194 0 0">
        <joint name="rfj0" class="base"/>
        <geom class="link" fromto="0 0 0 0 0 0.0164" mass="0.012"/>
        <body name="rf_proximal" gravcomp="1" pos="0 0 0.0164">
          <joint name="rfj1" class="proximal"/>
          <geom class="link" fromto="0 0 0 0 0 0.054" mass="0.065"/>
          <body name="rf_medial" gravcomp="1" pos="0 0 0.054">
            <joint name="rfj2" class="medial"/>
            <geom class="link" fromto="0 0 0 0 0 0.0384" mass="0.036"/>
            <body name="rf_distal" gravcomp="1" pos="0 0 0.0384">
              <joint name="rfj3" class="distal"/>
              <geom class="tip" fromto="0 0 0 0 0 0.03" mass="0.026"/>
              <body name="rf_tip" pos="0 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
      <!-- thumb -->
      <body name="th_base" gravcomp="1" pos="-0.0182 0.019333 -0.045987" quat="0.477714 -0.521334 -0.521334 -0.477714">
        <joint name="thj0" axis="-1 0 0" range="0.263 1.396"/>
        <geom type="box" size="0.0179 0.017 0.02275" pos="-0.0179 0.009 0.0145" mass="0.018"/>
        <body name="th_proximal" gravcomp="1" pos="-0.027 0.005 0.0399">
          <joint name="thj1" axis="0 0 1" range="-0.105 1.163"/>
          <geom class="link" fromto="0 0 0 0 0 0.0177" mass="0.012"/>
          <body name="th_medial" gravcomp="1" pos="0 0 0.0177">
            <joint name="thj2" range="-0.189 1.644"/>
            <geom class="link" fromto="0 0 0 0 0 0.0514" mass="0.038"/>
            <body name="th_distal" gravcomp="1" pos="0 0 0.0514">
              <joint name="thj3" range="-0.162 1.719"/>
              <geom class="tip" fromto="0 0 0 0 0 0.0423" mass="0.028"/>
              <body name="th_tip" pos="0 0 0.0423"/>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="object" pos="0.0171 -0.0116 0.5637">
      <freejoint name="object"/>
      <inertial pos="0 0 0" mass="0.0864" diaginertia="1e-4 1e-4 1e-4"/>
      <geom name="object" type="box" size="0.03 0.03 0.03" contype="1" conaffinity="1" rgba="0.9 0.4 0.1 1"/>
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
