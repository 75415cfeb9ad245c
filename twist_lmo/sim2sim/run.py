"""sim2sim end to end: ``python -m twist_lmo.sim2sim.run <expid | exported-dir> [--suite PATH] [--realtime] [--mjcf PATH] ...``
(``bash sim2sim.sh`` is the same).

Starts Redis (``REDIS_URL`` if set, else a private redis-server on a free loopback port, nothing on disk), the sim
server and the command server as separate processes, waits for the suites to finish, stops everything it started,
and writes ``<run>/sim2sim/<name>/report.{md,json}`` with plots. Exit code: 0 when every scenario passed, 1 when
any failed, 2 on bad input or when a server failed (the message says which, and its log is in the output folder).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from twist_lmo.config import PROJECT_ROOT
from twist_lmo.eval import format_report
from twist_lmo.runs import LOGS_DIR, RunError, validate_expid
from twist_lmo.sim2sim import report as R
from twist_lmo.sim2sim.command_server import load_suites
from twist_lmo.sim2sim.metadata import MetadataError, load_facts
from twist_lmo.sim2sim.redis_util import LocalRedis, RedisUnavailable, set_priority
from twist_lmo.sim2sim.world import Physics, World, WorldError
from twist_lmo.suite import DEFAULT_SUITES, SuiteError

MAX_ROBOTS = 8  # per sim server by default (lockstep)

# options handed to the sim server as they are
SIM_OPTIONS = (
    ("--backend", str, "onnx", "onnx (ONNX Runtime) or jit (TorchScript)"),
    ("--mjcf", str, None, "another model of the robot (joints mapped by name)"),
    ("--physics-dt", float, 0.001, "physics step (s)"),
    ("--integrator", str, "Euler", None),
    ("--solver", str, "Newton", None),
    ("--cone", str, "elliptic", None),
    ("--iterations", int, 100, None),
    ("--ls-iterations", int, 50, None),
    ("--max-cmd-age-ms", float, 100.0, "older commands are stale: the robot stabilises"),
    ("--cmd-latency-ms", float, 0.0, "inject: command latency"),
    ("--obs-delay-ms", float, 0.0, "inject: sensor delay seen by the controller"),
    ("--drop-cmd", float, 0.0, "inject: probability of losing a command message"),
    ("--drop-action", float, 0.0, "inject: probability of skipping a policy step"),
    ("--sensor-noise", float, 1.0, "sensor noise in multiples of the training noise"),
    ("--seed", int, 0, "seed of the injected faults and noise"),
    ("--lockstep-timeout-s", float, 1.0, "lockstep: go on without a command after this long"),
    ("--video-s", float, 10.0, "length of the video"),
)


def resolve_target(target: str) -> tuple[Path, Path, str]:
    """(exported dir, output root, label) for an expid or an exported folder."""
    p = Path(target)
    if (p / "policy.json").is_file():
        p = p.resolve()
        root = p.parent if p.name == "exported" else p
        return p, root, str(p)
    try:
        expid = validate_expid(target)
    except RunError as e:
        raise MetadataError(f"{target}: neither an exported folder (with policy.json) nor an experiment id ({e})") from None
    d = LOGS_DIR / expid / "exported"
    if not (d / "policy.json").is_file():
        raise MetadataError(f"no export for '{expid}': {d} has no policy.json (run: python -m twist_lmo.export {expid})")
    return d, LOGS_DIR / expid, expid


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim2sim.sh", description=__doc__.splitlines()[0])
    p.add_argument("target", help="experiment id (logs/<expid>/exported) or an exported folder")
    p.add_argument("--suite", action="append", default=None, help=f"suite YAML (repeatable; default {', '.join(DEFAULT_SUITES)})")
    p.add_argument("--scenario", action="append", default=None, help="only these scenarios (repeatable)")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--realtime", action="store_true", help="50 Hz by the wall clock (default: lockstep, as fast as possible)")
    p.add_argument("--interactive", action="store_true", help="drive the robot from the keyboard (real time; no suites, no report)")
    p.add_argument("--video", action="store_true", help="also write video.gif (offscreen GL; MUJOCO_GL=egl is set if unset)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--run", default=None, help="output folder name (default: date-time-mode)")
    p.add_argument("--out", default=None, help="output folder (default: <run>/sim2sim/<name>)")
    p.add_argument("--redis-url", default=os.environ.get("REDIS_URL"), help="use this Redis (default: $REDIS_URL, else a private one)")
    p.add_argument("--compare", default=None, help="in-process eval report.json to show next to sim2sim (default: found next to the export)")
    p.add_argument("--timeout-s", type=float, default=None, help="give up after this long (default: from the suite length)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel sim/command server pairs, scenarios split between them (default: one per core in lockstep, 1 in real time)")
    p.add_argument("--robots", type=int, default=None,
                   help="robots per sim server and planner, each on its own keys (default: lockstep, enough for every job at once "
                        f"up to {MAX_ROBOTS}; real time, 1)")
    p.add_argument("--nice", type=int, default=0, help="niceness change for Redis and both servers (e.g. -10 on a busy machine; negative needs root)")
    p.add_argument("--rt-priority", type=int, default=0,
                   help="real time only: run Redis and both servers SCHED_FIFO at this priority (1-99; needs root or CAP_SYS_NICE)")
    for flag, kind, default, help_ in SIM_OPTIONS:
        p.add_argument(flag, type=kind, default=default, help=help_)
    return p


def _tail(path: Path, n: int = 15) -> str:
    try:
        return "\n".join(path.read_text().splitlines()[-n:])
    except OSError:
        return "(no log)"


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _stop(proc: subprocess.Popen | None, grace: float = 10.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def sim_command(args, common: list[str], mjcf: Path, video: bool) -> list[str]:
    cmd = [sys.executable, "-m", "twist_lmo.sim2sim.sim_server", *common, "--mjcf", str(mjcf)]
    for flag, _, _, _ in SIM_OPTIONS:
        v = getattr(args, flag[2:].replace("-", "_"))
        if v is not None and flag != "--mjcf":
            cmd += [flag, str(v)]
    if args.realtime:
        cmd.append("--realtime")
    if video:
        cmd.append("--video")
    return cmd


def interactive_session(args, exported: Path, mjcf: Path, out: Path) -> int:
    """Redis + a real-time sim server in the background, the keyboard planner in this terminal."""
    import redis  # noqa: PLC0415

    from twist_lmo.sim2sim import protocol as P  # noqa: PLC0415

    server = sim = None
    url = args.redis_url
    prefix = f"twist_lmo:sim2sim:interactive:{os.getpid()}"
    try:
        if not url:
            server = LocalRedis().start(nice=args.nice, rt=args.rt_priority)
            url = server.url
        common = ["--exported", str(exported), "--redis-url", url, "--prefix", prefix, "--out", str(out)]
        pre = (lambda: set_priority(args.nice, args.rt_priority)) if (args.nice or args.rt_priority) else None
        with open(out / "sim.stderr", "w") as err:
            sim = subprocess.Popen(sim_command(args, common, mjcf, args.video), cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=err,
                                   preexec_fn=pre)
        rc = subprocess.call([sys.executable, "-m", "twist_lmo.sim2sim.command_server", "--exported", str(exported), "--redis-url", url,
                              "--prefix", prefix, "--interactive"], cwd=PROJECT_ROOT)
        try:
            redis.Redis.from_url(url).rpush(P.Keys(prefix).ctl, P.encode(P.header("shutdown", "sim2sim-run", 1, time.time())))
        except redis.RedisError:
            pass
        print(f"logs: {out}")
        return rc
    except RedisUnavailable as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        if sim is not None:
            try:
                sim.wait(10)
            except subprocess.TimeoutExpired:
                _stop(sim)
        if server is not None:
            server.close()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        exported, root, label = resolve_target(args.target)
        facts = load_facts(exported)
        suites = load_suites(args.suite or DEFAULT_SUITES, facts.spec, args.scenario)
        if args.seeds < 1:
            raise ValueError("--seeds must be >= 1")
        for flag in ("workers", "robots"):
            if getattr(args, flag) is not None and getattr(args, flag) < 1:
                raise ValueError(f"--{flag} must be >= 1")
        if args.mjcf:
            mjcf = Path(args.mjcf).resolve()
        elif not facts.mjcf:
            raise MetadataError(f"{facts.path}: no robot.mjcf; give --mjcf")
        else:
            mjcf = Path(facts.mjcf) if Path(facts.mjcf).is_absolute() else PROJECT_ROOT / facts.mjcf
        # the model and the joint mapping are checked here, before any process starts
        World(facts, mjcf, Physics(args.physics_dt, args.integrator, args.solver, args.cone, args.iterations, args.ls_iterations))
        if args.rt_priority and not (args.realtime or args.interactive):
            raise ValueError("--rt-priority is for --realtime (a lockstep run at SCHED_FIFO would starve the machine)")
        if not 0 <= args.rt_priority <= 99:
            raise ValueError("--rt-priority must be 1-99 (0 = off)")
    except (MetadataError, SuiteError, WorldError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.interactive:
        args.realtime = True
    mode = "interactive" if args.interactive else ("realtime" if args.realtime else "lockstep")
    name = args.run or time.strftime("%Y%m%d-%H%M%S") + f"-{mode}"
    out = Path(args.out) if args.out else root / "sim2sim" / name
    out.mkdir(parents=True, exist_ok=True)
    if args.interactive:
        return interactive_session(args, exported, mjcf, out)
    horizon = sum(sc.max_duration_s for s in suites for sc in s.scenarios) * args.seeds
    timeout = args.timeout_s or (horizon * 1.5 + 120 if args.realtime else horizon / 2 + 120)

    jobs = sum(len(s.scenarios) for s in suites) * args.seeds
    # lockstep: one pair per core, each sim server hosting several robots so that a tick's wake-ups and round trips
    # are shared by all of them (docs/protocol.md, "Workers and robots", has the measurements behind these defaults)
    workers = args.workers if args.workers is not None else (1 if args.realtime else (os.cpu_count() or 1))
    workers = max(1, min(workers, jobs))
    jobs_per_worker = -(-jobs // workers)  # more robots than that would idle
    robots = args.robots if args.robots is not None else (1 if args.realtime else MAX_ROBOTS)
    robots = max(1, min(robots, jobs_per_worker))
    server = None
    procs: list[tuple[subprocess.Popen, subprocess.Popen]] = []
    t0 = time.monotonic()
    note = ""
    redis_cpu = None
    try:
        if args.redis_url:
            url = args.redis_url
        else:
            server = LocalRedis().start(nice=args.nice, rt=args.rt_priority)
            url = server.url
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        if args.video:
            env.setdefault("MUJOCO_GL", "egl")
        pre = (lambda: set_priority(args.nice, args.rt_priority)) if (args.nice or args.rt_priority) else None
        print(f"sim2sim {mode}: {label} -> {out} (Redis {url}, {workers} worker{'s' if workers > 1 else ''} x {robots} robot{'s' if robots > 1 else ''})", flush=True)
        for w in range(workers):
            wout = out if workers == 1 else out / f"w{w}"
            wout.mkdir(parents=True, exist_ok=True)
            prefix = f"twist_lmo:sim2sim:{name}:{os.getpid()}:w{w}"
            common = ["--exported", str(exported), "--redis-url", url, "--prefix", prefix, "--out", str(wout), "--robots", str(robots)]
            sim_cmd = sim_command(args, common, mjcf, video=args.video and w == 0)
            cmd_cmd = [sys.executable, "-m", "twist_lmo.sim2sim.command_server", *common, "--shutdown-sim", "--seeds", str(args.seeds),
                       "--shard", f"{w}/{workers}"]
            for x in args.suite or DEFAULT_SUITES:
                cmd_cmd += ["--suite", x]
            for x in args.scenario or []:
                cmd_cmd += ["--scenario", x]
            with open(wout / "sim.stderr", "w") as e1, open(wout / "cmd.stderr", "w") as e2:  # tracebacks, if any
                sim = subprocess.Popen(sim_cmd, env=env, cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=e1, preexec_fn=pre)
                cmd = subprocess.Popen(cmd_cmd, env=env, cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=e2, preexec_fn=pre)
            procs.append((sim, cmd))
        while not note:
            if all(c.poll() is not None for _, c in procs):
                break
            for w, (sim, cmd) in enumerate(procs):
                if sim.poll() is not None and cmd.poll() is None:
                    try:  # a sim told to shut down may exit before its command server has finished writing
                        cmd.wait(0 if sim.returncode else 20)
                    except subprocess.TimeoutExpired:
                        note = f"the sim server{f' of worker {w}' if workers > 1 else ''} exited with {sim.returncode} before the suites were done"
            if time.monotonic() - t0 > timeout:
                note = f"timed out after {timeout:.0f} s"
            time.sleep(0.1)
        for sim, cmd in procs:
            if cmd.poll() is None:
                _stop(cmd)
        for sim, _ in procs:
            try:
                sim.wait(20)
            except subprocess.TimeoutExpired:
                _stop(sim)
    except RedisUnavailable as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        note = "interrupted"
    finally:
        for sim, cmd in procs:
            _stop(cmd)
            _stop(sim)
        if server is not None:
            redis_cpu = server.cpu_s()
            server.close()

    wdirs = [out] if workers == 1 else [out / f"w{w}" for w in range(workers)]
    cmd_res = R.merge_cmd_results([_load(d / "cmd_results.json") for d in wdirs])
    sim_sum = R.merge_sim_summaries([_load(d / "sim_summary.json") for d in wdirs])
    if workers > 1:
        R.merge_csv([d / "sim_ticks.csv" for d in wdirs], out / "sim_ticks.csv", worker_column=True)
        R.merge_csv([d / "cmd_ticks.csv" for d in wdirs], out / "cmd_ticks.csv", worker_column=False)
    if not note:
        bad = [c.returncode for _, c in procs if c.returncode not in (0, 1)]
        if bad or not procs:
            note = f"the command server exited with {bad[0] if bad else None}"
    expected = [{"name": s.name, "path": str(s.path), "scenarios": [sc.name for sc in s.scenarios]} for s in suites]
    report = R.build_report(cmd_res, sim_sum, expected, note)
    report["sim2sim"].update({"exported": str(exported), "mode": mode, "workers": workers, "robots_per_worker": robots, "nice": args.nice, "rt_priority": args.rt_priority,
                              "total_wall_s": round(time.monotonic() - t0, 2), "redis_cpu_s": redis_cpu})
    plots, why = ([], "plots off") if args.no_plots else R.plot(out)
    if why:
        report["sim2sim"]["plots"] = why
    comparison = None
    other = Path(args.compare) if args.compare else R.find_inprocess(exported, facts.raw)
    if other and other.is_file():
        comparison = (json.loads(other.read_text()), str(other))
    verdict = "PASS" if report["passed"] else "FAIL"
    header = f"# sim2sim {label}: {verdict} ({mode})" + (f"\n\n**Incomplete: {note}.**" if note else "")
    R.write(report, out, header, comparison, plots)
    print(format_report(report))
    for line in R.summary_lines(report):
        print(line)
    if note:
        print(f"error: {note}", file=sys.stderr)
        for d in wdirs:
            for log in ("sim.log", "sim.stderr", "cmd.log", "cmd.stderr"):
                print(f"--- {d / log} (tail) ---\n{_tail(d / log)}", file=sys.stderr)
    print(f"report: {out / 'report.md'}")
    if note:
        return 2
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
