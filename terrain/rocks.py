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
from scipy import integrate

__all__ = [
    "golombek_q",
    "cumulative_fractional_area",
    "rock_number_density",
    "rocks_per_m2",
    "sample_rock_diameters",
    "sample_rocks",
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


def sample_rocks(spec, rng: np.random.Generator) -> dict:
    """Positions, diameters, heights and outlines of the rocks of a RockSpec.

    Returns a dict of arrays ``x, y, diameter, height, rotation`` and a list
    ``outline`` of tuples.
    """
    area = spec.field_size_m ** 2
    if spec.count is not None:
        n = int(spec.count)
    else:
        n = int(rng.poisson(rocks_per_m2(spec.abundance, spec.min_diameter_m,
                                         spec.max_diameter_m) * area))
    half = 0.5 * spec.field_size_m
    x = spec.field_x_m + rng.uniform(-half, half, n)
    y = spec.field_y_m + rng.uniform(-half, half, n)
    d = sample_rock_diameters(n, spec.abundance, spec.min_diameter_m, spec.max_diameter_m, rng)
    burial = rng.uniform(spec.burial_min, spec.burial_max, n)
    height = (1.0 - burial) * d
    rotation = rng.uniform(0.0, 2.0 * np.pi, n)
    facets = rng.integers(spec.facets_min, spec.facets_max + 1, n)
    # "Quantized" spheres: the outline is a polygon of a few facets whose vertex
    # radii are perturbed (factor in [1 - p, 1 + p]).
    raw = rng.uniform(-spec.perturbation, spec.perturbation, (n, spec.facets_max)) + 1.0
    outline = [tuple(float(v) for v in raw[i, :facets[i]]) for i in range(n)]
    return {"x": x, "y": y, "diameter": d, "height": height, "rotation": rotation,
            "outline": outline}
