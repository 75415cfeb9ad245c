"""rsl-rl-lib 6.1 VecEnv adapter: the numpy LmoEnv on CPU, tensors delivered on the learner's device."""

from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from twist_lmo.env import LmoEnv


class RslVecEnv(VecEnv):
    def __init__(self, env: LmoEnv, device: str = "cpu"):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = torch.device(device)
        self.cfg = env.cfg
        self._obs = self._to_tensordict(env.reset())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.from_numpy(self.env.episode_length_buf.copy())

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        """rsl-rl writes random initial lengths here (init_at_random_ep_len); the env keeps them."""
        self.env.episode_length_buf[:] = value.detach().cpu().numpy().astype(np.int64)

    def _tensor(self, x: np.ndarray, dtype=torch.float32) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x)).to(device=self.device, dtype=dtype)

    def _to_tensordict(self, obs: dict) -> TensorDict:
        return TensorDict({k: self._tensor(v) for k, v in obs.items()}, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor):
        obs, rewards, dones, extras = self.env.step(actions.detach().to("cpu", torch.float64).numpy())
        self._obs = self._to_tensordict(obs)
        out_extras = {"time_outs": self._tensor(extras["time_outs"], torch.bool), "log": extras["log"]}
        return self._obs, self._tensor(rewards), self._tensor(dones, torch.bool), out_extras
