"""Phased-array terrain radar: beam footprints, return waveforms, range.

Beams: ``pixel_directions(shape, fov_deg)`` (10 x 10 over 24 deg). Each beam's
footprint is sampled with sub-rays on a square grid clipped to a disc of
diameter ``beamwidth`` (4.4 mrad: 4.4 m at 1 km), weighted by a Gaussian
beam pattern whose full width at half maximum is the beamwidth.

Waveform: sub-ray ``k`` at range ``R_k`` with incidence ``theta_k`` returns
power ``P_k = w_k * albedo_k * cos(theta_k) / R_k^2`` (radar equation for an
extended target, ``P ~ sigma0 A / R^4`` with ``A ~ R^2 / cos`` and
``sigma0 ~ cos^2``). The waveform is the sum of Gaussian pulses
(``pulse_sigma_m`` in range) sampled in ``n_bins`` time bins of ``bin_m``
metres (``2 bin_m / c`` seconds) in a receive window placed by an ideal range
tracker (window start 16 pulse sigmas before the first return, on the bin
lattice). Thermal noise: Gaussian, ``sigma = P_ref / SNR`` with ``P_ref`` the
peak of a flat nadir target of albedo 0.25 at 1 km.

Range from the waveform (``estimator``):

* ``"peak"`` (default): centroid of the main lobe (contiguous bins around the
  peak above ``max(1e-3 peak, 3 sigma)``), divided by the beam-curvature
  factor ``sum(w_k / cos(delta_k)) / sum(w_k)`` (``delta_k`` = sub-ray angle
  off the beam axis), which makes it the range **along the beam axis** for a
  plane (to second order in the beam width, for the power law above the
  slope terms cancel);
* ``"leading_edge"``: the first half-peak crossing (linear interpolation)
  plus the half-width of the pulse, ``sigma * sqrt(2 ln 2)``: the nearest
  point of the footprint.

Range gate: estimates outside ``[range_min, range_max]`` are NaN.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from landsafe.render.raycast import morton_order
from landsafe.terrain.frames import pixel_directions

__all__ = ["beam_pattern", "beam_rays", "render_radar", "waveform_range"]


def beam_pattern(spec):
    """Sub-ray offsets and weights of one beam.

    Returns
    -------
    offsets : (m, 2) float, radians (tangent-plane angles off the beam axis)
    weights : (m,) float, sum 1
    """
    bw = spec.beamwidth_rad
    side = max(1, int(math.ceil(math.sqrt(4.0 * spec.subrays / math.pi))))
    if spec.subrays == 1:
        return np.zeros((1, 2)), np.ones(1)
    g = (np.arange(side) + 0.5) / side - 0.5  # [-0.5, 0.5)
    a, b = np.meshgrid(g * bw, g * bw)
    off = np.stack([a.ravel(), b.ravel()], 1)
    r2 = (off**2).sum(1)
    off = off[r2 <= (0.5 * bw) ** 2 + 1e-18]
    w = np.exp(-4.0 * math.log(2.0) * (off**2).sum(1) / bw**2)
    return off, w / w.sum()


def _subray_directions(beam_dirs, offsets):
    """Sensor-frame sub-ray directions, (beams, m, 3)."""
    d0 = beam_dirs.reshape(-1, 3)
    ref = np.array([0.0, 1.0, 0.0])
    e1 = np.cross(ref, d0)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d0, e1)
    ta, tb = np.tan(offsets[:, 0]), np.tan(offsets[:, 1])
    d = d0[:, None, :] + ta[None, :, None] * e1[:, None, :] + tb[None, :, None] * e2[:, None, :]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


@functools.lru_cache(maxsize=32)
def beam_rays(spec):
    """Cached sensor-frame rays of a radar: beam axes then sub-rays.

    Returns
    -------
    dirs : (beams + beams*m, 3), order : Morton trace order, weights : (m,),
    curvature : float (the beam-curvature factor ``sum(w / cos delta)``)
    """
    beams = pixel_directions(spec.shape, spec.fov_deg)
    offsets, weights = beam_pattern(spec)
    sub = _subray_directions(beams, offsets)
    dirs = np.concatenate([beams.reshape(-1, 3), sub.reshape(-1, 3)])
    order = morton_order(dirs)
    cos_delta = np.cos(np.hypot(offsets[:, 0], offsets[:, 1]))
    for a in (dirs, order, weights):
        a.flags.writeable = False
    return dirs, order, weights, float((weights / cos_delta).sum())


def waveform_range(waveform, start, spec, *, noise_sigma=0.0, curvature=1.0):
    """Range of every beam from its waveform (see the module docstring).

    Parameters
    ----------
    waveform : (beams, n_bins) float
    start : (beams,) float, range of the left edge of bin 0, m
    spec : RadarSpec
    noise_sigma : float or (beams,)
    curvature : float
        Beam-curvature factor (``peak`` estimator only).

    Returns
    -------
    (beams,) float64, NaN where no return stands out of the noise.
    """
    wf = np.asarray(waveform, dtype=np.float64)
    nb, n = wf.shape
    centres = np.asarray(start)[:, None] + (np.arange(n) + 0.5)[None, :] * spec.bin_m
    k = wf.argmax(axis=1)
    peak = wf[np.arange(nb), k]
    sig = np.broadcast_to(np.asarray(noise_sigma, dtype=float), (nb,))
    out = np.full(nb, np.nan)
    detect = (peak > 5.0 * sig) & (peak > 0.0)
    if spec.estimator == "leading_edge":
        half = 0.5 * peak
        for i in np.flatnonzero(detect):
            j = int(k[i])
            while j > 0 and wf[i, j - 1] >= half[i]:
                j -= 1
            if j == 0:
                continue
            y0, y1 = wf[i, j - 1], wf[i, j]
            x = (j - 1) + (half[i] - y0) / (y1 - y0) if y1 != y0 else j
            out[i] = (start[i] + (x + 0.5) * spec.bin_m
                      + spec.pulse_sigma_m * math.sqrt(2.0 * math.log(2.0)))
        return out
    thr = np.maximum(1e-3 * peak, 3.0 * sig)
    above = wf >= thr[:, None]
    idx = np.arange(n)[None, :]
    # main lobe: contiguous run of bins above the threshold that contains the peak
    below_left = np.where(~above & (idx < k[:, None]), idx, -1).max(axis=1)
    below_right = np.where(~above & (idx > k[:, None]), idx, n).min(axis=1)
    lobe = (idx > below_left[:, None]) & (idx < below_right[:, None])
    w = np.where(lobe, wf, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (w * centres).sum(1) / w.sum(1)
    out[detect] = c[detect] / curvature
    return out


def _pulse_taps(power, x0_bins, taps, c):
    """Gaussian pulse samples ``power * exp(-x_j^2 / 2)``, ``x_j = (x0_bins + j) c``, (..., taps).

    ``c`` = bin / pulse sigma. Two exponentials per sub-ray instead of one per
    tap: consecutive taps differ by the factor ``exp(-x0 c) exp(-c^2 (2j - 1) / 2)``
    (relative error ~1e-15 over the taps). Pulses narrower than a quarter bin
    (``c > 4``) take one exponential per tap (the factors would overflow).
    """
    x0 = x0_bins * c
    if c > 4.0:
        x = x0[..., None] + c * np.arange(taps)
        return power[..., None] * np.exp(-0.5 * x * x)
    step = np.exp(-x0 * c)
    ratio = np.exp(-0.5 * c * c * (2.0 * np.arange(1, taps) - 1.0))
    g = np.empty(power.shape + (taps,))
    g[..., 0] = power * np.exp(-0.5 * x0 * x0)
    for j in range(1, taps):
        np.multiply(g[..., j - 1], step * ratio[j - 1], out=g[..., j])
    return g


def render_radar(frame_scene, pose, spec, *, rng=None) -> dict:
    """Render the radar on ``pose``.

    Returns
    -------
    dict: ``range`` float32 (rows, cols) (NaN = no return / out of gate),
    ``waveform`` float32 (rows, cols, n_bins), ``window_start`` float32
    (rows, cols) (m); truth: ``true_range`` (range along each beam axis, from
    the beam-axis ray), ``points`` (rows, cols, 3) (beam-axis hit points).
    """
    shape = spec.shape
    nbeam = shape[0] * shape[1]
    pose = np.asarray(pose, dtype=float)
    all_dirs, order, weights, curvature = beam_rays(spec)
    m = len(weights)
    o, d = pose[:3, 3], all_dirs @ pose[:3, :3].T
    hits = frame_scene.cast(o, d, order=order)
    axis_t = hits.t[:nbeam]
    axis_pts = o + axis_t[:, None] * d[:nbeam]
    r = hits.t[nbeam:].reshape(nbeam, m)
    nrm = hits.normals[nbeam:].reshape(nbeam, m, 3)
    dw = d[nbeam:].reshape(nbeam, m, 3)
    alb = frame_scene.albedo_at(hits)[nbeam:].reshape(nbeam, m)
    cos_i = np.clip(-np.einsum("bmk,bmk->bm", nrm, dw), 0.0, 1.0)
    ok = np.isfinite(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        power = np.where(ok, weights[None, :] * alb * cos_i / r**2, 0.0)
    # receive window from an ideal range tracker
    rmin = np.where(ok, r, np.inf).min(axis=1)
    have = np.isfinite(rmin)
    start = np.where(have, np.floor((rmin - 16 * spec.pulse_sigma_m) / spec.bin_m) * spec.bin_m,
                     0.0)
    nbins = spec.n_bins
    half = int(math.ceil(4.5 * spec.pulse_sigma_m / spec.bin_m))
    pos = (np.where(ok, r, 0.0) - start[:, None]) / spec.bin_m - 0.5  # fractional bin index
    k0 = np.floor(pos).astype(np.int64)
    offs = np.arange(-half, half + 2)
    kk = k0[..., None] + offs  # (beams, m, taps)
    amp = _pulse_taps(power, k0 - half - pos, offs.size, spec.bin_m / spec.pulse_sigma_m)
    valid = (kk >= 0) & (kk < nbins) & ok[..., None]
    flat = (np.arange(nbeam)[:, None, None] * nbins + kk)[valid]
    wf = np.bincount(flat, weights=amp[valid], minlength=nbeam * nbins).reshape(nbeam, nbins)
    p_ref = 0.25 / 1000.0**2  # flat nadir albedo-0.25 target at 1 km, weights sum to 1
    sigma_n = p_ref / (10.0 ** (spec.snr_db_at_1km / 20.0))
    noisy = rng is not None and spec.noise
    if noisy:
        wf = wf + rng.normal(0.0, sigma_n, size=wf.shape)
    rng_est = waveform_range(wf, start, spec, noise_sigma=sigma_n if noisy else 0.0,
                             curvature=curvature)
    rng_est[~have] = np.nan
    gate = (rng_est >= spec.range_min) & (rng_est <= spec.range_max)
    out = np.where(gate, rng_est, np.nan)
    return {
        "range": out.astype(np.float32).reshape(shape),
        "waveform": wf.astype(np.float32).reshape(*shape, nbins),
        "window_start": start.astype(np.float32).reshape(shape),
        "true_range": axis_t.reshape(shape),
        "points": axis_pts.reshape(*shape, 3),
        "noise_sigma": sigma_n,
    }
