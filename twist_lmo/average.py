"""Checkpoint averaging, an offline experiment (docs/teacher.md, session 23): a new run folder whose one checkpoint
holds the mean of some of a run's checkpoints (actor and critic weights, normaliser statistics included), to
evaluate like any run:

    python -m twist_lmo.average <expid> <new_expid> <new_iteration> <iteration> [<iteration> ...]
    python -m twist_lmo.eval <new_expid> --checkpoint <new_iteration> --seeds 10
"""

from __future__ import annotations

import argparse
import shutil
import sys

import torch

from twist_lmo.runs import RunError, checkpoint_path, existing_run, load_checkpoint, run_dir, save_checkpoint


def average(expid: str, new_expid: str, new_iteration: int, iterations: list[int]):
    """Write ``logs/<new_expid>/model_<new_iteration>.pt`` with its source's config and schema; returns its path."""
    source, target = existing_run(expid), run_dir(new_expid)
    theirs = target / "config.yaml"
    if target == source or (theirs.is_file() and theirs.read_bytes() != (source / "config.yaml").read_bytes()):
        raise RunError(f"the averaged checkpoint goes into a run folder of its own or of {expid}'s earlier averages; "
                       f"{target} holds another run: pick another new_expid")
    ckpts = [load_checkpoint(checkpoint_path(source, i)) for i in iterations]
    mean = dict(ckpts[-1], iter=new_iteration)
    for key in ("actor_state_dict", "critic_state_dict"):
        mean[key] = {name: torch.stack([c[key][name] for c in ckpts]).float().mean(0).to(t.dtype) if t.is_floating_point() else t
                     for name, t in ckpts[-1][key].items()}
    target.mkdir(parents=True, exist_ok=True)
    for name in ("config.yaml", "schema.json"):
        shutil.copy(source / name, target / name)
    path = target / f"model_{new_iteration}.pt"
    save_checkpoint(mean, path)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m twist_lmo.average", description=__doc__.splitlines()[0])
    p.add_argument("expid")
    p.add_argument("new_expid")
    p.add_argument("new_iteration", type=int)
    p.add_argument("iterations", type=int, nargs="+")
    args = p.parse_args(argv)
    try:
        path = average(args.expid, args.new_expid, args.new_iteration, args.iterations)
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{path}: the mean of {args.expid}'s checkpoints {args.iterations}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
