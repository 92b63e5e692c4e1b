"""Per-cell table export: one row per safety cell of every sample.

Columns: ``sample``, ``split``, ``terrain``, ``descent``, ``frame``,
``tier``, ``altitude_m``, ``row``, ``col`` (cell index j, i of the sample's
SafetyGrid), ``x``, ``y`` (cell centre, terrain frame, m), ``cell_m`` (cell
side, m) and the labels ``safe``, ``slope``, ``rock``, ``crater``,
``roughness`` (bool; a hazard column is True where that test fails).
Features join on (``sample``, ``row``, ``col``) in a later stage.

Written as Parquet (``.parquet``, pyarrow: ``pandas.read_parquet`` or
``pyarrow.parquet.read_table``) or as ``.npz`` (one array per column,
``numpy.load``); both load straight into scikit-learn.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from landsafe.datasets.layers import LABEL_KEYS
from landsafe.datasets.reader import Dataset, open_dataset
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_write_bytes

__all__ = ["cell_table", "write_cell_table"]


def cell_table(dataset: Dataset | str | Path) -> dict[str, np.ndarray]:
    """Column name -> 1-D array over all cells of all samples (manifest order, row-major)."""
    ds = open_dataset(dataset) if not isinstance(dataset, Dataset) else dataset
    cols: dict[str, list] = {k: [] for k in (
        "sample", "split", "terrain", "descent", "frame", "tier", "altitude_m",
        "row", "col", "x", "y", "cell_m", *LABEL_KEYS)}
    for s in ds:
        g = s.meta["grid"]
        ny, nx, cell = int(g["ny"]), int(g["nx"]), float(g["cell"])
        jj, ii = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
        n = ny * nx
        r = s.record
        for k, v in (("sample", r["sample"]), ("split", r["split"]), ("terrain", r["terrain"]),
                     ("descent", int(r["descent"])), ("frame", int(r["frame"])),
                     ("tier", int(r["tier"])), ("altitude_m", float(r.get("altitude_m", np.nan))),
                     ("cell_m", cell)):
            cols[k].append(np.full(n, v))
        cols["row"].append(jj.ravel())
        cols["col"].append(ii.ravel())
        cols["x"].append(float(g["x0"]) + (ii.ravel() + 0.5) * cell)
        cols["y"].append(float(g["y0"]) + (jj.ravel() + 0.5) * cell)
        labels = s.labels.as_dict()
        for k in LABEL_KEYS:
            cols[k].append(np.asarray(labels[k], dtype=bool).ravel())
    dtypes = {"descent": np.int32, "frame": np.int32, "tier": np.int8, "row": np.int32,
              "col": np.int32, "altitude_m": np.float64, "x": np.float64, "y": np.float64,
              "cell_m": np.float64, **{k: bool for k in LABEL_KEYS}}
    out = {}
    for k, parts in cols.items():
        if parts:
            a = np.concatenate(parts)
        else:
            a = np.zeros(0, dtypes.get(k, object))
        out[k] = a.astype(dtypes[k]) if k in dtypes else a.astype(str)
    return out


def write_cell_table(dataset: Dataset | str | Path, out: str | Path) -> int:
    """Write :func:`cell_table` to ``out`` (``.parquet`` or ``.npz``); return the row count."""
    out = Path(out)
    table = cell_table(dataset)
    n = len(table["sample"])
    if out.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        buf = io.BytesIO()
        pq.write_table(pa.table(table), buf)
        atomic_write_bytes(out, buf.getvalue())
    elif out.suffix == ".npz":
        buf = io.BytesIO()
        np.savez_compressed(buf, **table)
        atomic_write_bytes(out, buf.getvalue())
    else:
        raise LandsafeError(f"--out {out}: expected a .parquet or .npz file name")
    return n
