<?xml version="1.0"?>
<!-- A Cartesian x-y gantry: two prismatic joints, so the task (the hand's x, y) is the joint
     space and the plant is exactly x'' = F / m: the closed loop of an exact model is the
     impedance's error dynamics, which a test integrates independently. -->
<robot name="gantry_xy">
  <link name="world"/>
  <link name="carriage">
    <inertial><mass value="2.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="hand">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="carriage"/><axis xyz="1 0 0"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="carriage"/><child link="hand"/><axis xyz="0 1 0"/>
  </joint>
  <transmission name="tx"><type>transmission_interface/SimpleTransmission</type>
    <joint name="x"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="mx"><mechanicalReduction>1</mechanicalReduction></actuator></transmission>
  <transmission name="ty"><type>transmission_interface/SimpleTransmission</type>
    <joint name="y"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="my"><mechanicalReduction>1</mechanicalReduction></actuator></transmission>
</robot>
