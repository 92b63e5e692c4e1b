"""``landsafe terrain ...``: preview, export and catalogue a terrain (procedural or a DEM).

    landsafe terrain preview --seed 1 --out build/terrain.png
    landsafe terrain preview --seed 1 --size 300 --out build/rocks.png
    landsafe terrain export --seed 1 --size 500 --resolution 1001 --out build/dem.tif
    landsafe terrain export --seed 1 --size 200 --out build/site.ply
    landsafe terrain catalogue --seed 1 --out build/catalogue.json
    landsafe terrain preview --dem site.tif --out build/site.png          # a real DEM + detail
    landsafe terrain export --dem site.tif --no-detail --out build/copy.tif  # georeferenced
    landsafe terrain sample-dem --out build/jacksboro.tif    # a real DEM to try (EPSG:4326)

A DEM (``--dem``, any GDAL raster) is read in its own CRS; a geographic one
(degrees) needs ``--reproject`` (a local metric projection on its own datum).
Its window is ``--dem-centre X Y`` (the DEM's CRS) and ``--dem-size`` (m); the
terrain frame's origin is the window centre. Sub-resolution detail (fractal
detail, small craters, rocks, albedo; ``--detail SPEC.toml``, seeded by
``--seed``) is on unless ``--no-detail``. Without ``--center``/``--size``/
``--resolution`` a DEM is previewed and exported on its own nodes.
"""

from __future__ import annotations

import argparse
import json

from landsafe.terrain.argtypes import non_negative_int
from landsafe.terrain.config import ConfigError

__all__ = ["register", "add_terrain_args", "terrain_from_args"]


#: Most height samples per side of a preview drawn on a DEM's own nodes.
_PREVIEW_MAX = 2048


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 2:
        raise argparse.ArgumentTypeError(f"{text}: expected an integer >= 2")
    return v


def _positive_float(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text}: expected a number > 0")
    return v


def add_terrain_args(p: argparse.ArgumentParser) -> None:
    """``--seed``, ``--spec`` and the DEM options (``--dem`` ...) of :func:`terrain_from_args`."""
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="terrain seed (procedural terrain, or a DEM's detail; default 0)")
    p.add_argument("--spec", default=None, help="terrain spec TOML (default: built-in)")
    g = p.add_argument_group("real terrain (DEM)")
    g.add_argument("--dem", default=None, metavar="PATH",
                   help="a DEM raster (GeoTIFF or any GDAL raster) instead of a procedural terrain")
    g.add_argument("--reproject", action="store_true",
                   help="reproject a geographic (degree) DEM to a local metric projection")
    g.add_argument("--dem-centre", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="window centre in the DEM's CRS (lon lat if geographic; default: "
                   "the raster's centre)")
    g.add_argument("--dem-size", type=_positive_float, default=None, metavar="M",
                   help="window side in metres (default: the whole raster)")
    g.add_argument("--band", type=_band, default=1, help="raster band of the heights (default 1)")
    g.add_argument("--detail", default=None, metavar="TOML",
                   help="sub-resolution detail spec (landsafe.terrain.DEMDetailSpec; "
                   "default: built-in)")
    g.add_argument("--no-detail", action="store_true",
                   help="the DEM as it is: no fractal detail, craters, rocks or albedo map")


def _band(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text}: expected a band number >= 1")
    return v


def terrain_from_args(args, *, body: str | None = None):
    """The terrain ``args`` name: a DEM (``--dem``, with detail) or a procedural one.

    ``body`` (a :mod:`~landsafe.terrain.bodies` preset name) puts its terrain
    defaults (rock abundance) under the spec's or detail's own keys.
    """
    from landsafe.terrain.bodies import body as body_preset
    from landsafe.terrain.bodies import merge_defaults
    from landsafe.terrain.config import load_toml

    defaults = body_preset(body).terrain_defaults() if body else {}
    if getattr(args, "dem", None) is None:
        dem_only = [f for f in ("reproject", "dem_centre", "dem_size", "detail", "no_detail")
                    if getattr(args, f, None)]
        if dem_only:
            raise ConfigError(f"--{dem_only[0].replace('_', '-')} needs --dem PATH")
        from landsafe.terrain.spec import TerrainSpec
        from landsafe.terrain.terrain import Terrain

        spec = load_toml(args.spec) if args.spec else {}
        return Terrain(TerrainSpec.from_mapping(merge_defaults(defaults, spec)), seed=args.seed)
    if args.spec is not None:
        raise ConfigError("--spec is a procedural terrain spec; with --dem use --detail TOML")
    from landsafe.terrain.dem import load_dem
    from landsafe.terrain.dem_detail import DEMDetailSpec

    dem = load_dem(args.dem, reproject=args.reproject,
                   centre=tuple(args.dem_centre) if args.dem_centre else None,
                   size_m=args.dem_size, band=args.band)
    if args.no_detail:
        return dem
    detail = load_toml(args.detail) if args.detail else {}
    return dem.with_detail(DEMDetailSpec.from_mapping(merge_defaults(defaults, detail)),
                           seed=args.seed)


def _common(p: argparse.ArgumentParser, *, size: float, resolution: int) -> None:
    add_terrain_args(p)
    p.add_argument("--center", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="window centre in metres, terrain frame (default 0 0)")
    p.add_argument("--size", type=_positive_float, default=None,
                   help=f"window side in metres (default {size:g}; a DEM: its extent)")
    p.add_argument("--resolution", type=_positive_int, default=None,
                   help=f"samples per side (default {resolution}; a DEM: its own nodes)")
    p.add_argument("--ignore-resources", action="store_true",
                   help="start even if the estimated memory or disk of the window exceeds "
                   "what this machine has")
    p.set_defaults(default_size=size, default_resolution=resolution)


def _window(args, terrain) -> dict:
    """``center, size_m, resolution`` (and the DEM's own node grid when nothing is given)."""
    dem_grid = getattr(terrain, "z", None) is not None and args.center is None \
        and args.size is None and args.resolution is None
    if dem_grid:
        x0, x1, y0, y1 = terrain.extent
        ny, nx = terrain.shape
        return {"x0": x0, "y0": y0, "dx": terrain.dx, "dy": terrain.dy, "nx": nx, "ny": ny}
    if getattr(terrain, "z", None) is not None:
        x0, x1, y0, y1 = terrain.extent
        size = args.size or min(x1 - x0, y1 - y0)
        centre = args.center or (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        n = args.resolution or args.default_resolution
    else:
        size = args.size or args.default_size
        centre = args.center or (0.0, 0.0)
        n = args.resolution or args.default_resolution
    d = size / (n - 1)
    return {"x0": centre[0] - 0.5 * size, "y0": centre[1] - 0.5 * size, "dx": d, "dy": d,
            "nx": n, "ny": n}


def _terrain(args):
    return terrain_from_args(args)


def _check_window(args, w: dict, kind: str, out: str) -> None:
    """Refuse a window whose sampling needs more memory or disk than the machine has."""
    from landsafe.terrain.resources import Need, check, window_estimate

    nx, ny = w["nx"], w["ny"]
    if kind == "png":  # a preview is drawn on at most _PREVIEW_MAX samples per side
        nx = ny = min(max(nx, ny), _PREVIEW_MAX)
    memory, disk = window_estimate(nx, ny, kind)
    what = (f"--resolution {args.resolution}" if args.resolution else
            f"the window of {w['nx']} x {w['ny']} nodes")
    check(Need(what=f"{what}: a {nx} x {ny} grid", memory=memory, disk=disk, out=out,
               unit="for the grid"), ignore=args.ignore_resources)


def _with_status(msg: str):
    from rich.console import Console

    return Console(stderr=True).status(msg)


def _cmd_preview(args) -> int:
    from landsafe.terrain.lander import LanderSpec
    from landsafe.terrain.preview import write_preview

    if not str(args.out).lower().endswith(".png"):
        raise ConfigError(f"--out {args.out}: expected a .png path")
    lander = LanderSpec(footprint_diameter_m=args.footprint)
    with _with_status("building terrain") as status:
        terrain = _terrain(args)
        w = _window(args, terrain)
        _check_window(args, w, "png", args.out)
        size = min((w["nx"] - 1) * w["dx"], (w["ny"] - 1) * w["dy"])
        centre = (w["x0"] + 0.5 * (w["nx"] - 1) * w["dx"], w["y0"] + 0.5 * (w["ny"] - 1) * w["dy"])
        write_preview(terrain, args.out, center=centre, size_m=size,
                      resolution=min(max(w["nx"], w["ny"]), _PREVIEW_MAX), cells=args.cells,
                      lander=lander,
                      progress=lambda m: status.update(f"preview: {m}"))
    print(f"wrote {args.out}")
    return 0


def _cmd_export(args) -> int:
    from landsafe.terrain.dem import dem_window, save_dem
    from landsafe.terrain.mesh import export_mesh, mesh_window

    out = str(args.out)
    suffix = out.lower().rsplit(".", 1)[-1] if "." in out else ""
    if suffix not in ("ply", "obj", "npy", "tif", "tiff"):
        raise ConfigError(f"--out {out}: expected a .ply, .obj, .npy, .tif or .tiff path")
    with _with_status("building terrain") as status:
        terrain = _terrain(args)
        w = _window(args, terrain)
        _check_window(args, w, "tif" if suffix == "tiff" else suffix, out)
        status.update(f"sampling {w['nx']} x {w['ny']}")
        if suffix in ("ply", "obj"):
            if w["dx"] != w["dy"]:
                raise ConfigError(f"--out {out}: a mesh needs square cells; this DEM's are "
                                  f"{w['dx']:g} x {w['dy']:g} m: give --size and --resolution")
            export_mesh(mesh_window(terrain, x0=w["x0"], y0=w["y0"], dx=w["dx"], nx=w["nx"],
                                    ny=w["ny"]), out)
        else:
            z = dem_window(terrain, **w)
            save_dem(out, z, x0=w["x0"], y0=w["y0"], dx=w["dx"], dy=w["dy"],
                     georef=getattr(terrain, "georef", None))
    print(f"wrote {out}")
    return 0


def _cmd_catalogue(args) -> int:
    from landsafe.terrain.fileio import atomic_write_text

    terrain = _terrain(args)
    cat = terrain.catalogue
    spec = terrain.spec.to_dict() if hasattr(terrain, "spec") else terrain.to_dict()
    doc = {"seed": args.seed, "spec": spec, **cat.to_dict()}
    atomic_write_text(args.out, json.dumps(doc))
    print(f"wrote {args.out} ({len(cat.craters)} craters, {len(cat.rocks)} rocks, "
          f"{len(cat.hills)} hills, {len(cat.ridges)} ridges)")
    return 0


def _cmd_sample_dem(args) -> int:
    """Write matplotlib's bundled Jacksboro fault DEM as a GeoTIFF (no network)."""
    import numpy as np
    import rasterio
    from matplotlib import cbook
    from rasterio.crs import CRS
    from rasterio.transform import from_origin

    from landsafe.terrain.fileio import atomic_path

    out = str(args.out)
    if not out.lower().endswith((".tif", ".tiff")):
        raise ConfigError(f"--out {out}: expected a .tif or .tiff path")
    d = cbook.get_sample_data("jacksboro_fault_dem.npz")
    z = np.asarray(d["elevation"], dtype=np.int16)
    # the npz's ymin (36.733) is the latitude of its first row's north edge: north-up as is
    transform = from_origin(float(d["xmin"]), float(d["ymin"]), float(d["dx"]), float(d["dy"]))
    with atomic_path(out) as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", width=z.shape[1], height=z.shape[0],
                           count=1, dtype="int16", crs=CRS.from_epsg(4326), transform=transform,
                           nodata=-32768, compress="lzw") as dst:
            dst.write(z, 1)
            dst.update_tags(SOURCE="matplotlib sample data jacksboro_fault_dem.npz "
                            "(USGS 3 arc-second DEM, Jacksboro fault, Tennessee)")
    print(f"wrote {out} (EPSG:4326, 3 arc-seconds, {z.shape[0]} x {z.shape[1]}; "
          "use --reproject)")
    return 0


def register(sub) -> None:
    """Add ``landsafe terrain {preview,export,catalogue}``."""
    p = sub.add_parser("terrain", help="procedural terrains: preview, export, catalogue",
                       description=__doc__.splitlines()[0])
    tsub = p.add_subparsers(dest="terrain_command", metavar="ACTION",
                            parser_class=type(p))
    tsub.required = True

    pv = tsub.add_parser("preview", help="hillshade PNG with hazards and unsafe cells",
                         description="Write a hillshade PNG of a terrain window with craters, "
                         "rocks and ground-truth unsafe cells drawn over it.")
    _common(pv, size=6000.0, resolution=512)
    pv.add_argument("--cells", type=_positive_int, default=64,
                    help="safety cells per side (default 64)")
    pv.add_argument("--footprint", type=_positive_float, default=4.0,
                    help="lander footprint diameter in metres (default 4)")
    pv.add_argument("--out", required=True, help="output .png")
    pv.set_defaults(func=_cmd_preview)

    ex = tsub.add_parser("export", help="mesh (.ply/.obj) or DEM (.npy/.tif) of a window",
                         description="Export a square window of a terrain as a triangle mesh "
                         "(.ply, .obj) or a DEM raster (.npy + .json sidecar, GeoTIFF .tif).")
    _common(ex, size=500.0, resolution=501)
    ex.add_argument("--out", required=True, help="output path; format from the suffix")
    ex.set_defaults(func=_cmd_export)

    ca = tsub.add_parser("catalogue", help="hazard catalogue as JSON",
                         description="Write the terrain's hazard catalogue (craters, rocks, "
                         "hills, ridges) and its spec as JSON.")
    add_terrain_args(ca)
    ca.add_argument("--out", required=True, help="output .json")
    ca.set_defaults(func=_cmd_catalogue)

    sd = tsub.add_parser("sample-dem", help="write a real DEM to try the DEM commands on",
                         description="Write matplotlib's bundled Jacksboro fault DEM (USGS, 3 "
                         "arc-seconds, about 75 x 92 m pixels, EPSG:4326, int16) as a GeoTIFF: "
                         "a real site to try --dem on, without a download.")
    sd.add_argument("--out", required=True, help="output .tif")
    sd.set_defaults(func=_cmd_sample_dem)
