"""Procedural terrain: determinism, sampling independence, craters, rocks, specs."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from landsafe.terrain import (
    AnalyticTerrain,
    Catalogue,
    Crater,
    CraterSpec,
    NoiseSpec,
    Rock,
    RockSpec,
    Terrain,
    TerrainSpec,
)
from landsafe.terrain.config import ConfigError
from landsafe.terrain.noise import gradient_noise, gradient_noise_grid

SMALL = TerrainSpec(rocks=RockSpec(field_size_m=60.0), craters=CraterSpec(count=40))


@pytest.fixture(scope="module")
def terrain():
    return Terrain(SMALL, seed=7)


def test_determinism_same_seed_same_bytes():
    a = Terrain(SMALL, seed=11)
    b = Terrain(SMALL, seed=11)
    c = Terrain(SMALL, seed=12)
    x = np.linspace(-40, 40, 97)
    y = np.linspace(-30, 35, 83)
    ha = a.height(x[None, :], y[:, None])
    assert np.array_equal(ha, b.height(x[None, :], y[:, None]))
    assert a.catalogue == b.catalogue
    assert not np.allclose(ha, c.height(x[None, :], y[:, None]))
    # The recorded recipe (JSON) rebuilds the same terrain.
    d = Terrain.from_dict(json.loads(json.dumps(a.to_dict())))
    assert np.array_equal(ha, d.height(x[None, :], y[:, None]))


def test_same_point_on_different_windows_and_resolutions(terrain):
    # Window A: 0.25 m grid; window B: 0.1 m grid offset; C: scattered points.
    xa = -20 + 0.25 * np.arange(161)
    ya = -15 + 0.25 * np.arange(121)
    xb = -12 + 0.05 * np.arange(401)
    yb = -10 + 0.05 * np.arange(301)
    ha = terrain.height(xa[None, :], ya[:, None])
    hb = terrain.height(xb[None, :], yb[:, None])
    # Points common to both grids: x = -12 + 0.25 k, y = -10 + 0.25 m.
    ia = np.arange(32, 32 + 81)  # xa[32] = -12
    ja = np.arange(20, 20 + 61)  # ya[20] = -10
    ib = np.arange(0, 401, 5)
    jb = np.arange(0, 301, 5)
    np.testing.assert_allclose(ha[np.ix_(ja, ia)], hb[np.ix_(jb, ib)], atol=1e-6, rtol=0)
    # Scattered points through the general path, in shuffled order.
    rng = np.random.default_rng(0)
    j = rng.integers(0, ya.size, 3000)
    i = rng.integers(0, xa.size, 3000)
    hp = terrain.height(xa[i], ya[j])
    np.testing.assert_allclose(hp, ha[j, i], atol=1e-6, rtol=0)
    # Spot check far away (10 km), where only the fBm and hills live.
    far = terrain.height(np.array([9876.5, 9876.75]), np.array([-5432.25, -5432.25]))
    fg = terrain.height(np.array([[9876.5, 9876.75]]), np.array([[-5432.25], [-5432.0]]))
    np.testing.assert_allclose(far, fg[0], atol=1e-6, rtol=0)


def test_noise_grid_path_matches_point_path():
    xs = np.linspace(-3.3, 40.1, 123)
    ys = np.linspace(5.2, 20.7, 77)
    a = gradient_noise(xs[None, :], ys[:, None], seed=3)
    b = gradient_noise_grid(xs, ys, seed=3)
    np.testing.assert_allclose(a, b, atol=1e-12)
    # Zero at lattice nodes, bounded, not constant.
    assert np.allclose(gradient_noise(np.arange(5.0), np.arange(5.0), seed=1), 0)
    assert 0.1 < a.std() and np.abs(a).max() < 1.0
    # The float32 blend (used for octaves under 5 cm amplitude) stays within 2e-6.
    p = np.random.default_rng(2).uniform(-1e4, 1e4, (2, 20000))
    np.testing.assert_allclose(gradient_noise(p[0], p[1], seed=9, float32=True),
                               gradient_noise(p[0], p[1], seed=9), atol=2e-6, rtol=0)


def test_crater_depth_and_rim_on_flat_ground():
    d = 40.0
    c = Crater(x=5.0, y=-3.0, diameter=d, depth=0.2 * d, rim_height=0.04 * d)
    t = AnalyticTerrain(z0=10.0, craters=[c])
    r = np.sort(np.append(np.linspace(0, 3.5 * d / 2, 2001), d / 2))
    prof = t.height(c.x + r, np.full_like(r, c.y))
    rim = prof.max()
    assert rim == pytest.approx(10.0 + 0.04 * d, abs=1e-6)
    assert r[np.argmax(prof)] == pytest.approx(d / 2, abs=1e-9)
    assert rim - prof.min() == pytest.approx(0.2 * d, rel=1e-3)  # depth rim crest to floor
    assert prof[0] == prof.min()  # deepest at the centre
    assert np.all(np.diff(prof[r < d / 2]) > 0)  # bowl rises to the rim
    assert prof[-1] == pytest.approx(10.0, abs=1e-9)  # undisturbed far away
    # Procedural craters: catalogue depth/diameter ~ 0.2, rim ~ 0.04 D.
    cat = Terrain(SMALL, seed=1).catalogue.craters
    ratios = np.array([k.depth / k.diameter for k in cat])
    rims = np.array([k.rim_height / k.diameter for k in cat])
    assert np.all(np.abs(ratios - 0.2) <= 0.02 + 1e-12)
    assert np.all(np.abs(rims - 0.04) <= 0.004 + 1e-12)


def test_procedural_crater_is_a_bowl_with_a_rim():
    spec = TerrainSpec(noise=NoiseSpec(amplitude_m=0.5), craters=CraterSpec(
        count=5, min_diameter_m=60, max_diameter_m=80), rocks=RockSpec(enabled=False))
    t = Terrain(spec, seed=4)
    assert len(t.catalogue.craters) == 5
    for c in t.catalogue.craters:
        ang = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        rim = t.height(c.x + c.radius * np.cos(ang), c.y + c.radius * np.sin(ang))
        out = t.height(c.x + 3.2 * c.radius * np.cos(ang), c.y + 3.2 * c.radius * np.sin(ang))
        floor = t.height(np.array([c.x]), np.array([c.y]))[0]
        # Other craters may overlap, so compare with a tolerance of the fBm/overlap scale.
        assert np.median(rim) - floor == pytest.approx(c.depth, rel=0.25)
        assert np.median(rim) - np.median(out) == pytest.approx(c.rim_height, abs=0.5 * c.depth)


def test_rocks_stand_their_height_above_the_surrounding_ground(terrain):
    rocks = terrain.catalogue.rocks
    assert 300 < len(rocks) < 3000  # 60 m field
    assert 5000 < len(Terrain(seed=1).catalogue.rocks) < 50000  # default: thousands
    a = terrain.catalogue.rock_array
    top = terrain.height(a[:, 0], a[:, 1])
    ground = terrain.ground_height(a[:, 0], a[:, 1])
    excess = top - ground - a[:, 3]
    assert np.all(excess > -1e-9)  # never lower than catalogued
    assert np.mean(np.abs(excess) < 1e-9) > 0.97  # exact unless a taller neighbour overlaps
    # Surrounding ground: a plane fitted to a ring just outside each rock, at its centre.
    sel = np.flatnonzero(np.abs(excess) < 1e-9)[:300]
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    design = np.column_stack([np.ones_like(ang), np.cos(ang), np.sin(ang)])
    err = []
    for k in sel:
        r = rocks[k]
        rr = 1.05 * r.max_radius
        ring = terrain.ground_height(r.x + rr * np.cos(ang), r.y + rr * np.sin(ang))
        centre = np.linalg.lstsq(design, ring, rcond=None)[0][0]
        err.append((top[k] - centre - r.height) / (0.02 + 0.05 * r.height))
    err = np.abs(err)
    assert np.mean(err < 1) > 0.95 and err.max() < 10
    # The rock is the top of the surface over its footprint: no point higher.
    r = rocks[int(sel[0])]
    g = np.linspace(-r.max_radius, r.max_radius, 41)
    patch = terrain.height(r.x + g[None, :], r.y + g[:, None])
    assert patch.max() == pytest.approx(top[sel[0]], abs=1e-3)


def test_rock_diameters_follow_golombek_rapp():
    k, dmin, dmax = 0.1, 0.25, 2.5
    spec = TerrainSpec(rocks=RockSpec(abundance=k, min_diameter_m=dmin, max_diameter_m=dmax,
                                      field_size_m=150.0), craters=CraterSpec(count=0))
    t = Terrain(spec, seed=3)
    d = t.catalogue.rock_array[:, 2]
    # Independent truth: F_k(D) = k exp(-q D); number density = -F'(D) / (pi D^2 / 4).
    q = 1.79 + 0.152 / k

    def density(x):
        return k * q * np.exp(-q * x) / (np.pi * x * x / 4)

    total, _ = integrate.quad(density, dmin, dmax)

    def cdf(x):
        x = np.atleast_1d(x)
        return np.array([integrate.quad(density, dmin, v)[0] for v in x]) / total

    assert stats.kstest(d, cdf).pvalue > 0.01
    # The number of rocks is the model's expectation over the field (Poisson).
    expected = total * 150.0 ** 2
    assert abs(d.size - expected) < 4 * np.sqrt(expected)
    assert d.min() >= dmin and d.max() <= dmax


def test_catalogue_json_round_trip(terrain, tmp_path):
    cat = terrain.catalogue
    back = Catalogue.from_json(cat.to_json())
    assert back == cat
    path = tmp_path / "cat.json"
    cat.save(path)
    assert Catalogue.load(path) == cat
    d = json.loads(path.read_text())
    assert set(d) == {"craters", "rocks", "hills", "ridges"}
    assert {"x", "y", "diameter", "height"} <= set(d["rocks"][0])
    assert {"x", "y", "diameter", "depth", "rim_height"} <= set(d["craters"][0])
    small = Catalogue.from_json(cat.to_json(shapes=False))
    assert [(r.x, r.height) for r in small.rocks] == [(r.x, r.height) for r in cat.rocks]
    assert small.rocks[0].outline == () and small.craters == cat.craters
    # An analytic terrain rebuilt from the catalogue's rocks reproduces them.
    r = Rock(x=1.0, y=2.0, diameter=1.0, height=0.4)
    t = AnalyticTerrain(rocks=[r])
    assert Catalogue.from_dict(t.catalogue.to_dict()) == t.catalogue


def test_spec_toml_and_errors(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text("extent_m = 2000\n[rocks]\nabundance = 0.05\ncount = 100\n")
    spec = TerrainSpec.from_toml(p)
    assert spec.extent_m == 2000 and spec.rocks.count == 100
    assert TerrainSpec.from_mapping(spec.to_dict()) == spec
    p.write_text("[rocks]\nabundnce = 0.05\n")
    with pytest.raises(ConfigError, match="abundnce.*allowed keys.*abundance"):
        TerrainSpec.from_toml(p)
    p.write_text("[rocks]\nabundance = 2.0\n")
    with pytest.raises(ConfigError, match=r"rocks\.abundance = 2\.0.*\[0\.005, 0\.5\]"):
        TerrainSpec.from_toml(p)
    p.write_text("[noise]\nhurst = 'rough'\n")
    with pytest.raises(ConfigError, match="noise.hurst"):
        TerrainSpec.from_toml(p)
    with pytest.raises(ConfigError, match="min_wavelength_m"):
        NoiseSpec(min_wavelength_m=10.0, max_wavelength_m=1.0)
    with pytest.raises(ConfigError, match="rocks.burial_max"):
        RockSpec(burial_max=1.5)


@pytest.mark.parametrize("which", ["points", "grid"])
def test_spatial_index_finds_every_point_inside_every_disc(which):
    from landsafe.terrain.index import pairs_grid, pairs_points

    rng = np.random.default_rng(5)
    n = 300
    cx = rng.uniform(-50, 50, n)
    cy = rng.uniform(-50, 50, n)
    r = np.exp(rng.uniform(np.log(0.1), np.log(20), n))  # many size levels
    xs = np.linspace(-60, 60, 157)
    ys = np.linspace(-55, 58, 131)
    px = np.broadcast_to(xs[None, :], (ys.size, xs.size)).ravel()
    py = np.broadcast_to(ys[:, None], (ys.size, xs.size)).ravel()
    gen = pairs_points(px, py, cx, cy, r) if which == "points" else pairs_grid(xs, ys, cx, cy, r)
    found = set()
    total = 0
    for p, d in gen:
        total += p.size
        found.update(zip(p.tolist(), d.tolist(), strict=True))
    inside = np.hypot(px[:, None] - cx[None, :], py[:, None] - cy[None, :]) < r[None, :]
    truth = set(zip(*np.nonzero(inside), strict=True))
    assert truth <= found  # nothing missed
    assert total == len(found)  # no duplicate pairs
    assert total < 5 * len(truth) + 1000  # and not points x discs


_PROP_TERRAIN = []


@settings(max_examples=20, deadline=None)
@given(x0=st.floats(-60, 60), y0=st.floats(-60, 60), dx=st.floats(0.03, 3.0),
       nx=st.integers(2, 40), ny=st.integers(2, 40))
def test_property_grid_and_points_agree(x0, y0, dx, nx, ny):
    if not _PROP_TERRAIN:
        _PROP_TERRAIN.append(Terrain(SMALL, seed=21))
    t = _PROP_TERRAIN[0]
    xs = x0 + dx * np.arange(nx)
    ys = y0 + dx * np.arange(ny)
    grid = t.height(xs[None, :], ys[:, None])
    pts = t.height(np.repeat(xs[None, :], ny, 0).ravel(), np.repeat(ys[:, None], nx, 1).ravel())
    np.testing.assert_allclose(grid.ravel(), pts, atol=1e-6, rtol=0)
