"""Shared pytest setup for every package's tests.

Tests are laid out by package (``tests/<package>/``), each folder with its own
``conftest.py`` for that stage's fixtures and plain helper modules
(``_<stage>_helpers.py``) for hand-built inputs. The helper folders are put on
``sys.path`` here so a helper can be imported by name from any folder (the
evaluation tests reuse the fusion helpers' analytic frames, for example).
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

# Tests must not depend on the developer's thread settings or a GPU.
os.environ.setdefault("LANDSAFE_VARIANT", "llvm_ad_rgb")

_HERE = Path(__file__).resolve().parent
for _folder in sorted(p for p in _HERE.iterdir() if p.is_dir() and not p.name.startswith(".")):
    if str(_folder) not in sys.path and any(_folder.glob("_*_helpers.py")):
        sys.path.insert(0, str(_folder))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# -- the real Jacksboro DEM (terrain, render and dataset tests) ----------------------

@pytest.fixture(scope="session")
def jacksboro():
    """The real Jacksboro fault DEM shipped with matplotlib (read at test time, never copied).

    ``elevation`` is int16 (344, 403), first row = NORTH: the file's ``ymin``
    (36.733) is the latitude of the first row's outer edge and ``ymax``
    (36.446) the last row's, ``(ymin - ymax) / dy = 344`` rows and
    ``(xmax - xmin) / dx = 403`` columns, so the bounds are pixel edges.
    """
    from matplotlib import cbook

    d = cbook.get_sample_data("jacksboro_fault_dem.npz")
    out = {k: d[k] for k in d.files}
    z = out["elevation"]
    assert z.shape == (344, 403) and z.dtype == np.int16
    np.testing.assert_allclose((out["ymin"] - out["ymax"]) / out["dy"], z.shape[0], atol=1e-6)
    np.testing.assert_allclose((out["xmax"] - out["xmin"]) / out["dx"], z.shape[1], atol=1e-6)
    out["north"], out["south"] = float(out["ymin"]), float(out["ymax"])
    return out


@pytest.fixture(scope="session")
def jacksboro_files(jacksboro, tmp_path_factory):
    """GeoTIFF variants of the Jacksboro DEM in a session tmp folder.

    ``wgs84``: EPSG:4326 int16, nodata -32768 in a 5 x 5 patch at rows 10-14,
    cols 20-24 (file rows, north first); ``utm``: warped to UTM 16N (EPSG:32616)
    at 75 m, float32, tiled, LZW; ``scaled``: int16 counts with scale 0.5 and
    offset -1000 in UTM 16N.
    """
    import rasterio
    from _terrain_helpers import write_geotiff  # on sys.path from above
    from rasterio.crs import CRS
    from rasterio.enums import Resampling
    from rasterio.transform import from_origin
    from rasterio.warp import calculate_default_transform, reproject

    root = tmp_path_factory.mktemp("jacksboro")
    z = jacksboro["elevation"].copy()
    z[10:15, 20:25] = -32768
    t_geo = from_origin(float(jacksboro["xmin"]), jacksboro["north"], float(jacksboro["dx"]),
                        float(jacksboro["dy"]))
    files = {"raw": z, "geo_transform": t_geo}
    files["wgs84"] = write_geotiff(root / "wgs84.tif", z, crs=CRS.from_epsg(4326),
                                   transform=t_geo, nodata=-32768)
    utm = CRS.from_epsg(32616)
    left, top = t_geo.c, t_geo.f
    right, bottom = left + z.shape[1] * t_geo.a, top + z.shape[0] * t_geo.e
    t_utm, w, h = calculate_default_transform(CRS.from_epsg(4326), utm, z.shape[1], z.shape[0],
                                              left, bottom, right, top, resolution=75.0)
    zu = np.full((h, w), np.nan, dtype=np.float32)
    reproject(z.astype(np.float32), zu, src_transform=t_geo, src_crs=CRS.from_epsg(4326),
              src_nodata=-32768, dst_transform=t_utm, dst_crs=utm, dst_nodata=np.nan,
              resampling=Resampling.bilinear)
    files["utm"] = write_geotiff(root / "utm.tif", zu, crs=utm, transform=t_utm, nodata=np.nan,
                                 tiled=True, blockxsize=128, blockysize=128, compress="lzw")
    counts = ((jacksboro["elevation"].astype(np.int32) + 1000) * 2).astype(np.int16)
    files["scaled"] = write_geotiff(root / "scaled.tif", counts, crs=utm,
                                    transform=from_origin(700000.0, 4070000.0, 90.0, 90.0),
                                    scales=(0.5,), offsets=(-1000.0,))
    with rasterio.open(files["utm"]) as src:
        assert src.compression.name == "lzw" and src.block_shapes[0] == (128, 128)
    return files
