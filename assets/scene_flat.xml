<!-- Plain floor scene for the twist_lmo G1: the robot plus a ground plane, lights and a tracking camera. -->
<mujoco model="twist_lmo_g1_flat">
  <include file="g1_23dof.xml"/>
  <visual>
    <quality shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1" group="0"
          friction="1 0.005 0.0001"/>
    <camera name="track" mode="trackcom" pos="2.5 -2.5 1.2" xyaxes="0.707 0.707 0 -0.2 0.2 0.96"/>
  </worldbody>
</mujoco>
