"""Playing one scenario against one robot, the way a planner does, and scoring it.

The same player drives the in-process evaluation (one player per env of a batch) and sim2sim's command server
(one player, robot state from Redis). Per control tick it is asked for a command, then told the robot state.

Goal pose. The player keeps the pose the robot *should* reach: it starts at the robot's start pose; a timed
segment advances it by the integral of the shaped reference (WholeBodyVLA's "integrated command"); a
conditional segment (``until``) moves it by exactly the requested distance or angle. The planner is closed-loop
and knows the command spec: it sends the stop as soon as the robot's remaining distance to the goal is within
the reference's braking distance, so a perfect tracker stops exactly on the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twist_lmo.commands import CommandSpec, rotate_planar, shape_reference, wrap_angle
from twist_lmo.suite import Scenario
from twist_lmo.upper_body import CLIP_DURATIONS, CLIP_NAMES, clip_pose, interpolate_clips

SETTLE_SPEED = 0.05  # m/s and rad/s below which the robot counts as still
# one row per tick (ScenarioPlayer.samples; ``trace_rows`` adds the primitive): the robot after the tick (world frame;
# goal_error_x/y in the heading frame) and what the planner had sent and shaped for it
SAMPLE_COLUMNS = ("t", "x", "y", "yaw", "planar_speed", "yaw_rate", "height", "com_x", "com_y", "torso_ang_vel",
                  "touchdowns", "at_rest", "flags_zero", "odometry_x", "odometry_y", "u_x", "u_y", "u_yaw", "u_height",
                  "ref_vx", "ref_vy", "ref_wz", "ref_height", "past_goal_m", "past_goal_rad", "goal_error_x",
                  "goal_error_y")
PUSH_DURATION_S = 0.2


def past_goal(goal: tuple, xy: np.ndarray, yaw: float) -> float:
    """How far the robot is past a conditional goal, negative before it: ("distance", target_xy, unit direction) in m
    along the direction, or ("heading", target_yaw, turn sign) in rad along the turn."""
    kind, target, direction = goal
    if kind == "distance":
        return float(np.dot(xy - target, direction))
    return float(wrap_angle(direction * (yaw - target)))


@dataclass
class RobotSample:
    """What the player needs of the robot after a tick (world frame)."""

    xy: np.ndarray  # (2,)
    yaw: float
    planar_speed: float
    yaw_rate: float
    height: float
    com_xy: np.ndarray  # (2,)
    torso_ang_vel: np.ndarray  # (3,)
    touchdowns: int  # feet that touched down this tick
    fell: bool
    odometry_xy: np.ndarray | None = None  # (2,) the leg odometry's position (docs/commands.md), where it is known
    goal_error: np.ndarray | None = None  # (2,) the policy's position goal minus the base, heading frame, where known


@dataclass
class Tick:
    u: np.ndarray  # (4,) command
    primitive: str
    upper_body: np.ndarray | None  # (11,) deviation from the default pose, or None for the default pose
    payload: tuple[float, float, float]
    wrench: np.ndarray  # (6,) world frame, on the scenario's push body (suite.PUSH_BODIES; the torso by default)


class ScenarioPlayer:
    def __init__(self, scenario: Scenario, spec: CommandSpec, start_xy: np.ndarray, start_yaw: float, seed: int = 0):
        self.scenario = scenario
        self.spec = spec
        self.dt = spec.dt
        self.rng = np.random.default_rng(seed)
        self.ref = np.array([[0.0, 0.0, 0.0, spec.stand_height]])
        self.goal_xy = np.asarray(start_xy, float).copy()
        self.goal_yaw = float(start_yaw)
        self.t = 0.0
        self.seg_index = 0
        self.seg_t = 0.0
        self.stop_sent = False  # conditional segment: stop has been sent
        self.goal_locked = False  # a stop's deceleration belongs to its conditional target
        self.done = False
        self.fell = False
        self.timed_out = False
        self.samples: list[tuple] = []  # SAMPLE_COLUMNS
        self.sample_primitives: list[str] = []
        self.overshoot_m = 0.0
        self.overshoot_rad = 0.0
        # stopped conditional goals (past_goal's tuples) still watched for overshoot, by kind ("distance",
        # "heading"), each until a later segment moves on its axes again
        self._overshoot_watch: dict[str, tuple] = {}
        self.height_errors: list[float] = []
        self._height_window: list[float] = []
        self.last_stop_t: float | None = None
        self.push_wrench = np.zeros(6)
        self.next_push_t = float(scenario.pushes.get("interval_s", np.inf))
        self.push_until = -1.0
        self._start_segment()

    # --- schedule -----------------------------------------------------------------------------------------
    @property
    def segment(self):
        return self.scenario.segments[self.seg_index]

    def _start_segment(self) -> None:
        seg = self.segment
        self.seg_t = 0.0
        self.stop_sent = False
        self._height_window = []
        self.u = seg.u.copy()
        if np.any(seg.u[:2]):
            self._overshoot_watch.pop("distance", None)
        if seg.u[2]:
            self._overshoot_watch.pop("heading", None)
        if seg.conditional:
            if seg.until_distance_m is not None:
                axis = 0 if seg.u[0] != 0 else 1
                local = np.zeros((1, 2))
                local[0, axis] = np.sign(seg.u[axis])
                direction = rotate_planar(local, np.array([self.goal_yaw]))[0]
                self.conditional_goal = ("distance", self.goal_xy + direction * seg.until_distance_m, direction)
                self.axis = axis
            else:
                sign = float(np.sign(seg.u[2]))
                self.conditional_goal = ("heading", self.goal_yaw + sign * seg.until_heading_rad, sign)
                self.axis = 2

    def _braking(self, axis: int) -> float:
        """Distance (or angle) the shaped reference still covers if the flag is dropped now."""
        v = abs(float(self.ref[0, axis]))
        a = float(self.spec.accel[axis])
        return v * v / (2 * a) + v * self.dt / 2

    def _advance_segment(self) -> None:
        seg = self.segment
        if seg.conditional and self.stop_sent:
            pass
        elif not seg.conditional and self.seg_t >= seg.duration_s - 1e-9:
            if self._height_window:
                self.height_errors.append(float(np.mean(self._height_window)))
        else:
            return
        if seg.conditional:
            # the goal moves by exactly the requested amount once the stop is sent
            kind, target, _ = self.conditional_goal
            if kind == "distance":
                self.goal_xy = target.copy()
            else:
                self.goal_yaw = target
        if self.seg_index + 1 >= len(self.scenario.segments):
            self.done = True
            return
        self.seg_index += 1
        self._start_segment()

    # --- per tick -----------------------------------------------------------------------------------------
    def command(self) -> Tick:
        """The command for the coming tick (call once per tick, then ``observe``)."""
        return Tick(self.u.copy(), self.segment.primitive, self._upper_body(), self.scenario.payload, self._wrench())

    def _upper_body(self) -> np.ndarray | None:
        ub = self.scenario.upper_body
        if not ub:
            return None
        if "pose" in ub:
            return clip_pose(ub["pose"])
        clips = ub["clips"]
        t = self.t * ub["speed"]
        cycle = np.array([CLIP_NAMES.index(c) for c in clips])
        durations = CLIP_DURATIONS[cycle]
        t_mod = t % durations.sum()
        k = int(np.searchsorted(np.cumsum(durations), t_mod, side="right"))
        k = min(k, len(cycle) - 1)
        t_in = t_mod - (np.cumsum(durations)[k] - durations[k])
        return ub["amplitude"] * interpolate_clips(cycle[k : k + 1], np.array([t_in]))[0]

    def _wrench(self) -> np.ndarray:
        p = self.scenario.pushes
        if not p:
            return np.zeros(6)
        if self.t >= self.next_push_t:
            ang = self.rng.uniform(-np.pi, np.pi)
            f = float(p["force_n"]) * self.rng.uniform(0.5, 1.0)
            tz = float(p.get("torque_nm", 0.0)) * self.rng.uniform(-1.0, 1.0)
            self.push_wrench = np.array([f * np.cos(ang), f * np.sin(ang), 0.0, 0.0, 0.0, tz])
            self.push_until = self.t + float(p.get("duration_s", PUSH_DURATION_S))
            self.next_push_t += float(p["interval_s"])
        return self.push_wrench if self.t < self.push_until else np.zeros(6)

    def observe(self, r: RobotSample) -> None:
        """The robot state after the tick whose command was last returned."""
        if self.done:
            return
        seg = self.segment
        self.ref = shape_reference(self.ref, self.u[None], self.spec)
        if not seg.conditional and not self.goal_locked:
            self.goal_yaw += float(self.ref[0, 2]) * self.dt
            self.goal_xy = self.goal_xy + rotate_planar(self.ref[:, :2], np.array([self.goal_yaw]))[0] * self.dt
        # a stop's deceleration is part of the conditional target: the goal stays put until the reference rests
        if self.goal_locked and np.all(self.ref[0, :3] == 0):
            self.goal_locked = False
        self.t += self.dt
        self.seg_t += self.dt
        self.fell |= r.fell
        flags_zero = not np.any(self.u[:3])
        at_rest = flags_zero and np.all(self.ref[0, :3] == 0)
        odometry = r.odometry_xy if r.odometry_xy is not None else (np.nan, np.nan)
        past = [past_goal(g, r.xy, r.yaw) if g else np.nan for g in self._goals_in_play(seg)]
        self.samples.append((self.t, r.xy[0], r.xy[1], r.yaw, r.planar_speed, r.yaw_rate, r.height, r.com_xy[0], r.com_xy[1],
                             float(np.linalg.norm(r.torso_ang_vel)), r.touchdowns, at_rest, flags_zero, *odometry, *self.u,
                             *self.ref[0], *past, *(r.goal_error if r.goal_error is not None else (np.nan, np.nan))))
        self.sample_primitives.append(seg.primitive)
        if not seg.conditional and self.seg_t > seg.duration_s - 1.0:
            self._height_window.append(abs(r.height - float(self.u[3])))
        if seg.conditional:
            self._conditional_tick(seg, r)
        self._watch_overshoot(r)
        if self.fell:
            self.done = True
            return
        self._advance_segment()

    def _conditional_tick(self, seg, r: RobotSample) -> None:
        remaining = -past_goal(self.conditional_goal, r.xy, r.yaw)
        if not self.stop_sent and (remaining <= self._braking(self.axis) or self.seg_t >= seg.timeout_s):
            self.timed_out |= self.seg_t >= seg.timeout_s
            self.u = np.array([0.0, 0.0, 0.0, self.u[3]])
            self.stop_sent = True
            self.goal_locked = True
            self.last_stop_t = self.t
            self._overshoot_watch[self.conditional_goal[0]] = self.conditional_goal

    def _goals_in_play(self, seg) -> tuple:
        """The distance goal and the heading goal that a trace measures the robot against (None where there is none):
        the conditional segment's own, else the stopped one still watched for overshoot."""
        own = self.conditional_goal if seg.conditional else None
        return tuple(own if own and own[0] == kind else self._overshoot_watch.get(kind) for kind in ("distance", "heading"))

    def _watch_overshoot(self, r: RobotSample) -> None:
        """How far the robot has passed a stopped goal: from the stop on, through the following segments, until a
        segment moves on that goal's axes again (so a turn after a sidestep still holds the sidestep's goal)."""
        if "distance" in self._overshoot_watch:
            self.overshoot_m = max(self.overshoot_m, past_goal(self._overshoot_watch["distance"], r.xy, r.yaw))
        if "heading" in self._overshoot_watch:
            self.overshoot_rad = max(self.overshoot_rad, past_goal(self._overshoot_watch["heading"], r.xy, r.yaw))

    # --- score --------------------------------------------------------------------------------------------
    def metrics(self) -> dict:
        a = np.array(self.samples, float) if self.samples else np.zeros((1, len(SAMPLE_COLUMNS)))
        t, x, y, yaw, speed, yaw_rate, height, cx, cy, wnorm, touch, at_rest, still, ox, oy = a.T[:15]
        error = np.array([x[-1], y[-1]]) - self.goal_xy  # final position minus the goal, world frame
        error_in_goal_frame = rotate_planar(error[None], np.array([-self.goal_yaw]))[0]
        m = {
            "fell": bool(self.fell),
            "timed_out": bool(self.timed_out),
            "completed": bool(self.done and not self.fell),
            "position_error_m": float(np.hypot(*error)),
            # the same error along the goal's heading and across it (unsigned): which part of a stop error is the
            # commanded axis's (short or past the goal) and which a drift on an axis nothing commanded
            "position_error_forward_m": float(abs(error_in_goal_frame[0])),
            "position_error_left_m": float(abs(error_in_goal_frame[1])),
            "heading_error_rad": float(abs(wrap_angle(yaw[-1] - self.goal_yaw))),
            "overshoot_m": float(self.overshoot_m),
            "overshoot_rad": float(self.overshoot_rad),
            "extra_touchdowns": extra_touchdowns(touch, at_rest > 0),
            "height_error_m": float(max(self.height_errors)) if self.height_errors else 0.0,
            "torso_ang_vel_rms": float(np.sqrt(np.mean(wnorm**2))),
            "odometry_drift_m": float(np.hypot(ox[-1] - x[-1], oy[-1] - y[-1])),  # NaN where the odometry is not known
        }
        still_idx = still > 0
        if still_idx.sum() > 1:
            c = np.stack([cx[still_idx], cy[still_idx]], 1)
            m["com_sway_rms_m"] = float(np.sqrt(np.mean(np.sum((c - c.mean(0)) ** 2, 1))))
        else:
            m["com_sway_rms_m"] = 0.0
        if self.last_stop_t is not None:
            after = t > self.last_stop_t
            moving = after & ((speed > SETTLE_SPEED) | (np.abs(yaw_rate) > SETTLE_SPEED))
            m["settle_time_s"] = float(t[moving].max() - self.last_stop_t) if moving.any() else 0.0
        else:
            m["settle_time_s"] = 0.0
        return m

    def trace_rows(self) -> list[tuple]:
        """The ticks played so far, each SAMPLE_COLUMNS then its segment's primitive (``eval --trace``)."""
        return [(*row, primitive) for row, primitive in zip(self.samples, self.sample_primitives)]

    def passed(self, m: dict) -> tuple[bool, list[str]]:
        failures = []
        if m["fell"]:
            failures.append("fell")
        if m["timed_out"]:
            failures.append("timed out before reaching the goal")
        for key, limit in self.scenario.thresholds.items():
            if np.isnan(m[key]):  # a threshold on what this runner cannot see (sim2sim: the odometry) must not pass
                failures.append(f"{key} not measured here, so its threshold {limit:g} cannot be checked")
            elif m[key] > limit:
                failures.append(f"{key} {m[key]:.3f} > {limit:g}")
        return not failures, failures


def extra_touchdowns(touchdowns: np.ndarray, at_rest: np.ndarray) -> int:
    """Touchdowns after a stop: the most in any one rest period (a run of ticks at rest), so a scenario with several
    stops (place) is held to the per-stop limit at each of them rather than to their sum."""
    starts = np.flatnonzero(at_rest & ~np.concatenate([[False], at_rest[:-1]]))
    if not len(starts):
        return 0
    per_period = np.add.reduceat(np.where(at_rest, touchdowns, 0), starts)
    return int(per_period.max())
