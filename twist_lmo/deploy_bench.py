"""Batch-1 latency of an exported controller (``python -m twist_lmo.bench policy <exported-dir>``).

Times, call by call (perf_counter_ns), after a warm-up:

- ``onnx_step``: ``DeployedStep.__call__`` on onnxruntime (intra/inter-op threads 1, sequential, all graph
  optimizations): input checks + session.run of the whole exported step (scale/clip, history, normalizer, network,
  targets, next state) — what a deployment pays per tick for inference;
- ``onnx_session_run``: the bare ``session.run`` with prepared inputs (the floor);
- ``torchscript_step``: the same step through the TorchScript file (torch intra-op threads 1, inference mode);
- ``controller_tick``: ``LmoController.step`` on onnxruntime: frame building (reference shaping, gait clock, joint
  offsets, last action, the leg odometry where the policy observes it), command validation and the step.

Targets (issue 5): ONNX Runtime step median <= 0.1 ms, p99 <= 0.5 ms.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np

from twist_lmo.deploy import LmoController, load_policy

ORT_MEDIAN_MS = 0.1
ORT_P99_MS = 0.5
# each sole minus the pelvis (world axes, m) of assets/g1_23dof.xml at its stand keyframe (the sim world's foot_rel
# after a reset): what the leg odometry of a policy that observes it (deploy.ODOMETRY_TERMS) is fed in the controller tick
STANDING_FOOT_REL = np.array([[0.014, 0.118, -0.786], [0.014, -0.118, -0.786]])


def _stats(samples_ns: np.ndarray) -> dict:
    ms = samples_ns / 1e6
    return {
        "median_ms": round(float(np.median(ms)), 5),
        "p99_ms": round(float(np.percentile(ms, 99)), 5),
        "mean_ms": round(float(np.mean(ms)), 5),
        "max_ms": round(float(np.max(ms)), 5),
        "calls": int(len(ms)),
    }


def _time(fn, calls: int, warmup: int) -> dict:
    for _ in range(warmup):
        fn()
    out = np.empty(calls, np.int64)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return _stats(out)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def bench_policy(exported_dir: str | Path, calls: int = 5000, warmup: int = 500) -> dict:
    """Latency figures of one exported folder as a JSON-ready dict (``passed`` = the ONNX Runtime targets met)."""
    import torch  # noqa: PLC0415

    d = Path(exported_dir)
    rng = np.random.default_rng(0)
    onnx = load_policy(d, "onnx", threads=1)
    ts = load_policy(d, "torchscript")
    frame = rng.standard_normal((1, onnx.frame_size)).astype(np.float32) * 0.1
    priv = rng.standard_normal((1, onnx.privileged_size)).astype(np.float32) * 0.1 if onnx.needs_privileged else None
    state = onnx.initial_state(1)
    state[:, 0] = 1.0  # a running controller (history in use)

    result: dict = {
        "exported_dir": str(d),
        "expid": onnx.meta["training"]["expid"],
        "iteration": onnx.meta["training"]["iteration"],
        "model": onnx.meta["model"]["class_name"],
        "recurrent": onnx.meta["model"]["rnn_type"],
        "frame_size": onnx.frame_size,
        "state_size": onnx.state_size,
        "privileged_size": onnx.privileged_size,
        "batch": 1,
        "machine": f"{_cpu_name()}, {os.cpu_count()} logical CPUs, load average {os.getloadavg()[0]:.2f}",
        "versions": {"onnxruntime": onnx.meta["versions"]["onnxruntime"], "torch": torch.__version__},
    }
    result["onnx_step"] = _time(lambda: onnx(frame, state, priv), calls, warmup)
    sess = onnx._run.session
    feed = {"frame": frame, "state": state}
    if priv is not None:
        feed["privileged"] = priv
    result["onnx_session_run"] = _time(lambda: sess.run(None, feed), calls, warmup)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        result["torchscript_step"] = _time(lambda: ts(frame, state, priv), calls, warmup)
    finally:
        torch.set_num_threads(threads)

    ctl = LmoController(onnx)
    meta = onnx.meta
    nj = len(meta["robot"]["joint_names"])
    u = np.array([1.0, 0.0, 0.0, meta["commands"]["height_range"][1]])
    gyro, grav = np.zeros(3), np.array([0.0, 0.0, -1.0])
    q, qd = np.asarray(meta["robot"]["default_joint_pos"]), np.zeros(nj)
    foot_rel = STANDING_FOOT_REL if ctl.needs_odometry else None
    result["controller_tick"] = _time(
        lambda: ctl.step(u, gyro, grav, q, qd, None if priv is None else priv[0], yaw=0.0, foot_rel=foot_rel), calls // 2, warmup
    )

    o = result["onnx_step"]
    result["targets"] = {"onnx_median_ms": ORT_MEDIAN_MS, "onnx_p99_ms": ORT_P99_MS}
    result["passed"] = bool(o["median_ms"] <= ORT_MEDIAN_MS and o["p99_ms"] <= ORT_P99_MS)
    return result


def format_result(r: dict) -> str:
    kind = r["model"] + (f", {r['recurrent']}" if r["recurrent"] else "")
    lines = [f"policy latency, batch 1: {r['exported_dir']} ({kind}, frame {r['frame_size']}, state {r['state_size']})"]
    for key in ("onnx_step", "onnx_session_run", "torchscript_step", "controller_tick"):
        s = r[key]
        lines.append(
            f"  {key:<18} median {s['median_ms'] * 1e3:7.1f} us   p99 {s['p99_ms'] * 1e3:7.1f} us   "
            f"max {s['max_ms'] * 1e3:8.1f} us   ({s['calls']} calls)"
        )
    t = r["targets"]
    verdict = "PASS" if r["passed"] else "FAIL"
    lines.append(f"  ONNX Runtime targets: median <= {t['onnx_median_ms'] * 1e3:.0f} us, p99 <= {t['onnx_p99_ms'] * 1e3:.0f} us: {verdict}")
    return "\n".join(lines)


if __name__ == "__main__":
    import json
    import sys

    res = bench_policy(sys.argv[1])
    print(format_result(res))
    print(json.dumps(res))
