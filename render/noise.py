"""Seeded noise streams and detector noise models.

Every sensor gets its own child of one root :class:`numpy.random.SeedSequence`
(:func:`noise_streams`), so the same root seed gives identical arrays and a
different seed changes the noise only (the geometry never draws random numbers).
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAMS", "noise_streams", "seed_record", "detector_counts"]

#: Names of the per-frame noise streams, in spawn order (do not reorder: seeds
#: of existing datasets depend on it).
STREAMS = ("radar", "camera", "lidar", "camera_sampler")


def noise_streams(seed) -> dict[str, np.random.SeedSequence]:
    """Child seed sequences, one per stream of :data:`STREAMS`.

    Parameters
    ----------
    seed : int, sequence of int or SeedSequence
    """
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return dict(zip(STREAMS, ss.spawn(len(STREAMS)), strict=True))


def seed_record(streams: dict[str, np.random.SeedSequence]) -> dict:
    """JSON-able record of the streams (entropy and spawn key of each)."""
    return {k: {"entropy": int(s.entropy) if isinstance(s.entropy, int) else list(s.entropy),
                "spawn_key": list(s.spawn_key)} for k, s in streams.items()}


def detector_counts(electrons, *, full_well, read_noise_e, bit_depth, rng=None):
    """Shot noise, read noise and quantisation of a detector.

    Parameters
    ----------
    electrons : ndarray
        Mean signal per pixel, electrons (noise-free).
    full_well : float
        Electrons at the top count ``2**bit_depth - 1``.
    read_noise_e : float
        Gaussian read noise, electrons rms.
    bit_depth : int
    rng : numpy.random.Generator or None
        ``None`` = no shot/read noise (quantisation only).

    Returns
    -------
    counts : ndarray of uint16
    gain : float
        Electrons per count.
    """
    top = 2**int(bit_depth) - 1
    gain = float(full_well) / top
    e = np.clip(np.nan_to_num(np.asarray(electrons, dtype=np.float64)), 0.0, 4.0 * full_well)
    if rng is not None:
        e = rng.poisson(e).astype(np.float64)  # photon shot noise
        if read_noise_e > 0:
            e = e + rng.normal(0.0, read_noise_e, size=e.shape)
    counts = np.clip(np.rint(e / gain), 0, top).astype(np.uint16)
    return counts, gain
