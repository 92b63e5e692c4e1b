"""DEMTerrain: Catmull-Rom background, sub-resolution detail, hazards on a real raster.

Truth is independent of the code under test where it can be: polynomials the
interpolant must reproduce, a bilinear interpolant written here, the
Golombek-Rapp and power-law formulas written here, fBm samples from
:mod:`landsafe.terrain.noise` (the same family the DEM is continued with).
"""

import math

import numpy as np
import pytest

from landsafe.terrain import (
    Crater,
    DEMDetailSpec,
    DEMTerrain,
    LanderSpec,
    Rock,
    SafetyGrid,
    dem_window,
    ground_truth,
)
from landsafe.terrain.config import ConfigError
from landsafe.terrain.noise import fbm_grid, gradient_noise, octave_plan
from landsafe.terrain.spec import RockSpec

OFF = {"noise": {"enabled": False}, "craters": {"enabled": False},
       "rocks": {"enabled": False}, "albedo_enabled": False}


def _spec(**sections) -> DEMDetailSpec:
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in OFF.items()}
    for k, v in sections.items():
        d[k] = {**d[k], **v} if isinstance(v, dict) else v
    return DEMDetailSpec.from_mapping(d)


def _bilinear(z, x0, y0, dx, dy, x, y):
    """Reference bilinear interpolation (written independently of landsafe)."""
    u = (x - x0) / dx
    v = (y - y0) / dy
    i = np.clip(np.floor(u).astype(int), 0, z.shape[1] - 2)
    j = np.clip(np.floor(v).astype(int), 0, z.shape[0] - 2)
    fu, fv = u - i, v - j
    return ((1 - fv) * ((1 - fu) * z[j, i] + fu * z[j, i + 1])
            + fv * ((1 - fu) * z[j + 1, i] + fu * z[j + 1, i + 1]))


# -- Catmull-Rom background ---------------------------------------------------

def test_exact_at_nodes_bit_for_bit_on_both_paths():
    rng = np.random.default_rng(0)
    z = rng.normal(0.0, 30.0, (7, 9))
    x0, y0, dx, dy = 0.3, -12.7, 0.1, 0.7  # spacings that do not round-trip in binary
    dem = DEMTerrain(z, x0=x0, y0=y0, dx=dx, dy=dy)
    # Grid path (dem_window = what an exporter samples), in float64.
    xs = x0 + dx * np.arange(9)
    ys = y0 + dy * np.arange(7)
    assert np.array_equal(dem.height(xs[None, :], ys[:, None]), z)
    # Point path, nodes in scrambled order.
    jj, ii = np.unravel_index(rng.permutation(z.size), z.shape)
    assert np.array_equal(dem.height(x0 + ii * dx, y0 + jj * dy), z[jj, ii])
    # float32 export -> re-read gives the file's values.
    z32 = dem_window(DEMTerrain(z.astype(np.float32), x0=x0, y0=y0, dx=dx, dy=dy),
                     x0=x0, y0=y0, dx=dx, dy=dy, nx=9, ny=7)
    assert np.array_equal(z32, z.astype(np.float32))


def test_reproduces_quadratics_inside_and_planes_up_to_the_edges():
    x0, y0, dx, dy = -20.0, 5.0, 2.5, 1.5
    nx, ny = 14, 11

    def quad(x, y):
        return 3.0 + 0.4 * x - 0.7 * y + 0.05 * x * x - 0.03 * x * y + 0.08 * y * y

    def plane(x, y):
        return 3.0 + 0.4 * x - 0.7 * y

    xs = x0 + dx * np.arange(nx)
    ys = y0 + dy * np.arange(ny)
    rng = np.random.default_rng(1)
    for f, margin in ((quad, 1), (plane, 0)):
        dem = DEMTerrain(f(xs[None, :], ys[:, None]), x0=x0, y0=y0, dx=dx, dy=dy)
        x = rng.uniform(xs[margin], xs[-1 - margin], 2000)
        y = rng.uniform(ys[margin], ys[-1 - margin], 2000)
        np.testing.assert_allclose(dem.height(x, y), f(x, y), rtol=0, atol=1e-11)
    # Bilinear would miss the quadratic between nodes by ~ f'' dx**2 / 8.
    dem = DEMTerrain(quad(xs[None, :], ys[:, None]), x0=x0, y0=y0, dx=dx, dy=dy)
    xm, ym = xs[5] + 0.5 * dx, ys[5] + 0.5 * dy
    assert abs(_bilinear(dem.z, x0, y0, dx, dy, xm, ym) - quad(xm, ym)) > 0.02


def test_gradient_is_continuous_across_cell_borders_unlike_bilinear():
    rng = np.random.default_rng(2)
    z = rng.normal(0.0, 5.0, (12, 12))
    dx = 10.0
    dem = DEMTerrain(z, dx=dx)
    eps = 1e-4
    xn = dx * np.arange(2, 10)  # interior nodes along x
    yn = np.full_like(xn, 47.3)  # a row between nodes
    h0 = dem.height(xn, yn)
    left = (h0 - dem.height(xn - eps, yn)) / eps
    right = (dem.height(xn + eps, yn) - h0) / eps
    np.testing.assert_allclose(left, right, atol=1e-3)
    # The same data, bilinear: the slope jumps at every node.
    b0 = _bilinear(z, 0.0, 0.0, dx, dx, xn, yn)
    bl = (b0 - _bilinear(z, 0.0, 0.0, dx, dx, xn - eps, yn)) / eps
    br = (_bilinear(z, 0.0, 0.0, dx, dx, xn + eps, yn) - b0) / eps
    assert np.max(np.abs(bl - br)) > 0.1


def test_grid_path_equals_point_path():
    rng = np.random.default_rng(3)
    z = rng.normal(0.0, 5.0, (20, 30))
    z[4, 7] = np.nan
    dem = DEMTerrain(z, x0=-3.0, y0=2.0, dx=1.7, dy=2.2)
    xs = np.linspace(-10.0, 60.0, 113)  # also outside the raster (clamped)
    ys = np.linspace(-5.0, 50.0, 77)
    gx, gy = np.meshgrid(xs, ys)
    grid = dem.height(gx, gy)  # axis-aligned: the separable path
    pts = dem.height(gx.ravel(), gy.ravel()).reshape(gx.shape)
    assert np.array_equal(grid, pts, equal_nan=True)
    detailed = dem.with_detail(_spec(noise={"enabled": True, "amplitude_m": 0.3, "hurst": 0.6}),
                               seed=4)
    np.testing.assert_allclose(detailed.height(gx, gy),
                               detailed.height(gx.ravel(), gy.ravel()).reshape(gx.shape),
                               rtol=0, atol=1e-9)


def test_no_faceting_on_a_sampled_gaussian_hill():
    dx = 75.0
    n = 41
    xs = dx * (np.arange(n) - n // 2)
    hill = 200.0 * np.exp(-(xs[None, :] ** 2 + xs[:, None] ** 2) / (2 * 400.0 ** 2))
    dem = DEMTerrain(hill, x0=xs[0], y0=xs[0], dx=dx)
    s = 1.0
    fx = np.arange(-300.0, 300.0 + s / 2, s) + 17.0  # crosses 8 cell borders, 1 m apart
    fy = np.arange(-150.0, 150.0 + s / 2, s) + 29.0

    def max_normal_jump_deg(h):
        gy, gx = np.gradient(h, s)
        nrm = np.stack([-gx, -gy, np.ones_like(gx)])
        nrm /= np.linalg.norm(nrm, axis=0)
        jx = np.einsum("kij,kij->ij", nrm[:, :, 1:], nrm[:, :, :-1])
        jy = np.einsum("kij,kij->ij", nrm[:, 1:, :], nrm[:, :-1, :])
        return np.degrees(np.arccos(np.clip(min(jx.min(), jy.min()), -1.0, 1.0)))

    cubic = max_normal_jump_deg(dem.height(fx[None, :], fy[:, None]))
    linear = max_normal_jump_deg(_bilinear(hill, xs[0], xs[0], dx, dx, fx[None, :],
                                           fy[:, None]))
    # Smooth: the normal turns by ~ curvature x 1 m ~ 0.1 deg per sample at most;
    # bilinear facets turn it by degrees at each border.
    assert cubic < 0.2
    assert linear > 10 * cubic


def test_edges_outside_and_no_data():
    z = np.arange(20.0).reshape(4, 5)
    dem = DEMTerrain(z, dx=2.0)
    assert dem.height(-5.0, -5.0) == z[0, 0]  # corner: the corner sample
    assert dem.height(20.0, 2.0) == pytest.approx(dem.height(8.0, 2.0), abs=0)
    nan = DEMTerrain(z, dx=2.0, outside="nan")
    assert np.isnan(nan.height(np.array([8.5, 3.0]), np.array([1.0, -0.1]))).all()
    assert np.isfinite(nan.height(8.0, 6.0))
    # A no-data node spoils only the cells it is a corner of (as bilinear would).
    zz = np.random.default_rng(5).normal(size=(10, 10))
    zz[5, 5] = np.nan
    hole = DEMTerrain(zz)
    g = np.arange(0.25, 9.0, 0.5)
    h = hole.height(g[None, :], g[:, None])
    near = (np.abs(g[None, :] - 5) < 1) & (np.abs(g[:, None] - 5) < 1)
    assert np.isnan(h[near]).all() and np.isfinite(h[~near]).all()
    np.testing.assert_allclose(hole.height(4.5, 3.5), _bilinear(zz, 0, 0, 1, 1, 4.5, 3.5))


# -- fBm detail ----------------------------------------------------------------

def _measured_noise_variance():
    rng = np.random.default_rng(99)
    x, y = rng.uniform(0, 5000, (2, 400_000))
    return float(np.var(gradient_noise(x, y, seed=7)))


def test_stated_detail_amplitude_and_rms():
    dx = 2.0
    dem = DEMTerrain(np.zeros((65, 65)), dx=dx,
                     detail=_spec(noise={"enabled": True, "amplitude_m": 0.2, "hurst": 0.7}),
                     seed=1)
    lams = [p[0] for p in dem._plan]
    assert lams[0] == dx and lams[-1] == pytest.approx(0.25)  # 1 px lattice down to 0.25 m
    # Independent expectation: octave amplitudes 0.2 (lambda / dx)**0.7, independent,
    # each with the variance of unit gradient noise measured here.
    expect = math.sqrt(_measured_noise_variance() * sum((0.2 * (lam / dx) ** 0.7) ** 2
                                                        for lam in lams))
    assert dem.detail_rms_m == pytest.approx(expect, rel=0.03)
    s = 0.125
    g = np.arange(16.0, 112.0, s) + s / 2
    h = dem.height(g[None, :], g[:, None])
    assert h.std() == pytest.approx(expect, rel=0.1)
    # Nothing the DEM resolves: block means over DEM cells keep little of it, and
    # over 2 x 2 cells almost nothing.
    k = int(dx / s)
    m = g.size // k
    b1 = h.reshape(m, k, m, k).mean(axis=(1, 3))
    b2 = h.reshape(m // 2, 2 * k, m // 2, 2 * k).mean(axis=(1, 3))
    assert b1.std() < 0.45 * h.std()
    assert b2.std() < 0.2 * h.std()
    # The raster nodes' own values are kept on average (zero-mean detail).
    assert abs(h.mean()) < 0.1 * h.std()


def _structure(h, lag):
    d = np.concatenate([(h[:, lag:] - h[:, :-lag]).ravel(), (h[lag:, :] - h[:-lag, :]).ravel()])
    return math.sqrt(np.mean(d * d))


@pytest.mark.parametrize("hurst", [0.4, 0.8])
def test_auto_amplitude_continues_the_dem_roughness(hurst):
    """A DEM sampled from an fBm (octaves >= 2 px) gets back its a0 and H, and the
    detailed surface has the full fBm's roughness at sub-pixel lags."""
    dx, n, a0 = 2.0, 257, 0.25
    top = 512.0
    truth_plan = octave_plan(amplitude_m=a0 * (top / dx) ** hurst, hurst=hurst,
                             max_wavelength_m=top, min_wavelength_m=0.25, seed=11)
    resolved = [p for p in truth_plan if p[0] >= 2 * dx]
    xs = dx * np.arange(n)
    dem = DEMTerrain(fbm_grid(xs, xs, resolved), dx=dx, seed=3,
                     detail=_spec(noise={"enabled": True}))
    assert dem.detail_hurst == pytest.approx(hurst, abs=0.06)
    assert dem.detail_amplitude_m == pytest.approx(a0, rel=0.1)
    assert dem.roughness["amplitude_m"] == dem.detail_amplitude_m
    s = 0.25
    g = np.arange(100.0, 180.0, s)
    full = fbm_grid(g, g, truth_plan)
    mine = dem.height(g[None, :], g[:, None])
    bare = dem.background(g[None, :], g[:, None])  # the smooth interpolant alone
    for lag in (1, 2, 4):  # 0.25, 0.5, 1 m: below the 2 m pixel
        f, m, b = (_structure(h, lag) for h in (full, mine, bare))
        assert m == pytest.approx(f, rel=0.15)
        # the power the detail adds is the power the DEM lost below its pixel
        assert m * m - b * b == pytest.approx(f * f - b * b, rel=0.25)
        assert b < 0.85 * f


def test_detail_is_seeded_and_components_are_independent():
    rng = np.random.default_rng(6)
    z = np.cumsum(rng.normal(0, 0.3, (80, 80)), axis=1)
    full = {"noise": {"enabled": True}, "craters": {"enabled": True, "density_per_km2": 2e4},
            "rocks": {"enabled": True, "field_size_m": 60.0}, "albedo_enabled": True}
    spec = _spec(**full)
    a = DEMTerrain(z, dx=1.5, detail=spec, seed=8)
    b = DEMTerrain(z, dx=1.5, detail=spec, seed=8)
    c = DEMTerrain(z, dx=1.5, detail=spec, seed=9)
    g = np.linspace(5, 110, 50)
    assert a.catalogue == b.catalogue and len(a.catalogue.craters) and len(a.catalogue.rocks)
    assert np.array_equal(a.height(g[None, :], g[:, None]), b.height(g[None, :], g[:, None]))
    assert np.array_equal(a.albedo(g, g), b.albedo(g, g))
    assert a.catalogue.craters != c.catalogue.craters
    assert not np.allclose(a.height(g, g), c.height(g, g))
    no_rocks = DEMTerrain(z, dx=1.5, detail=_spec(**{**full, "rocks": {"enabled": False}}),
                          seed=8)
    assert no_rocks.catalogue.craters == a.catalogue.craters
    assert np.array_equal(no_rocks.ground_height(g, g), a.ground_height(g, g))
    no_noise = DEMTerrain(z, dx=1.5, detail=_spec(**{**full, "noise": {"enabled": False}}),
                          seed=8)
    assert no_noise.catalogue.craters == a.catalogue.craters
    assert [(r.x, r.y, r.diameter) for r in no_noise.catalogue.rocks] == [
        (r.x, r.y, r.diameter) for r in a.catalogue.rocks]
    # Drawn rocks sit on the detailed ground.
    r = a.catalogue.rocks[0]
    assert r.ground_z == pytest.approx(float(a.ground_height(r.x, r.y)), abs=1e-9)
    assert float(a.height(r.x, r.y)) == pytest.approx(r.ground_z + r.height, abs=1e-9)


# -- hazards in the catalogue and the labels ----------------------------------

def test_planted_rock_is_unsafe_in_ground_truth():
    dem = DEMTerrain(np.full((13, 13), -2500.0), x0=0.0, y0=0.0, dx=50.0)
    rock = Rock(x=275.0, y=165.0, diameter=1.5, height=1.0)  # cell (1, 2) of the grid below
    planted = dem.with_catalogue(extra_rocks=[rock])
    assert planted.z is dem.z  # the raster is shared
    r = planted.catalogue.rocks[0]
    assert r.ground_z == -2500.0 and float(planted.height(275.0, 165.0)) == pytest.approx(-2499.0)
    # 10 m cells: a lattice of landing positions 2 m apart (<= the footprint radius).
    grid = SafetyGrid(250.0, 150.0, 10.0, 6, 4)
    gt = ground_truth(planted, grid, LanderSpec())
    expect = np.zeros(grid.shape, dtype=bool)
    expect[1, 2] = True
    assert np.array_equal(gt.rock, expect)
    assert np.array_equal(gt.safe, ~expect)
    assert not gt.slope.any() and not gt.crater.any()
    # A small rock, below the 0.5 m limit, is harmless; a deep planted crater is not.
    small = dem.with_catalogue(extra_rocks=[Rock(275.0, 165.0, 0.5, 0.3)])
    assert not ground_truth(small, grid).rock.any()
    crat = dem.with_catalogue(extra_craters=[Crater(255.0, 175.0, 3.0, 0.6, 0.1)])
    assert ground_truth(crat, grid).crater[2, 0]
    from landsafe.render.observation import hazard_masks
    pts = np.array([[[275.0, 165.0, -2499.0], [290.0, 165.0, -2500.0]]])
    masks = hazard_masks(planted, pts)
    assert masks["rock"].tolist() == [[True, False]]


def test_crater_counts_scale_with_area():
    dx, dens = 4.0, 3000.0  # D 2 .. 12 m
    dem = DEMTerrain(np.zeros((301, 301)), dx=dx)  # 1.2 km square

    def expected(side):  # N(>= D) = dens (D / 2 m)**-2 per km2, between 2 and 12 m
        return dens * (side / 1000.0) ** 2 * (1.0 - (12.0 / 2.0) ** -2)

    for side in (200.0, 400.0):
        counts, diam = [], []
        for seed in range(8):
            t = dem.with_detail(_spec(craters={"enabled": True, "density_per_km2": dens},
                                      region_m=[100.0, 100.0 + side, 300.0, 300.0 + side]),
                                seed=seed)
            counts.append(len(t.catalogue.craters))
            ca = t.catalogue.crater_array
            assert (ca[:, 0] >= 100).all() and (ca[:, 0] <= 100 + side).all()
            assert (ca[:, 1] >= 300).all() and (ca[:, 1] <= 300 + side).all()
            diam.append(ca[:, 2])
        lam = expected(side) * len(counts)
        assert abs(sum(counts) - lam) < 4 * math.sqrt(lam)
        d = np.concatenate(diam)
        assert d.min() >= 2.0 and d.max() <= 12.0
        # Power law, slope 2: the share of craters >= 4 m
        share = (2.0 ** -2 - 6.0 ** -2) / (1.0 - 6.0 ** -2)
        assert np.mean(d >= 4.0) == pytest.approx(share, abs=4 * math.sqrt(share / d.size))


def test_rock_sizes_follow_golombek_rapp_and_fields_are_centred():
    k, dmin, dmax = 0.08, 0.3, 3.0
    dem = DEMTerrain(np.zeros((41, 41)), x0=1000.0, y0=-500.0, dx=5.0)  # 200 m square
    t = dem.with_detail(_spec(rocks={"enabled": True, "field_size_m": 120.0}), seed=5)
    (field,) = t.rock_fields
    assert (field["x"], field["y"], field["size"]) == (1100.0, -400.0, 120.0)
    ra = t.catalogue.rock_array
    assert (np.abs(ra[:, 0] - 1100.0) <= 60).all() and (np.abs(ra[:, 1] + 400.0) <= 60).all()
    q = 1.79 + 0.152 / k  # Golombek & Rapp (1997)
    for d in (dmin, 0.5, 1.0):
        frac = np.sum(np.pi * ra[ra[:, 2] >= d, 2] ** 2 / 4) / 120.0 ** 2
        assert frac == pytest.approx(k * (math.exp(-q * d) - math.exp(-q * dmax)), rel=0.15)
    # Rocks outside the region are dropped; too many rocks are refused.
    edge = dem.with_detail(_spec(rocks={"enabled": True, "field_size_m": 120.0,
                                        "field_x_m": 100.0}), seed=5)
    assert (edge.catalogue.rock_array[:, 0] <= 1200.0).all()
    assert 0.3 < len(edge.catalogue.rocks) / len(t.catalogue.rocks) < 0.7
    with pytest.raises(ConfigError, match="rocks expected"):
        RockSpec(field_size_m=5000.0)


# -- albedo, spec and serialisation -------------------------------------------

def test_albedo_map_constant_and_procedural():
    z = np.zeros((5, 6))
    amap = np.linspace(0.0, 1.2, 30).reshape(5, 6)
    dem = DEMTerrain(z, dx=2.0, albedo_map=amap)
    np.testing.assert_allclose(dem.albedo(np.array([2.0, 3.0]), np.array([2.0, 2.0])),
                               [amap[1, 1], 0.5 * (amap[1, 1] + amap[1, 2])])
    assert dem.albedo(10.0, 8.0) == 1.0  # clipped
    with pytest.raises(ConfigError, match="albedo_map shape"):
        DEMTerrain(z, albedo_map=amap[:4])
    assert DEMTerrain(z).albedo(1.0, 1.0) == 0.2
    assert DEMTerrain(z, albedo_value=0.3).albedo(1.0, 1.0) == 0.3
    proc = DEMTerrain(z, dx=500.0, detail=_spec(albedo_enabled=True, albedo_min=0.1,
                                                albedo_max=0.2))
    a = proc.albedo(*np.meshgrid(np.linspace(0, 2500, 60), np.linspace(0, 2000, 50)))
    assert a.min() >= 0.1 and a.max() <= 0.2 and a.std() > 0.005


def test_spec_toml_round_trip_and_errors(tmp_path):
    d = DEMDetailSpec().to_dict()
    assert d["noise"]["amplitude_m"] == "auto" and d["rocks"]["abundance"] == 0.08
    assert DEMDetailSpec.from_mapping(d) == DEMDetailSpec()
    (tmp_path / "d.toml").write_text('region_m = [0, 10, 0, 20]\n[noise]\namplitude_m = 0.1\n'
                                     'hurst = "auto"\n[craters]\ndensity_per_km2 = 50\n')
    s = DEMDetailSpec.from_toml(tmp_path / "d.toml")
    assert (s.noise.amplitude_m, s.noise.hurst, s.craters.density_per_km2) == (0.1, None, 50.0)
    assert s.region_m == (0.0, 10.0, 0.0, 20.0)
    assert DEMDetailSpec.from_mapping(s.to_dict()) == s
    with pytest.raises(ConfigError, match="unknown key 'amplitude'"):
        DEMDetailSpec.from_mapping({"noise": {"amplitude": 1}})
    with pytest.raises(ConfigError, match="craters.density_per_km2"):
        DEMDetailSpec.from_mapping({"craters": {"density_per_km2": -1}})
    with pytest.raises(ConfigError, match="region_m"):
        DEMDetailSpec(region_m=(0.0, -1.0, 0.0, 1.0))


def test_to_dict_and_rebuild():
    class Geo:
        def to_dict(self):
            return {"crs": "EPSG:104905"}

    z = np.cumsum(np.random.default_rng(7).normal(0, 0.5, (60, 60)), axis=0)
    spec = _spec(noise={"enabled": True}, craters={"enabled": True, "density_per_km2": 1e4},
                 rocks={"enabled": True, "field_size_m": 40.0})
    t = DEMTerrain(z, dx=2.0, detail=spec, seed=12, georef=Geo())
    t = t.with_catalogue(extra_rocks=[Rock(30.0, 30.0, 2.0, 1.2)])
    d = t.to_dict()
    assert (d["kind"], d["seed"], d["georef"]) == ("dem", 12, {"crs": "EPSG:104905"})
    assert d["detail"] == spec.to_dict() and len(d["planted"]["rocks"]) == 1
    back = DEMTerrain.from_dict(d, dem=DEMTerrain(z, dx=2.0))
    assert back.catalogue == t.catalogue
    g = np.linspace(1, 110, 40)
    assert np.array_equal(back.height(g[None, :], g[:, None]), t.height(g[None, :], g[:, None]))
    assert "rocks=" in repr(t) and t.rock_fields[0]["size"] == 40.0
    bare = DEMTerrain(z, dx=2.0)
    assert bare.to_dict() == {"kind": "dem", "seed": 0, "detail": None, "georef": None}
