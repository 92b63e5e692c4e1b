"""Hazard catalogue: the craters, rocks, hills and ridges of a terrain.

The catalogue is ground truth (labels and scoring only; onboard code never
reads it). It serialises to JSON and back without loss
(:meth:`Catalogue.to_json`, :meth:`Catalogue.from_json`).

Items (metres, terrain frame x east, y north, z up):

* :class:`Crater` - centre ``x, y``, ``diameter`` (rim crest to rim crest),
  ``depth`` (rim crest to floor), ``rim_height`` (rim crest above the
  surroundings).
* :class:`Rock` - centre ``x, y``, nominal ``diameter``, ``height`` above the
  local ground (its top is ``height`` above the rock-free surface at its
  centre), ``ground_z`` (that surface height), and its outline shape:
  ``outline`` (radius factors at equally spaced azimuths from ``rotation``,
  radians, counter-clockwise from +x; empty = round).
* :class:`Hill` - Gaussian ``height * exp(-r**2 / (2 sigma**2))``.
* :class:`Ridge` - see :class:`landsafe.terrain.spec.RidgeSpec`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

__all__ = ["Crater", "Rock", "Hill", "Ridge", "Catalogue"]


@dataclass(frozen=True)
class Crater:
    x: float
    y: float
    diameter: float
    depth: float
    rim_height: float

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter


@dataclass(frozen=True)
class Rock:
    x: float
    y: float
    diameter: float
    height: float
    ground_z: float = 0.0
    outline: tuple[float, ...] = ()
    rotation: float = 0.0

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def max_radius(self) -> float:
        """Largest horizontal extent of the rock from its centre (m)."""
        return self.radius * (max(self.outline) if self.outline else 1.0)


@dataclass(frozen=True)
class Hill:
    x: float
    y: float
    height: float
    sigma: float


@dataclass(frozen=True)
class Ridge:
    x: float
    y: float
    azimuth_deg: float
    length: float
    height: float
    gentle_width: float
    steep_width: float
    valley_depth: float
    valley_offset: float
    valley_width: float


_KINDS = {"craters": Crater, "rocks": Rock, "hills": Hill, "ridges": Ridge}


@dataclass(frozen=True)
class Catalogue:
    """All hazards and landforms of a terrain (tuples of frozen items)."""

    craters: tuple[Crater, ...] = ()
    rocks: tuple[Rock, ...] = ()
    hills: tuple[Hill, ...] = ()
    ridges: tuple[Ridge, ...] = field(default=())

    def __post_init__(self):
        for name in _KINDS:
            object.__setattr__(self, name, tuple(getattr(self, name)))

    # -- numpy views (cached) ------------------------------------------------
    @cached_property
    def crater_array(self) -> np.ndarray:
        """(n, 5) float64: x, y, diameter, depth, rim_height."""
        return np.array([[c.x, c.y, c.diameter, c.depth, c.rim_height] for c in self.craters],
                        dtype=np.float64).reshape(-1, 5)

    @cached_property
    def rock_array(self) -> np.ndarray:
        """(n, 5) float64: x, y, diameter, height, ground_z."""
        return np.array([[r.x, r.y, r.diameter, r.height, r.ground_z] for r in self.rocks],
                        dtype=np.float64).reshape(-1, 5)

    # -- serialisation -------------------------------------------------------
    def to_dict(self, *, shapes: bool = True) -> dict:
        """Plain dict of item dicts. ``shapes=False`` drops the rocks' ``outline``,
        ``rotation`` and ``ground_z`` (about 4x smaller; not an exact round trip)."""
        out = {}
        for name in _KINDS:
            items = []
            for it in getattr(self, name):
                d = dataclasses.asdict(it)
                if "outline" in d:
                    if shapes:
                        d["outline"] = list(d["outline"])
                    else:
                        del d["outline"], d["rotation"], d["ground_z"]
                items.append(d)
            out[name] = items
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Catalogue:
        kw = {}
        for name, kind in _KINDS.items():
            items = []
            for d in data.get(name, ()):
                d = dict(d)
                if "outline" in d:
                    d["outline"] = tuple(float(v) for v in d["outline"])
                items.append(kind(**d))
            kw[name] = tuple(items)
        return cls(**kw)

    def to_json(self, *, indent: int | None = None, shapes: bool = True) -> str:
        return json.dumps(self.to_dict(shapes=shapes), indent=indent)

    @classmethod
    def from_json(cls, text: str) -> Catalogue:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path) -> None:
        """Write JSON atomically."""
        from landsafe.terrain.fileio import atomic_write_text

        atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> Catalogue:
        return cls.from_json(Path(path).read_text())
