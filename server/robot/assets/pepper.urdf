<?xml version="1.0"?>
<!-- teachbench Pepper: our own model from published kinematic facts (see shared PEPPER.md).
     Primitive shapes only. Units: metres, radians. Root: torso, 0.820 m above the floor. -->
<robot name="pepper">
  <material name="white"><color rgba="0.94 0.94 0.94 1"/></material>
  <material name="dark"><color rgba="0.22 0.23 0.26 1"/></material>
  <material name="black"><color rgba="0.04 0.04 0.05 1"/></material>
  <material name="eye"><color rgba="0.10 0.35 0.55 1"/></material>
  <link name="torso">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="5.0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="-0.01 0 0.0" rpy="0 0 0"/><geometry><cylinder radius="0.105" length="0.2"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.01 0 0.10" rpy="0 0 0"/><geometry><sphere radius="0.105"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.098 0 0.01" rpy="0 0 0"/><geometry><box size="0.012 0.22 0.15"/></geometry><material name="black"/></visual>
    <visual><origin xyz="-0.038 0 0.15" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.04"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="-0.01 0 0.0" rpy="0 0 0"/><geometry><cylinder radius="0.105" length="0.2"/></geometry></collision>
    <collision><origin xyz="-0.01 0 0.10" rpy="0 0 0"/><geometry><sphere radius="0.105"/></geometry></collision>
    <collision><origin xyz="0.098 0 0.01" rpy="0 0 0"/><geometry><box size="0.012 0.22 0.15"/></geometry></collision>
  </link>
  <joint name="HipFixed" type="fixed">
    <parent link="torso"/><child link="Pelvis"/>
    <origin xyz="0 0 -0.139" rpy="0 0 0"/>
  </joint>
  <link name="Pelvis">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="3.0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 -0.03" rpy="0 0 0"/><geometry><cylinder radius="0.115" length="0.12"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0 0 -0.10" rpy="0 0 0"/><geometry><sphere radius="0.09"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 -0.03" rpy="0 0 0"/><geometry><cylinder radius="0.115" length="0.12"/></geometry></collision>
  </link>
  <joint name="KneeFixed" type="fixed">
    <parent link="Pelvis"/><child link="Tibia"/>
    <origin xyz="0 0 -0.268" rpy="0 0 0"/>
  </joint>
  <link name="Tibia">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="4.0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0.0" rpy="0 0 0"/><geometry><cylinder radius="0.13" length="0.22"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.0" rpy="0 0 0"/><geometry><cylinder radius="0.13" length="0.22"/></geometry></collision>
  </link>
  <joint name="BaseFixed" type="fixed">
    <parent link="Tibia"/><child link="base_link"/>
    <origin xyz="0 0 -0.413" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="12.0"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0.12" rpy="0 0 0"/><geometry><box size="0.38 0.45 0.16"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0 0 0.22" rpy="0 0 0"/><geometry><cylinder radius="0.17" length="0.06"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.12" rpy="0 0 0"/><geometry><box size="0.38 0.45 0.16"/></geometry></collision>
  </link>
  <joint name="WheelFLFixed" type="fixed">
    <parent link="base_link"/><child link="WheelFL"/>
    <origin xyz="0.09 0.155 0.07" rpy="0 0 0"/>
  </joint>
  <link name="WheelFL">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.5"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.04"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="WheelFRFixed" type="fixed">
    <parent link="base_link"/><child link="WheelFR"/>
    <origin xyz="0.09 -0.155 0.07" rpy="0 0 0"/>
  </joint>
  <link name="WheelFR">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.5"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.04"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="WheelBFixed" type="fixed">
    <parent link="base_link"/><child link="WheelB"/>
    <origin xyz="-0.17 0 0.07" rpy="0 0 0"/>
  </joint>
  <link name="WheelB">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.5"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.04"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="HeadYaw" type="revolute">
    <parent link="torso"/><child link="Neck"/>
    <origin xyz="-0.038 0 0.1699" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.08567" upper="2.08567" effort="5.0" velocity="7.33998"/>
  </joint>
  <link name="Neck">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0.02" rpy="0 0 0"/><geometry><cylinder radius="0.03" length="0.05"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="HeadPitch" type="revolute">
    <parent link="Neck"/><child link="Head"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.706858" upper="0.637045" effort="5.0" velocity="9.22756"/>
  </joint>
  <link name="Head">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.5"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="-0.005 0 0.10" rpy="0 0 0"/><geometry><sphere radius="0.09"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.066 0.036 0.13" rpy="0 0 0"/><geometry><sphere radius="0.017"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0.066 -0.036 0.13" rpy="0 0 0"/><geometry><sphere radius="0.017"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0.078 0.036 0.13" rpy="0 0 0"/><geometry><sphere radius="0.008"/></geometry><material name="eye"/></visual>
    <visual><origin xyz="0.078 -0.036 0.13" rpy="0 0 0"/><geometry><sphere radius="0.008"/></geometry><material name="eye"/></visual>
    <collision><origin xyz="-0.005 0 0.10" rpy="0 0 0"/><geometry><sphere radius="0.09"/></geometry></collision>
  </link>
  <joint name="CameraBottomFixed" type="fixed">
    <parent link="Head"/><child link="CameraBottom_frame"/>
    <origin xyz="0.09262 0 0.06177" rpy="0 0.698132 0"/>
  </joint>
  <link name="CameraBottom_frame">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.006" length="0.004"/></geometry><material name="black"/></visual>
  </link>
  <joint name="CameraBottomOpticalFixed" type="fixed">
    <parent link="CameraBottom_frame"/><child link="CameraBottom_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <link name="CameraBottom_optical_frame">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="LShoulderPitch" type="revolute">
    <parent link="torso"/><child link="LShoulder"/>
    <origin xyz="-0.057 0.14974 0.08682" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="20.0" velocity="7.33998"/>
  </joint>
  <link name="LShoulder">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="LShoulderRoll" type="revolute">
    <parent link="LShoulder"/><child link="LBicep"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.00872665" upper="1.56207" effort="20.0" velocity="9.22756"/>
  </joint>
  <link name="LBicep">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.4"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.09 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="0.13"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0.10 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.035" length="0.1"/></geometry></collision>
  </link>
  <joint name="LElbowYaw" type="revolute">
    <parent link="LBicep"/><child link="LElbow"/>
    <origin xyz="0.1812 0.015 0.00013" rpy="0 -0.157079 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="20.0" velocity="7.33998"/>
  </joint>
  <link name="LElbow">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.038"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="LElbowRoll" type="revolute">
    <parent link="LElbow"/><child link="LForeArm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.56207" upper="-0.00872665" effort="20.0" velocity="9.22756"/>
  </joint>
  <link name="LForeArm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.075 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.032" length="0.11"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0.08 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.028" length="0.08"/></geometry></collision>
  </link>
  <joint name="LWristYaw" type="revolute">
    <parent link="LForeArm"/><child link="l_wrist"/>
    <origin xyz="0.15 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.82387" upper="1.82387" effort="10.0" velocity="17.3835"/>
  </joint>
  <link name="l_wrist">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.028"/></geometry><material name="dark"/></visual>
    <visual><origin xyz="0.055 0 -0.012" rpy="0 0 0"/><geometry><box size="0.085 0.03 0.06"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.10 0 -0.025" rpy="0 0 0"/><geometry><box size="0.03 0.025 0.02"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0.055 0 -0.010" rpy="0 0 0"/><geometry><box size="0.07 0.028 0.045"/></geometry></collision>
  </link>
  <joint name="LGripperFixed" type="fixed">
    <parent link="l_wrist"/><child link="l_gripper"/>
    <origin xyz="0.07 0 -0.018" rpy="0 0 0"/>
  </joint>
  <link name="l_gripper">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="RShoulderPitch" type="revolute">
    <parent link="torso"/><child link="RShoulder"/>
    <origin xyz="-0.057 -0.14974 0.08682" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="20.0" velocity="7.33998"/>
  </joint>
  <link name="RShoulder">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="RShoulderRoll" type="revolute">
    <parent link="RShoulder"/><child link="RBicep"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.56207" upper="-0.00872665" effort="20.0" velocity="9.22756"/>
  </joint>
  <link name="RBicep">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.4"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.09 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="0.13"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0.10 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.035" length="0.1"/></geometry></collision>
  </link>
  <joint name="RElbowYaw" type="revolute">
    <parent link="RBicep"/><child link="RElbow"/>
    <origin xyz="0.1812 -0.015 0.00013" rpy="0 -0.157079 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="20.0" velocity="7.33998"/>
  </joint>
  <link name="RElbow">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.038"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="RElbowRoll" type="revolute">
    <parent link="RElbow"/><child link="RForeArm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.00872665" upper="1.56207" effort="20.0" velocity="9.22756"/>
  </joint>
  <link name="RForeArm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.075 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.032" length="0.11"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0.08 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.028" length="0.08"/></geometry></collision>
  </link>
  <joint name="RWristYaw" type="revolute">
    <parent link="RForeArm"/><child link="r_wrist"/>
    <origin xyz="0.15 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.82387" upper="1.82387" effort="10.0" velocity="17.3835"/>
  </joint>
  <link name="r_wrist">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.028"/></geometry><material name="dark"/></visual>
    <visual><origin xyz="0.055 0 -0.012" rpy="0 0 0"/><geometry><box size="0.085 0.03 0.06"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.10 0 -0.025" rpy="0 0 0"/><geometry><box size="0.03 0.025 0.02"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0.055 0 -0.010" rpy="0 0 0"/><geometry><box size="0.07 0.028 0.045"/></geometry></collision>
  </link>
  <joint name="RGripperFixed" type="fixed">
    <parent link="r_wrist"/><child link="r_gripper"/>
    <origin xyz="0.07 0 -0.018" rpy="0 0 0"/>
  </joint>
  <link name="r_gripper">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
</robot>
