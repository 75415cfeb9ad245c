"""sim2sim against a real redis-server process (no mocks): the protocol, the sim server's refusals and fallbacks,
a command server killed mid-run, Redis restarted mid-run, --mjcf joint mapping, and an end-to-end lockstep run of
a tiny exported policy that writes the report."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import redis

from twist_lmo import export, train
from twist_lmo.commands import PRIMITIVES
from twist_lmo.config import PROJECT_ROOT, load_config
from twist_lmo.env import LmoEnv
from twist_lmo.sim2sim import protocol as P
from twist_lmo.sim2sim.command_server import KeyPlanner, load_suites, shard_jobs
from twist_lmo.sim2sim.controller import Privileged
from twist_lmo.sim2sim.metadata import load_facts
from twist_lmo.sim2sim.redis_util import INSTALL_HINT, Link, LocalRedis, find_redis_server
from twist_lmo.sim2sim.world import Physics, World, WorldError
from twist_lmo.suite import SuiteError
from tiny_runs import ONE_ITERATION as TINY

PY = sys.executable
SUITE = """
name: s2s_tiny
scenarios:
  - name: stand
    segments: [{primitive: stabilize, duration_s: 0.6}]
    pass: {position_error_m: 0.15}
  - name: step
    segments:
      - {primitive: stabilize, duration_s: 0.2}
      - {primitive: approach, until: {distance_m: 0.05}, timeout_s: 0.6}
"""


@pytest.fixture(scope="module")
def exports():
    """A tiny teacher (privileged inputs, supplied by the sim) and a tiny student (with the leg odometry, built by
    the controller from the sim's foot positions), exported: {kind: folder}."""
    out = {}
    student = ["train.runner.obs_groups.actor=[policy]", "env.observations.policy.odometry_position_error={}"]
    for kind, extra in (("teacher", []), ("student", student)):
        expid = f"s2s_{kind}"
        assert train.main([expid, "cpu", *TINY, *extra, "--fresh"]) == 0
        out[kind] = export.export(expid, steps=20, envs=1)[0]
    return out


@pytest.fixture(scope="module")
def redis_server():
    if find_redis_server() is None:
        pytest.fail(f"these tests need a real redis-server: {INSTALL_HINT}")
    with LocalRedis() as server:
        yield server


@pytest.fixture
def suite_file(tmp_path):
    p = tmp_path / "suite.yaml"
    p.write_text(SUITE)
    return p


def _env():
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def start_sim(exported, url, prefix, out, *extra):
    cmd = [PY, "-m", "twist_lmo.sim2sim.sim_server", "--exported", str(exported), "--redis-url", url, "--prefix", prefix,
           "--out", str(out), *extra]
    return subprocess.Popen(cmd, cwd=PROJECT_ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def start_planner(exported, url, prefix, out, suite, *extra):
    cmd = [PY, "-m", "twist_lmo.sim2sim.command_server", "--exported", str(exported), "--redis-url", url, "--prefix", prefix,
           "--out", str(out), "--suite", str(suite), *extra]
    return subprocess.Popen(cmd, cwd=PROJECT_ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def latest(client, keys) -> P.State | None:
    raw = client.get(keys.state_latest)
    return P.parse_state(raw) if raw else None


def wait_state(client, keys, pred, timeout=20.0, proc=None) -> P.State:
    deadline = time.monotonic() + timeout
    st = None
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"sim server exited with {proc.returncode}: {proc.stderr.read().decode()[-2000:]}")
        try:
            st = latest(client, keys)
        except redis.ConnectionError:
            st = None
        if st is not None and pred(st):
            return st
        time.sleep(0.003)
    raise AssertionError(f"no state matching within {timeout} s; last: {st}")


def stop_sim(client, keys, proc, timeout=20.0) -> None:
    client.rpush(keys.ctl, P.encode(P.header("shutdown", "test-stop", 10**9, time.time())))
    assert proc.wait(timeout) == 0, proc.stderr.read().decode()[-2000:]


def summary(out) -> dict:
    return json.loads((Path(out) / "sim_summary.json").read_text())


# --- protocol ------------------------------------------------------------------------------------------------
def test_protocol_round_trip_through_redis(exports, redis_server):
    facts = load_facts(exports["student"])
    limits = P.Limits.from_facts(facts)
    ub = facts.default_joint_pos[facts.upper_idx] + 0.1
    msg = P.command_message("planner-1", 7, time.time(), 3, 41, 0.82, [1, 0, -1, 0.7], "approach", ub, [1.0, 0.5, 0.0],
                            [10.0, 0.0, 0.0, 0.0, 0.0, 2.0], "forward_2m")
    client = redis.Redis.from_url(redis_server.url)
    client.delete("rt:test")
    client.rpush("rt:test", P.encode(msg))
    _, raw = client.blpop(["rt:test"], timeout=1)
    cmd = P.parse_command(raw, limits, now=time.time())
    assert (cmd.src, cmd.seq, cmd.episode, cmd.state_seq, cmd.primitive, cmd.scenario) == ("planner-1", 7, 3, 41, "approach", "forward_2m")
    np.testing.assert_array_equal(cmd.u, [1, 0, -1, 0.7])
    np.testing.assert_allclose(cmd.upper_body_q, ub, rtol=0, atol=0)  # JSON floats round-trip exactly
    np.testing.assert_array_equal(cmd.wrench, [10, 0, 0, 0, 0, 2])
    state = P.header("state", "sim-1", 5, time.time())
    state.update({"mode": "lockstep", "episode": 3, "tick": 4, "sim_t": 0.08, "cmd_seq": 7, "fallback": None, "xy": [0.1, -0.2],
                  "yaw": 0.3, "planar_speed": 0.2, "yaw_rate": 0.0, "height": 0.77, "com_xy": [0.1, -0.2], "torso_ang_vel": [0, 0, 0.1],
                  "touchdowns": 1, "contact": [True, False], "fell": False, "quat": [1, 0, 0, 0], "u": [1, 0, -1, 0.7]})
    st = P.parse_state(P.encode(state))
    assert (st.episode, st.tick, st.cmd_seq, st.touchdowns, st.contact, st.fell) == (3, 4, 7, 1, (True, False), False)


def _bad_commands(good: dict, limits: P.Limits) -> dict[str, bytes]:
    def with_(**kw):
        m = dict(good)
        m.update(kw)
        return json.dumps(m).encode()

    lo, hi = limits.spec.height_range
    extra = dict(good)
    extra["debug"] = 1
    missing = {k: v for k, v in good.items() if k != "wrench"}
    return {  # name: (reason, bytes)
        "truncated": ("malformed", b'{"v": 1, "type": "command", "u": [1, 0'),
        "array": ("malformed", b"[1, 2, 3]"),
        "binary": ("malformed", b"\xff\xfe\x00"),
        "nan": ("non_finite", with_(u=[float("nan"), 0, 0, hi])),
        "overflow": ("non_finite", json.dumps({**good, "sim_t": "@"}).replace('"@"', "1e999").encode()),
        "flag_2": ("out_of_range", with_(u=[2, 0, 0, hi])),
        "flag_half": ("bad_value", with_(u=[0.5, 0, 0, hi])),
        "height": ("out_of_range", with_(u=[0, 0, 0, lo - 0.1])),
        "arm_range": ("out_of_range", with_(upper_body_q=[10.0] * limits.n_upper)),
        "wrench": ("out_of_range", with_(wrench=[5000.0, 0, 0, 0, 0, 0])),
        "oversized": ("oversized", json.dumps(good).encode() + b" " * (P.MAX_MESSAGE_BYTES + 1)),
        "string_u": ("bad_type", with_(u="forward")),
        "bool_episode": ("bad_type", with_(episode=True)),
        "short_u": ("bad_size", with_(u=[1, 0, 0])),
        "extra_field": ("unknown_field", json.dumps(extra).encode()),
        "no_wrench": ("missing_field", json.dumps(missing).encode()),
        "version_2": ("version", with_(v=2)),
        "state_type": ("unknown_type", with_(type="state")),
        "primitive": ("bad_value", with_(primitive="dance")),
    }


def test_capped_lists_stay_bounded_when_one_message_is_pushed_again_and_again(redis_server):
    r = redis.Redis.from_url(redis_server.url)
    for pushes in range(1, 3 * P.LIST_CAP):  # a sim re-publishing one state (same seq) while it waits for a planner
        p = r.pipeline(transaction=False)
        P.rpush_capped(p, "capped:test", b"same state", pushes)
        p.execute()
        assert r.llen("capped:test") < P.LIST_CAP + P.TRIM_EVERY
    r.delete("capped:test")
    r.close()


def test_every_kind_of_bad_message_is_refused_with_its_reason(exports):
    facts = load_facts(exports["student"])
    limits = P.Limits.from_facts(facts)
    good = P.command_message("t", 1, time.time(), 1, 0, 0.0, [0, 0, 0, facts.spec.stand_height], "stabilize")
    P.parse_command(P.encode(good), limits, now=time.time())
    for name, (reason, raw) in _bad_commands(good, limits).items():
        with pytest.raises(P.Invalid) as e:
            P.parse_command(raw, limits, now=time.time())
        assert e.value.reason == reason, (name, e.value)
    gate = P.SeqGate()
    assert gate.check("a", 5) and not gate.check("a", 5)
    with pytest.raises(P.Invalid, match="out_of_order"):
        gate.check("a", 4)


# --- the sim server under bad input ---------------------------------------------------------------------------
def test_bad_and_stale_commands_are_rejected_and_the_robot_stabilises(exports, redis_server, tmp_path):
    exported = exports["student"]
    facts = load_facts(exported)
    limits = P.Limits.from_facts(facts)
    keys = P.Keys("t:bad")
    client = redis.Redis.from_url(redis_server.url)
    out = tmp_path / "sim"
    proc = start_sim(exported, redis_server.url, keys.prefix, out, "--realtime", "--sensor-noise", "0")
    stand = [0.0, 0.0, 0.0, facts.spec.stand_height]
    seq = iter(range(1, 10**6))
    try:
        wait_state(client, keys, lambda s: True, proc=proc)
        time.sleep(0.5)  # idle before the first reset: not scenario time
        client.rpush(keys.ctl, P.encode({**P.header("reset", "test", next(seq), time.time()), "episode": 1, "scenario": "bad", "seed": 0}))
        wait_state(client, keys, lambda s: s.episode == 1 and s.fallback == "missing" and s.u.tolist() == stand, proc=proc)

        def good(t=None):
            st = latest(client, keys)
            return P.command_message("test", next(seq), time.time() if t is None else t, 1, st.seq, st.sim_t,
                                     [1, 0, 0, facts.spec.stand_height], "approach")

        def send_good_until_applied():
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                try:
                    client.rpush(keys.cmd, P.encode(good()))
                except redis.ResponseError:  # the key was overwritten (below) and the sim has not repaired it yet
                    pass
                st = latest(client, keys)
                if st.fallback is None and st.u[0] == 1:
                    return st
                time.sleep(0.01)
            raise AssertionError("valid command never applied")

        for name, (_, raw) in _bad_commands(good(), limits).items():
            send_good_until_applied()
            before = latest(client, keys).seq
            client.rpush(keys.cmd, raw)
            st = wait_state(client, keys, lambda s: s.seq > before and s.fallback == "invalid", proc=proc)
            assert st.u.tolist() == stand, name
        send_good_until_applied()
        before = latest(client, keys).seq
        client.rpush(keys.cmd, P.encode(good(t=time.time() - 0.5)))  # valid but 500 ms old
        st = wait_state(client, keys, lambda s: s.seq > before and s.fallback == "stale", proc=proc)
        assert st.u.tolist() == stand
        send_good_until_applied()  # and it resumes
        for k in (keys.cmd, keys.state):  # another client writes over our keys: the sim repairs them and goes on
            client.delete(k)
            client.set(k, "not a list")
        client.rpush(keys.ctl, b"\x00junk")  # and a junk control message
        time.sleep(0.2)
        send_good_until_applied()
        stop_sim(client, keys, proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    s = summary(out)
    rej = s["counts"]["rejected"]
    for reason in ("malformed", "non_finite", "bad_value", "out_of_range", "oversized", "bad_type", "bad_size", "unknown_field",
                   "missing_field", "version", "unknown_type"):
        assert rej[reason] >= 1, (reason, rej)
    assert s["counts"]["fallback_ticks"]["invalid"] >= 1 and s["counts"]["fallback_ticks"]["stale"] >= 1
    assert s["realtime"]["ticks"] > 0 and "p99" in s["realtime"]["start_jitter_ms"] and s["redis"]["rtt_ms_p99"] > 0
    assert 0 < s["sim_s"] <= s["wall_s"] + 2 * s["control_dt"]  # real time: simulated time from the first reset on
    log = (out / "sim.log").read_text()
    assert "rejected command" in log and "oversized" in log and "not a list: deleted" in log
    assert s["counts"]["control_rejected"] >= 1 and s["redis"]["errors"] >= 1


def test_robots_of_one_sim_server_keep_their_streams_apart(exports, redis_server, tmp_path):
    """Two robots in one process (--robots 2, keys <prefix>:r0 and :r1): a bad command to one stabilises that one only."""
    exported = exports["student"]
    facts = load_facts(exported)
    keys = [P.Keys(f"t:two:r{k}") for k in range(2)]
    client = redis.Redis.from_url(redis_server.url)
    proc = start_sim(exported, redis_server.url, "t:two", tmp_path / "sim", "--realtime", "--robots", "2", "--sensor-noise", "0")
    seq = iter(range(1, 10**6))
    walk = [1, 0, 0, facts.spec.stand_height]
    try:
        for k in keys:
            wait_state(client, k, lambda s: True, proc=proc)
            client.rpush(k.ctl, P.encode({**P.header("reset", "test", next(seq), time.time()), "episode": 1, "scenario": "two", "seed": 0}))
        for k in keys:
            wait_state(client, k, lambda s: s.episode == 1, proc=proc)

        def command(k):
            st = latest(client, k)
            return P.encode(P.command_message("test", next(seq), time.time(), 1, st.seq, st.sim_t, walk, "approach"))

        deadline = time.monotonic() + 20
        while not all(latest(client, k).fallback is None and latest(client, k).u[0] == 1 for k in keys):
            assert time.monotonic() < deadline, "valid commands never applied"
            for k in keys:
                client.rpush(k.cmd, command(k))
            time.sleep(0.01)
        before = [latest(client, k).seq for k in keys]
        client.rpush(keys[1].cmd, b"{not json")
        st1 = wait_state(client, keys[1], lambda s: s.seq > before[1] and s.fallback == "invalid", proc=proc)
        client.rpush(keys[0].cmd, command(keys[0]))  # robot 0's planner goes on as before
        st0 = wait_state(client, keys[0], lambda s: s.seq > before[0] + 1, proc=proc)
        assert st1.u.tolist() == [0.0, 0.0, 0.0, facts.spec.stand_height] and st0.fallback is None and st0.u[0] == 1
        assert st0.src != st1.src
        for k in keys:
            client.rpush(k.ctl, P.encode(P.header("shutdown", "test-stop", 10**9, time.time())))
        assert proc.wait(20) == 0, proc.stderr.read().decode()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    s = summary(tmp_path / "sim")
    assert s["robots"] == 2 and s["counts"]["rejected"]["malformed"] == 1 and s["counts"]["resets"] == 2


def test_killed_command_server_leaves_the_robot_stabilised(exports, redis_server, tmp_path, suite_file):
    exported = exports["student"]
    facts = load_facts(exported)
    suite_file.write_text("name: long\nscenarios:\n  - name: walk\n    segments:\n"
                          "      - {primitive: stabilize, duration_s: 0.1}\n"
                          "      - {primitive: approach, until: {distance_m: 5.0}, timeout_s: 30}\n")
    keys = P.Keys("t:kill")
    client = redis.Redis.from_url(redis_server.url)
    sim = start_sim(exported, redis_server.url, keys.prefix, tmp_path / "sim", "--lockstep-timeout-s", "0.05", "--resend-s", "0.02")
    planner = start_planner(exported, redis_server.url, keys.prefix, tmp_path / "cmd", suite_file)
    try:
        wait_state(client, keys, lambda s: s.episode >= 1 and s.u[0] == 1 and s.fallback is None, proc=sim)
        planner.send_signal(signal.SIGKILL)
        planner.wait(10)
        st = wait_state(client, keys, lambda s: s.fallback == "stale", proc=sim)
        assert st.u.tolist() == [0.0, 0.0, 0.0, facts.spec.stand_height]
        later = wait_state(client, keys, lambda s: s.tick >= st.tick + 5, proc=sim)  # the robot is still being run
        assert later.fallback == "stale" and later.u[0] == 0
        stop_sim(client, keys, sim)
    finally:
        for p in (sim, planner):
            if p.poll() is None:
                p.kill()
    s = summary(tmp_path / "sim")
    assert s["counts"]["lockstep_timeouts"] >= 5 and s["counts"]["fallback_ticks"]["stale"] >= 5


def test_redis_restart_mid_run_both_sides_recover(exports, tmp_path, suite_file):
    if find_redis_server() is None:
        pytest.fail(f"these tests need a real redis-server: {INSTALL_HINT}")
    exported = exports["student"]
    suite_file.write_text("name: restart\nscenarios:\n  - name: stand_long\n    segments: [{primitive: stabilize, duration_s: 3}]\n")
    server = LocalRedis().start()
    keys = P.Keys("t:restart")
    try:
        client = redis.Redis.from_url(server.url, socket_timeout=1)
        sim = start_sim(exported, server.url, keys.prefix, tmp_path / "sim", "--resend-s", "0.05", "--sensor-noise", "0")
        planner = start_planner(exported, server.url, keys.prefix, tmp_path / "cmd", suite_file, "--shutdown-sim")
        try:
            wait_state(client, keys, lambda s: s.episode >= 1 and s.tick >= 20, proc=sim)
            server.stop()
            time.sleep(0.6)
            server.start()
            assert planner.wait(60) in (0, 1), planner.stderr.read().decode()[-2000:]
            assert sim.wait(30) == 0, sim.stderr.read().decode()[-2000:]
        finally:
            for p in (sim, planner):
                if p.poll() is None:
                    p.kill()
    finally:
        server.close()
    res = json.loads((tmp_path / "cmd" / "cmd_results.json").read_text())
    (r,) = res["results"]
    s = summary(tmp_path / "sim")
    # the scenario ran to its end (or the untrained robot fell), and the planner saw every tick the sim stepped
    assert (r["metrics"]["completed"] and r["metrics"]["ticks"] == 150) or r["metrics"]["fell"], r
    assert s["counts"]["ticks"] == r["metrics"]["ticks"] and res["planner"]["states_missed"] == 0
    assert res["planner"]["redis"]["reconnects"] >= 1 and s["redis"]["reconnects"] >= 1


# --- models -----------------------------------------------------------------------------------------------------
def test_mjcf_joints_are_mapped_by_name_extra_held_missing_refused(exports, tmp_path):
    facts = load_facts(exports["student"])
    text = (PROJECT_ROOT / "assets" / "g1_23dof.xml").read_text()
    wrist = ('<body name="left_wrist">\n<joint name="left_wrist_roll_joint" axis="1 0 0" range="-1 1" damping="0.1"/>\n'
             '<geom type="sphere" size="0.01" mass="0.05"/>\n</body>\n')
    extra = text.replace('<body name="left_hand"', wrist + '<body name="left_hand"', 1)
    assert extra != text
    p = tmp_path / "g1_wrist.xml"  # no floor in this file: the sim server adds one
    p.write_text(extra)
    w = World(facts, p, Physics())
    assert w.extra_names == ["left_wrist_roll_joint"]
    for _ in range(25):
        w.step(facts.default_joint_pos[facts.action_idx], facts.default_joint_pos[facts.upper_idx], np.zeros(6))
    wrist = w.model.jnt_qposadr[[i for i in range(w.model.njnt) if w.model.joint(i).name == "left_wrist_roll_joint"][0]]
    assert abs(w.data.qpos[wrist]) < 0.05 and w.robot_state()["height"] > 0.6
    missing = tmp_path / "g1_missing.xml"
    renamed = text.replace('joint name="left_elbow_joint"', 'joint name="left_elbow_x"').replace('joint="left_elbow_joint"', 'joint="left_elbow_x"')
    missing.write_text(renamed)
    with pytest.raises(WorldError, match="left_elbow_joint"):
        World(facts, missing, Physics())
    r = subprocess.run([PY, "-m", "twist_lmo.sim2sim.run", str(exports["student"]), "--mjcf", str(missing)],
                       cwd=PROJECT_ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "left_elbow_joint" in r.stderr


def test_sim_pd_is_the_exports_explicit_clipped_law(exports):
    """One physics step per tick: each joint's torque is clip(kp (q* - q) - kd dq) on the state before the step,
    with the export's gains and effort limits (not the model's actuators)."""
    facts = load_facts(exports["student"])
    w = World(facts, PROJECT_ROOT / "assets" / "scene_flat.xml", Physics(dt=facts.control_dt))
    assert w.substeps == 1
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, dq = w.data.qpos[w.qadr].copy(), w.data.qvel[w.dadr].copy()
        legs = facts.default_joint_pos[facts.action_idx] + rng.uniform(-0.3, 0.3, len(facts.action_idx))
        upper = facts.default_joint_pos[facts.upper_idx]
        w.step(legs, upper, np.zeros(6))
        target = facts.default_joint_pos.copy()
        target[facts.action_idx] = legs
        expect = np.clip(facts.kp * (target - q) - facts.kd * dq, -facts.effort_limit, facts.effort_limit)
        np.testing.assert_allclose(w.tau, expect, rtol=1e-9, atol=1e-9)
    assert np.abs(w.tau).max() > 1.0


def test_sim_centre_of_mass_follows_the_payloads(exports):
    """With payloads in the hands and on the torso the sim's CoM (the sway metric) is the true one."""
    import mujoco  # noqa: PLC0415

    w = World(load_facts(exports["student"]), PROJECT_ROOT / "assets" / "scene_flat.xml", Physics())
    w.set_payload(np.array([1.0, 1.0, 3.0]))
    mujoco.mj_forward(w.model, w.data)
    m = w.model.body_mass[w.robot_body]
    true = (m[:, None] * w.data.xipos[w.robot_body]).sum(axis=0) / m.sum()
    np.testing.assert_allclose(w.data.subtree_com[w.root_body], true, atol=1e-9)


def test_sim_position_error_feed_is_the_training_envs(exports):
    """The privileged position error the sim server feeds a teacher is the training env's, tick by tick, while the
    robot walks and turns and then stops: the env's base pose is copied into the sim's world, and the reference and
    command that were in effect during the env's step into the controller the feed reads."""
    env = LmoEnv(load_config("teacher", ["env.threads=1"]), num_envs=1, seed=0)
    env.reset()
    world = World(load_facts(exports["teacher"]), PROJECT_ROOT / "assets" / "scene_flat.xml", Physics())
    ctrl = SimpleNamespace(first=np.array([True]), reference=env.reference.copy(), reference_command=env.state.command.copy(),
                           spec=env.command_spec)
    feed = Privileged([("position_error", 2)], world, ctrl)

    def feed_after_env(first):
        world.data.qpos[world.root_q : world.root_q + 3] = env.state.base_pos[0]
        world.data.qpos[world.root_q + 3 : world.root_q + 7] = env.state.base_quat[0]
        ctrl.first[0] = first
        return feed()

    feed_after_env(first=True)  # the controller's first tick is the reset state
    stand = env.command_spec.stand_height
    errors = []
    for u in [[1.0, 0.0, 1.0, stand]] * 60 + [[0.0, 0.0, 0.0, stand]] * 30:
        env.commands.set_external(np.array([0]), np.array([u]))
        ctrl.reference, ctrl.reference_command = env.reference.copy(), env.state.command.copy()  # in effect this step
        env.step(np.zeros((1, env.num_actions)))
        errors.append((feed_after_env(first=False), env.state.position_error[0]))
    fed, trained = map(np.array, zip(*errors))
    np.testing.assert_allclose(fed, trained, atol=1e-9)
    assert np.abs(trained).max() > 0.02  # the goal did lead the robot


def test_keyboard_planner_sets_flags_height_and_arms(exports):
    spec = load_facts(exports["student"]).spec
    k = KeyPlanner(spec)
    assert k.press("w") and k.press("q") and k.u.tolist()[:3] == [1, 0, 1] and k.primitive == "approach"
    k.press(" ")
    k.press("c")
    assert k.u[3] == spec.height_range[0] and k.primitive == "squat_place"
    k.press("3")
    assert k.deviation() is not None
    assert not k.press("x")


def test_workers_split_the_jobs_exactly_once(exports):
    spec = load_facts(exports["student"]).spec
    suites = load_suites(["cfg/suites/lmo_basic.yaml", "cfg/suites/wbvla_table3.yaml"], spec)
    everything = [(s.name, sc.name, k) for s, sc, k in shard_jobs(suites, 2)]
    parts = [[(s.name, sc.name, k) for s, sc, k in shard_jobs(suites, 2, i, 3)] for i in range(3)]
    assert sorted(sum(parts, [])) == sorted(everything) and all(parts)
    loads = [sum(sc.max_duration_s for s, sc, _ in shard_jobs(suites, 2, i, 3)) for i in range(3)]
    assert max(loads) - min(loads) <= max(sc.max_duration_s for s in suites for sc in s.scenarios)
    # the command server keys its jobs and report by suite name, as eval does: one name twice is refused
    with pytest.raises(SuiteError, match="share the name 'lmo_basic'"):
        load_suites(["cfg/suites/lmo_basic.yaml", "cfg/suites/lmo_basic.yaml"], spec)
    # the protocol carries a torso wrench: a suite that pushes the pelvis is refused, not run on the torso
    with pytest.raises(SuiteError, match="force_on_pelvis.*carries a torso wrench only"):
        load_suites(["cfg/suites/push_site.yaml"], spec)


# --- end to end -------------------------------------------------------------------------------------------------
def test_end_to_end_lockstep_run_writes_the_report(exports, suite_file, tmp_path):
    out = tmp_path / "run"
    env = _env()
    env.pop("REDIS_URL", None)  # the script starts (and stops) its own redis-server
    # one sim server hosting both robots (one per scenario), driven by one planner: the batched path end to end
    r = subprocess.run([PY, "-m", "twist_lmo.sim2sim.run", str(exports["teacher"]), "--suite", str(suite_file), "--out", str(out),
                        "--workers", "1", "--robots", "2"], cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=180)
    assert r.returncode in (0, 1), r.stdout[-3000:] + r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    assert r.returncode == (0 if rep["passed"] else 1)
    rows = rep["suites"]["s2s_tiny"]["scenarios"]
    assert set(rows) == {"stand", "step"}
    for row in rows.values():
        assert len(row["per_seed"]) == 1 and math.isfinite(row["worst"]["position_error_m"])
    sim = rep["sim2sim"]["sim"]
    # speed is measured by the sim2sim report and docs, not asserted in a unit test (the machine may be busy)
    assert sim["mode"] == "lockstep" and sim["privileged_from_sim"] and sim["realtime_factor"] > 0 and sim["robots"] == 2
    assert sim["counts"]["lockstep_timeouts"] == 0 and sum(sim["counts"]["rejected"].values()) == 0
    assert sim["world"]["physics"]["dt"] == 0.001 and sim["world"]["substeps"] == 20
    # every process's CPU is accounted per tick: sim servers, planners and the private Redis the script started
    assert sim["cpu_s"] > 0 and rep["sim2sim"]["planner"]["cpu_s"] > 0 and rep["sim2sim"]["redis_cpu_s"] > 0
    md = (out / "report.md").read_text()
    assert "| stand |" in md and "real time" in md and "CPU per control tick" in md
    ticks = (out / "sim_ticks.csv").read_text().splitlines()
    cols = ticks[0].split(",")
    prims = {line.split(",")[cols.index("primitive")] for line in ticks[1:]}
    assert prims <= set(PRIMITIVES) and "approach" in prims
    assert {line.split(",")[cols.index("robot")] for line in ticks[1:]} == {"0", "1"}  # each scenario on its own robot
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return
    assert (out / "plots" / "s2s_tiny__step__s0.png").is_file()


def test_link_counts_an_outage_and_recovers(tmp_path):
    if find_redis_server() is None:
        pytest.fail(f"these tests need a real redis-server: {INSTALL_HINT}")
    server = LocalRedis().start()
    try:
        link = Link(server.url, "t", socket_timeout=0.5, backoff=(0.01, 0.05))
        assert link.call(lambda r: r.ping())
        server.stop()
        with pytest.raises(Exception):
            link.call(lambda r: r.ping())
        server.start()
        assert link.wait(lambda r: r.ping(), give_up_at=time.monotonic() + 10)
        assert link.disconnects == 1 and link.reconnects == 1
    finally:
        server.close()
