"""Checkpoint selection: a run ends by comparing its last checkpoints on validation seeds and hands on the best.

``python -m twist_lmo.selection <expid> [--checkpoints K] [--seeds N] [--suite PATH]`` does it for a finished run
(the stages do it themselves when ``train.select`` is set).

A run's last checkpoints differ by more than the evaluation seeds do: t43's last six passed 56-66 of 70 lmo_basic
runs on seeds 0-9, and on seeds 10-19 they passed 59-66 in nearly the same order (docs/teacher.md, session 26). The
checkpoint the wall clock happens to stop at is one draw from that spread. So each of the last
``train.select.checkpoints`` saved checkpoints runs the suite on seeds that no evaluation uses (VALIDATION_FIRST_SEED
on: an evaluation's seeds are 0..K-1), the one passing most runs wins (ties: the later one), and ``selected.json``
records it with every checkpoint's count. The evaluation, the export and a student take it when no checkpoint is
named. Its time is reserved out of ``train.max_minutes``, so a 60-minute run still ends within 60 minutes.
"""

from __future__ import annotations

import argparse
import sys
import time

from twist_lmo.config import ConfigError, load_config
from twist_lmo.env import command_spec
from twist_lmo.eval import run_suites, runs_passed, seed_span
from twist_lmo.policy import load_actor
from twist_lmo.runs import SELECTION_FILE, RunError, checkpoints, existing_run, load_run_config, write_selection
from twist_lmo.suite import SuiteError, load_suite

VALIDATION_FIRST_SEED = 1000
SELECT_KEYS = {"checkpoints", "seeds", "suite", "reserve_minutes"}


def require_select(select) -> dict | None:
    """``train.select``: null, or {checkpoints: >= 1, seeds: >= 1, suite: path, reserve_minutes: >= 0}."""
    if select is None:
        return None
    if not (isinstance(select, dict) and set(select) == SELECT_KEYS):
        raise ConfigError(f"config key 'train.select' must be null or {{{', '.join(sorted(SELECT_KEYS))}}}, got {select!r}")
    for key in ("checkpoints", "seeds"):
        if not isinstance(select[key], int) or select[key] < 1:
            raise ConfigError(f"config key 'train.select.{key}' must be an integer >= 1, got {select[key]!r}")
    reserve = select["reserve_minutes"]
    if not isinstance(reserve, (int, float)) or reserve < 0:
        raise ConfigError(f"config key 'train.select.reserve_minutes' must be >= 0, got {reserve!r}")
    return dict(select)


def training_minutes(train_cfg: dict) -> float | None:
    """The wall clock the training loop may use: ``train.max_minutes`` less the selection's reserve."""
    limit, select = train_cfg["max_minutes"], require_select(train_cfg.get("select"))  # runs saved before session 26 lack it
    if not limit:
        return limit
    try:
        limit = float(limit)  # a command line's 1e-6 is YAML's string
    except (TypeError, ValueError):
        raise ConfigError(f"config key 'train.max_minutes' must be a number of minutes or null, got {limit!r}") from None
    if not select or limit <= 0:
        return limit
    left = limit - float(select["reserve_minutes"])
    if left <= 0:
        raise ConfigError(f"config key 'train.max_minutes' ({limit}) leaves no training time after "
                          f"train.select.reserve_minutes ({select['reserve_minutes']})")
    return left


def describe_budget(train_cfg: dict) -> str:
    """The wall clock for the console: ``60 min (58 training, 2 checkpoint selection)``."""
    training = training_minutes(train_cfg)
    limit = float(train_cfg["max_minutes"] or 0)
    if not limit:
        return "no time limit"
    return f"{limit:g} min" if training == limit else f"{limit:g} min ({training:g} training, {limit - training:g} checkpoint selection)"


def best_checkpoint(passed: dict[int, int]) -> int:
    """The iteration passing most validation runs; of equals, the latest."""
    return max(passed, key=lambda it: (passed[it], it))


def select_checkpoint(expid: str, select: dict, device: str = "cpu", threads: int | None = None) -> dict:
    """Validate the run's last ``select['checkpoints']`` checkpoints, write selected.json, return its record."""
    d = existing_run(expid)
    iterations = list(checkpoints(d))[-select["checkpoints"]:]
    if not iterations:
        raise RunError(f"run {expid} has no checkpoint to select from (no model_<iter>.pt in {d})")
    cfg = load_run_config(d)
    suite = load_suite(select["suite"], command_spec(cfg))
    t0 = time.time()
    passed = {}
    for it in iterations:
        actor = load_actor(d, it, device)
        report = run_suites(actor, actor.cfg, [suite], select["seeds"], threads, first_seed=VALIDATION_FIRST_SEED)
        passed[it] = runs_passed(report["suites"][suite.name]["scenarios"])
        print(f"selection {expid}: checkpoint {it} passes {passed[it]}/{len(suite.scenarios) * select['seeds']} "
              f"{suite.name} runs on validation seeds {seed_span(VALIDATION_FIRST_SEED, select['seeds'])}", flush=True)
    best = best_checkpoint(passed)
    record = {"iteration": best, "checkpoint": f"model_{best}.pt", "suite": str(suite.path), "seeds": select["seeds"],
              "first_seed": VALIDATION_FIRST_SEED, "runs": len(suite.scenarios) * select["seeds"],
              "passed": {str(it): n for it, n in passed.items()}, "wall_s": round(time.time() - t0, 1)}
    write_selection(d, record)
    print(f"selected {expid} checkpoint {best} ({passed[best]}/{record['runs']}; the latest, {iterations[-1]}, "
          f"{passed[iterations[-1]]}) in {record['wall_s']:.0f} s: {d / SELECTION_FILE}", flush=True)
    return record


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.selection", description=__doc__.splitlines()[0])
    p.add_argument("expid")
    p.add_argument("--checkpoints", type=int, default=None, help="how many of the last checkpoints (default: the run's train.select, else cfg/teacher.yaml's)")
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--suite", default=None)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args(argv)
    try:
        saved = load_run_config(existing_run(args.expid))["train"].get("select") or load_config("teacher")["train"]["select"]
        given = {"checkpoints": args.checkpoints, "seeds": args.seeds, "suite": args.suite}
        select = require_select({**saved, **{k: v for k, v in given.items() if v is not None}})
        select_checkpoint(args.expid, select, threads=args.threads)
    except (ConfigError, RunError, SuiteError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
