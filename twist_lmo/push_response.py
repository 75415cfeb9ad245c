"""How a policy answers a suite's pushes, from an evaluation's traces:
``python -m twist_lmo.push_response <report folder> [--scenario NAME ...] [--after-s 0.2]``.

The report folder is one that ``python -m twist_lmo.eval ... --trace`` wrote (its report.json names the suite, whose
scenarios give the push interval). Per push: the CoM's horizontal speed ``after_s`` after it began, the torso's peak
angular speed over that time (a push on the torso spins it: cfg/suites/push_site.yaml, session 44), the touchdowns
until the next push or the fall, how soon the first of them came, and whether the run fell before the next push. A
push that topples the robot although its CoM moves slowly, or after many steps, points at the policy's recovery
rather than at the push's momentum (docs/teacher.md, session 40); a first step that comes late, at its timing
(session 41).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from twist_lmo.config import PROJECT_ROOT, ConfigError, load_config
from twist_lmo.env import command_spec
from twist_lmo.suite import SuiteError, load_suite

TRACE_COLUMNS = ("t", "com_x", "com_y", "torso_ang_vel", "touchdowns")


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """The columns this module reads from one run's trace CSV (eval.write_traces)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not set(TRACE_COLUMNS) <= set(rows[0]):
        raise ValueError(f"{path}: a trace needs the columns {', '.join(TRACE_COLUMNS)}")
    return {c: np.array([float(r[c]) for r in rows]) for c in TRACE_COLUMNS}


def push_responses(trace: dict[str, np.ndarray], interval_s: float, fell: bool, after_s: float = 0.2) -> list[dict]:
    """One record per push the run lived to meet (pushes begin at interval_s, 2 interval_s, ...): ``com_speed``
    (m/s, averaged over the ``after_s`` after the push began), ``torso_spin`` (rad/s, the torso's peak angular speed
    over those ticks), ``touchdowns`` (summed from the push to the next
    one or the run's end), ``first_step_s`` (s from the push to the first of those touchdowns, None without one),
    ``fatal`` (the run fell before the next push) and ``fall_after_s`` (s from the push to the fall, fatal pushes
    only)."""
    t, touch = trace["t"], trace["touchdowns"]
    com = np.stack([trace["com_x"], trace["com_y"]], axis=1)
    end = float(t[-1])
    out = []
    for start in np.arange(interval_s, end, interval_s):
        stop = min(start + interval_s, end)
        # (a robot that falls within after_s of the push: its speed up to the fall)
        before, later = max(np.searchsorted(t, start) - 1, 0), min(np.searchsorted(t, start + after_s), len(t) - 1)
        fatal = bool(fell) and stop == end
        speed = float(np.hypot(*(com[later] - com[before])) / (t[later] - t[before]))
        spin = float(trace["torso_ang_vel"][before + 1 : later + 1].max(initial=0.0))
        window = (t >= start) & (t < stop)  # (a fatal push's window ends before the falling tick)
        steps = t[window & (touch > 0)]
        out.append({"push_s": float(start), "com_speed": speed, "torso_spin": spin, "touchdowns": int(touch[window].sum()),
                    "first_step_s": round(float(steps[0]) - float(start), 3) if len(steps) else None, "fatal": fatal,
                    "fall_after_s": round(end - float(start), 3) if fatal else None})
    return out


def _span(values: list[float], fmt: str = "{:.2f}") -> str:
    if not values:
        return "—"
    return f"{fmt.format(min(values))}–{fmt.format(max(values))} (median {fmt.format(float(np.median(values)))})"


def _first_steps(records: list[dict]) -> list[float]:
    return [r["first_step_s"] for r in records if r["first_step_s"] is not None]


def response_table(report_dir: Path, scenarios: list[str] | None = None, after_s: float = 0.2) -> str:
    """A markdown row per pushed scenario of the report: pushes met, fatal, and the figures above."""
    report_path = report_dir / "report.json"
    if not report_path.is_file():
        raise ValueError(f"{report_dir} has no report.json: evaluate with --trace first")
    report = json.loads(report_path.read_text())
    spec = command_spec(load_config("env"))  # the suite is read for its pushes alone, which no command spec changes
    lines = ["| scenario | pushes met | fatal | CoM speed after (m/s) | torso's peak angular speed after (rad/s) | "
             "touchdowns after a fatal push | touchdowns after a survived push | first step after a fatal push (s) | "
             "first step after a survived push (s) | fall after the fatal push (s) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for suite_name, suite_report in report["suites"].items():
        path = Path(suite_report["path"])
        suite = load_suite(path if path.is_absolute() else PROJECT_ROOT / path, spec)
        for sc in suite.scenarios:
            if not sc.pushes or (scenarios and sc.name not in scenarios):
                continue
            per_seed = suite_report["scenarios"][sc.name]["per_seed"]
            records = []
            for k, metrics in enumerate(per_seed, start=report.get("first_seed", 0)):
                trace_path = report_dir / "traces" / suite_name / f"{sc.name}_seed{k}.csv"
                if not trace_path.is_file():
                    raise ValueError(f"{trace_path} is missing: evaluate with --trace")
                records += push_responses(read_trace(trace_path), float(sc.pushes["interval_s"]), metrics["fell"], after_s)
            fatal = [r for r in records if r["fatal"]]
            survived = [r for r in records if not r["fatal"]]
            lines.append(f"| {sc.name} | {len(records)} | {len(fatal)} | {_span([r['com_speed'] for r in records])} | "
                         f"{_span([r['torso_spin'] for r in records])} | "
                         f"{_span([r['touchdowns'] for r in fatal], '{:.0f}')} | {_span([r['touchdowns'] for r in survived], '{:.0f}')} | "
                         f"{_span(_first_steps(fatal))} | {_span(_first_steps(survived))} | "
                         f"{_span([r['fall_after_s'] for r in fatal])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.push_response", description=__doc__.splitlines()[0])
    p.add_argument("report_dir", help="an evaluation's report folder, written with --trace")
    p.add_argument("--scenario", action="append", default=None, help="only these scenarios (repeatable)")
    p.add_argument("--after-s", type=float, default=0.2, help="s after a push over which the CoM speed is taken")
    args = p.parse_args(argv)
    try:
        print(response_table(Path(args.report_dir), args.scenario, args.after_s))
    except (ConfigError, SuiteError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
