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

:class:`DEMTerrain` makes a raster a terrain: heights by bilinear
interpolation between the four surrounding samples.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from landsafe.terrain.catalogue import Catalogue
from landsafe.terrain.config import ConfigError
from landsafe.terrain.raster import Georef, read_dem, write_dem

__all__ = ["DEMTerrain", "dem_window", "save_dem", "load_dem"]

class DEMTerrain:
    """A terrain whose heights come from a raster (bilinear interpolation).

    Parameters
    ----------
    z : array_like, shape (ny, nx)
        Heights (m); row 0 at ``y0`` (south). NaN = no data.
    x0, y0 : float
        Coordinates (m) of sample ``z[0, 0]``.
    dx : float
        Column spacing (m). ``dy`` defaults to ``dx``.
    outside : {"clamp", "nan"}
        Heights outside the raster: the nearest edge sample, or NaN.
    albedo_value : float
        Constant albedo returned by :meth:`albedo`.
    """

    def __init__(self, z, *, x0: float = 0.0, y0: float = 0.0, dx: float = 1.0,
                 dy: float | None = None, outside: str = "clamp", albedo_value: float = 0.2,
                 georef=None):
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
        self.albedo_value = float(albedo_value)
        self.catalogue = Catalogue()
        self.georef = georef

    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the sample nodes (m)."""
        ny, nx = self.z.shape
        return (self.x0, self.x0 + (nx - 1) * self.dx, self.y0, self.y0 + (ny - 1) * self.dy)

    def height(self, x, y) -> np.ndarray:
        """Bilinear height (m) at ``(x, y)`` (m, broadcastable)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                   np.asarray(y, dtype=np.float64))
        ny, nx = self.z.shape
        u = (x - self.x0) / self.dx
        v = (y - self.y0) / self.dy
        outside = (u < 0) | (u > nx - 1) | (v < 0) | (v > ny - 1)
        u = np.clip(u, 0, nx - 1)
        v = np.clip(v, 0, ny - 1)
        i = np.minimum(np.floor(u).astype(np.int64), nx - 2)
        j = np.minimum(np.floor(v).astype(np.int64), ny - 2)
        fu = u - i
        fv = v - j
        z = self.z
        out = ((1 - fv) * ((1 - fu) * z[j, i] + fu * z[j, i + 1])
               + fv * ((1 - fu) * z[j + 1, i] + fu * z[j + 1, i + 1]))
        if self.outside == "nan":
            out = np.where(outside, np.nan, out)
        return out

    ground_height = height

    def albedo(self, x, y) -> np.ndarray:
        return np.full(np.broadcast_shapes(np.shape(x), np.shape(y)), self.albedo_value)

    @classmethod
    def from_file(cls, path, **kw) -> DEMTerrain:
        """Same as :func:`load_dem`."""
        return load_dem(path, **kw)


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
