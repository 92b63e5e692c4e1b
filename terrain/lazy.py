"""Lazy package namespaces: a package's public names imported on first use (PEP 562).

A package ``__init__`` that imports its submodules to re-export their names pulls
every dependency of every submodule into ``import package``: reading a dataset would
import the renderer. :func:`lazy_namespace` instead maps each public name to the
module that defines it and imports that module when the name is first used::

    _EXPORTS = {"open": "landsafe.datasets.reader", "build": "landsafe.datasets.build"}
    lazy_namespace(__name__, _EXPORTS, rename={"open": "open_dataset"})

A name that is also the name of a submodule (the function ``build`` of the module
``landsafe.datasets.build``) needs care: importing the submodule sets the package
attribute ``build`` to the module, which would hide the function (a module
``__getattr__`` is asked only for missing attributes). Such names are properties of
the package's module class, so ``package.build`` is always the function, as it is
with an eager ``from .build import build``.
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Mapping

__all__ = ["lazy_namespace"]


def lazy_namespace(package: str, exports: Mapping[str, str], *,
                   rename: Mapping[str, str] | None = None) -> None:
    """Make the names of ``exports`` (name -> module) of ``package`` load on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (it must already be in ``sys.modules``).
    exports : mapping
        Public name -> the module (absolute name) that defines it.
    rename : mapping, optional
        Public name -> the name it has in its module, where they differ
        (``open`` is ``open_dataset`` in ``landsafe.datasets.reader``).
    """
    module = sys.modules[package]
    exports = dict(exports)
    rename = dict(rename or {})
    shadowed = {n for n, m in exports.items() if m == f"{package}.{n}"}

    def load(name: str):
        return getattr(importlib.import_module(exports[name]), rename.get(name, name))

    def __getattr__(self, name: str):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = load(name)
        if name not in shadowed:
            self.__dict__[name] = value  # later lookups skip __getattr__
        return value

    def __dir__(self):
        return sorted(set(self.__dict__) | set(exports))

    namespace = {"__getattr__": __getattr__, "__dir__": __dir__}
    assigned: dict[str, object] = {}  # values set from outside (monkeypatch), per name
    for name in shadowed:
        def fget(self, name=name):
            return assigned[name] if name in assigned else load(name)

        def fset(self, value, name=name):
            if isinstance(value, types.ModuleType) and value.__name__ == exports[name]:
                return  # the import system recording the submodule: keep the function
            assigned[name] = value

        def fdel(self, name=name):
            assigned.pop(name, None)

        namespace[name] = property(fget, fset, fdel)
    module.__class__ = type("LazyPackage", (types.ModuleType,), namespace)
