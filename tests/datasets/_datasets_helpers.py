"""Helpers of the dataset tests: a cheap synthetic renderer and tiny recipes.

:class:`FakeRenderer` produces sensor-like arrays from the sample's seeds
(no Mitsuba), in the same on-disk schema as the real renderer (it goes
through :func:`landsafe.datasets.renderer.assemble_sample`), so the build
machinery (pool, Dask, resume, checksums) can be tested in seconds. Its
output depends only on the task's seeds, like a real renderer's must.
``LANDSAFE_FAKE_DELAY_S`` makes each sample take that long (kill tests);
``LANDSAFE_FAKE_FAIL`` lists sample ids that raise; ``LANDSAFE_FAKE_INTERRUPT``
names one that raises KeyboardInterrupt (Ctrl-C).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from landsafe.datasets.renderer import assemble_sample, sample_identity
from landsafe.datasets.sampling import draw_sun, draw_terrain_spec
from landsafe.terrain.tables import tier_of_altitude

FAKE = "_datasets_helpers:FakeRenderer"
TESTS = str(Path(__file__).resolve().parent)

TINY_FAKE = """
name = "tiny-fake"
seed = 7
[splits]
train = 2
val = 1
test = 1
[descent]
per_terrain = 1
altitudes_m = [9000.0, 2500.0, 400.0]
[grid]
cells = 8
"""


def write_recipe(tmp_path, text=TINY_FAKE, name="tiny.toml") -> Path:
    p = Path(tmp_path) / name
    p.write_text(text)
    return p


class FakeRenderer:
    """Seeded synthetic 'sensor' arrays; shapes: camera 16², lidar 8², radar 4²."""

    def __init__(self, recipe):
        self.recipe = recipe

    def render(self, task):
        delay = float(os.environ.get("LANDSAFE_FAKE_DELAY_S", "0") or 0)
        if delay:
            time.sleep(delay)
        if task.sample_id in os.environ.get("LANDSAFE_FAKE_FAIL", "").split(","):
            raise RuntimeError("synthetic failure")
        if task.sample_id == os.environ.get("LANDSAFE_FAKE_INTERRUPT"):
            raise KeyboardInterrupt  # as if the user pressed Ctrl-C while this one rendered
        seeds = task.seeds()
        rng = np.random.default_rng(seeds["frame"]["seed"])
        tier = tier_of_altitude(task.altitude_m)
        active = ["radar", "camera", "lidar"][:tier]
        cam = rng.random((16, 16), dtype=np.float32)
        cam[0, :3] = np.nan  # a few invalid pixels
        if "camera" not in active:
            cam[:] = np.nan
        lidar = (task.altitude_m + rng.normal(0, 1, (8, 8))).astype(np.float32)
        lidar[rng.random((8, 8)) < 0.1] = np.nan
        if "lidar" not in active:
            lidar[:] = np.nan
        radar = (task.altitude_m + rng.normal(0, 5, (4, 4))).astype(np.float32)
        counts = np.nan_to_num(cam * 4000).astype(np.uint16)
        xyz = rng.normal(0, 100, (16, 16, 3)).astype(np.float32)
        xyz[np.isnan(cam)] = np.nan
        el, az = draw_sun(self.recipe, task)
        cells = self.recipe.grid.cells
        obs = SimpleNamespace(
            camera=cam, camera_counts=counts, lidar_range=lidar,
            lidar_intensity=np.where(np.isnan(lidar), np.nan, 0.3).astype(np.float32),
            radar_range=radar,
            meta={"index": task.frame, "time": 10.0 * task.frame, "altitude": task.altitude_m,
                  "tier": tier, "active": active, "nav_pose": np.eye(4).tolist(),
                  "angular_rate": [0.0, 0.0, 0.0],
                  "sun": {"elevation_deg": el, "azimuth_deg": az},
                  "sensors": {"camera": {"shape": [16, 16], "fov_deg": 10.0},
                              "lidar": {"shape": [8, 8], "fov_deg": 66.0},
                              "radar": {"shape": [4, 4], "fov_deg": 24.0}}},
            radar_waveform=rng.random((4, 4, 32), dtype=np.float32),
            radar_window_start=(radar - 3.0).astype(np.float32),
            truth={"pose": np.eye(4), "altitude": task.altitude_m, "camera_points": xyz,
                   "camera_true_range": np.linalg.norm(xyz, axis=-1),
                   "hazards": {"camera": {"rock": rng.random((16, 16)) < 0.2}},
                   "render": {"seeds": {"radar": [1, 2]}, "noise": True}},
        )
        slope = rng.random((cells, cells)) < 0.2
        rock = rng.random((cells, cells)) < 0.1
        labels = {"safe": ~(slope | rock), "slope": slope, "rock": rock,
                  "crater": np.zeros((cells, cells), bool),
                  "roughness": np.zeros((cells, cells), bool)}
        grid = {"x0": -64.0, "y0": -64.0, "cell": 16.0, "nx": cells, "ny": cells}
        return assemble_sample(
            sample_identity(task, self.recipe), observation=obs, labels=labels, grid=grid,
            extra_meta={"terrain_spec": draw_terrain_spec(self.recipe, task)},
            catalogue={"craters": [], "rocks": [[1.0, 2.0, 0.5, 0.3]],
                       "terrain_seed": seeds["terrain"]["seed"]})


def tiny_model(path):
    """A model file of the default feature set: untrained fuzzy and evidential engines, a
    Bayes engine per tier fitted on random features (enough for assess to run)."""
    import json

    from _engines_helpers import random_landsafe_features

    from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine
    from landsafe.fusion.bayes import TieredBayes
    from landsafe.fusion.model import MODEL_SCHEMA, MODEL_VERSION

    rng = np.random.default_rng(0)
    fz = FuzzyEngine(feature_set="landsafe")
    ev = EvidentialEngine(fuzzy=fz)
    bayes = {}
    for tier in (1, 2, 3):
        f = random_landsafe_features(rng, (400,), tier=tier)
        bayes[tier] = BayesEngine(tier, feature_set="landsafe").fit(f, rng.random(400) < 0.5)
    part = {"fuzzy": fz.to_dict(), "bayes": TieredBayes(bayes).to_dict(),
            "evidential": {"form": ev.form, "score": ev.score, "reliability": ev.reliability,
                           "use_certainty": True},
            "weights": None, "learned": {}, "ceiling": None, "calibrators": {},
            "operating_points": {}}
    path.write_text(json.dumps({"schema": MODEL_SCHEMA, "schema_version": MODEL_VERSION,
                                "default_feature_set": "landsafe",
                                "feature_sets": {"landsafe": part}}))
    return path
