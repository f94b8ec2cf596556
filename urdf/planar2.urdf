<?xml version="1.0"?>
<!-- A planar two-link arm with both links flexible: the SRMS's two booms (urdf/srms.urdf, link2 and
     link3) on two pitch joints about z, the end effector at the second boom's tip.  The benchmark's
     small model (scripts/bench.py); override n_bending with FlexibleArm.from_urdf(..., flexible=...). -->
<robot name="planar2" xmlns:flexpin="https://flexpin.dev/urdf">
  <link name="base_link"/>
  <link name="upper">
    <inertial>
      <origin xyz="3.185 0 0" rpy="0 0 0"/>
      <mass value="159.748134"/>
      <inertia ixx="0.459178265" ixy="0" ixz="0" iyy="540.17367154205" iyz="0" izz="540.17367154205"/>
    </inertial>
    <visual>
      <origin xyz="3.185 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.1651" length="6.37"/></geometry>
    </visual>
    <flexpin:beam rho_A="25.0782" EI_y="4617120.0" EI_z="4617120.0" EA="3212590000.0" rho_J="0.0720845" GJ="2326790.0"
                  n_bending="2" stretch="true" torsion="true" damping_ratio="0.0"/>
  </link>
  <link name="lower">
    <inertial>
      <origin xyz="3.53 0 0" rpy="0 0 0"/>
      <mass value="100.2167"/>
      <inertia ixx="0.48066245" ixy="0" ixz="0" iyy="416.26342567666666" iyz="0" izz="416.26342567666666"/>
    </inertial>
    <visual>
      <origin xyz="3.53 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.1651" length="7.06"/></geometry>
    </visual>
    <flexpin:beam rho_A="14.195" EI_y="3401300.0" EI_z="3401300.0" EA="1418320000.0" rho_J="0.0680825" GJ="1712910.0"
                  n_bending="2" stretch="true" torsion="true" damping_ratio="0.0"/>
  </link>
  <link name="ee"/>
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="upper"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="1e6" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="lower"/>
    <origin xyz="6.37 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="1e6" velocity="1"/>
  </joint>
  <joint name="ee_fixed" type="fixed">
    <parent link="lower"/>
    <child link="ee"/>
    <origin xyz="7.06 0 0" rpy="0 0 0"/>
  </joint>
</robot>
