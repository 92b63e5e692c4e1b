"""Multi-channel OpenEXR files with named channels (the OpenEXR 3 python module).

Channels are 2-D arrays stored as FLOAT (float32) or UINT (uint32): floats
become float32, booleans and unsigned integers uint32. Files are single-part
scan-line images with ZIP compression, which is lossless and deterministic:
the same arrays give the same bytes (no time stamps in the header).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_exr", "read_exr", "exr_channels", "as_exr_array"]


def as_exr_array(name: str, a) -> np.ndarray:
    """The array EXR stores for ``a``: C-contiguous float32 or uint32, 2-D."""
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"EXR channel {name!r}: expected a 2-D array, got shape {a.shape}")
    if a.dtype == bool or np.issubdtype(a.dtype, np.unsignedinteger):
        out = a.astype(np.uint32)
    elif np.issubdtype(a.dtype, np.signedinteger):
        if a.size and a.min() < 0:
            raise ValueError(f"EXR channel {name!r}: negative integers cannot be stored as UINT")
        out = a.astype(np.uint32)
    elif np.issubdtype(a.dtype, np.floating):
        out = a.astype(np.float32)
    else:
        raise ValueError(f"EXR channel {name!r}: unsupported dtype {a.dtype}")
    return np.ascontiguousarray(out)


def write_exr(path: str | Path, channels: dict[str, np.ndarray]) -> None:
    """Write ``channels`` (name -> 2-D array, all one shape) to ``path``.

    Parameters
    ----------
    path : str or Path
        File to write (written directly; callers commit atomically).
    channels : dict of str to ndarray
        Channel name (e.g. ``"lidar.range"``) to an ``(H, W)`` array.
    """
    import OpenEXR

    if not channels:
        raise ValueError(f"{path}: no channels to write")
    arrays = {name: as_exr_array(name, a) for name, a in sorted(channels.items())}
    shapes = {a.shape for a in arrays.values()}
    if len(shapes) != 1:
        raise ValueError(f"{path}: channels of different shapes {sorted(shapes)}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    # One thread: the encoder's output must not depend on the machine.
    with OpenEXR.File(header, arrays, num_threads=1) as f:
        f.write(str(path))


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR file: name -> ``(H, W)`` float32/uint32/float16 array."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True, num_threads=1) as f:
        part = f.parts[0]
        return {name: np.array(ch.pixels) for name, ch in part.channels.items()}


def exr_channels(path: str | Path) -> dict[str, tuple[str, tuple[int, int]]]:
    """Channel names with their dtype name and shape, from the header only."""
    data = read_exr(path)
    return {k: (str(v.dtype), tuple(v.shape)) for k, v in data.items()}
