"""The dataset card: ``README.md`` at the dataset root.

Written from the manifest, so it is deterministic (no build time in it: two
builds of one recipe and seed are byte-identical, card included).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from landsafe.datasets.recipe import SPLITS, Recipe, recipe_dem
from landsafe.datasets.renderer import DEFAULT_RENDERER
from landsafe.terrain.fileio import atomic_write_text
from landsafe.terrain.paths import safe_file
from landsafe.terrain.tables import CAUSES

__all__ = ["render_card", "write_card"]

_HAZARDS = CAUSES
#: What the card calls a renderer it knows (``module:Class`` -> words).
_RENDERER_NAMES = {DEFAULT_RENDERER: "Mitsuba 3 (landsafe.render.render_frame)"}


def _renderers(lines: list[dict]) -> tuple[str, str]:
    """(words for the card, ``--renderer`` option of the rebuild command) from the manifest."""
    specs = sorted({x.get("renderer") or "" for x in lines}) or [DEFAULT_RENDERER]
    words = ", ".join(f"{_RENDERER_NAMES[s]}, `{s}`" if s in _RENDERER_NAMES
                      else f"`{s}`" if s else "a renderer not recorded" for s in specs)
    option = f" --renderer {specs[0]}" if len(specs) == 1 and specs[0] not in (
        "", DEFAULT_RENDERER) else ""
    return words, option


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def render_card(*, recipe: Recipe, lines: list[dict], planned: int) -> str:
    """Markdown text of the card for the samples in ``lines`` (manifest records)."""
    tiers = sorted({int(x["tier"]) for x in lines}) or [1, 2, 3]
    count: dict = defaultdict(int)
    cells: dict = defaultdict(int)
    safe: dict = defaultdict(float)
    hazard: dict = defaultdict(float)
    terrains: dict = defaultdict(set)
    tier_terrains: dict = defaultdict(set)
    hazard_terrains: dict = defaultdict(set)  # (split, tier, cause) -> terrains with such cells
    for x in lines:
        key = (x["split"], int(x["tier"]))
        count[key] += 1
        terrains[x["split"]].add(x["terrain"])
        n = int(x.get("n_cells", 0))
        cells[key] += n
        if n:
            tier_terrains[key].add(x["terrain"])
        safe[key] += n * float(x.get("safe_fraction", 0.0))
        for h in _HAZARDS:
            share = float(x.get(f"{h}_fraction", 0.0))
            hazard[key, h] += n * share
            if n and share > 0:
                hazard_terrains[(*key, h)].add(x["terrain"])

    rows = []
    for s in SPLITS:
        rows.append([s, str(len(terrains[s]))] + [str(count[s, t]) for t in tiers]
                    + [str(sum(count[s, t] for t in tiers))])
    counts = _table(["split", "terrains"] + [f"tier {t}" for t in tiers] + ["samples"], rows)

    brows, absent = [], []
    for s in SPLITS:
        for t in tiers:
            n = cells[s, t]
            if not n:
                continue
            k = len(tier_terrains[s, t])
            brows.append([s, str(t), str(n), f"{safe[s, t] / n:.3f}"]
                         + [f"{hazard[(s, t), h] / n:.3f} ({len(hazard_terrains[s, t, h])}/{k})"
                            for h in _HAZARDS])
            absent += [f"{h} in {s} tier {t}" for h in _HAZARDS if not hazard[(s, t), h]]
    balance = _table(["split", "tier", "cells", "safe"] + list(_HAZARDS), brows) if brows else \
        "(no labelled samples)"
    if absent:
        balance += ("\n\n**Warning: hazard causes absent.** No cell fails " + "; ".join(absent)
                    + ". Scores per cause cannot be measured there; widen the recipe's "
                    "`[terrain.vary]` ranges or add terrains.")

    r = recipe
    renderer, renderer_option = _renderers(lines)
    alts = ", ".join(f"{a:g}" for a in sorted(r.descent.altitudes_m, reverse=True)) or \
        "the default trajectory's frames"
    incomplete = "" if len(lines) == planned else (
        f"\n**Incomplete:** {len(lines)} of {planned} planned samples are present; "
        "rerun the build command to render the rest.\n")
    src_lines = _overrides_line(r) + _dem_lines(r)  # the --set overrides, the DEM source
    body_text = "Mars-like" if r.body in (None, "mars") else f"{r.body.capitalize()}-like"
    body_line = "" if r.body is None else (
        f"- planetary body `{r.body}` (landsafe.terrain.bodies: gravity, sun elevations, "
        "photometry, rock abundance and descent defaults under the recipe's keys)\n")
    return f"""# Dataset `{r.name}`

{r.description.strip() or "A landsafe descent dataset."}

Rendered descents over {_terrain_source(r, body_text)}: per frame, the radar,
descent camera and lidar observations, the per-pixel truth and the
cell-level landing-safety labels of the frame's safety grid. Rendered by
{renderer}.
{incomplete}
## Contents

{len(lines)} samples (frames) of {sum(len(v) for v in terrains.values())} terrains.
Splits are by terrain: no terrain appears in two splits.

{counts}

## Label balance

Fraction of safety cells that are safe, and that fail each hazard test
(one cell can fail several), per split and tier; in brackets, the terrains
with at least one such cell out of the split's terrains in that tier:

{balance}

## How it was made

- recipe `{r.name}` (`recipe.toml`, SHA-256 `{r.hash}`), root seed {r.seed}
{src_lines}{body_line}- {r.splits.train} train / {r.splits.val} val / {r.splits.test} test terrains,
  {r.descent.per_terrain} descent(s) each, frames at altitudes (m): {alts}
- sun elevation {r.sun.elevation_deg[0]:g}-{r.sun.elevation_deg[1]:g} deg,
  azimuth {r.sun.azimuth_deg[0]:g}-{r.sun.azimuth_deg[1]:g} deg; safety grid
  {r.grid.cells} x {r.grid.cells} cells
- every random stream (terrain, trajectory, sun, each sensor's noise) has its
  own child seed of the root seed, recorded in each sample's `meta.json`

Rebuild (byte-identical for the same recipe and seed):

    landsafe dataset build recipe.toml --out <DIR>{renderer_option}

## Layout

- `manifest.jsonl`: one line per sample (split, terrain, descent, frame,
  tier, altitude, path, SHA-256 of the sample's `SHA256SUMS`, label stats)
- `samples/<split>/<terrain>-d<descent>-f<frame>/`: `camera.exr`
  (`camera.Y` radiance, `camera.counts` DN, `camera.valid`), `lidar.exr`
  (`lidar.range`, `lidar.intensity`, `lidar.valid`), `radar.exr`
  (`radar.range`, `radar.window_start`, `radar.valid`), `radar_waveform.exr`
  (`radar.waveform`, one row per beam), `truth_<sensor>.exr` (true hit points
  `points.X/Y/Z`, `true_range`, hazard masks `hazard.rock` / `hazard.crater`,
  `valid`), `labels.exr` (pose-consistent cell labels: each onboard cell
  judged where the sensors observed it; `labels.safe`, `labels.slope`,
  `labels.rock`, `labels.crater`, `labels.roughness`, `labels.assessable*`
  masks, the safe-area and per-cause fractions `labels.*_fraction`,
  `labels.fraction_se` and the worst values), `labels_terrain.exr` (the same
  keys, terrain-fixed cells), `camera.png` (the camera's counts as a 16-bit
  PNG, `DN = value >> (16 - bit_depth)`, sBIT = bit depth; where the camera is
  active), `meta.json` (onboard meta under `onboard`; ground truth only under
  `truth`; seeds, rig, lander, grid, channel schema under `layers`;
  `schema_version`, `conventions`, `intrinsics`; valid against
  `landsafe/datasets/schemas/sample-meta.schema.json`),
  `SHA256SUMS` (`sha256sum -c` format)
- EXR masks are HALF 0/1 and counts FLOAT (exact), so any EXR reader reads them
  as floats; each EXR header states its sample, sensor, units, K and pose
- `terrains/<terrain>/catalogue.json`: the terrain's hazard catalogue
- ranges in metres along the ray, NaN exactly where `*.valid` is 0

Read it with `landsafe.datasets.open(DIR)`, check it with
`landsafe dataset check DIR`, export per-cell labels with
`landsafe dataset table DIR --out cells.parquet`.
"""


def _overrides_line(r: Recipe) -> str:
    """The card's bullet of the ``--set`` overrides the recipe was loaded with (or none)."""
    if not r.overrides:
        return ""
    given = ", ".join(f"`{o}`" for o in r.overrides)
    return (f"- built with the overrides {given} (`--set`); `recipe.toml` is the recipe with "
            "them applied, so the rebuild below needs none\n")


def _terrain_source(r: Recipe, body_text: str) -> str:
    if not r.terrain.dem:
        return f"procedural {body_text} terrains"
    return (f"windows of the DEM `{Path(r.terrain.dem).name}` with seeded sub-resolution "
            "detail (fractal detail, small craters, rocks, albedo) drawn per terrain")


def _dem_lines(r: Recipe) -> str:
    """The DEM source bullet of the card: file, checksum, CRS, window(s)."""
    if not r.terrain.dem:
        return ""
    geo = recipe_dem(r, 0).georef
    g = geo.to_dict() if hasattr(geo, "to_dict") else (geo or {})
    src = g.get("source") or {}
    centres = r.terrain.centres or ["the raster's centre"]
    return (f"- terrain source: DEM `{r.terrain.dem}` (SHA-256 `{src.get('sha256', '?')}`), "
            f"CRS {g.get('crs_name') or 'none (local metres)'}"
            f"{', reprojected to a local metric projection' if r.terrain.dem_reproject else ''};"
            f" window{'s' if len(centres) > 1 else ''} centred on {centres} "
            f"(the DEM's CRS), side {r.terrain.dem_size_m or 'the whole raster'} m. "
            "Each sample's `meta.json` has the terrain frame's georeference under "
            "`terrain_model.georef` (`crs_wkt`, `local_to_source`): every cell can be put "
            "on the map\n")


def write_card(root: str | Path, *, recipe: Recipe, lines: list[dict], planned: int) -> None:
    atomic_write_text(safe_file(root, "README.md"),
                      render_card(recipe=recipe, lines=lines, planned=planned))
