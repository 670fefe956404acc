"""Named layouts of flat observation and action vectors.

A layout maps a part name to a slice of the flat float32 vector and says what kind of quantity it is, so
that downstream code (losses, label generation, normalisation) knows which dims are a quaternion.
It is written into every dataset file and policy file as JSON.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

Kind = Literal["position", "quaternion", "opening", "scalar", "vector"]
KINDS: tuple[str, ...] = ("position", "quaternion", "opening", "scalar", "vector")


@dataclass(frozen=True)
class Part:
    name: str
    start: int
    stop: int
    kind: Kind

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)

    @property
    def size(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Layout:
    """Ordered, contiguous parts of a flat vector."""

    parts: tuple[Part, ...]

    @classmethod
    def build(cls, *spec: tuple[str, int, Kind]) -> Layout:
        """Layout from (name, size, kind) triples laid out in order."""
        parts, start = [], 0
        for name, size, kind in spec:
            if kind not in KINDS:
                raise ValueError(f"layout part {name!r}: kind {kind!r} is not one of {KINDS}")
            if kind == "quaternion" and size != 4:
                raise ValueError(f"layout part {name!r}: a quaternion has 4 dims, not {size}")
            parts.append(Part(name, start, start + size, kind))
            start += size
        return cls(tuple(parts))

    @property
    def dim(self) -> int:
        return self.parts[-1].stop if self.parts else 0

    def __getitem__(self, name: str) -> Part:
        for part in self.parts:
            if part.name == name:
                return part
        raise KeyError(f"no layout part {name!r}; parts: {[p.name for p in self.parts]}")

    def of_kind(self, kind: Kind) -> tuple[Part, ...]:
        return tuple(p for p in self.parts if p.kind == kind)

    def to_json(self) -> str:
        return json.dumps([[p.name, p.size, p.kind] for p in self.parts])

    @classmethod
    def from_json(cls, text: str) -> Layout:
        return cls.build(*(tuple(item) for item in json.loads(text)))
