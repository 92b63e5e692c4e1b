"""The seed plan: one root seed, one recorded child seed per random stream.

Every stream gets its own :class:`numpy.random.SeedSequence` child, addressed
by a fixed spawn key, so a stream's seed depends only on the root seed and on
*which* stream it is (terrain number, descent, frame, sensor), never on the
order samples are rendered in, the number of workers or the backend::

    root (recipe.seed)
    └── terrain k                 spawn_key (k,)        k numbers terrains over all splits
        ├── surface               (k, 0)   Terrain(spec, seed=...)
        ├── draw                  (k, 1)   the TerrainSpec draw from [terrain.vary]
        └── descent d             (k, 2 + d)
            ├── trajectory        (k, 2 + d, 0)   Descent(..., seed=...)
            ├── sun               (k, 2 + d, 1)
            ├── site              (k, 2 + d, 2)   the touchdown target
            └── frame f           (k, 2 + d, 3 + f)   render_frame(..., seed=...)
                ├── radar         (k, 2 + d, 3 + f, 0)
                ├── camera        (k, 2 + d, 3 + f, 1)
                ├── lidar         (k, 2 + d, 3 + f, 2)
                └── camera_sampler (k, 2 + d, 3 + f, 3)   Mitsuba's sampler seed

The frame stream is handed to ``render_frame`` as a SeedSequence; its
``spawn`` gives the four sensor streams above (landsafe.render.noise.STREAMS
order), so the recorded seeds are the ones the renderer used.

Terrains are numbered train first, then val, then test, so every terrain
(and so every terrain seed) belongs to exactly one split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from landsafe.render.noise import STREAMS

__all__ = ["Stream", "terrain_stream", "descent_stream", "frame_stream", "NOISE_STREAMS"]

#: Child streams of a frame stream, in spawn-key order: the three sensors' noise
#: and Mitsuba's sampler seed. They are the streams ``render_frame`` spawns
#: (landsafe.render.noise.STREAMS), so the recorded seeds are the used ones.
#: Not the sensor names (those are landsafe.terrain.tables.SENSORS).
NOISE_STREAMS: tuple[str, ...] = STREAMS


@dataclass(frozen=True)
class Stream:
    """One random stream: the root entropy and the spawn key that address it."""

    entropy: int
    spawn_key: tuple[int, ...]

    def child(self, i: int) -> Stream:
        return Stream(self.entropy, (*self.spawn_key, int(i)))

    @property
    def sequence(self) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.entropy, spawn_key=self.spawn_key)

    @property
    def seed(self) -> int:
        """A 63-bit integer seed drawn from this stream (for APIs taking an int)."""
        hi, lo = self.sequence.generate_state(2, np.uint32)
        return (int(hi) << 32 | int(lo)) & (2**63 - 1)

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.sequence)

    def to_dict(self) -> dict:
        return {"seed": self.seed, "spawn_key": list(self.spawn_key)}


def terrain_stream(root_seed: int, k: int) -> Stream:
    """Stream of terrain number ``k`` (children: 0 surface, 1 draw, 2+d descents)."""
    return Stream(int(root_seed), (int(k),))


def descent_stream(root_seed: int, k: int, d: int) -> Stream:
    """Stream of descent ``d`` over terrain ``k`` (children: 0 trajectory, 1 sun, 2 site,
    3+f frames)."""
    return terrain_stream(root_seed, k).child(2 + int(d))


def frame_stream(root_seed: int, k: int, d: int, f: int) -> Stream:
    """Stream of frame ``f`` (children: one per name in :data:`NOISE_STREAMS`)."""
    return descent_stream(root_seed, k, d).child(3 + int(f))
