"""Suite evaluation, in process (no Redis): ``python -m twist_lmo.eval <expid | exported-dir> [--checkpoint N]
[--suite PATH ...] [--seeds K]``.

Every scenario × seed runs as one env of a single batched LmoEnv (nominal physics, no training randomization,
observation noise as in training), driven by a ScenarioPlayer. Writes ``<run>/eval/<iter>/report.{json,md}``
(other suites than the default two: ``<run>/eval/<iter>/<suite names joined by +>/``),
prints the pass/fail table, exits 1 when any scenario fails (2 on bad input).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import io
import json
import sys
import time
import zlib
from pathlib import Path

import numpy as np

from twist_lmo.config import PROJECT_ROOT, ConfigError
from twist_lmo.curriculum import MAX_LEVEL, fixed_curriculum
from twist_lmo.env import LmoEnv, command_spec
from twist_lmo.mdp import observations as obs_terms
from twist_lmo.policy import TrainedActor, load_actor
from twist_lmo.runs import RunError, selected_iteration, write_text
from twist_lmo.scenario import SAMPLE_COLUMNS, RobotSample, ScenarioPlayer
from twist_lmo.suite import DEFAULT_SUITES, METRICS, PUSH_BODIES, Suite, SuiteError, load_suite, require_distinct_names


def evaluation_config(cfg: dict, num_envs: int, episode_s: float) -> dict:
    """The training config with no assist, and the randomization, pushes and random upper-body motion switched off."""
    c = copy.deepcopy(cfg)
    e = c["env"]
    e["num_envs"] = num_envs
    e["episode_length_s"] = float(episode_s)
    e["curriculum"] = fixed_curriculum(MAX_LEVEL)  # no assist (the disturbances are off below)
    e["push"]["enabled"] = False
    e["commands"]["sampler"].update(speed_scale=[1.0, 1.0], final_speed_scale=None)  # cruise speeds, as deployed
    for term in e["randomization"].values():
        term["enabled"] = False
    e["upper_body"]["clip_p"] = 0.0
    e["upper_body"]["amplitude"] = [0.0, 0.0]
    return c


def run_suites(policy, cfg: dict, suites: list[Suite], seeds: int = 3, threads: int | None = None, trace_dir: Path | None = None,
               first_seed: int = 0) -> dict:
    """Run every scenario of every suite for ``seeds`` seeds (from ``first_seed`` on) at once; returns the report
    dict. With ``trace_dir`` each run's ticks are also written to ``<trace_dir>/<suite>/<scenario>_seed<k>.csv``
    (write_traces). Suites are told apart by name (the report's keys, the runs' noise), so names must differ."""
    require_distinct_names(suites)
    jobs = [(s, sc, k) for s in suites for sc in s.scenarios for k in range(first_seed, first_seed + seeds)]
    horizon = max(sc.max_duration_s for _, sc, _ in jobs) + 2.0
    # each run's noise is seeded by its suite, scenario and seed: the same in any mix of suites (``--suite`` alone)
    row_seeds = [zlib.crc32(f"{su.name}/{sc.name}/{k}".encode()) for su, sc, k in jobs]
    env = LmoEnv(evaluation_config(cfg, len(jobs), horizon), seed=1000, threads=threads, row_seeds=row_seeds)
    schema_groups = policy.obs_groups
    env.schema.check_compatible(policy.schema, schema_groups, what="policy")
    obs = env.reset()
    s = env.state
    players = [ScenarioPlayer(sc, env.command_spec, s.base_pos[i, :2], float(s.yaw[i]), seed=k) for i, (_, sc, k) in enumerate(jobs)]
    ids = np.arange(len(jobs))
    stand = np.array([0.0, 0.0, 0.0, env.command_spec.stand_height])
    push_bodies = push_rows(env, [sc for _, sc, _ in jobs])
    policy.reset(np.ones(len(jobs), bool))
    t0 = time.time()
    while not all(p.done for p in players):
        ticks = [p.command() if not p.done else None for p in players]
        u = np.stack([t.u if t else stand for t in ticks])
        env.commands.set_external(ids, u)
        ub = np.stack([t.upper_body if (t and t.upper_body is not None) else np.zeros(11) for t in ticks])
        env.upper_body.set_external(ids, ub)
        env.set_payload(ids, np.array([t.payload if t else (0.0, 0.0, 0.0) for t in ticks]))
        wrench = np.stack([t.wrench if t else np.zeros(6) for t in ticks])
        for body, rows in push_bodies.items():  # each row's push on its scenario's body, zero on the other
            env.set_wrench(ids, body, wrench * rows[:, None])
        obs, _, dones, extras = env.step(policy.act(obs))
        policy.reset(dones)
        fell = dones & ~extras["time_outs"]
        s, terminal = env.state, extras.get("terminal_state")
        for i, p in enumerate(players):
            if not p.done:
                p.observe(robot_sample(terminal if dones[i] and terminal is not None else s, i, bool(fell[i])))
    if trace_dir is not None:
        write_traces(trace_dir, players, jobs)
    report: dict = {"seeds": seeds, "first_seed": first_seed, "wall_s": round(time.time() - t0, 2), "suites": {}}
    for suite in suites:
        rows = {}
        for sc in suite.scenarios:
            results = [(p, p.metrics()) for p, (su, sc2, _) in zip(players, jobs) if su is suite and sc2 is sc]
            verdicts = [p.passed(m) for p, m in results]
            rows[sc.name] = {
                "passed": all(v[0] for v in verdicts),
                "seeds_passed": sum(v[0] for v in verdicts),
                "passed_by_seed": [v[0] for v in verdicts],
                "failures": sorted({f for v in verdicts for f in v[1]}),
                "thresholds": sc.thresholds,
                "mean": {k: float(np.mean([m[k] for _, m in results])) for k in METRICS},
                "worst": {k: float(np.max([m[k] for _, m in results])) for k in METRICS},
                "per_seed": [m for _, m in results],
            }
        report["suites"][suite.name] = {"path": str(suite.path), "scenarios": rows, "passed": all(r["passed"] for r in rows.values())}
    report["passed"] = all(s["passed"] for s in report["suites"].values())
    return report


def push_rows(env: LmoEnv, scenarios: list) -> dict[int, np.ndarray]:
    """Body id -> which rows' pushes land on it (the scenario's ``pushes.body``): the torso's always, for the wrench
    it carries by default, the pelvis's only where a scenario pushes there."""
    at = np.array([sc.push_body for sc in scenarios])
    return {env.robot.model.body(b).id: at == b for b in PUSH_BODIES if b == PUSH_BODIES[0] or np.any(at == b)}


def write_traces(trace_dir: Path, players: list[ScenarioPlayer], jobs: list) -> None:
    """One CSV per run: a row per tick, SAMPLE_COLUMNS and the primitive (docs/suites.md "Traces")."""
    for p, (suite, sc, k) in zip(players, jobs):
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([*SAMPLE_COLUMNS, "primitive"])
        w.writerows((*(f"{v:.6g}" for v in row[:-1]), row[-1]) for row in p.trace_rows())
        (trace_dir / suite.name).mkdir(parents=True, exist_ok=True)
        write_text(trace_dir / suite.name / f"{sc.name}_seed{k}.csv", buf.getvalue())


def robot_sample(s, i: int, fell: bool) -> RobotSample:
    return RobotSample(
        xy=s.base_pos[i, :2].copy(),
        yaw=float(s.yaw[i]),
        planar_speed=float(np.hypot(*s.base_lin_vel[i, :2])),
        yaw_rate=float(s.base_ang_vel[i, 2]),
        height=float(s.base_pos[i, 2]),
        com_xy=s.com[i, :2].copy(),
        torso_ang_vel=s.torso_ang_vel[i].copy(),
        touchdowns=int(s.touchdown[i].sum()),
        fell=fell,
        odometry_xy=s.odometry_xy[i].copy(),
        goal_error=s.position_error[i].copy(),
    )


SHOWN = ("position_error_m", "position_error_forward_m", "position_error_left_m", "heading_error_rad", "overshoot_m", "extra_touchdowns", "settle_time_s", "height_error_m", "com_sway_rms_m", "torso_ang_vel_rms",
         "odometry_drift_m")


# The issues judge a policy on 3 evaluation seeds. Each run is seeded by its suite, scenario and seed index, not by
# its place in the batch, so a larger evaluation's first VERDICT_SEEDS seeds are those runs, and its report says so.
VERDICT_SEEDS = 3


def runs_passed(scenarios: dict, seeds: int | None = None) -> int:
    """How many scenario x seed runs of a suite's report rows passed (of the first ``seeds`` seeds if given)."""
    if seeds is None:
        return sum(r["seeds_passed"] for r in scenarios.values())
    return sum(sum(r["passed_by_seed"][:seeds]) for r in scenarios.values())


def seed_span(first_seed: int, seeds: int, dash: str = "-") -> str:
    """'1000-1009': the seeds an evaluation of ``seeds`` seeds from ``first_seed`` runs."""
    return f"{first_seed}{dash}{first_seed + seeds - 1}"


def format_report(report: dict) -> str:
    lines = []
    for name, suite in report["suites"].items():
        rows = suite["scenarios"]
        runs, total = runs_passed(rows), len(rows) * report["seeds"]
        # sim2sim's reports and older ones lack first_seed (their seeds start at 0) and passed_by_seed
        seed_note, offset = "", report.get("first_seed", 0)
        if offset:
            seed_note = f"; seeds {seed_span(offset, report['seeds'], '–')}"
        elif report["seeds"] > VERDICT_SEEDS and all("passed_by_seed" in r for r in rows.values()):
            seed_note = f"; seeds {seed_span(0, VERDICT_SEEDS, '–')}: {runs_passed(rows, VERDICT_SEEDS)}/{len(rows) * VERDICT_SEEDS}"
        lines.append(f"### {name} ({'PASS' if suite['passed'] else 'FAIL'}, {report['seeds']} seeds; {runs}/{total} runs pass{seed_note})\n")
        lines.append("| scenario | result | seeds | " + " | ".join(SHOWN) + " | failures |")
        lines.append("|---|---|---|" + "---|" * len(SHOWN) + "---|")
        for sc, r in rows.items():
            cells = []
            for k in SHOWN:
                v = r["worst"][k]
                lim = r["thresholds"].get(k)
                cells.append(("—" if np.isnan(v) else f"{v:.3f}") + (f" (≤{lim:g})" if lim is not None else ""))
            lines.append(
                f"| {sc} | {'pass' if r['passed'] else 'FAIL'} | {r['seeds_passed']}/{report['seeds']} | "
                + " | ".join(cells)
                + f" | {'; '.join(r['failures'])} |"
            )
        lines.append("")
    lines.append("Worst value over seeds; thresholds in parentheses. Metrics: docs/suites.md.")
    return "\n".join(lines)


def write_report(report: dict, out_dir: Path, header: str = "") -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text(out_dir / "report.json", json.dumps(report, indent=1))
    write_text(out_dir / "report.md", (header + "\n\n" if header else "") + format_report(report) + "\n")


def count_passes(report: dict) -> dict[str, tuple[int, int]]:
    return {n: (sum(r["passed"] for r in s["scenarios"].values()), len(s["scenarios"])) for n, s in report["suites"].items()}


def periodic_evaluation(cfg: dict, expid: str, device: str):
    """An iteration callback for training: evaluate the live actor on the configured suite, log the passes."""
    suites = [load_suite(cfg["train"]["eval_suite"], command_spec(cfg))]
    seeds = int(cfg["train"]["eval_seeds"])

    def evaluate(runner, it: int) -> None:
        d = Path(runner.logger.log_dir)
        actor = TrainedActor(runner.alg.actor, cfg, runner.env.env.schema, it, d, None, device)
        runner.alg.eval_mode()
        try:
            report = run_suites(actor, cfg, suites, seeds)
        finally:
            runner.alg.train_mode()
        write_report(report, d / "eval" / str(it), f"# {expid} iteration {it} (during training)")
        passes = count_passes(report)
        elapsed = runner.clock()[0]
        hist = d / "eval" / "history.csv"
        new = not hist.exists()
        with open(hist, "a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(["iteration", "elapsed_min", "suite", "passed", "total"])
            for name, (ok, total) in passes.items():
                w.writerow([it, round(elapsed / 60, 2), name, ok, total])
        print(f"eval it {it}: " + ", ".join(f"{n} {ok}/{tot}" for n, (ok, tot) in passes.items()), flush=True)

    return evaluate


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.eval", description=__doc__.splitlines()[0])
    p.add_argument("target", help="experiment id, run folder, or exported directory")
    p.add_argument("--checkpoint", type=int, default=None)
    p.add_argument("--suite", action="append", default=None, help=f"suite YAML (repeatable; default {', '.join(DEFAULT_SUITES)})")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=0,
                   help="seeds from this one on (a checkpoint selection's are 1000.., selection.VALIDATION_FIRST_SEED)")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--blind", action="append", default=[], metavar="TERM",
                   help="observation term the policy reads as zeros (repeatable): how much do its results rest on it?")
    p.add_argument("--trace", action="store_true", help="also write each run's ticks to <report folder>/traces/<suite>/<scenario>_seed<k>.csv")
    args = p.parse_args(argv)
    try:
        if args.seeds < 1 or args.first_seed < 0:
            raise ConfigError(f"--seeds must be >= 1 and --first-seed >= 0, got {args.seeds} and {args.first_seed}")
        policy, out_root, label = load_target(args.target, args.checkpoint)
        cfg = policy.cfg
        spec = command_spec(cfg)
        suites = [load_suite(s, spec) for s in (args.suite or DEFAULT_SUITES)]
        out = out_root / "eval" / str(policy.iteration)
        if [s.path.resolve() for s in suites] != [(PROJECT_ROOT / x).resolve() for x in DEFAULT_SUITES]:
            out = out / "+".join(s.name for s in suites)  # other suites never overwrite the default report
        if args.first_seed:
            out = out / f"seeds{seed_span(args.first_seed, args.seeds)}"  # never over the seeds-0.. report
        if args.blind:
            out = out / ("blind-" + "+".join(args.blind))
            label += f", blind to {', '.join(args.blind)}"
        with blinded(args.blind):
            report = run_suites(policy, cfg, suites, args.seeds, args.threads, out / "traces" if args.trace else None,
                                args.first_seed)
    except (ConfigError, RunError, SuiteError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    write_report(report, out, f"# {label}")
    print(format_report(report))
    print(f"report: {out / 'report.md'}")
    return 0 if report["passed"] else 1


@contextlib.contextmanager
def blinded(terms: list[str]):
    """While open, the named observation terms read as zeros for every env (an ablation of what a policy uses)."""
    unknown = [n for n in terms if n not in obs_terms.TERMS]
    if unknown:
        raise ConfigError(f"--blind: unknown observation terms {unknown}; known: {sorted(obs_terms.TERMS)}")
    saved = {n: obs_terms.TERMS[n] for n in terms}
    try:
        for n, (fn, size) in saved.items():
            obs_terms.TERMS[n] = (lambda s, fn=fn: np.zeros_like(fn(s)), size)
        yield
    finally:
        obs_terms.TERMS.update(saved)


def load_target(target: str, checkpoint: int | None):
    path = Path(target)
    if (path / "policy.json").is_file():
        from twist_lmo.deploy import ExportedPolicyAdapter  # noqa: PLC0415 (export stage is optional here)

        policy = ExportedPolicyAdapter.load(path)
        return policy, path, f"exported policy {path}"
    policy = load_actor(target, checkpoint)
    chosen = " (the run's selected checkpoint)" if checkpoint is None and selected_iteration(policy.run_dir) is not None else ""
    return policy, policy.run_dir, f"{policy.run_dir.name} checkpoint {policy.checkpoint.name}{chosen}"


if __name__ == "__main__":
    sys.exit(main())
