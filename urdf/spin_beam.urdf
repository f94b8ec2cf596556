<?xml version="1.0"?>
<!-- Kane, Ryan & Banerjee's spin-up beam (J. Guidance 10(2), 1987): a 10 m uniform beam
     (EI = 1.4e4 N m^2, EA = 2.8e7 N, rho A = 1.2 kg/m) clamped to a hub that turns about z.
     The link is flexible through its <flexpin:beam> element, with geometric stiffening: without it
     the assumed-modes model diverges when the hub spins faster than the first bending frequency
     (3.80 rad/s).  Link mass and inertia are the beam's rigid ones (rho A L = 12 kg,
     rho A L^3/12 = 100 kg m^2 about the centre, rho_J L about the axis). -->
<robot name="spin_beam" xmlns:flexpin="https://flexpin.dev/urdf">
  <link name="hub"/>
  <joint name="spin" type="revolute">
    <parent link="hub"/>
    <child link="beam"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1e6" upper="1e6" effort="1e9" velocity="1e3"/>
  </joint>
  <link name="beam">
    <inertial>
      <origin xyz="5 0 0" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="100" iyz="0" izz="100"/>
    </inertial>
    <flexpin:beam rho_A="1.2" EI_y="1.4e4" EI_z="1.4e4" EA="2.8e7" rho_J="1e-4" n_bending="3"
                  stretch="true" torsion="false" geometric_stiffening="true"/>
  </link>
  <joint name="tip" type="fixed">
    <parent link="beam"/>
    <child link="ee"/>
    <origin xyz="10 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>
</robot>
