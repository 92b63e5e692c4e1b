"""landsafe.terrain: seeded procedural terrains, hazard catalogues and ground truth.

>>> from landsafe.terrain import Terrain, TerrainSpec
>>> t = Terrain(TerrainSpec(), seed=1)
>>> z = t.height(x, y)            # any shape, metres, terrain frame (x east, y north)
>>> t.catalogue.rocks[0].height   # metres above the local ground
"""

from landsafe.terrain.analytic import AnalyticTerrain, flat, tilted
from landsafe.terrain.catalogue import Catalogue, Crater, Hill, Ridge, Rock
from landsafe.terrain.dem import DEMTerrain, dem_window, load_dem, save_dem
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
from landsafe.terrain.truth import GroundTruth, LanderSpec, SafetyGrid, ground_truth

__all__ = [
    "AnalyticTerrain",
    "Catalogue",
    "Crater",
    "CraterSpec",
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
    "ground_truth",
    "load_dem",
    "load_spec",
    "mesh_window",
    "write_preview",
    "save_dem",
    "tilted",
]
