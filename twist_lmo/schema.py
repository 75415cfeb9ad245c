"""The observation schema: the one source of truth for observation shapes, read by training, export and sim2sim.

A group is an ordered list of terms (name, size, scale, noise, clip). The policy group's frame is the concatenation
of its terms *before* scaling (the raw frame a deployment feeds); the network sees each frame as
``clip(raw * scale, -clip, clip)``, stacked over ``history_length + 1`` frames, oldest first, newest last.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

SCHEMA_VERSION = 1


class SchemaMismatch(ValueError):
    """Two schemas (or a schema and data) disagree; the message names the group and term."""


@dataclass(frozen=True)
class ObsTerm:
    name: str
    size: int
    scale: float = 1.0
    noise: float = 0.0  # uniform noise half-width, in raw units (policy group only)
    clip: float = 100.0


@dataclass(frozen=True)
class ObsGroup:
    name: str
    terms: tuple[ObsTerm, ...]
    history_length: int = 0  # extra past frames kept (0 = current frame only)

    @property
    def frame_size(self) -> int:
        return sum(t.size for t in self.terms)

    @property
    def size(self) -> int:
        return self.frame_size * (self.history_length + 1)

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for t in self.terms:
            out[t.name] = slice(i, i + t.size)
            i += t.size
        return out

    def vector(self, attr: str) -> np.ndarray:
        """Per-element scale / noise / clip over one frame."""
        return np.concatenate([np.full(t.size, getattr(t, attr), dtype=np.float64) for t in self.terms])


@dataclass(frozen=True)
class ObsSchema:
    groups: tuple[ObsGroup, ...]
    version: int = SCHEMA_VERSION
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> ObsGroup:
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(f"observation schema has no group '{name}' (groups: {[g.name for g in self.groups]})")

    def group_names(self) -> list[str]:
        return [g.name for g in self.groups]

    def to_dict(self) -> dict:
        return {
            "version": self.version,
            "meta": dict(self.meta),
            "groups": [
                {"name": g.name, "history_length": g.history_length, "terms": [asdict(t) for t in g.terms]} for g in self.groups
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "ObsSchema":
        try:
            if d["version"] != SCHEMA_VERSION:
                raise SchemaMismatch(f"observation schema version {d['version']} is not the supported {SCHEMA_VERSION}")
            groups = tuple(
                ObsGroup(g["name"], tuple(ObsTerm(**t) for t in g["terms"]), int(g["history_length"])) for g in d["groups"]
            )
        except (KeyError, TypeError) as e:
            raise SchemaMismatch(f"malformed observation schema: {e!r}") from e
        return cls(groups, d["version"], dict(d.get("meta", {})))

    def check_compatible(self, other: "ObsSchema", groups: list[str] | None = None, what: str = "saved run") -> None:
        """Raise naming the first term that differs in name, order, size, scale or clip: what a network was trained
        on. Noise may differ (an evaluation or a deployment measures with its own)."""
        for name in groups or self.group_names():
            mine = self[name]
            try:
                theirs = other[name]
            except KeyError:
                raise SchemaMismatch(f"{what}: observation group '{name}' is missing") from None
            for i, (a, b) in enumerate(zip(mine.terms, theirs.terms)):
                if a.name != b.name:
                    raise SchemaMismatch(f"{what}: group '{name}' term {i} is '{b.name}', expected '{a.name}'")
                for attr in ("size", "scale", "clip"):
                    if getattr(a, attr) != getattr(b, attr):
                        raise SchemaMismatch(f"{what}: group '{name}' term '{a.name}' has {attr} {getattr(b, attr)}, "
                                             f"expected {getattr(a, attr)}")
            if len(mine.terms) != len(theirs.terms):
                extra = [t.name for t in (theirs.terms[len(mine.terms):] or mine.terms[len(theirs.terms):])]
                raise SchemaMismatch(f"{what}: group '{name}' has {len(theirs.terms)} terms, expected {len(mine.terms)} ({extra})")
            if mine.history_length != theirs.history_length:
                raise SchemaMismatch(
                    f"{what}: group '{name}' history length {theirs.history_length}, expected {mine.history_length}"
                )

    def format(self) -> str:
        lines = ["observation schema:"]
        for g in self.groups:
            hist = f", history {g.history_length} (+current, oldest first)" if g.history_length else ""
            lines.append(f"  group '{g.name}': frame {g.frame_size}{hist}, total {g.size}")
            for t, sl in zip(g.terms, g.slices().values()):
                lines.append(
                    f"    {t.name:<22} [{sl.start:>3}:{sl.stop:<3}] size {t.size:<3} scale {t.scale:<6g} noise {t.noise:<6g} clip {t.clip:g}"
                )
        return "\n".join(lines)
