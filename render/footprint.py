"""Sensor footprints on the terrain and the grid patches that mesh them.

Holds :class:`Footprint` and :func:`sensor_footprints` (the ground window each
active sensor sees, from its field-of-view border rays cut with horizontal
planes at the terrain's height range), and :class:`Patch` and
:func:`plan_patches` (one coarse grid over the union of the footprints, plus a
nested fine grid over the finest sensor's footprint when the vertex budget
needs one), with :data:`DEFAULT_VERTEX_BUDGET`. Pure numpy: never imports
Mitsuba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from landsafe.terrain.config import ConfigError, LandsafeError
from landsafe.terrain.frames import focal_length_px

__all__ = ["DEFAULT_VERTEX_BUDGET", "Footprint", "Patch", "plan_patches", "sensor_footprints"]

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
            dirs = _border_directions(spec.shape, spec.ray_fov_deg)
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
