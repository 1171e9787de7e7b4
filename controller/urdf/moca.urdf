<?xml version="1.0"?>
<!--
  MOCA: a Franka Emika Panda on a holonomic SUMMIT-XL STEEL-style base,
  carrying a Pisa/IIT SoftHand.

  Sources (see /work/shared/reference/robot.md and protocols.md):
  - Panda kinematics: Franka's franka_description (joint origins, z axes).
  - Panda inertials: franka_description's values (Gaz et al., RA-L 2019),
    inertia about the centre of mass in link axes.
  - Joint limits: Franka FCI limits (lower/upper, effort = tau_max,
    velocity = dq_max). ddq_max is not a URDF quantity (hard-wired in
    controller/src/model.rs).

  Defaults chosen here (configuration, overridable by ModelConfig):
  - moca_base_link: the link the planar base carries; its frame is at
    (x, y, 0) in the world, yawed about the world z axis. The controller adds
    x, y, yaw as three virtual joints. Its inertial (90 kg box 0.843 x 0.524
    x 0.3 m, COM 0.25 m up) is nominal and unused by the controller, which
    models the base by the admittance inertia M_v.
  - arm mount: panda_link0 at xyz 0.2 0 0.45 in moca_base_link (on top of
    the base, 0.2 m ahead of its centre), no rotation.
  - SoftHand payload: 0.5 kg, COM 0.05 m beyond the flange along flange z,
    inertia of a solid cylinder r = 0.04 m, h = 0.1 m about its COM.
  - Tool centre point moca_tcp: 0.12 m beyond the flange along flange z.
  - panda_link0 carries no inertial: it is fixed to the base and does not
    enter the arm's dynamics.
-->
<robot name="moca">
  <link name="moca_base_link">
    <inertial>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <mass value="90.0"/>
      <inertia ixx="2.73432" ixy="0" ixz="0" iyy="6.0048675" iyz="0" izz="7.3891875"/>
    </inertial>
  </link>

  <joint name="moca_arm_mount" type="fixed">
    <parent link="moca_base_link"/>
    <child link="panda_link0"/>
    <origin xyz="0.2 0 0.45" rpy="0 0 0"/>
  </joint>

  <link name="panda_link0"/>

  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/>
    </inertial>
  </link>

  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/>
    </inertial>
  </link>

  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link3">
    <inertial>
      <origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/>
      <mass value="3.228604"/>
      <inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/>
    </inertial>
  </link>

  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/>
      <mass value="3.587895"/>
      <inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/>
    </inertial>
  </link>

  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>
  <link name="panda_link5">
    <inertial>
      <origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/>
    </inertial>
  </link>

  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.6100"/>
  </joint>
  <link name="panda_link6">
    <inertial>
      <origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/>
    </inertial>
  </link>

  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>
  <link name="panda_link7">
    <inertial>
      <origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/>
    </inertial>
  </link>

  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <link name="panda_link8"/>

  <joint name="softhand_joint" type="fixed">
    <parent link="panda_link8"/>
    <child link="softhand_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="softhand_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000616666666666667" ixy="0" ixz="0" iyy="0.000616666666666667" iyz="0" izz="0.0004"/>
    </inertial>
  </link>

  <joint name="moca_tcp_joint" type="fixed">
    <parent link="softhand_link"/>
    <child link="moca_tcp"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>
  <link name="moca_tcp"/>
</robot>
