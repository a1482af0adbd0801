<?xml version="1.0"?>
<!-- The lecture's Example 2 cart-pole, (38)-(39) as corrected in THEORY.md errata 1.
     q = (x, theta): "cart" slides along world x; "pole" turns about +y, theta = 0 is the upright
     and theta > 0 moves the tip towards +x (tip at (x + l sin theta, l cos theta)); gravity is -z.
     Point-mass pole: all of m_p at distance l from the hinge, no rotational inertia.
     Parameters must match fblin_ros.plants.cart_pole.CartPoleParams() (checked by a test):
     m_c = 1 kg, m_p = 0.5 kg, l = 0.5 m, cart force limit 50 N; the pole is passive. -->
<robot name="cart_pole">
  <link name="world"/>
  <joint name="cart" type="prismatic">
    <parent link="world"/>
    <child link="cart_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <!-- a virtual track: long enough for the non-collocated case, in which the cart drifts -->
    <limit lower="-1000.0" upper="1000.0" velocity="100.0" effort="50.0"/>
  </joint>
  <link name="cart_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="pole" type="revolute">
    <parent link="cart_link"/>
    <child link="pole_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-12.566" upper="12.566" velocity="50.0" effort="0.0"/>
  </joint>
  <link name="pole_link">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
