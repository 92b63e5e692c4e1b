"""``landsafe render ...``: render one descent frame of a procedural terrain.

    landsafe render frame --seed 1 --altitude 3000 --out build/frame-3km
    landsafe render frame --seed 1 --altitude 500 --sun-elevation 20 --out build/f500
"""

from __future__ import annotations

import argparse

from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
from landsafe.terrain.argtypes import non_negative_int, positive_int

__all__ = ["register"]


def _altitude(text: str) -> float:
    v = float(text)
    if not 0.5 <= v <= 1e5:
        raise argparse.ArgumentTypeError(f"{text}: expected an altitude in [0.5, 100000] m")
    return v


def _cmd_frame(args) -> int:
    from rich.console import Console

    from landsafe.render.descent import Descent
    from landsafe.render.geometry import Sun
    from landsafe.render.io import write_frame
    from landsafe.render.render import render_frame
    from landsafe.render.sensors import SensorRig
    from landsafe.terrain.config import ConfigError

    console = Console(stderr=True)
    try:
        sun = Sun(args.sun_elevation, args.sun_azimuth)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    rig = SensorRig.from_toml(args.rig) if args.rig else SensorRig()
    if args.camera_size:
        rig = rig.replace(camera={"shape": (args.camera_size, args.camera_size)})
    with console.status("building terrain"):
        from landsafe.terrain import Terrain
        from landsafe.terrain.spec import load_spec

        terrain = Terrain(load_spec(args.spec), seed=args.seed)
        import numpy as np

        gz = float(np.asarray(terrain.height(np.array([0.0]), np.array([0.0])))[0])
    descent = Descent(frame_altitudes=[args.altitude], seed=args.seed, ground_z=gz, rig=rig,
                      start_altitude=max(10000.0, args.altitude))
    frame = descent.frames[0]
    with console.status(f"rendering {', '.join(frame.active)} at {args.altitude:g} m"):
        obs = render_frame(terrain, frame, rig, sun, seed=args.noise_seed,
                           noise=not args.no_noise, vertex_budget=args.vertex_budget)
    paths = write_frame(obs, args.out)
    for p in paths:
        print(p)
    return 0


def register(sub) -> None:
    """Add ``render`` (with ``frame``) to the ``landsafe`` parser."""
    p = sub.add_parser("render", help="render descent sensor frames",
                       description=__doc__.splitlines()[0])
    rsub = p.add_subparsers(dest="render_command", metavar="SUBCOMMAND")
    rsub.required = True
    f = rsub.add_parser("frame", help="render one frame (EXR + PNG preview)")
    f.add_argument("--seed", type=non_negative_int, default=0, help="terrain and descent seed")
    f.add_argument("--altitude", type=_altitude, required=True, help="altitude above ground, m")
    f.add_argument("--out", required=True, help="output folder")
    f.add_argument("--spec", default=None, help="terrain spec TOML (default: built-in)")
    f.add_argument("--rig", default=None, help="sensor rig TOML (default: paper Table 1)")
    f.add_argument("--sun-elevation", type=float, default=30.0, help="degrees (default 30)")
    f.add_argument("--sun-azimuth", type=float, default=135.0,
                   help="degrees clockwise from north (default 135)")
    f.add_argument("--noise-seed", type=non_negative_int, default=0, help="sensor noise seed")
    f.add_argument("--no-noise", action="store_true", help="noise-free sensors")
    f.add_argument("--camera-size", type=non_negative_int, default=0,
                   help="camera rows = cols (default 1024)")
    f.add_argument("--vertex-budget", type=positive_int, default=DEFAULT_VERTEX_BUDGET,
                   help=f"mesh vertex budget (default {DEFAULT_VERTEX_BUDGET})")
    f.set_defaults(func=_cmd_frame)
