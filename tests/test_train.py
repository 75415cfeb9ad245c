"""Tiny teacher runs: checkpoints, resume (also after SIGKILL), evaluation report, and clear errors."""

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from twist_lmo import eval as evaluation
from twist_lmo import average, probe, train
from twist_lmo.mdp import observations as O
from twist_lmo.config import load_config
from twist_lmo.runner import annealed_desired_kl
from twist_lmo.runs import LOGS_DIR, RunError, checkpoints, load_checkpoint, run_dir
from tiny_runs import TINY_TEACHER

TINY = [*TINY_TEACHER, "train.runner.save_interval=1"]

def progress_rows(d):
    with open(d / "progress.csv") as f:
        return list(csv.DictReader(f))


def test_a_resumed_run_starts_its_robots_at_random_points_of_their_episodes():
    """A resumed run's env is new: with every robot at step 0 its timeouts would come in one wave."""
    assert train.main(["tiny_desync", "cpu", *TINY, "train.max_iterations=1", "--fresh"]) == 0
    cfg, resuming = train.resolve_run_config("tiny_desync", "teacher", ["train.max_iterations=2"], fresh=False)
    runner, env = train.build_runner(cfg, "tiny_desync", "cpu")
    assert resuming and train.prepare_run(runner, cfg, "tiny_desync", "cpu", resuming) == 1
    runner.learn_until_done(1)
    steps = cfg["train"]["runner"]["num_steps_per_env"]
    assert env.episode_length_buf.max() > steps, env.episode_length_buf  # at most `steps` when all start at 0


def test_a_compiled_run_saves_plain_modules_and_resumes():
    """The default teacher compiles its networks (cfg/teacher.yaml): checkpoints hold the plain modules, which an
    eager run, the evaluation and the export load."""
    compiled = [o for o in TINY if not o.startswith("train.runner.torch_compile_mode")]
    assert train.main(["tiny_compiled", "cpu", *compiled, "train.max_iterations=1", "--fresh"]) == 0
    d = run_dir("tiny_compiled")
    ck = load_checkpoint(checkpoints(d)[0])
    assert not any("_orig_mod" in k for k in [*ck["actor_state_dict"], *ck["critic_state_dict"]])
    assert train.main(["tiny_compiled", "cpu", "train.max_iterations=2", "train.runner.torch_compile_mode=null"]) == 0
    assert max(checkpoints(d)) == 1


def test_the_wall_clock_stops_a_run_after_its_last_iteration_is_saved_and_logged():
    assert train.main(["tiny_clock", "cpu", *TINY, "train.max_iterations=50", "train.max_minutes=1e-6", "--fresh"]) == 0
    d = run_dir("tiny_clock")
    assert sorted(checkpoints(d)) == [0]
    assert [r["iteration"] for r in progress_rows(d)] == ["0"]


def test_tiny_run_checkpoints_resumes_and_evaluates(tiny_suite, capsys):
    assert train.main(["tiny_a", "cpu", *TINY, "train.max_iterations=2", "--fresh"]) == 0
    d = run_dir("tiny_a")
    assert sorted(checkpoints(d)) == [0, 1]
    assert (d / "config.yaml").is_file() and (d / "schema.json").is_file()
    assert list(d.glob("events.out.tfevents*"))
    ck = load_checkpoint(checkpoints(d)[1])
    assert ck["iter"] == 1 and "actor_state_dict" in ck
    assert 0.0 <= ck["infos"]["curriculum_level"] <= 2.0  # the curriculum level resumes with the run
    rows = progress_rows(d)
    assert [r["iteration"] for r in rows] == ["0", "1"]
    assert {"tracking_lin", "tracking_yaw", "assist", "disturbance", "squat_height_error", "squat_boost"} <= set(rows[0])
    # a run saved before the squat columns existed (its CSV without them) resumes under its own header
    old_columns = [c for c in rows[0] if not c.startswith("squat_")]
    with open(d / "progress.csv", "w", newline="") as f:
        w = csv.DictWriter(f, old_columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    # resume: same expid continues the iteration count and the CSV
    assert train.main(["tiny_a", "cpu", "train.max_iterations=4"]) == 0
    assert max(checkpoints(d)) == 3
    rows = progress_rows(d)
    assert [r["iteration"] for r in rows] == ["0", "1", "2", "3"]
    assert list(rows[0]) == old_columns and all(None not in r and float(r["elapsed_s"]) >= 0 for r in rows)
    # a fresh start with a mistyped override is refused before the run is deleted
    assert train.main(["tiny_a", "cpu", "env.no_such_key=1", "--fresh"]) == 2
    assert max(checkpoints(d)) == 3
    steps = [int(r["env_steps"]) for r in rows]
    assert steps == [steps[0] * (k + 1) for k in range(4)], steps  # the resumed curve goes on counting env steps
    rc = evaluation.main(["tiny_a", "--suite", str(tiny_suite), "--seeds", "2", "--threads", "1", "--trace"])
    assert rc in (0, 1)
    report = d / "eval" / "3" / "tiny" / "report.json"  # another suite than the default two: its own folder
    assert report.is_file() and (report.parent / "report.md").is_file()
    assert not (d / "eval" / "3" / "report.json").exists()
    import json

    r = json.loads(report.read_text())
    with open(report.parent / "traces" / "tiny" / "step_seed1.csv") as f:  # a row per tick, with the planner's side
        trace = list(csv.DictReader(f))
    assert len(trace) == round(float(trace[-1]["t"]) / 0.02) and trace[0]["primitive"] == "approach"
    assert trace[0]["u_x"] == "1" and np.isfinite(float(trace[0]["past_goal_m"])) and trace[0]["past_goal_rad"] == "nan"
    assert float(trace[0]["past_goal_m"]) < 0 and np.isfinite(float(trace[-1]["goal_error_x"]))  # short of the goal at the start
    assert {row["primitive"] for row in trace} <= {"approach", "stabilize"}
    assert set(r["suites"]["tiny"]["scenarios"]) == {"stand", "step"}
    assert len(r["suites"]["tiny"]["scenarios"]["stand"]["per_seed"]) == 2
    runs = sum(row["seeds_passed"] for row in r["suites"]["tiny"]["scenarios"].values())
    assert f"2 seeds; {runs}/4 runs pass" in (report.parent / "report.md").read_text()
    actor = evaluation.load_target("tiny_a", None)[0]
    held = probe.run_probe(actor, actor.cfg, hold_s=2.0, threads=1)
    assert set(held) == {"stand", "forward", "backward", "left", "right", "turn_left", "turn_right", "squat"}
    assert all(np.isfinite(list(v.values())).all() for v in held.values())
    assert all(v["roll_range_deg"] >= 0 and v["torso_ang_speed_rms"] >= 0 for v in held.values())
    bend = np.isin(np.arange(actor.schema.meta["num_actions"]), probe.KNEES) * 0.2  # the knees alone: 0.2, the rest 0
    constant = SimpleNamespace(schema=actor.schema, obs_groups=actor.obs_groups, reset=lambda done: None,
                               act=lambda obs: np.tile(bend, (len(obs["policy"]), 1)))
    knee = 0.2 * actor.cfg["env"]["action_scale"]
    bent = probe.run_probe(constant, actor.cfg, hold_s=2.0, threads=1)
    read = np.array([v["knee_offset"] for v in bent.values()])
    assert np.isclose(read, knee).sum() >= 1  # averaged over all legs it would read a sixth of that
    assert all(np.isclose(r, knee) or (v["fell"] and r == 0.0) for r, v in zip(read, bent.values()))
    tilt = np.radians(10.0)  # the left side 10 degrees up, then level
    rolled = SimpleNamespace(projected_gravity=np.array([[0.0, -np.sin(tilt), -np.cos(tilt)], [0.0, 0.0, -1.0]]))
    assert np.allclose(probe.pelvis_roll_deg(rolled), [10.0, 0.0])
    assert probe.main(["tiny_a", "--hold", "1.0"]) == 2  # shorter than the reference ramp: refused
    # an ablation: the policy blind to a term writes its own report; an unknown term is named
    assert evaluation.main(["tiny_a", "--suite", str(tiny_suite), "--seeds", "1", "--threads", "1", "--blind", "heading_error"]) in (0, 1)
    assert (d / "eval" / "3" / "tiny" / "blind-heading_error" / "report.json").is_file()
    state = SimpleNamespace(heading_error=np.array([0.3, -0.2]))
    with evaluation.blinded(["heading_error"]):
        assert O.TERMS["heading_error"][0](state).shape == O.heading_error(state).shape
        assert not O.TERMS["heading_error"][0](state).any()
    assert O.TERMS["heading_error"][0] is O.heading_error  # the term reads the state again afterwards
    assert evaluation.main(["tiny_a", "--suite", str(tiny_suite), "--blind", "nonsense"]) == 2
    # two suites of one name would be one entry of the report: refused, naming the files
    capsys.readouterr()
    assert evaluation.main(["tiny_a", "--suite", str(tiny_suite), "--suite", str(tiny_suite)]) == 2
    assert f"suites {tiny_suite}, {tiny_suite} share the name 'tiny'" in capsys.readouterr().err
    # checkpoint averaging (an offline experiment): the mean of two checkpoints, in a run folder of its own
    shutil.rmtree(run_dir("tiny_a_mean"), ignore_errors=True)
    assert average.main(["tiny_a", "tiny_a_mean", "9", "2", "3"]) == 0
    mean, two, three = (load_checkpoint(checkpoints(run_dir(e))[i]) for e, i in (("tiny_a_mean", 9), ("tiny_a", 2), ("tiny_a", 3)))
    for name, w in mean["actor_state_dict"].items():
        expect = (two["actor_state_dict"][name] + three["actor_state_dict"][name]) / 2 if w.is_floating_point() else three["actor_state_dict"][name]
        torch.testing.assert_close(w, expect)
    assert mean["iter"] == 9 and evaluation.load_target("tiny_a_mean", 9)[0].iteration == 9
    assert average.main(["tiny_a", "tiny_a", "9", "2", "3"]) == 2 and average.main(["tiny_a", "x", "9", "77"]) == 2
    other = run_dir("tiny_other")  # another run's folder: its config is left alone
    other.mkdir(exist_ok=True)
    (other / "config.yaml").write_text("env: {num_envs: 3}\n")
    assert average.main(["tiny_a", "tiny_other", "9", "2", "3"]) == 2
    assert (other / "config.yaml").read_text() == "env: {num_envs: 3}\n" and not checkpoints(other)


def test_sigkill_mid_run_loses_at_most_one_save_interval():
    env = dict(os.environ, TWIST_LMO_LOGS=str(LOGS_DIR))
    cmd = [sys.executable, "-m", "twist_lmo.train", "tiny_kill", "cpu", *TINY, "train.max_iterations=1000", "--fresh"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    d = run_dir("tiny_kill")
    deadline = time.time() + 120
    while time.time() < deadline and not (d.exists() and len(checkpoints(d)) >= 3):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    saved = checkpoints(d)
    last = max(saved)
    for p in saved.values():  # every checkpoint on disk is complete (atomic writes)
        load_checkpoint(p)
    assert train.main(["tiny_kill", "cpu", f"train.max_iterations={last + 3}"]) == 0
    assert not list(d.glob(".model_*.tmp"))  # a save cut short by the kill leaves only a temp file, removed on resume
    assert max(checkpoints(d)) == last + 2  # resumed at last + 1, no iteration lost beyond the save interval
    iters = [int(r["iteration"]) for r in progress_rows(d)]
    assert iters[-2:] == [last + 1, last + 2]


def test_bad_expid_missing_run_and_corrupt_checkpoint(capsys):
    assert train.main(["../evil", "cpu", *TINY]) == 2
    assert "invalid experiment id" in capsys.readouterr().err
    assert evaluation.main(["never_trained"]) == 2
    assert "no run 'never_trained'" in capsys.readouterr().err
    assert train.main(["tiny_c", "cpu", *TINY, "train.max_iterations=1", "--fresh"]) == 0
    d = run_dir("tiny_c")
    (d / "model_0.pt").write_bytes(b"not a checkpoint")
    assert evaluation.main(["tiny_c", "--checkpoint", "0"]) == 2
    assert "corrupt" in capsys.readouterr().err
    with pytest.raises(RunError, match="no checkpoint 7"):
        from twist_lmo.runs import checkpoint_path

        checkpoint_path(d, 7)


def test_cuda_device_is_refused_clearly_without_a_gpu(capsys):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    assert train.main(["tiny_d", "cuda:0", *TINY]) == 2
    assert "no CUDA GPU" in capsys.readouterr().err


def test_symmetry_with_a_recurrent_actor_is_refused_before_anything_is_written(refused_before_writing):
    err = refused_before_writing("tiny_rnn", *TINY, "train.runner.actor.class_name=RNNModel")
    assert "symmetry_cfg (left-right augmentation, on by default) does not support the recurrent actor" in err


def test_kl_anneal_lowers_ppos_target_kl_over_the_end_of_the_run():
    anneal = {"from": 0.5, "desired_kl": 0.002}
    assert annealed_desired_kl(0.01, None, 1.0) == 0.01
    assert [annealed_desired_kl(0.01, anneal, p) for p in (0.25, 0.5)] == [0.01, 0.01]
    assert annealed_desired_kl(0.01, anneal, 0.75) == pytest.approx(0.006)
    assert annealed_desired_kl(0.01, anneal, 1.0) == pytest.approx(0.002)
    # in a run without a clock limit the progress is the iterations' share: 4 iterations, the anneal from half-way
    cfg = load_config("teacher", [*TINY, "train.max_iterations=4", "train.max_minutes=0",
                                        "train.kl_anneal={from: 0.5, desired_kl: 0.002}"])
    runner, _ = train.build_runner(cfg, "tiny_kl", "cpu")
    seen = []
    runner.iteration_callbacks.append(lambda r, it, *_: seen.append(r.alg.desired_kl))
    runner.learn_until_done(4)
    assert seen == pytest.approx([0.01, 0.01, 0.006, 0.002])


@pytest.mark.parametrize("override, message", [
    ("train.kl_anneal={from: 1.0, desired_kl: 0.002}", "'train.kl_anneal.from' must be a share of the run in [0, 1)"),
    ("train.kl_anneal={from: 0.8}", "'train.kl_anneal' must be null or {from, desired_kl}"),
    ("train.kl_anneal.desired_kl=0", "'train.kl_anneal' must be null or {from, desired_kl}"),
    ("train.kl_anneal={from: 0.8, desired_kl: 0}", "config key 'train.kl_anneal.desired_kl' must be > 0, got 0"),
])
def test_a_bad_kl_anneal_is_refused_naming_the_key_before_anything_is_written(override, message, refused_before_writing):
    assert message in refused_before_writing("tiny_kl_bad", *TINY, override)


def test_kl_anneal_needs_the_adaptive_schedule(refused_before_writing):
    err = refused_before_writing("tiny_kl_fixed", *TINY, "train.runner.algorithm.schedule=fixed",
                                 "train.kl_anneal={from: 0.8, desired_kl: 0.002}")
    assert "needs PPO's adaptive learning-rate schedule" in err


def test_a_report_of_more_than_three_seeds_also_states_the_verdict_of_its_first_three():
    def row(by_seed):
        return {"passed": all(by_seed), "seeds_passed": sum(by_seed), "passed_by_seed": by_seed, "failures": [], "thresholds": {},
                "worst": dict.fromkeys(evaluation.SHOWN, 0.0)}

    report = {"seeds": 5, "suites": {"s": {"passed": False, "scenarios": {"a": row([True, False, True, True, True]),
                                                                          "b": row([True, True, True, False, False])}}}}
    assert "(FAIL, 5 seeds; 7/10 runs pass; seeds 0–2: 5/6)" in evaluation.format_report(report)
    for r in report["suites"]["s"]["scenarios"].values():  # a report written before the per-seed verdicts were kept
        del r["passed_by_seed"]
    assert "(FAIL, 5 seeds; 7/10 runs pass)" in evaluation.format_report(report)
    three = {"seeds": 3, "suites": {"s": {"passed": True, "scenarios": {"a": row([True] * 3)}}}}
    assert "(PASS, 3 seeds; 3/3 runs pass)" in evaluation.format_report(three)
