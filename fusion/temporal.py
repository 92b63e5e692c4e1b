"""A world-fixed safety map: evidence of many frames accumulated in the terrain frame.

:class:`SafetyMap` takes the onboard pipeline's output of each frame
(:class:`~landsafe.fusion.pipeline.PipelineOutput`, on the frame's
:class:`~landsafe.terrain.grid.SafetyGrid`) and accumulates it per cell and per
engine, in each engine's own terms:

* **Bayes and ceiling** (probabilities): log-odds accumulation,
  ``L = sum_k d_k [logit(p_k) - l0]`` and ``P = sigmoid(l0 + L)``, with ``p_k``
  clipped to ``[p_clip, 1 - p_clip]`` and ``l0`` the prior's log-odds
  (``prior_logodds``, default 0: p = 0.5).
* **Evidential** (masses on {safe, unsafe}): a frame's masses are rebuilt from its
  score and ``layers["m_theta"]``; with the veto form's ``score="pl"``,
  ``m_unsafe = 1 - Pl(safe)``, ``m_theta = layers["m_theta"]``,
  ``m_safe = 1 - m_unsafe - m_theta`` (>= 0); with ``betp``,
  ``m_safe = s - m_theta/2``, ``m_unsafe = 1 - s - m_theta/2``. The accumulated
  masses are Shafer-discounted by their age (``m -> d m``, the rest to Theta) and
  combined with the new frame by Dempster's rule (Eq. 14); the score is the engine's
  own (``Pl(safe) = 1 - m_unsafe`` or ``BetP(safe) = m_safe + m_theta/2``).
* **Fuzzy**: the certainty-weighted average ``sum_k d_k w_k s_k / sum_k d_k w_k``
  of the frames' scores (weights: :func:`fuzzy_weight`).
* **Decision fusion** (min, max, avg, veto, learned) of the accumulated engine
  maps, by the frame pipeline's own step (:meth:`OnboardPipeline.fuse
  <landsafe.fusion.pipeline.OnboardPipeline.fuse>` /
  :func:`~landsafe.fusion.decision.fuse_scores`), with the tier of the latest frame.

**Age discount.** ``d_k = discount ** age_k``, the age counted in frames
(``age_unit="frame"``) or seconds (``"s"``, from ``update(time_s=...)``). Consecutive
views of one cell are correlated (same terrain, same sensors, correlated
navigation error), so the discount keeps them from making the map overconfident:
n agreeing frames never weigh more than ``1 / (1 - discount)`` frames (2 with the
default 0.5). The discount is applied when evidence is combined, relative to the
newest evidence of the cell, never at query time: a cell no new frame sees keeps
its evidence exactly (a hazard out of sight stays a hazard; an ageing rule that
decayed it would drift an old hazard toward "unknown", and Pl(safe) toward 1).

**Multi-resolution.** Every frame grid has a power-of-two cell and ``x0, y0``
multiples of it (:func:`~landsafe.terrain.grid.frame_grid`), so the grids of all
tiers nest on one global lattice. Evidence is stored per level (cell size),
sparsely in 64 x 64-cell tiles of the lattice (memory grows with the area seen,
not with the span between frames). A query on a lattice grid
(:meth:`SafetyMap.scores`) combines, per cell and engine, the evidence of the
query's level, of every coarser level's cell containing it (coarse evidence is
kept when finer tiers see the cell) and of every finer level pooled
conservatively: the finer level's sub-cell with the lowest safety by that
engine's own score gives the whole block its evidence (one unsafe footprint in a
cell makes the cell unsafe; averaging would dilute it). Levels combine like
frames, each discounted by its age relative to the newest.

Onboard code: reads only :class:`PipelineOutput` and the frame grid, never truth.

>>> smap = SafetyMap.from_pipeline(pipeline)
>>> for frame in descent:
...     out = pipeline.run(obs, meta, grid, lander)
...     smap.update(out, grid, time_s=meta["time"])
>>> smap.scores(grid)["veto"]        # (ny, nx), NaN where never observed
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from landsafe.fusion.decision import fuse_scores
from landsafe.fusion.evidential import dempster_combine, discount
from landsafe.fusion.names import CEILING, ENGINES, FEATURE_CAUSE, SCORES
from landsafe.terrain.config import ConfigError
from landsafe.terrain.grid import SafetyGrid

__all__ = ["SafetyMap", "check_lattice", "frame_masses", "fuzzy_weight"]

#: Probability scores accumulated as log-odds.
PROBABILITY_SCORES = ("bayes", CEILING)
#: Evidential score kinds the masses can be rebuilt from.
EVIDENTIAL_SCORES = ("pl", "betp")

# per-cell state of a level and its "no evidence" value
_NEUTRAL = {"seen": False, "t_fuzzy": np.nan, "w_fuzzy": 0.0, "ws_fuzzy": 0.0,
            "t_bayes": np.nan, "l_bayes": 0.0, "t_ceiling": np.nan, "l_ceiling": 0.0,
            "t_evidential": np.nan, "m_safe": 0.0, "m_unsafe": 0.0, "m_theta": 1.0}
_STATE = {"fuzzy": ("w_fuzzy", "ws_fuzzy"), "bayes": ("l_bayes",), CEILING: ("l_ceiling",),
          "evidential": ("m_safe", "m_unsafe", "m_theta")}
#: Side of the square tiles a level is stored in (lattice cells; a power of two).
TILE = 64


def check_lattice(grid: SafetyGrid) -> tuple[int, int]:
    """The lattice indices ``(gx0, gy0) = (x0, y0) / cell`` of a grid on the global lattice.

    ConfigError unless the cell is a power of two metres and ``x0``, ``y0`` are
    multiples of it (as :func:`~landsafe.terrain.grid.frame_grid` lays grids out).
    """
    k = math.log2(grid.cell)
    if abs(k - round(k)) > 1e-9:
        raise ConfigError(f"grid.cell = {grid.cell!r}: expected a power of two metres "
                          "(the global lattice of frame_grid)")
    out = []
    for name in ("x0", "y0"):
        v = getattr(grid, name) / grid.cell
        if abs(v - round(v)) > 1e-6:
            raise ConfigError(f"grid.{name} = {getattr(grid, name)!r}: expected a multiple "
                              f"of the cell size {grid.cell!r} m (the global lattice)")
        out.append(int(round(v)))
    return out[0], out[1]


def fuzzy_weight(layers: Mapping, shape, *, min_weight: float = 0.1) -> np.ndarray:
    """Per-cell certainty weight of a frame's fuzzy score, in ``[min_weight, 1]``.

    From the fuzzy engine's layers as :class:`PipelineOutput` holds them
    (``layers["fuzzy_*"]``). Veto form (``fuzzy_veto_<cause>`` present): the mean,
    over the hazard causes with evidence in the cell, of the cause's resolution
    certainty ``C_c = max_f c_f`` (``fuzzy_c_<feature>``: how surely the sensors
    resolve the cause at their ground spacing; 0 for a cause seen only at area
    scale). Printed form (``fuzzy_beta_<sensor>``): the mean Table 7-8 certainty
    beta of the sensors with data in the cell. Neither: 1. Floored at
    ``min_weight`` so that area-only evidence still counts, a little.
    """
    shape = tuple(shape)
    causes = {k[len("fuzzy_veto_"):]: np.asarray(v, float) for k, v in layers.items()
              if k.startswith("fuzzy_veto_")}
    num, n = np.zeros(shape), np.zeros(shape)
    if causes:
        cert: dict = {}
        for k, v in layers.items():
            if k.startswith("fuzzy_c_"):
                cause = FEATURE_CAUSE.get(k[len("fuzzy_c_"):])
                c = np.nan_to_num(np.broadcast_to(np.asarray(v, float), shape))
                cert[cause] = np.maximum(cert.get(cause, 0.0), c)
        for cause, veto in causes.items():
            seen = np.isfinite(veto)
            num += np.where(seen, cert.get(cause, 0.0), 0.0)
            n += seen
    else:
        betas = {k[len("fuzzy_beta_"):]: v for k, v in layers.items()
                 if k.startswith("fuzzy_beta_")}
        if not betas:
            return np.ones(shape)
        for sensor, beta in betas.items():
            s = layers.get(f"fuzzy_s_{sensor}")
            seen = np.ones(shape, bool) if s is None else np.isfinite(s)
            num += np.where(seen, np.nan_to_num(np.broadcast_to(np.asarray(beta, float),
                                                                shape)), 0.0)
            n += seen
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(n > 0, num / np.where(n > 0, n, 1.0), 0.0)
    return np.clip(np.maximum(w, float(min_weight)), 0.0, 1.0)


def frame_masses(score, m_theta, kind: str = "pl") -> np.ndarray:
    """``(..., 3)`` masses ``(m_safe, m_unsafe, m_theta)`` of a frame, rebuilt from its
    evidential score and ``m_theta`` layer (NaN stays NaN).

    ``kind="pl"``: ``score = Pl(safe) = 1 - m_unsafe`` (the veto form's default);
    ``"betp"``: ``score = m_safe + m_theta / 2``. ``m_theta`` is capped so the masses
    are non-negative and sum to 1.
    """
    s = np.clip(np.asarray(score, float), 0.0, 1.0)
    mt = np.clip(np.asarray(m_theta, float), 0.0, 1.0)
    if kind == "pl":
        mu = 1.0 - s
        mt = np.minimum(mt, 1.0 - mu)
        ms = np.clip(1.0 - mu - mt, 0.0, 1.0)
    elif kind == "betp":
        ms = np.clip(s - 0.5 * mt, 0.0, 1.0)
        mu = np.clip(1.0 - s - 0.5 * mt, 0.0, 1.0 - ms)
    else:
        raise ConfigError(f"evidential_score: {kind!r} is not allowed; expected one of "
                          f"{EVIDENTIAL_SCORES}")
    mt = 1.0 - ms - mu
    return np.stack(np.broadcast_arrays(ms, mu, mt), axis=-1)


def _combine(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Dempster's rule of two ``(..., 3)`` masses; in total conflict (K = 1) the one with
    more ``m_unsafe`` wins (an unresolvable contradiction keeps the hazard)."""
    comb, conflict = dempster_combine(old, new, validate=False)
    total = conflict >= 1.0
    if np.any(total):
        worse = np.where((new[..., 1] >= old[..., 1])[..., None], new, old)
        comb = np.where(total[..., None], worse, comb)
    return comb


def _neutral(shape) -> dict:
    return {k: np.full(shape, v, dtype=bool if k == "seen" else float)
            for k, v in _NEUTRAL.items()}


def _blocks(v: np.ndarray, r: int) -> np.ndarray:
    """``(ny r, nx r)`` -> ``(ny, nx, r r)``: the r x r sub-cells of each block."""
    ny, nx = v.shape[0] // r, v.shape[1] // r
    return v.reshape(ny, r, nx, r).transpose(0, 2, 1, 3).reshape(ny, nx, r * r)


class _Level:
    """Evidence at one cell size, stored sparsely in ``TILE x TILE`` tiles of the lattice.

    Tile ``(ty, tx)`` holds lattice cells ``[tx T, tx T + T) x [ty T, ty T + T)``.
    """

    def __init__(self, cell: float):
        self.cell = float(cell)
        self.tiles: dict[tuple[int, int], dict] = {}

    def _overlapping(self, gx0: int, gy0: int, nx: int, ny: int):
        t = TILE
        ty = range(gy0 // t, (gy0 + ny - 1) // t + 1)
        tx = range(gx0 // t, (gx0 + nx - 1) // t + 1)
        if len(ty) * len(tx) <= len(self.tiles):
            keys = ((a, b) for a in ty for b in tx if (a, b) in self.tiles)
        else:
            keys = (k for k in self.tiles if k[0] in ty and k[1] in tx)
        for key in keys:
            y_lo, x_lo = max(gy0, key[0] * t), max(gx0, key[1] * t)
            y_hi, x_hi = min(gy0 + ny, key[0] * t + t), min(gx0 + nx, key[1] * t + t)
            yield key, (slice(y_lo - key[0] * t, y_hi - key[0] * t),
                        slice(x_lo - key[1] * t, x_hi - key[1] * t)), \
                (slice(y_lo - gy0, y_hi - gy0), slice(x_lo - gx0, x_hi - gx0))

    def window(self, gx0: int, gy0: int, nx: int, ny: int) -> dict:
        """Copies of the state over a lattice box (neutral where nothing is stored)."""
        out = _neutral((ny, nx))
        for key, src, dst in self._overlapping(gx0, gy0, nx, ny):
            tile = self.tiles[key]
            for k in out:
                out[k][dst] = tile[k][src]
        return out

    def write(self, gx0: int, gy0: int, arrays: Mapping) -> None:
        """Store the state ``arrays`` (each ``(ny, nx)``) at lattice box ``(gx0, gy0)``."""
        ny, nx = arrays["seen"].shape
        t = TILE
        for a in range(gy0 // t, (gy0 + ny - 1) // t + 1):
            for b in range(gx0 // t, (gx0 + nx - 1) // t + 1):
                self.tiles.setdefault((a, b), _neutral((t, t)))
        for key, src, dst in self._overlapping(gx0, gy0, nx, ny):
            tile = self.tiles[key]
            for k, v in arrays.items():
                tile[k][src] = v[dst]

    def pooled(self, factor: int, score: Callable) -> _Level:
        """This level seen at ``factor`` times its cell: each block takes, per engine, the
        state of its least safe sub-cell by ``score(engine, state)`` (NaN never chosen);
        ``seen`` if any sub-cell was seen."""
        src = self
        while factor > 1:
            f = min(factor, TILE)
            out = _Level(src.cell * f)
            for (ty, tx), tile in src.tiles.items():
                pooled = {"seen": _blocks(tile["seen"], f).any(axis=-1)}
                for e, keys in _STATE.items():
                    s = _blocks(score(e, tile), f)
                    pick = np.argmin(np.where(np.isnan(s), np.inf, s), axis=-1)[..., None]
                    for k in (f"t_{e}",) + keys:
                        pooled[k] = np.take_along_axis(_blocks(tile[k], f), pick, -1)[..., 0]
                n = TILE // f
                out.write(tx * n, ty * n, pooled)
            src, factor = out, factor // f
        return src


class SafetyMap:
    """World-fixed, multi-resolution safety map accumulating the onboard engines' evidence.

    Parameters
    ----------
    weights : {engine: float}, optional
        Eq. 18 weights of the decision fusion (default 1/3 each).
    learned : {tier: LearnedFusion}, optional
        Learned stacking per tier (a tier without one: ``avg``).
    fuse : callable ``(single_scores, tier) -> dict``, optional
        The decision-fusion step; default :func:`~landsafe.fusion.decision.fuse_scores`
        with ``weights`` and ``learned``; :meth:`from_pipeline` passes
        :meth:`OnboardPipeline.fuse`.
    discount : float in (0, 1]
        Weight of evidence one unit of age old (default 0.5 per frame: n agreeing
        frames weigh at most two frames; 1 = independent frames).
    age_unit : {"frame", "s"}
        Age in frames (updates) or in seconds (``update(time_s=...)`` then required).
    prior_logodds : float
        Log-odds of the prior the Bayes and ceiling probabilities carry (0: p = 0.5).
    evidential_score : {"pl", "betp"}
        What the frames' evidential score is (module docstring); the map's score is the same.
    fuzzy_min_weight : float in (0, 1]
        Floor of a frame's fuzzy certainty weight (:func:`fuzzy_weight`).
    p_clip : float
        Probabilities are clipped to ``[p_clip, 1 - p_clip]`` before the log-odds.
    """

    def __init__(self, *, weights: Mapping | None = None, learned: Mapping | None = None,
                 fuse: Callable | None = None, discount: float = 0.5, age_unit: str = "frame",
                 prior_logodds: float = 0.0, evidential_score: str = "pl",
                 fuzzy_min_weight: float = 0.1, p_clip: float = 1e-4):
        if not (0.0 < float(discount) <= 1.0):
            raise ConfigError(f"discount = {discount!r}: expected a number in (0, 1]")
        if age_unit not in ("frame", "s"):
            raise ConfigError(f"age_unit = {age_unit!r}: expected 'frame' or 's'")
        if evidential_score not in EVIDENTIAL_SCORES:
            raise ConfigError(f"evidential_score = {evidential_score!r}: expected one of "
                              f"{EVIDENTIAL_SCORES}")
        if not (0.0 < float(fuzzy_min_weight) <= 1.0):
            raise ConfigError(f"fuzzy_min_weight = {fuzzy_min_weight!r}: expected a number "
                              "in (0, 1]")
        if not (0.0 < float(p_clip) < 0.5):
            raise ConfigError(f"p_clip = {p_clip!r}: expected a number in (0, 0.5)")
        if not math.isfinite(float(prior_logodds)):
            raise ConfigError(f"prior_logodds = {prior_logodds!r}: expected a finite number")
        self.weights = dict(weights) if weights else None
        self.learned = {int(k): v for k, v in (learned or {}).items()}
        self._fuse = fuse
        self.discount = float(discount)
        self.age_unit = age_unit
        self.prior_logodds = float(prior_logodds)
        self.evidential_score = evidential_score
        self.fuzzy_min_weight = float(fuzzy_min_weight)
        self.p_clip = float(p_clip)
        self.levels: dict[float, _Level] = {}
        self.n_frames = 0
        self.tier: int | None = None     # the latest frame's tier
        self.time: float | None = None   # the latest frame's age clock (frames or s)

    @classmethod
    def from_pipeline(cls, pipeline, **kwargs) -> SafetyMap:
        """A map fusing as ``pipeline`` does (its ``fuse``, weights, learned stacking),
        with the evidential score kind of its evidential engine; ``kwargs`` as ``__init__``."""
        ev = pipeline.evidential
        score = getattr(ev, "score", "pl")
        if score not in EVIDENTIAL_SCORES:
            raise ConfigError(f"evidential score {score!r} (the printed Eq. 15) does not say "
                              "which way the evidence points; the map needs 'pl' or 'betp'")
        kwargs.setdefault("evidential_score", score)
        return cls(weights=pipeline.weights, learned=pipeline.learned, fuse=pipeline.fuse,
                   **kwargs)

    # ------------------------------------------------------------------ update
    def _factor(self, age):
        return self.discount ** np.maximum(age, 0.0)

    def _clock(self, time_s) -> float:
        if self.age_unit == "frame":
            return float(self.n_frames)
        if time_s is None or not math.isfinite(float(time_s)):
            raise ConfigError(f"time_s = {time_s!r}: age_unit 's' needs the frame time (s)")
        if self.time is not None and float(time_s) < self.time:
            raise ConfigError(f"time_s = {time_s!r}: earlier than the last frame's "
                              f"{self.time!r} s")
        return float(time_s)

    def update(self, output, grid: SafetyGrid, *, time_s: float | None = None) -> SafetyMap:
        """Add one frame's evidence: ``output`` (PipelineOutput: ``scores``, ``layers``,
        ``observed``, ``tier``) on its frame ``grid``; ``time_s`` its time (for
        ``age_unit="s"``). Returns the map."""
        gx0, gy0 = check_lattice(grid)
        observed = np.asarray(output.observed, bool)
        if observed.shape != grid.shape:
            raise ConfigError(f"output.observed has shape {observed.shape}; the grid is "
                              f"{grid.shape}")
        now = self._clock(time_s)
        level = self.levels.setdefault(grid.cell, _Level(grid.cell))
        a = level.window(gx0, gy0, grid.nx, grid.ny)
        scores, layers = output.scores, output.layers

        def fresh(e):
            s = scores.get(e)
            if s is None:
                return None, None
            s = np.asarray(s, float)
            ok = observed & np.isfinite(s)
            return s, ok

        for e in PROBABILITY_SCORES:                               # log-odds
            p, ok = fresh(e)
            if p is None or not ok.any():
                continue
            q = np.clip(p[ok], self.p_clip, 1.0 - self.p_clip)
            f = self._factor(now - a[f"t_{e}"][ok])
            old = np.where(np.isfinite(a[f"t_{e}"][ok]), f * a[f"l_{e}"][ok], 0.0)
            a[f"l_{e}"][ok] = old + (np.log(q) - np.log1p(-q) - self.prior_logodds)
            a[f"t_{e}"][ok] = now
        s, ok = fresh("fuzzy")                                     # weighted average
        if s is not None and ok.any():
            w = fuzzy_weight(layers, grid.shape, min_weight=self.fuzzy_min_weight)[ok]
            f = np.where(np.isfinite(a["t_fuzzy"][ok]), self._factor(now - a["t_fuzzy"][ok]),
                         0.0)
            a["w_fuzzy"][ok] = f * a["w_fuzzy"][ok] + w
            a["ws_fuzzy"][ok] = f * a["ws_fuzzy"][ok] + w * s[ok]
            a["t_fuzzy"][ok] = now
        s, ok = fresh("evidential")                                # Dempster
        if s is not None and "m_theta" in layers:
            mt = np.broadcast_to(np.asarray(layers["m_theta"], float), grid.shape)
            ok = ok & np.isfinite(mt)
            if ok.any():
                new = frame_masses(s[ok], mt[ok], self.evidential_score)
                old = np.stack([a[k][ok] for k in _STATE["evidential"]], axis=-1)
                f = np.where(np.isfinite(a["t_evidential"][ok]),
                             self._factor(now - a["t_evidential"][ok]), 1.0)
                comb = _combine(discount(old, f), new)            # Shafer discounting by age
                for n, k in enumerate(_STATE["evidential"]):
                    a[k][ok] = comb[:, n]
                a["t_evidential"][ok] = now
        a["seen"] |= observed
        level.write(gx0, gy0, a)
        self.n_frames += 1
        self.tier = int(output.tier)
        self.time = now
        return self

    # ------------------------------------------------------------------ queries
    def _level_score(self, e: str, st: Mapping) -> np.ndarray:
        """Engine ``e``'s safety from its state arrays (NaN where no evidence)."""
        has = np.isfinite(st[f"t_{e}"])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            if e in PROBABILITY_SCORES:
                s = 1.0 / (1.0 + np.exp(-(self.prior_logodds + st[f"l_{e}"])))
            elif e == "fuzzy":
                s = st["ws_fuzzy"] / np.where(st["w_fuzzy"] > 0, st["w_fuzzy"], np.nan)
            elif self.evidential_score == "pl":
                s = 1.0 - st["m_unsafe"]
            else:
                s = st["m_safe"] + 0.5 * st["m_theta"]
        return np.where(has, s, np.nan)

    def _on_grid(self, level: _Level, grid: SafetyGrid, gx0: int, gy0: int) -> dict:
        """One level's evidence on the query grid: per engine ``t_e`` and state, ``seen``."""
        ratio = level.cell / grid.cell
        if ratio < 1.0:                        # finer: pooled to the query's cell first
            level = level.pooled(int(round(1.0 / ratio)), self._level_score)
            ratio = 1.0
        r = int(round(ratio))                  # same or coarser: the containing cell
        ix = (gx0 + np.arange(grid.nx)) // r
        iy = (gy0 + np.arange(grid.ny)) // r
        win = level.window(int(ix[0]), int(iy[0]), int(ix[-1] - ix[0] + 1),
                           int(iy[-1] - iy[0] + 1))
        take = np.ix_(iy - iy[0], ix - ix[0])
        return {k: v[take] for k, v in win.items()}

    def _gather(self, grid: SafetyGrid) -> tuple[dict, np.ndarray, np.ndarray]:
        """Per engine the evidence of all levels combined on ``grid``; seen; finest cell."""
        gx0, gy0 = check_lattice(grid)
        per = [(c, self._on_grid(lv, grid, gx0, gy0))
               for c, lv in sorted(self.levels.items(), reverse=True)]   # coarse to fine
        seen = np.zeros(grid.shape, bool)
        finest = np.full(grid.shape, np.nan)
        for c, st in per:
            seen |= st["seen"]
            finest = np.where(st["seen"], c, finest)
        out = {}
        for e, keys in _STATE.items():
            t_new = np.full(grid.shape, np.nan)
            for _, st in per:
                t_new = np.fmax(t_new, st[f"t_{e}"])
            acc = {f"t_{e}": t_new}
            if e == "evidential":
                m = np.broadcast_to(np.array([0.0, 0.0, 1.0]), grid.shape + (3,))
                for _, st in per:
                    has = np.isfinite(st["t_evidential"])
                    if not has.any():
                        continue
                    lm = np.stack([st[k] for k in keys], axis=-1)
                    f = np.where(has, self._factor(np.nan_to_num(t_new - st["t_evidential"])),
                                 0.0)
                    m = np.where(has[..., None], _combine(m, discount(lm, f)), m)
                acc.update({k: m[..., n] for n, k in enumerate(keys)})
            else:
                for k in keys:
                    acc[k] = np.zeros(grid.shape)
                for _, st in per:
                    has = np.isfinite(st[f"t_{e}"])
                    f = np.where(has, self._factor(np.nan_to_num(t_new - st[f"t_{e}"])), 0.0)
                    for k in keys:
                        acc[k] = acc[k] + f * st[k]
            out[e] = acc
        return out, seen, finest

    def scores(self, grid: SafetyGrid, *, tier: int | None = None) -> dict:
        """Safety per cell of ``grid`` (a lattice grid): every score of ``SCORES``
        (fuzzy, bayes, evidential, min, max, avg, veto, learned, ceiling), ``(ny, nx)``,
        NaN where never observed (ceiling NaN without ceiling evidence). The decision
        fusions use the learned stacking of ``tier`` (default: the latest frame's)."""
        tier = self.tier if tier is None else int(tier)
        if tier is None:                        # no frame yet: nothing observed
            return {k: np.full(grid.shape, np.nan) for k in SCORES}
        acc, seen, _ = self._gather(grid)
        single = {e: np.where(seen, self._level_score(e, acc[e]), np.nan) for e in ENGINES}
        if self._fuse is not None:
            fused = self._fuse(single, tier)
        else:
            fused = fuse_scores(single, weights=self.weights, learned=self.learned.get(tier))
        out = dict(single)
        out.update({k: np.where(seen, v, np.nan) for k, v in fused.items()})
        out[CEILING] = np.where(seen, self._level_score(CEILING, acc[CEILING]), np.nan)
        return {k: out[k] for k in SCORES}

    def certainty(self, grid: SafetyGrid) -> dict:
        """How much evidence each engine holds per cell, NaN where it has none:
        bayes / ceiling ``|l0 + L|`` (the posterior log-odds' magnitude), evidential
        ``1 - m_theta``, fuzzy the sum of the discounted certainty weights."""
        acc, _, _ = self._gather(grid)
        out = {}
        for e in ("fuzzy",) + PROBABILITY_SCORES + ("evidential",):
            st = acc[e]
            has = np.isfinite(st[f"t_{e}"])
            if e in PROBABILITY_SCORES:
                v = np.abs(self.prior_logodds + st[f"l_{e}"])
            elif e == "fuzzy":
                v = st["w_fuzzy"]
            else:
                v = 1.0 - st["m_theta"]
            out[e] = np.where(has, v, np.nan)
        return out

    def masses(self, grid: SafetyGrid) -> np.ndarray:
        """The accumulated evidential masses ``(ny, nx, 3)`` = (m_safe, m_unsafe, m_theta)
        on ``grid`` (vacuous where no evidence)."""
        acc, _, _ = self._gather(grid)
        return np.stack([acc["evidential"][k] for k in _STATE["evidential"]], axis=-1)

    def observed(self, grid: SafetyGrid) -> np.ndarray:
        """Cells of ``grid`` any frame observed (at any level), bool ``(ny, nx)``."""
        return self._gather(grid)[1]

    def finest_cell(self, grid: SafetyGrid) -> np.ndarray:
        """The finest cell size (m) that observed each cell of ``grid``; NaN if none."""
        return self._gather(grid)[2]
