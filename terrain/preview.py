"""Terrain preview: hillshade with craters, rocks and unsafe cells drawn over it (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.truth import ground_truth

__all__ = ["write_preview"]


def write_preview(terrain, path, *, center: tuple[float, float] = (0.0, 0.0),
                  size_m: float = 6000.0, resolution: int = 512, cells: int = 64,
                  lander: LanderSpec | None = None, title: str | None = None,
                  progress=None) -> Path:
    """Draw a window of ``terrain`` and write it as a PNG (atomically).

    Parameters
    ----------
    terrain : object with ``height(x, y)`` (optionally ``catalogue``)
    path : str or Path
        Output ``.png``.
    center : (float, float)
        Window centre (m).
    size_m : float
        Window side (m).
    resolution : int
        Height samples per side.
    cells : int
        Safety cells per side; unsafe cells (ground truth) are shaded red.
    lander : LanderSpec, optional
    progress : callable(str), optional
        Called with a description before each stage.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import LightSource, ListedColormap

    from landsafe.terrain.fileio import atomic_path

    say = progress or (lambda _msg: None)
    cx, cy = center
    half = 0.5 * size_m
    dx = size_m / (resolution - 1)
    xs = cx - half + dx * np.arange(resolution)
    ys = cy - half + dx * np.arange(resolution)
    say("heights")
    z = terrain.height(xs[None, :], ys[:, None])
    say("ground truth")
    cell = size_m / cells
    grid = SafetyGrid(cx - half, cy - half, cell, cells, cells)
    gt = ground_truth(terrain, grid, lander)
    say("drawing")
    ls = LightSource(azdeg=315, altdeg=35)
    # Row 0 is south: draw with origin="lower" so north is up.
    shade = ls.hillshade(z[::-1], vert_exag=1.0, dx=dx, dy=dx)[::-1]
    fig, ax = plt.subplots(figsize=(8, 8), dpi=100)
    ext = (xs[0], xs[-1], ys[0], ys[-1])
    ax.imshow(shade, cmap="gray", origin="lower", extent=ext, vmin=0, vmax=1)
    unsafe = np.ma.masked_where(gt.safe, np.ones(gt.safe.shape))
    gext = grid.extent
    ax.imshow(unsafe, cmap=ListedColormap([(0.9, 0.05, 0.05)]), origin="lower", extent=gext,
              alpha=0.35, vmin=0, vmax=1, interpolation="nearest")
    cat = getattr(terrain, "catalogue", None)
    n_c = n_r = 0
    if cat is not None:
        ca = cat.crater_array
        if len(ca):
            inside = ((np.abs(ca[:, 0] - cx) < half + ca[:, 2])
                      & (np.abs(ca[:, 1] - cy) < half + ca[:, 2]))
            ca = ca[inside]
            n_c = len(ca)
            if n_c:
                ax.add_collection(EllipseCollection(
                    ca[:, 2], ca[:, 2], np.zeros(n_c), units="xy", offsets=ca[:, :2],
                    offset_transform=ax.transData, facecolors="none", edgecolors="cyan",
                    linewidths=0.8))
        ra = cat.rock_array
        if len(ra):
            inside = (np.abs(ra[:, 0] - cx) < half) & (np.abs(ra[:, 1] - cy) < half)
            ra = ra[inside]
            n_r = len(ra)
            if n_r:
                size = np.maximum(ra[:, 2], 2.0 * dx)  # at least a pixel or two
                tall = ra[:, 3] > (lander or LanderSpec()).max_rock_height_m
                colors = np.where(tall[:, None], [[1.0, 0.0, 1.0, 0.9]], [[1.0, 0.85, 0.2, 0.8]])
                resolved = np.median(ra[:, 2]) > 2.5 * dx  # outlines once rocks span pixels
                ax.add_collection(EllipseCollection(
                    size, size, np.zeros(n_r), units="xy", offsets=ra[:, :2],
                    offset_transform=ax.transData,
                    facecolors="none" if resolved else colors,
                    edgecolors=colors if resolved else "none", linewidths=0.8))
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title or f"{n_c} craters, {n_r} rocks in view; red = unsafe cells "
                 f"({100 * (1 - gt.safe.mean()):.0f} %)")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
