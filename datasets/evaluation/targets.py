"""What the assessment is scored against: binary labels of small cells, area of large ones.

A cell no larger than a landing footprint (tier 3) has one meaningful
question, "is a lander aimed here safe?", so its target is the binary label
``labels.safe``. A larger cell (tiers 1-2) holds many landing positions; its
target is the continuous **safe-area fraction** (``labels.safe_fraction``, the
share of landing positions in the cell whose footprint is safe). Binary
metrics on those tiers (ROC-AUC, false-safe rates) call a cell unsafe when
more than :data:`AREA_UNSAFE_THRESHOLD` of its area is unsafe, and training
weights each cell by its fractions (each cell counted safe with weight
``safe_fraction`` and unsafe with weight ``1 - safe_fraction``), so a
classifier's P(safe) estimates the safe-area fraction.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AREA_UNSAFE_THRESHOLD", "cell_targets", "is_binary", "training_targets"]

#: Tiers 1-2: a cell counts as unsafe when more than this share of its landing area is.
AREA_UNSAFE_THRESHOLD = 0.1


def is_binary(cell_m: float, footprint_m: float) -> bool:
    """Whether cells of ``cell_m`` are scored on the binary label (no larger than a footprint)."""
    return float(cell_m) <= float(footprint_m) + 1e-9


def _safe_fraction(labels) -> np.ndarray:
    sf = getattr(labels, "safe_fraction", None)
    if sf is None:
        sf = 1.0 - np.asarray(labels.unsafe_fraction, dtype=np.float64)
    return np.asarray(sf, dtype=np.float64)


def cell_targets(labels, cell_m: float, footprint_m: float) -> dict:
    """The cells' targets: ``safe`` (bool), ``safe_fraction`` (float) and ``binary``.

    ``safe`` is ``labels.safe`` for cells no larger than the footprint, else
    ``unsafe fraction <= AREA_UNSAFE_THRESHOLD``.
    """
    sf = _safe_fraction(labels)
    binary = is_binary(cell_m, footprint_m)
    safe = (np.asarray(labels.safe, dtype=bool) if binary
            else (1.0 - sf) <= AREA_UNSAFE_THRESHOLD + 1e-12)
    return {"safe": safe, "safe_fraction": sf, "binary": binary}


def training_targets(labels, cell_m: float, footprint_m: float, cells=None):
    """Classifier targets of the cells ``cells`` (a bool mask or flat indices; all by default).

    Returns
    -------
    y : int array (1 = safe), weight : float array, index : int array
        For binary cells one row per cell (weight 1). For area cells two rows per
        cell: safe with weight ``safe_fraction`` and unsafe with weight
        ``1 - safe_fraction`` (rows of zero weight dropped); ``index`` is the flat
        cell index of each row.
    """
    sf = _safe_fraction(labels).ravel()
    idx = np.arange(sf.size) if cells is None else np.asarray(cells)
    if idx.dtype == bool:
        idx = np.flatnonzero(idx.ravel())
    if is_binary(cell_m, footprint_m):
        y = np.asarray(labels.safe, dtype=bool).ravel()[idx].astype(np.int64)
        return y, np.ones(idx.size), idx
    w = np.concatenate([sf[idx], 1.0 - sf[idx]])
    y = np.concatenate([np.ones(idx.size, np.int64), np.zeros(idx.size, np.int64)])
    ix = np.concatenate([idx, idx])
    keep = w > 0
    return y[keep], w[keep], ix[keep]
