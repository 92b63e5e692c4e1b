"""Triangle meshes of terrain windows (trimesh), with PLY/OBJ export.

A window of ``nx x ny`` nodes at ``x0 + i dx, y0 + j dy`` becomes a regular
triangulated grid: vertex ``j * nx + i`` at ``(x, y, height(x, y))``, two
triangles per quad, wound counter-clockwise seen from above (normals +z).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from landsafe.terrain.config import ConfigError

__all__ = ["grid_faces", "mesh_window", "export_mesh"]


def grid_faces(nx: int, ny: int) -> np.ndarray:
    """Faces (2 (nx-1)(ny-1), 3) int64 of a node grid with vertex index ``j * nx + i``."""
    j, i = np.mgrid[0:ny - 1, 0:nx - 1]
    v00 = (j * nx + i).ravel()
    v10 = v00 + 1
    v01 = v00 + nx
    v11 = v01 + 1
    return np.concatenate([np.column_stack([v00, v10, v11]),
                           np.column_stack([v00, v11, v01])]).astype(np.int64)


def mesh_window(terrain, *, x0: float, y0: float, dx: float, nx: int, ny: int,
                dy: float | None = None):
    """``trimesh.Trimesh`` of a terrain window (see module docstring)."""
    import trimesh

    if nx < 2 or ny < 2:
        raise ConfigError(f"mesh window {nx} x {ny}: expected at least 2 x 2 nodes")
    dy = dx if dy is None else dy
    xs = x0 + dx * np.arange(nx)
    ys = y0 + dy * np.arange(ny)
    z = np.asarray(terrain.height(xs[None, :], ys[:, None]), dtype=np.float64)
    xx, yy = np.meshgrid(xs, ys)
    verts = np.column_stack([xx.ravel(), yy.ravel(), z.ravel()])
    return trimesh.Trimesh(vertices=verts, faces=grid_faces(nx, ny), process=False)


def export_mesh(mesh, path) -> Path:
    """Write a mesh as PLY or OBJ (by the file suffix), atomically."""
    from landsafe.terrain.fileio import atomic_path

    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("ply", "obj"):
        raise ConfigError(f"{path}: unsupported mesh format {kind!r}; expected ply, obj")
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=kind)
    return path
