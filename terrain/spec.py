"""Terrain specification: TOML-able dataclasses with validated ranges.

A :class:`TerrainSpec` plus a seed determines a terrain completely. Every
component is optional (``enabled = false`` or ``count = 0``). Lengths are in
metres, angles in degrees at this edge (``*_deg``). The terrain frame is x east,
y north, z up, origin at the terrain centre; ``extent_m`` is the side of the
square, centred on the origin, in which hills and craters are placed (the fBm
base continues beyond it).

Example (TOML, every key optional)::

    extent_m = 6000
    [noise]
    amplitude_m = 25
    hurst = 0.8
    [rocks]
    abundance = 0.08
    min_diameter_m = 0.3
    field_size_m = 300
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from landsafe.terrain.config import (
    ConfigError,
    bounds,
    from_mapping,
    load_toml,
    to_mapping,
    validate,
)
from landsafe.terrain.rocks import rocks_per_m2

__all__ = [
    "MAX_ROCKS",
    "NoiseSpec",
    "HillsSpec",
    "RidgeSpec",
    "CraterSpec",
    "RockSpec",
    "TerrainSpec",
    "load_spec",
    "default_spec_path",
]


#: Most rocks a terrain's catalogue may be expected to hold (memory and build time).
MAX_ROCKS = 200_000


def _order(obj, lo: str, hi: str) -> None:
    a, b = getattr(obj, lo), getattr(obj, hi)
    if a > b:
        raise ConfigError(f"{lo} = {a!r} must be <= {hi} = {b!r}")


@dataclass
class NoiseSpec:
    """Fractal base: fBm of gradient noise (see :mod:`landsafe.terrain.noise`).

    Octave wavelengths are ``max_wavelength_m / 2**i`` down to
    ``min_wavelength_m``; octave amplitude ``amplitude_m * (wavelength /
    max_wavelength_m) ** hurst`` (Hurst exponent: larger = smoother).
    """

    enabled: bool = True
    amplitude_m: float = field(default=25.0, metadata=bounds(0.0, 1e4))
    hurst: float = field(default=0.8, metadata=bounds(0.0, 1.5))
    max_wavelength_m: float = field(default=2048.0, metadata=bounds(1e-3, 1e6))
    min_wavelength_m: float = field(default=0.25, metadata=bounds(1e-3, 1e6))

    def __post_init__(self):
        validate(self, _path="noise")
        _order(self, "min_wavelength_m", "max_wavelength_m")


@dataclass
class HillsSpec:
    """Hills: a Gaussian mixture, centres uniform in the terrain extent."""

    count: int = field(default=5, metadata=bounds(0, 1000))
    height_min_m: float = field(default=20.0, metadata=bounds(-1e4, 1e4))
    height_max_m: float = field(default=120.0, metadata=bounds(-1e4, 1e4))
    sigma_min_m: float = field(default=150.0, metadata=bounds(1e-2, 1e6))
    sigma_max_m: float = field(default=600.0, metadata=bounds(1e-2, 1e6))

    def __post_init__(self):
        validate(self, _path="hills")
        _order(self, "height_min_m", "height_max_m")
        _order(self, "sigma_min_m", "sigma_max_m")


@dataclass
class RidgeSpec:
    """A ridge with a gentle back slope and a steep drop-off to a valley (Figure 1).

    The ridge crest runs through ``(x_m, y_m)`` along ``azimuth_deg``
    (clockwise from north). Across it, the terrain rises over
    ``gentle_width_m`` on the left of the crest direction and drops over
    ``steep_width_m`` on the right, into a valley ``valley_depth_m`` deep
    centred ``valley_offset_m`` to the right.
    """

    enabled: bool = True
    x_m: float = field(default=900.0, metadata=bounds(-1e6, 1e6))
    y_m: float = field(default=600.0, metadata=bounds(-1e6, 1e6))
    azimuth_deg: float = field(default=20.0, metadata=bounds(-360.0, 360.0))
    length_m: float = field(default=3500.0, metadata=bounds(1.0, 1e6))
    height_m: float = field(default=150.0, metadata=bounds(0.0, 1e4))
    gentle_width_m: float = field(default=600.0, metadata=bounds(1.0, 1e5))
    steep_width_m: float = field(default=80.0, metadata=bounds(1.0, 1e5))
    valley_depth_m: float = field(default=60.0, metadata=bounds(0.0, 1e4))
    valley_offset_m: float = field(default=350.0, metadata=bounds(0.0, 1e5))
    valley_width_m: float = field(default=250.0, metadata=bounds(1.0, 1e5))

    def __post_init__(self):
        validate(self, _path="ridge")


@dataclass
class CraterSpec:
    """Craters: bowls with raised rims, power-law size-frequency distribution.

    Cumulative number ``N(>=D) ~ D**-slope`` between the diameter limits;
    depth (rim crest to floor) ``depth_ratio * D`` and rim height
    ``rim_ratio * D`` above the surroundings, each jittered by a relative
    ``jitter``. Centres are uniform in the terrain extent; overlaps are allowed.
    """

    count: int = field(default=80, metadata=bounds(0, 100000))
    min_diameter_m: float = field(default=8.0, metadata=bounds(0.1, 1e5))
    max_diameter_m: float = field(default=500.0, metadata=bounds(0.1, 1e5))
    slope: float = field(default=2.0, metadata=bounds(0.5, 5.0))
    depth_ratio: float = field(default=0.2, metadata=bounds(0.01, 0.5))
    rim_ratio: float = field(default=0.04, metadata=bounds(0.0, 0.2))
    jitter: float = field(default=0.1, metadata=bounds(0.0, 0.5))

    def __post_init__(self):
        validate(self, _path="craters")
        _order(self, "min_diameter_m", "max_diameter_m")
        if self.rim_ratio >= self.depth_ratio:
            raise ConfigError(f"craters.rim_ratio = {self.rim_ratio!r} must be < "
                              f"craters.depth_ratio = {self.depth_ratio!r}")


@dataclass
class RockSpec:
    """Rocks: perturbed, faceted spheres, partly buried (Golombek-Rapp sizes).

    Diameters follow the Golombek & Rapp (1997) model: the cumulative
    fractional area covered by rocks of diameter >= D is
    ``F_k(D) = k exp(-q D)``, ``q = 1.79 + 0.152 / k`` (``k = abundance``),
    truncated to ``[min_diameter_m, max_diameter_m]``.

    Rock fields (squares, axis-aligned):

    * the **main field** of side ``field_size_m`` centred on ``(field_x_m,
      field_y_m)`` at abundance ``abundance`` (0 m = none); its number of
      rocks is the model's expectation over the area (Poisson) unless
      ``count`` fixes it;
    * ``field_count`` **drawn fields**, from the terrain's rock stream (so
      their place does not depend on any descent): centres uniform in the
      square of side ``field_region_m`` centred on the origin, sides uniform
      in ``[field_size_min_m, field_size_max_m]``, abundance uniform in
      ``[field_abundance_min, field_abundance_max]``, Poisson counts.

    Fields may overlap (their rocks add up). A spec whose expected rock count
    (the largest drawn fields at the highest abundance) exceeds
    :data:`MAX_ROCKS` is refused. Each rock is buried by a fraction of its diameter
    uniform in ``[burial_min, burial_max]`` (its height above the ground is
    ``(1 - burial) * D``), and its outline is a polygon of ``facets_min`` to
    ``facets_max`` vertices at radii perturbed by up to ``perturbation``.
    """

    enabled: bool = True
    abundance: float = field(default=0.08, metadata=bounds(0.005, 0.5))
    min_diameter_m: float = field(default=0.3, metadata=bounds(0.01, 20.0))
    max_diameter_m: float = field(default=3.0, metadata=bounds(0.01, 20.0))
    field_size_m: float = field(default=300.0, metadata=bounds(0.0, 1e5))
    field_x_m: float = field(default=0.0, metadata=bounds(-1e6, 1e6))
    field_y_m: float = field(default=0.0, metadata=bounds(-1e6, 1e6))
    count: int | None = field(default=None, metadata=bounds(0, MAX_ROCKS))
    field_count: int = field(default=0, metadata=bounds(0, 64, doc="drawn rock fields"))
    field_region_m: float = field(default=2000.0, metadata=bounds(0.0, 1e6,
                                  doc="side of the square (origin-centred) of drawn centres"))
    field_size_min_m: float = field(default=100.0, metadata=bounds(1.0, 1e5))
    field_size_max_m: float = field(default=300.0, metadata=bounds(1.0, 1e5))
    field_abundance_min: float = field(default=0.05, metadata=bounds(0.005, 0.5))
    field_abundance_max: float = field(default=0.2, metadata=bounds(0.005, 0.5))
    burial_min: float = field(default=0.5, metadata=bounds(0.0, 0.95))
    burial_max: float = field(default=0.7, metadata=bounds(0.0, 0.95))
    perturbation: float = field(default=0.15, metadata=bounds(0.0, 0.5))
    facets_min: int = field(default=5, metadata=bounds(3, 32))
    facets_max: int = field(default=9, metadata=bounds(3, 32))

    def __post_init__(self):
        validate(self, _path="rocks")
        _order(self, "min_diameter_m", "max_diameter_m")
        _order(self, "burial_min", "burial_max")
        _order(self, "facets_min", "facets_max")
        _order(self, "field_size_min_m", "field_size_max_m")
        _order(self, "field_abundance_min", "field_abundance_max")
        worst = self.max_expected_rocks()
        if self.enabled and worst > MAX_ROCKS:
            raise ConfigError(
                f"rocks: up to {worst:,.0f} rocks expected (main field {self.field_size_m:g} m at "
                f"k = {self.abundance:g}, {self.field_count} drawn fields up to "
                f"{self.field_size_max_m:g} m at k <= {self.field_abundance_max:g}); expected at "
                f"most {MAX_ROCKS:,}: make the fields smaller, fewer or less rocky")

    def max_expected_rocks(self) -> float:
        """Expected rock count with every drawn field at its largest and rockiest."""
        d = (self.min_diameter_m, self.max_diameter_m)
        main = (float(self.count) if self.count is not None
                else rocks_per_m2(self.abundance, *d) * self.field_size_m ** 2)
        drawn = (self.field_count * self.field_size_max_m ** 2
                 * rocks_per_m2(self.field_abundance_max, *d)) if self.field_count else 0.0
        return main + drawn


@dataclass
class TerrainSpec:
    """Everything that defines a procedural terrain (with a seed).

    Defaults give a Mars-like 6 km site: fBm relief of tens of metres, a few
    hills, one ridge with an escarpment and valley, ~80 craters of 8-500 m and
    ~13,000 rocks (k = 0.08, D >= 0.3 m) in a 300 m field around the origin.
    """

    extent_m: float = field(default=6000.0, metadata=bounds(1.0, 1e6))
    base_height_m: float = field(default=0.0, metadata=bounds(-1e5, 1e5))
    albedo_min: float = field(default=0.10, metadata=bounds(0.0, 1.0))
    albedo_max: float = field(default=0.35, metadata=bounds(0.0, 1.0))
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    hills: HillsSpec = field(default_factory=HillsSpec)
    ridge: RidgeSpec = field(default_factory=RidgeSpec)
    craters: CraterSpec = field(default_factory=CraterSpec)
    rocks: RockSpec = field(default_factory=RockSpec)

    def __post_init__(self):
        validate(self)
        _order(self, "albedo_min", "albedo_max")

    @classmethod
    def from_mapping(cls, data) -> TerrainSpec:
        """Build and validate from a plain mapping (parsed TOML); raises ConfigError."""
        return from_mapping(cls, data)

    @classmethod
    def from_toml(cls, path: str | Path) -> TerrainSpec:
        """Read a TOML file (see the module docstring); raises ConfigError."""
        return from_mapping(cls, load_toml(path))

    def to_dict(self) -> dict:
        """Plain (JSON-able) dict; ``TerrainSpec.from_mapping(d)`` rebuilds it."""
        d = to_mapping(self)
        if d["rocks"]["count"] is None:
            del d["rocks"]["count"]
        return d


def default_spec_path() -> Path:
    """Path of the packaged example spec ``data/default.toml``."""
    return Path(__file__).with_name("data") / "default.toml"


def load_spec(path: str | Path | None = None) -> TerrainSpec:
    """Spec from a TOML file, or the defaults when ``path`` is None."""
    return TerrainSpec() if path is None else TerrainSpec.from_toml(path)
