<?xml version="1.0"?>
<!-- Spong's acrobot (Spong 1995; Drake's examples/acrobot parameters without joint damping):
     m1 = m2 = 1 kg, l1 = 1 m, l2 = 2 m, lc1 = 0.5 m, lc2 = 1 m, I1 = 0.083 kg m^2, I2 = 0.33 kg m^2
     about the centres of mass. Angles as in Drake: q = (0, 0) hangs straight down, (pi, 0) is the
     upright; both joints continuous (they turn freely), turning about +y. The shoulder is
     passive (effort 0: no actuator); the elbow has |u| <= 20 N m.
     The same robot as fblin_ros.plants.acrobot.SPONG (angles from the horizontal there). -->
<robot name="acrobot">
  <link name="base_link"/>
  <joint name="shoulder" type="continuous">
    <parent link="base_link"/>
    <child link="upper_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="0"/>
  </joint>
  <link name="upper_link">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.083" ixy="0" ixz="0" iyy="0.083" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="elbow" type="continuous">
    <parent link="upper_link"/>
    <child link="lower_link"/>
    <origin xyz="0 0 -1.0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="0"/>
  </joint>
  <link name="lower_link">
    <inertial>
      <origin xyz="0 0 -1.0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.33" ixy="0" ixz="0" iyy="0.33" iyz="0" izz="0.001"/>
    </inertial>
  </link>
</robot>
