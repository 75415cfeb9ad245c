"""Reference shaping properties, primitives and the command sampler."""

import numpy as np
import pytest

from twist_lmo.commands import PRIMITIVES, CommandSampler, CommandSpec, label_primitive, primitive_command, rotate_planar, shape_reference


@pytest.fixture
def spec(cfg):
    return CommandSpec.from_cfg(cfg, 0.02)


def run(spec, u, steps, ref=None):
    ref = np.array([[0.0, 0.0, 0.0, spec.stand_height]]) if ref is None else ref
    out = [ref]
    for _ in range(steps):
        ref = shape_reference(ref, np.asarray(u, float)[None], spec)
        out.append(ref)
    return np.concatenate(out)


def test_sign_follows_flag_and_reaches_cruise(spec):
    for axis in range(3):
        for sign in (-1, 1):
            u = [0, 0, 0, spec.stand_height]
            u[axis] = sign
            refs = run(spec, u, 200)
            assert np.all(np.sign(refs[1:, axis]) == sign)
            assert refs[-1, axis] == pytest.approx(sign * spec.cruise[axis])


def test_rate_is_bounded_and_continuous_when_flags_switch(spec):
    u_seq = [[1, 0, 0, 0.78]] * 30 + [[-1, 1, -1, 0.62]] * 30 + [[0, 0, 1, 0.78]] * 30
    ref = np.array([[0.0, 0.0, 0.0, spec.stand_height]])
    refs = [ref]
    for u in u_seq:
        ref = shape_reference(ref, np.array([u], float), spec)
        refs.append(ref)
    d = np.abs(np.diff(np.concatenate(refs), axis=0))
    limits = np.append(spec.accel * spec.dt, spec.height_rate * spec.dt)
    assert np.all(d <= limits + 1e-12)


def test_exactly_zero_after_stop(spec):
    moving = run(spec, [1, 1, 1, spec.stand_height], 100)
    stopped = run(spec, [0, 0, 0, spec.stand_height], 100, ref=moving[-1:])
    n = int(np.ceil(spec.cruise.max() / (spec.accel.min() * spec.dt)))
    assert np.all(stopped[n:, :3] == 0.0)


def test_height_approaches_smoothly_and_exactly(spec):
    lo = spec.height_range[0]
    refs = run(spec, [0, 0, 0, lo], 200)
    assert np.all(np.diff(refs[:, 3]) <= 0)
    assert refs[-1, 3] == lo


def test_primitives_table_and_labels(spec):
    for name in PRIMITIVES:
        for sign in (1, -1):
            u = primitive_command(name, spec, sign)
            assert label_primitive(u, spec) == name
    assert label_primitive([0, 0, 0, spec.stand_height], spec) == "stabilize"
    with pytest.raises(ValueError, match="unknown primitive"):
        primitive_command("dance", spec)


def test_validate_rejects_bad_commands(spec):
    with pytest.raises(ValueError, match="flags"):
        spec.validate(np.array([0.5, 0, 0, 0.7]))
    with pytest.raises(ValueError, match="height"):
        spec.validate(np.array([0, 0, 0, 2.0]))


def test_sampler_produces_start_hold_stop_stand_and_squat(cfg, spec):
    sampler = CommandSampler(cfg, spec, 256, np.random.default_rng(0))
    sampler.reset(np.arange(256))
    seen = []
    for _ in range(1500):
        sampler.step(0.02)
        seen.append(sampler.u.copy())
    seen = np.stack(seen)
    assert set(np.unique(seen[..., :3])) <= {-1.0, 0.0, 1.0}
    moving = np.any(seen[..., :3] != 0, axis=2)
    assert moving.mean() > 0.3 and (~moving).mean() > 0.2
    assert np.any(seen[..., 3] < spec.stand_height - 0.05)
    starts = (~moving[:-1] & moving[1:]).sum()
    stops = (moving[:-1] & ~moving[1:]).sum()
    assert starts > 100 and stops > 100


@pytest.mark.parametrize("bottom_p", [0.0, 0.5, 1.0])
def test_sampler_puts_the_configured_share_of_squats_at_the_bottom_height(cfg, spec, bottom_p):
    cfg["env"]["commands"]["sampler"].update(squat_bottom_p=bottom_p, stand_p=0.0, move_p=0.0)
    sampler = CommandSampler(cfg, spec, 4000, np.random.default_rng(0))
    sampler.step(1.0)  # every env samples one squat segment
    at_bottom = np.mean(sampler.u[:, 3] == spec.height_range[0])
    assert at_bottom == pytest.approx(bottom_p, abs=0.03)
    assert np.all((sampler.u[:, 3] >= spec.height_range[0]) & (sampler.u[:, 3] < spec.height_range[1]))


def test_a_run_saved_before_the_bottom_share_existed_keeps_uniform_squats(cfg, spec):
    del cfg["env"]["commands"]["sampler"]["squat_bottom_p"]
    assert CommandSampler(cfg, spec, 4, np.random.default_rng(0)).squat_bottom_p == 0.0


def test_sampler_refuses_a_bottom_share_outside_0_1(cfg, spec):
    from twist_lmo.config import ConfigError

    cfg["env"]["commands"]["sampler"]["squat_bottom_p"] = 1.5
    with pytest.raises(ConfigError, match="squat_bottom_p"):
        CommandSampler(cfg, spec, 4, np.random.default_rng(0))


def squat_share(sampler) -> float:
    """Share of squat segments (no flag, below stand height) among those every env samples next."""
    sampler.time_left[:] = 0.0
    sampler.step(0.02)
    return float(np.mean(np.all(sampler.u[:, :3] == 0, axis=1) & (sampler.u[:, 3] < sampler.spec.stand_height)))


def test_the_squat_share_grows_with_the_squat_error_up_to_its_cap(cfg, spec):
    cfg["env"]["commands"]["sampler"].update(stand_p=0.5, squat_p=0.25, move_p=0.25, move_squat_p=0.0,
                                             squat_boost={"tolerance": 0.02, "max_factor": 3.0})
    sampler = CommandSampler(cfg, spec, 20000, np.random.default_rng(0))
    for error, factor in ((float("nan"), 1.0), (0.01, 1.0), (0.04, 2.0), (0.2, 3.0)):
        sampler.set_squat_error(error)
        assert sampler.squat_factor == factor
        assert squat_share(sampler) == pytest.approx(0.25 * factor / (0.75 + 0.25 * factor), abs=0.015)
    cfg["env"]["commands"]["sampler"]["squat_boost"] = None  # off: the configured share whatever the error
    fixed = CommandSampler(cfg, spec, 20000, np.random.default_rng(0))
    fixed.set_squat_error(0.2)
    assert fixed.squat_factor == 1.0 and squat_share(fixed) == pytest.approx(0.25, abs=0.015)


@pytest.mark.parametrize("boost, message", [({"tolerance": 0.0, "max_factor": 3.0}, "squat_boost.tolerance"),
                                            ({"tolerance": 0.02, "max_factor": 0.5}, "squat_boost.max_factor"),
                                            ({"max_factor": 2.0}, "squat_boost.tolerance"), (3.0, "squat_boost")])
def test_sampler_refuses_a_malformed_squat_boost(cfg, spec, boost, message):
    from twist_lmo.config import ConfigError

    cfg["env"]["commands"]["sampler"]["squat_boost"] = boost
    with pytest.raises(ConfigError, match=message):
        CommandSampler(cfg, spec, 4, np.random.default_rng(0))


def sampled_speed_scales(sampler) -> np.ndarray:
    """Goal-speed scales of the segments every env samples next."""
    sampler.time_left[:] = 0.0
    sampler.step(0.02)
    return sampler.speed_scale


def test_goal_speeds_narrow_to_the_final_range_as_the_disturbance_rises(cfg, spec):
    cfg["env"]["commands"]["sampler"].update(speed_scale=[0.5, 2.0], final_speed_scale=[1.0, 1.0])
    sampler = CommandSampler(cfg, spec, 4000, np.random.default_rng(0))
    first = sampled_speed_scales(sampler)
    assert first.min() < 0.55 and first.max() > 1.95
    sampler.set_disturbance(0.5)
    half = sampled_speed_scales(sampler)
    assert half.min() >= 0.75 and half.max() <= 1.5 and half.min() < 0.8 and half.max() > 1.45
    sampler.set_disturbance(1.0)
    np.testing.assert_array_equal(sampled_speed_scales(sampler), 1.0)


def test_the_env_narrows_goal_speeds_with_its_curriculum(cfg):
    from twist_lmo.curriculum import MAX_LEVEL
    from twist_lmo.env import LmoEnv

    cfg["env"]["commands"]["sampler"].update(speed_scale=[0.5, 2.0], final_speed_scale=[0.9, 1.1])
    env = LmoEnv(cfg, num_envs=2, seed=0)
    assert env.commands.speed_range == (0.5, 2.0)  # the curriculum starts undisturbed
    env.set_curriculum_level(MAX_LEVEL)
    assert env.commands.speed_range == pytest.approx((0.9, 1.1))


def test_without_a_final_range_the_goal_speeds_keep_one_range(cfg, spec):
    cfg["env"]["commands"]["sampler"]["final_speed_scale"] = None
    sampler = CommandSampler(cfg, spec, 4, np.random.default_rng(0))
    sampler.set_disturbance(1.0)
    assert sampler.speed_range == tuple(cfg["env"]["commands"]["sampler"]["speed_scale"])
    del cfg["env"]["commands"]["sampler"]["final_speed_scale"]  # a run saved before the key existed
    assert CommandSampler(cfg, spec, 4, np.random.default_rng(0)).final_speed_range == sampler.initial_speed_range


def test_sampler_refuses_a_malformed_final_speed_range(cfg, spec):
    from twist_lmo.config import ConfigError

    cfg["env"]["commands"]["sampler"]["final_speed_scale"] = [1.2, 0.8]
    with pytest.raises(ConfigError, match="final_speed_scale"):
        CommandSampler(cfg, spec, 4, np.random.default_rng(0))


def test_heading_goal_integrates_the_yaw_rate_and_stays_on_its_leash(spec):
    from twist_lmo.commands import advance_heading_goal

    goal, yaw = np.zeros(2), np.zeros(2)
    for _ in range(10):  # robot 0 turns with the reference, robot 1 stays put
        goal, err = advance_heading_goal(goal, yaw, np.full(2, 0.3), spec)
        yaw = yaw + np.array([0.3 * spec.dt, 0.0])
    assert err[1] == pytest.approx(10 * 0.3 * spec.dt)
    for _ in range(200):
        goal, err = advance_heading_goal(goal, yaw, np.full(2, 0.3), spec)
        yaw = yaw + np.array([0.3 * spec.dt, 0.0])
    assert err[1] == pytest.approx(spec.goal_leash[1])  # the lagging robot's goal leads by the leash only
    assert abs(err[0]) < 1e-9 + 0.3 * spec.dt
    _, err = advance_heading_goal(np.array([3.1]), np.array([-3.1]), np.zeros(1), spec)
    assert err[0] == pytest.approx(6.2 - 2 * np.pi)  # across the +-pi seam: the short way round


def test_position_goal_follows_the_heading_goal_and_is_leashed(spec):
    from twist_lmo.commands import advance_position_goal

    goal, xy = np.zeros((1, 2)), np.zeros((1, 2))
    goal, err = advance_position_goal(goal, xy, np.array([np.pi / 2]), np.array([[0.3, 0.0]]), np.array([[1.0, 0, 0, 0.78]]), spec)
    np.testing.assert_allclose(err, [[0.0, 0.3 * spec.dt]], atol=1e-12)  # forward at heading 90 deg is +y
    for _ in range(500):
        goal, err = advance_position_goal(goal, xy, np.zeros(1), np.array([[0.3, 0.0]]), np.array([[1.0, 0, 0, 0.78]]), spec)
    assert np.linalg.norm(err) == pytest.approx(spec.goal_leash[0])


@pytest.mark.parametrize("stop_goal", ["braking", "lead"])
def test_a_stop_caps_the_lead_at_the_braking_distance_or_keeps_it(spec, stop_goal):
    """A robot that lags 0.4 m behind its goal as the flag drops: with "braking" the goal then leads by the
    distance the reference has left to brake, on that axis only; with "lead" it keeps the lag to walk off."""
    import dataclasses

    from twist_lmo.commands import advance_position_goal

    spec = dataclasses.replace(spec, stop_goal=stop_goal)
    heading = np.array([np.pi / 2])  # forward is world +y
    goal, xy = np.array([[-0.1, 0.4]]), np.zeros((1, 2))  # 0.4 m ahead, 0.1 m to the right (heading frame)
    stop = np.array([[0.0, 0.0, 0.0, 0.78]])
    ref = np.array([[0.3, 0.0]])  # the reference still brakes forward
    goal, err = advance_position_goal(goal, xy, heading, ref, stop, spec)
    braking = 0.3**2 / (2 * spec.accel[0])
    local = [[braking, 0.1]] if stop_goal == "braking" else [[0.4 + 0.3 * spec.dt, 0.1]]
    np.testing.assert_allclose(rotate_planar(err, -heading), local, atol=1e-12)
    moving = np.array([[1.0, 0.0, 0.0, 0.78]])  # the flag still set: the lead stays whatever the rule
    _, err = advance_position_goal(np.array([[-0.1, 0.4]]), xy, heading, ref, moving, spec)
    np.testing.assert_allclose(rotate_planar(err, -heading), [[0.4 + 0.3 * spec.dt, 0.1]], atol=1e-12)
    _, err = advance_position_goal(np.array([[0.0, -0.2]]), xy, heading, ref, stop, spec)  # past the goal: not moved
    np.testing.assert_allclose(rotate_planar(err, -heading), [[-0.2 + 0.3 * spec.dt, 0.0]], atol=1e-12)
    _, err = advance_position_goal(np.array([[-0.1, 0.4]]), xy, heading, np.zeros((1, 2)), stop, spec)  # at rest
    np.testing.assert_allclose(rotate_planar(err, -heading), [[0.4, 0.1]], atol=1e-12)


def test_spec_refuses_an_unknown_stop_goal(cfg):
    from twist_lmo.config import ConfigError

    cfg["env"]["commands"]["stop_goal"] = "halt"
    with pytest.raises(ConfigError, match="env.commands.stop_goal"):
        CommandSpec.from_cfg(cfg, 0.02)
