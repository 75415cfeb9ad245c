"""Student training: ``python -m twist_lmo.student <expid> <teacher_expid> [device] [key=value ...] [--fresh]``.

Distils a teacher run (``logs/<teacher_expid>/``: its selected checkpoint, else its latest, or ``teacher.checkpoint=N``)
into a deployable student whose actor sees only the ``policy`` observation group (with its own
``env.short_history_length``). Saves
into ``logs/<expid>/`` like the teacher (config.yaml, schema.json, model_<iter>.pt, progress.csv) plus
``teacher.json`` (the teacher run and pinned checkpoint) and ``student.csv`` (BC weight / beta / losses per
iteration). Re-running an existing expid resumes it from its latest checkpoint, with the same teacher checkpoint.

Algorithms (``student.algo``): ``dagger`` (aggregated, bounded, failure-preferring dataset; default since session 4,
docs/student.md), ``rlbc`` (PPO + scheduled BC toward the teacher on the student's states), ``distill`` (rsl-rl's
on-policy Distillation).

The env config is the teacher's saved env section, then the ``env`` keys of cfg/student.yaml, then command-line
overrides (``student.env_from_teacher``); a setup the teacher cannot serve (other robot/MJCF, joint order, action
set, control rate, policy/privileged terms) is refused before anything is written.
"""

from __future__ import annotations

import copy
import csv
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from twist_lmo.config import CFG_DIR, ConfigError, get, load_config, load_yaml, merge, parse_override
from twist_lmo.env import LmoEnv, build_schema
from twist_lmo.estimator import ESTIMATE_TARGET, target_columns
from twist_lmo.policy import TrainedActor, load_actor
from twist_lmo.robot import Robot, resolve_path
from twist_lmo.runner import LmoRunner, require_kl_anneal
from twist_lmo.runs import (
    RunError,
    chosen_checkpoint,
    checkpoints,
    existing_run,
    load_checkpoint,
    load_run_config,
    run_dir,
    write_text,
)
from twist_lmo.schema import ObsGroup, ObsSchema, SchemaMismatch
from twist_lmo.selection import describe_budget, training_minutes
from twist_lmo.student_algos import TEACHER_ACTION, DAgger
from twist_lmo.train import check_device, finish_run, make_run_env, parse_stage_args, prepare_run
from twist_lmo.vecenv import RslVecEnv

ALGOS = ("rlbc", "dagger", "distill")
ESTIMATOR_CLASS = "twist_lmo.estimator:VelocityEstimatorMLP"
POLICIES = ("mlp", "gru", "lstm")
TEACHER_POLICY = "teacher_policy"  # the teacher's view of the policy group (its own history length); never the actor's
STUDENT_ACTOR_GROUPS = ["policy"]
# keys that define what a run *is*: changing them on resume would silently train something else
FROZEN_ON_RESUME = ("student.algo", "student.policy", "student.rnn", "student.estimator", "env.short_history_length", "env.observations", "env.mjcf", "teacher")
ALGO_CLASSES = {
    "rlbc": "twist_lmo.student_algos:PPOWithBC",
    "dagger": "twist_lmo.student_algos:DAgger",
    "distill": "twist_lmo.student_algos:LmoDistillation",
}


class TeacherMismatch(RunError):
    """The student's setup is one the teacher cannot serve; the message lists every difference."""


# ----------------------------------------------------------------------------------------------------------------
@dataclass
class Teacher:
    actor: TrainedActor
    checkpoint_data: dict
    ref: dict

    @property
    def cfg(self) -> dict:
        return self.actor.cfg

    @property
    def schema(self) -> ObsSchema:
        return self.actor.schema

    @property
    def actor_groups(self) -> list[str]:
        return list(self.cfg["train"]["runner"]["obs_groups"]["actor"])


def teacher_ref(expid: str, iteration: int | None) -> dict:
    """The teacher run and the concrete checkpoint a student uses (``iteration`` None: the run's selected
    checkpoint, else its latest)."""
    try:
        d = existing_run(expid)
        ckpt = chosen_checkpoint(d, iteration)
    except RunError as e:
        raise RunError(f"teacher: {e}") from None
    it = int(ckpt.stem.split("_")[1])
    return {"expid": expid, "checkpoint": ckpt.name, "iteration": it, "run_dir": str(d)}


def load_teacher(ref: dict, device: str = "cpu") -> Teacher:
    try:
        actor = load_actor(ref["expid"], ref["iteration"], device)
    except RunError as e:
        raise RunError(f"teacher: {e}") from None
    except (ValueError, SchemaMismatch) as e:
        raise TeacherMismatch(f"teacher run '{ref['expid']}': {e}") from e
    bad = [g for g in actor.obs_groups if g not in ("policy", "privileged")]
    if bad:
        raise TeacherMismatch(
            f"teacher run '{ref['expid']}' actor observes groups {bad}; a student env provides only 'policy' and 'privileged'"
        )
    actor.model.eval()
    for p in actor.model.parameters():
        p.requires_grad_(False)
    return Teacher(actor, load_checkpoint(actor.checkpoint, map_location=device), dict(ref))


# ----------------------------------------------------------------------------------------------------------------
def _alias(override: str) -> str:
    """``student.teacher.checkpoint=N`` is accepted for ``teacher.checkpoint=N``."""
    return override[len("student.") :] if override.startswith("student.teacher.") else override


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].strip()


def estimator_enabled(cfg: dict) -> bool:
    return bool((cfg["student"].get("estimator") or {}).get("enabled", False))  # runs older than the estimator: off


def estimator_columns(cfg: dict, schema: ObsSchema) -> list[int]:
    """Columns of the privileged group that ``student.estimator.terms`` name (the estimator's targets)."""
    try:
        return target_columns(schema["privileged"], list(cfg["student"]["estimator"]["terms"]))
    except ValueError as e:
        raise ConfigError(str(e)) from None


def derive_actor_cfg(cfg: dict) -> None:
    """Write the actor model of ``student.policy`` (mlp | gru | lstm) and ``student.estimator`` into
    ``train.runner.actor``."""
    s, runner = cfg["student"], cfg["train"]["runner"]
    policy = s["policy"]
    if policy not in POLICIES:
        raise ConfigError(f"config key 'student.policy' must be one of {POLICIES}, got {policy!r}")
    actor = runner["actor"]
    if policy == "mlp":
        if actor.get("class_name") != "MLPModel":
            raise ConfigError(
                f"student.policy=mlp but train.runner.actor.class_name is {actor.get('class_name')!r}; "
                "use student.policy=gru|lstm for recurrent actors"
            )
        if estimator_enabled(cfg):
            actor["class_name"] = ESTIMATOR_CLASS
            actor["estimate_dim"] = len(estimator_columns(cfg, build_schema(cfg, Robot.load(cfg["env"]["mjcf"]))))
            actor["estimator_dims"] = list(s["estimator"]["hidden_dims"])
        return
    rnn = dict(s["rnn"])
    runner["actor"] = {
        "class_name": "RNNModel",
        "hidden_dims": list(rnn.pop("hidden_dims", actor["hidden_dims"])),
        "activation": actor.get("activation", "elu"),
        "obs_normalization": actor.get("obs_normalization", True),
        "distribution_cfg": copy.deepcopy(actor.get("distribution_cfg")),
        "rnn_type": policy,
        **rnn,
    }


def dagger_mirror(cfg: dict) -> bool:
    """Whether DAgger fits the mirror images too: asked for (student.dagger.mirror), and the student an MLP without
    the estimator (a recurrent student's segments and the estimator's target have no mirror rule here)."""
    s = cfg["student"]
    return bool(s["dagger"].get("mirror", False)) and s["policy"] == "mlp" and not estimator_enabled(cfg)


def validate_student_cfg(cfg: dict) -> None:
    s = cfg["student"]
    if s["algo"] not in ALGOS:
        raise ConfigError(f"config key 'student.algo' must be one of {ALGOS}, got {s['algo']!r}")
    if s["policy"] not in POLICIES:
        raise ConfigError(f"config key 'student.policy' must be one of {POLICIES}, got {s['policy']!r}")
    if estimator_enabled(cfg) and (s["algo"] != "dagger" or s["policy"] != "mlp"):
        raise ConfigError(
            f"student.estimator.enabled needs student.algo=dagger and student.policy=mlp "
            f"(got {s['algo']}, {s['policy']}): DAgger's loss is where the estimate is supervised"
        )
    groups = cfg["train"]["runner"]["obs_groups"]
    if list(groups["actor"]) != STUDENT_ACTOR_GROUPS:
        raise ConfigError(
            f"config key 'train.runner.obs_groups.actor' is {groups['actor']}: the student actor is the deployable policy "
            f"and may observe only {STUDENT_ACTOR_GROUPS} (privileged and teacher groups are for the critic and labels)"
        )
    bad = [g for g in groups["critic"] if g not in ("policy", "privileged", TEACHER_POLICY)]
    if bad:
        raise ConfigError(
            f"config key 'train.runner.obs_groups.critic': unknown groups {bad} (known: policy, privileged, {TEACHER_POLICY})"
        )


def resolve_student_config(expid: str, teacher_expid: str, overrides: list[str], fresh: bool) -> tuple[dict, dict, bool]:
    """The config and teacher reference of a new run, or of the run being resumed. Returns (cfg, ref, resuming)."""
    overrides = [_alias(o) for o in overrides]
    d = run_dir(expid)
    if fresh and d.exists():
        shutil.rmtree(d)
    if d.exists() and checkpoints(d) and (d / "config.yaml").is_file():
        if not (d / "teacher.json").is_file():
            raise RunError(f"run '{expid}' ({d}) exists and is not a student run (no teacher.json); pick another expid or pass --fresh")
        cfg = load_run_config(d)
        ref = json.loads((d / "teacher.json").read_text())
        if ref["expid"] != teacher_expid:
            raise RunError(
                f"run '{expid}' was trained from teacher '{ref['expid']}', not '{teacher_expid}'; "
                "resume with that teacher or pass --fresh"
            )
        for o in overrides:
            key = _override_key(o)
            new = merge(cfg, parse_override(o))
            if key.startswith(FROZEN_ON_RESUME) and _get_or_none(new, key) != _get_or_none(cfg, key):
                raise RunError(f"'{key}' cannot change when resuming run '{expid}' (it defines the run); pass --fresh to start over")
            cfg = new
        return cfg, ref, True

    probe = load_config("student", overrides)  # validates every override key against the defaults
    ref = teacher_ref(teacher_expid, probe["teacher"]["checkpoint"])
    cfg = load_config("student")
    if probe["student"]["env_from_teacher"]:
        tenv = load_run_config(Path(ref["run_dir"]))["env"]
        env = merge(cfg["env"], tenv, strict=False)
        for key in ("rewards", "terminations", "randomization"):
            env[key] = copy.deepcopy(tenv.get(key, env[key]))
        env["observations"] = copy.deepcopy(tenv["observations"])
        cfg["env"] = merge(env, load_yaml(CFG_DIR / "student.yaml").get("env") or {}, strict=False)
    for o in overrides:
        cfg = merge(cfg, parse_override(o))
    cfg["teacher"]["expid"] = teacher_expid
    cfg["teacher"]["checkpoint"] = ref["iteration"]
    derive_actor_cfg(cfg)
    validate_student_cfg(cfg)
    return cfg, ref, False


def _get_or_none(cfg: dict, key: str):
    try:
        return get(cfg, key)
    except ConfigError:
        return None


# ----------------------------------------------------------------------------------------------------------------
def _terms(g: ObsGroup) -> list[tuple]:
    return [(t.name, t.size, t.scale, t.clip) for t in g.terms]


def teacher_frame_columns(student: ObsGroup, teacher: ObsGroup) -> list[int]:
    """Columns of the student's policy frame that make up the teacher's, in the teacher's order. The student may
    observe deployable terms the teacher did not (``odometry_position_error`` for a teacher that stopped on the
    privileged ``position_error``); every teacher term must be there with the same size, scale and clip."""
    mine, slices = {t.name: t for t in student.terms}, student.slices()
    problems = []
    for t in teacher.terms:
        m = mine.get(t.name)
        if m is None:
            problems.append(f"'{t.name}' is missing here")
        elif (m.size, m.scale, m.clip) != (t.size, t.scale, t.clip):
            problems.append(f"'{t.name}' has size/scale/clip {(m.size, m.scale, m.clip)} here vs {(t.size, t.scale, t.clip)} in the teacher")
    if problems:
        raise TeacherMismatch("policy-group terms: " + "; ".join(problems))
    return [c for t in teacher.terms for c in range(slices[t.name].start, slices[t.name].stop)]


def _term_diff(mine: ObsGroup, theirs: ObsGroup) -> str | None:
    a, b = _terms(mine), _terms(theirs)
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            fields = ("name", "size", "scale", "clip")
            what = ", ".join(f"{f} {xv!r} here vs {yv!r} in the teacher" for f, xv, yv in zip(fields, x, y) if xv != yv)
            return f"term {i} ('{x[0]}'): {what}"
    if len(a) != len(b):
        extra = [t[0] for t in (a[len(b):] or b[len(a):])]
        return f"{len(a)} terms here vs {len(b)} in the teacher (extra: {extra})"
    return None


def check_teacher_compatible(cfg: dict, schema: ObsSchema, teacher: Teacher) -> None:
    """Refuse a student setup the teacher cannot label correctly; lists every difference found."""
    tcfg, tschema, name = teacher.cfg, teacher.schema, teacher.ref["expid"]
    se, te = cfg["env"], tcfg["env"]
    problems = []
    if resolve_path(se["mjcf"]).resolve() != resolve_path(te["mjcf"]).resolve():
        problems.append(f"robot/mjcf: env.mjcf is {se['mjcf']!r} here, {te['mjcf']!r} in the teacher")
    if schema.meta.get("robot") != tschema.meta.get("robot"):
        problems.append(f"robot: model '{schema.meta.get('robot')}' here, '{tschema.meta.get('robot')}' in the teacher")
    sj, tj = list(schema.meta.get("joint_names", [])), list(tschema.meta.get("joint_names", []))
    if sj != tj:
        i = next((k for k, (x, y) in enumerate(zip(sj, tj)) if x != y), min(len(sj), len(tj)))
        problems.append(
            f"joint order: joint {i} is {sj[i] if i < len(sj) else None!r} here, {tj[i] if i < len(tj) else None!r} in the teacher "
            f"({len(sj)} vs {len(tj)} joints)"
        )
    if schema.meta.get("num_actions") != tschema.meta.get("num_actions"):
        problems.append(f"action set: {schema.meta.get('num_actions')} actions here, {tschema.meta.get('num_actions')} in the teacher")
    else:
        joints = []
        for whose, mjcf in (("this run's", se["mjcf"]), ("the teacher's", te["mjcf"])):
            try:
                joints.append(Robot.load(mjcf).describe()["action_joint_names"])
            except (ConfigError, ValueError, OSError) as e:
                problems.append(f"robot/mjcf: cannot load {whose} model {mjcf!r}: {e}")
        if len(joints) == 2 and joints[0] != joints[1]:
            problems.append(f"action set: actuated joints {joints[0]} here, {joints[1]} in the teacher")
    for key in ("action_scale", "action_clip", "decimation"):
        if se[key] != te[key]:
            what = "control rate" if key == "decimation" else "action set"
            problems.append(f"{what}: env.{key} is {se[key]} here, {te[key]} in the teacher")
    try:
        teacher_frame_columns(schema["policy"], tschema["policy"])
    except TeacherMismatch as e:
        problems.append(str(e))
    if "privileged" in teacher.actor_groups:
        diff = _term_diff(schema["privileged"], tschema["privileged"])
        if diff:
            problems.append(f"privileged-group terms (the teacher observes them): {diff}")
    if problems:
        raise TeacherMismatch(
            f"the student setup is incompatible with teacher run '{name}' ({teacher.ref['run_dir']}, {teacher.ref['checkpoint']}):\n  - "
            + "\n  - ".join(problems)
        )


# ----------------------------------------------------------------------------------------------------------------
class TeacherPolicyView:
    """The teacher's policy-group observation computed from the student's.

    Both are stacks of scaled frames, oldest first; each teacher frame is the teacher's columns of the student's
    (``teacher_frame_columns``). A teacher history no longer than the student's is the newest ``teacher_history + 1``
    frames of the student's stack; a longer one is kept here from the newest frame of each step, refilled with
    copies of the current frame at an episode start, exactly as the env fills its own history.
    """

    def __init__(self, student: ObsGroup, teacher: ObsGroup, num_envs: int, device: str = "cpu"):
        self.columns = torch.as_tensor(teacher_frame_columns(student, teacher), dtype=torch.long, device=device)
        self.frame, self.teacher_frame = student.frame_size, teacher.frame_size
        self.hs, self.ht = student.history_length, teacher.history_length
        self.buffer = None if self.ht <= self.hs else torch.zeros(num_envs, self.ht + 1, self.teacher_frame, device=device)

    def __call__(self, policy_obs: torch.Tensor, reset: torch.Tensor) -> torch.Tensor:
        frames = policy_obs.view(len(policy_obs), self.hs + 1, self.frame)[:, :, self.columns]
        if self.buffer is None:
            return frames[:, self.hs - self.ht :].reshape(len(frames), -1).clone()
        newest = frames[:, -1]
        buf = torch.cat([self.buffer[:, 1:], newest.unsqueeze(1)], dim=1)
        reset = reset.view(-1).bool()
        buf[reset] = newest[reset].unsqueeze(1).expand(-1, self.ht + 1, -1)
        self.buffer = buf
        return buf.reshape(len(buf), -1).clone()


class StudentVecEnv(RslVecEnv):
    """RslVecEnv plus the teacher's view (``teacher_policy``), with ``label`` the teacher's deterministic action on
    it (``teacher_action``), with ``estimate_columns`` those privileged columns as the estimator's target
    (``estimate_target``); extras carry a smoothed tracking error [lin vel, yaw rate, height] for DAgger."""

    def __init__(self, env: LmoEnv, teacher: Teacher, device: str = "cpu", label: bool = True, error_ema_s: float = 0.5,
                 estimate_columns: list[int] | None = None):
        self.teacher = teacher
        self.label = label
        self.estimate_columns = torch.as_tensor(estimate_columns, dtype=torch.long, device=device) if estimate_columns else None
        self.view = TeacherPolicyView(env.schema["policy"], teacher.schema["policy"], env.num_envs, device)
        self.alpha = min(1.0, env.dt / max(float(error_ema_s), 1e-6))
        self.error = np.zeros((env.num_envs, 3))
        super().__init__(env, device)
        self._obs = self._augment(self._obs, torch.ones(env.num_envs, dtype=torch.bool, device=self.device))

    @torch.inference_mode()
    def _augment(self, obs: TensorDict, reset: torch.Tensor) -> TensorDict:
        groups = {k: v for k, v in obs.items()}
        groups[TEACHER_POLICY] = self.view(obs["policy"], reset)
        if self.estimate_columns is not None:
            groups[ESTIMATE_TARGET] = obs["privileged"][:, self.estimate_columns].clone()
        if self.label:
            model = self.teacher.actor.model
            if self.teacher.actor.is_recurrent:
                model.reset(reset.view(-1).to(self.device))
            tobs = TensorDict(
                {"policy": groups[TEACHER_POLICY], "privileged": obs["privileged"]}, batch_size=[self.num_envs], device=self.device
            )
            groups[TEACHER_ACTION] = model(tobs).detach().clone()
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    def _tracking_error(self, dones: np.ndarray) -> np.ndarray:
        s = self.env.state
        err = np.stack(
            [
                np.linalg.norm(s.reference[:, :2] - s.base_lin_vel[:, :2], axis=1),
                np.abs(s.reference[:, 2] - s.base_ang_vel[:, 2]),
                np.abs(s.reference[:, 3] - s.base_pos[:, 2]),
            ],
            axis=1,
        )
        self.error = (1 - self.alpha) * self.error + self.alpha * err
        self.error[dones] = 0.0
        return self.error.copy()

    def step(self, actions: torch.Tensor):
        obs, rewards, dones, extras = super().step(actions)
        self._obs = self._augment(obs, dones)
        extras["tracking_error"] = self._tensor(self._tracking_error(dones.cpu().numpy()))
        return self._obs, rewards, dones, extras


# ----------------------------------------------------------------------------------------------------------------
def student_runner_cfg(cfg: dict, teacher: Teacher) -> dict:
    """The rsl-rl runner config of ``student.algo``; ``train.runner`` in the saved config stays the description of
    the student actor that load_actor, eval and export read."""
    r, s = copy.deepcopy(cfg["train"]["runner"]), cfg["student"]
    algo = s["algo"]
    out = {k: r[k] for k in ("num_steps_per_env", "save_interval", "check_for_nan", "logger") if k in r}
    actor_groups = list(r["obs_groups"]["actor"])
    if algo == "rlbc":
        alg = {**r["algorithm"], "class_name": ALGO_CLASSES[algo], "bc": copy.deepcopy(s["bc"])}
        groups = {"actor": actor_groups, "critic": list(r["obs_groups"]["critic"])}
        out.update(obs_groups=groups, actor=r["actor"], critic=r["critic"], algorithm=alg)
    elif algo == "dagger":
        d = copy.deepcopy(s["dagger"])
        d.pop("save_dataset", None)
        d["failure"].pop("error_ema_s", None)
        d["mirror"] = dagger_mirror(cfg)
        if estimator_enabled(cfg):
            d["estimator_weight"] = float(s["estimator"]["weight"])
        alg = {"class_name": ALGO_CLASSES[algo], "seed": int(cfg["train"]["seed"]), **d}
        out.update(obs_groups={"actor": actor_groups}, actor=r["actor"], algorithm=alg)
    else:
        tgroups = [TEACHER_POLICY if g == "policy" else g for g in teacher.actor_groups]
        alg = {"class_name": ALGO_CLASSES[algo], **copy.deepcopy(s["distill"])}
        out.update(
            obs_groups={"student": actor_groups, "teacher": tgroups},
            student=r["actor"],
            teacher=copy.deepcopy(teacher.cfg["train"]["runner"]["actor"]),
            algorithm=alg,
        )
    return out


class StudentRunner(LmoRunner):
    """LmoRunner plus a per-iteration ``student.csv`` (BC weight, beta, losses, dataset), the schedules' iteration on
    resume, and DAgger's dataset saved next to each checkpoint."""

    def __init__(self, env, train_cfg: dict, log_dir: str, device: str, term_names: list[str], max_minutes, save_dataset: bool = False,
                 kl_anneal: dict | None = None):
        super().__init__(env, train_cfg, log_dir=log_dir, device=device, term_names=term_names, max_minutes=max_minutes,
                         kl_anneal=kl_anneal)
        self.student_csv = Path(log_dir) / "student.csv"
        self.save_dataset = save_dataset
        self.iteration_callbacks.insert(0, StudentRunner._student_log)  # before the wall-clock stop

    def _student_log(self, it: int, loss_dict: dict, stats_dict: dict) -> None:
        row = {"iteration": it}
        row.update({f"loss_{k}": v for k, v in loss_dict.items()})
        row.update({k.split("/", 1)[1]: v for k, v in stats_dict.items() if k.startswith("Student/")})
        row["learning_rate"] = stats_dict.get("Optimizer/learning_rate", float("nan"))
        new = not self.student_csv.exists()
        with open(self.student_csv, "a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(list(row))
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row.values()])
        print(f"student it {it:5d} | " + " ".join(f"{k} {v:.4g}" for k, v in row.items() if k != "iteration"), flush=True)

    def save(self, path: str, infos: dict | None = None) -> None:
        super().save(path, infos)
        if self.save_dataset and isinstance(self.alg, DAgger):
            self.alg.save_dataset(Path(path).parent / "dagger_dataset.pt")

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None) -> dict:
        infos = super().load(path, load_cfg, strict, map_location)
        if hasattr(self.alg, "iteration") and self.current_learning_iteration is not None:
            self.alg.iteration = self.current_learning_iteration + 1
        ds = Path(path).parent / "dagger_dataset.pt"
        if isinstance(self.alg, DAgger) and ds.is_file():
            self.alg.load_dataset(ds)
            print(f"DAgger dataset restored: {self.alg.dataset.num_samples} samples", flush=True)
        return infos


def init_critic_from_teacher(runner: StudentRunner, cfg: dict, teacher: Teacher) -> str:
    """Start the student's critic from the teacher's when it observes the same inputs with the same model."""
    critic = getattr(runner.alg, "critic", None)
    if critic is None:
        return "no critic"
    tr, sr = teacher.cfg["train"]["runner"], cfg["train"]["runner"]
    mapped = [TEACHER_POLICY if g == "policy" else g for g in tr["obs_groups"]["critic"]]
    if mapped != list(sr["obs_groups"]["critic"]):
        return f"critic starts fresh: it observes {sr['obs_groups']['critic']}, the teacher's critic {tr['obs_groups']['critic']}"
    if tr["critic"] != sr["critic"]:
        return "critic starts fresh: its model config differs from the teacher's critic"
    try:
        critic.load_state_dict(teacher.checkpoint_data["critic_state_dict"], strict=True)
    except (KeyError, RuntimeError) as e:
        return f"critic starts fresh: the teacher's critic does not fit ({type(e).__name__}: {str(e).splitlines()[0]})"
    return f"critic initialised from teacher {teacher.ref['expid']} {teacher.ref['checkpoint']}"


def build_student_runner(cfg: dict, expid: str, device: str, teacher: Teacher) -> tuple[StudentRunner, LmoEnv]:
    t = cfg["train"]
    validate_student_cfg(cfg)
    schema = build_schema(cfg, Robot.load(cfg["env"]["mjcf"]))
    check_teacher_compatible(cfg, schema, teacher)  # before anything is built or written
    runner_cfg = student_runner_cfg(cfg, teacher)
    kl_anneal = require_kl_anneal(t.get("kl_anneal"), runner_cfg["algorithm"])
    minutes = training_minutes(t)
    env, d = make_run_env(cfg, expid)
    write_text(d / "teacher.json", json.dumps(teacher.ref, indent=1))
    algo = cfg["student"]["algo"]
    columns = estimator_columns(cfg, schema) if estimator_enabled(cfg) else None
    vec = StudentVecEnv(env, teacher, device, label=algo != "distill", error_ema_s=cfg["student"]["dagger"]["failure"]["error_ema_s"],
                        estimate_columns=columns)
    term_names = [name for name, *_ in env.reward_terms]
    save_ds = bool(cfg["student"]["dagger"].get("save_dataset", True))
    runner = StudentRunner(vec, runner_cfg, str(d), device, term_names, minutes, save_dataset=save_ds,
                           kl_anneal=kl_anneal)
    if algo == "distill":
        runner.alg.load_teacher(teacher.checkpoint_data["actor_state_dict"])
    return runner, env


def guarded(fn):
    """A periodic callback that may run the live actor on other envs: park and restore its recurrent state."""

    def run(runner, it: int) -> None:
        actor = runner.alg.get_policy()
        hidden = actor.get_hidden_state()
        actor.reset()
        try:
            fn(runner, it)
        finally:
            actor.reset(hidden_state=hidden)

    return run


def main(argv: list[str] | None = None) -> int:
    args = parse_stage_args("python -m twist_lmo.student", __doc__, argv, ("teacher_expid",))
    try:
        device = check_device(args.device)
        cfg, ref, resuming = resolve_student_config(args.expid, args.teacher_expid, args.overrides, args.fresh)
        teacher = load_teacher(ref, device)
        runner, env = build_student_runner(cfg, args.expid, device, teacher)
        d = run_dir(args.expid)
        s = cfg["student"]
        remaining = prepare_run(runner, cfg, args.expid, device, resuming, wrap_eval=guarded)
        if not resuming and s["algo"] == "rlbc" and s["init_critic_from_teacher"]:
            print(init_critic_from_teacher(runner, cfg, teacher), flush=True)
        if not resuming:  # the student starts where the teacher's curriculum ended (assist, disturbances)
            env.set_curriculum_level(float((teacher.checkpoint_data.get("infos") or {}).get("curriculum_level", env.curriculum.level)))
        t = cfg["train"]
        sched = {"rlbc": "bc_schedule", "dagger": "beta_schedule"}.get(s["algo"])
        sched = getattr(runner.alg, sched).describe() if sched else "-"
        print(
            f"student {args.expid} ({s['algo']}, {s['policy']}, history {cfg['env']['short_history_length']}) from teacher "
            f"{ref['expid']} {ref['checkpoint']} on {device}: {env.num_envs} envs, up to {remaining} iterations, "
            f"{describe_budget(t)}; {'BC weight' if s['algo'] == 'rlbc' else 'beta'}: {sched}; curriculum level {env.curriculum.level:.2f}",
            flush=True,
        )
        why = runner.learn_until_done(remaining)
        print(f"stopped: {why}; checkpoints in {d}", flush=True)
        finish_run(cfg, args.expid, device)
    except (ConfigError, RunError, SchemaMismatch) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
