"""Per-frame terrain mesh and Mitsuba scene: what the active sensors see.

For each frame, :func:`build_scene` meshes only the ground window that the
active sensors can see, at about the finest active sensor's ground sample
distance (GSD), under a vertex budget:

1. footprint of each active sensor: its field-of-view border rays cut with
   horizontal planes at the lowest and highest terrain heights around the
   boresight ground point (a bounding box in the terrain frame);
2. one regular grid ("patch") over the union of the footprints at the
   spacing of the coarser sensors, and, when the finest sensor (the camera in
   tiers 2-3) needs a finer spacing than the budget allows over the union, a
   fine patch over its footprint nested in a hole of the coarse patch. The
   fine spacing divides the coarse one; the fine patch's border vertices are
   set on the coarse edges (linear interpolation), so the surface is
   watertight;
3. both patches go into one ``mi.Mesh`` (smooth vertex normals from the
   height gradient, an optional per-vertex albedo attribute), with Embree's
   robust intersections on (DESIGN.md: the fast mode lets nadir rays slip
   between DEM triangles).

Mitsuba works in float32, so the scene is expressed relative to a local
origin ``offset`` near the boresight ground point; :meth:`FrameScene.cast`
takes terrain-frame rays in float64 and traces them in Morton order from
64-byte-aligned batches with one ``ray_intersect`` kernel (ranges to ~1e-7 of
the distance), or with ``precision="float64"`` through
``ray_intersect_preliminary`` plus an exact float64 range against the hit
triangle. Two sentinel triangles fix the scene bounds so that new frames
reuse the compiled kernels.

Footprints and patch planning live in :mod:`landsafe.render.footprint`, the
numpy mesh in :mod:`landsafe.render.meshing` and the ray-batch mechanics of
:meth:`FrameScene.cast` in :mod:`landsafe.render.raycast`.
"""

from __future__ import annotations

import numpy as np

from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET, plan_patches, sensor_footprints
from landsafe.render.meshing import TerrainMesh, build_mesh
from landsafe.render.raycast import (
    SMALL_BATCH,
    SMALL_BATCH_THREADS,
    Hits,
    aligned_columns,
    aligned_copy,
    morton_order,
    scatter_back,
    trace_index,
)
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["FrameScene", "build_scene"]


class FrameScene:
    """A frame's terrain as a Mitsuba scene plus its numpy mesh.

    Use :func:`build_scene` to make one. ``scene`` is the ``mi.Scene``
    (terrain only, coordinates relative to ``offset``); the camera adds a
    sun and a sensor (:mod:`landsafe.render.camera`).
    """

    def __init__(self, mesh: TerrainMesh, offset: np.ndarray, *, albedo=0.25,
                 bsdf="lambert", limb_darkening=0.6, smooth=True, extra=None):
        from landsafe.render._mitsuba import mitsuba

        mi = mitsuba()
        self.mi = mi
        self.mesh = mesh
        self.offset = np.asarray(offset, dtype=float)
        self.bsdf_name = bsdf
        self.default_albedo = float(albedo)
        if mesh.albedo is not None:
            refl = {"type": "mesh_attribute", "name": "vertex_albedo"}
        else:
            refl = {"type": "uniform", "value": self.default_albedo}
        if bsdf == "lunar_lambert":
            from landsafe.render.bsdf import PLUGIN, register

            register()
            bsdf_dict = {"type": PLUGIN, "reflectance": refl,
                         "limb_darkening": float(limb_darkening)}
        elif bsdf == "lambert":
            bsdf_dict = {"type": "diffuse", "reflectance": refl}
        else:
            raise ConfigError(f"bsdf = {bsdf!r}: expected lambert or lunar_lambert")
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(bsdf_dict)
        local = (mesh.vertices - self.offset).astype(np.float32)
        m = mi.Mesh("terrain", vertex_count=len(local), face_count=len(mesh.faces),
                    props=props, has_vertex_normals=bool(smooth), has_vertex_texcoords=False)
        params = mi.traverse(m)
        params["vertex_positions"] = mi.Float(aligned_copy(local.ravel()))
        params["faces"] = mi.UInt32(aligned_copy(mesh.faces.ravel(), np.uint32))
        if smooth:
            params["vertex_normals"] = mi.Float(
                aligned_copy(mesh.normals.astype(np.float32).ravel()))
        params.update()
        if mesh.albedo is not None:
            m.add_attribute("vertex_albedo", 1,
                            mi.Float(aligned_copy(mesh.albedo.astype(np.float32))))
        self.mi_mesh = m
        self.extra = dict(extra or {})
        self._scene = None

    def mitsuba_scene(self, extra: dict | None = None):
        """A ``mi.Scene`` of the terrain plus ``extra`` plugins (e.g. a sun).

        Two tiny sentinel triangles at ``(-L, -L, -L)`` and ``(L, L, L)`` (local
        frame, ``L = SCENE_BOUND``) fix the scene's bounding sphere: the
        directional sun bakes it into the kernel as a constant, so without
        them every new mesh extent recompiles the camera kernel.
        """
        d = {"type": "scene", "embree_use_robust_intersections": True, "terrain": self.mi_mesh,
             "bounds": _sentinel_mesh(self.mi)}
        if extra:
            d.update(extra)
        return self.mi.load_dict(d)

    @property
    def scene(self):
        """The ``mi.Scene`` (terrain plus ``extra``: sun, integrator), built once."""
        if self._scene is None:
            self._scene = self.mitsuba_scene(self.extra)
        return self._scene

    def cast(self, origins, directions, *, precision="float32", sort=True,
             order=None) -> Hits:
        """Intersect terrain-frame rays with the mesh.

        Parameters
        ----------
        origins : (3,) or (n, 3) float, m, terrain frame
        directions : (n, 3) float, unit vectors
        precision : {"float32", "float64"}
            ``"float32"``: one ``ray_intersect`` kernel (minimal surface
            interaction: range, geometric normal, triangle); ranges good to
            ~1e-7 of the distance (0.1 mm at 1 km). ``"float64"``:
            ``ray_intersect_preliminary`` for the triangle, then the range
            recomputed in float64 against it (exact for planar ground at any
            range).
        sort : bool
            Trace in Morton order of the directions (coherent traversal).
        order : (n,) int, optional
            A precomputed trace order (e.g. the cached Morton order of a
            sensor's fixed scan grid); overrides ``sort``.

        Returns
        -------
        Hits, in input order. Batches up to ``SMALL_BATCH`` rays run on
        ``SMALL_BATCH_THREADS`` drjit threads (see :mod:`landsafe.render.raycast`).

        Notes
        -----
        One kernel does it all: the rays go to drjit in input order as
        float32 columns of one 64-byte-aligned block (a shared origin as
        1-element arrays, so no value is baked into the kernel), the kernel
        gathers them in trace order, intersects, and scatters range, normal
        and triangle back to input order; numpy only widens the results.
        """
        import drjit as dr

        if precision not in ("float32", "float64"):
            raise ConfigError(f"precision = {precision!r}: expected float32 or float64")
        mi = self.mi
        directions = np.asarray(directions, dtype=float).reshape(-1, 3)
        n = len(directions)
        origins = np.asarray(origins, dtype=float)
        shared = origins.shape == (3,)
        if order is None and sort:
            order = morton_order(directions)
        if not shared:
            origins = np.broadcast_to(origins, (n, 3))
        # a shared origin travels as three 1-element arrays: kernel inputs, not literals
        cols = aligned_columns(directions, (origins - self.offset).reshape(-1, 3))
        o_mi = mi.Point3f(*(mi.Float(c) for c in cols[3:6]))
        d_mi = mi.Vector3f(*(mi.Float(c) for c in cols[:3]))
        idx = None if order is None else trace_index(mi, order)
        if idx is not None:
            o_mi = dr.gather(mi.Point3f, o_mi, idx) if not shared else o_mi
            d_mi = dr.gather(mi.Vector3f, d_mi, idx)
        ray = mi.Ray3f(o_mi, d_mi)
        coherent = order is not None
        if precision == "float64":
            pi = self.scene.ray_intersect_preliminary(ray, coherent=coherent)
            t_k, n_k, prim_k = pi.t, None, pi.prim_index
        else:
            si = self.scene.ray_intersect(ray, ray_flags=+mi.RayFlags.Minimal,
                                          coherent=coherent)
            t_k, n_k, prim_k = si.t, si.n, si.prim_index
        hit = dr.isfinite(t_k) & (t_k < 0.5 * SCENE_BOUND)
        t_k = dr.select(hit, t_k, dr.nan)
        prim_k = dr.select(hit, mi.Int32(prim_k), -1)
        outs = [t_k, prim_k] + ([] if n_k is None else [n_k.x, n_k.y, n_k.z])
        if idx is not None:  # back to input order, in the same kernel
            outs = [scatter_back(dr, v, idx, n) for v in outs]
        threads = dr.thread_count()
        small = n <= SMALL_BATCH and 0 < SMALL_BATCH_THREADS < threads
        if small:
            dr.set_thread_count(SMALL_BATCH_THREADS)
        try:
            dr.eval(*outs)
            prim = np.array(outs[1], dtype=np.int64)  # reading back waits for the kernel
            t = np.array(outs[0], dtype=np.float64)
            nrm = None if n_k is None else np.stack([v.numpy() for v in outs[2:]], axis=1)
        finally:
            if small:
                dr.set_thread_count(threads)
        if n_k is None:
            if shared:
                origins = np.broadcast_to(origins, (n, 3))
            return self._refine(origins, directions, prim)
        nrm = nrm.astype(np.float64)
        alb = None
        if self.mesh.albedo is not None:
            alb = self.face_albedo[np.maximum(prim, 0)]
            alb[prim < 0] = np.nan
        return Hits(t=t, normals=nrm, albedo=alb, prim=prim, origins=origins,
                    directions=directions)

    @property
    def face_albedo(self) -> np.ndarray:
        """Mean vertex albedo of every triangle, (M,) (cached)."""
        if getattr(self, "_face_albedo", None) is None:
            a, f = self.mesh.albedo, self.mesh.faces
            self._face_albedo = (a[f[:, 0]] + a[f[:, 1]] + a[f[:, 2]]) / 3.0
        return self._face_albedo

    def _refine(self, origins, directions, prim) -> Hits:
        """Exact float64 ray-triangle-plane distances for the triangles Embree hit."""
        n = len(directions)
        ok = prim >= 0
        t = np.full(n, np.nan)
        pts = np.full((n, 3), np.nan)
        nrm = np.full((n, 3), np.nan)
        alb = None if self.mesh.albedo is None else np.full(n, np.nan)
        if ok.any():
            f = self.mesh.faces[prim[ok]]
            vt = self.mesh.vertices
            v0 = vt[f[:, 0]]
            e1 = vt[f[:, 1]] - v0
            e2 = vt[f[:, 2]] - v0
            ng = np.empty_like(e1)
            ng[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
            ng[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
            ng[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
            ng /= np.sqrt((ng * ng).sum(1))[:, None]
            o, d = origins[ok], directions[ok]
            tt = ((v0 - o) * ng).sum(1) / (d * ng).sum(1)
            t[ok] = tt
            pts[ok] = o + tt[:, None] * d
            nrm[ok] = ng
            if alb is not None:  # mean of the triangle's vertex albedos
                a = self.mesh.albedo
                alb[ok] = (a[f[:, 0]] + a[f[:, 1]] + a[f[:, 2]]) / 3.0
        return Hits(t=t, points=pts, normals=nrm, albedo=alb, prim=prim)

    def albedo_at(self, hits: Hits) -> np.ndarray:
        """Albedo of every hit (the constant default when the terrain has none)."""
        if hits.albedo is not None:
            return hits.albedo
        return np.where(hits.valid, self.default_albedo, np.nan)


#: Half-size of the fixed scene bounding box (local frame), m. Hits farther than
#: ``SCENE_BOUND / 2`` are sentinel hits and count as misses.
SCENE_BOUND = 1.0e5


def _sentinel_mesh(mi):
    lo, e = SCENE_BOUND, 1e-3
    v = np.array([[-lo, -lo, -lo], [-lo + e, -lo, -lo], [-lo, -lo + e, -lo],
                  [lo, lo, lo], [lo - e, lo, lo], [lo, lo - e, lo]], dtype=np.float32)
    f = np.array([[0, 1, 2], [3, 4, 5]], dtype=np.uint32)
    m = mi.Mesh("bounds", vertex_count=6, face_count=2)
    params = mi.traverse(m)
    params["vertex_positions"] = mi.Float(aligned_copy(v.ravel()))
    params["faces"] = mi.UInt32(aligned_copy(f.ravel(), np.uint32))
    params.update()
    return m


def build_scene(terrain, pose, rig, active, *, sun=None, vertex_budget=DEFAULT_VERTEX_BUDGET,
                gsd_factor=1.0, bsdf=None) -> FrameScene:
    """Mesh the window of ``terrain`` that the ``active`` sensors see from ``pose``.

    Parameters
    ----------
    terrain : object with ``height(x, y)`` (and optionally ``albedo(x, y)``)
    pose : (4, 4) true world-from-sensor pose
    rig : SensorRig
    active : sequence of sensor names
    vertex_budget : int
    gsd_factor : float
        Mesh spacing / finest active GSD.
    sun : Sun, optional
        Adds the directional sun and the ``direct`` integrator (for the camera).
    bsdf : str, optional
        Overrides ``rig.camera.bsdf``.
    """
    if not active:
        raise LandsafeError("build_scene: no active sensor")
    fps, zlo, zhi = sensor_footprints(terrain, pose, rig, active)
    patches = plan_patches(fps, vertex_budget=vertex_budget, gsd_factor=gsd_factor)
    mesh = build_mesh(terrain, patches)
    b = patches[-1].bbox
    offset = np.array([round(0.5 * (b[0] + b[2])), round(0.5 * (b[1] + b[3])),
                       round(0.5 * (zlo + zhi))], dtype=float)
    cam = rig.camera
    extra = None
    if sun is not None:
        from landsafe.render.camera import CAMERA_INTEGRATOR, sun_emitter

        extra = {"integrator": dict(CAMERA_INTEGRATOR),
                 "sun": sun_emitter(sun, cam.sun_irradiance)}
    fs = FrameScene(mesh, offset, albedo=cam.albedo, bsdf=bsdf or cam.bsdf,
                    limb_darkening=cam.limb_darkening, smooth=cam.smooth_shading, extra=extra)
    fs.footprints = fps
    return fs
