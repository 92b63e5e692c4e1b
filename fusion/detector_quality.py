"""Scoring the crater and rock detectors against a terrain's catalogue.

Evaluation code, not onboard code: it reads the hazard catalogue and the true
pose (``observation.truth["pose"]``) to project catalogued craters and rocks
into the camera image, then matches detections to them one-to-one (Hungarian
assignment on centre distance).

* Craters: recall over the catalogued craters at least ``min_diameter_px``
  wide whose centre is in the image; precision over all detections (a
  detection matching any catalogued crater, whatever its size, is correct);
  radius error of the matches (detected ``sqrt(a b)`` vs the true radius).
* Rocks: recall per true-height bin (rocks at least ``min_diameter_px`` wide
  in the image), the relative height error of the matches, and precision.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from landsafe.render.geometry import focal_length_px, project_points

__all__ = ["project_catalogue", "score_craters", "score_rocks"]


def project_catalogue(items, pose, shape, fov_deg, *, ground=None):
    """Image positions and sizes of catalogue items (craters or rocks).

    Parameters
    ----------
    items : sequence with ``x``, ``y``, ``diameter`` (and optionally ``ground_z``)
    pose : (4, 4) true world-from-sensor pose
    shape, fov_deg : the camera's image shape and field of view
    ground : callable ``(x, y) -> z``, optional
        Ground height; default each item's ``ground_z`` (else 0).

    Returns
    -------
    rows, cols, diameter_px : ndarrays (n,)
    """
    if not len(items):
        return np.zeros(0), np.zeros(0), np.zeros(0)
    x = np.array([it.x for it in items], dtype=float)
    y = np.array([it.y for it in items], dtype=float)
    if ground is not None:
        z = np.asarray(ground(x, y), dtype=float)
    else:
        z = np.array([float(getattr(it, "ground_z", 0.0)) for it in items])
    d = np.array([it.diameter for it in items], dtype=float)
    r, c, depth = project_points(pose, np.stack([x, y, z], axis=-1), shape, fov_deg)
    f = focal_length_px(shape[1], fov_deg)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_px = np.where(depth > 0, d * f / depth, np.nan)
    return r, c, d_px


def _match(det_rc, true_rc, radius, allowed=None):
    """One-to-one matches (det_i, true_j) with distance <= radius[j] (and ``allowed[i, j]``)."""
    if len(det_rc) == 0 or len(true_rc) == 0:
        return []
    dist = np.linalg.norm(det_rc[:, None, :] - true_rc[None, :, :], axis=-1)
    ok = dist <= radius[None, :]
    if allowed is not None:
        ok &= allowed
    cost = np.where(ok, dist, 1e9)
    di, tj = linear_sum_assignment(cost)
    return [(i, j) for i, j in zip(di, tj, strict=True) if cost[i, j] < 1e9]


def _inside(r, c, shape):
    return (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])


def score_craters(detections, craters, *, pose, shape, fov_deg, ground=None,
                  min_diameter_px: float = 10.0, match_fraction: float = 0.5) -> dict:
    """Recall, precision and radius error of crater detections.

    A detection matches a catalogued crater when its centre lies within
    ``match_fraction`` of the crater's radius of the projected centre.

    Returns
    -------
    dict with ``recall``, ``precision``, ``n_true``, ``n_detected``,
    ``n_matched``, ``radius_error_median`` (median of ``|r_det - r| / r``),
    ``radius_bias`` (mean signed relative error), ``matches`` [(det, crater)].
    """
    r, c, d_px = project_catalogue(craters, pose, shape, fov_deg, ground=ground)
    true_rc = np.c_[r, c]
    inside = _inside(r, c, shape) & np.isfinite(d_px)
    det_rc = np.array([[q.row, q.col] for q in detections]).reshape(-1, 2)
    radius = np.where(inside, 0.5 * d_px * match_fraction, -1.0)
    matches = _match(det_rc, true_rc, radius)
    eligible = inside & (d_px >= min_diameter_px)
    hit_true = {j for _, j in matches}
    n_true = int(eligible.sum())
    n_hit = sum(1 for j in hit_true if eligible[j])
    rel = [(np.sqrt(detections[i].a * detections[i].b) - 0.5 * d_px[j]) / (0.5 * d_px[j])
           for i, j in matches if eligible[j]]
    return {
        "recall": n_hit / n_true if n_true else float("nan"),
        "precision": len(matches) / len(detections) if len(detections) else float("nan"),
        "n_true": n_true,
        "n_detected": len(detections),
        "n_matched": n_hit,
        "radius_error_median": float(np.median(np.abs(rel))) if rel else float("nan"),
        "radius_bias": float(np.mean(rel)) if rel else float("nan"),
        "matches": [(int(i), int(j)) for i, j in matches],
    }


def score_rocks(detections, rocks, *, pose, shape, fov_deg, ground=None,
                height_bins=(0.0, 0.25, 0.5, 1.0, np.inf), min_diameter_px: float = 4.0,
                match_fraction: float = 1.0, min_detected_height: float = 0.0) -> dict:
    """Rock recall by true-height bin and height error of the matches.

    A detection matches a rock when its centre lies within ``match_fraction``
    of the rock's projected diameter (at least 2 px) of the rock's centre and,
    if it reports ``width_px``, it is at least a third of the rock's projected
    diameter wide (a speck next to a big rock is not its detection).

    Returns
    -------
    dict with ``bins`` (edges, m), ``recall_by_bin``, ``n_by_bin``, ``recall``,
    ``precision``, ``height_error_median`` (median ``|h_det - h| / h``),
    ``height_bias`` (mean signed relative error), ``matches``.  Detections
    lower than ``min_detected_height`` (m; ground-texture specks) are left out
    before matching.
    """
    detections = [q for q in detections if q.height >= min_detected_height]
    r, c, d_px = project_catalogue(rocks, pose, shape, fov_deg, ground=ground)
    inside = _inside(r, c, shape) & np.isfinite(d_px)
    det_rc = np.array([[q.row, q.col] for q in detections]).reshape(-1, 2)
    radius = np.where(inside, np.maximum(match_fraction * d_px, 2.0), -1.0)
    widths = np.array([getattr(q, "width_px", np.inf) for q in detections], dtype=float)
    allowed = widths[:, None] >= np.nan_to_num(d_px, nan=np.inf)[None, :] / 3.0
    matches = _match(det_rc, np.c_[r, c], radius, allowed)
    heights = np.array([rk.height for rk in rocks], dtype=float)
    eligible = inside & (d_px >= min_diameter_px)
    hit = np.zeros(len(rocks), bool)
    for _, j in matches:
        hit[j] = True
    edges = np.asarray(height_bins, dtype=float)
    recall_by_bin, n_by_bin = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = eligible & (heights >= lo) & (heights < hi)
        n_by_bin.append(int(sel.sum()))
        recall_by_bin.append(float(hit[sel].mean()) if sel.any() else float("nan"))
    rel = [(detections[i].height - heights[j]) / heights[j] for i, j in matches
           if eligible[j] and heights[j] > 0]
    n_el = int(eligible.sum())
    return {
        "bins": edges.tolist(),
        "recall_by_bin": recall_by_bin,
        "n_by_bin": n_by_bin,
        "recall": float(hit[eligible].mean()) if n_el else float("nan"),
        "precision": len(matches) / len(detections) if len(detections) else float("nan"),
        "height_error_median": float(np.median(np.abs(rel))) if rel else float("nan"),
        "height_bias": float(np.mean(rel)) if rel else float("nan"),
        "matches": [(int(i), int(j)) for i, j in matches],
    }
