"""Sim server: ``python -m twist_lmo.sim2sim.sim_server --exported DIR [--realtime] [--robots K] [--mjcf PATH] [--backend onnx|jit]``.

Loads the export through twist_lmo.deploy, runs its own MuJoCo (world.py), and per 50 Hz control tick: reads the
newest command from Redis, validates it (protocol.py), falls back to stabilize [0, 0, 0, h_stand] when the command
is missing, stale (older than --max-cmd-age-ms), invalid or unreachable, runs the policy on the robot's sensors,
drives legs and upper body by PD for the physics substeps and publishes the robot state.

With ``--robots K`` one process simulates K robots, each on its own keys (``<prefix>:r<k>``) and driven by its own
planner, with their Redis traffic batched (one round trip per tick for all of them); they advance together.

Lockstep (default): deterministic and as fast as possible — the sim publishes state k and waits for the command
that answers it (re-publishing every --resend-s; after --lockstep-timeout-s it goes on without, as a robot would).
Real time (--realtime): ticks by the wall clock, never waits for the planner; deadline misses, start jitter and the
Redis round trip are measured. Faults to inject: --cmd-latency-ms, --obs-delay-ms, --drop-cmd, --drop-action,
--sensor-noise. Writes ``sim_ticks.csv`` (per tick, labelled by primitive), ``sim_summary.json`` and ``sim.log``
into --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import signal
import sys
import time
import zlib
from collections import deque
from pathlib import Path

import numpy as np

from twist_lmo.config import PROJECT_ROOT
from twist_lmo.files import write_text
from twist_lmo.sim2sim import protocol as P
from twist_lmo.sim2sim.controller import ControllerError, Privileged, controller_metadata, load_controller, privileged_terms
from twist_lmo.sim2sim.metadata import MetadataError, load_facts
from twist_lmo.sim2sim.redis_util import Down, Link, Refused, scheduling
from twist_lmo.sim2sim.world import Physics, World, WorldError

TICK_COLUMNS = (
    "robot", "episode", "tick", "sim_t", "wall_t", "cmd_seq", "cmd_age_ms", "fallback", "primitive", "u_x", "u_y", "u_yaw", "u_h",
    "x", "y", "z", "yaw", "com_x", "com_y", "torso_w", "contact_l", "contact_r", "touchdowns", "fell", "tau_max",
    "policy_ms", "physics_ms", "work_ms", "late_ms",
)
LOG_FIRST = 20  # rejected messages logged in full per reason, then every 100th


def _pct(values, q) -> float:
    return round(float(np.percentile(values, q)), 4) if len(values) else 0.0


class Logger:
    def __init__(self, path: Path | None, tag: str):
        self.f = open(path, "a", buffering=1) if path else None
        self.tag = tag

    @classmethod
    def in_folder(cls, out: str | None, tag: str) -> tuple[Path | None, "Logger"]:
        """The --out folder (created) and a logger to stderr that also writes ``<tag>.log`` there."""
        folder = Path(out) if out else None
        if folder:
            folder.mkdir(parents=True, exist_ok=True)
        return folder, cls(folder / f"{tag}.log" if folder else None, tag)

    def __call__(self, msg: str) -> None:
        line = f"[{self.tag} {time.strftime('%H:%M:%S')}] {msg}"
        print(line, file=sys.stderr, flush=True)
        if self.f:
            self.f.write(line + "\n")


def robot_keys(prefix: str, index: int, robots: int) -> P.Keys:
    """Robot ``index``'s keys: the prefix itself for a lone robot, ``<prefix>:r<index>`` for one of several."""
    return P.Keys(prefix if robots == 1 else f"{prefix}:r{index}")


class TickLog:
    """``sim_ticks.csv`` in --out (one row per robot and tick), or nothing without --out."""

    def __init__(self, out: Path | None):
        self.file = open(out / "sim_ticks.csv", "w", newline="") if out else None
        self.writer = csv.writer(self.file) if self.file else None
        if self.writer:
            self.writer.writerow(TICK_COLUMNS)

    def close(self) -> None:
        if self.file:
            self.file.close()


class Robot:
    """One simulated robot: its world, controller, Redis keys, command stream, fallbacks, counts and tick log.

    It does no Redis I/O itself: the SimServer that hosts it (one or several robots per process) batches every
    robot's traffic into one round trip per tick, hands each robot its messages (``drain``) and sends the state
    each ``publish`` leaves in ``unsent``.
    """

    def __init__(self, args, world: World, ctrl, link: Link, keys: P.Keys, index: int, log: Logger, csv_writer=None):
        self.args = args
        self.world = world
        self.ctrl = ctrl
        self.link = link  # read only: whether Redis is up decides "disconnected" against "stale"
        self.keys = keys
        self.index = index
        self.log = log
        self.csv = csv_writer
        self.facts = world.facts
        self.limits = P.Limits.from_facts(self.facts, args.max_message_bytes)
        self.realtime = bool(args.realtime)
        self.mode = "realtime" if self.realtime else "lockstep"
        self.dt = self.facts.control_dt
        self.src = f"sim-{os.getpid()}-{random.getrandbits(24):06x}" + (f"-r{index}" if args.robots > 1 else "")
        self.seq = 0
        self.state_seq = 0
        self.episode = 0
        self.tick = 0
        self.stop = False
        self.gate = P.SeqGate()
        self.ctl_gate = P.SeqGate()
        self.rng = np.random.default_rng([args.seed, index])
        self.max_age = args.max_cmd_age_ms / 1e3
        self.latency = args.cmd_latency_ms / 1e3
        self.obs_delay_steps = int(round(args.obs_delay_ms / 1e3 / world.physics.dt))
        noise = self.facts.sensor_noise()
        self.noise = {k: v * args.sensor_noise for k, v in noise.items()}
        terms = privileged_terms(controller_metadata(ctrl))
        self.privileged = Privileged(terms, world, ctrl) if terms else None
        self.stand = np.array([0.0, 0.0, 0.0, self.facts.spec.stand_height])
        self.default_upper = self.facts.default_joint_pos[self.facts.upper_idx].copy()
        self.default_legs = self.facts.default_joint_pos[self.facts.action_idx].copy()
        self.counts = {
            "rejected": {r: 0 for r in P.REASONS}, "fallback_ticks": {r: 0 for r in P.FALLBACKS},
            "commands_accepted": 0, "duplicates": 0, "other_episode": 0, "dropped_injected": 0, "actions_dropped_injected": 0,
            "control_rejected": 0, "lockstep_timeouts": 0, "resends": 0, "resets": 0, "ticks": 0,
        }
        self.timing = {"policy_ms": [], "physics_ms": [], "work_ms": [], "answer_ms": []}
        self.last_state: bytes | None = None
        self.state_pushes = 0  # pushes to the state list, for its trim (protocol.rpush_capped)
        self.unsent = False
        self.dropped_answer = False
        self.timed_out = False  # lockstep: no answer within --lockstep-timeout-s, goes on without
        self.deadline = math.inf
        self.resend_at = math.inf
        self.late_ms = 0.0
        self.on_first_reset = None  # the host's hook: the run's clock starts at the first reset of any robot
        self.video = None
        self._reset_episode_state()
        self.robot = world.robot_state()

    def _reset_episode_state(self) -> None:
        self.current: P.Command | None = None
        self.pending: deque = deque()
        self.no_cmd_reason = "missing"
        self.upper_q = self.default_upper.copy()
        self.payload = np.zeros(3)
        self.leg_targets = self.default_legs.copy()
        self.tick = 0
        self.ctrl.reset()
        s = self.world.sensors()
        self.obs_hist = deque([s] * (self.obs_delay_steps + 1), maxlen=self.obs_delay_steps + 1)

    # --- receiving --------------------------------------------------------------------------------------------
    def _clock(self) -> float:
        return time.time() if self.realtime else self.world.sim_t

    def _stamp(self, cmd: P.Command) -> float:
        """When the planner sent ``cmd``, on the time base of ``_clock``."""
        return cmd.t if self.realtime else cmd.sim_t

    def _reject(self, e: P.Invalid, what: str) -> None:
        n = self.counts["rejected"][e.reason] = self.counts["rejected"][e.reason] + 1
        if n <= LOG_FIRST or n % 100 == 0:
            self.log(f"{self._who()}rejected {what} #{n} ({e.reason}): {e.detail[:200]}")

    def _who(self) -> str:
        return f"robot {self.index}: " if self.args.robots > 1 else ""

    def accept(self, raw) -> P.Command | None:
        """Validate one command message; a valid new one joins the latency queue, an invalid one poisons the stream.

        An injected drop (--drop-cmd) loses a valid message after reading it: in lockstep the tick it answered goes on
        without it (``dropped_answer``), as a robot's would.
        """
        try:
            try:
                cmd = P.parse_command(raw, self.limits, now=time.time())
            except P.Invalid:
                raise
            except Exception as e:  # noqa: BLE001 (a message must never stop the server, whatever it holds)
                raise P.Invalid("malformed", f"unexpected {type(e).__name__}: {e}") from None
            new = self.gate.check(cmd.src, cmd.seq)
        except P.Invalid as e:
            self._reject(e, "command")
            # a corrupted stream: stabilise until a valid command arrives
            self.current = None
            self.pending.clear()
            self.no_cmd_reason = "invalid"
            return None
        if not new:
            self.counts["duplicates"] += 1
            return None
        if cmd.episode != self.episode:
            self.counts["other_episode"] += 1
            return None
        if self.args.drop_cmd > 0 and self.rng.random() < self.args.drop_cmd:
            self.counts["dropped_injected"] += 1
            if cmd.state_seq >= self.state_seq:
                self.dropped_answer = True
            return None
        self.pending.append((self._stamp(cmd) + self.latency, cmd))
        self.counts["commands_accepted"] += 1
        return cmd

    def control(self, raw) -> None:
        try:
            try:
                msg = P.parse_control(raw, self.args.max_message_bytes)
            except P.Invalid:
                raise
            except Exception as e:  # noqa: BLE001
                raise P.Invalid("malformed", f"unexpected {type(e).__name__}: {e}") from None
            if not self.ctl_gate.check(msg["src"], msg["seq"]):
                return
        except P.Invalid as e:
            self.counts["control_rejected"] += 1
            self._reject(e, "control message")
            return
        if msg["type"] == "shutdown":
            self.log(f"{self._who()}shutdown requested")
            self.stop = True
        elif msg["episode"] != self.episode:
            self.world.reset()
            # faults and noise per episode from (seed, scenario seed, scenario): independent of what ran before
            self.rng = np.random.default_rng([self.args.seed, msg["seed"], zlib.crc32(msg["scenario"].encode())])
            self.episode = msg["episode"]
            self._reset_episode_state()
            self.counts["resets"] += 1
            if self.on_first_reset is not None:
                self.on_first_reset()
            self.log(f"{self._who()}episode {self.episode}: {msg['scenario']} (seed {msg['seed']})")
            self.robot = self.world.robot_state()
            self.publish(None, -1, self.stand)
            self.arm(time.monotonic())  # lockstep: wait for the answer to the new episode's first state

    def drain(self, ctl_items, cmd_items) -> None:
        for raw in ctl_items:
            self.control(raw)
        for raw in cmd_items:
            self.accept(raw)

    # --- lockstep bookkeeping ------------------------------------------------------------------------------------
    @property
    def idle(self) -> bool:
        """Nothing to simulate before the first reset."""
        return self.episode == 0

    @property
    def answered(self) -> bool:
        """Lockstep: the command answering the state just published has come (or was lost, or will not come)."""
        return self.dropped_answer or self.timed_out or any(c.state_seq >= self.state_seq for _, c in self.pending)

    def arm(self, now: float) -> None:
        """Lockstep: start waiting for the answer to the state just published."""
        self.dropped_answer = self.timed_out = False
        self.deadline = math.inf if self.idle else now + self.args.lockstep_timeout_s
        self.resend_at = now + self.args.resend_s

    def give_up(self) -> None:
        self.counts["lockstep_timeouts"] += 1
        if self.counts["lockstep_timeouts"] <= LOG_FIRST:
            self.log(f"{self._who()}no command for state {self.state_seq} within {self.args.lockstep_timeout_s:g} s: going on without")
        self.timed_out = True

    # --- publishing ----------------------------------------------------------------------------------------------
    def publish(self, fallback: str | None, cmd_seq: int, u: np.ndarray) -> None:
        """Encode the state; the host sends it (``state_ops``) with its next round trip."""
        self.seq += 1
        self.state_seq = self.seq
        msg = P.header("state", self.src, self.seq, time.time())
        msg.update({"mode": self.mode, "episode": self.episode, "tick": self.tick, "sim_t": self.world.sim_t,
                    "cmd_seq": int(cmd_seq), "fallback": fallback, "u": [float(x) for x in u]})
        msg.update(self.robot)
        self.last_state = P.encode(msg)
        self.unsent = True

    def state_ops(self, p) -> None:
        """Queue the last state (onto the state list, and as the latest) in the host's pipeline."""
        self.state_pushes += 1
        P.rpush_capped(p, self.keys.state, self.last_state, self.state_pushes)
        p.set(self.keys.state_latest, self.last_state)

    # --- one tick -------------------------------------------------------------------------------------------------
    def select(self) -> tuple[P.Command | None, str | None, float]:
        """The command in force, why it is not followed (None: it is), and its age in s (nan: none yet)."""
        clock = self._clock()
        while self.pending and self.pending[0][0] <= clock + 1e-9:
            self.current = self.pending.popleft()[1]
        cmd = self.current
        if cmd is None:
            return None, self.no_cmd_reason, math.nan
        age = clock - self._stamp(cmd)
        if age > self.max_age + 1e-9:
            return cmd, ("disconnected" if not self.link.up else "stale"), age
        return cmd, None, age

    def sensors(self):
        gyro, grav, q, dq, yaw, foot_rel = self.obs_hist[0]
        n = self.noise
        if any(n.values()):
            r = self.rng
            gyro = gyro + r.uniform(-1, 1, 3) * n["base_ang_vel"]
            grav = grav + r.uniform(-1, 1, 3) * n["projected_gravity"]
            q = q + r.uniform(-1, 1, q.shape) * n["joint_pos_rel"]
            dq = dq + r.uniform(-1, 1, dq.shape) * n["joint_vel"]
            yaw = yaw + r.uniform(-1, 1) * n["heading_error"]
        return gyro, grav, q, dq, yaw, foot_rel

    def step(self) -> None:
        t0 = time.perf_counter()
        cmd, fallback, age = self.select()
        if fallback is None:
            u, primitive, wrench = cmd.u, cmd.primitive, cmd.wrench
            self.upper_q = self.default_upper if cmd.upper_body_q is None else cmd.upper_body_q
            self.payload = cmd.payload_kg
        else:
            u, primitive, wrench = self.stand, "stabilize", np.zeros(6)
            if not self.idle:  # not before the first reset (real time)
                self.counts["fallback_ticks"][fallback] += 1
        age_ms = age * 1e3
        w = self.world
        w.set_payload(self.payload)
        priv = self.privileged() if self.privileged is not None else None
        gyro, grav, q, dq, yaw, foot_rel = self.sensors()
        t1 = time.perf_counter()
        if self.args.drop_action > 0 and self.rng.random() < self.args.drop_action:
            self.counts["actions_dropped_injected"] += 1
        else:
            out = self.ctrl.step(u, gyro, grav, q, dq, priv, yaw=yaw, foot_rel=foot_rel)
            self.leg_targets = np.asarray(out, float)
        t2 = time.perf_counter()
        samples = w.step(self.leg_targets, self.upper_q, wrench, sample_every=1 if self.obs_delay_steps else 0)
        if self.obs_delay_steps:
            self.obs_hist.extend(samples)
        else:
            self.obs_hist.append(w.sensors())
        t3 = time.perf_counter()
        self.tick += 1
        if not self.idle:  # scenario time only: ticks before the first reset would inflate the real-time factor
            self.counts["ticks"] += 1
        self.robot = w.robot_state()
        cmd_seq = cmd.seq if (cmd is not None and fallback is None) else -1
        self.publish(fallback, cmd_seq, u)
        if self.video:
            self.video.tick(self.tick)
        work_ms = (time.perf_counter() - t0) * 1e3
        self.timing["policy_ms"].append((t2 - t1) * 1e3)
        self.timing["physics_ms"].append((t3 - t2) * 1e3)
        self.timing["work_ms"].append(work_ms)
        if self.csv:
            r = self.robot
            self.csv.writerow([
                self.index, self.episode, self.tick, f"{w.sim_t:.3f}", f"{time.time():.6f}", cmd_seq,
                "" if math.isnan(age_ms) else f"{age_ms:.2f}", fallback or "", primitive, *[f"{x:g}" for x in u],
                f"{r['xy'][0]:.5f}", f"{r['xy'][1]:.5f}", f"{r['height']:.5f}", f"{r['yaw']:.5f}", f"{r['com_xy'][0]:.5f}",
                f"{r['com_xy'][1]:.5f}", f"{float(np.linalg.norm(r['torso_ang_vel'])):.4f}", int(r["contact"][0]),
                int(r["contact"][1]), r["touchdowns"], int(r["fell"]), f"{float(np.max(np.abs(w.tau))):.2f}",
                f"{(t2 - t1) * 1e3:.3f}", f"{(t3 - t2) * 1e3:.3f}", f"{work_ms:.3f}", f"{self.late_ms:.3f}",
            ])


class SimServer:
    """Hosts ``--robots`` robots in one process, each on its own keys (``<prefix>`` for one, ``<prefix>:r<k>`` for
    several) and its own planner, and batches their Redis traffic: per tick one round trip sends every state and
    waits for every answer (lockstep), or fetches every robot's commands (real time). Several robots per process is
    what makes lockstep fast on few cores: the per-message costs (a process wake-up, a round trip) are paid once per
    tick for all of them instead of once per robot."""

    def __init__(self, args, robots: list[Robot], link: Link, log: Logger):
        self.args = args
        self.robots = robots
        self.link = link
        self.log = log
        self.realtime = bool(args.realtime)
        self.mode = "realtime" if self.realtime else "lockstep"
        self.dt = robots[0].dt
        self.stop = False  # a signal: stop whatever the robots are doing
        self.late_ms: list[float] = []
        self.misses = 0
        self.skipped_ticks = 0
        self.first_reset_wall: float | None = None
        self.first_reset_cpu: float | None = None
        self.stepped_wall = 0.0
        self.stepped_cpu = 0.0  # this process's CPU seconds (user + system) over the same span
        self.needs_repair = False
        self.host_ticks = 0
        for r in robots:
            r.on_first_reset = self._first_reset
        self.route = {}  # Redis key -> (robot, "ctl" | "cmd")
        for r in robots:
            self.route[r.keys.ctl.encode()] = (r, "ctl")
            self.route[r.keys.cmd.encode()] = (r, "cmd")
        self.list_keys = [k for r in robots for k in (r.keys.cmd, r.keys.ctl, r.keys.state)]
        self.started = time.monotonic()

    def _first_reset(self) -> None:
        if self.first_reset_wall is None:
            self.first_reset_wall = time.monotonic()
            self.first_reset_cpu = time.process_time()

    @property
    def live(self) -> list[Robot]:
        return [] if self.stop else [r for r in self.robots if not r.stop]

    # --- Redis, batched ---------------------------------------------------------------------------------------------
    def _pop_all(self, r, robots):
        p = r.pipeline(transaction=True)  # everything queued, atomically; a flood is cut to the newest LIST_CAP
        for rb in robots:
            p.lrange(rb.keys.ctl, -P.LIST_CAP, -1)
            p.delete(rb.keys.ctl)
            p.lrange(rb.keys.cmd, -P.LIST_CAP, -1)
            p.delete(rb.keys.cmd)
        out = p.execute(raise_on_error=False)
        if any(isinstance(x, Exception) for x in out):  # a key of the wrong type: use what came, then repair
            self.link.errors += 1
            self.needs_repair = True
            out = [x if not isinstance(x, Exception) else [] for x in out]
        return out

    def _drain_all(self, robots) -> None:
        out = self.link.call(lambda r: self._pop_all(r, robots))
        for i, rb in enumerate(robots):
            ctl, _, cmd, _ = out[4 * i : 4 * i + 4]
            rb.drain(ctl, cmd)
        self._repair_if_needed()

    def _repair_if_needed(self) -> None:
        if self.needs_repair:
            self.needs_repair = False
            self.link.repair(self.list_keys)

    @staticmethod
    def _queue_unsent(p, robots) -> list[Robot]:
        """Queue the unsent states of these robots in pipeline ``p``; returns the robots whose state it holds."""
        todo = [rb for rb in robots if rb.unsent and rb.last_state is not None]
        for rb in todo:
            rb.state_ops(p)
        return todo

    def push_states(self, robots=None) -> None:
        """Send every robot's unsent state in one round trip."""

        todo = [rb for rb in (robots or self.robots) if rb.unsent and rb.last_state is not None]
        if not todo:
            return

        def push(r):
            p = r.pipeline(transaction=False)
            self._queue_unsent(p, todo)
            return p.execute()

        try:
            self.link.call(push)
            for rb in todo:
                rb.unsent = False
        except Refused:
            self.link.repair(self.list_keys)
        except Down:
            pass

    def republish(self, robots) -> None:
        for r in robots:
            r.unsent = r.last_state is not None
        self.push_states(robots)

    def _push_and_wait(self, r, wait: float, robots):
        """Lockstep: the states not yet sent and the wait for the first answer in one round trip."""
        p = r.pipeline(transaction=False)
        sent = self._queue_unsent(p, self.robots)
        p.blpop([k for rb in robots for k in (rb.keys.ctl, rb.keys.cmd)], timeout=wait)
        item = p.execute()[-1]
        for rb in sent:
            rb.unsent = False
        return item

    # --- lockstep -----------------------------------------------------------------------------------------------------
    def gather_lockstep(self) -> list[Robot]:
        """Wait until every live robot that has something to simulate has its answer (or gave up on it); those step."""
        now = time.monotonic()
        for r in self.live:
            r.arm(now)
        while True:
            live = self.live
            waiting = [r for r in live if not r.idle and not r.answered]
            ready = [r for r in live if not r.idle and r.answered]
            if not live or (ready and not waiting):
                return ready
            now = time.monotonic()
            nearest = min([r.deadline for r in waiting] + [r.resend_at for r in live])
            wait = max(0.001, nearest - now)
            try:
                item = self.link.call(lambda c: self._push_and_wait(c, wait, live), measure=False)
                if item is not None:
                    robot, kind = self.route[item[0]]
                    if kind == "ctl":
                        robot.control(item[1])
                    else:
                        robot.accept(item[1])
                    if any(not r.idle and not r.answered for r in self.live):  # the others' answers: one more trip
                        self._drain_all(live)
            except Refused:
                self.link.repair(self.list_keys)
                time.sleep(0.01)
            except Down:
                # lockstep time stands still while Redis is away; then re-publish (a restarted Redis is empty)
                try:
                    self.link.wait(lambda c: c.ping(), should_stop=lambda: not self.live)
                except Down:
                    return []  # stopping
                self.republish(self.live)
                now = time.monotonic()
                for r in self.live:
                    r.arm(now)
                continue
            now = time.monotonic()
            stale = [r for r in self.live if now >= r.resend_at and (r.idle or not r.answered)]
            if stale:
                self.republish(stale)
                for r in stale:
                    r.counts["resends"] += 1
                    r.resend_at = now + self.args.resend_s
            for r in self.live:
                if not r.idle and not r.answered and now >= r.deadline:
                    r.give_up()

    def _run_lockstep(self) -> None:
        while self.live:
            t_wait = time.perf_counter()
            ready = self.gather_lockstep()
            answer_ms = (time.perf_counter() - t_wait) * 1e3
            self.host_ticks += 1
            if self.host_ticks % 10 == 5:
                self.link.probe()
            for r in ready:
                r.timing["answer_ms"].append(answer_ms)
                r.step()

    # --- real time ------------------------------------------------------------------------------------------------------
    def gather_realtime(self) -> None:
        try:
            self._drain_all(self.live)
        except Refused:
            self.link.repair(self.list_keys)
        except Down:
            pass

    def _run_realtime(self) -> None:
        period = self.dt
        next_t = time.monotonic()
        while self.live:
            now = time.monotonic()
            late = (now - next_t) * 1e3
            self.late_ms.append(late)
            episodes = [r.episode for r in self.robots]
            self.gather_realtime()
            for r, episode in zip(self.robots, episodes):
                if not r.stop and r.episode == episode:  # not on the tick of a reset
                    r.late_ms = late
                    r.step()
            self.push_states()
            done = time.monotonic()
            if done > next_t + period:
                self.misses += 1
            next_t += period
            if done > next_t + period:  # more than a period behind: start again from now, no burst of catch-up ticks
                behind = int((done - next_t) / period)
                self.skipped_ticks += behind
                next_t += behind * period
            if self.args.max_wall_s and time.monotonic() - self.started > self.args.max_wall_s:
                self.log("--max-wall-s reached")
                break
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def run(self) -> None:
        w = self.robots[0].world
        self.log(f"{self.mode} sim server, {len(self.robots)} robot{'s' if len(self.robots) > 1 else ''}: {w.path.name}, "
                 f"dt {w.physics.dt} x {w.substeps}, Redis {self.link.url} prefix '{self.args.prefix}'")
        try:
            self.link.wait(lambda r: r.ping(), should_stop=lambda: not self.live)
        except Down:
            return
        for r in self.robots:
            r.publish("missing", -1, r.stand)
        self.push_states()
        t_start, cpu_start = time.monotonic(), time.process_time()
        if self.realtime:
            self._run_realtime()
        else:
            self._run_lockstep()
        end = time.monotonic()
        self.stepped_wall = end - (self.first_reset_wall or t_start)
        self.stepped_cpu = time.process_time() - (self.first_reset_cpu or cpu_start)

    # --- report -----------------------------------------------------------------------------------------------------------
    def summary(self) -> dict:
        rb = self.robots
        timing = {k: [x for r in rb for x in r.timing[k]] for k in rb[0].timing}
        counts = {k: ({kk: sum(r.counts[k][kk] for r in rb) for kk in v} if isinstance(v, dict) else sum(r.counts[k] for r in rb))
                  for k, v in rb[0].counts.items()}
        sim_s = counts["ticks"] * self.dt
        a = self.args
        out = {
            "mode": self.mode,
            "src": rb[0].src,
            "robots": len(rb),
            "backend": a.backend,
            "world": rb[0].world.describe(),
            "control_dt": self.dt,
            "max_cmd_age_ms": a.max_cmd_age_ms,
            "injected": {
                "cmd_latency_ms": a.cmd_latency_ms, "obs_delay_ms": a.obs_delay_ms,
                "obs_delay_physics_steps": rb[0].obs_delay_steps, "drop_cmd": a.drop_cmd,
                "drop_action": a.drop_action, "sensor_noise_x_training": a.sensor_noise,
            },
            "privileged_from_sim": rb[0].privileged is not None,
            "scheduling": scheduling(),
            "counts": counts,
            "sim_s": round(sim_s, 3),
            "wall_s": round(self.stepped_wall, 3),
            "realtime_factor": round(sim_s / self.stepped_wall, 2) if self.stepped_wall > 0 else None,
            "cpu_s": round(self.stepped_cpu, 3),
            "policy_ms": {"p50": _pct(timing["policy_ms"], 50), "p99": _pct(timing["policy_ms"], 99)},
            "physics_ms": {"p50": _pct(timing["physics_ms"], 50), "p99": _pct(timing["physics_ms"], 99)},
            "work_ms": {"p50": _pct(timing["work_ms"], 50), "p99": _pct(timing["work_ms"], 99), "max": _pct(timing["work_ms"], 100)},
            "redis": self.link.stats(),
        }
        if not self.realtime:
            out["answer_ms"] = {"p50": _pct(timing["answer_ms"], 50), "p99": _pct(timing["answer_ms"], 99)}
        else:
            n = max(len(self.late_ms), 1)
            late = np.abs(np.array(self.late_ms)) if self.late_ms else np.zeros(1)
            out["realtime"] = {
                "ticks": len(self.late_ms), "deadline_misses": self.misses, "miss_fraction": round(self.misses / n, 6),
                "skipped_ticks": self.skipped_ticks,
                "start_jitter_ms": {"p50": _pct(late, 50), "p99": _pct(late, 99), "max": _pct(late, 100)},
            }
        return out


class VideoRecorder:
    """A short GIF from the tracking camera (MUJOCO_GL=egl), every other tick, for the first --video-s seconds."""

    def __init__(self, world: World, args):
        self.world = world
        self.limit = int(args.video_s / world.facts.control_dt)
        self.frames = []
        self.renderer = None
        self.error = None
        self.count = 0

    def tick(self, tick: int) -> None:
        self.count += 1
        if self.error or self.count > self.limit or self.count % 2:
            return
        try:
            import mujoco  # noqa: PLC0415

            if self.renderer is None:
                self.renderer = mujoco.Renderer(self.world.model, 240, 320)
                cam = mujoco.mj_name2id(self.world.model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
                self.camera = cam if cam >= 0 else -1
            self.renderer.update_scene(self.world.data, camera=self.camera)
            self.frames.append(self.renderer.render().copy())
        except Exception as e:  # noqa: BLE001 (no GL here: the video is optional)
            self.error = f"{type(e).__name__}: {e}"

    def save(self, path: Path | None, log) -> None:
        if self.error:
            log(f"no video: offscreen rendering failed ({self.error[:200]}); try MUJOCO_GL=egl")
            return
        if not self.frames or path is None:
            return
        try:
            from PIL import Image  # noqa: PLC0415

            imgs = [Image.fromarray(f) for f in self.frames]
            imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(2 * self.world.facts.control_dt * 1000), loop=0)
            log(f"video: {path} ({len(imgs)} frames)")
        except Exception as e:  # noqa: BLE001
            log(f"no video: {type(e).__name__}: {e}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.sim2sim.sim_server", description=__doc__.splitlines()[0])
    p.add_argument("--exported", required=True, help="exported policy folder (policy.json, policy.onnx, policy.pt)")
    p.add_argument("--redis-url", default=os.environ.get("REDIS_URL", "redis://127.0.0.1:6379/0"))
    p.add_argument("--prefix", default="twist_lmo:sim2sim", help="Redis key prefix")
    p.add_argument("--backend", default="onnx", choices=("onnx", "jit", "torchscript"))
    p.add_argument("--mjcf", default=None, help="robot model (default: the export's training model)")
    p.add_argument("--realtime", action="store_true", help="tick by the wall clock (default: lockstep)")
    p.add_argument("--robots", type=int, default=1, help="robots in this process, each on <prefix>:r<k> with its own planner (1: <prefix>)")
    p.add_argument("--physics-dt", type=float, default=0.001)
    p.add_argument("--integrator", default="Euler")
    p.add_argument("--solver", default="Newton")
    p.add_argument("--cone", default="elliptic")
    p.add_argument("--iterations", type=int, default=100)
    p.add_argument("--ls-iterations", type=int, default=50)
    p.add_argument("--max-cmd-age-ms", type=float, default=100.0, help="older commands are stale: stabilize")
    p.add_argument("--cmd-latency-ms", type=float, default=0.0, help="inject: a command takes effect this long after it was sent")
    p.add_argument("--obs-delay-ms", type=float, default=0.0, help="inject: the controller sees sensors this old")
    p.add_argument("--drop-cmd", type=float, default=0.0, help="inject: probability that a command message is lost")
    p.add_argument("--drop-action", type=float, default=0.0, help="inject: probability that a policy step is skipped (targets held)")
    p.add_argument("--sensor-noise", type=float, default=1.0, help="uniform sensor noise, in multiples of the training noise (0 = clean)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lockstep-timeout-s", type=float, default=1.0)
    p.add_argument("--resend-s", type=float, default=0.2)
    p.add_argument("--max-message-bytes", type=int, default=P.MAX_MESSAGE_BYTES)
    p.add_argument("--max-wall-s", type=float, default=0.0, help="real time: stop after this long (0 = until shutdown)")
    p.add_argument("--video", action="store_true", help="write video.gif (needs offscreen GL, e.g. MUJOCO_GL=egl)")
    p.add_argument("--video-s", type=float, default=10.0)
    p.add_argument("--threads", type=int, default=1, help="onnxruntime threads")
    p.add_argument("--out", default=None, help="folder for sim_ticks.csv, sim_summary.json, sim.log")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out, log = Logger.in_folder(args.out, "sim")
    try:
        facts = load_facts(args.exported)
        mjcf = Path(args.mjcf) if args.mjcf else None
        if mjcf is None:
            if not facts.mjcf:
                raise MetadataError(f"{facts.path}: no robot.mjcf; give --mjcf")
            mjcf = Path(facts.mjcf)
            mjcf = mjcf if mjcf.is_absolute() else PROJECT_ROOT / mjcf
        if args.robots < 1:
            raise ValueError(f"--robots must be >= 1, got {args.robots}")
        physics = Physics(args.physics_dt, args.integrator, args.solver, args.cone, args.iterations, args.ls_iterations)
        worlds = [World(facts, mjcf, physics) for _ in range(args.robots)]
        ctrls = [load_controller(args.exported, args.backend, facts.joint_names, threads=args.threads) for _ in range(args.robots)]
    except (MetadataError, WorldError, ControllerError, ValueError) as e:
        log(f"error: {e}")
        return 2
    link = Link(args.redis_url, "sim", socket_timeout=max(1.0, args.resend_s + 1.0) if not args.realtime else 0.05, log=log)
    ticks = TickLog(out)
    robots = [Robot(args, w, c, link, robot_keys(args.prefix, k, args.robots), k, log, ticks.writer) for k, (w, c) in enumerate(zip(worlds, ctrls))]
    if args.video:
        robots[0].video = VideoRecorder(worlds[0], args)
    server = SimServer(args, robots, link, log)

    def on_signal(signum, frame):
        server.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        server.run()
    finally:
        if robots[0].video:
            robots[0].video.save(out / "video.gif" if out else None, log)
        ticks.close()
        if out:
            write_text(out / "sim_summary.json", json.dumps(server.summary(), indent=1))
        link.close()
    s = server.summary()
    log(f"done: {s['counts']['ticks']} ticks, {s['sim_s']} s simulated in {s['wall_s']} s (x{s['realtime_factor']}), "
        f"rejected {sum(s['counts']['rejected'].values())}, fallback ticks {s['counts']['fallback_ticks']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
