"""DEM windows: export a terrain to ``.npy`` / GeoTIFF, import a DEM as a terrain.

Raster convention (node-registered, the project's grid convention): sample
``z[j, i]`` is the height at ``x = x0 + i dx``, ``y = y0 + j dy``; row 0 is
the SOUTH edge. On disk:

* ``.npy`` holds exactly that array (float32); the georeference goes into a
  sidecar ``<name>.json`` (``{"x0", "y0", "dx", "dy", "crs", "georef"}``).
* Every other format goes through rasterio / GDAL (:mod:`landsafe.terrain.raster`):
  any GDAL raster is read (GeoTIFF of every compression, tiled, BigTIFF, ...),
  with its CRS, scale/offset, nodata (as NaN) and anisotropic pixels; a
  geographic (degree) CRS is refused unless ``reproject=True`` warps it to a
  local metric projection. GeoTIFF is written north-up (first row = north),
  PixelIsPoint, with the source CRS when a :class:`~landsafe.terrain.raster.Georef`
  is given, else a local engineering CRS in metres.

:class:`DEMTerrain` makes a raster a terrain: Catmull-Rom bicubic heights
(C1, exact at the nodes; :mod:`landsafe.terrain.interp`), optionally with
seeded sub-resolution detail (fBm, small craters, rocks, albedo;
:class:`~landsafe.terrain.dem_detail.DEMDetailSpec`).
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from landsafe.terrain.catalogue import Catalogue, Crater, Rock
from landsafe.terrain.config import ConfigError
from landsafe.terrain.craters import sample_crater_diameters
from landsafe.terrain.dem_detail import (
    DEMDetailSpec,
    detail_slope_rms_deg,
    estimate_roughness,
    unit_noise_stats,
)
from landsafe.terrain.interp import RasterInterpolator
from landsafe.terrain.noise import fbm, fbm_grid, octave_plan
from landsafe.terrain.raster import Georef, read_dem, write_dem
from landsafe.terrain.rocks import sample_rocks
from landsafe.terrain.surface import SurfaceBase
from landsafe.terrain.terrain import albedo_field

__all__ = ["DEFAULT_ALBEDO", "MAX_CRATERS", "DEMTerrain", "dem_window", "save_dem", "load_dem"]

#: Seed streams of a DEM terrain's detail (children of ``SeedSequence(seed)``, in this order).
_STREAMS = ("noise", "craters", "rocks", "albedo")
#: Most small craters a DEM terrain's detail may draw (memory and evaluation time).
MAX_CRATERS = 100_000
#: Albedo of a DEM terrain given neither a map, a constant nor a procedural field.
DEFAULT_ALBEDO = 0.2


class DEMTerrain(SurfaceBase):
    """A terrain from a height raster, optionally with seeded sub-resolution detail.

    Surface (m; :mod:`landsafe.terrain.surface`)::

        ground = catmull_rom(z)(x, y) + fbm_detail(x, y) + sum craters
        height = max(ground, rocks)

    The background is Catmull-Rom bicubic (:mod:`landsafe.terrain.interp`):
    C1 (no faceting at DEM cells), exact at the nodes bit for bit, linear
    ghost nodes at the edges (planes stay exact), NaN nodes degrade to
    bilinear. Without ``detail`` that is all (the raster as it is, no
    catalogue). With a :class:`~landsafe.terrain.dem_detail.DEMDetailSpec`,
    each component comes from its own child stream of
    ``numpy.random.SeedSequence(seed)`` (``noise, craters, rocks, albedo``),
    so switching one off moves none of the others:

    1. fBm detail: octaves from ``noise.max_wavelength_m`` (default: a lattice
       of one DEM pixel, i.e. bumps one pixel wide, an effective wavelength
       of 2 pixels) down to ``noise.min_wavelength_m`` (0.25 m); amplitude and
       Hurst exponent stated, or continued from the DEM's own structure
       function (:func:`~landsafe.terrain.dem_detail.estimate_roughness`);
    2. small craters: Poisson count from ``craters.density_per_km2`` over
       the region, diameters ``min_diameter_m`` .. 3 DEM pixels (power law);
    3. rocks: the :class:`RockSpec` fields (Golombek-Rapp sizes) centred on
       the region's centre, rocks outside the region or on no-data ground
       dropped; each rock's
       ``ground_z`` is the detailed ground (fBm + craters) at its centre;
    4. albedo: ``albedo_map`` if given, else ``albedo_value`` if given, else
       the procedural field (:func:`~landsafe.terrain.terrain.albedo_field`,
       ``[albedo_min, albedo_max]``) when ``detail.albedo_enabled``, else
       :data:`DEFAULT_ALBEDO`.

    Craters and rocks, drawn or planted (:meth:`with_catalogue`), are in
    :attr:`catalogue`, so ground truth and the renderer's masks see them.

    Parameters
    ----------
    z : array_like, shape (ny, nx)
        Heights (m); ``z[j, i]`` at ``x = x0 + i dx``, ``y = y0 + j dy``, row 0
        south. NaN = no data. Not copied when already float64.
    x0, y0 : float
        Coordinates (m) of sample ``z[0, 0]``.
    dx : float
        Column spacing (m). ``dy`` (row spacing) defaults to ``dx``.
    outside : {"clamp", "nan"}
        Beyond the raster: the value on the nearest edge, or NaN.
    albedo_value : float, optional
        A constant albedo (see item 4 above).
    detail : DEMDetailSpec or mapping, optional
        Sub-resolution detail; None = the bare raster.
    seed : int
        Root seed of the detail.
    georef : object, optional
        The source's georeference (kept and serialised, never interpreted).
    albedo_map : array_like, shape (ny, nx), optional
        Albedo on the same nodes as ``z`` (e.g. an ortho-image), bilinear,
        clipped to [0, 1].

    Attributes
    ----------
    catalogue : Catalogue
        Craters and rocks (drawn and planted).
    rock_fields : tuple of dict
        Rock fields as drawn (``x, y, size`` m, ``abundance``; the main field first).
    roughness : dict or None
        The auto estimate (``amplitude_m``, ``hurst``, ``nu_m``...) when one was made.
    detail_amplitude_m, detail_hurst : float or None
        The fBm detail's top-octave amplitude (m) and Hurst exponent in use.
    """

    def __init__(self, z, *, x0: float = 0.0, y0: float = 0.0, dx: float = 1.0,
                 dy: float | None = None, outside: str = "clamp",
                 albedo_value: float | None = None, detail=None, seed: int = 0,
                 georef=None, albedo_map=None):
        z = np.asarray(z, dtype=np.float64)
        if z.ndim != 2 or min(z.shape) < 2:
            raise ConfigError(f"DEM shape {z.shape}: expected a 2-D raster of at least 2 x 2")
        dy = dx if dy is None else dy
        if not (dx > 0 and dy > 0):
            raise ConfigError(f"DEM spacing dx = {dx!r}, dy = {dy!r}: expected numbers > 0")
        if outside not in ("clamp", "nan"):
            raise ConfigError(f"outside = {outside!r}: expected one of clamp, nan")
        self.z = z
        self.x0, self.y0, self.dx, self.dy = float(x0), float(y0), float(dx), float(dy)
        self.outside = outside
        self.georef = georef
        self.seed = int(seed)
        self.albedo_value = None if albedo_value is None else float(albedo_value)
        self._interp = RasterInterpolator(z, self.x0, self.y0, self.dx, self.dy, outside)
        self.albedo_map = None
        self._albedo_interp = None
        if albedo_map is not None:
            am = np.asarray(albedo_map, dtype=np.float64)
            if am.shape != z.shape:
                raise ConfigError(f"albedo_map shape {am.shape}: expected the DEM's {z.shape}")
            self.albedo_map = am
            self._albedo_interp = RasterInterpolator(am, self.x0, self.y0, self.dx, self.dy)
        self.detail = _coerce_detail(detail)
        self._planted_craters: tuple[Crater, ...] = ()
        self._planted_rocks: tuple[tuple[Rock, bool], ...] = ()
        self._roughness_cache: dict = {}
        self._build()

    # -- construction ---------------------------------------------------------
    def _build(self) -> None:
        children = np.random.SeedSequence(self.seed).spawn(len(_STREAMS))
        rngs = {n: np.random.default_rng(s) for n, s in zip(_STREAMS, children, strict=True)}
        sp = self.detail
        self._plan: list = []
        self._albedo_plan = None
        self.roughness = None
        self.detail_amplitude_m = self.detail_hurst = None
        self.rock_fields: tuple[dict, ...] = ()
        craters: tuple[Crater, ...] = ()
        if sp is not None:
            nz = sp.noise
            if nz.enabled:
                top = nz.max_wavelength_m if nz.max_wavelength_m is not None else self.pixel_m
                amp, hurst = nz.amplitude_m, nz.hurst
                if amp is None or hurst is None:
                    key = (top, hurst)
                    if key not in self._roughness_cache:
                        self._roughness_cache[key] = estimate_roughness(
                            self.z, dx=self.dx, dy=self.dy, top_wavelength_m=top, hurst=hurst)
                    self.roughness = self._roughness_cache[key]
                    amp = self.roughness["amplitude_m"] if amp is None else amp
                    hurst = self.roughness["hurst"] if hurst is None else hurst
                self.detail_amplitude_m, self.detail_hurst = float(amp), float(hurst)
                noise_seed = int(rngs["noise"].integers(0, 2**63))
                if amp > 0 and top >= nz.min_wavelength_m:
                    self._plan = octave_plan(amplitude_m=amp, hurst=hurst, max_wavelength_m=top,
                                             min_wavelength_m=nz.min_wavelength_m,
                                             seed=noise_seed)
                    if nz.amplitude_m is None and nz.max_slope_rms_deg > 0:
                        slope = detail_slope_rms_deg(self._plan)
                        cap = math.tan(math.radians(nz.max_slope_rms_deg))
                        if slope > nz.max_slope_rms_deg:  # scale the auto amplitude to the cap
                            amp *= cap / math.tan(math.radians(slope))
                            self.detail_amplitude_m = float(amp)
                            self.roughness = {**self.roughness, "capped_from_slope_deg": slope,
                                              "amplitude_m": float(amp)}
                            self._plan = octave_plan(
                                amplitude_m=amp, hurst=hurst, max_wavelength_m=top,
                                min_wavelength_m=nz.min_wavelength_m, seed=noise_seed)
            if sp.albedo_enabled:
                # Same slowly varying field as the procedural terrain (Terrain.__init__).
                self._albedo_plan = octave_plan(
                    amplitude_m=1.0, hurst=0.5, max_wavelength_m=800.0, min_wavelength_m=25.0,
                    seed=int(rngs["albedo"].integers(0, 2**63)))
            craters = self._draw_craters(sp.craters, rngs["craters"])
        craters = craters + self._planted_craters
        self.catalogue = Catalogue(craters=craters)
        self._build_tables()
        drawn: tuple[Rock, ...] = ()
        if sp is not None and sp.rocks.enabled:
            drawn = self._draw_rocks(sp.rocks, rngs["rocks"])
        planted = tuple(r for r, _ in self._planted_rocks)
        if drawn or planted:
            resolve = [True] * len(drawn) + [s for _, s in self._planted_rocks]
            rocks = list(drawn + planted)
            idx = [k for k, s in enumerate(resolve) if s]
            if idx:
                g0 = self.ground_height(np.array([rocks[k].x for k in idx]),
                                        np.array([rocks[k].y for k in idx]))
                for k, g in zip(idx, g0, strict=True):
                    rocks[k] = replace(rocks[k], ground_z=float(g))
            # drawn rocks on no-data ground are dropped (planted ones are kept)
            rocks = [r for k, r in enumerate(rocks) if k >= len(drawn) or np.isfinite(r.ground_z)]
            self.catalogue = Catalogue(craters=craters, rocks=tuple(rocks))
            self._build_tables()

    @property
    def region(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` (m) where craters and rocks are drawn."""
        if self.detail is not None and self.detail.region_m is not None:
            return self.detail.region_m
        xa, xb, ya, yb = self.extent
        side = self.detail.region_size_m if self.detail is not None else 0.0
        if not side:
            return self.extent
        cx, cy, h = 0.5 * (xa + xb), 0.5 * (ya + yb), 0.5 * side
        return (max(xa, cx - h), min(xb, cx + h), max(ya, cy - h), min(yb, cy + h))

    def _draw_craters(self, cs, rng) -> tuple[Crater, ...]:
        if not cs.enabled:
            return ()
        xa, xb, ya, yb = self.region
        lam = cs.expected_count((xb - xa) * (yb - ya), self.pixel_m)
        if lam > MAX_CRATERS:
            raise ConfigError(
                f"craters: {lam:,.0f} small craters expected over the detail region "
                f"{(xb - xa) / 1e3:.1f} x {(yb - ya) / 1e3:.1f} km at density_per_km2 = "
                f"{cs.density_per_km2:g}; expected at most {MAX_CRATERS:,}: make region_m or "
                "region_size_m smaller, or the density lower")
        n = int(rng.poisson(lam)) if lam > 0 else 0
        if n == 0:
            return ()
        lo, hi = cs.diameter_range(self.pixel_m)
        x = rng.uniform(xa, xb, n)
        y = rng.uniform(ya, yb, n)
        d = sample_crater_diameters(n, cs.slope, lo, hi, rng)
        # as landsafe.terrain.craters.sample_craters: jittered depth and rim ratios
        depth = cs.depth_ratio * d * (1.0 + cs.jitter * rng.uniform(-1, 1, n))
        rim = np.minimum(cs.rim_ratio * d * (1.0 + cs.jitter * rng.uniform(-1, 1, n)),
                         0.9 * depth)
        return tuple(Crater(float(x[k]), float(y[k]), float(d[k]), float(depth[k]),
                            float(rim[k])) for k in range(n))

    def _draw_rocks(self, rs, rng) -> tuple[Rock, ...]:
        xa, xb, ya, yb = self.region
        cx, cy = 0.5 * (xa + xb), 0.5 * (ya + yb)
        rk = sample_rocks(rs, rng)
        self.rock_fields = tuple({**f, "x": f["x"] + cx, "y": f["y"] + cy}
                                 for f in rk["fields"])
        x, y = rk["x"] + cx, rk["y"] + cy
        keep = np.flatnonzero((x >= xa) & (x <= xb) & (y >= ya) & (y <= yb))
        return tuple(Rock(float(x[k]), float(y[k]), float(rk["diameter"][k]),
                          float(rk["height"][k]), 0.0, rk["outline"][k],
                          float(rk["rotation"][k])) for k in keep)

    # -- variants (share the raster) ------------------------------------------
    def with_detail(self, detail, *, seed: int | None = None) -> DEMTerrain:
        """The same raster (shared, not copied) with ``detail`` (spec, mapping or None).

        Planted hazards (:meth:`with_catalogue`) are kept.
        """
        new = copy.copy(self)
        new.detail = _coerce_detail(detail)
        new.seed = self.seed if seed is None else int(seed)
        new._build()
        return new

    def with_catalogue(self, *, extra_rocks=(), extra_craters=(),
                       set_ground: bool = True) -> DEMTerrain:
        """The same terrain (raster shared) with hazards planted on it.

        Parameters
        ----------
        extra_rocks : iterable of Rock
            Rocks to add (``x, y`` m; ``height`` m above the local ground).
        extra_craters : iterable of Crater
            Craters to add (they deepen the ground like drawn ones).
        set_ground : bool
            Set each extra rock's ``ground_z`` to the ground (background +
            detail + all craters) at its centre; False keeps the given values.
            Drawn rocks always sit on the ground, planted craters included.
        """
        new = copy.copy(self)
        new._planted_craters = self._planted_craters + tuple(extra_craters)
        new._planted_rocks = self._planted_rocks + tuple((r, bool(set_ground))
                                                         for r in extra_rocks)
        new._build()
        return new

    # -- geometry -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape

    @property
    def pixel_m(self) -> float:
        """``max(dx, dy)`` (m)."""
        return max(self.dx, self.dy)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the sample nodes (m)."""
        ny, nx = self.z.shape
        return (self.x0, self.x0 + (nx - 1) * self.dx, self.y0, self.y0 + (ny - 1) * self.dy)

    @property
    def detail_rms_m(self) -> float:
        """Expected RMS height (m) of the fBm detail: ``sqrt(sum_i a_i**2) sigma_n``
        (independent octaves, ``sigma_n**2`` the variance of unit gradient noise)."""
        if not self._plan:
            return 0.0
        var = unit_noise_stats()[0]
        return float(np.sqrt(var * sum(a * a for _, a, *_ in self._plan)))

    def background(self, x, y) -> np.ndarray:
        """The interpolated raster alone (m), without detail or hazards."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                   np.asarray(y, dtype=np.float64))
        return self._interp.points(x.ravel(), y.ravel()).reshape(x.shape)

    def _background(self, x, y):
        z = self._interp.points(x, y)
        if self._plan:
            z += fbm(x, y, self._plan)
        return z

    def _background_grid(self, xs, ys):
        z = self._interp.grid(xs, ys)
        if self._plan:
            z += fbm_grid(xs, ys, self._plan)
        return z

    def albedo(self, x, y) -> np.ndarray:
        """Normal albedo at ``(x, y)`` (m, broadcastable); see the class docstring, item 4."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                   np.asarray(y, dtype=np.float64))
        if self._albedo_interp is not None:
            a = self._albedo_interp.bilinear(x.ravel(), y.ravel()).reshape(x.shape)
            return np.clip(a, 0.0, 1.0)
        if self.albedo_value is not None:
            return np.full(x.shape, self.albedo_value)
        if self._albedo_plan is not None:
            return albedo_field(x, y, self._albedo_plan, self.detail.albedo_min,
                                self.detail.albedo_max)
        return np.full(x.shape, DEFAULT_ALBEDO)

    # -- serialisation --------------------------------------------------------
    def to_dict(self) -> dict:
        """``{"kind": "dem", "seed", "detail", "georef"}`` (+ ``"planted"`` if any).

        The raster is not serialised: rebuild with :meth:`from_dict` on the
        raster read again from its source.
        """
        geo = self.georef.to_dict() if hasattr(self.georef, "to_dict") else self.georef
        out = {"kind": "dem", "seed": self.seed,
               "detail": None if self.detail is None else self.detail.to_dict(), "georef": geo}
        if self._planted_craters or self._planted_rocks:
            out["planted"] = {
                "craters": Catalogue(craters=self._planted_craters).to_dict()["craters"],
                "rocks": Catalogue(rocks=tuple(r for r, _ in self._planted_rocks)
                                   ).to_dict()["rocks"],
                "set_ground": [s for _, s in self._planted_rocks]}
        return out

    @classmethod
    def from_dict(cls, data: dict, *, dem: DEMTerrain) -> DEMTerrain:
        """Rebuild from :meth:`to_dict` output on ``dem``, the raster re-read (bare or not)."""
        out = dem.with_detail(data.get("detail"), seed=int(data.get("seed", 0)))
        p = data.get("planted")
        if p:
            cat = Catalogue.from_dict({"craters": p.get("craters", ()),
                                       "rocks": p.get("rocks", ())})
            flags = p.get("set_ground", [True] * len(cat.rocks))
            out = out.with_catalogue(extra_craters=cat.craters)
            for r, s in zip(cat.rocks, flags, strict=True):
                out = out.with_catalogue(extra_rocks=(r,), set_ground=bool(s))
        return out

    @classmethod
    def from_file(cls, path, *, detail=None, seed: int = 0, **kw) -> DEMTerrain:
        """:func:`load_dem` (``kw``), then :meth:`with_detail` when ``detail`` is given."""
        dem = load_dem(path, **kw)
        return dem if detail is None else dem.with_detail(detail, seed=seed)

    def __repr__(self) -> str:
        ny, nx = self.z.shape
        c = self.catalogue
        return (f"DEMTerrain({ny}x{nx}, dx={self.dx:g}, dy={self.dy:g}, seed={self.seed}, "
                f"detail={'on' if self.detail is not None else 'off'}, "
                f"craters={len(c.craters)}, rocks={len(c.rocks)})")


def _coerce_detail(detail) -> DEMDetailSpec | None:
    if detail is None or isinstance(detail, DEMDetailSpec):
        return detail
    if isinstance(detail, Mapping):
        return DEMDetailSpec.from_mapping(dict(detail))
    raise ConfigError(f"detail = {detail!r}: expected a DEMDetailSpec, its dict or None")


def dem_window(terrain, *, x0: float, y0: float, dx: float, nx: int, ny: int,
               dy: float | None = None) -> np.ndarray:
    """Sample ``terrain.height`` on the node grid ``x0 + i dx, y0 + j dy``; float32 (ny, nx)."""
    dy = dx if dy is None else dy
    xs = x0 + dx * np.arange(nx)
    ys = y0 + dy * np.arange(ny)
    return np.asarray(terrain.height(xs[None, :], ys[:, None]), dtype=np.float32)


def save_dem(path, z, *, x0: float, y0: float, dx: float, dy: float | None = None,
             georef: Georef | None = None) -> Path:
    """Write a DEM raster (row 0 = south) as ``.npy`` (+ ``.json``) or GeoTIFF (atomic).

    Parameters
    ----------
    path : str or Path
        ``.npy`` (array + sidecar ``.json``) or ``.tif`` / ``.tiff``.
    z : array_like, shape (ny, nx)
        Heights (m), row 0 = south; stored as float32.
    x0, y0, dx, dy : float
        Local coordinates (m) of ``z[0, 0]`` and the spacing; ``dy`` defaults to ``dx``.
    georef : Georef, optional
        Where the local frame lies on the source map (kept in the sidecar / GeoTIFF).
    """
    from landsafe.terrain.fileio import atomic_path, atomic_write_text

    path = Path(path)
    dy = dx if dy is None else dy
    suffix = path.suffix.lower()
    if suffix == ".npy":
        z = np.asarray(z, dtype=np.float32)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, z)
        side = {"x0": x0, "y0": y0, "dx": dx, "dy": dy, "crs": "landsafe terrain frame (m)",
                "rows": "row 0 = south (y0)",
                "georef": None if georef is None else georef.to_dict()}
        atomic_write_text(path.with_suffix(".json"), json.dumps(side, indent=2))
    elif suffix in (".tif", ".tiff"):
        write_dem(path, z, x0=x0, y0=y0, dx=dx, dy=dy, georef=georef)
    else:
        raise ConfigError(f"{path}: unsupported DEM output format {suffix!r}; "
                          "expected .npy, .tif, .tiff")
    return path


def _plain(v):
    """A number or pair as JSON-able floats (None stays None)."""
    if v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    return [float(x) for x in v]


def load_dem(path, *, reproject: bool = False, centre=None, size_m=None, band: int = 1,
             resolution_m=None, x0: float | None = None, y0: float | None = None,
             dx: float | None = None, dy: float | None = None,
             outside: str = "clamp") -> DEMTerrain:
    """Read a DEM as a terrain: ``.npy`` (+ sidecar ``.json``) or any GDAL raster.

    Parameters
    ----------
    path : str or Path
        The DEM file.
    reproject, centre, size_m, band, resolution_m
        Passed to :func:`landsafe.terrain.raster.read_dem` (not for ``.npy``).
    x0, y0, dx, dy : float, optional
        Override the file's node origin (m) and spacing (m); each applies
        alone (``dx`` no longer forces ``dy``). The georef is re-expressed
        so cells still map to the same source positions.
    outside : {"clamp", "nan"}
        See :class:`DEMTerrain`.

    Notes
    -----
    A bare ``.npy`` without sidecar is centred on the origin with 1 m spacing.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    if path.suffix.lower() == ".npy":
        if (reproject or centre is not None or size_m is not None or band != 1
                or resolution_m is not None):
            raise ConfigError(f"{path}: reproject, centre, size_m, band and resolution_m "
                              "apply to GDAL rasters, not to .npy")
        z, gx0, gy0, gdx, gdy, georef = _read_npy(path)
    else:
        r = read_dem(path, reproject=reproject, centre=centre, size_m=size_m, band=band,
                     resolution_m=resolution_m)
        z, gx0, gy0, gdx, gdy, georef = r.z, r.x0, r.y0, r.dx, r.dy, r.georef
        # how it was read, so the same window can be read again (a dataset's figures)
        read = {"reproject": bool(reproject), "band": int(band),
                "centre": None if centre is None else [float(c) for c in centre],
                "size_m": _plain(size_m), "resolution_m": _plain(resolution_m)}
        georef = replace(georef, source={**georef.source, "read": read})
    nx0 = gx0 if x0 is None else float(x0)
    ny0 = gy0 if y0 is None else float(y0)
    ndx = gdx if dx is None else float(dx)
    ndy = gdy if dy is None else float(dy)
    if georef is not None and (nx0, ny0, ndx, ndy) != (gx0, gy0, gdx, gdy):
        if not (ndx > 0 and ndy > 0):
            raise ConfigError(f"DEM spacing dx = {ndx!r}, dy = {ndy!r}: expected numbers > 0")
        # New local (x, y) -> file's local: x_old = gx0 + (x - nx0) gdx / ndx.
        sx, sy = gdx / ndx, gdy / ndy
        new_to_old = np.array([[sx, 0.0, gx0 - nx0 * sx], [0.0, sy, gy0 - ny0 * sy],
                               [0.0, 0.0, 1.0]])
        georef = georef.composed(new_to_old, {"overrides": {"x0": x0, "y0": y0, "dx": dx,
                                                            "dy": dy}})
    return DEMTerrain(z, x0=nx0, y0=ny0, dx=ndx, dy=ndy, outside=outside, georef=georef)


def _read_npy(path: Path):
    """``(z, x0, y0, dx, dy, georef)`` of a ``.npy`` DEM and its optional sidecar."""
    try:
        z = np.asarray(np.load(path, allow_pickle=False), dtype=np.float64)
    except (ValueError, OSError) as exc:
        raise ConfigError(f"{path}: not a readable .npy array ({exc})") from None
    if z.ndim != 2:
        raise ConfigError(f"{path}: DEM has shape {z.shape}, expected 2-D")
    z = np.where(z < -1e30, np.nan, z)
    geo: dict = {}
    side = path.with_suffix(".json")
    if side.exists():
        try:
            geo = json.loads(side.read_text())
        except ValueError as exc:
            raise ConfigError(f"{side}: not valid JSON ({exc})") from None
    dx = float(geo.get("dx", 1.0))
    dy = float(geo.get("dy", dx))
    ny, nx = z.shape
    x0 = float(geo.get("x0", -0.5 * (nx - 1) * dx))
    y0 = float(geo.get("y0", -0.5 * (ny - 1) * dy))
    georef = Georef.from_dict(geo["georef"]) if geo.get("georef") else None
    return z, x0, y0, dx, dy, georef
