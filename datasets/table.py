"""Per-cell table export: one row per safety cell of every sample.

Columns, in this order (units of each in the file's metadata):

``sample``, ``split``, ``terrain``, ``descent``, ``frame``, ``tier``, ``altitude_m``
    The sample (manifest record).
``row``, ``col``, ``x``, ``y``, ``cell_m``
    Cell index ``j``, ``i`` of the sample's SafetyGrid, its centre (terrain
    frame, m) and side (m).
``safe``, ``slope``, ``rock``, ``crater``, ``roughness``, ``assessable``, ...
    The pose-consistent labels (``labels.exr``: each onboard cell judged where
    the sensors saw it, the default label set): the bool masks, then the
    continuous truths (float32) ``unsafe_fraction``, ``safe_fraction``,
    ``<cause>_fraction``, ``fraction_se``, ``slope_deg``, ``roughness_m``,
    ``rock_height_m`` (:mod:`landsafe.terrain.truth`).
``labels_terrain_<key>``
    The same keys for the terrain-fixed label set (``labels_terrain.exr``).
``observed``, ``observed_radar``, ``observed_camera``, ``observed_lidar``
    Whether the onboard sensors observed the cell: the coverage of the onboard
    feature extraction itself (``FeatureSet.observed_by`` of
    :func:`~landsafe.fusion.features.extract_features`: radar beams
    interpolated over the cell, camera blocks registered into it, lidar points
    in it or interpolated to it), computed from ``Sample.onboard_inputs()``
    only; ``observed`` is any of the three. This is where onboard features
    exist (NaN elsewhere), not a truth: the ``assessable`` masks are the truth's
    own test of what the true views resolve.
``feat_<set>_<feature>``, ``feat_<set>_observed``
    The onboard features of both feature sets
    (:data:`~landsafe.terrain.tables.FEATURE_SETS`: ``paper``, ``landsafe``),
    float64, NaN where the set does not use that feature at the sample's tier
    or its sensor did not see the cell; ``feat_<set>_observed`` is the set's
    own observed mask (cells seen by a sensor its tier's features use: the
    cells its engines score). Left out with ``features=False``
    (``--no-features``), which skips the slow part of the extraction (the
    observed flags stay: the registration is cheap).

Files: Parquet (``.parquet``: ``pandas.read_parquet``, ``polars.read_parquet``,
``pyarrow.parquet.read_table``) with key-value metadata ``landsafe.units``
(column -> units, JSON), ``landsafe.recipe``, ``landsafe.recipe_hash``,
``landsafe.schema_version``, ``landsafe.conventions`` (JSON),
``landsafe.version``, ``landsafe.features`` (JSON) and each column's units in
its field metadata (``units``); CSV (``.csv``, ``pandas.read_csv`` reads it as
is: a header line, ``true``/``false``, ``nan``, shortest round-trip floats)
with that metadata in the sidecar ``<file>.csv.json``; ``.npz`` (one array per
column, ``numpy.load``; the metadata as the JSON string ``__landsafe__``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from landsafe.datasets.conventions import CONVENTIONS, SCHEMA_VERSION
from landsafe.datasets.fields import landsafe_version, recipe_identity, units_of
from landsafe.datasets.layers import LABEL_MASKS
from landsafe.datasets.progress import progress_bar
from landsafe.datasets.reader import Dataset, open_dataset
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.fileio import atomic_write_bytes, atomic_write_text
from landsafe.terrain.tables import FEATURE_SENSOR, FEATURE_SETS, SENSORS

__all__ = ["cell_table", "write_cell_table", "table_metadata", "TABLE_SUFFIXES",
           "LABEL_FLOATS", "feature_columns"]

#: File types :func:`write_cell_table` writes.
TABLE_SUFFIXES = (".parquet", ".csv", ".npz")
#: The continuous truths of a label set, in column order.
LABEL_FLOATS = ("unsafe_fraction", "safe_fraction", "slope_fraction", "roughness_fraction",
                "rock_fraction", "crater_fraction", "fraction_se", "slope_deg", "roughness_m",
                "rock_height_m")
_ID = ("sample", "split", "terrain", "descent", "frame", "tier", "altitude_m",
       "row", "col", "x", "y", "cell_m")
_ID_UNITS = {"sample": "id", "split": "name", "terrain": "id", "descent": "index",
             "frame": "index", "tier": "1-3 (Table 2)", "altitude_m": "m (above ground)",
             "row": "index j of the grid (y)", "col": "index i of the grid (x)",
             "x": "m (cell centre, terrain frame, east)",
             "y": "m (cell centre, terrain frame, north)", "cell_m": "m (cell side)"}
_ID_DTYPES = {"descent": np.int32, "frame": np.int32, "tier": np.int8, "row": np.int32,
              "col": np.int32, "altitude_m": np.float64, "x": np.float64, "y": np.float64,
              "cell_m": np.float64}


def feature_columns() -> dict[str, list[str]]:
    """Feature set -> its features over every tier, in the extraction's order."""
    from landsafe.fusion.features import KNOWN_FEATURES

    return {name: [f for f in KNOWN_FEATURES if any(f in by_tier[t] for t in by_tier)]
            for name, by_tier in FEATURE_SETS.items()}


def _label_keys(ds: Dataset) -> dict[str, list[str]]:
    """Label stem -> its keys over the dataset (masks, continuous truths, then any other)."""
    found: dict[str, set] = {"labels": set(), "labels_terrain": set()}
    for s in ds:
        for stem in found:
            chans = s.meta["layers"].get(stem, {}).get("channels", {})
            found[stem] |= {c.split(".", 1)[1] for c in chans}
    order = (*LABEL_MASKS, *LABEL_FLOATS)
    return {stem: [k for k in order if k in keys] + sorted(keys - set(order))
            for stem, keys in found.items() if keys}


def _extract(sample, features: bool):
    try:
        from landsafe.fusion.features import extract_features
    except ImportError as exc:
        raise LandsafeError(f"the per-cell table's observed flags and features come from the "
                            f"onboard extraction, which needs landsafe[fusion] ({exc})") from None
    o, meta, grid, lander = sample.onboard_inputs()  # onboard inputs only: no truth
    wanted = ()
    if features:  # one extraction for both sets: each feature is the same whatever else is asked
        wanted = tuple(dict.fromkeys(f for name in FEATURE_SETS
                                     for f in FEATURE_SETS[name][sample.tier]))
    try:
        return extract_features(o, meta, grid, lander=lander, features=wanted)
    except LandsafeError as exc:
        raise LandsafeError(f"{sample.path}: onboard feature extraction failed: {exc}") from None


def cell_table(dataset: Dataset | str | Path, *, features: bool = True, observed: bool = True,
               show_progress: bool = False) -> dict[str, np.ndarray]:
    """Column name -> 1-D array over all cells of all samples (manifest order, row-major).

    ``features=False`` leaves out the ``feat_*`` columns (module docstring);
    ``observed=False`` (only with ``features=False``) also the ``observed*``
    flags, so the table is the labels alone and needs nothing but the base
    package (no onboard extraction: ``--labels-only``).
    """
    if features and not observed:
        raise ValueError("features need the observed flags (observed=True)")
    ds = open_dataset(dataset) if not isinstance(dataset, Dataset) else dataset
    label_keys = _label_keys(ds)
    fcols = feature_columns() if features else {}
    cols: dict[str, list] = {k: [] for k in _ID}
    for stem, keys in label_keys.items():
        for k in keys:
            cols[k if stem == "labels" else f"{stem}_{k}"] = []
    for k in ("observed", *(f"observed_{s}" for s in SENSORS)) if observed else ():
        cols[k] = []
    for name, fs in fcols.items():
        for f in (*fs, "observed"):
            cols[f"feat_{name}_{f}"] = []
    dtypes = dict(_ID_DTYPES)

    with progress_bar(show_progress) as bar:
        task = bar.add_task("cell table" + (" + features" if features else ""), total=len(ds))
        for s in ds:
            g = s.meta["grid"]
            ny, nx, cell = int(g["ny"]), int(g["nx"]), float(g["cell"])
            jj, ii = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
            n = ny * nx
            r = s.record
            for k, v in (("sample", r["sample"]), ("split", r["split"]),
                         ("terrain", r["terrain"]), ("descent", int(r["descent"])),
                         ("frame", int(r["frame"])), ("tier", int(r["tier"])),
                         ("altitude_m", float(r.get("altitude_m", np.nan))), ("cell_m", cell)):
                cols[k].append(np.full(n, v))
            cols["row"].append(jj.ravel())
            cols["col"].append(ii.ravel())
            cols["x"].append(float(g["x0"]) + (ii.ravel() + 0.5) * cell)
            cols["y"].append(float(g["y0"]) + (jj.ravel() + 0.5) * cell)
            for stem, keys in label_keys.items():
                have = s.layer(stem) if stem in s.meta["layers"] else {}
                for k in keys:
                    col = k if stem == "labels" else f"{stem}_{k}"
                    a = have.get(f"{stem}.{k}")
                    if a is None:  # this sample lacks the key: False / NaN
                        a = np.zeros((ny, nx), bool) if k in LABEL_MASKS else np.full(
                            (ny, nx), np.nan, np.float32)
                    dtypes.setdefault(col, bool if k in LABEL_MASKS else np.asarray(a).dtype)
                    cols[col].append(np.asarray(a).ravel())
            if not observed:
                bar.advance(task)
                continue
            fs = _extract(s, features)
            seen = np.zeros((ny, nx), bool)
            for sensor in SENSORS:
                seen |= fs.observed_by[sensor]
                cols[f"observed_{sensor}"].append(fs.observed_by[sensor].ravel())
            cols["observed"].append(seen.ravel())
            for name, names in fcols.items():
                used = FEATURE_SETS[name][s.tier]
                for f in names:
                    a = fs[f] if f in used else np.full((ny, nx), np.nan)
                    cols[f"feat_{name}_{f}"].append(np.asarray(a, np.float64).ravel())
                mine = np.zeros((ny, nx), bool)
                for sensor in {FEATURE_SENSOR[f] for f in used}:
                    mine |= fs.observed_by[sensor]
                cols[f"feat_{name}_observed"].append(mine.ravel())
            bar.advance(task)

    for k in cols:
        if k.startswith("observed") or k.endswith("_observed"):
            dtypes[k] = bool
        elif k.startswith("feat_"):
            dtypes[k] = np.float64
    out = {}
    for k, parts in cols.items():
        if k in dtypes:
            out[k] = (np.concatenate(parts) if parts else np.zeros(0)).astype(dtypes[k])
        else:
            out[k] = np.concatenate(parts).astype(str) if parts else np.zeros(0, str)
    return out


def table_metadata(dataset: Dataset | str | Path, columns, *, features: bool,
                   observed: bool = True) -> dict:
    """The table's metadata (module docstring): plain JSON-ready values."""
    ds = open_dataset(dataset) if not isinstance(dataset, Dataset) else dataset
    name, digest = recipe_identity(ds)
    units = {c: _ID_UNITS.get(c) or units_of(c) for c in columns}
    feats = {"computed": bool(features),
             "observed": ("landsafe.fusion.features.extract_features(...).observed_by, "
                          "from Sample.onboard_inputs() only") if observed else None,
             "sets": {n: {str(t): list(f) for t, f in by.items()}
                      for n, by in FEATURE_SETS.items()} if features else {}}
    return {"landsafe.units": units, "landsafe.recipe": name, "landsafe.recipe_hash": digest,
            "landsafe.schema_version": SCHEMA_VERSION, "landsafe.conventions": CONVENTIONS,
            "landsafe.version": landsafe_version(), "landsafe.features": feats}


def _kv(meta: dict) -> dict[bytes, bytes]:
    return {k.encode(): (v if isinstance(v, str) else json.dumps(v)).encode()
            for k, v in meta.items()}


def write_cell_table(dataset: Dataset | str | Path, out: str | Path, *, features: bool = True,
                     observed: bool = True, show_progress: bool = False) -> int:
    """Write :func:`cell_table` to ``out`` (``.parquet``, ``.csv`` or ``.npz``); return
    the row count."""
    out = Path(out)
    if out.suffix not in TABLE_SUFFIXES:
        raise LandsafeError(f"--out {out}: expected a .parquet, .csv or .npz file name")
    if out.is_dir():
        raise LandsafeError(f"--out {out}: is a folder; expected a file name")
    ds = open_dataset(dataset) if not isinstance(dataset, Dataset) else dataset
    table = cell_table(ds, features=features, observed=observed, show_progress=show_progress)
    meta = table_metadata(ds, table, features=features, observed=observed)
    n = len(table["sample"])
    if out.suffix in (".parquet", ".csv"):
        import pyarrow as pa

        units = meta["landsafe.units"]
        fields = [pa.field(c, pa.array(a).type,
                           metadata={"units": units[c]} if units.get(c) else None)
                  for c, a in table.items()]
        t = pa.table(table, schema=pa.schema(fields, metadata=_kv(meta)))
        buf = io.BytesIO()
        if out.suffix == ".parquet":
            import pyarrow.parquet as pq

            pq.write_table(t, buf)
        else:
            import pyarrow.csv as pcsv

            pcsv.write_csv(t, buf)
            atomic_write_text(out.with_name(out.name + ".json"),
                              json.dumps(meta, indent=2) + "\n")
        atomic_write_bytes(out, buf.getvalue())
    else:
        buf = io.BytesIO()
        np.savez_compressed(buf, **table, __landsafe__=np.array(json.dumps(meta)))
        atomic_write_bytes(out, buf.getvalue())
    return n
