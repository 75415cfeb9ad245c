"""Run folders: ``logs/<expid>/`` with the resolved config, the schema, checkpoints and reports.

Checkpoints are written atomically (temp file in the same folder, fsync, rename), so a run killed at any moment
leaves only complete ``model_<iter>.pt`` files, and the latest of them is where a re-run resumes. A run that ended
with a checkpoint selection (twist_lmo/selection.py) names in ``selected.json`` the checkpoint it hands on: what
the evaluation, the export and a student take when no iteration is given.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import torch
import yaml

from twist_lmo.config import PROJECT_ROOT
from twist_lmo.files import atomic_write_bytes, write_text
from twist_lmo.schema import ObsSchema

LOGS_DIR = Path(os.environ.get("TWIST_LMO_LOGS", PROJECT_ROOT / "logs"))
_EXPID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_CKPT = re.compile(r"^model_(\d+)\.pt$")
SELECTION_FILE = "selected.json"


class RunError(ValueError):
    """A run folder or checkpoint problem; the message names the path."""


def validate_expid(expid: str) -> str:
    if not isinstance(expid, str) or not _EXPID.match(expid) or ".." in expid:
        raise RunError(
            f"invalid experiment id {expid!r}: use 1-64 letters, digits, '_', '-' or '.', starting with a letter or digit"
        )
    return expid


def run_dir(expid: str) -> Path:
    return LOGS_DIR / validate_expid(expid)


def existing_run(expid: str) -> Path:
    d = run_dir(expid)
    if not (d / "config.yaml").is_file():
        raise RunError(f"no run '{expid}': {d} has no config.yaml (train it first, e.g. bash train_teacher.sh {expid})")
    return d


def checkpoints(d: Path) -> dict[int, Path]:
    out = {}
    for p in d.glob("model_*.pt"):
        m = _CKPT.match(p.name)
        if m:
            out[int(m.group(1))] = p
    return dict(sorted(out.items()))


def checkpoint_path(d: Path, iteration: int | None = None) -> Path:
    ckpts = checkpoints(d)
    if not ckpts:
        raise RunError(f"run {d.name} has no checkpoint (no model_<iter>.pt in {d})")
    if iteration is None:
        return ckpts[max(ckpts)]
    if iteration not in ckpts:
        raise RunError(f"run {d.name} has no checkpoint {iteration}; available: {list(ckpts)}")
    return ckpts[iteration]


def selected_iteration(d: Path) -> int | None:
    """The iteration the run's checkpoint selection chose, or None where it made none."""
    p = d / SELECTION_FILE
    if not p.is_file():
        return None
    try:
        iteration = json.loads(p.read_text())["iteration"]
    except (ValueError, KeyError, TypeError) as e:
        raise RunError(f"{p} is not a checkpoint selection ({type(e).__name__}: {e}): delete it, or run python -m twist_lmo.selection {d.name}") from e
    if not isinstance(iteration, int) or iteration not in checkpoints(d):
        raise RunError(f"{p} selects checkpoint {iteration!r}, which {d} does not hold: delete it, or run python -m twist_lmo.selection {d.name}")
    return iteration


def chosen_checkpoint(d: Path, iteration: int | None = None) -> Path:
    """The checkpoint a run hands on: ``iteration`` if given, else the selected one, else the latest."""
    return checkpoint_path(d, selected_iteration(d) if iteration is None else iteration)


def write_selection(d: Path, record: dict) -> None:
    write_text(d / SELECTION_FILE, json.dumps(record, indent=1))


def clear_selection(d: Path) -> bool:
    """Forget a selection (a resumed run trains on past it); returns whether there was one."""
    p = d / SELECTION_FILE
    if p.is_file():
        p.unlink()
        return True
    return False


def save_checkpoint(obj: dict, path: Path) -> None:
    atomic_write_bytes(path, lambda f: torch.save(obj, f))


def load_checkpoint(path: Path, map_location: str = "cpu") -> dict:
    try:
        data = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # torch raises many kinds on a truncated or foreign file
        raise RunError(f"checkpoint {path} is corrupt or not a twist_lmo checkpoint: {type(e).__name__}: {e}") from e
    if not isinstance(data, dict) or "actor_state_dict" not in data:
        raise RunError(f"checkpoint {path} is not a twist_lmo checkpoint (no actor_state_dict)")
    return data


def save_run_files(d: Path, cfg: dict, schema: ObsSchema) -> None:
    """Write the resolved config and schema at (re)start; temp files of a save that was killed are removed."""
    d.mkdir(parents=True, exist_ok=True)
    for stale in d.glob(".model_*.tmp"):
        stale.unlink()
    write_text(d / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
    write_text(d / "schema.json", json.dumps(schema.to_dict(), indent=1))


def load_run_config(d: Path) -> dict:
    with open(d / "config.yaml") as f:
        return yaml.safe_load(f)


def load_run_schema(d: Path) -> ObsSchema:
    p = d / "schema.json"
    if not p.is_file():
        raise RunError(f"run {d.name} has no schema.json")
    return ObsSchema.from_dict(json.loads(p.read_text()))


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
