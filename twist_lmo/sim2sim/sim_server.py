"""Sim server: ``python -m twist_lmo.sim2sim.sim_server --exported DIR [--realtime] [--mjcf PATH] [--backend onnx|jit]``.

Loads the export through twist_lmo.deploy, runs its own MuJoCo (world.py), and per 50 Hz control tick: reads the
newest command from Redis, validates it (protocol.py), falls back to stabilize [0, 0, 0, h_stand] when the command
is missing, stale (older than --max-cmd-age-ms), invalid or unreachable, runs the policy on the robot's sensors,
drives legs and upper body by PD for the physics substeps and publishes the robot state.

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
from twist_lmo.sim2sim import protocol as P
from twist_lmo.sim2sim.controller import ControllerError, Privileged, controller_metadata, load_controller, privileged_terms
from twist_lmo.sim2sim.metadata import MetadataError, load_facts
from twist_lmo.sim2sim.redis_util import Down, Link, Refused, scheduling
from twist_lmo.sim2sim.world import Physics, World, WorldError

TICK_COLUMNS = (
    "episode", "tick", "sim_t", "wall_t", "cmd_seq", "cmd_age_ms", "fallback", "primitive", "u_x", "u_y", "u_yaw", "u_h",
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

    def __call__(self, msg: str) -> None:
        line = f"[{self.tag} {time.strftime('%H:%M:%S')}] {msg}"
        print(line, file=sys.stderr, flush=True)
        if self.f:
            self.f.write(line + "\n")


class SimServer:
    def __init__(self, args, world: World, ctrl, link: Link, log: Logger):
        self.args = args
        self.world = world
        self.ctrl = ctrl
        self.link = link
        self.log = log
        self.facts = world.facts
        self.keys = P.Keys(args.prefix)
        self.limits = P.Limits.from_facts(self.facts, args.max_message_bytes)
        self.realtime = bool(args.realtime)
        self.mode = "realtime" if self.realtime else "lockstep"
        self.dt = self.facts.control_dt
        self.src = f"sim-{os.getpid()}-{random.getrandbits(24):06x}"
        self.seq = 0
        self.state_seq = 0
        self.episode = 0
        self.tick = 0
        self.stop = False
        self.gate = P.SeqGate()
        self.ctl_gate = P.SeqGate()
        self.rng = np.random.default_rng(args.seed)
        self.max_age = args.max_cmd_age_ms / 1e3
        self.latency = args.cmd_latency_ms / 1e3
        self.obs_delay_steps = int(round(args.obs_delay_ms / 1e3 / world.physics.dt))
        noise = self.facts.sensor_noise()
        self.noise = {k: v * args.sensor_noise for k, v in noise.items()}
        meta = controller_metadata(ctrl)
        terms = privileged_terms(meta)
        self.privileged = Privileged(terms, world, ctrl) if terms else None
        self.stand = np.array([0.0, 0.0, 0.0, self.facts.spec.stand_height])
        self.default_upper = self.facts.default_joint_pos[self.facts.upper_idx].copy()
        self.default_legs = self.facts.default_joint_pos[self.facts.action_idx].copy()
        self.counts = {
            "rejected": {r: 0 for r in P.REASONS}, "fallback_ticks": {r: 0 for r in P.FALLBACKS},
            "commands_accepted": 0, "duplicates": 0, "other_episode": 0, "dropped_injected": 0, "actions_dropped_injected": 0,
            "control_rejected": 0, "lockstep_timeouts": 0, "resends": 0, "resets": 0, "ticks": 0,
        }
        self.timing = {"policy_ms": [], "physics_ms": [], "work_ms": [], "late_ms": [], "answer_ms": []}
        self.misses = 0
        self.skipped_ticks = 0
        self.first_reset_wall: float | None = None
        self.first_reset_cpu: float | None = None
        self.stepped_wall = 0.0
        self.stepped_cpu = 0.0  # this process's CPU seconds (user + system) over the same span
        self._last_state: bytes | None = None
        self._state_pushes = 0  # pushes to the state list, for its trim (protocol.rpush_capped)
        self._unsent = False
        self._dropped_answer = False
        self._needs_repair = False
        self._open_logs()
        self._reset_episode_state()
        self.video = VideoRecorder(world, args) if args.video else None
        self.started = time.monotonic()

    # --- files ----------------------------------------------------------------------------------------------
    def _open_logs(self) -> None:
        out = Path(self.args.out) if self.args.out else None
        self.out = out
        self.csv = None
        if out:
            out.mkdir(parents=True, exist_ok=True)
            self._csv_file = open(out / "sim_ticks.csv", "w", newline="")
            self.csv = csv.writer(self._csv_file)
            self.csv.writerow(TICK_COLUMNS)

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

    def _reject(self, e: P.Invalid, what: str) -> None:
        n = self.counts["rejected"][e.reason] = self.counts["rejected"][e.reason] + 1
        if n <= LOG_FIRST or n % 100 == 0:
            self.log(f"rejected {what} #{n} ({e.reason}): {e.detail[:200]}")

    def accept(self, raw) -> P.Command | None:
        """Validate one command message; a valid new one joins the latency queue, an invalid one poisons the stream.

        An injected drop (--drop-cmd) loses a valid message after reading it: in lockstep the tick it answered goes on
        without it (returned with ``dropped`` set), as a robot's would.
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
            cmd.dropped = True
            if cmd.state_seq >= self.state_seq:
                self._dropped_answer = True
            return cmd
        cmd.arrival = self._clock()
        stamp = cmd.t if self.realtime else cmd.sim_t
        self.pending.append((stamp + self.latency, cmd))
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
            self.log("shutdown requested")
            self.stop = True
        elif msg["episode"] != self.episode:
            self.world.reset()
            # faults and noise per episode from (seed, scenario seed, scenario): independent of what ran before
            self.rng = np.random.default_rng([self.args.seed, msg["seed"], zlib.crc32(msg["scenario"].encode())])
            self.episode = msg["episode"]
            self._reset_episode_state()
            self.counts["resets"] += 1
            if self.first_reset_wall is None:
                self.first_reset_wall = time.monotonic()
                self.first_reset_cpu = time.process_time()
            self.log(f"episode {self.episode}: {msg['scenario']} (seed {msg['seed']})")
            self.robot = self.world.robot_state()
            self.publish(None, -1, self.stand)

    def _drain(self, pipe_result) -> None:
        ctl_items, _, cmd_items, _ = pipe_result
        for raw in ctl_items:
            self.control(raw)
        for raw in cmd_items:
            self.accept(raw)

    def _pop_all(self, r):
        p = r.pipeline(transaction=True)  # everything queued, atomically; a flood is cut to the newest LIST_CAP
        p.lrange(self.keys.ctl, -P.LIST_CAP, -1)
        p.delete(self.keys.ctl)
        p.lrange(self.keys.cmd, -P.LIST_CAP, -1)
        p.delete(self.keys.cmd)
        out = p.execute(raise_on_error=False)
        if any(isinstance(x, Exception) for x in out):  # a key of the wrong type: use what came, then repair
            self.link.errors += 1
            self._needs_repair = True
            out = [x if not isinstance(x, Exception) else [] for x in out]
        return out

    def gather_realtime(self) -> None:
        try:
            self._drain(self.link.call(self._pop_all))
            if self._needs_repair:
                self._needs_repair = False
                self.link.repair([self.keys.cmd, self.keys.ctl, self.keys.state])
        except Refused:
            self.link.repair([self.keys.cmd, self.keys.ctl, self.keys.state])
        except Down:
            pass

    def gather_lockstep(self) -> None:
        """Wait for the command that answers the state just published (or a control message, or the timeout)."""
        a = self.args
        self._dropped_answer = False
        idle = self.episode == 0  # nothing to simulate before the first reset
        start = time.monotonic()
        deadline = math.inf if idle else start + a.lockstep_timeout_s
        resend_at = start + a.resend_s
        while not self.stop:
            wait = max(0.001, min(deadline, resend_at) - time.monotonic())
            try:
                item = self.link.call(lambda r: self._push_and_wait(r, wait), measure=False)
                if item is not None:
                    key, raw = item
                    episode = self.episode
                    if key.decode() == self.keys.ctl:
                        self.control(raw)
                        if self.stop or self.episode != episode:
                            return
                    elif self._answered(self.accept(raw)) or self._dropped_answer:
                        return
                    rest = self.link.call(self._pop_all)
                    self._drain(rest)
                    if self._needs_repair:
                        self._needs_repair = False
                        self.link.repair([self.keys.cmd, self.keys.ctl, self.keys.state])
                    if self.stop or self.episode != episode:
                        return
                    if any(self._answered(c) for _, c in self.pending) or self._dropped_answer:
                        return
            except Refused:
                self.link.repair([self.keys.cmd, self.keys.ctl, self.keys.state])
                time.sleep(0.01)
            except Down:
                # lockstep time stands still while Redis is away; then re-publish (a restarted Redis is empty)
                try:
                    self.link.wait(lambda r: r.ping(), should_stop=lambda: self.stop)
                except Down:
                    return  # stopping
                self.republish()
                deadline = math.inf if idle else time.monotonic() + a.lockstep_timeout_s
                resend_at = time.monotonic() + a.resend_s
                continue
            now = time.monotonic()
            if now >= resend_at:
                self.republish()
                self.counts["resends"] += 1
                resend_at = now + a.resend_s
            if now >= deadline:
                self.counts["lockstep_timeouts"] += 1
                if self.counts["lockstep_timeouts"] <= LOG_FIRST:
                    self.log(f"no command for state {self.state_seq} within {a.lockstep_timeout_s:g} s: going on without")
                return

    def _push_and_wait(self, r, wait: float):
        """Lockstep: the state not yet sent and the wait for the answer in one round trip."""
        if self._unsent:
            p = r.pipeline(transaction=False)
            self._state_ops(p, self._last_state)
            p.blpop([self.keys.ctl, self.keys.cmd], timeout=wait)
            item = p.execute()[-1]
            self._unsent = False
            return item
        return r.blpop([self.keys.ctl, self.keys.cmd], timeout=wait)

    def _answered(self, cmd: P.Command | None) -> bool:
        return cmd is not None and cmd.state_seq >= self.state_seq

    # --- publishing ----------------------------------------------------------------------------------------------
    def publish(self, fallback: str | None, cmd_seq: int, u: np.ndarray) -> None:
        self.seq += 1
        self.state_seq = self.seq
        msg = P.header("state", self.src, self.seq, time.time())
        msg.update({"mode": self.mode, "episode": self.episode, "tick": self.tick, "sim_t": self.world.sim_t,
                    "cmd_seq": int(cmd_seq), "fallback": fallback, "u": [float(x) for x in u]})
        msg.update(self.robot)
        self._last_state = P.encode(msg)
        if self.realtime:
            self._push_state()
        else:
            self._unsent = True  # goes out with the wait for its answer (gather_lockstep)

    def _state_ops(self, p, raw: bytes) -> None:
        self._state_pushes += 1
        P.rpush_capped(p, self.keys.state, raw, self._state_pushes)
        p.set(self.keys.state_latest, raw)

    def _push_state(self) -> None:
        raw = self._last_state

        def push(r):
            p = r.pipeline(transaction=False)
            self._state_ops(p, raw)
            return p.execute()

        try:
            self.link.call(push)
            self._unsent = False
        except Refused:
            self.link.repair([self.keys.state])
        except Down:
            pass

    def republish(self) -> None:
        if self._last_state is not None:
            self._push_state()

    # --- one tick -------------------------------------------------------------------------------------------------
    def select(self) -> tuple[P.Command | None, str | None]:
        clock = self._clock()
        while self.pending and self.pending[0][0] <= clock + 1e-9:
            self.current = self.pending.popleft()[1]
        cmd = self.current
        if cmd is None:
            return None, self.no_cmd_reason
        age = clock - (cmd.t if self.realtime else cmd.sim_t)
        if age > self.max_age + 1e-9:
            return cmd, ("disconnected" if not self.link.up else "stale")
        return cmd, None

    def sensors(self):
        gyro, grav, q, dq, yaw = self.obs_hist[0]
        n = self.noise
        if any(n.values()):
            r = self.rng
            gyro = gyro + r.uniform(-1, 1, 3) * n["base_ang_vel"]
            grav = grav + r.uniform(-1, 1, 3) * n["projected_gravity"]
            q = q + r.uniform(-1, 1, q.shape) * n["joint_pos_rel"]
            dq = dq + r.uniform(-1, 1, dq.shape) * n["joint_vel"]
            yaw = yaw + r.uniform(-1, 1) * n["heading_error"]
        return gyro, grav, q, dq, yaw

    def step(self) -> None:
        t0 = time.perf_counter()
        cmd, fallback = self.select()
        if fallback is None:
            u, primitive, wrench = cmd.u, cmd.primitive, cmd.wrench
            self.upper_q = self.default_upper if cmd.upper_body_q is None else cmd.upper_body_q
            self.payload = cmd.payload_kg
            age_ms = (self._clock() - (cmd.t if self.realtime else cmd.sim_t)) * 1e3
        else:
            u, primitive, wrench = self.stand, "stabilize", np.zeros(6)
            if self.episode > 0:  # not while idle before the first reset (real time)
                self.counts["fallback_ticks"][fallback] += 1
            age_ms = math.nan if cmd is None else (self._clock() - (cmd.t if self.realtime else cmd.sim_t)) * 1e3
        w = self.world
        w.set_payload(self.payload)
        priv = self.privileged() if self.privileged is not None else None
        gyro, grav, q, dq, yaw = self.sensors()
        t1 = time.perf_counter()
        if self.args.drop_action > 0 and self.rng.random() < self.args.drop_action:
            self.counts["actions_dropped_injected"] += 1
        else:
            out = self.ctrl.step(u, gyro, grav, q, dq, priv, yaw=yaw)
            self.leg_targets = np.asarray(out, float)
        t2 = time.perf_counter()
        samples = w.step(self.leg_targets, self.upper_q, wrench, sample_every=1 if self.obs_delay_steps else 0)
        if self.obs_delay_steps:
            self.obs_hist.extend(samples)
        else:
            self.obs_hist.append(w.sensors())
        t3 = time.perf_counter()
        self.tick += 1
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
                self.episode, self.tick, f"{w.sim_t:.3f}", f"{time.time():.6f}", cmd_seq, "" if math.isnan(age_ms) else f"{age_ms:.2f}",
                fallback or "", primitive, *[f"{x:g}" for x in u], f"{r['xy'][0]:.5f}", f"{r['xy'][1]:.5f}", f"{r['height']:.5f}",
                f"{r['yaw']:.5f}", f"{r['com_xy'][0]:.5f}", f"{r['com_xy'][1]:.5f}", f"{float(np.linalg.norm(r['torso_ang_vel'])):.4f}",
                int(r["contact"][0]), int(r["contact"][1]), r["touchdowns"], int(r["fell"]), f"{float(np.max(np.abs(w.tau))):.2f}",
                f"{(t2 - t1) * 1e3:.3f}", f"{(t3 - t2) * 1e3:.3f}", f"{work_ms:.3f}", f"{self._late_ms:.3f}",
            ])

    # --- loops ----------------------------------------------------------------------------------------------------
    def run(self) -> None:
        self.robot = self.world.robot_state()
        self._late_ms = 0.0
        self.log(f"{self.mode} sim server {self.src}: {self.world.path.name}, dt {self.world.physics.dt} x {self.world.substeps}, "
                 f"Redis {self.link.url} prefix '{self.args.prefix}'")
        try:
            self.link.wait(lambda r: r.ping(), should_stop=lambda: self.stop)
        except Down:
            return
        self.publish("missing", -1, self.stand)
        t_start, cpu_start = time.monotonic(), time.process_time()
        if self.realtime:
            self._run_realtime()
        else:
            while not self.stop:
                episode = self.episode
                t_wait = time.perf_counter()
                self.gather_lockstep()
                if self.episode == episode and self.episode:
                    self.timing["answer_ms"].append((time.perf_counter() - t_wait) * 1e3)
                if self.tick % 10 == 5:
                    self.link.probe()
                if self.stop:
                    break
                if self.episode == 0 or self.episode != episode:
                    continue  # idle, or just reset: wait for the answer to the new episode's first state
                self.step()
        end = time.monotonic()
        self.stepped_wall = end - (self.first_reset_wall or t_start)
        self.stepped_cpu = time.process_time() - (self.first_reset_cpu or cpu_start)

    def _run_realtime(self) -> None:
        period = self.dt
        next_t = time.monotonic()
        while not self.stop:
            now = time.monotonic()
            self._late_ms = (now - next_t) * 1e3
            self.timing["late_ms"].append(self._late_ms)
            episode = self.episode
            self.gather_realtime()
            if self.stop:
                break
            if self.episode == episode:
                self.step()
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

    def summary(self) -> dict:
        t = self.timing
        ticks = self.counts["ticks"]
        sim_s = ticks * self.dt
        out = {
            "mode": self.mode,
            "src": self.src,
            "backend": self.args.backend,
            "world": self.world.describe(),
            "control_dt": self.dt,
            "max_cmd_age_ms": self.args.max_cmd_age_ms,
            "injected": {
                "cmd_latency_ms": self.args.cmd_latency_ms, "obs_delay_ms": self.args.obs_delay_ms,
                "obs_delay_physics_steps": self.obs_delay_steps, "drop_cmd": self.args.drop_cmd,
                "drop_action": self.args.drop_action, "sensor_noise_x_training": self.args.sensor_noise,
            },
            "privileged_from_sim": self.privileged is not None,
            "scheduling": scheduling(),
            "counts": self.counts,
            "sim_s": round(sim_s, 3),
            "wall_s": round(self.stepped_wall, 3),
            "realtime_factor": round(sim_s / self.stepped_wall, 2) if self.stepped_wall > 0 else None,
            "cpu_s": round(self.stepped_cpu, 3),
            "policy_ms": {"p50": _pct(t["policy_ms"], 50), "p99": _pct(t["policy_ms"], 99)},
            "physics_ms": {"p50": _pct(t["physics_ms"], 50), "p99": _pct(t["physics_ms"], 99)},
            "work_ms": {"p50": _pct(t["work_ms"], 50), "p99": _pct(t["work_ms"], 99), "max": _pct(t["work_ms"], 100)},
            "redis": self.link.stats(),
        }
        if not self.realtime:
            out["answer_ms"] = {"p50": _pct(t["answer_ms"], 50), "p99": _pct(t["answer_ms"], 99)}
        if self.realtime:
            n = max(len(t["late_ms"]), 1)
            late = np.abs(np.array(t["late_ms"])) if t["late_ms"] else np.zeros(1)
            out["realtime"] = {
                "ticks": len(t["late_ms"]), "deadline_misses": self.misses, "miss_fraction": round(self.misses / n, 6),
                "skipped_ticks": self.skipped_ticks,
                "start_jitter_ms": {"p50": _pct(late, 50), "p99": _pct(late, 99), "max": _pct(late, 100)},
            }
        return out

    def close(self) -> None:
        if self.video:
            self.video.save(self.out / "video.gif" if self.out else None, self.log)
        if self.out:
            self._csv_file.close()
            (self.out / "sim_summary.json").write_text(json.dumps(self.summary(), indent=1))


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
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    log = Logger(out / "sim.log" if out else None, "sim")
    try:
        facts = load_facts(args.exported)
        mjcf = Path(args.mjcf) if args.mjcf else None
        if mjcf is None:
            if not facts.mjcf:
                raise MetadataError(f"{facts.path}: no robot.mjcf; give --mjcf")
            mjcf = Path(facts.mjcf)
            mjcf = mjcf if mjcf.is_absolute() else PROJECT_ROOT / mjcf
        physics = Physics(args.physics_dt, args.integrator, args.solver, args.cone, args.iterations, args.ls_iterations)
        world = World(facts, mjcf, physics)
        ctrl = load_controller(args.exported, args.backend, facts.joint_names, threads=args.threads)
    except (MetadataError, WorldError, ControllerError, ValueError) as e:
        log(f"error: {e}")
        return 2
    link = Link(args.redis_url, "sim", socket_timeout=max(1.0, args.resend_s + 1.0) if not args.realtime else 0.05, log=log)
    server = SimServer(args, world, ctrl, link, log)

    def on_signal(signum, frame):
        server.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        server.run()
    finally:
        server.close()
        link.close()
    s = server.summary()
    log(f"done: {s['counts']['ticks']} ticks, {s['sim_s']} s simulated in {s['wall_s']} s (x{s['realtime_factor']}), "
        f"rejected {sum(s['counts']['rejected'].values())}, fallback ticks {s['counts']['fallback_ticks']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
