"""Scenario suites (docs/suites.md): YAML lists of command segments with pass thresholds, validated on load.

A scenario is a sequence of segments. Each segment sends one command, by primitive name (with ``sign`` and,
for squat_place, ``height``) or as a raw ``u: [s_x, s_y, s_psi, h*]``, and ends either after ``duration_s`` or
on a condition of the robot state, ``until: {distance_m: D}`` (approach, sidestep_align) or
``until: {heading_deg: A}`` (turn_to_target), with ``timeout_s`` as a bound. Optional per scenario: an
upper-body motion, payloads, pushes, and ``pass`` thresholds on the metrics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from twist_lmo.commands import PRIMITIVES, CommandSpec, label_primitive, primitive_command
from twist_lmo.config import PROJECT_ROOT
from twist_lmo.upper_body import CLIP_NAMES

DEFAULT_SUITES = ("cfg/suites/lmo_basic.yaml", "cfg/suites/wbvla_table3.yaml")  # what eval and sim2sim run by default
METRICS = (
    "position_error_m",
    "position_error_forward_m",
    "position_error_left_m",
    "heading_error_rad",
    "overshoot_m",
    "overshoot_rad",
    "extra_touchdowns",
    "settle_time_s",
    "height_error_m",
    "com_sway_rms_m",
    "torso_ang_vel_rms",
    "odometry_drift_m",
)
_SEGMENT_KEYS = {"primitive", "u", "sign", "height", "duration_s", "until", "timeout_s"}
_SCENARIO_KEYS = {"name", "segments", "upper_body", "payload", "pushes", "pass"}
_PUSH_KEYS = {"force_n", "interval_s", "torque_nm", "duration_s", "body"}
# where a push lands: the protocol's torso (the default), or the pelvis, to tell the push's momentum from its point
PUSH_BODIES = ("torso_link", "pelvis")


class SuiteError(ValueError):
    """A malformed suite file; the message names the file, scenario and key."""


@dataclass(frozen=True)
class Segment:
    u: np.ndarray  # (4,)
    primitive: str
    duration_s: float | None
    until_distance_m: float | None = None
    until_heading_rad: float | None = None
    timeout_s: float = 20.0

    @property
    def conditional(self) -> bool:
        return self.duration_s is None


@dataclass(frozen=True)
class Scenario:
    name: str
    segments: tuple[Segment, ...]
    upper_body: dict = field(default_factory=dict)
    payload: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pushes: dict = field(default_factory=dict)
    thresholds: dict = field(default_factory=dict)

    @property
    def max_duration_s(self) -> float:
        return sum(s.duration_s if s.duration_s is not None else s.timeout_s for s in self.segments)

    @property
    def push_body(self) -> str:
        """The body its pushes land on (PUSH_BODIES; the protocol's torso unless ``pushes.body`` says otherwise)."""
        return self.pushes.get("body", PUSH_BODIES[0])


@dataclass(frozen=True)
class Suite:
    name: str
    path: Path
    scenarios: tuple[Scenario, ...]


def _segment(raw: dict, where: str, spec: CommandSpec) -> Segment:
    if not isinstance(raw, dict):
        raise SuiteError(f"{where}: a segment must be a mapping, got {raw!r}")
    bad = set(raw) - _SEGMENT_KEYS
    if bad:
        raise SuiteError(f"{where}: unknown keys {sorted(bad)} (allowed: {sorted(_SEGMENT_KEYS)})")
    if ("primitive" in raw) == ("u" in raw):
        raise SuiteError(f"{where}: give exactly one of 'primitive' or 'u'")
    if "primitive" in raw:
        name = raw["primitive"]
        if name not in PRIMITIVES:
            raise SuiteError(f"{where}: unknown primitive '{name}' (known: {', '.join(PRIMITIVES)})")
        sign = raw.get("sign", 1)
        if sign not in (-1, 1):
            raise SuiteError(f"{where}: 'sign' must be 1 or -1, got {sign!r}")
        u = primitive_command(name, spec, sign, raw.get("height"))
    else:
        values = raw["u"]
        if isinstance(values, list) and len(values) == 4 and values[3] == "stand":
            values = [*values[:3], spec.stand_height]
        try:
            u = np.asarray(values, float)
        except (TypeError, ValueError):
            u = np.empty(0)
        if u.shape != (4,):
            raise SuiteError(f"{where}: 'u' must be [s_x, s_y, s_psi, h*] (h* a number or 'stand'), got {raw['u']!r}")
        name = label_primitive(u, spec)
    try:
        spec.validate(u)
    except ValueError as e:
        raise SuiteError(f"{where}: {e}") from e
    has_duration, has_until = "duration_s" in raw, "until" in raw
    if has_duration == has_until:
        raise SuiteError(f"{where}: give exactly one of 'duration_s' or 'until'")
    if has_duration:
        d = raw["duration_s"]
        if not isinstance(d, (int, float)) or d <= 0:
            raise SuiteError(f"{where}: 'duration_s' must be > 0, got {d!r}")
        return Segment(u, name, float(d))
    until = raw["until"]
    timeout = float(raw.get("timeout_s", 20.0))
    if not isinstance(until, dict) or len(until) != 1:
        raise SuiteError(f"{where}: 'until' must be one of {{distance_m: D}} or {{heading_deg: A}}")
    (key, value), = until.items()
    if not isinstance(value, (int, float)) or value <= 0:
        raise SuiteError(f"{where}: until.{key} must be > 0, got {value!r}")
    flags = u[:3]
    if key == "distance_m":
        if np.count_nonzero(flags[:2]) != 1 or flags[2] != 0:
            raise SuiteError(f"{where}: until.distance_m needs a command that moves along exactly one of x or y")
        return Segment(u, name, None, until_distance_m=float(value), timeout_s=timeout)
    if key == "heading_deg":
        if flags[2] == 0 or np.any(flags[:2] != 0):
            raise SuiteError(f"{where}: until.heading_deg needs a pure turn command")
        return Segment(u, name, None, until_heading_rad=float(np.deg2rad(value)), timeout_s=timeout)
    raise SuiteError(f"{where}: unknown condition until.{key} (known: distance_m, heading_deg)")


def _upper_body(raw, where: str) -> dict:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise SuiteError(f"{where}.upper_body must be a mapping")
    if "pose" in raw:
        if raw["pose"] not in CLIP_NAMES:
            raise SuiteError(f"{where}.upper_body.pose: unknown pose '{raw['pose']}' (known: {', '.join(CLIP_NAMES)})")
        return {"pose": raw["pose"]}
    clips = raw.get("clips")
    if not clips or any(c not in CLIP_NAMES for c in clips):
        raise SuiteError(f"{where}.upper_body: give 'pose: NAME' or 'clips: [NAMES]' from {', '.join(CLIP_NAMES)}")
    return {"clips": list(clips), "speed": float(raw.get("speed", 1.0)), "amplitude": float(raw.get("amplitude", 1.0))}


def require_distinct_names(suites) -> None:
    """Reports (eval's and sim2sim's) key their suites by name, so two suites of one name would be one entry."""
    names = [s.name for s in suites]
    shared = [n for n in names if names.count(n) > 1]
    if shared:
        raise SuiteError(f"suites {', '.join(str(s.path) for s in suites if s.name == shared[0])} share the name "
                         f"{shared[0]!r}; a report keys its suites by name")


def load_suite(path: str | Path, spec: CommandSpec) -> Suite:
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = PROJECT_ROOT / p
    if not p.is_file():
        raise SuiteError(f"suite file not found: {path}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise SuiteError(f"{p}: not valid YAML: {e}") from e
    if not isinstance(data, dict) or not isinstance(data.get("scenarios"), list) or not data["scenarios"]:
        raise SuiteError(f"{p}: expected a mapping with a non-empty 'scenarios' list")
    scenarios, names = [], set()
    for i, raw in enumerate(data["scenarios"]):
        where = f"{p.name}: scenario {i}"
        if not isinstance(raw, dict) or "name" not in raw:
            raise SuiteError(f"{where}: needs a 'name'")
        where = f"{p.name}: scenario '{raw['name']}'"
        if raw["name"] in names:
            raise SuiteError(f"{where}: duplicate name")
        names.add(raw["name"])
        bad = set(raw) - _SCENARIO_KEYS
        if bad:
            raise SuiteError(f"{where}: unknown keys {sorted(bad)} (allowed: {sorted(_SCENARIO_KEYS)})")
        segs = raw.get("segments")
        if not isinstance(segs, list) or not segs:
            raise SuiteError(f"{where}: needs a non-empty 'segments' list")
        segments = tuple(_segment(s, f"{where} segment {j}", spec) for j, s in enumerate(segs))
        thresholds = raw.get("pass") or {}
        unknown = set(thresholds) - set(METRICS)
        if unknown:
            raise SuiteError(f"{where}: unknown pass metrics {sorted(unknown)} (known: {', '.join(METRICS)})")
        payload = raw.get("payload") or {}
        pl = (float(payload.get("left_hand_kg", 0.0)), float(payload.get("right_hand_kg", 0.0)), float(payload.get("torso_kg", 0.0)))
        pushes = raw.get("pushes") or {}
        if pushes and not {"force_n", "interval_s"} <= set(pushes):
            raise SuiteError(f"{where}.pushes needs force_n and interval_s (optional torque_nm, duration_s, body)")
        if set(pushes) - _PUSH_KEYS:
            raise SuiteError(f"{where}.pushes: unknown keys {sorted(set(pushes) - _PUSH_KEYS)} (allowed: {sorted(_PUSH_KEYS)})")
        sc = Scenario(raw["name"], segments, _upper_body(raw.get("upper_body"), where), pl, dict(pushes), {k: float(v) for k, v in thresholds.items()})
        if sc.push_body not in PUSH_BODIES:
            raise SuiteError(f"{where}.pushes.body must be one of {list(PUSH_BODIES)}, got {sc.push_body!r}")
        scenarios.append(sc)
    return Suite(str(data.get("name", p.stem)), p, tuple(scenarios))
