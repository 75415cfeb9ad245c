"""The disturbance curriculum: pushes, upper-body motion and payloads grow only while the policy follows commands.

A wall-clock ramp (the first design) arrived before walking was learned and taught the policy to stand still
under disturbance instead. Here the level moves per training iteration on a tracking criterion measured on the
iteration's own rollouts: the share of the commanded planar speed and yaw rate the robots actually realise,
projected on the command (``tracking_ratio``: 1 = on target, 0 = not moving, negative = the wrong way).
"""

from __future__ import annotations

import numpy as np

from twist_lmo.config import ConfigError
from twist_lmo.mdp.state import State

MIN_COMMANDED = 0.1  # m/s or rad/s: references smaller than this are ramps, not yet a command to measure


def tracking_ratios(s: State) -> tuple[np.ndarray, np.ndarray]:
    """Per-env realised share of the reference: planar speed (projected on its direction) and yaw rate.
    NaN where the reference is below MIN_COMMANDED (nothing to track)."""
    ref_xy = s.reference[:, :2]
    speed2 = np.sum(ref_xy**2, axis=1)
    lin = np.where(speed2 > MIN_COMMANDED**2, np.sum(s.base_lin_vel[:, :2] * ref_xy, axis=1) / np.maximum(speed2, 1e-12), np.nan)
    ref_wz = s.reference[:, 2]
    yaw = np.where(np.abs(ref_wz) > MIN_COMMANDED, s.base_ang_vel[:, 2] * ref_wz / np.maximum(ref_wz**2, 1e-12), np.nan)
    return lin, yaw


class DisturbanceCurriculum:
    """``level`` in [0, 1] scales push strength, upper-body amplitude and payload masses. Each iteration
    (``update``) it rises by ``step`` when the tracking score (mean of the planar and yaw ratios) reached
    ``promote``, falls by ``step`` below ``demote``, and otherwise holds."""

    def __init__(self, cfg: dict):
        # a run saved before the curriculum existed: level 0, held (its evaluation and export do not use it)
        c = cfg["env"].get("curriculum", {"start": 0.0, "promote": 1.0, "demote": 0.0, "step": 0.0})
        try:
            self.promote, self.demote, self.step, self.level = (float(c[k]) for k in ("promote", "demote", "step", "start"))
        except KeyError as e:
            raise ConfigError(f"config key 'env.curriculum.{e.args[0]}' is missing") from None
        if not 0.0 <= self.demote <= self.promote:
            raise ConfigError(f"config keys 'env.curriculum.demote' ({self.demote}) <= 'promote' ({self.promote}) must hold, both >= 0")
        if not 0.0 <= self.step <= 1.0 or not 0.0 <= self.level <= 1.0:
            raise ConfigError("config keys 'env.curriculum.step' and 'env.curriculum.start' must lie in [0, 1]")
        self._sums = np.zeros(2)
        self._counts = np.zeros(2)
        self.lin_ratio = float("nan")
        self.yaw_ratio = float("nan")

    def observe(self, s: State) -> None:
        """Accumulate one control step of tracking (called by the env every step)."""
        for k, ratio in enumerate(tracking_ratios(s)):
            ok = ~np.isnan(ratio)
            self._sums[k] += np.clip(ratio[ok], -1.0, 2.0).sum()
            self._counts[k] += ok.sum()

    @property
    def score(self) -> float:
        ratios = [r for r in (self.lin_ratio, self.yaw_ratio) if r == r]
        return float(np.mean(ratios)) if ratios else float("nan")

    def update(self) -> float:
        """Close the measurement window (one iteration), move the level, return it."""
        means = np.where(self._counts > 0, self._sums / np.maximum(self._counts, 1), np.nan)
        self.lin_ratio, self.yaw_ratio = float(means[0]), float(means[1])
        self._sums[:] = 0.0
        self._counts[:] = 0.0
        score = self.score
        if score == score:
            if score >= self.promote:
                self.level = min(1.0, self.level + self.step)
            elif score < self.demote:
                self.level = max(0.0, self.level - self.step)
        return self.level

    def stats(self) -> dict[str, float]:
        return {"tracking_lin": self.lin_ratio, "tracking_yaw": self.yaw_ratio, "disturbance": self.level}
