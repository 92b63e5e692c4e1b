"""``landsafe assess``: one stored frame through a trained onboard pipeline.

:func:`assess_sample` prints per-engine summaries of the safety maps and the
safest landing cells (a lander-footprint margin from unobserved cells and the
grid edge). It reads only the onboard inputs of the sample.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from landsafe.datasets.evaluation.metrics import eligible_sites, footprint_margin_cells
from landsafe.datasets.reader import open_sample
from landsafe.fusion.model import load_model
from landsafe.fusion.names import SCORES
from landsafe.fusion.pipeline import OnboardPipeline

__all__ = ["assess_sample"]


def assess_sample(sample_dir: str | Path, model_path: str | Path, *, top: int = 3) -> dict:
    """One frame through the onboard pipeline: per-engine summaries and the safest cells.

    Returns
    -------
    dict with ``output`` (PipelineOutput), ``safest`` (list of cells) and ``lines``.
    """
    sample = open_sample(sample_dir)
    pipeline = OnboardPipeline.from_model(load_model(model_path))
    obs, meta, g, lander = sample.onboard_inputs()
    out = pipeline.run(obs, meta, g, lander)
    n_obs = int(out.observed.sum())
    lines = [f"sample {sample.id}: tier {out.tier}, sensors {', '.join(meta.get('active', []))}"
             f", grid {g.ny}x{g.nx} cells of {g.cell:g} m, {n_obs} observed, "
             f"{out.observed.size - n_obs} unobserved",
             f"{'engine':<11}{'mean':>7}{'HUNSAFE':>9}{'MUNSAFE':>9}{'MSAFE':>8}{'HSAFE':>8}"]
    for e in SCORES:
        s = out.scores[e][out.observed]
        s = s[np.isfinite(s)]
        if not s.size:
            lines.append(f"{e:<11}{'—':>7}")
            continue
        bands = np.histogram(s, bins=[0, 0.25, 0.5, 0.75, 1.0 + 1e-9])[0] / s.size
        lines.append(f"{e:<11}{s.mean():7.3f}" + "".join(f"{b:>{w}.0%}" for b, w in
                                                        zip(bands, (9, 9, 8, 8), strict=True)))
    margin = footprint_margin_cells(lander.footprint_diameter_m, g.cell)
    elig = eligible_sites(out.observed, margin)
    # the veto fusion: the default decision of the veto engines (a hazard a resolving
    # sensor saw caps the cell); the learned stacking can be near-constant where its
    # validation split was lopsided
    key = "veto"
    s = np.where(elig, out.scores[key], -np.inf)
    order = np.argsort(-s, axis=None, kind="stable")[:top]
    cx, cy = g.centers()
    safest = []
    lines.append(f"safest cells by {key} fusion (margin {margin} cells):")
    for flat in order:
        j, i = np.unravel_index(flat, s.shape)
        if not np.isfinite(s[j, i]):
            break
        x, y = float(cx[j, i]), float(cy[j, i])
        cell = {"row": int(j), "col": int(i), "x": x, "y": y,
                **{e: float(out.scores[e][j, i]) for e in SCORES}}
        safest.append(cell)
        lines.append(f"  cell (row {j}, col {i}) at x {x:.1f} m, y {y:.1f} m: "
                     + ", ".join(f"{e} {out.scores[e][j, i]:.2f}" for e in SCORES))
    if not safest:
        lines.append("  none: no observed cell clears the lander-footprint margin")
    t = ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in out.timings.items())
    lines.append(f"time: {t}")
    return {"output": out, "safest": safest, "lines": lines}
