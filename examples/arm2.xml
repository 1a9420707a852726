<!-- The paper's 2-link planar arm (§5, examples/arm.toml) for `lqtrack plant-mujoco`: l1 = l2 =
     1.1 m, m1 = 10 kg, m2 = 6 kg, uniform links (lc = l/2, I = m l^2 / 12 about the joint axis),
     no payload, no friction. The arm moves in the x-y plane, the joints turn about z, gravity
     along -y as in (1): q1 from the x axis, q2 relative to link 1, the tip at the site "tip".
     Contact-free (the links pass through each other, as the model's do), no joint damping or
     armature; RK4 at 1 ms, the built-in emulator's integrator and sub-rate. docs/arms.md. -->
<mujoco model="arm2">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="RK4" gravity="0 -9.81 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="link1">
      <joint name="q1" type="hinge" axis="0 0 1"/>
      <!-- Izz = m l^2 / 12 = 10 * 1.21 / 12; Ixx of a thin rod ~ 0, Iyy = Izz -->
      <inertial pos="0.55 0 0" mass="10" diaginertia="1e-6 1.0083333333333333 1.0083333333333333"/>
      <geom type="capsule" fromto="0 0 0 1.1 0 0" size="0.04" mass="0"/>
      <body name="link2" pos="1.1 0 0">
        <joint name="q2" type="hinge" axis="0 0 1"/>
        <!-- Izz = 6 * 1.21 / 12 -->
        <inertial pos="0.55 0 0" mass="6" diaginertia="1e-6 0.605 0.605"/>
        <geom type="capsule" fromto="0 0 0 1.1 0 0" size="0.03" mass="0"/>
        <site name="tip" pos="1.1 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
