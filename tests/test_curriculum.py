"""The tracking-gated curriculum: ratios, promote/demote/hold, assist then disturbance, the assist torque on the
real model, config errors."""

import numpy as np
import pytest

from twist_lmo.config import ConfigError, load_config
from twist_lmo.curriculum import MAX_LEVEL, Curriculum, squat_height_errors, tracking_ratios, upright_assist_torque
from twist_lmo.eval import evaluation_config
from twist_lmo.env import LmoEnv


class FakeState:  # only the fields the curriculum reads
    def __init__(self, reference, lin_vel, yaw_rate, fell=False, command=None, height=0.78):
        self.reference = np.asarray(reference, float)
        n = len(self.reference)
        self.terminated = np.full(n, fell)
        self.base_lin_vel = np.asarray(lin_vel, float)
        self.base_ang_vel = np.zeros((n, 3))
        self.base_ang_vel[:, 2] = yaw_rate
        self.command = np.tile([1.0, 0, 0, 0.78], (n, 1)) if command is None else np.asarray(command, float)
        self.moving = np.any(self.command[:, :3] != 0, axis=1) | np.any(self.reference[:, :3] != 0, axis=1)
        self.base_pos = np.zeros((n, 3))
        self.base_pos[:, 2] = height


def curriculum(**kw):
    cfg = load_config("env")
    cfg["env"]["curriculum"].update(kw)
    return Curriculum(cfg, episode_steps=10)


def test_tracking_ratio_is_the_realised_share_along_the_command():
    s = FakeState(
        reference=[[0.3, 0, 0, 0.78], [0, -0.3, 0, 0.78], [0.3, 0, 0, 0.78], [0.05, 0, 0.3, 0.78]],
        lin_vel=[[0.15, 0.1, 0], [0, -0.3, 0], [-0.3, 0, 0], [0, 0, 0]],
        yaw_rate=[0, 0, 0, 0.15],
    )
    lin, yaw = tracking_ratios(s)
    np.testing.assert_allclose(lin[:3], [0.5, 1.0, -1.0])  # sideways drift does not count; the wrong way is negative
    assert np.isnan(lin[3])  # a 0.05 m/s ramp is not yet a command
    assert np.isnan(yaw[:3]).all()
    np.testing.assert_allclose(yaw[3], 0.5)


def test_squat_error_is_measured_only_where_the_squat_bottom_is_held():
    bottom = 0.62
    held = [0, 0, 0, bottom]
    s = FakeState(
        reference=[held, held, held, [0, 0, 0, 0.70], [0.3, 0, 0, bottom]],  # 4: still descending; 5: walking low
        lin_vel=np.zeros((5, 3)), yaw_rate=0.0,
        command=[held, held, [0, 0, 0, 0.70], held, [1, 0, 0, bottom]],  # 3: told a half squat
        height=[0.66, 0.60, 0.70, 0.75, 0.62],
    )
    err = squat_height_errors(s, bottom)
    np.testing.assert_allclose(err[:2], [0.04, 0.02])
    assert np.isnan(err[2:]).all()
    c = curriculum()
    assert np.isnan(c.stats()["squat_height_error"])
    c.observe(s)
    c.observe(FakeState([held], [[0, 0, 0]], 0.0, fell=True, command=[held], height=0.30))  # a fall is not a squat
    c.update()
    assert c.stats()["squat_height_error"] == pytest.approx(0.03)
    c.update()  # a window without a held squat measures none
    assert np.isnan(c.squat_error)


def test_level_moves_up_on_tracking_down_on_failure_and_holds_between():
    c = curriculum(start=0.5, promote=0.6, demote=0.4, step=0.1, max_falls=0.5)
    on_target = FakeState([[0.3, 0, 0.3, 0.78]], [[0.3, 0, 0]], [0.3])
    idle = FakeState([[0.3, 0, 0.3, 0.78]], [[0.0, 0, 0]], [0.0])
    half = FakeState([[0.3, 0, 0.3, 0.78]], [[0.15, 0, 0]], [0.15])
    for s, expected in ((on_target, 0.6), (on_target, 0.7), (idle, 0.6), (half, 0.6)):
        for _ in range(3):
            c.observe(s)
        assert c.update() == pytest.approx(expected)
    assert c.update() == pytest.approx(0.6)  # nothing commanded in the window: hold
    assert np.isnan(c.stats()["tracking_lin"])
    falling = FakeState([[0.3, 0, 0.3, 0.78]], [[0.3, 0, 0]], [0.3], fell=True)
    for _ in range(3):
        c.observe(falling)  # on target, but falling: 10 falls per 10-step episode
    assert c.update() == pytest.approx(0.5) and c.fall_rate == pytest.approx(10.0)


def test_assist_is_withdrawn_by_its_deadline_whatever_the_tracking():
    c = curriculum(start=0.0, step=0.02, assist_until=0.5)
    assert c.update(progress=0.25) == pytest.approx(0.5)  # nothing tracked: the floor alone moves it
    assert c.update(progress=0.5) == pytest.approx(1.0) and c.assist == 0.0


def test_disturbance_is_full_by_its_deadline_whatever_the_falls():
    c = curriculum(start=0.0, step=0.02, assist_until=0.4, disturb_until=0.8)
    falling = FakeState([[0.3, 0, 0.3, 0.78]], [[0.0, 0, 0]], [0.0], fell=True)
    for progress, level in ((0.4, 1.0), (0.6, 1.5), (0.8, 2.0), (1.0, 2.0)):
        c.observe(falling)  # failing every check: only the floor moves the level
        assert c.update(progress=progress) == pytest.approx(level)
    assert c.disturbance == 1.0
    no_deadline = curriculum(start=0.0, assist_until=0.4, disturb_until=None)
    assert no_deadline.update(progress=1.0) == pytest.approx(1.0)


def test_level_stays_within_bounds_and_splits_into_assist_then_disturbance():
    c = curriculum(start=1.95, step=0.1)
    c.observe(FakeState([[0.3, 0, 0.3, 0.78]], [[0.3, 0, 0]], [0.3]))
    assert c.update() == MAX_LEVEL
    for level, assist, disturbance in ((0.0, 1.0, 0.0), (0.25, 0.75, 0.0), (1.0, 0.0, 0.0), (1.5, 0.0, 0.5), (2.0, 0.0, 1.0)):
        c.level = level
        assert (c.assist, c.disturbance) == (pytest.approx(assist), pytest.approx(disturbance))


@pytest.mark.parametrize(
    "change, message",
    [({"promote": 0.3, "demote": 0.5}, "demote"), ({"step": 2.0}, "step"), ({"start": 2.5}, "start"),
     ({"assist_until": 0.5, "disturb_until": 0.4}, "disturb_until"), ({"calm_share": 1.0}, "calm_share")],
)
def test_bad_curriculum_config_names_the_key(change, message):
    with pytest.raises(ConfigError, match=message):
        curriculum(**change)


def test_env_scales_disturbance_with_the_level():
    cfg = load_config("env", ["env.threads=1", "env.upper_body.clip_p=0", "env.curriculum.calm_share=0"])
    env = LmoEnv(cfg, num_envs=4, seed=0)
    assert env.assist == 1.0 and env.disturbance == 0.0 and env.upper_body.amplitude == 0.0
    env.set_curriculum_level(MAX_LEVEL)
    assert env.assist == 0.0 and env.upper_body.amplitude == cfg["env"]["upper_body"]["amplitude"][1]  # the range's end
    env.reset()
    assert np.all(env.upper_body.pose_to != 0.0)  # random poses drawn at full amplitude


def test_calm_envs_are_never_disturbed():
    cfg = load_config("env", ["env.threads=1", "env.curriculum.calm_share=0.5", "env.push.force_n=150",
                              "env.push.interval_s=[0.02,0.04]", "env.randomization.payloads.probability=1.0"])
    env = LmoEnv(cfg, num_envs=4, seed=0)
    env.set_curriculum_level(MAX_LEVEL)
    env.reset()
    calm, disturbed = np.arange(2), np.arange(2, 4)
    payload = env.events.context["payload"]
    assert np.all(payload[calm] == 0.0) and np.all(np.abs(payload[disturbed]).sum(axis=1) > 0.0)
    arms = env.upper_body.default
    for _ in range(10):
        env.step(np.zeros((4, 12)))
        np.testing.assert_array_equal(env.upper_body.targets[calm], np.broadcast_to(arms, (2, 11)))
    assert np.all(env.push_wrench[calm] == 0.0) and np.all(np.abs(env.push_wrench[disturbed]).sum(axis=1) > 0.0)
    assert np.any(env.upper_body.targets[disturbed] != arms)


def test_assist_torque_rights_a_tilted_pelvis():
    tilt = 0.2  # rad about x: the pelvis z axis leans toward -y
    c, s = np.cos(tilt), np.sin(tilt)
    rot = np.array([[[1, 0, 0], [0, c, -s], [0, s, c]]], float)
    tau = upright_assist_torque(rot, np.zeros((1, 3)), 300.0, 30.0)
    np.testing.assert_allclose(tau[0], [-300.0 * s, 0, 0], atol=1e-9)  # back about -x, nothing about z
    damp = upright_assist_torque(np.eye(3)[None], np.array([[1.0, 0.0, 2.0]]), 300.0, 30.0)
    np.testing.assert_allclose(damp[0], [-30.0, 0, 0])  # roll rate damped, yaw rate left alone


def test_assist_lets_the_gait_prior_step_without_a_fall_in_the_real_model():
    def falls_while_stepping(level):
        cfg = evaluation_config(load_config("env", ["env.threads=1", "env.observation_noise=false"]), 4, 10.0)
        env = LmoEnv(cfg, seed=0, threads=1)
        env.set_curriculum_level(level)
        env.reset()
        walk = np.tile([1.0, 0.0, 0.0, 0.78], (4, 1))
        fell = np.zeros(4, bool)
        for _ in range(200):  # 4 s of the open-loop gait prior (zero policy action)
            env.commands.set_external(np.arange(4), walk)
            _, _, dones, extras = env.step(np.zeros((4, 12)))
            fell |= dones & ~extras["time_outs"]
        return fell.mean()

    assert falls_while_stepping(MAX_LEVEL) == 1.0  # unassisted, lifting a foot without balancing topples the robot
    assert falls_while_stepping(0.0) == 0.0  # held upright, it steps


def test_the_env_boosts_the_squat_share_from_its_own_squat_on_the_real_model():
    """Robots held at the squat's bottom with zero actions: the iteration's measured height error (the real model's
    pelvis against the reference) sets the sampler's squat boost, and progress.csv's figures carry both."""
    over = ["env.threads=1", "env.upper_body.enabled=false",
            "env.commands.sampler.squat_boost={tolerance: 0.001, max_factor: 50}"]  # (off in the default)
    env = LmoEnv(load_config("env", over), num_envs=4)
    spec = env.command_spec
    env.commands.set_external(np.arange(4), np.array([[0.0, 0.0, 0.0, spec.height_range[0]]] * 4))
    heights = []
    for step in range(100):  # 2 s: the descent takes (0.78 - 0.62) / 0.15 = 1.07 s
        reference = env.state.reference[:, 3].copy()  # the step's own (env.state then holds the next step's)
        env.step(np.zeros((4, 12)))
        if reference[0] <= spec.height_range[0] + 0.005:
            heights.append(reference - env.state.base_pos[:, 2])
    env.update_curriculum(0.0)
    expected = np.mean(np.abs(np.concatenate(heights)))
    stats = env.training_stats()
    assert stats["squat_height_error"] == pytest.approx(expected, rel=1e-6) and expected > 0.001
    assert env.commands.squat_factor == stats["squat_boost"] == pytest.approx(min(expected / 0.001, 50.0))
