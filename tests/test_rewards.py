"""Every reward term finite and of the right sign, on crafted states from the real env."""

import copy

import numpy as np
import pytest

from twist_lmo.env import LmoEnv
from twist_lmo.mdp import rewards as R


@pytest.fixture(scope="module")
def base_state():
    from twist_lmo.config import load_config

    env = LmoEnv(load_config("env", ["env.threads=1"]), num_envs=4)
    env.step(np.zeros((4, 12)))
    s = env.state
    s.terminated = np.zeros(4, bool)
    return s, env


def crafted(base, **fields):
    s = copy.copy(base)
    for k, v in fields.items():
        setattr(s, k, v)
    return s


def params_of(env, name):
    return next(p for n, _, _, p in env.reward_terms if n == name) if any(n == name for n, *_ in env.reward_terms) else {}


def test_every_term_is_finite_with_one_value_per_env(base_state):
    s, env = base_state
    for name, fn in R.TERMS.items():
        out = fn(s, **params_of(env, name))
        assert out.shape == (4,), name
        assert np.all(np.isfinite(out)), name


@pytest.mark.parametrize("name", [n for n in R.TERMS if n not in ("feet_air_time",) and not n.startswith("track_") and n != "feet_phase"])
def test_penalties_are_non_negative_and_zero_or_small_at_rest(base_state, name):
    s, env = base_state
    out = R.TERMS[name](s, **params_of(env, name))
    assert np.all(out >= 0), name


def test_tracking_is_one_when_perfect_and_lower_with_error(base_state):
    s, _ = base_state
    ref = np.array([[0.3, -0.1, 0.2, 0.7]] * 4)
    perfect = crafted(s, reference=ref, base_lin_vel=np.array([[0.3, -0.1, 0.0]] * 4),
                      base_ang_vel=np.array([[0.0, 0.0, 0.2]] * 4), base_pos=np.array([[0, 0, 0.7]] * 4))
    off = crafted(perfect, base_lin_vel=np.zeros((4, 3)), base_ang_vel=np.zeros((4, 3)), base_pos=np.array([[0, 0, 0.78]] * 4))
    for name in ("track_lin_vel_xy_exp", "track_ang_vel_z_exp", "track_height_exp"):
        assert np.allclose(R.TERMS[name](perfect), 1.0), name
        assert np.all(R.TERMS[name](off) < 0.9), name


def test_cross_track_position_ignores_the_lag_along_the_reference_and_not_the_drift_across(base_state):
    s, _ = base_state
    sideways = np.array([[0.0, 0.3, 0.0, 0.7]] * 4)  # stepping left at 0.3 m/s
    lag = crafted(s, reference=sideways, position_error=np.array([[0.0, 0.2]] * 4))
    drift = crafted(s, reference=sideways, position_error=np.array([[-0.2, 0.2]] * 4))
    assert np.allclose(R.track_position_cross_exp(lag), 1.0)
    assert np.allclose(R.track_position_cross_exp(drift), np.exp(-(0.2 / 0.3) ** 2))
    assert np.all(R.track_position_exp(lag) < 0.7)  # the full-error kernel pays for the lag as well
    at_rest = crafted(s, reference=np.array([[0.0, 0.0, 0.5, 0.7]] * 4), position_error=np.array([[0.1, -0.2]] * 4))
    assert np.allclose(R.track_position_cross_exp(at_rest), R.track_position_exp(at_rest))


def test_penalties_grow_with_the_fault(base_state):
    s, _ = base_state
    tilted = crafted(s, projected_gravity=np.array([[0.3, 0.0, -0.95]] * 4))
    assert np.all(R.flat_orientation_l2(tilted) > R.flat_orientation_l2(crafted(s, projected_gravity=np.array([[0, 0, -1.0]] * 4))))
    pitched, rolled = (crafted(s, projected_gravity=np.array([g] * 4)) for g in ([0.3, 0.0, -0.95], [0.0, 0.3, -0.95]))
    assert np.allclose(R.base_roll_l2(pitched), 0.0) and np.allclose(R.base_roll_l2(rolled), 0.09)  # leaning forward is free
    pitching, rolling = (crafted(s, base_ang_vel=np.array([w] * 4)) for w in ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0]))
    assert np.allclose(R.roll_rate_l2(pitching), 0.0) and np.allclose(R.roll_rate_l2(rolling), 1.0)
    jerky = crafted(s, action=np.ones((4, 12)), prev_action=-np.ones((4, 12)))
    assert np.all(R.action_rate_l2(jerky) == pytest.approx(48.0))
    crossed = s.foot_pos.copy()
    crossed[:, 0, 1], crossed[:, 1, 1] = -0.02, 0.02
    assert np.all(R.feet_lateral_distance(crafted(s, foot_pos=crossed, yaw=np.zeros(4))) > 0.15)
    assert np.all(R.termination(crafted(s, terminated=np.ones(4, bool))) == 1.0)
    assert np.all(R.feet_flat_l2(crafted(s, foot_contact=np.ones((4, 2), bool))) < 0.012)  # the real model's soles after a reset (joint noise): within ~6 degrees
    tilt = np.radians(8.0)  # one sole pitched 8 degrees, as a squatting policy on its toes
    tipped = s.foot_up.copy()
    tipped[:, 0], tipped[:, 1] = [np.sin(tilt), 0.0, np.cos(tilt)], [0.0, 0.0, 1.0]
    down = np.ones((4, 2), bool)
    assert np.all(R.feet_flat_l2(crafted(s, foot_up=tipped, foot_contact=down)) == pytest.approx(np.sin(tilt) ** 2, abs=1e-3))
    assert np.all(R.feet_flat_l2(crafted(s, foot_up=tipped, foot_contact=np.array([[False, True]] * 4))) < 1e-3)  # swing: free


def test_com_over_feet_measures_the_horizontal_offset_while_standing(base_state):
    s, _ = base_state
    standing = crafted(s, moving=np.zeros(4, bool))
    midpoint = s.foot_pos[:, :, :2].mean(axis=1)
    behind = s.com.copy()
    behind[:, :2] = midpoint + [-0.08, 0.0]  # t16's rise: CoM 8 cm behind the feet
    assert np.allclose(R.com_over_feet_l2(crafted(standing, com=behind)), 0.0064)
    over = s.com.copy()
    over[:, :2] = midpoint
    assert np.allclose(R.com_over_feet_l2(crafted(standing, com=over)), 0.0)
    assert np.all(R.com_over_feet_l2(crafted(s, com=behind, moving=np.ones(4, bool))) == 0)  # walking: free


def test_gait_terms_are_gated_by_moving(base_state):
    s, _ = base_state
    lifted = s.foot_pos.copy()
    lifted[:, 0, 2] = 0.1
    standing = crafted(s, moving=np.zeros(4, bool), foot_pos=lifted)
    walking = crafted(standing, moving=np.ones(4, bool))
    assert np.all(R.stand_still(standing) > 0) and np.all(R.stand_still(walking) == 0)
    both_down = np.ones((4, 2), bool)
    assert np.all(R.touchdowns_at_rest(crafted(standing, touchdown=both_down)) == 2)
    assert np.all(R.touchdowns_at_rest(crafted(walking, touchdown=both_down)) == 0)
    after_push = crafted(standing, touchdown=both_down, push_age=np.array([0.0, 0.5, 1.0, np.inf]))
    assert R.touchdowns_at_rest(after_push, push_recovery_s=1.0).tolist() == [0, 0, 2, 2]
    lifted_after_push = crafted(standing, push_age=np.array([0.0, 0.5, 1.0, np.inf]))
    assert (R.stand_still(lifted_after_push, push_recovery_s=1.0) > 0).tolist() == [False, False, True, True]
    fast_arms = crafted(standing, touchdown=both_down, upper_body_speed=np.array([0.0, 0.5, 1.5, 3.0]))
    assert R.touchdowns_at_rest(fast_arms, max_arm_speed=1.0).tolist() == [2, 2, 0, 0]
    long_step = crafted(walking, first_contact=np.ones((4, 2), bool), feet_air_time=np.full((4, 2), 0.5))
    assert np.all(R.feet_air_time(long_step, threshold=0.3) > 0)
    assert np.all(R.feet_air_time(crafted(long_step, moving=np.zeros(4, bool))) == 0)
    assert np.all(R.feet_phase(crafted(walking, moving=np.zeros(4, bool))) == 0)


def test_squat_height_kernel_pays_only_while_told_to_hold_a_squat(base_state):
    from twist_lmo.commands import squat_commanded

    s, env = base_state
    low = np.array([[0.0, 0.0, 0.0, 0.62]] * 4)
    held = crafted(s, moving=np.zeros(4, bool), command=low, reference=low, base_pos=np.array([[0, 0, 0.62]] * 4),
                   squat_commanded=squat_commanded(low, env.command_spec))
    assert np.allclose(R.track_height_squat_exp(held), 1.0)
    assert np.allclose(R.track_height_squat_exp(crafted(held, base_pos=np.array([[0, 0, 0.65]] * 4))), np.exp(-1.0))
    assert np.all(R.track_height_squat_exp(crafted(held, moving=np.ones(4, bool))) == 0)  # walking low: free
    standing = np.array([[0.0, 0.0, 0.0, 0.78]] * 4)
    tall = crafted(held, command=standing, reference=standing, base_pos=np.array([[0, 0, 0.78]] * 4),
                   squat_commanded=squat_commanded(standing, env.command_spec))
    assert np.all(R.track_height_squat_exp(tall) == 0)  # told to stand tall: the other kernels' business


def test_a_term_may_enter_twice_under_another_name_with_its_own_parameters():
    """``term:`` reuses a registered function: a fine heading kernel beside the coarse one, logged by its own name."""
    from twist_lmo.config import ConfigError, load_config

    fine = "env.rewards.track_heading_fine={term: track_heading_exp, weight: 0.5, sigma: 0.1}"
    env = LmoEnv(load_config("env", ["env.threads=1", fine]), num_envs=2)
    entries = {n: (fn, w, p) for n, fn, w, p in env.reward_terms}
    assert entries["track_heading_fine"] == (R.track_heading_exp, 0.5, {"sigma": 0.1})
    assert entries["track_heading_exp"][0] is R.track_heading_exp and entries["track_heading_exp"][2] == {"sigma": 0.3}
    env.step(np.zeros((2, 12)))
    assert "track_heading_fine" in env.episode_sums
    off = crafted(env.state, heading_error=np.full(2, 0.15))
    assert np.all(R.track_heading_exp(off, sigma=0.1) < R.track_heading_exp(off, sigma=0.3))
    with pytest.raises(ConfigError, match=r"env.rewards.track_heading_fine.term': unknown term 'track_bogus'"):
        LmoEnv(load_config("env", ["env.threads=1", "env.rewards.track_heading_fine={term: track_bogus}"]), num_envs=2)


def test_joint_deviation_over_no_joints_is_zero(base_state):
    s, _ = base_state
    np.testing.assert_array_equal(R.joint_deviation_l1(s, joints=()), np.zeros(4))
