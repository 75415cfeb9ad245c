"""The mirror rules against the physics: a mirrored action sequence from a mirrored start gives mirrored observations."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from twist_lmo.config import load_config
from twist_lmo.deploy import ODOMETRY_TERMS
from twist_lmo.env import LmoEnv
from twist_lmo.mdp.symmetry import mirror_augment
from twist_lmo.vecenv import RslVecEnv


@pytest.mark.parametrize("step_request", [False, True])
def test_mirror_is_an_involution_and_matches_the_simulated_mirror_world(step_request):
    """With a step request (gait.py) the first one restarts the clock: left first in one world, right in the other."""
    overrides = ["env.threads=1", "env.observation_noise=false", "env.push.enabled=false", "env.init_joint_noise=0",
                 f"env.gait_prior.step_request={str(step_request).lower()}"]
    overrides += [f"env.randomization.{k}.enabled=false" for k in
                  ("friction", "link_masses", "torso_com", "payloads", "pd_gains", "action_delay", "sensor_lag")]
    overrides += [f"env.observations.policy.{k}={{}}" for k in ODOMETRY_TERMS]
    overrides += [f"env.observations.privileged.{k}={{}}" for k in ("com_offset", "com_lin_vel", "lin_vel_error_mean")]  # off by default
    vec = RslVecEnv(LmoEnv(load_config("env", overrides), num_envs=2))
    env = vec.env
    env.commands.set_external(np.arange(2), np.array([[1.0, 1.0, 1.0, 0.75], [1.0, -1.0, -1.0, 0.75]]))
    env.upper_body.set_external(np.arange(2), np.zeros((2, 11)))
    env.gait_phase[1] = 0.5
    rng = np.random.default_rng(0)
    for k in range(3):  # contact events make the two worlds drift apart later (tiny asymmetries of the G1 figures)
        a = torch.as_tensor(rng.uniform(-0.5, 0.5, (1, env.num_actions)), dtype=torch.float32)
        if step_request and k == 0:
            a[0, 12] = 0.9
        _, a_m = mirror_augment(vec, None, a)
        obs, *_ = vec.step(torch.cat([a, a_m[1:]]))
    original = TensorDict({k: obs[k][:1] for k in obs.keys()}, batch_size=[1])
    mirrored, _ = mirror_augment(vec, original, None)
    for group in ("policy", "privileged"):
        torch.testing.assert_close(mirrored[group][1], obs[group][1], atol=2e-3, rtol=1e-3)
    twice, _ = mirror_augment(vec, TensorDict({k: mirrored[k][1:] for k in mirrored.keys()}, batch_size=[1]), None)
    for group in ("policy", "privileged"):
        torch.testing.assert_close(twice[group][1], original[group][0])
