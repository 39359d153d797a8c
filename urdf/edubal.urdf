<?xml version="1.0"?>
<!--
  EduBal two-wheeled balancing robot (Framing et al., IFAC 2020).

  Frames: the body frame has its origin on the wheel axle, +x forward, +y to the
  left, +z along the body axis. The pitch angle theta is a rotation about +y, so
  theta > 0 leans the body forward (+x).

  Nominal values are the paper's (Table 1). edubal_drake.plant renders this file
  with the values of a parameter file (edubal_drake.params) before parsing, so
  the inertial numbers below are the defaults, not a second source:
    body mass m = 0.933 kg; centre of mass at distance l = 0.0857 m from the axle,
    offset backwards so that the body axis tilts 10.5 deg forward at equilibrium;
    pitch inertia about the COM m l^2 (the paper's Lagrangian).
  The battery cage, boards, motors and bumpers are part of the upper body and
  carry no mass of their own (their mass is in the body's inertial).
-->
<robot name="edubal" xmlns:drake="http://drake.mit.edu">
  <material name="pla_grey"><color rgba="0.30 0.31 0.33 1"/></material>
  <material name="pla_orange"><color rgba="0.93 0.45 0.13 1"/></material>
  <material name="pcb_green"><color rgba="0.10 0.45 0.20 1"/></material>
  <material name="pcb_red"><color rgba="0.75 0.12 0.12 1"/></material>
  <material name="battery_blue"><color rgba="0.15 0.30 0.70 1"/></material>
  <material name="motor_metal"><color rgba="0.70 0.70 0.72 1"/></material>
  <material name="tyre_black"><color rgba="0.06 0.06 0.06 1"/></material>
  <material name="hub_white"><color rgba="0.92 0.92 0.90 1"/></material>

  <link name="body">
    <inertial>
      <origin xyz="-0.0156176 0 0.0842649" rpy="0 0 0"/>
      <mass value="0.933"/>
      <inertia ixx="0.0078" ixy="0" ixz="0" iyy="0.00685241" iyz="0" izz="0.0025"/>
    </inertial>
    <!-- Chassis: two PLA side plates joined by the motor mount and a top plate. -->
    <visual name="chassis_left">
      <origin xyz="0 0.062 0.085"/>
      <geometry><box size="0.070 0.006 0.190"/></geometry>
      <material name="pla_grey"/>
    </visual>
    <visual name="chassis_right">
      <origin xyz="0 -0.062 0.085"/>
      <geometry><box size="0.070 0.006 0.190"/></geometry>
      <material name="pla_grey"/>
    </visual>
    <visual name="motor_mount">
      <origin xyz="0 0 0.000"/>
      <geometry><box size="0.050 0.118 0.030"/></geometry>
      <material name="pla_grey"/>
    </visual>
    <!-- Circuit board stack: Launchpad XL between power, motor and logic boards. -->
    <visual name="power_board">
      <origin xyz="0.020 0 0.075"/>
      <geometry><box size="0.002 0.115 0.110"/></geometry>
      <material name="pcb_green"/>
    </visual>
    <visual name="launchpad">
      <origin xyz="0.006 0 0.075"/>
      <geometry><box size="0.002 0.115 0.120"/></geometry>
      <material name="pcb_red"/>
    </visual>
    <visual name="logic_board">
      <origin xyz="0.034 0 0.075"/>
      <geometry><box size="0.002 0.115 0.110"/></geometry>
      <material name="pcb_green"/>
    </visual>
    <!-- Battery cage, placed high and behind the axle (the asymmetry that gives the 10.5 deg tilt). -->
    <visual name="battery_cage">
      <origin xyz="-0.022 0 0.170"/>
      <geometry><box size="0.060 0.124 0.050"/></geometry>
      <material name="pla_orange"/>
    </visual>
    <visual name="battery">
      <origin xyz="-0.022 0 0.170"/>
      <geometry><box size="0.050 0.110 0.040"/></geometry>
      <material name="battery_blue"/>
    </visual>
    <!-- Bumpers that protect the boards in a fall. -->
    <visual name="bumper_front">
      <origin xyz="0.045 0 0.140"/>
      <geometry><box size="0.012 0.124 0.020"/></geometry>
      <material name="pla_orange"/>
    </visual>
    <visual name="bumper_back">
      <origin xyz="-0.045 0 0.110"/>
      <geometry><box size="0.012 0.124 0.020"/></geometry>
      <material name="pla_orange"/>
    </visual>
    <!-- 12 V brushed DC motors with 30:1 gearboxes on the axle. -->
    <visual name="motor_left">
      <origin xyz="0 0.038 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.012" length="0.046"/></geometry>
      <material name="motor_metal"/>
    </visual>
    <visual name="motor_right">
      <origin xyz="0 -0.038 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.012" length="0.046"/></geometry>
      <material name="motor_metal"/>
    </visual>
    <!-- Bumper collision boxes, for falls in the contact model. -->
    <collision name="bumper_front_collision">
      <origin xyz="0.045 0 0.140"/>
      <geometry><box size="0.012 0.124 0.020"/></geometry>
    </collision>
    <collision name="bumper_back_collision">
      <origin xyz="-0.045 0 0.110"/>
      <geometry><box size="0.012 0.124 0.020"/></geometry>
    </collision>
  </link>

  <link name="left_wheel">
    <inertial>
      <mass value="0.0285"/>
      <inertia ixx="1.28844e-05" ixy="0" ixz="0" iyy="2.28e-05" iyz="0" izz="1.28844e-05"/>
    </inertial>
    <visual name="tyre">
      <origin rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.025"/></geometry>
      <material name="tyre_black"/>
    </visual>
    <visual name="hub">
      <origin xyz="0 0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.026" length="0.025"/></geometry>
      <material name="hub_white"/>
    </visual>
    <visual name="spoke">
      <origin xyz="0 0.001 0"/>
      <geometry><box size="0.070 0.025 0.008"/></geometry>
      <material name="hub_white"/>
    </visual>
    <collision name="tyre_collision">
      <origin rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.025"/></geometry>
    </collision>
  </link>

  <link name="right_wheel">
    <inertial>
      <mass value="0.0285"/>
      <inertia ixx="1.28844e-05" ixy="0" ixz="0" iyy="2.28e-05" iyz="0" izz="1.28844e-05"/>
    </inertial>
    <visual name="tyre">
      <origin rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.025"/></geometry>
      <material name="tyre_black"/>
    </visual>
    <visual name="hub">
      <origin xyz="0 -0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.026" length="0.025"/></geometry>
      <material name="hub_white"/>
    </visual>
    <visual name="spoke">
      <origin xyz="0 -0.001 0"/>
      <geometry><box size="0.070 0.025 0.008"/></geometry>
      <material name="hub_white"/>
    </visual>
    <collision name="tyre_collision">
      <origin rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.025"/></geometry>
    </collision>
  </link>

  <!-- Wheel joints: the wheel angle is measured relative to the body (the paper's phi). -->
  <joint name="left_wheel_joint" type="continuous">
    <parent link="body"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.09 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="body"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.09 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <!-- Motors act between body and wheel through a 30:1 gearbox. -->
  <transmission name="left_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_wheel_joint">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="left_motor">
      <drake:gear_ratio value="30"/>
    </actuator>
  </transmission>
  <transmission name="right_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_wheel_joint">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="right_motor">
      <drake:gear_ratio value="30"/>
    </actuator>
  </transmission>
</robot>
