"""Real DEMs through rasterio (GDAL) and pyproj: read any GDAL raster, write GeoTIFF.

The landsafe terrain frame is local and metric: x east, y north (m), origin at
the centre of the window read. A DEM raster is node-registered: ``z[j, i]``
is the height at ``x = x0 + i dx``, ``y = y0 + j dy`` with row 0 the SOUTH
edge, and the nodes are the source pixel centres (GDAL expresses every
geotransform as pixel corners, PixelIsPoint files included, so the centre of
pixel ``(col, row)`` is ``transform @ (col + 0.5, row + 0.5)``).

:class:`Georef` links that frame back to the source raster's CRS, so cells
can be put back on the map (:func:`write_dem` does so). A geographic (degree)
source has no metric frame of its own: :func:`read_dem` refuses it unless
``reproject=True``, then warps it (bilinear) to a transverse Mercator centred
on the window centre and built on the source's own datum, so Mars and Moon
rasters work as Earth ones do.

Every failure is a :class:`~landsafe.terrain.config.ConfigError` with one line
naming the file.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from landsafe.terrain.config import ConfigError

__all__ = ["Georef", "DEMRaster", "read_dem", "write_dem", "body_of", "LOCAL_CRS_WKT"]

#: WKT of the CRS written when a DEM has no georeference: the landsafe frame itself.
LOCAL_CRS_WKT = ('LOCAL_CS["landsafe terrain frame",LOCAL_DATUM["landsafe",32767],'
                 'UNIT["metre",1],AXIS["Easting",EAST],AXIS["Northing",NORTH]]')

_TAG_GRID = "LANDSAFE_GRID"
_TAG_ORIGIN = "LANDSAFE_LOCAL_ORIGIN"
_TAG_GEOREF = "LANDSAFE_GEOREF"

# Semi-major axes (m) of the bodies we recognise, and the relative tolerance.
_BODIES = {"earth": 6378137.0, "mars": 3396190.0, "moon": 1737400.0}
_BODY_RTOL = 0.02
# Error (destination pixels) allowed to GDAL's approximate transformer; 0 is refused by
# WarpedVRT, and 1e-6 px is exact for any practical purpose.
_WARP_TOLERANCE_PX = 1e-6
_METRE_UNITS = {"", "m", "metre", "meter", "metres", "meters"}


def body_of(semi_major_m: float | None) -> str:
    """Planetary body from an ellipsoid semi-major axis (m): earth, mars, moon or unknown."""
    if semi_major_m is None or not math.isfinite(semi_major_m):
        return "unknown"
    for name, a in _BODIES.items():
        if abs(semi_major_m - a) <= _BODY_RTOL * a:
            return name
    return "unknown"


@dataclass(frozen=True)
class Georef:
    """Link between the landsafe terrain frame and a source raster's CRS.

    Attributes
    ----------
    crs_wkt : str or None
        WKT of the CRS the DEM grid lives in (the source CRS, or the local
        projection it was reprojected to); ``None`` for a file without CRS.
    crs_name : str
        Human-readable CRS name.
    origin : tuple of float
        Coordinates in that CRS of local ``(0, 0)``.
    local_to_source : tuple of tuple of float, shape (3, 3)
        Affine from local ``(x, y, 1)`` (m) to CRS ``(X, Y, 1)``; row 0 gives
        ``X``. A pure translation for a metric CRS. :meth:`to_dict` writes it
        as a list of lists.
    source : dict
        Provenance: ``path``, ``sha256``, ``window`` read, ``band``,
        ``scale``/``offset`` applied, ``nodata``, ``reprojected_from``
        (``{"wkt", "name"}``) when reprojected, ``crs`` note when it had none.
    body : str
        earth, mars, moon or unknown (from the ellipsoid semi-major axis).
    """

    crs_wkt: str | None
    crs_name: str
    origin: tuple[float, float]
    local_to_source: tuple[tuple[float, float, float], ...]
    source: dict = field(default_factory=dict, hash=False)
    body: str = "unknown"

    def __post_init__(self):
        m = np.asarray(self.local_to_source, dtype=np.float64)
        if m.shape != (3, 3):
            raise ConfigError(f"georef local_to_source has shape {m.shape}, expected (3, 3)")
        object.__setattr__(self, "local_to_source", tuple(tuple(float(v) for v in r) for r in m))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @property
    def matrix(self) -> np.ndarray:
        """``local_to_source`` as a float64 (3, 3) array."""
        return np.array(self.local_to_source, dtype=np.float64)

    def to_source(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Local ``(x, y)`` (m, broadcastable) to CRS coordinates ``(X, Y)``."""
        m = self.matrix
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                   np.asarray(y, dtype=np.float64))
        return m[0, 0] * x + m[0, 1] * y + m[0, 2], m[1, 0] * x + m[1, 1] * y + m[1, 2]

    def from_source(self, X, Y) -> tuple[np.ndarray, np.ndarray]:
        """CRS coordinates ``(X, Y)`` (broadcastable) to local ``(x, y)`` (m)."""
        inv = np.linalg.inv(self.matrix)
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=np.float64),
                                   np.asarray(Y, dtype=np.float64))
        return (inv[0, 0] * X + inv[0, 1] * Y + inv[0, 2],
                inv[1, 0] * X + inv[1, 1] * Y + inv[1, 2])

    def composed(self, new_to_old: np.ndarray, note: dict | None = None) -> Georef:
        """Georef of a new local frame given the affine from it to this one (3, 3)."""
        m = self.matrix @ np.asarray(new_to_old, dtype=np.float64)
        src = dict(self.source)
        if note:
            src.update(note)
        return Georef(self.crs_wkt, self.crs_name, (m[0, 2], m[1, 2]), m, src, self.body)

    def to_dict(self) -> dict:
        """JSON-ready dict (inverse of :meth:`from_dict`)."""
        from landsafe.terrain.fileio import json_safe

        return json_safe({"crs_wkt": self.crs_wkt, "crs_name": self.crs_name,
                          "origin": list(self.origin),
                          "local_to_source": [list(r) for r in self.local_to_source],
                          "source": self.source, "body": self.body})

    @classmethod
    def from_dict(cls, d: dict) -> Georef:
        """Rebuild from :meth:`to_dict` output."""
        try:
            return cls(d.get("crs_wkt"), str(d.get("crs_name", "")), tuple(d["origin"]),
                       d["local_to_source"], dict(d.get("source") or {}),
                       str(d.get("body", "unknown")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"georef dict is malformed: {exc}") from None


@dataclass
class DEMRaster:
    """A DEM in the landsafe frame.

    Attributes
    ----------
    z : ndarray, float64, shape (ny, nx)
        Heights (m); row 0 = south; NaN where the source has no data.
    x0, y0 : float
        Local coordinates (m) of node ``z[0, 0]``.
    dx, dy : float
        Node spacing east and north (m); they may differ.
    georef : Georef
        Link back to the source raster.
    """

    z: np.ndarray
    x0: float
    y0: float
    dx: float
    dy: float
    georef: Georef


# --------------------------------------------------------------------------- helpers


def _fail(path, msg: str) -> ConfigError:
    return ConfigError(f"{path}: {msg}")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _pair(value, what: str, path) -> tuple[float, float]:
    """A positive number or a pair of them as ``(w, h)``."""
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (2,))
    except (TypeError, ValueError):
        raise _fail(path, f"{what} = {value!r}: expected a number or a pair (x, y) in m") from None
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise _fail(path, f"{what} = {value!r}: expected numbers > 0 (m)")
    return float(arr[0]), float(arr[1])


def _pyproj_crs(crs):
    """pyproj CRS from a rasterio CRS (or WKT), or None."""
    import pyproj

    if crs is None:
        return None
    return pyproj.CRS.from_wkt(crs if isinstance(crs, str) else crs.to_wkt())


def _semi_major(pcrs) -> float | None:
    if pcrs is None:
        return None
    ell = pcrs.ellipsoid
    return None if ell is None else float(ell.semi_major_metre)


def _linear_unit(pcrs) -> tuple[str, float]:
    """``(name, metres per unit)`` of the first axis of a CRS."""
    ax = pcrs.axis_info[0] if pcrs.axis_info else None
    if ax is None:
        return "unknown", float("nan")
    return ax.unit_name, float(ax.unit_conversion_factor)


def _is_metric(pcrs) -> bool:
    name, factor = _linear_unit(pcrs)
    return name.lower() in _METRE_UNITS or factor == 1.0


def _local_tm(pcrs, lon: float, lat: float):
    """Transverse Mercator centred on ``(lon, lat)`` on the datum of ``pcrs`` (pyproj CRS)."""
    from pyproj.crs import ProjectedCRS
    from pyproj.crs.coordinate_operation import TransverseMercatorConversion

    geod = pcrs.geodetic_crs
    conv = TransverseMercatorConversion(latitude_natural_origin=lat, longitude_natural_origin=lon,
                                        false_easting=0.0, false_northing=0.0,
                                        scale_factor_natural_origin=1.0)
    name = f"landsafe local TM lat_0={lat:.8f} lon_0={lon:.8f} on {geod.name}"
    return ProjectedCRS(conv, name=name, geodetic_crs=geod)


def _check_axis_aligned(path, transform) -> None:
    if transform.b != 0.0 or transform.d != 0.0:
        raise _fail(path, f"rotated or sheared geotransform ({transform.b:g}, {transform.d:g} "
                          "off-diagonal) is not supported; warp it north-up first (gdalwarp)")
    if transform.a == 0.0 or transform.e == 0.0:
        raise _fail(path, "degenerate geotransform (zero pixel size)")


def _node_window(transform, width: int, height: int, bounds, path):
    """Integer window ``(col0, row0, ncols, nrows)`` of the pixels whose centres lie in bounds.

    ``bounds = (left, bottom, right, top)`` in source coordinates, clipped to the raster.
    """
    inv = ~transform
    left, bottom, right, top = bounds
    cs, rs = [], []
    for X, Y in ((left, bottom), (left, top), (right, bottom), (right, top)):
        c, r = inv @ (X, Y)
        cs.append(c)
        rs.append(r)
    # Pixel k has its centre at k + 0.5 (fractional pixel coordinates).
    c0 = max(0, math.ceil(min(cs) - 0.5 - 1e-9))
    c1 = min(width - 1, math.floor(max(cs) - 0.5 + 1e-9))
    r0 = max(0, math.ceil(min(rs) - 0.5 - 1e-9))
    r1 = min(height - 1, math.floor(max(rs) - 0.5 + 1e-9))
    if c1 < c0 or r1 < r0:
        raise _fail(path, f"window {tuple(round(b, 6) for b in bounds)} lies outside the raster")
    return c0, r0, c1 - c0 + 1, r1 - r0 + 1


def _read_band(path, src, band: int, window) -> tuple[np.ndarray, dict]:
    """Band values in float64 with scale/offset applied and nodata as NaN (file row order)."""
    raw = src.read(band, window=window, masked=True)
    scale = float(src.scales[band - 1] if src.scales else 1.0)
    offset = float(src.offsets[band - 1] if src.offsets else 0.0)
    z = np.asarray(raw.data, dtype=np.float64) * scale + offset
    z[np.ma.getmaskarray(raw)] = np.nan
    z[z < -1e30] = np.nan  # float fill values written without a nodata tag
    return z, {"scale": scale, "offset": offset, "nodata": src.nodata}


def _check_height_unit(path, src, band: int) -> None:
    unit = (src.units[band - 1] if src.units else None) or ""
    if unit.strip().lower() not in _METRE_UNITS:
        raise _fail(path, f"band {band} heights are in {unit!r}; landsafe needs metres")


def _tagged_origin(src) -> tuple[float, float] | None:
    """Source coordinates of local (0, 0) stored by :func:`write_dem`, if any."""
    try:
        X, Y = (float(v) for v in src.tags()[_TAG_ORIGIN].split())
    except (KeyError, ValueError):
        return None
    return (X, Y) if math.isfinite(X) and math.isfinite(Y) else None


def _exact_grid(src, x0: float, y0: float, dx: float, dy: float, origin) -> tuple | None:
    """The exact local grid stored by :func:`write_dem`, when it agrees with the file."""
    tags = src.tags()
    if _TAG_GRID not in tags:
        return None
    o = _tagged_origin(src)
    try:
        g = json.loads(tags[_TAG_GRID])
        exact = (float(g["x0"]), float(g["y0"]), float(g["dx"]), float(g["dy"]))
    except (KeyError, ValueError, TypeError):
        return None
    tol = 1e-6 * min(dx, dy)
    close = all(abs(a - b) <= tol for a, b in zip((x0, y0, dx, dy), exact, strict=True))
    if close and o is not None and abs(o[0] - origin[0]) <= tol and abs(o[1] - origin[1]) <= tol:
        return exact
    return None


# --------------------------------------------------------------------------- reading


def read_dem(path, *, reproject: bool = False, centre=None, size_m=None, band: int = 1,
             resolution_m=None) -> DEMRaster:
    """Read a DEM from any raster GDAL opens, into the landsafe frame.

    Parameters
    ----------
    path : str or Path
        Raster file (GeoTIFF of any compression, tiled, BigTIFF; any GDAL format).
    reproject : bool
        Warp a geographic (degree) or non-metre projected source to a local
        transverse Mercator on its own datum, centred on the window centre.
        Without it such files are refused.
    centre : (float, float), optional
        Window centre in source-CRS coordinates (lon, lat in degrees for a
        geographic source). Default: the raster centre. Local ``(0, 0)`` is
        this point.
    size_m : float or (float, float), optional
        Window width and height (m). Default: the whole raster.
    band : int
        1-based band index.
    resolution_m : float or (float, float), optional
        Output node spacing ``(dx, dy)`` (m), resampling bilinearly. Default:
        the source pixel size (converted to metres at the centre when
        reprojecting).

    Returns
    -------
    DEMRaster
        Heights (float64, row 0 = south, NaN = no data) and their georeference.

    Raises
    ------
    ConfigError
        One line naming the file: missing, not a raster, band out of range,
        rotated transform, geographic or non-metre CRS without ``reproject``,
        window outside the raster or without data.
    """
    import rasterio
    from pyproj.exceptions import CRSError as ProjCRSError
    from pyproj.exceptions import ProjError
    from rasterio.errors import RasterioError

    path = Path(path)
    if not path.exists():
        raise _fail(path, "no such file")
    if not path.is_file():
        raise _fail(path, "not a file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                base = {"path": str(path.resolve()), "sha256": _sha256(path), "band": band,
                        "driver": src.driver}
                out = _read_open(path, src, base, reproject=reproject, centre=centre,
                                 size_m=size_m, band=band, resolution_m=resolution_m)
    except RasterioError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if "not recognized as" in msg or "not recognised" in msg:
            raise _fail(path, "not a raster GDAL can read") from None
        raise _fail(path, f"unreadable raster: {msg}") from None
    except (ProjCRSError, ProjError) as exc:
        raise _fail(path, f"unusable CRS: {str(exc).splitlines()[0]}") from None
    return out


def _read_open(path, src, base, *, reproject, centre, size_m, band, resolution_m) -> DEMRaster:
    if not isinstance(band, (int, np.integer)) or not 1 <= band <= src.count:
        raise _fail(path, f"band {band!r} out of range: the raster has {src.count} band(s)")
    _check_height_unit(path, src, band)
    transform = src.transform
    _check_axis_aligned(path, transform)
    pcrs = _pyproj_crs(src.crs)
    size = None if size_m is None else _pair(size_m, "size_m", path)
    res = None if resolution_m is None else _pair(resolution_m, "resolution_m", path)
    if centre is not None:
        try:
            centre = (float(centre[0]), float(centre[1]))
        except (TypeError, ValueError, IndexError):
            raise _fail(path, f"centre = {centre!r}: expected a pair (X, Y)") from None
    exported = src.tags().get(_TAG_GEOREF)
    if exported:
        try:
            base["exported_georef_source"] = json.loads(exported).get("source")
        except (ValueError, AttributeError):
            pass
    if pcrs is None:
        base["crs"] = "none in the file: read as metres in a local frame"
        return _read_direct(path, src, None, band, centre, size, res, base)
    if pcrs.is_geographic or not _is_metric(pcrs):
        if not reproject:
            what = ("a geographic CRS in degrees" if pcrs.is_geographic else
                    f"a CRS whose linear unit is {_linear_unit(pcrs)[0]}, not the metre")
            raise _fail(path, f"{pcrs.name} is {what}; pass --reproject (reproject=True) to "
                              "warp it to a local metric projection")
        return _read_reprojected(path, src, pcrs, band, centre, size, res, base)
    return _read_direct(path, src, pcrs, band, centre, size, res, base)


def _read_direct(path, src, pcrs, band, centre, size, res, base) -> DEMRaster:
    """A metric (or CRS-less) raster read on its own grid, optionally windowed."""
    transform = src.transform
    W, H = src.width, src.height
    if transform.is_identity and pcrs is None:
        # No geotransform at all: unit pixels, first row = north (image convention).
        from rasterio.transform import from_origin

        transform = from_origin(0.0, float(H), 1.0, 1.0)
        base["georeferenced"] = False
    left, bottom, right, top = _bounds(transform, W, H)
    if centre is None:
        centre = _tagged_origin(src) or (0.5 * (left + right), 0.5 * (bottom + top))
    elif not (left <= centre[0] <= right and bottom <= centre[1] <= top):
        raise _fail(path, f"centre {centre} lies outside the raster bounds "
                          f"({left:.6g}, {bottom:.6g}, {right:.6g}, {top:.6g})")
    if size is None:
        col0, row0, nc, nr = 0, 0, W, H
    else:
        bb = (centre[0] - size[0] / 2, centre[1] - size[1] / 2,
              centre[0] + size[0] / 2, centre[1] + size[1] / 2)
        col0, row0, nc, nr = _node_window(transform, W, H, bb, path)
    if res is not None:
        return _warp(path, src, pcrs, pcrs, band, centre, size or (right - left, top - bottom),
                     res, base, transform, (abs(transform.a), abs(transform.e)))
    from rasterio.windows import Window

    win = Window(col0, row0, nc, nr)
    z, vals = _read_band(path, src, band, win)
    base.update(vals, window={"col_off": col0, "row_off": row0, "width": nc, "height": nr})
    _check_data(path, z)
    dx, dy = abs(transform.a), abs(transform.e)
    # Node of file pixel (col, row) is the pixel centre.
    corners = ((col0, row0), (col0 + nc - 1, row0 + nr - 1))
    Xs = [transform @ (c + 0.5, r + 0.5) for c, r in corners]
    xmin = min(Xs[0][0], Xs[1][0])
    ymin = min(Xs[0][1], Xs[1][1])
    if transform.a < 0:
        z = z[:, ::-1]
    if transform.e < 0:  # usual north-up file: flip so row 0 = south
        z = z[::-1]
    origin = centre
    x0, y0 = xmin - origin[0], ymin - origin[1]
    exact = _exact_grid(src, x0, y0, dx, dy, origin) if size is None else None
    if exact is not None:
        x0, y0, dx, dy = exact
    wkt = None if pcrs is None else pcrs.to_wkt()
    name = "none (local metres)" if pcrs is None else pcrs.name
    geo = Georef(wkt, name, origin, [[1, 0, origin[0]], [0, 1, origin[1]], [0, 0, 1]],
                 base, body_of(_semi_major(pcrs)))
    return DEMRaster(np.ascontiguousarray(z), float(x0), float(y0), float(dx), float(dy), geo)


def _bounds(transform, W: int, H: int) -> tuple[float, float, float, float]:
    xs = [transform.c, transform.c + W * transform.a]
    ys = [transform.f, transform.f + H * transform.e]
    return min(xs), min(ys), max(xs), max(ys)


def _check_data(path, z: np.ndarray) -> None:
    if z.shape[0] < 2 or z.shape[1] < 2:
        raise _fail(path, f"window has {z.shape[1]} x {z.shape[0]} nodes; need at least 2 x 2")
    if not np.isfinite(z).any():
        raise _fail(path, "window holds no data (all nodata)")


def _read_reprojected(path, src, pcrs, band, centre, size, res, base) -> DEMRaster:
    """Warp a geographic / non-metre raster to a local TM on its own datum."""
    from pyproj import Transformer

    transform = src.transform
    left, bottom, right, top = _bounds(transform, src.width, src.height)
    if centre is None:
        centre = (0.5 * (left + right), 0.5 * (bottom + top))
    elif not (left <= centre[0] <= right and bottom <= centre[1] <= top):
        raise _fail(path, f"centre {centre} lies outside the raster bounds "
                          f"({left:.6g}, {bottom:.6g}, {right:.6g}, {top:.6g})")
    geod = pcrs.geodetic_crs
    to_ll = Transformer.from_crs(pcrs, geod, always_xy=True)
    lon, lat = to_ll.transform(*centre)
    tm = _local_tm(pcrs, float(lon), float(lat))
    fwd = Transformer.from_crs(pcrs, tm, always_xy=True)
    # Source pixel size in metres at the centre: centre +- half a pixel, in the local TM.
    hx, hy = abs(transform.a) / 2, abs(transform.e) / 2
    xe, _ = fwd.transform([centre[0] - hx, centre[0] + hx], [centre[1]] * 2)
    _, yn = fwd.transform([centre[0]] * 2, [centre[1] - hy, centre[1] + hy])
    pixel_m = (abs(xe[1] - xe[0]), abs(yn[1] - yn[0]))
    res = pixel_m if res is None else res
    if size is None:
        size = _inner_size(fwd, (left, bottom, right, top))
    base["reprojected_from"] = {"wkt": pcrs.to_wkt(), "name": pcrs.name}
    base["centre_source"] = list(centre)
    return _warp(path, src, pcrs, tm, band, centre, size, res, base, transform, pixel_m,
                 local=True)


def _inner_size(fwd, bounds, n: int = 64) -> tuple[float, float]:
    """Width, height (m) of the largest centred box inside the raster footprint in the TM."""
    left, bottom, right, top = bounds
    t = np.linspace(0.0, 1.0, n)
    xl, _ = fwd.transform(np.full(n, left), bottom + t * (top - bottom))
    xr, _ = fwd.transform(np.full(n, right), bottom + t * (top - bottom))
    _, yb = fwd.transform(left + t * (right - left), np.full(n, bottom))
    _, yt = fwd.transform(left + t * (right - left), np.full(n, top))
    return (2 * min(-np.max(xl), np.min(xr)), 2 * min(-np.max(yb), np.min(yt)))


def _warp(path, src, pcrs, dst_pcrs, band, centre, size, res, base, transform, pixel_m,
          local: bool = False) -> DEMRaster:
    """Bilinear warp of the needed source window onto a node grid centred on ``centre``.

    The grid has a node on the centre and every node within ``size / 2`` of it
    (the rule a direct windowed read follows). Only the source window under
    the destination footprint is read; it is warped with GDAL's bilinear
    kernel through a :class:`rasterio.vrt.WarpedVRT` with a near-zero
    approximation tolerance (the default 0.125 px of GDAL's approximate
    transformer shifts heights by up to metres on a 30 km DEM). ``pixel_m``, the
    source pixel size (m), fixes GDAL's resampling ratio: at equal spacing the
    kernel is plain bilinear (GDAL's own per-chunk estimate, which counts its
    margins, comes out below 1 and blurs), coarser output widens it (antialiasing).

    ``local``: the destination CRS is centred on ``centre`` (local (0, 0) = CRS (0, 0));
    otherwise it is the source CRS and local (0, 0) = ``centre``.
    """
    from affine import Affine
    from pyproj import Transformer
    from rasterio.crs import CRS
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    dx, dy = res
    # An odd number of nodes, all within size / 2 of the centre, one on the centre itself.
    nx = 2 * int(math.floor(size[0] / (2 * dx) + 1e-9)) + 1
    ny = 2 * int(math.floor(size[1] / (2 * dy) + 1e-9)) + 1
    if nx < 2 or ny < 2:
        raise _fail(path, f"window {size[0]:g} x {size[1]:g} m at {dx:g} x {dy:g} m spacing "
                          "has fewer than 2 x 2 nodes")
    ox, oy = (0.0, 0.0) if local else centre
    x0, y0 = -(nx - 1) * dx / 2, -(ny - 1) * dy / 2
    # Destination pixel corners, north-up (row 0 = north).
    dst_transform = from_origin(ox + x0 - dx / 2, oy + y0 + (ny - 1) * dy + dy / 2, dx, dy)
    # Source window covering the destination footprint, plus a margin for bilinear.
    t = np.linspace(0.0, 1.0, 33)
    ex = np.concatenate([t, t, np.zeros_like(t), np.ones_like(t)])
    ey = np.concatenate([np.zeros_like(t), np.ones_like(t), t, t])
    X, Y = ox + x0 - dx / 2 + ex * nx * dx, oy + y0 - dy / 2 + ey * ny * dy
    if dst_pcrs is not pcrs:
        X, Y = Transformer.from_crs(dst_pcrs, pcrs, always_xy=True).transform(X, Y)
    cols, rows = (~transform) @ (np.asarray(X), np.asarray(Y))
    c0 = max(0, int(math.floor(np.min(cols))) - 2)
    c1 = min(src.width, int(math.ceil(np.max(cols))) + 2)
    r0 = max(0, int(math.floor(np.min(rows))) - 2)
    r1 = min(src.height, int(math.ceil(np.max(rows))) + 2)
    if c1 <= c0 or r1 <= r0:
        raise _fail(path, "window lies outside the raster")
    win = Window(c0, r0, c1 - c0, r1 - r0)
    zsrc, vals = _read_band(path, src, band, win)
    if src.transform.is_identity and pcrs is None:
        win_transform = transform @ Affine.translation(c0, r0)
    else:
        win_transform = src.window_transform(win)
    crs_src = CRS.from_wkt(LOCAL_CRS_WKT if pcrs is None else pcrs.to_wkt())
    crs_dst = CRS.from_wkt(LOCAL_CRS_WKT if dst_pcrs is None else dst_pcrs.to_wkt())
    ratio = (pixel_m[0] / dx, pixel_m[1] / dy)
    dst = _warp_array(zsrc, win_transform, crs_src, dst_transform, crs_dst, (ny, nx), ratio)
    base.update(vals, window={"col_off": c0, "row_off": r0, "width": c1 - c0,
                              "height": r1 - r0})
    z = dst[::-1].copy()
    _check_data(path, z)
    wkt = None if dst_pcrs is None else dst_pcrs.to_wkt()
    name = "none (local metres)" if dst_pcrs is None else dst_pcrs.name
    geo = Georef(wkt, name, (ox, oy), [[1, 0, ox], [0, 1, oy], [0, 0, 1]], base,
                 body_of(_semi_major(dst_pcrs if dst_pcrs is not None else pcrs)))
    return DEMRaster(z, float(x0), float(y0), float(dx), float(dy), geo)


def _warp_array(z, src_transform, src_crs, dst_transform, dst_crs, shape,
                ratio) -> np.ndarray:
    """Bilinear warp of a float64 north-up array (NaN = no data) onto a destination grid.

    ``ratio``: destination pixels per source pixel along x and y (GDAL XSCALE / YSCALE).
    """
    sx, sy = (1.0 if abs(r - 1.0) < 1e-6 else float(r) for r in ratio)
    from rasterio.enums import Resampling
    from rasterio.io import MemoryFile
    from rasterio.vrt import WarpedVRT

    with MemoryFile() as mem:
        with mem.open(driver="GTiff", width=z.shape[1], height=z.shape[0], count=1,
                      dtype="float64", crs=src_crs, transform=src_transform,
                      nodata=np.nan) as tmp:
            tmp.write(z, 1)
        with mem.open() as tmp, WarpedVRT(tmp, crs=dst_crs, transform=dst_transform,
                                          width=shape[1], height=shape[0], dtype="float64",
                                          nodata=np.nan, src_nodata=np.nan,
                                          resampling=Resampling.bilinear,
                                          tolerance=_WARP_TOLERANCE_PX, XSCALE=repr(sx),
                                          YSCALE=repr(sy)) as vrt:
            return vrt.read(1)


# --------------------------------------------------------------------------- writing


def write_dem(path, z, *, x0: float, y0: float, dx: float, dy: float | None = None,
              georef: Georef | None = None, compress: str | None = "deflate",
              dtype: str = "float32") -> Path:
    """Write a DEM (row 0 = south) as a north-up GeoTIFF, atomically.

    Parameters
    ----------
    path : str or Path
        Output ``.tif`` / ``.tiff``.
    z : array_like, shape (ny, nx)
        Heights (m), row 0 = south, NaN = no data.
    x0, y0, dx, dy : float
        Local coordinates (m) of node ``z[0, 0]`` and the spacing (``dy``
        defaults to ``dx``).
    georef : Georef, optional
        Puts every cell back on the source map (its CRS and local → source
        affine). Without it the file carries a local engineering CRS in metres
        (:data:`LOCAL_CRS_WKT`) whose coordinates are the landsafe frame.
    compress : str or None
        GDAL compression (deflate, lzw, zstd, ...; None = none).
    dtype : str
        Sample type (float32 unless told otherwise; integer types store NaN as
        their minimum value, declared as nodata).

    Returns
    -------
    Path
        ``path``. The file is PixelIsPoint (nodes = pixel centres) and carries
        ``LANDSAFE_GRID`` / ``LANDSAFE_LOCAL_ORIGIN`` / ``LANDSAFE_GEOREF``
        tags so that :func:`read_dem` recovers the local frame exactly.
    """
    import rasterio
    from affine import Affine
    from rasterio.crs import CRS

    from landsafe.terrain.fileio import atomic_path

    path = Path(path)
    dy = dx if dy is None else dy
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 1:
        raise _fail(path, f"DEM shape {z.shape}: expected a 2-D raster")
    if not (dx > 0 and dy > 0):
        raise _fail(path, f"DEM spacing dx = {dx!r}, dy = {dy!r}: expected numbers > 0")
    ny, nx = z.shape
    m = np.eye(3) if georef is None else georef.matrix
    # File pixel (col, row) -> local: x = x0 + (col - 1/2) dx, y = y0 + (ny - 1/2 - row) dy.
    pix_to_local = np.array([[dx, 0.0, x0 - dx / 2], [0.0, -dy, y0 + (ny - 0.5) * dy],
                             [0.0, 0.0, 1.0]])
    t = m @ pix_to_local
    transform = Affine(t[0, 0], t[0, 1], t[0, 2], t[1, 0], t[1, 1], t[1, 2])
    wkt = LOCAL_CRS_WKT if georef is None or georef.crs_wkt is None else georef.crs_wkt
    np_dtype = np.dtype(dtype)
    if np.issubdtype(np_dtype, np.floating):
        nodata = np.nan
        data = z[::-1].astype(np_dtype)
    else:
        nodata = np.iinfo(np_dtype).min
        data = np.where(np.isnan(z), nodata, np.round(z))[::-1].astype(np_dtype)
    profile = {"driver": "GTiff", "width": nx, "height": ny, "count": 1, "dtype": np_dtype.name,
               "crs": CRS.from_wkt(wkt), "transform": transform, "nodata": nodata,
               "BIGTIFF": "IF_SAFER"}
    if compress:
        profile["compress"] = compress
        profile["predictor"] = 3 if np.issubdtype(np_dtype, np.floating) else 2
    if nx >= 512 and ny >= 512:
        profile.update(tiled=True, blockxsize=256, blockysize=256)
    origin = (0.0, 0.0) if georef is None else georef.origin
    tags = {"AREA_OR_POINT": "Point",
            _TAG_GRID: json.dumps({"x0": float(x0), "y0": float(y0), "dx": float(dx),
                                   "dy": float(dy)}),
            _TAG_ORIGIN: f"{origin[0]!r} {origin[1]!r}"}
    if georef is not None:
        tags[_TAG_GEOREF] = json.dumps(georef.to_dict())
    try:
        with atomic_path(path) as tmp:
            with rasterio.open(tmp, "w", **profile) as dst:
                dst.update_tags(**tags)  # before the data: PixelIsPoint goes into the keys
                dst.units = ("metre",)
                dst.write(data, 1)
    except rasterio.errors.RasterioError as exc:
        raise _fail(path, f"cannot write GeoTIFF: {str(exc).splitlines()[0]}") from None
    return path
