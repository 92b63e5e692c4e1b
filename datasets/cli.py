"""The ``landsafe`` command line.

Each stage of the pipeline contributes its subcommands through a module with
a ``register(subparsers)`` function; this module only assembles them and turns
user errors into one line on stderr and exit code 2 (no traceback).

Registering a command imports nothing heavy (the command modules import their
work inside the command functions), so ``landsafe --help`` and the commands that
read datasets run on the base install. A command that needs an extra which is not
installed fails with one line naming it (:mod:`landsafe.datasets.extras`); a
command declares the extra it needs with ``set_defaults(needs_extra="render")``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from landsafe.datasets.extras import missing_extra, version_lines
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
        """Argparse usage errors: one line naming the problem (and the subcommand), exit 2."""
        where = self.prog.removeprefix("landsafe").strip()
        self.exit(2, f"landsafe: error: {where + ': ' if where else ''}{message} "
                     f"(see {self.prog} --help)\n")


class _Version(argparse.Action):
    """``--version``: landsafe's version and Mitsuba's and drjit's (from package metadata,
    without importing them)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print("\n".join(version_lines()))
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="landsafe",
        description="Procedural planetary terrains, Mitsuba-rendered descent sensors "
        "and tiered sensor fusion for safe-landing assessment.",
    )
    parser.add_argument("--version", action=_Version,
                        help="print the versions of landsafe, Mitsuba and drjit and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def command_name(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The subcommand words ``args`` ran (``dataset build``), from the parser tree."""
    words = []
    while True:
        action = next((a for a in parser._actions
                       if isinstance(a, argparse._SubParsersAction)), None)
        name = getattr(args, action.dest, None) if action is not None else None
        if name is None:
            return " ".join(words)
        words.append(name)
        parser = action.choices[name]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except ModuleNotFoundError as exc:
        err = missing_extra(exc, command_name(parser, args),
                            needs=getattr(args, "needs_extra", None))
        if err is None:
            raise  # not an optional module: a real bug, with its traceback
        print(f"landsafe: error: {err}", file=sys.stderr)
        return 2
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
