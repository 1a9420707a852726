<?xml version="1.0"?>
<!-- The paper's 2-link planar arm (examples/arm.toml: l1 = l2 = 1.1 m, m1 = 10 kg, m2 = 6 kg,
     uniform links: lc = l/2, I = m l^2 / 12) as a URDF. The arm moves in the x-z plane of the
     world, gravity along -z: the base is turned +90 degrees about x, so the arm's own x-y plane
     (q1 from its x axis, gravity along its -y, docs/hardware.md) is vertical. The tip frame
     "tip" sits at the end of link 2. -->
<robot name="two_link_arm">
  <link name="world"/>
  <link name="base"/>
  <joint name="base_turn" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.55 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <!-- about z (the joint axis) m l^2 / 12; the other two only keep the body physical -->
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="1.0083333333333333" iyz="0" izz="1.0083333333333333"/>
    </inertial>
  </link>
  <joint name="q1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.55 0 0" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.605" iyz="0" izz="0.605"/>
    </inertial>
  </link>
  <joint name="q2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="10"/>
  </joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1.1 0 0" rpy="0 0 0"/>
  </joint>
</robot>
