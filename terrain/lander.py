"""The lander: footprint and hazard limits, with the project's one set of defaults.

Ground truth (:mod:`landsafe.terrain.truth`), the onboard features and engines
(:mod:`landsafe.fusion`) and the evaluation all read the same
:class:`LanderSpec`; nothing else types these numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from landsafe.terrain.config import ConfigError, bounds, from_mapping, to_mapping, validate

__all__ = ["LanderSpec"]


@dataclass
class LanderSpec:
    """Lander limits (defaults: MER/MSL-class, DESIGN.md: 15 deg, 0.5 m rocks)."""

    footprint_diameter_m: float = field(default=4.0, metadata=bounds(0.05, 1000.0))
    max_slope_deg: float = field(default=15.0, metadata=bounds(0.0, 89.0))
    max_rock_height_m: float = field(default=0.5, metadata=bounds(0.0, 100.0))
    max_roughness_m: float = field(default=0.15, metadata=bounds(0.0, 100.0))
    min_crater_depth_m: float = field(default=0.5, metadata=bounds(0.0, 1e5))

    def __post_init__(self):
        validate(self, _path="lander")

    def to_dict(self) -> dict:
        return to_mapping(self)

    @classmethod
    def from_mapping(cls, data) -> LanderSpec:
        return from_mapping(cls, data, _path="lander")

    @classmethod
    def coerce(cls, lander) -> LanderSpec:
        """A LanderSpec from None (the defaults), a LanderSpec, or its (possibly partial) dict."""
        if lander is None:
            return cls()
        if isinstance(lander, cls):
            return lander
        if isinstance(lander, Mapping):
            return cls.from_mapping(dict(lander))
        raise ConfigError(f"lander = {lander!r}: expected a LanderSpec, its dict or None")
