<?xml version="1.0"?>
<!-- A wrist with a parallel gripper: a revolute wrist (about x), a fixed, tilted palm mount,
     a prismatic left finger and a right finger that mimics it (multiplier -1), plus a thumb
     that turns with the wrist (mimic, multiplier 0.5, offset 0.1). Two degrees of freedom. -->
<robot name="gripper_mimic">
  <link name="base_link">
    <collision>
      <geometry><box size="0.1 0.1 0.05"/></geometry>
    </collision>
  </link>
  <link name="wrist_link">
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.1"/></geometry>
    </collision>
  </link>
  <link name="palm">
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.04 0.12 0.02"/></geometry>
    </collision>
  </link>
  <link name="finger_left">
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.08"/></geometry>
    </collision>
  </link>
  <link name="finger_right">
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.08"/></geometry>
    </collision>
  </link>
  <link name="thumb">
    <collision>
      <origin xyz="0.03 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.008" length="0.06"/></geometry>
    </collision>
  </link>

  <joint name="wrist" type="revolute">
    <parent link="base_link"/>
    <child link="wrist_link"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.2" upper="1.2" effort="5" velocity="1"/>
  </joint>
  <joint name="palm_mount" type="fixed">
    <parent link="wrist_link"/>
    <child link="palm"/>
    <origin xyz="0.01 0 0.1" rpy="0.1 -0.2 0.3"/>
  </joint>
  <joint name="finger_left_joint" type="prismatic">
    <parent link="palm"/>
    <child link="finger_left"/>
    <origin xyz="0 0.01 0.02" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="5" velocity="0.1"/>
  </joint>
  <joint name="finger_right_joint" type="prismatic">
    <parent link="palm"/>
    <child link="finger_right"/>
    <origin xyz="0 -0.01 0.02" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.04" upper="0" effort="5" velocity="0.1"/>
    <mimic joint="finger_left_joint" multiplier="-1" offset="0"/>
  </joint>
  <joint name="thumb_joint" type="revolute">
    <parent link="palm"/>
    <child link="thumb"/>
    <origin xyz="0.02 0 0.01" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="5" velocity="1"/>
    <mimic joint="wrist" multiplier="0.5" offset="0.1"/>
  </joint>
</robot>
