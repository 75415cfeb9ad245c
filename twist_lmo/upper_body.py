"""The upper-body stream: targets for the 11 waist and arm joints that disturb the legs' controller.

Each env is in one of three modes:
- random: random poses around the default, blended with a smooth-step at a random cadence; the amplitude grows
  with the disturbance curriculum (curriculum.py);
- clip: one of a few manipulation-like clips (reach, lift_and_hold, carry, push) replayed with a random time
  warp and additive noise, scaled by the same curriculum amplitude;
- external: targets set from outside (evaluation scenarios, sim2sim's command server).
"""

from __future__ import annotations

import numpy as np

from twist_lmo.config import ConfigError, require_range
from twist_lmo.robot import UPPER_JOINTS

# Deviation from the default pose, in UPPER_JOINTS order:
# waist yaw, roll, pitch | left shoulder pitch, roll, yaw, elbow | right shoulder pitch, roll, yaw, elbow
_REST = [0.0] * 11
CLIPS: dict[str, dict] = {
    "reach": {
        "duration_s": 3.0,
        "keys": [_REST, [0, 0, 0.15, -1.0, 0.1, 0, -0.9, -1.0, -0.1, 0, -0.9], [0, 0, 0.15, -1.0, 0.1, 0, -0.9, -1.0, -0.1, 0, -0.9], _REST],
    },
    "lift_and_hold": {
        "duration_s": 4.0,
        "keys": [_REST, [0, 0, 0.1, -0.7, -0.1, 0, -0.6, -0.7, 0.1, 0, -0.6], [0, 0, 0, -0.9, -0.1, 0, -0.2, -0.9, 0.1, 0, -0.2], [0, 0, 0, -0.9, -0.1, 0, -0.2, -0.9, 0.1, 0, -0.2]],
    },
    "carry": {
        "duration_s": 4.0,
        "keys": [[0, 0, 0, -0.5, -0.15, 0, -0.3, -0.5, 0.15, 0, -0.3]] * 4,
    },
    "push": {
        "duration_s": 2.5,
        "keys": [_REST, [0, 0, 0.2, -1.2, 0, 0, -1.1, -1.2, 0, 0, -1.1], [0, 0, 0.2, -1.3, 0, 0, -1.2, -1.3, 0, 0, -1.2], _REST],
    },
}
CLIP_NAMES = tuple(CLIPS)
MODE_RANDOM, MODE_CLIP, MODE_EXTERNAL = 0, 1, 2


def _clip_table() -> tuple[np.ndarray, np.ndarray]:
    keys = [np.array(CLIPS[n]["keys"], float) for n in CLIP_NAMES]
    k = max(len(x) for x in keys)
    table = np.stack([np.concatenate([x, np.repeat(x[-1:], k - len(x), 0)]) for x in keys])  # (C, K, 11)
    return table, np.array([CLIPS[n]["duration_s"] for n in CLIP_NAMES])


CLIP_KEYS, CLIP_DURATIONS = _clip_table()


def interpolate_clips(clip_id: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Deviation (n, 11) of clips ``clip_id`` at clip time ``t`` (s, looping), smooth-stepped between keys."""
    k = CLIP_KEYS.shape[1]
    tau = np.mod(t / CLIP_DURATIONS[clip_id], 1.0) * (k - 1)
    i0 = np.minimum(tau.astype(np.int64), k - 2)
    f = (tau - i0)[:, None]
    f = f * f * (3.0 - 2.0 * f)
    return CLIP_KEYS[clip_id, i0] * (1 - f) + CLIP_KEYS[clip_id, i0 + 1] * f


def clip_pose(name: str) -> np.ndarray:
    """A clip's most extended key, as a deviation from the default pose (used for fixed poses in scenarios)."""
    if name not in CLIPS:
        raise ValueError(f"unknown upper-body clip '{name}'; known: {', '.join(CLIP_NAMES)}")
    keys = np.array(CLIPS[name]["keys"], float)
    return keys[np.argmax(np.abs(keys).sum(axis=1))]


class UpperBodyStream:
    def __init__(self, cfg: dict, default_pos: np.ndarray, joint_range: np.ndarray, num_envs: int, rng: np.random.Generator):
        c = cfg["env"]["upper_body"]
        self.enabled = bool(c["enabled"])
        self.rng = rng
        self.default = default_pos.copy()  # (11,)
        self.low, self.high = joint_range[:, 0], joint_range[:, 1]
        dev = c["max_deviation"]
        missing = [j for j in UPPER_JOINTS if j not in dev]
        if missing:
            raise ConfigError(f"config key 'env.upper_body.max_deviation' lacks joints {missing}")
        extra = [j for j in dev if j not in UPPER_JOINTS]
        if extra:
            raise ConfigError(f"config key 'env.upper_body.max_deviation' names unknown joints {extra}")
        self.max_dev = np.array([float(dev[j]) for j in UPPER_JOINTS])
        self.cadence = require_range(cfg, "env.upper_body.cadence_s", 0.05)
        self.speed = require_range(cfg, "env.upper_body.clip_speed", 0.05)
        self.noise = float(c["clip_noise"])
        self.clip_p = float(c["clip_p"])
        self.amp_range = require_range(cfg, "env.upper_body.amplitude", 0.0)
        self.amplitude = self.amp_range[0]
        n = num_envs
        self.weight = np.ones(n)  # per env, times the amplitude: 0 keeps the env's arms still (the curriculum's calm share)
        self.mode = np.zeros(n, np.int64)
        self.pose_from = np.zeros((n, 11))
        self.pose_to = np.zeros((n, 11))
        self.pose_t = np.zeros(n)
        self.pose_T = np.ones(n)
        self.clip_id = np.zeros(n, np.int64)
        self.clip_t = np.zeros(n)
        self.clip_speed = np.ones(n)
        self.clip_noise = np.zeros((n, 11))
        self.external = np.zeros((n, 11))
        self.targets = np.tile(self.default, (n, 1))
        self.target_speed = np.zeros(n)  # rad/s: norm of the targets' change over the last control period

    def set_level(self, level: float) -> None:
        """Curriculum: pose and clip amplitude at ``level`` in [0, 1] between its configured start and end values."""
        lo, hi = self.amp_range
        self.amplitude = lo + (hi - lo) * float(np.clip(level, 0.0, 1.0))

    def set_external(self, ids: np.ndarray, deviation: np.ndarray) -> None:
        """Drive these envs from outside: targets = default + deviation (clipped to the joint ranges)."""
        self.mode[ids] = MODE_EXTERNAL
        self.external[ids] = deviation

    def reset(self, ids: np.ndarray) -> None:
        n = len(ids)
        if n == 0:
            return
        rng = self.rng
        keep_external = self.mode[ids] == MODE_EXTERNAL
        mode = np.where(rng.random(n) < self.clip_p, MODE_CLIP, MODE_RANDOM)
        self.mode[ids] = np.where(keep_external, MODE_EXTERNAL, mode)
        self.pose_from[ids] = 0.0
        self.pose_to[ids] = self._random_pose(ids)
        self.pose_t[ids] = 0.0
        self.pose_T[ids] = rng.uniform(*self.cadence, n)
        self.clip_id[ids] = rng.integers(0, len(CLIP_NAMES), n)
        self.clip_t[ids] = 0.0
        self.clip_speed[ids] = rng.uniform(*self.speed, n)
        self.clip_noise[ids] = rng.normal(0.0, self.noise, (n, 11))
        self._update(ids)
        self.target_speed[ids] = 0.0

    def _random_pose(self, ids: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, (len(ids), 11)) * self.max_dev * (self.amplitude * self.weight[ids, None])

    def step(self, dt: float) -> np.ndarray:
        """Advance every env by one control period; returns the (N, 11) joint targets."""
        self.pose_t += dt
        due = np.flatnonzero(self.pose_t >= self.pose_T)
        if len(due):
            self.pose_from[due] = self.pose_to[due]
            self.pose_to[due] = self._random_pose(due)
            self.pose_t[due] = 0.0
            self.pose_T[due] = self.rng.uniform(*self.cadence, len(due))
        self.clip_t += dt * self.clip_speed
        before = self.targets.copy()
        self._update(slice(None))
        self.target_speed = np.linalg.norm(self.targets - before, axis=1) / dt
        return self.targets

    def _update(self, ids) -> None:
        if not self.enabled:
            self.targets[ids] = self.default
            return
        a = np.clip(self.pose_t[ids] / self.pose_T[ids], 0.0, 1.0)[:, None]
        a = a * a * (3.0 - 2.0 * a)  # smooth-step: zero velocity at each key
        random_dev = self.pose_from[ids] + (self.pose_to[ids] - self.pose_from[ids]) * a
        clip_dev = (interpolate_clips(self.clip_id[ids], self.clip_t[ids]) * self.amplitude + self.clip_noise[ids]) * self.weight[ids, None]
        mode = self.mode[ids][:, None]
        dev = np.where(mode == MODE_RANDOM, random_dev, np.where(mode == MODE_CLIP, clip_dev, self.external[ids]))
        self.targets[ids] = np.clip(self.default + dev, self.low, self.high)
