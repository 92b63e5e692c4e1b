"""Figures of the evaluation: the paper's Figures 1 and 3-6, ROC, reliability, histograms.

Safety maps use the paper's four-colour scheme (section 6): red = highly
unsafe, orange = moderately unsafe, yellow = moderately safe, green = highly
safe, on the bands 0-0.25-0.5-0.75-1 (Eq. 8). They are draped over the 3D
terrain rendered in Mitsuba: :func:`render_terrain_view` renders the terrain
window once (white Lambertian surface under the frame's sun, plus the
surface ``uv`` of every pixel as an AOV), and :func:`drape` colours each
pixel by the safety cell its ``uv`` falls in, so every engine's map of a
frame reuses one render.

Everything here draws with matplotlib's Agg backend and writes PNGs through
:func:`landsafe.terrain.fileio.atomic_path`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.metrics import (
    expected_calibration_error,
    moderate_share,
    reliability_curve,
    roc_auc,
    roc_curve,
    undefined_reason,
)
from landsafe.fusion.names import ENGINES, FUSIONS, SCORES
from landsafe.terrain.fileio import atomic_path

__all__ = [
    "SAFETY_COLOURS",
    "SAFETY_BOUNDS",
    "ENGINE_COLOURS",
    "safety_colours",
    "TerrainView",
    "render_terrain_view",
    "drape",
    "figure_features",
    "figure_engine_maps",
    "figure_headline",
    "figure_decision_fusion",
    "figure_roc",
    "figure_reliability",
    "figure_histograms",
]

#: red, orange, yellow, green (highly unsafe .. highly safe), paper section 6.
SAFETY_COLOURS = ("#d7191c", "#fd8d3c", "#fee23e", "#1a9641")
SAFETY_BOUNDS = (0.0, 0.25, 0.5, 0.75, 1.0)
UNOBSERVED_RGB = (0.55, 0.55, 0.6)
ENGINE_COLOURS = {
    "fuzzy": "#1f77b4", "bayes": "#d62728", "evidential": "#2ca02c",
    "min": "#9467bd", "max": "#8c564b", "avg": "#e377c2", "learned": "#17becf",
    "veto": "#ff7f0e", "ceiling": "#7f7f7f",
}
ENGINE_TITLES = {
    "fuzzy": "fuzzy (Eq. 9)", "bayes": "naive Bayes (Eq. 13)", "evidential": "Dempster-Shafer",
    "min": "min (Eq. 16)", "max": "max (Eq. 17)", "avg": "average (Eq. 18)",
    "learned": "learned stacking",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, *, dpi: int = 110) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight")
    _plt().close(fig)
    return path


def safety_colours(scores: np.ndarray) -> np.ndarray:
    """RGB of each score in the four-colour scheme; NaN (unobserved) is grey.

    Parameters
    ----------
    scores : (...,) float in [0, 1]

    Returns
    -------
    (..., 3) float in [0, 1]
    """
    from matplotlib.colors import to_rgb

    s = np.asarray(scores, dtype=float)
    table = np.array([to_rgb(c) for c in SAFETY_COLOURS] + [UNOBSERVED_RGB])
    band = np.clip(np.searchsorted(SAFETY_BOUNDS[1:-1], np.nan_to_num(s), side="right"), 0, 3)
    band = np.where(np.isnan(s), 4, band)
    return table[band]


def _safety_cmap():
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cmap = ListedColormap(SAFETY_COLOURS).with_extremes(bad=UNOBSERVED_RGB)
    return cmap, BoundaryNorm(SAFETY_BOUNDS, cmap.N)


@dataclass
class TerrainView:
    """One Mitsuba render of a terrain window, reusable for many safety maps.

    Attributes
    ----------
    shade : (H, W) float
        Lambertian shading of a white surface under the sun, 1 = lit face-on,
        0 = in shadow (cast shadows included).
    uv : (H, W, 2) float
        Surface coordinates of each pixel: u = (x - x0) / width, v = (y - y0) / height
        of the window.
    hit : (H, W) bool
        Pixels that see the terrain (False = background).
    extent : (x0, x1, y0, y1)
        The window, metres, terrain frame.
    exaggeration : float
        Vertical exaggeration used for the relief.
    """

    shade: np.ndarray
    uv: np.ndarray
    hit: np.ndarray
    extent: tuple
    exaggeration: float


def _grid_mesh(heights: np.ndarray, extent, exaggeration: float):
    ny, nx = heights.shape
    x0, x1, y0, y1 = extent
    xs = np.linspace(x0, x1, nx)
    ys = np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(xs, ys)
    z = (heights - np.nanmedian(heights)) * exaggeration
    V = np.stack([X.ravel(), Y.ravel(), np.nan_to_num(z).ravel()], 1).astype(np.float32)
    uv = np.stack([(X.ravel() - x0) / (x1 - x0), (Y.ravel() - y0) / (y1 - y0)], 1)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.uint32)
    return V, uv.astype(np.float32), F


def render_terrain_view(heights: np.ndarray, extent, sun_direction, *, view: str = "oblique",
                        size: tuple[int, int] = (320, 240), spp: int = 4,
                        exaggeration: float | None = None) -> TerrainView:
    """Render a terrain window in Mitsuba for draping safety maps over it.

    Parameters
    ----------
    heights : (ny, nx) float
        Terrain heights on a regular lattice spanning ``extent`` (row 0 = south), metres.
    extent : (x0, x1, y0, y1)
        The window in the terrain frame, metres.
    sun_direction : (3,) float
        Unit vector from the ground toward the sun (terrain frame).
    view : {"oblique", "nadir"}
        ``oblique``: a perspective view from the south, 40 degrees above the
        horizon, like the paper's figures; ``nadir``: orthographic, north up.
    size : (width, height) pixels
    exaggeration : float, optional
        Vertical exaggeration; default makes the relief about 8 % of the window
        side, between 1 and 10.
    """
    from landsafe.render._mitsuba import mitsuba

    if view not in ("oblique", "nadir"):
        raise ValueError(f"view = {view!r}: expected oblique or nadir")
    mi = mitsuba()
    heights = np.asarray(heights, dtype=float)
    x0, x1, y0, y1 = (float(v) for v in extent)
    side = max(x1 - x0, y1 - y0)
    relief = float(np.nanmax(heights) - np.nanmin(heights)) if np.isfinite(heights).any() else 0
    if exaggeration is None:
        exaggeration = float(np.clip(0.08 * side / relief, 1.0, 10.0)) if relief > 0 else 1.0
    V, uv, F = _grid_mesh(heights, (x0, x1, y0, y1), exaggeration)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb",
                                                                      "value": [1, 1, 1]}})
    mesh = mi.Mesh("terrain", V.shape[0], F.shape[0], props=props,
                   has_vertex_normals=False, has_vertex_texcoords=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(V.ravel())
    params["faces"] = mi.UInt32(F.ravel())
    params["vertex_texcoords"] = mi.Float(uv.ravel())
    params.update()
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    width, height = size
    if view == "oblique":
        fov = 38.0
        el = math.radians(40.0)
        dist = 0.72 * side / math.tan(math.radians(fov) / 2)
        origin = [cx, cy - dist * math.cos(el), dist * math.sin(el)]
        sensor = {"type": "perspective", "fov": fov, "fov_axis": "x",
                  "to_world": mi.ScalarTransform4f().look_at(
                      origin=origin, target=[cx, cy, 0.0], up=[0, 0, 1])}
    else:
        top = float(np.nanmax(V[:, 2])) + side
        # orthographic: the film's [-1, 1] scaled to the half-extents; look_at with up = north
        # puts camera +x (image left) toward west, so the image is a map: north up, east right
        sensor = {"type": "orthographic",
                  "to_world": mi.ScalarTransform4f().look_at(
                      origin=[cx, cy, top], target=[cx, cy, 0.0], up=[0, 1, 0])
                  @ mi.ScalarTransform4f().scale([0.5 * (x1 - x0), 0.5 * (y1 - y0), 1.0])}
        width = height = max(size)
    sensor["film"] = {"type": "hdrfilm", "width": int(width), "height": int(height),
                      "rfilter": {"type": "box"}, "pixel_format": "rgba"}
    sensor["sampler"] = {"type": "independent", "sample_count": int(spp)}
    sun = np.asarray(sun_direction, dtype=float)
    sun = sun / np.linalg.norm(sun)
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "aov", "aovs": "uv:uv", "img": {"type": "direct"}},
        "sensor": sensor,
        "sun": {"type": "directional", "direction": (-sun).tolist(), "irradiance": 1.0},
        "terrain": mesh,
    })
    img = np.array(mi.render(scene), dtype=float)
    alpha = img[..., 3]
    hit = alpha > 0.5
    with np.errstate(invalid="ignore", divide="ignore"):
        shade = np.where(hit, math.pi * img[..., 0] / np.maximum(alpha, 1e-6), 0.0)
        uv_img = np.where(hit[..., None], img[..., 4:6] / np.maximum(alpha, 1e-6)[..., None], 0)
    return TerrainView(np.clip(shade, 0, 1.5), uv_img, hit, (x0, x1, y0, y1), exaggeration)


def drape(view: TerrainView, grid_rgb: np.ndarray, *, alpha: float = 0.7,
          ambient: float = 0.3) -> np.ndarray:
    """Colour a rendered terrain by a per-cell RGB grid.

    Parameters
    ----------
    view : TerrainView
    grid_rgb : (ny, nx, 3) float
        Colour of each safety cell (row 0 = south), covering ``view.extent``.
    alpha : float
        Weight of the safety colour against the grey surface.
    ambient : float
        Light added to shadowed faces so their colour stays readable.

    Returns
    -------
    (H, W, 3) float image; background white.
    """
    ny, nx = grid_rgb.shape[:2]
    j = np.clip((view.uv[..., 1] * ny).astype(int), 0, ny - 1)
    i = np.clip((view.uv[..., 0] * nx).astype(int), 0, nx - 1)
    colour = (1 - alpha) * 0.8 + alpha * grid_rgb[j, i]
    light = ambient + (1 - ambient) * np.clip(view.shade, 0, 1)
    out = colour * light[..., None]
    return np.where(view.hit[..., None], np.clip(out, 0, 1), 1.0)


def _truth_scores(safe: np.ndarray, observed: np.ndarray | None = None) -> np.ndarray:
    t = np.where(np.asarray(safe, bool), 1.0, 0.0)
    if observed is not None:
        t = np.where(observed, t, np.nan)
    return t


def _legend(fig):
    from matplotlib.patches import Patch

    labels = ["highly unsafe", "moderately unsafe", "moderately safe", "highly safe",
              "unobserved"]
    handles = [Patch(color=c) for c in SAFETY_COLOURS] + [Patch(color=UNOBSERVED_RGB)]
    fig.legend(handles, labels, loc="lower center", ncol=5, frameon=False, fontsize=8)


def _map_panel(ax, scores, view: TerrainView | None, extent, title):
    if view is not None:
        ax.imshow(drape(view, safety_colours(scores)))
        ax.set_axis_off()
    else:
        cmap, norm = _safety_cmap()
        ax.imshow(np.ma.masked_invalid(scores), cmap=cmap, norm=norm, origin="lower",
                  extent=extent, interpolation="nearest")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
    ax.set_title(title, fontsize=9)


def _hazard_circles(ax, hz: np.ndarray, extent, *, max_n: int = 400) -> None:
    """Outline hazards (rows x, y, diameter) inside ``extent``: the ``max_n`` largest."""
    from matplotlib.collections import EllipseCollection

    x0, x1, y0, y1 = extent
    inside = (hz[:, 0] >= x0) & (hz[:, 0] <= x1) & (hz[:, 1] >= y0) & (hz[:, 1] <= y1)
    h = hz[inside]
    if not len(h):
        return
    h = h[np.argsort(-h[:, 2])[:max_n]]
    # at least a visible ring: 1 % of the panel width
    d = np.maximum(h[:, 2], 0.01 * (x1 - x0))
    ax.add_collection(EllipseCollection(d, d, np.zeros(len(h)), units="xy", offsets=h[:, :2],
                                        offset_transform=ax.transData, facecolors="none",
                                        edgecolors="r", linewidths=0.6))


def figure_features(path, *, terrain_image: np.ndarray, terrain_extent,
                    tiers: Mapping[int, dict], catalogue: Sequence[dict] = ()) -> Path:
    """Figure 1 style: the terrain (left) and the features extracted at each tier (right).

    Parameters
    ----------
    terrain_image : (H, W, 3) or (H, W)
        A rendered view of the whole terrain region covered (row 0 = north).
    terrain_extent : (x0, x1, y0, y1)
    tiers : {tier: {"features": {name: (ny, nx)}, "extent": (x0, x1, y0, y1), "label": str}}
        One frame per tier; features in their registered grid (row 0 = south).
    catalogue : sequence of dicts with ``x, y, diameter`` and ``kind`` ("crater" or
        "rock"), drawn as circles to show the registration (the 400 largest per
        panel; rocks only in tier 3, where they span cells).
    """
    plt = _plt()
    hz_all = np.array([[h["x"], h["y"], h["diameter"]] for h in catalogue], float).reshape(-1, 3)
    is_rock = np.array([h.get("kind") == "rock" for h in catalogue], bool)
    ncol = max((len(t["features"]) for t in tiers.values()), default=1)
    nrow = max(len(tiers), 1)
    fig = plt.figure(figsize=(3.2 + 2.4 * ncol, 2.5 * nrow + 0.4))
    gs = fig.add_gridspec(nrow, ncol + 1, width_ratios=[1.4] + [1] * ncol, wspace=0.35,
                          hspace=0.35)
    ax = fig.add_subplot(gs[:, 0])
    ax.imshow(terrain_image, extent=terrain_extent, cmap="gray")
    ax.set_title("terrain (Mitsuba)", fontsize=9)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    for r, (tier, entry) in enumerate(sorted(tiers.items())):
        x0, x1, y0, y1 = entry["extent"]
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.2,
                                   ec=plt.cm.tab10(r), label=f"tier {tier}"))
        for c, (name, arr) in enumerate(entry["features"].items()):
            a = fig.add_subplot(gs[r, c + 1])
            arr = np.asarray(arr, dtype=float)
            boolean = name in ("craters", "rocks")
            im = a.imshow(np.ma.masked_invalid(arr), origin="lower", extent=entry["extent"],
                          cmap="gray_r" if boolean else "viridis", interpolation="nearest",
                          vmin=0 if boolean else None, vmax=1 if boolean else None)
            # rocks are sub-cell above tier 3: outline craters there, everything in tier 3
            _hazard_circles(a, hz_all if tier >= 3 else hz_all[~is_rock], (x0, x1, y0, y1))
            if c > 0:
                a.tick_params(labelleft=False)
            a.set_xlim(x0, x1)
            a.set_ylim(y0, y1)
            a.set_title(f"tier {tier}: {name}", fontsize=8)
            a.tick_params(labelsize=6)
            fig.colorbar(im, ax=a, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
    ax.legend(fontsize=7, loc="upper right")
    fig.suptitle("Terrain and registered features per tier (cf. paper Figure 1); "
                 "red circles: true hazards", fontsize=10)
    return _save(fig, path)


def figure_engine_maps(path, *, engine: str, panels: Mapping[int, dict]) -> Path:
    """Figures 3-5 style: one engine's safety map per tier beside the ground truth.

    Parameters
    ----------
    engine : str
    panels : {tier: {"scores": (ny, nx), "safe": (ny, nx) bool, "observed": (ny, nx) bool,
             "view": TerrainView or None, "extent": (x0, x1, y0, y1), "label": str}}
    """
    plt = _plt()
    tiers = sorted(panels)
    fig, axes = plt.subplots(2, len(tiers), figsize=(3.6 * len(tiers), 6.2), squeeze=False)
    for c, tier in enumerate(tiers):
        p = panels[tier]
        _map_panel(axes[0, c], p["scores"], p.get("view"), p["extent"],
                   f"tier {tier}: {ENGINE_TITLES.get(engine, engine)}\n{p.get('label', '')}")
        _map_panel(axes[1, c], _truth_scores(p["safe"], p.get("observed")), p.get("view"),
                   p["extent"], f"tier {tier}: ground truth")
    _legend(fig)
    fig.suptitle(f"Terrain safety assessment, {ENGINE_TITLES.get(engine, engine)} "
                 "(cf. paper Figures 3-5)", fontsize=10)
    fig.subplots_adjust(bottom=0.08)
    return _save(fig, path)


def figure_decision_fusion(path, *, scores: Mapping[str, np.ndarray], safe, observed=None,
                           view: TerrainView | None = None, extent=None, label: str = "") -> Path:
    """Figure 6 style: min, max, average (and learned) decision fusion for one frame."""
    plt = _plt()
    names = [n for n in ("min", "max", "avg", "learned") if n in scores]
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(3.4 * (len(names) + 1), 3.6),
                             squeeze=False)
    for c, name in enumerate(names):
        _map_panel(axes[0, c], scores[name], view, extent, ENGINE_TITLES.get(name, name))
    _map_panel(axes[0, -1], _truth_scores(safe, observed), view, extent, "ground truth")
    _legend(fig)
    fig.suptitle(f"Decision fusion for one frame (cf. paper Figure 6) {label}", fontsize=10)
    fig.subplots_adjust(bottom=0.14)
    return _save(fig, path)


#: Panel rows: the engines (with any further engine, e.g. the ceiling), then the fusions.
_ROWS = (ENGINES + tuple(e for e in SCORES if e not in ENGINES + FUSIONS), FUSIONS)


def _by_tier_axes(n_tiers: int, *, title: str):
    """Axes (2, n_tiers): single engines on the top row, decision fusion below."""
    plt = _plt()
    fig, axes = plt.subplots(2, n_tiers, figsize=(4.0 * n_tiers, 7.6), squeeze=False)
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(hspace=0.4)
    return fig, axes


def _panels(axes, cells):
    """(ax, tier, engine -> (s, y)) for each panel; engines outside the rows go below."""
    for c, tier in enumerate(sorted(cells)):
        for r, row in enumerate(_ROWS):
            chosen = {e: v for e, v in cells[tier].items()
                      if e in row or (r == 1 and all(e not in rw for rw in _ROWS))}
            ax = axes[r, c]
            ax.set_title(f"tier {tier}: {('engines', 'decision fusion')[r]}", fontsize=9)
            yield ax, tier, chosen


def figure_roc(path, *, cells: Mapping[str, Mapping[str, tuple]]) -> Path:
    """ROC curves (unsafe = positive) per engine, one panel per tier.

    Parameters
    ----------
    cells : {tier: {engine: (scores (n,), safe (n,))}}
    """
    fig, axes = _by_tier_axes(len(cells), title="ROC, unsafe cells as positives")
    for ax, _tier, chosen in _panels(axes, cells):
        for engine, (s, y) in chosen.items():
            if undefined_reason(y):
                continue
            fpr, tpr, _ = roc_curve(s, y)
            ax.plot(fpr, tpr, color=ENGINE_COLOURS.get(engine), lw=1.2,
                    label=f"{engine} {roc_auc(s, y):.3f}")
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_xlabel("safe cells flagged (FPR)")
        ax.set_ylabel("hazard recall (TPR)")
        ax.legend(fontsize=7, loc="lower right", title="AUC", title_fontsize=7)
    return _save(fig, path)


def figure_reliability(path, *, cells: Mapping[str, Mapping[str, tuple]], n_bins: int = 10,
                       ) -> Path:
    """Reliability diagrams (observed safe fraction against score) per engine and tier."""
    fig, axes = _by_tier_axes(len(cells), title="Reliability (raw scores; fuzzy and evidential "
                              "scores are not probabilities)")
    for ax, _tier, chosen in _panels(axes, cells):
        for engine, (s, y) in chosen.items():
            if len(s) == 0:
                continue
            ms, frac, counts = reliability_curve(s, y, n_bins=n_bins)
            nz = counts > 0
            ax.plot(ms[nz], frac[nz], "o-", ms=3, color=ENGINE_COLOURS.get(engine), lw=1,
                    label=f"{engine} ECE {expected_calibration_error(s, y):.3f}")
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("mean score in bin")
        ax.set_ylabel("fraction truly safe")
        ax.legend(fontsize=6, loc="upper left")
    return _save(fig, path)


def figure_histograms(path, *, cells: Mapping[str, Mapping[str, tuple]]) -> Path:
    """Score histograms per engine (rows) and tier (columns), safe and unsafe cells apart.

    The four safety bands are shaded in the background; the moderate share
    (0.25-0.75) is printed in each panel.
    """
    plt = _plt()
    tiers = sorted(cells)
    engines = list(dict.fromkeys(e for t in tiers for e in cells[t]))
    fig, axes = plt.subplots(len(engines), len(tiers), figsize=(3.2 * len(tiers),
                             1.5 * len(engines) + 0.6), squeeze=False, sharex=True)
    bins = np.linspace(0, 1, 41)
    for r, engine in enumerate(engines):
        for c, tier in enumerate(tiers):
            ax = axes[r, c]
            for k in range(4):
                ax.axvspan(SAFETY_BOUNDS[k], SAFETY_BOUNDS[k + 1], color=SAFETY_COLOURS[k],
                           alpha=0.15, lw=0)
            if engine in cells[tier]:
                s, y = cells[tier][engine]
                s, y = np.asarray(s), np.asarray(y, bool)
                ax.hist([s[y], s[~y]], bins=bins, stacked=True, color=["#1a9641", "#d7191c"],
                        label=["safe", "unsafe"])
                ax.text(0.5, 0.85, f"moderate {moderate_share(s):.0%}", ha="center",
                        transform=ax.transAxes, fontsize=7)
            ax.tick_params(labelsize=6)
            if c == 0:
                ax.set_ylabel(engine, fontsize=8)
            if r == 0:
                ax.set_title(f"tier {tier}", fontsize=9)
    axes[0, -1].legend(fontsize=6, loc="upper left")
    for ax in axes[-1]:
        ax.set_xlabel("safety score")
    fig.suptitle("Score distributions (cells by ground truth)", fontsize=10)
    return _save(fig, path)


def figure_headline(path, *, headline: Mapping[str, Mapping[str, Mapping[str, Mapping]]],
                    label_set: str = "pose") -> Path:
    """Headline AUC (mean of within-frame AUCs) with its 95 % interval, one panel per tier.

    Parameters
    ----------
    headline : ``metrics["headline"]``, {feature set: {label set: {tier: {score: entry}}}}
        One marker per feature set on each score's row; the dotted line is chance (0.5).
    """
    plt = _plt()
    sets = list(headline)
    tiers = sorted({t for fs in sets for t in (headline[fs].get(label_set) or {})})
    fig, axes = plt.subplots(1, max(len(tiers), 1), figsize=(3.6 * max(len(tiers), 1), 4.2),
                             squeeze=False, sharey=True)
    markers = "os^Dv"
    names = list(dict.fromkeys(e for fs in sets for t in tiers
                               for e in (headline[fs].get(label_set) or {}).get(t, {})))
    names = [e for e in SCORES if e in names] + [e for e in names if e not in SCORES]
    for ax, t in zip(axes[0], tiers, strict=False):
        for k, fs in enumerate(sets):
            by_score = (headline[fs].get(label_set) or {}).get(t, {})
            for r, e in enumerate(names):
                d = by_score.get(e) or {}
                auc = d.get("auc")
                if not isinstance(auc, (int, float)) or not math.isfinite(auc):
                    continue
                lo, hi = (d.get("auc_ci95") or [auc, auc])
                lo = auc if lo is None else lo
                hi = auc if hi is None else hi
                y = r + (k - (len(sets) - 1) / 2) * 0.25
                ax.errorbar(auc, y, xerr=[[auc - lo], [hi - auc]], fmt=markers[k % 5],
                            color=ENGINE_COLOURS.get(e, "k"), ms=4, lw=1, capsize=2)
        ax.axvline(0.5, color="k", ls=":", lw=0.8)
        ax.set_xlim(-0.03, 1.03)
        ax.set_xticks([0, 0.25, 0.5, 0.75, 1])
        ax.set_title(f"tier {t}", fontsize=9)
        ax.set_xlabel("mean within-frame AUC")
    axes[0, 0].set_yticks(range(len(names)), names, fontsize=8)
    axes[0, 0].invert_yaxis()
    handles = [plt.Line2D([], [], marker=markers[k % 5], color="k", ls="", label=fs)
               for k, fs in enumerate(sets)]
    fig.legend(handles=handles, loc="lower center", ncol=len(sets), frameon=False, fontsize=8,
               title="feature set (markers); bars = 95 % interval over test terrains",
               title_fontsize=7)
    fig.subplots_adjust(bottom=0.28, wspace=0.08)
    return _save(fig, path)
