"""The gait prior: a clock-driven swing added to the leg targets while the robot is told to move.

Why: PPO on its own did not discover foot lift-off within the hour (run t4 and the 20-minute probes kept both feet
on the ground, max foot height 2 mm, and so never walked). With the prior each leg flexes hip, knee and ankle
together during its half of the gait clock, which lifts the foot with the sole parallel to the ground:

    s_left  = max(sin(2 pi phase), 0)        s_right = max(-sin(2 pi phase), 0)
    offset  = envelope * amplitude * s * [-1, 0, 0, 2, -1, 0]   (hip pitch, roll, yaw, knee, ankle pitch, roll)

so the policy only has to learn balance and foot placement. ``envelope`` follows the moving flag (a command flag is
set or the shaped reference is not yet at rest) at a bounded rate, so stepping starts and stops smoothly and the
feet come down after a stop. The prior is a deterministic function of the gait clock and the command stream,
like the reference shaping: the exported controller runs this same code (deploy.LmoController).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twist_lmo.config import ConfigError

# Per leg, in LEG_JOINTS order (hip pitch, roll, yaw, knee, ankle pitch, roll): the flexion that lifts the foot flat.
SWING_PATTERN = np.array([-1.0, 0.0, 0.0, 2.0, -1.0, 0.0])


@dataclass(frozen=True)
class GaitPrior:
    amplitude: float  # rad of hip pitch at mid-swing (knee twice that); 0 switches the prior off
    ramp_s: float  # seconds for the envelope to go from 0 to 1 (or back)

    @classmethod
    def from_cfg(cls, cfg: dict) -> "GaitPrior":
        if "gait_prior" not in cfg["env"]:
            return cls(0.0, 1.0)  # a run saved before the prior existed was trained without one
        c = cfg["env"]["gait_prior"]
        if not isinstance(c, dict):
            raise ConfigError("config key 'env.gait_prior' must be a mapping {amplitude, ramp_s}")
        amp, ramp = c.get("amplitude"), c.get("ramp_s")
        if not isinstance(amp, (int, float)) or not 0.0 <= amp <= 1.0:
            raise ConfigError(f"config key 'env.gait_prior.amplitude' must be a number in [0, 1] rad, got {amp!r}")
        if not isinstance(ramp, (int, float)) or ramp <= 0:
            raise ConfigError(f"config key 'env.gait_prior.ramp_s' must be a number > 0, got {ramp!r}")
        return cls(float(amp), float(ramp))

    @classmethod
    def from_dict(cls, d: dict) -> "GaitPrior":
        """From export metadata (``control.gait_prior``)."""
        return cls(float(d["amplitude"]), float(d["ramp_s"]))

    def to_dict(self) -> dict:
        return {"amplitude": self.amplitude, "ramp_s": self.ramp_s, "pattern": SWING_PATTERN.tolist(),
                "rule": "offset = envelope * amplitude * max(+-sin(2 pi phase), 0) * pattern (left +, right -)"}

    def envelope(self, envelope: np.ndarray, moving: np.ndarray, dt: float) -> np.ndarray:
        """One control step of the envelope toward 1 (moving) or 0, at most dt / ramp_s per step."""
        step = dt / self.ramp_s
        return envelope + np.minimum(np.maximum(moving - envelope, -step), step)  # stays in [0, 1]

    def leg_offsets(self, phase: np.ndarray, envelope: np.ndarray) -> np.ndarray:
        """(N, 12) leg target offsets, LEG_JOINTS order, for gait phases (N,) and envelopes (N,)."""
        wave = np.sin(2 * np.pi * phase)
        swing = np.stack([np.maximum(wave, 0.0), np.maximum(-wave, 0.0)], axis=1)  # (N, 2): left, right
        gain = (self.amplitude * envelope)[:, None] * swing
        return (gain[:, :, None] * SWING_PATTERN[None, None, :]).reshape(len(phase), 2 * len(SWING_PATTERN))


def is_moving(u: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """A command flag is set, or the shaped reference velocity has not yet come to rest: (N,) bool."""
    return (np.abs(u[:, :3]).max(axis=1) > 0) | (np.abs(reference[:, :3]).max(axis=1) > 1e-6)
