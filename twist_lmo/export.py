"""Export a trained run for deployment: ``python -m twist_lmo.export <expid | run-dir> [checkpoint] [--steps N]``.

Writes ``<run>/exported/`` (or ``--out``): ``policy.pt`` (TorchScript), ``policy.onnx`` (one self-contained file,
dynamic batch), ``policy.json`` (metadata, docs/export.md) and ``parity.json``. Both model files compute one
deployable step, nothing left to the caller::

    x        = clip(frame * scale, -clip, clip)                     per policy term, the schema's scale/clip
    history  = state.history if state.started else [x] * H          (H previous scaled frames, oldest first)
    obs      = [history..., x]  (+ clip(privileged * scale, ...) for teachers, in the actor's group order)
    z        = normalizer(obs)  -> GRU/LSTM (state.rnn, zeroed when not started) -> MLP -> mean action
    action   = clip(z, -action_clip, action_clip)
    targets  = clip(default_leg_pos + action_scale * action, joint_range)   (deploy.LmoController adds the gait prior)
    next_state = [1, history[1:] + [x], rnn state]

Parity: a rollout of ``--steps`` control steps (default 1000) of ``--envs`` envs in the run's training env
(randomization, noise, lag, resets as in training), driven by the checkpoint's actor (eager), is replayed through the
exported graph in eager torch, the saved TorchScript file and the saved ONNX file (loaded through twist_lmo.deploy);
the max abs target difference must be <= 1e-5. On failure the export goes to ``<out>.failed/`` and the exit code is 1
(the previous export, if any, stays in place); 2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import datetime
import importlib.metadata
import io
import json
import logging
import os
import platform
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from twist_lmo import deploy, odometry
from twist_lmo.config import ConfigError
from twist_lmo.curriculum import MAX_LEVEL
from twist_lmo.env import LmoEnv, command_spec
from twist_lmo.gait import GaitPrior
from twist_lmo.mdp import observations as obs_terms
from twist_lmo.policy import TrainedActor, load_actor
from twist_lmo.robot import Robot
from twist_lmo.runs import RunError, git_commit, write_text

ONNX_OPSET = 18
PARITY_TOL = 1e-5


# ---------------------------------------------------------------------------------------------------------------
# the graph
class DeployGraph(nn.Module):
    """The deployable step of a trained rsl-rl actor (MLPModel or RNNModel), built from copies of its modules."""

    def __init__(self, actor: TrainedActor, robot: Robot):
        super().__init__()
        m = actor.model
        cfg, schema = actor.cfg, actor.schema
        self.groups = list(m.obs_groups)
        if "policy" not in self.groups or not set(self.groups) <= {"policy", "privileged"}:
            raise ConfigError(f"actor observation groups {self.groups}: export supports [policy] or [policy, privileged] in any order")
        pol = schema["policy"]
        self.F, self.H = pol.frame_size, pol.history_length
        self.register_buffer("frame_scale", torch.tensor(pol.vector("scale"), dtype=torch.float32))
        self.register_buffer("frame_clip", torch.tensor(pol.vector("clip"), dtype=torch.float32))
        self.use_priv = "privileged" in self.groups
        priv = schema["privileged"] if self.use_priv else None
        if priv is not None and priv.history_length:
            raise ConfigError("a privileged group with history is not supported by the export")
        self.P = priv.frame_size if priv else 0
        self.register_buffer("priv_scale", torch.tensor(priv.vector("scale") if priv else np.zeros(0), dtype=torch.float32))
        self.register_buffer("priv_clip", torch.tensor(priv.vector("clip") if priv else np.zeros(0), dtype=torch.float32))
        self.normalizer = copy.deepcopy(m.obs_normalizer).cpu()
        self.mlp = copy.deepcopy(m.mlp).cpu()
        # twist_lmo.estimator: the actor MLP reads [z, estimate(z)]
        self.estimator = copy.deepcopy(m.estimator).cpu() if hasattr(m, "estimate_loss") else None
        self.head = m.distribution.as_deterministic_output_module() if m.distribution is not None else nn.Identity()
        self.rnn_type = None
        self.L = self.Hd = 0
        if getattr(m, "is_recurrent", False):
            self.rnn = copy.deepcopy(m.rnn.rnn).cpu()
            self.rnn_type = "lstm" if isinstance(self.rnn, nn.LSTM) else "gru" if isinstance(self.rnn, nn.GRU) else None
            if self.rnn_type is None:
                raise ConfigError(f"unsupported recurrent module {type(self.rnn).__name__}")
            self.L, self.Hd = self.rnn.num_layers, self.rnn.hidden_size
        e = cfg["env"]
        leg = robot.leg_idx
        self.register_buffer("default_leg", torch.tensor(robot.default_joint_pos[leg], dtype=torch.float32))
        self.register_buffer("target_lo", torch.tensor(robot.joint_range[leg, 0], dtype=torch.float32))
        self.register_buffer("target_hi", torch.tensor(robot.joint_range[leg, 1], dtype=torch.float32))
        self.action_scale = float(e["action_scale"])
        self.action_clip = float(e["action_clip"])
        self.num_legs = len(leg)
        self.num_actions = int(schema.meta["num_actions"])  # the legs', and a step request after them if any (gait.py)
        started = "0 on the first tick after a reset (history refilled with the current frame, recurrent state zeroed), 1 afterwards"
        self.layout = [("started", (1,), started)]
        if self.H:
            self.layout.append(("history", (self.H, self.F), "the H previous scaled frames clip(raw * scale, -clip, clip), oldest first"))
        if self.rnn_type:
            self.layout.append(("rnn_h", (self.L, self.Hd), f"{self.rnn_type.upper()} hidden state h per layer"))
            if self.rnn_type == "lstm":
                self.layout.append(("rnn_c", (self.L, self.Hd), "LSTM cell state c per layer"))
        self.state_size = sum(int(np.prod(s)) for _, s, _ in self.layout)
        self.eval()

    def layout_dict(self) -> list[dict]:
        out, o = [], 0
        for name, shape, meaning in self.layout:
            out.append({"name": name, "offset": o, "shape": list(shape), "meaning": meaning})
            o += int(np.prod(shape))
        return out

    def core(self, frame: torch.Tensor, privileged: torch.Tensor | None, state: torch.Tensor):
        x = torch.maximum(torch.minimum(frame * self.frame_scale, self.frame_clip), -self.frame_clip)
        started = state[:, 0:1] > 0.5  # (B, 1)
        pieces = [torch.ones_like(state[:, 0:1])]
        o = 1
        if self.H:
            n = self.H * self.F
            hist = state[:, o : o + n].reshape(-1, self.H, self.F)
            hist = torch.where(started.unsqueeze(-1), hist, x.unsqueeze(1).expand(-1, self.H, -1))
            stacked = torch.cat([hist, x.unsqueeze(1)], dim=1)  # oldest .. newest
            pol_obs = stacked.reshape(-1, (self.H + 1) * self.F)
            pieces.append(stacked[:, 1:].reshape(-1, n))
            o += n
        else:
            pol_obs = x
        if self.use_priv:
            p = torch.maximum(torch.minimum(privileged * self.priv_scale, self.priv_clip), -self.priv_clip)
            obs = torch.cat([pol_obs, p] if self.groups.index("policy") < self.groups.index("privileged") else [p, pol_obs], dim=-1)
        else:
            obs = pol_obs
        z = self.normalizer(obs)
        if self.rnn_type:
            n = self.L * self.Hd
            keep = started.unsqueeze(0)  # (1, B, 1)
            h = state[:, o : o + n].reshape(-1, self.L, self.Hd).transpose(0, 1)
            h = torch.where(keep, h, torch.zeros_like(h)).contiguous()
            o += n
            if self.rnn_type == "lstm":
                c = state[:, o : o + n].reshape(-1, self.L, self.Hd).transpose(0, 1)
                c = torch.where(keep, c, torch.zeros_like(c)).contiguous()
                y, (h2, c2) = self.rnn(z.unsqueeze(0), (h, c))
                pieces += [h2.transpose(0, 1).reshape(-1, n), c2.transpose(0, 1).reshape(-1, n)]
            else:
                y, h2 = self.rnn(z.unsqueeze(0), h)
                pieces.append(h2.transpose(0, 1).reshape(-1, n))
            z = y.squeeze(0)
        if self.estimator is not None:
            z = torch.cat([z, self.estimator(z)], dim=-1)
        a = self.head(self.mlp(z))
        a = torch.clamp(a, -self.action_clip, self.action_clip)
        targets = torch.maximum(torch.minimum(self.default_leg + self.action_scale * a[:, : self.num_legs], self.target_hi), self.target_lo)
        return targets, a, torch.cat(pieces, dim=1)

    def wrapper(self) -> nn.Module:
        return _TeacherStep(self) if self.use_priv else _StudentStep(self)

    def example_inputs(self, batch: int = 2) -> tuple[torch.Tensor, ...]:
        g = torch.Generator().manual_seed(0)
        frame = torch.randn(batch, self.F, generator=g)
        state = torch.zeros(batch, self.state_size)
        if self.use_priv:
            return frame, torch.randn(batch, self.P, generator=g), state
        return frame, state

    @property
    def input_names(self) -> list[str]:
        return ["frame", "privileged", "state"] if self.use_priv else ["frame", "state"]

    def io_dict(self) -> tuple[list[dict], list[dict]]:
        sizes = {"frame": self.F, "privileged": self.P, "state": self.state_size}
        inputs = [{"name": n, "shape": ["batch", sizes[n]], "dtype": "float32"} for n in self.input_names]
        outputs = [
            {"name": "targets", "shape": ["batch", self.num_legs], "dtype": "float32"},
            {"name": "action", "shape": ["batch", self.num_actions], "dtype": "float32"},
            {"name": "next_state", "shape": ["batch", self.state_size], "dtype": "float32"},
        ]
        return inputs, outputs


class _StudentStep(nn.Module):
    def __init__(self, g: DeployGraph):
        super().__init__()
        self.g = g

    def forward(self, frame: torch.Tensor, state: torch.Tensor):
        return self.g.core(frame, None, state)


class _TeacherStep(nn.Module):
    def __init__(self, g: DeployGraph):
        super().__init__()
        self.g = g

    def forward(self, frame: torch.Tensor, privileged: torch.Tensor, state: torch.Tensor):
        return self.g.core(frame, privileged, state)


@contextlib.contextmanager
def _quiet():
    """The exporters' progress prints, warnings and log lines, kept off the console."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "torch._dynamo", "torch.fx", "onnxscript")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def write_torchscript(graph: DeployGraph, path: Path) -> None:
    w = graph.wrapper().eval()
    ex = graph.example_inputs()
    with _quiet(), torch.no_grad():
        traced = torch.jit.trace(w, ex, check_inputs=[graph.example_inputs(1), graph.example_inputs(5)])
    traced.save(str(path))


def write_onnx(graph: DeployGraph, path: Path) -> None:
    w = graph.wrapper().eval()
    batch = torch.export.Dim("batch")
    with _quiet(), torch.no_grad():
        torch.onnx.export(
            w,
            graph.example_inputs(),
            str(path),
            input_names=graph.input_names,
            output_names=["targets", "action", "next_state"],
            opset_version=ONNX_OPSET,
            dynamo=True,
            external_data=False,
            dynamic_shapes=tuple({0: batch} for _ in graph.input_names),
        )
    import onnx  # noqa: PLC0415

    onnx.checker.check_model(onnx.load(str(path)))
    stray = [p.name for p in path.parent.iterdir() if p.name.startswith(path.name) and p != path]
    if stray:
        raise RuntimeError(f"ONNX export wrote external data files {stray}; expected one self-contained file")


# ---------------------------------------------------------------------------------------------------------------
# metadata
def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def build_metadata(actor: TrainedActor, graph: DeployGraph, robot: Robot, files: dict[str, Path]) -> dict:
    cfg, schema = actor.cfg, actor.schema
    e = cfg["env"]
    desc = robot.describe()
    pol = schema["policy"]
    priv_terms = [t for t in schema["privileged"].terms] if graph.use_priv else []
    actor_cfg = cfg["train"]["runner"]["actor"]
    inputs, outputs = graph.io_dict()
    spec = command_spec(cfg)
    if abs(spec.dt - robot.model.opt.timestep * e["decimation"]) > 1e-12:
        raise ConfigError("command spec dt differs from physics dt x decimation")
    meta = {
        "format_version": deploy.FORMAT_VERSION,
        "robot": {
            "name": robot.model_name,
            "mjcf": desc["mjcf"],
            "mjcf_sha256": desc["mjcf_sha256"],
            "joint_names": desc["joint_names"],
            "action_joint_names": desc["action_joint_names"],
            "default_joint_pos": desc["default_joint_pos"],
            "kp": desc["kp"],
            "kd": desc["kd"],
            "effort_limit": desc["effort_limit"],
            "joint_range": desc["joint_range"],
            "stand_height": desc["stand_height"],
        },
        "control": {
            "dt": spec.dt,
            "physics_dt": desc["physics_dt"],
            "decimation": int(e["decimation"]),
            "action_scale": float(e["action_scale"]),
            "action_clip": float(e["action_clip"]),
            "gait_period_s": float(e["gait_period_s"]),
            "gait_prior": GaitPrior.from_cfg(cfg).to_dict(),
            "target": "clip(default_joint_pos[action_joint_names] + gait_prior offsets + action_scale * clip(action, -action_clip, action_clip), "
            "joint_range); the model files' targets output is this without the gait prior offsets (deploy.LmoController adds them)",
            "odometry_stance": odometry.STANCE_RULE,
        },
        "observation": {
            "groups": list(graph.groups),
            "frame_size": pol.frame_size,
            "history_length": pol.history_length,
            "terms": [{"name": t.name, "size": t.size, "scale": t.scale, "noise": t.noise, "clip": t.clip} for t in pol.terms],
            "privileged_size": graph.P,
            "privileged_terms": [{"name": t.name, "size": t.size, "scale": t.scale, "noise": t.noise, "clip": t.clip} for t in priv_terms],
        },
        "state": {"size": graph.state_size, "layout": graph.layout_dict(), "initial": "zeros"},
        "model": {
            "class_name": str(actor_cfg["class_name"]),
            "recurrent": bool(graph.rnn_type),
            "rnn_type": graph.rnn_type,
            "rnn_hidden_dim": graph.Hd or None,
            "rnn_num_layers": graph.L or None,
            "obs_normalization": bool(getattr(actor.model, "obs_normalization", False)),
            "network_input_size": int(actor.model.obs_dim),
            "inputs": inputs,
            "outputs": outputs,
            "onnx_opset": ONNX_OPSET,
        },
        "commands": spec.to_dict(),
        "training": {
            "expid": actor.run_dir.name,
            "iteration": int(actor.iteration),
            "checkpoint": actor.checkpoint.name if actor.checkpoint else None,
            "git_commit": git_commit(),
            "exported_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "config": cfg,
        },
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "torch": torch.__version__,
            "onnx": _version("onnx"),
            "onnxruntime": _version("onnxruntime"),
            "mujoco": _version("mujoco"),
            "rsl_rl": _version("rsl-rl-lib"),
        },
        "files": {name: {"sha256": deploy.sha256_file(p), "bytes": p.stat().st_size} for name, p in files.items()},
    }
    deploy.check_metadata(meta)  # the exporter writes what the loader accepts
    return meta


# ---------------------------------------------------------------------------------------------------------------
# parity
def record_rollout(actor: TrainedActor, steps: int, envs: int, seed: int = 7) -> dict:
    """A rollout in the run's training env driven by the eager actor: raw frames (with the env's noise and lag, as a
    robot measures them), raw privileged terms, dones and the actor's actions."""
    cfg = copy.deepcopy(actor.cfg)
    cfg["env"]["num_envs"] = envs
    env = LmoEnv(cfg, num_envs=envs, seed=seed, threads=1)
    env.set_curriculum_level(MAX_LEVEL)  # the curriculum's end: no assist; pushes, arm motion, payloads at full strength
    pol, n = env.schema["policy"], env.num_envs
    priv_terms = env.schema["privileged"].terms
    rows = np.arange(n)
    out = {
        "frame": np.zeros((steps, n, pol.frame_size)),
        "privileged": np.zeros((steps, n, env.schema["privileged"].frame_size)),
        "dones": np.zeros((steps, n), bool),
        "action": np.zeros((steps, n, env.num_actions)),
    }
    obs = env.reset()
    actor.reset(np.ones(n, bool))
    for k in range(steps):
        out["frame"][k] = env.frame_lag[rows, env.events.sensor_lag]
        out["privileged"][k] = np.concatenate([obs_terms.TERMS[t.name][0](env.state) for t in priv_terms], axis=1)
        a = actor.act(obs)
        out["action"][k] = a
        obs, _, dones, _ = env.step(a)
        actor.reset(dones)
        out["dones"][k] = dones
    return out


def eager_targets(actions: np.ndarray, meta: dict) -> np.ndarray:
    """The training policy's targets from its actions, in float64: control.target without the gait prior, as the
    model files compute them."""
    r, c = meta["robot"], meta["control"]
    leg = [r["joint_names"].index(n) for n in r["action_joint_names"]]
    rng = np.asarray(r["joint_range"])[leg]
    legs = actions[..., : len(leg)]  # (a step request follows the legs' actions: gait.py)
    return deploy.control_targets(legs, 0.0, np.asarray(r["default_joint_pos"])[leg], c["action_scale"], c["action_clip"], rng)


def replay(step_fn, rec: dict, use_priv: bool, state_size: int) -> tuple[np.ndarray, np.ndarray]:
    steps, n = rec["dones"].shape
    state = np.zeros((n, state_size), np.float32)
    targets, actions = [], []
    for k in range(steps):
        t, a, state = step_fn(rec["frame"][k].astype(np.float32), rec["privileged"][k].astype(np.float32) if use_priv else None, state)
        targets.append(np.asarray(t, np.float64))
        actions.append(np.asarray(a, np.float64))
        state = np.array(state, np.float32)
        state[rec["dones"][k]] = 0.0
    return np.stack(targets), np.stack(actions)


def parity(actor: TrainedActor, graph: DeployGraph, out_dir: Path, meta: dict, steps: int, envs: int) -> dict:
    t0 = time.time()
    rec = record_rollout(actor, steps, envs)
    rec_s = time.time() - t0
    ref_t = eager_targets(rec["action"], meta)
    ref_a = np.clip(rec["action"], -meta["control"]["action_clip"], meta["control"]["action_clip"])

    def graph_fn(frame, priv, state):
        args = [torch.from_numpy(frame)] + ([torch.from_numpy(priv)] if graph.use_priv else []) + [torch.from_numpy(state)]
        with torch.inference_mode():
            return tuple(x.numpy() for x in graph.wrapper()(*args))

    results = {"graph_eager": replay(graph_fn, rec, graph.use_priv, graph.state_size)}
    for backend in ("torchscript", "onnx"):
        step = deploy.load_policy(out_dir, backend)
        results[backend] = replay(lambda f, p, s, st=step: st(f, s, p), rec, graph.use_priv, graph.state_size)
    diffs = {}
    for name, (t, a) in results.items():
        diffs[name] = {"targets_max_abs": float(np.max(np.abs(t - ref_t))), "action_max_abs": float(np.max(np.abs(a - ref_a)))}
    diffs["onnx_vs_torchscript"] = {
        "targets_max_abs": float(np.max(np.abs(results["onnx"][0] - results["torchscript"][0]))),
        "action_max_abs": float(np.max(np.abs(results["onnx"][1] - results["torchscript"][1]))),
    }
    worst = max(d["targets_max_abs"] for d in diffs.values())
    r, c = meta["robot"], meta["control"]
    leg = [r["joint_names"].index(n) for n in r["action_joint_names"]]
    unclipped = np.asarray(r["default_joint_pos"])[leg] + c["action_scale"] * ref_a[..., : len(leg)]
    return {
        "passed": bool(worst <= PARITY_TOL),
        "tolerance": PARITY_TOL,
        "max_abs_target_diff": worst,
        "steps": steps,
        "envs": envs,
        "resets": int(rec["dones"].sum()),
        "reference": "the checkpoint's actor (rsl-rl, eager) on the training env's observations; targets by control.target in float64",
        "env": "training config at the curriculum's end (no assist) "
        "(randomization, observation noise, sensor lag, action delay, pushes, upper-body motion)",
        "compared": diffs,
        "joint_range_clip_active_fraction": float(np.mean(unclipped != ref_t)),
        "record_s": round(rec_s, 2),
        "total_s": round(time.time() - t0, 2),
    }


# ---------------------------------------------------------------------------------------------------------------
def export(
    target: str | Path, iteration: int | None = None, out_dir: str | Path | None = None, steps: int = 1000, envs: int = 4
) -> tuple[Path, dict]:
    """Export a run's checkpoint; returns (folder written, parity report). Raises RunError/ConfigError on bad input."""
    if steps < 1 or envs < 1:
        raise ConfigError("--steps and --envs must be >= 1")
    actor = load_actor(target, iteration)
    robot = Robot.load(actor.cfg["env"]["mjcf"])
    graph = DeployGraph(actor, robot)
    out = Path(out_dir) if out_dir else actor.run_dir / "exported"
    for d in (out, out.with_name(out.name + ".failed")):
        if d.exists() and (not d.is_dir() or (any(d.iterdir()) and not (d / "policy.json").is_file())):
            raise ConfigError(f"{d} exists and is not an export folder; refusing to replace it (choose another --out)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        files = {"policy.pt": tmp / "policy.pt", "policy.onnx": tmp / "policy.onnx"}
        write_torchscript(graph, files["policy.pt"])
        write_onnx(graph, files["policy.onnx"])
        meta = build_metadata(actor, graph, robot, files)
        write_text(tmp / "policy.json", json.dumps(meta, indent=1))
        report = parity(actor, graph, tmp, meta, steps, envs)
        report.update({"expid": meta["training"]["expid"], "iteration": meta["training"]["iteration"]})
        write_text(tmp / "parity.json", json.dumps(report, indent=1))
        for f in tmp.iterdir():
            f.chmod(0o644)
        dest = out if report["passed"] else out.with_name(out.name + ".failed")
        if dest.exists():
            old = out.parent / f".{dest.name}.old-{os.getpid()}"
            os.replace(dest, old)
            os.replace(tmp, dest)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest, report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.export", description=__doc__.splitlines()[0])
    p.add_argument("target", help="experiment id or run folder")
    p.add_argument("checkpoint", nargs="?", type=int, default=None, help="iteration (default: the run's selected checkpoint, selected.json, else the latest)")
    p.add_argument("--out", default=None, help="output folder (default <run>/exported)")
    p.add_argument("--steps", type=int, default=1000, help="parity rollout length in control steps (default 1000)")
    p.add_argument("--envs", type=int, default=4, help="parity rollout envs (default 4)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = p.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    try:
        dest, report = export(args.target, args.checkpoint, args.out, args.steps, args.envs)
    except (ConfigError, RunError, deploy.DeployError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    c = report["compared"]
    print(
        f"exported {report['expid']} iteration {report['iteration']} -> {dest}\n"
        f"parity over {report['steps']} steps x {report['envs']} envs ({report['resets']} resets): max |target diff| "
        f"graph {c['graph_eager']['targets_max_abs']:.2e}, torchscript {c['torchscript']['targets_max_abs']:.2e}, "
        f"onnx {c['onnx']['targets_max_abs']:.2e} (tolerance {report['tolerance']:g}): {'PASS' if report['passed'] else 'FAIL'}"
    )
    if not report["passed"]:
        print(f"parity failed: the export was written to {dest}, the previous export (if any) is unchanged", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
