"""sim2sim's report: the evaluation's table (twist_lmo.eval.format_report) from the command server's scores, the
sim server's measurements, the in-process evaluation side by side when one exists, and plots per scenario.

``report.json`` has the layout of eval's report (``seeds``, ``suites.<suite>.scenarios.<name>`` with passed, mean,
worst, per_seed, thresholds, failures) plus a ``sim2sim`` block (mode, physics, speed, real-time misses, Redis round
trips, rejected messages, fallbacks, injected faults).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from twist_lmo.eval import format_report
from twist_lmo.runs import write_text
from twist_lmo.suite import METRICS


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def build_report(cmd: dict, sim: dict | None, expected: list[dict] | None = None, note: str = "") -> dict:
    """Eval's report layout from cmd_results.json (+ the suites/scenarios that should have run)."""
    seeds = int(cmd.get("seeds", 1)) if cmd else 1
    results = cmd.get("results", []) if cmd else []
    by = defaultdict(list)
    for r in results:
        by[(r["suite"], r["scenario"])].append(r)
    suites_meta = expected or (cmd.get("suites") if cmd else []) or []
    suites = {}
    nan = {k: math.nan for k in METRICS}
    for s in suites_meta:
        rows = {}
        for name in s["scenarios"]:
            rs = by.get((s["name"], name), [])
            if not rs:
                rows[name] = {"passed": False, "seeds_passed": 0, "failures": [f"not run{': ' + note if note else ''}"], "thresholds": {},
                              "mean": dict(nan), "worst": dict(nan), "per_seed": []}
                continue
            ms = [r["metrics"] for r in rs]
            rows[name] = {
                "passed": all(r["passed"] for r in rs) and len(rs) == seeds,
                "seeds_passed": sum(r["passed"] for r in rs),
                "failures": sorted({f for r in rs for f in r["failures"]} | ({f"{seeds - len(rs)} seeds not run"} if len(rs) < seeds else set())),
                "thresholds": rs[0]["thresholds"],
                "mean": {k: float(np.mean([m[k] for m in ms])) for k in METRICS},
                "worst": {k: float(np.max([m[k] for m in ms])) for k in METRICS},
                "per_seed": ms,
            }
        suites[s["name"]] = {"path": s.get("path", ""), "scenarios": rows, "passed": all(r["passed"] for r in rows.values())}
    report = {"seeds": seeds, "wall_s": cmd.get("wall_s", 0.0) if cmd else 0.0, "suites": suites,
              "passed": bool(suites) and all(s["passed"] for s in suites.values())}
    report["sim2sim"] = {"sim": sim or {}, "planner": (cmd or {}).get("planner", {}), "note": note}
    return report


def find_inprocess(exported: Path, meta: dict) -> Path | None:
    """The in-process evaluation of the same checkpoint: <exported>/eval/<it>/, else <run>/eval/<it>/, else newest."""
    it = str((meta.get("training") or {}).get("iteration", ""))
    cands = [exported / "eval" / it / "report.json", exported.parent / "eval" / it / "report.json"]
    for c in cands:
        if it and c.is_file():
            return c
    found = sorted(list(exported.glob("eval/*/report.json")) + list(exported.parent.glob("eval/*/report.json")), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


def comparison_table(report: dict, other: dict, other_label: str) -> str:
    keys = ("position_error_m", "heading_error_rad", "extra_touchdowns", "height_error_m", "com_sway_rms_m")
    lines = [f"| suite | scenario | in-process | sim2sim | " + " | ".join(f"{k} (in / s2s)" for k in keys) + " |",
             "|---|---|---|---|" + "---|" * len(keys)]
    for sname, s in report["suites"].items():
        o = other.get("suites", {}).get(sname, {}).get("scenarios", {})
        for name, r in s["scenarios"].items():
            orow = o.get(name)
            ires = f"{'pass' if orow['passed'] else 'FAIL'} {orow['seeds_passed']}/{other.get('seeds', '?')}" if orow else "—"
            cells = []
            for k in keys:
                a = f"{orow['worst'][k]:.3f}" if orow else "—"
                cells.append(f"{a} / {r['worst'][k]:.3f}")
            mine = f"{'pass' if r['passed'] else 'FAIL'} {r['seeds_passed']}/{report['seeds']}"
            lines.append(f"| {sname} | {name} | {ires} | {mine} | " + " | ".join(cells) + " |")
    lines.append(f"\nIn-process: {other_label} (training physics, dt 0.005 x 4). Worst over seeds.")
    return "\n".join(lines)


def cpu_per_tick(report: dict) -> dict[str, float]:
    """CPU milliseconds (user + system) per control tick of the sim servers, the planners and the private Redis
    (where the run started one): what the machine spends per tick, the bound on lockstep speed."""
    s2s = report["sim2sim"]
    ticks = s2s["sim"].get("counts", {}).get("ticks", 0)
    if not ticks or "cpu_s" not in s2s["sim"]:
        return {}
    parts = {"sim server": s2s["sim"]["cpu_s"], "planner": s2s["planner"].get("cpu_s"), "Redis": s2s.get("redis_cpu_s")}
    out = {k: v * 1e3 / ticks for k, v in parts.items() if v is not None}
    out["total"] = sum(out.values())
    return out


def summary_lines(report: dict) -> list[str]:
    s = report["sim2sim"]["sim"]
    pl = report["sim2sim"]["planner"]
    if not s:
        return ["(no sim server summary)"]
    w = s.get("world", {})
    ph = w.get("physics", {})
    c = s.get("counts", {})
    inj = s.get("injected", {})
    lines = [
        f"- mode **{s.get('mode')}**, backend {s.get('backend')}, model `{w.get('mjcf')}`, servers scheduled {s.get('scheduling', '?')}"
        + (f" (extra joints held: {', '.join(w['extra_joints_held'])})" if w.get("extra_joints_held") else ""),
        f"- physics dt {ph.get('dt')} x {w.get('substeps')} per {s.get('control_dt')} s control step, {ph.get('integrator')}, "
        f"{ph.get('solver')} {ph.get('iterations')} it, {ph.get('cone')} cone; PD computed by the sim server at every physics step",
        f"- speed: {s.get('sim_s')} s simulated in {s.get('wall_s')} s wall = **x{s.get('realtime_factor')} real time**"
        + (f" ({s['workers']} workers in parallel, each x{', x'.join(str(x) for x in s['realtime_factor_per_worker'])})" if s.get("workers") else "")
        + "; "
        f"policy p50 {s['policy_ms']['p50']} ms, physics p50 {s['physics_ms']['p50']} ms, tick work p99 {s['work_ms']['p99']} ms",
    ]
    rt = s.get("realtime")
    red = s.get("redis", {})
    pr = pl.get("redis", {})
    if rt:
        lines.append(
            f"- real time: **{rt['deadline_misses']} deadline misses of {rt['ticks']} ticks ({100 * rt['miss_fraction']:.3f}%)**, "
            f"{rt['skipped_ticks']} ticks skipped; tick start jitter p50 {rt['start_jitter_ms']['p50']} ms, p99 {rt['start_jitter_ms']['p99']} ms, "
            f"max {rt['start_jitter_ms']['max']} ms"
        )
    cpu = cpu_per_tick(report)
    if cpu:
        lines.append(
            "- CPU per control tick: " + ", ".join(f"{k} {v:.3f} ms" for k, v in cpu.items() if k != "total")
            + f" = **{cpu['total']:.3f} ms**"
            + (f"; on {os.cpu_count()} cores that bounds the speed at x{os.cpu_count() * s['control_dt'] * 1e3 / cpu['total']:.1f} real time"
               if s.get("mode") == "lockstep" else " (real time: includes each process's wake-ups between ticks)")
        )
    if s.get("answer_ms"):
        lines.append(f"- lockstep: state published → its command received in p50 {s['answer_ms']['p50']} ms, p99 {s['answer_ms']['p99']} ms "
                     "(the planner's turnaround through Redis)")
    lines.append(
        f"- Redis round trip (sim server): p50 {red.get('rtt_ms_p50')} ms, **p99 {red.get('rtt_ms_p99')} ms**, max {red.get('rtt_ms_max')} ms "
        f"over {red.get('calls')} calls; planner side p50 {pr.get('rtt_ms_p50')} / p99 {pr.get('rtt_ms_p99')} ms; "
        f"disconnects {red.get('disconnects', 0)} / reconnects {red.get('reconnects', 0)} (sim), "
        f"{pr.get('disconnects', 0)} / {pr.get('reconnects', 0)} (planner)"
    )
    rej = {k: v for k, v in c.get("rejected", {}).items() if v}
    fb = {k: v for k, v in c.get("fallback_ticks", {}).items() if v}
    lost = {k: c[k] for k in ("dropped_injected", "actions_dropped_injected") if c.get(k)}
    lines.append(f"- messages: {c.get('commands_accepted', 0)} commands accepted, rejected {rej or 0}, duplicates {c.get('duplicates', 0)}, "
                 + (f"lost on purpose {lost}, " if lost else "")
                 + f"lockstep timeouts {c.get('lockstep_timeouts', 0)}; stabilize fallback ticks {fb or 0} "
                 f"(max command age {s.get('max_cmd_age_ms')} ms)")
    active = {k: v for k, v in inj.items() if v and k != "obs_delay_physics_steps"}
    lines.append(f"- injected: {active or 'nothing'}" + (" (sensor noise as in training)" if inj.get("sensor_noise_x_training") == 1.0 else ""))
    if s.get("privileged_from_sim"):
        lines.append("- teacher export: privileged observations supplied from the sim's ground truth")
    return lines


def write(report: dict, out: Path, header: str, comparison: tuple[dict, str] | None = None, plots: list[str] | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "report.json", json.dumps(_json_safe(report), indent=1))
    md = [header, "", *summary_lines(report), "", "## Suites (sim2sim)", "", format_report(report), ""]
    if comparison:
        md += ["## Next to the in-process evaluation", "", comparison_table(report, *comparison), ""]
    md += ["## Files", "", "- `sim_ticks.csv`: per tick, sim side (applied command, primitive label, fallback, state, timings)",
           "- `cmd_ticks.csv`: per tick, planner side (goal pose, robot state, applied command)",
           "- `sim.log`, `cmd.log`: server logs (rejected messages, fallbacks, reconnects)"]
    if report["sim2sim"].get("workers", 1) > 1:
        md.append("- `w<k>/`: each worker's logs and summaries (the CSVs above are their concatenation)")
    if plots:
        plots = sorted(plots)
        md.append(f"- plots: {', '.join(f'`{p}`' for p in plots[:12])}{' …' if len(plots) > 12 else ''}")
    write_text(out / "report.md", "\n".join(md) + "\n")


# --- plots ---------------------------------------------------------------------------------------------------
def _read_csv(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot(out: Path) -> tuple[list[str], str | None]:
    """One PNG per scenario x seed from cmd_ticks.csv: path vs goal, heading, height, command flags, torso sway."""
    try:
        import matplotlib  # noqa: PLC0415

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError:
        return [], "matplotlib is not installed (pip install 'twist_lmo[render]'): no plots"
    rows = _read_csv(out / "cmd_ticks.csv")
    groups = defaultdict(list)
    for r in rows:
        groups[(r["suite"], r["scenario"], r["seed"])].append(r)
    (out / "plots").mkdir(exist_ok=True)
    written = []
    for (suite, name, seed), rs in groups.items():
        cols = ("t", "x", "y", "yaw", "height", "goal_x", "goal_y", "goal_yaw", "u_x", "u_y", "u_yaw", "u_h", "com_x", "com_y", "torso_w")
        a = {k: np.array([float(r[k]) for r in rs]) for k in cols}
        fb = np.array([bool(r["fallback"]) for r in rs])
        fig, ax = plt.subplots(1, 5, figsize=(22, 4))
        ax[0].plot(a["x"], a["y"], label="robot")
        ax[0].plot(a["goal_x"], a["goal_y"], "--", label="goal (integrated command)")
        ax[0].plot(a["goal_x"][-1:], a["goal_y"][-1:], "rx", ms=10, label="final goal")
        ax[0].set_aspect("equal", "datalim")
        ax[0].set_title("path (m)")
        ax[0].legend(fontsize=7)
        ax[1].plot(a["t"], np.degrees(a["yaw"]), label="heading")
        ax[1].plot(a["t"], np.degrees(np.unwrap(a["goal_yaw"])), "--", label="goal")
        ax[1].set_title("heading (deg)")
        ax[1].legend(fontsize=7)
        ax[2].plot(a["t"], a["height"], label="pelvis height")
        ax[2].plot(a["t"], a["u_h"], "--", label="h*")
        ax[2].set_title("height (m)")
        ax[2].legend(fontsize=7)
        for k, off in (("u_x", 0.0), ("u_y", 0.05), ("u_yaw", 0.1)):
            ax[3].step(a["t"], a[k] + off, where="post", label=k)
        if fb.any():
            ax[3].fill_between(a["t"], -1.2, 1.2, where=fb, color="red", alpha=0.15, step="post", label="stabilize fallback")
        ax[3].set_ylim(-1.3, 1.3)
        ax[3].set_title("command flags (applied)")
        ax[3].legend(fontsize=7)
        ax[4].plot(a["t"], a["torso_w"], label="|torso ang vel| (rad/s)")
        ax[4].plot(a["t"], np.hypot(a["com_x"] - a["x"], a["com_y"] - a["y"]), label="CoM - pelvis xy (m)")
        ax[4].set_title("torso sway")
        ax[4].legend(fontsize=7)
        for x in ax[1:]:
            x.set_xlabel("t (s)")
        fig.suptitle(f"{suite} / {name} / seed {seed}")
        fig.tight_layout()
        rel = f"plots/{suite}__{name}__s{seed}.png"
        fig.savefig(out / rel, dpi=70)
        plt.close(fig)
        written.append(rel)
    return written, None


# --- parallel workers ----------------------------------------------------------------------------------------
def merge_redis(stats: list[dict]) -> dict:
    stats = [s for s in stats if s]
    if not stats:
        return {}
    out = {k: max(s.get(k, 0.0) for s in stats) for k in ("rtt_ms_p50", "rtt_ms_p99", "rtt_ms_max")}  # the worst worker
    out.update({k: sum(s.get(k, 0) for s in stats) for k in ("calls", "disconnects", "reconnects", "down_s")})
    return out


def _sum_counts(dicts: list[dict]) -> dict:
    out: dict = {}
    for d in dicts:
        for k, v in d.items():
            if isinstance(v, dict):
                out[k] = _sum_counts([out.get(k, {}), v])
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                out[k] = out.get(k, 0) + v
    return out


def merge_cmd_results(parts: list[dict]) -> dict:
    parts = [p for p in parts if p]
    if len(parts) <= 1:
        return parts[0] if parts else {}
    planners = [p.get("planner", {}) for p in parts]
    return {
        "seeds": parts[0]["seeds"],
        "wall_s": max(p.get("wall_s", 0.0) for p in parts),
        "suites": parts[0]["suites"],
        "results": [r for p in parts for r in p.get("results", [])],
        "planner": {
            "workers": planners,
            "rejected_states": _sum_counts([p.get("rejected_states", {}) for p in planners]),
            "states_missed": sum(p.get("states_missed", 0) for p in planners),
            "redis": merge_redis([p.get("redis", {}) for p in planners]),
            "cpu_s": round(sum(p.get("cpu_s", 0.0) for p in planners), 3),
        },
    }


def merge_sim_summaries(parts: list[dict]) -> dict:
    """One summary for several sim servers: counts summed, timings and round trips of the worst worker, speed as
    total simulated time over the longest wall time (the suite's throughput) and per worker."""
    parts = [p for p in parts if p]
    if len(parts) <= 1:
        return parts[0] if parts else {}
    out = dict(parts[0])
    out["workers"] = len(parts)
    out["counts"] = _sum_counts([p["counts"] for p in parts])
    out["sim_s"] = round(sum(p["sim_s"] for p in parts), 3)
    out["wall_s"] = max(p["wall_s"] for p in parts)
    out["realtime_factor"] = round(out["sim_s"] / out["wall_s"], 2) if out["wall_s"] else None
    out["realtime_factor_per_worker"] = [p["realtime_factor"] for p in parts]
    out["cpu_s"] = round(sum(p.get("cpu_s", 0.0) for p in parts), 3)
    for key in ("policy_ms", "physics_ms", "work_ms", "answer_ms"):
        if all(key in p for p in parts):
            out[key] = {k: max(p[key][k] for p in parts) for k in parts[0][key]}
    out["redis"] = merge_redis([p.get("redis", {}) for p in parts])
    if all("realtime" in p for p in parts):
        rts = [p["realtime"] for p in parts]
        ticks = sum(r["ticks"] for r in rts)
        misses = sum(r["deadline_misses"] for r in rts)
        out["realtime"] = {"ticks": ticks, "deadline_misses": misses, "miss_fraction": round(misses / max(ticks, 1), 6),
                           "skipped_ticks": sum(r["skipped_ticks"] for r in rts),
                           "start_jitter_ms": {k: max(r["start_jitter_ms"][k] for r in rts) for k in ("p50", "p99", "max")}}
    return out


def merge_csv(paths: list[Path], out: Path, worker_column: bool) -> None:
    header_done = False
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        for i, p in enumerate(paths):
            if not p.is_file():
                continue
            with open(p, newline="") as src:
                r = csv.reader(src)
                head = next(r, None)
                if head is None:
                    continue
                if not header_done:
                    w.writerow((["worker"] if worker_column else []) + head)
                    header_done = True
                for row in r:
                    w.writerow(([i] if worker_column else []) + row)
