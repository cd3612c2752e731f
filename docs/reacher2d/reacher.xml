<!-- A planar two-link reacher (after gymnasium's reacher.xml, made MuJoCo Warp friendly: Euler, no
     contacts, gear 50 instead of 200). The arm lies in the horizontal plane (no gravity matters); the target is not a body but a
     per-world task buffer, so every world has its own. Reach: 0.1 + 0.11 = 0.21 m. -->
<mujoco model="reacher2d">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option gravity="0 0 -9.81" integrator="Euler" timestep="0.01"/>
  <default>
    <joint armature="1" damping="1" limited="false"/>
    <geom contype="0" conaffinity="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>
  <worldbody>
    <geom name="ground" type="plane" pos="0 0 0" size="1 1 10" rgba="0.9 0.9 0.9 1"/>
    <geom name="root" type="cylinder" fromto="0 0 0 0 0 0.02" size="0.011" rgba="0.9 0.4 0.6 1"/>
    <body name="body0" pos="0 0 0.01">
      <joint name="joint0" type="hinge" axis="0 0 1" pos="0 0 0"/>
      <geom name="link0" type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" rgba="0 0.4 0.6 1"/>
      <body name="body1" pos="0.1 0 0">
        <joint name="joint1" type="hinge" axis="0 0 1" pos="0 0 0"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" rgba="0 0.4 0.6 1"/>
        <body name="fingertip" pos="0.11 0 0">
          <geom name="fingertip" type="sphere" pos="0 0 0" size="0.01" rgba="0 0.8 0.6 1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="joint0" joint="joint0" gear="50" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="joint1" joint="joint1" gear="50" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
