"""Command server: ``python -m twist_lmo.sim2sim.command_server --exported DIR [--suite PATH ...] [--interactive]``.

Plays scenario suites (the evaluation's YAML format) as a planner does: for each scenario × seed it asks the sim
server to reset the robot, then answers every published robot state with the next command of a ScenarioPlayer —
closed-loop on that state (the stop is sent when the remaining distance is within the braking distance), with the
scenario's upper-body targets, payloads and pushes — and scores the run with the evaluation's metrics. With
``--robots K`` it drives the K robots of a sim server started with the same ``--robots K`` at once, its jobs split
between them. Writes ``cmd_ticks.csv`` and ``cmd_results.json`` into --out. ``--interactive`` drives the robot from
the keyboard instead.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import random
import select
import sys
import time
from pathlib import Path

import numpy as np

from twist_lmo.commands import label_primitive
from twist_lmo.files import write_text
from twist_lmo.robot import UPPER_JOINTS
from twist_lmo.scenario import RobotSample, ScenarioPlayer
from twist_lmo.sim2sim import protocol as P
from twist_lmo.sim2sim.metadata import ExportFacts, MetadataError, load_facts
from twist_lmo.sim2sim.redis_util import Down, Link, Refused
from twist_lmo.sim2sim.sim_server import Logger, robot_keys
from twist_lmo.suite import DEFAULT_SUITES, PUSH_BODIES, SuiteError, load_suite, require_distinct_names
from twist_lmo.upper_body import CLIP_NAMES, clip_pose

CMD_COLUMNS = (
    "suite", "scenario", "seed", "episode", "tick", "t", "state_seq", "fallback", "primitive", "u_x", "u_y", "u_yaw", "u_h",
    "goal_x", "goal_y", "goal_yaw", "x", "y", "yaw", "height", "com_x", "com_y", "torso_w", "touchdowns", "fell",
)


class SimSilent(RuntimeError):
    pass


def sample_of(st: P.State) -> RobotSample:
    return RobotSample(
        xy=st.xy.copy(), yaw=st.yaw, planar_speed=st.planar_speed, yaw_rate=st.yaw_rate, height=st.height,
        com_xy=st.com_xy.copy(), torso_ang_vel=st.torso_ang_vel.copy(), touchdowns=st.touchdowns, fell=st.fell,
    )


class Planner:
    """The Redis side of a planner: states in, commands and control messages out, both validated."""

    def __init__(self, args, facts: ExportFacts, link: Link, log: Logger, keys: P.Keys | None = None):
        self.args = args
        self.facts = facts
        self.link = link
        self.log = log
        self.keys = keys or P.Keys(args.prefix)
        self.spec = facts.spec
        self.src = f"planner-{os.getpid()}-{random.getrandbits(24):06x}"
        self.seq = 0
        self.state_gate: dict[str, int] = {}
        self.rejected = {r: 0 for r in P.REASONS}
        self.upper_default = facts.default_joint_pos[facts.upper_idx]
        lim = P.Limits.from_facts(facts)
        self.upper_low, self.upper_high = np.asarray(lim.upper_low) + 2e-6, np.asarray(lim.upper_high) - 2e-6
        self.ub_index = [UPPER_JOINTS.index(n) if n in UPPER_JOINTS else -1 for n in facts.upper_joint_names]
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
        return st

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


class Lane(Planner):
    """One robot's planner inside a SuitePlayer: its share of the scenario x seed jobs, played one after the other.

    A state machine the player's loop drives: ``on_state`` with every state of its robot, ``on_clock`` after every
    round trip; what it sends waits in ``outgoing`` for the player's next round trip.
    """

    def __init__(self, args, facts, link, log, keys: P.Keys, jobs: list, results: dict, csv_writer=None):
        super().__init__(args, facts, link, log, keys)
        self.jobs = list(jobs)  # [(order, suite, scenario, seed)]
        self.results = results  # order -> result, shared by the player's lanes
        self.csv = csv_writer
        self.outgoing: list[tuple[str, bytes, int]] = []  # (key, message, pushes for the trim)
        self.phase = "start"
        self.episode = 0
        self.reset_resends = 0
        self.states_missed = 0
        self.heartbeats = 0

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def queue(self, key: str, raw: bytes) -> None:
        if key == self.keys.cmd:
            self.cmd_pushes += 1
            self.outgoing.append((key, raw, self.cmd_pushes))
        else:
            self.outgoing.append((key, raw, 0))

    def queue_control(self, kind: str, **fields) -> None:
        msg = P.header(kind, self.src, self._next_seq(), time.time())
        msg.update(fields)
        self.queue(self.keys.ctl, P.encode(msg))

    def start(self, first: P.State, now: float) -> None:
        self.episode = first.episode
        self._next_job(now)

    # --- one job: reset, then play ------------------------------------------------------------------------------------
    def _next_job(self, now: float) -> None:
        if not self.jobs:
            self.phase = "done"
            if self.args.shutdown_sim:
                self.queue_control("shutdown")
            return
        self.job = self.jobs.pop(0)
        self.episode += 1
        self.phase = "reset"
        self.reset_deadline = now + self.args.sim_timeout_s
        self._send_reset(now)

    def _send_reset(self, now: float) -> None:
        """Ask for a fresh robot (idempotent: re-sent every second until the sim answers with the new episode)."""
        _, _, scenario, seed = self.job
        self.queue_control("reset", episode=self.episode, scenario=scenario.name[:128], seed=int(seed))
        self.reset_resend_at = now + 1.0

    def _begin(self, st: P.State, now: float) -> None:
        _, _, scenario, seed = self.job
        self.state_gate = {st.src: st.seq}
        self.player = ScenarioPlayer(scenario, self.spec, st.xy, st.yaw, seed=seed)
        self.cap = int((scenario.max_duration_s + 5.0) / self.facts.control_dt)
        self.fallback_ticks = 0
        self.last = st
        self.last_tick = st.tick
        self.last_state_wall = self.last_sent_wall = now
        self.realtime = st.mode == "realtime"
        self.phase = "play"
        self._answer(st, now)

    def on_state_raw(self, raw, now: float) -> None:
        """One message from the state list (a refused one is counted and logged by ``parse``)."""
        st = self.parse(raw)
        if st is not None:
            self.on_state(st, now)

    def on_state(self, st: P.State, now: float) -> None:
        if self.phase == "reset":
            if st.episode == self.episode:
                self._begin(st, now)
            return
        if self.phase != "play" or st.episode != self.episode:
            return
        prev = self.state_gate.get(st.src)
        if prev is not None and st.seq <= prev:
            if st.seq == self.answered_seq:  # the sim re-published: our answer may be lost, send it again
                self.queue(self.keys.cmd, self.answer)
            return
        self.state_gate[st.src] = st.seq
        self.last_state_wall = now
        if st.tick <= self.last_tick:
            return
        gap = st.tick - self.last_tick - 1
        sample = sample_of(st)
        if gap > 0:  # states lost (e.g. a Redis restart): keep the planner's clock on the sim's, with this state's pose
            self.states_missed += gap  # and no touchdowns for the lost ticks (this one's are its own)
            for _ in range(gap):
                self.player.observe(dataclasses.replace(sample, touchdowns=0))
        self.player.observe(sample)
        self.last_tick = st.tick
        self.last = st
        if st.fallback is not None:
            self.fallback_ticks += 1
        self._log_tick(st)
        _, _, scenario, _ = self.job
        if not self.player.done and st.tick >= self.cap:
            self.player.timed_out = True
            self.log(f"{scenario.name}: no end after {self.cap} ticks")
        if self.player.done or self.player.timed_out:
            self._finish(now)
        else:
            self._answer(st, now)

    def on_clock(self, now: float) -> None:
        """Resend a reset, keep a real-time command fresh, or give up on a silent sim."""
        if self.phase == "reset":
            if now >= self.reset_deadline:
                raise SimSilent(f"the sim server did not start episode {self.episode} ({self.job[2].name}) within {self.args.sim_timeout_s:g} s")
            if now >= self.reset_resend_at:
                self.reset_resends += 1
                self._send_reset(now)
        elif self.phase == "play":
            if now - self.last_state_wall > self.args.sim_timeout_s:
                raise SimSilent(f"no robot state for {self.args.sim_timeout_s:g} s during {self.job[2].name}")
            if self.realtime and now - max(self.last_state_wall, self.last_sent_wall) >= self.facts.control_dt:
                self.heartbeats += 1  # blind for too long: stop
                blind = now - self.last_state_wall > self.args.blind_stop_s
                tick = self.player.command()
                u = np.array([0.0, 0.0, 0.0, tick.u[3]]) if blind else tick.u
                self.queue(self.keys.cmd, self.command_bytes(
                    self.episode, self.last, u, "stabilize" if blind else tick.primitive, self.upper_targets(tick.upper_body),
                    tick.payload, np.zeros(6) if blind else tick.wrench, self.job[2].name))
                self.last_sent_wall = now

    def _answer(self, st: P.State, now: float) -> None:
        tick = self.player.command()
        self.answer = self.command_bytes(self.episode, st, tick.u, tick.primitive, self.upper_targets(tick.upper_body), tick.payload,
                                         tick.wrench, self.job[2].name)
        self.answered_seq = st.seq
        self.last_sent_wall = now
        self.queue(self.keys.cmd, self.answer)

    def _finish(self, now: float) -> None:
        order, suite, scenario, seed = self.job
        m = self.player.metrics()
        passed, failures = self.player.passed(m)
        m["fallback_ticks"] = self.fallback_ticks
        m["ticks"] = self.last_tick
        self.results[order] = {"suite": suite.name, "scenario": scenario.name, "seed": seed, "metrics": m, "passed": passed,
                               "failures": failures, "thresholds": scenario.thresholds, "suite_path": str(suite.path)}
        self.log(f"{suite.name}/{scenario.name} seed {seed}: {'pass' if passed else 'FAIL'} "
                 f"pos {m['position_error_m']:.3f} m, heading {m['heading_error_rad']:.3f} rad, fallback ticks {m['fallback_ticks']}"
                 + (f" ({'; '.join(failures)})" if failures else ""))
        self._next_job(now)

    def _log_tick(self, st: P.State) -> None:
        if not self.csv:
            return
        _, suite, scenario, seed = self.job
        p = self.player
        self.csv.writerow([
            suite.name, scenario.name, seed, self.episode, st.tick, f"{st.sim_t:.3f}", st.seq, st.fallback or "", p.segment.primitive,
            *[f"{x:g}" for x in st.u], f"{p.goal_xy[0]:.5f}", f"{p.goal_xy[1]:.5f}", f"{p.goal_yaw:.5f}",
            f"{st.xy[0]:.5f}", f"{st.xy[1]:.5f}", f"{st.yaw:.5f}", f"{st.height:.5f}", f"{st.com_xy[0]:.5f}", f"{st.com_xy[1]:.5f}",
            f"{float(np.linalg.norm(st.torso_ang_vel)):.4f}", st.touchdowns, int(st.fell),
        ])


class SuitePlayer:
    """Plays the suites on ``--robots`` robots at once (each a Lane on its own keys), batching their Redis traffic:
    per round trip every lane's messages go out and the next states come in (BLPOP for the first, then whatever else
    is queued), so a planner for several robots pays one wake-up and one round trip per tick for all of them."""

    def __init__(self, args, facts, link, log):
        self.args = args
        self.facts = facts
        self.link = link
        self.log = log
        self.out = Path(args.out) if args.out else None
        self.csv = None
        if self.out:
            self.out.mkdir(parents=True, exist_ok=True)
            self._csv_file = open(self.out / "cmd_ticks.csv", "w", newline="")
            self.csv = csv.writer(self._csv_file)
            self.csv.writerow(CMD_COLUMNS)
        self.results: dict[int, dict] = {}

    def lanes_for(self, suites, seeds: int) -> list[Lane]:
        everything = [(s, sc, k) for s in suites for sc in s.scenarios for k in range(seeds)]
        order = {(s.name, sc.name, k): i for i, (s, sc, k) in enumerate(everything)}
        index, count = self.args.shard
        robots = self.args.robots
        lanes = []
        for r in range(robots):  # lane r of shard i is shard i * robots + r of all: one balance over every robot
            jobs = [(order[(s.name, sc.name, k)], s, sc, k) for s, sc, k in shard_jobs(suites, seeds, index * robots + r, count * robots)]
            lanes.append(Lane(self.args, self.facts, self.link, self.log, robot_keys(self.args.prefix, r, robots), jobs, self.results, self.csv))
        return lanes

    def _round_trip(self, r, lanes: list[Lane], timeout: float):
        """Every lane's outgoing messages, then BLPOP on the state lists of the lanes still playing."""
        waiting = [ln.keys.state for ln in lanes if not ln.done]
        p = r.pipeline(transaction=False)
        for ln in lanes:
            for key, raw, pushes in ln.outgoing:
                P.rpush_capped(p, key, raw, pushes)
        if waiting:
            p.blpop(waiting, timeout=timeout)
        out = p.execute()
        for ln in lanes:
            ln.outgoing.clear()
        return out[-1] if waiting else None

    def _pop_rest(self, r, lanes: list[Lane]):
        p = r.pipeline(transaction=True)
        for ln in lanes:
            p.lrange(ln.keys.state, 0, -1)
            p.delete(ln.keys.state)
        return p.execute()[::2]

    def run(self, suites, seeds: int) -> dict:
        lanes = self.lanes_for(suites, seeds)
        by_key = {ln.keys.state.encode(): ln for ln in lanes}
        firsts = [ln.wait_for_sim(self.args.sim_timeout_s) for ln in lanes]
        self.log(f"planner, {len(lanes)} robot{'s' if len(lanes) > 1 else ''}: sim server {firsts[0].src} ({firsts[0].mode}), "
                 f"{sum(len(s.scenarios) for s in suites)} scenarios x {seeds} seeds"
                 + (f", shard {self.args.shard[0]} of {self.args.shard[1]}" if self.args.shard[1] > 1 else ""))
        t0 = time.monotonic()
        self.cpu0 = time.process_time()
        now = time.monotonic()
        for ln, first in zip(lanes, firsts):
            ln.start(first, now)
        realtime = firsts[0].mode == "realtime"
        rounds = written = 0
        try:
            while any(not ln.done or ln.outgoing for ln in lanes):
                playing = [ln for ln in lanes if not ln.done]
                try:
                    item = self.link.call(lambda r: self._round_trip(r, lanes, self.facts.control_dt if realtime else 0.5), measure=False)
                    if item is not None:  # the other lanes' states: one more trip (a lone lane waits for its next)
                        rest = self.link.call(lambda r: self._pop_rest(r, playing)) if len(playing) > 1 else []
                        now = time.monotonic()
                        for ln, raws in [(by_key[item[0]], [item[1]]), *zip(playing, rest)]:
                            for raw in raws:
                                ln.on_state_raw(raw, now)
                except Refused:
                    self.link.repair([k for ln in lanes for k in (ln.keys.state, ln.keys.cmd)])
                    time.sleep(0.01)
                except Down:
                    time.sleep(min(max(self.link.next_try - time.monotonic(), 0.0), 0.5) + 0.001)
                now = time.monotonic()
                for ln in playing:
                    ln.on_clock(now)
                rounds += 1
                if rounds % 10 == 0:
                    self.link.probe()
                if len(self.results) != written:
                    written = len(self.results)
                    self._write(suites, seeds, lanes, t0)  # after every job: a run cut short keeps what it did
        finally:
            if self.csv:
                self._csv_file.close()
        return self._write(suites, seeds, lanes, t0)

    def _write(self, suites, seeds: int, lanes: list[Lane], t0: float) -> dict:
        rejected = {r: sum(ln.rejected[r] for ln in lanes) for r in P.REASONS}
        out = {
            "seeds": seeds,
            "wall_s": round(time.monotonic() - t0, 2),
            "suites": [{"name": s.name, "path": str(s.path), "scenarios": [sc.name for sc in s.scenarios]} for s in suites],
            "results": [self.results[k] for k in sorted(self.results)],
            "planner": {"src": lanes[0].src, "robots": len(lanes), "rejected_states": rejected,
                        "reset_resends": sum(ln.reset_resends for ln in lanes), "states_missed": sum(ln.states_missed for ln in lanes),
                        "heartbeats": sum(ln.heartbeats for ln in lanes), "redis": self.link.stats(),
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
    p.add_argument("--robots", type=int, default=1, help="robots to drive at once, each on <prefix>:r<k> (as the sim server's --robots)")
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
    require_distinct_names(suites)
    lim = P.Limits(spec, (), ())
    for s in suites:
        for sc in s.scenarios:
            lo, hi = lim.payload_kg
            if not all(lo <= x <= hi for x in sc.payload):
                raise SuiteError(f"{s.path.name}: scenario '{sc.name}': payloads {list(sc.payload)} kg outside the protocol's [{lo:g}, {hi:g}]")
            if sc.push_body != PUSH_BODIES[0]:
                raise SuiteError(f"{s.path.name}: scenario '{sc.name}': pushes on the {sc.push_body}: the protocol "
                                 f"carries a torso wrench only (evaluate it in-process: python -m twist_lmo.eval)")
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
    out, log = Logger.in_folder(args.out, "cmd")
    try:
        facts = load_facts(args.exported)
        if args.seeds < 1:
            raise ValueError("--seeds must be >= 1")
        if args.robots < 1 or (args.interactive and args.robots != 1):
            raise ValueError("--robots must be >= 1 (and 1 with --interactive)")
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
