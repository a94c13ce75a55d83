"""Entry point of the ``scatterkit`` command: dispatch to the sub-command modules.

Exit status: 0 success, 1 failure, 2 bad input (a file or an argument). Errors the user can fix
are printed on one line, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

#: Sub-command name -> module under ``scatterkit.cli`` with ``add_parser`` and ``run``.
COMMANDS: dict[str, str] = {
    "info": "info",
    "convert": "convert",
    "synth": "synth",
    "brdf": "brdf",
    "validate": "validate",
    "flatland": "flatland",
    "table": "table",
    "export": "export",
    "view": "view",
    "plot": "plot",
    "fit": "fit",
    "simulate-measurement": "simulate",
    "render": "render",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 with one line, as for bad files
        self.print_usage(sys.stderr)
        print(f"scatterkit: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    from scatterkit import __version__

    parser = _Parser(prog="scatterkit", description="Surface-scatter analysis of height maps.")
    parser.add_argument("--version", action="version", version=f"scatterkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for module_name in COMMANDS.values():
        module = importlib.import_module(f"scatterkit.cli.{module_name}")
        module.add_parser(sub)
    return parser


def _format_warning(message, category, filename, lineno, file=None, line=None):
    return f"scatterkit: warning: {message}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    from scatterkit.errors import ScatterkitError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    warnings.formatwarning = _format_warning
    try:
        return int(args.func(args) or 0)
    except ScatterkitError as exc:
        print(f"scatterkit: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1
    except KeyboardInterrupt:
        print("scatterkit: interrupted", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader went away (e.g. `scatterkit info ... | head`)
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
