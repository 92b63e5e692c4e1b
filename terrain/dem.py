"""DEM windows: export a terrain to ``.npy`` / GeoTIFF, import a DEM as a terrain.

Raster convention (node-registered, the project's grid convention): sample
``z[j, i]`` is the height at ``x = x0 + i dx``, ``y = y0 + j dy``; row 0 is
the SOUTH edge. On disk:

* ``.npy`` holds exactly that array (float32); the georeference goes into a
  sidecar ``<name>.json`` (``{"x0", "y0", "dx", "dy", "crs"}``).
* GeoTIFF (via tifffile) is stored north-up as GeoTIFF expects (first row =
  north), with ModelPixelScale, ModelTiepoint and a GeoKeyDirectory saying
  PixelIsPoint in a user-defined projected frame (metres). Reading accepts
  PixelIsArea files (e.g. HiRISE DTMs) too, shifting by half a pixel, and
  turns the GDAL nodata value (and anything below -1e30) into NaN.

:class:`DEMTerrain` makes a raster a terrain: Catmull-Rom bicubic heights
(C1, exact at the nodes; :mod:`landsafe.terrain.interp`), optionally with
seeded sub-resolution detail (fBm, small craters, rocks, albedo;
:class:`~landsafe.terrain.dem_detail.DEMDetailSpec`).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from landsafe.terrain.catalogue import Catalogue, Crater, Rock
from landsafe.terrain.config import ConfigError
from landsafe.terrain.craters import sample_crater_diameters
from landsafe.terrain.dem_detail import DEMDetailSpec, estimate_roughness, unit_noise_stats
from landsafe.terrain.interp import RasterInterpolator
from landsafe.terrain.noise import fbm, fbm_grid, octave_plan
from landsafe.terrain.rocks import sample_rocks
from landsafe.terrain.surface import SurfaceBase
from landsafe.terrain.terrain import albedo_field

__all__ = ["DEFAULT_ALBEDO", "DEMTerrain", "dem_window", "save_dem", "load_dem"]

_TAG_SCALE = 33550
_TAG_TIEPOINT = 33922
_TAG_GEOKEYS = 34735
_TAG_NODATA = 42113


#: Seed streams of a DEM terrain's detail (children of ``SeedSequence(seed)``, in this order).
_STREAMS = ("noise", "craters", "rocks", "albedo")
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
        return self.extent

    def _draw_craters(self, cs, rng) -> tuple[Crater, ...]:
        if not cs.enabled:
            return ()
        xa, xb, ya, yb = self.region
        lam = cs.expected_count((xb - xa) * (yb - ya), self.pixel_m)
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


def save_dem(path, z, *, x0: float, y0: float, dx: float, dy: float | None = None) -> Path:
    """Write a DEM raster (row 0 = south) as ``.npy`` (+ ``.json``) or GeoTIFF (atomic)."""
    from landsafe.terrain.fileio import atomic_path, atomic_write_text

    path = Path(path)
    dy = dx if dy is None else dy
    z = np.asarray(z, dtype=np.float32)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, z)
        atomic_write_text(path.with_suffix(".json"), json.dumps(
            {"x0": x0, "y0": y0, "dx": dx, "dy": dy, "crs": "landsafe terrain frame (m)",
             "rows": "row 0 = south (y0)"}, indent=2))
    elif suffix in (".tif", ".tiff"):
        import tifffile

        ny = z.shape[0]
        geokeys = (1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 2, 3072, 0, 1, 32767)
        extratags = [
            (_TAG_SCALE, "d", 3, (dx, dy, 0.0), True),
            (_TAG_TIEPOINT, "d", 6, (0.0, 0.0, 0.0, x0, y0 + (ny - 1) * dy, 0.0), True),
            (_TAG_GEOKEYS, "H", len(geokeys), geokeys, True),
            (_TAG_NODATA, "s", 0, "nan", True),
        ]
        with atomic_path(path) as tmp:
            tifffile.imwrite(tmp, np.ascontiguousarray(z[::-1]), extratags=extratags)
    else:
        raise ConfigError(f"{path}: unsupported DEM format {suffix!r}; expected .npy, .tif, .tiff")
    return path


def load_dem(path, *, x0: float | None = None, y0: float | None = None,
             dx: float | None = None, outside: str = "clamp") -> DEMTerrain:
    """Read a DEM (``.npy`` with optional sidecar ``.json``, or GeoTIFF) as a terrain.

    Explicit ``x0``/``y0``/``dx`` override the file's georeference; a bare
    ``.npy`` without sidecar is centred on the origin with ``dx = 1`` m.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    suffix = path.suffix.lower()
    geo: dict = {}
    if suffix == ".npy":
        z = np.load(path, allow_pickle=False)
        side = path.with_suffix(".json")
        if side.exists():
            geo = json.loads(side.read_text())
    elif suffix in (".tif", ".tiff"):
        z, geo = _read_geotiff(path)
    else:
        raise ConfigError(f"{path}: unsupported DEM format {suffix!r}; expected .npy, .tif, .tiff")
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2:
        raise ConfigError(f"{path}: DEM has shape {z.shape}, expected 2-D")
    z = np.where(z < -1e30, np.nan, z)
    ddx = float(dx if dx is not None else geo.get("dx", 1.0))
    ddy = float(dx if dx is not None else geo.get("dy", ddx))
    ny, nx = z.shape
    gx0 = geo.get("x0", -0.5 * (nx - 1) * ddx)
    gy0 = geo.get("y0", -0.5 * (ny - 1) * ddy)
    return DEMTerrain(z, x0=gx0 if x0 is None else x0, y0=gy0 if y0 is None else y0, dx=ddx,
                      dy=ddy, outside=outside)


def _read_geotiff(path: Path):
    import tifffile

    with tifffile.TiffFile(path) as tf:
        page = tf.pages[0]
        z = page.asarray()
        tags = page.tags
        geo: dict = {}
        if z.ndim == 3:  # multi-sample: take the first band
            z = z[..., 0]
        z = np.asarray(z, dtype=np.float64)
        nodata = tags.get(_TAG_NODATA)
        if nodata is not None:
            try:
                nd = float(str(nodata.value).strip("\x00 "))
                if not np.isnan(nd):
                    z = np.where(z == nd, np.nan, z)
            except ValueError:
                pass
        scale = tags.get(_TAG_SCALE)
        tie = tags.get(_TAG_TIEPOINT)
        if scale is not None and tie is not None:
            sx, sy = float(scale.value[0]), float(scale.value[1])
            ti, tj, _, tx, ty = (float(v) for v in tie.value[:5])
            is_point = False
            keys = tags.get(_TAG_GEOKEYS)
            if keys is not None:
                kv = list(keys.value)
                for k in range(4, len(kv) - 3, 4):
                    if kv[k] == 1025 and kv[k + 1] == 0:
                        is_point = kv[k + 3] == 2
            shift = 0.0 if is_point else 0.5  # PixelIsArea: the tiepoint is a pixel corner
            ny = z.shape[0]
            # Raster pixel (col c, row r) centre: x = tx + (c - ti + shift) sx,
            # y = ty - (r - tj + shift) sy; row ny-1 is the south edge.
            geo = {"dx": sx, "dy": sy, "x0": tx + (0 - ti + shift) * sx,
                   "y0": ty - (ny - 1 - tj + shift) * sy}
    return z[::-1].copy(), geo
