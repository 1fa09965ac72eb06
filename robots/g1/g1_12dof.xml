<!-- EgoNav bench G1 (12 DoF, upper body rigid) for MuJoCo: boxes instead of meshes.
     Derived by robots/g1/mjcf.py from Unitree's g1_12dof.xml
     (https://github.com/unitreerobotics/unitree_rl_gym, BSD 3-Clause,
     Copyright (c) 2016-2023 HangZhou YuShu TECHNOLOGY CO.,LTD. ("Unitree Robotics")).
     Bodies, inertials, joints, limits, foot contacts and actuators are Unitree's. -->
<mujoco model="egonav_g1_12dof">
  <compiler angle="radian" />
  <statistic meansize="0.144785" extent="1.23314" center="0.025392 2.0634e-05 -0.245975" />
  <default>
    <joint damping="0.001" armature="0.01" frictionloss="0.1" />
  </default>
  <worldbody>
    <body name="pelvis" pos="0 0 0.793">
      <inertial pos="0.0144905 0.000151462 0.144068" quat="0.999881 -0.000505543 -0.0154276 0.000328408" mass="17.7349" diaginertia="0.552723 0.454092 0.211762" />
      <joint name="floating_base_joint" type="free" limited="false" actuatorfrclimited="false" />
      <geom type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.2 0.2 0.2 1" size="0.04875 0.06445 0.07498" pos="1.02445e-07 0 -0.072475" name="pelvis_pelvis" />
      <geom type="box" rgba="0.7 0.7 0.7 1" size="0.05978 0.06777 0.06212" pos="0.0016516 7.82683e-06 -0.0898847" name="pelvis_pelvis_contour_link" contype="2" conaffinity="1" />
      <geom type="box" rgba="0.7 0.7 0.7 1" size="0.07513 0.10771 0.16026" pos="0.00452866 6.37025e-07 0.195355" name="pelvis_torso_link_23dof_rev_1_0" contype="2" conaffinity="1" />
      <geom type="box" rgba="0.2 0.2 0.2 1" size="0.07470 0.07465 0.01460" pos="0.00212442 0.000145871 0.271576" name="pelvis_logo_link" contype="2" conaffinity="1" />
      <geom type="box" rgba="0.2 0.2 0.2 1" size="0.07017 0.07780 0.10289" pos="0.0038139 2.10181e-05 0.427684" name="pelvis_head_link" contype="2" conaffinity="1" />
      <geom pos="1.20026e-05 0.137442 0.297108" quat="0.990264 0.139201 1.38722e-05 -9.86868e-05" type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.7 0.7 0.7 1" size="0.03102 0.03725 0.04519" name="pelvis_left_shoulder_pitch_link" />
      <geom size="0.03 0.025" pos="7.72569e-07 0.141427 0.293195" quat="0.700213 0.0985001 0.700232 0.0983605" type="cylinder" rgba="0.7 0.7 0.7 1" contype="2" conaffinity="1" />
      <geom pos="0.000440693 0.144076 0.254075" quat="1 3.00026e-05 2.74716e-05 -9.57958e-05" type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.7 0.7 0.7 1" size="0.04059 0.03643 0.06831" name="pelvis_left_shoulder_roll_link" />
      <geom size="0.03 0.015" pos="-0.00400139 0.146564 0.235962" quat="1 3.00026e-05 2.74716e-05 -9.57958e-05" type="cylinder" rgba="0.7 0.7 0.7 1" contype="2" conaffinity="1" />
      <geom pos="0.00777491 0.142655 0.1447" quat="1 3.00026e-05 2.74716e-05 -9.57958e-05" type="box" rgba="0.7 0.7 0.7 1" size="0.04059 0.03726 0.07264" name="pelvis_left_shoulder_yaw_link" contype="2" conaffinity="1" />
      <geom pos="0.0508869 0.148563 0.0974136" quat="1 3.00026e-05 2.74716e-05 -9.57958e-05" type="box" rgba="0.7 0.7 0.7 1" size="0.06489 0.03302 0.03760" name="pelvis_left_elbow_link" contype="2" conaffinity="1" />
      <geom pos="0.24248 0.142429 0.106945" quat="1 3.00026e-05 2.74716e-05 -9.57958e-05" type="box" rgba="0.7 0.7 0.7 1" size="0.12661 0.03618 0.05324" name="pelvis_left_wrist_roll_rubber_hand" contype="2" conaffinity="1" />
      <geom pos="1.20026e-05 -0.137432 0.297108" quat="0.990264 -0.139201 1.38722e-05 9.86868e-05" type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.7 0.7 0.7 1" size="0.03102 0.03725 0.04519" name="pelvis_right_shoulder_pitch_link" />
      <geom size="0.03 0.025" pos="7.72569e-07 -0.141417 0.293195" quat="0.700213 -0.0985001 0.700232 -0.0983605" type="cylinder" rgba="0.7 0.7 0.7 1" contype="2" conaffinity="1" />
      <geom pos="0.000440758 -0.144066 0.254075" quat="1 -3.00026e-05 2.74716e-05 9.57958e-05" type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.7 0.7 0.7 1" size="0.04059 0.03643 0.06831" name="pelvis_right_shoulder_roll_link" />
      <geom size="0.03 0.015" pos="-0.00400139 -0.146554 0.235962" quat="1 -3.00026e-05 2.74716e-05 9.57958e-05" type="cylinder" rgba="0.7 0.7 0.7 1" contype="2" conaffinity="1" />
      <geom pos="0.00777491 -0.142645 0.1447" quat="1 -3.00026e-05 2.74716e-05 9.57958e-05" type="box" rgba="0.7 0.7 0.7 1" size="0.04059 0.03726 0.07264" name="pelvis_right_shoulder_yaw_link" contype="2" conaffinity="1" />
      <geom pos="0.0508869 -0.148553 0.0974136" quat="1 -3.00026e-05 2.74716e-05 9.57958e-05" type="box" rgba="0.7 0.7 0.7 1" size="0.06489 0.03302 0.03760" name="pelvis_right_elbow_link" contype="2" conaffinity="1" />
      <geom pos="0.24248 -0.142419 0.106945" quat="1 -3.00026e-05 2.74716e-05 9.57958e-05" type="box" rgba="0.7 0.7 0.7 1" size="0.12661 0.03618 0.05324" name="pelvis_right_wrist_roll_rubber_hand" contype="2" conaffinity="1" />
      <body name="left_hip_pitch_link" pos="0 0.064452 -0.1027">
        <inertial pos="0.002741 0.047791 -0.02606" quat="0.954862 0.293964 0.0302556 0.030122" mass="1.35" diaginertia="0.00181517 0.00153422 0.00116212" />
        <joint name="left_hip_pitch_joint" pos="0 0 0" axis="0 1 0" range="-2.5307 2.8798" actuatorfrcrange="-88 88" />
        <geom type="box" rgba="0.2 0.2 0.2 1" size="0.04128 0.04941 0.05858" pos="-0.00103767 0.0494054 -0.0214614" name="left_hip_pitch_link_left_hip_pitch_link" contype="2" conaffinity="1" />
        <body name="left_hip_roll_link" pos="0 0.052 -0.030465" quat="0.996179 0 -0.0873386 0">
          <inertial pos="0.029812 -0.001045 -0.087934" quat="0.977808 -1.97119e-05 0.205576 -0.0403793" mass="1.52" diaginertia="0.00254986 0.00241169 0.00148755" />
          <joint name="left_hip_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.5236 2.9671" actuatorfrcrange="-139 139" />
          <geom type="box" rgba="0.7 0.7 0.7 1" size="0.05324 0.04895 0.08530" pos="0.0269208 -0.000171173 -0.0388197" name="left_hip_roll_link_left_hip_roll_link" contype="2" conaffinity="1" />
          <body name="left_hip_yaw_link" pos="0.025001 0 -0.12412">
            <inertial pos="-0.057709 -0.010981 -0.15078" quat="0.600598 0.15832 0.223482 0.751181" mass="1.702" diaginertia="0.00776166 0.00717575 0.00160139" />
            <joint name="left_hip_yaw_joint" pos="0 0 0" axis="0 0 1" range="-2.7576 2.7576" actuatorfrcrange="-88 88" />
            <geom type="box" rgba="0.7 0.7 0.7 1" size="0.08982 0.04434 0.11312" pos="-0.0374323 -0.00104196 -0.113115" name="left_hip_yaw_link_left_hip_yaw_link" contype="2" conaffinity="1" />
            <body name="left_knee_link" pos="-0.078273 0.0021489 -0.17734" quat="0.996179 0 0.0873386 0">
              <inertial pos="0.005457 0.003964 -0.12074" quat="0.923418 -0.0327699 0.0158246 0.382067" mass="1.932" diaginertia="0.0113804 0.0112778 0.00146458" />
              <joint name="left_knee_joint" pos="0 0 0" axis="0 1 0" range="-0.087267 2.8798" actuatorfrcrange="-139 139" />
              <geom type="box" rgba="0.7 0.7 0.7 1" size="0.05191 0.03585 0.17756" pos="0.0120115 -3.68617e-05 -0.137512" name="left_knee_link_left_knee_link" contype="2" conaffinity="1" />
              <body name="left_ankle_pitch_link" pos="0 -9.4445e-05 -0.30001">
                <inertial pos="-0.007269 0 0.011137" quat="0.603053 0.369225 0.369225 0.603053" mass="0.074" diaginertia="1.89e-05 1.40805e-05 6.9195e-06" />
                <joint name="left_ankle_pitch_joint" pos="0 0 0" axis="0 1 0" range="-0.87267 0.5236" actuatorfrcrange="-50 50" />
                <geom type="box" rgba="0.7 0.7 0.7 1" size="0.01800 0.00650 0.01872" pos="-0.00649999 5.78223e-05 -0.00583397" name="left_ankle_pitch_link_left_ankle_pitch_link" contype="2" conaffinity="1" />
                <body name="left_ankle_roll_link" pos="0 0 -0.017558">
                  <inertial pos="0.026505 0 -0.016425" quat="-0.000481092 0.728482 -0.000618967 0.685065" mass="0.608" diaginertia="0.00167218 0.0016161 0.000217621" />
                  <joint name="left_ankle_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.2618 0.2618" actuatorfrcrange="-50 50" />
                  <geom type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.2 0.2 0.2 1" size="0.10410 0.03779 0.02950" pos="0.038262 4.95557e-05 -0.00591262" name="left_ankle_roll_link_left_ankle_roll_link" />
                  <geom size="0.005" pos="-0.05 0.025 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                  <geom size="0.005" pos="-0.05 -0.025 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                  <geom size="0.005" pos="0.12 0.03 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                  <geom size="0.005" pos="0.12 -0.03 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_pitch_link" pos="0 -0.064452 -0.1027">
        <inertial pos="0.002741 -0.047791 -0.02606" quat="0.954862 -0.293964 0.0302556 -0.030122" mass="1.35" diaginertia="0.00181517 0.00153422 0.00116212" />
        <joint name="right_hip_pitch_joint" pos="0 0 0" axis="0 1 0" range="-2.5307 2.8798" actuatorfrcrange="-88 88" />
        <geom type="box" rgba="0.2 0.2 0.2 1" size="0.04128 0.04941 0.05858" pos="-0.00103767 -0.0494054 -0.0214618" name="right_hip_pitch_link_right_hip_pitch_link" contype="2" conaffinity="1" />
        <body name="right_hip_roll_link" pos="0 -0.052 -0.030465" quat="0.996179 0 -0.0873386 0">
          <inertial pos="0.029812 0.001045 -0.087934" quat="0.977808 1.97119e-05 0.205576 0.0403793" mass="1.52" diaginertia="0.00254986 0.00241169 0.00148755" />
          <joint name="right_hip_roll_joint" pos="0 0 0" axis="1 0 0" range="-2.9671 0.5236" actuatorfrcrange="-139 139" />
          <geom type="box" rgba="0.7 0.7 0.7 1" size="0.05324 0.04895 0.08530" pos="0.0269208 0.000171173 -0.0388197" name="right_hip_roll_link_right_hip_roll_link" contype="2" conaffinity="1" />
          <body name="right_hip_yaw_link" pos="0.025001 0 -0.12412">
            <inertial pos="-0.057709 0.010981 -0.15078" quat="0.751181 0.223482 0.15832 0.600598" mass="1.702" diaginertia="0.00776166 0.00717575 0.00160139" />
            <joint name="right_hip_yaw_joint" pos="0 0 0" axis="0 0 1" range="-2.7576 2.7576" actuatorfrcrange="-88 88" />
            <geom type="box" rgba="0.7 0.7 0.7 1" size="0.08982 0.04434 0.11312" pos="-0.0374323 0.00104196 -0.113115" name="right_hip_yaw_link_right_hip_yaw_link" contype="2" conaffinity="1" />
            <body name="right_knee_link" pos="-0.078273 -0.0021489 -0.17734" quat="0.996179 0 0.0873386 0">
              <inertial pos="0.005457 -0.003964 -0.12074" quat="0.923439 0.0345276 0.0116333 -0.382012" mass="1.932" diaginertia="0.011374 0.0112843 0.00146452" />
              <joint name="right_knee_joint" pos="0 0 0" axis="0 1 0" range="-0.087267 2.8798" actuatorfrcrange="-139 139" />
              <geom type="box" rgba="0.7 0.7 0.7 1" size="0.05191 0.03585 0.17756" pos="0.0120115 3.48222e-05 -0.137512" name="right_knee_link_right_knee_link" contype="2" conaffinity="1" />
              <body name="right_ankle_pitch_link" pos="0 9.4445e-05 -0.30001">
                <inertial pos="-0.007269 0 0.011137" quat="0.603053 0.369225 0.369225 0.603053" mass="0.074" diaginertia="1.89e-05 1.40805e-05 6.9195e-06" />
                <joint name="right_ankle_pitch_joint" pos="0 0 0" axis="0 1 0" range="-0.87267 0.5236" actuatorfrcrange="-50 50" />
                <geom type="box" rgba="0.7 0.7 0.7 1" size="0.01800 0.00650 0.01872" pos="-0.00649999 -5.78223e-05 -0.00583397" name="right_ankle_pitch_link_right_ankle_pitch_link" contype="2" conaffinity="1" />
                <body name="right_ankle_roll_link" pos="0 0 -0.017558">
                  <inertial pos="0.026505 0 -0.016425" quat="0.000481092 0.728482 0.000618967 0.685065" mass="0.608" diaginertia="0.00167218 0.0016161 0.000217621" />
                  <joint name="right_ankle_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.2618 0.2618" actuatorfrcrange="-50 50" />
                  <geom type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.2 0.2 0.2 1" size="0.10410 0.03779 0.02950" pos="0.038262 -4.95557e-05 -0.00591262" name="right_ankle_roll_link_right_ankle_roll_link" />
                  <geom size="0.005" pos="-0.05 0.025 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                  <geom size="0.005" pos="-0.05 -0.025 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                  <geom size="0.005" pos="0.12 0.03 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                  <geom size="0.005" pos="0.12 -0.03 -0.03" rgba="0.2 0.2 0.2 1" contype="2" conaffinity="1" />
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left_hip_pitch_joint" joint="left_hip_pitch_joint" />
    <motor name="left_hip_roll_joint" joint="left_hip_roll_joint" />
    <motor name="left_hip_yaw_joint" joint="left_hip_yaw_joint" />
    <motor name="left_knee_joint" joint="left_knee_joint" />
    <motor name="left_ankle_pitch_joint" joint="left_ankle_pitch_joint" />
    <motor name="left_ankle_roll_joint" joint="left_ankle_roll_joint" />
    <motor name="right_hip_pitch_joint" joint="right_hip_pitch_joint" />
    <motor name="right_hip_roll_joint" joint="right_hip_roll_joint" />
    <motor name="right_hip_yaw_joint" joint="right_hip_yaw_joint" />
    <motor name="right_knee_joint" joint="right_knee_joint" />
    <motor name="right_ankle_pitch_joint" joint="right_ankle_pitch_joint" />
    <motor name="right_ankle_roll_joint" joint="right_ankle_roll_joint" />
  </actuator>
</mujoco>
