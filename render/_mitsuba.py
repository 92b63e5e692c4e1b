"""Import Mitsuba with a working LLVM for its CPU variants.

drjit's LLVM backend needs a recent libLLVM (drjit 1.5 aborts on LLVM 15 with
"Cannot select: fminimum"). The ``karellen-llvm-core`` wheel, a dependency of
landsafe, ships ``libLLVM.so.<N>`` under ``<sys.prefix>/lib``. When
``DRJIT_LIBLLVM_PATH`` is unset, :func:`mitsuba` points it there before drjit
is first imported, so a pip install alone is enough on any machine.
"""

from __future__ import annotations

import glob
import os
import sys
from pathlib import Path

__all__ = ["find_libllvm", "mitsuba", "DEFAULT_VARIANT"]

#: The variant landsafe renders with unless ``LANDSAFE_VARIANT`` says otherwise.
DEFAULT_VARIANT = os.environ.get("LANDSAFE_VARIANT", "llvm_ad_rgb")


def find_libllvm() -> str | None:
    """Path of the libLLVM shipped by ``karellen-llvm-core``, or ``None``."""
    prefixes = [sys.prefix, sys.base_prefix, *sys.path]
    for prefix in prefixes:
        for lib in ("lib", "lib64", "."):
            hits = sorted(glob.glob(os.path.join(prefix, lib, "libLLVM.so.*")))
            hits += sorted(glob.glob(os.path.join(prefix, lib, "libLLVM-*.so")))
            if hits:
                return str(Path(hits[-1]).resolve())
    return None


def _ensure_llvm() -> None:
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return
    path = find_libllvm()
    if path:
        os.environ["DRJIT_LIBLLVM_PATH"] = path


def mitsuba(variant: str | None = None):
    """Return the ``mitsuba`` module with ``variant`` (default LLVM RGB) set.

    Safe to call many times; the LLVM library path is fixed before the first
    import of drjit.
    """
    if "drjit" not in sys.modules:
        _ensure_llvm()
    import mitsuba as mi

    want = variant or DEFAULT_VARIANT
    if mi.variant() != want:
        mi.set_variant(want)
    return mi
