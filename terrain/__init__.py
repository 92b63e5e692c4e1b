"""landsafe.terrain: the ground floor and the project's kernel, and the terrains themselves.

Every other stage stands on this package and it imports none of them. Besides
seeded procedural terrains, hazard catalogues, DEMs and ground truth, it holds
what all stages share: file I/O (:mod:`~landsafe.terrain.fileio`, atomic
writes and JSON), timing (:mod:`~landsafe.terrain.timing`), frames and the
pinhole camera model (:mod:`~landsafe.terrain.frames`), the lander
(:mod:`~landsafe.terrain.lander`) and the safety grid
(:mod:`~landsafe.terrain.grid`), the paper's sensor and tier tables
(:mod:`~landsafe.terrain.tables`), errors and config validation
(:mod:`~landsafe.terrain.config`). The folder keeps the name ``terrain``
because the repository's top level is fixed and terrain is the floor that
every stage already imports.

>>> from landsafe.terrain import Terrain, TerrainSpec
>>> t = Terrain(TerrainSpec(), seed=1)
>>> z = t.height(x, y)            # any shape, metres, terrain frame (x east, y north)
>>> t.catalogue.rocks[0].height   # metres above the local ground

The names are imported on first use (:mod:`~landsafe.terrain.lazy`), so importing
one module of the kernel (``landsafe.terrain.config``) does not import them all.
"""

from landsafe.terrain.lazy import lazy_namespace

_EXPORTS = {
    "AnalyticTerrain": "landsafe.terrain.analytic",
    "flat": "landsafe.terrain.analytic",
    "tilted": "landsafe.terrain.analytic",
    "Catalogue": "landsafe.terrain.catalogue",
    "Crater": "landsafe.terrain.catalogue",
    "Hill": "landsafe.terrain.catalogue",
    "Ridge": "landsafe.terrain.catalogue",
    "Rock": "landsafe.terrain.catalogue",
    "DEMTerrain": "landsafe.terrain.dem",
    "dem_window": "landsafe.terrain.dem",
    "load_dem": "landsafe.terrain.dem",
    "save_dem": "landsafe.terrain.dem",
    "DEMCraterSpec": "landsafe.terrain.dem_detail",
    "DEMDetailSpec": "landsafe.terrain.dem_detail",
    "DEMNoiseSpec": "landsafe.terrain.dem_detail",
    "SafetyGrid": "landsafe.terrain.grid",
    "frame_grid": "landsafe.terrain.grid",
    "LanderSpec": "landsafe.terrain.lander",
    "export_mesh": "landsafe.terrain.mesh",
    "mesh_window": "landsafe.terrain.mesh",
    "write_preview": "landsafe.terrain.preview",
    "CraterSpec": "landsafe.terrain.spec",
    "HillsSpec": "landsafe.terrain.spec",
    "NoiseSpec": "landsafe.terrain.spec",
    "RidgeSpec": "landsafe.terrain.spec",
    "RockSpec": "landsafe.terrain.spec",
    "TerrainSpec": "landsafe.terrain.spec",
    "load_spec": "landsafe.terrain.spec",
    "Terrain": "landsafe.terrain.terrain",
    "GroundTruth": "landsafe.terrain.truth",
    "ground_truth": "landsafe.terrain.truth",
    "position_safety": "landsafe.terrain.truth",
    "safety_raster": "landsafe.terrain.truth",
}
lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "AnalyticTerrain",
    "Catalogue",
    "Crater",
    "CraterSpec",
    "DEMCraterSpec",
    "DEMDetailSpec",
    "DEMNoiseSpec",
    "DEMTerrain",
    "GroundTruth",
    "Hill",
    "HillsSpec",
    "LanderSpec",
    "NoiseSpec",
    "Ridge",
    "RidgeSpec",
    "Rock",
    "RockSpec",
    "SafetyGrid",
    "Terrain",
    "TerrainSpec",
    "dem_window",
    "export_mesh",
    "flat",
    "frame_grid",
    "ground_truth",
    "load_dem",
    "load_spec",
    "mesh_window",
    "position_safety",
    "write_preview",
    "safety_raster",
    "save_dem",
    "tilted",
]
