"""`coactive`: the command line over the pipeline, one module of `service.commands` per subcommand.

Every failure an animator can cause (a bad song, an unknown character, an unwritable
output) ends in one line on stderr that names the problem, and a non-zero exit.
"""

from __future__ import annotations

import argparse
import sys

from exporters.errors import ExportError
from service.body.rules import CharacterError
from service.commands import COMMANDS, help_line, module_of
from service.executor import ExecutorError

EXIT_USAGE = 2
EXIT_INPUT = 3


def build_parser(command: str | None = None, every: bool = False) -> argparse.ArgumentParser:
    """The parser of `coactive` with the arguments of `command` (of every command with `every`).

    The other commands get their one-line help alone, so that `coactive` imports the
    module of the command it runs and no other.
    """
    parser = argparse.ArgumentParser(
        prog="coactive",
        description="Make physically simulated characters dance to any song, without motion capture.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    full = {m for m, _ in COMMANDS.values()} if every else {COMMANDS[command][0]} if command in COMMANDS else set()
    registered: set[str] = set()
    for name, (module, _) in COMMANDS.items():
        if module not in full:
            sub.add_parser(name, help=help_line(name))
        elif module not in registered:
            module_of(name).register(sub)
            registered.add(module)
    return parser


def _command(argv: list[str]) -> str | None:
    """The command an argument list asks for: its first argument that is not an option."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    command = _command(argv)
    args = build_parser(command).parse_args(argv)
    # what any command may meet (a clip, a character, a worker pool) and what its own module lists
    user_errors = (ExportError, CharacterError, ExecutorError) + tuple(getattr(module_of(command), "ERRORS", ()))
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
