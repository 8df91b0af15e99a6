<?xml version="1.0"?>
<!-- KUKA LWR with elastic joints: Table I of Buondonno & De Luca (IROS 2015) written as a
     URDF; the same robot as robots/kuka_lwr.yaml, DH row by DH row, converted exactly.

     Standard DH: ^{i-1}T_i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).  Each row is
     split in two URDF joints:
       joint j<i>   (revolute, axis z): origin xyz="0 0 d_i" rpy="0 0 theta_i" in DH frame
                    i-1, moving the massless link lwr_j<i> (the joint frame);
       joint dh<i>  (fixed): origin xyz="a_i 0 0" rpy="alpha_i 0 0" in lwr_j<i>, giving
                    link lwr_link<i> = DH frame i, which carries augmented link i exactly as
                    in Table I (CoM and central inertia in DH frame i; table's cm and g m^2
                    converted to m and kg m^2, inertia rows read ixx ixy ixz iyy iyz izz).
     Rz(theta) Tz(d) = Tz(d) Rz(theta), and the motion Rz(q) commutes with both, so the chain
     lwr_base -> lwr_link7 is the DH chain; lwr_base is DH frame 0, lwr_link7 DH frame 7.
     Drive inertias and stiffnesses are in robots/kuka_lwr_urdf.yaml (a URDF has none).
     Limits (<limit>): the same as robots/kuka_lwr.yaml, where their source is given (the
     KUKA LWR 4+'s published ranges +-170 / +-120 deg, joint speeds 110, 110, 128, 128,
     204, 184, 184 deg/s and torques 176, 176, 100, 100, 100, 38, 38 N m; the seed gives
     none), written in rad and rad/s as d*pi/180 evaluates. -->
<robot name="kuka-lwr">
  <link name="lwr_base"/>
  <joint name="j1" type="revolute">
    <parent link="lwr_base"/>
    <child link="lwr_j1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.9198621771937625"/>
  </joint>
  <link name="lwr_j1"/>
  <joint name="dh1" type="fixed">
    <parent link="lwr_j1"/>
    <child link="lwr_link1"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="lwr_link1">
    <inertial>
      <origin xyz="0.00134 0.087777 0.02622" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.016341" ixy="3e-06" ixz="1e-06" iyy="0.005026" iyz="0.003533" izz="0.016173"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="lwr_link1"/>
    <child link="lwr_j2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="176" velocity="1.9198621771937625"/>
  </joint>
  <link name="lwr_j2"/>
  <joint name="dh2" type="fixed">
    <parent link="lwr_j2"/>
    <child link="lwr_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="lwr_link2">
    <inertial>
      <origin xyz="0.00134 0.02622 0.087777" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.016341" ixy="1e-06" ixz="3e-06" iyy="0.016173" iyz="0.003533" izz="0.005026"/>
    </inertial>
  </link>
  <joint name="j3" type="revolute">
    <parent link="lwr_link2"/>
    <child link="lwr_j3"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="100" velocity="2.234021442552742"/>
  </joint>
  <link name="lwr_j3"/>
  <joint name="dh3" type="fixed">
    <parent link="lwr_j3"/>
    <child link="lwr_link3"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="lwr_link3">
    <inertial>
      <origin xyz="0.00134 0.087777 0.02622" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.016341" ixy="3e-06" ixz="1e-06" iyy="0.005026" iyz="0.003533" izz="0.016173"/>
    </inertial>
  </link>
  <joint name="j4" type="revolute">
    <parent link="lwr_link3"/>
    <child link="lwr_j4"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="100" velocity="2.234021442552742"/>
  </joint>
  <link name="lwr_j4"/>
  <joint name="dh4" type="fixed">
    <parent link="lwr_j4"/>
    <child link="lwr_link4"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="lwr_link4">
    <inertial>
      <origin xyz="0.00134 0.02622 0.087777" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.016341" ixy="1e-06" ixz="3e-06" iyy="0.016173" iyz="0.003533" izz="0.005026"/>
    </inertial>
  </link>
  <joint name="j5" type="revolute">
    <parent link="lwr_link4"/>
    <child link="lwr_j5"/>
    <origin xyz="0 0 0.39" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="100" velocity="3.560471674068432"/>
  </joint>
  <link name="lwr_j5"/>
  <joint name="dh5" type="fixed">
    <parent link="lwr_j5"/>
    <child link="lwr_link5"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="lwr_link5">
    <inertial>
      <origin xyz="0.000993 0.11165 0.026958" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.009818" ixy="1e-06" ixz="1e-06" iyy="0.003708" iyz="0.003094" izz="0.009092"/>
    </inertial>
  </link>
  <joint name="j6" type="revolute">
    <parent link="lwr_link5"/>
    <child link="lwr_j6"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="38" velocity="3.211405823669566"/>
  </joint>
  <link name="lwr_j6"/>
  <joint name="dh6" type="fixed">
    <parent link="lwr_j6"/>
    <child link="lwr_link6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="lwr_link6">
    <inertial>
      <origin xyz="0.000259 0.005956 0.005328" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.003012" ixy="0" ixz="0" iyy="0.003023" iyz="1.9e-05" izz="0.003414"/>
    </inertial>
  </link>
  <joint name="j7" type="revolute">
    <parent link="lwr_link6"/>
    <child link="lwr_j7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="38" velocity="3.211405823669566"/>
  </joint>
  <link name="lwr_j7"/>
  <joint name="dh7" type="fixed">
    <parent link="lwr_j7"/>
    <child link="lwr_link7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="lwr_link7">
    <inertial>
      <origin xyz="0 0 0.063" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.000102" ixy="0" ixz="0" iyy="0.000102" iyz="0" izz="0.000158"/>
    </inertial>
  </link>
</robot>
