"""The figures of one evaluation: which frames they show and what they are drawn on.

:func:`make_figures` picks one representative frame per tier
(:func:`representatives`), rebuilds its terrain (:func:`terrain_of`) to render
the relief in Mitsuba under the frame's own sun, and draws the paper's Figures
1 and 3-6 plus ROC, reliability and histogram figures through
:mod:`landsafe.datasets.evaluation.figures`.

What a figure has to do without (a terrain that cannot be rebuilt, no hazard
catalogue, Mitsuba unable to render) is appended to a ``notes`` list, which
the evaluation writes to ``metrics.json`` under ``warnings``, and said in the
figure's caption. Anything else is an error.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.aggregate import pool_cells
from landsafe.datasets.evaluation.figures import (
    figure_decision_fusion,
    figure_engine_maps,
    figure_features,
    figure_histograms,
    figure_reliability,
    figure_roc,
    render_terrain_view,
)
from landsafe.datasets.evaluation.results import FrameResult
from landsafe.datasets.sampling import terrain_from_record
from landsafe.fusion.names import ENGINES, SCORES, TIERS
from landsafe.terrain.catalogue import Catalogue
from landsafe.terrain.config import ConfigError
from landsafe.terrain.spec import TerrainSpec
from landsafe.terrain.terrain import Terrain

__all__ = ["representatives", "terrain_of", "catalogue_of", "make_figures"]


def _minority_share(f: FrameResult) -> float:
    """Share of the rarer class (safe or unsafe) among the frame's observed cells."""
    y = f.safe[f.observed]
    return float(min(y.mean(), 1 - y.mean())) if y.size else 0.0


def representatives(frames: list[FrameResult], groups: Mapping[str, str]) -> dict:
    """One frame per tier, all from the descent that covers the most tiers best.

    ``groups`` maps a sample id to its descent (``"<terrain>/<descent>"``); "best"
    is the frame with the most balanced safe / unsafe cells.
    """
    by_group: dict = defaultdict(lambda: defaultdict(list))
    for f in frames:
        by_group[groups.get(f.sample, "")][f.tier].append(f)
    best_group = max(by_group, key=lambda g: (len(by_group[g]), sum(
        max(_minority_share(f) for f in fs) for fs in by_group[g].values())))
    reps = {t: max(fs, key=_minority_share) for t, fs in by_group[best_group].items()}
    for tier in TIERS:  # tiers the chosen descent lacks: the best frame from anywhere
        cands = [f for f in frames if f.tier == tier]
        if tier not in reps and cands:
            reps[tier] = max(cands, key=_minority_share)
    return dict(sorted(reps.items()))


def terrain_of(sample, notes: list[str]) -> Terrain | None:
    """Rebuild the procedural terrain of a sample from its recorded spec and seed.

    None, with the reason appended to ``notes``, when the sample records no
    terrain spec or seed (a terrain that is not procedural) or when the recorded
    spec no longer validates.
    """
    name = sample.meta.get("terrain")
    record = sample.meta.get("terrain_model") or {}
    if record.get("kind") == "dem":
        try:
            return terrain_from_record(record)
        except (ConfigError, OSError, KeyError) as exc:
            notes.append(f"terrain {name}: its DEM cannot be read again ({exc}); "
                         "figures have no relief")
            return None
    spec = sample.meta.get("terrain_spec")
    seed = ((sample.meta.get("seeds") or {}).get("terrain") or {}).get("seed")
    if not spec or seed is None:
        notes.append(f"terrain {name}: the samples record no procedural terrain spec and "
                     "seed, so it cannot be rebuilt: figures have no relief and crater "
                     "detections are projected on each crater's recorded ground height")
        return None
    try:
        return Terrain(TerrainSpec.from_mapping(spec), seed=seed)
    except ConfigError as exc:
        notes.append(f"terrain {name}: its recorded spec does not validate ({exc}); "
                     "figures have no relief")
        return None


def catalogue_of(ds, sample, notes: list[str]) -> Catalogue | None:
    """The hazard catalogue of the sample's terrain; None (noted) when the dataset has none."""
    try:
        data = ds.catalogue(sample.terrain)
    except FileNotFoundError as exc:
        notes.append(f"terrain {sample.terrain}: no hazard catalogue ({exc.filename}); "
                     "detectors not scored, no hazards drawn")
        return None
    return Catalogue.from_dict(data)


def _heights(terrain, extent, n: int = 129) -> np.ndarray:
    x0, x1, y0, y1 = extent
    X, Y = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.asarray(terrain.height(X, Y), dtype=float)


def _sun_dir(meta: Mapping, sample_id: str) -> np.ndarray:
    """The frame's sun: the terrain-frame vector toward the sun in its meta (no default)."""
    sun = meta.get("sun")
    direction = sun.get("direction") if isinstance(sun, Mapping) else None
    if direction is None:
        raise ConfigError(f"sample {sample_id}: frame meta has no sun.direction; the terrain "
                          "cannot be shaded under the frame's sun")
    return np.asarray(direction, float)


def _relief(terrain, extent, meta, sample_id, notes, *, n: int = 129, **view):
    """:func:`render_terrain_view` of the terrain window, or None (noted) if Mitsuba fails."""
    heights = _heights(terrain, extent, n)
    sun = _sun_dir(meta, sample_id)
    try:
        return render_terrain_view(heights, extent, sun, **view)
    except (ImportError, RuntimeError) as exc:  # Mitsuba missing, or failing to render
        notes.append(f"sample {sample_id}: Mitsuba could not render the terrain "
                     f"({type(exc).__name__}: {exc}); drawn without relief")
        return None


def make_figures(out_dir: Path, frames: list[FrameResult], reps: Mapping[int, FrameResult],
                 samples: Mapping, features: Mapping, terrains: Mapping, catalogues: Mapping,
                 progress, notes: list[str]) -> tuple[dict, dict]:
    """Draw every figure into ``out_dir/figures``.

    Parameters
    ----------
    frames : all scored frames; reps : one per tier (:func:`representatives`)
    samples : {sample id: Sample}; features : {sample id: FeatureSet}
    terrains, catalogues : {terrain id: Terrain or None / Catalogue or None}, as
        :func:`terrain_of` and :func:`catalogue_of` gave them
    progress : rich Progress
    notes : list, appended to when a figure has to do without relief or hazards

    Returns
    -------
    (figures, captions) : ``{name: path relative to out_dir}``, ``{name: caption}``
    """
    figdir = out_dir / "figures"
    figs, caps = {}, {}
    n_steps = len(reps) + 1 + len(ENGINES) + 1 + 3
    task = progress.add_task("figures", total=n_steps)
    views, terrain_img = {}, None
    for tier, f in reps.items():
        s = samples[f.sample]
        terrain = terrains.get(s.meta.get("terrain"))
        if terrain is not None:
            views[tier] = _relief(terrain, s.grid.extent, s.observation.meta, s.id, notes)
        progress.advance(task)
    flat = sorted(t for t in reps if views.get(t) is None)
    flat_note = (f" Tier {', '.join(map(str, flat))} drawn flat: no terrain relief (see "
                 "warnings in metrics.json)." if flat else "")
    # Figure 1: terrain + features per tier
    tiers = {}
    for tier, f in reps.items():
        s = samples[f.sample]
        tiers[tier] = {"features": features.get(f.sample, {}), "extent": s.grid.extent}
    big = max(reps.values(), key=lambda f: samples[f.sample].grid.extent[1]
              - samples[f.sample].grid.extent[0])
    bs = samples[big.sample]
    ext = bs.grid.extent
    terrain = terrains.get(bs.meta.get("terrain"))
    if terrain is not None:
        nadir = _relief(terrain, ext, bs.observation.meta, bs.id, notes, n=193, view="nadir",
                        size=(360, 360))
        if nadir is not None:
            terrain_img = np.clip(0.15 + 0.85 * nadir.shade, 0, 1)
    rendered = terrain_img is not None
    if not rendered:
        terrain_img = np.zeros((2, 2))
    catalogue = []
    cat = catalogues.get(bs.meta.get("terrain"))
    if cat is not None:
        lander = bs.meta.get("lander") or {}
        # the hazards the lander cares about: deep craters, tall rocks
        for h in cat.craters:
            if h.depth > lander.get("min_crater_depth_m", 0.0):
                catalogue.append({"x": h.x, "y": h.y, "diameter": h.diameter, "kind": "crater"})
        for h in cat.rocks:
            if h.height > lander.get("max_rock_height_m", 0.0):
                catalogue.append({"x": h.x, "y": h.y, "diameter": h.diameter, "kind": "rock"})
    figs["figure1_features"] = figure_features(
        figdir / "figure1_features.png", terrain_image=terrain_img, terrain_extent=ext,
        tiers=tiers, catalogue=catalogue)
    caps["figure1_features"] = ("Figure 1 style: the terrain (Mitsuba render of the tier-1 "
                                "window, boxes = each tier's safety grid) and the features "
                                "extracted at each tier, registered on the terrain frame; red "
                                "circles = catalogued craters and rocks.")
    if not rendered:
        caps["figure1_features"] += (" The terrain could not be rendered (see warnings in "
                                     "metrics.json).")
    if cat is None:
        caps["figure1_features"] += " No hazard catalogue: no circles drawn."
    progress.advance(task)
    for k, engine in enumerate(ENGINES, start=3):
        panels = {t: {"scores": f.scores[engine], "safe": f.safe, "observed": f.observed,
                      "view": views.get(t), "extent": samples[f.sample].grid.extent,
                      "label": f"{f.sample}"} for t, f in reps.items()}
        name = f"figure{k}_{engine}"
        figs[name] = figure_engine_maps(figdir / f"{name}.png", engine=engine, panels=panels)
        caps[name] = (f"Figure {k} style: {engine} safety per tier draped over the terrain "
                      "rendered in Mitsuba (red highly unsafe, orange moderately unsafe, "
                      "yellow moderately safe, green highly safe), ground truth below."
                      + flat_note)
        progress.advance(task)
    t6 = 1 if 1 in reps else min(reps)
    f6 = reps[t6]
    figs["figure6_decision_fusion"] = figure_decision_fusion(
        figdir / "figure6_decision_fusion.png", scores=f6.scores, safe=f6.safe,
        observed=f6.observed, view=views.get(t6), extent=samples[f6.sample].grid.extent,
        label=f"(tier {t6}, {f6.sample})")
    caps["figure6_decision_fusion"] = (f"Figure 6 style: min, max, average and learned "
                                       f"decision fusion for one tier-{t6} frame."
                                       + (flat_note if t6 in flat else ""))
    progress.advance(task)
    cells = {}
    for tier in TIERS:
        fr = [f for f in frames if f.tier == tier]
        if not fr:
            continue
        cells[str(tier)] = {}
        for e in SCORES:
            s, y, _, _ = pool_cells(fr, e, tier)
            if s.size:
                cells[str(tier)][e] = (s, y)
    for name, fn, cap in (
            ("roc", figure_roc, "ROC curves per tier, unsafe cells as positives (AUC in "
             "the legend)."),
            ("reliability", figure_reliability, "Reliability diagrams of the raw scores "
             "(fuzzy and evidential scores are not probabilities)."),
            ("histograms", figure_histograms, "Score histograms per engine and tier, "
             "cells coloured by ground truth; moderate share = cells in 0.25-0.75.")):
        figs[name] = fn(figdir / f"{name}.png", cells=cells)
        caps[name] = cap
        progress.advance(task)
    return {k: str(Path(p).relative_to(out_dir)) for k, p in figs.items()}, caps
