"""Command probe: ``python -m twist_lmo.probe <expid | exported-dir> [--checkpoint N] [--hold S]``.

Holds each LMO command for ``--hold`` seconds (one env per command, evaluation physics) and prints what the
robot did: mean body velocity and yaw rate over the hold after the reference ramp, final pelvis height, final
heading error against the integrated reference (leashed to the goal's 0.5 rad), falls, the highest foot lift
(a policy that never lifts a foot cannot walk, whatever its return), and after the ramp the largest tilt of a sole
on the ground and the smallest ankle-pitch margin to its soft limit (a squat held on one foot's toes, with that
ankle at its limit, steps), and the distance travelled with the leg odometry's final error against it
(twist_lmo/odometry.py: what a student's ``odometry_position_error`` rests on) beside the stance slip: the summed
horizontal motion of whichever sole moved least at each step, the drift no choice of stance foot can avoid (a
drift well above it is the odometry choosing the wrong foot; near it, the gait's feet slide), and the RMS errors of
the odometry's velocity (``odometry_lin_vel``) and of its mean over the last stance (``odometry_stance_vel``)
against the true horizontal velocity after the ramp; and how much the walk rocks the body: the pelvis roll's range
(peak to peak) and the torso's angular speed RMS after the ramp; and the policy's own knee offset after the ramp
(action_scale x its knee actions, left and right averaged): on the squat, how far it bends past (+) or straightens
against (-) the gait prior's squat posture (t78 straightened 0.50 rad here and stood 0.08 m high; docs/teacher.md,
session 45).
A quicker and more telling read of a training run than its return: does it step, walk, turn and squat when told?
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from twist_lmo.commands import primitive_command, rotate_planar
from twist_lmo.config import ConfigError
from twist_lmo.env import LmoEnv
from twist_lmo.eval import evaluation_config, load_target
from twist_lmo.robot import JOINTS
from twist_lmo.runs import RunError

RAMP_S = 1.5  # the reference reaches cruise speed within this; velocities are averaged after it
ANKLE_PITCH = [JOINTS.index(n) for n in ("left_ankle_pitch_joint", "right_ankle_pitch_joint")]
KNEES = [JOINTS.index(n) for n in ("left_knee_joint", "right_knee_joint")]  # legs lead JOINTS, so also action columns


# name -> (primitive, sign): each held command is the one a planner sends for that primitive
PROBES = {
    "stand": ("stabilize", 1), "forward": ("approach", 1), "backward": ("approach", -1), "left": ("sidestep_align", 1),
    "right": ("sidestep_align", -1), "turn_left": ("turn_to_target", 1), "turn_right": ("turn_to_target", -1),
    "squat": ("squat_place", 1),
}


def ankle_margin(s) -> np.ndarray:
    """(N,) smallest distance of an ankle pitch to its soft limit, rad (negative beyond it)."""
    q, (lo, hi) = s.joint_pos[:, ANKLE_PITCH], s.joint_soft_limits[ANKLE_PITCH].T
    return np.minimum(q - lo, hi - q).min(axis=1)


def pelvis_roll_deg(s) -> np.ndarray:
    """(N,) pelvis roll from the body-frame gravity direction, degrees (positive: the left side up)."""
    g = s.projected_gravity
    return np.degrees(np.arctan2(-g[:, 1], -g[:, 2]))


def run_probe(policy, cfg: dict, hold_s: float = 5.0, threads: int | None = None) -> dict[str, dict[str, float]]:
    """Per command: the reference it asks for and the measured mean vx, vy (body frame), yaw rate, final height,
    highest foot lift (m above the sole's standing height), largest tilt of a sole in contact (degrees) and
    smallest ankle-pitch margin to the soft joint limit (rad, negative beyond it) after the ramp, whether it
    fell, the distance travelled (m), how far the leg odometry ends from the true position (m), the stance slip
    (m, module docstring), the RMS errors of the odometry's velocity and of its stance mean after the ramp (m/s), and
    after the ramp the pelvis roll's range (degrees, peak to peak), the torso's angular speed RMS (rad/s) and the
    policy's mean knee offset (rad) until a fall."""
    env = LmoEnv(evaluation_config(cfg, 8, hold_s + 1.0), seed=2000, threads=threads)
    env.schema.check_compatible(policy.schema, policy.obs_groups, what="policy")
    spec = env.command_spec
    u = np.array([primitive_command(prim, spec, sign) for prim, sign in PROBES.values()])
    ids = np.arange(len(u))
    obs = env.reset()
    env.commands.set_external(ids, u)
    policy.reset(np.ones(len(u), bool))
    steps, settle = int(round(hold_s / env.dt)), int(round(RAMP_S / env.dt))
    vel, odometry_vel_error, stance_vel_error, torso_speed_sq, fell = [], [], [], [], np.zeros(len(u), bool)
    sole0, start = env.state.foot_pos[:, :, 2].copy(), env.state.base_pos[:, :2].copy()
    lift, tilt, margin = np.zeros(len(u)), np.zeros(len(u)), ankle_margin(env.state)
    slip = np.zeros((len(u), 2))
    roll_lo, roll_hi = np.full(len(u), np.inf), np.full(len(u), -np.inf)
    knee_sum, knee_ticks = np.zeros(len(u)), np.zeros(len(u))
    for k in range(steps):
        obs, _, dones, extras = env.step(policy.act(obs))
        fell |= dones & ~extras["time_outs"]
        policy.reset(dones)
        env.commands.set_external(ids, u)
        s = env.state
        moved = np.where(dones[:, None, None], 0.0, s.foot_vel[:, :, :2] * env.dt)  # each sole this step; a reset is no slip
        slip += moved[ids, np.linalg.norm(moved, axis=2).argmin(axis=1)]
        lift = np.where(fell, lift, np.maximum(lift, (s.foot_pos[:, :, 2] - sole0).max(axis=1)))
        if k >= settle:
            vel.append(np.concatenate([s.base_lin_vel[:, :2], s.base_ang_vel[:, 2:3]], axis=1))
            true_vel = rotate_planar(np.einsum("nij,nj->ni", s.base_rot, s.base_lin_vel)[:, :2], -s.yaw)  # heading frame
            odometry_vel_error.append(np.sum((s.odometry_lin_vel - true_vel) ** 2, axis=1))
            stance_vel_error.append(np.sum((s.odometry_stance_vel - true_vel) ** 2, axis=1))
            up = np.clip(s.foot_up[:, :, 2], -1.0, 1.0)
            tilt = np.where(fell, tilt, np.maximum(tilt, np.where(s.foot_contact, np.degrees(np.arccos(up)), 0.0).max(axis=1)))
            margin = np.where(fell, margin, np.minimum(margin, ankle_margin(s)))
            roll = pelvis_roll_deg(s)
            roll_lo, roll_hi = np.where(fell, roll_lo, np.minimum(roll_lo, roll)), np.where(fell, roll_hi, np.maximum(roll_hi, roll))
            torso_speed_sq.append(np.sum(s.torso_ang_vel**2, axis=1))
            knee_sum += np.where(fell, 0.0, env.action_scale * s.action[:, KNEES].mean(axis=1))
            knee_ticks += ~fell
    mean = np.mean(vel, axis=0)
    odometry_vel_rms, stance_vel_rms = np.sqrt(np.mean(odometry_vel_error, axis=0)), np.sqrt(np.mean(stance_vel_error, axis=0))
    travel = np.linalg.norm(env.state.base_pos[:, :2] - start, axis=1)
    drift = np.linalg.norm(env.odometry_xy - env.state.base_pos[:, :2], axis=1)
    target = u[:, :3] * spec.cruise
    roll_range = np.where(roll_hi >= roll_lo, roll_hi - roll_lo, 0.0)  # 0 where it fell before the ramp ended, like tilt
    torso_speed_rms = np.sqrt(np.mean(torso_speed_sq, axis=0))
    return {
        name: {
            "target_vx": target[i, 0], "vx": mean[i, 0],
            "target_vy": target[i, 1], "vy": mean[i, 1],
            "target_wz": target[i, 2], "wz": mean[i, 2],
            "target_h": u[i, 3], "h": float(env.state.base_pos[i, 2]), "heading_error": float(env.state.heading_error[i]),
            "foot_lift": float(lift[i]), "sole_tilt_deg": float(tilt[i]), "ankle_margin": float(margin[i]), "fell": float(fell[i]),
            "travel": float(travel[i]), "odometry_drift": float(drift[i]), "stance_slip": float(np.linalg.norm(slip[i])),
            "odometry_vel_rms": float(odometry_vel_rms[i]), "stance_vel_rms": float(stance_vel_rms[i]),
            "roll_range_deg": float(roll_range[i]), "torso_ang_speed_rms": float(torso_speed_rms[i]),
            "knee_offset": float(knee_sum[i] / max(knee_ticks[i], 1.0)),
        }
        for i, name in enumerate(PROBES)
    }


def format_probe(result: dict[str, dict[str, float]]) -> str:
    lines = ["| command | vx (target) | vy (target) | yaw rate (target) | height (target) | heading error | foot lift | stance sole tilt (°) | ankle margin | travel (m) | odometry drift (m) | stance slip (m) | odometry velocity RMS error (m/s) | its stance mean's (m/s) | pelvis roll range (°) | torso angular speed RMS (rad/s) | knee offset (rad) | fell |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in result.items():
        lines.append(
            f"| {name} | {r['vx']:+.3f} ({r['target_vx']:+.2f}) | {r['vy']:+.3f} ({r['target_vy']:+.2f}) | "
            f"{r['wz']:+.3f} ({r['target_wz']:+.2f}) | {r['h']:.3f} ({r['target_h']:.2f}) | {r['heading_error']:+.3f} | {r['foot_lift']:.3f} | {r['sole_tilt_deg']:.1f} | {r['ankle_margin']:+.3f} | {r['travel']:.2f} | {r['odometry_drift']:.3f} | {r['stance_slip']:.3f} | {r['odometry_vel_rms']:.3f} | {r['stance_vel_rms']:.3f} | {r['roll_range_deg']:.1f} | {r['torso_ang_speed_rms']:.2f} | {r['knee_offset']:+.3f} | {'yes' if r['fell'] else 'no'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.probe", description=__doc__.splitlines()[0])
    p.add_argument("target", help="experiment id, run folder, or exported directory")
    p.add_argument("--checkpoint", type=int, default=None)
    p.add_argument("--hold", type=float, default=5.0, help="seconds each command is held")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    try:
        if args.hold <= RAMP_S:
            raise ConfigError(f"--hold must exceed the {RAMP_S} s reference ramp, got {args.hold}")
        policy, _, label = load_target(args.target, args.checkpoint)
        result = run_probe(policy, policy.cfg, args.hold, args.threads)
    except (ConfigError, RunError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{label}, each command held {args.hold:g} s (velocities averaged after {RAMP_S} s):")
    print(format_probe(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
