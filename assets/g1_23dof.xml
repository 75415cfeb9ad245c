<!--
  twist_lmo G1-class humanoid, 23 actuated joints (12 leg, 3 waist, 8 arm), primitive geometry only.
  Authored from ../shared/reference/unitree_g1_facts.md: body origins, masses, principal inertias, CoM offsets,
  joint axes/ranges, effort limits, armature and joint damping are the published G1 figures. The six wrist joints
  are omitted; their 0.824 kg per arm is lumped in a welded `*_hand` body at the wrist links' combined CoM.

  Physics and gains are stated here once and nowhere else:
  - dt 0.005 s, 4 substeps per 50 Hz control step (the decimation lives in cfg/env.yaml: control.decimation).
  - Newton solver, 10 iterations (4 until session 10): with 4, loaded soles creep while the robot stands (t18@617
    held at the stand command: 6.6 cm mean in 10 s, no touchdown); 10 halves that at the same raw physics rate,
    20-50 change nothing more (docs/student.md, s20).
  - Elliptic friction cones (pyramidal until session 11): with pyramidal cones at dt 0.005 a standing foot loses its
    contact force every 12th physics step and the soles creep backward, 1.7 cm/s with the PD alone at the default
    pose and no policy (at dt 0.0025, or with elliptic cones, 0.0); every policy trained here crept 0.1 m in 10 s
    of standing and drifted turning in place. Elliptic cones stop it and step faster (fewer constraint rows).
  - implicitfast integrator: actuator kv and joint damping are integrated implicitly, so PD at dt 0.005 is stable
    without Euler damping tricks.
  - Position-PD actuators (kp, kv) with torque clamped by the G1 effort limits (forcerange).
    Gains follow the public unitree_rl_gym / TWIST G1 values (hips 100/2, knees 150/4, ankle roll 40/2,
    waist 150/4, arms 40/2; kp N m/rad, kv N m s/rad) except ankle pitch, 250/4: the robot's gravitational
    stiffness about the ankles is m g l = 33.3 kg x 9.81 x 0.64 m = 209 N m/rad, and with the knees and hips in
    series the standing pose is statically stable under PD alone only from about 230 N m/rad per ankle (measured:
    40, 100, 150 and 200 tip over within 10 s, 250 stands). A statically stable default pose makes the first
    minutes of RL far cheaper; the torque limit (50 N m) still bounds what the ankle can do.
  - Collision: only the two foot boxes touch the floor (contype/conaffinity), no self-collision. The feet have
    geom priority 1 so their friction (randomized per env) is the contact friction, not the max with the floor.
-->
<mujoco model="twist_lmo_g1_23dof">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="10" ls_iterations="6" cone="elliptic">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="2M"/>

  <default>
    <geom contype="0" conaffinity="0" density="0" rgba="0.7 0.7 0.75 1" group="1"/>
    <joint limited="true" frictionloss="0"/>
    <site group="3"/>
    <default class="hip">
      <joint damping="2" armature="0.01018"/>
      <position kp="100" kv="2" forcerange="-88 88"/>
    </default>
    <default class="hip_strong">
      <joint damping="2" armature="0.0251"/>
      <position kp="100" kv="2" forcerange="-139 139"/>
    </default>
    <default class="knee">
      <joint damping="2" armature="0.0251"/>
      <position kp="150" kv="4" forcerange="-139 139"/>
    </default>
    <default class="ankle_pitch">
      <joint damping="1" armature="0.00722"/>
      <position kp="250" kv="4" forcerange="-50 50"/>
    </default>
    <default class="ankle_roll">
      <joint damping="0.2" armature="0.00722"/>
      <position kp="40" kv="2" forcerange="-50 50"/>
    </default>
    <default class="waist_yaw">
      <joint damping="2" armature="0.01018"/>
      <position kp="150" kv="4" forcerange="-88 88"/>
    </default>
    <default class="waist">
      <joint damping="2" armature="0.00722"/>
      <position kp="150" kv="4" forcerange="-50 50"/>
    </default>
    <default class="arm">
      <joint damping="2" armature="0.00361"/>
      <position kp="40" kv="2" forcerange="-25 25"/>
    </default>
    <default class="foot">
      <geom type="box" size="0.09 0.03 0.008" pos="0.04 0 -0.029" contype="1" conaffinity="1" priority="1" friction="0.6 0.005 0.0001"
            condim="3" solref="0.01 1" rgba="0.2 0.2 0.2 1" group="0"/>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" pos="0 0 0.786">
      <freejoint name="floating_base"/>
      <inertial pos="0 0 -0.0761" mass="3.813" diaginertia="0.01055 0.00931 0.00792"/>
      <geom type="capsule" fromto="0 -0.07 -0.08 0 0.07 -0.08" size="0.06"/>
      <site name="imu_in_pelvis" pos="-0.0396 -0.0002 -0.0459"/>
      <site name="pelvis_com" pos="0 0 -0.0761"/>

      <body name="left_hip_pitch_link" pos="0 0.0645 -0.1027">
        <inertial pos="0.0027 0.0478 -0.0261" mass="1.35" diaginertia="0.00182 0.00153 0.00116"/>
        <joint name="left_hip_pitch_joint" class="hip" axis="0 1 0" range="-2.5307 2.8798"/>
        <geom type="capsule" fromto="0 0.02 0 0 0.05 -0.03" size="0.04"/>
        <body name="left_hip_roll_link" pos="0 0.052 -0.0305" quat="0.9962 0 -0.0873 0">
          <inertial pos="0.0298 -0.001 -0.0879" mass="1.52" diaginertia="0.00255 0.00241 0.00149"/>
          <joint name="left_hip_roll_joint" class="hip_strong" axis="1 0 0" range="-0.5236 2.9671"/>
          <geom type="capsule" fromto="0.02 0 -0.02 0.025 0 -0.11" size="0.045"/>
          <body name="left_hip_yaw_link" pos="0.025 0 -0.1241">
            <inertial pos="-0.0577 -0.011 -0.1508" mass="1.702" diaginertia="0.00776 0.00718 0.0016"/>
            <joint name="left_hip_yaw_joint" class="hip" axis="0 0 1" range="-2.7576 2.7576"/>
            <geom type="capsule" fromto="0 0 0 -0.075 0 -0.17" size="0.05"/>
            <body name="left_knee_link" pos="-0.0783 0.0021 -0.1773" quat="0.9962 0 0.0873 0">
              <inertial pos="0.0055 0.004 -0.1207" mass="1.932" diaginertia="0.01138 0.01128 0.00146"/>
              <joint name="left_knee_joint" class="knee" axis="0 1 0" range="-0.087267 2.8798"/>
              <geom type="capsule" fromto="0 0 -0.02 0 0 -0.28" size="0.04"/>
              <body name="left_ankle_pitch_link" pos="0 -0.0001 -0.3">
                <inertial pos="-0.0073 0 0.0111" mass="0.074" diaginertia="0.00002 0.00001 0.00001"/>
                <joint name="left_ankle_pitch_joint" class="ankle_pitch" axis="0 1 0" range="-0.87267 0.5236"/>
                <body name="left_ankle_roll_link" pos="0 0 -0.0176">
                  <inertial pos="0.0265 0 -0.0164" mass="0.608" diaginertia="0.00167 0.00162 0.00022"/>
                  <joint name="left_ankle_roll_joint" class="ankle_roll" axis="1 0 0" range="-0.2618 0.2618"/>
                  <geom name="left_foot" class="foot"/>
                  <site name="left_foot" pos="0.04 0 -0.037"/>
                  <site name="left_foot_touch" type="box" size="0.095 0.035 0.02" pos="0.04 0 -0.029"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <body name="right_hip_pitch_link" pos="0 -0.0645 -0.1027">
        <inertial pos="0.0027 -0.0478 -0.0261" mass="1.35" diaginertia="0.00182 0.00153 0.00116"/>
        <joint name="right_hip_pitch_joint" class="hip" axis="0 1 0" range="-2.5307 2.8798"/>
        <geom type="capsule" fromto="0 -0.02 0 0 -0.05 -0.03" size="0.04"/>
        <body name="right_hip_roll_link" pos="0 -0.052 -0.0305" quat="0.9962 0 -0.0873 0">
          <inertial pos="0.0298 0.001 -0.0879" mass="1.52" diaginertia="0.00255 0.00241 0.00149"/>
          <joint name="right_hip_roll_joint" class="hip_strong" axis="1 0 0" range="-2.9671 0.5236"/>
          <geom type="capsule" fromto="0.02 0 -0.02 0.025 0 -0.11" size="0.045"/>
          <body name="right_hip_yaw_link" pos="0.025 0 -0.1241">
            <inertial pos="-0.0577 0.011 -0.1508" mass="1.702" diaginertia="0.00776 0.00718 0.0016"/>
            <joint name="right_hip_yaw_joint" class="hip" axis="0 0 1" range="-2.7576 2.7576"/>
            <geom type="capsule" fromto="0 0 0 -0.075 0 -0.17" size="0.05"/>
            <body name="right_knee_link" pos="-0.0783 -0.0021 -0.1773" quat="0.9962 0 0.0873 0">
              <inertial pos="0.0055 -0.004 -0.1207" mass="1.932" diaginertia="0.01137 0.01128 0.00146"/>
              <joint name="right_knee_joint" class="knee" axis="0 1 0" range="-0.087267 2.8798"/>
              <geom type="capsule" fromto="0 0 -0.02 0 0 -0.28" size="0.04"/>
              <body name="right_ankle_pitch_link" pos="0 0.0001 -0.3">
                <inertial pos="-0.0073 0 0.0111" mass="0.074" diaginertia="0.00002 0.00001 0.00001"/>
                <joint name="right_ankle_pitch_joint" class="ankle_pitch" axis="0 1 0" range="-0.87267 0.5236"/>
                <body name="right_ankle_roll_link" pos="0 0 -0.0176">
                  <inertial pos="0.0265 0 -0.0164" mass="0.608" diaginertia="0.00167 0.00162 0.00022"/>
                  <joint name="right_ankle_roll_joint" class="ankle_roll" axis="1 0 0" range="-0.2618 0.2618"/>
                  <geom name="right_foot" class="foot"/>
                  <site name="right_foot" pos="0.04 0 -0.037"/>
                  <site name="right_foot_touch" type="box" size="0.095 0.035 0.02" pos="0.04 0 -0.029"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <body name="waist_yaw_link">
        <inertial pos="0.0035 0.0002 0.018" mass="0.214" diaginertia="0.00016 0.00011 0.0001"/>
        <joint name="waist_yaw_joint" class="waist_yaw" axis="0 0 1" range="-2.618 2.618"/>
        <body name="waist_roll_link" pos="-0.004 0 0.044">
          <inertial pos="0 0 0" mass="0.086" diaginertia="0.00001 0.00001 0.00001"/>
          <joint name="waist_roll_joint" class="waist" axis="1 0 0" range="-0.52 0.52"/>
          <body name="torso_link">
            <inertial pos="0.002 0.0003 0.1846" mass="7.818" diaginertia="0.12185 0.10983 0.02737"/>
            <joint name="waist_pitch_joint" class="waist" axis="0 1 0" range="-0.52 0.52"/>
            <geom type="box" pos="0 0 0.17" size="0.07 0.1 0.12"/>
            <geom type="sphere" pos="0 0 0.42" size="0.08"/>
            <site name="imu_in_torso" pos="-0.0316 0 0.0961"/>

            <body name="left_shoulder_pitch_link" pos="0.004 0.1002 0.2478" quat="0.9903 0.1392 0 -0.0001">
              <inertial pos="0 0.0359 -0.0116" mass="0.718" diaginertia="0.00047 0.00043 0.00041"/>
              <joint name="left_shoulder_pitch_joint" class="arm" axis="0 1 0" range="-3.0892 2.6704"/>
              <body name="left_shoulder_roll_link" pos="0 0.038 -0.0138" quat="0.9903 -0.1392 0 0">
                <inertial pos="-0.0002 0.0073 -0.0632" mass="0.643" diaginertia="0.00069 0.00062 0.00039"/>
                <joint name="left_shoulder_roll_joint" class="arm" axis="1 0 0" range="-1.5882 2.2515"/>
                <geom type="capsule" fromto="0 0 0 0 0.006 -0.1" size="0.035"/>
                <body name="left_shoulder_yaw_link" pos="0 0.0062 -0.1032">
                  <inertial pos="0.0108 -0.0029 -0.072" mass="0.734" diaginertia="0.00106 0.00103 0.0004"/>
                  <joint name="left_shoulder_yaw_joint" class="arm" axis="0 0 1" range="-2.618 2.618"/>
                  <geom type="capsule" fromto="0 0 0 0.015 0 -0.08" size="0.03"/>
                  <body name="left_elbow_link" pos="0.0158 0 -0.0805">
                    <inertial pos="0.065 0.0045 -0.0101" mass="0.6" diaginertia="0.00044 0.00042 0.00026"/>
                    <joint name="left_elbow_joint" class="arm" axis="0 1 0" range="-1.0472 2.0944"/>
                    <geom type="capsule" fromto="0 0 0 0.2 0 -0.01" size="0.028"/>
                    <body name="left_hand" pos="0.1855 0.0019 -0.01">
                      <inertial pos="0 0 0" mass="0.824" diaginertia="0.0012 0.0012 0.0005"/>
                      <geom type="sphere" pos="0.07 0 0" size="0.035"/>
                      <site name="left_palm" pos="0.08 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>

            <body name="right_shoulder_pitch_link" pos="0.004 -0.1002 0.2478" quat="0.9903 -0.1392 0 0.0001">
              <inertial pos="0 -0.0359 -0.0116" mass="0.718" diaginertia="0.00047 0.00043 0.00041"/>
              <joint name="right_shoulder_pitch_joint" class="arm" axis="0 1 0" range="-3.0892 2.6704"/>
              <body name="right_shoulder_roll_link" pos="0 -0.038 -0.0138" quat="0.9903 0.1392 0 0">
                <inertial pos="-0.0002 -0.0073 -0.0632" mass="0.643" diaginertia="0.00069 0.00062 0.00039"/>
                <joint name="right_shoulder_roll_joint" class="arm" axis="1 0 0" range="-2.2515 1.5882"/>
                <geom type="capsule" fromto="0 0 0 0 -0.006 -0.1" size="0.035"/>
                <body name="right_shoulder_yaw_link" pos="0 -0.0062 -0.1032">
                  <inertial pos="0.0108 0.0029 -0.072" mass="0.734" diaginertia="0.00106 0.00103 0.0004"/>
                  <joint name="right_shoulder_yaw_joint" class="arm" axis="0 0 1" range="-2.618 2.618"/>
                  <geom type="capsule" fromto="0 0 0 0.015 0 -0.08" size="0.03"/>
                  <body name="right_elbow_link" pos="0.0158 0 -0.0805">
                    <inertial pos="0.065 -0.0045 -0.0101" mass="0.6" diaginertia="0.00044 0.00042 0.00026"/>
                    <joint name="right_elbow_joint" class="arm" axis="0 1 0" range="-1.0472 2.0944"/>
                    <geom type="capsule" fromto="0 0 0 0.2 0 -0.01" size="0.028"/>
                    <body name="right_hand" pos="0.1855 -0.0019 -0.01">
                      <inertial pos="0 0 0" mass="0.824" diaginertia="0.0012 0.0012 0.0005"/>
                      <geom type="sphere" pos="0.07 0 0" size="0.035"/>
                      <site name="right_palm" pos="0.08 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="left_hip_pitch_joint" joint="left_hip_pitch_joint" class="hip"/>
    <position name="left_hip_roll_joint" joint="left_hip_roll_joint" class="hip_strong"/>
    <position name="left_hip_yaw_joint" joint="left_hip_yaw_joint" class="hip"/>
    <position name="left_knee_joint" joint="left_knee_joint" class="knee"/>
    <position name="left_ankle_pitch_joint" joint="left_ankle_pitch_joint" class="ankle_pitch"/>
    <position name="left_ankle_roll_joint" joint="left_ankle_roll_joint" class="ankle_roll"/>
    <position name="right_hip_pitch_joint" joint="right_hip_pitch_joint" class="hip"/>
    <position name="right_hip_roll_joint" joint="right_hip_roll_joint" class="hip_strong"/>
    <position name="right_hip_yaw_joint" joint="right_hip_yaw_joint" class="hip"/>
    <position name="right_knee_joint" joint="right_knee_joint" class="knee"/>
    <position name="right_ankle_pitch_joint" joint="right_ankle_pitch_joint" class="ankle_pitch"/>
    <position name="right_ankle_roll_joint" joint="right_ankle_roll_joint" class="ankle_roll"/>
    <position name="waist_yaw_joint" joint="waist_yaw_joint" class="waist_yaw"/>
    <position name="waist_roll_joint" joint="waist_roll_joint" class="waist"/>
    <position name="waist_pitch_joint" joint="waist_pitch_joint" class="waist"/>
    <position name="left_shoulder_pitch_joint" joint="left_shoulder_pitch_joint" class="arm"/>
    <position name="left_shoulder_roll_joint" joint="left_shoulder_roll_joint" class="arm"/>
    <position name="left_shoulder_yaw_joint" joint="left_shoulder_yaw_joint" class="arm"/>
    <position name="left_elbow_joint" joint="left_elbow_joint" class="arm"/>
    <position name="right_shoulder_pitch_joint" joint="right_shoulder_pitch_joint" class="arm"/>
    <position name="right_shoulder_roll_joint" joint="right_shoulder_roll_joint" class="arm"/>
    <position name="right_shoulder_yaw_joint" joint="right_shoulder_yaw_joint" class="arm"/>
    <position name="right_elbow_joint" joint="right_elbow_joint" class="arm"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu_in_pelvis"/>
    <accelerometer name="imu_acc" site="imu_in_pelvis"/>
    <framequat name="imu_quat" objtype="site" objname="imu_in_pelvis"/>
    <touch name="left_foot_force" site="left_foot_touch"/>
    <touch name="right_foot_force" site="right_foot_touch"/>
  </sensor>

  <keyframe>
    <!-- stand: legs (hip pitch, roll, yaw, knee, ankle pitch, roll) = (-0.1, 0, 0, 0.3, -0.2, 0), the G1 home pose;
         arms (shoulder pitch, roll, yaw, elbow) = (0.2, +-0.2, 0, 1.28). -->
    <key name="stand"
         qpos="0 0 0.786 1 0 0 0
               -0.1 0 0 0.3 -0.2 0  -0.1 0 0 0.3 -0.2 0
               0 0 0
               0.2 0.2 0 1.28  0.2 -0.2 0 1.28"
         ctrl="-0.1 0 0 0.3 -0.2 0  -0.1 0 0 0.3 -0.2 0  0 0 0  0.2 0.2 0 1.28  0.2 -0.2 0 1.28"/>
  </keyframe>
</mujoco>
