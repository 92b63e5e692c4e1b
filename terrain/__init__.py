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
"""

from landsafe.terrain.analytic import AnalyticTerrain, flat, tilted
from landsafe.terrain.catalogue import Catalogue, Crater, Hill, Ridge, Rock
from landsafe.terrain.dem import DEMTerrain, dem_window, load_dem, save_dem
from landsafe.terrain.dem_detail import DEMCraterSpec, DEMDetailSpec, DEMNoiseSpec
from landsafe.terrain.grid import SafetyGrid, frame_grid
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.mesh import export_mesh, mesh_window
from landsafe.terrain.preview import write_preview
from landsafe.terrain.spec import (
    CraterSpec,
    HillsSpec,
    NoiseSpec,
    RidgeSpec,
    RockSpec,
    TerrainSpec,
    load_spec,
)
from landsafe.terrain.terrain import Terrain
from landsafe.terrain.truth import GroundTruth, ground_truth, position_safety, safety_raster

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
