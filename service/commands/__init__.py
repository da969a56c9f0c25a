"""The subcommands of `coactive`, one module each, listed in the order `coactive --help` shows them.

A command parses its arguments into a call of a library function and prints the
result; the work itself lives in that function, usable without the command line. Each
module defines `register(subparsers)` and may list in `ERRORS` the exception types whose
message the user should see as the one-line error (exit status 3) instead of a traceback.
"""

from service.commands import addon, analyze, characters, dance, demo_song, gallery, moves, service, train_dance, walk

COMMANDS = (dance, analyze, demo_song, characters, gallery, moves, service, train_dance, walk, addon)
