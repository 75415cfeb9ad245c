"""The tracking-gated disturbance curriculum: ratios, promote/demote/hold, config errors, and the env wiring."""

import numpy as np
import pytest

from twist_lmo.config import ConfigError, load_config
from twist_lmo.curriculum import DisturbanceCurriculum, tracking_ratios
from twist_lmo.env import LmoEnv


class FakeState:  # only the fields tracking_ratios reads
    def __init__(self, reference, lin_vel, yaw_rate):
        self.reference = np.asarray(reference, float)
        self.base_lin_vel = np.asarray(lin_vel, float)
        self.base_ang_vel = np.zeros((len(self.reference), 3))
        self.base_ang_vel[:, 2] = yaw_rate


def curriculum(**kw):
    cfg = load_config("env")
    cfg["env"]["curriculum"].update(kw)
    return DisturbanceCurriculum(cfg)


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


def test_level_moves_up_on_tracking_down_on_failure_and_holds_between():
    c = curriculum(start=0.5, promote=0.6, demote=0.4, step=0.1)
    on_target = FakeState([[0.3, 0, 0.3, 0.78]], [[0.3, 0, 0]], [0.3])
    idle = FakeState([[0.3, 0, 0.3, 0.78]], [[0.0, 0, 0]], [0.0])
    half = FakeState([[0.3, 0, 0.3, 0.78]], [[0.15, 0, 0]], [0.15])
    for s, expected in ((on_target, 0.6), (on_target, 0.7), (idle, 0.6), (half, 0.6)):
        for _ in range(3):
            c.observe(s)
        assert c.update() == pytest.approx(expected)
    assert c.update() == pytest.approx(0.6)  # nothing commanded in the window: hold
    assert np.isnan(c.stats()["tracking_lin"])


def test_level_stays_within_bounds():
    c = curriculum(start=0.95, step=0.1)
    c.observe(FakeState([[0.3, 0, 0.3, 0.78]], [[0.3, 0, 0]], [0.3]))
    assert c.update() == 1.0


@pytest.mark.parametrize(
    "change, message",
    [({"promote": 0.3, "demote": 0.5}, "demote"), ({"step": 2.0}, "step"), ({"start": -0.1}, "start")],
)
def test_bad_curriculum_config_names_the_key(change, message):
    with pytest.raises(ConfigError, match=message):
        curriculum(**change)


def test_env_scales_disturbance_with_the_level():
    cfg = load_config("env", ["env.threads=1", "env.upper_body.clip_p=0"])
    env = LmoEnv(cfg, num_envs=4, seed=0)
    assert env.disturbance == 0.0 and env.upper_body.amplitude == 0.0
    env.set_disturbance(1.0)
    assert env.upper_body.amplitude == 1.0
    env.reset()
    assert np.all(env.upper_body.pose_to != 0.0)  # random poses drawn at full amplitude
