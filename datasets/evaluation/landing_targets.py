"""How safe the planned touchdown targets of a recipe are, measured without rendering.

A landing run with no hazard avoidance touches down at the planned target
(:func:`~landsafe.datasets.sampling.draw_target`) give or take its dispersion.
:func:`planned_target_safety` rebuilds every terrain of a recipe exactly as the
dataset builder does (:class:`~landsafe.datasets.renderer.MitsubaRenderer`: the
drawn :class:`~landsafe.terrain.TerrainSpec` on the terrain's seed), draws each
descent's target, and judges the true footprints around it with
:func:`~landsafe.terrain.truth.safety_raster`: one raster of spacing
``D_f / 6`` (the footprint sample spacing: the shared tensor lattice) centred on
the target and reaching ``search_m + margin_m`` from it.

Per descent it reports whether the footprint at the target itself is safe (and
which causes fail there), the **no-avoidance success** ``disc_safe_fraction``
(share of raster positions within ``dispersion_m`` of the target that are
safe: the success probability of a touchdown uniform in that disc), and the
distance to the nearest **safe site**: a position whose every raster neighbour
within ``margin_m`` is safe, so that a touchdown that far off it is still safe.
:func:`summarize_target_safety` gives the per-split means.
"""

from __future__ import annotations

import math

import numpy as np

from landsafe.datasets.plan import plan_samples
from landsafe.datasets.recipe import SPLITS, Recipe, lander_spec, load_recipe
from landsafe.datasets.sampling import draw_target, recipe_terrain
from landsafe.terrain.config import ConfigError
from landsafe.terrain.tables import CAUSES
from landsafe.terrain.truth import safety_raster

__all__ = ["planned_target_safety", "summarize_target_safety", "descent_tasks"]


def descent_tasks(recipe: Recipe, split: str | None = None) -> list:
    """The first frame's task of every descent (of ``split``, or all), in plan order."""
    if split is not None and split not in SPLITS:
        raise ConfigError(f"split = {split!r}: expected one of {', '.join(SPLITS)}")
    return [t for t in plan_samples(recipe)
            if t.frame == 0 and (split is None or t.split == split)]


def _disc(radius_px: float) -> np.ndarray:
    a = int(math.floor(radius_px + 1e-9))
    o = np.arange(-a, a + 1)
    return o[None, :] ** 2 + o[:, None] ** 2 <= radius_px ** 2 + 1e-9


def _erode(safe: np.ndarray, radius_px: float) -> np.ndarray:
    """Positions whose every neighbour within ``radius_px`` is safe (outside = unsafe)."""
    disc = _disc(radius_px)
    a = disc.shape[0] // 2
    pad = np.pad(safe, a, constant_values=False)
    out = np.ones_like(safe)
    for dy, dx in zip(*np.nonzero(disc), strict=True):
        out &= pad[dy:dy + safe.shape[0], dx:dx + safe.shape[1]]
    return out


def planned_target_safety(recipe: Recipe | str, split: str | None = None, *,
                          dispersion_m: float = 3.0, search_m: float = 50.0,
                          margin_m: float = 2.0, max_terrains: int | None = None) -> list[dict]:
    """True safety around every planned touchdown target of a recipe (no rendering).

    Parameters
    ----------
    recipe : Recipe or str
        A recipe, or a path / shipped name for :func:`load_recipe`.
    split : {"train", "val", "test"}, optional
        Only that split's descents (default: all).
    dispersion_m : float
        Radius (m) of the touchdown disc of ``disc_safe_fraction``.
    search_m, margin_m : float
        Safe sites are searched within ``search_m`` of the target; a site needs
        every position within ``margin_m`` of it safe (m).
    max_terrains : int, optional
        Only the first that many terrains (of the split), for quick samples.

    Returns
    -------
    list of dict, one per descent in plan order
        ``split``, ``terrain``, ``descent``, ``target_x_m``, ``target_y_m``;
        ``safe`` and the causes ``slope``, ``roughness``, ``rock``, ``crater``
        (bool, at the target itself); ``disc_safe_fraction`` (no-avoidance
        success); ``nearest_safe_site_m`` and ``safe_site_x_m``, ``safe_site_y_m``
        (distance and place of the nearest safe site, m; NaN if none within
        ``search_m``; ties go to the southernmost, then westernmost);
        ``safe_site`` (bool: one within ``search_m``); ``area_safe_fraction``
        (share of safe positions within ``search_m``).
    """
    recipe = load_recipe(recipe) if not isinstance(recipe, Recipe) else recipe
    for name, v in (("dispersion_m", dispersion_m), ("search_m", search_m),
                    ("margin_m", margin_m)):
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"{name} = {v!r}: expected a number >= 0 (m)")
    lander = lander_spec(recipe)
    spacing = lander.footprint_diameter_m / 6.0  # the footprint sample spacing: one lattice
    half = int(math.ceil((max(search_m, dispersion_m) + margin_m) / spacing))
    o = np.arange(-half, half + 1) * spacing
    dist = np.hypot(o[None, :], o[:, None])
    rows: list[dict] = []
    terrain_key, terrain = None, None
    seen_terrains: list[int] = []
    for task in descent_tasks(recipe, split):
        if task.terrain not in seen_terrains:
            if max_terrains is not None and len(seen_terrains) >= max_terrains:
                break
            seen_terrains.append(task.terrain)
        if terrain_key != task.terrain:
            terrain, terrain_key = recipe_terrain(recipe, task), task.terrain
        tx, ty = draw_target(recipe, task)
        ras = safety_raster(terrain, tx + o[0], ty + o[0], spacing,
                            2 * half + 1, 2 * half + 1, lander)
        safe = ras["safe"]
        site = _erode(safe, margin_m / spacing) & (dist <= search_m + 1e-9)
        near, sx, sy = float("nan"), float("nan"), float("nan")
        if site.any():
            k = np.flatnonzero(site.ravel())[np.argmin(dist[site])]
            j, i = divmod(int(k), site.shape[1])
            near, sx, sy = float(dist[j, i]), tx + o[i], ty + o[j]
        row = {"split": task.split, "terrain": task.terrain, "descent": task.descent,
               "target_x_m": float(tx), "target_y_m": float(ty),
               "safe": bool(safe[half, half]),
               **{c: bool(ras[c][half, half]) for c in CAUSES},
               "disc_safe_fraction": float(safe[dist <= dispersion_m + 1e-9].mean()),
               "area_safe_fraction": float(safe[dist <= search_m + 1e-9].mean()),
               "nearest_safe_site_m": near, "safe_site_x_m": sx, "safe_site_y_m": sy,
               "safe_site": bool(site.any())}
        rows.append(row)
    return rows


def summarize_target_safety(rows: list[dict]) -> dict[str, dict]:
    """Per split (and ``all``): descents, mean no-avoidance success (disc and at the
    target), safe-site availability, mean safe area and the share failing each cause."""
    out = {}
    for name in (*SPLITS, "all"):
        sel = [r for r in rows if name == "all" or r["split"] == name]
        if not sel:
            continue
        near = [r["nearest_safe_site_m"] for r in sel if r["safe_site"]]
        out[name] = {
            "descents": len(sel),
            "success_disc": float(np.mean([r["disc_safe_fraction"] for r in sel])),
            "success_at_target": float(np.mean([r["safe"] for r in sel])),
            "safe_site_available": float(np.mean([r["safe_site"] for r in sel])),
            "nearest_safe_site_median_m": float(np.median(near)) if near else float("nan"),
            "area_safe_fraction": float(np.mean([r["area_safe_fraction"] for r in sel])),
            **{f"{c}_at_target": float(np.mean([r[c] for r in sel])) for c in CAUSES},
        }
    return out
