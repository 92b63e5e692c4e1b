"""The per-sample render function: terrain + descent + sensors -> :class:`SampleData`.

:class:`MitsubaRenderer` is the default renderer of a build
(:data:`DEFAULT_RENDERER`). A worker process builds one and keeps it for
many samples: Mitsuba is imported (and its JIT warmed) once, and the terrain
of the last descent is kept, so the frames of one shard share it.

A renderer is any class ``Renderer(recipe)`` with ``render(task) ->
SampleData``; :func:`assemble_sample` turns an observation and its labels
into one in the on-disk schema (:mod:`landsafe.datasets.layers`), so other
renderers (tests use a cheap synthetic one) write exactly the same layout.
:func:`render_sample` is the one way a frame becomes a sample (render, safety
grid, both label sets, metadata, :func:`assemble_sample`): the dataset renderer
and ``landsafe render frame`` both call it; only the identity differs
(:func:`sample_identity` for a dataset's task).
The recipe's random draws (terrain spec, sun, target) are in
:mod:`landsafe.datasets.sampling`.
"""

from __future__ import annotations

import copy
import os

import numpy as np

from landsafe.datasets.conventions import CONVENTIONS, SCHEMA_VERSION
from landsafe.datasets.layers import (
    image_files,
    label_layers,
    layer_schema,
    observation_layers,
    sensor_intrinsics,
    truth_layers,
    with_z_depth,
)
from landsafe.datasets.plan import SampleTask
from landsafe.datasets.recipe import (
    Recipe,
    descent_params,
    lander_spec,
    recipe_meta,
    sensor_rig,
)
from landsafe.datasets.sampling import draw_sun, draw_target, recipe_terrain
from landsafe.datasets.writer import SampleData, dumps_json
from landsafe.render import Sun, frame_grid
from landsafe.render._mitsuba import mitsuba
from landsafe.render.descent import Descent
from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
from landsafe.render.render import render_frame
from landsafe.terrain import ground_truth
from landsafe.terrain.config import to_mapping
from landsafe.terrain.truth import pose_mapping, sensor_views

__all__ = [
    "DEFAULT_RENDERER",
    "MitsubaRenderer",
    "assemble_sample",
    "frame_labels",
    "label_summary",
    "render_sample",
    "sample_identity",
]

#: The per-sample render function used unless told otherwise: ``module:attribute``
#: naming a class ``(recipe) -> obj`` with ``obj.render(task) -> SampleData``.
DEFAULT_RENDERER = "landsafe.datasets.renderer:MitsubaRenderer"


# -- observation -> sample --------------------------------------------------------

def label_summary(labels) -> dict:
    """Cell counts and fractions of a label set (manifest / card).

    ``<mask>_fraction``: share of cells where a bool mask is True (``safe_fraction``:
    cells with no unsafe position); ``unsafe_area``: mean unsafe fraction of the cells.
    """
    layers = label_layers(labels)["labels"]
    safe = layers.get("labels.safe")
    n = int(safe.size) if safe is not None else 0
    out = {"n_cells": n}
    for c, a in layers.items():
        if a.dtype == bool:
            out[f"{c.split('.', 1)[1]}_fraction"] = round(float(a.mean()), 6) if n else 0.0
    area = layers.get("labels.unsafe_fraction")
    if area is not None and n:
        out["unsafe_area"] = round(float(np.mean(area)), 6)
    return out


def sample_identity(task: SampleTask, recipe: Recipe) -> dict:
    """The identity of a dataset sample in its ``meta.json``: ids, recipe, seeds, plan.

    Keys ``sample``, ``split``, ``terrain``, ``descent``, ``frame``, ``recipe``,
    ``recipe_hash``, ``seeds``, ``tier`` (planned; the rendered frame's wins) and
    ``altitude_m`` (planned, m).
    """
    return {"sample": task.sample_id, "split": task.split, "terrain": task.terrain_id,
            "descent": task.descent, "frame": task.frame, "recipe": recipe.name,
            "recipe_hash": recipe.hash, "seeds": task.seeds(), "tier": task.tier,
            "altitude_m": task.altitude_m}


def assemble_sample(identity: dict, *, observation, labels, grid: dict,
                    extra_meta: dict, truth_meta: dict | None = None,
                    catalogue: dict | None = None, labels_terrain=None,
                    files: dict[str, bytes] | None = None, z_depth: bool = False) -> SampleData:
    """One sample in the on-disk schema.

    ``meta.json`` states its schema and conventions: ``schema_version``
    (:data:`~landsafe.datasets.conventions.SCHEMA_VERSION`), ``conventions``
    (frames, pose, pixel centre, ``K``, units), ``intrinsics`` (each sensor's
    3x3 ``K`` from its shape and field of view), ``poses`` (which keys hold the
    4x4 world-from-sensor poses) and ``images`` (the 16-bit ``camera.png``).

    Parameters
    ----------
    identity : dict
        What names the sample (:func:`sample_identity` for a dataset's task):
        ``sample``, ``split``, ``terrain``, ``tier`` (used when the observation's
        meta has none) and any further JSON-able keys, copied into ``meta.json``.
    observation : object
        ``camera``, ``camera_counts``, ``lidar_range``, ``lidar_intensity``,
        ``radar_range`` arrays, ``meta`` (onboard dict) and ``truth`` (nested
        mapping of truth arrays and values).
    labels : object or dict
        Cell-level ground truth (``safe``, ``slope``, ``rock``, ``crater``,
        ``roughness`` bool, fractions...; :class:`~landsafe.terrain.GroundTruth`),
        ``(ny, nx)``: the pose-consistent labels (``labels.exr``).
    labels_terrain : object or dict, optional
        The terrain-fixed labels of the same grid (``labels_terrain.exr``).
    grid : dict
        ``SafetyGrid.to_dict()`` of the labels.
    extra_meta : dict
        Further JSON-able metadata (rig, lander, sun, terrain spec, descent).
    truth_meta : dict, optional
        Further true values stored under ``meta["truth"]`` (e.g. the true frame state).
    catalogue : dict or bytes, optional
        The terrain's hazard catalogue (or its JSON), written once per terrain.
    files : dict, optional
        Further files of the folder (name to bytes: previews), in ``SHA256SUMS``.
    z_depth : bool
        Also store ``depth`` (z along the boresight, m) beside ``true_range`` in
        each ``truth_<sensor>.exr`` (:func:`~landsafe.datasets.layers.with_z_depth`).
    """
    layers = observation_layers(observation)
    truth = getattr(observation, "truth", {}) or {}
    if z_depth:
        truth = with_z_depth(dict(truth))
    t_layers, t_sources, t_meta = truth_layers(truth)
    layers.update(t_layers)
    layers.update(label_layers(labels))
    if labels_terrain is not None:
        layers.update(label_layers(labels_terrain, "labels_terrain"))
    onboard = dict(observation.meta)
    true_meta = {**t_meta, **(truth_meta or {})}
    poses = {}
    if "nav_pose" in onboard:
        poses["onboard.nav_pose"] = ("navigation estimate of the 4x4 world-from-sensor pose "
                                     "(onboard; the sensors are co-located and share it)")
    if "pose" in true_meta:
        poses["truth.pose"] = "true 4x4 world-from-sensor pose (rendered with; truth)"
    meta = {
        **identity,
        "schema_version": SCHEMA_VERSION,
        "conventions": copy.deepcopy(CONVENTIONS),
        "intrinsics": sensor_intrinsics(onboard.get("sensors", {})),
        "poses": poses,
        "tier": int(onboard.get("tier", identity["tier"])),
        "active": list(onboard.get("active", [])),
        "time_s": onboard.get("time"),
        "onboard": onboard,
        "truth": true_meta,
        "grid": grid,
        "layers": layer_schema(layers, t_sources),
        "summary": label_summary(labels),
        **extra_meta,
    }
    images = image_files(layers, meta)
    if images:
        meta["images"] = images
    terrain_files = {}
    if isinstance(catalogue, bytes):
        terrain_files["catalogue.json"] = catalogue
    elif catalogue is not None:
        terrain_files["catalogue.json"] = dumps_json(catalogue, indent=None).encode("utf-8")
    return SampleData(layers=layers, meta=meta, terrain_files=terrain_files,
                      summary=meta["summary"], files=dict(files or {}))


def render_sample(identity: dict, terrain, frame, *, rig, sun, lander, cells: int, seed,
                  descent=None, noise: bool = True,
                  vertex_budget: int = DEFAULT_VERTEX_BUDGET, catalogue: dict | None = None,
                  extra_meta: dict | None = None, previews=None, z_depth: bool = False):
    """Render one frame and assemble it as a sample: the one path from a frame to its files.

    Parameters
    ----------
    identity : dict
        See :func:`assemble_sample`.
    terrain : object with ``height(x, y)`` (``spec``, ``catalogue`` when it has them)
    frame : Frame
        Of a :class:`~landsafe.render.Descent` or :meth:`Frame.from_pose`.
    rig : SensorRig
    sun : Sun
    lander : LanderSpec
        The lander the labels are made for.
    cells : int
        Safety-grid cells per side (:func:`~landsafe.render.frame_grid`).
    seed : int or SeedSequence
        Root of the sensor noise streams.
    descent : Descent, optional
        Recorded as ``descent_spec`` (its :meth:`~landsafe.render.Descent.to_dict`).
    noise : bool
        False = noise-free sensors.
    vertex_budget : int
        Meshing budget of the frame.
    catalogue : dict, optional
        The terrain's hazard catalogue, for the per-terrain files.
    extra_meta : dict, optional
        Further metadata (e.g. the planetary body).
    previews : callable, optional
        ``previews(observation) -> {name: bytes}``: further files of the folder.
    z_depth : bool
        Also store the z-depth of each sensor's true hits (see :func:`assemble_sample`).

    Returns
    -------
    (Observation, SampleData)
    """
    obs = render_frame(terrain, frame, rig, sun, seed=seed, noise=noise,
                       vertex_budget=vertex_budget)
    grid = frame_grid(obs.meta, cells=cells)
    labels, labels_terrain = frame_labels(terrain, grid, lander, obs.meta,
                                          frame.pose, frame.altitude)
    extra = {
        "rig": rig.to_dict(),
        "lander": _plain_dict(lander),
        "sun": sun.to_dict(),
        "terrain_spec": terrain.spec.to_dict() if hasattr(terrain, "spec") else {},
        "terrain_model": terrain.to_dict() if hasattr(terrain, "to_dict") else {},
        **({"descent_spec": descent.to_dict()} if descent is not None else {}),
        "labels_params": getattr(labels, "params", {}),
        "labels_terrain_params": getattr(labels_terrain, "params", {}),
        **(extra_meta or {}),
    }
    data = assemble_sample(identity, observation=obs, labels=labels,
                           labels_terrain=labels_terrain, grid=grid.to_dict(),
                           extra_meta=extra, catalogue=catalogue, z_depth=z_depth,
                           files=previews(obs) if previews is not None else None)
    return obs, data


class MitsubaRenderer:
    """Render samples with :func:`landsafe.render.render_frame` (Mitsuba 3, LLVM).

    Keeps the terrain of the last descent (a shard is one descent) and the
    descent itself, so consecutive frames reuse them.
    """

    def __init__(self, recipe: Recipe):
        mitsuba()
        threads = os.environ.get("LANDSAFE_RENDER_THREADS")
        if threads:
            import drjit as dr

            dr.set_thread_count(int(threads))
        self.recipe = recipe
        self.rig = sensor_rig(recipe)
        self.lander = lander_spec(recipe)
        self._terrain_key = None
        self._terrain = None
        self._descent_key = None
        self._descent = None
        self._catalogue_done: set[int] = set()

    def terrain(self, task: SampleTask):
        if self._terrain_key != task.terrain:
            self._terrain = recipe_terrain(self.recipe, task)
            self._terrain_key = task.terrain
        return self._terrain

    def descent(self, task: SampleTask, terrain):
        key = (task.terrain, task.descent)
        if self._descent_key != key:
            target = draw_target(self.recipe, task)
            ground_z = float(np.asarray(terrain.height(np.array(target[0]),
                                                       np.array(target[1]))))
            self._descent = Descent(descent_params(self.recipe), target=target,
                                    ground_z=ground_z, rig=self.rig,
                                    seed=task.stream("trajectory").sequence)
            self._descent_key = key
        return self._descent

    def render(self, task: SampleTask) -> SampleData:
        terrain = self.terrain(task)
        descent = self.descent(task, terrain)
        frame = descent.frames[task.frame]
        sun = Sun(*draw_sun(self.recipe, task))
        # The catalogue (10^5 rocks: megabytes of JSON) goes with the first sample of a
        # terrain this renderer makes; the writer keeps one copy per terrain.
        catalogue = None
        if hasattr(terrain, "catalogue") and task.terrain not in self._catalogue_done:
            catalogue = terrain.catalogue.to_dict()
            self._catalogue_done.add(task.terrain)
        _, data = render_sample(sample_identity(task, self.recipe), terrain, frame,
                                rig=self.rig, sun=sun, lander=self.lander,
                                cells=self.recipe.grid.cells,
                                seed=task.stream("frame").sequence, descent=descent,
                                catalogue=catalogue, extra_meta=recipe_meta(self.recipe),
                                z_depth=self.recipe.output.z_depth)
        return data


def frame_labels(terrain, grid, lander, meta: dict, true_pose, true_altitude_m: float):
    """Pose-consistent and terrain-fixed labels of a frame's grid (``(labels, labels_terrain)``).

    ``meta`` is the frame's onboard meta (nav pose, nav altitude, active sensors,
    sensor meta); ``true_pose`` and ``true_altitude_m`` (m) are the truth. The
    assessable masks use the active sensors' true views.
    """
    views = sensor_views(true_pose, true_altitude_m, meta.get("active", []), meta["sensors"])
    surface = getattr(terrain, "ground_height", None) or terrain.height
    observe = pose_mapping(meta["nav_pose"], true_pose, meta["altitude"], surface)
    return (ground_truth(terrain, grid, lander, observe=observe, views=views),
            ground_truth(terrain, grid, lander, views=views))


def _plain_dict(obj) -> dict:
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    return to_mapping(obj)
