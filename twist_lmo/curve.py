"""Learning curve of a run as a markdown table: ``python -m twist_lmo.curve <expid> [--every-min M] [--out PATH]``.

Rows every M minutes of training wall clock from ``progress.csv`` (return, episode length, fall rate and, for runs
with the curriculum, the tracking ratios, assist and disturbance, and for runs since session 46 the squat's height
error at its bottom and the squat share's boost), with the suite passes from ``eval/history.csv``
(periodic evaluation during training) where one was taken.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from twist_lmo.runs import RunError, existing_run

CURRICULUM_COLUMNS = {"tracking_lin": 2, "tracking_yaw": 2, "assist": 2, "disturbance": 2, "squat_height_error": 3,
                      "squat_boost": 1}  # column: decimals


def _rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def _figure(value: str | None, decimals: int) -> str:
    return "—" if value in ("", None) else f"{float(value):.{decimals}f}"


def curve_table(d: Path, every_min: float = 5.0) -> str:
    progress = _rows(d / "progress.csv")
    if not progress:
        raise RunError(f"run {d.name} has no progress.csv rows yet")
    evals: dict[int, list[str]] = {}
    for r in _rows(d / "eval" / "history.csv"):
        evals.setdefault(int(r["iteration"]), []).append(f"{r['suite']} {r['passed']}/{r['total']}")
    extra = [c for c in CURRICULUM_COLUMNS if c in progress[0]]
    lines = ["| minutes | iteration | env steps | mean return | episode length (steps) | fell | " + "".join(f"{c} | " for c in extra)
             + "suite passes (latest eval) |", "|---|---|---|---|---|---|" + "---|" * len(extra) + "---|"]
    next_t, last_eval = 0.0, "—"
    for i, r in enumerate(progress):
        it = int(r["iteration"])
        if it in evals:
            last_eval = ", ".join(evals[it])
        t = float(r["elapsed_s"]) / 60
        if t + 1e-9 >= next_t or i == len(progress) - 1:
            lines.append(f"| {t:.1f} | {it} | {int(float(r['env_steps']))} | {float(r['mean_return']):.2f} | "
                         f"{float(r['mean_episode_length']):.0f} | {_figure(r['fell'], 2)} | " + "".join(f"{_figure(r[c], CURRICULUM_COLUMNS[c])} | " for c in extra)
                         + f"{last_eval} |")
            next_t = t + every_min
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.curve", description=__doc__.splitlines()[0])
    p.add_argument("expid")
    p.add_argument("--every-min", type=float, default=5.0)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    try:
        table = curve_table(existing_run(args.expid), args.every_min)
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.out:
        Path(args.out).write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
