"""Subcommands of `coactive` beyond the main job; each module defines `register(subparsers)`.

A command parses its arguments into a call of a pipeline module and prints the result;
the work itself lives in that module, usable without the command line. A module may
list in `ERRORS` the exception types whose message the user should see as the one-line
error (exit status 3) instead of a traceback.
"""
