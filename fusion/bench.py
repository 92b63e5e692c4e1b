"""Benchmarks of the reasoning engines and decision fusion (issue 6).

``BENCHMARKS`` maps a name to a zero-argument callable returning measured
numbers (medians in seconds, per-cell times, speed ratios). Everything runs on
one core (BLAS limited to one thread; the engines' numpy element-wise work is
single-threaded anyway). The per-cell libraries (scikit-fuzzy, simpful,
py-dempster-shafer) are timed on a small sample of the same cells and scaled per
cell.
"""

from __future__ import annotations

import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.timing import median_time

__all__ = ["BENCHMARKS"]

SIDE = 1000
SEED = 20260613
LANDER = LanderSpec().to_dict()


def _features(rng, shape):
    return {
        "height": rng.normal(0.0, 10.0, shape),
        "radar_slope": rng.gamma(2.0, 0.05, shape),
        "camera_roughness": rng.lognormal(-7.0, 1.0, shape),
        "rocks": (rng.random(shape) < 0.05).astype(float),
        "lidar_roughness": rng.gamma(1.5, 0.08, shape),
        "lidar_slope": rng.gamma(2.0, 0.05, shape),
    }


def _context(rng, shape):
    return {
        "tier": 3, "lander": LANDER,
        "meta": {"altitude": 300.0, "tier": 3, "angular_rate": [0.01, 0.0, 0.0],
                 "sun": {"elevation_deg": 25.0},
                 "sensors": {"radar": {"range_min": 50.0, "range_max": 12000.0},
                             "camera": {"range_min": 1.0, "range_max": 10000.0},
                             "lidar": {"range_min": 10.0, "range_max": 1000.0}}},
        "lidar_intensity": rng.uniform(0.2, 1.5, shape),
        "lidar_incidence": rng.uniform(0.0, 1.2, shape),
    }


def _labels(f):
    return ((f["radar_slope"] < 0.2) & (f["lidar_roughness"] < 0.3) & (f["rocks"] == 0))


def bench_engines() -> dict:
    """All engines and decision fusion on a 1000 x 1000 tier-3 grid."""
    from landsafe.fusion.bayes import BayesEngine
    from landsafe.fusion.decision import LearnedFusion, decision_fusion
    from landsafe.fusion.evidential import EvidentialEngine
    from landsafe.fusion.fuzzy import FuzzyEngine

    rng = np.random.default_rng(SEED)
    shape = (SIDE, SIDE)
    feat = _features(rng, shape)
    ctx = _context(rng, shape)
    train = _features(rng, (100_000,))
    bayes = BayesEngine(3).fit(train, _labels(train))
    fuzzy, evid = FuzzyEngine(), EvidentialEngine()
    out: dict = {"cells": SIDE * SIDE}
    with threadpool_limits(1):
        scores = {"fuzzy": fuzzy.assess(feat, ctx), "bayes": bayes.assess(feat, ctx),
                  "evidential": evid.assess(feat, ctx)}
        sub = {k: v[:200].ravel() for k, v in scores.items()}
        learned = LearnedFusion().fit(sub, _labels({k: v[:200].ravel() for k, v in
                                                    feat.items()}))
        timings = {
            "fuzzy": lambda: fuzzy.assess(feat, ctx),
            "bayes": lambda: bayes.assess(feat, ctx),
            "evidential": lambda: evid.assess(feat, ctx),
            "fusion_min": lambda: decision_fusion(scores, "min"),
            "fusion_max": lambda: decision_fusion(scores, "max"),
            "fusion_avg": lambda: decision_fusion(scores, "avg"),
            "fusion_learned": lambda: decision_fusion(scores, "learned", model=learned),
        }
        for name, fn in timings.items():
            out[f"{name}_median_s"] = median_time(fn, repeat=5)["median_s"]
    out["total_min_max_avg_s"] = sum(out[f"{k}_median_s"] for k in (
        "fuzzy", "bayes", "evidential", "fusion_min", "fusion_max", "fusion_avg"))
    out["total_with_learned_s"] = out["total_min_max_avg_s"] + out["fusion_learned_median_s"]
    out["target_total_s"] = 1.0
    out["load_avg_1min"] = os.getloadavg()[0]  # shared machines: timings scale with load
    return out


def _per_cell(fn, cells) -> float:
    t0 = time.perf_counter()
    for c in cells:
        fn(c)
    return (time.perf_counter() - t0) / len(cells)


def bench_fuzzy_vs_oracles(n_oracle: int = 150) -> dict:
    """The fuzzy engine vs scikit-fuzzy's control system (and simpful) per cell.

    Both evaluate the same tier-3 cells through all six tables (three safety, three
    certainty) plus Eq. 9. scikit-fuzzy's control system defuzzifies by centroid,
    so the engine is timed both in its default mode (weighted centres) and in
    centroid mode (the same method); simpful is the weighted-centres equivalent.
    """
    from landsafe.fusion import testing as oracles
    from landsafe.fusion.fuzzy import FuzzyEngine

    rng = np.random.default_rng(SEED + 1)
    shape = (SIDE, SIDE)
    feat = _features(rng, shape)
    ctx = _context(rng, shape)
    eng, cen = FuzzyEngine(), FuzzyEngine(defuzz="centroid")
    small = (100, 100)
    feat_s = {k: v[:100, :100] for k, v in feat.items()}
    ctx_s = dict(ctx, lidar_intensity=ctx["lidar_intensity"][:100, :100],
                 lidar_incidence=ctx["lidar_incidence"][:100, :100])
    with threadpool_limits(1):
        t_eng = median_time(lambda: eng.assess(feat, ctx), repeat=5)["median_s"] / feat[
            "height"].size
        t_cen = median_time(lambda: cen.assess(feat_s, ctx_s), repeat=3)["median_s"] / (
            small[0] * small[1])
        # the same cells, one at a time, through the per-cell libraries
        idx = rng.choice(SIDE * SIDE, n_oracle, replace=False)
        med = float(np.median(ctx["lidar_intensity"]))
        cells = []
        for i in idx:
            g = {k: float(v.flat[i]) for k, v in feat.items()}
            cells.append({
                "table4": {"height": g["height"], "slope": g["radar_slope"]},
                "table5": {"hazard": g["rocks"], "camera_roughness": g["camera_roughness"]},
                "table6": {"lidar_roughness": g["lidar_roughness"], "slope": g["lidar_slope"]},
                "radar7": {"reflectance": 1.0, "incidence": 0.0, "range": 0.02},
                "lidar7": {"reflectance": float(ctx["lidar_intensity"].flat[i]) / med,
                           "incidence": float(ctx["lidar_incidence"].flat[i]),
                           "range": 290.0 / 990.0},
                "table8": {"sun_angle": np.radians(25.0), "angular_motion": 0.01,
                           "range": 299.0 / 9999.0},
            })
        which = {"table4": "table4", "table5": "table5", "table6": "table6",
                 "radar7": "table7", "lidar7": "table7", "table8": "table8"}
        sk = {t: oracles.skfuzzy_system(t, lander=LANDER) for t in set(which.values())}
        sp = {t: oracles.simpful_system(t, lander=LANDER) for t in set(which.values())}

        def sk_cell(c):
            s = {k: oracles.skfuzzy_eval(sk[which[k]], c[k]) for k in which}
            b = (s["radar7"], s["table8"], s["lidar7"])
            return (b[0] * s["table4"] + b[1] * s["table5"] + b[2] * s["table6"]) / sum(b)

        def sp_cell(c):
            s = {k: oracles.simpful_eval(sp[which[k]], c[k]) for k in which}
            b = (s["radar7"], s["table8"], s["lidar7"])
            return (b[0] * s["table4"] + b[1] * s["table5"] + b[2] * s["table6"]) / sum(b)

        t_sk = _per_cell(sk_cell, cells)
        t_sp = _per_cell(sp_cell, cells)
    return {
        "engine_weighted_s_per_cell": t_eng, "engine_centroid_s_per_cell": t_cen,
        "skfuzzy_control_s_per_cell": t_sk, "simpful_s_per_cell": t_sp,
        "ratio_engine_vs_skfuzzy": t_sk / t_eng,
        "ratio_engine_centroid_vs_skfuzzy": t_sk / t_cen,
        "ratio_engine_vs_simpful": t_sp / t_eng,
        "oracle_cells": n_oracle, "target_ratio": 100.0,
    }


def bench_dempster_vs_pyds(n_oracle: int = 400) -> dict:
    """``dempster_combine`` of three sensors on 10^6 cells vs pyds per cell."""
    from pyds import MassFunction

    from landsafe.fusion.evidential import dempster_combine

    rng = np.random.default_rng(SEED + 2)
    masses = [rng.dirichlet([1.0, 1.0, 1.0], size=(SIDE, SIDE)) for _ in range(3)]
    with threadpool_limits(1):
        t_np = median_time(lambda: dempster_combine(*masses), repeat=5)["median_s"]
        t_fast = median_time(lambda: dempster_combine(*masses, validate=False),
                             repeat=5)["median_s"]
        idx = rng.choice(SIDE * SIDE, n_oracle, replace=False)
        flat = [m.reshape(-1, 3) for m in masses]
        mfs = [[MassFunction({"s": m[i, 0], "u": m[i, 1], "su": m[i, 2]}) for m in flat]
               for i in idx]

        def combine(ms):
            return ms[0] & ms[1] & ms[2]

        t_py = _per_cell(combine, mfs)
    per_cell = t_np / (SIDE * SIDE)
    return {"dempster_combine_3x1e6_median_s": t_np,
            "dempster_combine_no_validation_median_s": t_fast,
            "dempster_s_per_cell": per_cell, "pyds_s_per_cell": t_py,
            "ratio_vs_pyds": t_py / per_cell, "oracle_cells": n_oracle,
            "target_ratio": 100.0}


def _landsafe_features(rng, shape):
    return {
        "craters": (rng.random(shape) < 0.02).astype(float),
        "rock_height": np.where(rng.random(shape) < 0.9, 0.0, rng.gamma(2.0, 0.2, shape)),
        "texture_gradient": rng.gamma(2.0, 0.05, shape),
        "texture_spread": rng.gamma(2.0, 0.04, shape),
        "shadow_fraction": rng.beta(0.3, 8.0, shape),
        "lidar_fp_slope": rng.gamma(2.0, 0.04, shape),
        "lidar_fp_roughness": rng.gamma(1.5, 0.08, shape),
    }


def bench_landsafe_frame(side: int = 128) -> dict:
    """One tier-3 frame of the ``landsafe`` set: veto engines, Bayes, ceiling, every fusion.

    ``side`` x ``side`` cells (the recipes' tier-3 grids are 32-128 cells a side),
    one core. Issue 11's budget is features + engines + fusion <= 100 ms per
    frame; the features are timed by :mod:`landsafe.fusion.features_bench`.
    """
    from landsafe.fusion.bayes import BayesEngine, TieredBayes
    from landsafe.fusion.ceiling import CeilingEngine
    from landsafe.fusion.decision import LearnedFusion
    from landsafe.fusion.evidential import EvidentialEngine
    from landsafe.fusion.fuzzy import FuzzyEngine
    from landsafe.fusion.names import ENGINES
    from landsafe.fusion.pipeline import OnboardPipeline

    rng = np.random.default_rng(SEED + 3)
    shape = (side, side)
    feat = _landsafe_features(rng, shape)
    ctx = {"tier": 3, "lander": LANDER, "meta": {"tier": 3, "altitude": 400.0},
           "aux": {"spacing_camera": rng.uniform(0.1, 0.2, shape),
                   "spacing_lidar": rng.uniform(0.3, 0.8, shape),
                   "spacing_radar": np.full(shape, 17.0)}}
    train = _landsafe_features(rng, (50_000,))
    y = ((train["rock_height"] < 0.5) & (train["lidar_fp_slope"] < 0.26)
         & (train["lidar_fp_roughness"] < 0.45) & (train["craters"] == 0)).astype(int)
    with threadpool_limits(1):
        fuzzy = FuzzyEngine(feature_set="landsafe")
        pipe = OnboardPipeline(
            fuzzy=fuzzy, evidential=EvidentialEngine(fuzzy=fuzzy),
            bayes=TieredBayes({3: BayesEngine(3, feature_set="landsafe").fit(train, y)}),
            ceiling=CeilingEngine("landsafe").fit(3, train, y))
        observed = np.ones(shape, bool)
        sub = {k: v[:5000] for k, v in train.items()}
        single = {"fuzzy": fuzzy.assess(sub, ctx | {"aux": {}}),
                  "bayes": pipe.bayes.model(3).predict_safety(sub),
                  "evidential": pipe.evidential.assess(sub, ctx | {"aux": {}})}
        pipe.learned[3] = LearnedFusion(engines=ENGINES).fit(single, y[:5000])
        timings: dict = {}
        total = median_time(lambda: pipe.assess(feat, ctx, observed, timings=timings),
                            repeat=7)["median_s"]
    out = {"cells": side * side, "engines_fusion_ceiling_median_s": total,
           **{f"last_{k}_s": v for k, v in timings.items()}}
    out["engines_fusion_s"] = total - timings.get("ceiling", 0.0)
    out["target_features_engines_fusion_s"] = 0.1
    out["load_avg_1min"] = os.getloadavg()[0]
    return out


def bench_landsafe_frame_end_to_end() -> dict:
    """Issue 11's budget on one core: features + engines + fusion of one tier-3 frame.

    The numpy-made tier-3 frame of :mod:`landsafe.fusion.features_bench` through
    ``OnboardPipeline.default(feature_set="landsafe")`` (a Bayes fitted on
    synthetic landsafe features; no ceiling, which is a yardstick, not onboard).
    Needs the landsafe features (``extract_features(..., feature_set=...)``).
    """
    from landsafe.fusion.bayes import BayesEngine, TieredBayes
    from landsafe.fusion.features_bench import synthetic_tier3_frame
    from landsafe.fusion.pipeline import OnboardPipeline

    rng = np.random.default_rng(SEED + 4)
    train = _landsafe_features(rng, (20_000,))
    y = ((train["rock_height"] < 0.5) & (train["lidar_fp_slope"] < 0.26)).astype(int)
    pipe = OnboardPipeline.default(feature_set="landsafe", bayes=TieredBayes(
        {3: BayesEngine(3, feature_set="landsafe").fit(train, y)}))
    obs, meta, grid = synthetic_tier3_frame()
    runs = []
    with threadpool_limits(1):
        for _ in range(5):
            runs.append(pipe.run(obs, meta, grid).timings)
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    onboard = med["total"] - med.get("ceiling", 0.0)
    return {"cells": int(np.prod(grid.shape)), **{f"{k}_median_s": v for k, v in med.items()},
            "features_engines_fusion_s": onboard, "target_s": 0.1,
            "load_avg_1min": os.getloadavg()[0]}


BENCHMARKS = {
    "engines_1000x1000": bench_engines,
    "landsafe_tier3_frame": bench_landsafe_frame,
    "landsafe_frame_end_to_end": bench_landsafe_frame_end_to_end,
    "fuzzy_vs_skfuzzy": bench_fuzzy_vs_oracles,
    "dempster_vs_pyds": bench_dempster_vs_pyds,
}
