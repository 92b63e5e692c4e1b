"""The install extras: which optional modules each one brings, and what is installed.

The base package (numpy, OpenEXR, pyarrow, rich, pydantic, jsonschema) reads
datasets. The extras of ``pyproject.toml`` add the rest; this table names the
modules (import names, not distribution names) that each one brings, so the
command line can turn a missing one into one line naming the extra to install
(:func:`missing_extra`) and check an extra before long work (:func:`require`).
Nothing here imports an optional module: it asks ``importlib`` whether one is
there and reads versions from the installed distributions' metadata.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util

from landsafe.terrain.config import LandsafeError

__all__ = ["EXTRAS", "ExtraMissing", "extra_of", "installed", "missing_extra", "require",
           "version_lines"]

#: extra -> the top-level modules it adds (``[render]`` also brings ``[fusion]``).
EXTRAS: dict[str, tuple[str, ...]] = {
    "fusion": ("scipy", "skimage", "sklearn", "threadpoolctl", "skops", "matplotlib"),
    "render": ("mitsuba", "drjit", "trimesh", "rasterio", "pyproj"),
    "cluster": ("dask", "distributed", "bokeh"),
    "ml": ("torch",),
}
#: extra -> the extras it includes (pyproject: render = fusion + ...; all = render + cluster).
INCLUDES: dict[str, tuple[str, ...]] = {
    "render": ("fusion",),
    "all": ("render", "fusion", "cluster"),
}


class ExtraMissing(LandsafeError):
    """A command needs an optional module that is not installed."""


def extra_of(module: str) -> str | None:
    """The extra that brings top-level module ``module`` (``None``: not an optional one)."""
    top = module.split(".")[0]
    return next((extra for extra, mods in EXTRAS.items() if top in mods), None)


def installed(module: str) -> bool:
    """Whether top-level module ``module`` can be imported (found, not imported)."""
    try:
        return importlib.util.find_spec(module.split(".")[0]) is not None
    except (ImportError, ValueError):
        return False


def _covers(extra: str) -> set[str]:
    return {extra, *INCLUDES.get(extra, ())}


def _message(what: str, extra: str) -> str:
    return f"{what} needs the {extra} extra: pip install 'landsafe[{extra}]'"


def missing_extra(exc: ModuleNotFoundError, what: str, *,
                  needs: str | None = None) -> ExtraMissing | None:
    """The one-line error for ``exc`` raised while running ``what``, or ``None``.

    Only a known optional top-level module that is really not installed maps to an
    extra; any other ``ModuleNotFoundError`` (a typo, a missing submodule of an
    installed package) is a bug and gets ``None``, so it is not hidden. ``needs``
    is the extra the command declares: named instead of the module's own extra when
    it includes it (``render frame`` without scipy needs ``[render]``, not only
    ``[fusion]``).
    """
    name = exc.name or ""
    extra = extra_of(name)
    if extra is None or installed(name):
        return None
    if needs and extra in _covers(needs):
        extra = needs
    return ExtraMissing(_message(what, extra))


def require(extra: str, what: str) -> None:
    """Raise :class:`ExtraMissing` for ``what`` unless every module of ``extra`` is there."""
    for e in sorted(_covers(extra)):
        if any(not installed(m) for m in EXTRAS.get(e, ())):
            raise ExtraMissing(_message(what, extra))


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def version_lines() -> list[str]:
    """``landsafe <version>`` and the renderer's versions (or that it is not installed)."""
    lines = [f"landsafe {_version('landsafe') or '(version unknown: not installed)'}"]
    for dist in ("mitsuba", "drjit"):
        v = _version(dist)
        lines.append(f"{dist} {v}" if v else f"{dist} not installed (pip install "
                     "'landsafe[render]')")
    return lines
