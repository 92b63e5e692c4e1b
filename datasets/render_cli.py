"""``landsafe render ...``: render one descent frame of a terrain (procedural or a DEM) as a sample.

    landsafe render frame --seed 1 --altitude 3000 --out build/frame-3km
    landsafe render frame --dem site.tif --altitude 300 --out build/site-300
    landsafe render frame --seed 1 --altitude 500 --sun-elevation 20 --out build/f500
    landsafe render frame --body moon --altitude 400 --sun-elevation 8 --out build/moon-400
    landsafe assess build/f500 --model build/models/small.json

The folder is a dataset sample (:func:`landsafe.datasets.renderer.render_sample`,
written by :func:`landsafe.datasets.writer.write_sample`): the sensor EXRs,
truth and label EXRs (``labels.exr``, ``labels_terrain.exr``), the camera's
16-bit ``camera.png`` (counts), ``meta.json`` with the layer schema,
``SHA256SUMS``, plus 8-bit PNG previews (``lidar.png``, ``radar.png`` of the
active sensors and ``preview.png``). ``landsafe assess`` and
``landsafe.datasets.reader.open_sample`` read it. The command lives on the
datasets floor because a sample is a datasets-floor thing; the renderer it
drives is :mod:`landsafe.render`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
from landsafe.terrain.argtypes import non_negative_int, positive_int
from landsafe.terrain.bodies import BODIES, DEFAULT_BODY
from landsafe.terrain.cli import add_terrain_args, terrain_from_args

__all__ = ["register"]


def _altitude(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.5 <= v <= 1e5:
        raise argparse.ArgumentTypeError(f"{text}: expected an altitude in [0.5, 100000] m")
    return v


def _terrain(args):
    """The terrain ``render frame`` renders: ``--dem`` (with its detail) or ``--spec`` (or the
    defaults), at ``--seed``, the ``--body``'s rock abundance under the spec's own keys."""
    return terrain_from_args(args, body=args.body)


def _rig(args):
    """``--rig`` (or Table 1) with the ``--body``'s photometry under its keys and
    ``--camera-size``."""
    from landsafe.render.sensors import SensorRig
    from landsafe.terrain.bodies import body, merge_defaults
    from landsafe.terrain.config import load_toml

    mapping = load_toml(args.rig) if args.rig else {}
    rig = SensorRig.from_mapping(merge_defaults(body(args.body).rig_defaults(), mapping))
    if args.camera_size:
        rig = rig.replace(camera={"shape": (args.camera_size, args.camera_size)})
    return rig


def _check_resources(args, rig, cells: int, out: Path) -> None:
    """Refuse a frame whose render needs more memory or disk than the machine has."""
    from landsafe.datasets.resources import frame_estimate
    from landsafe.terrain.resources import Need, check

    est = frame_estimate(rig, rig.active(args.altitude), cells=cells,
                         vertex_budget=args.vertex_budget, z_depth=args.z_depth)
    what = (f"--camera-size {args.camera_size}" if args.camera_size and est.largest.startswith(
        "camera.") else f"render frame ({est.largest})")
    check(Need(what=what, memory=est.memory, disk=est.disk + (1 << 20), out=out.parent,
               unit="for the frame"), ignore=args.ignore_resources)


def _cmd_frame(args) -> int:
    import numpy as np
    from rich.console import Console

    from landsafe.datasets.recipe import GridRecipe
    from landsafe.datasets.renderer import render_sample
    from landsafe.datasets.writer import check_sample_target, write_sample
    from landsafe.render.descent import Descent
    from landsafe.render.geometry import Sun
    from landsafe.render.io import preview_pngs
    from landsafe.terrain.bodies import body
    from landsafe.terrain.config import ConfigError
    from landsafe.terrain.lander import LanderSpec

    console = Console(stderr=True)
    cells = GridRecipe(cells=args.cells).cells  # the recipes' bounds on a grid
    elevation = args.sun_elevation
    if elevation is None:  # the middle of the body's landing range (Mars 30, Moon 10 deg)
        elevation = sum(body(args.body).sun_elevation_deg) / 2.0
    try:
        sun = Sun(elevation, args.sun_azimuth)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    rig = _rig(args)
    out = Path(args.out)
    check_sample_target(out)  # before the work, not after it
    _check_resources(args, rig, cells, out)
    with console.status("building terrain"):
        terrain = _terrain(args)
        tx, ty = args.target
        gz = float(np.asarray(terrain.height(np.array([tx]), np.array([ty])))[0])
        if not np.isfinite(gz):
            raise ConfigError(f"--target {tx:g} {ty:g}: the terrain has no height there "
                              "(outside the DEM or on no-data)")
    descent = Descent(frame_altitudes=[args.altitude], seed=args.seed, ground_z=gz, rig=rig,
                      start_altitude=max(10000.0, args.altitude), body=args.body,
                      target=(tx, ty))
    frame = descent.frames[0]
    name = f"dem-{Path(args.dem).stem}-seed-{args.seed}" if args.dem else f"seed-{args.seed}"
    identity = {"sample": out.name, "split": None, "terrain": name,
                "descent": 0, "frame": 0, "recipe": None, "recipe_hash": None,
                "seeds": {"terrain": args.seed, "trajectory": args.seed,
                          "noise": args.noise_seed},
                "tier": frame.tier, "altitude_m": args.altitude}
    with console.status(f"rendering {', '.join(frame.active)} at {args.altitude:g} m"):
        _, data = render_sample(identity, terrain, frame, rig=rig, sun=sun, lander=LanderSpec(),
                                cells=cells, seed=args.noise_seed, descent=descent,
                                noise=not args.no_noise, vertex_budget=args.vertex_budget,
                                extra_meta={"body": args.body,
                                            "command": "landsafe render frame"},
                                previews=preview_pngs, z_depth=args.z_depth)
    for p in write_sample(out, data):
        print(p)
    return 0


def register(sub) -> None:
    """Add ``render`` (with ``frame``) to the ``landsafe`` parser."""
    from landsafe.datasets.recipe import GridRecipe

    p = sub.add_parser("render", help="render descent sensor frames",
                       description=__doc__.splitlines()[0])
    rsub = p.add_subparsers(dest="render_command", metavar="SUBCOMMAND")
    rsub.required = True
    f = rsub.add_parser("frame", help="render one frame as a sample folder (EXR, labels, "
                        "meta.json, PNG previews); landsafe assess reads it")
    f.add_argument("--altitude", type=_altitude, required=True, help="altitude above ground, m")
    f.add_argument("--out", required=True, help="output folder (the sample folder)")
    add_terrain_args(f)
    f.add_argument("--target", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="the point below the lander, m, terrain frame (default 0 0: the "
                   "terrain's origin, a DEM window's centre)")
    f.add_argument("--rig", default=None, help="sensor rig TOML (default: paper Table 1)")
    f.add_argument("--body", choices=tuple(BODIES), default=DEFAULT_BODY,
                   help=f"planetary body preset: photometry, rock abundance, descent "
                   f"(default {DEFAULT_BODY}); --spec and --rig keys override it")
    f.add_argument("--sun-elevation", type=float, default=None,
                   help="degrees (default: the middle of the body's landing range, "
                   "Mars 30, Moon 10)")
    f.add_argument("--sun-azimuth", type=float, default=135.0,
                   help="degrees clockwise from north (default 135)")
    f.add_argument("--noise-seed", type=non_negative_int, default=0, help="sensor noise seed")
    f.add_argument("--no-noise", action="store_true", help="noise-free sensors")
    f.add_argument("--z-depth", action="store_true",
                   help="also store z-depth (m along the boresight) beside the true range in "
                   "each truth_<sensor>.exr")
    f.add_argument("--camera-size", type=non_negative_int, default=0,
                   help="camera rows = cols (default 1024)")
    f.add_argument("--cells", type=positive_int, default=GridRecipe().cells,
                   help=f"safety-grid cells per side (default {GridRecipe().cells})")
    f.add_argument("--vertex-budget", type=positive_int, default=DEFAULT_VERTEX_BUDGET,
                   help=f"mesh vertex budget (default {DEFAULT_VERTEX_BUDGET})")
    f.add_argument("--ignore-resources", action="store_true",
                   help="start even if the estimated memory or disk of the frame exceeds what "
                   "this machine has")
    f.set_defaults(func=_cmd_frame, needs_extra="render")
