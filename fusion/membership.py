"""Membership functions of the fuzzy engine (paper section 4, Tables 4-8).

Every linguistic variable is a *Ruspini partition* of trapezoids: ordered labels
whose memberships sum to one everywhere and are monotone on either side of their
plateaus (see ``fusion/data/membership.toml`` for the layout and the reason for
every breakpoint; the paper gives none, they are ours). Breakpoints are scaled
by the lander spec where a lander limit applies (slope, rock height).
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from landsafe.terrain.config import ConfigError
from landsafe.terrain.lander import LanderSpec

__all__ = [
    "BooleanPartition",
    "DATA_DIR",
    "INPUT_VARIABLES",
    "LANDER_SCALES",
    "Partition",
    "lander_limits",
    "load_membership",
    "resolve_partition",
]

DATA_DIR = Path(__file__).resolve().parent / "data"

#: The variables every fuzzy engine reads (the rule tables' and certainties' inputs);
#: the veto form adds the variables of ``veto.features``.
INPUT_VARIABLES: tuple[str, ...] = ("height", "slope", "lidar_roughness", "hazard",
                                    "reflectance", "incidence", "range", "sun_angle",
                                    "angular_motion", "camera_roughness")
#: Lander limits a variable's ``scale`` may name (the keys of :func:`lander_limits`).
LANDER_SCALES: tuple[str, ...] = ("footprint_diameter_m", "max_slope_rad", "max_rock_height_m",
                                  "max_roughness_m")

def lander_limits(lander=None) -> dict:
    """Lander limits in SI units from a LanderSpec, its (partial) dict or None (defaults).

    Returns ``{"footprint_diameter_m", "max_slope_rad", "max_rock_height_m",
    "max_roughness_m"}``; missing fields take :class:`~landsafe.terrain.LanderSpec`'s
    defaults, the project's one set.
    """
    spec = LanderSpec.coerce(lander)
    for key in ("footprint_diameter_m", "max_slope_deg", "max_rock_height_m"):
        if not getattr(spec, key) > 0:
            raise ConfigError(f"lander.{key}: {getattr(spec, key)!r} is not allowed; "
                              "expected a number > 0")
    return {
        "footprint_diameter_m": float(spec.footprint_diameter_m),
        "max_slope_rad": math.radians(spec.max_slope_deg),
        "max_rock_height_m": float(spec.max_rock_height_m),
        "max_roughness_m": float(spec.max_roughness_m),
    }


def _merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_membership(source=None, *, overrides: Mapping | None = None) -> dict:
    """The membership table: ``fusion/data/membership.toml`` unless ``source``.

    Parameters
    ----------
    source : path or mapping, optional
        Another TOML file, or an already-parsed mapping.
    overrides : mapping, optional
        Merged into the table (nested), e.g. ``{"slope": {"points": [...]}}``.
    """
    if source is None:
        source = DATA_DIR / "membership.toml"
    if isinstance(source, Mapping):
        table = copy.deepcopy(dict(source))
    else:
        with open(source, "rb") as fh:
            table = tomllib.load(fh)
    if overrides:
        table = _merge(table, overrides)
    return table


class Partition:
    """A Ruspini partition of trapezoids over one input variable.

    Parameters
    ----------
    name : str
        Variable name (for messages).
    labels : sequence of str
        Ordered from low to high values.
    points : sequence of float
        ``2 * (len(labels) - 1)`` non-decreasing breakpoints in the variable's
        units (already scaled). Equal neighbours make a crisp step.
    """

    def __init__(self, name: str, labels, points):
        self.name = name
        self.labels = tuple(labels)
        self.points = np.asarray(points, dtype=float)
        n = len(self.labels)
        if n < 2 or self.points.shape != (2 * (n - 1),):
            raise ConfigError(
                f"membership.{name}.points: {list(self.points)!r} is not allowed; expected "
                f"{2 * (n - 1)} numbers for {n} labels")
        if not np.all(np.isfinite(self.points)) or np.any(np.diff(self.points) < 0):
            raise ConfigError(
                f"membership.{name}.points: {list(self.points)!r} is not allowed; expected "
                "finite, non-decreasing numbers")

    def _ramp(self, x, j):
        a, b = self.points[2 * j], self.points[2 * j + 1]
        if b > a:
            r = np.array(x - a, dtype=float)  # always an ndarray (0-d for scalars)
            r *= 1.0 / (b - a)
            return np.clip(r, 0.0, 1.0, out=r)
        r = (x >= a).astype(float)
        return np.where(np.isnan(x), np.nan, r)

    def ramps(self, x) -> list:
        """The ``len(labels) - 1`` ramps r_j (0 -> 1 over [points[2j], points[2j+1]]).

        Label memberships are ``1 - r_0``, ``r_{k-1} - r_k`` and ``r_{n-2}``, so any
        linear combination ``sum_k v_k mu_k = v_0 + sum_j (v_{j+1} - v_j) r_j``.
        """
        x = np.asarray(x, dtype=float)
        return [self._ramp(x, j) for j in range(len(self.labels) - 1)]

    def memberships(self, x, labels=None) -> dict:
        """Membership of ``x`` (any shape) in each of ``labels`` (default all).

        NaN inputs give NaN memberships.
        """
        x = np.asarray(x, dtype=float)
        want = self.labels if labels is None else tuple(labels)
        idx = {lab: self.labels.index(lab) for lab in want if lab in self.labels}
        missing = [lab for lab in want if lab not in self.labels]
        if missing:
            raise ConfigError(f"membership.{self.name}: unknown label(s) {missing}; "
                              f"allowed: {list(self.labels)}")
        n = len(self.labels)
        ramps: dict = {}

        def ramp(j):
            if j not in ramps:
                ramps[j] = self._ramp(x, j)
            return ramps[j]

        out = {}
        for lab, k in idx.items():
            if k == 0:
                out[lab] = 1.0 - ramp(0)
            elif k == n - 1:
                out[lab] = ramp(n - 2)
            else:
                # = min(r_{k-1}, 1 - r_k): the ramps never overlap (Ruspini)
                out[lab] = ramp(k - 1) - ramp(k)
        return out

    def trapezoids(self, lo: float, hi: float) -> dict:
        """Each label as a trapezoid ``(a, b, c, d)``; shoulders are extended to ``lo``/``hi``."""
        p = self.points
        n = len(self.labels)
        out = {}
        for k, lab in enumerate(self.labels):
            a, b = (lo, lo) if k == 0 else (p[2 * k - 2], p[2 * k - 1])
            c, d = (hi, hi) if k == n - 1 else (p[2 * k], p[2 * k + 1])
            out[lab] = (float(a), float(b), float(c), float(d))
        return out

    def to_dict(self) -> dict:
        return {"labels": list(self.labels), "points": self.points.tolist()}


class BooleanPartition:
    """ABSENT / PRESENT of a 0/1 detector output (degree = clipped value)."""

    def __init__(self, name: str, labels=("ABSENT", "PRESENT")):
        self.name = name
        self.labels = tuple(labels)

    def memberships(self, x, labels=None) -> dict:
        present = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        out = {}
        for lab in (self.labels if labels is None else labels):
            if lab == self.labels[1]:
                out[lab] = present
            elif lab == self.labels[0]:
                out[lab] = 1.0 - present
            else:
                raise ConfigError(f"membership.{self.name}: unknown label {lab!r}; "
                                  f"allowed: {list(self.labels)}")
        return out


def resolve_partition(table: Mapping, name: str, lander=None, *, points=None):
    """Build the :class:`Partition` of variable ``name`` with absolute breakpoints.

    ``points`` (absolute units) replaces the table's scaled points when given.
    """
    try:
        spec = table[name]
    except KeyError:
        raise ConfigError(f"membership: variable {name!r} missing from the membership "
                          "table") from None
    if spec.get("boolean"):
        return BooleanPartition(name, spec.get("labels", ("ABSENT", "PRESENT")))
    if points is None:
        scale_name = str(spec.get("scale", "1"))
        if scale_name == "1":
            scale = 1.0
        else:
            limits = lander_limits(lander)
            scales = dict(table.get("scales", {}))
            if scale_name in limits:
                scale = limits[scale_name]
            elif scale_name in scales:
                scale = float(scales[scale_name])
            else:
                raise ConfigError(
                    f"membership.{name}.scale: {scale_name!r} is not allowed; expected '1', "
                    f"a lander field {sorted(limits)} or a key of [scales] {sorted(scales)}")
        points = np.asarray(spec["points"], dtype=float) * scale
    return Partition(name, spec["labels"], points)
