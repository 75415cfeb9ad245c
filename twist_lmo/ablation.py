"""History / architecture / algorithm ablation of the student:
``python -m twist_lmo.ablation <teacher_expid> [--minutes M] [--seeds K] [--variants LIST] [--set key=value ...]``.

Trains one student per variant (``<algo>-<policy>-h<history>``, e.g. ``rlbc-mlp-h5``: student.algo, student.policy,
env.short_history_length) for ``--minutes`` of wall clock each, as ``logs/<prefix>-<variant>/``, then evaluates the
teacher and every student in process on lmo_basic and wbvla_table3 (``--seeds`` seeds) and writes the table to
``docs/student_ablation.md`` (and ``.json``): lmo_basic passes, stop errors, wbvla_table3 errors, CoM sway,
training minutes, inference cost per step. The table is rewritten after every variant, so an interrupted ablation
keeps what it finished; ``--skip-train`` re-evaluates existing runs only.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from twist_lmo import runs
from twist_lmo.config import PROJECT_ROOT, ConfigError
from twist_lmo.env import command_spec
from twist_lmo.eval import run_suites, runs_passed
from twist_lmo.policy import TrainedActor, load_actor
from twist_lmo.runs import RunError, load_checkpoint, write_text
from twist_lmo.suite import DEFAULT_SUITES, SuiteError, load_suite

# History and recurrence around the default student algorithm (DAgger since session 4), then the other two algorithms
# at the default history; until session 22 the history variants were rlbc's.
DEFAULT_VARIANTS = ("dagger-mlp-h0", "dagger-mlp-h5", "dagger-mlp-h25", "dagger-gru-h0", "dagger-lstm-h0", "rlbc-mlp-h5", "distill-mlp-h5")
_VARIANT = re.compile(r"^(rlbc|dagger|distill)-(mlp|gru|lstm)-h(\d+)$")
TABLE3 = ("forward", "lateral", "turn")
SWAY = ("sway_stand", "sway_squat")
GAP_LIMIT = 1.2  # the issue's target: within 20% of the teacher on every wbvla_table3 error


def parse_variant(name: str) -> dict:
    m = _VARIANT.match(name)
    if not m:
        raise ConfigError(f"ablation variant {name!r} is not <rlbc|dagger|distill>-<mlp|gru|lstm>-h<history>, e.g. rlbc-mlp-h5")
    return {"name": name, "algo": m.group(1), "policy": m.group(2), "history": int(m.group(3))}


def variant_overrides(v: dict, minutes: float) -> list[str]:
    return [
        f"student.algo={v['algo']}",
        f"student.policy={v['policy']}",
        f"env.short_history_length={v['history']}",
        f"train.max_minutes={minutes}",
        "train.eval_interval=0",
    ]


def train_variant(expid: str, teacher: str, device: str, overrides: list[str], log_path: Path) -> int:
    """One student run in a child process (its own threads and memory), output to ``log_path``."""
    cmd = [sys.executable, "-m", "twist_lmo.student", expid, teacher, device, *overrides, "--fresh"]
    env = dict(os.environ, TWIST_LMO_LOGS=str(runs.LOGS_DIR))
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w") as f:
        f.write(" ".join(cmd) + "\n")
        f.flush()
        return subprocess.run(cmd, cwd=PROJECT_ROOT, env=env, stdout=f, stderr=subprocess.STDOUT).returncode


@torch.inference_mode()
def inference_us(actor: TrainedActor, steps: int = 300) -> float:
    """Median wall time of one deployment step (batch 1, one thread, recurrent state included), microseconds."""
    model = actor.model
    td = TensorDict({g: torch.zeros(1, actor.schema[g].size) for g in actor.obs_groups}, batch_size=[1])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if actor.is_recurrent:
            model.reset()
        times = []
        for i in range(steps + 20):
            t0 = time.perf_counter()
            model(td)
            if i >= 20:
                times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
        if actor.is_recurrent:
            model.reset()
    return statistics.median(times) * 1e6


def _scn(report: dict, suite: str, name: str) -> dict | None:
    return report["suites"].get(suite, {}).get("scenarios", {}).get(name)


def summarize(report: dict, actor: TrainedActor) -> dict:
    """The table's figures from an eval report (means over seeds; worst where named)."""
    out: dict = {}
    basic = report["suites"].get("lmo_basic", {}).get("scenarios", {})
    if basic:
        seeds = report["seeds"]
        out["lmo_basic_passed"] = sum(r["passed"] for r in basic.values())
        out["lmo_basic_total"] = len(basic)
        out["lmo_basic_seed_passes"] = runs_passed(basic)
        out["lmo_basic_seed_total"] = len(basic) * seeds
        out["lmo_basic_failed"] = sorted(n for n, r in basic.items() if not r["passed"])
        out["stop_error_mean_m"] = statistics.mean(r["mean"]["position_error_m"] for r in basic.values())
        out["stop_error_worst_m"] = max(r["worst"]["position_error_m"] for r in basic.values())
        out["heading_error_worst_rad"] = max(r["worst"]["heading_error_rad"] for r in basic.values())
    for name in TABLE3:
        r = _scn(report, "wbvla_table3", name)
        if r:
            out[f"{name}_pos_m"] = r["mean"]["position_error_m"]
            out[f"{name}_yaw_rad"] = r["mean"]["heading_error_rad"]
    for name in SWAY:
        r = _scn(report, "wbvla_table3", name)
        if r:
            out[f"{name}_m"] = r["mean"]["com_sway_rms_m"]
    out["iterations"] = actor.iteration + 1
    infos = (load_checkpoint(actor.checkpoint).get("infos") or {}) if actor.checkpoint else {}
    out["train_minutes"] = float(infos.get("elapsed_s", float("nan"))) / 60.0
    out["inference_us"] = inference_us(actor)
    return out


GAP_KEYS = [f"{n}_{k}" for n in TABLE3 for k in ("pos_m", "yaw_rad")]


def gaps(row: dict, teacher: dict) -> dict[str, float]:
    """Student / teacher per wbvla_table3 error (teacher floored at 1 cm / 0.01 rad)."""
    return {k: row[k] / max(teacher[k], 0.01) for k in GAP_KEYS if k in row and k in teacher}


def _f(v, fmt: str = ".3f") -> str:
    if v is None or (isinstance(v, float) and v != v):
        return "n/a"
    return format(v, fmt)


def format_table(meta: dict, teacher: dict | None, rows: list[dict]) -> str:
    lines = [
        "# Student ablation: observation history, recurrence, algorithm",
        "",
        f"Command: `{meta['command']}`  ",
        f"Teacher: `{meta['teacher']}` ({meta['teacher_checkpoint']}); {meta['minutes']:g} min of training per student; "
        f"{meta['seeds']} evaluation seeds; device {meta['device']}; written {meta['written']}.",
        "",
        "| variant | algo | policy | history | lmo_basic passes (scenarios / seeds) | stop error mean / worst (m) | "
        "forward pos / yaw | lateral pos / yaw | turn pos / yaw | CoM sway stand / squat (m) | worst gap to teacher | "
        "evaluated checkpoint: train min (iterations) | inference µs/step |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cells(name: str, algo: str, policy: str, hist, r: dict, gap: str) -> str:
        basic = (
            f"{r['lmo_basic_passed']}/{r['lmo_basic_total']} ({r['lmo_basic_seed_passes']}/{r['lmo_basic_seed_total']})"
            if "lmo_basic_passed" in r
            else "n/a"
        )
        t3 = " | ".join(f"{_f(r.get(f'{n}_pos_m'))} / {_f(r.get(f'{n}_yaw_rad'))}" for n in TABLE3)
        return (
            f"| {name} | {algo} | {policy} | {hist} | {basic} | {_f(r.get('stop_error_mean_m'))} / {_f(r.get('stop_error_worst_m'))} | "
            f"{t3} | {_f(r.get('sway_stand_m'))} / {_f(r.get('sway_squat_m'))} | {gap} | "
            f"{_f(r.get('train_minutes'), '.1f')} ({r.get('iterations', 'n/a')}) | {_f(r.get('inference_us'), '.0f')} |"
        )

    if teacher:
        lines.append(cells("**teacher**", "PPO", "mlp", f"{meta.get('teacher_history', 0)} + privileged", teacher, "1.00"))
    for row in rows:
        if "error" in row:
            lines.append(f"| {row['name']} | {row['algo']} | {row['policy']} | {row['history']} | {row['error']} |" + " |" * 8)
            continue
        g = gaps(row, teacher) if teacher else {}
        worst = max(g.values()) if g else None
        lines.append(cells(row["name"], row["algo"], row["policy"], row["history"], row, f"{_f(worst, '.2f')}×" if worst else "n/a"))
    lines.append("")
    done = [r for r in rows if "error" not in r]
    if done:
        def rank(r: dict) -> tuple:
            g = gaps(r, teacher) if teacher else {}
            return (-r.get("lmo_basic_seed_passes", 0), max(g.values()) if g else 0.0)

        best = min(done, key=rank)
        lines.append(f"Best variant (most lmo_basic seed passes, then smallest worst gap to the teacher): **{best['name']}**.")
        if teacher:
            g = gaps(best, teacher)
            if g:
                ok = all(v <= GAP_LIMIT for v in g.values())
                lines.append(
                    f"Its gap per wbvla_table3 error (student / teacher): "
                    + ", ".join(f"{k} {v:.2f}×" for k, v in g.items())
                    + f" — {'within' if ok else 'NOT within'} the 20% target."
                )
        lines.append("")
    lines += [
        "Metrics: lmo_basic passes = scenarios passed on every seed (seed-level passes in parentheses); stop error ="
        " final position error against the goal, mean over lmo_basic scenarios and seeds / worst single run;"
        " wbvla_table3 = final position (m) / heading (rad) error against the integrated command (published LMO:"
        " forward 0.21 / 0.05, lateral 0.55 / 0.06, turn 0.05 / 0.19); CoM sway = RMS horizontal CoM excursion under"
        " 2× arm motion and pushes (published 0.03 m); worst gap = largest student / teacher ratio over the six"
        " wbvla_table3 errors (target ≤ 1.20×); inference = median time of one batch-1 actor step on one CPU thread"
        " (recurrent state update included; the caller-side history stacking is not).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.ablation", description=__doc__.splitlines()[0])
    p.add_argument("teacher", help="teacher expid")
    p.add_argument("--minutes", type=float, default=30.0, help="training wall clock per student (default 30)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--device", default="cpu")
    p.add_argument("--prefix", default="abl", help="student expids are <prefix>-<variant>")
    p.add_argument("--variants", default=",".join(DEFAULT_VARIANTS), help=f"comma-separated (default {','.join(DEFAULT_VARIANTS)})")
    p.add_argument(
        "--set", dest="sets", action="append", default=[], metavar="KEY=VALUE", help="extra override for every student (repeatable)"
    )
    p.add_argument("--suite", action="append", default=None, help=f"suite YAML (repeatable; default {', '.join(DEFAULT_SUITES)})")
    p.add_argument("--out", default="docs/student_ablation.md")
    p.add_argument("--skip-train", action="store_true", help="evaluate existing runs only")
    args = p.parse_args(argv)
    try:
        if args.seeds < 1 or args.minutes <= 0:
            raise ConfigError("--seeds must be >= 1 and --minutes > 0")
        variants = [parse_variant(v.strip()) for v in args.variants.split(",") if v.strip()]
        teacher = load_actor(args.teacher)
        suites = [load_suite(s, command_spec(teacher.cfg)) for s in (args.suite or DEFAULT_SUITES)]
        out = Path(args.out) if Path(args.out).is_absolute() else PROJECT_ROOT / args.out
        meta = {
            "command": "python -m twist_lmo.ablation " + " ".join(argv if argv is not None else sys.argv[1:]),
            "teacher": args.teacher,
            "teacher_checkpoint": teacher.checkpoint.name,
            "teacher_history": teacher.schema["policy"].history_length,
            "minutes": args.minutes,
            "seeds": args.seeds,
            "device": args.device,
            "written": time.strftime("%Y-%m-%d %H:%M"),
        }
        print(f"evaluating teacher {args.teacher} ({teacher.checkpoint.name}) ...", flush=True)
        teacher_row = summarize(run_suites(teacher, teacher.cfg, suites, args.seeds), teacher)
        rows: list[dict] = []

        def flush() -> None:
            out.parent.mkdir(parents=True, exist_ok=True)
            write_text(out, format_table(meta, teacher_row, rows))
            write_text(out.with_suffix(".json"), json.dumps({"meta": meta, "teacher": teacher_row, "students": rows}, indent=1))

        flush()
        for v in variants:
            expid = f"{args.prefix}-{v['name']}"
            row = dict(v, expid=expid)
            if not args.skip_train:
                log = runs.LOGS_DIR / f"{args.prefix}-ablation" / f"{v['name']}.log"
                print(f"training {expid} for {args.minutes:g} min (log {log}) ...", flush=True)
                rc = train_variant(expid, args.teacher, args.device, variant_overrides(v, args.minutes) + list(args.sets), log)
                if rc != 0:
                    row["error"] = f"training failed (exit {rc}, see {log.name})"
                    rows.append(row)
                    flush()
                    continue
            try:
                actor = load_actor(expid)
                print(f"evaluating {expid} ({actor.checkpoint.name}) ...", flush=True)
                row.update(summarize(run_suites(actor, actor.cfg, suites, args.seeds), actor))
            except (RunError, ValueError) as e:
                row["error"] = f"evaluation failed: {e}"
            rows.append(row)
            flush()
        print(f"table: {out}", flush=True)
    except (ConfigError, RunError, SuiteError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
