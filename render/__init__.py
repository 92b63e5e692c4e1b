"""landsafe.render: physically based descent sensors rendered with Mitsuba 3."""

from landsafe.render.geometry import Sun

__all__ = ["Sun"]
