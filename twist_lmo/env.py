"""The LMO task: N G1-class humanoids stepped together by mujoco.batch, with vectorised MDP terms.

One control step (50 Hz):
  1. actions → delayed per env → leg PD targets = default + gait prior (gait.py) + action_scale * action (upper
     body from the stream);
  2. ``decimation`` physics substeps for all envs at once (MuJoCo's own thread pool);
  3. state arrays read once into a ``State``; rewards (weights × terms × dt) and terminations from it;
  4. commands and reference shaping advance; envs that ended are reset (any subset, vectorised);
  5. observations: the policy frame (raw), lagged per env, scaled and clipped, stacked into the history.

No per-env Python loop runs on this path. Arrays are numpy float64; the rsl-rl adapter (vecenv.py) converts.
"""

from __future__ import annotations

import inspect
import time

import mujoco
import mujoco.batch
import numpy as np

from twist_lmo import odometry
from twist_lmo.commands import CommandSampler, CommandSpec, advance_heading_goal, advance_position_goal, rotate_planar, shape_reference, squat_commanded, wrap_angle, yaw_of
from twist_lmo.config import ConfigError, require_positive
from twist_lmo.curriculum import MAX_LEVEL, Curriculum, upright_assist_torque
from twist_lmo.deploy import control_targets
from twist_lmo.footsteps import count_steps
from twist_lmo.gait import GaitPrior, is_moving, reference_at_rest
from twist_lmo.mdp import events as event_terms
from twist_lmo.mdp import observations as obs_terms
from twist_lmo.mdp import rewards as reward_terms
from twist_lmo.mdp import terminations as termination_terms
from twist_lmo.mdp.state import State
from twist_lmo.robot import CONTACT_FORCE_N, Robot, quat_to_rot
from twist_lmo.schema import ObsGroup, ObsSchema, ObsTerm, SchemaMismatch
from twist_lmo.upper_body import UpperBodyStream

STEP_EVENT_FIELDS = ("first_contact", "touchdown", "feet_air_time", "foot_vel", "joint_acc", "com_vel")  # State fields of a step's own read
_TERM_KEYS = {"scale", "noise", "clip"}


def command_spec(cfg: dict) -> CommandSpec:
    """The command spec of a config, at the control period of its model (physics dt × decimation)."""
    model_dt = Robot.load(cfg["env"]["mjcf"]).model.opt.timestep
    return CommandSpec.from_cfg(cfg, float(model_dt * cfg["env"]["decimation"]))


def build_schema(cfg: dict, robot: Robot) -> ObsSchema:
    """The observation schema from config, validated against the registered terms."""
    e = cfg["env"]
    hist = e["short_history_length"]
    if not isinstance(hist, int) or hist < 0:
        raise ConfigError(f"config key 'env.short_history_length' must be an integer >= 0, got {hist!r}")
    num_actions = robot.num_legs + int(GaitPrior.from_cfg(cfg).step_request)
    groups = []
    for gname in ("policy", "privileged"):
        spec = e["observations"][gname]
        if not isinstance(spec, dict) or not spec:
            raise ConfigError(f"config key 'env.observations.{gname}' must be a non-empty mapping of terms")
        terms = []
        for name, tcfg in spec.items():
            if name not in obs_terms.TERMS:
                raise ConfigError(
                    f"config key 'env.observations.{gname}.{name}': unknown observation term; known: {sorted(obs_terms.TERMS)}"
                )
            tcfg = tcfg or {}
            bad = set(tcfg) - _TERM_KEYS
            if bad:
                raise ConfigError(f"config key 'env.observations.{gname}.{name}' has unknown keys {sorted(bad)}")
            size = obs_terms.TERMS[name][1](robot.num_joints, num_actions)
            terms.append(ObsTerm(name, size, float(tcfg.get("scale", 1.0)), float(tcfg.get("noise", 0.0)), float(tcfg.get("clip", 100.0))))
        groups.append(ObsGroup(gname, tuple(terms), hist if gname == "policy" else 0))
    return ObsSchema(tuple(groups), meta={"robot": robot.model_name, "num_actions": num_actions, "joint_names": list(robot.joint_names)})


def _weighted_terms(section: dict, registry: dict, key: str) -> list[tuple[str, object, float, dict]]:
    """``name: {weight, term, **params}`` entries; ``term`` (default: the name) picks the registered function, so
    one function may enter twice with other parameters (a coarse and a fine tracking kernel)."""
    out = []
    for name, tcfg in section.items():
        tcfg = dict(tcfg or {})
        fn_name = tcfg.pop("term", name)
        if fn_name not in registry:
            where = f"{key}.{name}" if fn_name == name else f"{key}.{name}.term"
            raise ConfigError(f"config key '{where}': unknown term '{fn_name}'; known: {sorted(registry)}")
        weight = tcfg.pop("weight", 1.0)
        if not isinstance(weight, (int, float)):
            raise ConfigError(f"config key '{key}.{name}.weight' must be a number, got {weight!r}")
        signature = inspect.signature(registry[fn_name]).parameters
        accepted = set(signature) - {"s", "ctx", "ids", "rng"}
        unknown = set(tcfg) - accepted
        if unknown:
            raise ConfigError(f"config key '{key}.{name}' has unknown parameters {sorted(unknown)} (accepted: {sorted(accepted)})")
        defaults = {k: signature[k].default for k in accepted if signature[k].default is not inspect.Parameter.empty}
        out.append((name, registry[fn_name], float(weight), defaults | tcfg))  # resolved: what the term will use
    return out


def _enabled_events(section: dict) -> list[tuple[str, object, float, dict]]:
    """Randomization entries are ``name: {enabled: bool, **params}``; disabled ones are dropped."""
    chosen = {}
    for name, tcfg in section.items():
        tcfg = dict(tcfg or {})
        enabled = tcfg.pop("enabled", True)
        if not isinstance(enabled, bool):
            raise ConfigError(f"config key 'env.randomization.{name}.enabled' must be true or false, got {enabled!r}")
        if enabled:
            chosen[name] = tcfg
    return _weighted_terms(chosen, event_terms.TERMS, "env.randomization")


class _EventContext:
    """What randomization events may write: per-sim model fields and the privileged context they report."""

    def __init__(self, robot: Robot, batch, num_envs: int):
        self.robot = robot
        self.model_fields = {name: batch.expand(name) for name in ("geom_friction", "body_ipos")}
        self.nominal_torso_ipos = robot.model.body_ipos[robot.torso_body_id].copy()
        self.mass_scale = np.ones(num_envs)
        self.sensor_lag = np.zeros(num_envs, np.int64)
        n = num_envs
        self.context = {
            "friction": np.full((n, 1), float(robot.model.geom_friction[robot.foot_geom_ids[0], 0])),
            "link_mass_scale": np.ones((n, 1)),
            "torso_com_offset": np.zeros((n, 3)),
            "kp_scale": np.ones((n, 1)),
            "kd_scale": np.ones((n, 1)),
            "payload": np.zeros((n, 3)),
            "action_delay": np.zeros(n, np.int64),
        }


class LmoEnv:
    def __init__(self, cfg: dict, num_envs: int | None = None, seed: int | None = None, threads: int | None = None,
                 row_seeds: list[int] | None = None):
        """``row_seeds`` (evaluation): one seed per env for the initial joint noise and the observation noise, so a
        row's run depends on its own seed only, not on how many envs share the batch or in which order. Every other
        draw comes from ``seed``; evaluation turns those off (randomization, pushes) or overrides them (commands,
        upper body)."""
        self.cfg = cfg
        e = cfg["env"]
        require_positive(cfg, "env.num_envs", "env.decimation", "env.episode_length_s", "env.action_scale", "env.gait_period_s")
        self.robot = Robot.load(e["mjcf"])
        model = self.robot.model
        if model.opt.timestep <= 0:
            raise ConfigError(f"{self.robot.mjcf_path.name}: physics timestep must be > 0")
        self.num_envs = int(num_envs or e["num_envs"])
        self.decimation = int(e["decimation"])
        self.dt = float(model.opt.timestep * self.decimation)
        self.max_episode_length = int(round(e["episode_length_s"] / self.dt))
        self.action_scale = float(e["action_scale"])
        self.action_clip = float(e["action_clip"])
        self.gait_period = float(e["gait_period_s"])
        self.gait_prior = GaitPrior.from_cfg(cfg)
        self.rng = np.random.default_rng(e["seed"] if seed is None else seed)
        if row_seeds is not None and len(row_seeds) != self.num_envs:
            raise ValueError(f"row_seeds has {len(row_seeds)} seeds for {self.num_envs} envs")
        self._row_rngs = None if row_seeds is None else [np.random.default_rng(int(k)) for k in row_seeds]
        threads = e["threads"] if threads is None else threads
        self.batch = mujoco.batch.Batch(model, self.num_envs, nthread=int(threads), persistent=True)
        b = self.batch
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._site_xpos, self._site_xmat, self._subtree_com = b.bind("site_xpos"), b.bind("site_xmat"), b.bind("subtree_com")
        self._sensordata, self._actuator_force = b.bind("sensordata"), b.bind("actuator_force")
        self._cvel, self._xfrc = b.bind("cvel"), b.bind("xfrc_applied")
        self._body_mass = b.expand("body_mass")
        self._gainprm, self._biasprm = b.expand("actuator_gainprm"), b.expand("actuator_biasprm")
        self._nominal_mass = model.body_mass.copy()
        self.events = _EventContext(self.robot, b, self.num_envs)

        self.command_spec = CommandSpec.from_cfg(cfg, self.dt)
        self.commands = CommandSampler(cfg, self.command_spec, self.num_envs, self.rng)
        r = self.robot
        self.upper_body = UpperBodyStream(cfg, r.default_joint_pos[r.upper_idx], r.joint_range[r.upper_idx], self.num_envs, self.rng)
        self.schema = build_schema(cfg, r)
        self.num_actions = int(self.schema.meta["num_actions"])  # the legs', and a step request if any (gait.py)
        self.reward_terms = _weighted_terms(e["rewards"], reward_terms.TERMS, "env.rewards")
        self.termination_terms = _weighted_terms(e["terminations"], termination_terms.TERMS, "env.terminations")
        self.event_terms = _enabled_events(e["randomization"])
        self._noise_enabled = bool(e["observation_noise"])
        p = e["push"]  # runs saved before torso pushes existed pushed by velocity only
        self._push = {**p, "force_n": float(p.get("force_n", 0.0)), "torque_nm": float(p.get("torque_nm", 0.0)),
                      "duration_s": float(p.get("duration_s", 0.1)), "wrench_full_at": float(p.get("wrench_full_at", 1.0)),
                      # the share of the wrench robots told to move get; wrench_at_rest_only is share 0
                      "wrench_moving_share": 0.0 if p.get("wrench_at_rest_only") else float(p.get("wrench_moving_share", 1.0)),
                      "wrench_replaces_kick": p.get("wrench_replaces_kick", False),  # runs before session 44 had
                      "max_angular_velocity": float(p.get("max_angular_velocity", 0.0))}  # these two
        if self._push["max_angular_velocity"] < 0:
            raise ConfigError(f"config key 'env.push.max_angular_velocity' must be >= 0 rad/s, got {self._push['max_angular_velocity']}")
        if self._push["max_angular_velocity"] > 0 and not float(p["max_velocity"]) > 0:
            raise ConfigError("config key 'env.push.max_angular_velocity' rides on the velocity kick: env.push.max_velocity is 0")
        if not isinstance(self._push["wrench_replaces_kick"], bool):
            raise ConfigError(f"config key 'env.push.wrench_replaces_kick' must be true or false, got {self._push['wrench_replaces_kick']!r}")
        if not 0.0 < self._push["wrench_full_at"] <= 1.0:
            raise ConfigError(f"config key 'env.push.wrench_full_at' must lie in (0, 1], got {self._push['wrench_full_at']}")
        if not 0.0 <= self._push["wrench_moving_share"] <= 1.0:
            raise ConfigError(f"config key 'env.push.wrench_moving_share' must lie in [0, 1], got {self._push['wrench_moving_share']}")
        if p.get("wrench_at_rest_only") and float(p.get("wrench_moving_share", 1.0)) not in (0.0, 1.0):
            raise ConfigError(f"config keys 'env.push.wrench_at_rest_only' (true: share 0) and 'env.push.wrench_moving_share' "
                              f"({p['wrench_moving_share']}) contradict each other: set one of them")
        soft = float(e["soft_joint_limit"])
        mid, half = r.joint_range.mean(1), (r.joint_range[:, 1] - r.joint_range[:, 0]) / 2
        self._soft_limits = np.stack([mid - soft * half, mid + soft * half], 1)
        self._init_noise = float(e["init_joint_noise"])
        self._build_buffers()
        self.reset()

    # ------------------------------------------------------------------------------------------------------
    def _build_buffers(self) -> None:
        n, a, j = self.num_envs, self.num_actions, self.robot.num_joints
        pol = self.schema["policy"]
        self.max_delay = max([int(p["steps"][1]) for name, _, _, p in self.event_terms if name == "action_delay"] + [0])
        self.max_lag = max([int(p["steps"][1]) for name, _, _, p in self.event_terms if name == "sensor_lag"] + [0])
        self.action_history = np.zeros((n, self.max_delay + 1, a))  # newest first
        self.frame_lag = np.zeros((n, self.max_lag + 1, pol.frame_size))  # raw frames, newest first
        self.history = np.zeros((n, pol.history_length + 1, pol.frame_size))  # scaled, oldest first
        self.actions = np.zeros((n, a))
        self.prev_actions = np.zeros((n, a))
        self.prev_prev_actions = np.zeros((n, a))
        self.reference = np.zeros((n, 4))
        self.heading_goal = np.zeros(n)
        self.position_goal = np.zeros((n, 2))
        self.odometry_xy = np.zeros((n, 2))  # leg odometry (odometry.py) and the position goal held against it
        self.odometry_goal = np.zeros((n, 2))
        self.odometry_vel = np.zeros((n, 2))  # the odometry's displacement over the last control step / dt, world
        self.odometry_window = odometry.WindowVelocity(n, odometry.stance_window_steps(self.gait_period, self.dt), self.dt)
        self.odometry_stance_vel = np.zeros((n, 2))  # its mean over the last stance (odometry.WindowVelocity), world
        self.reference_xy = np.zeros((n, 2))  # the reference velocity integrated in the world from the base's reset position
        self.lin_vel_error_window = odometry.WindowVelocity(n, odometry.window_steps(self.gait_period, self.dt), self.dt)
        self.lin_vel_error_mean = np.zeros((n, 2))  # the base's mean velocity minus the reference's over that window, world
        self.prev_foot_rel = np.zeros((n, 2, 3))
        self.gait_phase = np.zeros(n)
        self.gait_envelope = np.zeros(n)
        self.gait_stepping = np.zeros(n)  # the leg of a committed requested step (+1 left, -1 right, 0 none; gait.py)
        self.episode_length_buf = np.zeros(n, np.int64)
        self.feet_air_time = np.zeros((n, 2))
        self.prev_contact = np.ones((n, 2), bool)
        self.swing_peak = np.zeros((n, 2))
        self.prev_foot_pos = np.zeros((n, 2, 3))
        self.prev_com = np.zeros((n, 3))
        self.prev_joint_vel = np.zeros((n, j))
        self.push_timer = np.zeros(n)
        self.push_wrench = np.zeros((n, 6))  # torso wrench of the current push, world frame
        self.push_left = np.zeros(n)  # s it is still held
        self.push_age = np.full(n, np.inf)  # s since the last push began
        self._pushed = False
        self.physics_s = 0.0  # wall time inside MuJoCo's batch step, summed (bench train: the physics of the states trained on)
        self.episode_sums = {name: np.zeros(n) for name, *_ in self.reward_terms}
        self.curriculum = Curriculum(self.cfg, self.max_episode_length)
        self.disturbed = self.curriculum.disturbed_envs(n)  # 0 for the calm share: no pushes, arm motion, payloads
        self.upper_body.weight[:] = self.disturbed
        a = self.cfg["env"].get("assist", {"stiffness": 0.0, "damping": 0.0})  # runs saved before the assist existed had none
        self._assist_gains = (float(a["stiffness"]), float(a["damping"]))
        self._assisted = False
        self._torso_body = self.robot.torso_body_id  # assist and pushes: on the light pelvis the held torque oscillates (measured)
        self.set_curriculum_level(self.curriculum.level)
        self._frame_scale = pol.vector("scale")
        self._frame_clip = pol.vector("clip")
        self._frame_noise = pol.vector("noise")
        self._priv = self.schema["privileged"]
        self._priv_scale = self._priv.vector("scale")
        self._priv_clip = self._priv.vector("clip")

    # ------------------------------------------------------------------------------------------------------
    def set_curriculum_level(self, level: float) -> None:
        """Move the curriculum (curriculum.py) to ``level`` in [0, 2]: the upright assist is 1 - level (down to 0);
        push strength, upper-body amplitude and the narrowing of the goal speeds toward their final range are level - 1
        of their configured ranges from now on, payload masses from each env's next reset."""
        self.curriculum.level = float(np.clip(level, 0.0, MAX_LEVEL))
        self.upper_body.set_level(self.disturbance)
        self.commands.set_disturbance(self.disturbance)

    @property
    def assist(self) -> float:
        return self.curriculum.assist

    @property
    def disturbance(self) -> float:
        return self.curriculum.disturbance

    def update_curriculum(self, progress: float = 0.0) -> float:
        """One training iteration ended (``progress``: share of the training budget spent): move the curriculum on
        the tracking and falls just measured, and the squat's share on its height error; returns the level."""
        self.set_curriculum_level(self.curriculum.update(progress))
        self.commands.set_squat_error(self.curriculum.squat_error)
        return self.curriculum.level

    def training_stats(self) -> dict[str, float]:
        """The curriculum's figures of the last iteration and the squat share's boost they set (progress.csv)."""
        return self.curriculum.stats() | {"squat_boost": self.commands.squat_factor}

    def set_payload(self, ids: np.ndarray, payload: np.ndarray) -> None:
        """Set [left hand, right hand, torso] payload masses (kg) of these envs now. Evaluation sets every row's each
        tick: only rows whose payload changes are rewritten (and their mass constants re-derived)."""
        ids, payload = np.asarray(ids, np.int64), np.asarray(payload, float).reshape(-1, 3)
        changed = np.any(self.events.context["payload"][ids] != payload, axis=1)
        if changed.any():
            self.events.context["payload"][ids[changed]] = payload[changed]
            self._apply_model_context(ids[changed])

    def set_wrench(self, ids: np.ndarray, body_id: int, wrench: np.ndarray) -> None:
        """External [force (3), torque (3)] on a body, world frame, held until changed."""
        self._xfrc[ids, body_id] = wrench  # a view of the batch's xfrc_applied

    def reset(self, ids: np.ndarray | None = None) -> dict:
        ids = np.arange(self.num_envs) if ids is None else np.asarray(ids, np.int64)
        self._reset_envs(ids)
        self.state = self._read_state(advance=False)
        return self._observe(self.state, reset_ids=ids, advance=False)

    def _reset_envs(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        r, rng, n = self.robot, self.rng, len(ids)
        self.batch.reset(ids, keyframe=0, stage=mujoco.mjtStage.mjSTAGE_NONE)
        for name, fn, _, params in self.event_terms:
            fn(self.events, ids, rng, **params)
        self.events.context["payload"][ids] *= self.disturbance * self.disturbed[ids, None]
        self._apply_model_context(ids)
        q = r.default_joint_pos + self._unit_noise(ids, r.num_joints) * self._init_noise
        q[:, r.upper_idx] = r.default_joint_pos[r.upper_idx]
        qpos = self._qpos[ids]
        qpos[:, r.qpos_adr] = np.clip(q, r.joint_range[:, 0], r.joint_range[:, 1])
        self._qpos[ids] = qpos
        self.batch.forward(ids)
        self.commands.reset(ids)
        self.upper_body.reset(ids)
        self.reference[ids] = [0.0, 0.0, 0.0, self.command_spec.stand_height]
        self.heading_goal[ids] = yaw_of(quat_to_rot(qpos[:, 3:7]))
        self.position_goal[ids] = qpos[:, 0:2]
        self.gait_phase[ids] = 0.0
        self.gait_envelope[ids] = 0.0
        self.gait_stepping[ids] = 0.0
        self.episode_length_buf[ids] = 0
        self.actions[ids] = 0.0
        self.prev_actions[ids] = 0.0
        self.prev_prev_actions[ids] = 0.0
        self.action_history[ids] = 0.0
        self.feet_air_time[ids] = 0.0
        self.prev_contact[ids] = True
        self.swing_peak[ids] = 0.0
        self.prev_foot_pos[ids] = self._site_xpos[ids][:, r.foot_site_ids]
        self.prev_foot_rel[ids] = self.prev_foot_pos[ids] - self._qpos[ids][:, None, 0:3]
        self.prev_com[ids] = self._subtree_com[ids, r.pelvis_body_id]
        self.odometry_xy[ids] = self._qpos[ids][:, 0:2]
        self.odometry_goal[ids] = self.odometry_xy[ids]
        self.odometry_vel[ids] = 0.0
        self.odometry_window.reset(ids, self.odometry_xy[ids])
        self.odometry_stance_vel[ids] = 0.0
        self.reference_xy[ids] = self._qpos[ids][:, 0:2]
        self.lin_vel_error_window.reset(ids, np.zeros((len(ids), 2)))
        self.lin_vel_error_mean[ids] = 0.0
        self.prev_joint_vel[ids] = 0.0
        self.push_timer[ids] = rng.uniform(*self._push["interval_s"], n)
        self.push_left[ids] = 0.0
        self.push_age[ids] = np.inf
        ctrl = self._ctrl[ids]
        ctrl[:, r.actuator_ids] = r.default_joint_pos
        self._ctrl[ids] = ctrl

    def _unit_noise(self, ids: np.ndarray, size: int) -> np.ndarray:
        """(len(ids), size) uniform in [-1, 1]: from each row's own generator where ``row_seeds`` were given."""
        if self._row_rngs is None:
            return self.rng.uniform(-1.0, 1.0, (len(ids), size))
        return np.stack([self._row_rngs[i].uniform(-1.0, 1.0, size) for i in ids])

    def _apply_model_context(self, ids: np.ndarray) -> None:
        """Write the sampled masses, payloads and gains of these envs into their per-sim model fields, and re-derive
        the model constants that follow from masses and the torso's CoM (mj_setConst): without that, MuJoCo's
        ``subtree_com`` divides the true mass moment by the nominal mass, and the CoM reads 10 % off the world
        origin's distance under a 10 % heavier robot."""
        r, ctx = self.robot, self.events.context
        mass = self._nominal_mass[None, :] * self.events.mass_scale[ids, None]
        mass[:, 0] = 0.0  # world
        mass[:, r.hand_body_ids] += ctx["payload"][ids, :2]
        mass[:, r.torso_body_id] += ctx["payload"][ids, 2]
        self._body_mass[ids] = mass
        kp = r.kp[None, :] * ctx["kp_scale"][ids]
        kd = r.kd[None, :] * ctx["kd_scale"][ids]
        gain, bias = self._gainprm[ids], self._biasprm[ids]
        gain[:, r.actuator_ids, 0] = kp
        bias[:, r.actuator_ids, 1] = -kp
        bias[:, r.actuator_ids, 2] = -kd
        self._gainprm[ids], self._biasprm[ids] = gain, bias
        self.batch.set_const(ids)  # keeps each sim's state (qpos, qvel)

    # ------------------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, dict]:
        r, n = self.robot, self.num_envs
        actions = np.asarray(actions, np.float64)
        if actions.shape != (n, self.num_actions):
            raise ValueError(f"actions must have shape ({n}, {self.num_actions}), got {actions.shape}")
        a = np.clip(actions, -self.action_clip, self.action_clip)
        self.prev_prev_actions, self.prev_actions, self.actions = self.prev_actions, self.actions, a
        self.action_history[:, 1:] = self.action_history[:, :-1]
        self.action_history[:, 0] = a
        applied = self.action_history[np.arange(n), self.events.context["action_delay"]]
        ctrl = self._ctrl
        # the prior follows the command the policy observed (an external command set since then takes effect next step)
        observed = self.state
        legs, request = applied[:, : r.num_legs], applied[:, r.num_legs] if self.gait_prior.step_request else None
        self.gait_phase, self.gait_envelope, self.gait_stepping = self.gait_prior.advance(
            self.gait_phase, self.gait_envelope, self.gait_stepping, observed.command, observed.reference, self.command_spec, request)
        drop = self.command_spec.stand_height - observed.reference[:, 3]
        prior = self.gait_prior.leg_offsets(self.gait_phase, self.gait_envelope, drop)
        ctrl[:, r.actuator_ids[r.leg_idx]] = control_targets(
            legs, prior, r.default_joint_pos[r.leg_idx], self.action_scale, self.action_clip, r.joint_range[r.leg_idx]
        )
        ctrl[:, r.actuator_ids[r.upper_idx]] = self.upper_body.step(self.dt)
        self._apply_pushes()
        self._apply_torso_wrench()
        t0 = time.perf_counter()
        self.batch.step(nstep=self.decimation, stage=mujoco.mjtStage.mjSTAGE_VEL)
        self.physics_s += time.perf_counter() - t0
        self.episode_length_buf += 1
        self.gait_phase = np.mod(self.gait_phase + self.dt / self.gait_period, 1.0)

        s = self._read_state()
        terminated = np.zeros(n, bool)
        for _, fn, _, params in self.termination_terms:
            terminated |= fn(s, **params)
        s.terminated = terminated
        self.curriculum.observe(s)
        rewards = np.zeros(n)
        for name, fn, weight, params in self.reward_terms:
            value = weight * fn(s, **params) * self.dt
            self.episode_sums[name] += value
            rewards += value
        truncated = self.episode_length_buf >= self.max_episode_length
        dones = terminated | truncated

        # Commands for the next step, then resets.
        self.commands.step(self.dt)
        self.reference = shape_reference(self.reference, self.commands.u, self.command_spec, self.commands.speed_scale)
        done_ids = np.flatnonzero(dones)
        extras = {"time_outs": truncated & ~terminated, "log": self._episode_log(done_ids, terminated)}
        if len(done_ids):
            extras["terminal_state"] = s  # the state the ended envs reached, before their reset
            self._reset_envs(done_ids)
            s = self._kept_step_events(self._read_state(advance=False), s, dones)
        else:
            s.command, s.reference = self.commands.u.copy(), self.reference.copy()
        self.state = s
        obs = self._observe(s, reset_ids=done_ids)
        return obs, rewards, dones, extras

    def _apply_torso_wrench(self) -> None:
        """The torso's external wrench: the upright assist's torque plus any push being held."""
        on = self.assist > 0.0 and self._assist_gains[0] > 0.0
        pushing = self.push_left > 1e-9  # (held for whole control steps: duration_s / dt of them)
        if not (on or self._assisted or self._pushed or pushing.any()):
            return  # (evaluation never assists or pushes here: its torso wrenches stay untouched)
        w = np.zeros((self.num_envs, 6))
        if on:
            s = self.state
            w[:, 3:6] = self.assist * upright_assist_torque(s.base_rot, s.base_ang_vel, *self._assist_gains)
        w[pushing] += self.push_wrench[pushing]
        self._xfrc[:, self._torso_body] = w
        self._assisted, self._pushed = on, bool(pushing.any())
        self.push_left = np.maximum(self.push_left - self.dt, 0.0)

    def _apply_pushes(self) -> None:
        """Every interval_s, scaled by the disturbance level: a velocity kick on the base (up to max_velocity per
        axis) and/or a torso wrench held for duration_s (|F| = U(0.5, 1) force_n in a random horizontal direction,
        yaw torque U(-1, 1) torque_nm), the shape of the wbvla_table3 protocol's pushes. With wrench_at_rest_only
        the wrench reaches only robots told to stand, where the protocol pushes them (trained under it while walking
        too, t15, t49 and t54 lost the suite's walking). Off by default: t67 and t68 with it fell under the protocol's
        push more often than the default (docs/teacher.md, session 40). The wrench reaches full strength once the
        disturbance level reaches wrench_full_at (1: with the rest of the disturbance), rising in proportion before;
        robots told to move get wrench_moving_share of it (wrench_at_rest_only: none). Neither helped: t69 and t70
        fell under the protocol's push in 10 and 9 of 10 runs (session 41). With wrench_replaces_kick a robot the
        wrench reaches gets no kick on that push: else a robot at rest under t67's schedule met a kick of up to
        max_velocity per axis and the torso force at once, a push beyond the protocol's (t76 with it fell more,
        session 44). max_angular_velocity adds pelvis roll and pitch rates to the kick: the protocol's force lands on
        the torso, above the CoM, and topples far more robots there than on the pelvis (cfg/suites/push_site.yaml);
        t77 with it fell as often and sidestepped slow (session 44)."""
        p = self._push
        if not p["enabled"]:
            return
        self.push_age += self.dt
        self.push_timer -= self.dt
        due = np.flatnonzero(self.push_timer <= 0)
        if len(due) == 0:
            return
        k, rng, level = len(due), self.rng, self.disturbance * self.disturbed[due]
        wrenched = p["force_n"] > 0 or p["torque_nm"] > 0
        if wrenched:
            held = min(self.disturbance / p["wrench_full_at"], 1.0) * self.disturbed[due]
            if p["wrench_moving_share"] < 1.0:
                held = held * np.where(is_moving(self.commands.u[due], self.reference[due]), p["wrench_moving_share"], 1.0)
        if p["max_velocity"] * self.disturbance > 0:
            v = p["max_velocity"] * level[:, None]
            if wrenched and p["wrench_replaces_kick"]:
                v = v * (held <= 0)[:, None]
            qvel = self._qvel[due]
            qvel[:, :2] += rng.uniform(-v, v, (k, 2))
            if p["max_angular_velocity"] > 0:  # roll and pitch rates, the pelvis frame (a free joint's angular qvel)
                w = p["max_angular_velocity"] * (v[:, :1] > 0) * level[:, None]
                qvel[:, 3:5] += rng.uniform(-w, w, (k, 2))
            self._qvel[due] = qvel
        if wrenched:
            f = p["force_n"] * held * rng.uniform(0.5, 1.0, k)
            ang = rng.uniform(-np.pi, np.pi, k)
            wrench = np.zeros((k, 6))
            wrench[:, 0], wrench[:, 1] = f * np.cos(ang), f * np.sin(ang)
            wrench[:, 5] = p["torque_nm"] * held * rng.uniform(-1.0, 1.0, k)
            self.push_wrench[due] = wrench
            self.push_left[due] = p["duration_s"]
        self.push_timer[due] = rng.uniform(*p["interval_s"], k)
        self.push_age[due[level > 0]] = 0.0

    def _episode_log(self, done_ids: np.ndarray, terminated: np.ndarray) -> dict:
        if len(done_ids) == 0:
            return {}
        log = {}
        seconds = self.max_episode_length * self.dt
        for name, sums in self.episode_sums.items():
            log[f"Episode_Reward/{name}"] = float(np.mean(sums[done_ids]) / seconds)
            sums[done_ids] = 0.0
        log["Episode_Termination/fell"] = float(np.mean(terminated[done_ids]))
        return log

    @staticmethod
    def _kept_step_events(fresh: State, stepped: State, reset: np.ndarray) -> State:
        """The re-read after resets, with what only the step's own read measures (touchdowns, contacts made, air time,
        finite differences) kept for the envs that did not reset: a batch mate's reset must not erase them."""
        kept = ~reset
        for name in STEP_EVENT_FIELDS:
            getattr(fresh, name)[kept] = getattr(stepped, name)[kept]
        return fresh

    # ------------------------------------------------------------------------------------------------------
    def _read_state(self, advance: bool = True) -> State:
        """Read the batch into a State. ``advance`` moves the per-step trackers (air time, finite differences);
        a re-read after resets does not, so each step advances them exactly once."""
        r = self.robot
        qpos, qvel = self._qpos, self._qvel
        quat = qpos[:, 3:7]
        rot = quat_to_rot(quat)
        lin_world = qvel[:, 0:3]
        joint_pos = qpos[:, r.qpos_adr]
        joint_vel = qvel[:, r.dof_adr]
        foot_pos = self._site_xpos[:, r.foot_site_ids]
        foot_force = self._sensordata[:, r.foot_touch_sensor_adr]
        contact = foot_force > CONTACT_FORCE_N
        com = self._subtree_com[:, r.pelvis_body_id].copy()
        if advance:
            first_contact = contact & ~self.prev_contact
            touchdown, self.swing_peak = count_steps(contact, self.prev_contact, foot_pos[:, :, 2], self.swing_peak)
            self.feet_air_time += self.dt
            air_time = self.feet_air_time.copy()
            self.feet_air_time[contact] = 0.0
            self.prev_contact = contact
            foot_vel = (foot_pos - self.prev_foot_pos) / self.dt
            self.prev_foot_pos = foot_pos.copy()
            com_vel = (com - self.prev_com) / self.dt
            self.prev_com = com.copy()
            joint_acc = (joint_vel - self.prev_joint_vel) / self.dt
            self.prev_joint_vel = joint_vel.copy()
        else:
            first_contact = np.zeros_like(contact)
            touchdown = np.zeros_like(contact)
            air_time = self.feet_air_time.copy()
            foot_vel = np.zeros_like(foot_pos)
            com_vel = np.zeros_like(com)
            joint_acc = np.zeros_like(joint_vel)
        yaw = yaw_of(rot)
        xy = qpos[:, 0:2]
        if advance:  # the goals integrate the reference that was in effect during this step
            spec = self.command_spec
            self.heading_goal, heading_error = advance_heading_goal(self.heading_goal, yaw, self.reference[:, 2], spec)
            flags = self.state.command  # the command that shaped this step's reference (as the controller's goal sees it)
            self.position_goal, position_error = advance_position_goal(self.position_goal, xy, self.heading_goal, self.reference[:, :2], flags, spec)
            foot_rel = foot_pos - qpos[:, None, 0:3]
            odometry_xy = odometry.advance(self.odometry_xy, self.prev_foot_rel, foot_rel, reference_at_rest(self.reference))
            self.odometry_vel = (odometry_xy - self.odometry_xy) / self.dt
            self.odometry_xy = odometry_xy
            self.odometry_stance_vel = self.odometry_window.advance(odometry_xy)
            self.prev_foot_rel = foot_rel
            self.odometry_goal, odometry_error = advance_position_goal(self.odometry_goal, self.odometry_xy, self.heading_goal, self.reference[:, :2], flags, spec)
            self.reference_xy += self.dt * rotate_planar(self.reference[:, :2], yaw)
            self.lin_vel_error_mean = self.lin_vel_error_window.advance(xy - self.reference_xy)
        else:
            heading_error, position_error = wrap_angle(self.heading_goal - yaw), self.position_goal - xy
            odometry_error = self.odometry_goal - self.odometry_xy
        ctx = self.events.context
        moving = is_moving(self.commands.u, self.reference)
        return State(
            base_pos=qpos[:, 0:3].copy(),
            base_quat=quat.copy(),
            base_rot=rot,
            yaw=yaw,
            base_lin_vel=np.einsum("nji,nj->ni", rot, lin_world),
            base_ang_vel=qvel[:, 3:6].copy(),
            projected_gravity=-rot[:, 2, :],
            joint_pos=joint_pos,
            joint_pos_rel=joint_pos - r.default_joint_pos,
            joint_soft_limits=self._soft_limits,
            joint_vel=joint_vel,
            joint_acc=joint_acc,
            joint_torque=self._actuator_force[:, r.actuator_ids],
            foot_pos=foot_pos,
            foot_vel=foot_vel,
            foot_up=self._site_xmat[:, r.foot_site_ids].reshape(-1, 2, 3, 3)[:, :, :, 2].copy(),
            foot_force=foot_force,
            foot_contact=contact,
            first_contact=first_contact,
            touchdown=touchdown,
            feet_air_time=air_time,
            com=com,
            com_vel=com_vel,
            torso_ang_vel=self._cvel[:, r.torso_body_id, 0:3].copy(),
            command=self.commands.u.copy(),
            reference=self.reference.copy(),
            heading_error=heading_error,
            position_error=rotate_planar(position_error, -yaw),  # heading frame
            odometry_position_error=rotate_planar(odometry_error, -yaw),
            odometry_lin_vel=rotate_planar(self.odometry_vel, -yaw),
            odometry_stance_vel=rotate_planar(self.odometry_stance_vel, -yaw),
            odometry_xy=self.odometry_xy.copy(),
            lin_vel_error_mean=rotate_planar(self.lin_vel_error_mean, -yaw),
            moving=moving,
            squat_commanded=squat_commanded(self.commands.u, self.command_spec),
            push_age=self.push_age.copy(),
            upper_body_speed=self.upper_body.target_speed.copy(),
            gait_phase=self.gait_phase.copy(),
            action=self.actions,
            prev_action=self.prev_actions,
            prev_prev_action=self.prev_prev_actions,
            friction=ctx["friction"],
            link_mass_scale=ctx["link_mass_scale"],
            torso_com_offset=ctx["torso_com_offset"],
            kp_scale=ctx["kp_scale"],
            kd_scale=ctx["kd_scale"],
            payload=ctx["payload"],
            action_delay=ctx["action_delay"],
        )

    def raw_frame(self, s: State) -> np.ndarray:
        """The deployable observation frame (raw units, schema order), before noise, lag and scaling."""
        return np.concatenate([obs_terms.TERMS[t.name][0](s) for t in self.schema["policy"].terms], axis=1)

    def _observe(self, s: State, reset_ids: np.ndarray, advance: bool = True) -> dict:
        """Observations of all envs. ``advance`` pushes a new frame into every env's lag and history buffers
        (a step); without it only the ``reset_ids`` buffers are refilled and the others stay as they are."""
        n = self.num_envs
        frame = self.raw_frame(s)
        if self._noise_enabled:
            frame = frame + self._unit_noise(np.arange(n), frame.shape[1]) * self._frame_noise
        if advance:
            self.frame_lag[:, 1:] = self.frame_lag[:, :-1]
            self.frame_lag[:, 0] = frame
        if len(reset_ids):
            self.frame_lag[reset_ids] = frame[reset_ids, None]
        lagged = self.frame_lag[np.arange(n), self.events.sensor_lag]
        scaled = np.clip(lagged * self._frame_scale, -self._frame_clip, self._frame_clip)
        if advance:
            self.history[:, :-1] = self.history[:, 1:]
            self.history[:, -1] = scaled
        if len(reset_ids):
            self.history[reset_ids] = scaled[reset_ids, None]
        priv = np.concatenate([obs_terms.TERMS[t.name][0](s) for t in self._priv.terms], axis=1)
        return {
            "policy": self.history.reshape(n, -1).copy(),
            "privileged": np.clip(priv * self._priv_scale, -self._priv_clip, self._priv_clip),
        }

    def check_schema(self) -> None:
        """Every term returns the size its schema entry states: fails naming the term (run at start-up)."""
        s = self.state
        for group in self.schema.groups:
            for t in group.terms:
                out = obs_terms.TERMS[t.name][0](s)
                if out.ndim != 2 or out.shape != (self.num_envs, t.size):
                    raise SchemaMismatch(
                        f"observation term '{t.name}' (group '{group.name}') returned shape {out.shape}, schema says ({self.num_envs}, {t.size})"
                    )
