"""The gait prior: which leg swings when, the envelope's bounded rate, and real foot lift in the real model."""

import numpy as np

from twist_lmo.commands import CommandSpec, shape_reference
from twist_lmo.config import ConfigError, load_config
from twist_lmo.env import LmoEnv
from twist_lmo.eval import evaluation_config
from twist_lmo.gait import SWING_PATTERN, GaitPrior, is_moving, reference_at_rest

import pytest


def test_left_leg_swings_in_the_first_half_right_in_the_second():
    g = GaitPrior(0.3, 0.2)
    off = g.leg_offsets(np.array([0.25, 0.75, 0.0]), np.ones(3))
    np.testing.assert_allclose(off[0, :6], 0.3 * SWING_PATTERN)  # mid-swing of the left leg
    np.testing.assert_allclose(off[0, 6:], 0.0)
    np.testing.assert_allclose(off[1, 6:], 0.3 * SWING_PATTERN)
    np.testing.assert_allclose(off[1, :6], 0.0, atol=1e-12)
    np.testing.assert_allclose(off[2], 0.0, atol=1e-12)  # touchdown instant: both legs at the default pose
    np.testing.assert_allclose(g.leg_offsets(np.array([0.25]), np.zeros(1)), 0.0)  # envelope 0: no prior


SPEC = CommandSpec(np.array([0.3, 0.3, 0.3]), np.array([0.6, 0.6, 0.8]), (0.62, 0.78), 0.15, 0.02)


@pytest.mark.parametrize("fade", ["at_rest", "braking"])
def test_envelope_rises_and_falls_at_a_bounded_rate(fade):
    g = GaitPrior(0.3, 0.2, fade=fade)
    e, seen, at_rest = np.zeros(1), [], np.array([[0.0, 0.0, 0.0, 0.78]])
    for flag in [1.0] * 15 + [0.0] * 15:  # a reference held at rest: only the flag drives the envelope
        e2 = g.envelope(e, np.array([[0.0, 0.0, flag, 0.78]]), at_rest, SPEC)
        assert abs(e2[0] - e[0]) <= 0.02 / 0.2 + 1e-12
        e = e2
        seen.append(e[0])
    assert seen[9] == pytest.approx(1.0) and seen[24] == pytest.approx(0.0)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_braking_fade_lands_the_swing_as_the_reference_comes_to_rest(axis):
    braking, at_rest = GaitPrior(0.3, 0.2, fade="braking"), GaitPrior(0.3, 0.2, fade="at_rest")
    go = np.array([[0.0, 0.0, 0.0, 0.78]])
    go[0, axis] = 1.0
    ref, e_braking, e_at_rest = np.array([[0.0, 0.0, 0.0, 0.78]]), np.zeros(1), np.zeros(1)
    for _ in range(40):  # up to cruise speed
        ref = shape_reference(ref, go, SPEC)
        e_braking, e_at_rest = braking.envelope(e_braking, go, ref, SPEC), at_rest.envelope(e_at_rest, go, ref, SPEC)
    assert e_braking[0] == e_at_rest[0] == 1.0
    stop, seen = go * [0, 0, 0, 1], []
    while not reference_at_rest(ref)[0]:
        ref = shape_reference(ref, stop, SPEC)
        e_braking, e_at_rest = braking.envelope(e_braking, stop, ref, SPEC), at_rest.envelope(e_at_rest, stop, ref, SPEC)
        seen.append(e_braking[0])
    assert len(seen) == pytest.approx(SPEC.cruise[axis] / SPEC.accel[axis] / SPEC.dt, abs=1)
    assert seen[-1] == 0.0 and seen[-2] > 0.0  # the swing ends on the tick the reference comes to rest ...
    assert min(seen[:-11]) == 1.0  # ... having faded only over the last ramp_s (10 ticks) of the braking
    assert e_at_rest[0] == pytest.approx(1.0 - 0.02 / 0.2)  # where at_rest has only begun to fade


def test_moving_flag_covers_the_stopping_ramp():
    u = np.array([[1, 0, 0, 0.78], [0, 0, 0, 0.78], [0, 0, 0, 0.7]], float)
    ref = np.array([[0.1, 0, 0, 0.78], [0.05, 0, 0, 0.78], [0, 0, 0, 0.75]])
    assert is_moving(u, ref).tolist() == [True, True, False]  # a squat is not a walk


def test_prior_lifts_the_foot_in_the_model_only_while_moving():
    cfg = evaluation_config(load_config("env", ["env.threads=1"]), 2, 5.0)
    env = LmoEnv(cfg, seed=0, threads=1)
    u = np.array([[0, 0, 0, 0.78], [1, 0, 0, 0.78]], float)
    env.reset()
    env.commands.set_external(np.arange(2), u)
    heights = []
    for _ in range(40):  # a gait period: the envelope rises, then each foot swings
        env.step(np.zeros((2, 12)))
        heights.append(env.state.foot_pos[:, :, 2].copy())
    h = np.array(heights)
    assert h[:, 1].max() > 0.03  # the walking robot lifts a foot by centimetres
    assert h[:, 0].max() < 0.01  # the standing one keeps both feet down


def test_a_step_request_restarts_the_clock_for_the_leg_it_names_and_drives_the_envelope():
    g = GaitPrior(0.3, 0.2, step_request=True)
    request = np.array([0.9, -0.9, 0.2, 0.9])
    phase, stepping, over = g.start_steps(np.full(4, 0.3), np.array([0.0, 0.0, 0.0, 0.5]), np.zeros(4), request)
    np.testing.assert_allclose(phase, [0.0, 0.5, 0.3, 0.3])  # left first, right first, too weak, swing already on
    assert not stepping.any() and not over.any()  # (held requests: nothing is committed)
    at_rest, e = np.tile([0.0, 0.0, 0.0, 0.78], (3, 1)), np.zeros(3)
    for _ in range(10):
        e = g.envelope(e, at_rest, at_rest, SPEC, request[:3])
    np.testing.assert_allclose(e, [1.0, 1.0, 0.0])


def _tap(committed: bool, request: np.ndarray, ticks: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Envelopes and leg offsets (ticks, N, 12) at rest when each robot asks on the first tick only, or as ``request``
    (ticks, N) says, on a 0.8 s clock at SPEC's dt (20 ticks a step)."""
    g = GaitPrior(0.3, 0.2, step_request=True, committed_step=committed)
    n = request.shape[1]
    at_rest, phase, e, stepping = np.tile([0.0, 0.0, 0.0, 0.78], (n, 1)), np.full(n, 0.3), np.zeros(n), np.zeros(n)
    envelopes, offsets = [], []
    for k in range(ticks):
        phase, e, stepping = g.advance(phase, e, stepping, at_rest, at_rest, SPEC, request[k])
        envelopes.append(e)
        offsets.append(g.leg_offsets(phase, e))
        phase = np.mod(phase + SPEC.dt / 0.8, 1.0)
    return np.array(envelopes), np.array(offsets)


def test_a_committed_request_makes_one_whole_step_of_the_leg_it_names():
    tap = np.zeros((40, 3))
    tap[0] = [0.9, -0.9, 0.9]  # one tick of asking: left, right; robot 2 holds its request (below)
    tap[:, 2] = 0.9
    e, off = _tap(True, tap)
    left, right = np.abs(off[:, :, :6]).max(axis=2), np.abs(off[:, :, 6:]).max(axis=2)
    assert e[:20, :2].min() > 0 and e[10:20, :2].min() == 1.0  # driven through the step after a single tick
    assert (e[20:, :2] == 0.0).all()  # over where the named leg's half of the clock ends (phase 0.5 or 1)
    assert left[:, 0].max() > 0.5 and right[:, 0].max() < 1e-9  # the left leg swung, the right never began
    assert right[:, 1].max() > 0.5 and left[:, 1].max() < 1e-9
    assert (e[10:, 2] == 1.0).all() and right[:, 2].max() > 0.5  # a held request goes on into the other leg's step
    held, _ = _tap(False, tap)  # without the commitment one tick of asking is a blip of the envelope
    assert held[:, 0].max() == pytest.approx(0.1) and (held[2:, 0] == 0.0).all()


@pytest.mark.parametrize("sign, lifted, committed", [(1.0, 0, False), (-1.0, 1, False), (-1.0, 1, True)])
def test_a_step_request_at_rest_swings_the_leg_it_names_in_the_model(sign, lifted, committed):
    overrides = ["env.threads=1", "env.gait_prior.step_request=true", f"env.gait_prior.committed_step={str(committed).lower()}"]
    env = LmoEnv(evaluation_config(load_config("env", overrides), 2, 5.0), seed=0, threads=1)
    assert env.num_actions == 13 and env.schema["policy"].terms[-1].size == 13  # last_action carries the request
    env.reset()
    env.commands.set_external(np.arange(2), np.array([[0, 0, 0, 0.78]] * 2, float))
    a = np.zeros((2, 13))
    heights = []
    for k in range(20):  # half a gait period: the named leg's swing
        a[0, 12] = sign if k == 0 or not committed else 0.0  # robot 0 asks (committed: on the first tick only)
        env.step(a)
        heights.append(env.state.foot_pos[:, :, 2].copy())
    h = np.array(heights)  # (steps, robot, foot)
    assert h[:, 0, lifted].max() > 0.02 and h[:, 0, 1 - lifted].max() < 0.01  # (2.0 cm with zero actions)
    assert h[:, 1].max() < 0.01  # no request: both feet stay down
    env.step(np.zeros((2, 13)))  # the step is over: committed, the swing ends there; held, it fades into the other leg's
    assert env.gait_envelope[0] == pytest.approx(0.0 if committed else 0.9)


def test_bad_prior_config_names_the_key():
    cfg = load_config("env")
    cfg["env"]["gait_prior"]["amplitude"] = 2.0
    with pytest.raises(ConfigError, match="env.gait_prior.amplitude"):
        GaitPrior.from_cfg(cfg)
    cfg = load_config("env")
    cfg["env"]["gait_prior"]["fade"] = "late"
    with pytest.raises(ConfigError, match="env.gait_prior.fade"):
        GaitPrior.from_cfg(cfg)
    cfg = load_config("env")
    cfg["env"]["gait_prior"]["step_request"] = "yes"
    with pytest.raises(ConfigError, match="env.gait_prior.step_request"):
        GaitPrior.from_cfg(cfg)
    cfg = load_config("env", ["env.gait_prior.step_request=true", "env.gait_prior.amplitude=0"])
    with pytest.raises(ConfigError, match="'env.gait_prior.step_request' needs a swing"):
        GaitPrior.from_cfg(cfg)
    with pytest.raises(ConfigError, match="'env.gait_prior.committed_step' needs env.gait_prior.step_request"):
        GaitPrior.from_cfg(load_config("env", ["env.gait_prior.committed_step=true"]))
    with pytest.raises(ConfigError, match="'env.gait_prior.committed_step' must be true or false"):
        GaitPrior.from_cfg(load_config("env", ["env.gait_prior.step_request=true", "env.gait_prior.committed_step=1"]))
    cfg = load_config("env")
    cfg["env"]["gait_prior"]["squat"]["leg_length"] = 0.05
    with pytest.raises(ConfigError, match="env.gait_prior.squat.leg_length"):
        GaitPrior.from_cfg(cfg)


def test_squat_posture_drops_the_hips_by_the_asked_distance_in_the_model():
    """The fitted leg geometry (cfg/env.yaml) against the model's own kinematics: with the torso leaning by
    SQUAT_LEAN x flexion the soles stay flat and the hips drop by the asked distance."""
    import mujoco

    from twist_lmo.gait import SQUAT_LEAN
    from twist_lmo.robot import Robot

    g = GaitPrior.from_cfg(load_config("env"))
    r = Robot.load(load_config("env")["env"]["mjcf"])
    data = mujoco.MjData(r.model)
    ankle, hip = r.model.body("left_ankle_roll_link").id, r.model.joint("left_hip_pitch_joint").id

    def hip_over_ankle(drop: float) -> tuple[float, float]:
        data.qpos[:] = r.default_qpos
        data.qpos[r.qpos_adr[r.leg_idx]] += g.leg_offsets(np.zeros(1), np.zeros(1), np.array([drop]))[0]
        lean = SQUAT_LEAN * g.squat_flexion(np.array([drop]))[0]
        data.qpos[3:7] = [np.cos(lean / 2), 0.0, np.sin(lean / 2), 0.0]
        mujoco.mj_kinematics(r.model, data)
        mujoco.mj_comPos(r.model, data)
        return data.xanchor[hip, 2] - data.xpos[ankle, 2], data.xmat[ankle].reshape(3, 3)[2, 2]

    stand, _ = hip_over_ankle(0.0)
    for drop in (0.04, 0.10, 0.16, 0.25):
        height, sole_up = hip_over_ankle(drop)
        assert stand - height == pytest.approx(drop, abs=0.002)
        assert sole_up > 0.9999  # flat
    off = g.leg_offsets(np.zeros(2), np.zeros(2), np.array([0.16, -0.1]))
    np.testing.assert_allclose(off[:, :6], off[:, 6:])  # both legs alike
    np.testing.assert_allclose(off[1], 0.0, atol=1e-12)  # above the stand height: no posture
