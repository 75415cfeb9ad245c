"""LMO commands: the discrete command u = [s_x, s_y, s_psi, h*], its reference shaping, primitives and sampler.

Reference shaping (docs/commands.md) turns flags into a target motion with a rate limit per axis:

    target_i = s_i * cruise_i                                  (i = x, y, yaw)
    ref_i   <- ref_i + clip(target_i - ref_i, -accel_i * dt, +accel_i * dt)
    ref_h   <- ref_h + clip(h* - ref_h, -height_rate * dt, +height_rate * dt)

so the reference is continuous when a flag switches, changes by at most accel_i * dt per control step, has the
flag's sign once the ramp settles, and is exactly zero (not asymptotically) within ceil(cruise / (accel dt)) steps
after a stop. Deployment runs the same function (it is part of the exported controller state).

The reference also integrates into a goal: the heading goal (the yaw the robot should face, ``advance_heading_goal``)
and, in training, the position goal (``advance_position_goal``), each held on a leash around the robot so a lagging
robot is pulled back toward the commanded motion rather than toward a goal it can never reach. The heading error is
deployable (the IMU measures yaw); the position error is privileged. A stop (``stop_goal: braking``) also drops the
lag a walk has built up: while an axis's flag is 0 and the reference still brakes on it, the goal leads the robot
on that axis by at most the distance the reference has left to brake, so "stop" means stop within the braking
distance, as the planner assumes, and not "walk on until the lag is made up".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twist_lmo.config import ConfigError, require_positive, require_range

PRIMITIVES = ("approach", "sidestep_align", "turn_to_target", "squat_place", "stabilize")
STOP_GOALS = ("braking", "lead")  # what a stop does to the position goal's lead (CommandSpec.stop_goal)
# Squat if h* is this far below the stand height.
SQUAT_MARGIN = 0.02


@dataclass(frozen=True)
class CommandSpec:
    """Value sets, ranges and shaping parameters of the LMO command: one object, saved with every run."""

    cruise: np.ndarray  # (3,) |target| per axis when its flag is set: m/s, m/s, rad/s
    accel: np.ndarray  # (3,) reference rate limit: m/s^2, m/s^2, rad/s^2
    height_range: tuple[float, float]  # (squat height, stand height), pelvis height in m
    height_rate: float  # m/s
    dt: float  # control period
    goal_leash: tuple[float, float] = (0.5, 0.5)  # (position m, heading rad): the most a goal leads the robot
    stop_goal: str = "lead"  # "braking": a stop caps the position goal's lead at the braking distance; "lead": keeps it

    @classmethod
    def from_cfg(cls, cfg: dict, dt: float) -> "CommandSpec":
        c = cfg["env"]["commands"]
        for key in ("cruise_speed", "max_accel"):
            v = c[key]
            if not (isinstance(v, list) and len(v) == 3) or any((not isinstance(x, (int, float))) or x <= 0 for x in v):
                raise ConfigError(f"config key 'env.commands.{key}' must be 3 positive numbers (x, y, yaw), got {v!r}")
        require_positive(cfg, "env.commands.height_rate")
        lo, hi = require_range(cfg, "env.commands.height_range", 0.2, 1.2)
        if hi - lo < 1e-3:
            raise ConfigError("config key 'env.commands.height_range' must span a squat below the stand height")
        leash = c.get("goal_leash", {"position": 0.5, "heading": 0.5})  # runs saved before the goals had this default
        if not isinstance(leash, dict) or any(not isinstance(leash.get(k), (int, float)) or leash[k] <= 0 for k in ("position", "heading")):
            raise ConfigError(f"config key 'env.commands.goal_leash' must be {{position: m > 0, heading: rad > 0}}, got {leash!r}")
        stop_goal = c.get("stop_goal", "lead")  # runs saved before session 20 kept their lead on a stop
        if stop_goal not in STOP_GOALS:
            raise ConfigError(f"config key 'env.commands.stop_goal' must be one of {STOP_GOALS}, got {stop_goal!r}")
        return cls(np.array(c["cruise_speed"], float), np.array(c["max_accel"], float), (lo, hi), float(c["height_rate"]), dt,
                   (float(leash["position"]), float(leash["heading"])), stop_goal)

    @classmethod
    def from_dict(cls, d: dict, dt: float | None = None) -> "CommandSpec":
        """What ``to_dict`` wrote (export metadata); ``dt`` where the dict has none. Raises KeyError, TypeError,
        ValueError on a malformed dict."""
        leash = d.get("goal_leash", [0.5, 0.5])
        stop_goal = d.get("stop_goal", "lead")
        if stop_goal not in STOP_GOALS:
            raise ValueError(f"commands.stop_goal {stop_goal!r} is not one of {list(STOP_GOALS)}")
        return cls(np.asarray(d["cruise_speed"], float), np.asarray(d["max_accel"], float),
                   (float(d["height_range"][0]), float(d["height_range"][1])), float(d["height_rate"]),
                   float(d["dt"] if dt is None else d.get("dt", dt)), (float(leash[0]), float(leash[1])), stop_goal)

    @property
    def stand_height(self) -> float:
        return self.height_range[1]

    def to_dict(self) -> dict:
        return {
            "flags": [-1, 0, 1],
            "cruise_speed": self.cruise.tolist(),
            "max_accel": self.accel.tolist(),
            "height_range": list(self.height_range),
            "height_rate": self.height_rate,
            "dt": self.dt,
            "shaping": "rate_limited_ramp",
            "goal_leash": list(self.goal_leash),
            "stop_goal": self.stop_goal,
        }

    def validate(self, u: np.ndarray) -> None:
        """Raise on a command outside the value sets (flags in {-1,0,1}, h* in range)."""
        u = np.asarray(u)
        if u.shape[-1] != 4:
            raise ValueError(f"command must have 4 entries [s_x, s_y, s_psi, h*], got shape {u.shape}")
        flags = u[..., :3]
        if not np.all((flags == 0.0) | (np.abs(flags) == 1.0)):  # (cheaper than np.isin on a control tick)
            raise ValueError(f"command flags must be -1, 0 or 1, got {flags.tolist()}")
        lo, hi = self.height_range
        if not np.all((u[..., 3] >= lo - 1e-9) & (u[..., 3] <= hi + 1e-9)):
            raise ValueError(f"command height h* must lie in [{lo}, {hi}], got {u[..., 3].tolist()}")


def shape_reference(ref: np.ndarray, u: np.ndarray, spec: CommandSpec, speed_scale: np.ndarray | float = 1.0) -> np.ndarray:
    """One control step of reference shaping for a batch: ref (N,4) [vx, vy, wz, h], u (N,4) → new ref (N,4).

    ``speed_scale`` (N,3) multiplies the cruise speeds: training varies the goal speed (the policy observes the
    reference, so it learns to track any speed); deployment and evaluation use the cruise speeds (1.0)."""
    target = np.empty_like(ref)
    target[:, :3] = u[:, :3] * spec.cruise * speed_scale
    target[:, 3] = u[:, 3]
    step = np.empty(4)
    step[:3] = spec.accel * spec.dt
    step[3] = spec.height_rate * spec.dt
    return ref + np.minimum(np.maximum(target - ref, -step), step)  # np.clip costs more on these small arrays


def time_to_rest(ref: np.ndarray, spec: CommandSpec) -> np.ndarray:
    """(N,) seconds the shaped reference velocity ref (N,>=3) needs to come to rest at its rate limits."""
    return np.max(np.abs(ref[:, :3]) / spec.accel, axis=1)


def wrap_angle(x: np.ndarray) -> np.ndarray:
    return np.mod(x + np.pi, 2 * np.pi) - np.pi


def yaw_of(rot: np.ndarray) -> np.ndarray:
    """Heading (rad) of body-to-world rotation matrices (..., 3, 3)."""
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def rotate_planar(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Planar vectors (N,2) turned by ``angle`` (N,) rad: heading frame to world with the heading, back with -yaw."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)


def advance_heading_goal(goal: np.ndarray, yaw: np.ndarray, yaw_rate: np.ndarray, spec: CommandSpec) -> tuple[np.ndarray, np.ndarray]:
    """One control step of the heading goal (N,): integrate the reference yaw rate, then keep the goal within the
    heading leash of the measured yaw. Returns (goal, error = goal - yaw wrapped to (-pi, pi])."""
    error = np.clip(wrap_angle(goal + yaw_rate * spec.dt - yaw), -spec.goal_leash[1], spec.goal_leash[1])
    return yaw + error, error


def advance_position_goal(goal: np.ndarray, xy: np.ndarray, heading: np.ndarray, velocity: np.ndarray, flags: np.ndarray,
                          spec: CommandSpec) -> tuple[np.ndarray, np.ndarray]:
    """One control step of the world position goal (N,2): integrate the reference velocity (N,2, heading frame)
    turned by the heading goal (N,), cap the lead on braking axes (``flags`` (N,>=2): the tick's command, whose zero
    flags on a still moving reference are a stop; CommandSpec.stop_goal), then keep the goal within the position
    leash of the robot ``xy``. Returns (goal, error = goal - xy in the world frame)."""
    error = goal + rotate_planar(velocity, heading) * spec.dt - xy
    if spec.stop_goal == "braking":
        braking = (flags[:, :2] == 0) & (velocity != 0)
        if braking.any():
            direction = np.sign(velocity)
            local = rotate_planar(error, -heading)
            most = velocity**2 / (2 * spec.accel[:2])  # the distance the reference has left to brake
            local = np.where(braking & (local * direction > most), direction * most, local)
            error = rotate_planar(local, heading)
    norm = np.linalg.norm(error, axis=1, keepdims=True)
    error *= np.minimum(1.0, spec.goal_leash[0] / np.maximum(norm, 1e-12))
    return xy + error, error


def primitive_command(name: str, spec: CommandSpec, sign: int = 1, height: float | None = None) -> np.ndarray:
    """The command u a planner sends for a primitive (sign picks direction, height the squat depth)."""
    u = np.array([0.0, 0.0, 0.0, spec.stand_height])
    if name == "approach":
        u[0] = sign
    elif name == "sidestep_align":
        u[1] = sign
    elif name == "turn_to_target":
        u[2] = sign
    elif name == "squat_place":
        u[3] = spec.height_range[0] if height is None else height
    elif name != "stabilize":
        raise ValueError(f"unknown primitive '{name}'; known: {', '.join(PRIMITIVES)}")
    return u


def squat_commanded(u: np.ndarray, spec: CommandSpec) -> np.ndarray:
    """(N,) bool: h* asks for a squat (below the stand height by more than SQUAT_MARGIN)."""
    return np.atleast_2d(u)[:, 3] < spec.stand_height - SQUAT_MARGIN


def label_primitives(u: np.ndarray, spec: CommandSpec) -> np.ndarray:
    """Primitive index per command (N,4): translation first, then turning, then squatting, else stabilize."""
    u = np.atleast_2d(u)
    labels = np.full(len(u), PRIMITIVES.index("stabilize"))
    labels[squat_commanded(u, spec)] = PRIMITIVES.index("squat_place")
    labels[u[:, 2] != 0] = PRIMITIVES.index("turn_to_target")
    labels[u[:, 1] != 0] = PRIMITIVES.index("sidestep_align")
    labels[u[:, 0] != 0] = PRIMITIVES.index("approach")
    return labels


def label_primitive(u: np.ndarray, spec: CommandSpec) -> str:
    return PRIMITIVES[int(label_primitives(np.asarray(u, float), spec)[0])]


class CommandSampler:
    """Training commands: episodes of start, hold and stop segments of random duration, per env, vectorised.

    A segment is one of stand (all flags 0 at stand height), squat (flags 0; with ``squat_bottom_p`` the bottom of
    the height range, the squat primitive's own height, otherwise a random h*), or move (one axis with probability
    ``single_axis_p``, otherwise two, random signs, stand height or with ``move_squat_p`` a random height), each with
    a random goal-speed scale per axis (``speed_scale``, narrowing to ``final_speed_scale`` with the disturbance).
    Every segment switch is a start or a stop for the reference
    shaper. With ``squat_boost`` the squat's share grows with the squat's height error on the last iteration's
    rollouts (``set_squat_error``), so that a run drifting out of its squat trains it more (off in the default: in t79
    it did not hold the squat, docs/teacher.md session 46).
    """

    def __init__(self, cfg: dict, spec: CommandSpec, num_envs: int, rng: np.random.Generator):
        c = cfg["env"]["commands"]["sampler"]
        self.spec = spec
        self.rng = rng
        self.segment_s = require_range(cfg, "env.commands.sampler.segment_s", 0.0)
        if self.segment_s[0] <= 0:
            raise ConfigError("config key 'env.commands.sampler.segment_s' must be > 0")
        w = np.array([c["stand_p"], c["squat_p"], c["move_p"]], float)
        if np.any(w < 0) or w.sum() <= 0:
            raise ConfigError("config keys 'env.commands.sampler.{stand_p,squat_p,move_p}' must be >= 0 with a positive sum")
        self.base_weights = w
        self.kind_p = w / w.sum()
        boost = c.get("squat_boost")  # runs saved before it existed: none
        if boost is None:
            self.squat_tolerance, self.squat_max_factor = np.inf, 1.0
        else:
            if not isinstance(boost, dict):
                raise ConfigError(f"config key 'env.commands.sampler.squat_boost' must be null or {{tolerance, max_factor}}, got {boost!r}")
            require_positive(cfg, "env.commands.sampler.squat_boost.tolerance", "env.commands.sampler.squat_boost.max_factor")
            self.squat_tolerance, self.squat_max_factor = float(boost["tolerance"]), float(boost["max_factor"])
            if self.squat_max_factor < 1.0:
                raise ConfigError(f"config key 'env.commands.sampler.squat_boost.max_factor' must be >= 1, got {self.squat_max_factor}")
        self.squat_factor = 1.0
        self.single_axis_p = float(c["single_axis_p"])
        self.move_squat_p = float(c["move_squat_p"])
        self.squat_bottom_p = float(c.get("squat_bottom_p", 0.0))  # runs saved before it existed: uniform heights
        if not 0.0 <= self.squat_bottom_p <= 1.0:
            raise ConfigError(f"config key 'env.commands.sampler.squat_bottom_p' must lie in [0, 1], got {self.squat_bottom_p}")
        self.initial_speed_range = require_range(cfg, "env.commands.sampler.speed_scale", 0.0)
        self.final_speed_range = (  # runs saved before the key existed, and null: one range throughout
            self.initial_speed_range if c.get("final_speed_scale") is None
            else require_range(cfg, "env.commands.sampler.final_speed_scale", 0.0))
        self.speed_range = self.initial_speed_range
        self.u = np.zeros((num_envs, 4))
        self.u[:, 3] = spec.stand_height
        self.speed_scale = np.ones((num_envs, 3))
        self.time_left = np.zeros(num_envs)

    def set_disturbance(self, disturbance: float) -> None:
        """Move the goal-speed range from ``speed_scale`` (disturbance 0) linearly to ``final_speed_scale`` (1), for
        segments sampled from now on: WholeBodyVLA's second stage trains at the cruise speeds a deployment uses,
        under the strongest disturbances."""
        d = float(np.clip(disturbance, 0.0, 1.0))
        self.speed_range = tuple((1.0 - d) * a + d * b for a, b in zip(self.initial_speed_range, self.final_speed_range))

    def set_squat_error(self, error: float) -> None:
        """Scale the squat segments' weight by error / tolerance, clipped to [1, max_factor], for segments sampled
        from now on (``error``: mean |height - reference| at the squat's bottom, m; NaN, none measured: no boost)."""
        self.squat_factor = 1.0 if error != error else float(np.clip(error / self.squat_tolerance, 1.0, self.squat_max_factor))
        w = self.base_weights * [1.0, self.squat_factor, 1.0]
        self.kind_p = w / w.sum()

    def reset(self, ids: np.ndarray) -> None:
        self.u[ids] = [0.0, 0.0, 0.0, self.spec.stand_height]
        # Start every episode standing for a short while, as a deployment does.
        self.time_left[ids] = self.rng.uniform(0.0, self.segment_s[0], len(ids))

    def set_external(self, ids: np.ndarray, u: np.ndarray) -> None:
        """Hold these envs at command u (evaluation, sim2sim): they are no longer resampled."""
        self.spec.validate(u)
        self.u[ids] = u
        self.speed_scale[ids] = 1.0
        self.time_left[ids] = np.inf

    def step(self, dt: float) -> None:
        self.time_left -= dt
        due = np.flatnonzero(self.time_left <= 0)
        if len(due):
            self._sample(due)

    def _sample(self, ids: np.ndarray) -> None:
        n = len(ids)
        rng, spec = self.rng, self.spec
        kind = rng.choice(3, size=n, p=self.kind_p)
        u = np.zeros((n, 4))
        u[:, 3] = spec.stand_height
        lo, hi = spec.height_range
        squat = kind == 1
        u[squat, 3] = np.where(rng.random(squat.sum()) < self.squat_bottom_p, lo, rng.uniform(lo, hi, squat.sum()))
        move = kind == 2
        m = int(move.sum())
        if m:
            axes = np.zeros((m, 3))
            first = rng.integers(0, 3, m)
            axes[np.arange(m), first] = 1
            two = rng.random(m) > self.single_axis_p
            second = (first + rng.integers(1, 3, m)) % 3
            axes[np.flatnonzero(two), second[two]] = 1
            signs = rng.choice([-1.0, 1.0], size=(m, 3))
            u[move, :3] = axes * signs
            low = rng.random(m) < self.move_squat_p
            heights = u[move, 3]
            heights[low] = rng.uniform(lo, hi, int(low.sum()))
            u[move, 3] = heights
        self.u[ids] = u
        self.speed_scale[ids] = rng.uniform(*self.speed_range, (n, 3))
        self.time_left[ids] = rng.uniform(*self.segment_s, n)
