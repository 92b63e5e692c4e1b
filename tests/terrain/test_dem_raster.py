"""Real DEMs through rasterio / pyproj, on the real Jacksboro fault DEM (matplotlib sample data).

Truth comes from outside the code under test: the source array itself, rasterio's
own pixel-centre arithmetic (``src.xy``), pyproj transforms and geodesics, and
closed-form sphere formulas.
"""

import json
import math

import numpy as np
import pyproj
import pytest
import rasterio
import tifffile
from _terrain_helpers import write_geotiff
from rasterio.crs import CRS
from rasterio.transform import Affine, from_origin

from landsafe.terrain.config import ConfigError
from landsafe.terrain.dem import load_dem, save_dem
from landsafe.terrain.raster import Georef, body_of, read_dem

MARS = pyproj.CRS("IAU_2015:49900")  # Mars (2015) sphere, ocentric, degrees
MARS_EQC = pyproj.CRS("IAU_2015:49910")  # Mars (2015) equirectangular, metres
R_MARS = 3396190.0


def _bilinear_source(raw, transform, X, Y):
    """Bilinear interpolation of a north-up source array at CRS points (pixel centres = nodes)."""
    cols, rows = (~transform) @ (np.asarray(X), np.asarray(Y))
    u, v = cols - 0.5, rows - 0.5
    i, j = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - i, v - j
    a = np.asarray(raw, dtype=np.float64)
    return ((1 - fv) * ((1 - fu) * a[j, i] + fu * a[j, i + 1])
            + fv * ((1 - fu) * a[j + 1, i] + fu * a[j + 1, i + 1]))


def _one_line_naming(exc_info, path):
    msg = str(exc_info.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def _node_to_lonlat(dem, geog):
    """Transformer from a DEM's local frame's CRS to geographic lon/lat (pyproj)."""
    return pyproj.Transformer.from_crs(pyproj.CRS.from_wkt(dem.georef.crs_wkt), geog,
                                       always_xy=True)


# --------------------------------------------------------------------------- 1. EPSG:4326


def test_geographic_refused_without_reproject(jacksboro_files):
    path = jacksboro_files["wgs84"]
    with pytest.raises(ConfigError) as exc:
        load_dem(path)
    msg = _one_line_naming(exc, path)
    assert "--reproject" in msg and "WGS 84" in msg and "degree" in msg


def test_geographic_reprojected_spacing_and_heights(jacksboro, jacksboro_files):
    dem = load_dem(jacksboro_files["wgs84"], reproject=True)
    lon_c = 0.5 * (float(jacksboro["xmin"]) + float(jacksboro["xmax"]))
    lat_c = 0.5 * (jacksboro["north"] + jacksboro["south"])
    d = float(jacksboro["dx"])
    geod = pyproj.Geod(ellps="WGS84")
    dx_true = geod.inv(lon_c - d / 2, lat_c, lon_c + d / 2, lat_c)[2]
    dy_true = geod.inv(lon_c, lat_c - d / 2, lon_c, lat_c + d / 2)[2]
    assert dem.dx == pytest.approx(dx_true, rel=1e-3) and dem.dx == pytest.approx(74.5, rel=1e-2)
    assert dem.dy == pytest.approx(dy_true, rel=1e-3) and dem.dy == pytest.approx(92.8, rel=1e-2)
    # Spherical check, independent of the ellipsoid: dy = R dphi, dx = R dlambda cos(phi).
    assert dem.dy == pytest.approx(6371008.8 * math.radians(d), rel=5e-3)
    assert dem.dx == pytest.approx(6371008.8 * math.radians(d) * math.cos(math.radians(lat_c)),
                                   rel=5e-3)
    g = dem.georef
    assert g.body == "earth" and "WGS 84" in g.source["reprojected_from"]["name"]
    assert pyproj.CRS.from_wkt(g.crs_wkt).is_projected
    # Local (0, 0) is the raster centre.
    lon0, lat0 = _node_to_lonlat(dem, "EPSG:4326").transform(*g.to_source(0.0, 0.0))
    assert (lon0, lat0) == (pytest.approx(lon_c, abs=1e-9), pytest.approx(lat_c, abs=1e-9))
    # Heights: within the source range, and matching the source array where it is.
    finite = dem.z[np.isfinite(dem.z)]
    assert finite.size > 0.99 * dem.z.size
    assert finite.min() >= 236.0 and finite.max() <= 1076.0 and finite.max() > 1000.0
    raw, t_geo = jacksboro["elevation"], jacksboro_files["geo_transform"]
    rng = np.random.default_rng(13)
    lon = rng.uniform(t_geo.c + 0.01, t_geo.c + raw.shape[1] * t_geo.a - 0.01, 400)
    lat = rng.uniform(t_geo.f + raw.shape[0] * t_geo.e + 0.01, t_geo.f - 0.01, 400)
    to_local = pyproj.Transformer.from_crs("EPSG:4326", pyproj.CRS.from_wkt(g.crs_wkt),
                                           always_xy=True)
    x, y = g.from_source(*to_local.transform(lon, lat))
    truth = _bilinear_source(raw, t_geo, lon, lat)
    ok = np.isfinite(dem.height(x, y))
    err = np.abs(dem.height(x, y) - truth)[ok]
    assert ok.mean() > 0.97 and np.median(err) < 2.0
    # The same check one source pixel off would fail: the test sees a pixel shift.
    shifted = np.abs(dem.height(x + dem.dx, y) - truth)[ok]
    assert np.median(shifted) > 3 * np.median(err)
    # At the nodes the warp is plain bilinear interpolation of the source at the node's
    # lon/lat (pyproj): exact, away from the source's outer half-pixel and the nodata patch.
    ny, nx = dem.z.shape
    jj, ii = np.meshgrid(np.arange(3, ny - 3, 7), np.arange(3, nx - 3, 5), indexing="ij")
    nlon, nlat = _node_to_lonlat(dem, "EPSG:4326").transform(
        *g.to_source(dem.x0 + ii * dem.dx, dem.y0 + jj * dem.dy))
    node_truth = _bilinear_source(np.where(raw == -32768, np.nan, raw), t_geo, nlon, nlat)
    # (GDAL re-weights bilinear over the valid neighbours next to nodata; compare elsewhere.)
    good = np.isfinite(node_truth) & np.isfinite(dem.z[jj, ii])
    assert good.mean() > 0.99
    np.testing.assert_allclose(dem.z[jj, ii][good], node_truth[good], atol=1e-6)
    centre_truth = _bilinear_source(raw, t_geo, [lon_c], [lat_c])[0]
    assert dem.height(np.array([0.0]), np.array([0.0]))[0] == pytest.approx(centre_truth, abs=5.0)


def test_geographic_nodata_is_nan(jacksboro_files):
    dem = load_dem(jacksboro_files["wgs84"], reproject=True)
    t = jacksboro_files["geo_transform"]
    lon, lat = t @ (22.5, 12.5)  # centre of the -32768 patch (cols 20-24, rows 10-14)
    x, y = dem.georef.from_source(*_node_to_lonlat(dem, "EPSG:4326").transform(
        lon, lat, direction="INVERSE"))
    assert np.isnan(dem.height(np.atleast_1d(x), np.atleast_1d(y))[0])
    assert np.nanmin(dem.z) >= 236.0  # no -32768 leaked into the heights


# --------------------------------------------------------------------------- 2. UTM 16N


def test_projected_utm_kept_exact(jacksboro_files):
    path = jacksboro_files["utm"]
    dem = load_dem(path)
    g = dem.georef
    assert pyproj.CRS.from_wkt(g.crs_wkt).equals(pyproj.CRS.from_epsg(32616))
    assert g.body == "earth" and "reprojected_from" not in g.source
    with rasterio.open(path) as src:
        raw = src.read(1)
        b = src.bounds
        ny, nx = raw.shape
        assert (dem.dx, dem.dy) == (abs(src.transform.a), abs(src.transform.e)) == (75.0, 75.0)
        assert np.array_equal(dem.z, raw[::-1].astype(np.float64), equal_nan=True)
        # Node (j, i) sits on rasterio's centre of file pixel (row ny-1-j, col i).
        for j, i in [(0, 0), (ny - 1, nx - 1), (17, 250), (200, 3)]:
            X, Y = g.to_source(dem.x0 + i * dem.dx, dem.y0 + j * dem.dy)
            assert (X, Y) == pytest.approx(src.xy(ny - 1 - j, i), abs=1e-6)
    assert g.to_source(0.0, 0.0) == pytest.approx(((b.left + b.right) / 2, (b.bottom + b.top) / 2),
                                                  abs=1e-6)
    assert g.source["sha256"] and g.source["band"] == 1 and g.source["window"]["width"] == nx


@pytest.mark.parametrize("options", [{"compress": "deflate", "predictor": 3},
                                     {"compress": "zstd"}, {"BIGTIFF": "YES"}])
def test_gdal_compressions_and_bigtiff(jacksboro_files, tmp_path, options):
    with rasterio.open(jacksboro_files["utm"]) as src:
        raw, profile = src.read(1), src.profile
    path = write_geotiff(tmp_path / "v.tif", raw, crs=profile["crs"],
                         transform=profile["transform"], nodata=np.nan, **options)
    assert np.array_equal(load_dem(path).z, raw[::-1].astype(np.float64), equal_nan=True)


# --------------------------------------------------------------------------- 3. scale / offset


def test_scale_offset_applied(jacksboro, jacksboro_files):
    dem = load_dem(jacksboro_files["scaled"])
    with rasterio.open(jacksboro_files["scaled"]) as src:
        assert src.dtypes[0] == "int16" and src.scales == (0.5,) and src.offsets == (-1000.0,)
        counts = src.read(1)
    assert np.array_equal(dem.z, counts[::-1] * 0.5 - 1000.0)
    assert np.array_equal(dem.z, jacksboro["elevation"][::-1].astype(np.float64))
    assert (dem.georef.source["scale"], dem.georef.source["offset"]) == (0.5, -1000.0)


# --------------------------------------------------------------------------- 4. export / reimport


@pytest.mark.parametrize("suffix", [".tif", ".npy"])
def test_export_reimport_keeps_crs_and_values(jacksboro_files, tmp_path, suffix):
    dem = load_dem(jacksboro_files["utm"])
    out = save_dem(tmp_path / f"out{suffix}", dem.z, x0=dem.x0, y0=dem.y0, dx=dem.dx, dy=dem.dy,
                   georef=dem.georef)
    back = load_dem(out)
    assert pyproj.CRS.from_wkt(back.georef.crs_wkt).equals(pyproj.CRS.from_epsg(32616))
    assert np.array_equal(back.z, dem.z, equal_nan=True)
    assert (back.x0, back.y0, back.dx, back.dy) == (dem.x0, dem.y0, dem.dx, dem.dy)
    assert back.georef.origin == dem.georef.origin
    ny, nx = dem.z.shape
    jj, ii = np.meshgrid([0, ny // 3, ny - 1], [0, nx // 2, nx - 1], indexing="ij")
    x, y = dem.x0 + ii * dem.dx, dem.y0 + jj * dem.dy
    np.testing.assert_allclose(back.georef.to_source(x, y), dem.georef.to_source(x, y), atol=1e-6)
    if suffix == ".tif":
        with rasterio.open(jacksboro_files["utm"]) as a, rasterio.open(out) as b:
            assert b.crs == a.crs and b.transform.almost_equals(a.transform, precision=1e-6)
            assert b.dtypes[0] == "float32" and b.tags()["AREA_OR_POINT"] == "Point"
            nw_centre = a.xy(0, 0)
        # PixelIsPoint on disk: the raw tiepoint is the NW node itself, not its corner.
        with tifffile.TiffFile(out) as tf:
            tags = tf.pages[0].tags
            tie = tags["ModelTiepointTag"].value
            keys = list(tags["GeoKeyDirectoryTag"].value)
        assert tie[3:5] == pytest.approx(nw_centre, abs=1e-6)
        k = keys.index(1025, 4)
        assert keys[k + 3] == 2  # GTRasterTypeGeoKey = RasterPixelIsPoint


def test_local_frame_export_round_trip(tmp_path):
    """A DEM without georef: local engineering CRS in metres, local frame recovered exactly."""
    z = np.random.default_rng(2).normal(size=(23, 31)).astype(np.float32)
    out = save_dem(tmp_path / "l.tif", z, x0=-12.3, y0=45.6, dx=0.7, dy=1.1)
    with rasterio.open(out) as src:
        crs = pyproj.CRS.from_wkt(src.crs.to_wkt())
        assert crs.axis_info[0].unit_name == "metre" and not crs.is_geographic
        # The file's coordinates are the landsafe frame: the SW node at (x0, y0).
        assert src.xy(22, 0) == pytest.approx((-12.3, 45.6), abs=1e-9)
    back = load_dem(out)
    assert (back.x0, back.y0, back.dx, back.dy) == (-12.3, 45.6, 0.7, 1.1)
    assert np.array_equal(back.z, z.astype(np.float64))
    assert back.georef.body == "unknown"


# --------------------------------------------------------------------------- 5. Mars


def _mars_geographic(jacksboro, root):
    z = jacksboro["elevation"].copy()
    t = from_origin(137.2, -4.4, float(jacksboro["dx"]), float(jacksboro["dy"]))  # near Gale
    return write_geotiff(root / "mars_geo.tif", z, crs=CRS.from_wkt(MARS.to_wkt()), transform=t,
                         nodata=-32768), t


def test_mars_geographic(jacksboro, tmp_path):
    path, t = _mars_geographic(jacksboro, tmp_path)
    with pytest.raises(ConfigError) as exc:
        load_dem(path)
    assert "--reproject" in _one_line_naming(exc, path)
    dem = load_dem(path, reproject=True)
    g = dem.georef
    assert g.body == "mars"
    crs = pyproj.CRS.from_wkt(g.crs_wkt)
    assert crs.ellipsoid.semi_major_metre == R_MARS and crs.is_projected
    ny, nx = jacksboro["elevation"].shape
    lat_c = t.f + ny * t.e / 2
    d = math.radians(float(jacksboro["dx"]))
    assert dem.dy == pytest.approx(R_MARS * d, rel=1e-4)
    assert dem.dx == pytest.approx(R_MARS * d * math.cos(math.radians(lat_c)), rel=1e-4)
    lon_c, _ = t @ (nx / 2, ny / 2)
    lon0, lat0 = pyproj.Transformer.from_crs(crs, MARS, always_xy=True).transform(
        *g.to_source(0.0, 0.0))
    assert (lon0, lat0) == (pytest.approx(lon_c, abs=1e-9), pytest.approx(lat_c, abs=1e-9))
    truth = _bilinear_source(jacksboro["elevation"], t, [lon_c], [lat_c])[0]
    assert dem.height(np.array([0.0]), np.array([0.0]))[0] == pytest.approx(truth, abs=5.0)


def test_mars_equirectangular_pixel_is_area(jacksboro, tmp_path):
    """HiRISE-style DTM: Mars equirectangular metres, PixelIsArea, float32, -3.4e38 nodata."""
    nodata = np.float32(-3.4028227e38)
    z = jacksboro["elevation"][:100, :120].astype(np.float32) - 4500.0
    z[:3, :4] = nodata
    X0, Y0 = 8_150_000.0, -270_000.0
    path = write_geotiff(tmp_path / "hirise.tif", z, crs=CRS.from_wkt(MARS_EQC.to_wkt()),
                         transform=from_origin(X0, Y0, 1.0, 1.0), nodata=float(nodata),
                         compress="deflate")
    dem = load_dem(path)
    assert dem.georef.body == "mars" and (dem.dx, dem.dy) == (1.0, 1.0)
    assert pyproj.CRS.from_wkt(dem.georef.crs_wkt).equals(MARS_EQC)
    # SW node = centre of the last file row's first pixel; NE node = first row's last pixel.
    assert dem.georef.to_source(dem.x0, dem.y0) == pytest.approx((X0 + 0.5, Y0 - 99.5))
    ne = dem.georef.to_source(dem.x0 + 119 * dem.dx, dem.y0 + 99 * dem.dy)
    assert ne == pytest.approx((X0 + 119.5, Y0 - 0.5))
    expect = np.where(z == nodata, np.nan, z.astype(np.float64))[::-1]
    assert np.array_equal(dem.z, expect, equal_nan=True) and np.isnan(dem.z[-1, 0])


def test_body_from_ellipsoid():
    assert body_of(pyproj.CRS("IAU_2015:30100").ellipsoid.semi_major_metre) == "moon"
    assert body_of(pyproj.CRS.from_epsg(4326).ellipsoid.semi_major_metre) == "earth"
    assert body_of(MARS.ellipsoid.semi_major_metre) == "mars"
    assert body_of(None) == "unknown" and body_of(71_492_000.0) == "unknown"


# --------------------------------------------------------------------------- 6. windows


def test_window_equals_slice_of_full_read(jacksboro_files):
    path = jacksboro_files["utm"]
    full = read_dem(path)
    with rasterio.open(path) as src:
        b = src.bounds
    c = ((b.left + b.right) / 2 + 3000.0, (b.bottom + b.top) / 2 - 2000.0)
    win = read_dem(path, centre=c, size_m=(6000.0, 4000.0))
    assert win.georef.to_source(0.0, 0.0) == pytest.approx(c)
    ny, nx = win.z.shape
    assert abs(nx - 6000 / 75) <= 1 and abs(ny - 4000 / 75) <= 1
    xs, ys = win.x0 + win.dx * np.arange(nx), win.y0 + win.dy * np.arange(ny)
    X = win.georef.to_source(xs, np.full(nx, win.y0))[0]  # axis-aligned: columns -> X
    Y = win.georef.to_source(np.full(ny, win.x0), ys)[1]
    assert np.all(np.abs(X - c[0]) <= 3000.0) and np.all(np.abs(Y - c[1]) <= 2000.0)
    fx = full.georef.from_source(X, np.full(nx, Y[0]))[0]
    fy = full.georef.from_source(np.full(ny, X[0]), Y)[1]
    i = (fx - full.x0) / full.dx
    j = (fy - full.y0) / full.dy
    np.testing.assert_allclose(i, np.round(i), atol=1e-6)
    np.testing.assert_allclose(j, np.round(j), atol=1e-6)
    i, j = np.round(i).astype(int), np.round(j).astype(int)
    assert np.array_equal(win.z, full.z[j[0]:j[-1] + 1, i[0]:i[-1] + 1], equal_nan=True)
    # Only that window was read from the file.
    assert (win.georef.source["window"]["width"], win.georef.source["window"]["height"]) == (nx, ny)


def test_window_geographic_reprojected(jacksboro, jacksboro_files):
    t = jacksboro_files["geo_transform"]
    lon, lat = t @ (150.5, 200.5)
    dem = load_dem(jacksboro_files["wgs84"], reproject=True, centre=(lon, lat), size_m=5000.0)
    ny, nx = dem.z.shape
    assert abs(nx - 5000 / dem.dx) <= 1 and abs(ny - 5000 / dem.dy) <= 1
    read = dem.georef.source["window"]  # source pixels read: the footprint plus a margin
    assert read["width"] <= nx + 8 and read["height"] <= ny + 8
    lon0, lat0 = _node_to_lonlat(dem, "EPSG:4326").transform(*dem.georef.to_source(0.0, 0.0))
    assert (lon0, lat0) == (pytest.approx(lon, abs=1e-9), pytest.approx(lat, abs=1e-9))
    # The centre node sits exactly on the source pixel centre (200, 150).
    assert dem.height(np.array([0.0]), np.array([0.0]))[0] == pytest.approx(
        float(jacksboro["elevation"][200, 150]), abs=1e-3)


def test_window_outside_or_empty_refused(jacksboro_files):
    path = jacksboro_files["utm"]
    with pytest.raises(ConfigError, match="outside"):
        read_dem(path, centre=(0.0, 0.0), size_m=1000.0)
    with pytest.raises(ConfigError, match="outside") as exc:
        load_dem(jacksboro_files["wgs84"], reproject=True, centre=(10.0, 50.0), size_m=1000.0)
    _one_line_naming(exc, jacksboro_files["wgs84"])
    with rasterio.open(path) as src:
        b = src.bounds
        assert np.isnan(src.read(1)[:4, :4]).all()  # the warped footprint leaves the NW corner
    with pytest.raises(ConfigError, match="no data"):
        read_dem(path, centre=(b.left + 150.0, b.top - 150.0), size_m=200.0)


# --------------------------------------------------------------------------- 7. bad inputs


def test_bad_inputs_one_line_naming_the_file(jacksboro_files, tmp_path):
    toml = tmp_path / "spec.toml"
    toml.write_text("[rocks]\nabundance = 0.1\n")
    for path, kw, what in [(toml, {}, "not a raster"),
                           (tmp_path / "missing.tif", {}, "no such file"),
                           (jacksboro_files["utm"], {"band": 2}, "band 2 out of range")]:
        with pytest.raises(ConfigError, match=what) as exc:
            load_dem(path, **kw)
        _one_line_naming(exc, path)
    feet = write_geotiff(tmp_path / "feet.tif", np.zeros((8, 8), np.float32),
                         crs=CRS.from_epsg(2276), transform=from_origin(2.4e6, 7.0e6, 10, 10))
    with pytest.raises(ConfigError) as exc:
        load_dem(feet)
    assert "US survey foot" in _one_line_naming(exc, feet)
    metric = load_dem(feet, reproject=True)  # 10 US survey feet = 3.048 m pixels
    assert (metric.dx, metric.dy) == (pytest.approx(3.048, rel=1e-3),) * 2
    truncated = tmp_path / "cut.tif"
    truncated.write_bytes(jacksboro_files["utm"].read_bytes()[:3000])
    with pytest.raises(ConfigError) as exc:
        load_dem(truncated)
    _one_line_naming(exc, truncated)
    rotated = write_geotiff(tmp_path / "rot.tif", np.zeros((8, 8), np.float32),
                            crs=CRS.from_epsg(32616),
                            transform=Affine(10.0, 2.0, 7e5, 1.0, -10.0, 4e6))
    with pytest.raises(ConfigError, match="rotated") as exc:
        load_dem(rotated)
    _one_line_naming(exc, rotated)


def test_resolution_override_resamples_bilinearly(jacksboro_files):
    """``resolution_m`` on a metric file: bilinear nodes (finer in y, where GDAL keeps the
    plain bilinear kernel) centred on the raster centre."""
    path = jacksboro_files["utm"]
    dem = read_dem(path, resolution_m=(75.0, 37.5))
    assert (dem.dx, dem.dy) == (75.0, 37.5)
    with rasterio.open(path) as src:
        raw, t, b = src.read(1).astype(np.float64), src.transform, src.bounds
    assert dem.georef.to_source(0.0, 0.0) == ((b.left + b.right) / 2, (b.bottom + b.top) / 2)
    ny, nx = dem.z.shape
    jj, ii = np.meshgrid(np.arange(2, ny - 2, 9), np.arange(2, nx - 2, 7), indexing="ij")
    X, Y = dem.georef.to_source(dem.x0 + ii * dem.dx, dem.y0 + jj * dem.dy)
    truth = _bilinear_source(raw, t, X, Y)
    good = np.isfinite(truth) & np.isfinite(dem.z[jj, ii])
    assert good.mean() > 0.6
    np.testing.assert_allclose(dem.z[jj, ii][good], truth[good], atol=1e-6)


def test_anisotropic_pixels_and_overrides(jacksboro, tmp_path):
    z = jacksboro["elevation"][:40, :50].astype(np.float32)
    path = write_geotiff(tmp_path / "aniso.tif", z, crs=CRS.from_epsg(32616),
                         transform=from_origin(700000.0, 4000000.0, 2.0, 3.0))
    dem = load_dem(path)
    assert (dem.dx, dem.dy) == (2.0, 3.0)
    assert dem.georef.to_source(dem.x0, dem.y0) == pytest.approx((700001.0, 4000000.0 - 118.5))
    over = load_dem(path, dx=5.0, x0=0.0)
    assert (over.dx, over.dy, over.x0, over.y0) == (5.0, 3.0, 0.0, dem.y0)  # dx alone
    # Cells still map to the same source positions under the overridden frame.
    np.testing.assert_allclose(over.georef.to_source(over.x0 + 5.0 * 7, over.y0 + 3.0 * 4),
                               dem.georef.to_source(dem.x0 + 2.0 * 7, dem.y0 + 3.0 * 4))


def test_no_crs_read_as_metres(tmp_path):
    z = np.arange(20, dtype=np.float32).reshape(4, 5)
    path = tmp_path / "nocrs.tif"
    with rasterio.open(path, "w", driver="GTiff", width=5, height=4, count=1, dtype="float32",
                       transform=from_origin(10.0, 20.0, 0.5, 0.5)) as dst:
        dst.write(z, 1)
    dem = load_dem(path)
    assert dem.georef.crs_wkt is None and "none" in dem.georef.source["crs"]
    assert dem.georef.to_source(dem.x0, dem.y0) == (10.25, 18.25)


def test_georef_json_round_trip(jacksboro_files):
    g = load_dem(jacksboro_files["wgs84"], reproject=True).georef
    back = Georef.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back == g
    X, Y = np.array([1.0e3, -2.5e4]), np.array([3.0, 7.0e3])
    np.testing.assert_allclose(g.to_source(*g.from_source(X, Y)), (X, Y))


@pytest.mark.parametrize("compress", ["lzw", "deflate", "zstd", "packbits", "lerc"])
def test_every_common_gdal_compression_reads_bit_exact(tmp_path, compress):
    z = np.random.default_rng(5).normal(500.0, 40.0, (50, 60)).astype(np.float32)
    path = write_geotiff(tmp_path / f"{compress}.tif", z, crs=CRS.from_epsg(32616),
                         transform=from_origin(700000.0, 4000000.0, 10.0, 10.0),
                         compress=compress, tiled=True, blockxsize=16, blockysize=16)
    dem = load_dem(path)
    assert np.array_equal(dem.z[::-1], z)  # row 0 = south in landsafe, north in the file
