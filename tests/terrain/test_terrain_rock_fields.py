"""Rock fields of varied position, size and abundance, drawn from the terrain seed."""

import math

import numpy as np
import pytest

from landsafe.terrain import Terrain, TerrainSpec
from landsafe.terrain.config import ConfigError
from landsafe.terrain.spec import MAX_ROCKS, CraterSpec, RockSpec


def _gr_rocks_per_m2(k, d_min, d_max, n=20001):
    """Golombek-Rapp number density 4 k q exp(-q D) / (pi D^2) integrated by the trapezoid rule."""
    q = 1.79 + 0.152 / k
    d = np.linspace(d_min, d_max, n)
    f = 4.0 * k * q * np.exp(-q * d) / (np.pi * d * d)
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(d)))


def _fields_spec(**kw):
    rocks = dict(field_size_m=0.0, field_count=4, field_region_m=1500.0, field_size_min_m=80.0,
                 field_size_max_m=160.0, field_abundance_min=0.04, field_abundance_max=0.08)
    rocks.update(kw)
    return TerrainSpec(rocks=RockSpec(**rocks), craters=CraterSpec(count=0))


def _inside(fields, x, y):
    return np.any([(np.abs(x - f["x"]) <= f["size"] / 2) & (np.abs(y - f["y"]) <= f["size"] / 2)
                   for f in fields], axis=0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rocks_lie_in_the_drawn_fields_with_the_golombek_rapp_count(seed):
    spec = _fields_spec()
    t = Terrain(spec, seed=seed)
    fields = t.rock_fields
    assert len(fields) == 4
    r = spec.rocks
    for f in fields:
        assert abs(f["x"]) <= 750 and abs(f["y"]) <= 750
        assert r.field_size_min_m <= f["size"] <= r.field_size_max_m
        assert r.field_abundance_min <= f["abundance"] <= r.field_abundance_max
    rocks = t.catalogue.rock_array
    assert _inside(fields, rocks[:, 0], rocks[:, 1]).all()
    lam = sum(_gr_rocks_per_m2(f["abundance"], r.min_diameter_m, r.max_diameter_m) * f["size"] ** 2
              for f in fields)
    assert lam > 500
    assert abs(len(rocks) - lam) < 4.0 * math.sqrt(lam)
    # each field holds its own Poisson share (fields that overlap no other one)
    for i, f in enumerate(fields):
        others = [g for j, g in enumerate(fields) if j != i]
        if any(abs(f["x"] - g["x"]) < (f["size"] + g["size"]) / 2
               and abs(f["y"] - g["y"]) < (f["size"] + g["size"]) / 2 for g in others):
            continue
        n = _inside([f], rocks[:, 0], rocks[:, 1]).sum()
        lam_i = (_gr_rocks_per_m2(f["abundance"], r.min_diameter_m, r.max_diameter_m)
                 * f["size"] ** 2)
        assert abs(n - lam_i) < 4.0 * math.sqrt(lam_i) + 1


def test_fields_move_with_the_terrain_seed_and_the_main_field_stays_as_before():
    centres = {tuple(round(f["x"]) for f in Terrain(_fields_spec(), seed=s).rock_fields)
               for s in range(5)}
    assert len(centres) == 5
    far = [math.hypot(f["x"], f["y"]) for s in range(5)
           for f in Terrain(_fields_spec(), seed=s).rock_fields]
    assert np.median(far) > 200.0  # not centred on the origin (where descents aim)
    # one main field (the old single-field spec): every rock inside its square
    spec = TerrainSpec(rocks=RockSpec(field_size_m=60.0, field_x_m=100.0, field_y_m=-50.0),
                       craters=CraterSpec(count=0))
    t = Terrain(spec, seed=7)
    assert t.rock_fields == ({"x": 100.0, "y": -50.0, "size": 60.0, "abundance": 0.08},)
    rocks = t.catalogue.rock_array
    assert (np.abs(rocks[:, 0] - 100.0) <= 30).all() and (np.abs(rocks[:, 1] + 50.0) <= 30).all()
    # adding drawn fields keeps the main field's rocks (drawn after them, same stream)
    both = Terrain(TerrainSpec(rocks=RockSpec(field_size_m=60.0, field_x_m=100.0,
                                              field_y_m=-50.0, field_count=2),
                               craters=CraterSpec(count=0)), seed=7).catalogue.rock_array
    assert np.array_equal(both[: len(rocks), :3], rocks[:, :3])
    assert len(both) > len(rocks)


def test_a_spec_making_too_many_rocks_is_refused():
    with pytest.raises(ConfigError, match="rocks expected"):
        RockSpec(field_count=8, field_size_max_m=400.0, field_abundance_max=0.3)
    with pytest.raises(ConfigError, match="field_size_min_m"):
        RockSpec(field_size_min_m=300.0, field_size_max_m=100.0)
    assert RockSpec().max_expected_rocks() < MAX_ROCKS
