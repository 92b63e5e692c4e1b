"""A real DEM end to end (issue 13): the Jacksboro fault DEM from matplotlib, written as a
GIS would (``jacksboro_files`` in tests/conftest.py), through the CLI, the renderer, the
labels, the onboard detectors and a dataset build.

Truth is independent of the code under test: the GeoTIFF's own values and CRS read with
rasterio, rocks planted at known places, the catalogue's rocks projected with the true pose.
"""

import json

import numpy as np
import pytest
import rasterio
from _datasets_helpers import tiny_model

from landsafe.datasets.cli import main
from landsafe.datasets.evaluation.truth_scores import score_rocks
from landsafe.datasets.reader import open_dataset, open_sample
from landsafe.fusion import detect_rocks
from landsafe.fusion.camera_features import sun_azimuth_in_image
from landsafe.render import SensorRig, Sun, frame_grid, render_view
from landsafe.terrain import LanderSpec, Rock, ground_truth, load_dem

SMALL = ["--camera-size", "64", "--vertex-budget", "60000", "--cells", "16"]


def _one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("landsafe: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def test_geographic_dem_needs_reproject_on_every_command(jacksboro_files, tmp_path, capsys):
    wgs = str(jacksboro_files["wgs84"])
    for cmd in (["terrain", "preview", "--dem", wgs, "--out", str(tmp_path / "p.png")],
                ["terrain", "export", "--dem", wgs, "--out", str(tmp_path / "e.tif")],
                ["render", "frame", "--dem", wgs, "--altitude", "300", *SMALL,
                 "--out", str(tmp_path / "f")]):
        capsys.readouterr()
        assert main(cmd) == 2
        line = _one_error_line(capsys)
        assert "geographic" in line and "--reproject" in line and "wgs84.tif" in line
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "f").exists()
    out = tmp_path / "w.png"
    assert main(["terrain", "preview", "--dem", wgs, "--reproject", "--dem-size", "1500",
                 "--resolution", "96", "--cells", "8", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000


def test_cli_export_of_a_utm_lzw_dem_is_bit_exact_with_its_crs(jacksboro_files, tmp_path):
    src_path = jacksboro_files["utm"]
    out = tmp_path / "copy.tif"
    assert main(["terrain", "export", "--dem", str(src_path), "--no-detail",
                 "--out", str(out)]) == 0
    with rasterio.open(src_path) as a, rasterio.open(out) as b:
        assert b.crs == a.crs
        assert b.transform.almost_equals(a.transform, precision=1e-6)
        za, zb = a.read(1), b.read(1)
    assert np.array_equal(za, zb, equal_nan=True)
    # detail on (the default) changes heights below the DEM's resolution, not the map link
    out2 = tmp_path / "detail.tif"
    assert main(["terrain", "export", "--dem", str(src_path), "--out", str(out2)]) == 0
    with rasterio.open(out2) as c:
        assert c.crs == a.crs
        zc = c.read(1)
    ok = np.isfinite(za) & np.isfinite(zc)
    assert not np.array_equal(za[ok], zc[ok])
    assert np.nanmedian(np.abs(zc[ok] - za[ok])) < 5.0  # metres, on 840 m of relief


@pytest.fixture(scope="module")
def utm_frame(jacksboro_files, tmp_path_factory):
    out = tmp_path_factory.mktemp("dem-frame") / "f300"
    assert main(["render", "frame", "--dem", str(jacksboro_files["utm"]), "--altitude", "300",
                 *SMALL, "--out", str(out)]) == 0
    return out


def test_a_frame_rendered_over_the_dem_is_assessed(utm_frame, tmp_path, capsys):
    capsys.readouterr()
    assert main(["assess", str(utm_frame), "--model", str(tiny_model(tmp_path / "m.json"))]) == 0
    out = capsys.readouterr().out
    assert "tier 3, sensors radar, camera, lidar, grid 16x16" in out


def test_the_dem_frame_is_georeferenced(utm_frame, jacksboro_files):
    s = open_sample(utm_frame)
    record = s.meta["terrain_model"]
    assert record["kind"] == "dem"
    geo = record["georef"]
    with rasterio.open(jacksboro_files["utm"]) as src:
        assert rasterio.crs.CRS.from_wkt(geo["crs_wkt"]) == src.crs
        # the local origin is the window centre: the raster's centre node in UTM
        cx = src.transform.c + src.transform.a * src.width / 2
        cy = src.transform.f + src.transform.e * src.height / 2
        assert abs(geo["origin"][0] - cx) <= 0.5 * src.transform.a + 1e-6
        assert abs(geo["origin"][1] - cy) <= 0.5 * abs(src.transform.e) + 1e-6
        # a labelled cell put on the map: local (x, y) -> UTM by local_to_source
        grid = s.grid
        m = np.asarray(geo["local_to_source"])
        x, y = grid.x0 + grid.cell / 2, grid.y0 + grid.cell / 2
        X, Y, _ = m @ np.array([x, y, 1.0])
        row, col = src.index(X, Y)
        assert 0 <= row < src.height and 0 <= col < src.width
    labels = s.labels
    assert labels.safe.shape == (16, 16)
    assert labels.slope.any()  # the Appalachian relief is steep


def test_a_rock_planted_on_the_dem_is_labelled_and_detected_at_tier_3(jacksboro_files):
    dem = load_dem(jacksboro_files["utm"], size_m=1500.0)
    # the flattest node near the centre (rocks are found by their shadows on gentle ground)
    gy, gx = np.gradient(dem.z, dem.dy, dem.dx)
    slope = np.hypot(gx, gy)
    ny, nx = dem.shape
    j, i = np.unravel_index(np.nanargmin(slope[ny // 4:3 * ny // 4, nx // 4:3 * nx // 4]),
                            (ny // 2, nx // 2))
    x0, y0 = dem.x0 + (i + nx // 4) * dem.dx, dem.y0 + (j + ny // 4) * dem.dy
    planted = [Rock(x=x0 - 4.0, y=y0 + 3.0, diameter=1.2, height=0.7),
               Rock(x=x0 + 4.0, y=y0 - 2.0, diameter=1.0, height=0.6),
               Rock(x=x0 + 1.0, y=y0 + 5.0, diameter=1.1, height=0.65)]
    terrain = dem.with_catalogue(extra_rocks=planted)  # bare DEM + three rocks, nothing else
    assert len(terrain.catalogue.rocks) == 3
    gz = float(terrain.ground_height(np.array(x0), np.array(y0)))
    rig = SensorRig().replace(camera={"shape": (256, 256)})
    sun = Sun(30.0, 250.0)
    obs = render_view(terrain, ([x0, y0, gz + 100.0], [x0, y0, gz]), sun, rig=rig, seed=1)
    assert obs.meta["tier"] == 3
    # the labels: the rocks' cells are unsafe by rock, the other cells are not
    grid = frame_grid(obs.meta, 16)
    gt = ground_truth(terrain, grid, LanderSpec())
    cj, ci = grid.cell_of(np.array([r.x for r in planted]), np.array([r.y for r in planted]))
    assert gt.rock[cj, ci].all()
    # a cell (one landing position at its centre here) is unsafe by rock where a planted
    # rock reaches into the footprint disc; its outline is within +-15 % of D/2
    assert gt.params["positions_per_axis"] == 1
    xc = grid.x0 + grid.cell * (np.arange(grid.nx) + 0.5)
    yc = grid.y0 + grid.cell * (np.arange(grid.ny) + 0.5)
    d = np.min([np.hypot(xc[None, :] - r.x, yc[:, None] - r.y) - r.diameter / 2
                for r in planted], axis=0)
    reach = LanderSpec().footprint_diameter_m / 2
    assert gt.rock[d < reach - 0.15 * 0.6].all()
    assert not gt.rock[d > reach + 0.15 * 0.6].any()
    # the detector: shadows in the camera image, scored against the catalogue
    meta = obs.meta
    cam = meta["sensors"]["camera"]
    pose = np.asarray(meta["nav_pose"])
    az = sun_azimuth_in_image(meta["sun"]["direction"], pose)
    gsd = float(meta["altitude"]) * 2 * np.tan(np.radians(cam["fov_deg"]) / 2) / cam["shape"][1]
    found = detect_rocks(obs.camera, az, np.radians(sun.elevation_deg), gsd)
    score = score_rocks(found, terrain.catalogue.rocks, pose=obs.truth["pose"],
                        shape=tuple(cam["shape"]), fov_deg=cam["fov_deg"], min_diameter_px=4.0)
    assert sum(score["n_by_bin"]) == 3  # all three in view and large enough to count
    assert score["recall"] >= 2 / 3, score
    # heights from shadow lengths assume level ground; this spot is the flattest near the
    # centre, not level (the flat-terrain render test holds them to 15 %)
    assert score["height_error_median"] < 0.4, score


DEM_RECIPE = """
name = "jacksboro-tiny"
seed = 3
[splits]
train = 1
val = 0
test = 1
[terrain]
dem = "{dem}"
dem_size_m = 3000.0
dem_centre = [[{cx}, {cy}], [{cx2}, {cy}]]
[terrain.spec.rocks]
abundance = 0.05
[terrain.vary]
"craters.density_per_km2" = [200.0, 800.0]
[descent]
altitudes_m = [2500.0, 400.0]
target_radius_m = 50.0
[rig.camera]
shape = [64, 64]
[grid]
cells = 8
"""


def test_a_dataset_built_over_the_dem(jacksboro_files, tmp_path, capsys):
    with rasterio.open(jacksboro_files["utm"]) as src:
        cx = src.transform.c + src.transform.a * src.width / 2
        cy = src.transform.f + src.transform.e * src.height / 2
        crs = src.crs
    recipe = tmp_path / "r" / "jacksboro.toml"
    recipe.parent.mkdir()
    (tmp_path / "r" / "site.tif").write_bytes(jacksboro_files["utm"].read_bytes())
    # a relative path is relative to the recipe file
    recipe.write_text(DEM_RECIPE.format(dem="site.tif", cx=cx, cy=cy, cx2=cx + 4000.0))
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(recipe), "--out", str(out), "--workers", "1"]) == 0
    capsys.readouterr()
    assert main(["dataset", "check", str(out)]) == 0
    ds = open_dataset(out)
    assert len(ds) == 4
    origins = {}
    for s in ds:
        rec = s.meta["terrain_model"]
        assert rec["kind"] == "dem"
        assert rasterio.crs.CRS.from_wkt(rec["georef"]["crs_wkt"]) == crs
        origins[s.terrain] = tuple(rec["georef"]["origin"])
        assert 200.0 <= rec["detail"]["craters"]["density_per_km2"] <= 800.0
    # two terrains, two windows (one per dem_centre), 4 km apart on the map
    (a, b) = sorted(origins.values())
    assert b[0] - a[0] == pytest.approx(4000.0, abs=75.0) and a[1] == pytest.approx(b[1])
    card = (out / "README.md").read_text()
    assert "site.tif" in card and "UTM zone 16N" in card
    cat = json.loads(next((out / "terrains").glob("*/catalogue.json")).read_text())
    assert cat["rocks"] and cat["craters"]  # the detail's hazards are in the catalogue
    # trained and evaluated like any dataset; metrics.json (and the report) name the source
    model, res = tmp_path / "m.json", tmp_path / "res"
    assert main(["train", str(out), "--out", str(model), "--quiet"]) == 0
    assert main(["evaluate", str(out), "--model", str(model), "--out", str(res), "--no-faults",
                 "--bootstrap", "20", "--quiet"]) == 0
    metrics = json.loads((res / "metrics.json").read_text())
    src = metrics["dataset"]["terrain"]
    assert src["kind"] == "dem" and src["dem"].endswith("site.tif")
    assert "UTM zone 16N" in src["crs"] and len(src["sha256"]) == 64
    assert main(["report", str(res)]) == 0
    report = (res / "report.md").read_text()
    assert "site.tif" in report and "UTM zone 16N" in report


def test_sample_dem_writes_the_jacksboro_dem_as_published(jacksboro, tmp_path):
    out = tmp_path / "jacksboro.tif"
    assert main(["terrain", "sample-dem", "--out", str(out)]) == 0
    with rasterio.open(out) as src:
        assert src.crs == rasterio.crs.CRS.from_epsg(4326)
        assert np.array_equal(src.read(1), jacksboro["elevation"])
        # first row = north edge at the npz's ymin, pixel edges on the npz's bounds
        assert src.bounds.top == pytest.approx(jacksboro["north"])
        assert src.bounds.bottom == pytest.approx(jacksboro["south"])
        assert src.bounds.left == pytest.approx(float(jacksboro["xmin"]))
        assert src.bounds.right == pytest.approx(float(jacksboro["xmax"]))


def test_recipe_dem_keys_and_the_canonical_text(jacksboro_files, tmp_path):
    from landsafe.datasets.recipe import load_recipe, recipe_from_mapping
    from landsafe.terrain.config import ConfigError

    # recipes without a DEM write no dem keys (their hash is what it was before DEMs)
    assert "dem" not in load_recipe("small").to_toml()
    r = recipe_from_mapping({"terrain": {"dem": str(jacksboro_files["utm"]),
                                         "dem_centre": [[1.0, 2.0], [3.0, 4.0]]}},
                            check_deep=False)
    assert r.terrain.dem_window(3)["centre"] == (3.0, 4.0)
    assert 'dem = "' in r.to_toml()
    for bad, word in (({"dem_size_m": 100.0}, "terrain.dem is empty"),
                      ({"dem": "x.tif", "dem_centre": [1.0]}, "dem_centre"),
                      ({"dem": "x.tif", "dem_band": 0}, "dem_band")):
        with pytest.raises(ConfigError, match=word):
            recipe_from_mapping({"terrain": bad}, check_deep=False)
    # a window outside the raster fails on load, before any rendering
    p = tmp_path / "r.toml"
    p.write_text(f'[terrain]\ndem = "{jacksboro_files["utm"]}"\ndem_centre = [0.0, 0.0]\n'
                 'dem_size_m = 1000.0\n')
    with pytest.raises(ConfigError, match=r"r\.toml.*terrain\.dem"):
        load_recipe(p)
