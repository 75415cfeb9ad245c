"""Leg odometry: the base's horizontal displacement from the stance foot's kinematics, a deployable position.

The teacher stops on its privileged position error (goal minus the true base position); a deployed robot does not
know its position. It does know each foot's position relative to the pelvis in world-aligned axes (the legs'
forward kinematics turned by the IMU orientation): while a foot stands still on the ground the base moves by
minus that foot's relative motion. ``advance`` integrates this from the lower foot (the one in stance), so the
position goal can be held against the odometry exactly as training holds it against the true position
(``commands.advance_position_goal``). It drifts only where the stance foot slips.
"""

from __future__ import annotations

import numpy as np

STANCE_SHARPNESS_M = 0.002  # height difference (m) over which the stance weight passes from one foot to the other


def stance_weights(foot_rel: np.ndarray) -> np.ndarray:
    """(N,2) weights, summing to one, of each foot being the stance foot: the lower foot relative to the pelvis."""
    dz = foot_rel[:, 1, 2] - foot_rel[:, 0, 2]  # right above left: the left foot stands
    left = 0.5 * (1.0 + np.tanh(dz / (2 * STANCE_SHARPNESS_M)))
    return np.stack([left, 1.0 - left], axis=1)


def advance(xy: np.ndarray, prev_foot_rel: np.ndarray, foot_rel: np.ndarray) -> np.ndarray:
    """The odometry position (N,2) after one control step: minus the stance-weighted horizontal motion of the feet
    relative to the pelvis (``foot_rel``: (N,2,3) foot minus pelvis position, world axes, now and one step ago)."""
    w = stance_weights(prev_foot_rel)
    return xy - np.einsum("nk,nkd->nd", w, foot_rel[:, :, :2] - prev_foot_rel[:, :, :2])
