"""Seeded 2-D gradient noise and fractional Brownian motion (fBm).

Gradient (Perlin-like) noise on the integer lattice: every lattice node
``(i, j)`` gets one of 16 unit gradients chosen by an integer hash of
``(i, j, seed)``; the value at a point is the quintic-faded bilinear blend of
the four corner dot products ``g . (p - node)``. It is zero at lattice nodes,
continuous with continuous first derivatives, and roughly in [-0.7, 0.7].

Every octave is a pure function of the point coordinates and the seed, so a
point gets the same value whatever array or grid it is evaluated in. The
octave wavelengths come from the spec (``max_wavelength_m / 2**i`` down to
``min_wavelength_m``), never from the sampling grid.

Two evaluation paths give the same numbers to rounding (~1e-12 of the
amplitude in float64; octaves under ``F32_AMPLITUDE_M`` blend in float32 on
the point path, < 1e-7 m), well inside the 1e-6 m the terrain promises:

* :func:`gradient_noise` works on any points;
* :func:`gradient_noise_grid` works on an axis-aligned grid given by its 1-D
  ``x`` (columns) and ``y`` (rows) coordinates and is separable: the lattice
  gradients are hashed once per lattice node and blended per row, which makes
  octaves coarser than the grid spacing cost a few operations per point.
"""

from __future__ import annotations

import numpy as np

__all__ = ["gradient_noise", "gradient_noise_grid", "fbm", "fbm_grid", "octave_plan"]

_ANGLES = np.arange(16) * (2.0 * np.pi / 16.0) + np.pi / 16.0
_GX = np.cos(_ANGLES)
_GY = np.sin(_ANGLES)
_GX32 = _GX.astype(np.float32)
_GY32 = _GY.astype(np.float32)
_PX = np.uint32(0x9E3779B1)
_PY = np.uint32(0x85EBCA77)
_MIX1 = np.uint32(0x7FEB352D)
_MIX2 = np.uint32(0x846CA68B)
_S15 = np.uint32(15)
_S16 = np.uint32(16)
_S28 = np.uint32(28)
_ONE = np.uint32(1)
_CHUNK = 8192  # points per block: keeps temporaries in cache
#: Octaves with a smaller amplitude (m) run the point path in float32: the
#: rounding (< 2e-6 of the amplitude) stays below 1e-7 m.
F32_AMPLITUDE_M = 0.05


def _seed32(seed: int) -> np.uint32:
    return np.uint32(int(seed) & 0xFFFFFFFF)


def _gradient_index(i: np.ndarray, j: np.ndarray, seed: np.uint32) -> np.ndarray:
    """Index (0..15) of the gradient at lattice nodes ``(i, j)`` (uint32, wrapping)."""
    h = (i * _PX) ^ (j * _PY) ^ seed
    h ^= h >> _S16
    h *= _MIX1
    h ^= h >> _S15
    h *= _MIX2
    return h >> _S28


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _noise_block(x: np.ndarray, y: np.ndarray, seed: np.uint32, f32: bool) -> np.ndarray:
    xf = np.floor(x)
    yf = np.floor(y)
    fx = x - xf
    fy = y - yf
    gxt, gyt = _GX, _GY
    if f32:
        fx = fx.astype(np.float32)
        fy = fy.astype(np.float32)
        gxt, gyt = _GX32, _GY32
    ix = xf.astype(np.int64).astype(np.uint32)
    iy = yf.astype(np.int64).astype(np.uint32)
    ix1 = ix + _ONE
    iy1 = iy + _ONE
    fx1 = fx - 1.0
    fy1 = fy - 1.0
    k = _gradient_index(ix, iy, seed)
    n00 = gxt[k] * fx + gyt[k] * fy
    k = _gradient_index(ix1, iy, seed)
    n10 = gxt[k] * fx1 + gyt[k] * fy
    k = _gradient_index(ix, iy1, seed)
    n01 = gxt[k] * fx + gyt[k] * fy1
    k = _gradient_index(ix1, iy1, seed)
    n11 = gxt[k] * fx1 + gyt[k] * fy1
    u = _fade(fx)
    v = _fade(fy)
    a = n00 + u * (n10 - n00)
    b = n01 + u * (n11 - n01)
    return a + v * (b - a)


def gradient_noise(x, y, *, seed: int = 0, float32: bool = False) -> np.ndarray:
    """Gradient noise at points ``(x, y)`` in lattice units.

    Parameters
    ----------
    x, y : array_like
        Coordinates in lattice units (one lattice cell = 1), broadcastable.
    seed : int
        Selects the gradient field.
    float32 : bool
        Blend in float32 after reducing the coordinates in float64 (about 2x
        faster; absolute error < 2e-6 in noise units).

    Returns
    -------
    ndarray of float64, the broadcast shape of ``x`` and ``y``.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    shape = x.shape
    xr = x.ravel()
    yr = y.ravel()
    out = np.empty(xr.size, dtype=np.float64)
    s = _seed32(seed)
    for a in range(0, xr.size, _CHUNK):
        out[a:a + _CHUNK] = _noise_block(xr[a:a + _CHUNK], yr[a:a + _CHUNK], s, float32)
    return out.reshape(shape)


def gradient_noise_grid(xs, ys, *, seed: int = 0, scale: float = 1.0,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Gradient noise on the grid ``ys[:, None] x xs[None, :]`` (lattice units).

    Same values as ``gradient_noise(xs[None, :], ys[:, None])`` (to rounding).

    Parameters
    ----------
    xs : array_like, shape (nx,)
        Column coordinates in lattice units.
    ys : array_like, shape (ny,)
        Row coordinates in lattice units.

    Returns
    -------
    ndarray of float64, shape (ny, nx).
    """
    xs = np.asarray(xs, dtype=np.float64).ravel()
    ys = np.asarray(ys, dtype=np.float64).ravel()
    s = _seed32(seed)
    xf = np.floor(xs)
    yf = np.floor(ys)
    fx = xs - xf
    fy = ys - yf
    ix = xf.astype(np.int64)
    iy = yf.astype(np.int64)
    # Only the lattice nodes the grid touches (columns ix, ix+1; rows iy, iy+1).
    ux = np.unique(np.concatenate([ix, ix + 1]))
    uy = np.unique(np.concatenate([iy, iy + 1]))
    k = _gradient_index(ux.astype(np.uint32)[None, :], uy.astype(np.uint32)[:, None], s)
    gx = scale * _GX[k]  # (len(uy), len(ux))
    gy = scale * _GY[k]
    u = _fade(fx)
    v = _fade(fy)
    c0 = np.searchsorted(ux, ix)
    c1 = np.searchsorted(ux, ix + 1)
    # Per lattice row: x-blend of the two corner columns (see module docstring).
    ha = gx[:, c0] * ((1.0 - u) * fx) + gx[:, c1] * (u * (fx - 1.0))
    hb = gy[:, c0] * (1.0 - u) + gy[:, c1] * u
    jr = np.searchsorted(uy, iy)
    jr1 = np.searchsorted(uy, iy + 1)
    w0 = (1.0 - v)[:, None]
    w1 = v[:, None]
    accumulate = out is not None
    if out is None:
        out = np.empty((ys.size, xs.size), dtype=np.float64)
    rows = max(1, _CHUNK // max(1, xs.size))
    for a in range(0, ys.size, rows):
        sl = slice(a, a + rows)
        j = jr[sl]
        j1 = jr1[sl]
        o = out[sl]
        if accumulate:
            o += w0[sl] * ha[j]
        else:
            np.multiply(w0[sl], ha[j], out=o)
        o += (w0[sl] * fy[sl, None]) * hb[j]
        o += w1[sl] * ha[j1]
        o += (w1[sl] * (fy[sl, None] - 1.0)) * hb[j1]
    return out


def octave_plan(*, amplitude_m: float, hurst: float, max_wavelength_m: float,
                min_wavelength_m: float, seed: int) -> list[tuple[float, float, float, float, int]]:
    """Octaves of the fBm: ``(wavelength_m, amplitude_m, offset_x, offset_y, seed)``.

    Wavelengths are ``max_wavelength_m / 2**i`` for every ``i`` with a
    wavelength >= ``min_wavelength_m``; amplitudes follow
    ``amplitude_m * (wavelength / max_wavelength) ** hurst``. Depends only on the
    spec and seed, never on where the terrain is sampled.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0xF8]))
    plan = []
    lam = float(max_wavelength_m)
    while lam >= min_wavelength_m * (1 - 1e-12):
        ox, oy = rng.uniform(0.0, 1024.0, size=2)
        plan.append((lam, amplitude_m * (lam / max_wavelength_m) ** hurst, float(ox), float(oy),
                     int(rng.integers(0, 2**63))))
        lam /= 2.0
    return plan


def fbm(x, y, plan) -> np.ndarray:
    """Sum of the octaves in ``plan`` (see :func:`octave_plan`) at points (metres)."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    out = np.zeros(x.shape, dtype=np.float64)
    for lam, amp, ox, oy, s in plan:
        out += amp * gradient_noise(x / lam + ox, y / lam + oy, seed=s,
                                    float32=amp < F32_AMPLITUDE_M)
    return out


def fbm_grid(xs, ys, plan) -> np.ndarray:
    """:func:`fbm` on the grid ``ys[:, None] x xs[None, :]``; shape (ny, nx).

    Octaves whose lattice is finer than the grid fall back to the point path.
    """
    xs = np.asarray(xs, dtype=np.float64).ravel()
    ys = np.asarray(ys, dtype=np.float64).ravel()
    out = np.zeros((ys.size, xs.size), dtype=np.float64)
    for lam, amp, ox, oy, s in plan:
        gx = xs / lam + ox
        gy = ys / lam + oy
        # Lattice nodes touched (upper bound: distinct cells x 2 per axis).
        nodes = (np.unique(np.floor(gx)).size + 1) * (np.unique(np.floor(gy)).size + 1)
        if nodes <= 0.3 * out.size:
            gradient_noise_grid(gx, gy, seed=s, scale=amp, out=out)
        else:
            out += amp * gradient_noise(gx[None, :], gy[:, None], seed=s,
                                        float32=amp < F32_AMPLITUDE_M)
    return out
