"""Files of a rendered frame: EXR layers (float32, lossless) and 8-bit PNG previews.

``preview_pngs(obs)`` gives the previews of an observation as PNG bytes::

    lidar.png, radar.png   one per active range sensor (percentile stretch)
    preview.png            the three sensors side by side, with the frame's numbers

The camera has no 8-bit preview of its own: a sample's ``camera.png`` is its
16-bit image (the counts, written by the datasets writer), which viewers show.

A rendered frame is stored as a dataset sample (sensor, truth and label EXRs
plus ``meta.json``): ``landsafe render frame`` writes it with
:func:`landsafe.datasets.writer.write_sample`, the previews beside the layers.
"""

from __future__ import annotations

import io

import numpy as np

from landsafe.terrain import exr
from landsafe.terrain.exr import read_exr
from landsafe.terrain.fileio import atomic_path, atomic_write_bytes

__all__ = ["write_exr", "read_exr", "preview_png", "preview_png_bytes", "preview_pngs"]


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Write 2-D arrays as the named channels of one EXR file, atomically.

    The encoding is :func:`landsafe.terrain.exr.write_exr`'s (ZIP, one thread,
    byte-stable).
    """
    with atomic_path(path, suffix=".exr") as tmp:
        exr.write_exr(tmp, channels)



def _stretch(a, lo=1.0, hi=99.5, gamma=1.0):
    a = np.asarray(a, dtype=np.float64)
    fin = np.isfinite(a)
    out = np.zeros(a.shape)
    if fin.any():
        p0, p1 = np.percentile(a[fin], [lo, hi])
        out = np.clip((a - p0) / max(p1 - p0, 1e-12), 0, 1) ** gamma
    out[~fin] = 0.0
    return out


def preview_png_bytes(image, *, cmap=None, gamma=1.0, upscale=1) -> bytes:
    """8-bit PNG (bytes) of a float array ``(rows, cols)``: percentile stretch, NaN black."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    v = _stretch(image, gamma=gamma)
    if upscale > 1:
        v = np.kron(v, np.ones((upscale, upscale)))
    buf = io.BytesIO()
    plt.imsave(buf, v, cmap=cmap or "gray", vmin=0.0, vmax=1.0, format="png")
    return buf.getvalue()


def preview_png(path, image, *, cmap=None, gamma=1.0, upscale=1) -> None:
    """Write :func:`preview_png_bytes` of ``image`` to ``path``, atomically."""
    atomic_write_bytes(path, preview_png_bytes(image, cmap=cmap, gamma=gamma, upscale=upscale))


def preview_pngs(obs) -> dict[str, bytes]:
    """PNG previews of an observation by file name (active range sensors, then
    ``preview.png``; the camera's image is the sample's 16-bit ``camera.png``)."""
    active = obs.meta["active"]
    out = {}
    if "lidar" in active:
        out["lidar.png"] = preview_png_bytes(obs.lidar_range, cmap="viridis_r", upscale=4)
    if "radar" in active:
        out["radar.png"] = preview_png_bytes(obs.radar_range, cmap="viridis_r", upscale=32)
    out["preview.png"] = _combined_preview(obs)
    return out


def _combined_preview(obs) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 4.3))
    m = obs.meta
    panels = [("camera", obs.camera, "gray"), ("lidar range", obs.lidar_range, "viridis_r"),
              ("radar range", obs.radar_range, "viridis_r")]
    for ax, (title, img, cmap) in zip(axes, panels, strict=True):
        if np.isfinite(img).any():
            v = _stretch(img, gamma=1 / 2.2 if title == "camera" else 1.0)
            ax.imshow(v, cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
        else:
            ax.text(0.5, 0.5, "inactive", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(title)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"frame {m['index']}  altitude {m['altitude']:.0f} m  tier {m['tier']}  "
                 f"sun el {m['sun']['elevation_deg']:.0f} az {m['sun']['azimuth_deg']:.0f}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    plt.close(fig)
    return buf.getvalue()
