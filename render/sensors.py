"""Sensor specifications: the rig of the paper's Table 1 as validated data.

Table 1 of the paper (radar / camera / lidar)::

    Min. range    100 m        0 m            0.5 m
    Max. range    10 km        8 km           1.5 km
    Resolution    4.4 m @ 1 km 0.025 m @ 10 m 1.25 mrad / pixel
    FOV           24 deg       10 deg         66 deg
    Image size    10 x 10      1024 x 1024    100 x 100

The table is not self-consistent (DESIGN.md): 66 deg over 100 lidar pixels is
11.5 mrad per pixel, not 1.25 mrad, and 10 deg over 1024 camera pixels is
0.17 mrad (1.7 mm at 10 m), not 2.5 mrad (25 mm at 10 m).

**Which number wins.** The field of view, the image size and the range limits
win: they define the pixel rays (``pixel_directions(shape, fov_deg)``; the
lidar's rays span its scan, ``ray_fov_deg``) and the tiers, so the pixel
pitch is derived (``ifov_rad``). The "resolution" row is kept where it has a
physical reading that does not contradict the rest:

* radar: 4.4 m at 1 km is the *beam width* (4.4 mrad full width) of each of
  the 10 x 10 beams, which are spaced 2.4 deg apart (a phased array of narrow
  beams, not a contiguous image);
* lidar: 1.25 mrad per pixel over the 100 x 100 image is a **7.2 deg scan**
  (``scan_fov_deg``; 100 x 1.25 mrad = 7.16 deg), pointed within the 66 deg
  *field of regard* (``fov_deg``). DESIGN.md first read the 66 deg as a
  snapshot (11.5 mrad pitch, 2-10 m point spacing in tier 3: the lidar could
  not see a 4 m landing footprint). The paper's text says the lidar has
  "very high resolution" and is there to detect rocks at low altitude, which
  only the scan reading gives (0.19 m at 150 m, 1.0 m at 800 m). The scan is
  centred on the boresight (``pointing = "boresight"``), where the safety
  grid is. ``scan_fov_deg = 0`` restores the 66 deg snapshot reading, whose
  1.25 mrad is then the per-spot beam divergence only (``beam_divergence_mrad``
  is recorded in both readings);
* camera: 25 mm at 10 m is recorded as ``table_resolution_m_at_10m`` and not
  used (it would be a 15-pixel blur).

Every figure is configurable (TOML ``render/data/rig.toml`` holds the
defaults; :meth:`SensorRig.from_mapping` validates overrides).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources

from landsafe.terrain.bodies import body as body_preset
from landsafe.terrain.config import (
    ConfigError,
    bounds,
    choices,
    from_mapping,
    load_toml,
    to_mapping,
    validate,
)
from landsafe.terrain.tables import SENSORS, TIER_FLOORS_M, TIER_SENSORS, tier_of_altitude

__all__ = ["RadarSpec", "CameraSpec", "LidarSpec", "TierSpec", "SensorRig", "SENSORS",
           "MITSUBA_PASS_LIMIT", "mitsuba_passes"]

#: Most samples Mitsuba's JIT variants render in one pass (one wavefront): 2^32 - 1.
MITSUBA_PASS_LIMIT = 0xFFFFFFFF


def mitsuba_passes(pixels: int, spp: int) -> tuple[int, int]:
    """(passes, samples per pixel and pass) Mitsuba renders ``pixels`` at ``spp`` in.

    Mitsuba 3's ``SamplingIntegrator::render`` (JIT variants) splits a wavefront of
    more than :data:`MITSUBA_PASS_LIMIT` samples into ``n = ceil(pixels * spp /
    limit)`` passes of ``spp // n`` samples per pixel, and its sampler refuses a
    ``sample_count`` that is not a multiple of that ("sample_count should be a
    multiple of samples_per_wavefront"): ``spp % per_pass == 0`` is renderable.
    """
    total = int(pixels) * int(spp)
    if total <= MITSUBA_PASS_LIMIT:
        return 1, int(spp)
    n = -(-total // MITSUBA_PASS_LIMIT)
    return n, int(spp) // n


def _renderable_spp(pixels: int, spp: int) -> bool:
    _, per_pass = mitsuba_passes(pixels, spp)
    return per_pass >= 1 and spp % per_pass == 0



def _check_shape(name: str, shape) -> tuple[int, int]:
    if len(shape) != 2 or any(int(s) != s or s < 1 or s > 8192 for s in shape):
        raise ConfigError(f"{name}.shape = {list(shape)!r}: expected [rows, cols], 1..8192")
    return (int(shape[0]), int(shape[1]))


def _centre_pitch(fov_deg: float, cols: int) -> float:
    """Angular pitch of the central pixel of the pinhole model, radians."""
    return 2.0 * math.tan(math.radians(fov_deg) / 2.0) / cols


def _check_range(name: str, lo: float, hi: float) -> None:
    if not lo < hi:
        raise ConfigError(
            f"{name}.range_min = {lo!r}, range_max = {hi!r}: expected range_min < range_max"
        )


class _Sensor:
    """What the three sensor specs share: checks, pitch, ground sample, dict form.

    Subclasses are frozen dataclasses with ``range_min``, ``range_max``,
    ``fov_deg`` and ``shape`` fields and a ``name`` class attribute.
    """

    name = "sensor"

    def __post_init__(self):
        object.__setattr__(self, "shape", _check_shape(self.name, self.shape))
        validate(self, _path=self.name)
        _check_range(self.name, self.range_min, self.range_max)

    @property
    def ray_fov_deg(self) -> float:
        """Full angle the pixel rays span across the columns, degrees (``fov_deg``)."""
        return self.fov_deg

    @property
    def ifov_rad(self) -> float:
        """Pixel (beam, scan) pitch at the centre of the image, radians (from FOV and size)."""
        return _centre_pitch(self.ray_fov_deg, self.shape[1])

    def gsd(self, range_m: float) -> float:
        """Ground sample distance at ``range_m`` (m): the scale to mesh at."""
        return range_m * self.ifov_rad

    def to_dict(self) -> dict:
        d = to_mapping(self)
        d["shape"] = list(self.shape)
        return d

    def meta(self) -> dict:
        """Onboard description of the rays as rendered (JSON-able).

        The config fields plus ``ifov_rad``; ``fov_deg`` and ``shape`` give the
        pixel rays ``pixel_directions(shape, fov_deg)`` in the sensor frame.
        """
        d = self.to_dict()
        d["ifov_rad"] = self.ifov_rad
        return d


@dataclass(frozen=True)
class RadarSpec(_Sensor):
    """Phased-array terrain radar (Table 1, first column).

    Each of the ``shape`` beams points along ``pixel_directions(shape,
    fov_deg)``; its footprint (full width ``beamwidth_mrad``) is sampled with
    ``subrays`` sub-rays (a square grid clipped to the beam disc, Gaussian
    weighted). Returns are binned into a range waveform of ``n_bins`` bins of
    ``bin_m`` metres (time bins of ``2 bin_m / c``) and the range is read from
    the waveform (see :mod:`landsafe.render.radar`).
    """

    range_min: float = field(default=100.0, metadata=bounds(0.0, 1e6, doc="m"))
    range_max: float = field(default=10000.0, metadata=bounds(0.0, 1e6, doc="m"))
    fov_deg: float = field(default=24.0, metadata=bounds(0.01, 170.0))
    shape: tuple[int, int] = (10, 10)
    beamwidth_mrad: float = field(
        default=4.4, metadata=bounds(0.01, 500.0, doc="full beam width; 4.4 m at 1 km")
    )
    subrays: int = field(default=64, metadata=bounds(1, 4096, doc="sub-rays per beam"))
    bin_m: float = field(default=0.25, metadata=bounds(1e-4, 100.0, doc="range bin, m"))
    n_bins: int = field(default=256, metadata=bounds(8, 65536))
    pulse_sigma_m: float = field(
        default=0.5, metadata=bounds(1e-4, 100.0, doc="range std of the pulse shape")
    )
    snr_db_at_1km: float = field(
        default=90.0, metadata=bounds(-50.0, 200.0, doc="peak amplitude SNR (dB), nadir 1 km")
    )
    noise: bool = True
    estimator: str = field(default="peak", metadata=choices("peak", "leading_edge"))

    name = "radar"

    @property
    def beamwidth_rad(self) -> float:
        return self.beamwidth_mrad * 1e-3

    def gsd(self, range_m: float) -> float:
        """Ground spacing of the sub-rays at ``range_m`` (m): the scale to mesh at."""
        side = max(1.0, math.sqrt(self.subrays * 4.0 / math.pi))
        return range_m * self.beamwidth_rad / side


@dataclass(frozen=True)
class CameraSpec(_Sensor):
    """Mars descent imager (Table 1, second column) and its detector model.

    The image is rendered in radiance units (W m^-2 sr^-1 for a sun of
    ``sun_irradiance`` W m^-2), turned into electrons by
    ``responsivity * exposure_s`` (auto-exposure picks ``exposure_s`` so that
    the 99.5th percentile reaches ``target_fill`` of the full well), then
    photon shot noise (Poisson), read noise (Gaussian, electrons) and
    quantisation to ``bit_depth`` bits with ``full_well / (2**bit_depth - 1)``
    electrons per count.
    """

    range_min: float = field(default=0.0, metadata=bounds(0.0, 1e6, doc="m"))
    range_max: float = field(default=8000.0, metadata=bounds(0.0, 1e6, doc="m"))
    fov_deg: float = field(default=10.0, metadata=bounds(0.01, 170.0))
    shape: tuple[int, int] = (1024, 1024)
    table_resolution_m_at_10m: float = field(default=0.025, metadata=bounds(0.0, 100.0))
    spp: int = field(default=4, metadata=bounds(1, 1024, doc="samples per pixel"))
    bsdf: str = field(default="lunar_lambert", metadata=choices("lambert", "lunar_lambert"))
    albedo: float = field(
        default=0.25, metadata=bounds(0.0, 1.0, doc="used when the terrain has no albedo")
    )
    limb_darkening: float = field(
        default=0.6, metadata=bounds(0.0, 1.0, doc="lunar-Lambert L: 0 Lambert, 1 L-S")
    )
    sun_irradiance: float = field(default=590.0, metadata=bounds(0.0, 1e5, doc="W m^-2, Mars"))
    responsivity: float = field(
        default=2.0e6, metadata=bounds(0.0, 1e15, doc="electrons per (W m^-2 sr^-1 s)")
    )
    exposure_s: float = field(default=0.002, metadata=bounds(1e-7, 10.0))
    auto_exposure: bool = True
    target_fill: float = field(default=0.7, metadata=bounds(0.01, 1.0))
    full_well: float = field(default=20000.0, metadata=bounds(1.0, 1e8, doc="electrons"))
    read_noise_e: float = field(default=12.0, metadata=bounds(0.0, 1e6, doc="electrons rms"))
    bit_depth: int = field(default=12, metadata=bounds(8, 16))
    motion_blur: bool = True
    noise: bool = True
    smooth_shading: bool = True

    name = "camera"

    def __post_init__(self):
        super().__post_init__()
        pixels = self.shape[0] * self.shape[1]
        if not _renderable_spp(pixels, self.spp):
            n, per_pass = mitsuba_passes(pixels, self.spp)
            lo = next((s for s in range(self.spp - 1, 0, -1) if _renderable_spp(pixels, s)), None)
            hi = next((s for s in range(self.spp + 1, 1025) if _renderable_spp(pixels, s)), None)
            near = " or ".join(str(s) for s in (lo, hi) if s is not None)
            raise ConfigError(
                f"camera.spp = {self.spp!r}: a {self.shape[0]} x {self.shape[1]} image at "
                f"{self.spp} spp is {pixels * self.spp:,} samples, which Mitsuba renders in "
                f"{n} passes of {per_pass} spp (at most 2^32 samples a pass) and it needs spp "
                f"to be a multiple of that; expected a renderable spp such as {near}")


@dataclass(frozen=True)
class LidarSpec(_Sensor):
    """Scanning lidar (Table 1, third column).

    The ``shape`` scan points span ``scan_fov_deg`` (default 7.2 deg: Table
    1's 1.25 mrad per pixel over 100 pixels), centred on the boresight inside
    the ``fov_deg`` (66 deg) field of regard; ``scan_fov_deg = 0`` is the
    snapshot reading, the points spanning the whole ``fov_deg`` (module
    docstring: why the scan reading is the default). :attr:`ray_fov_deg` is
    the angle the points span; :meth:`meta` reports it as ``fov_deg`` (the
    rays as rendered) beside ``field_of_regard_deg`` and ``scan_fov_deg``.

    Range = time of flight x c / 2 along each scan ray, with Gaussian range
    noise ``range_sigma_m``; a return is detected with probability
    ``1 - exp(-snr / snr_threshold)`` where ``snr = snr_at_1km * (albedo /
    0.25) * cos(incidence) * (1 km / range)^2``, and always dropped beyond
    ``max_incidence_deg``. Returns outside ``[range_min, range_max]`` are
    invalid (NaN).
    """

    range_min: float = field(default=0.5, metadata=bounds(0.0, 1e6, doc="m"))
    range_max: float = field(default=1500.0, metadata=bounds(0.0, 1e6, doc="m"))
    fov_deg: float = field(default=66.0, metadata=bounds(0.01, 170.0, doc="field of regard"))
    scan_fov_deg: float | None = field(
        default=7.2, metadata=bounds(0.0, 170.0, doc="angle the scan spans; 0 = fov_deg snapshot")
    )
    pointing: str = field(default="boresight", metadata=choices(
        "boresight", doc="scan centre: the boresight, where the safety grid is"))
    shape: tuple[int, int] = (100, 100)
    beam_divergence_mrad: float = field(default=1.25, metadata=bounds(0.0, 1000.0))
    range_sigma_m: float = field(default=0.02, metadata=bounds(0.0, 100.0))
    snr_at_1km: float = field(default=50.0, metadata=bounds(0.0, 1e12))
    snr_threshold: float = field(default=3.0, metadata=bounds(1e-6, 1e6))
    max_incidence_deg: float = field(default=80.0, metadata=bounds(0.0, 90.0))
    noise: bool = True

    name = "lidar"

    def __post_init__(self):
        super().__post_init__()
        if self.scan_fov_deg and self.scan_fov_deg > self.fov_deg:
            raise ConfigError(
                f"lidar.scan_fov_deg = {self.scan_fov_deg!r}: expected <= the field of regard "
                f"lidar.fov_deg = {self.fov_deg!r} (0 = snapshot over fov_deg)"
            )

    @property
    def ray_fov_deg(self) -> float:
        """Angle the scan points span across the columns, degrees."""
        return float(self.scan_fov_deg) if self.scan_fov_deg else self.fov_deg

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["scan_fov_deg"] = float(self.scan_fov_deg or 0.0)
        return d

    def meta(self) -> dict:
        """Onboard description of the scan as rendered.

        ``fov_deg`` = the angle the points span (the scan, 7.2 deg by
        default), ``field_of_regard_deg`` = the configured ``fov_deg`` (66),
        ``scan_fov_deg`` as configured (0 = snapshot), ``pointing``, plus
        ``shape`` and ``ifov_rad``: ``pixel_directions(shape, fov_deg)`` on
        the pose are the scan rays.
        """
        d = super().meta()
        d["field_of_regard_deg"] = self.fov_deg
        d["fov_deg"] = self.ray_fov_deg
        return d


@dataclass(frozen=True)
class TierSpec:
    """Altitude tiers of Table 2 (altitude above ground, metres).

    Tier 1 above ``tier2_top`` (10-8 km: radar), tier 2 from ``tier2_top``
    down to ``tier3_top`` (8-1 km: radar + camera), tier 3 below ``tier3_top``
    (1 km - touchdown: all three). A boundary altitude belongs to the lower
    tier (8000 m is tier 2, 1000 m is tier 3).
    """

    tier2_top: float = field(default=TIER_FLOORS_M[0], metadata=bounds(0.0, 1e6))
    tier3_top: float = field(default=TIER_FLOORS_M[1], metadata=bounds(0.0, 1e6))

    def __post_init__(self):
        validate(self, _path="tiers")
        if not self.tier3_top < self.tier2_top:
            raise ConfigError(
                f"tiers.tier3_top = {self.tier3_top!r}: expected below tier2_top = "
                f"{self.tier2_top!r}"
            )




@dataclass(frozen=True)
class SensorRig:
    """The three co-located sensors plus the tier boundaries.

    ``SensorRig()`` is the paper's rig (Table 1, Table 2). Build a variant
    with ``SensorRig.from_mapping({"camera": {"shape": [64, 64]}})`` or
    :meth:`replace`.
    """

    radar: RadarSpec = field(default_factory=RadarSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    lidar: LidarSpec = field(default_factory=LidarSpec)
    tiers: TierSpec = field(default_factory=TierSpec)

    @classmethod
    def from_mapping(cls, data) -> SensorRig:
        return from_mapping(cls, data)

    @classmethod
    def from_toml(cls, path=None) -> SensorRig:
        """Rig from a TOML file (default: the packaged ``data/rig.toml``)."""
        if path is None:
            path = resources.files("landsafe.render") / "data" / "rig.toml"
        return cls.from_mapping(load_toml(path))

    def replace(self, **sections) -> SensorRig:
        """Copy with some sections replaced; values may be specs or dicts of overrides."""
        out = {}
        for name, value in sections.items():
            cur = getattr(self, name)
            out[name] = replace(cur, **value) if isinstance(value, dict) else value
        return replace(self, **out)

    def for_body(self, body) -> SensorRig:
        """Copy with the camera photometry of a planetary body preset (BSDF, limb
        darkening, sun irradiance; :meth:`landsafe.terrain.bodies.Body.rig_defaults`)."""
        return self.replace(**body_preset(body).rig_defaults())

    def spec(self, name: str):
        if name not in SENSORS:
            raise ConfigError(f"sensor = {name!r}: expected one of {', '.join(SENSORS)}")
        return getattr(self, name)

    def tier(self, altitude: float) -> int:
        """Tier (1, 2, 3) of an altitude above ground, metres (Table 2)."""
        return tier_of_altitude(altitude, floors=(self.tiers.tier2_top, self.tiers.tier3_top))

    def active(self, altitude: float) -> tuple[str, ...]:
        """Sensor names active at ``altitude`` (Table 2)."""
        return TIER_SENSORS[self.tier(altitude)]

    def to_dict(self) -> dict:
        return {
            "radar": self.radar.to_dict(),
            "camera": self.camera.to_dict(),
            "lidar": self.lidar.to_dict(),
            "tiers": to_mapping(self.tiers),
        }
