<!-- Cart-pole, adapted from gymnasium's inverted_pendulum.xml for MuJoCo Warp:
     Euler integrator (RK4 would run the forward pass 4x per step), no contacts (contype=0 everywhere),
     hinge unlimited so the pole can fall; the task terminates at |angle| > 0.4 rad instead. -->
<mujoco model="cartpole">
  <compiler inertiafromgeom="true"/>
  <default>
    <joint armature="0" damping="1"/>
    <geom contype="0" conaffinity="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>
  <option gravity="0 0 -9.81" integrator="Euler" timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" pos="0 0 -0.2" size="3 3 0.1" rgba="0.8 0.9 0.8 1"/>
    <geom name="rail" pos="0 0 0" quat="0.707 0 0.707 0" rgba="0.3 0.3 0.7 1" size="0.02 2" type="capsule"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" limited="true" range="-2 2"/>
      <geom name="cart" type="box" size="0.15 0.1 0.06"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0.05"/>
        <geom name="cpole" type="capsule" fromto="0 0 0 0.001 0 0.6" size="0.045" rgba="0 0.7 0.7 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="slide" joint="slider" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
