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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from landsafe.render.geometry import focal_length_px
from landsafe.terrain.config import ConfigError, LandsafeError

__all__ = ["Patch", "Footprint", "TerrainMesh", "FrameScene", "Hits", "plan_patches",
           "sensor_footprints", "build_mesh",
           "build_scene", "morton_order", "aligned_empty", "DEFAULT_VERTEX_BUDGET"]

#: Ray batches up to this size trace on ``SMALL_BATCH_THREADS`` drjit threads
#: (0, the default, leaves drjit's thread count alone). A lidar or radar batch is
#: ~1 ms of work: split over the pool its kernel waits for the slowest worker.
#: On a 2-core machine loaded by other work, one thread was faster (radar 10x10:
#: 7.7 ms on 2 threads vs 3.8 ms on 1, same run); on an idle one two threads
#: are (lidar 100x100: 6.5-9.9 ms vs 11.5-12.2 ms; ray-rate ratio at 10k rays
#: 0.87-0.96 vs 0.70), so set 1 only for builds sharing the cores.
#: Resizing the pool costs ~0.05 ms.
SMALL_BATCH = 16384
SMALL_BATCH_THREADS = 0

#: Default vertex budget of a frame's mesh (BVH build ~1-2 s on 2 cores).
DEFAULT_VERTEX_BUDGET = 1_000_000


@dataclass(frozen=True)
class Patch:
    """A regular grid of vertices: ``x = x0 + i*spacing``, ``y = y0 + j*spacing``."""

    x0: float
    y0: float
    spacing: float
    nx: int
    ny: int
    kind: str = "coarse"

    @property
    def vertex_count(self) -> int:
        return self.nx * self.ny

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x0 + (self.nx - 1) * self.spacing,
                self.y0 + (self.ny - 1) * self.spacing)

    def to_dict(self) -> dict:
        return {"x0": self.x0, "y0": self.y0, "spacing": self.spacing, "nx": self.nx,
                "ny": self.ny, "kind": self.kind}


# --------------------------------------------------------------------------
# footprints


def _border_directions(shape, fov_deg, n=9) -> np.ndarray:
    """Sensor-frame directions along the outer edge of the image plane, (4n, 3)."""
    rows, cols = shape
    f = focal_length_px(cols, fov_deg)
    hu, hv = 0.5 * cols / f, 0.5 * rows / f
    s = np.linspace(-1.0, 1.0, n)
    u = np.concatenate([s * hu, np.full(n, hu), s * hu, np.full(n, -hu)])
    v = np.concatenate([np.full(n, -hv), s * hv, np.full(n, hv), s * hv])
    d = np.stack([u, v, np.ones_like(u)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _cut_plane(pose, dirs_sensor, z) -> np.ndarray:
    """Points where sensor rays meet the plane ``z``, (n, 2); rays near the horizon clipped."""
    o = pose[:3, 3]
    d = dirs_sensor @ pose[:3, :3].T
    dz = np.minimum(d[:, 2], -0.05)
    t = (z - o[2]) / dz
    if np.any(t <= 0):
        raise LandsafeError(f"sensor at z = {o[2]:.1f} m is not above the ground (z = {z:.1f} m)")
    return o[:2] + t[:, None] * d[:, :2]


def _boresight_ground(terrain, pose, iterations=4) -> tuple[np.ndarray, float]:
    o, d = pose[:3, 3], pose[:3, 2]
    dz = min(d[2], -0.05)
    z = float(np.asarray(terrain.height(np.array([o[0]]), np.array([o[1]])))[0])
    for _ in range(iterations):
        t = (z - o[2]) / dz
        p = o[:2] + t * d[:2]
        z = float(np.asarray(terrain.height(np.array([p[0]]), np.array([p[1]])))[0])
    return p, z


@dataclass(frozen=True)
class Footprint:
    sensor: str
    bbox: tuple[float, float, float, float]
    gsd: float
    range: float


def sensor_footprints(terrain, pose, rig, active) -> tuple[list[Footprint], float, float]:
    """Footprints of the ``active`` sensors and the terrain height range around them."""
    pose = np.asarray(pose, dtype=float)
    _, zc = _boresight_ground(terrain, pose)
    zlo = zhi = zc
    boxes = {}
    for _ in range(2):
        pts_all = []
        for name in active:
            spec = rig.spec(name)
            dirs = _border_directions(spec.shape, spec.fov_deg)
            pts = np.concatenate([_cut_plane(pose, dirs, zlo), _cut_plane(pose, dirs, zhi)])
            boxes[name] = (pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max())
            pts_all.append(pts)
        pts = np.concatenate(pts_all)
        xs = np.linspace(pts[:, 0].min(), pts[:, 0].max(), 33)
        ys = np.linspace(pts[:, 1].min(), pts[:, 1].max(), 33)
        hx, hy = np.meshgrid(xs, ys)
        h = np.asarray(terrain.height(hx, hy), dtype=float)
        h = h[np.isfinite(h)] if np.isfinite(h).any() else np.array([zc])
        pad = 0.1 * (h.max() - h.min()) + 1.0
        zlo, zhi = min(zlo, h.min() - pad), max(zhi, h.max() + pad)
    rng = float(pose[2, 3] - zc) / max(-pose[2, 2], 0.05)
    out = [Footprint(n, tuple(float(v) for v in boxes[n]), rig.spec(n).gsd(rng), rng)
           for n in active]
    return out, float(zlo), float(zhi)


def plan_patches(footprints, *, vertex_budget=DEFAULT_VERTEX_BUDGET, gsd_factor=1.0,
                 coarse_share=0.25, margin=0.03) -> list[Patch]:
    """Grid patches covering ``footprints`` under ``vertex_budget`` vertices.

    Parameters
    ----------
    footprints : list of Footprint
    vertex_budget : int
        Maximum vertices in total.
    gsd_factor : float
        Mesh spacing as a multiple of the finest sensor's GSD.
    coarse_share : float
        Share of the budget the coarse patch may use when two patches are needed.
    margin : float
        Relative margin added around each footprint.
    """
    if vertex_budget < 64:
        raise ConfigError(f"vertex_budget = {vertex_budget!r}: expected an integer >= 64")

    def grown(b):
        w, h = b[2] - b[0], b[3] - b[1]
        m = margin * max(w, h)
        return (b[0] - m, b[1] - m, b[2] + m, b[3] + m)

    def area(b):
        return (b[2] - b[0]) * (b[3] - b[1])

    fine = min(footprints, key=lambda f: f.gsd)
    fb = grown(fine.bbox)
    ub = grown((min(f.bbox[0] for f in footprints), min(f.bbox[1] for f in footprints),
                max(f.bbox[2] for f in footprints), max(f.bbox[3] for f in footprints)))
    s_fine = gsd_factor * fine.gsd
    others = [f.gsd for f in footprints if f is not fine]
    if area(ub) / s_fine**2 <= vertex_budget or area(ub) <= 1.5 * area(fb):
        s = max(s_fine, math.sqrt(area(ub) / vertex_budget) * 1.02)
        return [_lattice_patch(ub, s, "fine")]
    coarse_budget = coarse_share * vertex_budget
    s_c0 = max(gsd_factor * min(others) if others else s_fine,
               math.sqrt(area(ub) / coarse_budget) * 1.02)
    s_f = max(s_fine, math.sqrt(area(fb) / (vertex_budget - coarse_budget)) * 1.02)
    k = max(2, int(round(s_c0 / s_f)))
    s_c = k * s_f
    coarse = _lattice_patch(ub, s_c, "coarse")
    # fine patch snapped outward to the coarse lattice, inside the coarse patch
    i0 = max(0, math.floor((fb[0] - coarse.x0) / s_c))
    j0 = max(0, math.floor((fb[1] - coarse.y0) / s_c))
    i1 = min(coarse.nx - 1, math.ceil((fb[2] - coarse.x0) / s_c))
    j1 = min(coarse.ny - 1, math.ceil((fb[3] - coarse.y0) / s_c))
    fine_patch = Patch(coarse.x0 + i0 * s_c, coarse.y0 + j0 * s_c, s_f,
                       (i1 - i0) * k + 1, (j1 - j0) * k + 1, "fine")
    return [coarse, fine_patch]


def _lattice_patch(b, s, kind) -> Patch:
    x0 = math.floor(b[0] / s) * s
    y0 = math.floor(b[1] / s) * s
    nx = int(math.ceil((b[2] - x0) / s)) + 1
    ny = int(math.ceil((b[3] - y0) / s)) + 1
    return Patch(x0, y0, s, max(nx, 2), max(ny, 2), kind)


# --------------------------------------------------------------------------
# meshing


@dataclass
class TerrainMesh:
    """Triangle mesh of a frame's terrain window (numpy, terrain frame, float64).

    Attributes
    ----------
    vertices : (N, 3) float64
    normals : (N, 3) float64, unit, smooth (from the height gradient)
    faces : (M, 3) uint32, counter-clockwise seen from above (normals up)
    albedo : (N,) float64 or None
    patches : list of Patch
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray | None
    patches: list

    @property
    def vertex_count(self) -> int:
        return len(self.vertices)


def _grid_faces(nx, ny, keep=None, base=0) -> np.ndarray:
    idx = np.arange(nx * ny, dtype=np.int64).reshape(ny, nx)
    a, b = idx[:-1, :-1], idx[:-1, 1:]
    c, d = idx[1:, :-1], idx[1:, 1:]
    if keep is not None:
        a, b, c, d = a[keep], b[keep], c[keep], d[keep]
    a, b, c, d = (q.ravel() + base for q in (a, b, c, d))
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def _patch_heights(terrain, p: Patch):
    x = p.x0 + np.arange(p.nx) * p.spacing
    y = p.y0 + np.arange(p.ny) * p.spacing
    xx, yy = np.meshgrid(x, y)
    h = np.asarray(terrain.height(xx, yy), dtype=float).reshape(xx.shape)
    if not np.isfinite(h).all():
        x0, y0, x1, y1 = p.bbox
        raise LandsafeError(
            f"terrain height is not finite over the sensors' window x = [{x0:.0f}, {x1:.0f}] m, "
            f"y = [{y0:.0f}, {y1:.0f}] m: the terrain must cover what the sensors see")
    return xx, yy, h


def _normals(h, spacing):
    gy, gx = np.gradient(h, spacing)
    n = np.stack([-gx, -gy, np.ones_like(h)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def build_mesh(terrain, patches, *, with_albedo=True) -> TerrainMesh:
    """Mesh ``patches`` of ``terrain`` (a nested fine patch cuts a hole in the coarse one).

    Along the hole's border the coarse vertices take the fine patch's
    positions and heights exactly and the fine border vertices between them
    lie on the straight coarse edges, so the seam has no gap (a T-junction:
    a ray aimed exactly along the seam line may still slip through).
    """
    coarse = next((p for p in patches if p.kind == "coarse"), None)
    fine = next((p for p in patches if p.kind == "fine"), None)
    grids = {}
    if fine is not None:
        xx, yy, h = _patch_heights(terrain, fine)
        if coarse is not None:
            _stitch_border(h, int(round(coarse.spacing / fine.spacing)))
        grids["fine"] = (xx, yy, h)
    if coarse is not None:
        xx, yy, h = _patch_heights(terrain, coarse)
        keep = None
        if fine is not None:
            k = int(round(coarse.spacing / fine.spacing))
            i0 = int(round((fine.x0 - coarse.x0) / coarse.spacing))
            j0 = int(round((fine.y0 - coarse.y0) / coarse.spacing))
            i1, j1 = i0 + (fine.nx - 1) // k, j0 + (fine.ny - 1) // k
            keep = np.ones((coarse.ny - 1, coarse.nx - 1), dtype=bool)
            keep[j0:j1, i0:i1] = False
            fx, fy, fh = grids["fine"]
            for sl_c, sl_f in (((slice(j0, j1 + 1), i0), (slice(None, None, k), 0)),
                               ((slice(j0, j1 + 1), i1), (slice(None, None, k), -1)),
                               ((j0, slice(i0, i1 + 1)), (0, slice(None, None, k))),
                               ((j1, slice(i0, i1 + 1)), (-1, slice(None, None, k)))):
                xx[sl_c], yy[sl_c], h[sl_c] = fx[sl_f], fy[sl_f], fh[sl_f]
        grids["coarse"] = (xx, yy, h, keep)
    verts, norms, faces, albs = [], [], [], []
    base = 0
    for p in patches:
        xx, yy, h, *rest = grids[p.kind] if p.kind in grids else (*_patch_heights(terrain, p),)
        keep = rest[0] if rest else None
        verts.append(np.stack([xx.ravel(), yy.ravel(), h.ravel()], 1))
        norms.append(_normals(h, p.spacing).reshape(-1, 3))
        faces.append(_grid_faces(p.nx, p.ny, keep, base))
        if with_albedo and hasattr(terrain, "albedo"):
            albs.append(np.asarray(terrain.albedo(xx, yy), dtype=float).ravel())
        base += p.vertex_count
    return TerrainMesh(
        vertices=np.concatenate(verts),
        normals=np.concatenate(norms),
        faces=np.concatenate(faces).astype(np.uint32),
        albedo=np.concatenate(albs) if albs else None,
        patches=list(patches),
    )


def _stitch_border(h, k):
    """Put the fine patch's border heights on the coarse edges (linear between every k-th)."""
    def lerp(line):
        n = len(line)
        knots = np.arange(0, n, k)
        line[:] = np.interp(np.arange(n), knots, line[knots])

    lerp(h[0, :])
    lerp(h[-1, :])
    lerp(h[:, 0])
    lerp(h[:, -1])


# --------------------------------------------------------------------------
# ray batches


def aligned_empty(n, dtype=np.float32, align=64) -> np.ndarray:
    """Uninitialised 1-D array whose data pointer is ``align``-byte aligned."""
    dtype = np.dtype(dtype)
    buf = np.empty(n * dtype.itemsize + align, dtype=np.uint8)
    off = (-buf.ctypes.data) % align
    return buf[off : off + n * dtype.itemsize].view(dtype)


def _part1by1(v):
    v = v.astype(np.uint32) & 0xFFFF
    v = (v | (v << 8)) & 0x00FF00FF
    v = (v | (v << 4)) & 0x0F0F0F0F
    v = (v | (v << 2)) & 0x33333333
    v = (v | (v << 1)) & 0x55555555
    return v


#: Bit-spread table of 10-bit integers (Morton interleaving).
_MORTON10 = _part1by1(np.arange(1024))


def morton_order(d: np.ndarray) -> np.ndarray:
    """Permutation sorting ray directions ``d`` (n, 3) along a 2-D Morton curve.

    Directions are projected onto the plane normal to their mean (a gnomonic
    projection), quantised to 10 bits per axis and interleaved.
    """
    m = d.mean(axis=0)
    m /= np.linalg.norm(m)
    a = np.cross(m, [1.0, 0.0, 0.0] if abs(m[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(m, a)
    basis = np.stack([a, b, m], axis=1)
    q = d @ basis
    w = np.where(np.abs(q[:, 2]) < 1e-9, 1e-9, q[:, 2])
    uv = q[:, :2] / w[:, None]
    lo, hi = uv.min(0), uv.max(0)
    iq = ((uv - lo) / np.maximum(hi - lo, 1e-30) * 1023.0).astype(np.uint32)
    code = _MORTON10[iq[:, 0]] | (_MORTON10[iq[:, 1]] << np.uint32(1))
    return np.argsort(code, kind="stable")


class Hits:
    """Ray-cast results, float64, in input ray order.

    ``t``: range along the (unit) ray, m (NaN = miss); ``points`` (n, 3)
    hit points (computed on first access unless given); ``normals`` (n, 3)
    geometric (triangle) normals; ``albedo`` (n,) or None; ``prim`` (n,)
    triangle index (-1 = miss).
    """

    def __init__(self, *, t, normals, albedo, prim, points=None, origins=None,
                 directions=None):
        self.t, self.normals, self.albedo, self.prim = t, normals, albedo, prim
        self._points, self._o, self._d = points, origins, directions

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            self._points = self._o + self.t[:, None] * self._d
        return self._points

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.t)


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
        params["vertex_positions"] = mi.Float(_aligned_copy(local.ravel()))
        params["faces"] = mi.UInt32(_aligned_copy(mesh.faces.ravel(), np.uint32))
        if smooth:
            params["vertex_normals"] = mi.Float(
                _aligned_copy(mesh.normals.astype(np.float32).ravel()))
        params.update()
        if mesh.albedo is not None:
            m.add_attribute("vertex_albedo", 1,
                            mi.Float(_aligned_copy(mesh.albedo.astype(np.float32))))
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
        ``SMALL_BATCH_THREADS`` drjit threads (see there).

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
        cols = _columns(directions, (origins - self.offset).reshape(-1, 3))
        o_mi = mi.Point3f(*(mi.Float(c) for c in cols[3:6]))
        d_mi = mi.Vector3f(*(mi.Float(c) for c in cols[:3]))
        idx = None if order is None else _trace_index(mi, order)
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
            outs = [_scatter_back(dr, v, idx, n) for v in outs]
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
    params["vertex_positions"] = mi.Float(_aligned_copy(v.ravel()))
    params["faces"] = mi.UInt32(_aligned_copy(f.ravel(), np.uint32))
    params.update()
    return m


def _aligned_copy(a, dtype=np.float32):
    out = aligned_empty(a.size, dtype)
    out[:] = a
    return out


def _columns(*arrays) -> list:
    """float32 columns of (n_i, 3) ``arrays`` in one 64-byte-aligned block (one row per column).

    Rows are padded to a multiple of 16 floats, so every row starts 64-byte
    aligned (drjit maps aligned numpy memory without recompiling).
    """
    stride = -(-max(max(len(a) for a in arrays), 1) // 16) * 16
    block = aligned_empty(3 * len(arrays) * stride, np.float32).reshape(-1, stride)
    cols = []
    for i, a in enumerate(arrays):
        block[3 * i : 3 * i + 3, : len(a)] = a.T
        cols += [block[3 * i + k, : len(a)] for k in range(3)]
    return cols


#: drjit copies of recent trace orders, keyed by ``id`` (the numpy array is kept
#: alive beside its copy, so an id is never reused while cached).
_INDEX_CACHE: dict = {}


def _trace_index(mi, order):
    """``order`` as a drjit ``UInt32`` (cached for the read-only cached scan orders)."""
    hit = _INDEX_CACHE.get(id(order))
    if hit is not None and hit[0] is order:
        return hit[1]
    idx = mi.UInt32(_aligned_copy(np.asarray(order), np.uint32))
    if not np.asarray(order).flags.writeable:  # the sensors' cached orders
        if len(_INDEX_CACHE) >= 16:
            _INDEX_CACHE.pop(next(iter(_INDEX_CACHE)))
        _INDEX_CACHE[id(order)] = (order, idx)
    return idx


def _scatter_back(dr, value, idx, n):
    out = dr.empty(type(value), n)  # every slot is written: ``idx`` is a permutation
    dr.scatter(out, value, idx)
    return out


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
