"""The training curriculum: first an assisting torque that keeps the torso upright fades out, then pushes,
upper-body motion and payloads fade in, each step earned by following commands.

Why: without help, PPO keeps both feet on the ground (lifting one means falling), so it never walks within the
hour (t4, t6 in docs/teacher.md). With the torso held upright the robot can step from the start, learns to walk
to the command, and then learns to balance as the help is withdrawn; only a robot that walks without help is
disturbed. The curriculum moves once per training iteration on what that iteration's rollouts show: the share of
the commanded planar speed and yaw rate the robots realise, projected on the command (``tracking_ratio``:
1 = on target, 0 = not moving, negative = the wrong way).

One ``level`` in [0, 2] says where training is: assist = clip(1 - level, 0, 1), disturbance = clip(level - 1, 0, 1).
Two deadlines put a floor under it, as shares of the training budget: the assist is gone by ``assist_until`` and
the disturbance is full by ``disturb_until``. (t10 never met the promotion rule once unaided, so it ended with the
disturbance at 0.04 and fell under any payload or push: docs/teacher.md.) A ``calm_share`` of the envs is never
disturbed, so that walking at the commanded speed without pushes, arm motion or payloads, which most of the suite
asks for, keeps being trained once the others are fully disturbed.
"""

from __future__ import annotations

import numpy as np

from twist_lmo.config import ConfigError
from twist_lmo.mdp.state import State

MIN_COMMANDED = 0.1  # m/s or rad/s: references smaller than this are ramps, not yet a command to measure
MAX_LEVEL = 2.0
SQUAT_SETTLED = 0.005  # m: a squat's reference height this close to the bottom has finished its descent


def tracking_ratios(s: State) -> tuple[np.ndarray, np.ndarray]:
    """Per-env realised share of the reference: planar speed (projected on its direction) and yaw rate.
    NaN where the reference is below MIN_COMMANDED (nothing to track)."""
    ref_xy = s.reference[:, :2]
    speed2 = np.sum(ref_xy**2, axis=1)
    lin = np.where(speed2 > MIN_COMMANDED**2, np.sum(s.base_lin_vel[:, :2] * ref_xy, axis=1) / np.maximum(speed2, 1e-12), np.nan)
    ref_wz = s.reference[:, 2]
    yaw = np.where(np.abs(ref_wz) > MIN_COMMANDED, s.base_ang_vel[:, 2] * ref_wz / np.maximum(ref_wz**2, 1e-12), np.nan)
    return lin, yaw


def squat_height_errors(s: State, bottom: float) -> np.ndarray:
    """Per-env |pelvis height - reference height| where the robot is told to hold the bottom of the squat (no flag,
    h* at ``bottom``, the reference's descent finished); NaN elsewhere. What lmo_basic's squat and place judge."""
    at_bottom = (~s.moving & (s.command[:, 3] <= bottom + 1e-6)
                 & (s.reference[:, 3] <= bottom + SQUAT_SETTLED) & ~s.terminated)
    return np.where(at_bottom, np.abs(s.reference[:, 3] - s.base_pos[:, 2]), np.nan)


def upright_assist_torque(rot: np.ndarray, ang_vel_body: np.ndarray, stiffness: float, damping: float) -> np.ndarray:
    """(N, 3) world-frame torque on a body (orientation ``rot``, body-frame angular velocity) that pulls its z axis
    toward vertical and damps roll and pitch
    rates (a spring-damper about the horizontal axes only: yaw, translation and height are left to the legs)."""
    z_axis = rot[:, :, 2]
    restoring = np.cross(z_axis, np.array([0.0, 0.0, 1.0]))  # |.| = sin(tilt), about the axis that rights it
    w_world = np.einsum("nij,nj->ni", rot, ang_vel_body)
    w_world[:, 2] = 0.0
    return stiffness * restoring - damping * w_world


def fixed_curriculum(level: float) -> dict:
    """An ``env.curriculum`` config that holds ``level`` (evaluation; runs saved before the curriculum existed)."""
    return {"start": level, "promote": 1.0, "demote": 0.0, "step": 0.0, "max_falls": 1.0, "assist_until": 1.0,
            "disturb_until": None, "calm_share": 0.0}


class Curriculum:
    """``level`` rises by ``step`` per iteration when the tracking score (mean of the planar and yaw ratios)
    reached ``promote`` and the robots fell at most ``max_falls`` times per episode length; it falls by ``step``
    when the score is below ``demote`` or the fall rate above ``max_falls``; otherwise it holds. (Falling robots
    still move roughly the commanded way, so tracking alone let the first run withdraw the assist while every
    robot fell.)"""

    def __init__(self, cfg: dict, episode_steps: int):
        # a run saved before the curriculum existed: no assist, level held (its evaluation and export do not use it)
        c = cfg["env"].get("curriculum", fixed_curriculum(1.0))
        try:
            self.promote, self.demote, self.step, self.level, self.max_falls, self.assist_until = (
                float(c[k]) for k in ("promote", "demote", "step", "start", "max_falls", "assist_until")
            )
        except KeyError as e:
            raise ConfigError(f"config key 'env.curriculum.{e.args[0]}' is missing") from None
        # runs saved before the disturbance deadline existed had none
        self.disturb_until = None if c.get("disturb_until") is None else float(c["disturb_until"])
        self.calm_share = float(c.get("calm_share", 0.0))  # runs saved before it existed disturbed every env
        self.episode_steps = int(episode_steps)
        self.squat_bottom = float(cfg["env"]["commands"]["height_range"][0])
        self._squat_sum, self._squat_count = 0.0, 0
        self.squat_error = float("nan")
        self._falls = 0
        self._env_steps = 0
        self.fall_rate = float("nan")
        if not 0.0 <= self.demote <= self.promote:
            raise ConfigError(f"config keys 'env.curriculum.demote' ({self.demote}) <= 'promote' ({self.promote}) must hold, both >= 0")
        if not 0.0 <= self.step <= 1.0:
            raise ConfigError(f"config key 'env.curriculum.step' must lie in [0, 1], got {self.step}")
        if not 0.0 < self.assist_until <= 1.0:
            raise ConfigError(f"config key 'env.curriculum.assist_until' must lie in (0, 1], got {self.assist_until}")
        if self.disturb_until is not None and not self.assist_until < self.disturb_until <= 1.0:
            raise ConfigError(
                f"config key 'env.curriculum.disturb_until' must lie in (assist_until = {self.assist_until:g}, 1] "
                f"or be null, got {self.disturb_until}"
            )
        if not 0.0 <= self.calm_share < 1.0:
            raise ConfigError(f"config key 'env.curriculum.calm_share' must lie in [0, 1), got {self.calm_share}")
        if not 0.0 <= self.level <= MAX_LEVEL:
            raise ConfigError(f"config key 'env.curriculum.start' must lie in [0, {MAX_LEVEL:g}], got {self.level}")
        self._sums = np.zeros(2)
        self._counts = np.zeros(2)
        self.lin_ratio = float("nan")
        self.yaw_ratio = float("nan")  # these and squat_error: the last closed iteration's means (NaN: none measured)

    @property
    def assist(self) -> float:
        return float(np.clip(1.0 - self.level, 0.0, 1.0))

    @property
    def disturbance(self) -> float:
        return float(np.clip(self.level - 1.0, 0.0, 1.0))

    def disturbed_envs(self, num_envs: int) -> np.ndarray:
        """(num_envs,) 1.0 where the disturbance reaches the env, 0.0 for the calm share (the first envs)."""
        return (np.arange(num_envs) >= round(self.calm_share * num_envs)).astype(float)

    def observe(self, s: State) -> None:
        """Accumulate one control step of tracking, falls and the squat's height (called by the env every step)."""
        self._falls += int(np.sum(s.terminated))
        self._env_steps += len(s.terminated)
        for k, ratio in enumerate(tracking_ratios(s)):
            ok = ~np.isnan(ratio)
            self._sums[k] += np.clip(ratio[ok], -1.0, 2.0).sum()
            self._counts[k] += ok.sum()
        err = squat_height_errors(s, self.squat_bottom)
        held = ~np.isnan(err)
        self._squat_sum += float(err[held].sum())
        self._squat_count += int(held.sum())

    @property
    def score(self) -> float:
        ratios = [r for r in (self.lin_ratio, self.yaw_ratio) if r == r]
        return float(np.mean(ratios)) if ratios else float("nan")

    def update(self, progress: float = 0.0) -> float:
        """Close the measurement window (one iteration), move the level, return it. ``progress`` in [0, 1] is the
        share of the training budget spent; the deadlines floor the level (``floor``) whatever the tracking."""
        means = np.where(self._counts > 0, self._sums / np.maximum(self._counts, 1), np.nan)
        self.lin_ratio, self.yaw_ratio = float(means[0]), float(means[1])
        self.fall_rate = self._falls * self.episode_steps / self._env_steps if self._env_steps else float("nan")
        self._sums[:] = 0.0
        self._counts[:] = 0.0
        self._falls = self._env_steps = 0
        self.squat_error = self._squat_sum / self._squat_count if self._squat_count else float("nan")
        self._squat_sum, self._squat_count = 0.0, 0
        score = self.score
        if score == score:
            if score < self.demote or self.fall_rate > self.max_falls:
                self.level = max(0.0, self.level - self.step)
            elif score >= self.promote:
                self.level = min(MAX_LEVEL, self.level + self.step)
        self.level = max(self.level, self.floor(progress))
        return self.level

    def floor(self, progress: float) -> float:
        """The least level at ``progress``: rises linearly to 1 (no assist) at ``assist_until``, so a run that has
        not earned it learns to balance unaided, then to 2 (full disturbance) at ``disturb_until``, so a run that
        falls too often to be promoted still meets payloads, arm motion and pushes."""
        unaided = min(1.0, progress / self.assist_until)
        if self.disturb_until is None or progress <= self.assist_until:
            return unaided
        return 1.0 + min(1.0, (progress - self.assist_until) / (self.disturb_until - self.assist_until))

    def stats(self) -> dict[str, float]:
        return {"tracking_lin": self.lin_ratio, "tracking_yaw": self.yaw_ratio, "fall_rate": self.fall_rate,
                "assist": self.assist, "disturbance": self.disturbance, "squat_height_error": self.squat_error}
