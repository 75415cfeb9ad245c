"""When a ``step_request`` policy asks for a step after a torso push at rest: ``python -m twist_lmo.step_requests <run or export>``.

The push_response table times the first touchdown after a push; with ``env.gait_prior.step_request`` a touchdown may
be the policy's own step or the gait prior's swing on its request, so this runs the one experiment that tells them
apart. Robots told to stand (evaluation config, no arm motion) settle for 2 s, then each gets one torso push of
``--force`` newtons held 0.1 s, in ``--robots`` directions spread over the circle; for 1.5 s after it the table gives,
per direction, the first tick the policy's request passes the threshold, the highest gait envelope it reached, the
first touchdown and whether the robot fell.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from twist_lmo.config import ConfigError
from twist_lmo.env import LmoEnv
from twist_lmo.eval import evaluation_config, load_target
from twist_lmo.gait import REQUEST_THRESHOLD
from twist_lmo.runs import RunError

SETTLE_S, PUSH_S, AFTER_S = 2.0, 0.1, 1.5


def push_and_watch(actor, force_n: float = 150.0, robots: int = 16) -> list[dict]:
    """One push per robot (directions evenly spread) for a policy of ``eval.load_target``; per robot: direction,
    first request, peak envelope, first touchdown (s after the push began, None if none) and fell."""
    env = LmoEnv(evaluation_config(actor.cfg, robots, SETTLE_S + AFTER_S + 1.0), seed=1000, threads=1)
    if not env.gait_prior.step_request:
        raise ConfigError(f"{actor.run_dir} was trained without env.gait_prior.step_request: it makes no step requests")
    ids, dt = np.arange(robots), env.dt
    obs = env.reset()
    actor.reset(np.ones(robots, bool))
    env.commands.set_external(ids, np.tile([0.0, 0.0, 0.0, env.command_spec.stand_height], (robots, 1)))
    for _ in range(int(round(SETTLE_S / dt))):
        obs, *_ = env.step(actor.act(obs))
    angle = np.linspace(-np.pi, np.pi, robots, endpoint=False)
    wrench = np.zeros((robots, 6))
    wrench[:, 0], wrench[:, 1] = force_n * np.cos(angle), force_n * np.sin(angle)
    ticks = int(round(AFTER_S / dt))
    asked, envelope, touchdown = np.zeros((ticks, robots), bool), np.zeros((ticks, robots)), np.zeros((ticks, robots), bool)
    fell = np.zeros(robots, bool)
    for k in range(ticks):
        env.set_wrench(ids, env.robot.torso_body_id, wrench if k * dt < PUSH_S - 1e-9 else np.zeros_like(wrench))
        action = actor.act(obs)
        obs, _, done, _ = env.step(action)
        standing = ~fell  # a robot that fell is reset with a command of its own: its later ticks are not counted
        asked[k] = standing & (np.abs(action[:, -1]) > REQUEST_THRESHOLD)
        envelope[k] = np.where(standing, env.gait_envelope, 0.0)
        touchdown[k] = standing & env.state.touchdown.any(axis=1)
        fell |= done

    def first(column: np.ndarray) -> float | None:
        hits = np.flatnonzero(column)
        return round(float(hits[0] * dt), 2) if len(hits) else None

    return [{"direction_deg": round(float(np.degrees(angle[i]))), "first_request_s": first(asked[:, i]),
             "peak_envelope": round(float(envelope[:, i].max()), 2), "first_touchdown_s": first(touchdown[:, i]),
             "fell": bool(fell[i])} for i in range(robots)]


def format_table(rows: list[dict], force_n: float) -> str:
    out = [f"one {force_n:.0f} N torso push held {PUSH_S} s at rest; seconds after the push began",
           "| push direction (deg) | first request (s) | peak envelope | first touchdown (s) | fell |", "|---|---|---|---|---|"]
    for r in rows:
        cells = [r["direction_deg"], r["first_request_s"], r["peak_envelope"], r["first_touchdown_s"], "yes" if r["fell"] else "no"]
        out.append("| " + " | ".join("—" if c is None else str(c) for c in cells) + " |")
    asked = sum(r["first_request_s"] is not None for r in rows)
    out.append(f"{asked} of {len(rows)} asked for a step; {sum(r['fell'] for r in rows)} fell")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twist_lmo.step_requests", description=__doc__.splitlines()[0])
    ap.add_argument("target", help="experiment id, run folder, or exported directory")
    ap.add_argument("--checkpoint", type=int, default=None)
    ap.add_argument("--force", type=float, default=150.0, help="torso push, N (default: the protocol's 150)")
    ap.add_argument("--robots", type=int, default=16, help="push directions, one robot each")
    args = ap.parse_args(argv)
    try:
        if args.robots < 1 or args.force < 0:
            raise ConfigError("--robots must be >= 1 and --force >= 0")
        actor, _, label = load_target(args.target, args.checkpoint)
        rows = push_and_watch(actor, args.force, args.robots)
    except (ConfigError, RunError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{label}:")
    print(format_table(rows, args.force))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
