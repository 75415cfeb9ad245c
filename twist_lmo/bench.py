"""Benchmarks: ``python -m twist_lmo.bench env|train|policy ...`` (each well under 60 s).

- env: in one run, on the same model, dt, decimation and thread count,
  raw_physics_steps_per_s (mujoco.batch stepping alone, constant controls: the ceiling),
  env_steps_per_s (the full LmoEnv step with random actions: observations with history, rewards, resets,
  randomization, upper-body stream) and naive_loop_steps_per_s (a Python loop of mj_step over N MjData).
- train: train_steps_per_s of the whole training loop (collection + PPO update) with the teacher config (plus any
  ``key=value`` overrides), next to raw_physics_steps_per_s at the same N and threads, and the share of the loop's
  time each half took, also in seconds per iteration.
- policy: batch-1 latency of an exported controller (see twist_lmo/deploy_bench.py).

Counts are control steps (one env advanced by ``decimation`` physics substeps).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time

import mujoco
import mujoco.batch
import numpy as np

from twist_lmo.config import load_config
from twist_lmo.curriculum import MAX_LEVEL
from twist_lmo.robot import Robot


def _timed(fn, seconds: float, min_calls: int = 3) -> float:
    """Calls per second of fn over at least ``seconds`` (after one warm-up call)."""
    fn()
    n, t0 = 0, time.perf_counter()
    while n < min_calls or time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0)


def raw_physics_rate(cfg: dict, num_envs: int, threads: int, seconds: float) -> float:
    robot = Robot.load(cfg["env"]["mjcf"])
    decimation = int(cfg["env"]["decimation"])
    batch = mujoco.batch.Batch(robot.model, num_envs, nthread=threads, persistent=True)
    batch.reset(keyframe=0)
    ctrl = batch.bind("ctrl")
    ctrl[:, robot.actuator_ids] = robot.default_joint_pos
    return num_envs * _timed(lambda: batch.step(nstep=decimation, stage=mujoco.mjtStage.mjSTAGE_VEL), seconds)


def naive_loop_rate(cfg: dict, num_envs: int, seconds: float) -> float:
    robot = Robot.load(cfg["env"]["mjcf"])
    m = robot.model
    decimation = int(cfg["env"]["decimation"])
    datas = []
    for _ in range(num_envs):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        datas.append(d)

    def step():
        for d in datas:
            d.ctrl[robot.actuator_ids] = robot.default_joint_pos
            for _ in range(decimation):
                mujoco.mj_step(m, d)
            # what a per-env Python env reads back each step
            _ = d.qpos.copy(), d.qvel.copy(), d.sensordata.copy()

    return num_envs * _timed(step, seconds, min_calls=1)


def bench_env(num_envs: int, threads: int, seconds: float = 6.0) -> dict:
    from twist_lmo.env import LmoEnv  # noqa: PLC0415

    cfg = load_config("env")
    threads = threads or os.cpu_count() or 1
    raw = raw_physics_rate(cfg, num_envs, threads, seconds)
    env = LmoEnv(cfg, num_envs=num_envs, threads=threads)
    env.set_curriculum_level(MAX_LEVEL)  # the curriculum's end: no assist; pushes, arm motion, payloads all active
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (num_envs, env.num_actions))
    env_rate = num_envs * _timed(lambda: env.step(actions), seconds)
    naive = naive_loop_rate(cfg, min(num_envs, 256), seconds / 2)
    return {
        "num_envs": num_envs,
        "threads": threads,
        "raw_physics_steps_per_s": round(raw),
        "env_steps_per_s": round(env_rate),
        "naive_loop_steps_per_s": round(naive),
        "env_over_raw": round(env_rate / raw, 3),
        "env_over_naive": round(env_rate / naive, 2),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
        "physics_dt": float(env.robot.model.opt.timestep),
        "decimation": env.decimation,
    }


def bench_train(num_envs: int | None, threads: int, iterations: int = 3, device: str = "cpu", overrides: list[str] = ()) -> dict:
    os.environ.setdefault("TWIST_LMO_LOGS", tempfile.mkdtemp(prefix="twist_lmo_bench_"))
    from twist_lmo.train import build_runner  # noqa: PLC0415

    fixed = [f"env.threads={threads}", "train.eval_interval=0", "train.max_minutes=0"]
    if num_envs:
        fixed.append(f"env.num_envs={num_envs}")
    cfg = load_config("teacher", [*overrides, *fixed])
    runner, env = build_runner(cfg, "bench_train", device)
    n = env.num_envs
    steps_per_iter = n * cfg["train"]["runner"]["num_steps_per_env"]
    runner.learn(1, init_at_random_ep_len=True)  # warm-up
    times = []  # (collection s, update s) per iteration, as rsl-rl's runner hands them to its logger
    log = runner.logger.log

    def timed_log(**kw):
        times.append((kw["collect_time"], kw["learn_time"]))
        return log(**kw)

    runner.logger.log = timed_log
    physics_before, t0 = env.physics_s, time.perf_counter()
    runner.learn(iterations)
    train_rate = steps_per_iter * iterations / (time.perf_counter() - t0)
    physics = env.physics_s - physics_before
    collect, learn = (sum(t[i] for t in times) for i in (0, 1))
    raw = raw_physics_rate(cfg, n, env.batch.nthread, 5.0)
    return {
        "num_envs": n,
        "threads": env.batch.nthread,
        "iterations": iterations,
        "train_steps_per_s": round(train_rate),
        "raw_physics_steps_per_s": round(raw),
        "train_over_raw": round(train_rate / raw, 3),
        "collection_share": round(collect / (collect + learn), 3) if times else None,
        "update_share": round(learn / (collect + learn), 3) if times else None,
        # seconds per iteration: the update's own cost, comparable across flags when the host's speed moves the rates
        "collection_s_per_iteration": round(collect / len(times), 3) if times else None,
        "update_s_per_iteration": round(learn / len(times), 3) if times else None,
        # the collection's time inside MuJoCo, and the physics rate at the states training visits (walking, falling,
        # resetting: more contacts than the standing robots of raw_physics_steps_per_s)
        "physics_s_per_iteration": round(physics / iterations, 3),
        "training_physics_steps_per_s": round(steps_per_iter * iterations / physics) if physics > 0 else None,
        "device": device,
        "overrides": list(overrides),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.bench", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    pe = sub.add_parser("env", help="env vs raw physics vs naive loop")
    pe.add_argument("--num-envs", type=int, default=1024)
    pe.add_argument("--threads", type=int, default=0, help="0 = all cores")
    pe.add_argument("--seconds", type=float, default=6.0, help="time per measurement")
    pe.add_argument("--json", default=None)
    pt = sub.add_parser("train", help="training loop vs raw physics")
    pt.add_argument("--num-envs", type=int, default=None, help="default: the teacher config's")
    pt.add_argument("--threads", type=int, default=0)
    pt.add_argument("--iterations", type=int, default=3)
    pt.add_argument("--device", default="cpu")
    pt.add_argument("--json", default=None)
    pt.add_argument("overrides", nargs="*", help="teacher config overrides, key.sub=value")
    pp = sub.add_parser("policy", help="batch-1 latency of an exported controller")
    pp.add_argument("exported_dir")
    pp.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.what == "env":
        result = bench_env(args.num_envs, args.threads, args.seconds)
    elif args.what == "train":
        result = bench_train(args.num_envs, args.threads or os.cpu_count() or 1, args.iterations, args.device, args.overrides)
    else:
        from twist_lmo.deploy_bench import bench_policy  # noqa: PLC0415

        result = bench_policy(args.exported_dir)
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
