"""Checkpoint selection: a run ends by choosing among its last checkpoints on validation seeds, and the evaluation,
the export's loader and a student take the choice when no checkpoint is named."""

import json

import pytest

from twist_lmo import eval as evaluation
from twist_lmo import selection, student, train
from twist_lmo.config import load_config
from twist_lmo.env import command_spec
from twist_lmo.policy import load_actor
from twist_lmo.runs import RunError, checkpoints, run_dir
from twist_lmo.suite import load_suite
from tiny_runs import TINY_TEACHER


def tiny_select(suite):
    """The last two checkpoints on one validation seed of ``suite``, no time reserved."""
    return f"train.select={{checkpoints: 2, seeds: 1, suite: {suite}, reserve_minutes: 0}}"


def test_the_most_passes_win_and_of_equals_the_later_checkpoint():
    assert selection.best_checkpoint({100: 60, 120: 66, 140: 63}) == 120
    assert selection.best_checkpoint({100: 64, 120: 61, 140: 64}) == 140


def test_the_selection_reserve_comes_out_of_the_wall_clock():
    select = {"checkpoints": 6, "seeds": 10, "suite": "cfg/suites/lmo_basic.yaml", "reserve_minutes": 2.0}
    assert selection.training_minutes({"max_minutes": 60, "select": select}) == 58.0
    assert selection.training_minutes({"max_minutes": 60, "select": None}) == 60
    assert selection.training_minutes({"max_minutes": 60}) == 60  # a run saved before session 26
    assert selection.training_minutes({"max_minutes": None, "select": select}) is None  # bounded by iterations
    assert selection.describe_budget({"max_minutes": 60, "select": select}) == "60 min (58 training, 2 checkpoint selection)"
    assert selection.describe_budget({"max_minutes": 30, "select": None}) == "30 min"
    assert selection.training_minutes({"max_minutes": "1e-6", "select": None}) == 1e-6  # YAML reads 1e-6 as a string


def test_a_later_seed_range_runs_the_same_runs_as_a_longer_evaluation(tiny_suite):
    """Validation seeds are seeds an evaluation does not use: seed k is the same run whatever the range's start."""
    assert train.main(["tiny_seeds", "cpu", *TINY_TEACHER, "train.max_iterations=1", "--fresh"]) == 0
    actor = load_actor("tiny_seeds")
    suite = load_suite(tiny_suite, command_spec(actor.cfg))
    first = evaluation.run_suites(actor, actor.cfg, [suite], seeds=2, threads=1)  # seeds 0, 1
    later = evaluation.run_suites(actor, actor.cfg, [suite], seeds=2, threads=1, first_seed=1)  # seeds 1, 2
    for name in ("stand", "step"):  # batches of one size: a batch of another size changes the policy's last digits,
        (_, in_first), (in_later, _) = (r["suites"]["tiny"]["scenarios"][name]["per_seed"] for r in (first, later))
        assert in_later == in_first  # which this one-iteration policy's stand grew into millimetres (session 37)
    assert later["first_seed"] == 1 and "2 seeds; " in evaluation.format_report(later) and "seeds 1–2" in evaluation.format_report(later)
    # the command line's --first-seed: the same runs, in a folder of their own beside the seeds-0 report
    argv = ["tiny_seeds", "--suite", str(tiny_suite), "--seeds", "2", "--threads", "1"]
    assert evaluation.main([*argv, "--first-seed", "1"]) in (0, 1)
    folder = actor.run_dir / "eval" / str(actor.iteration) / "tiny" / "seeds1-2"
    rerun = json.loads((folder / "report.json").read_text())
    for name in ("stand", "step"):
        cli, direct = (r["suites"]["tiny"]["scenarios"][name]["per_seed"] for r in (rerun, later))
        assert cli == direct
    assert rerun["first_seed"] == 1 and evaluation.main([*argv, "--first-seed", "-1"]) == 2


def test_a_run_ends_with_its_selection_which_eval_and_students_take(tiny_suite, capsys):
    args = ["tiny_sel", "cpu", *TINY_TEACHER, "train.runner.save_interval=1", tiny_select(tiny_suite)]
    assert train.main([*args, "train.max_iterations=3", "--fresh"]) == 0
    d = run_dir("tiny_sel")
    record = json.loads((d / "selected.json").read_text())
    assert set(record["passed"]) == {"1", "2"} and record["first_seed"] == selection.VALIDATION_FIRST_SEED
    assert record["iteration"] == selection.best_checkpoint({int(k): v for k, v in record["passed"].items()})
    assert "selected tiny_sel checkpoint" in capsys.readouterr().out
    assert load_actor("tiny_sel").iteration == record["iteration"]
    assert load_actor("tiny_sel", 0).iteration == 0  # a named checkpoint is still that one
    label = evaluation.load_target("tiny_sel", None)[2]
    assert label.endswith(f"model_{record['iteration']}.pt (the run's selected checkpoint)")
    assert student.teacher_ref("tiny_sel", None)["iteration"] == record["iteration"]
    # a resumed run trains on past its selection: it is voided at the start and made again at the end
    (d / "selected.json").write_text(json.dumps({**record, "iteration": 0}))
    assert train.main(["tiny_sel", "cpu", "train.max_iterations=4"]) == 0
    assert "the earlier checkpoint selection is void" in capsys.readouterr().out
    assert set(json.loads((d / "selected.json").read_text())["passed"]) == {"2", "3"}
    # a selection naming a checkpoint the run lacks, or a broken file, is an error naming the file
    (d / "selected.json").write_text(json.dumps({"iteration": 77}))
    with pytest.raises(RunError, match=r"selected.json selects checkpoint 77, which .* does not hold"):
        load_actor("tiny_sel")
    (d / "selected.json").write_text("{")
    with pytest.raises(RunError, match="selected.json is not a checkpoint selection"):
        student.teacher_ref("tiny_sel", None)
    # the command for a finished run
    assert selection.main(["tiny_sel", "--checkpoints", "1"]) == 0
    again = json.loads((d / "selected.json").read_text())
    assert set(again["passed"]) == {"3"} and again["iteration"] == max(checkpoints(d)) == 3


@pytest.mark.parametrize("override, message", [
    ("train.select={checkpoints: 0, seeds: 1, suite: x, reserve_minutes: 0}", "'train.select.checkpoints' must be an integer >= 1, got 0"),
    ("train.select=last", "'train.select' must be null or {checkpoints, reserve_minutes, seeds, suite}, got 'last'"),
    ("train.select.reserve_minutes=-1", "'train.select.reserve_minutes' must be >= 0, got -1"),
    ("train.max_minutes=1.5", "'train.max_minutes' (1.5) leaves no training time after train.select.reserve_minutes (2.0)"),
])
def test_a_bad_selection_is_refused_naming_the_key_before_anything_is_written(override, message, refused_before_writing):
    base = [o for o in TINY_TEACHER if o != "train.select=null"]
    assert message in refused_before_writing("tiny_sel_bad", *base, override)


def test_the_default_config_selects_on_lmo_basic():
    select = selection.require_select(load_config("teacher")["train"]["select"])
    assert select["suite"] == "cfg/suites/lmo_basic.yaml" and select["checkpoints"] >= 2 and select["reserve_minutes"] > 0
