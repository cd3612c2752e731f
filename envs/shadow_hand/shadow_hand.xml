<!-- Shadow Dexterous Hand (24 DoF, 20 actuated) for orso-warp.
     Origin: gymnasium-robotics 1.4.2 (PyPI wheel), gymnasium_robotics/envs/assets/hand/robot.xml and
     shared.xml, the hand OpenAI built from Shadow Robot's sr_description models; Isaac Gym's ShadowHand
     task uses the same OpenAI model. License: see LICENSE.md in this folder (the notices that came with
     those files: ShadowRobot's models; Vikash Kumar's code under the Apache License 2.0).
     Changes, made for MuJoCo Warp and to keep the repository small:
     - the visual meshes and the forearm's convex collision mesh are dropped: the model keeps the hand's own
       primitive collision geoms (capsules, boxes), now visible, and the forearm is a box;
     - the tendon network is dropped: the limit tendons only repeated the joint ranges, and the coupling of
       each finger's distal joint J0 to its middle joint J1 (a tendon with a +-0.001 limit) is a joint
       equality J0 = J1 instead (4 always-active rows); the explicit finger-finger contact pairs, touch
       sensors and sites are dropped, so the hand's geoms collide only with the cube (contype 1,
       conaffinity 0), as the rest of the original model already did;
     - joint margin and frictionloss are removed (each would add constraint rows), condim is 3 everywhere;
     - actuators are the original position servos (same kp and force ranges) written as general actuators
       whose ctrl in [-1, 1] maps onto the original ctrlrange (force = kp (mid + half_range ctrl - q));
     - a body at each fingertip (the original S_*tip sites) for the fingertip positions;
     - the scene is the manipulate_block one moved by (-1, -1, 0): the cube (5 cm, density 567) on the palm, no floor.
     MuJoCo-Warp settings: implicitfast integrator, timestep 5 ms (the original: 2 ms), Newton solver with
     6 iterations and 10 line-search iterations (the original: PGS, 20), pyramidal cones.
     Per-world sizes: nconmax = 40 contacts, njmax = 180 constraint rows (4 pyramidal rows per contact,
     4 equality rows, up to 24 joint-limit rows). Measured in 64-world rollouts of 100 steps (random,
     random-walk and open/close-the-hand actions): at most 21 contacts and 89 rows in a world, so about 2x
     headroom for a policy that grasps the cube with every link; tests/test_isaac_tasks.py checks no world
     overflows. -->
<mujoco model="shadow_hand">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="6" ls_iterations="10" cone="pyramidal"/>
  <default>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.005 0.001" margin="0.0005" rgba="0.4 0.5 0.6 1"/>
    <joint type="hinge" limited="true" damping="0.1" armature="0.001"/>
    <general ctrlrange="-1 1" ctrllimited="true" forcelimited="true" biastype="affine"/>
  </default>
  <worldbody>
    <light directional="true" pos="0 0 4" dir="0 0 -1"/>
    <body name="hand_mount" pos="0 0.25 0.15" euler="1.5708 0 3.14159">
        <inertial mass="0.1" pos="0 0 0" diaginertia="0.001 0.001 0.001" />
        <body name="forearm" pos="0 0.01 0" euler="0 0 0">
            <inertial pos="0.001 -0.002 0.29" quat="0.982 -0.016 0 -0.188" mass="4" diaginertia="0.01 0.01 0.0075" />
            <geom name="C_forearm" type="box" pos="0 0.01 0.13" size="0.04 0.03 0.1" />
            <body name="wrist" pos="0 0 0.256">
                <inertial pos="0.003 0 0.016" quat="0.504 0.496 0.495 0.504" mass="0.3" diaginertia="0.001 0.001 0.001" />
                <joint name="WRJ1" axis="0 1 0" range="-0.489 0.14" damping="0.5" armature="0.005" />
                <geom name="C_wrist" type="capsule" pos="0 0 0" quat="0.707 0.707 0 0" size="0.015 0.01" />
                <body name="palm" pos="0 0 0.034">
                    <inertial pos="0.006 0 0.036" quat="0.716 0.044 0.075 0.693" mass="0.3" diaginertia="0.001 0.001 0.001" />
                    <joint name="WRJ0" axis="1 0 0" range="-0.698 0.489" damping="0.5" armature="0.005" />
                    <geom name="C_palm0" type="box" pos="0.011 0 0.038" size="0.032 0.0111 0.049" />
                    <geom name="C_palm1" type="box" pos="-0.032 0 0.014" size="0.011 0.0111 0.025" />
                    <body name="ffknuckle" pos="0.033 0 0.095">
                        <inertial pos="0 0 0" quat="0.52 0.854 0.006 -0.003" mass="0.008" diaginertia="1e-05 1e-05 1e-05" />
                        <joint name="FFJ3" axis="0 1 0" range="-0.349 0.349" />
                        <body name="ffproximal" pos="0 0 0">
                            <inertial pos="0 0 0.023" quat="0.707 -0.004 0.004 0.707" mass="0.014" diaginertia="1e-05 1e-05 1e-05" />
                            <joint name="FFJ2" axis="1 0 0" range="0 1.571" />
                            <geom name="C_ffproximal" type="capsule" pos="0 0 0.0225" size="0.01 0.0225" />
                            <body name="ffmiddle" pos="0 0 0.045">
                                <inertial pos="0 0 0.011" quat="0.707 0 0 0.707" mass="0.012" diaginertia="1e-05 1e-05 1e-05" />
                                <joint name="FFJ1" axis="1 0 0" range="0 1.571" />
                                <geom name="C_ffmiddle" type="capsule" pos="0 0 0.0125" size="0.00805 0.0125" />
                                <body name="ffdistal" pos="0 0 0.025">
                                    <inertial pos="0 0 0.015" quat="0.707 -0.003 0.003 0.707" mass="0.01" diaginertia="1e-05 1e-05 1e-05" />
                                    <joint name="FFJ0" axis="1 0 0" range="0 1.571" />
                                    <geom name="C_ffdistal" type="capsule" pos="0 0 0.012" size="0.00705 0.012" />
                                    <body name="fftip" pos="0 0 0.026" /></body>
                            </body>
                        </body>
                    </body>
                    <body name="mfknuckle" pos="0.011 0 0.099">
                        <inertial pos="0 0 0" quat="0.52 0.854 0.006 -0.003" mass="0.008" diaginertia="1e-05 1e-05 1e-05" />
                        <joint name="MFJ3" axis="0 1 0" range="-0.349 0.349" />
                        <body name="mfproximal" pos="0 0 0">
                            <inertial pos="0 0 0.023" quat="0.707 -0.004 0.004 0.707" mass="0.014" diaginertia="1e-05 1e-05 1e-05" />
                            <joint name="MFJ2" axis="1 0 0" range="0 1.571" />
                            <geom name="C_mfproximal" type="capsule" pos="0 0 0.0225" size="0.01 0.0225" />
                            <body name="mfmiddle" pos="0 0 0.045">
                                <inertial pos="0 0 0.012" quat="0.707 0 0 0.707" mass="0.012" diaginertia="1e-05 1e-05 1e-05" />
                                <joint name="MFJ1" axis="1 0 0" range="0 1.571" />
                                <geom name="C_mfmiddle" type="capsule" pos="0 0 0.0125" size="0.00805 0.0125" />
                                <body name="mfdistal" pos="0 0 0.025">
                                    <inertial pos="0 0 0.015" quat="0.707 -0.003 0.003 0.707" mass="0.01" diaginertia="1e-05 1e-05 1e-05" />
                                    <joint name="MFJ0" axis="1 0 0" range="0 1.571" />
                                    <geom name="C_mfdistal" type="capsule" pos="0 0 0.012" size="0.00705 0.012" />
                                    <body name="mftip" pos="0 0 0.026" /></body>
                            </body>
                        </body>
                    </body>
                    <body name="rfknuckle" pos="-0.011 0 0.095">
                        <inertial pos="0 0 0" quat="0.52 0.854 0.006 -0.003" mass="0.008" diaginertia="1e-05 1e-05 1e-05" />
                        <joint name="RFJ3" axis="0 1 0" range="-0.349 0.349" />
                        <body name="rfproximal" pos="0 0 0">
                            <inertial pos="0 0 0.023" quat="0.707 -0.004 0.004 0.707" mass="0.014" diaginertia="1e-05 1e-05 1e-05" />
                            <joint name="RFJ2" axis="1 0 0" range="0 1.571" />
                            <geom name="C_rfproximal" type="capsule" pos="0 0 0.0225" size="0.01 0.0225" />
                            <body name="rfmiddle" pos="0 0 0.045">
                                <inertial pos="0 0 0.012" quat="0.707 0 0 0.707" mass="0.012" diaginertia="1e-05 1e-05 1e-05" />
                                <joint name="RFJ1" axis="1 0 0" range="0 1.571" />
                                <geom name="C_rfmiddle" type="capsule" pos="0 0 0.0125" size="0.00805 0.0125" />
                                <body name="rfdistal" pos="0 0 0.025">
                                    <inertial pos="0 0 0.015" quat="0.707 -0.003 0.003 0.707" mass="0.01" diaginertia="1e-05 1e-05 1e-05" />
                                    <joint name="RFJ0" axis="1 0 0" range="0 1.571" />
                                    <geom name="C_rfdistal" type="capsule" pos="0 0 0.012" size="0.00705 0.012" />
                                    <body name="rftip" pos="0 0 0.026" /></body>
                            </body>
                        </body>
                    </body>
                    <body name="lfmetacarpal" pos="-0.017 0 0.044">
                        <inertial pos="-0.014 0.001 0.014" quat="0.709 -0.092 -0.063 0.696" mass="0.075" diaginertia="1e-05 1e-05 1e-05" />
                        <joint name="LFJ4" axis="0.571 0 0.821" range="0 0.785" />
                        <geom name="C_lfmetacarpal" type="box" pos="-0.0165 0 0.01" size="0.0095 0.0111 0.025" />
                        <body name="lfknuckle" pos="-0.017 0 0.044">
                            <inertial pos="0 0 0" quat="0.52 0.854 0.006 -0.003" mass="0.008" diaginertia="1e-05 1e-05 1e-05" />
                            <joint name="LFJ3" axis="0 1 0" range="-0.349 0.349" />
                            <body name="lfproximal" pos="0 0 0">
                                <inertial pos="0 0 0.023" quat="0.707 -0.004 0.004 0.707" mass="0.014" diaginertia="1e-05 1e-05 1e-05" />
                                <joint name="LFJ2" axis="1 0 0" range="0 1.571" />
                                <geom name="C_lfproximal" type="capsule" pos="0 0 0.0225" size="0.01 0.0225" />
                                <body name="lfmiddle" pos="0 0 0.045">
                                    <inertial pos="0 0 0.012" quat="0.707 0 0 0.707" mass="0.012" diaginertia="1e-05 1e-05 1e-05" />
                                    <joint name="LFJ1" axis="1 0 0" range="0 1.571" />
                                    <geom name="C_lfmiddle" type="capsule" pos="0 0 0.0125" size="0.00805 0.0125" />
                                    <body name="lfdistal" pos="0 0 0.025">
                                        <inertial pos="0 0 0.015" quat="0.707 -0.003 0.003 0.707" mass="0.01" diaginertia="1e-05 1e-05 1e-05" />
                                        <joint name="LFJ0" axis="1 0 0" range="0 1.571" />
                                        <geom name="C_lfdistal" type="capsule" pos="0 0 0.012" size="0.00705 0.012" />
                                        <body name="lftip" pos="0 0 0.026" /></body>
                                </body>
                            </body>
                        </body>
                    </body>
                    <body name="thbase" pos="0.034 -0.009 0.029" axisangle="0 1 0 0.785">
                        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-05 1e-05 1e-05" />
                        <joint name="THJ4" axis="0 0 -1" range="-1.047 1.047" />
                        <body name="thproximal" pos="0 0 0">
                            <inertial pos="0 0 0.017" quat="0.982 0 0.001 0.191" mass="0.016" diaginertia="1e-05 1e-05 1e-05" />
                            <joint name="THJ3" axis="1 0 0" range="0 1.222" />
                            <geom name="C_thproximal" type="capsule" pos="0 0 0.019" size="0.013 0.019" />
                            <body name="thhub" pos="0 0 0.038">
                                <inertial pos="0 0 0" mass="0.002" diaginertia="1e-05 1e-05 1e-05" />
                                <joint name="THJ2" axis="1 0 0" range="-0.209 0.209" />
                                <body name="thmiddle" pos="0 0 0">
                                    <inertial pos="0 0 0.016" quat="1 -0.001 -0.007 0.003" mass="0.016" diaginertia="1e-05 1e-05 1e-05" />
                                    <joint name="THJ1" axis="0 1 0" range="-0.524 0.524" />
                                    <geom name="C_thmiddle" type="capsule" pos="0 0 0.016" size="0.011 0.016" />
                                    <body name="thdistal" pos="0 0 0.032">
                                        <inertial pos="0 0 0.016" quat="0.999 -0.005 -0.047 0.005" mass="0.016" diaginertia="1e-05 1e-05 1e-05" />
                                        <joint name="THJ0" axis="0 1 0" range="-1.571 0" />
                                        <geom name="C_thdistal" type="capsule" pos="0 0 0.013" size="0.00918 0.013" />
                                        <body name="thtip" pos="0 0 0.0275" /></body>
                                </body>
                            </body>
                        </body>
                    </body>
                </body>
            </body>
        </body>
    </body>
    <body name="object" pos="0.005 -0.12 0.175">
      <freejoint name="object"/>
      <geom name="object" type="box" size="0.025 0.025 0.025" density="567" contype="1" conaffinity="1" rgba="0.9 0.4 0.1 1"/>
    </body>
  </worldbody>
  <equality>
    <joint name="FFJ0_follows_J1" joint1="FFJ0" joint2="FFJ1" polycoef="0 1 0 0 0"/>
    <joint name="MFJ0_follows_J1" joint1="MFJ0" joint2="MFJ1" polycoef="0 1 0 0 0"/>
    <joint name="RFJ0_follows_J1" joint1="RFJ0" joint2="RFJ1" polycoef="0 1 0 0 0"/>
    <joint name="LFJ0_follows_J1" joint1="LFJ0" joint2="LFJ1" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <general name="WRJ1" joint="WRJ1" gainprm="1.5725" biasprm="-0.8725 -5 0" forcerange="-4.785 4.785"/>
    <general name="WRJ0" joint="WRJ0" gainprm="2.9675" biasprm="-0.5225 -5 0" forcerange="-2.175 2.175"/>
    <general name="FFJ3" joint="FFJ3" gainprm="0.349" biasprm="0 -1 0" forcerange="-0.9 0.9"/>
    <general name="FFJ2" joint="FFJ2" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.9 0.9"/>
    <general name="FFJ1" joint="FFJ1" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.7245 0.7245"/>
    <general name="MFJ3" joint="MFJ3" gainprm="0.349" biasprm="0 -1 0" forcerange="-0.9 0.9"/>
    <general name="MFJ2" joint="MFJ2" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.9 0.9"/>
    <general name="MFJ1" joint="MFJ1" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.7245 0.7245"/>
    <general name="RFJ3" joint="RFJ3" gainprm="0.349" biasprm="0 -1 0" forcerange="-0.9 0.9"/>
    <general name="RFJ2" joint="RFJ2" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.9 0.9"/>
    <general name="RFJ1" joint="RFJ1" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.7245 0.7245"/>
    <general name="LFJ4" joint="LFJ4" gainprm="0.3925" biasprm="0.3925 -1 0" forcerange="-0.9 0.9"/>
    <general name="LFJ3" joint="LFJ3" gainprm="0.349" biasprm="0 -1 0" forcerange="-0.9 0.9"/>
    <general name="LFJ2" joint="LFJ2" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.9 0.9"/>
    <general name="LFJ1" joint="LFJ1" gainprm="0.7855" biasprm="0.7855 -1 0" forcerange="-0.7245 0.7245"/>
    <general name="THJ4" joint="THJ4" gainprm="1.047" biasprm="0 -1 0" forcerange="-2.3722 2.3722"/>
    <general name="THJ3" joint="THJ3" gainprm="0.611" biasprm="0.611 -1 0" forcerange="-1.45 1.45"/>
    <general name="THJ2" joint="THJ2" gainprm="0.209" biasprm="0 -1 0" forcerange="-0.99 0.99"/>
    <general name="THJ1" joint="THJ1" gainprm="0.524" biasprm="0 -1 0" forcerange="-0.99 0.99"/>
    <general name="THJ0" joint="THJ0" gainprm="0.7855" biasprm="-0.7855 -1 0" forcerange="-0.81 0.81"/>
  </actuator>
</mujoco>
