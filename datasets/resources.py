"""Memory and disk of a build, a frame, estimated from the recipe before any work.

A sample's peak memory is a calibrated sum over what its render allocates,
from the rig, the frame's active sensors, the safety grid, the mesh vertex
budget and the terrain's rocks (:func:`sample_terms`); its disk is the bytes of
the files it writes, from the layer shapes and the file formats
(:func:`sample_disk`). :func:`estimate_recipe` adds them up over the plan,
whose sample count is arithmetic (:func:`planned_count`: terrains x descents x
frames, nothing materialised), and :func:`check_build` compares the result with
the machine (:mod:`landsafe.terrain.resources`) before ``dataset build`` (and
``land RECIPE``) plans anything. A plan of more than :data:`MAX_PLANNED_SAMPLES`
samples is refused whatever the machine.

The memory model (peak RSS of one render process, bytes)
--------------------------------------------------------
Calibrated on the 2-core reference machine (mitsuba 3.9.1, LLVM) by rendering
one frame of a small rig (64^2 camera, 32^2 lidar, 10^2 radar beams) in a fresh
process and varying one size at a time (camera 64^2-2048^2, spp 1-64, lidar
512^2, radar 100^2 beams with 8-64 sub-rays and 64-1024 bins, vertex budgets
1e5-1e6, 256^2 cells, 200 000 rocks): over those 14 frames the model is 1.0-1.2
times the measured peak (``landsafe bench --only datasets``: ``resource_estimate``
re-measures the tiny recipe's frames). The coefficients:

====================================  =====================  ====================
term                                  per                    bytes (measured)
====================================  =====================  ====================
process (Python, numpy, Mitsuba, JIT)  render process         184 MiB
mesh                                  vertex of the budget   270
camera (active)                       pixel                  240 (217-240; spp
                                                             adds nothing to 16
                                                             Msamples)
lidar (active)                        pixel                  260
radar sub-ray                         beam x sub-ray         180 + 34 per pulse tap
radar waveform                        beam x bin             34
an idle sensor's NaN image            pixel                  6
labels (both sets)                    safety cell            6400
rocks of the terrain                  expected rock          2200
====================================  =====================  ====================

The mesh term takes the whole vertex budget (1 000 000 by default), an upper
bound: small sensors mesh fewer vertices (the tiny recipe's 64^2 camera: 124 000),
so the estimate of such a rig is about twice its measured peak; for the default
1024^2 rig it is within 20 %. The build driver adds 128 MiB plus 2 KiB per
planned sample (its task, result and manifest line).

Disk
----
Each sample folder holds one EXR per layer group (ZIP-compressed; the estimate
counts the uncompressed channels: FLOAT 4 bytes, masks HALF 2 bytes, counts
FLOAT 4 bytes, plus a 4 KiB header each), ``camera.png`` (2 bytes a pixel where
the camera is active), ``meta.json`` (40 KiB) and ``SHA256SUMS``; the dataset
adds a catalogue per terrain, ``manifest.jsonl`` (1 KiB a sample) and its card.
Compression makes the real folders smaller: 0.5-0.8 of the estimate for the
tiny recipe (NaN-filled idle sensors compress to almost nothing).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np

from landsafe.datasets.recipe import (
    SPLITS,
    Recipe,
    flatten_vary,
    is_uniform_range,
    sensor_rig,
    terrain_spec_with,
)
from landsafe.render.footprint import DEFAULT_VERTEX_BUDGET
from landsafe.render.radar import beam_pattern
from landsafe.terrain import resources as machine
from landsafe.terrain.rocks import rock_number_density

__all__ = [
    "MAX_PLANNED_SAMPLES",
    "COEFFICIENTS",
    "planned_count",
    "sample_layers",
    "layer_bytes",
    "sample_terms",
    "sample_memory",
    "sample_disk",
    "FrameEstimate",
    "BuildEstimate",
    "frame_estimate",
    "estimate_recipe",
    "check_build",
    "plan_line",
    "render_processes",
]

#: More samples than this in one dataset is refused whatever the machine (at 2 KiB of
#: driver memory and ~1 KiB of manifest each, and a stat per sample on every resume).
MAX_PLANNED_SAMPLES = 10_000_000

#: Calibrated bytes per unit of the memory model (module docstring).
COEFFICIENTS = {
    "process": 184 << 20,
    "vertex": 270,
    "camera_px": 240,
    "lidar_px": 260,
    "subray": 180,
    "subray_tap": 34,
    "beam_bin": 34,
    "idle_px": 6,
    "cell": 6400,
    "rock": 2200,
    "driver": 128 << 20,
    "driver_per_sample": 2048,
}
_EXR_HEADER = 4096
_META_JSON = 40 << 10
_MANIFEST_LINE = 1024
_CARD = 64 << 10
#: File bytes per stored element by in-memory dtype (EXR: masks HALF, integers FLOAT).
_DISK_ITEM = {"float32": 4, "bool": 2, "uint16": 4}
#: The float label layers of a label set (landsafe.terrain.truth.GroundTruth.arrays).
_LABEL_FLOATS = ("unsafe_fraction", "safe_fraction", "slope_fraction", "roughness_fraction",
                 "rock_fraction", "crater_fraction", "fraction_se", "slope_deg",
                 "roughness_m", "rock_height_m")
_LABEL_MASKS = ("safe", "slope", "rock", "crater", "roughness", "assessable",
                "assessable_slope", "assessable_roughness", "assessable_rock",
                "assessable_crater")


# -- the plan, arithmetically ------------------------------------------------------

def planned_count(recipe: Recipe) -> tuple[int, dict]:
    """(samples, how): the plan's size without planning it (terrains x descents x frames)."""
    from landsafe.datasets.plan import frame_schedule

    terrains = sum(getattr(recipe.splits, s) for s in SPLITS)
    frames = len(frame_schedule(recipe))
    n = terrains * recipe.descent.per_terrain * frames
    return n, {"terrains": terrains, "per_terrain": recipe.descent.per_terrain,
               "frames": frames}


# -- one sample --------------------------------------------------------------------

def _px(shape) -> int:
    return int(shape[0]) * int(shape[1])


def sample_layers(rig, active, *, cells: int, z_depth: bool = False) -> dict:
    """The arrays of one sample's ``SampleData.layers``, as the renderer makes them.

    Returns ``{stem: {channel: (shape, dtype, optional)}}``; ``optional`` marks a
    truth file's ``valid`` mask, present only where some ray of that sensor found
    no ground.
    """
    f32, b, u16 = "float32", "bool", "uint16"
    cam, li, ra = rig.camera.shape, rig.lidar.shape, rig.radar.shape
    out: dict[str, dict[str, tuple]] = {
        "camera": {"camera.Y": (cam, f32, False), "camera.valid": (cam, b, False)},
        "lidar": {"lidar.range": (li, f32, False), "lidar.valid": (li, b, False),
                  "lidar.intensity": (li, f32, False)},
        "radar": {"radar.range": (ra, f32, False), "radar.valid": (ra, b, False)},
    }
    if "camera" in active:
        out["camera"]["camera.counts"] = (cam, u16, False)
    if "radar" in active:
        out["radar"]["radar.window_start"] = (ra, f32, False)
        out["radar_waveform"] = {"radar.waveform": ((*ra, rig.radar.n_bins), f32, False)}
    for sensor, shape in (("camera", cam), ("lidar", li), ("radar", ra)):
        if sensor not in active:
            continue
        t = {"hazard.rock": (shape, b, False), "hazard.crater": (shape, b, False)}
        if sensor == "camera":
            t["radiance"] = (shape, f32, False)
        for c in ("X", "Y", "Z"):
            t[f"points.{c}"] = (shape, f32, False)
        t["true_range"] = (shape, f32, False)
        if sensor == "lidar":
            t["dropout"] = (shape, b, False)
        if z_depth:
            t["depth"] = (shape, f32, False)
        t["valid"] = (shape, b, True)
        out[f"truth_{sensor}"] = t
    grid = (int(cells), int(cells))
    for stem in ("labels", "labels_terrain"):
        out[stem] = {**{f"{stem}.{k}": (grid, b, False) for k in _LABEL_MASKS},
                     **{f"{stem}.{k}": (grid, f32, False) for k in _LABEL_FLOATS}}
    return out


def layer_bytes(layers: dict, *, optional: bool = True) -> int:
    """In-memory bytes of :func:`sample_layers` (``optional=False``: without the masks
    that only some frames have)."""
    return sum(math.prod(shape) * np.dtype(dt).itemsize
               for chans in layers.values() for shape, dt, opt in chans.values()
               if optional or not opt)


def _radar_rays(radar) -> tuple[int, int]:
    """(sub-rays per beam, pulse taps per sub-ray) of the radar's waveform render."""
    offsets, _ = beam_pattern(radar)
    half = int(math.ceil(4.5 * radar.pulse_sigma_m / radar.bin_m))
    return len(offsets), 2 * half + 2


def sample_terms(rig, active, *, cells: int, vertex_budget: int = DEFAULT_VERTEX_BUDGET,
                 rocks: float = 0.0) -> dict[str, tuple[int, str]]:
    """The memory model's terms of one sample: ``{term: (bytes, what sets it)}``."""
    k = COEFFICIENTS
    terms: dict[str, tuple[int, str]] = {
        "process": (k["process"], "the render process"),
        "mesh": (k["vertex"] * int(vertex_budget), f"vertex budget = {int(vertex_budget):,}"),
        "labels": (k["cell"] * int(cells) ** 2, f"grid.cells = {int(cells)}"),
    }
    idle = 0
    for name, coef in (("camera", "camera_px"), ("lidar", "lidar_px")):
        spec = getattr(rig, name)
        if name in active:
            terms[name] = (k[coef] * _px(spec.shape), f"{name}.shape = {list(spec.shape)}")
        else:
            idle += _px(spec.shape)
    if "radar" in active:
        ra = rig.radar
        m, taps = _radar_rays(ra)
        beams = _px(ra.shape)
        terms["radar"] = (beams * m * (k["subray"] + taps * k["subray_tap"])
                          + beams * ra.n_bins * k["beam_bin"],
                          f"radar.shape = {list(ra.shape)} ({m} sub-rays per beam, "
                          f"n_bins = {ra.n_bins})")
    else:
        idle += _px(rig.radar.shape)
    if idle:
        terms["idle sensors"] = (k["idle_px"] * idle, "idle sensors' NaN images")
    if rocks:
        terms["rocks"] = (int(k["rock"] * rocks), f"terrain rocks (~{rocks:,.0f} expected)")
    return terms


def sample_memory(terms: dict[str, tuple[int, str]]) -> int:
    return sum(v for v, _ in terms.values())


def _largest(terms: dict[str, tuple[int, str]]) -> str:
    name = max((t for t in terms if t != "process"), key=lambda t: terms[t][0])
    return terms[name][1]


def sample_disk(rig, active, *, cells: int, z_depth: bool = False) -> int:
    """Bytes of one sample folder (uncompressed EXR channels: an upper bound)."""
    layers = sample_layers(rig, active, cells=cells, z_depth=z_depth)
    n = _META_JSON + 1024  # meta.json, SHA256SUMS
    for chans in layers.values():
        n += _EXR_HEADER + sum(math.prod(shape) * _DISK_ITEM[dt]
                               for shape, dt, _ in chans.values())
    if "camera" in active:
        n += 2 * _px(rig.camera.shape) + 1024  # camera.png
    return n


# -- a frame, a build --------------------------------------------------------------

@dataclass
class FrameEstimate:
    """Memory and disk of one kind of frame (its active sensors)."""

    active: tuple[str, ...]
    memory: int
    disk: int
    largest: str
    terms: dict = field(default_factory=dict)


def frame_estimate(rig, active, *, cells: int, vertex_budget: int = DEFAULT_VERTEX_BUDGET,
                   rocks: float = 0.0, z_depth: bool = False) -> FrameEstimate:
    """:class:`FrameEstimate` of a frame of ``rig`` with sensors ``active``."""
    active = tuple(active)
    terms = sample_terms(rig, active, cells=cells, vertex_budget=vertex_budget, rocks=rocks)
    return FrameEstimate(active, sample_memory(terms),
                         sample_disk(rig, active, cells=cells, z_depth=z_depth),
                         _largest(terms), terms)


@dataclass
class BuildEstimate:
    """What a recipe's build needs (:func:`estimate_recipe`)."""

    samples: int
    how: dict
    frames: list[FrameEstimate]
    counts: list[int]
    catalogue_disk: int
    rocks: float = 0.0

    @property
    def largest(self) -> FrameEstimate:
        return max(self.frames, key=lambda f: f.memory)

    @property
    def memory_per_sample(self) -> int:
        return self.largest.memory

    @property
    def disk_per_sample(self) -> int:
        return max(f.disk for f in self.frames)

    @property
    def driver_memory(self) -> int:
        return COEFFICIENTS["driver"] + COEFFICIENTS["driver_per_sample"] * self.samples

    @property
    def disk(self) -> int:
        per_frame = sum(f.disk * n for f, n in zip(self.frames, self.counts, strict=True))
        return (per_frame + self.catalogue_disk + _MANIFEST_LINE * self.samples + _CARD)

    def to_dict(self) -> dict:
        return {"samples": self.samples, **self.how,
                "memory_per_sample_bytes": self.memory_per_sample,
                "largest_term": self.largest.largest,
                "driver_memory_bytes": self.driver_memory,
                "disk_per_sample_bytes": self.disk_per_sample, "disk_bytes": self.disk,
                "memory_per_sample": machine.format_bytes(self.memory_per_sample),
                "disk_per_sample": machine.format_bytes(self.disk_per_sample),
                "disk": machine.format_bytes(self.disk)}


def _spec_variants(recipe: Recipe) -> list[dict]:
    """The terrain specs at every draw's extremes (as :func:`check_recipe` checks them)."""
    variants: list[dict] = [{}]
    vary = flatten_vary(recipe.terrain.vary)
    for key, choice in vary.items():
        values = [choice[0], choice[-1]] if is_uniform_range(choice) else list(choice)
        variants += [{key: v} for v in values]
    ranges = {k: c for k, c in vary.items() if is_uniform_range(c)}
    if len(ranges) > 1:
        variants += [{k: c[0] for k, c in ranges.items()}, {k: c[1] for k, c in ranges.items()}]
    return [terrain_spec_with(recipe, v) for v in variants]


def _defaults(cls) -> dict:
    return {f.name: f.default for f in fields(cls) if f.default is not MISSING}


def _rocks_per_m2(k: float, d_min: float, d_max: float) -> float:
    """Expected rocks per m^2 in [d_min, d_max] (the Golombek-Rapp density integrated with
    numpy, within 1e-5 of :func:`landsafe.terrain.rocks.rocks_per_m2`, which needs scipy:
    ``dataset info`` estimates on the base install)."""
    d = np.geomspace(d_min, d_max, 2049)
    return float(np.trapezoid(rock_number_density(d, k), d))


def _expected_rocks(table) -> float:
    """:meth:`RockSpec.max_expected_rocks` of a ``rocks`` table (its defaults under it)."""
    from landsafe.terrain.spec import RockSpec

    r = {**_defaults(RockSpec), **(table if isinstance(table, dict) else {})}
    if not r["enabled"]:
        return 0.0
    d = (float(r["min_diameter_m"]), float(r["max_diameter_m"]))
    main = (float(r["count"]) if r.get("count") is not None
            else _rocks_per_m2(float(r["abundance"]), *d) * float(r["field_size_m"]) ** 2)
    drawn = (int(r["field_count"]) * float(r["field_size_max_m"]) ** 2
             * _rocks_per_m2(float(r["field_abundance_max"]), *d)) if r["field_count"] else 0.0
    return main + drawn


def _terrain_extremes(recipe: Recipe) -> tuple[float, int]:
    """(most rocks, most craters) any terrain of the recipe is expected to hold (the spec
    at every draw's extremes; a DEM's craters, a density, are not counted)."""
    from landsafe.terrain.spec import CraterSpec

    rocks, craters = 0.0, 0
    for spec in _spec_variants(recipe):
        try:
            rocks = max(rocks, _expected_rocks(spec.get("rocks")))
            if not recipe.terrain.dem:
                table = spec.get("craters") if isinstance(spec.get("craters"), dict) else {}
                craters = max(craters, int({**_defaults(CraterSpec), **table}["count"]))
        except (TypeError, ValueError):  # a value the recipe's own checks refuse
            continue
    return rocks, craters


def estimate_recipe(recipe: Recipe, *, vertex_budget: int = DEFAULT_VERTEX_BUDGET
                    ) -> BuildEstimate:
    """What building ``recipe`` needs, from the recipe alone (nothing planned or rendered)."""
    from landsafe.datasets.plan import frame_schedule

    samples, how = planned_count(recipe)
    rig = sensor_rig(recipe)
    rocks, craters = _terrain_extremes(recipe)
    per_descent = Counter(tuple(rig.active(alt)) for alt, _ in frame_schedule(recipe))
    descents = how["terrains"] * how["per_terrain"]
    frames, counts = [], []
    for active, n in sorted(per_descent.items()):
        frames.append(frame_estimate(rig, active, cells=recipe.grid.cells,
                                     vertex_budget=vertex_budget, rocks=rocks,
                                     z_depth=recipe.output.z_depth))
        counts.append(n * descents)
    catalogue = how["terrains"] * (int(80 * rocks) + 200 * craters + 8192)
    return BuildEstimate(samples, how, frames, counts, catalogue, rocks)


def _too_many(recipe: Recipe, samples: int, how: dict) -> None:
    if samples > MAX_PLANNED_SAMPLES:
        raise machine.ResourceError(
            f"recipe {recipe.name}: splits ({how['terrains']:,} terrains) x "
            f"descent.per_terrain ({how['per_terrain']:,}) x {how['frames']:,} frame(s) = "
            f"{samples:,} samples: expected at most {MAX_PLANNED_SAMPLES:,} in one dataset "
            "(split it into several)")


def check_build(recipe: Recipe, out, *, workers: int, scheduler=None, shard_size: int = 8,
                ignore: bool = False, modelled: bool = True) -> BuildEstimate:
    """Refuse a build of ``recipe`` into ``out`` the machine cannot hold; its estimate.

    The plan's size is checked first and always (:data:`MAX_PLANNED_SAMPLES`); then,
    unless ``ignore``, the memory of ``workers`` render processes (1 inline; none on
    this machine with a Dask ``scheduler``) and the driver's plan against the
    available memory, and the disk of the samples not yet in ``out`` against the free
    disk there. ``modelled=False`` (a renderer other than Mitsuba's, whose memory and
    files the model does not describe) checks the plan's size only.
    """
    samples, how = planned_count(recipe)
    _too_many(recipe, samples, how)
    est = estimate_recipe(recipe)
    if ignore or not modelled:
        return est
    processes = render_processes(how, workers=workers, shard_size=shard_size)
    present = len(list((Path(out) / "samples").glob("*/*/SHA256SUMS"))) if Path(out).is_dir() \
        else 0
    left = max(0, samples - present)
    disk = int(est.disk * left / samples) if samples else 0
    local = scheduler is None
    # inline, the driver renders: its plan comes on top of one render process
    extra = est.driver_memory - (COEFFICIENTS["driver"] if workers <= 0 else 0)
    need = machine.Need(what=f"recipe {recipe.name} ({est.largest.largest})",
                        memory=est.memory_per_sample, processes=processes,
                        extra_memory=extra, disk=disk, out=out,
                        workers="worker(s)" if workers > 0 else "process")
    machine.check(need, memory=local)
    return est


def render_processes(how: dict, *, workers: int, shard_size: int = 8) -> int:
    """Local render processes of a build: 1 inline, else ``workers`` but no more than shards."""
    if workers <= 0:
        return 1
    shards = how["terrains"] * how["per_terrain"] * math.ceil(how["frames"] / max(1, shard_size))
    return max(1, min(workers, shards))


def plan_line(est: BuildEstimate, *, workers: int, scheduler=None, shard_size: int = 8) -> str:
    """The build's plan and estimate in one line."""
    how = est.how
    n = render_processes(how, workers=workers, shard_size=shard_size)
    where = ("on Dask" if scheduler is not None else
             f"x {n} worker(s)" if workers > 0 else "inline")
    avail = machine.available_memory()
    mem = f"~{machine.format_bytes(est.memory_per_sample)} per sample {where}"
    if avail is not None and scheduler is None:
        mem += f" ({machine.format_bytes(avail)} available)"
    return (f"plan: {est.samples:,} samples ({how['terrains']:,} terrains x "
            f"{how['per_terrain']:,} descent(s) x {how['frames']:,} frame(s)); memory {mem}; "
            f"disk ~{machine.format_bytes(est.disk_per_sample)} per sample, "
            f"~{machine.format_bytes(est.disk)} in all")
