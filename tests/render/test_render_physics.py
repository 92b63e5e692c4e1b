"""Rendering physics against analytic truth (rendered with Mitsuba for real, small sizes)."""

import json
import math

import numpy as np
import pytest
from _render_helpers import Plane, PlaneWithBlock, QuadrantAlbedo, make_frame

from landsafe.render import SensorRig, Sun, render_frame
from landsafe.render.bsdf import lunar_lambert_brdf
from landsafe.render.camera import render_radiance
from landsafe.render.lidar import render_lidar
from landsafe.render.radar import render_radar
from landsafe.render.scene import build_scene
from landsafe.terrain.frames import nadir_pose, pixel_directions, project_points, rays_world

SMALL = SensorRig.from_mapping({
    "camera": {"shape": [64, 64], "spp": 4},
    "lidar": {"shape": [40, 40]},
})
BUDGET = 150_000

PLANES = [Plane(0.0, 0.0, 0.0), Plane(0.18, -0.05, 3.0)]  # flat, ~10 deg tilt


@pytest.fixture(scope="module", params=[0, 1], ids=["flat", "tilted"])
def plane_scene(request):
    plane = PLANES[request.param]
    pose = nadir_pose([5.0, -7.0, 700.0], yaw=0.2, tilt=(0.03, -0.02))
    fs = build_scene(plane, pose, SMALL, ("radar", "lidar"), vertex_budget=BUDGET)
    return plane, pose, fs


def test_lidar_range_matches_ray_plane_distance(plane_scene):
    plane, pose, fs = plane_scene
    li = render_lidar(fs, pose, SMALL.lidar, rng=None)
    o, d = rays_world(pose, pixel_directions(SMALL.lidar.shape, SMALL.lidar.ray_fov_deg))
    truth = plane.ray_distance(o, d)
    assert np.isfinite(li["range"]).all()
    assert np.max(np.abs(li["range"] - truth)) < 1e-3
    # range along the ray, not z-depth: corner rays (5 deg off axis) are metres longer
    depth = (truth[..., None] * d) @ pose[:3, 2]
    assert np.max(np.abs(li["range"] - depth)) > 1.0


def test_noise_free_radar_range_matches_ray_plane_distance(plane_scene):
    plane, pose, fs = plane_scene
    ra = render_radar(fs, pose, SMALL.radar, rng=None)
    o, d = rays_world(pose, pixel_directions(SMALL.radar.shape, SMALL.radar.fov_deg))
    truth = plane.ray_distance(o, d)
    assert np.isfinite(ra["range"]).all()
    assert np.max(np.abs(ra["range"] - truth)) < 1e-3
    # the waveform peaks in the bin holding the range
    wf = ra["waveform"].reshape(100, -1)
    peak_r = ra["window_start"].ravel() + (wf.argmax(1) + 0.5) * SMALL.radar.bin_m
    assert np.max(np.abs(peak_r - truth.ravel())) < 2 * SMALL.radar.pulse_sigma_m


def test_radar_leading_edge_is_the_nearest_footprint_point():
    plane = PLANES[1]
    pose = nadir_pose([0.0, 0.0, 700.0])
    rig = SMALL.replace(radar={"estimator": "leading_edge"})
    fs = build_scene(plane, pose, rig, ("radar",), vertex_budget=BUDGET)
    le = render_radar(fs, pose, rig.radar, rng=None)["range"]
    pk = render_radar(fs, pose, SMALL.radar, rng=None)["range"]
    # the near edge of each 4.4 mrad footprint is closer than its centre, by more where
    # the beam meets the plane more obliquely (spread ~ R tan(local incidence))
    _, d = rays_world(pose, pixel_directions(rig.radar.shape, rig.radar.fov_deg))
    cos_loc = -(d @ plane.normal)
    spread = pk * np.tan(np.arccos(cos_loc)) * rig.radar.beamwidth_rad / 2
    gap = pk - le
    assert np.all(gap > 0)
    assert np.corrcoef(gap.ravel(), spread.ravel())[0, 1] > 0.9


@pytest.fixture(scope="module")
def lambert_plane_images():
    """Noise-free radiance of a Lambert plane under three sun elevations."""
    rig = SMALL.replace(camera={"bsdf": "lambert", "albedo": 0.3, "motion_blur": False})
    plane = Plane(0.0, 0.0, 0.0)
    pose = nadir_pose([0.0, 0.0, 120.0])
    out = {}
    for el in (20.0, 45.0, 75.0):
        fs = build_scene(plane, pose, rig, ("camera",), sun=Sun(el, 60.0), vertex_budget=BUDGET)
        out[el] = render_radiance(fs, pose, rig.camera, seed=1)
    return rig, out


def test_lambert_brightness_follows_cos_incidence(lambert_plane_images):
    rig, imgs = lambert_plane_images
    e = rig.camera.sun_irradiance
    for el, img in imgs.items():
        expected = rig.camera.albedo / math.pi * e * math.sin(math.radians(el))
        assert np.median(img) == pytest.approx(expected, rel=2e-3)
        assert np.std(img) / expected < 1e-3  # flat plane: uniform
    ratio = np.median(imgs[20.0]) / np.median(imgs[75.0])
    assert ratio == pytest.approx(math.sin(math.radians(20)) / math.sin(math.radians(75)), rel=2e-3)


def test_lambert_brightness_on_a_tilted_plane():
    rig = SMALL.replace(camera={"bsdf": "lambert", "albedo": 0.2, "motion_blur": False})
    plane = Plane(0.3, 0.0, 0.0)  # rises to the east
    sun = Sun(40.0, 90.0)  # from the east: faces the sun more
    pose = nadir_pose([0.0, 0.0, 100.0])
    fs = build_scene(plane, pose, rig, ("camera",), sun=sun, vertex_budget=BUDGET)
    img = render_radiance(fs, pose, rig.camera, seed=3)
    cos_i = float(plane.normal @ sun.direction)
    assert np.median(img) == pytest.approx(0.2 / math.pi * rig.camera.sun_irradiance * cos_i,
                                           rel=2e-3)


def test_lunar_lambert_bsdf_matches_the_formula():
    rig = SMALL.replace(camera={"bsdf": "lunar_lambert", "albedo": 0.25, "limb_darkening": 0.8})
    plane = Plane(0.0, 0.0, 0.0)
    sun = Sun(35.0, 200.0)
    pose = nadir_pose([0.0, 0.0, 100.0], tilt=(0.0, math.radians(30)))  # look 30 deg off nadir
    fs = build_scene(plane, pose, rig, ("camera",), sun=sun, vertex_budget=BUDGET)
    img = render_radiance(fs, pose, rig.camera, seed=2)
    _, d = rays_world(pose, pixel_directions(rig.camera.shape, rig.camera.fov_deg))
    mu = -d[..., 2]  # cos(emission) per pixel (flat ground)
    mu0 = math.sin(math.radians(35.0))
    f = lunar_lambert_brdf(mu0, mu, albedo=0.25, limb_darkening=0.8)
    expected = f * mu0 * rig.camera.sun_irradiance
    assert np.median(np.abs(img / expected - 1)) < 2e-3
    # Lommel-Seeliger part: brightness varies across the view, unlike Lambert
    assert img[:, -1].mean() / img[:, 0].mean() == pytest.approx(
        expected[:, -1].mean() / expected[:, 0].mean(), rel=3e-3)


def test_rock_shadow_length_is_height_over_tan_elevation():
    h, side, el = 1.5, 2.0, 30.0
    terrain = PlaneWithBlock(side=side, h=h)
    rig = SMALL.replace(camera={"bsdf": "lambert", "shape": (96, 96), "motion_blur": False})
    pose = nadir_pose([0.0, 0.0, 90.0])  # footprint ~15.7 m, ~0.16 m per pixel
    frame = make_frame(pose, active=("camera",))
    sun = Sun(el, 90.0)  # from the east: the shadow falls to the west (-x)
    obs = render_frame(terrain, frame, rig, sun, seed=0, noise=False, vertex_budget=BUDGET)
    rad = obs.truth["camera_radiance"]
    pts = obs.truth["camera_points"]
    gsd = float(np.median(np.diff(pts[48, :, 0])))
    lit = np.median(rad)
    rows = np.abs(pts[:, 48, 1]) < side / 4  # rows crossing the block's middle
    shadow = (rad < 0.5 * lit) & rows[:, None] & (pts[..., 0] < -side / 2 + gsd)
    west_tip = pts[..., 0][shadow].min()
    length = (-side / 2) - west_tip
    assert length == pytest.approx(h / math.tan(math.radians(el)), abs=gsd)
    # the hazard mask marks the pixels within the rock's catalogued diameter
    rock = obs.truth["hazards"]["camera"]["rock"]
    r = np.hypot(pts[..., 0], pts[..., 1])
    assert rock[r < side / 2 - gsd].all() and not rock[r > side / 2 + gsd].any()


def test_image_orientation_matches_pixel_rays():
    """Mitsuba's camera (mitsuba_to_world) and pixel_directions agree pixel by pixel."""
    terrain = QuadrantAlbedo()
    rig = SMALL.replace(camera={"bsdf": "lambert", "motion_blur": False})
    pose = nadir_pose([3.0, -2.0, 150.0], yaw=0.4, tilt=(0.05, -0.03))
    frame = make_frame(pose, active=("camera",))
    obs = render_frame(terrain, frame, rig, Sun(60.0, 10.0), seed=0, noise=False,
                       vertex_budget=BUDGET)
    pts = obs.truth["camera_points"]
    bright_truth = (pts[..., 0] > 0) & (pts[..., 1] > 0)
    bright_img = obs.camera > 0.5 * obs.camera.max()
    assert bright_truth.mean() > 0.1 and (~bright_truth).mean() > 0.1
    assert (bright_img == bright_truth).mean() > 0.97
    # a nadir map image: the bright north-east quadrant is top right
    pose0 = nadir_pose([0.0, 0.0, 150.0])
    r, c, _ = project_points(pose0, np.array([[10.0, 10.0, 0.0]]), rig.camera.shape,
                             rig.camera.fov_deg)
    assert r[0] < 32 and c[0] > 32


def test_sensors_outside_their_range_limits_return_nothing():
    plane = Plane(0.0, 0.0, 0.0)
    # radar above its 10 km limit, lidar above 1.5 km, radar below 100 m
    hi = make_frame(nadir_pose([0, 0, 12000.0]), active=("radar", "lidar"))
    obs = render_frame(plane, hi, SMALL, Sun(30.0, 135.0), seed=0, vertex_budget=BUDGET)
    assert np.isnan(obs.radar_range).all() and np.isnan(obs.lidar_range).all()
    assert np.isnan(obs.camera).all() and obs.camera_counts is None  # inactive
    mid = make_frame(nadir_pose([0, 0, 1600.0]), active=("radar", "lidar"))
    obs = render_frame(plane, mid, SMALL, Sun(30.0, 135.0), seed=0, vertex_budget=BUDGET)
    assert np.isnan(obs.lidar_range).all() and np.isfinite(obs.radar_range).all()
    # the camera above its 8 km limit, even if asked to be active
    far = make_frame(nadir_pose([0, 0, 8300.0]), active=("camera",))
    obs = render_frame(plane, far, SMALL, Sun(30.0, 135.0), seed=0, vertex_budget=BUDGET)
    assert np.isnan(obs.camera).all() and not obs.camera_counts.any()
    low = make_frame(nadir_pose([0, 0, 60.0]), active=("radar", "lidar"))
    obs = render_frame(plane, low, SMALL, Sun(30.0, 135.0), seed=0, vertex_budget=BUDGET)
    assert np.isnan(obs.radar_range).all() and np.isfinite(obs.lidar_range).mean() > 0.9


@pytest.fixture(scope="module")
def seeded_renders():
    terrain = PlaneWithBlock(side=3.0, h=1.0, c=2.0)
    true = nadir_pose([1.0, 1.0, 150.0], tilt=(0.02, 0.01))
    nav = nadir_pose([4.0, -3.0, 151.0], tilt=(0.025, 0.0))
    frame = make_frame(true, nav_pose=nav, angular_rate=(0.01, -0.02, 0.0), ground_z=2.0)
    kw = dict(vertex_budget=BUDGET)
    a = render_frame(terrain, frame, SMALL, Sun(40, 100), seed=11, **kw)
    b = render_frame(terrain, frame, SMALL, Sun(40, 100), seed=11, **kw)
    c = render_frame(terrain, frame, SMALL, Sun(40, 100), seed=12, **kw)
    return terrain, frame, a, b, c


def test_same_seed_gives_identical_arrays(seeded_renders):
    _, _, a, b, _ = seeded_renders
    for k, v in a.arrays().items():
        assert np.array_equal(v, b.arrays()[k], equal_nan=True), k
    assert json.dumps(a.meta) == json.dumps(b.meta)


def test_other_noise_seed_changes_only_the_noise(seeded_renders):
    _, _, a, _, c = seeded_renders
    for k, v in a.truth_arrays().items():
        if k != "camera_radiance":  # antialiasing samples come from the camera stream
            assert np.array_equal(v, c.truth_arrays()[k], equal_nan=True), k
    # antialiasing noise only: edge pixels of the block differ, the rest agree
    same = np.isclose(a.truth["camera_radiance"], c.truth["camera_radiance"], rtol=0.01)
    assert same.mean() > 0.95
    both = np.isfinite(a.lidar_range) & np.isfinite(c.lidar_range)
    diff = (a.lidar_range - c.lidar_range)[both]
    assert np.std(diff) == pytest.approx(math.sqrt(2) * SMALL.lidar.range_sigma_m, rel=0.15)
    assert not np.array_equal(a.camera_counts, c.camera_counts)
    # shot + read noise of the expected size, not a different scene
    cam = SMALL.camera
    t_exp = a.meta["sensors"]["camera"]["exposure_s"]
    e = a.truth["camera_radiance"] * cam.responsivity * t_exp  # mean electrons
    lit = e > 0.2 * e.max()
    both_same = same & lit
    sigma = np.sqrt(2 * (e + cam.read_noise_e**2)) / (cam.responsivity * t_exp)
    z = ((a.camera - c.camera) / sigma)[both_same]
    assert np.std(z) == pytest.approx(1.0, rel=0.1)
    assert np.nanmax(np.abs(a.radar_range - c.radar_range)) < 0.05


def _numeric_lists(obj):
    """Every nested list of numbers in a JSON value, as arrays (each row of a matrix too)."""
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numeric_lists(v)
    elif isinstance(obj, list):
        try:
            arr = np.asarray(obj, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is not None and arr.ndim >= 1:
            yield arr
        for v in obj:
            yield from _numeric_lists(v)


def test_camera_renders_on_true_pose_and_meta_carries_nav_pose(seeded_renders):
    terrain, frame, a, _, _ = seeded_renders
    assert np.allclose(np.asarray(a.meta["nav_pose"]), frame.nav_pose)
    assert not np.allclose(np.asarray(a.meta["nav_pose"]), frame.pose)
    assert np.allclose(a.truth["pose"], frame.pose)
    text = json.dumps(a.meta)  # JSON-able
    assert "truth" not in a.meta and "pose" not in a.meta
    assert set(a.meta) >= {"index", "time", "altitude", "tier", "active", "nav_pose",
                           "angular_rate", "sun", "sensors"}
    # the true pose, its rotation or its position appear nowhere among the meta's numbers
    for leaf in _numeric_lists(json.loads(text)):
        for secret in (frame.pose, frame.pose[:3, :3], frame.pose[:3, 3]):
            assert not (leaf.shape == secret.shape and np.allclose(leaf, secret, atol=1e-6))
    # the image is the true-pose render, not the nav-pose one
    fs = build_scene(terrain, frame.pose, SMALL, frame.active, sun=Sun(40, 100),
                     vertex_budget=BUDGET)
    rig = SMALL.replace(camera={"motion_blur": False})
    on_true = render_radiance(fs, frame.pose, rig.camera, seed=5)
    on_nav = render_radiance(fs, frame.nav_pose, rig.camera, seed=5)
    obs = a.truth["camera_radiance"]
    err_true = np.abs(obs - on_true).mean()
    err_nav = np.abs(obs - on_nav).mean()
    assert err_true < 0.2 * err_nav


def test_new_frames_reuse_compiled_kernels(mi):
    """Poses, sun, mesh extent and seeds are data, not kernel literals (no recompiles)."""
    import drjit as dr

    rig = SMALL.replace(camera={"shape": (32, 32)}, lidar={"shape": (20, 20)})
    sizes = {32 * 32 * rig.camera.spp: "camera", 20 * 20: "lidar"}
    per_frame = []
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        for i in range(3):
            dr.kernel_history()  # clear
            frame = make_frame(nadir_pose([3.0 * i, -i, 400.0 + 37 * i], yaw=0.1 * i,
                                          tilt=(0.01 * i, 0.02)))
            render_frame(Plane(0.01 * i, 0.02, i), frame, rig, Sun(30 + 7 * i, 40 * i),
                         seed=i, vertex_budget=20_000 + 5000 * i)
            hist = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
            per_frame.append({(sizes[k["size"]], k["hash"]) for k in hist if k["size"] in sizes})
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert {s for s, _ in per_frame[0]} == {"camera", "lidar"}
    assert per_frame[0] == per_frame[1] == per_frame[2]


def test_nested_patches_are_watertight():
    """Coarse + fine patches (camera footprint in the 66 deg lidar snapshot) leave no gaps."""
    class Bumps(Plane):
        def height(self, x, y):
            return 1.0 + 0.6 * np.sin(np.asarray(x) / 0.9) * np.cos(np.asarray(y) / 1.3)

    terrain = Bumps()  # curved everywhere: the fine border is not on the coarse edges
    rig = SensorRig.from_mapping({"camera": {"shape": [512, 512]}, "lidar": {"scan_fov_deg": 0}})
    pose = nadir_pose([0.4, -0.3, 300.0], yaw=0.3)
    fs = build_scene(terrain, pose, rig, ("camera", "lidar"), vertex_budget=60_000)
    kinds = [p.kind for p in fs.mesh.patches]
    assert kinds == ["coarse", "fine"]
    fine, coarse = fs.mesh.patches[1], fs.mesh.patches[0]
    x0, y0, x1, y1 = fine.bbox
    # a dense grid of rays over a fine-patch corner: both patches and both seams,
    # at generic positions (a ray exactly on the seam line may still slip through)
    m = 3 * coarse.spacing
    gx, gy = np.meshgrid(np.linspace(x0 - m, x0 + m, 300), np.linspace(y1 - m, y1 + m, 300))
    targets = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], 1)
    d = targets - pose[:3, 3]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = fs.cast(pose[:3, 3], d)
    assert hits.valid.all()
    assert np.max(np.abs(hits.points[:, 2] - 1.0)) < 0.6 + 1e-3


def test_terrain_not_covering_the_view_is_a_clear_error():
    from landsafe.terrain.config import LandsafeError

    class Island(Plane):
        def height(self, x, y):
            return np.where(np.abs(np.asarray(x)) < 50.0, 0.0, np.nan)

    with pytest.raises(LandsafeError, match="not finite over the sensors' window"):
        build_scene(Island(), nadir_pose([0.0, 0.0, 1000.0]), SMALL, ("lidar",))  # 126 m scan
