"""Rock detector on synthetic box rocks with numpy-cast shadows."""

import numpy as np
import pytest
from _features_helpers import bowl_crater, box_rock, shade, supersampled

from landsafe.fusion import detect_rocks
from landsafe.fusion.rocks import Rock, rock_map

N, GSD = 240, 0.1
# (row, col, half width px, height m): rocks 4-10 px wide, 0.2-1.0 m tall, well apart
ROCKS = [(40 + 53 * (k // 4), 40 + 53 * (k % 4), 2 + k % 4, 0.2 + 0.07 * k) for k in range(12)]


def _scene(az, el, extra=None):
    def make(shape, f):
        z = np.zeros(shape)
        for r, c, half, h in ROCKS:
            box_rock(z, r * f, c * f, half * f, h)
        if extra:
            extra(z, f)
        return shade(z, GSD / f, az, el)

    return supersampled(make, (N, N), 6)


@pytest.mark.parametrize(("az", "el"), [(30.0, 30.0), (200.0, 35.0), (100.0, 20.0)])
def test_heights_from_shadow_length_within_15_percent(az, el):
    img = _scene(az, el) + np.random.default_rng(2).normal(0, 0.01, (N, N))
    rocks = detect_rocks(img, np.radians(az), np.radians(el), GSD)
    assert len(rocks) == len(ROCKS)
    for r, c, half, h in ROCKS:
        near = min(rocks, key=lambda q: np.hypot(q.row - r, q.col - c))
        assert np.hypot(near.row - r, near.col - c) < half + 2.0  # located at the rock
        assert near.height == pytest.approx(h, rel=0.15)
        # across the sun direction a square's shadow is 1 to sqrt(2) side lengths wide
        assert 2 * half - 1.5 <= near.width_px <= 2 * half * np.sqrt(2) + 1.5


def test_height_scales_with_tan_elevation():
    """Same rocks, two sun elevations: the shadow shrinks, the height estimate does not."""
    low = detect_rocks(_scene(0.0, 25.0), np.radians(0.0), np.radians(25.0), GSD)
    high = detect_rocks(_scene(0.0, 40.0), np.radians(0.0), np.radians(40.0), GSD)
    lo = {(round(q.row / 53), round(q.col / 53)): q for q in low}
    hi = {(round(q.row / 53), round(q.col / 53)): q for q in high}
    common = set(lo) & set(hi)
    assert len(common) >= 10
    for key in common:
        assert lo[key].shadow_length_px > hi[key].shadow_length_px
        assert lo[key].height == pytest.approx(hi[key].height, rel=0.15)


def test_crater_shadows_are_not_rocks():
    def crater(z, f):
        bowl_crater(z, GSD / f, 120 * f, 120 * f, 4.0)  # a 4 m crater between the rocks

    rocks = detect_rocks(_scene(30.0, 30.0, crater), np.radians(30.0), np.radians(30.0), GSD)
    assert not any(np.hypot(q.row - 120, q.col - 120) < 20 for q in rocks)
    assert len(rocks) == len(ROCKS)


def test_only_crater_wall_shadows_give_no_rocks():
    """Regression: every shadow is a crater wall -> [] (used to raise in np.concatenate)."""

    def make(shape, f):
        z = np.zeros(shape)
        bowl_crater(z, GSD / f, 120 * f, 120 * f, 4.0)  # one 4 m crater, no rocks
        return shade(z, GSD / f, 30.0, 30.0)

    img = supersampled(make, (N, N), 4)
    sun_az, sun_el = np.radians(30.0), np.radians(30.0)
    kept = detect_rocks(img, sun_az, sun_el, GSD, keep_crater_shadows=True)
    assert kept and all(np.hypot(q.row - 120, q.col - 120) < 30 for q in kept)  # its wall
    assert detect_rocks(img, sun_az, sun_el, GSD) == []


def test_flat_image_no_rocks_and_rock_map():
    assert detect_rocks(np.ones((64, 64)), np.radians(10.0), np.radians(30.0), 0.1) == []
    rocks = [Rock(10.0, 10.0, 0.8, 6.0, 5.0), Rock(40.0, 40.0, 0.2, 6.0, 2.0)]
    m = rock_map(rocks, (64, 64), min_height=0.5)
    assert m[10, 10] and not m[40, 40]  # only the rock above the limit (Eq. 5)
    assert m.sum() == pytest.approx(np.pi * 9, abs=6)


def test_rock_map_margin_widens_each_disk():
    rocks = [Rock(20.0, 20.0, 0.8, 6.0, 5.0), Rock(50.0, 50.0, 0.9, 4.0, 5.0)]
    m = rock_map(rocks, (80, 80), min_height=0.5, margin_px=[5.0, 2.0])
    a = m[:35, :35].sum()
    b = m[40:, 40:].sum()
    assert a == pytest.approx(np.pi * 8**2, rel=0.05)  # radius 3 + 5
    assert b == pytest.approx(np.pi * 4**2, rel=0.1)  # radius 2 + 2
    assert m[20, 27] and not m[20, 29]
    assert np.array_equal(rock_map(rocks, (80, 80), margin_px=0.0), rock_map(rocks, (80, 80)))


def test_terrain_ridge_self_shadow_under_low_sun_is_not_a_rock():
    """A low ridge across the sun casts a wide, short shadow that reads as 0.6 m.

    Rough terrain under a low sun (landsafe issue 11): the shadow's length
    implies a 0.6 m "rock" but it is ~5 m wide, far flatter than any rock
    (height / width ~0.12 < 0.2).  The box rock next to it is still found.
    """
    def make(shape, f):
        yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]] * (GSD / f)
        z = 0.6 * np.exp(-0.5 * (((xx - 8.0) / 0.6) ** 2 + ((yy - 12.0) / 1.5) ** 2))
        box_rock(z, 120 * f, 180 * f, 4 * f, 0.8)
        return shade(z, GSD / f, 0.0, 20.0)

    img = supersampled(make, (N, N), 4) + np.random.default_rng(2).normal(0, 0.01, (N, N))
    el = np.radians(20.0)
    ridge = [q for q in detect_rocks(img, 0.0, el, GSD, min_height_width_ratio=0.0)
             if abs(q.col - 90) < 15]
    assert ridge and ridge[0].height > 0.5  # the mechanism: without the test it is "tall"
    assert ridge[0].width_px > 30
    rocks = detect_rocks(img, 0.0, el, GSD)
    assert not any(abs(q.col - 90) < 15 and q.height > 0.5 for q in rocks)
    real = [q for q in rocks if np.hypot(q.row - 120, q.col - 180) < 6]
    assert len(real) == 1 and real[0].height == pytest.approx(0.8, rel=0.15)


def test_short_dark_speck_under_high_sun_is_capped_at_its_width():
    """Under a high sun ``tan(elevation)`` makes metres of a few dark pixels; a dark run
    no longer than it is wide is capped at the width (a sphere stands as tall as wide)."""
    img = np.ones((N, N))
    img[100:106, 100:103] = 0.05  # 3 px along the anti-sun (-col) axis, 6 px across it
    el = np.radians(75.0)
    raw = detect_rocks(img, 0.0, el, GSD, max_height_width_ratio=np.inf)
    capped = detect_rocks(img, 0.0, el, GSD)
    assert len(raw) == len(capped) == 1
    assert raw[0].height > 1.0  # ~3 px * 0.1 m * tan(75 deg)
    assert capped[0].height <= capped[0].width_px * GSD + 1e-9
