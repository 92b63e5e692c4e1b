"""Scanning lidar: time-of-flight range and return intensity per scan ray.

Each scan ray (``pixel_directions(shape, ray_fov_deg)`` on the true pose: the
7.2 deg scan by default, :class:`~landsafe.render.sensors.LidarSpec`) is cast
with :meth:`FrameScene.cast` (one ``ray_intersect`` kernel on a 64-byte-aligned
batch in the cached Morton order of the scan grid): the true range is the
distance along the ray (time of flight x c / 2). Measurement model:

* relative return power ``s = (albedo / 0.25) * cos(incidence) * (1 km / R)^2``
  (an extended Lambertian target fills the spot) -> ``lidar_intensity``;
* detection probability ``1 - exp(-snr_at_1km * s / snr_threshold)``; rays
  with incidence beyond ``max_incidence_deg`` always drop out (NaN);
* Gaussian range noise ``range_sigma_m``, multiplicative intensity noise
  ``1 / sqrt(snr)``;
* range gate: measured ranges outside ``[range_min, range_max]`` are NaN.
"""

from __future__ import annotations

import functools

import numpy as np

from landsafe.render.raycast import morton_order
from landsafe.terrain.frames import pixel_directions

__all__ = ["render_lidar", "scan_grid"]


@functools.lru_cache(maxsize=64)
def scan_grid(shape: tuple[int, int], fov_deg: float):
    """Sensor-frame unit directions (rows*cols, 3) of a scan grid and their Morton order."""
    d = pixel_directions(tuple(shape), fov_deg).reshape(-1, 3)
    order = morton_order(d)
    d.flags.writeable = False
    order.flags.writeable = False
    return d, order


def render_lidar(frame_scene, pose, spec, *, rng=None) -> dict:
    """Render the lidar on ``pose``.

    Parameters
    ----------
    frame_scene : FrameScene
    pose : (4, 4) true pose
    spec : LidarSpec
    rng : numpy.random.Generator or None
        ``None`` (or ``spec.noise`` false) = noise-free, no random dropouts.

    Returns
    -------
    dict: ``range``, ``intensity`` float32 (rows, cols) (NaN = no return);
    truth: ``true_range``, ``points`` (rows, cols, 3), ``incidence`` (rad),
    ``normals``, ``dropout`` (bool).
    """
    shape = spec.shape
    pose = np.asarray(pose, dtype=float)
    d_sensor, order = scan_grid(shape, float(spec.ray_fov_deg))
    o, d = pose[:3, 3], d_sensor @ pose[:3, :3].T
    hits = frame_scene.cast(o, d, order=order)
    r_true = hits.t
    cos_i = np.clip(-np.einsum("ij,ij->i", hits.normals, d), 0.0, 1.0)
    albedo = frame_scene.albedo_at(hits)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (albedo / 0.25) * cos_i * (1000.0 / r_true) ** 2
    incidence = np.arccos(cos_i)
    keep = hits.valid & (incidence <= np.radians(spec.max_incidence_deg))
    r = r_true.copy()
    inten = s.copy()
    if rng is not None and spec.noise:
        snr = spec.snr_at_1km * np.nan_to_num(s)
        p_det = 1.0 - np.exp(-snr / spec.snr_threshold)
        u = rng.random(r.shape)
        keep &= u < p_det
        r = r + rng.normal(0.0, spec.range_sigma_m, size=r.shape)
        with np.errstate(invalid="ignore", divide="ignore"):
            inten = inten * (1.0 + rng.normal(size=r.shape) / np.sqrt(np.maximum(snr, 1e-12)))
        inten = np.maximum(inten, 0.0)
    in_gate = (r >= spec.range_min) & (r <= spec.range_max)
    ok = keep & in_gate
    out_r = np.where(ok, r, np.nan).astype(np.float32).reshape(shape)
    out_i = np.where(ok, inten, np.nan).astype(np.float32).reshape(shape)
    return {
        "range": out_r,
        "intensity": out_i,
        "true_range": r_true.reshape(shape),
        "points": hits.points.reshape(*shape, 3),
        "normals": hits.normals.reshape(*shape, 3),
        "incidence": incidence.reshape(shape),
        "dropout": (hits.valid & ~keep).reshape(shape),
    }
