"""Dataset recipes: what a dataset holds and how it is drawn, as validated TOML.

A recipe is a TOML file with these tables (every key optional except where a
default would be meaningless; see the dataclasses for defaults and ranges)::

    name = "small"                   # a plain name: 1-64 of [A-Za-z0-9._-], no '..'
    description = "..."
    seed = 2026                      # the root seed of every random stream
    body = "moon"                    # optional: a planetary body preset (below)

    [splits]                         # terrains per split (splits are by terrain)
    train = 6
    val = 2
    test = 2

    [terrain]                        # landsafe.terrain.TerrainSpec, fixed fields
    spec = { size_m = 4096.0 }
    [terrain.vary]                   # drawn per terrain: [lo, hi] uniform, or a list of choices
    rock_abundance = [0.02, 0.2]
    ridge = [true, false]

    [descent]
    per_terrain = 1                  # descents per terrain
    top_altitude_m = 10000.0         # where the trajectory starts
    altitudes_m = [9000.0, 5000.0, 2500.0, 800.0, 400.0, 150.0]   # frame schedule
    params = { }                     # passed to landsafe.render.Descent

    [sun]
    elevation_deg = [15.0, 45.0]     # drawn uniformly per descent
    azimuth_deg = [0.0, 360.0]

    [rig]                            # landsafe.render.SensorRig fields (nested tables)
    [lander]                         # landsafe.terrain.LanderSpec fields
    [grid]
    cells = 32                       # safety-grid cells per side (frame_grid)
    [output]
    z_depth = false                  # also store z-depth beside range in truth_<sensor>.exr

``body`` (``"mars"`` or ``"moon"``, :mod:`landsafe.terrain.bodies`) sets defaults
that the recipe's own keys override: ``[sun] elevation_deg``, the camera's
photometry in ``[rig.camera]`` (``bsdf``, ``limb_darkening``, ``sun_irradiance``),
``[terrain.spec.rocks] abundance`` and ``[descent.params] body`` (gravity, no
parachute and no wind drift on the Moon). A recipe without ``body`` is the
toolkit's defaults (Mars) and records no body.

:func:`load_recipe` accepts a path or the name of a shipped recipe
(``small``, ``paper``, ``landing``). Everything that can be checked without rendering is
checked on load: unknown keys, negative counts, ranges with lo > hi, frame
altitudes above the trajectory top, and the pass-through tables against the
terrain and render dataclasses that consume them (:func:`check_recipe`).
``load_recipe(..., overrides=["rig.camera.shape=[256,256]"])`` (the command line's
``--set KEY=VALUE``) applies dotted-key overrides to the file's tables before that
validation (:func:`recipe_overrides`, :mod:`landsafe.terrain.overrides`).

This module also turns a recipe into those components' configurations
(:func:`sensor_rig`, :func:`lander_spec`, :func:`descent_params`,
:func:`terrain_spec_with`); the per-sample random draws are in
:mod:`landsafe.datasets.sampling`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

from landsafe.render.descent import DescentSpec
from landsafe.render.sensors import SensorRig
from landsafe.terrain import DEMDetailSpec, LanderSpec, TerrainSpec, load_dem
from landsafe.terrain.bodies import BODIES, merge_defaults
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
from landsafe.terrain.overrides import (
    Override,
    apply_overrides,
    check_key,
    parse_override,
    validate_overridden,
)
from landsafe.terrain.paths import PLAIN_NAME_RULE, is_plain_name
from landsafe.terrain.tables import tier_of_altitude

__all__ = [
    "Recipe",
    "Splits",
    "TerrainRecipe",
    "DescentRecipe",
    "SunRecipe",
    "GridRecipe",
    "OutputRecipe",
    "SPLITS",
    "shipped_recipes",
    "load_recipe",
    "recipe_from_mapping",
    "recipe_to_toml",
    "tier_of_altitude",
    "flatten_vary",
    "is_uniform_range",
    "check_recipe",
    "descent_params",
    "sensor_rig",
    "lander_spec",
    "recipe_meta",
    "terrain_spec_with",
    "recipe_dem",
    "read_dem_window",
    "with_body_defaults",
    "recipe_overrides",
]

#: Split names, in the order terrains are numbered.
SPLITS = ("train", "val", "test")

@dataclass
class Splits:
    """Number of terrains in each split (no terrain is in two splits)."""

    train: int = field(default=6, metadata=bounds(0, 100000))
    val: int = field(default=2, metadata=bounds(0, 100000))
    test: int = field(default=2, metadata=bounds(0, 100000))

    def __post_init__(self):
        validate(self, _path="splits")
        if self.total == 0:
            raise ConfigError("splits: train + val + test = 0: expected at least one terrain")

    @property
    def total(self) -> int:
        return self.train + self.val + self.test

    def counts(self) -> dict[str, int]:
        return {s: getattr(self, s) for s in SPLITS}


def flatten_vary(vary: dict, prefix: str = "") -> dict[str, list]:
    """``[terrain.vary]`` with nested tables flattened to dotted keys (``rocks.abundance``)."""
    out: dict[str, list] = {}
    for key, value in vary.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            out.update(flatten_vary(value, full))
        else:
            out[full] = value
    return out


def is_uniform_range(choice: list) -> bool:
    """Whether a ``[terrain.vary]`` entry is ``[lo, hi]`` (drawn uniformly), not choices."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in choice)
    return numeric and len(choice) == 2


def _check_vary(vary: Any) -> None:
    if not isinstance(vary, dict):
        raise ConfigError(f"terrain.vary = {vary!r}: expected a table of key = [lo, hi] or choices")
    for key, value in flatten_vary(vary).items():
        where = f"terrain.vary.{key} = {value!r}"
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{where}: expected [lo, hi] (uniform) or a list of choices")
        if is_uniform_range(value):
            lo, hi = value
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ConfigError(f"{where}: expected [lo, hi] with finite lo <= hi")
        elif not all(isinstance(v, (bool, int, float, str)) for v in value):
            raise ConfigError(f"{where}: choices must be numbers, strings or booleans")


@dataclass
class TerrainRecipe:
    """Terrain distribution: a fixed ``spec`` plus per-terrain draws ``vary``.

    ``spec`` holds :class:`landsafe.terrain.TerrainSpec` fields (dotted keys
    reach nested tables). ``vary`` maps a spec key to ``[lo, hi]`` (two
    numbers: uniform; integers if both are integers, inclusive) or to a list
    of choices (drawn with equal probability).
    """

    spec: dict = field(default_factory=dict)
    vary: dict = field(default_factory=dict)
    #: A real DEM (any GDAL raster: GeoTIFF...) instead of a procedural terrain. A
    #: relative path is relative to the recipe file. ``spec`` and ``vary`` then hold
    #: :class:`landsafe.terrain.DEMDetailSpec` keys: the sub-resolution detail (fractal
    #: detail, small craters, rocks, albedo) drawn on the DEM per terrain.
    dem: str = ""
    #: Window centre(s) in the DEM's own CRS (lon, lat for a geographic one): one
    #: ``[x, y]`` for every terrain, or a list of them given to terrains in turn
    #: (terrain k takes centre k mod n, so splits can hold different sites).
    #: Empty: the raster's centre.
    dem_centre: list = field(default_factory=list)
    #: Window side, m (0: the whole raster).
    dem_size_m: float = field(default=0.0, metadata=bounds(0.0, 1e7))
    #: Reproject a geographic (degree) DEM to a local metric projection.
    dem_reproject: bool = False
    #: Raster band holding the heights.
    dem_band: int = field(default=1, metadata=bounds(1, 1 << 16))
    #: Pixel size after reprojection, m (0: the source pixel converted to metres).
    dem_resolution_m: float = field(default=0.0, metadata=bounds(0.0, 1e6))

    def __post_init__(self):
        if not isinstance(self.spec, dict):
            raise ConfigError(f"terrain.spec = {self.spec!r}: expected a table")
        _check_vary(self.vary)
        validate(self, _path="terrain")
        if self.dem_centre:
            centres = self.centres
            for c in centres:
                if not (isinstance(c, list) and len(c) == 2 and all(
                        isinstance(v, (int, float)) and not isinstance(v, bool)
                        and math.isfinite(v) for v in c)):
                    raise ConfigError(f"terrain.dem_centre = {self.dem_centre!r}: expected "
                                      "[x, y] or a list of [x, y] (numbers, the DEM's CRS)")
        if not self.dem and (self.dem_centre or self.dem_size_m or self.dem_reproject
                             or self.dem_resolution_m):
            raise ConfigError("terrain.dem_* keys are set but terrain.dem is empty: "
                              "expected dem = \"PATH\" of a DEM raster")

    @property
    def centres(self) -> list:
        """The window centres as a list of ``[x, y]`` (empty: the raster's centre)."""
        c = self.dem_centre
        if not c:
            return []
        return [c] if not isinstance(c[0], list) else list(c)

    def dem_window(self, terrain: int) -> dict:
        """``load_dem`` keywords of terrain number ``terrain``'s window."""
        centres = self.centres
        return {
            "reproject": self.dem_reproject,
            "centre": tuple(centres[terrain % len(centres)]) if centres else None,
            "size_m": self.dem_size_m or None,
            "band": self.dem_band,
            "resolution_m": self.dem_resolution_m or None,
        }


@dataclass
class DescentRecipe:
    """Descents per terrain and the frame schedule (altitudes, metres)."""

    per_terrain: int = field(default=1, metadata=bounds(1, 10000))
    top_altitude_m: float = field(default=10000.0, metadata=bounds(10.0, 1e6))
    #: Frame altitudes above ground, metres, in any order (sorted high to low).
    #: Empty: every frame of the default trajectory (landsafe.render.Descent).
    altitudes_m: list[float] = field(default_factory=list, metadata=bounds(0.0, None))
    #: Touchdown targets are drawn uniformly in a disc of this radius around the origin.
    target_radius_m: float = field(default=100.0, metadata=bounds(0.0, 1e6))
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        validate(self, _path="descent")
        for i, alt in enumerate(self.altitudes_m):
            if alt <= 0:
                raise ConfigError(f"descent.altitudes_m[{i}] = {alt!r}: expected an altitude > 0 m")
            if alt > self.top_altitude_m:
                raise ConfigError(
                    f"descent.altitudes_m[{i}] = {alt!r}: above the trajectory top "
                    f"descent.top_altitude_m = {self.top_altitude_m!r}; expected a number in "
                    f"(0, {self.top_altitude_m}]")
        if len(set(self.altitudes_m)) != len(self.altitudes_m):
            raise ConfigError(f"descent.altitudes_m = {self.altitudes_m!r}: altitudes repeat")
        if not isinstance(self.params, dict):
            raise ConfigError(f"descent.params = {self.params!r}: expected a table")


@dataclass
class SunRecipe:
    """Sun direction drawn uniformly per descent, degrees."""

    elevation_deg: tuple[float, float] = field(default=(15.0, 45.0), metadata=bounds(0.5, 90.0))
    azimuth_deg: tuple[float, float] = field(default=(0.0, 360.0), metadata=bounds(-360.0, 720.0))

    def __post_init__(self):
        validate(self, _path="sun")
        for name in ("elevation_deg", "azimuth_deg"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(f"sun.{name} = {[lo, hi]!r}: expected [lo, hi] with lo <= hi")


@dataclass
class GridRecipe:
    """Safety grid of each frame: ``cells`` per side (landsafe.render.frame_grid)."""

    cells: int = field(default=32, metadata=bounds(2, 1024))

    def __post_init__(self):
        validate(self, _path="grid")


@dataclass
class OutputRecipe:
    """Optional layers of each sample (all off by default: the default layout)."""

    #: Store ``depth`` (z along the sensor's boresight, m; NaN where no hit) beside
    #: ``true_range`` in every ``truth_<sensor>.exr``.
    z_depth: bool = False

    def __post_init__(self):
        validate(self, _path="output")


@dataclass
class Recipe:
    """A whole dataset recipe. Build one with :func:`load_recipe`."""

    name: str = "unnamed"
    description: str = ""
    seed: int = field(default=0, metadata=bounds(0, 2**63 - 1))
    body: str | None = field(default=None, metadata=choices(*BODIES, doc="planetary body"))
    splits: Splits = field(default_factory=Splits)
    terrain: TerrainRecipe = field(default_factory=TerrainRecipe)
    descent: DescentRecipe = field(default_factory=DescentRecipe)
    sun: SunRecipe = field(default_factory=SunRecipe)
    rig: dict = field(default_factory=dict)
    lander: dict = field(default_factory=dict)
    grid: GridRecipe = field(default_factory=GridRecipe)
    output: OutputRecipe = field(default_factory=OutputRecipe)
    #: The ``--set key=value`` overrides this recipe was loaded with, as given (not part
    #: of the recipe's mapping or hash: the overridden values are; the card lists these).
    overrides: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        validate(self)
        if not is_plain_name(self.name):  # it names the default output folder and shards
            raise ConfigError(f"name = {self.name!r}: expected {PLAIN_NAME_RULE}")
        for name in ("rig", "lander"):
            if not isinstance(getattr(self, name), dict):
                raise ConfigError(f"{name} = {getattr(self, name)!r}: expected a table")

    # -- derived --------------------------------------------------------------
    def to_mapping(self) -> dict:
        """Plain nested dict (TOML/JSON-able); no ``body`` key when none is set, no
        ``terrain.dem*`` keys without a DEM and no ``[output]`` table at its defaults
        (the recipes that use none of them keep their canonical text and hash)."""
        d = to_mapping(self)
        if d["body"] is None:
            del d["body"]
        if d["output"] == to_mapping(OutputRecipe()):
            del d["output"]
        if not d["terrain"]["dem"]:
            d["terrain"] = {k: v for k, v in d["terrain"].items() if not k.startswith("dem")}
        return d

    def to_toml(self) -> str:
        """Canonical TOML text (sorted keys; what ``recipe.toml`` holds)."""
        return recipe_to_toml(self.to_mapping())

    @property
    def hash(self) -> str:
        """SHA-256 of the canonical TOML: identifies the recipe in every sample."""
        return hashlib.sha256(self.to_toml().encode("utf-8")).hexdigest()

    def with_seed(self, seed: int) -> Recipe:
        return recipe_from_mapping({**self.to_mapping(), "seed": int(seed)})


def recipe_from_mapping(data: dict, *, check_deep: bool = True) -> Recipe:
    """Validate a parsed TOML mapping into a :class:`Recipe`.

    ``check_deep`` also checks the pass-through tables (terrain spec and its
    draws, rig, lander, descent parameters) against the terrain and render
    packages' own dataclasses (:func:`check_recipe`).
    """
    recipe = from_mapping(Recipe, with_body_defaults(data))
    if check_deep:
        check_recipe(recipe)
    return recipe


def with_body_defaults(data: dict) -> dict:
    """``data`` with the defaults of its ``body`` merged under its own keys.

    Without a ``body`` key (or ``body`` absent) ``data`` is returned as is. An
    unknown body is a one-line :class:`ConfigError` naming it and the choices.
    """
    if not isinstance(data, dict) or data.get("body") is None:
        return data
    preset = body_preset(data["body"])
    defaults = {
        "sun": preset.sun_defaults(),
        "rig": preset.rig_defaults(),
        "terrain": {"spec": preset.terrain_defaults()},
        "descent": {"params": {"body": preset.name}},
    }
    return merge_defaults(defaults, data)


def recipe_meta(recipe: Recipe) -> dict:
    """What a sample's ``meta.json`` records of the recipe beyond its name and hash:
    ``body`` when the recipe names one (nothing otherwise: the Mars datasets keep
    their bytes)."""
    return {} if recipe.body is None else {"body": recipe.body}


# -- recipe -> component configurations -------------------------------------------

def _set_dotted(d: dict, dotted: str, value) -> None:
    *head, last = dotted.split(".")
    for h in head:
        nxt = d.get(h)
        if not isinstance(nxt, dict):
            nxt = d[h] = {}
        d = nxt
    d[last] = value


def terrain_spec_with(recipe: Recipe, values: dict) -> dict:
    """``terrain.spec`` (a copy) with the dotted keys of ``values`` set, in their order."""
    spec = copy.deepcopy(recipe.terrain.spec)
    for key, value in values.items():
        _set_dotted(spec, key, value)
    return spec


def descent_params(recipe: Recipe) -> dict:
    """Mapping for ``landsafe.render.DescentSpec`` from ``[descent]``."""
    d = recipe.descent
    out = dict(d.params)
    for key in ("start_altitude", "frame_altitudes"):
        if key in out:
            raise ConfigError(f"descent.params.{key}: set it with descent."
                              f"{'top_altitude_m' if key == 'start_altitude' else 'altitudes_m'}")
    out["start_altitude"] = float(d.top_altitude_m)
    if d.altitudes_m:
        out["frame_altitudes"] = sorted((float(a) for a in d.altitudes_m), reverse=True)
    return out


def sensor_rig(recipe: Recipe) -> SensorRig:
    """The :class:`landsafe.render.SensorRig` of ``[rig]``."""
    return SensorRig.from_mapping(recipe.rig)


def lander_spec(recipe: Recipe) -> LanderSpec:
    """The :class:`landsafe.terrain.LanderSpec` of ``[lander]``."""
    return from_mapping(LanderSpec, recipe.lander)


def recipe_dem(recipe: Recipe, terrain: int):
    """The bare DEM window of terrain number ``terrain`` (a ``DEMTerrain``)."""
    return read_dem_window(recipe.terrain.dem, **recipe.terrain.dem_window(terrain))


def read_dem_window(path: str, **window):
    """:func:`landsafe.terrain.load_dem` of a window, read once per process (the last few kept)."""
    return _read_dem(str(path), tuple(sorted(window.items())))


@lru_cache(maxsize=4)
def _read_dem(path: str, window: tuple):
    return load_dem(path, **dict(window))


def _wrap(section: str, fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except ConfigError as exc:
        raise ConfigError(f"[{section}] {exc}") from None


def check_recipe(recipe: Recipe) -> None:
    """Check the pass-through tables with the classes that consume them.

    Terrain spec (with the lowest, highest and every choice of each draw,
    and with every range at its low end and at its high end together), rig,
    descent parameters and lander. Done before any rendering so a typo
    in ``[rig]`` fails in the first second, not in a worker after the JIT
    warm-up.
    """
    variants: list[dict] = [{}]
    vary = flatten_vary(recipe.terrain.vary)
    for key, choice in vary.items():
        values = [choice[0], choice[-1]] if is_uniform_range(choice) else list(choice)
        variants += [{key: v} for v in values]
    # every range at its low end, then at its high end, together: draws that only
    # fail in combination (a rock-count cap, min <= max pairs) fail here, not in a worker
    ranges = {k: c for k, c in vary.items() if is_uniform_range(c)}
    if len(ranges) > 1:
        variants += [{k: c[0] for k, c in ranges.items()}, {k: c[1] for k, c in ranges.items()}]
    spec_class = DEMDetailSpec if recipe.terrain.dem else TerrainSpec
    for variant in variants:
        spec = terrain_spec_with(recipe, variant)
        where = "terrain.spec" + (f" with terrain.vary {variant}" if variant else "")
        _wrap(where, lambda spec=spec: spec_class.from_mapping(spec))
    if recipe.terrain.dem:  # every window opens (CRS, units, inside the raster) before any work
        for k in range(max(1, len(recipe.terrain.centres))):
            _wrap("terrain.dem", lambda k=k: recipe_dem(recipe, k))
    _wrap("rig", lambda: sensor_rig(recipe))
    _wrap("descent", lambda: from_mapping(DescentSpec, descent_params(recipe)))
    _wrap("lander", lambda: lander_spec(recipe))


def shipped_recipes() -> dict[str, Path]:
    """Names and paths of the recipes shipped in ``landsafe/datasets/recipes``."""
    folder = resources.files("landsafe.datasets") / "recipes"
    return {Path(p.name).stem: Path(str(p)) for p in folder.iterdir() if p.name.endswith(".toml")}


def load_recipe(source: str | Path, *, seed: int | None = None,
                overrides: Sequence[str] = (), check_deep: bool = True) -> Recipe:
    """Load a recipe from a path or a shipped recipe name, fully validated.

    Parameters
    ----------
    source : str or Path
        A ``.toml`` path, or the name of a shipped recipe (``small``, ``paper``, ``landing``).
    seed : int, optional
        Override the recipe's root seed.
    overrides : sequence of str
        ``KEY=VALUE`` overrides (``--set``), applied after ``seed``, in order
        (:func:`recipe_overrides`); recorded in :attr:`Recipe.overrides`.
    check_deep : bool
        Also check the pass-through tables (:func:`check_recipe`); a reader of an
        already built dataset skips that (it needs no renderer or DEM reader).
    """
    shipped = shipped_recipes()
    path = Path(source)
    if not path.exists() and str(source) in shipped:
        path = shipped[str(source)]
    elif not path.exists():
        raise ConfigError(
            f"recipe {str(source)!r}: no such file and not a shipped recipe "
            f"(shipped: {', '.join(sorted(shipped))})")
    data = load_toml(path)
    if seed is not None:
        data = {**data, "seed": int(seed)}
    data = _resolve_dem_path(data, path.parent)
    if overrides:
        return recipe_overrides(data, overrides, where=str(path), check_deep=check_deep)
    try:
        return recipe_from_mapping(data, check_deep=check_deep)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


# -- overrides (--set key=value) --------------------------------------------------

def _override_tables(data: dict) -> dict:
    """The recipe's plain-table fields and the classes that consume them: a ``--set``
    key below one is checked against that class's fields."""
    terrain = data.get("terrain") if isinstance(data.get("terrain"), dict) else {}
    spec_class = DEMDetailSpec if terrain.get("dem") else TerrainSpec
    return {"rig": SensorRig, "lander": LanderSpec, "terrain.spec": spec_class,
            "terrain.vary": spec_class, "descent.params": DescentSpec}


#: Tables whose keys are dotted keys themselves (``"rocks.abundance" = [lo, hi]``).
_FLAT_TABLES = ("terrain.vary",)


def recipe_overrides(data: dict, overrides: Sequence[str], *, where: str = "recipe",
                     check_deep: bool = True) -> Recipe:
    """The recipe of the parsed TOML ``data`` with ``KEY=VALUE`` overrides applied.

    Each override is parsed (:func:`landsafe.terrain.overrides.parse_override`: a
    dotted key, a TOML value), its key checked against the recipe's schema (the
    recipe tables and the classes that consume the pass-through tables), and the
    overridden mapping validated by :func:`recipe_from_mapping` like a file. A
    relative ``terrain.dem`` given with ``--set`` is relative to the working folder.
    Errors name the override (``--set rig.camera.shap=[1,2]: unknown key ...``).
    """
    parsed: list[Override] = [parse_override(t) for t in overrides]
    dem = apply_overrides(data, [o for o in parsed if o.path[:2] == ("terrain", "dem")])
    tables = _override_tables(dem)
    for o in parsed:
        check_key(o, Recipe, tables=tables, flat=_FLAT_TABLES)

    def build(mapping: dict) -> Recipe:
        return recipe_from_mapping(_resolve_dem_path(mapping, Path.cwd()),
                                   check_deep=check_deep)

    recipe = validate_overridden(data, parsed, build, where=where, flat=_FLAT_TABLES)
    recipe.overrides = tuple(o.text for o in parsed)
    return recipe


def _resolve_dem_path(data: dict, base: Path) -> dict:
    """``terrain.dem`` made absolute (relative to the recipe file's folder).

    The dataset keeps its recipe as ``recipe.toml`` in the dataset folder, so a
    relative path would point somewhere else once the recipe is read from there.
    """
    terrain = data.get("terrain")
    if not isinstance(terrain, dict) or not isinstance(terrain.get("dem"), str):
        return data
    dem = terrain["dem"]
    if not dem or Path(dem).is_absolute():
        return data
    return {**data, "terrain": {**terrain, "dem": str((base / dem).resolve())}}


# -- a small canonical TOML writer (stdlib has a reader only) ------------------

def _toml_key(k: str) -> str:
    if k and all(c.isalnum() or c in "_-" for c in k):
        return k
    return json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}"
                                for k, x in sorted(v.items())) + " }"
    raise TypeError(f"cannot write {v!r} as TOML")


def recipe_to_toml(data: dict) -> str:
    """Canonical TOML for a nested mapping: scalars first, then sub-tables, keys sorted."""
    lines: list[str] = []

    def emit(table: dict, prefix: str) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        tables = {k: v for k, v in table.items() if isinstance(v, dict)}
        if prefix and (scalars or not tables):
            lines.append(f"\n[{prefix}]")
        for k in sorted(scalars):
            lines.append(f"{_toml_key(k)} = {_toml_value(scalars[k])}")
        for k in sorted(tables):
            emit(tables[k], f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k))

    emit(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"
