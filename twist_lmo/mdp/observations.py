"""Observation terms: ``name(state) -> (N, size)`` in raw units; scale, noise and clip come from the schema.

Each term is registered with its size as a function of (num_joints, num_actions), so the schema is known
before any step runs and a term that returns another shape fails at start-up, by name.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from twist_lmo.commands import rotate_planar
from twist_lmo.mdp.state import State

TERMS: dict[str, tuple[Callable[[State], np.ndarray], Callable[[int, int], int]]] = {}


def term(size: int | Callable[[int, int], int]):
    size_fn = size if callable(size) else (lambda j, a, s=size: s)

    def register(fn):
        TERMS[fn.__name__] = (fn, size_fn)
        return fn

    return register


# --- deployable (policy group) -------------------------------------------------------------------------------
@term(4)
def command(s: State) -> np.ndarray:
    """The LMO command u = [s_x, s_y, s_psi, h*] as the planner sent it."""
    return s.command


@term(4)
def reference(s: State) -> np.ndarray:
    """The shaped reference [vx, vy, wz, h]: a deterministic function of the command stream (see commands.py)."""
    return s.reference


@term(1)
def heading_error(s: State) -> np.ndarray:
    """The integrated reference heading minus the measured yaw (leashed, commands.advance_heading_goal)."""
    return s.heading_error[:, None]


@term(2)
def gait_clock(s: State) -> np.ndarray:
    phase = 2 * np.pi * s.gait_phase
    return np.stack([np.sin(phase), np.cos(phase)], axis=1)


@term(3)
def base_ang_vel(s: State) -> np.ndarray:
    return s.base_ang_vel


@term(3)
def projected_gravity(s: State) -> np.ndarray:
    return s.projected_gravity


@term(lambda j, a: j)
def joint_pos_rel(s: State) -> np.ndarray:
    return s.joint_pos_rel


@term(lambda j, a: j)
def joint_vel(s: State) -> np.ndarray:
    return s.joint_vel


@term(lambda j, a: a)
def last_action(s: State) -> np.ndarray:
    return s.action


@term(2)
def odometry_position_error(s: State) -> np.ndarray:
    """The integrated reference position minus the leg-odometry position (stance-foot kinematics and the IMU,
    twist_lmo/odometry.py), heading frame: the deployable twin of the privileged ``position_error``."""
    return s.odometry_position_error


@term(2)
def odometry_lin_vel(s: State) -> np.ndarray:
    """The leg odometry's horizontal velocity over the last control step, heading frame: the deployable twin of the
    privileged ``base_lin_vel``, which the teacher's stops rest on and the student cannot recover from the noisy
    ``odometry_position_error`` (its frame-to-frame noise alone spans ±2 m/s)."""
    return s.odometry_lin_vel


@term(2)
def odometry_stance_vel(s: State) -> np.ndarray:
    """The leg odometry's mean horizontal velocity over the last half gait period (one stance), heading frame: the
    per-step ``odometry_lin_vel`` without its stance-switch jolts (as large as the signal while sidestepping), at the
    cost of a lag of a quarter period."""
    return s.odometry_stance_vel


# --- privileged (teacher / critic only) ----------------------------------------------------------------------
@term(3)
def base_lin_vel(s: State) -> np.ndarray:
    return s.base_lin_vel


@term(2)
def position_error(s: State) -> np.ndarray:
    """The integrated reference position minus the base position, heading frame (leashed)."""
    return s.position_error


@term(2)
def lin_vel_error_mean(s: State) -> np.ndarray:
    """The base velocity minus the reference, averaged over the last gait period, heading frame: what
    ``track_lin_vel_xy_mean_exp`` pays on, a window the critic cannot see otherwise."""
    return s.lin_vel_error_mean


@term(1)
def base_height(s: State) -> np.ndarray:
    return s.base_pos[:, 2:3]


@term(2)
def com_offset(s: State) -> np.ndarray:
    """The whole-body CoM minus the feet's midpoint, horizontal, heading frame (m). With ``com_lin_vel``, what tells a
    push (the CoM at 0.22-0.53 m/s within 0.3 s) from the protocol's arm motion (at most 0.21 m/s, t70's traces): the
    pelvis, which ``base_lin_vel`` measures, reaches 0.36 m/s under the arms alone."""
    return rotate_planar(s.com[:, :2] - s.foot_pos[:, :, :2].mean(axis=1), -s.yaw)


@term(2)
def com_lin_vel(s: State) -> np.ndarray:
    """The whole-body CoM's horizontal velocity, heading frame (m/s)."""
    return rotate_planar(s.com_vel[:, :2], -s.yaw)


@term(2)
def foot_contact_forces(s: State) -> np.ndarray:
    return s.foot_force


@term(2)
def foot_heights(s: State) -> np.ndarray:
    return s.foot_pos[:, :, 2]


@term(1)
def friction(s: State) -> np.ndarray:
    return s.friction


@term(4)
def mass_and_com(s: State) -> np.ndarray:
    """Link-mass scale and torso CoM offset (m)."""
    return np.concatenate([s.link_mass_scale, s.torso_com_offset], axis=1)


@term(2)
def gain_scales(s: State) -> np.ndarray:
    return np.concatenate([s.kp_scale, s.kd_scale], axis=1)


@term(3)
def payloads(s: State) -> np.ndarray:
    return s.payload


@term(1)
def action_delay(s: State) -> np.ndarray:
    return s.action_delay[:, None].astype(np.float64)
