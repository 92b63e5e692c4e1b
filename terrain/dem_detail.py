"""Sub-resolution detail for DEM terrains: the spec and the roughness continuation.

A real DTM (HiRISE, LOLA, ...) resolves nothing below a couple of its pixels.
:class:`DEMDetailSpec` says what :class:`~landsafe.terrain.dem.DEMTerrain`
adds below that scale, all seeded: fBm detail, small craters, rocks and a
procedural albedo (see the DEMTerrain docstring for how each is drawn).

Example (TOML, every key optional)::

    [noise]
    amplitude_m = "auto"      # continued from the DEM's own roughness
    hurst = "auto"
    min_wavelength_m = 0.25
    [craters]
    density_per_km2 = 500     # N(>= min_diameter_m) per km^2
    min_diameter_m = 2
    [rocks]
    abundance = 0.08

Roughness continuation (``amplitude_m`` / ``hurst`` = "auto")
-------------------------------------------------------------
The site is modelled as one fBm (the octave sum of
:func:`~landsafe.terrain.noise.fbm`) whose octaves, at wavelengths
``lambda_k = lambda_top 2**k``, have amplitudes ``a0 (lambda_k /
lambda_top)**H``: the octaves ``k >= 1`` are what the DEM resolves, the
octaves ``k <= 0`` (``lambda_top`` = 1 DEM pixel by default, down to
``min_wavelength_m``) are the added detail. The DEM gives ``a0`` and ``H``
through its structure function (RMS height difference at a lag, Shepard et
al. 2001, "deviogram")::

    nu(L)**2 = < (z(p + L) - z(p))**2 > - < z(p + L) - z(p) >**2

(the mean difference is removed: a regional plane does not count), measured
on the raster along both axes at lags of 2 and 8 pixels (lag 1 is skipped:
DTMs are smoothed at the pixel scale), NaN pairs skipped, on at most the
central 1024 x 1024 samples. The model's structure function is exact for
independent octaves: ``nu(L)**2 = sum_k a_k**2 g(L / lambda_k)`` with ``g``
the structure function of unit gradient noise (tabulated once by Monte
Carlo, :func:`unit_noise_stats`). ``H`` is the root of
``nu_model(8 px) / nu_model(2 px) = nu_dem(8 px) / nu_dem(2 px)`` in
``[HURST_MIN, HURST_MAX]`` (clamped), then ``a0 = nu_dem(2 px) /
nu_model(2 px; a0 = 1)``. A raster too small for the 8 px lag (fewer than 9
samples along an axis) gets ``H = 0.8`` (the procedural default); one too
small for 2 px, or without relief, gets no detail (``a0 = 0``). A DEM that is
a sample of such an fBm gets its own ``a0`` and ``H`` back (tested: within
0.06 in H and 10 % in a0); any other DEM gets the fBm with the same
roughness at 2 and 8 pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from landsafe.terrain.config import (
    ConfigError,
    bounds,
    from_mapping,
    load_toml,
    to_mapping,
    validate,
)
from landsafe.terrain.noise import fbm, gradient_noise
from landsafe.terrain.spec import RockSpec

__all__ = [
    "HURST_MIN",
    "HURST_MAX",
    "DEMNoiseSpec",
    "DEMCraterSpec",
    "DEMDetailSpec",
    "unit_noise_stats",
    "structure_function",
    "model_structure_function",
    "estimate_roughness",
    "detail_slope_rms_deg",
]

#: Range of the Hurst exponent the auto estimate may return.
HURST_MIN, HURST_MAX = 0.05, 1.0
#: Lags (DEM pixels) of the auto estimate.
_LAG_A, _LAG_B = 2, 8
_WINDOW = 1024


@dataclass
class DEMNoiseSpec:
    """fBm detail below the DEM's resolution (octaves as in :class:`NoiseSpec`).

    Octave wavelengths ``max_wavelength_m / 2**i`` down to ``min_wavelength_m``,
    amplitudes ``amplitude_m (wavelength / max_wavelength_m)**hurst``.
    ``None`` (TOML: "auto") means: ``amplitude_m`` and ``hurst`` continued from
    the DEM (module docstring), ``max_wavelength_m`` = one DEM pixel
    (``max(dx, dy)``).

    Why one pixel: an octave's "wavelength" is the lattice spacing of its
    gradient noise, which is zero at every lattice node, so the octave is a
    field of bumps one lattice cell wide, an effective (full-cycle) wavelength
    of about two cells. A one-pixel lattice thus puts the top octave at the
    DEM's Nyquist wavelength (2 pixels); a two-pixel lattice would add bumps
    the DEM resolves (block means over DEM cells keep ~70 % of its RMS,
    against ~35 % for one pixel; measured).
    """

    enabled: bool = True
    amplitude_m: float | None = field(default=None, metadata=bounds(0.0, 1e4))
    hurst: float | None = field(default=None, metadata=bounds(0.0, 1.5))
    max_wavelength_m: float | None = field(default=None, metadata=bounds(1e-3, 1e6))
    min_wavelength_m: float = field(default=0.25, metadata=bounds(1e-3, 1e6))
    #: Cap on the RMS slope (deg) the detail alone adds over 1 m baselines when
    #: ``amplitude_m`` is auto (0: no cap). Continuing a coarse DEM's spectrum over
    #: two decades or more of scale (a 75 m SRTM-class DEM down to 0.25 m) makes
    #: metre-scale slopes of 30 deg and more, which no landing site has: the auto
    #: amplitude is scaled down to this cap. 12 deg is a rough plain at 1 m (an
    #: assumption, between the few degrees of smooth Mars landing sites and the
    #: 15 deg mission slope limits); a stated amplitude is never capped.
    max_slope_rms_deg: float = field(default=12.0, metadata=bounds(0.0, 80.0))

    def __post_init__(self):
        validate(self, _path="noise")


@dataclass
class DEMCraterSpec:
    """Small craters (profile and size law as :class:`CraterSpec`).

    ``density_per_km2`` is the cumulative density ``N(>= min_diameter_m)`` per
    km**2 of the untruncated power law ``N(>= D) ~ D**-slope``; the number
    drawn over an area ``A`` (km**2) is Poisson with mean ``density_per_km2 A
    (1 - (max_diameter_m / min_diameter_m)**-slope)``, so it scales with the
    window and does not change with the DEM resolution (which sets the default
    ``max_diameter_m``: 3 DEM pixels, larger craters being in the DEM itself).
    The default 500 / km**2 at D >= 2 m (20 / km**2 at D >= 10 m) is a few per
    cent of the empirical saturation ``N(>= D) ~ 0.04 D**-2`` m**-2: a Mars-like
    young plain. None are drawn when ``max <= min``.
    """

    enabled: bool = True
    density_per_km2: float = field(default=500.0, metadata=bounds(0.0, 1e7))
    min_diameter_m: float = field(default=2.0, metadata=bounds(0.1, 1e5))
    max_diameter_m: float | None = field(default=None, metadata=bounds(0.1, 1e5))
    slope: float = field(default=2.0, metadata=bounds(0.5, 5.0))
    depth_ratio: float = field(default=0.2, metadata=bounds(0.01, 0.5))
    rim_ratio: float = field(default=0.04, metadata=bounds(0.0, 0.2))
    jitter: float = field(default=0.1, metadata=bounds(0.0, 0.5))

    def __post_init__(self):
        validate(self, _path="craters")
        if self.rim_ratio >= self.depth_ratio:
            raise ConfigError(f"craters.rim_ratio = {self.rim_ratio!r} must be < "
                              f"craters.depth_ratio = {self.depth_ratio!r}")

    def diameter_range(self, pixel_m: float) -> tuple[float, float]:
        """``(min, max)`` diameters (m) for a DEM of pixel ``pixel_m`` (m)."""
        hi = 3.0 * pixel_m if self.max_diameter_m is None else self.max_diameter_m
        return self.min_diameter_m, hi

    def expected_count(self, area_m2: float, pixel_m: float) -> float:
        """Expected crater count over ``area_m2`` (m**2) for a DEM of pixel ``pixel_m``."""
        lo, hi = self.diameter_range(pixel_m)
        if not self.enabled or hi <= lo:
            return 0.0
        return self.density_per_km2 * area_m2 * 1e-6 * (1.0 - (hi / lo) ** -self.slope)


@dataclass
class DEMDetailSpec:
    """What a :class:`DEMTerrain` adds below the DEM's resolution (with a seed).

    ``region_m`` = ``(x_min, x_max, y_min, y_max)`` (m, terrain frame) where
    craters and rocks are drawn. Default: the square of side ``region_size_m``
    (2048 m) centred on the DEM window's centre, inside the DEM's extent: small
    craters and rocks matter where the lander looks closely (tier 3 sees well under
    1 km), and over a whole 30 km DTM the default crater density alone would be
    half a million craters (``region_size_m = 0``: the whole extent). The rock fields'
    ``field_x_m`` / ``field_y_m`` (and the drawn fields' region) are taken
    relative to the centre of that region, so the default is a 300 m field at
    abundance 0.08 (the procedural terrain's Mars-like default) in the middle
    of the DEM; rocks falling outside the region are dropped. ``albedo_*``:
    the procedural albedo field's range (used when no albedo map or constant
    albedo is given and ``albedo_enabled``). Defaults are Mars-like.
    """

    noise: DEMNoiseSpec = field(default_factory=DEMNoiseSpec)
    craters: DEMCraterSpec = field(default_factory=DEMCraterSpec)
    rocks: RockSpec = field(default_factory=RockSpec)
    albedo_enabled: bool = True
    albedo_min: float = field(default=0.10, metadata=bounds(0.0, 1.0))
    albedo_max: float = field(default=0.35, metadata=bounds(0.0, 1.0))
    region_m: tuple[float, float, float, float] | None = None
    region_size_m: float = field(default=2048.0, metadata=bounds(0.0, 1e7))

    def __post_init__(self):
        validate(self)
        if self.albedo_min > self.albedo_max:
            raise ConfigError(f"albedo_min = {self.albedo_min!r} must be <= albedo_max = "
                              f"{self.albedo_max!r}")
        if self.region_m is not None:
            r = tuple(float(v) for v in self.region_m)
            if len(r) != 4 or not (r[0] < r[1] and r[2] < r[3]) or not all(map(math.isfinite,
                                                                                r)):
                raise ConfigError(f"region_m = {self.region_m!r}: expected "
                                  "(x_min, x_max, y_min, y_max) with x_min < x_max, "
                                  "y_min < y_max")
            self.region_m = r

    @classmethod
    def from_mapping(cls, data) -> DEMDetailSpec:
        """Build and validate from a plain mapping (parsed TOML; "auto" = None)."""
        return from_mapping(cls, _auto_to_none(data))

    @classmethod
    def from_toml(cls, path: str | Path) -> DEMDetailSpec:
        return cls.from_mapping(load_toml(path))

    def to_dict(self) -> dict:
        """Plain, JSON- and TOML-able dict (None written as "auto" or left out)."""
        d = to_mapping(self)
        for sec, key in _AUTO_KEYS:
            if d[sec][key] is None:
                d[sec][key] = "auto"
        if d["rocks"]["count"] is None:
            del d["rocks"]["count"]
        if d["region_m"] is None:
            del d["region_m"]
        else:
            d["region_m"] = list(d["region_m"])
        return d


_AUTO_KEYS = (("noise", "amplitude_m"), ("noise", "hurst"), ("noise", "max_wavelength_m"),
              ("craters", "max_diameter_m"))


def _auto_to_none(data):
    if not isinstance(data, dict):
        return data
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for sec, key in _AUTO_KEYS:
        if isinstance(data.get(sec), dict) and data[sec].get(key) == "auto":
            data[sec][key] = None
    return data


# -- roughness -----------------------------------------------------------------

@lru_cache(maxsize=1)
def unit_noise_stats() -> tuple[float, np.ndarray, np.ndarray]:
    """``(var, s, g)``: variance of unit gradient noise and its structure function.

    ``g[k] = < (n(p + s_k e) - n(p))**2 >`` (e the x or y unit vector, pooled)
    at lags ``s_k`` (lattice units, log-spaced 2**-10 .. 2**6); beyond, ``g``
    is ``2 var``. Monte Carlo over 40,000 fixed random points and 8 seeds
    (relative error ~1 %); computed once per process.
    """
    rng = np.random.default_rng(20261215)
    n = 40_000
    px, py = rng.uniform(0.0, 4096.0, (2, n))
    seeds = np.arange(n) % 8
    base = np.empty(n)
    for s in range(8):
        m = seeds == s
        base[m] = gradient_noise(px[m], py[m], seed=s)
    lags = 2.0 ** np.arange(-10.0, 6.01, 0.5)
    g = np.empty(lags.size)
    for k, lag in enumerate(lags):
        acc = 0.0
        for s in range(8):
            m = seeds == s
            ax = gradient_noise(px[m] + lag, py[m], seed=s) - base[m]
            ay = gradient_noise(px[m], py[m] + lag, seed=s) - base[m]
            acc += float(np.sum(ax * ax) + np.sum(ay * ay))
        g[k] = acc / (2 * n)
    return float(np.mean(base * base)), lags, g


def _g(s: np.ndarray) -> np.ndarray:
    var, lags, g = unit_noise_stats()
    s = np.asarray(s, dtype=np.float64)
    ls = np.log(np.maximum(s, 1e-300))
    # log-log interpolation (g ~ s**2 below the table), 2 var above it
    out = np.exp(np.interp(ls, np.log(lags), np.log(g)))
    small = s < lags[0]
    out = np.where(small, g[0] * (s / lags[0]) ** 2, out)
    return np.where(s > lags[-1], 2.0 * var, out)


def model_structure_function(lag_m, *, amplitude_m: float, hurst: float,
                             wavelengths_m) -> np.ndarray:
    """``nu(L)`` (m) of an fBm with octaves at ``wavelengths_m`` (first = top, amplitude
    ``amplitude_m``; the others ``amplitude_m (lambda / lambda_top)**hurst``)."""
    lam = np.asarray(wavelengths_m, dtype=np.float64)
    a2 = (amplitude_m * (lam / lam[0]) ** hurst) ** 2
    lag = np.asarray(lag_m, dtype=np.float64)
    return np.sqrt(np.sum(a2 * _g(lag[..., None] / lam), axis=-1))


def structure_function(z: np.ndarray, lag_px: int) -> tuple[float, float, int, int]:
    """Detrended mean squared differences of a raster at ``lag_px`` along x and y.

    Returns ``(nu2_x, nu2_y, n_x, n_y)``: ``nu2 = <d**2> - <d>**2`` (m**2) of the
    differences ``d`` between samples ``lag_px`` apart along columns (x) and
    rows (y), NaN pairs skipped, and the numbers of pairs.
    """
    out = []
    for d in (z[:, lag_px:] - z[:, :-lag_px], z[lag_px:, :] - z[:-lag_px, :]):
        d = d[np.isfinite(d)]
        out.append((float(np.mean(d * d) - np.mean(d) ** 2) if d.size else math.nan, d.size))
    return out[0][0], out[1][0], out[0][1], out[1][1]


def estimate_roughness(z: np.ndarray, *, dx: float, dy: float, top_wavelength_m: float,
                       hurst: float | None = None) -> dict:
    """The fBm continuation of a DEM's roughness (module docstring).

    Parameters
    ----------
    z : ndarray, shape (ny, nx)
        The DEM (m), row 0 south; NaN = no data.
    dx, dy : float
        Pixel spacing (m).
    top_wavelength_m : float
        Wavelength of the detail's top octave (m); the DEM's octaves are
        ``top_wavelength_m * 2**k``, ``k >= 1``, up to the DEM's size.
    hurst : float, optional
        A stated Hurst exponent (only ``a0`` is then estimated).

    Returns
    -------
    dict with ``amplitude_m`` (a0, m), ``hurst``, ``nu_m`` (the DEM's pooled
    ``nu`` at lags 2 and 8 px, m) and ``resolved_wavelengths_m``.
    """
    ny, nx = z.shape
    j0, i0 = max(0, (ny - _WINDOW) // 2), max(0, (nx - _WINDOW) // 2)
    w = z[j0:j0 + _WINDOW, i0:i0 + _WINDOW]
    size = max(nx * dx, ny * dy)
    lam = [top_wavelength_m * 2.0]
    while lam[-1] * 2.0 <= size:
        lam.append(lam[-1] * 2.0)
    lam = np.array([top_wavelength_m] + lam)  # top detail octave first (amplitude a0)

    def pooled(lag):
        vx, vy, cx, cy = structure_function(w, lag) if min(w.shape) > lag else (
            math.nan, math.nan, 0, 0)
        return vx, vy, cx, cy

    meas, weights = {}, {}
    for lag in (_LAG_A, _LAG_B):
        vx, vy, cx, cy = pooled(lag)
        tot = (cx if math.isfinite(vx) else 0) + (cy if math.isfinite(vy) else 0)
        meas[lag] = math.sqrt((np.nan_to_num(vx) * cx + np.nan_to_num(vy) * cy) / tot) \
            if tot else math.nan
        weights[lag] = (cx / tot, cy / tot) if tot else (0.5, 0.5)

    def model(lag, h):  # resolved octaves only (k >= 1), a0 = 1, pooled like the data
        wx, wy = weights[lag]
        nxm = model_structure_function(lag * dx, amplitude_m=1.0, hurst=h,
                                       wavelengths_m=lam) if wx else 0.0
        nym = model_structure_function(lag * dy, amplitude_m=1.0, hurst=h,
                                       wavelengths_m=lam) if wy else 0.0
        # drop the top (detail) octave from the sum: it is not in the DEM
        gx = _g(lag * dx / lam[0]) if wx else 0.0
        gy = _g(lag * dy / lam[0]) if wy else 0.0
        return math.sqrt(max(wx * (nxm ** 2 - gx) + wy * (nym ** 2 - gy), 0.0))

    if hurst is None:
        a, b = meas[_LAG_A], meas[_LAG_B]
        if math.isfinite(a) and math.isfinite(b) and a > 0:
            rho = b / a
            lo, hi = HURST_MIN, HURST_MAX
            rlo, rhi = model(_LAG_B, lo) / model(_LAG_A, lo), model(_LAG_B, hi) / model(_LAG_A,
                                                                                      hi)
            if rho <= rlo:
                hurst = lo
            elif rho >= rhi:
                hurst = hi
            else:
                for _ in range(40):  # the ratio increases with H: bisection
                    mid = 0.5 * (lo + hi)
                    if model(_LAG_B, mid) / model(_LAG_A, mid) < rho:
                        lo = mid
                    else:
                        hi = mid
                hurst = 0.5 * (lo + hi)
        else:
            hurst = 0.8
    a = meas[_LAG_A]
    amp = a / model(_LAG_A, hurst) if math.isfinite(a) and a > 0 else 0.0
    return {"amplitude_m": float(amp), "hurst": float(hurst),
            "nu_m": {f"{_LAG_A}px": meas[_LAG_A], f"{_LAG_B}px": meas[_LAG_B]},
            "resolved_wavelengths_m": [float(v) for v in lam[1:]]}


def detail_slope_rms_deg(plan, *, baseline_m: float = 1.0, n: int = 4096) -> float:
    """RMS slope (deg) of an fBm ``plan`` over ``baseline_m`` baselines (sampled, fixed points).

    ``tan(slope) = |z(p + b u) - z(p)| / b`` for ``n`` points ``p`` and unit
    directions ``u`` drawn from a fixed stream (the same for every plan), so
    the value is deterministic. The fBm is linear in its amplitude: scaling
    the amplitude by ``k`` scales ``tan(slope)`` by ``k``.
    """
    if not plan:
        return 0.0
    rng = np.random.default_rng(20261215)
    p = rng.uniform(-1e4, 1e4, (2, n))
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    z0 = fbm(p[0], p[1], plan)
    z1 = fbm(p[0] + baseline_m * np.cos(a), p[1] + baseline_m * np.sin(a), plan)
    return math.degrees(math.atan(float(np.sqrt(np.mean(((z1 - z0) / baseline_m) ** 2)))))
