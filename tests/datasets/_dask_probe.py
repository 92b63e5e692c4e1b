"""A renderer for the Dask tests that reports how its process was set up to render.

:class:`ProbeRenderer` writes the fake renderer's samples and adds to each
sample's ``meta.json`` a ``probe`` record of its process, read back there:

* ``drjit_threads``: the drjit thread count after a real
  :class:`~landsafe.datasets.renderer.MitsubaRenderer` was built in the process
  (Mitsuba is imported, nothing is rendered), i.e. what a real build renders on;
* ``alloc_faults``: the minor page faults of allocating, filling and freeing a
  1 MiB numpy array 64 times. glibc's adaptive malloc serves the repeats from
  the heap (a few hundred faults in all); with its mmap threshold pinned at
  128 KiB (``MALLOC_TRIM_THRESHOLD_`` set, as the Dask nanny does) every array
  is a fresh ``mmap``: 256 faults each, ~16 000 in all.

The arrays stay below numpy's 4 MiB huge-page advice, so the count is in 4 KiB pages.
"""

from __future__ import annotations

import os
import resource

import numpy as np
from _datasets_helpers import FakeRenderer

PROBE = "_dask_probe:ProbeRenderer"
ALLOC_BYTES = 1 << 20
ALLOC_REPEATS = 64


def alloc_faults(nbytes: int = ALLOC_BYTES, repeats: int = ALLOC_REPEATS) -> int:
    """Minor page faults of this process over ``repeats`` fill-and-free cycles of ``nbytes``."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(repeats):
        a = np.ones(nbytes // 8)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


class ProbeRenderer(FakeRenderer):
    def __init__(self, recipe):
        from landsafe.datasets.renderer import MitsubaRenderer

        super().__init__(recipe)
        MitsubaRenderer(recipe)  # applies the build's thread setting, as a real build does
        import drjit as dr

        self.drjit_threads = int(dr.thread_count())

    def render(self, task):
        data = super().render(task)
        data.meta["probe"] = {"drjit_threads": self.drjit_threads, "pid": os.getpid(),
                              "alloc_faults": alloc_faults()}
        return data
