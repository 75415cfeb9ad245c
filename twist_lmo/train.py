"""Teacher training: ``python -m twist_lmo.train <expid> [device] [key=value ...] [--fresh]``.

Re-running an existing expid resumes from its latest checkpoint with the saved config (command-line overrides
still apply on top, e.g. a longer ``train.max_minutes``); ``--fresh`` starts over in an empty folder. With
``train.select`` the run ends by choosing among its last checkpoints on validation seeds (twist_lmo/selection.py).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
import sys

import torch

from twist_lmo.config import ConfigError, load_config, merge, parse_override
from twist_lmo.env import LmoEnv
from twist_lmo.runner import LmoRunner, require_kl_anneal, set_torch_threads
from twist_lmo.runs import RunError, checkpoint_path, checkpoints, clear_selection, load_run_config, run_dir, save_run_files
from twist_lmo.selection import describe_budget, require_select, select_checkpoint, training_minutes
from twist_lmo.vecenv import RslVecEnv


def check_device(device: str) -> str:
    if device == "cpu":
        return device
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device '{device}' requested but torch sees no CUDA GPU (torch {torch.__version__})")
        return device
    raise ConfigError(f"device must be 'cpu' or 'cuda[:N]', got '{device}'")


def resolve_run_config(expid: str, cfg_name: str, overrides: list[str], fresh: bool) -> tuple[dict, bool]:
    """The config of a new run, or of the run being resumed (plus overrides). Returns (cfg, resuming)."""
    d = run_dir(expid)
    if fresh:
        cfg = load_config(cfg_name, overrides)  # a bad override is refused before the old run is deleted
        if d.exists():
            shutil.rmtree(d)
        return cfg, False
    if d.exists() and checkpoints(d) and (d / "config.yaml").is_file():
        cfg = load_run_config(d)
        for o in overrides:
            cfg = merge(cfg, parse_override(o))
        return cfg, True
    return load_config(cfg_name, overrides), False


def make_run_env(cfg: dict, expid: str) -> tuple[LmoEnv, Path]:
    """Seed torch, build and check the env, print its schema and write the run folder's config and schema."""
    t = cfg["train"]
    set_torch_threads(int(t["torch_threads"]))
    torch.manual_seed(int(t["seed"]))
    env = LmoEnv(cfg)
    env.check_schema()
    print(env.schema.format(), flush=True)
    d = run_dir(expid)
    save_run_files(d, cfg, env.schema)
    return env, d


def check_symmetry(runner_cfg: dict) -> None:
    """rsl-rl's symmetry augmentation refuses recurrent models deep inside PPO; say here which key to change."""
    recurrent = [m for m in ("actor", "critic") if str(runner_cfg.get(m, {}).get("class_name", "")).endswith("RNNModel")]
    if runner_cfg["algorithm"].get("symmetry_cfg") and recurrent:
        raise ConfigError(
            f"train.runner.algorithm.symmetry_cfg (left-right augmentation, on by default) does not support the recurrent "
            f"{' and '.join(recurrent)}; pass train.runner.algorithm.symmetry_cfg=null"
        )


def build_runner(cfg: dict, expid: str, device: str) -> tuple[LmoRunner, LmoEnv]:
    t = cfg["train"]
    check_symmetry(t["runner"])  # before the run folder is written
    kl_anneal = require_kl_anneal(t.get("kl_anneal"), t["runner"]["algorithm"])  # runs saved before session 24 lack the key
    minutes = training_minutes(t)
    env, d = make_run_env(cfg, expid)
    vec = RslVecEnv(env, device=device)
    runner_cfg = dict(t["runner"])
    term_names = [name for name, *_ in env.reward_terms]
    runner = LmoRunner(vec, runner_cfg, log_dir=str(d), device=device, term_names=term_names, max_minutes=minutes,
                         kl_anneal=kl_anneal)
    return runner, env


def prepare_run(runner: LmoRunner, cfg: dict, expid: str, device: str, resuming: bool, wrap_eval=None) -> int:
    """Resume from the latest checkpoint if asked (a run that trains on voids its checkpoint selection), register
    the periodic suite evaluation (optionally wrapped), and return the number of iterations left to train. Shared
    by the teacher and the student."""
    if resuming:
        if clear_selection(run_dir(expid)):
            print(f"{expid}: the earlier checkpoint selection is void (the run trains on); a new one ends the run", flush=True)
        ckpt = checkpoint_path(run_dir(expid))
        runner.load(str(ckpt), map_location=device)
        print(f"resuming {expid} from {ckpt.name} (iteration {runner.current_learning_iteration})", flush=True)
    every = int(cfg["train"]["eval_interval"])
    if every > 0:
        from twist_lmo.eval import periodic_evaluation  # noqa: PLC0415 (eval imports this module)

        evaluate = periodic_evaluation(cfg, expid, device)
        runner.periodic.append((every, wrap_eval(evaluate) if wrap_eval else evaluate))
    return max(int(cfg["train"]["max_iterations"]) - runner.iterations_done(), 0)


def finish_run(cfg: dict, expid: str, device: str) -> None:
    """End a trained run with its checkpoint selection, where configured. Shared by the teacher and the student."""
    select = require_select(cfg["train"].get("select"))
    if select:
        select_checkpoint(expid, select, device)


def parse_stage_args(prog: str, doc: str, argv: list[str] | None, positionals: tuple[str, ...] = (), **extra):
    """``<expid> [positionals] [device] [key=value ...] [--fresh]``, as the teacher and student stages take them."""
    p = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    p.add_argument("expid")
    for name in positionals:
        p.add_argument(name)
    p.add_argument("device", nargs="?", default="cpu")
    p.add_argument("overrides", nargs="*", help="key.sub=value config overrides")
    p.add_argument("--fresh", action="store_true", help="delete an existing run of this expid and start over")
    for flag, kwargs in extra.items():
        p.add_argument(f"--{flag}", **kwargs)
    args = p.parse_args(argv)
    if "=" in args.device:  # argparse puts a first override in 'device' when the device is omitted
        args.overrides.insert(0, args.device)
        args.device = "cpu"
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_stage_args("python -m twist_lmo.train", __doc__, argv,
                            config={"default": "teacher", "help": "config name in cfg/ (default: teacher)"})
    try:
        device = check_device(args.device)
        cfg, resuming = resolve_run_config(args.expid, args.config, args.overrides, args.fresh)
        runner, env = build_runner(cfg, args.expid, device)
        remaining = prepare_run(runner, cfg, args.expid, device, resuming)
        print(f"training {args.expid} on {device}: {env.num_envs} envs, up to {remaining} iterations, {describe_budget(cfg['train'])}", flush=True)
        why = runner.learn_until_done(remaining)
        print(f"stopped: {why}; checkpoints in {run_dir(args.expid)}", flush=True)
        finish_run(cfg, args.expid, device)
    except (ConfigError, RunError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
