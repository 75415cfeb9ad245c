"""Leg odometry: the base moves by minus the stance foot's motion relative to it; in the real env it tracks truth."""

import numpy as np

from twist_lmo import odometry
from twist_lmo.commands import rotate_planar
from twist_lmo.config import load_config
from twist_lmo.env import LmoEnv


WALKING, AT_REST = np.array([False]), np.array([True])


def test_the_lower_foot_carries_the_odometry_while_walking():
    before = np.array([[[0.0, 0.1, -0.75], [0.0, -0.1, -0.65]]])  # left foot down, right foot swinging
    after = before.copy()
    after[0, 0, :2] -= [0.03, 0.01]  # the stance foot moves back relative to the pelvis: the pelvis moved forward
    after[0, 1, :2] += [0.06, 0.0]  # the swing foot's motion does not count
    assert np.allclose(odometry.stance_weights(before, after, WALKING), [[1.0, 0.0]], atol=1e-6)
    assert np.allclose(odometry.advance(np.zeros((1, 2)), before, after, WALKING), [[0.03, 0.01]], atol=1e-6)
    level = before.copy()
    level[0, 1, 2] = level[0, 0, 2]
    assert np.allclose(odometry.stance_weights(level, level, WALKING), [[0.5, 0.5]])


def test_at_rest_the_foot_that_moved_least_carries_it():
    """A held squat: the left sole stands tilted onto its toes, its centre 2 cm above the right one, which shuffles."""
    before = np.array([[[0.0, 0.1, -0.54], [0.0, -0.1, -0.56]]])
    after = before.copy()
    after[0, 0, 0] -= 0.002  # the base creeps 2 mm forward over the standing left foot
    after[0, 1, 0] += 0.02  # the right foot slides 2 cm forward
    assert np.allclose(odometry.stance_weights(before, after, AT_REST), [[1.0, 0.0]], atol=1e-6)
    assert np.allclose(odometry.advance(np.zeros((1, 2)), before, after, AT_REST), [[0.002, 0.0]], atol=1e-6)
    assert np.allclose(odometry.advance(np.zeros((1, 2)), before, after, WALKING), [[-0.02, 0.0]], atol=1e-6)  # the lower foot


def test_the_stance_mean_velocity_averages_over_its_window_and_a_reset_row_starts_again_at_zero():
    assert odometry.stance_window_steps(0.8, 0.02) == 20
    mean = odometry.WindowVelocity(2, steps=4, dt=0.5)  # a 2 s window
    xy = np.zeros((2, 2))
    readings = []
    for _ in range(6):
        xy = xy + [[1.0, 0.0], [0.0, -2.0]]  # 2 and 4 m/s
        readings.append(mean.advance(xy))
    np.testing.assert_allclose(readings[0], [[0.5, 0.0], [0.0, -1.0]])  # ramps in over the window
    np.testing.assert_allclose(readings[3], [[2.0, 0.0], [0.0, -4.0]])
    np.testing.assert_allclose(readings[5], [[2.0, 0.0], [0.0, -4.0]])
    mean.reset(np.array([1]), xy[1:])  # row 1 restarts where it stands; row 0 goes on
    xy = xy + [[1.0, 0.0], [0.0, -2.0]]
    np.testing.assert_allclose(mean.advance(xy), [[2.0, 0.0], [0.0, -1.0]])


def test_env_odometry_follows_the_base_of_the_real_model():
    """The real model under random leg actions (upright assist off): the base leans and shuffles 4-7 cm; the
    odometry stays 1-2 cm from it on average (48 such robots, session 21: mean 1.2 cm, the worst 6.6 cm), and its
    position error differs from the privileged one by exactly that drift (both goals hold at the start).
    Its velocity term is zero at a reset and integrates to its position; its stance mean is the displacement over the
    last half gait period."""
    cfg = load_config("env", ["env.threads=1", "env.observation_noise=false", "env.push.enabled=false", "env.curriculum.start=1.0"])
    env = LmoEnv(cfg, num_envs=4)
    env.reset()
    start = env.state.base_pos[:, :2].copy()
    assert np.allclose(env.state.odometry_position_error, env.state.position_error)
    assert np.all(env.state.odometry_lin_vel == 0.0) and np.all(env.state.odometry_stance_vel == 0.0)
    window = odometry.stance_window_steps(env.gait_period, env.dt)
    rng = np.random.default_rng(0)
    integrated = start.copy()  # the odometry's velocity (heading frame) turned back to the world and summed over the steps
    track = [env.odometry_xy.copy()]
    for _ in range(60):
        env.step(rng.uniform(-0.3, 0.3, (4, 12)))
        integrated += env.dt * rotate_planar(env.state.odometry_lin_vel, env.state.yaw)
        track.append(env.odometry_xy.copy())
        stance_mean = (track[-1] - track[max(0, len(track) - 1 - window)]) / (window * env.dt)
        np.testing.assert_allclose(rotate_planar(env.state.odometry_stance_vel, env.state.yaw), stance_mean, atol=1e-9)
    s = env.state
    np.testing.assert_allclose(integrated, env.odometry_xy, atol=1e-9)
    moved = np.linalg.norm(s.base_pos[:, :2] - start, axis=1)
    drift = np.linalg.norm(env.odometry_xy - s.base_pos[:, :2], axis=1)
    assert moved.max() > 0.04 and drift.mean() < 0.02 and drift.max() < 0.08 and drift.mean() < 0.5 * moved.mean(), (moved, drift)
    np.testing.assert_allclose(np.linalg.norm(s.odometry_position_error - s.position_error, axis=1), drift, atol=1e-9)
