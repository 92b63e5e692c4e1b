"""The schema of a sample's ``meta.json``: a pydantic model and the JSON Schema made from it.

:class:`SampleMeta` types and describes (with units) the keys a sample's
``meta.json`` always has and the ones readers use; keys the renderer may add
are allowed (``additionalProperties``), except in the safety grid, whose keys
:class:`landsafe.terrain.grid.SafetyGrid` reads exactly. Physical constraints
are part of it: tier 1..3, 4x4 poses, 3x3 intrinsics, a positive cell size.

The JSON Schema (draft 2020-12) generated from it ships with the package as
``landsafe/datasets/schemas/sample-meta.schema.json`` (:data:`SCHEMA_FILE`);
``landsafe dataset check`` validates every sample against that file with the
``jsonschema`` library, which knows nothing of this model. Regenerate the file
after changing the model (a test fails while they differ)::

    python -m landsafe.datasets.schema --write     # rewrite the shipped files
    python -m landsafe.datasets.schema --check     # exit 1 if one is stale
    python -m landsafe.datasets.schema             # print meta.json's schema

The same commands write and check the model file's schema
(``model.schema.json``, :mod:`landsafe.fusion.model_schema`) and
``metrics.json``'s (``metrics.schema.json``, :mod:`landsafe.datasets.metrics_schema`).

Units of keys without a unit suffix (kept as they are, the onboard chain reads
them): ``onboard.altitude`` m, ``onboard.time`` s, ``onboard.angular_rate``
rad/s, ``grid.x0`` / ``grid.y0`` / ``grid.cell`` m (``conventions.units``).
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from landsafe.datasets.conventions import SCHEMA_VERSION
from landsafe.terrain.tables import SENSORS

__all__ = ["SampleMeta", "SCHEMA_FILE", "SCHEMA_FILES", "json_schema", "schema_text",
           "schema_texts", "shipped_schema_path", "main"]

#: File name of the shipped schema, in ``landsafe/datasets/schemas/``.
SCHEMA_FILE = "sample-meta.schema.json"

Sensor = Literal[SENSORS]  # type: ignore[valid-type]
Number = float
Vector3 = Annotated[list[Number], Field(min_length=3, max_length=3)]
Row3 = Annotated[list[Number], Field(min_length=3, max_length=3)]
Row4 = Annotated[list[Number], Field(min_length=4, max_length=4)]
Matrix3 = Annotated[list[Row3], Field(min_length=3, max_length=3,
                                      description="3x3 matrix, row by row")]
Pose = Annotated[list[Row4], Field(
    min_length=4, max_length=4,
    description="4x4 world-from-sensor matrix, row by row: p_world = pose @ [p_sensor, 1]; "
                "translation in m (terrain frame)")]
Shape2 = Annotated[list[Annotated[int, Field(ge=1)]], Field(min_length=2, max_length=2)]


class _Open(BaseModel):
    """Known keys typed; further keys allowed."""

    model_config = ConfigDict(extra="allow")


class Units(_Open):
    pass


class Conventions(_Open):
    """The conventions the numbers of the sample follow (landsafe.datasets.conventions)."""

    terrain_frame: str
    sensor_frame: str
    pose: str
    pixel_centre: str
    field_of_view: str
    intrinsics: str
    range: str
    images: str
    units: dict[str, str] = Field(description="units by channel or key name")


class Sun(_Open):
    elevation_deg: float = Field(ge=-90.0, le=90.0, description="deg above the horizon")
    azimuth_deg: float = Field(description="deg clockwise from north")
    direction: Vector3 | None = Field(
        default=None, description="unit vector toward the sun (terrain frame)")


class SensorMeta(_Open):
    """A sensor as rendered: its pixel rays are pixel_directions(shape, fov_deg)."""

    shape: Shape2 = Field(description="image (rows, cols)")
    fov_deg: float = Field(gt=0.0, lt=180.0,
                           description="deg, full angle across the columns")


class Onboard(_Open):
    """What onboard code may read (navigation estimates, no truth)."""

    index: int = Field(ge=0, description="frame number in the descent")
    time: float = Field(description="s since the descent started (onboard clock)")
    altitude: float = Field(description="m above ground, the altimeter's estimate")
    tier: int = Field(ge=1, le=3, description="altitude tier (Table 2)")
    active: list[Sensor] = Field(description="sensors that observed this frame")
    nav_pose: Pose = Field(description="navigation estimate of the world-from-sensor pose "
                                       "(4x4; m)")
    angular_rate: Vector3 = Field(description="rad/s, sensor frame (gyro)")
    sun: Sun
    sensors: dict[str, SensorMeta] = Field(description="each sensor as rendered")


class Truth(_Open):
    """True values (labels and scoring only; onboard code never reads them)."""

    pose: Pose = Field(description="true world-from-sensor pose (4x4; m)")
    altitude: float = Field(description="m, true altitude above the ground below the sensor")


class Grid(BaseModel):
    """The safety grid: cell (j, i) spans [x0 + i cell, x0 + (i+1) cell) x [y0 + j cell, ...)."""

    model_config = ConfigDict(extra="forbid")
    x0: float = Field(description="m, x of the grid's lower-left (south-west) corner")
    y0: float = Field(description="m, y of the grid's lower-left (south-west) corner")
    cell: float = Field(gt=0.0, description="m, cell side")
    nx: int = Field(ge=1, description="cells along x (columns)")
    ny: int = Field(ge=1, description="cells along y (rows)")


class Channel(_Open):
    """One EXR channel: its original dtype and shapes (storage: HALF for bool, else FLOAT)."""

    dtype: Literal["bool", "uint8", "uint16", "uint32", "int8", "int16", "int32", "float16",
                   "float32", "float64"] = Field(description="numpy dtype the reader returns")
    shape: Shape2 = Field(description="(rows, cols) as stored in the EXR")
    array_shape: list[Annotated[int, Field(ge=1)]] | None = Field(
        default=None, min_length=1, description="the array's shape when not 2-D")
    key: list[str] | None = Field(default=None, min_length=1,
                                  description="truth: key path of the array it came from")
    component: int | None = Field(default=None, ge=0, le=2,
                                  description="truth: index along the last axis (X, Y, Z)")


class Layer(_Open):
    file: str = Field(pattern=r"^[A-Za-z0-9_]+\.exr$", description="EXR file of the layer")
    channels: dict[str, Channel] = Field(min_length=1)
    valid: str | None = Field(description="channel that is 1 where the floats are finite")


class ImageFile(_Open):
    channel: str = Field(description="the layer channel the image holds")
    bit_depth: int = Field(ge=1, le=16, description="significant bits (the PNG's sBIT)")
    shift: int = Field(ge=0, le=15, description="value = channel << shift")


class SampleMeta(_Open):
    """A dataset sample's ``meta.json``."""

    schema_version: Literal[SCHEMA_VERSION] = Field(  # type: ignore[valid-type]
        description="version of the sample layout (landsafe.datasets.conventions)")
    conventions: Conventions
    sample: str = Field(min_length=1, description="sample id (the folder name)")
    split: Literal["train", "val", "test"] | None = Field(
        description="dataset split (null outside a dataset)")
    terrain: str = Field(min_length=1, description="terrain id")
    descent: int = Field(ge=0)
    frame: int = Field(ge=0)
    recipe: str | None = None
    recipe_hash: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")] | None = Field(
        default=None, description="SHA-256 of the recipe's canonical TOML")
    seeds: dict[str, Any] | None = Field(default=None, description="every random stream's seed")
    tier: int = Field(ge=1, le=3, description="altitude tier of the rendered frame (Table 2)")
    altitude_m: float = Field(gt=0.0, description="m above ground, planned")
    active: list[Sensor] = Field(description="sensors that observed this frame")
    time_s: float | None = Field(description="s since the descent started")
    intrinsics: dict[Sensor, Matrix3] = Field(
        description="each sensor's 3x3 pinhole K, pixel units (conventions.intrinsics)")
    poses: dict[str, str] = Field(
        description="the keys holding 4x4 world-from-sensor poses and what each is")
    onboard: Onboard
    truth: Truth
    grid: Grid
    layers: dict[str, Layer] = Field(description="the EXR files by stem")
    summary: dict[str, float | int] = Field(description="label statistics of the frame")
    images: dict[str, ImageFile] | None = Field(
        default=None, description="image files for image-only tools (camera.png)")


def json_schema() -> dict:
    """The JSON Schema (draft 2020-12) of :class:`SampleMeta`."""
    schema = SampleMeta.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"urn:landsafe:sample-meta:{SCHEMA_VERSION}", **schema}


def schema_text() -> str:
    """:func:`json_schema` as the shipped file's text (sorted keys, trailing newline)."""
    return json.dumps(json_schema(), indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def shipped_schema_path(name: str = SCHEMA_FILE) -> Path:
    """Where a shipped schema file is (in the installed package); default meta.json's."""
    return Path(str(resources.files("landsafe.datasets") / "schemas" / name))


def _model_schema() -> dict:
    from landsafe.fusion.model_schema import model_json_schema

    return model_json_schema()


def _metrics_schema() -> dict:
    from landsafe.datasets.metrics_schema import metrics_json_schema

    return metrics_json_schema()


#: Every shipped schema file and the function that makes it: meta.json (this module),
#: the model file (landsafe.fusion.model_schema) and metrics.json
#: (landsafe.datasets.metrics_schema), imported only when written or checked.
SCHEMA_FILES = {SCHEMA_FILE: json_schema, "model.schema.json": _model_schema,
                "metrics.schema.json": _metrics_schema}


def schema_texts() -> dict[str, str]:
    """``{file name: text}`` of every shipped schema (sorted keys, trailing newline)."""
    return {name: json.dumps(make(), indent=1, sort_keys=True, ensure_ascii=False) + "\n"
            for name, make in SCHEMA_FILES.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m landsafe.datasets.schema",
                                description="the JSON Schemas of meta.json, the model file "
                                            "and metrics.json")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help="rewrite the shipped schema files")
    g.add_argument("--check", action="store_true", help="exit 1 if a shipped file is stale")
    args = p.parse_args(argv)
    if not (args.write or args.check):
        sys.stdout.write(schema_text())
        return 0
    stale = 0
    for name, text in schema_texts().items():
        path = shipped_schema_path(name)
        if args.write:
            from landsafe.terrain.fileio import atomic_write_bytes

            atomic_write_bytes(path, text.encode("utf-8"))
            print(path)
        elif (path.read_text("utf-8") if path.exists() else "") != text:
            print(f"{path}: stale; run python -m landsafe.datasets.schema --write",
                  file=sys.stderr)
            stale = 1
    return stale


if __name__ == "__main__":
    sys.exit(main())
