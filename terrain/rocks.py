"""Rock size-frequency model (Golombek & Rapp 1997) and rock sampling.

The cumulative fractional area covered by rocks of diameter >= D is

    F_k(D) = k exp(-q D),   q(k) = 1.79 + 0.152 / k,

with k the total rock abundance (DESIGN.md). The area covered by rocks with
diameters in [D, D + dD] is -F_k'(D) dD = k q exp(-q D) dD; one rock of
diameter D covers pi D**2 / 4, so the number density of rocks per m**2 per m
of diameter is

    n(D) = 4 k q exp(-q D) / (pi D**2).

Diameters in [d_min, d_max] are drawn from n(D) normalised (exactly, by
rejection from the truncated D**-2 law with acceptance exp(-q (D - d_min))).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "golombek_q",
    "cumulative_fractional_area",
    "rock_number_density",
    "rocks_per_m2",
    "sample_rock_diameters",
    "sample_rocks",
    "draw_rock_fields",
]


def golombek_q(k: float) -> float:
    """Decay constant q(k) = 1.79 + 0.152 / k (1/m)."""
    return 1.79 + 0.152 / k


def cumulative_fractional_area(d, k: float) -> np.ndarray:
    """F_k(D): fraction of the surface covered by rocks of diameter >= D (m)."""
    return k * np.exp(-golombek_q(k) * np.asarray(d, dtype=np.float64))


def rock_number_density(d, k: float) -> np.ndarray:
    """n(D): rocks per m**2 per m of diameter at diameter D (m)."""
    q = golombek_q(k)
    d = np.asarray(d, dtype=np.float64)
    return 4.0 * k * q * np.exp(-q * d) / (np.pi * d * d)


def rocks_per_m2(k: float, d_min: float, d_max: float) -> float:
    """Expected number of rocks per m**2 with diameters in [d_min, d_max]."""
    from scipy import integrate  # here, not at the top: reading a dataset needs no scipy

    val, _ = integrate.quad(lambda d: float(rock_number_density(d, k)), d_min, d_max,
                            limit=200)
    return float(val)


def sample_rock_diameters(n: int, k: float, d_min: float, d_max: float,
                          rng: np.random.Generator) -> np.ndarray:
    """Draw ``n`` diameters (m) from the truncated Golombek-Rapp number density."""
    q = golombek_q(k)
    out = np.empty(0)
    a, b = 1.0 / d_min, 1.0 / d_max
    while out.size < n:
        m = max(64, int(1.5 * (n - out.size)) + 16)
        d = 1.0 / (a - rng.random(m) * (a - b))  # pdf ~ D**-2 on [d_min, d_max]
        keep = rng.random(m) < np.exp(-q * (d - d_min))
        out = np.concatenate([out, d[keep]])
    return out[:n]


def draw_rock_fields(spec, rng: np.random.Generator) -> list[dict]:
    """The ``field_count`` drawn rock fields of a RockSpec: ``x, y, size`` (m), ``abundance``."""
    n = int(spec.field_count)
    if n == 0:
        return []
    half = 0.5 * spec.field_region_m
    x, y = rng.uniform(-half, half, n), rng.uniform(-half, half, n)
    size = rng.uniform(spec.field_size_min_m, spec.field_size_max_m, n)
    k = rng.uniform(spec.field_abundance_min, spec.field_abundance_max, n)
    return [{"x": float(x[i]), "y": float(y[i]), "size": float(size[i]),
             "abundance": float(k[i])} for i in range(n)]


def _field_rocks(rng, x0, y0, size, k, spec, n=None):
    """Centres and diameters of the rocks of one square field (Poisson count unless ``n``)."""
    if n is None:
        n = int(rng.poisson(rocks_per_m2(k, spec.min_diameter_m, spec.max_diameter_m)
                            * size * size))
    half = 0.5 * size
    x = x0 + rng.uniform(-half, half, n)
    y = y0 + rng.uniform(-half, half, n)
    return x, y, sample_rock_diameters(n, k, spec.min_diameter_m, spec.max_diameter_m, rng)


def sample_rocks(spec, rng: np.random.Generator) -> dict:
    """Positions, diameters, heights and outlines of the rocks of a RockSpec.

    The main field first, then the drawn fields (:func:`draw_rock_fields`),
    all from ``rng``; a spec without drawn fields makes exactly the rocks it
    made before they existed.

    Returns a dict of arrays ``x, y, diameter, height, rotation``, a list
    ``outline`` of tuples and ``fields``: every field as ``x, y, size`` (m),
    ``abundance`` (the main field first, when it has a size).
    """
    main = {"x": float(spec.field_x_m), "y": float(spec.field_y_m),
            "size": float(spec.field_size_m), "abundance": float(spec.abundance)}
    x, y, d = _field_rocks(rng, main["x"], main["y"], main["size"], spec.abundance, spec,
                           n=None if spec.count is None else int(spec.count))
    fields = [main] if main["size"] > 0 else []
    drawn = draw_rock_fields(spec, rng)
    if drawn:
        parts = [(x, y, d)] + [_field_rocks(rng, f["x"], f["y"], f["size"], f["abundance"], spec)
                               for f in drawn]
        x, y, d = (np.concatenate(a) for a in zip(*parts, strict=True))
        fields += drawn
    n = x.size
    burial = rng.uniform(spec.burial_min, spec.burial_max, n)
    height = (1.0 - burial) * d
    rotation = rng.uniform(0.0, 2.0 * np.pi, n)
    facets = rng.integers(spec.facets_min, spec.facets_max + 1, n)
    # "Quantized" spheres: the outline is a polygon of a few facets whose vertex
    # radii are perturbed (factor in [1 - p, 1 + p]).
    raw = rng.uniform(-spec.perturbation, spec.perturbation, (n, spec.facets_max)) + 1.0
    outline = [tuple(float(v) for v in raw[i, :facets[i]]) for i in range(n)]
    return {"x": x, "y": y, "diameter": d, "height": height, "rotation": rotation,
            "outline": outline, "fields": fields}
