"""argparse ``type=`` converters shared by every ``landsafe`` subcommand."""

from __future__ import annotations

import argparse

__all__ = ["non_negative_int", "positive_int"]


def _int_at_least(lo: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < lo:
            raise argparse.ArgumentTypeError(
                f"{value} is out of range: expected an integer >= {lo}")
        return value

    parse.__name__ = f"integer >= {lo}"
    return parse


#: argparse ``type=`` for seeds and counts that may be zero.
non_negative_int = _int_at_least(0)
#: argparse ``type=`` for counts that must be at least one.
positive_int = _int_at_least(1)
