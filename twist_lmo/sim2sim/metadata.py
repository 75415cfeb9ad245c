"""What sim2sim reads from an export's policy.json, in one place, with clear errors.

The export (twist_lmo.export, loaded by twist_lmo.deploy) writes ``<exported>/policy.json``. Both servers need a
few facts from it before (or without) loading the network: the joint order, which joints the policy drives, the
default pose, gains and limits, the control period and the command spec (value sets and reference shaping).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twist_lmo.commands import CommandSpec

# Observation noise of the deployable terms when the metadata does not carry the schema (cfg/env.yaml values).
DEFAULT_SENSOR_NOISE = {"base_ang_vel": 0.2, "projected_gravity": 0.05, "joint_pos_rel": 0.01, "joint_vel": 1.5, "heading_error": 0.02}
DEFAULT_TERMINATIONS = {"min_height": 0.45, "max_tilt": 0.8}


class MetadataError(ValueError):
    """policy.json is missing or lacks a fact sim2sim needs; the message names the file and key."""


@dataclass(frozen=True)
class ExportFacts:
    path: Path  # policy.json
    raw: dict
    joint_names: tuple[str, ...]
    action_joint_names: tuple[str, ...]
    upper_joint_names: tuple[str, ...]  # joint_names without the action joints, in joint_names order
    default_joint_pos: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    effort_limit: np.ndarray
    joint_range: np.ndarray | None  # (J, 2) or None when the export does not state it
    control_dt: float
    spec: CommandSpec
    stand_height: float  # default base height of the robot model (m)
    mjcf: str | None

    @property
    def action_idx(self) -> np.ndarray:
        return np.array([self.joint_names.index(n) for n in self.action_joint_names], np.int64)

    @property
    def upper_idx(self) -> np.ndarray:
        return np.array([self.joint_names.index(n) for n in self.upper_joint_names], np.int64)

    def sensor_noise(self) -> dict[str, float]:
        """Uniform noise half-widths of the controller's inputs as trained (schema), else the config defaults."""
        out = dict(DEFAULT_SENSOR_NOISE)
        terms = (self.raw.get("observation") or {}).get("terms")
        if isinstance(terms, list):
            for t in terms:
                if isinstance(t, dict) and t.get("name") in out:
                    out[t["name"]] = float(t.get("noise", 0.0))
        return out

    def terminations(self) -> dict[str, float]:
        out = dict(DEFAULT_TERMINATIONS)
        cfg = (self.raw.get("training") or {}).get("config") or self.raw.get("config") or {}
        try:
            terms = cfg["env"]["terminations"]
            out["min_height"] = float(terms["base_too_low"]["min_height"])
            out["max_tilt"] = float(terms["base_tilted"]["max_tilt"])
        except (TypeError, KeyError):
            pass
        return out


def _get(meta: dict, where: Path, *keys: str):
    for k in keys:
        if k in meta:
            return meta[k]
    raise MetadataError(f"{where}: no '{keys[0]}' entry (sim2sim needs it)")


def _vector(meta: dict, where: Path, key: str, n: int) -> np.ndarray:
    v = np.asarray(_get(meta, where, key), float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise MetadataError(f"{where}: '{key}' must be {n} finite numbers (one per joint), got shape {v.shape}")
    return v


def spec_from_metadata(meta: dict, control_dt: float, where: Path) -> CommandSpec:
    c = None
    for key in ("command_spec", "commands", "command"):
        if isinstance(meta.get(key), dict):
            c = meta[key]
            break
    if c is None:
        raise MetadataError(f"{where}: no command spec ('command_spec' with cruise_speed, max_accel, height_range, height_rate)")
    try:
        spec = CommandSpec.from_dict(c, control_dt)
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise MetadataError(f"{where}: malformed command spec {c!r}: {e}") from e
    if spec.cruise.shape != (3,) or spec.accel.shape != (3,):
        raise MetadataError(f"{where}: command spec cruise_speed and max_accel need 3 values each")
    return spec


def load_facts(exported: str | Path) -> ExportFacts:
    d = Path(exported)
    path = d / "policy.json" if d.is_dir() else d
    if not path.is_file():
        raise MetadataError(f"{d}: no policy.json (export the run first: python -m twist_lmo.export <expid>)")
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise MetadataError(f"{path}: not readable JSON: {e}") from e
    if not isinstance(meta, dict):
        raise MetadataError(f"{path}: expected a JSON object")
    for nested in ("robot", "control"):  # policy.json sections (docs/export.md); top-level keys win
        if isinstance(meta.get(nested), dict):
            meta = {**meta[nested], **meta}
    names = tuple(str(n) for n in _get(meta, path, "joint_names"))
    n = len(names)
    actions = tuple(str(x) for x in _get(meta, path, "action_joint_names"))
    unknown = [a for a in actions if a not in names]
    if unknown:
        raise MetadataError(f"{path}: action joints {unknown} are not in joint_names")
    control_dt = meta.get("control_dt", (meta.get("control") or {}).get("dt"))
    if control_dt is None and "physics_dt" in meta and "decimation" in meta:
        control_dt = float(meta["physics_dt"]) * int(meta["decimation"])
    if not isinstance(control_dt, (int, float)) or not 0 < control_dt < 1:
        raise MetadataError(f"{path}: 'control_dt' (or physics_dt x decimation) must be a period in seconds, got {control_dt!r}")
    jr = meta.get("joint_range")
    joint_range = np.asarray(jr, float) if jr is not None else None
    if joint_range is not None and joint_range.shape != (n, 2):
        raise MetadataError(f"{path}: 'joint_range' must be {n} [low, high] pairs")
    spec = spec_from_metadata(meta, float(control_dt), path)
    return ExportFacts(
        path=path,
        raw=meta,
        joint_names=names,
        action_joint_names=actions,
        upper_joint_names=tuple(x for x in names if x not in actions),
        default_joint_pos=_vector(meta, path, "default_joint_pos", n),
        kp=_vector(meta, path, "kp", n),
        kd=_vector(meta, path, "kd", n),
        effort_limit=_vector(meta, path, "effort_limit", n),
        joint_range=joint_range,
        control_dt=float(control_dt),
        spec=spec,
        stand_height=float(meta.get("stand_height", spec.stand_height)),
        mjcf=meta.get("mjcf"),
    )
