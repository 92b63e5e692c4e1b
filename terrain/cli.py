"""``landsafe terrain ...``: preview, export and catalogue a procedural terrain.

    landsafe terrain preview --seed 1 --out build/terrain.png
    landsafe terrain preview --seed 1 --size 300 --out build/rocks.png
    landsafe terrain export --seed 1 --size 500 --resolution 1001 --out build/dem.tif
    landsafe terrain export --seed 1 --size 200 --out build/site.ply
    landsafe terrain catalogue --seed 1 --out build/catalogue.json
"""

from __future__ import annotations

import argparse
import json

from landsafe.terrain.argtypes import non_negative_int
from landsafe.terrain.config import ConfigError

__all__ = ["register"]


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


def _common(p: argparse.ArgumentParser, *, size: float, resolution: int) -> None:
    p.add_argument("--seed", type=non_negative_int, default=0, help="terrain seed (default 0)")
    p.add_argument("--spec", default=None, help="terrain spec TOML (default: built-in)")
    p.add_argument("--center", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="window centre in metres (default 0 0)")
    p.add_argument("--size", type=_positive_float, default=size,
                   help=f"window side in metres (default {size:g})")
    p.add_argument("--resolution", type=_positive_int, default=resolution,
                   help=f"samples per side (default {resolution})")


def _terrain(args):
    from landsafe.terrain.spec import load_spec
    from landsafe.terrain.terrain import Terrain

    return Terrain(load_spec(args.spec), seed=args.seed)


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
        write_preview(terrain, args.out, center=tuple(args.center), size_m=args.size,
                resolution=args.resolution, cells=args.cells, lander=lander,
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
    n = args.resolution
    dx = args.size / (n - 1)
    x0 = args.center[0] - 0.5 * args.size
    y0 = args.center[1] - 0.5 * args.size
    with _with_status("building terrain") as status:
        terrain = _terrain(args)
        status.update(f"sampling {n} x {n}")
        if suffix in ("ply", "obj"):
            export_mesh(mesh_window(terrain, x0=x0, y0=y0, dx=dx, nx=n, ny=n), out)
        else:
            save_dem(out, dem_window(terrain, x0=x0, y0=y0, dx=dx, nx=n, ny=n), x0=x0, y0=y0,
                     dx=dx)
    print(f"wrote {out}")
    return 0


def _cmd_catalogue(args) -> int:
    from landsafe.terrain.fileio import atomic_write_text

    terrain = _terrain(args)
    cat = terrain.catalogue
    doc = {"seed": args.seed, "spec": terrain.spec.to_dict(), **cat.to_dict()}
    atomic_write_text(args.out, json.dumps(doc))
    print(f"wrote {args.out} ({len(cat.craters)} craters, {len(cat.rocks)} rocks, "
          f"{len(cat.hills)} hills, {len(cat.ridges)} ridges)")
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
    ca.add_argument("--seed", type=non_negative_int, default=0, help="terrain seed (default 0)")
    ca.add_argument("--spec", default=None, help="terrain spec TOML (default: built-in)")
    ca.add_argument("--out", required=True, help="output .json")
    ca.set_defaults(func=_cmd_catalogue)
