"""Crater size-frequency sampling (power law) and crater parameters.

Cumulative number of craters with diameter >= D follows ``N(>=D) ~ D**-b``
(``b = slope``), truncated to ``[d_min, d_max]``; inverse-CDF sampling:
``D = (d_min**-b - u (d_min**-b - d_max**-b)) ** (-1/b)``. Depth (rim crest
to floor) ``depth_ratio * D`` and rim height ``rim_ratio * D`` (fresh simple
craters: 0.2 and 0.04, DESIGN.md), each times ``1 + jitter * U(-1, 1)``.
The bowl profile is :func:`landsafe.terrain.surface.crater_profile`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sample_crater_diameters", "sample_craters"]


def sample_crater_diameters(n: int, slope: float, d_min: float, d_max: float,
                            rng: np.random.Generator) -> np.ndarray:
    """Draw ``n`` diameters (m) from the truncated power law N(>=D) ~ D**-slope."""
    a, b = d_min ** -slope, d_max ** -slope
    return (a - rng.random(n) * (a - b)) ** (-1.0 / slope)


def sample_craters(spec, extent_m: float, rng: np.random.Generator) -> dict:
    """Crater centres, diameters, depths and rim heights for a CraterSpec (arrays)."""
    n = spec.count
    half = 0.5 * extent_m
    x = rng.uniform(-half, half, n)
    y = rng.uniform(-half, half, n)
    d = sample_crater_diameters(n, spec.slope, spec.min_diameter_m, spec.max_diameter_m, rng)
    depth = spec.depth_ratio * d * (1.0 + spec.jitter * rng.uniform(-1, 1, n))
    rim = spec.rim_ratio * d * (1.0 + spec.jitter * rng.uniform(-1, 1, n))
    rim = np.minimum(rim, 0.9 * depth)
    return {"x": x, "y": y, "diameter": d, "depth": depth, "rim_height": rim}
