"""The seeded procedural terrain (paper section 6: fractal base, hills, craters, rocks).

``Terrain(spec, seed=...)`` draws every landform once, from child seeds of
``numpy.random.SeedSequence(seed)`` (one stream per component, so disabling
rocks does not move the craters), and then evaluates heights at any points:

    height = max(fbm + hills + ridge + craters, rocks)   (see landsafe.terrain.surface)

Nothing depends on where or how densely the terrain is sampled: the fBm
octaves come from the spec, and craters/rocks are looked up through a
spatial index (:mod:`landsafe.terrain.index`).
"""

from __future__ import annotations

import numpy as np

from landsafe.terrain.catalogue import Catalogue, Crater, Hill, Ridge, Rock
from landsafe.terrain.craters import sample_craters
from landsafe.terrain.noise import fbm, fbm_grid, octave_plan
from landsafe.terrain.rocks import sample_rocks
from landsafe.terrain.spec import TerrainSpec
from landsafe.terrain.surface import SurfaceBase

__all__ = ["Terrain", "hills_height", "ridge_height", "albedo_field"]

_STREAMS = ("noise", "hills", "ridge", "craters", "rocks", "albedo")


def hills_height(x, y, hills) -> np.ndarray:
    """Gaussian mixture ``sum h exp(-r**2 / (2 sigma**2))`` (m) of :class:`Hill` items."""
    out = np.zeros(np.broadcast_shapes(np.shape(x), np.shape(y)))
    for h in hills:
        out += h.height * np.exp(-((x - h.x) ** 2 + (y - h.y) ** 2) / (2.0 * h.sigma ** 2))
    return out


def _hills_grid(xs, ys, hills) -> np.ndarray:
    out = np.zeros((ys.size, xs.size))
    for h in hills:  # separable Gaussian: outer product of row and column factors
        ex = np.exp(-((xs - h.x) ** 2) / (2.0 * h.sigma ** 2))
        ey = np.exp(-((ys - h.y) ** 2) / (2.0 * h.sigma ** 2))
        out += h.height * ey[:, None] * ex[None, :]
    return out


def ridge_height(x, y, ridge: Ridge) -> np.ndarray:
    """Ridge + escarpment + valley height (m) at ``(x, y)``.

    Across-crest coordinate ``u`` (positive to the right of the crest
    direction ``azimuth_deg``, clockwise from north), along-crest ``a``::

        profile(u) = H exp(-(u / W)**2) - V exp(-((u - U_v) / W_v)**2),
        W = gentle_width (u < 0) or steep_width (u >= 0)
        height = profile(u) / (1 + exp((|a| - L/2) / (0.05 L)))
    """
    az = np.radians(ridge.azimuth_deg)
    tx, ty = np.sin(az), np.cos(az)
    dx = x - ridge.x
    dy = y - ridge.y
    along = dx * tx + dy * ty
    across = dx * ty - dy * tx
    width = np.where(across < 0, ridge.gentle_width, ridge.steep_width)
    prof = ridge.height * np.exp(-(across / width) ** 2)
    prof = prof - ridge.valley_depth * np.exp(
        -((across - ridge.valley_offset) / ridge.valley_width) ** 2)
    z = np.clip((np.abs(along) - 0.5 * ridge.length) / (0.05 * ridge.length), -60, 60)
    return prof / (1.0 + np.exp(z))


def albedo_field(x, y, plan, lo: float, hi: float) -> np.ndarray:
    """Slowly varying albedo in ``[lo, hi]`` from a low-frequency fBm ``plan``."""
    n = fbm(x, y, plan)
    return 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.tanh(2.5 * n)


class Terrain(SurfaceBase):
    """A seeded procedural terrain.

    Parameters
    ----------
    spec : TerrainSpec, optional
        What to build (defaults: ``TerrainSpec()``).
    seed : int
        Root seed; same spec + seed = same terrain, bit for bit.

    Attributes
    ----------
    catalogue : Catalogue
        Craters, rocks, hills and ridges (ground truth).
    """

    def __init__(self, spec: TerrainSpec | None = None, *, seed: int = 0):
        self.spec = spec if spec is not None else TerrainSpec()
        self.seed = int(seed)
        sp = self.spec
        children = np.random.SeedSequence(self.seed).spawn(len(_STREAMS))
        rngs = {name: np.random.default_rng(s) for name, s in zip(_STREAMS, children,
                                                                   strict=True)}
        nz = sp.noise
        noise_seed = int(rngs["noise"].integers(0, 2**63))
        self._plan = (octave_plan(amplitude_m=nz.amplitude_m, hurst=nz.hurst,
                                  max_wavelength_m=nz.max_wavelength_m,
                                  min_wavelength_m=nz.min_wavelength_m, seed=noise_seed)
                      if nz.enabled and nz.amplitude_m > 0 else [])
        self._albedo_plan = octave_plan(amplitude_m=1.0, hurst=0.5, max_wavelength_m=800.0,
                                        min_wavelength_m=25.0,
                                        seed=int(rngs["albedo"].integers(0, 2**63)))
        half = 0.5 * sp.extent_m
        hs, rng = sp.hills, rngs["hills"]
        hills = tuple(
            Hill(float(rng.uniform(-half, half)), float(rng.uniform(-half, half)),
                 float(rng.uniform(hs.height_min_m, hs.height_max_m)),
                 float(rng.uniform(hs.sigma_min_m, hs.sigma_max_m)))
            for _ in range(hs.count))
        r = sp.ridge
        ridges = (Ridge(r.x_m, r.y_m, r.azimuth_deg, r.length_m, r.height_m, r.gentle_width_m,
                        r.steep_width_m, r.valley_depth_m, r.valley_offset_m,
                        r.valley_width_m),) if r.enabled and r.height_m > 0 else ()
        c = sample_craters(sp.craters, sp.extent_m, rngs["craters"])
        craters = tuple(Crater(*map(float, v)) for v in zip(
            c["x"], c["y"], c["diameter"], c["depth"], c["rim_height"], strict=True))
        self.catalogue = Catalogue(craters=craters, hills=hills, ridges=ridges)
        self._build_tables()
        #: Rock fields as drawn (``x, y, size`` m, ``abundance``; the main field first).
        self.rock_fields: tuple[dict, ...] = ()
        if sp.rocks.enabled:
            rk = sample_rocks(sp.rocks, rngs["rocks"])
            self.rock_fields = tuple(rk["fields"])
            g0 = self.ground_height(rk["x"], rk["y"]) if rk["x"].size else np.empty(0)
            rocks = tuple(
                Rock(float(rk["x"][i]), float(rk["y"][i]), float(rk["diameter"][i]),
                     float(rk["height"][i]), float(g0[i]), rk["outline"][i],
                     float(rk["rotation"][i]))
                for i in range(rk["x"].size))
            self.catalogue = Catalogue(craters=craters, rocks=rocks, hills=hills,
                                       ridges=ridges)
            self._build_tables()

    def to_dict(self) -> dict:
        """``{"kind", "seed", "spec"}``: everything needed to rebuild this terrain (JSON-able)."""
        return {"kind": "procedural", "seed": self.seed, "spec": self.spec.to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> Terrain:
        """Rebuild from :meth:`to_dict` output."""
        return cls(TerrainSpec.from_mapping(data.get("spec", {})), seed=int(data.get("seed", 0)))

    def __repr__(self) -> str:
        c = self.catalogue
        return (f"Terrain(seed={self.seed}, craters={len(c.craters)}, rocks={len(c.rocks)}, "
                f"hills={len(c.hills)}, ridges={len(c.ridges)})")

    def _background(self, x, y):
        z = fbm(x, y, self._plan) + self.spec.base_height_m
        z = z + hills_height(x, y, self.catalogue.hills)
        for r in self.catalogue.ridges:
            z = z + ridge_height(x, y, r)
        return z

    def _background_grid(self, xs, ys):
        z = fbm_grid(xs, ys, self._plan) + self.spec.base_height_m
        z += _hills_grid(xs, ys, self.catalogue.hills)
        for r in self.catalogue.ridges:
            z += ridge_height(xs[None, :], ys[:, None], r)
        return z

    def albedo(self, x, y) -> np.ndarray:
        """Normal albedo in ``[spec.albedo_min, spec.albedo_max]`` (slowly varying)."""
        return albedo_field(x, y, self._albedo_plan, self.spec.albedo_min, self.spec.albedo_max)
