"""The batched LMO env on the real model: determinism, partial resets, schema, terminations, time-outs."""

import inspect

import numpy as np
import pytest

from twist_lmo.config import ConfigError, load_config
from twist_lmo.env import LmoEnv
from twist_lmo.mdp import observations as obs_terms
from twist_lmo.schema import ObsSchema, SchemaMismatch


def rollout(env, steps, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        obs, rew, done, _ = env.step(rng.uniform(-0.5, 0.5, (env.num_envs, env.num_actions)))
        out.append((obs["policy"].copy(), obs["privileged"].copy(), rew.copy(), done.copy()))
    return out


def test_deterministic_under_seed(cfg):
    a = rollout(LmoEnv(cfg, num_envs=6, seed=3), 40)
    b = rollout(LmoEnv(cfg, num_envs=6, seed=3), 40)
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    c = rollout(LmoEnv(cfg, num_envs=6, seed=4), 40)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_resetting_some_envs_leaves_the_others_bit_identical():
    cfg = load_config("env", ["env.threads=1", "env.observation_noise=false", "env.push.enabled=false"])
    env_a, env_b = LmoEnv(cfg, num_envs=4, seed=0), LmoEnv(cfg, num_envs=4, seed=0)
    ids, others = np.arange(4), np.array([1, 3])
    u = np.array([[1.0, 0.0, 0.0, 0.78]] * 4)
    for env in (env_a, env_b):  # fixed commands and upper body: no random draws after this point for envs 1, 3
        env.commands.set_external(ids, u)
        env.upper_body.set_external(ids, np.zeros((4, 11)))
    actions = np.full((4, 12), 0.1)
    for _ in range(10):
        env_a.step(actions)
        env_b.step(actions)
    buffers = ("history", "frame_lag", "action_history", "reference", "gait_phase", "episode_length_buf", "feet_air_time")
    before = {k: getattr(env_b, k)[others].copy() for k in buffers}
    qpos_before, qvel_before = env_b.batch.bind("qpos")[others].copy(), env_b.batch.bind("qvel")[others].copy()
    env_b.reset(np.array([0, 2]))
    env_b.commands.set_external(np.array([0, 2]), u[:2])
    np.testing.assert_array_equal(env_b.batch.bind("qpos")[others], qpos_before)
    np.testing.assert_array_equal(env_b.batch.bind("qvel")[others], qvel_before)
    for k in buffers:
        np.testing.assert_array_equal(getattr(env_b, k)[others], before[k], err_msg=k)
    for _ in range(10):
        oa, *_ = env_a.step(actions)
        ob, *_ = env_b.step(actions)
    np.testing.assert_array_equal(env_a.batch.bind("qpos")[others], env_b.batch.bind("qpos")[others])
    np.testing.assert_array_equal(oa["policy"][others], ob["policy"][others])
    np.testing.assert_array_equal(oa["privileged"][others], ob["privileged"][others])


def test_a_row_seeded_env_runs_the_same_whatever_its_batch_mates():
    """Evaluation seeds each row: a scenario's run must not depend on which other scenarios share the batch."""
    cfg = load_config("env", ["env.threads=1", "env.push.enabled=false"])
    for term in cfg["env"]["randomization"].values():
        term["enabled"] = False
    runs = []
    for seeds in ([5, 7, 9], [9, 11]):
        env = LmoEnv(cfg, num_envs=len(seeds), seed=len(seeds), row_seeds=seeds)
        ids = np.arange(len(seeds))
        env.commands.set_external(ids, np.array([[1.0, 0.0, 0.0, 0.78]] * len(seeds)))
        env.upper_body.set_external(ids, np.zeros((len(seeds), 11)))
        frames = [env.reset()["policy"][seeds.index(9)].copy()]
        for _ in range(15):
            frames.append(env.step(np.full((len(seeds), 12), 0.1))[0]["policy"][seeds.index(9)].copy())
        runs.append(np.array(frames))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0][1:] - runs[0][:-1]).max() > 0  # the noise is on: something to compare
    with pytest.raises(ValueError, match="row_seeds has 2 seeds for 3 envs"):
        LmoEnv(cfg, num_envs=3, row_seeds=[1, 2])


def test_a_batch_mates_reset_keeps_the_step_events_of_the_others():
    """Touchdowns, contacts, air time and finite differences of a step survive the re-read after another env's reset
    (evaluation counts touchdowns from them, and a row must not depend on its batch mates)."""
    from twist_lmo.env import STEP_EVENT_FIELDS

    cfg = load_config("env", ["env.threads=1", "env.push.enabled=false"])
    for term in cfg["env"]["randomization"].values():
        term["enabled"] = False
    envs = [LmoEnv(cfg, num_envs=2, seed=0, row_seeds=[5, 7]) for _ in range(2)]
    for env in envs:
        env.commands.set_external(np.arange(2), np.array([[1.0, 0.0, 0.0, 0.78]] * 2))
        env.upper_body.set_external(np.arange(2), np.zeros((2, 11)))
    quiet, reset = envs
    moved = 0
    for k in range(40):
        if k % 10 == 9:  # env 0 of one batch times out on the next step
            reset.episode_length_buf[0] = reset.max_episode_length - 1
        _, _, dones_q, _ = quiet.step(np.full((2, 12), 0.1))
        _, _, dones_r, _ = reset.step(np.full((2, 12), 0.1))
        assert not dones_q[1] and not dones_r[1]
        if dones_r[0]:
            moved += int(np.abs(quiet.state.foot_vel[1]).max() > 0)
        for name in STEP_EVENT_FIELDS:
            np.testing.assert_array_equal(getattr(reset.state, name)[1], getattr(quiet.state, name)[1], err_msg=f"tick {k}: {name}")
    assert moved == 4  # at every reset of its batch mate env 1 was stepping: something to keep


def test_a_term_without_its_parameters_uses_the_functions_defaults():
    """An action delay switched on without ``steps`` draws from the function's default range, and the env's delay
    buffer is sized from that same default (not from one of its own)."""
    from twist_lmo.mdp import events

    cfg = load_config("env", ["env.threads=1", "env.randomization.action_delay={enabled: true}"])
    env = LmoEnv(cfg, num_envs=64, seed=0)
    default_steps = inspect.signature(events.action_delay).parameters["steps"].default
    assert env.max_delay == default_steps[1] and env.events.context["action_delay"].max() == default_steps[1]
    env.step(np.zeros((64, 12)))


def test_reset_state_is_the_default_pose(cfg):
    env = LmoEnv(load_config("env", ["env.threads=1", "env.init_joint_noise=0"]), num_envs=3)
    np.testing.assert_allclose(env.state.joint_pos, np.tile(env.robot.default_joint_pos, (3, 1)))
    assert np.all(env.episode_length_buf == 0)


def test_the_centre_of_mass_follows_randomised_masses_and_payloads():
    """The env's CoM is the robot's true one when its links are 20 % heavier and it carries payloads (MuJoCo's
    subtree_com divides by the subtree mass that mj_setConst derives: a stale one puts it 20 % too high here)."""
    cfg = load_config("env", ["env.threads=1", "env.randomization.link_masses.scale=[1.2,1.2]",
                              "env.randomization.payloads.probability=1.0", "env.randomization.payloads.hand_kg=[1.0,1.0]",
                              "env.randomization.payloads.torso_kg=[3.0,3.0]"])
    env = LmoEnv(cfg, num_envs=2, seed=0)
    env.set_curriculum_level(2.0)  # full payloads
    env.reset()
    mass, xipos = env.batch.expanded("body_mass"), env.batch.bind("xipos")
    robot = mass[0] > 0
    true = np.einsum("nb,nbk->nk", mass[:, robot], xipos[:, robot]) / mass[:, robot].sum(axis=1, keepdims=True)
    assert mass[0, robot].sum() > 1.2 * env.robot.model.body_mass.sum()  # the heavier robot with its payloads
    np.testing.assert_allclose(env.state.com, true, atol=1e-9)
    env.set_payload(np.array([1]), np.zeros((1, 3)))  # a payload changed mid-episode (evaluation) is followed too
    env.batch.forward()
    true1 = (mass[1, robot, None] * xipos[1, robot]).sum(axis=0) / mass[1, robot].sum()
    np.testing.assert_allclose(env.batch.bind("subtree_com")[1, env.robot.pelvis_body_id], true1, atol=1e-9)


def test_the_com_velocity_is_the_whole_body_momentum_in_the_heading_frame():
    """A robot in the air keeps its horizontal momentum whatever its joints do: set moving at (0.4, -0.3) m/s, world,
    and turned 90 degrees, its CoM velocity reads about (-0.3, -0.4) in the heading frame (forward is world +y)."""
    env = LmoEnv(load_config("env", ["env.threads=1", "env.push.enabled=false", "env.upper_body.enabled=false"]), num_envs=1)
    qpos, qvel = env.batch.bind("qpos"), env.batch.bind("qvel")
    qpos[0, 2] += 1.0
    qpos[0, 3:7] = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
    qvel[0, :] = 0.0
    qvel[0, 0:2] = [0.4, -0.3]
    for _ in range(2):  # the first step's difference starts from the CoM at reset, before it was lifted
        env.step(np.zeros((1, 12)))
    yaw = env.state.yaw[0]  # 90 degrees, give or take what the joints' motion turned the base in the air
    assert abs(yaw - np.pi / 2) < 0.02
    expected = [0.4 * np.cos(yaw) - 0.3 * np.sin(yaw), -0.4 * np.sin(yaw) - 0.3 * np.cos(yaw)]  # about (-0.3, -0.4)
    np.testing.assert_allclose(obs_terms.TERMS["com_lin_vel"][0](env.state)[0], expected, atol=5e-4)
    offset = obs_terms.TERMS["com_offset"][0](env.state)
    feet_mid = env.state.foot_pos[0, :, :2].mean(axis=0)
    np.testing.assert_allclose(offset[0], [env.state.com[0, 1] - feet_mid[1], -(env.state.com[0, 0] - feet_mid[0])], atol=1e-3)


@pytest.mark.parametrize("history", [0, 5])
def test_schema_sizes_and_history_order(history):
    cfg = load_config("env", ["env.threads=1", f"env.short_history_length={history}", "env.observation_noise=false",
                              "env.randomization.sensor_lag.enabled=false"])
    env = LmoEnv(cfg, num_envs=2)
    pol = env.schema["policy"]
    assert pol.frame_size == 4 + 4 + 1 + 2 + 3 + 3 + 23 + 23 + 12
    obs = env.reset()
    assert obs["policy"].shape == (2, pol.frame_size * (history + 1))
    assert obs["privileged"].shape == (2, env.schema["privileged"].size)
    frames = []
    for _ in range(history + 2):
        obs, *_ = env.step(np.zeros((2, 12)))
        frames.append(np.clip(env.raw_frame(env.state) * pol.vector("scale"), -pol.vector("clip"), pol.vector("clip")))
    stacked = obs["policy"].reshape(2, history + 1, pol.frame_size)
    np.testing.assert_allclose(stacked[:, -1], frames[-1])  # newest last
    if history:
        np.testing.assert_allclose(stacked[:, 0], frames[-1 - history])  # oldest first
    assert "command" in env.schema.format() and "privileged" in env.schema.format()


def test_schema_round_trip_and_mismatch_names_the_term(cfg):
    env = LmoEnv(cfg, num_envs=1)
    again = ObsSchema.from_dict(env.schema.to_dict())
    env.schema.check_compatible(again)
    other = LmoEnv(load_config("env", ["env.threads=1", "env.observations.policy.gait_clock=null"]), num_envs=1)
    del other.cfg["env"]["observations"]["policy"]["gait_clock"]
    from twist_lmo.env import build_schema

    smaller = build_schema(other.cfg, other.robot)
    with pytest.raises(SchemaMismatch, match="'gait_clock'|term 2"):
        env.schema.check_compatible(smaller)
    rescaled = LmoEnv(load_config("env", ["env.threads=1", "env.observations.policy.joint_vel.scale=0.1"]), num_envs=1)
    with pytest.raises(SchemaMismatch, match="term 'joint_vel' has scale 0.1, expected 0.05"):
        env.schema.check_compatible(rescaled.schema)
    noisier = LmoEnv(load_config("env", ["env.threads=1", "env.observations.policy.joint_vel.noise=3.0"]), num_envs=1)
    env.schema.check_compatible(noisier.schema)  # noise is the measuring side's own


def test_falling_robot_terminates():
    cfg = load_config("env", ["env.threads=1", "env.push.enabled=false"])
    env = LmoEnv(cfg, num_envs=2)
    qvel = env.batch.bind("qvel")
    qvel[:, 3] = 8.0  # a hard roll kick
    qvel[:, 1] = 2.0  # and a sideways shove
    done_seen = np.zeros(2, bool)
    for _ in range(100):
        _, _, done, extras = env.step(np.zeros((2, 12)))
        assert not np.any(extras["time_outs"] & ~done)  # time_outs only ever flags done envs
        done_seen |= done & ~extras["time_outs"]
        if done_seen.all():
            break
    assert done_seen.all()


def test_torso_pushes_are_held_for_their_duration_and_scaled_by_the_disturbance():
    over = ["env.threads=1", "env.push.max_velocity=0", "env.push.force_n=150", "env.push.torque_nm=30", "env.push.interval_s=[0.02,0.02]",
            "env.push.duration_s=0.06", "env.curriculum.calm_share=0"]
    env = LmoEnv(load_config("env", over), num_envs=64)
    env.set_curriculum_level(2.0)  # full disturbance, no assist
    torso = env.robot.torso_body_id
    xfrc = env.batch.bind("xfrc_applied")
    env.step(np.zeros((64, 12)))
    w = xfrc[:, torso].copy()
    f = np.hypot(w[:, 0], w[:, 1])
    assert np.all((f >= 75 - 1e-9) & (f <= 150 + 1e-9)) and np.all(np.abs(w[:, 5]) <= 30) and np.all(w[:, 2:5] == 0)
    assert np.all(env.state.push_age == 0.0)
    env.push_timer[:] = 10.0  # no new push: this one is held for 0.06 s (3 control steps), then released
    for _ in range(2):
        env.step(np.zeros((64, 12)))
        assert np.array_equal(xfrc[:, torso], w)
    env.step(np.zeros((64, 12)))
    assert not xfrc[:, torso].any() and np.allclose(env.state.push_age, 3 * env.dt)
    env.set_curriculum_level(1.0)  # no disturbance yet: the same pushes are zero, and no push for the rewards
    env.push_timer[:] = 0.0
    env.step(np.zeros((64, 12)))
    assert not xfrc[:, torso, :3].any() and np.allclose(env.state.push_age, 4 * env.dt)


PUSH_EVERY_STEP = ["env.threads=1", "env.push.force_n=150", "env.push.interval_s=[0.02,0.02]", "env.curriculum.calm_share=0"]


def first_torso_wrench(over: list[str], level: float, num_envs: int, walking: int = 0) -> tuple[LmoEnv, np.ndarray]:
    """One control step at a curriculum ``level``, the first ``walking`` robots told to walk forward, the others to
    stand: the env and the (num_envs, 6) torso wrench the push put on."""
    env = LmoEnv(load_config("env", PUSH_EVERY_STEP + over), num_envs=num_envs)
    env.set_curriculum_level(level)
    stand = env.command_spec.stand_height
    u = np.array([[1.0, 0.0, 0.0, stand]] * walking + [[0.0, 0.0, 0.0, stand]] * (num_envs - walking))
    env.commands.set_external(np.arange(num_envs), u)
    env.step(np.zeros((num_envs, 12)))
    return env, env.batch.bind("xfrc_applied")[:, env.robot.torso_body_id].copy()


def test_robots_told_to_move_get_the_wrench_moving_share_and_all_are_kicked():
    """wrench_at_rest_only: none of the torso wrench while moving; wrench_moving_share 0.5: half."""
    kicks = ["env.push.max_velocity=0.5", "env.push.torque_nm=30"]
    env, w = first_torso_wrench(kicks + ["env.push.wrench_at_rest_only=true"], 2.0, 8, walking=4)
    assert not w[:4].any() and np.all(np.hypot(w[4:, 0], w[4:, 1]) >= 75 - 1e-9)
    assert np.all(env.state.push_age == 0.0)  # the walking robots were kicked all the same
    _, w = first_torso_wrench(kicks + ["env.push.wrench_moving_share=0.5"], 2.0, 8, walking=4)
    force = np.hypot(w[:, 0], w[:, 1])
    assert np.all((force[:4] >= 37.5 - 1e-9) & (force[:4] <= 75 + 1e-9)) and np.all(force[4:] >= 75 - 1e-9)
    with pytest.raises(ConfigError, match="'env.push.wrench_at_rest_only' .* contradict each other"):
        LmoEnv(load_config("env", ["env.push.wrench_at_rest_only=true", "env.push.wrench_moving_share=0.5"]), num_envs=2)


def test_with_wrench_replaces_kick_only_the_robots_the_wrench_misses_are_kicked():
    """wrench_at_rest_only + wrench_replaces_kick: the standing robots get the torso force and no kick, the walking
    ones the kick and no force; without it the standing robots get both."""
    over = ["env.push.max_velocity=0.5", "env.push.wrench_at_rest_only=true"]
    for replaces in (True, False):
        env = LmoEnv(load_config("env", PUSH_EVERY_STEP + over + [f"env.push.wrench_replaces_kick={str(replaces).lower()}"]),
                     num_envs=8)
        env.set_curriculum_level(2.0)
        stand = env.command_spec.stand_height
        env.commands.set_external(np.arange(8), np.array([[1.0, 0, 0, stand]] * 4 + [[0.0, 0, 0, stand]] * 4))
        env.push_timer[:] = 0.0
        before = env._qvel[:, :2].copy()
        env._apply_pushes()
        kick = np.abs(env._qvel[:, :2] - before).max(axis=1)
        force = np.hypot(env.push_wrench[:, 0], env.push_wrench[:, 1])
        assert np.all(kick[:4] > 0) and not force[:4].any() and np.all(force[4:] >= 75 - 1e-9)
        assert np.all(kick[4:] == 0) if replaces else np.all(kick[4:] > 0)
    with pytest.raises(ConfigError, match="'env.push.wrench_replaces_kick' must be true or false"):
        LmoEnv(load_config("env", ["env.push.wrench_replaces_kick=1"]), num_envs=2)


def test_an_angular_kick_adds_bounded_roll_and_pitch_rates_where_the_velocity_kick_lands():
    over = ["env.push.max_velocity=0.5", "env.push.force_n=0", "env.push.max_angular_velocity=0.8"]
    env = LmoEnv(load_config("env", PUSH_EVERY_STEP + over), num_envs=16)
    env.set_curriculum_level(1.5)  # disturbance 0.5: rates up to 0.4 rad/s
    env.push_timer[:] = 0.0
    before = env._qvel.copy()
    env._apply_pushes()
    spin = env._qvel[:, 3:6] - before[:, 3:6]
    assert np.all(np.abs(spin[:, :2]) <= 0.4 + 1e-12) and np.abs(spin[:, :2]).max() > 0.1 and not spin[:, 2].any()
    assert np.array_equal(env._qvel[:, 6:], before[:, 6:])  # the joints' own velocities are left as they were
    with pytest.raises(ConfigError, match="'env.push.max_angular_velocity' must be >= 0"):
        LmoEnv(load_config("env", ["env.push.max_angular_velocity=-1"]), num_envs=2)
    with pytest.raises(ConfigError, match="rides on the velocity kick"):
        LmoEnv(load_config("env", ["env.push.max_angular_velocity=0.5", "env.push.max_velocity=0"]), num_envs=2)


def test_the_torso_wrench_reaches_full_strength_at_wrench_full_at():
    over = ["env.push.max_velocity=0", "env.push.torque_nm=0"]
    forces = {}
    for full_at in (1.0, 0.5):
        _, w = first_torso_wrench(over + [f"env.push.wrench_full_at={full_at}"], 1.5, 16)  # disturbance 0.5
        forces[full_at] = np.hypot(w[:, 0], w[:, 1])
    assert np.all(forces[1.0] <= 75 + 1e-9) and np.all(forces[0.5] >= 75 - 1e-9)
    with pytest.raises(ConfigError, match="env.push.wrench_full_at"):
        LmoEnv(load_config("env", PUSH_EVERY_STEP + over + ["env.push.wrench_full_at=0"]), num_envs=2)


def test_upper_body_speed_is_how_far_its_targets_moved_in_a_control_step():
    """What ``touchdowns_at_rest`` reads to leave steps free while the arms are told to move."""
    env = LmoEnv(load_config("env", ["env.threads=1", "env.push.enabled=false"]), num_envs=2)
    env.upper_body.set_external(np.arange(2), np.zeros((2, 11)))
    env.step(np.zeros((2, 12)))
    reach = np.zeros((2, 11))
    reach[0, 3] = -0.3  # left shoulder pitch, well inside its range
    env.upper_body.set_external(np.arange(2), reach)
    env.step(np.zeros((2, 12)))
    assert np.allclose(env.state.upper_body_speed, [0.3 / env.dt, 0.0])
    env.step(np.zeros((2, 12)))
    assert np.all(env.state.upper_body_speed == 0.0)


def test_time_out_is_reported_as_truncation():
    cfg = load_config("env", ["env.threads=1", "env.episode_length_s=0.2", "env.push.enabled=false"])
    env = LmoEnv(cfg, num_envs=3)
    for _ in range(9):
        _, _, done, extras = env.step(np.zeros((3, 12)))
        assert not done.any()
    _, _, done, extras = env.step(np.zeros((3, 12)))
    assert done.all() and extras["time_outs"].all()
    assert np.all(env.episode_length_buf == 0)


def test_schema_check_names_a_term_with_the_wrong_shape(cfg, monkeypatch):
    env = LmoEnv(cfg, num_envs=2)
    from twist_lmo.mdp import observations

    fn, size = observations.TERMS["base_ang_vel"]
    monkeypatch.setitem(observations.TERMS, "base_ang_vel", (lambda s: fn(s)[:, :2], size))
    with pytest.raises(SchemaMismatch, match="base_ang_vel"):
        env.check_schema()


def test_the_mean_velocity_error_is_the_last_gait_periods_displacement_against_the_integrated_reference():
    """Two robots of the real model, one told to walk forward, one to stand, under zero actions: the state's mean
    velocity error, turned to the world, is over the last gait period (ramping in from a reset) the base's
    displacement minus the reference's, the reference turned by the heading at each step; it pays the mean-speed kernel."""
    from twist_lmo.commands import primitive_command, rotate_planar
    from twist_lmo.mdp import rewards

    env = LmoEnv(load_config("env", ["env.threads=1", "env.push.enabled=false", "env.upper_body.enabled=false"]), num_envs=2)
    env.reset()
    u = np.array([primitive_command("approach", env.command_spec, 1), primitive_command("stabilize", env.command_spec, 1)])
    window = int(round(env.gait_period / env.dt))
    track = [np.zeros((2, 2))]  # base xy minus the integrated reference, from the reset
    reference_xy = env.state.base_pos[:, :2].copy()
    for _ in range(window + 15):
        env.commands.set_external(np.arange(2), u)
        in_effect = env.state.reference[:, :2].copy()  # the state carries the reference of the step to come
        env.step(np.zeros((2, 12)))
        s = env.state
        reference_xy = reference_xy + env.dt * rotate_planar(in_effect, s.yaw)
        track.append(s.base_pos[:, :2] - reference_xy)
        expected = (track[-1] - track[max(0, len(track) - 1 - window)]) / (window * env.dt)
        np.testing.assert_allclose(rotate_planar(s.lin_vel_error_mean, s.yaw), expected, atol=1e-9)
    assert np.all(np.abs(in_effect[0] - [0.3, 0.0]) < 1e-9) and np.all(in_effect[1] == 0.0)
    assert s.lin_vel_error_mean[0, 0] < -0.1 < s.lin_vel_error_mean[1, 0]  # the walker lags its reference, the stander not
    paid = rewards.TERMS["track_lin_vel_xy_mean_exp"](s, sigma=0.1)
    np.testing.assert_allclose(paid, np.exp(-np.sum(s.lin_vel_error_mean**2, axis=1) / 0.01))
    assert paid[0] < 0.5 < paid[1]
