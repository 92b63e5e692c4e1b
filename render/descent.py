"""Descent trajectories: altitude schedule, drift, attitude jitter, navigation error.

A :class:`Descent` is a list of :class:`Frame` objects, each with the true
pose (world-from-sensor, 4x4, see :mod:`landsafe.render.geometry`) used to
render, and a navigation pose (the true pose plus a configurable error) that
is the only pose onboard code may see (:func:`frame_meta`).

Altitude schedule (altitude above the ground at the target, ``ground_z``):

1. parachute (``body = "mars"``) or, on a body without an atmosphere
   (``"moon"``), a thrust-held constant-rate phase: constant vertical speed
   ``parachute_speed`` from ``start_altitude`` down to ``powered_altitude``;
2. powered descent: constant deceleration from ``parachute_speed`` to
   ``touchdown_speed`` reached at altitude 0. The engines' vertical thrust
   acceleration is the deceleration plus the body's gravity ``gravity_m_s2``
   (:attr:`DescentSpec.thrust_acceleration`).

The body (:mod:`landsafe.terrain.bodies`) gives the defaults of
``gravity_m_s2`` and ``drift_speed`` (Mars 6 m/s of wind drift under the
parachute, the Moon none).

Lateral motion (horizontal position minus the target):

* glide path: ``-altitude * tan(approach_deg) * u(heading_deg)``, where
  ``u = (sin heading, cos heading)`` is the direction of flight over the
  ground (heading clockwise from north, like the sun's azimuth in
  :func:`landsafe.terrain.frames.sun_direction`). The lander comes in
  behind the target along the slanted glide path, so the line of sight from
  the lander to the target is ``approach_deg`` off nadir; the glide offset is
  0 at touchdown. ``approach_deg = 0`` (the default) is a vertical descent;
* perturbation, on top of it: during the parachute phase the lander drifts
  with the wind (``drift_speed`` in a random direction); at powered-descent
  ignition it is ``divert_m`` from the glide path (random direction) and the
  powered phase steers it back along a smooth-step path;
* re-planning (:meth:`Descent.retarget`): each retarget at ``t_k`` to a new
  target adds ``(new - previous target) * smoothstep((t - t_k) / (t_td -
  t_k))`` for ``t > t_k``: position and velocity continuous at ``t_k``,
  touchdown over the new target.

So touchdown is over the (last) target whatever the approach.

Attitude: the base orientation is nadir (``pointing = "nadir"``: boresight
straight down) or a look-at of the current target (``"target"``: boresight
from the lander to the target on the ground at ``ground_z``); in both the
image "up" (sensor -y) is the heading projected onto the image plane, so a
nadir image has north up when ``heading_deg = 0``. On top of it, the
attitude jitter of a nadir sensor, in the body frame: roll and pitch
(``tilt`` of :func:`nadir_pose`) are each the sum of two sinusoids of random
period in ``[jitter_period_min_s, jitter_period_max_s]`` and phase, scaled
so the off-boresight angle stays below ``jitter_deg``; yaw (about the
boresight) is ``yaw_deg`` plus a slow sinusoid of amplitude
``yaw_jitter_deg``. With ``pointing = "nadir"`` that is exactly
``rotation_matrix(tilt_x, tilt_y, yaw - heading) @ NADIR``. The angular rate
is the body-frame rate of the motion.

Pointing and approach: a slanted approach with a nadir sensor would look past
the site, so ``pointing`` defaults to follow the approach (``"nadir"`` when
``approach_deg = 0``, ``"target"`` otherwise) and an explicit ``"nadir"``
with ``approach_deg > 0`` is a :class:`ConfigError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from landsafe.render.geometry import Sun
from landsafe.render.sensors import SensorRig
from landsafe.terrain.bodies import BODIES, DEFAULT_BODY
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
from landsafe.terrain.frames import NADIR, nadir_pose, rotation_matrix
from landsafe.terrain.tables import SENSORS

__all__ = ["DescentSpec", "Descent", "Frame", "as_pose", "frame_meta", "look_at",
           "random_sun"]


#: Fields added with slanted approaches: :meth:`DescentSpec.to_dict` writes them
#: only when they differ from these defaults, so nadir descents keep the records
#: (and the dataset bytes) they had before the fields existed.
_RECORDED_IF_SET = {"approach_deg": 0.0, "heading_deg": 0.0, "pointing": None,
                    "divert_max_m": 300.0}


@dataclass(frozen=True)
class DescentSpec:
    """Parameters of a descent (metres, seconds, degrees at the edges)."""

    start_altitude: float = field(default=10000.0, metadata=bounds(1.0, 1e6))
    parachute_speed: float = field(default=75.0, metadata=bounds(0.1, 1e4, doc="m/s"))
    powered_altitude: float = field(default=1500.0, metadata=bounds(1.0, 1e6))
    touchdown_speed: float = field(default=0.75, metadata=bounds(0.0, 1e4, doc="m/s"))
    end_altitude: float = field(default=3.0, metadata=bounds(0.0, 1e6, doc="last frame"))
    drift_speed: float | None = field(default=None, metadata=bounds(
        0.0, 1e3, doc="wind drift m/s; default the body's (Mars 6, Moon 0)"))
    divert_m: float = field(default=100.0, metadata=bounds(0.0, 1e5))
    jitter_deg: float = field(default=3.0, metadata=bounds(0.0, 45.0, doc="max off-nadir"))
    jitter_period_min_s: float = field(default=4.0, metadata=bounds(0.01, 1e4))
    jitter_period_max_s: float = field(default=20.0, metadata=bounds(0.01, 1e4))
    yaw_deg: float = field(default=0.0, metadata=bounds(-360.0, 360.0))
    yaw_jitter_deg: float = field(default=2.0, metadata=bounds(0.0, 180.0))
    frame_interval_s: float = field(default=5.0, metadata=bounds(1e-3, 1e4))
    frame_altitudes: tuple[float, ...] = ()
    nav_position_sigma_m: float = field(default=1.0, metadata=bounds(0.0, 1e5))
    nav_position_sigma_frac: float = field(
        default=0.001, metadata=bounds(0.0, 1.0, doc="extra sigma per metre of altitude")
    )
    nav_altitude_sigma_frac: float = field(default=0.002, metadata=bounds(0.0, 1.0))
    nav_attitude_sigma_deg: float = field(default=0.05, metadata=bounds(0.0, 45.0))
    gyro_sigma_dps: float = field(default=0.01, metadata=bounds(0.0, 100.0))
    approach_deg: float = field(default=0.0, metadata=bounds(
        0.0, 45.0, doc="line of sight to the target, off nadir"))
    heading_deg: float = field(default=0.0, metadata=bounds(
        -360.0, 360.0, doc="direction of flight, clockwise from north"))
    pointing: str | None = field(default=None, metadata=choices(
        "nadir", "target", doc="boresight; default nadir if approach_deg = 0 else target"))
    divert_max_m: float = field(default=300.0, metadata=bounds(
        0.0, 1e5, doc="max lateral divert at powered-descent ignition"))
    body: str = field(default=DEFAULT_BODY, metadata=choices(*BODIES, doc="planetary body"))
    gravity_m_s2: float | None = field(default=None, metadata=bounds(
        0.0, 100.0, doc="surface gravity; default the body's"))

    def __post_init__(self):
        object.__setattr__(self, "frame_altitudes", tuple(float(a) for a in self.frame_altitudes))
        preset = body_preset(self.body, what="descent.body")
        if self.drift_speed is None:
            object.__setattr__(self, "drift_speed", preset.drift_speed_m_s)
        if self.gravity_m_s2 is None:
            object.__setattr__(self, "gravity_m_s2", preset.gravity_m_s2)
        validate(self, _path="descent")
        if self.pointing == "nadir" and self.approach_deg > 0.0:
            raise ConfigError(
                f"descent.pointing = 'nadir' with descent.approach_deg = {self.approach_deg!r}: "
                "a slanted approach needs pointing = 'target' (or approach_deg = 0); "
                "leave pointing out to follow the approach"
            )
        if self.powered_altitude > self.start_altitude:
            raise ConfigError(
                f"descent.powered_altitude = {self.powered_altitude!r}: expected <= "
                f"start_altitude = {self.start_altitude!r}"
            )
        if self.touchdown_speed >= self.parachute_speed:
            raise ConfigError(
                f"descent.touchdown_speed = {self.touchdown_speed!r}: expected below "
                f"parachute_speed = {self.parachute_speed!r}"
            )
        if self.jitter_period_min_s > self.jitter_period_max_s:
            raise ConfigError(
                f"descent.jitter_period_min_s = {self.jitter_period_min_s!r}: expected <= "
                f"jitter_period_max_s = {self.jitter_period_max_s!r}"
            )
        for i, a in enumerate(self.frame_altitudes):
            if not 0.0 <= a <= self.start_altitude:
                raise ConfigError(
                    f"descent.frame_altitudes[{i}] = {a!r}: expected a number in "
                    f"[0, start_altitude = {self.start_altitude}]"
                )

    # -- the altitude law: parachute at constant speed, then constant powered deceleration
    @property
    def powered_start_time(self) -> float:
        """Time (s) at which the powered phase starts."""
        return (self.start_altitude - self.powered_altitude) / self.parachute_speed

    @property
    def deceleration(self) -> float:
        """Powered-phase deceleration, m/s^2 (parachute speed to touchdown speed)."""
        return (self.parachute_speed**2 - self.touchdown_speed**2) / (2.0 * self.powered_altitude)

    @property
    def thrust_acceleration(self) -> float:
        """Powered-phase vertical thrust acceleration, m/s^2: deceleration plus gravity."""
        return self.deceleration + self.gravity_m_s2

    @property
    def first_phase(self) -> str:
        """``"parachute"`` on a body with an atmosphere, else ``"constant_rate"``."""
        return "parachute" if body_preset(self.body).parachute else "constant_rate"

    def phases(self) -> dict:
        """The altitude law's phases and the thrust each needs (JSON-able, m, s, m/s^2).

        The constant-rate phase holds its speed by thrust equal to gravity; under a
        parachute the drag does (thrust 0).
        """
        first_thrust = 0.0 if self.first_phase == "parachute" else self.gravity_m_s2
        return {
            "gravity_m_s2": self.gravity_m_s2,
            self.first_phase: {"speed_m_s": self.parachute_speed,
                               "until_altitude_m": self.powered_altitude,
                               "thrust_acceleration_m_s2": first_thrust},
            "powered": {"deceleration_m_s2": self.deceleration,
                        "thrust_acceleration_m_s2": self.thrust_acceleration,
                        "touchdown_speed_m_s": self.touchdown_speed},
        }

    @property
    def touchdown_time(self) -> float:
        return self.powered_start_time + (self.parachute_speed - self.touchdown_speed) \
            / self.deceleration

    def altitude(self, t):
        """Altitude above ground at time ``t`` (s), metres."""
        t = np.asarray(t, dtype=float)
        t1 = self.powered_start_time
        tau = np.clip(t - t1, 0.0, self.touchdown_time - t1)
        para = self.start_altitude - self.parachute_speed * np.minimum(t, t1)
        powered = (self.powered_altitude - self.parachute_speed * tau
                   + 0.5 * self.deceleration * tau**2)
        return np.where(t <= t1, para, powered)

    def time_at(self, altitude: float) -> float:
        """Inverse of :meth:`altitude`."""
        if altitude >= self.powered_altitude:
            return (self.start_altitude - altitude) / self.parachute_speed
        a, v = self.deceleration, self.parachute_speed
        # powered_altitude - v tau + a tau^2 / 2 = altitude, smaller root
        disc = max(v * v - 2.0 * a * (self.powered_altitude - altitude), 0.0)
        return self.powered_start_time + (v - math.sqrt(disc)) / a

    def frame_times(self) -> np.ndarray:
        """Times (s) of the frames: at ``frame_altitudes``, else every ``frame_interval_s``."""
        if self.frame_altitudes:
            return np.array([self.time_at(a) for a in self.frame_altitudes])
        t_end = self.time_at(self.end_altitude)
        times = np.arange(0.0, t_end, self.frame_interval_s)
        return np.append(times, t_end) if t_end - times[-1] > 1e-6 else times

    def planned_altitudes(self) -> list[float]:
        """Altitude (m) of every frame, as the descent's frames will have them."""
        return [float(self.altitude(float(t))) for t in self.frame_times()]

    @property
    def effective_pointing(self) -> str:
        """``pointing`` resolved: as set, else ``"nadir"`` if ``approach_deg = 0`` else
        ``"target"``."""
        if self.pointing is not None:
            return self.pointing
        return "target" if self.approach_deg > 0.0 else "nadir"

    def divert_reach_m(self, altitude_m: float) -> float:
        """Lateral reach (m) left at ``altitude_m``: how far from the planned touchdown
        point a new target may be (:meth:`Descent.retarget`).

        Powered phase (``altitude_m <= powered_altitude``): the divert capability
        shrinks with the altitude left, ``divert_max_m * altitude_m /
        powered_altitude``. Parachute phase (above it): ``divert_max_m`` plus the
        lateral drift the lander can still bias before ignition, ``drift_speed *
        (altitude_m - powered_altitude) / parachute_speed``. Continuous, 0 at touchdown.
        """
        h = float(altitude_m)
        if not h >= 0.0:
            raise ConfigError(f"altitude_m = {altitude_m!r}: expected a number >= 0 (m)")
        if h <= self.powered_altitude:
            return self.divert_max_m * h / self.powered_altitude
        return self.divert_max_m + self.drift_speed * (h - self.powered_altitude) \
            / self.parachute_speed

    def to_dict(self) -> dict:
        d = to_mapping(self)
        d["frame_altitudes"] = list(self.frame_altitudes)
        for k, v in _RECORDED_IF_SET.items():
            if d[k] == v:
                del d[k]
        # the body and its gravity only where they are not the Mars defaults (the records
        # of Mars descents, and so the datasets' bytes, stay as they were)
        if d["gravity_m_s2"] == body_preset(self.body).gravity_m_s2:
            del d["gravity_m_s2"]
        if d["body"] == DEFAULT_BODY:
            del d["body"]
        return d

    def replace(self, **changes) -> DescentSpec:
        """A copy with ``changes`` applied (validated). A new ``body`` re-derives the
        fields that held the old body's defaults (``drift_speed``, ``gravity_m_s2``)."""
        base = to_mapping(self)
        if changes.get("body", self.body) != self.body:
            old = body_preset(self.body)
            for key, default in (("drift_speed", old.drift_speed_m_s),
                                 ("gravity_m_s2", old.gravity_m_s2)):
                if base[key] == default:
                    base[key] = None
        return from_mapping(DescentSpec, {**base, **changes})

    @property
    def records_body(self) -> bool:
        """Whether :meth:`to_dict` records a body or gravity (not the Mars defaults)."""
        d = self.to_dict()
        return "body" in d or "gravity_m_s2" in d

    @classmethod
    def from_mapping(cls, data) -> DescentSpec:
        return from_mapping(cls, data)

    @classmethod
    def from_toml(cls, path=None) -> DescentSpec:
        """Spec from a TOML file (default: the packaged ``data/descent.toml``)."""
        if path is None:
            path = resources.files("landsafe.render") / "data" / "descent.toml"
        return cls.from_mapping(load_toml(path))


def random_sun(seed, *, elevation_deg=(15.0, 60.0), azimuth_deg=(0.0, 360.0)) -> Sun:
    """A sun drawn uniformly in elevation and azimuth ranges (degrees), seeded."""
    rng = np.random.default_rng(seed)
    for name, (lo, hi) in (("elevation_deg", elevation_deg), ("azimuth_deg", azimuth_deg)):
        if not lo <= hi:
            raise ConfigError(f"{name} = {[lo, hi]!r}: expected [low, high] with low <= high")
    if not (0.0 < elevation_deg[0] and elevation_deg[1] <= 90.0):
        raise ConfigError(f"elevation_deg = {list(elevation_deg)!r}: expected within (0, 90]")
    el = float(rng.uniform(*elevation_deg))
    az = float(rng.uniform(*azimuth_deg)) % 360.0
    return Sun(el, az)


@dataclass(frozen=True, eq=False)
class Frame:
    """One sensor frame of a descent.

    Attributes
    ----------
    index, time : int, float (s since the start of the descent)
    altitude : float
        True altitude above ``ground_z`` (the ground at the target), m.
    tier : int
        1, 2 or 3 (Table 2), from the true altitude.
    pose : ndarray (4, 4)
        True world-from-sensor pose (used to render; truth).
    nav_pose : ndarray (4, 4)
        Navigation estimate of ``pose`` (onboard-safe).
    active : tuple of str
        Active sensors (Table 2).
    angular_rate : ndarray (3,)
        True body-frame (sensor-frame) angular rate, rad/s.
    nav_angular_rate : ndarray (3,)
        IMU estimate of ``angular_rate`` (onboard-safe).
    nav_altitude : float
        Navigation (altimeter) estimate of ``altitude`` (onboard-safe).
    velocity : ndarray (3,)
        True velocity, terrain frame, m/s.
    """

    index: int
    time: float
    altitude: float
    tier: int
    pose: np.ndarray
    nav_pose: np.ndarray
    active: tuple[str, ...]
    angular_rate: np.ndarray
    nav_angular_rate: np.ndarray
    nav_altitude: float
    velocity: np.ndarray
    ground_z: float = 0.0

    @classmethod
    def from_pose(cls, pose, *, terrain=None, ground_z: float | None = None,
                  rig: SensorRig | None = None, nav_pose=None, velocity=(0.0, 0.0, 0.0),
                  angular_rate=(0.0, 0.0, 0.0), nav_angular_rate=None,
                  nav_altitude: float | None = None, index: int = 0,
                  time: float = 0.0) -> Frame:
        """The frame of one sensor pose, its altitude, tier and sensors derived.

        Parameters
        ----------
        pose : ndarray (4, 4), ``(position, look_at_point)`` or position (3,)
            World-from-sensor pose (see :func:`as_pose`), terrain frame, m.
        terrain : object with ``height(x, y)``, optional
            Gives ``ground_z``: the ground straight below the sensor's position.
        ground_z : float, optional
            The altitude datum, m (instead of ``terrain``). As in a :class:`Descent`,
            ``altitude = z - ground_z``.
        rig : SensorRig, default ``SensorRig()``
            Its tiers give ``tier`` and ``active`` (Table 2), as a descent's frames.
        nav_pose : pose, optional
            Navigation estimate (same forms as ``pose``); default the true pose.
        velocity : (3,) m/s, terrain frame
        angular_rate : (3,) rad/s, body frame
        nav_angular_rate : (3,), optional
            IMU estimate; default ``angular_rate``.
        nav_altitude : float, optional
            Altimeter estimate, m; default the true altitude.
        index, time : int, float (s)
        """
        pose = as_pose(pose)
        if ground_z is None:
            if terrain is None:
                raise ConfigError("Frame.from_pose: give terrain (the ground below the pose) "
                                  "or ground_z (the altitude datum, m)")
            x, y = pose[0, 3], pose[1, 3]
            ground_z = float(np.asarray(terrain.height(np.array([x]), np.array([y])))[0])
        ground_z = float(ground_z)
        altitude = float(pose[2, 3] - ground_z)
        if not altitude > 0.0:
            raise ConfigError(f"Frame.from_pose: the pose is {altitude:.6g} m above the ground "
                              f"below it (z = {pose[2, 3]:.6g} m, ground {ground_z:.6g} m); "
                              "expected above it")
        rig = rig if rig is not None else SensorRig()
        rate = np.asarray(angular_rate, dtype=float).reshape(3)
        return cls(
            index=int(index), time=float(time), altitude=altitude, tier=rig.tier(altitude),
            pose=pose, nav_pose=pose.copy() if nav_pose is None else as_pose(nav_pose),
            active=rig.active(altitude), angular_rate=rate,
            nav_angular_rate=rate.copy() if nav_angular_rate is None
            else np.asarray(nav_angular_rate, dtype=float).reshape(3),
            nav_altitude=altitude if nav_altitude is None else float(nav_altitude),
            velocity=np.asarray(velocity, dtype=float).reshape(3), ground_z=ground_z,
        )

    def truth(self) -> dict:
        """True state of the frame (JSON-able; scoring only)."""
        return {
            "pose": self.pose.tolist(),
            "altitude": self.altitude,
            "angular_rate": self.angular_rate.tolist(),
            "velocity": self.velocity.tolist(),
            "ground_z": self.ground_z,
        }


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def look_at(position, point, heading: float = 0.0) -> np.ndarray:
    """World-from-sensor rotation of a sensor at ``position`` looking at ``point``.

    The boresight (+z) points from ``position`` to ``point`` (m, terrain frame);
    the image "up" (sensor -y) is the horizontal direction ``heading`` (radians,
    clockwise from north) projected onto the image plane, so straight down with
    ``heading = 0`` this is :data:`NADIR` (north up, east right). Straight down
    (or ``point`` at ``position``) it is ``Rz(-heading) @ NADIR``.
    """
    d = np.asarray(point, dtype=float) - np.asarray(position, dtype=float)
    n = float(np.linalg.norm(d))
    z = d / n if n > 1e-9 else np.array([0.0, 0.0, -1.0])
    up = np.array([math.sin(heading), math.cos(heading), 0.0])
    up = up - (up @ z) * z
    nu = float(np.linalg.norm(up))
    if nu < 1e-9:  # looking along the heading (horizontal): fall back to the vertical
        up = np.array([0.0, 0.0, 1.0]) - z[2] * z
        nu = float(np.linalg.norm(up))
    y = -up / nu
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def _vee(m: np.ndarray) -> np.ndarray:
    return np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) * 0.5


def as_pose(pose) -> np.ndarray:
    """A world-from-sensor pose, 4x4 float, from any of its accepted forms.

    Parameters
    ----------
    pose : array_like
        * (4, 4): the pose itself (rotation orthonormal, last row ``0 0 0 1``);
        * (2, 3): ``(position, look_at_point)``, m: boresight from the position to
          the point, image up toward north (:func:`look_at` with heading 0);
        * (3,): a position, m: a nadir sensor, north up
          (:func:`~landsafe.terrain.frames.nadir_pose`).
    """
    try:
        a = np.asarray(pose, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError("pose: expected a 4x4 matrix, (position, look_at) or a position "
                          "(3,)") from None
    if a.shape == (4, 4):
        out = a.copy()
        r = out[:3, :3]
        if not (np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.allclose(out[3], [0, 0, 0, 1])):
            raise ConfigError("pose: a 4x4 world-from-sensor matrix needs an orthonormal "
                              "rotation and a last row 0 0 0 1")
    elif a.shape == (2, 3):
        out = np.eye(4)
        out[:3, :3] = look_at(a[0], a[1])
        out[:3, 3] = a[0]
    elif a.shape == (3,):
        out = nadir_pose(a)
    else:
        raise ConfigError(f"pose: shape {a.shape}: expected (4, 4), (position, look_at) "
                          "= (2, 3) or a position (3,)")
    if not np.all(np.isfinite(out)):
        raise ConfigError("pose: expected finite numbers")
    return out


def _small_rotation(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector ``v`` (radians), Rodrigues."""
    th = float(np.linalg.norm(v))
    if th == 0.0:
        return np.eye(3)
    k = v / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


class Descent:
    """A seeded descent from ``start_altitude`` to touchdown over ``target``.

    Parameters
    ----------
    spec : DescentSpec or mapping, optional
        Trajectory parameters; keyword overrides of its fields may also be
        given directly (``Descent(frame_altitudes=[9000, 3000, 500])``).
    target : (x, y)
        Touchdown point, terrain frame, m (:meth:`retarget` moves it).
    ground_z : float
        Ground height at the target (altitudes are above it), m. It stays the
        altitude datum after a retarget.
    rig : SensorRig, optional
        Gives the tiers and active sensors of each frame.
    seed : int or numpy.random.SeedSequence
        Root seed; child streams ``trajectory`` and ``navigation`` are spawned
        from it and recorded in :attr:`seeds`.

    Attributes
    ----------
    frames : list of Frame
    seeds : dict of name -> entropy/spawn key
    target : ndarray (2,)
        The current touchdown point (the last retarget's, else ``initial_target``).
    initial_target : ndarray (2,)
    retargets : list of (time_s, ndarray (2,))
        Re-plans so far, in time order (:meth:`retarget`).
    """

    def __init__(self, spec=None, *, target=(0.0, 0.0), ground_z=0.0, rig=None, seed=0,
                 **overrides):
        if spec is None:
            spec = DescentSpec()
        elif not isinstance(spec, DescentSpec):
            spec = from_mapping(DescentSpec, spec)
        if overrides:
            spec = spec.replace(**overrides)
        self.spec = spec
        self.target = np.asarray(target, dtype=float).reshape(2)
        self.ground_z = float(ground_z)
        self.rig = rig if rig is not None else SensorRig()
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        traj_ss, nav_ss = ss.spawn(2)
        self.seeds = {
            "root": {"entropy": ss.entropy, "spawn_key": list(ss.spawn_key)},
            "trajectory": {"entropy": ss.entropy, "spawn_key": list(traj_ss.spawn_key)},
            "navigation": {"entropy": ss.entropy, "spawn_key": list(nav_ss.spawn_key)},
        }
        rng = np.random.default_rng(traj_ss)
        self.initial_target = self.target.copy()
        self.retargets: list[tuple[float, np.ndarray]] = []  # (time, new target)
        self._init_motion(rng)
        self._nav_draws = self._draw_navigation(np.random.default_rng(nav_ss))
        self.frames = [self._frame(i, float(t)) for i, t in enumerate(self.frame_times())]

    # -- altitude schedule (the spec's law) --------------------------------
    @property
    def powered_start_time(self) -> float:
        return self.spec.powered_start_time

    @property
    def deceleration(self) -> float:
        return self.spec.deceleration

    @property
    def touchdown_time(self) -> float:
        return self.spec.touchdown_time

    def altitude(self, t):
        """Altitude above ground at time ``t`` (s), metres."""
        return self.spec.altitude(t)

    def time_at(self, altitude: float) -> float:
        """Inverse of :meth:`altitude`."""
        return self.spec.time_at(altitude)

    # -- lateral and attitude motion ----------------------------------------
    def _init_motion(self, rng):
        s = self.spec
        ang = rng.uniform(0, 2 * np.pi, size=2)
        self._wind = s.drift_speed * np.array([math.cos(ang[0]), math.sin(ang[0])])
        self._divert = s.divert_m * np.array([math.cos(ang[1]), math.sin(ang[1])])
        lo, hi = s.jitter_period_min_s, s.jitter_period_max_s
        self._jit_w = 2 * np.pi / rng.uniform(lo, hi, size=(2, 2))  # (axis, component)
        self._jit_p = rng.uniform(0, 2 * np.pi, size=(2, 2))
        self._yaw_w = 2 * np.pi / rng.uniform(lo * 2, hi * 2)
        self._yaw_p = rng.uniform(0, 2 * np.pi)

    def target_at(self, t: float) -> np.ndarray:
        """The target the guidance flies to at time ``t`` (the last retarget before ``t``)."""
        aim = self.initial_target
        for tk, new in self.retargets:
            if t > tk:
                aim = new
        return aim

    def _aim_path(self, t: float) -> np.ndarray:
        """Horizontal point the lateral path converges on: the initial target plus each
        retarget's shift blended in by a smooth step from its time to touchdown."""
        p = self.initial_target
        prev = self.initial_target
        for tk, new in self.retargets:
            if t > tk:
                p = p + (new - prev) * _smoothstep((t - tk) / (self.touchdown_time - tk))
            prev = new
        return p

    def position(self, t) -> np.ndarray:
        """True sensor position at time ``t`` (scalar), terrain frame, m."""
        t = float(t)
        s = self.spec
        t1 = self.powered_start_time
        if t <= t1:
            off = self._divert + self._wind * (t - t1)
        else:
            off = self._divert * (1.0 - _smoothstep((t - t1) / (self.touchdown_time - t1)))
        alt = float(self.altitude(t))
        if s.approach_deg > 0.0:  # behind the target on the glide path
            off = off - alt * math.tan(math.radians(s.approach_deg)) * self._heading_xy
        base = self._aim_path(t) if self.retargets else self.initial_target
        z = self.ground_z + alt
        return np.array([base[0] + off[0], base[1] + off[1], z])

    @property
    def _heading_xy(self) -> np.ndarray:
        h = math.radians(self.spec.heading_deg)
        return np.array([math.sin(h), math.cos(h)])

    def _jitter(self, t: float) -> tuple[np.ndarray, float]:
        s = self.spec
        amp = math.radians(s.jitter_deg) / (2.0 * math.sqrt(2.0))
        tilt = amp * np.sin(self._jit_w * t + self._jit_p).sum(axis=1)
        yaw = math.radians(s.yaw_deg) + math.radians(s.yaw_jitter_deg) * math.sin(
            self._yaw_w * t + self._yaw_p
        )
        return tilt, yaw

    def rotation(self, t: float, *, aim=None) -> np.ndarray:
        """True world-from-sensor rotation at time ``t``.

        ``aim`` (x, y): the point a ``"target"``-pointing sensor looks at
        (default :meth:`target_at` ``t``).
        """
        tilt, yaw = self._jitter(t)
        heading = math.radians(self.spec.heading_deg)
        if self.spec.effective_pointing == "nadir":
            return rotation_matrix(tilt[0], tilt[1], yaw - heading) @ NADIR
        aim = self.target_at(t) if aim is None else np.asarray(aim, dtype=float)
        base = look_at(self.position(t), (aim[0], aim[1], self.ground_z), heading)
        # the nadir jitter in the body frame: NADIR^T J NADIR (= J's rotation about the
        # boresight for yaw), so base = Rz(-heading) NADIR gives the nadir formula
        return base @ (NADIR.T @ rotation_matrix(tilt[0], tilt[1], yaw) @ NADIR)
    def pose(self, t: float) -> np.ndarray:
        p = np.eye(4)
        p[:3, :3] = self.rotation(t)
        p[:3, 3] = self.position(t)
        return p

    def angular_rate(self, t: float, dt: float = 1e-3) -> np.ndarray:
        """Body-frame angular rate at ``t`` (rad/s): vee(R^T dR/dt).

        A target-pointing sensor keeps the target of ``t`` over ``t ± dt`` (the
        boresight steps to a new target at a retarget's time).
        """
        aim = self.target_at(t) if self.spec.effective_pointing == "target" else None
        r0, r1 = self.rotation(t - dt, aim=aim), self.rotation(t + dt, aim=aim)
        rdot = (r1 - r0) / (2 * dt)
        return _vee(self.rotation(t, aim=aim).T @ rdot)

    def velocity(self, t: float, dt: float = 1e-3) -> np.ndarray:
        return (self.position(t + dt) - self.position(max(t - dt, 0.0))) / (t + dt - max(t - dt, 0))

    # -- frames -------------------------------------------------------------
    def frame_times(self) -> np.ndarray:
        return self.spec.frame_times()

    def _draw_navigation(self, nav_rng) -> list[tuple]:
        """Navigation errors of every frame, drawn once per frame index.

        The draws depend on the frame's altitude only (the spec's law), never on
        the lateral path, so :meth:`retarget` reuses them.
        """
        s = self.spec
        draws = []
        for t in self.frame_times():
            alt = float(self.altitude(float(t)))
            sig_p = s.nav_position_sigma_m + s.nav_position_sigma_frac * alt
            d_pos = nav_rng.normal(0.0, sig_p, size=3)
            d_att = nav_rng.normal(0.0, math.radians(s.nav_attitude_sigma_deg), size=3)
            d_rate = nav_rng.normal(0.0, math.radians(s.gyro_sigma_dps), size=3)
            d_alt = nav_rng.normal(0.0, s.nav_altitude_sigma_frac * alt)
            draws.append((d_pos, d_att, d_rate, d_alt))
        return draws

    def _frame(self, i: int, t: float) -> Frame:
        d_pos, d_att, d_rate, d_alt = self._nav_draws[i]
        pose = self.pose(t)
        alt = float(self.altitude(t))
        nav = pose.copy()
        nav[:3, 3] += d_pos
        nav[:3, :3] = _small_rotation(d_att) @ pose[:3, :3]
        rate = self.angular_rate(t)
        return Frame(
            index=i,
            time=t,
            altitude=alt,
            tier=self.rig.tier(alt),
            pose=pose,
            nav_pose=nav,
            active=self.rig.active(alt),
            angular_rate=rate,
            nav_angular_rate=rate + d_rate,
            nav_altitude=float(alt + d_alt),
            velocity=self.velocity(t),
            ground_z=self.ground_z,
        )

    # -- re-planning -------------------------------------------------------
    def divert_reach_m(self, time_s: float) -> float:
        """Lateral reach (m) left at ``time_s``: :meth:`DescentSpec.divert_reach_m` of
        the altitude then."""
        return self.spec.divert_reach_m(float(self.altitude(float(time_s))))

    def retarget(self, time_s: float, target_xy, *, check_reach: bool = True) -> list[Frame]:
        """Re-plan the lateral path at ``time_s`` to touch down over ``target_xy``.

        For ``t > time_s`` the path is the previous one plus ``(target_xy -
        target) * smoothstep((t - time_s) / (touchdown_time - time_s))``: the
        position and the velocity are continuous at ``time_s`` and touchdown is
        over ``target_xy``. A ``"target"``-pointing sensor looks at the new target
        from ``time_s`` on. The altitude law, the altitude datum ``ground_z`` and
        the frame times stay; the frames after ``time_s`` are rebuilt with the
        same navigation-error draws (drawn per frame index), the frames at or
        before it are kept as they are.

        Parameters
        ----------
        time_s : float
            In ``[0, touchdown_time)``, not before the previous retarget.
        target_xy : (x, y)
            New touchdown point, terrain frame, m.
        check_reach : bool
            Raise :class:`ConfigError` when the new target is farther from the
            current one than :meth:`divert_reach_m` at ``time_s``.

        Returns
        -------
        list of Frame: the rebuilt frames (those with ``time > time_s``).
        """
        t = float(time_s)
        new = np.asarray(target_xy, dtype=float).reshape(2)
        if not 0.0 <= t < self.touchdown_time:
            raise ConfigError(f"retarget time_s = {time_s!r}: expected a time in [0, "
                              f"touchdown_time = {self.touchdown_time:.6g}) s")
        if self.retargets and t < self.retargets[-1][0]:
            raise ConfigError(f"retarget time_s = {time_s!r}: expected >= the previous "
                              f"retarget's time {self.retargets[-1][0]!r} s")
        if not np.all(np.isfinite(new)):
            raise ConfigError(f"retarget target_xy = {list(new)!r}: expected finite (x, y) m")
        dist = float(np.hypot(*(new - self.target)))
        reach = self.divert_reach_m(t)
        if check_reach and dist > reach * (1.0 + 1e-9):
            raise ConfigError(
                f"retarget target_xy = {new.tolist()!r}: {dist:.6g} m from the current "
                f"target, expected within the divert reach {reach:.6g} m at t = {t:.6g} s "
                f"(altitude {float(self.altitude(t)):.6g} m; DescentSpec.divert_reach_m)")
        self.retargets.append((t, new))
        self.target = new.copy()
        times = self.frame_times()
        for i, ti in enumerate(times):
            if float(ti) > t:
                self.frames[i] = self._frame(i, float(ti))
        return [f for f in self.frames if f.time > t]

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self):
        return iter(self.frames)

    def __getitem__(self, i) -> Frame:
        return self.frames[i]

    def to_dict(self) -> dict:
        """JSON-able record: spec, initial ``target``, ``ground_z``, seeds and, once
        re-planned, ``retargets`` = ``[[time_s, x, y], ...]`` (:meth:`from_dict`
        replays them); off the Mars defaults also ``phases``
        (:meth:`DescentSpec.phases`: gravity, each phase's thrust acceleration)."""
        d = {
            "spec": self.spec.to_dict(),
            "target": self.initial_target.tolist(),
            "ground_z": self.ground_z,
            "seeds": self.seeds,
        }
        if self.retargets:
            d["retargets"] = [[t, float(p[0]), float(p[1])] for t, p in self.retargets]
        if self.spec.records_body:  # Mars records stay as they were (datasets' bytes)
            d["phases"] = self.spec.phases()
        return d

    @classmethod
    def from_dict(cls, d, *, rig=None) -> Descent:
        """The descent of a :meth:`to_dict` record (retargets replayed, reach not checked)."""
        root = d["seeds"]["root"]
        ss = np.random.SeedSequence(root["entropy"], spawn_key=tuple(root["spawn_key"]))
        out = cls(d["spec"], target=d["target"], ground_z=d["ground_z"], rig=rig, seed=ss)
        for t, x, y in d.get("retargets", []):
            out.retarget(t, (x, y), check_reach=False)
        return out


def sensor_meta(rig: SensorRig, name: str) -> dict:
    """Onboard-safe description of one sensor (JSON-able)."""
    return rig.spec(name).meta()


def frame_meta(frame: Frame, rig: SensorRig, sun) -> dict:
    """Onboard-safe metadata of a frame (the contract's schema, JSON-able).

    Only navigation estimates appear here (``nav_pose``, ``altitude`` from the
    altimeter, ``angular_rate`` from the IMU). The true pose is in
    ``Observation.truth``.
    """
    return {
        "index": int(frame.index),
        "time": float(frame.time),
        "altitude": float(frame.nav_altitude),
        "tier": int(frame.tier),
        "active": list(frame.active),
        "nav_pose": np.asarray(frame.nav_pose, dtype=float).tolist(),
        "angular_rate": np.asarray(frame.nav_angular_rate, dtype=float).tolist(),
        "sun": sun.to_dict(),
        "sensors": {name: sensor_meta(rig, name) for name in SENSORS},
    }
