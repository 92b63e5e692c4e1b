"""Triangle mesh of a frame's terrain window (numpy, terrain frame, float64).

Holds :class:`TerrainMesh` and :func:`build_mesh`: the grid patches of
:func:`landsafe.render.footprint.plan_patches` sampled from the terrain, a
nested fine patch stitched watertight into a hole of the coarse one, with
smooth vertex normals from the height gradient and an optional per-vertex
albedo. Pure numpy: never imports Mitsuba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landsafe.render.footprint import Patch
from landsafe.terrain.config import LandsafeError

__all__ = ["TerrainMesh", "build_mesh"]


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
