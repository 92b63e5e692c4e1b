"""Render benchmarks for ``landsafe bench`` (medians; targets from the issue).

Targets on the 2-core reference machine: camera 1024^2 at 4 spp <= 1.5 s
warm, lidar 100^2 <= 10 ms, radar 10x10 <= 5 ms per frame, and the ray path
(:meth:`FrameScene.cast`: cached Morton order, one aligned float32 batch,
one kernel that gathers, intersects (minimal flags) and scatters the hits
back to input order) at >= 0.8x the ray rate
of plain ``scene.ray_intersect`` on the same rays. Every result records the
1-minute load average (the machine is shared).
"""

from __future__ import annotations

import functools
import subprocess
import sys
import time

import numpy as np

from landsafe.terrain.tables import SENSORS, TIER_SENSORS
from landsafe.terrain.timing import median_time

__all__ = ["BENCHMARKS"]


class _Hills:
    """Analytic rolling terrain with pits (a stand-in that costs nothing to evaluate)."""

    def height(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return (20 * np.sin(x / 90.0) * np.cos(y / 70.0) + 2 * np.sin(x / 3.1 + y / 4.3)
                + 0.5 * np.sin(x / 0.7) * np.cos(y / 0.9))


@functools.cache
def _terrain():
    try:
        from landsafe.terrain import Terrain, TerrainSpec

        return Terrain(TerrainSpec(), seed=1)
    except Exception:  # terrain package unavailable: analytic stand-in
        return _Hills()


def _pose(alt):
    from landsafe.terrain.frames import nadir_pose

    return nadir_pose([0.0, 0.0, alt + 0.0], tilt=(0.02, -0.015))


@functools.cache
def _scene(alt: float, active: tuple, with_sun: bool):
    from landsafe.render import SensorRig, Sun
    from landsafe.render.scene import build_scene

    rig = SensorRig()
    t = _terrain()
    gz = float(np.asarray(t.height(np.array([0.0]), np.array([0.0])))[0])
    pose = _pose(alt + gz)
    fs = build_scene(t, pose, rig, active, sun=Sun(30, 135) if with_sun else None)
    _ = fs.scene
    return fs, pose, rig


def bench_camera_warm() -> dict:
    from landsafe.render.camera import render_radiance

    fs, pose, rig = _scene(3000.0, TIER_SENSORS[2], True)
    r = median_time(lambda: render_radiance(fs, pose, rig.camera, seed=1), repeat=3, warmup=1)
    return {**r, "target_s": 1.5, "shape": list(rig.camera.shape), "spp": rig.camera.spp}


_COLD = """
import time, numpy as np
t0 = time.perf_counter()
from landsafe.render import SensorRig, Sun
from landsafe.render.camera import render_radiance
from landsafe.terrain.frames import nadir_pose
from landsafe.render.scene import build_scene
class H:
    def height(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return 20 * np.sin(x / 90.0) * np.cos(y / 70.0) + 2 * np.sin(x / 3.1 + y / 4.3)
rig = SensorRig(); pose = nadir_pose([0, 0, 3000.0])
fs = build_scene(H(), pose, rig, ("camera",), sun=Sun(30, 135), vertex_budget=300000)
_ = fs.scene
t1 = time.perf_counter()
render_radiance(fs, pose, rig.camera, seed=1)
t2 = time.perf_counter()
print(t2 - t1, t1 - t0)
"""


def bench_camera_cold() -> dict:
    """First 1024^2 render in a fresh process with an empty kernel cache (JIT compile included).

    drjit keeps compiled kernels in ``~/.drjit``; the subprocess gets a
    temporary ``HOME`` so nothing is reused.
    """
    import os
    import tempfile

    runs, setup = [], []
    for _ in range(2):
        with tempfile.TemporaryDirectory() as home:
            env = {**os.environ, "HOME": home}
            out = subprocess.run([sys.executable, "-c", _COLD], capture_output=True, text=True,
                                 check=True, env=env)
            a, b = (float(v) for v in out.stdout.split()[-2:])
        runs.append(a)
        setup.append(b)
    return {"median_s": float(np.median(runs)), "runs": runs,
            "process_setup_s": float(np.median(setup))}


def bench_lidar() -> dict:
    from landsafe.render.lidar import render_lidar

    fs, pose, rig = _scene(600.0, SENSORS, True)
    rng = np.random.default_rng(0)
    r = median_time(lambda: render_lidar(fs, pose, rig.lidar, rng=rng), repeat=15, warmup=3)
    return {**r, "target_s": 0.010, "shape": list(rig.lidar.shape)}


def bench_radar() -> dict:
    from landsafe.render.radar import render_radar

    fs, pose, rig = _scene(600.0, SENSORS, True)
    rng = np.random.default_rng(0)
    r = median_time(lambda: render_radar(fs, pose, rig.radar, rng=rng), repeat=15, warmup=3)
    return {**r, "target_s": 0.005, "beams": list(rig.radar.shape),
            "subrays": rig.radar.subrays}


def bench_scene_build() -> dict:
    """Mesh + BVH at the default vertex budget (tier 3 frame, 600 m)."""
    from landsafe.render import SensorRig, Sun
    from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
    from landsafe.render.scene import build_scene

    rig = SensorRig()
    t = _terrain()
    gz = float(np.asarray(t.height(np.array([0.0]), np.array([0.0])))[0])
    pose = _pose(600.0 + gz)
    mesh_s, bvh_s, nverts = [], [], 0
    for _ in range(3):
        t0 = time.perf_counter()
        fs = build_scene(t, pose, rig, SENSORS, sun=Sun(30, 135))
        t1 = time.perf_counter()
        _ = fs.scene
        t2 = time.perf_counter()
        mesh_s.append(t1 - t0)
        bvh_s.append(t2 - t1)
        nverts = fs.mesh.vertex_count
        del fs
    total = [a + b for a, b in zip(mesh_s, bvh_s, strict=True)]
    return {"median_s": float(np.median(total)), "mesh_median_s": float(np.median(mesh_s)),
            "bvh_median_s": float(np.median(bvh_s)), "vertices": int(nverts),
            "vertex_budget": DEFAULT_VERTEX_BUDGET, "terrain": type(t).__name__}


def _interleaved_medians(fns: dict, *, repeat=15, warmup=3) -> dict:
    """Median seconds of each zero-arg callable, timed round-robin (same machine state)."""
    for _ in range(warmup):
        for f in fns.values():
            f()
    times = {k: [] for k in fns}
    for _ in range(repeat):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def bench_ray_rate() -> dict:
    """Rays/s of FrameScene.cast vs plain ``scene.ray_intersect`` on the same rays.

    The lidar's scan rays (100^2 and 256^2 over its 66 deg FOV, 600 m) arrive
    in a shuffled order. Both sides deliver what the sensors need, in that
    arrival order:

    * ``plain``: float32 local-frame origin/direction arrays prepared outside
      the timing; per call ``mi.Ray3f`` from them, ``scene.ray_intersect(ray)``
      with default flags, ``dr.eval(t, n, prim_index)`` and the three read back
      to numpy (float32 range, (3, n) normal, triangle index), unsorted.
    * ``ours`` (:meth:`FrameScene.cast` with the sensor's cached Morton
      order, as the lidar and radar call it): from float64 terrain-frame rays
      to float64 ranges (NaN = miss), (n, 3) geometric normals, triangle index
      and per-hit albedo, in arrival order; the float32 aligned batch, the
      gather into trace order, the minimal ``ray_intersect`` and the scatter
      back to arrival order are one kernel.
    * ``ours_sort_each_call``: the same, with a fresh Morton sort every call.

    The three are timed round-robin (medians of 15), so load on the shared
    machine hits them alike; ``ratio`` = plain time / ours time (>= 0.8 wanted).
    """
    from landsafe.render.raycast import morton_order
    from landsafe.terrain.frames import pixel_directions, rays_world

    fs, pose, rig = _scene(600.0, SENSORS, True)
    import drjit as dr

    mi = fs.mi
    out = {}
    for n in (100, 256):
        o, d = rays_world(pose, pixel_directions((n, n), rig.lidar.ray_fov_deg))
        d = d.reshape(-1, 3)
        # a scan order that is not coherent (interleaved rows), as rays often arrive
        perm = np.random.default_rng(0).permutation(len(d))
        d = d[perm]
        ol = np.broadcast_to(o - fs.offset, d.shape).astype(np.float32)
        ds = d.astype(np.float32)

        def plain(ol=ol, ds=ds):
            ray = mi.Ray3f(mi.Point3f(ol[:, 0], ol[:, 1], ol[:, 2]),
                           mi.Vector3f(ds[:, 0], ds[:, 1], ds[:, 2]))
            si = fs.scene.ray_intersect(ray)
            dr.eval(si.t, si.n, si.prim_index)
            return np.array(si.t), np.array(si.n), np.array(si.prim_index)

        order = morton_order(d @ pose[:3, :3])  # sensor-frame order, cached per scan grid
        order.flags.writeable = False  # as the sensors' cached orders (cast caches its copy)

        def ours(o=o, d=d, order=order):
            h = fs.cast(o, d, order=order)
            return h.t, h.normals, h.prim

        def ours_sorting(o=o, d=d):
            h = fs.cast(o, d)
            return h.t, h.normals, h.prim

        med = _interleaved_medians({"plain": plain, "ours": ours, "sort": ours_sorting})
        out[f"rays{n * n}_ours_per_s"] = len(d) / med["ours"]
        out[f"rays{n * n}_ours_sort_each_call_per_s"] = len(d) / med["sort"]
        out[f"rays{n * n}_plain_per_s"] = len(d) / med["plain"]
        out[f"rays{n * n}_ratio"] = med["plain"] / med["ours"]
    out["target_ratio"] = 0.8
    return out


def _with_load(fn):
    @functools.wraps(fn)
    def run():
        import os

        out = fn()
        out["loadavg_1min"] = os.getloadavg()[0]
        return out
    return run


BENCHMARKS = {
    "camera_1024_4spp_warm": _with_load(bench_camera_warm),
    "camera_1024_4spp_cold": _with_load(bench_camera_cold),
    "lidar_100x100": _with_load(bench_lidar),
    "radar_10x10": _with_load(bench_radar),
    "scene_build_budget": _with_load(bench_scene_build),
    "ray_rate": _with_load(bench_ray_rate),
}
