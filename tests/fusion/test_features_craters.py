"""Crater detector on synthetic shaded bowls (numpy shading with cast shadows)."""

import numpy as np
import pytest
from _features_helpers import bowl_crater, shade

from landsafe.fusion import detect_craters
from landsafe.fusion.craters import Crater, crater_map
from landsafe.terrain.config import ConfigError

N, GSD = 384, 1.0


@pytest.fixture(scope="module")
def crater_field():
    rng = np.random.default_rng(3)
    z = np.zeros((N, N))
    truth = []
    while len(truth) < 7:
        d = rng.uniform(12, 50)
        r, c = rng.uniform(35, N - 35, 2)
        if all(np.hypot(r - a, c - b) > 0.9 * (d + e) + 5 for a, b, e in truth):
            truth.append((r, c, d))
            bowl_crater(z, GSD, r, c, d)
    return z, truth


def _match(found, truth):
    hits = []
    for r, c, d in truth:
        near = [q for q in found if np.hypot(q.row - r, q.col - c) < 0.25 * d]
        hits.append(near[0] if near else None)
    return hits


@pytest.mark.parametrize(("az", "el"), [(30.0, 30.0), (135.0, 20.0), (250.0, 45.0)])
def test_finds_every_crater_with_centre_and_size(crater_field, az, el):
    z, truth = crater_field
    img = shade(z, GSD, az, el) + np.random.default_rng(1).normal(0, 0.01, z.shape)
    found = detect_craters(img, np.radians(az), np.radians(el), GSD)
    hits = _match(found, truth)
    assert all(h is not None for h in hits)  # recall 1
    assert len(found) == len(truth)  # precision 1: nothing on the plains
    for (r, c, d), h in zip(truth, hits, strict=True):
        assert np.hypot(h.row - r, h.col - c) < 1.5
        assert h.a == pytest.approx(d / 2, rel=0.15)
        assert h.b == pytest.approx(d / 2, rel=0.2)
        assert h.diameter_m == pytest.approx(d * GSD, rel=0.15)


def test_pairing_uses_the_sun_direction():
    """A mound is a crater turned inside out: the sun direction tells them apart."""
    z = np.zeros((256, 256))
    for r, c, d in [(64, 64, 30), (64, 180, 45), (180, 70, 20), (185, 185, 40)]:
        bowl_crater(z, GSD, r, c, d, rim_ratio=0.0)
    img = shade(z, GSD, 30.0, 30.0)
    assert len(detect_craters(img, np.radians(30.0), np.radians(30.0), GSD)) == 4
    sun = np.radians(30.0), np.radians(30.0)
    # told the sun is opposite
    assert detect_craters(img, np.radians(210.0), np.radians(30.0), GSD) == []
    assert detect_craters(shade(-z, GSD, 30.0, 30.0), *sun, GSD) == []  # mounds


def test_flat_noisy_image_has_no_craters():
    img = 1.0 + np.random.default_rng(0).normal(0, 0.05, (200, 200))
    assert detect_craters(img, np.radians(45.0), np.radians(30.0), 1.0) == []
    assert detect_craters(np.full((50, 50), np.nan), np.radians(45.0), np.radians(30.0), 1.0) == []


def test_crater_map_is_eq4_ellipse():
    c = Crater(row=50.0, col=60.0, a=20.0, b=10.0, theta=np.radians(30.0), diameter_m=0, score=1)
    m = crater_map([c], (100, 120))
    assert m.sum() == pytest.approx(np.pi * 20 * 10, rel=0.02)
    # a point 19 px along the major axis is inside, 11 px along the minor axis is not
    t = np.radians(30.0)
    r, col = 50 + 19 * np.sin(t), 60 + 19 * np.cos(t)
    assert m[int(r), int(col)]
    r, col = 50 + 11 * np.cos(t), 60 - 11 * np.sin(t)
    assert not m[int(r), int(col)]


def test_crater_map_margin_grows_both_axes():
    c = Crater(row=50.0, col=60.0, a=20.0, b=10.0, theta=np.radians(30.0), diameter_m=0, score=1)
    m = crater_map([c], (100, 120), margin_px=4.0)
    assert m.sum() == pytest.approx(np.pi * 24 * 14, rel=0.02)
    assert m[crater_map([c], (100, 120))].all()
    t = np.radians(30.0)  # 13 px along the minor axis: outside Eq. 4, inside with the margin
    assert m[int(50 + 13 * np.cos(t)), int(60 - 13 * np.sin(t))]


def test_bad_inputs_raise():
    with pytest.raises(ConfigError, match="sun_elevation"):
        detect_craters(np.ones((10, 10)), np.radians(0.0), np.radians(95.0), 1.0)
    with pytest.raises(ConfigError, match="gsd"):
        detect_craters(np.ones((10, 10)), np.radians(0.0), np.radians(30.0), 0.0)
    with pytest.raises(ConfigError, match="shape"):
        detect_craters(np.ones(10), np.radians(0.0), np.radians(30.0), 1.0)


def test_rock_field_is_not_a_crater_field():
    """Domes (rocks) in a row along the sun: a shadow next to the next rock's lit face.

    The pair looks like a crater's shadow and far-wall highlight; the shadow's
    sun-side edge curving around the lit rock (not bulging like a rim) gives it away.
    """
    rng = np.random.default_rng(5)
    n, gsd = 320, 0.2
    z = np.zeros((n, n))
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    for _ in range(40):
        r0, c0 = rng.uniform(10, n - 10, 2)
        rad = rng.uniform(3, 9)
        z = np.maximum(z, 0.8 * gsd * np.sqrt(np.clip(rad**2 - (yy - r0) ** 2 - (xx - c0) ** 2,
                                                      0, None)))
    total_without = 0
    for az, el in [(30.0, 30.0), (135.0, 25.0), (250.0, 40.0)]:
        img = shade(z, gsd, az, el)
        sun = np.radians(az), np.radians(el)
        assert len(detect_craters(img, *sun, gsd)) <= 1
        total_without += len(detect_craters(img, *sun, gsd, min_rim_curvature=-np.inf))
    assert total_without >= 6  # the curvature test is what removes them


def _fbm(seed, n, hurst=0.66, std_m=0.5):
    """Fractional Brownian surface (spectral synthesis), height std ``std_m``."""
    rng = np.random.default_rng(seed)
    k2 = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.fftfreq(n)[None, :] ** 2
    k2[0, 0] = 1.0
    spec = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) * k2 ** (-(hurst + 1) / 2)
    spec[0, 0] = 0.0
    z = np.real(np.fft.ifft2(spec))
    return z * (std_m / z.std())


def test_rough_low_sun_terrain_gives_few_craters_and_keeps_the_real_one():
    """Rough fBm terrain under a 21 deg sun (landsafe issue 11): the self-shadows of
    its facets merge into ragged regions that pair with the next lit slope like
    craters.  A crater's shadow is one solid crescent spanning its rim; the ragged
    ones are dropped, the real 12 m bowl is still found."""
    n, gsd, az, el = 256, 0.25, 30.0, 21.0
    z = _fbm(2, n)
    bowl_crater(z, gsd, 128, 128, 12.0)
    img = shade(z, gsd, az, el) + np.random.default_rng(1).normal(0, 0.01, (n, n))
    args = (img, np.radians(az), np.radians(el), gsd)
    old = detect_craters(*args, min_shadow_fill=0.0, min_shadow_span=0.0)
    new = detect_craters(*args)
    assert len(old) >= 15  # the mechanism: without the shape tests it fires everywhere
    assert len(new) <= 4
    hit = [c for c in new if np.hypot(c.row - 128, c.col - 128) < 8]
    assert len(hit) == 1 and hit[0].diameter_m == pytest.approx(12.0, rel=0.15)
