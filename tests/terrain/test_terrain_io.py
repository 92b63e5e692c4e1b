"""Terrain I/O: DEM export/import (npy, GeoTIFF), meshes, preview PNG, CLI, albedo."""

import json

import numpy as np
import pytest
import tifffile
import trimesh

from landsafe.datasets.cli import main
from landsafe.terrain import (
    CraterSpec,
    LanderSpec,
    Rock,
    RockSpec,
    SafetyGrid,
    Terrain,
    TerrainSpec,
    ground_truth,
    tilted,
)
from landsafe.terrain.analytic import AnalyticTerrain
from landsafe.terrain.config import ConfigError
from landsafe.terrain.dem import DEMTerrain, dem_window, load_dem, save_dem
from landsafe.terrain.mesh import export_mesh, mesh_window

SMALL = TerrainSpec(rocks=RockSpec(field_size_m=40.0), craters=CraterSpec(count=20))


@pytest.mark.parametrize("suffix", [".npy", ".tif"])
def test_dem_round_trip_and_bilinear(tmp_path, suffix):
    plane = tilted(12.0, 70.0, z0=5.0)
    z = dem_window(plane, x0=-10.0, y0=20.0, dx=0.5, nx=41, ny=31)
    assert z.dtype == np.float32 and z.shape == (31, 41)
    # Row 0 is the south edge: the plane rises toward azimuth 70 (north-east-ish).
    assert z[-1, 0] > z[0, 0]
    path = save_dem(tmp_path / f"dem{suffix}", z, x0=-10.0, y0=20.0, dx=0.5)
    dem = load_dem(path)
    assert (dem.x0, dem.y0, dem.dx, dem.dy) == (-10.0, 20.0, 0.5, 0.5)
    np.testing.assert_array_equal(dem.z, z.astype(np.float64))
    # Bilinear interpolation of a plane is exact (up to float32 storage).
    rng = np.random.default_rng(1)
    x = rng.uniform(-10, 10, 500)
    y = rng.uniform(20, 35, 500)
    np.testing.assert_allclose(dem.height(x, y), plane.height(x, y), atol=2e-5)
    # An imported DEM is a terrain: ground truth sees the 12 deg slope.
    gt = ground_truth(dem, SafetyGrid(-6.0, 24.0, 2.0, 4, 3),
                      LanderSpec(max_slope_deg=10.0))
    assert gt.slope.all() and not gt.rock.any()
    np.testing.assert_allclose(gt.slope_deg, 12.0, atol=1e-3)


def test_geotiff_pixel_is_area_and_nodata(tmp_path):
    """A GeoTIFF written by another tool (tifffile, raw GeoKeys), PixelIsArea, no CRS."""
    z = np.arange(12, dtype=np.float32).reshape(3, 4)  # first row = north in the file
    z[0, 0] = -9999.0
    keys = (1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 32767)  # PixelIsArea
    tifffile.imwrite(tmp_path / "a.tif", z, extratags=[
        (33550, "d", 3, (2.0, 2.0, 0.0), True),
        (33922, "d", 6, (0, 0, 0, 100.0, 500.0, 0.0), True),
        (34735, "H", len(keys), keys, True),
        (42113, "s", 0, "-9999", True)])
    dem = load_dem(tmp_path / "a.tif")
    # Pixel centres: X = 100 + 1 + 2 i; north row centre Y = 499, south row Y = 495. The
    # local origin is the raster centre (X, Y) = (104, 497) of the file's own frame.
    assert (dem.x0, dem.y0, dem.dx, dem.dy) == (101.0 - 104.0, 495.0 - 497.0, 2.0, 2.0)
    assert dem.georef.to_source(dem.x0, dem.y0) == (101.0, 495.0)
    x, y = dem.georef.from_source(np.array([103.0, 101.0]), np.array([495.0, 499.0]))
    assert dem.height(x[:1], y[:1])[0] == pytest.approx(9.0)
    assert np.isnan(dem.height(x[1:], y[1:])[0])
    (tmp_path / "x.png").write_bytes(b"not a dem")
    with pytest.raises(ConfigError, match="x.png: not a raster"):
        DEMTerrain.from_file(tmp_path / "x.png")
    with pytest.raises(ConfigError, match="no such file"):
        load_dem(tmp_path / "missing.tif")


def test_legacy_pixel_is_point_geotiff(tmp_path):
    """A GeoTIFF as landsafe wrote them before rasterio (tifffile, PixelIsPoint tiepoint on the
    NW node, no CRS): nodes land on the file's coordinates, no half-pixel shift."""
    z = np.arange(12, dtype=np.float32).reshape(3, 4)  # first row = north
    keys = (1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 2, 3072, 0, 1, 32767)  # PixelIsPoint
    tifffile.imwrite(tmp_path / "p.tif", z, extratags=[
        (33550, "d", 3, (0.5, 0.5, 0.0), True),
        (33922, "d", 6, (0, 0, 0, -10.0, 21.0, 0.0), True),
        (34735, "H", len(keys), keys, True)])
    dem = load_dem(tmp_path / "p.tif")
    assert dem.georef.to_source(dem.x0, dem.y0) == (-10.0, 20.0)  # SW node
    assert (dem.dx, dem.dy) == (0.5, 0.5)
    np.testing.assert_array_equal(dem.z, z[::-1])


def test_dem_terrain_outside_and_errors():
    dem = DEMTerrain(np.array([[0.0, 1.0], [2.0, 3.0]]), x0=0, y0=0, dx=1)
    assert dem.height(np.array([0.5]), np.array([0.5]))[0] == pytest.approx(1.5)
    assert dem.height(np.array([5.0]), np.array([-3.0]))[0] == 1.0  # clamped to edge
    nan = DEMTerrain(dem.z, outside="nan")
    assert np.isnan(nan.height(np.array([5.0]), np.array([0.0]))[0])
    with pytest.raises(ConfigError, match="outside = 'wrap'"):
        DEMTerrain(dem.z, outside="wrap")
    with pytest.raises(ConfigError, match="2-D raster"):
        DEMTerrain(np.zeros(5))


def test_mesh_window_and_export(tmp_path):
    t = AnalyticTerrain(rocks=[Rock(x=2.0, y=2.0, diameter=2.0, height=1.0)])
    mesh = mesh_window(t, x0=0.0, y0=0.0, dx=0.25, nx=17, ny=13)
    assert len(mesh.vertices) == 17 * 13 and len(mesh.faces) == 2 * 16 * 12
    assert (mesh.face_normals[:, 2] > 0).all()  # counter-clockwise from above
    assert mesh.vertices[:, 2].max() == pytest.approx(1.0)  # the rock top at (2, 2)
    for ext in ("ply", "obj"):
        p = export_mesh(mesh, tmp_path / f"m.{ext}")
        back = trimesh.load(p, process=False, force="mesh")
        assert len(back.faces) == len(mesh.faces)
        np.testing.assert_allclose(np.sort(back.vertices[:, 2]),
                                   np.sort(mesh.vertices[:, 2]), atol=1e-6)
    with pytest.raises(ConfigError, match="unsupported mesh format"):
        export_mesh(mesh, tmp_path / "m.stl")


def test_albedo_bounded_deterministic_and_slowly_varying():
    t = Terrain(SMALL, seed=3)
    x = np.linspace(-3000, 3000, 301)
    a = t.albedo(x[None, :], x[:, None])
    assert a.min() >= 0.1 and a.max() <= 0.35 and a.std() > 0.01
    np.testing.assert_array_equal(a, Terrain(SMALL, seed=3).albedo(x[None, :], x[:, None]))
    step = np.abs(np.diff(t.albedo(np.linspace(0, 10, 11), np.zeros(11))))
    assert step.max() < 0.01  # over 1 m


def test_cli_preview_export_catalogue(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text("[rocks]\nfield_size_m = 40.0\n[craters]\ncount = 20\n")
    png = tmp_path / "p.png"
    assert main(["terrain", "preview", "--seed", "3", "--spec", str(spec), "--size", "60",
                 "--resolution", "64", "--cells", "8", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    tif = tmp_path / "d.tif"
    assert main(["terrain", "export", "--seed", "3", "--spec", str(spec), "--size", "20",
                 "--resolution", "21", "--out", str(tif)]) == 0
    dem = load_dem(tif)
    t = Terrain(TerrainSpec.from_toml(spec), seed=3)
    np.testing.assert_allclose(dem.z, t.height(np.arange(-10.0, 10.5)[None, :],
                                               np.arange(-10.0, 10.5)[:, None]), atol=1e-4)
    cj = tmp_path / "c.json"
    assert main(["terrain", "catalogue", "--seed", "3", "--spec", str(spec), "--out",
                 str(cj)]) == 0
    doc = json.loads(cj.read_text())
    assert doc["seed"] == 3 and len(doc["rocks"]) == len(t.catalogue.rocks)
    capsys.readouterr()
    spec.write_text("[rocks]\nabundance = 3\n")
    assert main(["terrain", "catalogue", "--spec", str(spec), "--out", str(cj)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["landsafe: error: rocks.abundance = 3.0: expected a number in [0.005, 0.5]"]
    assert main(["terrain", "export", "--out", str(tmp_path / "x.stl")]) == 2
