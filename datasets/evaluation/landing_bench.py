"""Landing throughput (``make bench``): landings per second of the decision-level loop.

A Monte Carlo landing over a rendered descent costs, per descent, the onboard
chain on each frame (the pipeline's time: the fusion benchmarks measure it and
``landsafe land`` records it in ``landing.json``), and then the part measured
here, on a real terrain of the ``landing`` recipe (10^5 rocks, craters, relief):

* per frame: the world-fixed map updated with the frame's scores, and one
  guidance decision per guiding score (9) and for the true map;
* per descent: the touchdowns of every landing judged against the true
  footprint (12 targets per landing: 9 scores and 3 baselines).

The frames are six nadir frame grids (32 cells of 64 m to 1 m, the landing
recipe's tiers) with scores from the truth plus noise; ``landings_per_s`` counts
``landings`` landings of one descent over the time of one descent's decisions
and draws (median of ``repeat`` runs).
"""

from __future__ import annotations

import time

import numpy as np

from landsafe.datasets.evaluation.landing import (
    LANDING_SCORES,
    DescentRun,
    LandingPolicy,
    draw_landings,
    guide_step,
    truth_scores,
)
from landsafe.datasets.evaluation.landing_targets import descent_tasks
from landsafe.datasets.recipe import descent_params, lander_spec, load_recipe
from landsafe.datasets.sampling import recipe_terrain
from landsafe.fusion.features import FeatureSet
from landsafe.fusion.pipeline import OnboardPipeline, PipelineOutput
from landsafe.fusion.temporal import SafetyMap
from landsafe.render.descent import DescentSpec
from landsafe.terrain.grid import SafetyGrid

__all__ = ["BENCHMARKS", "landing_throughput"]

#: (altitude m, tier, cell m) of the benchmark's frames.
FRAMES = ((8500.0, 1, 64.0), (4000.0, 2, 16.0), (1200.0, 2, 8.0), (600.0, 3, 4.0),
          (300.0, 3, 2.0), (150.0, 3, 1.0))


def _output(terrain, grid, lander, tier, rng) -> PipelineOutput:
    truth = truth_scores(terrain, grid, lander)
    obs = np.ones(grid.shape, bool)
    fs = FeatureSet(features={}, aux={}, observed=obs, observed_by={}, tier=tier, grid=grid)

    def noisy():
        return np.clip(truth + rng.normal(0.0, 0.15, grid.shape), 0.01, 0.99)

    scores = {"fuzzy": noisy(), "bayes": noisy(), "evidential": noisy(), "ceiling": noisy()}
    return PipelineOutput(tier, fs, scores, {"m_theta": np.full(grid.shape, 0.2)})


def landing_throughput(*, landings: int = 1000, repeat: int = 3) -> dict:
    recipe = load_recipe("landing")
    task = descent_tasks(recipe, "test")[0]
    terrain = recipe_terrain(recipe, task)
    lander = lander_spec(recipe)
    spec = DescentSpec.from_mapping(descent_params(recipe))
    policy = LandingPolicy()
    pipeline = OnboardPipeline.default()
    rng = np.random.default_rng(0)
    outputs = []
    for alt, tier, cell in FRAMES:
        half = 16 * cell
        grid = SafetyGrid(x0=-half, y0=-half, cell=cell, nx=32, ny=32)
        outputs.append((alt, tier, grid, _output(terrain, grid, lander, tier, rng)))
    runs, decide_s, draw_s = [], [], []
    for _ in range(repeat):
        run = DescentRun(key="bench", planned=np.zeros(2))
        run.random_reach_m = spec.divert_reach_m(FRAMES[0][0])
        smap = SafetyMap.from_pipeline(pipeline)
        t0 = time.perf_counter()
        for alt, tier, grid, out in outputs:
            smap.update(out, grid)
            run.frames.append({"altitude_m": alt, "tier": tier, "cell_m": grid.cell})
            guide_step(run, smap, terrain=terrain, spec=spec, altitude_m=alt, cell_m=grid.cell,
                       lander=lander, policy=policy, scores=LANDING_SCORES, tier=tier)
        t1 = time.perf_counter()
        draw_landings(run, terrain=terrain, spec=spec, lander=lander, policy=policy,
                      n=landings, rng=np.random.default_rng(1))
        t2 = time.perf_counter()
        decide_s.append(t1 - t0)
        draw_s.append(t2 - t1)
        runs.append(t2 - t0)
    med = float(np.median(runs))
    return {"descent_decisions_median_s": float(np.median(decide_s)),
            "draws_median_s": float(np.median(draw_s)),
            "landings": landings, "landings_per_s": landings / med,
            "draw_landings_per_s": landings / float(np.median(draw_s)),
            "frames": len(FRAMES), "guiding_scores": len(LANDING_SCORES),
            "rocks": len(terrain.catalogue.rocks)}


BENCHMARKS = {"landing_throughput": landing_throughput}
