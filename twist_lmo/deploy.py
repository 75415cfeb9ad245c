"""Load an exported LMO controller (``logs/<expid>/exported/``) and run it: the one loader sim2sim and users share.

An exported folder holds ``policy.pt`` (TorchScript), ``policy.onnx`` (ONNX, one file, dynamic batch) and
``policy.json`` (metadata, docs/export.md). Both model files compute the same deployable step::

    (frame (B,F) raw, [privileged (B,P) raw, teachers only], state (B,S))  ->  (targets (B,12), action (B,12), next_state (B,S))

with observation scale/clip, history stacking, the rsl-rl normalizer, the network, default pose, action scale and
the joint-range clip all inside the graph. A zero state row is the reset state.

Three ways in, from low to high level:

- ``load_policy(dir, backend)`` → ``DeployedStep``: feed raw frames and carry the state yourself;
- ``LmoController.load(dir)``: feed one tick of measurements (command, gyro, projected gravity, joint positions and
  velocities); it builds the frame (reference shaping, gait clock, last action) in the trained order itself;
- ``ExportedPolicyAdapter.load(dir)``: the policy interface of ``twist_lmo.eval`` (batched, on the env's observations).

Loading refuses, each with its own message: a missing or malformed ``policy.json``, missing or extra metadata keys,
an unsupported format version, a model file whose SHA-256 differs from the metadata (tampered or replaced), a model
whose input/output shapes disagree with the metadata, a frame or state of the wrong size, and joint names that the
target robot lacks. Nothing here imports the training code (rsl-rl, the env): only numpy, onnxruntime or torch,
and the command shaping of ``twist_lmo.commands``.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from twist_lmo import odometry
from twist_lmo.commands import CommandSpec, advance_heading_goal, advance_position_goal, rotate_planar, shape_reference
from twist_lmo.gait import GaitPrior, reference_at_rest
from twist_lmo.mdp.observations import TERMS as OBSERVATION_TERMS

FORMAT_VERSION = 8  # 2: control.gait_prior; 3: commands.goal_leash, the squat posture in control.gait_prior; 4: control.odometry_stance;
# 5: commands.stop_goal; 6: control.gait_prior.fade; 7: control.gait_prior.step_request; 8: control.gait_prior.committed_step
READABLE_VERSIONS = (2, 3, 4, 5, 6, 7, 8)  # a version-2 export has no heading goal and no squat posture, and runs as trained
BACKENDS = {"onnx": "policy.onnx", "torchscript": "policy.pt"}
BACKEND_ALIASES = {"jit": "torchscript", "pt": "torchscript", "ort": "onnx"}

# Every key policy.json must have, per section; anything else is refused as well (written by another version).
# Older versions lack the keys added after them (SINCE_VERSION).
METADATA_KEYS: dict[str, tuple[str, ...]] = {
    "": ("format_version", "robot", "control", "observation", "state", "model", "commands", "training", "versions", "files"),
    "robot": (
        "name", "mjcf", "mjcf_sha256", "joint_names", "action_joint_names", "default_joint_pos",
        "kp", "kd", "effort_limit", "joint_range", "stand_height",
    ),
    "control": ("dt", "physics_dt", "decimation", "action_scale", "action_clip", "gait_period_s", "gait_prior", "target", "odometry_stance"),
    "observation": ("groups", "frame_size", "history_length", "terms", "privileged_size", "privileged_terms"),
    "state": ("size", "layout", "initial"),
    "model": (
        "class_name", "recurrent", "rnn_type", "rnn_hidden_dim", "rnn_num_layers", "obs_normalization",
        "network_input_size", "inputs", "outputs", "onnx_opset",
    ),
    "commands": ("flags", "cruise_speed", "max_accel", "height_range", "height_rate", "dt", "shaping", "goal_leash", "stop_goal"),
    "training": ("expid", "iteration", "checkpoint", "git_commit", "exported_at", "config"),
    "versions": ("python", "numpy", "torch", "onnx", "onnxruntime", "mujoco", "rsl_rl"),
    "files": tuple(BACKENDS.values()),
}
SINCE_VERSION = {("commands", "goal_leash"): 3, ("control", "odometry_stance"): 4, ("commands", "stop_goal"): 5}
TERM_KEYS = ("name", "size", "scale", "noise", "clip")
FILE_KEYS = ("sha256", "bytes")
LAYOUT_KEYS = ("name", "offset", "shape", "meaning")

ODOMETRY_TERMS = ("odometry_position_error", "odometry_lin_vel", "odometry_stance_vel")  # what LmoController needs foot_rel= for
# The policy-frame terms LmoController can build from one tick of measurements.
CONTROLLER_TERMS = ("command", "reference", "heading_error", "gait_clock", "base_ang_vel", "projected_gravity", "joint_pos_rel", "joint_vel",
                    "last_action", *ODOMETRY_TERMS)


class DeployError(ValueError):
    """An exported policy that cannot be loaded or fed as asked; the message says what and where."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------------------------
# metadata
def _check_keys(d, keys: Sequence[str], where: str, path: Path) -> None:
    if not isinstance(d, dict):
        raise DeployError(f"{path}: '{where}' must be a mapping, got {type(d).__name__}")
    missing = [k for k in keys if k not in d]
    extra = sorted(set(d) - set(keys))
    if missing:
        raise DeployError(f"{path}: metadata is incomplete: '{where}' is missing {missing} (re-export with this version)")
    if extra:
        raise DeployError(f"{path}: metadata has unknown keys in '{where}': {extra} (written by another exporter version?)")


def num_actions(meta: dict) -> int:
    """The policy's action size: one per action joint, and a step request after them (gait.py) if it makes one."""
    return len(meta["robot"]["action_joint_names"]) + int(meta["control"]["gait_prior"].get("step_request", False) is True)


def odometry_stance(meta: dict) -> str:
    """The leg odometry's stance rule the policy was trained with; exports before format 4 do not say (the env's)."""
    return meta["control"].get("odometry_stance", odometry.STANCE_RULE)


def check_metadata(meta: dict, path: Path = Path("policy.json")) -> None:
    """Refuse missing or extra keys, a foreign format version and inconsistent sizes; messages name the key."""
    _check_keys(meta, METADATA_KEYS[""], "<top level>", path)
    version = meta["format_version"]
    if version not in READABLE_VERSIONS:
        raise DeployError(f"{path}: format_version {version!r} is not one this version reads {READABLE_VERSIONS}")
    for section, keys in METADATA_KEYS.items():
        if section:
            _check_keys(meta[section], tuple(k for k in keys if SINCE_VERSION.get((section, k), 0) <= version), section, path)
    stance = odometry_stance(meta)
    if stance not in odometry.STANCE_RULES:
        raise DeployError(f"{path}: control.odometry_stance {stance!r} is not one of {list(odometry.STANCE_RULES)}")
    obs, robot, state = meta["observation"], meta["robot"], meta["state"]
    for group in ("terms", "privileged_terms"):
        if not isinstance(obs[group], list):
            raise DeployError(f"{path}: 'observation.{group}' must be a list")
        for i, t in enumerate(obs[group]):
            _check_keys(t, TERM_KEYS, f"observation.{group}[{i}]", path)
    for name in BACKENDS.values():
        _check_keys(meta["files"][name], FILE_KEYS, f"files.{name}", path)
    if not isinstance(state["layout"], list):
        raise DeployError(f"{path}: 'state.layout' must be a list")
    for i, e in enumerate(state["layout"]):
        _check_keys(e, LAYOUT_KEYS, f"state.layout[{i}]", path)
    frame = sum(int(t["size"]) for t in obs["terms"])
    if frame != obs["frame_size"]:
        raise DeployError(f"{path}: observation terms add up to {frame} values but 'observation.frame_size' is {obs['frame_size']}")
    priv = sum(int(t["size"]) for t in obs["privileged_terms"])
    if priv != obs["privileged_size"]:
        raise DeployError(f"{path}: privileged terms add up to {priv} values but 'observation.privileged_size' is {obs['privileged_size']}")
    layout_size = sum(int(np.prod(e["shape"])) for e in state["layout"])
    if layout_size != state["size"]:
        raise DeployError(f"{path}: state layout adds up to {layout_size} values but 'state.size' is {state['size']}")
    nj, na = len(robot["joint_names"]), len(robot["action_joint_names"])
    for key in ("default_joint_pos", "kp", "kd", "effort_limit", "joint_range"):
        if len(robot[key]) != nj:
            raise DeployError(f"{path}: 'robot.{key}' has {len(robot[key])} entries for {nj} joints")
    unknown = [n for n in robot["action_joint_names"] if n not in robot["joint_names"]]
    if unknown:
        raise DeployError(f"{path}: action joints {unknown} are not among 'robot.joint_names'")
    if na == 0:
        raise DeployError(f"{path}: 'robot.action_joint_names' is empty")


def read_metadata(directory: str | Path) -> dict:
    """policy.json of an exported folder, checked for completeness and consistency (not the model hashes)."""
    d = Path(directory)
    p = d / "policy.json"
    if not d.is_dir():
        raise DeployError(f"exported policy folder not found: {d}")
    if not p.is_file():
        raise DeployError(f"{d} is not an exported policy: no policy.json (export with: bash to_jit.sh <expid>)")
    try:
        meta = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DeployError(f"{p}: not valid JSON: {e}") from e
    try:
        check_metadata(meta, p)
    except DeployError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as e:  # a key of the wrong type
        raise DeployError(f"{p}: malformed metadata: {type(e).__name__}: {e}") from e
    return meta


def verify_file(directory: str | Path, name: str, meta: dict) -> Path:
    """The model file ``name`` of an export, refused unless its SHA-256 is the one in the metadata."""
    path = Path(directory) / name
    if not path.is_file():
        raise DeployError(f"{path} is missing (the export is incomplete)")
    want = meta["files"][name]
    got = sha256_file(path)
    if got != want["sha256"]:
        raise DeployError(
            f"{path}: SHA-256 {got[:16]}… does not match policy.json ({str(want['sha256'])[:16]}…): "
            "the file was modified or replaced after export; re-export it"
        )
    return path


def command_spec_from_dict(d: dict) -> CommandSpec:
    """The CommandSpec that CommandSpec.to_dict() wrote (metadata 'commands')."""
    if d.get("shaping") != "rate_limited_ramp":
        raise DeployError(f"policy.json: command shaping {d.get('shaping')!r} is not supported (only 'rate_limited_ramp')")
    try:
        return CommandSpec.from_dict(d)
    except ValueError as e:  # a value CommandSpec refuses (the stop goal rule), named by its key
        raise DeployError(f"policy.json: {e}") from e


def joint_index(policy_names: Sequence[str], robot_names: Sequence[str], what: str = "policy") -> np.ndarray:
    """Positions of ``policy_names`` within the target robot's ``robot_names``; refuses names the robot lacks."""
    robot_names = list(robot_names)
    missing = [n for n in policy_names if n not in robot_names]
    if missing:
        raise DeployError(f"the target robot lacks joints the {what} needs: {missing} (robot has {len(robot_names)} joints: {robot_names})")
    return np.array([robot_names.index(n) for n in policy_names], np.int64)


# ---------------------------------------------------------------------------------------------------------------
# the step
class DeployedStep:
    """One control step of an exported policy, batched, on numpy float32 arrays.

    ``targets, action, next_state = step(frame, state)`` (teachers: ``step(frame, state, privileged)``).
    ``frame`` is the raw policy frame (B, F) in the order of ``meta['observation']['terms']``; ``state`` (B, S)
    starts as ``initial_state(B)`` (zeros) and is the returned ``next_state`` of the previous tick; zeroing a row
    resets that robot (history refilled from its next frame, recurrent state cleared).
    """

    def __init__(self, directory: Path, meta: dict, backend: str, runner, path: Path):
        self.directory = directory
        self.meta = meta
        self.backend = backend
        self.path = path
        self._run = runner
        obs = meta["observation"]
        self.frame_size = int(obs["frame_size"])
        self.privileged_size = int(obs["privileged_size"]) if "privileged" in obs["groups"] else 0
        self.state_size = int(meta["state"]["size"])
        self.num_actions = num_actions(meta)

    @property
    def needs_privileged(self) -> bool:
        return self.privileged_size > 0

    def initial_state(self, batch: int = 1) -> np.ndarray:
        return np.zeros((batch, self.state_size), np.float32)

    @staticmethod
    def reset_state(state: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Zero the state rows where ``mask`` is true (all rows without a mask), in place; returns ``state``."""
        if mask is None:
            state[:] = 0.0
        else:
            state[np.asarray(mask, bool)] = 0.0
        return state

    def _input(self, x, size: int, what: str, batch: int | None) -> np.ndarray:
        x = np.asarray(x, np.float32)
        if x.ndim != 2 or x.shape[1] != size:
            raise DeployError(f"{what} must have shape (batch, {size}), got {x.shape}{self._hint(what)}")
        if batch is not None and x.shape[0] != batch:
            raise DeployError(f"{what} has batch {x.shape[0]}, the frame has {batch}")
        return np.ascontiguousarray(x)

    def _hint(self, what: str) -> str:
        if what == "frame":
            terms = ", ".join(f"{t['name']}({t['size']})" for t in self.meta["observation"]["terms"])
            return f"; the frame is [{terms}]"
        if what == "state":
            return "; start from initial_state(batch) and pass back each next_state"
        return ""

    def __call__(self, frame, state, privileged=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        frame = self._input(frame, self.frame_size, "frame", None)
        b = frame.shape[0]
        state = self._input(state, self.state_size, "state", b)
        if self.needs_privileged:
            if privileged is None:
                raise DeployError(
                    f"this is a teacher policy: it needs the privileged observation ({self.privileged_size} raw values) as well"
                )
            privileged = self._input(privileged, self.privileged_size, "privileged", b)
        elif privileged is not None:
            raise DeployError("this policy takes no privileged observation (it is a student/deployable policy)")
        return self._run(frame, privileged, state)


def _ort_runner(path: Path, meta: dict, threads: int):
    import onnxruntime as ort  # noqa: PLC0415

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    try:
        sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types on a bad file
        raise DeployError(f"{path}: onnxruntime cannot load it: {e}") from e
    _check_signature(path, meta, {i.name: i.shape for i in sess.get_inputs()}, {o.name: o.shape for o in sess.get_outputs()})
    names = [i["name"] for i in meta["model"]["inputs"]]
    outs = [o["name"] for o in meta["model"]["outputs"]]
    has_priv = "privileged" in names

    def run(frame, privileged, state):
        feed = {"frame": frame, "state": state}
        if has_priv:
            feed["privileged"] = privileged
        return tuple(sess.run(outs, feed))

    run.session = sess
    return run


def _check_signature(path: Path, meta: dict, inputs: dict, outputs: dict) -> None:
    """The model's inputs/outputs (names and trailing sizes) against the metadata."""
    for kind, declared, actual in (("input", meta["model"]["inputs"], inputs), ("output", meta["model"]["outputs"], outputs)):
        names = [d["name"] for d in declared]
        if sorted(names) != sorted(actual):
            raise DeployError(f"{path}: model {kind}s are {sorted(actual)}, policy.json declares {sorted(names)}")
        for d in declared:
            shape = actual[d["name"]]
            if shape is not None and len(shape) == len(d["shape"]) and isinstance(shape[-1], int) and shape[-1] != d["shape"][-1]:
                raise DeployError(f"{path}: model {kind} '{d['name']}' has size {shape[-1]}, policy.json says {d['shape'][-1]}")
    obs = meta["observation"]
    want = {"frame": obs["frame_size"], "state": meta["state"]["size"], "privileged": obs["privileged_size"]}
    for d in meta["model"]["inputs"]:
        if d["name"] in want and d["shape"][-1] != want[d["name"]]:
            raise DeployError(
                f"{path}: policy.json model input '{d['name']}' has size {d['shape'][-1]} "
                f"but the observation/state sections say {want[d['name']]}"
            )


def _torchscript_runner(path: Path, meta: dict):
    import torch  # noqa: PLC0415

    with warnings.catch_warnings():  # torch >= 2.10 marks TorchScript deprecated; it still loads and runs
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            module = torch.jit.load(str(path), map_location="cpu")
        except Exception as e:  # torch raises RuntimeError variants on a bad archive
            raise DeployError(f"{path}: torch.jit cannot load it: {e}") from e
        module.eval()
        try:
            module = torch.jit.freeze(module)  # weights folded in: a little faster, bit-identical outputs
        except RuntimeError:
            pass
    names = [i["name"] for i in meta["model"]["inputs"]]
    has_priv = "privileged" in names

    def run(frame, privileged, state):
        with torch.inference_mode():
            args = [torch.from_numpy(frame)]
            if has_priv:
                args.append(torch.from_numpy(privileged))
            args.append(torch.from_numpy(state))
            return tuple(t.numpy() for t in module(*args))

    # one dummy step: the module's shapes against the metadata
    obs = meta["observation"]
    sizes = {"frame": obs["frame_size"], "privileged": obs["privileged_size"], "state": meta["state"]["size"]}
    dummy = {n: np.zeros((1, k), np.float32) for n, k in sizes.items()}
    try:
        out = run(dummy["frame"], dummy["privileged"], dummy["state"])
    except Exception as e:  # a module that does not take the declared inputs
        raise DeployError(f"{path}: the TorchScript module does not run on the inputs policy.json declares: {e}") from e
    inputs = {n: [1, sizes[n]] for n in names}
    _check_signature(path, meta, inputs, {o["name"]: list(t.shape) for o, t in zip(meta["model"]["outputs"], out)})
    run.module = module
    return run


def load_policy(
    directory: str | Path,
    backend: str = "onnx",
    robot_joint_names: Sequence[str] | None = None,
    mjcf_sha256: str | None = None,
    threads: int = 1,
) -> DeployedStep:
    """Load one model file of an export with its metadata, verified (see the module docstring for the refusals).

    ``robot_joint_names``: the target robot's joints; refused if it lacks any joint the policy observes or commands.
    ``mjcf_sha256``: when given, refused unless the policy was trained on exactly that model file.
    ``threads``: onnxruntime intra-op threads (1 is fastest at batch 1).
    """
    backend = BACKEND_ALIASES.get(backend, backend)
    if backend not in BACKENDS:
        raise DeployError(f"unknown backend {backend!r}; choose one of {sorted(BACKENDS)}")
    d = Path(directory)
    meta = read_metadata(d)
    path = verify_file(d, BACKENDS[backend], meta)
    robot = meta["robot"]
    if robot_joint_names is not None:
        joint_index(robot["joint_names"], robot_joint_names, "policy's observation")
        joint_index(robot["action_joint_names"], robot_joint_names, "policy's action")
    if mjcf_sha256 is not None and mjcf_sha256 != robot["mjcf_sha256"]:
        raise DeployError(
            f"the policy was trained on {robot['mjcf']} (sha256 {robot['mjcf_sha256'][:16]}…), "
            f"not on the given model ({mjcf_sha256[:16]}…)"
        )
    runner = _ort_runner(path, meta, threads) if backend == "onnx" else _torchscript_runner(path, meta)
    return DeployedStep(d, meta, backend, runner, path)


# ---------------------------------------------------------------------------------------------------------------
# one tick of measurements -> targets
class LmoController:
    """The exported step plus the frame it needs, built from one tick of measurements, in the trained order.

    Per tick (every ``dt`` seconds) call ``step(u, gyro, projected_gravity, joint_pos, joint_vel, yaw=...)``:

    - ``u`` (4,): the LMO command [s_x, s_y, s_psi, h*] (flags in {-1,0,1}, h* in the command height range);
    - ``gyro`` (3,): pelvis angular velocity, body frame, rad/s;
    - ``projected_gravity`` (3,): the unit gravity vector in the pelvis frame;
    - ``joint_pos``, ``joint_vel`` (J,): all joints, in ``robot_joint_names`` order if given, else the policy's order
      (``meta['robot']['joint_names']``);
    - ``privileged`` (P,): teachers only;
    - ``yaw``: the pelvis heading (rad, from the IMU orientation), needed by policies that observe ``heading_error``
      or the leg odometry (``odometry_position_error``, ``odometry_lin_vel``, ``odometry_stance_vel``);
    - ``foot_rel`` (2, 3): each sole's position minus the pelvis position, world-aligned axes, m (the legs' forward
      kinematics turned by the IMU orientation; left, right), needed by policies that observe the leg odometry.

    Returns the leg joint position targets (``action_joint_names`` order; ``action_index`` maps them into the
    robot's joint list). The reference shaping (commands.shape_reference), the gait clock, the gait prior's envelope
    (gait.py), the heading goal and the last action are kept here, as in training: on the first tick after ``reset``
    the reference is at rest at the stand height, the gait phase and envelope are 0, the heading goal is the
    measured yaw and the leg odometry and its position goal start at the origin; each later tick advances the phase
    by dt / gait period, the heading goal by the reference yaw rate (commands.advance_heading_goal), the odometry by
    the stance foot (odometry.advance) and its goal by the reference velocity (commands.advance_position_goal), and
    shapes the reference toward u. Targets are control.target: the graph's
    action plus the gait prior. Inputs may also be batched: (B, ...) with ``batch=B``.
    """

    def __init__(self, step: DeployedStep, robot_joint_names: Sequence[str] | None = None, batch: int = 1):
        self.policy = step
        meta = step.meta
        robot, ctl, obs = meta["robot"], meta["control"], meta["observation"]
        self.spec = command_spec_from_dict(meta["commands"])
        self.dt = float(ctl["dt"])
        if abs(self.spec.dt - self.dt) > 1e-9:
            raise DeployError(f"policy.json: command dt {self.spec.dt} differs from the control dt {self.dt}")
        self.gait_period = float(ctl["gait_period_s"])
        try:
            self.gait_prior = GaitPrior.from_dict(ctl["gait_prior"])
        except ValueError as e:  # a fade rule this version does not know, named by its key
            raise DeployError(f"policy.json: {e}") from e
        self.joint_names = list(robot["joint_names"])
        self.action_joint_names = list(robot["action_joint_names"])
        self.default_joint_pos = np.asarray(robot["default_joint_pos"], float)
        leg = [self.joint_names.index(n) for n in self.action_joint_names]
        self.default_leg = self.default_joint_pos[leg]
        self.leg_range = np.asarray(robot["joint_range"], float)[leg]
        self.action_scale, self.action_clip = float(ctl["action_scale"]), float(ctl["action_clip"])
        names = self.joint_names if robot_joint_names is None else list(robot_joint_names)
        self.obs_index = joint_index(self.joint_names, names, "policy's observation")
        self.action_index = joint_index(self.action_joint_names, names, "policy's action")
        self.num_robot_joints = len(names)
        self.terms = [(t["name"], int(t["size"])) for t in obs["terms"]]
        for name, size in self.terms:
            if name not in CONTROLLER_TERMS:
                raise DeployError(
                    f"the policy observes '{name}', which LmoController cannot build from one tick of measurements "
                    f"(it builds {list(CONTROLLER_TERMS)}); build the frame yourself and use DeployedStep"
                )
            built = OBSERVATION_TERMS[name][1](len(self.joint_names), step.num_actions)
            if built != size:
                raise DeployError(f"policy.json: term '{name}' has size {size}, LmoController builds {built}")
        self.needs_odometry = any(name in ODOMETRY_TERMS for name, _ in self.terms)
        self.stance_rule_at_rest = odometry_stance(meta) == odometry.STANCE_RULE  # lower_foot: the walking rule throughout
        if self.needs_odometry and "odometry_stance" not in ctl:
            warnings.warn(
                f"policy.json format {meta['format_version']} does not record the odometry's stance rule: running "
                f"'{odometry.STANCE_RULE}' (the env's since session 9; a student exported before it trained with '{odometry.LOWER_FOOT_RULE}')",
                stacklevel=2,
            )
        self.needs_yaw = "heading_error" in dict(self.terms) or self.needs_odometry
        self.batch = int(batch)
        self.state = step.initial_state(self.batch)
        self.reference = np.zeros((self.batch, 4))
        self.reference_command = np.zeros((self.batch, 4))  # the command that shaped ``reference`` (its stop flags)
        self.heading_goal = np.zeros(self.batch)
        self.odometry_xy = np.zeros((self.batch, 2))
        self.odometry_goal = np.zeros((self.batch, 2))
        self.prev_foot_rel = np.zeros((self.batch, 2, 3))
        self.odometry_window = odometry.WindowVelocity(self.batch, odometry.stance_window_steps(self.gait_period, self.dt), self.dt)
        self.phase = np.zeros(self.batch)
        self.envelope = np.zeros(self.batch)
        self.stepping = np.zeros(self.batch)  # a committed requested step's leg (gait.py)
        self.last_action = np.zeros((self.batch, step.num_actions))
        self.first = np.ones(self.batch, bool)
        self.frame = np.zeros((self.batch, step.frame_size))
        self.reset()

    @classmethod
    def load(
        cls, directory: str | Path, backend: str = "onnx", robot_joint_names: Sequence[str] | None = None, batch: int = 1, **kw
    ) -> "LmoController":
        return cls(load_policy(directory, backend, robot_joint_names, **kw), robot_joint_names, batch)

    @property
    def kp(self) -> np.ndarray:
        """PD stiffness of the action joints (the gains the policy was trained with)."""
        return np.asarray(self.policy.meta["robot"]["kp"])[[self.joint_names.index(n) for n in self.action_joint_names]]

    @property
    def kd(self) -> np.ndarray:
        return np.asarray(self.policy.meta["robot"]["kd"])[[self.joint_names.index(n) for n in self.action_joint_names]]

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start over (all robots, or those where ``mask`` is true): rest reference, phase and envelope 0, no last
        action, zero state."""
        m = np.ones(self.batch, bool) if mask is None else np.asarray(mask, bool).reshape(self.batch)
        self.reference[m] = [0.0, 0.0, 0.0, self.spec.stand_height]
        self.reference_command[m] = [0.0, 0.0, 0.0, self.spec.stand_height]
        self.phase[m] = 0.0
        self.envelope[m] = 0.0
        self.stepping[m] = 0.0
        self.last_action[m] = 0.0
        self.first[m] = True
        self.state[m] = 0.0

    def _advance_odometry(self, foot_rel, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One tick of the leg odometry and its position goal (which integrates the previous tick's reference, its lead
        capped on a stop by the flags of the command that shaped it, as in training);
        returns goal minus odometry, the odometry's velocity over the tick and its mean over the last stance, all in
        the heading frame."""
        if foot_rel is None:
            raise DeployError(f"this policy observes the leg odometry ({' or '.join(ODOMETRY_TERMS)}): pass foot_rel= (each sole minus the pelvis, world axes, m)")
        rel = np.asarray(foot_rel, float)
        rel = rel.reshape(1, 2, 3) if rel.shape == (2, 3) else rel
        if rel.shape != (self.batch, 2, 3):
            raise DeployError(f"foot_rel must have shape (2, 3) or ({self.batch}, 2, 3), got {np.shape(foot_rel)}")
        first = self.first  # robots just reset start at the origin with the goal on them, as the heading goal does
        self.prev_foot_rel[first] = rel[first]
        self.odometry_xy[first] = 0.0
        self.odometry_goal[first] = 0.0
        self.odometry_window.reset(first, self.odometry_xy[first])
        at_rest = reference_at_rest(self.reference) & self.stance_rule_at_rest
        odometry_xy = odometry.advance(self.odometry_xy, self.prev_foot_rel, rel, at_rest)
        odometry_vel = (odometry_xy - self.odometry_xy) / self.dt  # 0 on a first tick: the feet have not moved yet
        self.odometry_xy = odometry_xy
        stance_vel = self.odometry_window.advance(odometry_xy)
        self.prev_foot_rel = rel.copy()
        velocity = np.where(first[:, None], 0.0, self.reference[:, :2])
        self.odometry_goal, error = advance_position_goal(self.odometry_goal, self.odometry_xy, self.heading_goal, velocity, self.reference_command, self.spec)
        return rotate_planar(error, -yaw), rotate_planar(odometry_vel, -yaw), rotate_planar(stance_vel, -yaw)

    def _rows(self, x, size: int, what: str) -> np.ndarray:
        x = np.asarray(x, float)
        x2 = x.reshape(1, -1) if x.ndim == 1 else x
        if x2.shape != (self.batch, size):
            raise DeployError(f"{what} must have shape ({size},) or ({self.batch}, {size}), got {x.shape}")
        return x2

    def step(self, u, gyro, projected_gravity, joint_pos, joint_vel, privileged=None, yaw=None, foot_rel=None) -> np.ndarray:
        single = np.ndim(u) == 1
        u = self._rows(u, 4, "u")
        self.spec.validate(u)
        gyro = self._rows(gyro, 3, "gyro")
        grav = self._rows(projected_gravity, 3, "projected_gravity")
        q = self._rows(joint_pos, self.num_robot_joints, "joint_pos")[:, self.obs_index]
        qd = self._rows(joint_vel, self.num_robot_joints, "joint_vel")[:, self.obs_index]
        if self.needs_yaw:
            if yaw is None:
                raise DeployError("this policy observes the heading (heading_error or the leg odometry): pass yaw= (the pelvis heading from the IMU, rad)")
            yaw = np.asarray(yaw, float).reshape(-1)
            if yaw.shape != (self.batch,):
                raise DeployError(f"yaw must be a number or have shape ({self.batch},), got {np.shape(yaw)}")
            self.heading_goal[self.first] = yaw[self.first]
            _, heading_error = advance_heading_goal(self.heading_goal, yaw, np.where(self.first, 0.0, self.reference[:, 2]), self.spec)
            self.heading_goal = yaw + heading_error  # (the goal integrates the reference of the previous tick, as in training)
        if self.needs_odometry:
            odometry_error, odometry_vel, odometry_stance_vel = self._advance_odometry(foot_rel, yaw)
        # robots past their first tick advance the clock and shape the reference (np.where: cheaper than masks here)
        self.phase = np.where(self.first, self.phase, np.mod(self.phase + self.dt / self.gait_period, 1.0))
        self.reference = np.where(self.first[:, None], self.reference, shape_reference(self.reference, u, self.spec))
        self.reference_command = np.where(self.first[:, None], self.reference_command, u)
        self.first[:] = False
        angle = 2 * np.pi * self.phase[:, None]
        parts = {
            "command": u,
            "reference": self.reference,
            "heading_error": (self.heading_goal - yaw)[:, None] if self.needs_yaw else None,
            "gait_clock": np.concatenate([np.sin(angle), np.cos(angle)], axis=1),
            "base_ang_vel": gyro,
            "projected_gravity": grav,
            "joint_pos_rel": q - self.default_joint_pos,
            "joint_vel": qd,
            "last_action": self.last_action,
            "odometry_position_error": odometry_error if self.needs_odometry else None,
            "odometry_lin_vel": odometry_vel if self.needs_odometry else None,
            "odometry_stance_vel": odometry_stance_vel if self.needs_odometry else None,
        }
        self.frame = np.concatenate([parts[name] for name, _ in self.terms], axis=1)
        priv = None if privileged is None else self._rows(privileged, self.policy.privileged_size, "privileged")
        targets, action, self.state = self.policy(self.frame, self.state, priv)
        self.last_action = action.astype(np.float64)
        request = self.last_action[:, len(self.default_leg)] if self.gait_prior.step_request else None
        self.phase, self.envelope, self.stepping = self.gait_prior.advance(  # (as the env)
            self.phase, self.envelope, self.stepping, u, self.reference, self.spec, request)
        if self.gait_prior.active:
            prior = self.gait_prior.leg_offsets(self.phase, self.envelope, self.spec.stand_height - self.reference[:, 3])
            targets = control_targets(self.last_action[:, : len(self.default_leg)], prior, self.default_leg,
                                      self.action_scale, self.action_clip, self.leg_range)
        return targets[0] if single else targets


def control_targets(action, prior_offsets, default_leg, action_scale: float, action_clip: float, leg_range) -> np.ndarray:
    """control.target: clip(default + gait prior + action_scale * clip(action), joint range), as the env applies it."""
    a = np.minimum(np.maximum(np.asarray(action, np.float64), -action_clip), action_clip)
    return np.minimum(np.maximum(default_leg + prior_offsets + action_scale * a, leg_range[:, 0]), leg_range[:, 1])


def load_controller(
    directory: str | Path, backend: str = "onnx", robot_joint_names: Sequence[str] | None = None, batch: int = 1, **kw
) -> LmoController:
    """``LmoController.load``: an exported policy that takes one tick of measurements and returns leg targets."""
    return LmoController.load(directory, backend, robot_joint_names, batch, **kw)


# ---------------------------------------------------------------------------------------------------------------
# the eval.py policy interface
class ExportedPolicyAdapter:
    """An exported model behind the policy interface of ``twist_lmo.eval`` (obs_groups, schema, cfg, iteration,
    act, reset), so ``python -m twist_lmo.eval <exported-dir>`` runs it closed-loop in the training env.

    The env hands over its observations already scaled, clipped and stacked. The adapter takes only the newest frame
    of the policy group and turns it back into raw units (divides by the term scales: a value the env clipped comes
    back as the clip bound, which the graph clips to the same value), so the exported graph applies the scaling, the
    history stacking and the normalizer itself: eval then exercises exactly what a deployment runs. The noise and
    sensor lag the env applied are in that frame, as they would be in a robot's measurements. Actions returned are
    the graph's (clipped) raw actions; the env turns them into targets as in training.
    """

    def __init__(self, step: DeployedStep):
        from twist_lmo.schema import ObsGroup, ObsSchema, ObsTerm  # noqa: PLC0415

        self.policy = step
        meta = step.meta
        obs = meta["observation"]
        self.cfg = meta["training"]["config"]
        if not isinstance(self.cfg, dict) or "env" not in self.cfg:
            raise DeployError(f"{step.directory}/policy.json: 'training.config' holds no training config; eval needs it to build the env")
        self.iteration = int(meta["training"]["iteration"])
        self.run_dir = step.directory
        self.checkpoint = meta["training"]["checkpoint"]
        self.obs_groups = list(obs["groups"])
        groups = [ObsGroup("policy", tuple(ObsTerm(**t) for t in obs["terms"]), int(obs["history_length"]))]
        if obs["privileged_terms"]:
            groups.append(ObsGroup("privileged", tuple(ObsTerm(**t) for t in obs["privileged_terms"]), 0))
        robot = meta["robot"]
        self.schema = ObsSchema(
            tuple(groups), meta={"robot": robot["name"], "num_actions": step.num_actions, "joint_names": robot["joint_names"]}
        )
        self._scale = groups[0].vector("scale")
        self._priv_scale = groups[1].vector("scale") if len(groups) > 1 else None
        for name, vec in (("policy", self._scale), ("privileged", self._priv_scale)):
            if vec is not None and np.any(vec == 0):
                raise DeployError(
                    f"observation group '{name}' has a term with scale 0: its raw value cannot be recovered from the env's observation"
                )
        self.state: np.ndarray | None = None

    @classmethod
    def load(cls, directory: str | Path, backend: str = "onnx") -> "ExportedPolicyAdapter":
        return cls(load_policy(directory, backend))

    def raw_inputs(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """(raw newest policy frame, raw privileged) recovered from the env's scaled observations."""
        f = self.policy.frame_size
        pol = np.asarray(obs["policy"])
        if pol.shape[1] != self.schema["policy"].size:
            raise DeployError(f"env policy observation has {pol.shape[1]} values, the exported policy expects {self.schema['policy'].size}")
        frame = pol[:, -f:] / self._scale
        priv = None
        if self.policy.needs_privileged:
            priv = np.asarray(obs["privileged"]) / self._priv_scale
        return frame, priv

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        frame, priv = self.raw_inputs(obs)
        if self.state is None or len(self.state) != len(frame):
            self.state = self.policy.initial_state(len(frame))
        _, action, self.state = self.policy(frame, self.state, priv)
        return action.astype(np.float64)

    def reset(self, dones: np.ndarray) -> None:
        if self.state is not None:
            self.policy.reset_state(self.state, np.asarray(dones, bool))
