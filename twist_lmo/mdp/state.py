"""The batched state every observation, reward and termination term reads: arrays of shape (N, ...)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class State:
    base_pos: np.ndarray  # (N,3) world
    base_quat: np.ndarray  # (N,4) w x y z
    base_rot: np.ndarray  # (N,3,3) body → world
    yaw: np.ndarray  # (N,)
    base_lin_vel: np.ndarray  # (N,3) body frame
    base_ang_vel: np.ndarray  # (N,3) body frame
    projected_gravity: np.ndarray  # (N,3) body frame, unit
    joint_pos: np.ndarray  # (N,J)
    joint_pos_rel: np.ndarray  # (N,J) minus the default pose
    joint_soft_limits: np.ndarray  # (J,2) soft position limits
    joint_vel: np.ndarray  # (N,J)
    joint_acc: np.ndarray  # (N,J) finite difference over one control step
    joint_torque: np.ndarray  # (N,J) actuator forces
    foot_pos: np.ndarray  # (N,2,3) world
    foot_vel: np.ndarray  # (N,2,3) world, finite difference
    foot_up: np.ndarray  # (N,2,3) world direction of each sole's normal (0, 0, 1 when flat)
    foot_force: np.ndarray  # (N,2) normal contact force
    foot_contact: np.ndarray  # (N,2) bool
    first_contact: np.ndarray  # (N,2) bool: contact force rose above the threshold this step
    touchdown: np.ndarray  # (N,2) bool: a step ended this step (first contact after a lift, footsteps.py)
    feet_air_time: np.ndarray  # (N,2) s airborne before this touchdown (or so far)
    com: np.ndarray  # (N,3) whole-body centre of mass, world
    com_vel: np.ndarray  # (N,3) its velocity, world, finite difference over one control step
    torso_ang_vel: np.ndarray  # (N,3) torso angular velocity, world
    command: np.ndarray  # (N,4) u = [s_x, s_y, s_psi, h*]
    reference: np.ndarray  # (N,4) shaped [vx, vy, wz, h]
    heading_error: np.ndarray  # (N,) heading goal - yaw, rad (commands.advance_heading_goal)
    position_error: np.ndarray  # (N,2) position goal - base xy, in the heading frame, m
    odometry_position_error: np.ndarray  # (N,2) the same goal held against the leg odometry (odometry.py), heading frame, m
    odometry_lin_vel: np.ndarray  # (N,2) the leg odometry's displacement over the last control step / dt, heading frame, m/s
    odometry_stance_vel: np.ndarray  # (N,2) its mean over the last half gait period (one stance), heading frame, m/s
    odometry_xy: np.ndarray  # (N,2) the leg odometry's base position, world, m (equal to base_pos at reset)
    lin_vel_error_mean: np.ndarray  # (N,2) base velocity minus reference, averaged over the last gait period, heading frame, m/s
    moving: np.ndarray  # (N,) bool: a flag is set or the reference has not yet come to rest
    squat_commanded: np.ndarray  # (N,) bool: h* asks for a squat (commands.squat_commanded)
    push_age: np.ndarray  # (N,) s since training's last push on the env began (inf before one; evaluation's are not counted)
    upper_body_speed: np.ndarray  # (N,) rad/s: how fast the upper-body targets move (norm over the 11 joints, upper_body.py)
    gait_phase: np.ndarray  # (N,) in [0, 1)
    action: np.ndarray  # (N,A) policy output this step
    prev_action: np.ndarray
    prev_prev_action: np.ndarray
    # Privileged context (randomization), all (N, k)
    friction: np.ndarray
    link_mass_scale: np.ndarray
    torso_com_offset: np.ndarray
    kp_scale: np.ndarray
    kd_scale: np.ndarray
    payload: np.ndarray  # (N,3) left hand, right hand, torso kg
    action_delay: np.ndarray  # (N,) control steps
    terminated: np.ndarray | None = None  # filled by the termination terms
