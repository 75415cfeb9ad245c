"""Reward terms: ``name(state, **params) -> (N,)``. The env sums ``weight * term * dt`` over the terms in config.

Positive terms are rewards (weight > 0), penalties are non-negative magnitudes given a negative weight. Terms
that only make sense while walking or while standing are gated by ``state.moving``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from twist_lmo.mdp.state import State
from twist_lmo.robot import JOINTS, LEG_JOINTS

TERMS: dict[str, Callable[..., np.ndarray]] = {}


def term(fn):
    TERMS[fn.__name__] = fn
    return fn


def _joint_index(names) -> np.ndarray:
    unknown = [n for n in names if n not in JOINTS]
    if unknown:
        raise ValueError(f"unknown joint names {unknown}")
    return np.array([JOINTS.index(n) for n in names], np.int64)  # (an empty list must still index)


# --- task ---------------------------------------------------------------------------------------------------
@term
def track_lin_vel_xy_exp(s: State, sigma: float = 0.35) -> np.ndarray:
    err = np.sum((s.reference[:, :2] - s.base_lin_vel[:, :2]) ** 2, axis=1)
    return np.exp(-err / sigma**2)


@term
def track_lin_vel_xy_mean_exp(s: State, sigma: float = 0.1) -> np.ndarray:
    """Walk at the asked speed on average: the velocity error over the last gait period, where the gait's own sway
    cancels. The per-step kernels mostly see that sway: on t84's forward walk (per-step error SD 0.08 m/s forward, 0.12
    sideways) the fine one (sigma 0.15) averages 0.49, and its 0.036 m/s mean lag alone would cost it 6 %."""
    return np.exp(-np.sum(s.lin_vel_error_mean**2, axis=1) / sigma**2)


@term
def track_ang_vel_z_exp(s: State, sigma: float = 0.35) -> np.ndarray:
    return np.exp(-((s.reference[:, 2] - s.base_ang_vel[:, 2]) ** 2) / sigma**2)


@term
def track_height_exp(s: State, sigma: float = 0.05) -> np.ndarray:
    return np.exp(-((s.reference[:, 3] - s.base_pos[:, 2]) ** 2) / sigma**2)


@term
def track_height_squat_exp(s: State, sigma: float = 0.03) -> np.ndarray:
    """``track_height_exp`` paid only while told to hold a squat (no flag, h* a squat's: ``squat_commanded``). t80's
    fine height kernel at twice its weight everywhere held the squat 0.015 m off (median; t79 0.029) but cost the walk
    11 falls in 140; this pays the squat's depth alone (t81: 0.014 m, 3 falls; docs/teacher.md, sessions 46-47)."""
    return track_height_exp(s, sigma) * (~s.moving & s.squat_commanded)


@term
def track_heading_exp(s: State, sigma: float = 0.3) -> np.ndarray:
    """Face the integrated reference heading: holds the heading while standing and ends a turn where told."""
    return np.exp(-(s.heading_error**2) / sigma**2)


@term
def track_position_exp(s: State, sigma: float = 0.3) -> np.ndarray:
    """Be where the integrated reference velocity leads: stops where told, no drift."""
    return np.exp(-np.sum(s.position_error**2, axis=1) / sigma**2)


@term
def track_position_cross_exp(s: State, sigma: float = 0.3) -> np.ndarray:
    """Stay on the line the reference walks: the position error across the reference velocity (all of it while the
    reference is at rest). In the full-error kernel a walk's lag along its line shrinks the pull against a drift
    sideways; here the lag does not count, so holding the line can be paid without paying for catching up."""
    v = s.reference[:, :2]
    along = np.sum(s.position_error * v, axis=1, keepdims=True) / np.maximum(np.sum(v**2, axis=1, keepdims=True), 1e-6) * v
    return np.exp(-np.sum((s.position_error - along) ** 2, axis=1) / sigma**2)


# --- base stability -----------------------------------------------------------------------------------------
@term
def lin_vel_z_l2(s: State) -> np.ndarray:
    return s.base_lin_vel[:, 2] ** 2


@term
def ang_vel_xy_l2(s: State) -> np.ndarray:
    return np.sum(s.base_ang_vel[:, :2] ** 2, axis=1)


@term
def flat_orientation_l2(s: State) -> np.ndarray:
    return np.sum(s.projected_gravity[:, :2] ** 2, axis=1)


@term
def base_roll_l2(s: State) -> np.ndarray:
    """The sideways tilt alone: the rock of a single-support gait, without taxing the forward lean a walk wants
    (session 36's t62 flattened the rock with ``flat_orientation_l2`` and walked forward a quarter slow)."""
    return s.projected_gravity[:, 1] ** 2


@term
def roll_rate_l2(s: State) -> np.ndarray:
    """The roll rate alone: how fast the tilt that ``base_roll_l2`` charges changes."""
    return s.base_ang_vel[:, 0] ** 2


# --- smoothness and effort ----------------------------------------------------------------------------------
@term
def action_rate_l2(s: State) -> np.ndarray:
    return np.sum((s.action - s.prev_action) ** 2, axis=1)


@term
def action_acc_l2(s: State) -> np.ndarray:
    return np.sum((s.action - 2 * s.prev_action + s.prev_prev_action) ** 2, axis=1)


@term
def joint_acc_l2(s: State) -> np.ndarray:
    return np.sum(s.joint_acc[:, : len(LEG_JOINTS)] ** 2, axis=1)


@term
def joint_torques_l2(s: State) -> np.ndarray:
    return np.sum(s.joint_torque[:, : len(LEG_JOINTS)] ** 2, axis=1)


@term
def joint_power_l1(s: State) -> np.ndarray:
    n = len(LEG_JOINTS)
    return np.sum(np.abs(s.joint_torque[:, :n] * s.joint_vel[:, :n]), axis=1)


@term
def joint_pos_limits(s: State) -> np.ndarray:
    """Distance beyond the soft joint limits (a fraction of the model's ranges, env.soft_joint_limit)."""
    lo, hi = s.joint_soft_limits[:, 0], s.joint_soft_limits[:, 1]
    return np.sum(np.clip(lo - s.joint_pos, 0, None) + np.clip(s.joint_pos - hi, 0, None), axis=1)


@term
def joint_deviation_l1(s: State, joints: list[str] = ()) -> np.ndarray:
    idx = _joint_index(joints)
    return np.sum(np.abs(s.joint_pos_rel[:, idx]), axis=1)


# --- feet and gait ------------------------------------------------------------------------------------------
@term
def feet_air_time(s: State, threshold: float = 0.3) -> np.ndarray:
    """Reward steps longer than ``threshold`` at each touchdown, while walking."""
    r = np.sum((s.feet_air_time - threshold) * s.first_contact, axis=1)
    return r * s.moving


@term
def feet_phase(s: State, swing_height: float = 0.08, sigma: float = 0.03) -> np.ndarray:
    """Foot heights follow the gait clock while walking: left swings in [0, 0.5), right in [0.5, 1)."""
    phases = np.stack([s.gait_phase, np.mod(s.gait_phase + 0.5, 1.0)], axis=1)
    swing = phases < 0.5
    target = np.where(swing, swing_height * np.sin(2 * np.pi * phases), 0.0)
    err = np.sum((s.foot_pos[:, :, 2] - target) ** 2, axis=1)
    return np.exp(-err / sigma**2) * s.moving


@term
def feet_slip(s: State) -> np.ndarray:
    speed2 = np.sum(s.foot_vel[:, :, :2] ** 2, axis=2)
    return np.sum(speed2 * s.foot_contact, axis=1)


@term
def stand_still(s: State, push_recovery_s: float = 0.0) -> np.ndarray:
    """While told to stand (no flag, reference at rest): feet stay down and still. Within ``push_recovery_s`` of a
    push the feet are free, as in ``touchdowns_at_rest``: a robot pushed while standing may have to step. Off in the
    default: t68 with both fell under the protocol's push more often than the default (docs/teacher.md, session 40)."""
    lift = np.sum(np.clip(s.foot_pos[:, :, 2], 0, None), axis=1) * 10.0
    motion = np.sum(np.abs(s.foot_vel), axis=(1, 2))
    return (lift + motion) * (~s.moving & (s.push_age >= push_recovery_s))


@term
def touchdowns_at_rest(s: State, push_recovery_s: float = 0.0, max_arm_speed: float = np.inf) -> np.ndarray:
    """Steps taken while told to stand, what lmo_basic's ``extra_touchdowns`` counts (at most 2 per stop allowed):
    ``stand_still`` charges a foot's lift and motion but not the step itself, and a third step after a stop was
    most of t55's misses (docs/teacher.md, session 33). Steps within ``push_recovery_s`` of a push, or while the
    upper body is told to move faster than ``max_arm_speed`` (rad/s), stay free, so that recovery steps cost nothing
    (the arms' targets, not their measured motion, which a step itself could shake). Both are off in the default:
    neither was shown to keep a robot up (t58-t60; docs/teacher.md, sessions 34-35)."""
    quiet = ~s.moving & (s.push_age >= push_recovery_s) & (s.upper_body_speed <= max_arm_speed)
    return np.sum(s.touchdown, axis=1) * quiet


@term
def feet_flat_l2(s: State) -> np.ndarray:
    """Soles in contact parallel to the ground (WholeBodyVLA's "feet flat"): a squatting policy otherwise ran one
    ankle into its dorsiflexion limit and stood on that foot's toes, 6-10 degrees tilted, and stepped (t15 at
    iteration 520). Swing feet are free (lateral steps tilt them up to 15 degrees)."""
    return np.sum(np.sum(s.foot_up[:, :, :2] ** 2, axis=2) * s.foot_contact, axis=1)


@term
def com_over_feet_l2(s: State) -> np.ndarray:
    """While told to stand (squats included): the whole-body CoM over the feet's midpoint, squared horizontal
    distance in m. t16 squatted flat-footed and then tipped backward rising, its CoM 0.07-0.10 m behind the feet."""
    offset = s.com[:, :2] - s.foot_pos[:, :, :2].mean(axis=1)
    return np.sum(offset**2, axis=1) * ~s.moving


@term
def feet_lateral_distance(s: State, min_distance: float = 0.16) -> np.ndarray:
    """Penalise feet closer than ``min_distance`` sideways, in the heading frame."""
    d = s.foot_pos[:, 0, :2] - s.foot_pos[:, 1, :2]
    lateral = -np.sin(s.yaw) * d[:, 0] + np.cos(s.yaw) * d[:, 1]
    return np.clip(min_distance - lateral, 0, None)


@term
def termination(s: State) -> np.ndarray:
    return s.terminated.astype(np.float64)
