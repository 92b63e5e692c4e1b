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

:class:`DEMTerrain` makes a raster a terrain: heights by bilinear
interpolation between the four surrounding samples.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from landsafe.terrain.catalogue import Catalogue
from landsafe.terrain.config import ConfigError

__all__ = ["DEMTerrain", "dem_window", "save_dem", "load_dem"]

_TAG_SCALE = 33550
_TAG_TIEPOINT = 33922
_TAG_GEOKEYS = 34735
_TAG_NODATA = 42113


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
                 dy: float | None = None, outside: str = "clamp", albedo_value: float = 0.2):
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
