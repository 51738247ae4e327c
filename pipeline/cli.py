"""The ``mlo`` command line.

Each subcommand lives in its own module under :mod:`pipeline.commands`, which
defines ``add_arguments(parser)`` and ``run(args) -> int``. The table below maps
names to modules; a module is imported only when its command is used, so
``mlo --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mlo import __version__
from mlo.errors import MLOError

__all__ = ["COMMANDS", "build_parser", "main"]

#: name -> (module under pipeline.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "info": ("info", "summarise an XTF leg: sonar, channels, pings, range, navigation"),
    "quicklook": ("quicklook", "write a ground-range waterfall of both sides with the nav track"),
    "simulate": ("simulate", "simulate a lawn-mower survey as XTF legs plus truth.json"),
    "detect": ("detect", "detect and extract contacts in one leg"),
    "classify": ("classify", "classify the contacts written by 'mlo detect'"),
    "run": ("run", "run the whole pipeline on XTF legs"),
    "demo": ("demo", "simulate the built-in survey, run it, and score it against its truth"),
    "score": ("score", "score a run's targets and contacts against a survey's truth"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser.

    Only the module of ``command`` (when given) is imported to add its arguments,
    so one command's import cost or failure never touches another command.
    """
    parser = argparse.ArgumentParser(prog="mlo", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mlo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_text) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        sp.set_defaults(_module=module)
        if name == command:
            _load(module).add_arguments(sp)
    return parser


def _load(module: str):
    return importlib.import_module(f"pipeline.commands.{module}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mlo`` console script."""
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    try:
        return int(_load(args._module).run(args) or 0)
    except MLOError as exc:
        print(f"mlo {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
