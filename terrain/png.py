"""16-bit grayscale PNG, written and read with the standard library (zlib, struct).

For tools that only read images: :func:`png16_bytes` encodes a ``(rows, cols)``
array of unsigned integers of ``bits`` significant bits (a 12-bit camera's
counts) as a 16-bit grayscale PNG the way the PNG specification asks for a
sample of fewer bits: the value is shifted into the high bits,
``value = count << (16 - bits)``, and an ``sBIT`` chunk records ``bits``, so a
viewer shows the full range and ``count = value >> (16 - bits)`` is exact.
``tEXt`` chunks carry free-form key/value text (what the pixels are).

The bytes are deterministic: no time chunk, text in key order, every row with
filter type 1 (Sub), one zlib stream at level 6. :func:`read_png16` reads the
16-bit grayscale PNGs this module writes (filters None, Sub, Up).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

__all__ = ["png16_bytes", "read_png16"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def png16_bytes(counts, *, bits: int = 16, text: dict[str, str] | None = None) -> bytes:
    """A 16-bit grayscale PNG of ``counts`` (``(rows, cols)``, integers in ``[0, 2^bits)``).

    Parameters
    ----------
    counts : array_like of int, shape (rows, cols)
    bits : int
        Significant bits of the counts (1..16): stored shifted left by
        ``16 - bits`` and recorded in ``sBIT``.
    text : dict of str to str, optional
        ``tEXt`` chunks (Latin-1 keys of 1-79 characters).
    """
    a = np.asarray(counts)
    if a.ndim != 2 or 0 in a.shape:
        raise ValueError(f"PNG: expected a non-empty 2-D array, got shape {a.shape}")
    if not 1 <= int(bits) <= 16:
        raise ValueError(f"PNG: bits = {bits!r}: expected 1..16")
    if not (np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        raise ValueError(f"PNG: expected integer counts, got {a.dtype}")
    if a.size and (int(a.min()) < 0 or int(a.max()) >= 1 << bits):
        raise ValueError(f"PNG: counts in [{int(a.min())}, {int(a.max())}] do not fit "
                         f"{bits} bits")
    rows, cols = a.shape
    v = (a.astype(np.uint32) << (16 - bits)).astype(">u2").view(np.uint8).reshape(rows, 2 * cols)
    sub = v.copy()
    sub[:, 2:] -= v[:, :-2]  # filter 1 (Sub): byte minus the byte one sample left, modulo 256
    raw = np.concatenate([np.full((rows, 1), 1, np.uint8), sub], axis=1).tobytes()
    ihdr = struct.pack(">IIBBBBB", cols, rows, 16, 0, 0, 0, 0)  # 16-bit gray, no interlace
    out = [_SIGNATURE, _chunk(b"IHDR", ihdr), _chunk(b"sBIT", bytes([int(bits)]))]
    for k, t in sorted((text or {}).items()):
        if not 1 <= len(k) <= 79:
            raise ValueError(f"PNG: text key {k!r}: expected 1-79 characters")
        out.append(_chunk(b"tEXt", k.encode("latin-1") + b"\0" + t.encode("latin-1")))
    out += [_chunk(b"IDAT", zlib.compress(raw, 6)), _chunk(b"IEND", b"")]
    return b"".join(out)


def read_png16(data: bytes) -> tuple[np.ndarray, dict]:
    """The samples (uint16, as stored) and ``{"bits": sBIT or 16, "text": {...}}`` of a PNG.

    Reads 16-bit grayscale, non-interlaced PNGs with row filters None, Sub or
    Up (what :func:`png16_bytes` writes); anything else raises ValueError.
    """
    if data[:8] != _SIGNATURE:
        raise ValueError("PNG: bad signature")
    pos, ihdr, idat, info = 8, None, [], {"bits": 16, "text": {}}
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        if zlib.crc32(kind + body) & 0xFFFFFFFF != crc:
            raise ValueError(f"PNG: bad CRC in chunk {kind!r}")
        pos += 12 + n
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"sBIT":
            info["bits"] = body[0]
        elif kind == b"tEXt":
            k, _, t = body.partition(b"\0")
            info["text"][k.decode("latin-1")] = t.decode("latin-1")
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if ihdr is None:
        raise ValueError("PNG: no IHDR chunk")
    cols, rows, depth, colour, _, _, interlace = ihdr
    if (depth, colour, interlace) != (16, 0, 0):
        raise ValueError(f"PNG: bit depth {depth}, colour type {colour}, interlace "
                         f"{interlace}: only 16-bit grayscale, non-interlaced is read")
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    if raw.size != rows * (2 * cols + 1):
        raise ValueError("PNG: image data of the wrong size")
    raw = raw.reshape(rows, 2 * cols + 1)
    out = np.empty((rows, 2 * cols), np.uint8)
    for r in range(rows):
        f, line = raw[r, 0], raw[r, 1:]
        if f == 0:
            out[r] = line
        elif f == 1:  # Sub: add the byte 2 to the left (each byte lane separately)
            out[r] = line.reshape(-1, 2).cumsum(axis=0, dtype=np.uint8).reshape(-1)
        elif f == 2:  # Up
            out[r] = line + (out[r - 1] if r else 0)
        else:
            raise ValueError(f"PNG: row filter {int(f)} not supported")
    return out.view(">u2").astype(np.uint16).reshape(rows, cols), info
