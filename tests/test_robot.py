"""The authored G1-class model against the published facts, and standing under PD alone (real MuJoCo)."""

import mujoco
import numpy as np
import pytest

from twist_lmo.robot import ARM_JOINTS, JOINTS, LEG_JOINTS, WAIST_JOINTS, Robot

FACT_RANGES = {  # unitree_g1_facts.md
    "left_hip_pitch_joint": (-2.5307, 2.8798),
    "left_hip_roll_joint": (-0.5236, 2.9671),
    "right_hip_roll_joint": (-2.9671, 0.5236),
    "left_knee_joint": (-0.087267, 2.8798),
    "left_ankle_pitch_joint": (-0.87267, 0.5236),
    "left_ankle_roll_joint": (-0.2618, 0.2618),
    "waist_roll_joint": (-0.52, 0.52),
    "right_shoulder_roll_joint": (-2.2515, 1.5882),
    "left_elbow_joint": (-1.0472, 2.0944),
}
FACT_EFFORT = {"left_hip_pitch_joint": 88, "left_hip_roll_joint": 139, "left_knee_joint": 139, "left_ankle_pitch_joint": 50,
               "waist_yaw_joint": 88, "waist_pitch_joint": 50, "right_elbow_joint": 25}


@pytest.fixture(scope="module")
def robot():
    return Robot.load("assets/scene_flat.xml")


def test_total_mass_within_5_percent_of_facts(robot):
    total = robot.model.body_subtreemass[robot.pelvis_body_id]
    assert abs(total - 33.34) / 33.34 < 0.05, total


def test_joint_names_order_and_count(robot):
    assert len(JOINTS) == 23 and len(LEG_JOINTS) == 12 and len(WAIST_JOINTS) == 3 and len(ARM_JOINTS) == 8
    hinge_names = [robot.model.joint(i).name for i in range(robot.model.njnt) if robot.model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert hinge_names == list(JOINTS)
    assert [robot.model.actuator(int(a)).name for a in robot.actuator_ids] == list(JOINTS)
    assert robot.model.nu == 23


def test_joint_ranges_and_effort_limits_match_facts(robot):
    for name, (lo, hi) in FACT_RANGES.items():
        i = JOINTS.index(name)
        assert robot.joint_range[i] == pytest.approx([lo, hi], abs=1e-6), name
    for name, effort in FACT_EFFORT.items():
        assert robot.effort_limit[JOINTS.index(name)] == pytest.approx(effort), name


def test_feet_only_collision_and_sensors(robot):
    m = robot.model
    colliding = [m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]]
    assert sorted(colliding) == ["floor", "left_foot", "right_foot"]
    for s in ("imu_gyro", "imu_acc", "imu_quat", "left_foot_force", "right_foot_force"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s) >= 0
    assert m.opt.timestep == pytest.approx(0.005)


def test_pd_holds_default_pose_upright_for_10s_on_still_soles(robot):
    """Standing under PD alone the soles keep their contact force at every physics step and stay put: with pyramidal
    friction cones at dt 0.005 a foot lost its force every 12th step and both soles crept backward 1.7 cm/s."""
    m = robot.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    z0 = d.qpos[2]
    steps = int(10.0 / m.opt.timestep)
    sole_force, sole_xy = np.zeros((steps, 2)), np.zeros((steps, 2, 2))
    for k in range(steps):
        mujoco.mj_step(m, d)
        sole_force[k] = d.sensordata[robot.foot_touch_sensor_adr]
        sole_xy[k] = d.site_xpos[robot.foot_site_ids, :2]
    assert abs(d.qpos[2] - z0) < 0.02
    up = np.array([1 - 2 * (d.qpos[4] ** 2 + d.qpos[5] ** 2)])  # z-z element of the rotation matrix
    assert up[0] > np.cos(0.1)
    settled = steps // 2
    assert sole_force[settled:].min() > 50.0, "a standing sole lost its contact force"
    assert np.abs(sole_xy[-1] - sole_xy[settled]).max() < 0.002, "the standing soles crept"


def test_missing_joint_is_a_clear_error(robot):
    from twist_lmo.config import ConfigError

    with pytest.raises(ConfigError, match="no joint 'left_wrist_roll_joint'"):
        Robot.from_model(robot.model, robot.mjcf_path, JOINTS + ("left_wrist_roll_joint",))


def test_bench_feeds_the_odometry_the_stand_keyframes_soles(robot):
    """deploy_bench's fixed foot_rel is each sole site minus the pelvis at the model's stand keyframe."""
    from twist_lmo.deploy_bench import STANDING_FOOT_REL

    m = robot.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.site_xpos[robot.foot_site_ids] - d.qpos[:3], STANDING_FOOT_REL, atol=1e-3)
