<?xml version="1.0"?>
<!-- The lecture's Example 1 two-link robot, (36)-(37), as a URDF.
     Joint angles are measured from the horizontal (gravity terms in cos, THEORY.md errata 7):
     links lie along their x axes, joints turn about -y, gravity is -z.
     Parameters must match fblin_ros.plants.two_link.TwoLinkParams() (checked by a test):
     m1 = m2 = 1 kg, l1 = l2 = 1 m, lc1 = lc2 = 0.5 m, I1 = I2 = m l^2 / 12 = 1/12 kg m^2 about y. -->
<robot name="two_link">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-12.566" upper="12.566" velocity="20.0" effort="200.0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0833333333333333" iyz="0" izz="0.0833333333333333"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-12.566" upper="12.566" velocity="20.0" effort="200.0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0833333333333333" iyz="0" izz="0.0833333333333333"/>
    </inertial>
  </link>
</robot>
