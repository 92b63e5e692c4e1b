"""Scores that need the truth: registration error and the crater and rock detectors.

Evaluation code, not onboard code: it reads the hazard catalogue, the true
pose (``sample.truth["pose"]``) and the true ground points of each sensor.

* :func:`registration_error`: the ground error of placing each sensor's pixels
  with the navigation pose instead of the true one.
* Detectors: :func:`project_catalogue` projects catalogued craters and rocks
  into the camera image with the true pose, then detections are matched to them
  one-to-one (Hungarian assignment on centre distance).

  * Craters (:func:`score_craters`): recall over the catalogued craters at least
    ``min_diameter_px`` wide whose centre is in the image; precision over all
    detections (a detection matching any catalogued crater, whatever its size,
    is correct); radius error of the matches (detected ``sqrt(a b)`` vs the true
    radius).
  * Rocks (:func:`score_rocks`): recall per true-height bin (rocks at least
    ``min_diameter_px`` wide in the image), the relative height error of the
    matches, and precision.

  :func:`score_detectors` scores one frame (craters in tier 2, rocks in tier 3);
  :func:`merge_detector_scores` and :func:`summarise_detector_scores` pool the
  frames into the ``detectors`` section of ``metrics.json``.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping

import numpy as np
from scipy.optimize import linear_sum_assignment

from landsafe.terrain.frames import focal_length_px, pixel_directions, project_points, rays_world

__all__ = ["registration_error", "project_catalogue", "score_craters",
           "score_rocks", "score_detectors", "merge_detector_scores",
           "summarise_detector_scores"]


# --------------------------------------------------------------------------- registration
def _truth_points(truth, sensor):
    if not isinstance(truth, Mapping):
        return None
    if truth.get(f"{sensor}_points") is not None:
        return np.asarray(truth[f"{sensor}_points"], dtype=float)
    t = truth.get(sensor)
    if not isinstance(t, Mapping):
        return None
    for key in ("points", "xyz", "true_xyz"):
        if t.get(key) is not None:
            return np.asarray(t[key], dtype=float)
    return None


def registration_error(obs, meta: Mapping, truth: Mapping) -> dict:
    """Ground error of registering each sensor's pixels with the navigation pose.

    Radar and lidar pixels are placed at their measured range along their ray
    from ``meta["nav_pose"]`` (what the onboard registration does); camera pixels
    where their navigation ray meets the horizontal plane through the pixel's true
    ground point (the best surface the onboard estimate could give), so the
    camera number is the part of the error due to the pose alone. The error is
    the horizontal distance to the true point (metres).

    Returns
    -------
    {sensor: {"median_m", "p95_m", "n"}} for sensors with truth points.
    """
    pose = np.asarray(meta["nav_pose"], dtype=float)
    out = {}
    for sensor, attr in (("radar", "radar_range"), ("lidar", "lidar_range"),
                         ("camera", "camera")):
        true = _truth_points(truth, sensor)
        spec = (meta.get("sensors") or {}).get(sensor) or {}
        arr = getattr(obs, attr, None)
        if true is None or arr is None or "fov_deg" not in spec:
            continue
        shape = np.shape(arr)
        if true.shape[:2] != shape:
            continue
        o, d = rays_world(pose, pixel_directions(shape, float(spec["fov_deg"])))
        if sensor == "camera":
            with np.errstate(invalid="ignore", divide="ignore"):
                t = (true[..., 2] - o[2]) / d[..., 2]
            valid = np.isfinite(np.asarray(arr, float)) & np.isfinite(t)
        else:
            t = np.asarray(arr, dtype=float)
            valid = np.isfinite(t)
        valid &= np.isfinite(true).all(axis=-1)
        if not valid.any():
            continue
        p = o + t[..., None] * d
        err = np.hypot(*(p[..., :2] - true[..., :2])[valid].T)
        out[sensor] = {"median_m": float(np.median(err)),
                       "p95_m": float(np.percentile(err, 95)), "n": int(err.size)}
    return out


# --------------------------------------------------------------------------- detectors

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


def score_detectors(sample, detections: Mapping, meta: Mapping, catalogue,
                    terrain) -> dict | None:
    """Crater (tier 2) and rock (tier 3) detector scores of one frame against the catalogue.

    Uses :func:`score_craters` / :func:`score_rocks` with the frame's true pose
    (``sample.truth["pose"]``) and, for craters, the true terrain height as ground.
    None when the frame has no camera or the terrain no catalogue; ``{"error":
    message}`` when scoring failed (reported, not fatal).
    """
    cam = (meta.get("sensors") or {}).get("camera") or {}
    if catalogue is None or "camera" not in meta.get("active", ()) or "fov_deg" not in cam:
        return None
    pose = np.asarray(sample.truth["pose"], dtype=float)
    shape = tuple(int(v) for v in cam["shape"])
    out = {}
    tier = int(meta["tier"])
    try:
        if tier == 2:
            ground = terrain.height if terrain is not None else None
            out["craters"] = score_craters(detections.get("craters", []), catalogue.craters,
                                           pose=pose, shape=shape, fov_deg=cam["fov_deg"],
                                           ground=ground)
        elif tier == 3:
            out["rocks"] = score_rocks(detections.get("rocks", []), catalogue.rocks,
                                       pose=pose, shape=shape, fov_deg=cam["fov_deg"])
    except Exception as exc:  # reported, not fatal
        return {"error": f"{type(exc).__name__}: {exc}"}
    return out


_COUNT_KEYS = ("n_true", "n_detected", "n_matched")
_BIN_KEYS = ("recall_by_bin", "n_by_bin", "bins")


def _nanmean(v) -> float:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def merge_detector_scores(acc: dict, q: Mapping | None, tier: int) -> None:
    """Add one frame's :func:`score_detectors` result to the accumulator ``acc`` (in place)."""
    if not q or "error" in q:
        if q:
            acc.setdefault("errors", []).append(q["error"])
        return
    for det, vals in q.items():
        if not isinstance(vals, Mapping):
            continue
        d = acc.setdefault(det, {}).setdefault(str(tier), defaultdict(list))
        for k, v in vals.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                d[k].append(float(v))
            elif k in _BIN_KEYS:
                d[k].append(np.asarray(v, dtype=float))


def summarise_detector_scores(acc: dict) -> dict:
    """Counts summed over frames; recall = matched / true, precision = matched / detected
    when the counts are there; other numbers are means over frames."""
    out = {}
    for det, by_tier in acc.items():
        if det == "errors":
            out["errors"] = sorted(set(by_tier))[:5]
            continue
        out[det] = {}
        for tier, vals in by_tier.items():
            d = {k: float(np.nansum(v)) if k in _COUNT_KEYS else _nanmean(v)
                 for k, v in vals.items() if k not in _BIN_KEYS}
            if d.get("n_true") and "n_matched" in d:
                d["recall"] = d["n_matched"] / d["n_true"]
            if d.get("n_detected") and "n_matched" in d:
                d["precision"] = d["n_matched"] / d["n_detected"]
            if vals.get("n_by_bin"):
                n = np.sum(vals["n_by_bin"], axis=0)
                hit = np.nansum(np.asarray(vals["recall_by_bin"]) * np.asarray(vals["n_by_bin"]),
                                axis=0)
                d["bins_m"] = np.asarray(vals["bins"][0]).tolist()
                d["recall_by_bin"] = np.where(n > 0, hit / np.maximum(n, 1), np.nan).tolist()
                d["n_by_bin"] = n.tolist()
            d["n_frames"] = max(len(v) for v in vals.values())
            out[det][tier] = d
    return out
