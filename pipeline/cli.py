"""The ``mlo`` command line.

Each subcommand lives in its own module under :mod:`pipeline.commands`, which
defines ``add_arguments(parser)`` and ``run(args) -> int``. The table below maps
names to modules; a module is imported only when its command is used, so
``mlo --help`` stays fast.

mlo's own warnings (:class:`mlo.errors.MLOWarning` and its subclasses: input that
was repaired, e.g. navigation interpolated) reach the user as one line each on
stderr, ``mlo COMMAND: warning: MESSAGE``, each message once per run
(:class:`WarningPrinter`, installed by :func:`main` for the command's run only);
other libraries' warnings keep Python's own format.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import warnings
from typing import Any, TextIO

from mlo import __version__
from mlo.errors import MLOError, MLOWarning

__all__ = ["COMMANDS", "WarningPrinter", "build_parser", "main"]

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


class WarningPrinter:
    """A :func:`warnings.showwarning` that prints mlo's warnings as one line, each once.

    An :class:`~mlo.errors.MLOWarning` (or subclass) is printed to ``file`` (default
    ``sys.stderr`` at the time of the warning) as ``mlo COMMAND: warning: MESSAGE``,
    without Python's source file, line number and code line; a message already
    printed in this run is not printed again. Any other warning goes to ``fallback``
    (Python's own :func:`warnings.showwarning`) unchanged. Filters are untouched:
    which warnings are shown, ignored or raised is still up to them.

    Parameters
    ----------
    command : str
        The subcommand, for the prefix.
    fallback : callable
        Where other warnings go, with the arguments of :func:`warnings.showwarning`.
    """

    def __init__(self, command: str, fallback: Any) -> None:
        self.command = command
        self.fallback = fallback
        self.shown: set[str] = set()

    def __call__(
        self,
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        if not issubclass(category, MLOWarning):
            self.fallback(message, category, filename, lineno, file, line)
            return
        text = " ".join(str(message).split())
        if text in self.shown:
            return
        self.shown.add(text)
        stream = sys.stderr if file is None else file
        with contextlib.suppress(OSError):  # a broken stderr must not fail the command
            print(f"mlo {self.command}: warning: {text}", file=stream, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mlo`` console script.

    Runs the command with a :class:`WarningPrinter` as :func:`warnings.showwarning`
    (restored afterwards); an :class:`~mlo.errors.MLOError` is printed as
    ``mlo COMMAND: error: MESSAGE`` and gives exit status 2.
    """
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = WarningPrinter(args.command, warnings.showwarning)
        try:
            return int(_load(args._module).run(args) or 0)
        except MLOError as exc:
            print(f"mlo {args.command}: error: {exc}", file=sys.stderr)
            return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
