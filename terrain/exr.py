"""Multi-channel OpenEXR files with named channels (the OpenEXR 3 python module).

Channels are 2-D arrays stored as HALF or FLOAT, the two pixel types every
EXR reader (OpenImageIO, OpenCV, imageio, VFX tools) reads as floats without
rescaling:

* booleans become HALF 0.0 / 1.0 (masks);
* integers become FLOAT, exact up to 2^24 (16,777,216); larger magnitudes
  are refused (a float could not hold them);
* float16 stays HALF, every other float becomes FLOAT (float32).

No UINT channels are written: an integer EXR channel is normalised to
[0, 1] by most readers on a float read (a mask of ones reads as 2.3e-10).
Files written before schema 2.0 hold UINT (uint32) channels; :func:`read_exr`
reads them as they are. The original dtype of a channel is the caller's to
record (``meta.json`` ``layers``, and the ``landsafe:dtype:<channel>`` header
attribute the dataset writer adds) and to restore
(:func:`landsafe.datasets.layers.decode_layer`).

Header attributes (``attributes=`` of :func:`write_exr`) may be strings, lists
of strings, ints, floats (stored as 32-bit ``float``), numpy integer arrays
of shape (2,) or (3,) (``v2i``, ``v3i``) and float arrays of shape (2,),
(3,), (3, 3) or (4, 4) (stored as ``v2d``, ``v3d``, ``m33d``, ``m44d``: double
precision, which poses far from the origin need).
A matrix is stored row by row as given (``a[i, j]`` is element ``i, j``):
OpenEXR's own standard attributes use row vectors, landsafe's ``m44d``
poses are column-vector world-from-sensor matrices as in ``meta.json``.

Files are single-part scan-line images with ZIP compression, lossless and
deterministic: the same arrays and attributes give the same bytes (no time
stamps; one encoder thread; attributes in name order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_exr", "read_exr", "read_exr_header", "exr_channels", "as_exr_array",
           "storage_dtype", "FLOAT_EXACT_INT"]

#: The largest integer magnitude FLOAT (float32) holds exactly (and every integer below it).
FLOAT_EXACT_INT = 2**24

#: Header keys the OpenEXR library writes itself (not landsafe attributes).
_STANDARD = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder",
             "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type"}


def storage_dtype(dtype) -> np.dtype:
    """The dtype a channel of ``dtype`` is stored (and read back) as: float16 or float32."""
    dt = np.dtype(dtype)
    if dt.kind == "b" or dt == np.float16:
        return np.dtype(np.float16)
    if np.issubdtype(dt, np.integer) or np.issubdtype(dt, np.floating):
        return np.dtype(np.float32)
    raise ValueError(f"unsupported dtype {dt}")


def as_exr_array(name: str, a) -> np.ndarray:
    """The array EXR stores for ``a``: C-contiguous float16 (bool, float16) or float32, 2-D."""
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"EXR channel {name!r}: expected a 2-D array, got shape {a.shape}")
    if not (a.dtype == bool or np.issubdtype(a.dtype, np.integer)
            or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"EXR channel {name!r}: unsupported dtype {a.dtype}")
    if np.issubdtype(a.dtype, np.integer) and a.size:
        big = int(np.abs(a.astype(np.int64) if a.dtype != np.uint64 else a).max())
        if big > FLOAT_EXACT_INT:
            raise ValueError(f"EXR channel {name!r}: integer {big} exceeds 2^24 = "
                             f"{FLOAT_EXACT_INT}, which a FLOAT channel holds exactly")
    return np.ascontiguousarray(a.astype(storage_dtype(a.dtype)))


def _attribute(name: str, v):
    """A header value the OpenEXR module writes deterministically, or ValueError."""
    if isinstance(v, bool):
        raise ValueError(f"EXR attribute {name!r}: booleans are not an EXR type (use 0/1)")
    if isinstance(v, (str, int, float)):
        return v
    if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
        return list(v)
    a = np.asarray(v)
    if a.dtype.kind in "iu" and a.shape in ((2,), (3,)):
        return np.ascontiguousarray(a, dtype=np.int32)
    if a.dtype.kind in "fiu" and a.shape in ((2,), (3,), (3, 3), (4, 4)):
        return np.ascontiguousarray(a, dtype=np.float64)
    raise ValueError(f"EXR attribute {name!r}: unsupported value {v!r}")


def write_exr(path: str | Path, channels: dict[str, np.ndarray], *,
              attributes: dict | None = None) -> None:
    """Write ``channels`` (name -> 2-D array, all one shape) to ``path``.

    Parameters
    ----------
    path : str or Path
        File to write (written directly; callers commit atomically).
    channels : dict of str to ndarray
        Channel name (e.g. ``"lidar.range"``) to an ``(H, W)`` array; stored
        as :func:`as_exr_array` says.
    attributes : dict, optional
        Extra header attributes, name -> value (see the module docstring for
        the types); names must not be the standard ones.
    """
    import OpenEXR

    if not channels:
        raise ValueError(f"{path}: no channels to write")
    arrays = {name: as_exr_array(name, a) for name, a in sorted(channels.items())}
    shapes = {a.shape for a in arrays.values()}
    if len(shapes) != 1:
        raise ValueError(f"{path}: channels of different shapes {sorted(shapes)}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in sorted((attributes or {}).items()):
        if k in _STANDARD:
            raise ValueError(f"EXR attribute {k!r}: a standard attribute, set by the writer")
        header[k] = _attribute(k, v)
    # One thread: the encoder's output must not depend on the machine.
    with OpenEXR.File(header, arrays, num_threads=1) as f:
        f.write(str(path))


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR file: name -> ``(H, W)`` float32/float16 array
    (uint32 for the UINT channels of files written before schema 2.0)."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True, num_threads=1) as f:
        part = f.parts[0]
        return {name: np.array(ch.pixels) for name, ch in part.channels.items()}


def read_exr_header(path: str | Path) -> dict:
    """The non-standard header attributes of an EXR file (what ``attributes=`` wrote)."""
    import OpenEXR

    with OpenEXR.File(str(path), header_only=True) as f:
        header = f.header()
        return {k: (np.array(v) if isinstance(v, np.ndarray) else v)
                for k, v in sorted(header.items()) if k not in _STANDARD}


def exr_channels(path: str | Path) -> dict[str, tuple[str, tuple[int, int]]]:
    """Channel names with their dtype name and shape, from the header only."""
    data = read_exr(path)
    return {k: (str(v.dtype), tuple(v.shape)) for k, v in data.items()}
