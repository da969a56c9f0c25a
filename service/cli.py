"""`coactive`: the command line over the pipeline, one module of `service.commands` per subcommand.

Every failure an animator can cause (a bad song, an unknown character, an unwritable
output) ends in one line on stderr that names the problem, and a non-zero exit.
"""

from __future__ import annotations

import argparse
import sys

from exporters.usd import ExportError
from service.commands import COMMANDS

EXIT_USAGE = 2
EXIT_INPUT = 3


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coactive",
        description="Make physically simulated characters dance to any song, without motion capture.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    user_errors = (ExportError,) + tuple(e for m in COMMANDS for e in getattr(m, "ERRORS", ()))
    try:
        return args.func(args)
    except user_errors as e:
        print(f"coactive: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as e:
        print(f"coactive: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("coactive: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
