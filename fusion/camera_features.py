"""Camera features: f3, f4, f5 (Eqs. 3-5), the ``landsafe`` set's texture and rock height.

The image is reduced in ``s × s`` pixel blocks (registered by the block
centre's ray) before it is binned into the safety cells; the crater and rock
detectors run on the full image with the sun's direction in the image and its
elevation above the local ground, both in radians.

Scale-free texture (:func:`texture_blocks`): the image divided by its local
background mean (a box of a few footprints), the *background ratio*, is 1 on
lit plains, near 0 in shadow, and does not change with exposure, albedo or
the sun's brightness.  Per cell: the largest gradient magnitude of the ratio
(``texture_gradient``, per pixel), its standard deviation
(``texture_spread``) and the share of pixels below a shadow ratio
(``shadow_fraction``), all at pixel scale (no smoothing across cells).

``rock_height`` registers each detected rock on the ground (its pixel's ray
and the camera range there) and applies the truth's footprint reach rule
(:func:`~landsafe.fusion.rocks.footprint_rock_height`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from landsafe.fusion.craters import crater_map, detect_craters
from landsafe.fusion.registration import (
    CellBinner,
    camera_ranges,
    register_camera,
    sensor_geometry,
)
from landsafe.fusion.rocks import detect_rocks, footprint_rock_height, rock_map
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import focal_length_px, rays_world

__all__ = ["CameraLayers", "TEXTURE_FEATURES", "blocks", "camera_layers",
           "camera_roughness_blocks", "choose_stride", "sun_azimuth_in_image", "sun_in_image",
           "texture_blocks"]

#: The scale-free texture features (:func:`texture_blocks`).
TEXTURE_FEATURES = ("texture_gradient", "texture_spread", "shadow_fraction")

#: Below this sun elevation above the local ground (and this close to the zenith)
#: shadows are unusable, so f4 / f5 stay missing.
_MIN_SHADOW_ELEVATION_RAD = float(np.radians(0.5))


@dataclass(eq=False)
class CameraLayers:
    """What the camera contributes to a frame's features.

    ``features`` and ``aux`` hold (ny, nx) layers (the f3-f5 that were asked for
    and the camera's aux layers), ``observed`` the cells the camera saw, ``info``
    scalars (gsd, stride, window, sun in the image, registration sources).
    """

    observed: np.ndarray
    features: dict = field(default_factory=dict)
    aux: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    craters: list = field(default_factory=list)
    rocks: list = field(default_factory=list)


def sun_azimuth_in_image(sun_direction, pose: np.ndarray) -> float:
    """Direction toward the sun in an image, radians in [0, 2 pi).

    Measured from the +column axis toward image up (−row), the convention of
    :func:`~landsafe.fusion.craters.detect_craters` and
    :func:`~landsafe.fusion.rocks.detect_rocks`: the terrain-frame sun
    direction projected onto the image plane of ``pose``.
    """
    d = np.asarray(sun_direction, dtype=float) @ np.asarray(pose)[:3, :3]  # sensor frame
    return float(np.arctan2(-d[1], d[0]) % (2.0 * np.pi))


def sun_in_image(meta, plane) -> tuple[float, float]:
    """Sun azimuth in the image and elevation above the local ground plane, radians.

    Reads the frame meta's ``sun.direction`` (a unit vector in the terrain frame)
    and ``nav_pose``; a frame without them is a ConfigError (no default sun).
    """
    try:
        direction = np.asarray(meta["sun"]["direction"], dtype=float)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"frame meta: 'sun' with 'direction' is required ({exc!r})") from None
    if direction.shape != (3,) or not np.isfinite(direction).all() or not direction.any():
        raise ConfigError(f"frame meta sun.direction = {direction.tolist()!r}: expected a "
                          "non-zero 3-vector")
    direction = direction / np.linalg.norm(direction)
    az = sun_azimuth_in_image(direction, np.asarray(meta["nav_pose"], dtype=float))
    n = np.array([-plane[0], -plane[1], 1.0])
    n /= np.linalg.norm(n)
    el = float(np.arcsin(np.clip(direction @ n, -1.0, 1.0)))
    return az, el


def choose_stride(shape, px_per_cell: float, target: float = 3.0) -> int:
    """Largest power-of-two block side dividing the image with >= ``target`` blocks per cell."""
    s = 1
    while (shape[0] % (2 * s) == 0 and shape[1] % (2 * s) == 0
           and px_per_cell / (2 * s) >= target):
        s *= 2
    return s


def blocks(a, s, how):
    """Reduce ``s × s`` pixel blocks (sum in float64 for float input, any, max).

    Strided slice-adds: several times faster than ``reshape(...).sum(axis=(1, 3))``.
    """
    if s == 1:
        return a.astype(np.float64) if how == "sum" else a.copy()
    op = np.add if how == "sum" else np.maximum
    if how == "any":
        a = a.view(np.uint8) if a.dtype == bool else (a != 0).view(np.uint8)
    elif how == "sum" and a.dtype == bool:
        a = a.view(np.uint8).astype(np.float32)
    cols = a[:, 0::s].copy()
    for k in range(1, s):
        op(cols, a[:, k::s], out=cols)
    out = cols[0::s].copy()
    for k in range(1, s):
        op(out, cols[k::s], out=out)
    if how == "any":
        return out.astype(bool)
    return out.astype(np.float64) if how == "sum" else out


def camera_roughness_blocks(img, s, window_px, finite=None, *, s1=None):
    """Eq. 3 at block resolution: variance over ~window_px, smoothed over 3×3 blocks.

    ``s1``: the block sums of the image (NaN as 0) when the caller has them already.
    """
    if finite is None or finite.all():
        v = img
        n = np.full((img.shape[0] // s, img.shape[1] // s), float(s * s))
    else:
        v = np.where(finite, img, np.float32(0.0))
        n = blocks(finite, s, "sum")
    if s1 is None:
        s1 = blocks(v, s, "sum")
    s2 = blocks(v * v, s, "sum")
    wb = max(1, int(round(window_px / s)))
    if wb > 1:
        n, s1, s2 = (ndimage.uniform_filter(a, wb, mode="nearest") for a in (n, s1, s2))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / n
        var = np.maximum(s2 / n - mean * mean, 0.0)  # Eq. 3
    var[~(n >= 0.5 * s * s)] = np.nan  # fewer than half the pixels valid
    ok = np.isfinite(var)
    sm = ndimage.uniform_filter(np.where(ok, var, 0.0), 3, mode="nearest")
    wt = ndimage.uniform_filter(ok.astype(np.float64), 3, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = sm / wt  # "then smoothed to limit noise effects"
    out[~ok] = np.nan
    return out


def texture_blocks(img, s, background_px, shadow_ratio, finite=None, *, s1=None) -> dict:
    """Background-ratio statistics of ``s × s`` pixel blocks (scale-free texture).

    The background is the mean intensity over a box of about ``background_px``
    pixels (at least 3 blocks; NaN-aware), computed on the block means; the
    ratio is ``image / background``.  Per block (``(rows // s, cols // s)``
    arrays): ``n`` valid pixels, ``r1`` / ``r2`` sums of the ratio and of its
    square, ``shadow`` pixels with ratio below ``shadow_ratio``, ``grad`` the
    largest gradient magnitude of the ratio, per pixel (central differences,
    0 across the image border; the background is taken constant within a
    block, it varies over several).
    All dimensionless and unchanged when the image is multiplied by a constant.
    ``s1``: the block sums of the image (NaN as 0) when the caller has them.
    """
    all_finite = finite is None or bool(finite.all())
    v = img if all_finite else np.where(finite, img, np.float32(0.0))
    n = (np.full((img.shape[0] // s, img.shape[1] // s), float(s * s)) if all_finite
         else blocks(finite, s, "sum"))
    if s1 is None:
        s1 = blocks(v, s, "sum")
    wb = max(3, 2 * int(round(0.5 * (background_px / s - 1.0))) + 1)  # odd, >= 3 blocks
    with np.errstate(invalid="ignore", divide="ignore"):
        bg = (ndimage.uniform_filter(s1, wb, mode="nearest")
              / ndimage.uniform_filter(n, wb, mode="nearest"))
    bg[~(bg > 0)] = np.nan
    gsq = np.zeros_like(img)  # |central difference|^2 (0 across the image border)
    np.square(img[2:] - img[:-2], out=gsq[1:-1])
    gsq[:, 1:-1] += np.square(img[:, 2:] - img[:, :-2])
    if not all_finite:
        gsq[~np.isfinite(gsq)] = 0.0
    # deviations from the background, summed per block (no float32 cancellation);
    # the block background broadcast over each block's pixels
    nr, nc = bg.shape
    h, w = nr * s, nc * s
    bg4 = bg.astype(np.float32)[:, None, :, None]
    dev = (img[:h, :w].reshape(nr, s, nc, s) - bg4).reshape(h, w)
    if not all_finite:
        dev[~finite[:h, :w]] = 0.0
    dark = (dev.reshape(nr, s, nc, s) < np.float32(shadow_ratio - 1.0) * bg4).reshape(h, w)
    d1, d2 = blocks(dev, s, "sum"), blocks(dev * dev, s, "sum")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = {"n": n, "r1": n + d1 / bg, "r2": n + 2.0 * d1 / bg + d2 / (bg * bg),
               "shadow": blocks(dark, s, "sum"),
               "grad": 0.5 * np.sqrt(blocks(gsq, s, "max")) / bg}
    empty = n == 0
    for k in ("r1", "r2", "grad"):
        out[k][empty] = np.nan
    return out


def _texture_cells(tex, cells: CellBinner) -> dict:
    """Per-cell texture features from :func:`texture_blocks`' block layers."""
    n = cells.sum(tex["n"])
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = cells.sum(tex["r1"]) / n
        var = np.maximum(cells.sum(tex["r2"]) / n - mean * mean, 0.0)
        frac = cells.sum(tex["shadow"]) / n
    seen = n > 0
    return {"texture_gradient": cells.max(tex["grad"]),
            "texture_spread": np.where(seen, np.sqrt(var), np.nan),
            "shadow_fraction": np.where(seen, frac, np.nan)}


def _rocks_on_ground(rocks, meta, geo, lidar, radar, plane):
    """Ground ``x, y`` (m) and diameter (m) of detected rocks: their pixel's ray and range."""
    f = focal_length_px(geo.shape[1], geo.fov_deg)
    rc = np.array([[r.row, r.col] for r in rocks], dtype=np.float64)
    u = (rc[:, 1] - 0.5 * geo.shape[1]) / f
    v = (rc[:, 0] - 0.5 * geo.shape[0]) / f
    d = np.stack([u, v, np.ones_like(u)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    _, dirs = rays_world(geo.pose, d)
    rng, _ = camera_ranges(dirs, lidar, radar, plane, geo.origin)
    xyz = geo.origin + rng[:, None] * dirs
    width = np.array([r.width_px for r in rocks]) * rng * geo.pitch_rad
    return xyz[:, 0], xyz[:, 1], width


def _rocks_at_their_range(rocks, s, brange, geo, gsd):
    """Rescale rock heights with the gsd at each rock (registered camera range there).

    :func:`detect_rocks` uses one gsd for the whole image; the shadow of a rock
    farther away covers fewer pixels.  (Rescaling with the sun elevation above
    the lidar's 9×9-window plane at each rock was tried on a procedural
    terrain and made the heights worse: that plane is far coarser than the
    ground a shadow falls on.)
    """
    if not rocks:
        return rocks
    nb_r, nb_c = brange.shape
    br = np.clip((np.array([r.row for r in rocks]) // s).astype(int), 0, nb_r - 1)
    bc = np.clip((np.array([r.col for r in rocks]) // s).astype(int), 0, nb_c - 1)
    rng = brange[br, bc]
    scale = np.where(np.isfinite(rng), rng * geo.pitch_rad / gsd, 1.0)
    return [dataclasses.replace(r, height=float(r.height * k)) for r, k in zip(rocks, scale,
                                                                                strict=True)]


def _margin_px(detections, s, brange, geo, margin_m):
    """``margin_m`` in pixels at each detection (the gsd of its registered range)."""
    if not detections or margin_m <= 0:
        return 0.0
    nb_r, nb_c = brange.shape
    br = np.clip((np.array([d.row for d in detections]) // s).astype(int), 0, nb_r - 1)
    bc = np.clip((np.array([d.col for d in detections]) // s).astype(int), 0, nb_c - 1)
    gsd = brange[br, bc] * geo.pitch_rad
    fallback = float(np.nanmedian(brange)) * geo.pitch_rad
    return margin_m / np.where(np.isfinite(gsd) & (gsd > 0), gsd, fallback)


def camera_layers(camera, meta, grid, lidar, radar, plane, wanted, *, stride,
                  rock_height_limit_m, hazard_margin_m, footprint_radius_m=2.0,
                  texture_background_m=12.0, shadow_ratio=0.55,
                  rock_reach_margin_m=0.0, rock_position="cell") -> CameraLayers:
    """The camera features that ``wanted`` names, and the camera's aux layers.

    f3, f4, f5 (Eqs. 3-5), and the ``landsafe`` set's ``rock_height``,
    ``texture_gradient``, ``texture_spread``, ``shadow_fraction`` (module
    docstring).  Camera pixels are registered in ``s × s`` blocks (the block
    centre's ray), about 3 blocks per cell side; image-space maps are reduced
    per block (sum, any, max) and binned into the cells.
    """
    out = CameraLayers(observed=np.zeros(grid.shape, bool))
    features, aux, info = out.features, out.aux, out.info
    geo = sensor_geometry(meta, "camera")
    if camera.shape != geo.shape:
        raise ConfigError(f"camera: shape {camera.shape}, meta says {list(geo.shape)}")
    if lidar is not None:
        ref_range = float(np.nanmedian(lidar.range))
    elif radar is not None:
        ref_range = float(np.nanmedian(radar.range))
    else:
        ref_range = float(meta["altitude"])
    px_per_cell = grid.cell / (ref_range * geo.pitch_rad)
    s = int(stride) if stride else choose_stride(geo.shape, px_per_cell)
    if s < 1 or geo.shape[0] % s or geo.shape[1] % s:
        raise ConfigError(f"camera_stride = {s}: must divide the camera shape {geo.shape}")
    bpts, brange, bsrc = register_camera(meta, lidar, radar, stride=s, plane=plane)
    gsd = float(np.nanmedian(brange)) * geo.pitch_rad
    img = camera.astype(np.float32)
    finite_px = np.isfinite(img)
    all_finite = bool(finite_px.all())
    if not all_finite:  # blocks without a valid pixel register nowhere
        bpts = np.where(blocks(finite_px, s, "any")[..., None], bpts, np.nan)
    cells = CellBinner(grid, bpts)
    count_b = cells.count()
    out.observed = count_b > 0
    aux["count_camera"] = count_b * s * s
    aux["range_camera"] = cells.mean(brange)
    # block sums of the image (NaN as 0), shared by the mean intensity and Eq. 3
    block_sum = blocks(img if all_finite else np.where(finite_px, img, np.float32(0.0)), s,
                        "sum")
    with np.errstate(invalid="ignore", divide="ignore"):
        block_mean = (block_sum / (s * s) if all_finite else
                      block_sum / blocks(finite_px, s, "sum"))
    aux["camera_intensity"] = cells.mean(block_mean)
    window_px = grid.cell / gsd  # Eq. 3 window: one cell
    info.update(camera_gsd_m=gsd, camera_stride=s, camera_window_px=float(window_px),
                camera_source_lidar=float(np.mean(bsrc == 2)),
                camera_source_radar=float(np.mean(bsrc == 1)),
                camera_source_plane=float(np.mean(bsrc == 0)))
    if "camera_roughness" in wanted:
        features["camera_roughness"] = cells.mean(
            camera_roughness_blocks(img, s, window_px, finite_px, s1=block_sum))
    if any(f in wanted for f in TEXTURE_FEATURES):
        tex = texture_blocks(img, s, texture_background_m / gsd, shadow_ratio, finite_px,
                             s1=block_sum)
        features.update({k: v for k, v in _texture_cells(tex, cells).items() if k in wanted})
        info["texture_background_px"] = float(texture_background_m / gsd)
    az, el = sun_in_image(meta, plane)
    info.update(sun_azimuth_image_deg=float(np.degrees(az)),
                sun_elevation_local_deg=float(np.degrees(el)))
    if not _MIN_SHADOW_ELEVATION_RAD < el < 0.5 * np.pi - _MIN_SHADOW_ELEVATION_RAD:
        return out  # no usable shadows: f4 / f5 stay missing (NaN)
    if "craters" in wanted:
        craters = detect_craters(img, az, el, gsd)
        cmap = crater_map(craters, img.shape,
                          margin_px=_margin_px(craters, s, brange, geo, hazard_margin_m))
        features["craters"] = cells.any(blocks(cmap, s, "any"))  # Eq. 4 (+ footprint margin)
        info["n_craters"] = len(craters)
        out.craters = craters
    if "rocks" in wanted or "rock_height" in wanted:
        rocks = detect_rocks(img, az, el, gsd)
        rocks = _rocks_at_their_range(rocks, s, brange, geo, gsd)
        nb = (img.shape[0] // s, img.shape[1] // s)
        if "rocks" in wanted:
            m = blocks(rock_map(rocks, img.shape, min_height=rock_height_limit_m,
                                 margin_px=_margin_px(rocks, s, brange, geo, hazard_margin_m)),
                        s, "any")
            features["rocks"] = cells.any(m)  # Eq. 5 (+ footprint margin)
        rh = np.zeros(nb)
        for r in rocks:
            br = int(np.clip(r.row // s, 0, nb[0] - 1))
            bc = int(np.clip(r.col // s, 0, nb[1] - 1))
            rh[br, bc] = max(rh[br, bc], r.height)
        aux["rock_height_cell"] = cells.max(rh)
        if "rock_height" in wanted:  # the truth's footprint reach rule, detected rocks
            if rocks:
                x, y, diam = _rocks_on_ground(rocks, meta, geo, lidar, radar, plane)
                reach = footprint_rock_height(x, y, diam, [r.height for r in rocks], grid,
                                              footprint_radius_m, position=rock_position,
                                              margin_m=rock_reach_margin_m)
            else:
                reach = np.zeros(grid.shape)
            features["rock_height"] = np.where(out.observed, reach, np.nan)
        info["n_rocks"] = len(rocks)
        out.rocks = rocks
    return out
