"""Descent camera: Mitsuba ``direct`` rendering under a hard directional sun.

Pipeline (units in brackets):

1. radiance [W m^-2 sr^-1]: ``mi.render`` of the frame's terrain with the
   ``direct`` integrator (emitter sampling only), a ``directional`` sun of
   ``sun_irradiance`` from the sun direction (hard shadows) and the camera's
   BSDF (Lambert or lunar-Lambert, :mod:`landsafe.render.bsdf`), pinhole
   ``perspective`` sensor on the **true** pose, box pixel filter, ``spp``
   samples per pixel (sampler seed from the camera stream);
2. optional motion blur: the image moves by ``f * omega * exposure`` pixels
   during the exposure (rotation about the sensor x axis moves it along the
   rows, about y along the columns; roll about the boresight is neglected),
   applied as the mean of shifted copies;
3. exposure [s]: fixed or automatic (99.5th percentile at ``target_fill`` of
   the full well);
4. detector: electrons = radiance x responsivity x exposure, shot noise,
   read noise, quantisation (:func:`landsafe.render.noise.detector_counts`);
5. the linear float image is the counts calibrated back to radiance.
"""

from __future__ import annotations

import math

import numpy as np

from landsafe.render.geometry import mitsuba_to_world
from landsafe.render.noise import detector_counts
from landsafe.terrain.frames import focal_length_px

__all__ = ["render_radiance", "auto_exposure", "expose", "motion_blur_shift", "apply_motion_blur",
           "sun_emitter", "CAMERA_INTEGRATOR"]

#: The integrator: direct illumination, emitter samples only (a directional sun
#: cannot be hit by BSDF samples).
CAMERA_INTEGRATOR = {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}


def sun_emitter(sun, irradiance: float) -> dict:
    """Mitsuba ``directional`` emitter dict for a :class:`~landsafe.render.Sun`."""
    return {
        "type": "directional",
        "direction": [float(-c) for c in sun.direction],  # direction of travel of sunlight
        "irradiance": {"type": "rgb", "value": float(irradiance)},
    }


def render_radiance(frame_scene, pose, spec, *, seed: int = 0, shape=None) -> np.ndarray:
    """Noise-free radiance image on ``pose`` (W m^-2 sr^-1), float32 (rows, cols).

    ``frame_scene`` must have been built with a sun (:func:`build_scene`
    with ``sun=``).
    """
    mi = frame_scene.mi
    rows, cols = shape or spec.shape
    local = np.array(pose, dtype=float)
    local[:3, 3] -= frame_scene.offset
    sensor = mi.load_dict({
        "type": "perspective",
        "fov": float(spec.fov_deg),
        "fov_axis": "x",
        "near_clip": 0.01,
        "far_clip": 1e6,
        "to_world": mi.ScalarTransform4f(mitsuba_to_world(local)),
        "film": {"type": "hdrfilm", "width": int(cols), "height": int(rows),
                 "rfilter": {"type": "box"}, "pixel_format": "luminance"},
        "sampler": {"type": "independent", "sample_count": int(spec.spp)},
    })
    img = mi.render(frame_scene.scene, sensor=sensor, spp=int(spec.spp), seed=int(seed))
    return np.array(img, dtype=np.float32).reshape(rows, cols)


def motion_blur_shift(angular_rate, exposure_s: float, shape,
                      fov_deg: float) -> tuple[float, float]:
    """Image displacement (d_row, d_col) in pixels during one exposure.

    ``angular_rate`` is the body-frame rate (rad/s). A rotation about the
    sensor y axis by ``a`` turns the boresight toward +x, so the scene moves
    by ``-f a`` columns; about x, by ``+f a`` rows.
    """
    f = focal_length_px(shape[1], fov_deg)
    wx, wy = float(angular_rate[0]), float(angular_rate[1])
    return f * wx * exposure_s, -f * wy * exposure_s


def apply_motion_blur(img: np.ndarray, shift_rc) -> np.ndarray:
    """Mean of copies of ``img`` shifted along the segment ``0 .. shift_rc`` (pixels)."""
    from scipy.ndimage import shift as nd_shift

    length = math.hypot(*shift_rc)
    if length < 0.05:
        return img
    n = int(math.ceil(2 * length)) + 1
    acc = np.zeros_like(img, dtype=np.float64)
    for s in np.linspace(-0.5, 0.5, n):
        acc += nd_shift(img, (s * shift_rc[0], s * shift_rc[1]), order=1, mode="nearest")
    return (acc / n).astype(np.float32)


def auto_exposure(radiance: np.ndarray, spec) -> float:
    """Exposure time (s): fixed, or the 99.5th percentile at ``target_fill`` of full well."""
    if not spec.auto_exposure:
        return float(spec.exposure_s)
    rad = np.nan_to_num(np.asarray(radiance, dtype=np.float64))
    ref = float(np.percentile(rad, 99.5)) if rad.size else 0.0
    t = spec.target_fill * spec.full_well / (spec.responsivity * ref) if ref > 0 else 1.0
    return float(np.clip(t, 1e-6, 1.0))


def expose(radiance: np.ndarray, spec, *, rng=None, exposure_s=None) -> dict:
    """Turn radiance into detector counts and a calibrated linear image.

    Parameters
    ----------
    radiance : (rows, cols) float, W m^-2 sr^-1
    spec : CameraSpec
    rng : numpy.random.Generator or None
        Noise stream; ``None`` (or ``spec.noise`` false) = no shot/read noise.
    exposure_s : float, optional
        Exposure time; default :func:`auto_exposure`.

    Returns
    -------
    dict with ``image`` (float32 radiance), ``counts`` (uint16), ``exposure_s``,
    ``gain_e_per_count``.
    """
    rad = np.nan_to_num(np.asarray(radiance, dtype=np.float64))
    t = auto_exposure(rad, spec) if exposure_s is None else float(exposure_s)
    electrons = rad * spec.responsivity * t
    counts, gain = detector_counts(
        electrons, full_well=spec.full_well, read_noise_e=spec.read_noise_e,
        bit_depth=spec.bit_depth, rng=rng if spec.noise else None,
    )
    image = (counts.astype(np.float64) * gain / (spec.responsivity * t)).astype(np.float32)
    return {"image": image, "counts": counts, "exposure_s": t, "gain_e_per_count": gain}
