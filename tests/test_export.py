"""Export stage: parity of the exported step for each policy kind on tiny runs, the loader's refusals (each with its
message), a fresh-process load, the one-tick controller against the env's own frame, and eval on an export."""

import copy
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from twist_lmo import deploy, export, odometry, train
from twist_lmo import eval as evaluation
from twist_lmo.config import PROJECT_ROOT, ConfigError
from twist_lmo.curriculum import fixed_curriculum
from twist_lmo.deploy import DeployError, ExportedPolicyAdapter, LmoController, load_policy
from twist_lmo.deploy_bench import bench_policy, format_result
from twist_lmo.env import LmoEnv
from twist_lmo.policy import load_actor
from twist_lmo.runs import run_dir
from tiny_runs import ONE_ITERATION as TINY

STUDENT = ["train.runner.obs_groups.actor=[policy]"]
RNN = ["train.runner.actor.class_name=RNNModel", "train.runner.actor.rnn_hidden_dim=16", "train.runner.algorithm.symmetry_cfg=null"]
KINDS = {
    "teacher_mlp": [],  # actor on [policy, privileged]
    "student_history": [*STUDENT, "env.short_history_length=5"],
    "student_odometry": [*STUDENT, "env.short_history_length=2", "env.commands.stop_goal=braking", "env.observations.policy.odometry_position_error={noise: 0.01}",
                         "env.observations.policy.odometry_lin_vel={noise: 0.05}", "env.observations.policy.odometry_stance_vel={noise: 0.05}"],
    "student_gru": [*STUDENT, *RNN, "train.runner.actor.rnn_type=gru"],
    "student_estimator": [*STUDENT, "train.runner.actor.class_name=twist_lmo.estimator:VelocityEstimatorMLP", "train.runner.actor.estimate_dim=3"],
    "teacher_lstm": [*RNN, "train.runner.actor.rnn_type=lstm", "train.runner.actor.rnn_num_layers=2"],
    "student_step_request": [*STUDENT, "env.gait_prior.step_request=true", "env.gait_prior.committed_step=true"],  # a 13th action (gait.py)
}
SHORT_SUITE = """
name: tiny
scenarios:
  - name: stand
    segments: [{primitive: stabilize, duration_s: 0.4}]
  - name: step
    segments:
      - {primitive: approach, until: {distance_m: 0.05}, timeout_s: 0.4}
"""


@pytest.fixture(scope="module")
def exports():
    """One tiny run per policy kind, exported with a 1000-step parity rollout: {kind: (folder, parity report)}."""
    out = {}
    for kind, overrides in KINDS.items():
        expid = f"exp_{kind}"
        assert train.main([expid, "cpu", *TINY, *overrides, "--fresh"]) == 0
        out[kind] = export.export(expid, steps=1000, envs=2)
    return out


@pytest.fixture
def copy_of(exports, tmp_path):
    count = iter(range(100))

    def make(kind="student_history"):
        d = tmp_path / f"{kind}_{next(count)}"
        shutil.copytree(exports[kind][0], d)
        return d

    return make


def _edit_meta(d, fn):
    p = d / "policy.json"
    meta = json.loads(p.read_text())
    fn(meta)
    p.write_text(json.dumps(meta))


@pytest.mark.parametrize("kind", list(KINDS))
def test_parity_for_each_policy_kind(exports, kind):
    d, report = exports[kind]
    assert d == run_dir(f"exp_{kind}") / "exported"
    assert sorted(p.name for p in d.iterdir()) == ["parity.json", "policy.json", "policy.onnx", "policy.pt"]
    assert json.loads((d / "parity.json").read_text()) == report
    assert report["passed"] and report["steps"] >= 1000 and report["resets"] > 0
    for name in ("graph_eager", "torchscript", "onnx", "onnx_vs_torchscript"):
        assert report["compared"][name]["targets_max_abs"] <= 1e-5, (name, report["compared"][name])
    meta = deploy.read_metadata(d)
    layout = [e["name"] for e in meta["state"]["layout"]]
    hist = {"student_history": 5, "student_odometry": 2}.get(kind, 0)
    assert meta["observation"]["history_length"] == hist
    assert layout == {"teacher_mlp": ["started"], "student_history": ["started", "history"], "student_odometry": ["started", "history"],
                      "student_gru": ["started", "rnn_h"], "student_estimator": ["started"], "teacher_lstm": ["started", "rnn_h", "rnn_c"],
                      "student_step_request": ["started"]}[kind]
    assert meta["control"]["gait_prior"]["step_request"] == (kind == "student_step_request")
    assert [o["shape"][1] for o in meta["model"]["outputs"][:2]] == [12, 13 if kind == "student_step_request" else 12]  # targets, action
    names = [t["name"] for t in meta["observation"]["terms"]]
    odometry_terms = set(deploy.ODOMETRY_TERMS)
    assert odometry_terms & set(names) == (odometry_terms if kind == "student_odometry" else set())
    assert ("privileged" in meta["observation"]["groups"]) == kind.startswith("teacher")
    assert meta["model"]["rnn_type"] == {"student_gru": "gru", "teacher_lstm": "lstm"}.get(kind)
    assert meta["robot"]["action_joint_names"][0] == "left_hip_pitch_joint" and len(meta["robot"]["action_joint_names"]) == 12
    assert meta["commands"]["dt"] == meta["control"]["dt"] == pytest.approx(0.02)
    assert meta["training"]["expid"] == f"exp_{kind}" and meta["training"]["iteration"] == 0
    for name in ("policy.pt", "policy.onnx"):
        assert meta["files"][name]["sha256"] == deploy.sha256_file(d / name)
    # batched and batch-1 calls agree, on both backends (dynamic batch)
    rng = np.random.default_rng(0)
    s_onnx, s_ts = load_policy(d, "onnx"), load_policy(d, "torchscript")
    frame = rng.standard_normal((5, s_onnx.frame_size)).astype(np.float32)
    priv = rng.standard_normal((5, s_onnx.privileged_size)).astype(np.float32) if s_onnx.needs_privileged else None
    state = s_onnx.initial_state(5)
    t5, a5, n5 = s_onnx(frame, state, priv)
    t1, a1, n1 = s_onnx(frame[2:3], state[2:3], None if priv is None else priv[2:3])
    tt, _, nt = s_ts(frame, state, priv)
    assert np.abs(t5[2:3] - t1).max() < 1e-6 and np.abs(t5 - tt).max() < 1e-5 and np.abs(n5 - nt).max() < 1e-5
    assert n5.shape == (5, s_onnx.state_size) and np.all(n5[:, 0] == 1.0)
    lo, hi = np.array(meta["robot"]["joint_range"])[:12].T
    assert np.all(t5 >= lo - 1e-6) and np.all(t5 <= hi + 1e-6)


def test_history_in_state_is_oldest_first(exports):
    d, _ = exports["student_history"]
    step = load_policy(d, "onnx")
    meta = step.meta
    f, h = meta["observation"]["frame_size"], meta["observation"]["history_length"]
    scale = np.concatenate([np.full(t["size"], t["scale"]) for t in meta["observation"]["terms"]])
    frames = [np.full((1, f), 0.01 * (k + 1), np.float32) for k in range(h + 2)]
    state = step.initial_state(1)
    _, _, state = step(frames[0], state)
    hist = state[0, 1:].reshape(h, f)
    assert np.allclose(hist, frames[0] * scale)  # the first frame fills the history
    for fr in frames[1:]:
        _, _, state = step(fr, state)
    hist = state[0, 1:].reshape(h, f)
    expect = np.concatenate(frames[-h:]) * scale  # the last h frames, oldest first
    assert np.allclose(hist, expect, atol=1e-7)


def test_fresh_process_loads_without_training_code(exports, tmp_path):
    cases = {}
    for kind, (d, _) in exports.items():
        s = load_policy(d, "onnx")
        frame = np.linspace(-1, 1, s.frame_size, dtype=np.float32)[None]
        priv = np.linspace(0, 1, s.privileged_size, dtype=np.float32)[None] if s.needs_privileged else None
        targets = s(frame, s.initial_state(1), priv)[0]
        cases[kind] = {"dir": str(d), "frame": frame.tolist(), "priv": None if priv is None else priv.tolist(), "targets": targets.tolist()}
    (tmp_path / "cases.json").write_text(json.dumps(cases))
    code = f"""
import json, sys
import numpy as np
from twist_lmo.deploy import load_policy
cases = json.load(open({str(tmp_path / 'cases.json')!r}))
for kind, c in cases.items():
    for backend in ("onnx", "torchscript"):
        s = load_policy(c["dir"], backend)
        priv = None if c["priv"] is None else np.array(c["priv"], np.float32)
        t, a, n = s(np.array(c["frame"], np.float32), s.initial_state(1), priv)
        assert np.abs(t - np.array(c["targets"])).max() < 1e-5, (kind, backend)
banned = [m for m in ("rsl_rl", "tensordict", "mujoco", "twist_lmo.env", "twist_lmo.policy", "twist_lmo.export") if m in sys.modules]
assert not banned, banned
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


# ---- refusals ------------------------------------------------------------------------------------------------
def test_refuses_folder_without_metadata(tmp_path):
    with pytest.raises(DeployError, match="no policy.json"):
        load_policy(tmp_path)
    with pytest.raises(DeployError, match="folder not found"):
        load_policy(tmp_path / "nope")
    (tmp_path / "policy.json").write_text("{not json")
    with pytest.raises(DeployError, match="not valid JSON"):
        load_policy(tmp_path)


def test_refuses_missing_and_extra_metadata(copy_of):
    d = copy_of()
    _edit_meta(d, lambda m: m["control"].pop("action_scale"))
    with pytest.raises(DeployError, match=r"incomplete: 'control' is missing \['action_scale'\]"):
        load_policy(d)
    d = copy_of("teacher_mlp")
    _edit_meta(d, lambda m: m.pop("versions"))
    with pytest.raises(DeployError, match=r"'<top level>' is missing \['versions'\]"):
        load_policy(d)
    d = copy_of("student_gru")
    _edit_meta(d, lambda m: m["robot"].update(surprise=1))
    with pytest.raises(DeployError, match=r"unknown keys in 'robot': \['surprise'\]"):
        load_policy(d)
    _edit_meta(d, lambda m: (m["robot"].pop("surprise"), m["observation"]["terms"][0].pop("clip")))
    with pytest.raises(DeployError, match=r"'observation.terms\[0\]' is missing \['clip'\]"):
        load_policy(d)


def test_refuses_other_format_version_and_inconsistent_sizes(copy_of):
    d = copy_of()
    _edit_meta(d, lambda m: m.update(format_version=99))
    with pytest.raises(DeployError, match=r"format_version 99 is not one this version reads \(2, 3, 4, 5, 6, 7, 8\)"):
        load_policy(d)
    d = copy_of()
    _edit_meta(d, lambda m: m["commands"].update(stop_goal="halt"))
    with pytest.raises(DeployError, match=r"commands.stop_goal 'halt' is not one of \['braking', 'lead'\]"):
        LmoController.load(d)
    d = copy_of()
    _edit_meta(d, lambda m: m["control"]["gait_prior"].update(fade="late"))
    with pytest.raises(DeployError, match=r"control.gait_prior.fade 'late' is not one of \['braking', 'at_rest'\]"):
        LmoController.load(d)
    d = copy_of("teacher_mlp")
    _edit_meta(d, lambda m: m["observation"].update(frame_size=76))
    with pytest.raises(DeployError, match="terms add up to 75 values but 'observation.frame_size' is 76"):
        load_policy(d)

    def grow(m):  # a consistent but wrong metadata: one more joint velocity than the model takes
        m["observation"]["terms"][7]["size"] += 1
        m["observation"]["frame_size"] += 1
        m["model"]["inputs"][0]["shape"][-1] += 1

    for backend in ("onnx", "torchscript"):
        d = copy_of("student_gru")
        _edit_meta(d, grow)
        with pytest.raises(DeployError, match="frame"):
            load_policy(d, backend)


@pytest.mark.parametrize("name", ["policy.onnx", "policy.pt"])
def test_refuses_tampered_model_file(copy_of, name):
    d = copy_of()
    data = bytearray((d / name).read_bytes())
    data[len(data) // 2] ^= 0x01
    (d / name).write_bytes(bytes(data))
    backend = "onnx" if name.endswith("onnx") else "torchscript"
    with pytest.raises(DeployError, match=f"{name}: SHA-256 .* does not match policy.json .*modified or replaced after export"):
        load_policy(d, backend)
    (d / name).unlink()
    with pytest.raises(DeployError, match="is missing .the export is incomplete"):
        load_policy(d, backend)


def test_refuses_wrong_frame_state_and_privileged(exports):
    s = load_policy(exports["student_history"][0])
    msg = r"frame must have shape \(batch, 75\), got \(1, 74\); the frame is \[command\(4\), reference\(4\)"
    with pytest.raises(DeployError, match=msg):
        s(np.zeros((1, 74)), s.initial_state(1))
    with pytest.raises(DeployError, match=r"state must have shape \(batch, 376\), got \(1, 1\)"):
        s(np.zeros((1, 75)), np.zeros((1, 1)))
    with pytest.raises(DeployError, match="state has batch 2, the frame has 1"):
        s(np.zeros((1, 75)), s.initial_state(2))
    with pytest.raises(DeployError, match="takes no privileged observation"):
        s(np.zeros((1, 75)), s.initial_state(1), np.zeros((1, 21)))
    t = load_policy(exports["teacher_mlp"][0], "torchscript")
    with pytest.raises(DeployError, match=r"teacher policy: it needs the privileged observation \(21 raw values\)"):
        t(np.zeros((1, 75)), t.initial_state(1))
    with pytest.raises(DeployError, match="unknown backend 'tflite'"):
        load_policy(exports["teacher_mlp"][0], "tflite")


def test_refuses_robot_without_the_policys_joints(exports):
    d = exports["student_gru"][0]
    names = list(deploy.read_metadata(d)["robot"]["joint_names"])
    load_policy(d, robot_joint_names=list(reversed(names)) + ["extra_joint"])  # order and extras do not matter
    lacking = [n for n in names if n != "left_knee_joint"]
    with pytest.raises(DeployError, match=r"target robot lacks joints the policy's observation needs: \['left_knee_joint'\]"):
        load_policy(d, robot_joint_names=lacking)
    with pytest.raises(DeployError, match=r"lacks joints the policy's observation needs: \['right_ankle_roll_joint'\]"):
        LmoController(load_policy(d), robot_joint_names=[n for n in names if n != "right_ankle_roll_joint"])
    with pytest.raises(DeployError, match="the policy was trained on assets/scene_flat.xml"):
        load_policy(d, mjcf_sha256="0" * 64)


def test_controller_refuses_terms_it_cannot_build(copy_of):
    """LmoController builds each term from one tick of measurements, at the size the observation registry gives."""
    def rename(old, new):
        return lambda m: next(t for t in m["observation"]["terms"] if t["name"] == old).update(name=new)

    d = copy_of()
    _edit_meta(d, rename("base_ang_vel", "base_lin_vel"))  # same size, but a privileged quantity
    with pytest.raises(DeployError, match="observes 'base_lin_vel', which LmoController cannot build"):
        LmoController.load(d)

    def resize(m):  # consistent sizes (the frame still adds up), wrong split between two terms
        sizes = {t["name"]: t for t in m["observation"]["terms"]}
        sizes["gait_clock"]["size"] += 1
        sizes["base_ang_vel"]["size"] -= 1

    d = copy_of()
    _edit_meta(d, resize)
    with pytest.raises(DeployError, match="term 'gait_clock' has size 3, LmoController builds 2"):
        LmoController.load(d)


def test_controller_runs_the_odometry_stance_rule_the_export_names(copy_of):
    """At rest the left (lower) sole slides 1 cm relative to the pelvis while the right stays: the rule the env trains
    with takes the still right foot as the stance foot (no motion); 'lower_foot' takes the left one."""
    def odometry_after_slide(directory):
        ctl = LmoController.load(directory)
        joints = np.asarray(ctl.policy.meta["robot"]["default_joint_pos"])
        feet = np.array([[0.0, 0.1, -0.76], [0.0, -0.1, -0.73]])
        for dx in (0.0, 0.01):
            ctl.step([0, 0, 0, ctl.spec.stand_height], np.zeros(3), [0, 0, -1], joints, np.zeros_like(joints), yaw=0.0,
                     foot_rel=feet + [[dx, 0, 0], [0, 0, 0]])
        return ctl.odometry_xy[0]

    d = copy_of("student_odometry")
    assert json.loads((d / "policy.json").read_text())["control"]["odometry_stance"] == odometry.STANCE_RULE
    np.testing.assert_allclose(odometry_after_slide(d), [0.0, 0.0], atol=1e-9)
    _edit_meta(d, lambda m: m["control"].update(odometry_stance="lower_foot"))
    np.testing.assert_allclose(odometry_after_slide(d), [-0.01, 0.0], atol=1e-6)
    _edit_meta(d, lambda m: m["control"].update(odometry_stance="sideways"))
    with pytest.raises(DeployError, match=r"control.odometry_stance 'sideways' is not one of \['lower_foot', 'least_motion_at_rest'\]"):
        LmoController.load(d)
    _edit_meta(d, lambda m: (m["control"].pop("odometry_stance"), m["commands"].pop("stop_goal"), m.update(format_version=3)))
    with pytest.warns(UserWarning, match="format 3 does not record the odometry's stance rule"):
        np.testing.assert_allclose(odometry_after_slide(d), [0.0, 0.0], atol=1e-9)
    _edit_meta(d, lambda m: (m["commands"].pop("goal_leash"), m.update(format_version=2)))  # format 2: no leash either
    with pytest.warns(UserWarning, match="format 2 does not record"):
        LmoController.load(d)
    _edit_meta(d, lambda m: m.update(format_version=3))
    with pytest.raises(DeployError, match=r"'commands' is missing \['goal_leash'\]"):
        LmoController.load(d)


# ---- controller and eval -------------------------------------------------------------------------------------
def _quiet_env(cfg, n):
    """No noise, and training's full upright assist: what the test stages (robot 1 walking at cruise when told to
    stop) must not hang on whether a tiny policy falls just before (one did, when a reward term was added)."""
    c = evaluation.evaluation_config(cfg, n, 20.0)
    c["env"]["observation_noise"] = False
    c["env"]["curriculum"] = fixed_curriculum(0.0)
    return LmoEnv(c, seed=3, threads=1)


@pytest.mark.parametrize("kind", ["student_history", "student_odometry", "teacher_lstm", "student_step_request"])
def test_controller_builds_the_envs_frame_from_measurements(exports, kind):
    d = exports[kind][0]
    ctl = LmoController.load(d, batch=2)
    tick, asked = [0], []
    if ctl.gait_prior.step_request:  # the tiny policy never asks for a step: robot 0 asks, standing, every 25 ticks for one
        graph = ctl.policy._run

        def asking(frame, privileged, state):
            targets, action, next_state = graph(frame, privileged, state)
            action = np.array(action)
            action[0, 12] = -0.9 if tick[0] < 100 and tick[0] % 25 == 0 else 0.0
            return targets, action, next_state

        ctl.policy._run = asking
    actor = load_actor(run_dir(f"exp_{kind}"))
    env = _quiet_env(actor.cfg, 2)
    env.reset()
    h = env.command_spec.stand_height  # robot 0 stands (the odometry's rule at rest), robot 1 walks (prior on, the lower-foot rule)
    walk, stop = np.array([[0.0, 0.0, 0.0, h], [1.0, 0.0, 0.0, h]]), np.array([[0.0, 0.0, 0.0, h]] * 2)
    priv_terms = env.schema["privileged"].terms
    from twist_lmo.mdp import observations as obs_terms

    leg_ctrl = env.robot.actuator_ids[env.robot.leg_idx]
    resets, envelope, odometry_speed, stance_speed, leads = 0, 0.0, 0.0, 0.0, {}
    for k in range(150):
        env.commands.set_external(np.array([0, 1]), walk if k < 100 else stop)  # each tick: a robot reset by a fall walks on
        if k in (101, 102):  # robot 1's goal lead in the frame that shows its stop, and in the next
            leads[k] = env.state.odometry_position_error[1, 0]
        s = env.state
        priv = np.concatenate([obs_terms.TERMS[t.name][0](s) for t in priv_terms], axis=1) if ctl.policy.needs_privileged else None
        foot_rel = s.foot_pos - s.base_pos[:, None]  # = leg kinematics turned by the IMU orientation
        targets = ctl.step(s.command, s.base_ang_vel, s.projected_gravity, s.joint_pos, s.joint_vel, priv, yaw=s.yaw, foot_rel=foot_rel)
        assert np.abs(ctl.frame - env.raw_frame(s)).max() < 1e-12
        if k == 99:  # robot 1 falls 0.3 m further behind its goal (in both, from the next frame on), then stops: with
            for goals in (env.odometry_goal, ctl.odometry_goal):  # stop_goal braking the goal then leads by the braking distance only
                goals[1] += 0.3 * np.array([np.cos(ctl.heading_goal[1]), np.sin(ctl.heading_goal[1])])
        odometry_speed = max(odometry_speed, np.abs(s.odometry_lin_vel[1]).max())
        stance_speed = max(stance_speed, np.abs(s.odometry_stance_vel[1]).max())
        assert targets.shape == (2, 12)
        _, _, dones, _ = env.step(ctl.last_action)
        tick[0] += 1
        asked.append((ctl.phase[0], ctl.envelope[0]))
        envelope = max(envelope, ctl.envelope[1])
        kept = ~dones  # a reset sets ctrl back to the default pose
        np.testing.assert_allclose(env.batch.bind("ctrl")[kept][:, leg_ctrl], targets[kept], atol=1e-6)  # control.target, prior included
        if k == 60:  # a reset of robot 0 mid-episode, as after a fall
            env.reset(np.array([0]))
            dones = dones | np.array([True, False])
        ctl.reset(dones)
        resets += int(dones.sum())
    assert resets >= 1
    assert odometry_speed > 0.1 and stance_speed > 0.05  # the walking robot's odometry velocities were in the frames compared (where observed)
    if env.command_spec.stop_goal == "braking":  # the stop's cap was in the frames compared
        assert leads[101] > 0.25 and leads[102] < 0.1  # as in training: the cap acts on the reference the stop shaped
    assert envelope == 1.0 and np.ptp(ctl.gait_prior.leg_offsets(np.linspace(0, 1, 5), np.ones(5))) > 0.3
    if ctl.gait_prior.step_request:  # robot 0's requests swung its right leg first, from a restarted clock, as the env did
        phase, env0 = np.array(asked).T
        assert env0.max() == 1.0 and np.sum((phase == 0.5) & (env0 > 0) & (env0 < 0.2)) >= 2
        assert ctl.gait_prior.committed_step and np.sum((env0[:-1] == 1.0) & (env0[1:] == 0.0)) >= 1  # a committed step's end
    # single-robot form: 1-D inputs give 1-D targets
    one = LmoController.load(d)
    s = env.state
    meas = (s.base_ang_vel[0], s.projected_gravity[0], s.joint_pos[0], s.joint_vel[0], None if priv is None else priv[0])
    feet = s.foot_pos[0] - s.base_pos[0]
    assert one.step(s.command[0], *meas, yaw=s.yaw[0], foot_rel=feet).shape == (12,)
    with pytest.raises(ValueError, match="command flags must be -1, 0 or 1"):
        one.step([0.5, 0, 0, 0.78], *meas, yaw=s.yaw[0], foot_rel=feet)
    if one.needs_odometry:
        with pytest.raises(DeployError, match="pass foot_rel="):
            one.step(s.command[0], *meas, yaw=s.yaw[0])
        with pytest.raises(DeployError, match=r"foot_rel must have shape \(2, 3\)"):
            one.step(s.command[0], *meas, yaw=s.yaw[0], foot_rel=feet[:, :2])
    with pytest.raises(DeployError, match="pass yaw="):
        one.step(s.command[0], *meas)


@pytest.mark.parametrize("kind", ["student_history", "student_gru", "teacher_mlp"])
def test_adapter_matches_checkpoint_on_eval_observations(exports, kind):
    """On the eval env's own observations (noise on, resets), the ONNX adapter gives the checkpoint's actions."""
    adapter = ExportedPolicyAdapter.load(exports[kind][0])
    actor = load_actor(run_dir(f"exp_{kind}"))
    assert adapter.obs_groups == actor.obs_groups and adapter.iteration == actor.iteration
    env = LmoEnv(evaluation.evaluation_config(actor.cfg, 3, 20.0), seed=1000, threads=1)
    env.schema.check_compatible(adapter.schema, adapter.obs_groups, what="policy")
    obs = env.reset()
    adapter.reset(np.ones(3, bool))
    actor.reset(np.ones(3, bool))
    worst, resets = 0.0, 0
    for _ in range(300):
        a = actor.act(obs)
        worst = max(worst, float(np.abs(adapter.act(obs) - a).max()))
        obs, _, dones, _ = env.step(a)
        actor.reset(dones)
        adapter.reset(dones)
        resets += int(dones.sum())
    assert worst < 4e-5, worst  # actions; targets = 0.25 x action -> < 1e-5
    assert resets > 0


def test_eval_cli_runs_an_exported_directory(exports, tmp_path):
    d = copy.copy(exports["student_gru"][0])
    suite = tmp_path / "tiny.yaml"
    suite.write_text(SHORT_SUITE)
    rc = evaluation.main([str(d), "--suite", str(suite), "--seeds", "1", "--threads", "1"])
    assert rc in (0, 1)
    report = json.loads((d / "eval" / "0" / "tiny" / "report.json").read_text())
    assert set(report["suites"]["tiny"]["scenarios"]) == {"stand", "step"}
    shutil.rmtree(d / "eval")


def test_failed_parity_keeps_the_previous_export(exports, monkeypatch, capsys):
    d, _ = exports["teacher_mlp"]
    before = (d / "policy.json").read_text()
    monkeypatch.setattr(export, "PARITY_TOL", -1.0)
    assert export.main(["exp_teacher_mlp", "--steps", "3", "--envs", "1"]) == 1
    assert "parity failed" in capsys.readouterr().err
    assert (d / "policy.json").read_text() == before
    failed = d.with_name("exported.failed")
    assert not json.loads((failed / "parity.json").read_text())["passed"]
    shutil.rmtree(failed)


def test_export_never_replaces_a_folder_that_is_not_an_export(exports, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="is not an export folder; refusing to replace it"):
        export.export("exp_teacher_mlp", out_dir=mine, steps=1, envs=1)
    assert (mine / "notes.txt").read_text() == "keep me"


def test_export_cli_and_script_refuse_bad_input(capsys):
    assert export.main(["no_such_run"]) == 2
    assert "no run 'no_such_run'" in capsys.readouterr().err
    out = subprocess.run(["bash", str(PROJECT_ROOT / "to_jit.sh")], capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "usage: bash to_jit.sh <expid>" in out.stderr


@pytest.mark.parametrize("kind", list(KINDS))
def test_latency_bench_runs_every_policy_kind(exports, kind):
    """``python -m twist_lmo.bench policy`` on each kind (it crashed on odometry students, which need foot_rel)."""
    r = bench_policy(exports[kind][0], calls=20, warmup=2)
    for key in ("onnx_step", "onnx_session_run", "torchscript_step", "controller_tick"):
        assert r[key]["calls"] >= 10 and r[key]["median_ms"] > 0
    assert "controller_tick" in format_result(r)


def test_step_requests_times_a_request_policys_answer_to_a_push_and_refuses_other_runs(exports, capsys):
    """``python -m twist_lmo.step_requests`` on the tiny step-request run (its requests may or may not pass the
    threshold: the table is what is checked), and its refusal of a run that makes no requests."""
    from twist_lmo import step_requests

    assert step_requests.main(["exp_student_step_request", "--robots", "3"]) == 0
    out = capsys.readouterr().out
    assert "| push direction (deg) | first request (s) |" in out and out.count("\n| -180 |") == 1 and "of 3 asked for a step" in out
    assert step_requests.main(["exp_student_history", "--robots", "1"]) == 2
    assert "trained without env.gait_prior.step_request" in capsys.readouterr().err
