"""Landing throughput (``make bench``): decision-level landings per second.

A Monte Carlo landing costs, per descent, the onboard chain on each frame (its
time is the pipeline's, measured by the fusion benchmarks and recorded by
``landsafe land`` in ``landing.json``), one guidance decision per frame and
guiding score, and per landing one true-footprint judgement per target. This
benchmark times the last two on a procedural rock field (real truth, a
tier-3 map of 1 m cells over a 40 m divert envelope):

* ``decide``: one guidance decision (site safety over the envelope + selection);
* ``outcomes_per_landing``: judging 12 touchdowns (9 guiding scores and 3
  baselines) of one landing;
* ``landings_per_s``: landings of one descent per second when every score
  decides once per frame for 8 frames and the draws are judged in batches of
  1000 (the ``landsafe land`` loop without the onboard chain).
"""

from __future__ import annotations

import numpy as np

from landsafe.datasets.evaluation.landing import (
    LANDING_SCORES,
    LandingPolicy,
    decide,
    landing_outcomes,
    query_grid,
    truth_scores,
)
from landsafe.terrain import AnalyticTerrain, LanderSpec, Rock
from landsafe.terrain.timing import median_time

__all__ = ["BENCHMARKS", "landing_throughput"]


def _field(seed: int = 0, n: int = 4000, side: float = 200.0) -> AnalyticTerrain:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-side / 2, side / 2, size=(n, 2))
    d = rng.uniform(0.2, 1.2, size=n)
    rocks = [Rock(x=float(x), y=float(y), diameter=float(di), height=float(0.6 * di))
             for (x, y), di in zip(xy, d, strict=True)]
    return AnalyticTerrain(z0=0.0, slope_deg=3.0, rocks=rocks)


def landing_throughput(*, landings: int = 1000, frames: int = 8, repeat: int = 3) -> dict:
    terrain = _field()
    lander = LanderSpec()
    policy = LandingPolicy()
    rng = np.random.default_rng(1)
    grid = query_grid((0.0, 0.0), 40.0, 2.0, 1.0)
    scores = np.clip(truth_scores(terrain, grid, lander)
                     + rng.normal(0, 0.1, size=grid.shape), 0, 1)
    targets = len(LANDING_SCORES) + 3
    pts = rng.normal(0.0, 1.2, size=(landings * targets, 2))

    def one_decision():
        decide(scores, grid, (0.0, 0.0), reach_m=40.0, margin_m=2.9, lander=lander,
               policy=policy)

    def outcomes():
        landing_outcomes(terrain, pts, lander)

    t_dec = median_time(one_decision, repeat=repeat)
    t_out = median_time(outcomes, repeat=repeat)
    per_descent = t_dec["median_s"] * frames * len(LANDING_SCORES) + t_out["median_s"]
    return {"decide_median_s": t_dec["median_s"],
            "outcomes_per_landing_s": t_out["median_s"] / landings,
            "landings_per_s": landings / per_descent,
            "landings": landings, "frames": frames, "targets_per_landing": targets,
            "rocks": len(terrain.catalogue.rocks)}


BENCHMARKS = {"landing_throughput": landing_throughput}
