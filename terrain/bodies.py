"""Planetary body presets: the physical defaults a descent, a render and a recipe take.

>>> from landsafe.terrain.bodies import body
>>> moon = body("moon")
>>> moon.gravity_m_s2, moon.sun_elevation_deg, moon.bsdf, moon.parachute
(1.625, (5.0, 15.0), 'lunar_lambert', False)

A :class:`Body` holds values only; the stages that consume them apply them as
*defaults under* what a user configured (:meth:`Body.rig_defaults`,
:meth:`Body.terrain_defaults`, :meth:`Body.sun_defaults` with
:func:`merge_defaults`), so an explicit key always wins. ``mars`` is the default
body and its values are the toolkit's existing defaults (renders and datasets
built without naming a body are unchanged).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

from landsafe.terrain.config import ConfigError

__all__ = ["Body", "BODIES", "DEFAULT_BODY", "body", "merge_defaults"]


@dataclass(frozen=True)
class Body:
    """Physical defaults of a planetary body (SI units; degrees named ``*_deg``).

    Attributes
    ----------
    name : str
    gravity_m_s2 : float
        Surface gravity, m s^-2.
    sun_elevation_deg : (low, high)
        Typical sun elevations for a landing, degrees above the horizon.
    sun_irradiance_w_m2 : float
        Mean solar irradiance at the body, W m^-2 (the camera's radiance scale).
    bsdf : str
        Surface photometry: ``"lambert"`` or ``"lunar_lambert"``
        (:mod:`landsafe.render.bsdf`).
    limb_darkening : float
        Lunar-Lambert ``L`` (0 = Lambert, 1 = Lommel-Seeliger).
    rock_abundance : float
        Golombek-Rapp total rock abundance ``k`` of the procedural terrains
        (:class:`~landsafe.terrain.spec.RockSpec`).
    parachute : bool
        Whether the first descent phase is a parachute (an atmosphere); without
        one it is a thrust-held constant-rate phase.
    drift_speed_m_s : float
        Wind drift of the first descent phase, m/s (0 without an atmosphere).
    """

    name: str
    gravity_m_s2: float
    sun_elevation_deg: tuple[float, float]
    sun_irradiance_w_m2: float
    bsdf: str
    limb_darkening: float
    rock_abundance: float
    parachute: bool
    drift_speed_m_s: float

    def rig_defaults(self) -> dict:
        """``SensorRig`` mapping of the body's photometry (camera BSDF and sun)."""
        return {"camera": {"bsdf": self.bsdf, "limb_darkening": self.limb_darkening,
                           "sun_irradiance": self.sun_irradiance_w_m2}}

    def terrain_defaults(self) -> dict:
        """``TerrainSpec`` mapping of the body's rock abundance."""
        return {"rocks": {"abundance": self.rock_abundance}}

    def sun_defaults(self) -> dict:
        """Recipe ``[sun]`` mapping of the body's landing sun elevations."""
        return {"elevation_deg": list(self.sun_elevation_deg)}

    def to_dict(self) -> dict:
        return {"name": self.name, "gravity_m_s2": self.gravity_m_s2,
                "sun_elevation_deg": list(self.sun_elevation_deg),
                "sun_irradiance_w_m2": self.sun_irradiance_w_m2, "bsdf": self.bsdf,
                "limb_darkening": self.limb_darkening, "rock_abundance": self.rock_abundance,
                "parachute": self.parachute, "drift_speed_m_s": self.drift_speed_m_s}


MARS = Body(
    name="mars",
    # NASA Mars Fact Sheet (nssdc.gsfc.nasa.gov/planetary/factsheet/marsfact.html):
    # surface gravity 3.71 m/s^2 (volumetric-mean radius); 3.721 is the commonly used value.
    gravity_m_s2=3.721,
    # Mars landers touch down in the local afternoon with the sun well up (MER, MSL and
    # Mars 2020 landed between about 13:00 and 16:00 local solar time); the recipes'
    # existing default range [15, 45] deg is kept.
    sun_elevation_deg=(15.0, 45.0),
    # 1361 W/m^2 (TSI, Kopp & Lean 2011) / 1.524 AU^2 = 586 W/m^2; the rig's value 590.
    sun_irradiance_w_m2=590.0,
    # Photometry: the rig's existing default, lunar-Lambert with L = 0.6 (McEwen 1991,
    # Icarus 92, 298-311, fits L per phase angle for Mars as for the Moon). Lambert
    # (L = 0) is the simpler textbook choice for dusty Mars; switching to it here would
    # change every default camera image, so the shipped default stays.
    bsdf="lunar_lambert",
    limb_darkening=0.6,
    # Golombek & Rapp 1997 (JGR 102, 4117): k = 0.02-0.3 at Mars landing sites, Viking 1
    # about 0.07, Pathfinder about 0.19; 0.08 is the procedural terrains' default.
    rock_abundance=0.08,
    # Parachute descent in the thin atmosphere; near-surface winds of a few m/s to
    # ~10 m/s (Viking, Pathfinder meteorology): the descent's 6 m/s drift default.
    parachute=True,
    drift_speed_m_s=6.0,
)

MOON = Body(
    name="moon",
    # NASA Moon Fact Sheet (nssdc.gsfc.nasa.gov/planetary/factsheet/moonfact.html):
    # surface gravity 1.62 m/s^2; 1.625 m/s^2 is the usual lunar-descent value.
    gravity_m_s2=1.625,
    # Apollo 11-17 landed with the sun about 5-13 deg above the eastern horizon (the
    # missions' lighting constraint: long shadows show relief, a sun behind the lander
    # keeps the view out of the opposition surge); [5, 15] deg, low-latitude sites.
    # Polar sites (Artemis) see the sun below ~2-7 deg and need their own range.
    sun_elevation_deg=(5.0, 15.0),
    # Total solar irradiance at 1 AU, 1361 W/m^2 (Kopp & Lean 2011, GRL 38, L01706).
    sun_irradiance_w_m2=1361.0,
    # Lunar-Lambert (McEwen 1991): the Moon's airless regolith is close to the
    # Lommel-Seeliger limit (a full Moon shows almost no limb darkening); L = 0.9 is
    # an assumption for the low-phase end, McEwen's L falls at larger phase angles.
    bsdf="lunar_lambert",
    limb_darkening=0.9,
    # LRO Diviner rock abundance (Bandfield et al. 2011, JGR 116, E00H02): most of the
    # lunar surface has under 1 % rock cover (rocks > ~1 m), the rockiest places near
    # fresh craters; k = 0.01, the low end of what RockSpec allows (0.005).
    rock_abundance=0.01,
    # No atmosphere: no parachute, no wind drift; the first phase is thrust-held.
    parachute=False,
    drift_speed_m_s=0.0,
)

#: The presets by name.
BODIES: dict[str, Body] = {b.name: b for b in (MARS, MOON)}

#: The body of every default (renders, descents, recipes that name none).
DEFAULT_BODY = "mars"


def body(name: str | Body | None = None, *, what: str = "body") -> Body:
    """The preset named ``name`` (``None``: :data:`DEFAULT_BODY`; a Body is returned as is).

    Raises
    ------
    ConfigError
        One line naming the value and the choices when ``name`` is not a preset.
    """
    if isinstance(name, Body):
        return name
    if name is None:
        name = DEFAULT_BODY
    if not isinstance(name, str) or name not in BODIES:
        raise ConfigError(f"{what} = {name!r}: expected one of {', '.join(BODIES)}")
    return BODIES[name]


def merge_defaults(defaults: dict, explicit: dict | None) -> dict:
    """``defaults`` deep-merged under ``explicit`` (a new dict; explicit keys win).

    Nested tables merge key by key; any other explicit value replaces the default.
    """
    out = copy.deepcopy(defaults)
    for key, value in (explicit or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_defaults(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
