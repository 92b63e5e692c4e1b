"""``render_frame``: all active sensors of one descent frame, rendered physically.

One mesh per frame (:func:`landsafe.render.scene.build_scene`, the window the
active sensors see at the finest active GSD under a vertex budget) is shared
by the camera (Mitsuba ``direct``), the lidar and the radar (ray casts).
Sensors render on the frame's **true** pose; the observation's ``meta``
carries only the navigation pose (:func:`landsafe.render.descent.frame_meta`).

Range limits (Table 1): lidar and radar returns outside ``[range_min,
range_max]`` (measured range along the ray) are NaN. The camera, a passive
imager without a range gate, applies its limits (0-8 km) to the frame's
altitude, consistent with Table 2: above 8 km its image is NaN (counts 0)
even if listed as active; at 8 km with a tilted boresight its slant ranges
may exceed 8 km and it still images.

Noise: the root ``seed`` spawns one stream per sensor
(:data:`landsafe.render.noise.STREAMS`); geometry draws no random numbers, so
a different seed changes only the noise.

Many frames in one process: every frame's Mitsuba objects are released and
drjit's memory cache flushed after the frame (:func:`release`); kernels are
reused across frames (poses, sun and mesh are data, not literals). Mitsuba's
JIT state still grows slowly over thousands of scenes (upstream issue #1533):
long runs should recycle worker processes (the dataset builder does).
"""

from __future__ import annotations

import gc

import numpy as np

from landsafe.render.camera import (
    apply_motion_blur,
    auto_exposure,
    expose,
    motion_blur_shift,
    render_radiance,
)
from landsafe.render.descent import frame_meta
from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
from landsafe.render.geometry import Sun
from landsafe.render.lidar import render_lidar
from landsafe.render.noise import noise_streams, seed_record
from landsafe.render.observation import Observation, hazard_masks
from landsafe.render.radar import render_radar
from landsafe.render.scene import build_scene
from landsafe.render.sensors import SensorRig
from landsafe.terrain.config import ConfigError
from landsafe.terrain.frames import pixel_directions, rays_world

__all__ = ["render_frame", "release"]


def _nan(shape, dtype=np.float32):
    return np.full(shape, np.nan, dtype=dtype)


def release() -> None:
    """Free Mitsuba/drjit memory held by finished frames."""
    gc.collect()
    try:
        import drjit as dr

        dr.flush_malloc_cache()
    except Exception:  # pragma: no cover - drjit missing or too old
        pass


def render_frame(terrain, frame, rig: SensorRig | None, sun: Sun, *,
                 seed=0, noise: bool = True, truth: bool = True,
                 vertex_budget: int = DEFAULT_VERTEX_BUDGET, gsd_factor: float = 1.0,
                 scene=None) -> Observation:
    """Render the active sensors of ``frame`` over ``terrain``.

    Parameters
    ----------
    terrain : object with ``height(x, y)`` (optionally ``albedo``, ``catalogue``)
    frame : Frame
        From :class:`~landsafe.render.Descent` (``pose``, ``nav_pose``,
        ``active``, ``angular_rate``...).
    rig : SensorRig, default ``SensorRig()`` (Table 1)
    sun : Sun
        Required: a frame has no default sun.
    seed : int or SeedSequence
        Root of the per-sensor noise streams (recorded in ``truth["render"]``).
    noise : bool
        False = noise-free sensors (no shot/read noise, dropouts, range noise;
        quantisation stays).
    truth : bool
        Also compute the per-pixel hazard masks (true XYZ are always kept).
    vertex_budget, gsd_factor :
        Meshing (see :func:`~landsafe.render.scene.build_scene`).
    scene : FrameScene, optional
        Reuse a scene built for this frame (tests, benchmarks).

    Returns
    -------
    Observation
    """
    rig = rig or SensorRig()
    if not isinstance(sun, Sun):
        raise ConfigError(f"sun = {sun!r}: expected a landsafe.render.Sun (no default sun)")
    streams = noise_streams(seed)
    rngs = {k: np.random.default_rng(s) for k, s in streams.items()}
    active = tuple(frame.active)
    pose = np.asarray(frame.pose, dtype=float)
    meta = frame_meta(frame, rig, sun)
    tr: dict = {"pose": pose.copy(), "altitude": float(frame.altitude), "hazards": {},
                "frame": frame.truth()}
    out = {
        "camera": _nan(rig.camera.shape), "camera_counts": None,
        "lidar_range": _nan(rig.lidar.shape), "lidar_intensity": _nan(rig.lidar.shape),
        "radar_range": _nan(rig.radar.shape), "radar_waveform": None,
        "radar_window_start": None,
    }
    fs = scene
    if active and fs is None:
        fs = build_scene(terrain, pose, rig, active, sun=sun if "camera" in active else None,
                         vertex_budget=vertex_budget, gsd_factor=gsd_factor)
    if fs is not None:
        tr["render"] = {"mesh": [p.to_dict() for p in fs.mesh.patches],
                        "vertices": int(fs.mesh.vertex_count)}
    if "camera" in active:
        cam = rig.camera
        mi_seed = int(rngs["camera_sampler"].integers(0, 2**31 - 1))
        radiance = render_radiance(fs, pose, cam, seed=mi_seed)
        t_exp = auto_exposure(radiance, cam)
        blur = (0.0, 0.0)
        if cam.motion_blur:
            blur = motion_blur_shift(frame.angular_rate, t_exp, cam.shape, cam.fov_deg)
            radiance_b = apply_motion_blur(radiance, blur)
        else:
            radiance_b = radiance
        ex = expose(radiance_b, cam, rng=rngs["camera"] if noise else None, exposure_s=t_exp)
        o, d = rays_world(pose, pixel_directions(cam.shape, cam.fov_deg))
        hits = fs.cast(o, d.reshape(-1, 3), sort=False)  # pixel centres: truth XYZ
        r_px = hits.t.reshape(cam.shape)
        # a passive imager has no range gate: its Table-1 limits apply to the altitude
        on = cam.range_min <= frame.altitude <= cam.range_max
        image = ex["image"] if on else np.full(cam.shape, np.nan, dtype=np.float32)
        out["camera"] = image.astype(np.float32)
        out["camera_counts"] = ex["counts"] if on else np.zeros(cam.shape, dtype=np.uint16)
        meta["sensors"]["camera"].update(exposure_s=ex["exposure_s"],
                                         gain_e_per_count=ex["gain_e_per_count"])
        tr["camera_radiance"] = radiance_b.astype(np.float32)
        tr["camera_blur_px"] = [float(blur[0]), float(blur[1])]
        pts = hits.points.reshape(*cam.shape, 3)
        tr["camera_points"] = pts.astype(np.float32)
        tr["camera_true_range"] = r_px.astype(np.float32)
        if truth:
            tr["hazards"]["camera"] = hazard_masks(terrain, pts)
    if "lidar" in active:
        li = render_lidar(fs, pose, rig.lidar, rng=rngs["lidar"] if noise else None)
        out["lidar_range"], out["lidar_intensity"] = li["range"], li["intensity"]
        tr["lidar_points"] = li["points"].astype(np.float32)
        tr["lidar_true_range"] = li["true_range"].astype(np.float32)
        tr["lidar_dropout"] = li["dropout"]
        if truth:
            tr["hazards"]["lidar"] = hazard_masks(terrain, li["points"])
    if "radar" in active:
        ra = render_radar(fs, pose, rig.radar, rng=rngs["radar"] if noise else None)
        out["radar_range"] = ra["range"]
        out["radar_waveform"], out["radar_window_start"] = ra["waveform"], ra["window_start"]
        tr["radar_points"] = ra["points"].astype(np.float32)
        tr["radar_true_range"] = ra["true_range"].astype(np.float32)
        meta["sensors"]["radar"]["noise_sigma"] = float(ra["noise_sigma"])
        if truth:
            tr["hazards"]["radar"] = hazard_masks(terrain, ra["points"])
    tr.setdefault("render", {})["seeds"] = seed_record(streams)
    tr["render"]["noise"] = bool(noise)
    obs = Observation(meta=meta, truth=tr, **out)
    if scene is None:
        del fs
        release()
    return obs
