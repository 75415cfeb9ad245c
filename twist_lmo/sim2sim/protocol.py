"""The sim2sim wire protocol, version 1 (docs/protocol.md): JSON messages over Redis lists, strictly validated.

Every message is a JSON object with ``v`` (protocol version), ``type``, ``src`` (sender instance), ``seq`` (per
sender, strictly increasing), ``t`` (sender wall clock, Unix seconds) and the fields of its type. A message is
checked for size before parsing, then for JSON, version, type, the exact set of fields, each field's JSON type,
array sizes, finite numbers, value sets and ranges. A message that fails raises ``Invalid`` with a reason code
(REASONS); the receiving server counts it, logs it and goes on.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

import numpy as np

from twist_lmo.commands import PRIMITIVES, CommandSpec

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 8192  # default size limit of one message
MAX_SEQ = 2**53 - 1  # JSON-safe integer
LIST_CAP = 256  # newest entries kept in a Redis list when the reader is gone
TRIM_EVERY = 16  # per-tick pushes trim their list once per this many pushes: a list holds < LIST_CAP + TRIM_EVERY


def rpush_capped(pipe, key: str, raw: bytes, pushes: int = 0) -> None:
    """Queue RPUSH ``raw`` onto the list ``key`` in a redis pipeline, and LTRIM it to the newest LIST_CAP when
    ``pushes`` (the writer's own count of pushes to that list) is a multiple of TRIM_EVERY; 0 trims every time.
    (Counting pushes, not message sequence numbers: a re-published message keeps its seq but still lengthens the list.)"""
    pipe.rpush(key, raw)
    if pushes % TRIM_EVERY == 0:
        pipe.ltrim(key, -LIST_CAP, -1)

REASONS = (
    "oversized",  # more bytes than the limit (checked before parsing)
    "malformed",  # not UTF-8 JSON, not an object, nested too deep
    "version",  # v is not PROTOCOL_VERSION
    "unknown_type",
    "missing_field",
    "unknown_field",
    "bad_type",  # a field of the wrong JSON type (booleans are not numbers)
    "bad_size",  # an array of the wrong length
    "non_finite",  # NaN or +-Infinity, as a literal or by overflow
    "out_of_range",
    "bad_value",  # outside a value set (flags, primitive names, reasons)
    "out_of_order",  # seq not above the last one accepted from the same sender
)
FALLBACKS = ("missing", "stale", "invalid", "disconnected")  # why the sim server stabilises on its own
_SRC = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
_TEXT = re.compile(r"^[\x20-\x7e]{0,128}$")


class Invalid(ValueError):
    """A message that fails validation; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, detail: str):
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def _reject_constant(name: str):
    raise Invalid("non_finite", f"JSON constant {name} is not allowed")


def encode(msg: dict) -> bytes:
    """Compact JSON; refuses NaN and infinities (the receiver would reject them)."""
    return json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()


def decode(raw: bytes | str, max_bytes: int = MAX_MESSAGE_BYTES) -> dict:
    """Size check, then JSON parse; returns the object without checking its fields."""
    if isinstance(raw, str):
        raw = raw.encode("utf-8", "surrogatepass")
    if not isinstance(raw, (bytes, bytearray)):
        raise Invalid("malformed", f"expected bytes, got {type(raw).__name__}")
    if len(raw) > max_bytes:
        raise Invalid("oversized", f"{len(raw)} bytes > limit {max_bytes}")
    try:
        text = bytes(raw).decode("utf-8")
        obj = json.loads(text, parse_constant=_reject_constant)
    except Invalid:
        raise
    except (ValueError, RecursionError) as e:  # bad UTF-8, bad JSON, an integer of > 4300 digits
        raise Invalid("malformed", f"not UTF-8 JSON: {str(e)[:80]}") from None
    if not isinstance(obj, dict):
        raise Invalid("malformed", f"expected a JSON object, got {type(obj).__name__}")
    return obj


# --- field checks ---------------------------------------------------------------------------------------------
def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def number(msg: dict, key: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    x = msg[key]
    if not _is_number(x):
        raise Invalid("bad_type", f"'{key}' must be a number, got {type(x).__name__}")
    if isinstance(x, int) and not -1e300 < x < 1e300:
        raise Invalid("out_of_range", f"'{key}' is an integer of {x.bit_length()} bits")
    x = float(x)
    if not math.isfinite(x):
        raise Invalid("non_finite", f"'{key}' is {x}")
    if not lo <= x <= hi:
        raise Invalid("out_of_range", f"'{key}' = {x:g} outside [{lo:g}, {hi:g}]")
    return x


def integer(msg: dict, key: str, lo: int = 0, hi: int = MAX_SEQ) -> int:
    x = msg[key]
    if not isinstance(x, int) or isinstance(x, bool):
        raise Invalid("bad_type", f"'{key}' must be an integer, got {type(x).__name__}")
    if not lo <= x <= hi:
        raise Invalid("out_of_range", f"'{key}' = {x} outside [{lo}, {hi}]")
    return x


def boolean(msg: dict, key: str) -> bool:
    x = msg[key]
    if not isinstance(x, bool):
        raise Invalid("bad_type", f"'{key}' must be true or false, got {type(x).__name__}")
    return x


def text(msg: dict, key: str, values: tuple[str, ...] | None = None, pattern: re.Pattern = _TEXT) -> str:
    x = msg[key]
    if not isinstance(x, str):
        raise Invalid("bad_type", f"'{key}' must be a string, got {type(x).__name__}")
    if values is not None:
        if x not in values:
            raise Invalid("bad_value", f"'{key}' = {x[:40]!r} not one of {', '.join(values)}")
    elif not pattern.fullmatch(x):  # (match would let a final newline past the $)
        raise Invalid("bad_value", f"'{key}' must match {pattern.pattern}")
    return x


def vector(msg: dict, key: str, size: int, lo=-math.inf, hi=math.inf) -> np.ndarray:
    """A JSON array of ``size`` finite numbers, each within [lo, hi] (scalars or per-element sequences)."""
    x = msg[key]
    if type(x) is not list:
        raise Invalid("bad_type", f"'{key}' must be an array, got {type(x).__name__}")
    if len(x) != size:
        raise Invalid("bad_size", f"'{key}' has {len(x)} entries, expected {size}")
    lo_each = not isinstance(lo, (int, float))
    hi_each = not isinstance(hi, (int, float))
    for i, v in enumerate(x):
        t = type(v)
        if t is float:
            if not math.isfinite(v):
                raise Invalid("non_finite", f"'{key}'[{i}] is {v}")
        elif t is int:
            if not -1e300 < v < 1e300:
                raise Invalid("out_of_range", f"'{key}'[{i}] is an integer of {v.bit_length()} bits")
        else:  # bool, str, None, nested arrays and objects
            raise Invalid("bad_type", f"'{key}' must hold numbers only, [{i}] is {t.__name__}")
        lo_i = lo[i] if lo_each else lo
        hi_i = hi[i] if hi_each else hi
        if v < lo_i or v > hi_i:
            raise Invalid("out_of_range", f"'{key}'[{i}] = {float(v):g} outside [{float(lo_i):g}, {float(hi_i):g}]")
    return np.array(x, dtype=np.float64)


def _fields(msg: dict, required: set[str], optional: set[str] = frozenset()) -> None:
    missing = required - set(msg)
    if missing:
        raise Invalid("missing_field", f"missing {sorted(missing)}")
    extra = set(msg) - required - optional
    if extra:
        raise Invalid("unknown_field", f"unknown fields {sorted(str(e)[:32] for e in extra)[:5]}")


HEADER = {"v", "type", "src", "seq", "t"}
COMMAND_FIELDS = {"episode", "state_seq", "sim_t", "u", "primitive", "upper_body_q", "payload_kg", "wrench"}
COMMAND_OPTIONAL = {"scenario"}
STATE_FIELDS = {
    "mode", "episode", "tick", "sim_t", "cmd_seq", "fallback", "xy", "yaw", "planar_speed", "yaw_rate", "height",
    "com_xy", "torso_ang_vel", "touchdowns", "contact", "fell", "quat", "u",
}
RESET_FIELDS = {"episode", "scenario", "seed"}
MESSAGE_TYPES = ("command", "state", "reset", "shutdown")
MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class Limits:
    """Sizes and ranges a command must respect: from the export's command spec, joint order and ranges."""

    spec: CommandSpec
    upper_low: tuple[float, ...]  # (n_upper,) rad
    upper_high: tuple[float, ...]
    payload_kg: tuple[float, float] = (-5.0, 20.0)
    max_force_n: float = 1000.0
    max_torque_nm: float = 300.0
    max_bytes: int = MAX_MESSAGE_BYTES
    max_time_skew_s: float = 3600.0  # |t - receiver's clock| beyond this is out of range

    @property
    def n_upper(self) -> int:
        return len(self.upper_low)

    @classmethod
    def from_facts(cls, facts, max_bytes: int = MAX_MESSAGE_BYTES) -> "Limits":
        idx = facts.upper_idx
        if facts.joint_range is not None:
            low, high = facts.joint_range[idx, 0], facts.joint_range[idx, 1]
        else:
            low, high = np.full(len(idx), -2 * np.pi), np.full(len(idx), 2 * np.pi)
        return cls(facts.spec, tuple((low - 1e-6).tolist()), tuple((high + 1e-6).tolist()), max_bytes=max_bytes)


def _header(msg: dict, kind: str, now: float | None, limits_skew: float) -> None:
    for k in ("v", "type"):
        if k not in msg:
            raise Invalid("missing_field", f"missing '{k}'")
    if msg["v"] != PROTOCOL_VERSION or isinstance(msg["v"], bool):
        raise Invalid("version", f"protocol version {str(msg['v'])[:20]!r}, this server speaks {PROTOCOL_VERSION}")
    text(msg, "type", MESSAGE_TYPES)
    if msg["type"] != kind:
        raise Invalid("unknown_type", f"expected a '{kind}' message, got '{msg['type']}'")
    text(msg, "src", pattern=_SRC)
    integer(msg, "seq")
    if now is None:
        number(msg, "t", 0.0)
    else:
        number(msg, "t", now - limits_skew, now + limits_skew)


@dataclass
class Command:
    src: str
    seq: int
    t: float
    episode: int
    state_seq: int
    sim_t: float
    u: np.ndarray
    primitive: str
    upper_body_q: np.ndarray | None
    payload_kg: np.ndarray
    wrench: np.ndarray
    scenario: str = ""


def parse_command(raw: bytes | str, limits: Limits, now: float | None = None) -> Command:
    msg = decode(raw, limits.max_bytes)
    _header(msg, "command", now, limits.max_time_skew_s)
    _fields(msg, HEADER | COMMAND_FIELDS, COMMAND_OPTIONAL)
    spec = limits.spec
    lo, hi = spec.height_range
    u = vector(msg, "u", 4, [-1, -1, -1, lo - 1e-9], [1, 1, 1, hi + 1e-9])
    if any(f not in (-1, 0, 1) for f in msg["u"][:3]):
        raise Invalid("bad_value", f"'u' flags must be -1, 0 or 1, got {u[:3].tolist()}")
    ub = None
    if msg["upper_body_q"] is not None:
        ub = vector(msg, "upper_body_q", limits.n_upper, limits.upper_low, limits.upper_high)
    wrench = vector(msg, "wrench", 6)
    w = msg["wrench"]
    if math.hypot(w[0], w[1], w[2]) > limits.max_force_n or math.hypot(w[3], w[4], w[5]) > limits.max_torque_nm:
        raise Invalid("out_of_range", f"'wrench' above {limits.max_force_n:g} N / {limits.max_torque_nm:g} N m")
    return Command(
        src=msg["src"],
        seq=msg["seq"],
        t=float(msg["t"]),
        episode=integer(msg, "episode"),
        state_seq=integer(msg, "state_seq"),
        sim_t=number(msg, "sim_t", 0.0, 1e9),
        u=u,
        primitive=text(msg, "primitive", PRIMITIVES),
        upper_body_q=ub,
        payload_kg=vector(msg, "payload_kg", 3, *limits.payload_kg),
        wrench=wrench,
        scenario=text(msg, "scenario") if "scenario" in msg else "",
    )


def command_message(src: str, seq: int, t: float, episode: int, state_seq: int, sim_t: float, u, primitive: str,
                    upper_body_q=None, payload_kg=(0.0, 0.0, 0.0), wrench=(0.0,) * 6, scenario: str | None = None) -> dict:
    msg = {
        "v": PROTOCOL_VERSION, "type": "command", "src": src, "seq": int(seq), "t": float(t),
        "episode": int(episode), "state_seq": int(state_seq), "sim_t": float(sim_t),
        "u": [float(x) for x in u], "primitive": primitive,
        "upper_body_q": None if upper_body_q is None else [float(x) for x in upper_body_q],
        "payload_kg": [float(x) for x in payload_kg], "wrench": [float(x) for x in wrench],
    }
    if scenario is not None:
        msg["scenario"] = scenario[:128]
    return msg


@dataclass
class State:
    src: str
    seq: int
    t: float
    mode: str
    episode: int
    tick: int
    sim_t: float
    cmd_seq: int  # -1: no command applied (fallback)
    fallback: str | None
    xy: np.ndarray
    yaw: float
    planar_speed: float
    yaw_rate: float
    height: float
    com_xy: np.ndarray
    torso_ang_vel: np.ndarray
    touchdowns: int
    contact: tuple[bool, bool]
    fell: bool
    quat: np.ndarray
    u: np.ndarray  # the command applied this tick (the fallback's when stabilising)
    raw: dict = field(default_factory=dict, repr=False)


def parse_state(raw: bytes | str, max_bytes: int = MAX_MESSAGE_BYTES, now: float | None = None) -> State:
    msg = decode(raw, max_bytes)
    _header(msg, "state", now, 3600.0)
    _fields(msg, HEADER | STATE_FIELDS)
    fb = msg["fallback"]
    if fb is not None:
        text(msg, "fallback", FALLBACKS)
    contact = msg["contact"]
    if not (isinstance(contact, list) and len(contact) == 2 and all(isinstance(c, bool) for c in contact)):
        raise Invalid("bad_type", "'contact' must be two booleans")
    big = 1e6
    return State(
        src=msg["src"], seq=msg["seq"], t=float(msg["t"]),
        mode=text(msg, "mode", MODES),
        episode=integer(msg, "episode"),
        tick=integer(msg, "tick"),
        sim_t=number(msg, "sim_t", 0.0, 1e9),
        cmd_seq=integer(msg, "cmd_seq", -1),
        fallback=fb,
        xy=vector(msg, "xy", 2, -big, big),
        yaw=number(msg, "yaw", -4.0, 4.0),
        planar_speed=number(msg, "planar_speed", 0.0, big),
        yaw_rate=number(msg, "yaw_rate", -big, big),
        height=number(msg, "height", -big, big),
        com_xy=vector(msg, "com_xy", 2, -big, big),
        torso_ang_vel=vector(msg, "torso_ang_vel", 3, -big, big),
        touchdowns=integer(msg, "touchdowns", 0, 2),
        contact=(contact[0], contact[1]),
        fell=boolean(msg, "fell"),
        quat=vector(msg, "quat", 4, -1.0 - 1e-6, 1.0 + 1e-6),
        u=vector(msg, "u", 4, -big, big),
        raw=msg,
    )


def parse_control(raw: bytes | str, max_bytes: int = MAX_MESSAGE_BYTES) -> dict:
    """A reset or shutdown message (the sim server's control list)."""
    msg = decode(raw, max_bytes)
    kind = msg.get("type")
    _header(msg, kind if kind in ("reset", "shutdown") else "reset", None, 0)
    if kind == "reset":
        _fields(msg, HEADER | RESET_FIELDS)
        integer(msg, "episode", 1)
        text(msg, "scenario")
        integer(msg, "seed", 0, 2**31 - 1)
    else:
        _fields(msg, HEADER)
    return msg


def header(kind: str, src: str, seq: int, t: float) -> dict:
    return {"v": PROTOCOL_VERSION, "type": kind, "src": src, "seq": int(seq), "t": float(t)}


class SeqGate:
    """Per-sender ordering: a seq must rise; an equal seq is a harmless repeat, a lower one is out of order."""

    def __init__(self):
        self.last: dict[str, int] = {}

    def check(self, src: str, seq: int) -> bool:
        """True for a new message, False for a repeat; raises Invalid('out_of_order') for an older one."""
        last = self.last.get(src)
        if last is not None:
            if seq == last:
                return False
            if seq < last:
                raise Invalid("out_of_order", f"seq {seq} from '{src}' after {last}")
        if len(self.last) > 64 and src not in self.last:
            self.last.pop(next(iter(self.last)))
        self.last[src] = seq
        return True


@dataclass(frozen=True)
class Keys:
    """Redis key names under one prefix (several sim2sim runs can share a Redis)."""

    prefix: str = "twist_lmo:sim2sim"

    @property
    def cmd(self) -> str:  # list: planner → sim, commands (RPUSH, newest last)
        return f"{self.prefix}:cmd"

    @property
    def ctl(self) -> str:  # list: planner → sim, reset and shutdown
        return f"{self.prefix}:ctl"

    @property
    def state(self) -> str:  # list: sim → planner, robot states
        return f"{self.prefix}:state"

    @property
    def state_latest(self) -> str:  # string: the newest state (for late joiners and monitors)
        return f"{self.prefix}:state:latest"
