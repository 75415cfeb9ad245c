"""Leg odometry: the base's horizontal displacement from the stance foot's kinematics, a deployable position.

The teacher stops on its privileged position error (goal minus the true base position); a deployed robot does not
know its position. It does know each foot's position relative to the pelvis in world-aligned axes (the legs'
forward kinematics turned by the IMU orientation): while a foot stands still on the ground the base moves by
minus that foot's relative motion. ``advance`` integrates this from the stance foot, so the position goal can be
held against the odometry exactly as training holds it against the true position
(``commands.advance_position_goal``). The stance foot is the lower one while the reference moves; at rest, when
the base barely moves, it is the foot that moved least relative to the pelvis (the lower-foot rule took a foot
shuffling a few millimetres up for a stance sole tilted onto its toes, and drifted 0.14 m in a held squat where the
feet slid 0.015 m). It drifts where the stance foot slips (the probe's stance-slip column).
"""

from __future__ import annotations

import numpy as np

STANCE_SHARPNESS_M = 0.002  # height difference (m) over which the stance weight passes from one foot to the other
REST_SHARPNESS_M = 0.001  # at rest: difference in relative motion (m per step) over which it passes
# The stance rules an export may name (policy.json control.odometry_stance); the env trains with STANCE_RULE.
# "lower_foot" everywhere was the rule until session 9; format 4 records the rule, so its students deploy with theirs.
STANCE_RULE = "least_motion_at_rest"
LOWER_FOOT_RULE = "lower_foot"
STANCE_RULES = (LOWER_FOOT_RULE, STANCE_RULE)


def stance_weights(prev_foot_rel: np.ndarray, foot_rel: np.ndarray, at_rest: np.ndarray) -> np.ndarray:
    """(N,2) weights, summing to one, of each foot being the stance foot over one control step: the lower foot
    relative to the pelvis at its start, or, where ``at_rest`` (N,) (the reference velocity is zero), the foot whose
    horizontal position relative to the pelvis changed least."""
    dz = prev_foot_rel[:, 1, 2] - prev_foot_rel[:, 0, 2]  # right above left: the left foot stands
    left = 0.5 * (1.0 + np.tanh(dz / (2 * STANCE_SHARPNESS_M)))
    lower = np.stack([left, 1.0 - left], axis=1)
    moved = np.sum((foot_rel[:, :, :2] - prev_foot_rel[:, :, :2]) ** 2, axis=2)
    still = np.exp(-(moved - moved.min(axis=1, keepdims=True)) / (2 * REST_SHARPNESS_M**2))
    return np.where(np.asarray(at_rest, bool)[:, None], still / still.sum(axis=1, keepdims=True), lower)


def advance(xy: np.ndarray, prev_foot_rel: np.ndarray, foot_rel: np.ndarray, at_rest: np.ndarray) -> np.ndarray:
    """The odometry position (N,2) after one control step: minus the stance-weighted horizontal motion of the feet
    relative to the pelvis (``foot_rel``: (N,2,3) foot minus pelvis position, world axes, now and one step ago;
    ``at_rest``: (N,) the reference velocity in effect during the step is zero, gait.reference_at_rest)."""
    w = stance_weights(prev_foot_rel, foot_rel, at_rest)
    return xy - np.einsum("nk,nkd->nd", w, foot_rel[:, :, :2] - prev_foot_rel[:, :, :2])


def window_steps(span_s: float, dt: float) -> int:
    """Control steps in a span of time, at least one: the length of a ``WindowVelocity``."""
    return max(1, int(round(span_s / dt)))


def stance_window_steps(gait_period_s: float, dt: float) -> int:
    """Control steps in half a gait period: one stance, over which a foot switch's jolt averages out."""
    return window_steps(0.5 * gait_period_s, dt)


class WindowVelocity:
    """The mean velocity (N,2) of a position track over its last ``steps`` control steps.

    The per-step odometry velocity is as noisy as the signal while sidestepping (stance switches, sole slip: the
    probe's odometry-velocity column); its mean over one stance is what a stop can be judged by. A ring of the last
    ``steps`` positions, filled with the position at a reset, so the mean starts at zero and ramps in, the same in
    the env and in LmoController. The env also keeps one over a whole gait period of the base's track minus the
    integrated reference: the mean velocity error ``track_lin_vel_xy_mean_exp`` pays on.
    """

    def __init__(self, num: int, steps: int, dt: float):
        self.track = np.zeros((num, steps, 2))
        self.index = 0  # the slot holding the position ``steps`` steps ago, for every row (resets fill whole rows)
        self.span_s = steps * dt

    def reset(self, rows, xy: np.ndarray) -> None:
        self.track[rows] = np.asarray(xy, float)[:, None, :]

    def advance(self, xy: np.ndarray) -> np.ndarray:
        velocity = (xy - self.track[:, self.index]) / self.span_s
        self.track[:, self.index] = xy
        self.index = (self.index + 1) % self.track.shape[1]
        return velocity
