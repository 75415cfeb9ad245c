"""Student stage: tiny end-to-end runs of every algorithm from a tiny teacher, schedules, the DAgger dataset, the
teacher's observation view, the actor's inputs, and the refusal of a missing or mismatched teacher."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from twist_lmo import runs
from twist_lmo.config import PROJECT_ROOT, ConfigError, load_config
from twist_lmo.env import LmoEnv
from twist_lmo.estimator import ESTIMATE_TARGET, VelocityEstimatorMLP, target_columns
from twist_lmo.policy import load_actor
from twist_lmo.student import StudentVecEnv, TeacherPolicyView, load_teacher, main, teacher_ref
from twist_lmo.student_algos import AggregatedDataset, Schedule, failure_flags
from tiny_runs import ONE_ITERATION, TINY_RUN

STAND_SUITE = "name: lmo_basic\nscenarios:\n  - name: stand\n    segments:\n      - {primitive: stabilize, duration_s: 0.3}\n    pass: {position_error_m: 0.15}\n"
TABLE3_SUITE = (
    "name: wbvla_table3\nscenarios:\n  - name: forward\n    segments:\n      - {u: [1, 0, 0, stand], duration_s: 0.3}\n"
    "      - {primitive: stabilize, duration_s: 0.2}\n    pass: {position_error_m: 0.21, heading_error_rad: 0.05}\n"
)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("student_logs")
    env = dict(os.environ, TWIST_LMO_LOGS=str(d))
    cmd = [sys.executable, "-m", "twist_lmo.train", "tinyteacher", "cpu", *ONE_ITERATION, "--fresh"]
    out = subprocess.run(cmd, cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    saved = runs.LOGS_DIR
    runs.LOGS_DIR = d  # run_dir() reads it at call time
    (d / "stand.yaml").write_text(STAND_SUITE)
    (d / "table3.yaml").write_text(TABLE3_SUITE)
    yield d
    runs.LOGS_DIR = saved


def student_csv(d) -> list[dict]:
    with open(d / "student.csv") as f:
        return list(csv.DictReader(f))


def run_student(expid: str, *overrides: str, teacher: str = "tinyteacher", fresh: bool = True) -> int:
    return main([expid, teacher, "cpu", *TINY_RUN, *overrides] + (["--fresh"] if fresh else []))


# ----------------------------------------------------------------------------------------------------------------
def test_schedule_is_an_explicit_function_of_the_iteration():
    s = Schedule.from_cfg({"start": 1.0, "floor": 0.2, "hold_iterations": 2, "decay_iterations": 4, "shape": "linear"}, "k")
    assert [round(s(i), 6) for i in range(8)] == [1.0, 1.0, 1.0, 0.8, 0.6, 0.4, 0.2, 0.2]
    c = Schedule.from_cfg({"start": 0.5, "floor": 0.1, "hold_iterations": 0, "decay_iterations": 2, "shape": "cosine"}, "k")
    assert [round(c(i), 6) for i in range(4)] == [0.5, 0.3, 0.1, 0.1]
    assert Schedule.from_cfg({"start": 0.3, "shape": "constant"}, "k")(10_000) == 0.3
    with pytest.raises(ConfigError, match="k.shape"):
        Schedule.from_cfg({"start": 1.0, "shape": "exp"}, "k")
    with pytest.raises(ConfigError, match="student.dagger.beta.start"):
        Schedule.from_cfg({"start": 1.5}, "student.dagger.beta", 0.0, 1.0)


@pytest.fixture(scope="module")
def rlbc_run(logs):
    bc = ["student.bc.start=1.0", "student.bc.floor=0.2", "student.bc.hold_iterations=1", "student.bc.decay_iterations=2", "student.bc.shape=linear"]
    assert run_student("s_rlbc", "student.algo=rlbc", "train.max_iterations=3", *bc) == 0
    return logs / "s_rlbc"


def test_rlbc_end_to_end_logs_the_configured_bc_weight_and_resumes(rlbc_run, capsys):
    rows = student_csv(rlbc_run)
    assert [float(r["bc_weight"]) for r in rows] == [1.0, 1.0, 0.6]
    assert all(np.isfinite(float(r["loss_bc"])) for r in rows)
    ref = json.loads((rlbc_run / "teacher.json").read_text())
    assert (ref["expid"], ref["checkpoint"], ref["iteration"]) == ("tinyteacher", "model_0.pt", 0)
    # resume: the schedule continues at the iteration after the checkpoint
    assert run_student("s_rlbc", "train.max_iterations=4", fresh=False) == 0
    assert "resuming s_rlbc from model_2.pt" in capsys.readouterr().out
    assert [float(r["bc_weight"]) for r in student_csv(rlbc_run)] == [1.0, 1.0, 0.6, 0.2]
    actor = load_actor("s_rlbc")
    assert actor.iteration == 3
    assert actor.act({"policy": np.zeros((2, actor.schema["policy"].size))}).shape == (2, 12)


def test_no_privileged_term_reaches_the_student_actor(rlbc_run):
    actor = load_actor(rlbc_run)
    schema = actor.schema
    assert actor.obs_groups == ["policy"]
    policy_terms = {t.name for t in schema["policy"].terms}
    privileged_terms = {t.name for t in schema["privileged"].terms}
    assert policy_terms and not (policy_terms & privileged_terms)
    assert schema["policy"].history_length == 5
    assert actor.model.obs_dim == schema["policy"].size  # the actor's whole input is the deployable group
    # and its output does not depend on anything else the student env provides
    n = 4
    pol = torch.randn(n, schema["policy"].size)
    base = TensorDict({"policy": pol}, batch_size=[n])
    extra = TensorDict(
        {"policy": pol, "privileged": torch.randn(n, schema["privileged"].size) * 10, "teacher_policy": torch.randn(n, schema["policy"].frame_size),
         "teacher_action": torch.randn(n, 12)},
        batch_size=[n],
    )
    with torch.inference_mode():
        assert torch.equal(actor.model(base), actor.model(extra))


def test_dagger_end_to_end_beta_schedule_bound_and_failures(logs):
    beta = ["student.dagger.beta.start=1.0", "student.dagger.beta.floor=0.0", "student.dagger.beta.decay_iterations=2", "student.dagger.beta.shape=linear"]
    assert run_student("s_dagger", "student.algo=dagger", "train.max_iterations=3", "student.dagger.dataset_size=480", "student.dagger.num_updates=3", *beta) == 0
    rows = student_csv(logs / "s_dagger")
    assert [float(r["beta"]) for r in rows] == [1.0, 0.5, 0.0]
    assert float(rows[0]["teacher_action_share"]) == 1.0 and float(rows[2]["teacher_action_share"]) == 0.0
    samples = [float(r["dataset_samples"]) for r in rows]
    assert samples == [192.0, 384.0, 480.0]  # 8 envs x 24 steps per iteration, bounded at 480
    saved = torch.load(logs / "s_dagger" / "dagger_dataset.pt", weights_only=False)
    assert saved["size"] * saved["seg_len"] <= 480
    assert load_actor("s_dagger").obs_groups == ["policy"]


def test_a_student_run_ends_with_its_checkpoint_selection(logs):
    select = f"train.select={{checkpoints: 2, seeds: 1, suite: {logs / 'stand.yaml'}, reserve_minutes: 0}}"
    assert run_student("s_select", "train.max_iterations=2", "train.runner.save_interval=1", select) == 0
    record = json.loads((logs / "s_select" / "selected.json").read_text())
    assert set(record["passed"]) == {"0", "1"} and load_actor("s_select").iteration == record["iteration"]


def test_dagger_student_with_a_velocity_estimator_logs_and_aggregates_it_and_still_sees_only_policy(logs):
    assert run_student("s_est", "student.estimator.enabled=true", "train.max_iterations=3", "student.dagger.num_updates=20") == 0
    rows = student_csv(logs / "s_est")
    est = [float(r["loss_estimate"]) for r in rows]
    assert len(est) == 3 and all(np.isfinite(est)) and min(est) > 0  # logged per iteration (learning: the test below)
    saved = torch.load(logs / "s_est" / "dagger_dataset.pt", weights_only=False)
    assert saved["obs"][ESTIMATE_TARGET].shape[-1] == 3  # the target is aggregated with the states
    actor = load_actor("s_est")
    assert actor.obs_groups == ["policy"] and isinstance(actor.model, VelocityEstimatorMLP)
    schema = actor.schema
    cols = target_columns(schema["privileged"], ["base_lin_vel"])
    assert len(cols) == 3 == actor.model.estimate_dim
    n = 4
    pol = torch.randn(n, schema["policy"].size)
    extra = {"privileged": torch.randn(n, schema["privileged"].size), ESTIMATE_TARGET: torch.randn(n, 3)}
    with torch.inference_mode():
        a = actor.model(TensorDict({"policy": pol}, batch_size=[n]))
        b = actor.model(TensorDict({"policy": pol, **extra}, batch_size=[n]))
    assert torch.equal(a, b)  # the target is a label, never an input


def test_dagger_mirror_fits_both_images_where_it_applies(logs, monkeypatch):
    from twist_lmo import student_algos

    seen = []
    real = student_algos.mirror_augment

    def spy(env, obs, actions):
        out = real(env, obs, actions)
        seen.append((obs["policy"].shape[0], out[0]["policy"].shape[0], torch.equal(out[1][: len(actions)], actions)))
        return out

    monkeypatch.setattr(student_algos, "mirror_augment", spy)
    assert run_student("s_mirror", "student.dagger.mirror=true", "train.max_iterations=2", "student.dagger.num_updates=2",
                       "student.dagger.mini_batch_size=64") == 0
    assert seen and all(n2 == 2 * n and same for n, n2, same in seen)  # every DAgger batch, with its mirror image appended
    from twist_lmo.student import dagger_mirror

    cfg = load_config("student", ["student.dagger.mirror=true"])
    assert dagger_mirror(cfg)
    assert not dagger_mirror(load_config("student", ["student.dagger.mirror=true", "student.policy=gru"]))
    assert not dagger_mirror(load_config("student", ["student.dagger.mirror=true", "student.estimator.enabled=true"]))
    assert not dagger_mirror(load_config("student", ["student.dagger.mirror=false"]))


def test_estimator_is_trained_by_its_own_loss_only():
    obs = TensorDict({"policy": torch.randn(256, 10), ESTIMATE_TARGET: torch.zeros(256, 3)}, batch_size=[256])
    obs[ESTIMATE_TARGET] = obs["policy"][:, :3] * 0.5 - obs["policy"][:, 3:6]  # a function of the inputs
    model = VelocityEstimatorMLP(obs, {"actor": ["policy"]}, "actor", 12, estimate_dim=3, estimator_dims=[32], hidden_dims=[32])
    model(obs).pow(2).sum().backward()  # an action loss alone does not reach the estimator
    assert all(p.grad is None or not p.grad.any() for p in model.estimator.parameters())
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(150):
        model(obs)
        loss = model.estimate_loss(obs)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.1 * losses[0]
    with pytest.raises(RuntimeError, match="estimate_target"):
        model.estimate_loss(TensorDict({ESTIMATE_TARGET: torch.zeros(5, 3)}, batch_size=[5]))


def test_estimator_with_another_algorithm_or_unknown_term_is_refused(logs, capsys):
    assert run_student("s_bad", "student.estimator.enabled=true", "student.algo=rlbc") == 2
    assert "student.estimator.enabled needs student.algo=dagger and student.policy=mlp (got rlbc, mlp)" in capsys.readouterr().err
    assert run_student("s_bad", "student.estimator.enabled=true", "student.estimator.terms=[base_speed]") == 2
    assert "student.estimator.terms ['base_speed'] are not terms of the 'privileged' group" in capsys.readouterr().err
    assert not (logs / "s_bad").exists()


def test_recurrent_students_dagger_distill_and_periodic_eval(logs, capsys):
    assert run_student("s_lstm", "student.algo=dagger", "student.policy=lstm", "env.short_history_length=0", "train.max_iterations=2",
                       "student.dagger.num_updates=2") == 0
    assert run_student("s_distill", "student.algo=distill", "train.max_iterations=2") == 0
    # a recurrent rlbc student evaluated during training (its rollout hidden state survives the evaluation)
    assert run_student("s_gru", "student.algo=rlbc", "student.policy=gru", "train.max_iterations=3", "train.eval_interval=1", f"train.eval_suite={logs / 'stand.yaml'}",
                       "train.eval_seeds=1") == 0
    assert (logs / "s_gru" / "eval" / "history.csv").is_file() and (logs / "s_gru" / "model_2.pt").is_file()
    assert "critic initialised from teacher tinyteacher model_0.pt" in capsys.readouterr().out
    for expid, recurrent in (("s_lstm", True), ("s_distill", False), ("s_gru", True)):
        actor = load_actor(expid)
        assert actor.is_recurrent == recurrent and actor.obs_groups == ["policy"]
        assert actor.act({"policy": np.zeros((3, actor.schema["policy"].size))}).shape == (3, 12)


# ----------------------------------------------------------------------------------------------------------------
def _env(h: int, cfg: dict | None = None) -> LmoEnv:
    base = cfg or load_config("teacher")
    c = json.loads(json.dumps(base))
    c["env"].update(short_history_length=h, num_envs=4, threads=1, episode_length_s=0.2)  # 10-step episodes: resets
    return LmoEnv(c)


@pytest.mark.parametrize("hs,ht,extra", [(5, 0, False), (0, 3, False), (2, 0, True)])
def test_teacher_view_equals_the_teachers_own_observation(hs, ht, extra):
    """``extra``: the student also observes a deployable term the teacher does not (between two of the teacher's)."""
    base = load_config("teacher")
    if extra:
        pol = base["env"]["observations"]["policy"]
        items = list(pol.items())
        base["env"]["observations"]["policy"] = dict(items[:3] + [("odometry_position_error", {})] + items[3:])
        base["env"]["observation_noise"] = False  # the two envs draw noise for different frame sizes
    teacher_cfg = load_config("teacher", ["env.observation_noise=false"] if extra else [])
    student, teacher = _env(hs, base), _env(ht, teacher_cfg)
    assert (student.schema["policy"].frame_size > teacher.schema["policy"].frame_size) == extra
    view = TeacherPolicyView(student.schema["policy"], teacher.schema["policy"], 4)
    obs_s, obs_t = student.reset(), teacher.reset()
    got = view(torch.tensor(obs_s["policy"]), torch.ones(4, dtype=torch.bool))
    np.testing.assert_allclose(got.numpy(), obs_t["policy"], atol=1e-6)
    rng, resets = np.random.default_rng(0), 0
    for _ in range(25):
        a = rng.uniform(-1, 1, (4, 12))
        obs_s, _, d_s, _ = student.step(a)
        obs_t, _, d_t, _ = teacher.step(a)
        assert np.array_equal(d_s, d_t)
        resets += int(d_s.sum())
        np.testing.assert_allclose(view(torch.tensor(obs_s["policy"]), torch.tensor(d_s)).numpy(), obs_t["policy"], atol=1e-5)
    assert resets > 0


def test_teacher_labels_are_the_teachers_action_on_its_own_observation(logs):
    teacher = load_teacher(teacher_ref("tinyteacher", None))
    student_env, teacher_env = _env(3, teacher.cfg), _env(0, teacher.cfg)
    vec = StudentVecEnv(student_env, teacher)
    obs_t = teacher_env.reset()
    rng = np.random.default_rng(1)
    for _ in range(12):
        td = TensorDict({k: torch.tensor(v, dtype=torch.float32) for k, v in obs_t.items()}, batch_size=[4])
        with torch.inference_mode():
            expected = teacher.actor.model(td)
        obs = vec.get_observations()
        torch.testing.assert_close(obs["teacher_action"], expected, atol=1e-5, rtol=1e-5)
        assert obs["policy"].shape[1] == 4 * obs["teacher_policy"].shape[1]
        a = rng.uniform(-1, 1, (4, 12))
        vec.step(torch.tensor(a, dtype=torch.float32))
        obs_t, *_ = teacher_env.step(a)


# ----------------------------------------------------------------------------------------------------------------
def _rollout(n: int, t: int, fail_envs=(), value: float = 0.0):
    obs = TensorDict({"policy": torch.full((t, n, 3), value)}, batch_size=[t, n])
    failure = torch.zeros(t, n, dtype=torch.bool)
    for e in fail_envs:
        failure[-1, e] = True
    return obs, torch.zeros(t, n, 2), torch.zeros(t, n, dtype=torch.bool), failure


def test_dagger_dataset_respects_its_bound_and_keeps_failure_states():
    ds = AggregatedDataset({"policy": 3}, 2, seg_len=4, capacity_samples=40, max_mb=0, keep_failure_fraction=0.5)
    assert ds.capacity == 10 and ds.capacity_samples == 40
    ds.add(*_rollout(4, 4, fail_envs=[1], value=0.0), iteration=0)
    for it in range(1, 8):
        ds.add(*_rollout(4, 4, value=float(it)), iteration=it)
        assert ds.num_samples <= 40
    assert ds.size == 10
    kept = ds.iteration[: ds.size]
    fail = ds.segment_failure()
    assert fail.sum() == 1 and kept[fail].tolist() == [0]  # iteration 0's failure segment survived 7 iterations
    assert len(set(kept.tolist())) >= 3  # random eviction keeps several earlier iterations, not just the newest
    # failures beyond keep_fraction of the capacity are evicted, oldest first
    for it in range(8, 12):
        ds.add(*_rollout(4, 4, fail_envs=[0, 1, 2, 3], value=float(it)), iteration=it)
    assert ds.segment_failure().sum() <= 10 and ds.num_samples == 40
    ds.add(*_rollout(4, 4, value=99.0), iteration=12)
    assert ds.segment_failure().sum() == 5  # new data replaces the excess failures; the protected budget survives
    assert 0 not in ds.iteration[: ds.size][ds.segment_failure()].tolist()  # the oldest failures went first
    # a memory bound caps the capacity too
    assert AggregatedDataset({"policy": 1000}, 12, seg_len=24, capacity_samples=10**9, max_mb=1, keep_failure_fraction=0.5).capacity < 20


def test_failure_flags_mark_the_steps_before_a_fall_and_large_errors():
    t, n = 6, 3
    fell = torch.zeros(t, n, dtype=torch.bool)
    dones = torch.zeros(t, n, dtype=torch.bool)
    fell[4, 0] = dones[4, 0] = True  # env 0 falls at step 4
    dones[1, 1] = True  # env 1: time-out at step 1, falls at step 5 (another episode)
    fell[5, 1] = dones[5, 1] = True
    err = torch.zeros(t, n, 3)
    err[2, 2, 1] = 1.0  # env 2: yaw-rate error at step 2
    f = failure_flags(fell, dones, err, lookback=2, limits=torch.tensor([0.3, 0.5, 0.05]))
    assert f[:, 0].tolist() == [False, False, False, True, True, False]
    assert f[:, 1].tolist() == [False, False, False, False, True, True]
    assert f[:, 2].tolist() == [False, False, True, False, False, False]


# ----------------------------------------------------------------------------------------------------------------
def test_missing_teacher_or_checkpoint_is_a_clear_error(logs, capsys):
    assert run_student("s_missing", teacher="nosuch") == 2
    assert "teacher: no run 'nosuch'" in capsys.readouterr().err
    assert run_student("s_missing", "teacher.checkpoint=99") == 2
    assert "has no checkpoint 99; available: [0]" in capsys.readouterr().err
    assert not (logs / "s_missing").exists()


@pytest.mark.parametrize(
    "overrides,message",
    [
        (["env.action_scale=0.5"], "action set: env.action_scale is 0.5 here, 0.25 in the teacher"),
        (["env.observations.policy.joint_vel.scale=0.1"], "policy-group terms: 'joint_vel' has size/scale/clip (23, 0.1, 100.0) here vs (23, 0.05, 100.0) in the teacher"),
        (["env.decimation=2"], "control rate: env.decimation is 2 here, 4 in the teacher"),
        (["train.runner.obs_groups.actor=[policy, privileged]"], "may observe only ['policy']"),
        (["train.kl_anneal={from: 0.8, desired_kl: 0.002}"], "'train.kl_anneal' needs PPO's adaptive learning-rate schedule"),
    ],
)
def test_mismatched_setup_is_refused_before_anything_is_written(logs, capsys, overrides, message):
    assert run_student("s_bad", *overrides) == 2
    assert message in capsys.readouterr().err
    assert not (logs / "s_bad").exists()


def test_teacher_frame_columns_pick_the_teachers_terms_and_name_what_is_missing():
    from twist_lmo.schema import ObsGroup, ObsTerm
    from twist_lmo.student import TeacherMismatch, teacher_frame_columns

    teacher = ObsGroup("policy", (ObsTerm("command", 4), ObsTerm("joint_vel", 3, scale=0.05)))
    student = ObsGroup("policy", (ObsTerm("command", 4), ObsTerm("odometry_position_error", 2), ObsTerm("joint_vel", 3, scale=0.05)))
    assert teacher_frame_columns(student, teacher) == [0, 1, 2, 3, 6, 7, 8]
    with pytest.raises(TeacherMismatch, match="'joint_vel' is missing here"):
        teacher_frame_columns(ObsGroup("policy", student.terms[:2]), teacher)


def test_teacher_with_another_joint_order_is_refused(logs, capsys):
    bad = logs / "teacher_swapped"
    if not bad.exists():
        shutil.copytree(logs / "tinyteacher", bad)
        s = json.loads((bad / "schema.json").read_text())
        names = s["meta"]["joint_names"]
        names[0], names[1] = names[1], names[0]
        (bad / "schema.json").write_text(json.dumps(s))
    assert run_student("s_bad", teacher="teacher_swapped") == 2
    err = capsys.readouterr().err
    assert "incompatible with teacher run 'teacher_swapped'" in err and "joint order: joint 0 is 'left_hip_pitch_joint' here" in err


def test_ablation_tiny_writes_the_table(logs, tmp_path):
    from twist_lmo.ablation import main as ablation

    out = tmp_path / "ablation.md"
    rc = ablation(["tinyteacher", "--minutes", "0.05", "--seeds", "1", "--variants", "distill-mlp-h0", "--prefix", "tiny",
                   "--set", "env.num_envs=8", "--set", "env.threads=1", "--set", "train.torch_threads=1", "--set", "train.max_iterations=1", "--set", "train.select=null",
                   "--suite", str(logs / "stand.yaml"), "--suite", str(logs / "table3.yaml"), "--out", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "| **teacher** |" in text and "| distill-mlp-h0 | distill | mlp | 0 |" in text
    data = json.loads(out.with_suffix(".json").read_text())
    row = data["students"][0]
    assert row["expid"] == "tiny-distill-mlp-h0" and row["iterations"] == 1 and row["inference_us"] > 0
    assert {"forward_pos_m", "forward_yaw_rad", "stop_error_mean_m", "train_minutes"} <= set(row)
