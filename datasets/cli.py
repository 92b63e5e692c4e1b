"""The ``landsafe`` command line.

Each stage of the pipeline contributes its subcommands through a module with
a ``register(subparsers)`` function; this module only assembles them and turns
user errors into one line on stderr and exit code 2 (no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from landsafe.terrain.config import LandsafeError

__all__ = ["main", "build_parser"]

#: Modules that add subcommands, in the order ``landsafe --help`` lists them.
COMMAND_MODULES = (
    "landsafe.terrain.cli",
    "landsafe.datasets.render_cli",
    "landsafe.datasets.dataset_cli",
    "landsafe.datasets.evaluation.cli",
    "landsafe.datasets.bench",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        """Argparse usage errors: one line naming the problem, exit code 2."""
        self.exit(2, f"landsafe: error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="landsafe",
        description="Procedural planetary terrains, Mitsuba-rendered descent sensors "
        "and tiered sensor fusion for safe-landing assessment.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except LandsafeError as exc:
        print(f"landsafe: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        print(f"landsafe: error: {exc.strerror or exc}: {exc.filename}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("landsafe: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
