"""Writing a rendered frame: EXR layers (float32, lossless) and PNG previews.

``write_frame(obs, out_dir)`` writes::

    camera.exr    channel Y: linear calibrated radiance (W m^-2 sr^-1)
    lidar.exr     channels range (m), intensity
    radar.exr     channel range (m)
    truth.exr     per-sensor true hit XYZ (<sensor>.X/.Y/.Z), true ranges
    meta.json     onboard-safe meta plus "truth" (pose, seeds, mesh)
    camera.png, lidar.png, radar.png, preview.png (8-bit previews)

Inactive sensors are skipped. All files are written atomically
(temporary name, then rename).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from landsafe.terrain import exr
from landsafe.terrain.exr import read_exr
from landsafe.terrain.fileio import atomic_path, atomic_write_text

__all__ = ["write_exr", "read_exr", "write_frame", "preview_png"]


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


def preview_png(path, image, *, cmap=None, gamma=1.0, upscale=1) -> None:
    """8-bit PNG of a float array (percentile stretch; NaN black)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    v = _stretch(image, gamma=gamma)
    if upscale > 1:
        v = np.kron(v, np.ones((upscale, upscale)))
    with atomic_path(path, suffix=".png") as tmp:
        plt.imsave(tmp, v, cmap=cmap or "gray", vmin=0.0, vmax=1.0)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.integer | np.floating | np.bool_):
        return o.item()
    raise TypeError(f"not JSON-able: {type(o)}")


def write_frame(obs, out_dir) -> list[Path]:
    """Write ``obs`` into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    active = obs.meta["active"]
    if "camera" in active:
        write_exr(out / "camera.exr", {"Y": obs.camera})
        preview_png(out / "camera.png", obs.camera, gamma=1 / 2.2)
        written += [out / "camera.exr", out / "camera.png"]
    if "lidar" in active:
        write_exr(out / "lidar.exr", {"range": obs.lidar_range,
                                      "intensity": obs.lidar_intensity})
        preview_png(out / "lidar.png", obs.lidar_range, cmap="viridis_r", upscale=4)
        written += [out / "lidar.exr", out / "lidar.png"]
    if "radar" in active:
        write_exr(out / "radar.exr", {"range": obs.radar_range})
        preview_png(out / "radar.png", obs.radar_range, cmap="viridis_r", upscale=32)
        written += [out / "radar.exr", out / "radar.png"]
    truth_ch = {}
    for s in ("camera", "lidar", "radar"):
        pts = obs.truth.get(f"{s}_points")
        if pts is not None and pts.shape[:2] == (
                obs.camera.shape if s == "camera" else
                obs.lidar_range.shape if s == "lidar" else obs.radar_range.shape):
            for k, ax in enumerate("XYZ"):
                truth_ch.setdefault(s, {})[f"{s}.{ax}"] = pts[..., k]
    for s, ch in truth_ch.items():
        write_exr(out / f"truth_{s}.exr", ch)
        written.append(out / f"truth_{s}.exr")
    meta = dict(obs.meta)
    meta["truth"] = {k: v for k, v in obs.truth.items()
                     if not isinstance(v, np.ndarray) and k != "hazards"}
    meta["truth"]["pose"] = np.asarray(obs.truth["pose"]).tolist()
    atomic_write_text(out / "meta.json", json.dumps(meta, indent=2, default=_json_default))
    written.append(out / "meta.json")
    _combined_preview(obs, out / "preview.png")
    written.append(out / "preview.png")
    return written


def _combined_preview(obs, path) -> None:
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
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
