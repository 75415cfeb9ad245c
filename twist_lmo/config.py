"""YAML configuration: load the defaults in cfg/, apply ``key.sub=value`` overrides, refuse what cannot be right.

A run's config is one nested dict. Overrides may only change keys that the defaults define (a typo fails with
the key's dotted path and the closest known names), except below a few *open* mappings (reward terms,
observation terms, suites) where adding a key is the point. Values are parsed as YAML, so ``x=0.5``, ``x=[1, 2]``
and ``x=null`` all work.
"""

from __future__ import annotations

import copy
import difflib
from pathlib import Path
from typing import Any

import yaml

PROJECT_ROOT = Path(__file__).resolve().parent.parent
CFG_DIR = PROJECT_ROOT / "cfg"

# Mappings whose children are named entries chosen by the user (one reward term = one config line).
OPEN_MAPPINGS = (
    "env.rewards",
    "env.observations.policy",
    "env.observations.privileged",
    "train.runner",
)


class ConfigError(ValueError):
    """A configuration problem, always naming the offending key."""


def load_yaml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    with open(path) as f:
        try:
            data = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ConfigError(f"{path}: not valid YAML: {e}") from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def _is_open(path: str) -> bool:
    return any(path == p or path.startswith(p + ".") for p in OPEN_MAPPINGS)


def merge(base: dict, update: dict, path: str = "", strict: bool = True) -> dict:
    """Deep-merge ``update`` into a copy of ``base``; with ``strict``, unknown keys outside open mappings are
    errors (overrides, config files over their base); ``strict=False`` takes them (a saved run's config)."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        dotted = f"{path}.{key}" if path else str(key)
        if key not in out:
            if strict and not _is_open(path) and not _is_open(dotted):
                known = difflib.get_close_matches(str(key), [str(k) for k in out], n=3)
                hint = f" (did you mean {', '.join(known)}?)" if known else ""
                raise ConfigError(f"unknown config key '{dotted}'{hint}")
            out[key] = copy.deepcopy(value)
        elif isinstance(out[key], dict) and isinstance(value, dict):
            out[key] = merge(out[key], value, dotted, strict)
        else:
            out[key] = copy.deepcopy(value)
    return out


def parse_override(text: str) -> dict:
    """``a.b.c=value`` → ``{"a": {"b": {"c": value}}}`` with the value parsed as YAML."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' is not of the form key.sub=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override '{text}' has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        raise ConfigError(f"override '{key}': value '{raw}' is not valid YAML: {e}") from e
    nested: Any = value
    for part in reversed(key.split(".")):
        nested = {part: nested}
    return nested


def load_config(name: str = "teacher", overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """Load ``cfg/<name>.yaml`` (which may name a ``base`` file it extends), then apply overrides."""
    cfg = _load_with_base(CFG_DIR / f"{name}.yaml")
    for text in overrides:
        cfg = merge(cfg, parse_override(text))
    return cfg


def _load_with_base(path: Path) -> dict:
    """A config file over the one it names as ``base``: it may add top-level sections (``train``, ``student``), but
    inside a section its base defines, a key the base lacks is a typo, refused like an override's."""
    data = load_yaml(path)
    base_name = data.pop("base", None)
    if base_name is None:
        return data
    base = _load_with_base(CFG_DIR / f"{base_name}.yaml")
    try:
        merged = merge(base, {k: v for k, v in data.items() if k in base})
    except ConfigError as e:
        raise ConfigError(f"{path}: {e} (it extends {base_name}.yaml)") from None
    return {**merged, **{k: copy.deepcopy(v) for k, v in data.items() if k not in base}}


def get(cfg: dict, dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"missing config key '{dotted}'")
        node = node[part]
    return node


def require_positive(cfg: dict, *keys: str) -> None:
    for key in keys:
        value = get(cfg, key)
        if not isinstance(value, (int, float)) or value <= 0:
            raise ConfigError(f"config key '{key}' must be > 0, got {value!r}")


def require_range(cfg: dict, key: str, lower: float | None = None, upper: float | None = None) -> tuple[float, float]:
    """A ``[lo, hi]`` pair with lo <= hi (and inside [lower, upper] when given)."""
    value = get(cfg, key)
    if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
        raise ConfigError(f"config key '{key}' must be a [low, high] pair of numbers, got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise ConfigError(f"config key '{key}' is an empty range: low {lo} > high {hi}")
    if (lower is not None and lo < lower) or (upper is not None and hi > upper):
        raise ConfigError(f"config key '{key}' = {value} must lie within [{lower}, {upper}]")
    return lo, hi
