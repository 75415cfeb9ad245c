"""Command server: ``python -m twist_lmo.sim2sim.command_server --exported DIR [--suite PATH ...] [--interactive]``.

Plays scenario suites (the evaluation's YAML format) as a planner does: for each scenario × seed it asks the sim
server to reset the robot, then answers every published robot state with the next command of a ScenarioPlayer —
closed-loop on that state (the stop is sent when the remaining distance is within the braking distance), with the
scenario's upper-body targets, payloads and pushes — and scores the run with the evaluation's metrics. Writes
``cmd_ticks.csv`` and ``cmd_results.json`` into --out. ``--interactive`` drives the robot from the keyboard instead.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import select
import sys
import time
from pathlib import Path

import numpy as np

from twist_lmo.commands import label_primitive
from twist_lmo.robot import UPPER_JOINTS
from twist_lmo.scenario import RobotSample, ScenarioPlayer
from twist_lmo.sim2sim import protocol as P
from twist_lmo.sim2sim.metadata import ExportFacts, MetadataError, load_facts
from twist_lmo.sim2sim.redis_util import Down, Link, Refused
from twist_lmo.sim2sim.sim_server import Logger
from twist_lmo.suite import SuiteError, load_suite
from twist_lmo.upper_body import CLIP_NAMES, clip_pose

DEFAULT_SUITES = ("cfg/suites/lmo_basic.yaml", "cfg/suites/wbvla_table3.yaml")
CMD_COLUMNS = (
    "suite", "scenario", "seed", "episode", "tick", "t", "state_seq", "fallback", "primitive", "u_x", "u_y", "u_yaw", "u_h",
    "goal_x", "goal_y", "goal_yaw", "x", "y", "yaw", "height", "com_x", "com_y", "torso_w", "touchdowns", "fell",
)


class SimSilent(RuntimeError):
    pass


def write_text(path: Path, text: str) -> None:
    """Atomic (temp file + rename): a reader never sees half a file (twist_lmo.runs has one too, but imports torch)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def sample_of(st: P.State) -> RobotSample:
    return RobotSample(
        xy=st.xy.copy(), yaw=st.yaw, planar_speed=st.planar_speed, yaw_rate=st.yaw_rate, height=st.height,
        com_xy=st.com_xy.copy(), torso_ang_vel=st.torso_ang_vel.copy(), touchdowns=st.touchdowns, fell=st.fell,
    )


class Planner:
    """The Redis side of a planner: states in, commands and control messages out, both validated."""

    def __init__(self, args, facts: ExportFacts, link: Link, log: Logger):
        self.args = args
        self.facts = facts
        self.link = link
        self.log = log
        self.keys = P.Keys(args.prefix)
        self.spec = facts.spec
        self.src = f"planner-{os.getpid()}-{random.getrandbits(24):06x}"
        self.seq = 0
        self.state_gate: dict[str, int] = {}
        self.rejected = {r: 0 for r in P.REASONS}
        self.upper_default = facts.default_joint_pos[facts.upper_idx]
        lim = P.Limits.from_facts(facts)
        self.upper_low, self.upper_high = np.asarray(lim.upper_low) + 2e-6, np.asarray(lim.upper_high) - 2e-6
        self.ub_index = [UPPER_JOINTS.index(n) if n in UPPER_JOINTS else -1 for n in facts.upper_joint_names]
        self.mode: str | None = None
        self.sim_src: str | None = None
        self.outbox: bytes | None = None  # a command sent with the next state read
        self.cmd_pushes = 0  # pushes to the command list, for its trim (protocol.rpush_capped)

    def upper_targets(self, deviation: np.ndarray | None) -> np.ndarray | None:
        """Absolute upper-body targets (export's order) from a deviation in UPPER_JOINTS order, clipped to range."""
        if deviation is None:
            return None
        dev = np.array([deviation[i] if i >= 0 else 0.0 for i in self.ub_index])
        return np.clip(self.upper_default + dev, self.upper_low, self.upper_high)

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def push(self, key: str, raw: bytes, blocking: bool = True) -> None:
        """RPUSH (capped list); blocking: retried through outages for up to --sim-timeout-s, then Down."""

        def op(r):
            p = r.pipeline(transaction=False)
            P.rpush_capped(p, key, raw)
            return p.execute()

        if blocking:
            self.link.wait(op, give_up_at=time.monotonic() + self.args.sim_timeout_s)
        else:
            try:
                self.link.call(op)
            except Down:
                pass

    def command_bytes(self, episode: int, st: P.State | None, u, primitive: str, ub=None, payload=(0.0, 0.0, 0.0),
                      wrench=(0.0,) * 6, scenario=None) -> bytes:
        msg = P.command_message(self.src, self._next_seq(), time.time(), episode, st.seq if st else 0, st.sim_t if st else 0.0,
                                u, primitive, ub, payload, wrench, scenario)
        return P.encode(msg)

    def control(self, kind: str, **fields) -> None:
        msg = P.header(kind, self.src, self._next_seq(), time.time())
        msg.update(fields)
        self.push(self.keys.ctl, P.encode(msg))

    def parse(self, raw) -> P.State | None:
        try:
            try:
                st = P.parse_state(raw, self.args.max_message_bytes)
            except P.Invalid:
                raise
            except Exception as e:  # noqa: BLE001 (a message must never stop the planner)
                raise P.Invalid("malformed", f"unexpected {type(e).__name__}: {e}") from None
        except P.Invalid as e:
            n = self.rejected[e.reason] = self.rejected[e.reason] + 1
            if n <= 20 or n % 100 == 0:
                self.log(f"rejected state #{n} ({e.reason}): {e.detail[:200]}")
            return None
        self.mode = st.mode
        self.sim_src = st.src
        return st

    def next_state(self, timeout: float) -> P.State | None:
        """The next state from the list (BLPOP); a command in the outbox goes out first, in the same round trip."""
        timeout = max(timeout, 0.001)

        def op(r):
            if self.outbox is None:
                return r.blpop([self.keys.state], timeout=timeout)
            p = r.pipeline(transaction=False)
            self.cmd_pushes += 1
            P.rpush_capped(p, self.keys.cmd, self.outbox, self.cmd_pushes)
            p.blpop([self.keys.state], timeout=timeout)
            item = p.execute()[-1]
            self.outbox = None
            return item

        try:
            item = self.link.call(op, measure=False)
        except Refused:
            self.link.repair([self.keys.state, self.keys.cmd])
            time.sleep(0.01)
            return None
        except Down:
            time.sleep(min(max(self.link.next_try - time.monotonic(), 0.0), timeout) + 0.001)
            return None
        return self.parse(item[1]) if item else None

    def latest_state(self) -> P.State | None:
        try:
            raw = self.link.call(lambda r: r.get(self.keys.state_latest))
        except Down:
            return None
        return self.parse(raw) if raw else None

    def wait_for_sim(self, timeout: float) -> P.State:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.latest_state()
            if st is not None:
                return st
            time.sleep(0.05)
        raise SimSilent(f"no robot state on '{self.keys.state_latest}' within {timeout:g} s: is the sim server running on {self.link.url}?")


class SuitePlayer(Planner):
    def __init__(self, args, facts, link, log):
        super().__init__(args, facts, link, log)
        self.out = Path(args.out) if args.out else None
        self.csv = None
        if self.out:
            self.out.mkdir(parents=True, exist_ok=True)
            self._csv_file = open(self.out / "cmd_ticks.csv", "w", newline="")
            self.csv = csv.writer(self._csv_file)
            self.csv.writerow(CMD_COLUMNS)
        self.episode = 0
        self.reset_resends = 0
        self.states_missed = 0
        self.heartbeats = 0

    def reset(self, scenario: str, seed: int) -> P.State:
        """Ask for a fresh robot (idempotent: re-sent every second until the sim answers with the new episode)."""
        self.episode += 1
        ep = self.episode
        deadline = time.monotonic() + self.args.sim_timeout_s
        while time.monotonic() < deadline:
            self.control("reset", episode=ep, scenario=scenario[:128], seed=int(seed))
            resend = time.monotonic() + 1.0
            while time.monotonic() < min(resend, deadline):
                st = self.next_state(0.2)
                if st is not None and st.episode == ep:
                    self.state_gate = {st.src: st.seq}
                    return st
            self.reset_resends += 1
        raise SimSilent(f"the sim server did not start episode {ep} ({scenario}) within {self.args.sim_timeout_s:g} s")

    def play(self, suite_name: str, scenario, seed: int) -> dict:
        st = self.reset(scenario.name, seed)
        ep = st.episode
        player = ScenarioPlayer(scenario, self.spec, st.xy, st.yaw, seed=seed)
        cap = int((scenario.max_duration_s + 5.0) / self.facts.control_dt)
        fallback_ticks = 0
        last = st
        last_tick = st.tick
        last_state_wall = time.monotonic()
        realtime = st.mode == "realtime"
        answered_seq, answer = self._answer(player, ep, st, scenario.name)
        while True:
            st = self.next_state(self.facts.control_dt if realtime else 0.5)
            now = time.monotonic()
            if st is None:
                if now - last_state_wall > self.args.sim_timeout_s:
                    raise SimSilent(f"no robot state for {self.args.sim_timeout_s:g} s during {scenario.name}")
                if realtime:  # keep the command fresh at the control rate; blind for too long: stop
                    self.heartbeats += 1
                    blind = now - last_state_wall > self.args.blind_stop_s
                    tick = player.command()
                    u = np.array([0.0, 0.0, 0.0, tick.u[3]]) if blind else tick.u
                    raw = self.command_bytes(ep, last, u, "stabilize" if blind else tick.primitive, self.upper_targets(tick.upper_body),
                                             tick.payload, np.zeros(6) if blind else tick.wrench, scenario.name)
                    self.push(self.keys.cmd, raw, blocking=False)
                continue
            if st.episode != ep:
                continue
            prev = self.state_gate.get(st.src)
            if prev is not None and st.seq <= prev:
                if st.seq == answered_seq:  # the sim re-published: our answer may be lost, send it again
                    self.push(self.keys.cmd, answer, blocking=False)
                continue
            self.state_gate[st.src] = st.seq
            last_state_wall = now
            if st.tick % 10 == 0:
                self.link.probe()
            if st.tick <= last_tick:
                continue
            gap = st.tick - last_tick - 1
            if gap > 0:  # states lost (e.g. a Redis restart): keep the planner's clock on the sim's
                self.states_missed += gap
            for _ in range(gap + 1):
                player.observe(sample_of(st))
            last_tick = st.tick
            last = st
            if st.fallback is not None:
                fallback_ticks += 1
            self._log_tick(suite_name, scenario.name, seed, ep, player, st)
            if player.done:
                break
            if st.tick >= cap:
                player.timed_out = True
                self.log(f"{scenario.name}: no end after {cap} ticks")
                break
            answered_seq, answer = self._answer(player, ep, st, scenario.name)
        m = player.metrics()
        passed, failures = player.passed(m)
        m["fallback_ticks"] = fallback_ticks
        m["ticks"] = last_tick
        return {"suite": suite_name, "scenario": scenario.name, "seed": seed, "metrics": m, "passed": passed, "failures": failures,
                "thresholds": scenario.thresholds}

    def _answer(self, player: ScenarioPlayer, ep: int, st: P.State, name: str) -> tuple[int, bytes]:
        tick = player.command()
        raw = self.command_bytes(ep, st, tick.u, tick.primitive, self.upper_targets(tick.upper_body), tick.payload, tick.wrench, name)
        self.outbox = raw
        return st.seq, raw

    def _log_tick(self, suite: str, name: str, seed: int, ep: int, p: ScenarioPlayer, st: P.State) -> None:
        if not self.csv:
            return
        self.csv.writerow([
            suite, name, seed, ep, st.tick, f"{st.sim_t:.3f}", st.seq, st.fallback or "", p.segment.primitive,
            *[f"{x:g}" for x in st.u], f"{p.goal_xy[0]:.5f}", f"{p.goal_xy[1]:.5f}", f"{p.goal_yaw:.5f}",
            f"{st.xy[0]:.5f}", f"{st.xy[1]:.5f}", f"{st.yaw:.5f}", f"{st.height:.5f}", f"{st.com_xy[0]:.5f}", f"{st.com_xy[1]:.5f}",
            f"{float(np.linalg.norm(st.torso_ang_vel)):.4f}", st.touchdowns, int(st.fell),
        ])

    def run(self, suites, seeds: int) -> dict:
        first = self.wait_for_sim(self.args.sim_timeout_s)
        self.episode = first.episode
        self.log(f"planner {self.src}: sim server {first.src} ({first.mode}), {sum(len(s.scenarios) for s in suites)} scenarios x {seeds} seeds"
                 + (f", shard {self.args.shard[0]} of {self.args.shard[1]}" if self.args.shard[1] > 1 else ""))
        results = []
        t0 = time.monotonic()
        self.cpu0 = time.process_time()
        jobs = shard_jobs(suites, seeds, *self.args.shard)
        try:
            for suite, sc, k in jobs:
                r = self.play(suite.name, sc, k)
                r["suite_path"] = str(suite.path)
                results.append(r)
                self._write(suites, seeds, results, t0)  # after every job: a run cut short keeps what it did
                m = r["metrics"]
                self.log(f"{suite.name}/{sc.name} seed {k}: {'pass' if r['passed'] else 'FAIL'} "
                         f"pos {m['position_error_m']:.3f} m, heading {m['heading_error_rad']:.3f} rad, fallback ticks {m['fallback_ticks']}"
                         + (f" ({'; '.join(r['failures'])})" if r["failures"] else ""))
        finally:
            if self.args.shutdown_sim:
                try:
                    self.control("shutdown")
                except Down:
                    pass
            if self.csv:
                self._csv_file.close()
        return self._write(suites, seeds, results, t0)

    def _write(self, suites, seeds: int, results: list, t0: float) -> dict:
        out = {
            "seeds": seeds,
            "wall_s": round(time.monotonic() - t0, 2),
            "suites": [{"name": s.name, "path": str(s.path), "scenarios": [sc.name for sc in s.scenarios]} for s in suites],
            "results": results,
            "planner": {"src": self.src, "rejected_states": self.rejected, "reset_resends": self.reset_resends,
                        "states_missed": self.states_missed, "heartbeats": self.heartbeats, "redis": self.link.stats(),
                        "cpu_s": round(time.process_time() - self.cpu0, 3)},
        }
        if self.out:
            write_text(self.out / "cmd_results.json", json.dumps(out, indent=1))
        return out


def shard_jobs(suites, seeds: int, index: int = 0, count: int = 1) -> list:
    """The (suite, scenario, seed) jobs of shard ``index`` of ``count``: longest first onto the least loaded shard,
    played in suite order (every shard computes the same split)."""
    jobs = [(s, sc, k) for s in suites for sc in s.scenarios for k in range(seeds)]
    if count <= 1:
        return jobs
    load = [0.0] * count
    owner = {}
    for i in sorted(range(len(jobs)), key=lambda i: -jobs[i][1].max_duration_s):
        w = min(range(count), key=lambda j: (load[j], j))
        owner[i] = w
        load[w] += jobs[i][1].max_duration_s
    return [j for i, j in enumerate(jobs) if owner[i] == index]


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must be I/N, got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise argparse.ArgumentTypeError(f"--shard I/N needs 0 <= I < N, got {text!r}")
    return i, n


# --- keyboard ---------------------------------------------------------------------------------------------------
KEYS_HELP = (
    "w/s forward/back  a/d left/right  q/e turn left/right  space stop  c squat/stand  +/- height  "
    "1-4 arms: " + ", ".join(CLIP_NAMES) + "  0 arms default  r reset robot  x quit"
)


class KeyPlanner:
    """Keyboard state → LMO command: one key sets one axis's flag; space clears all; the rest as in KEYS_HELP."""

    def __init__(self, spec):
        self.spec = spec
        self.u = np.array([0.0, 0.0, 0.0, spec.stand_height])
        self.pose: str | None = None
        self.reset_requested = False

    def press(self, ch: str) -> bool:
        """Apply one key; False means quit."""
        axes = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "q": (2, 1), "e": (2, -1)}
        lo, hi = self.spec.height_range
        if ch in axes:
            i, v = axes[ch]
            self.u[i] = v
        elif ch == " ":
            self.u[:3] = 0.0
        elif ch == "c":
            self.u[3] = lo if self.u[3] > (lo + hi) / 2 else hi
        elif ch in "+=":
            self.u[3] = min(self.u[3] + 0.02, hi)
        elif ch in "-_":
            self.u[3] = max(self.u[3] - 0.02, lo)
        elif ch in "1234":
            self.pose = CLIP_NAMES[int(ch) - 1]
        elif ch == "0":
            self.pose = None
        elif ch == "r":
            self.reset_requested = True
        elif ch in ("x", "\x03", "\x04"):
            return False
        return True

    @property
    def primitive(self) -> str:
        return label_primitive(self.u, self.spec)

    def deviation(self) -> np.ndarray | None:
        return None if self.pose is None else clip_pose(self.pose)


def interactive(args, facts: ExportFacts, link: Link, log: Logger) -> int:
    import termios  # noqa: PLC0415
    import tty  # noqa: PLC0415

    if not sys.stdin.isatty():
        log("error: --interactive needs a terminal on stdin")
        return 2
    planner = Planner(args, facts, link, log)
    keys = KeyPlanner(facts.spec)
    st = planner.wait_for_sim(args.sim_timeout_s)
    episode = st.episode + 1
    planner.control("reset", episode=episode, scenario="interactive", seed=0)
    print(KEYS_HELP + "\r", flush=True)
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    next_t = time.monotonic()
    try:
        while True:
            timeout = max(0.0, next_t - time.monotonic())
            ready, _, _ = select.select([sys.stdin], [], [], timeout)
            if ready:
                if not keys.press(os.read(fd, 1).decode(errors="replace")):
                    break
                if keys.reset_requested:
                    keys.reset_requested = False
                    episode += 1
                    planner.control("reset", episode=episode, scenario="interactive", seed=0)
                continue
            next_t += facts.control_dt
            latest = planner.latest_state()
            if latest is not None:
                st = latest
            raw = planner.command_bytes(episode, st, keys.u, keys.primitive, planner.upper_targets(keys.deviation()))
            planner.push(planner.keys.cmd, raw, blocking=False)
            sys.stdout.write(
                f"\r u={keys.u.round(2).tolist()} {keys.primitive:<14} arms={keys.pose or 'default':<13} "
                f"x={st.xy[0]:+.2f} y={st.xy[1]:+.2f} yaw={np.degrees(st.yaw):+6.1f} h={st.height:.3f} "
                f"{'FALLBACK ' + st.fallback if st.fallback else '':<20}"
            )
            sys.stdout.flush()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        print()
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.sim2sim.command_server", description=__doc__.splitlines()[0])
    p.add_argument("--exported", required=True, help="exported policy folder (its policy.json gives the command spec)")
    p.add_argument("--redis-url", default=os.environ.get("REDIS_URL", "redis://127.0.0.1:6379/0"))
    p.add_argument("--prefix", default="twist_lmo:sim2sim")
    p.add_argument("--suite", action="append", default=None, help=f"suite YAML (repeatable; default {', '.join(DEFAULT_SUITES)})")
    p.add_argument("--scenario", action="append", default=None, help="only these scenarios (repeatable)")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--shard", type=_shard, default=(0, 1), help="play only shard I of N of the scenario x seed jobs (parallel workers)")
    p.add_argument("--interactive", action="store_true", help="drive from the keyboard (" + KEYS_HELP + ")")
    p.add_argument("--shutdown-sim", action="store_true", help="tell the sim server to stop when the suites are done")
    p.add_argument("--sim-timeout-s", type=float, default=60.0, help="give up when the sim server is silent this long")
    p.add_argument("--blind-stop-s", type=float, default=0.25, help="real time: send stop when no state came for this long")
    p.add_argument("--max-message-bytes", type=int, default=P.MAX_MESSAGE_BYTES)
    p.add_argument("--out", default=None, help="folder for cmd_ticks.csv, cmd_results.json, cmd.log")
    return p


def load_suites(paths, spec, only=None):
    """The suites (eval's format), refused up front where a scenario needs more than the protocol carries."""
    suites = [load_suite(s, spec) for s in paths]
    lim = P.Limits(spec, (), ())
    for s in suites:
        for sc in s.scenarios:
            lo, hi = lim.payload_kg
            if not all(lo <= x <= hi for x in sc.payload):
                raise SuiteError(f"{s.path.name}: scenario '{sc.name}': payloads {list(sc.payload)} kg outside the protocol's [{lo:g}, {hi:g}]")
            f, tq = float(sc.pushes.get("force_n", 0.0)), abs(float(sc.pushes.get("torque_nm", 0.0)))
            if f > lim.max_force_n or tq > lim.max_torque_nm:
                raise SuiteError(f"{s.path.name}: scenario '{sc.name}': pushes above the protocol's {lim.max_force_n:g} N / {lim.max_torque_nm:g} N m")
    if only:
        from dataclasses import replace  # noqa: PLC0415

        known = {sc.name for s in suites for sc in s.scenarios}
        unknown = [n for n in only if n not in known]
        if unknown:
            raise SuiteError(f"unknown scenarios {unknown} (known: {sorted(known)})")
        suites = [replace(s, scenarios=tuple(sc for sc in s.scenarios if sc.name in only)) for s in suites]
        suites = [s for s in suites if s.scenarios]
    return suites


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    log = Logger(out / "cmd.log" if out else None, "cmd")
    try:
        facts = load_facts(args.exported)
        if args.seeds < 1:
            raise ValueError("--seeds must be >= 1")
        suites = None if args.interactive else load_suites(args.suite or DEFAULT_SUITES, facts.spec, args.scenario)
    except (MetadataError, SuiteError, ValueError) as e:
        log(f"error: {e}")
        return 2
    link = Link(args.redis_url, "planner", socket_timeout=2.0, log=log)
    try:
        if args.interactive:
            return interactive(args, facts, link, log)
        res = SuitePlayer(args, facts, link, log).run(suites, args.seeds)
    except (SimSilent, Down) as e:
        log(f"error: {e}")
        return 3
    except KeyboardInterrupt:
        return 130
    finally:
        link.close()
    return 0 if all(r["passed"] for r in res["results"]) else 1


if __name__ == "__main__":
    sys.exit(main())
