"""The subcommands of `coactive`, one module each, listed in the order `coactive --help` shows them.

A command parses its arguments into a call of a library function and prints the
result; the work itself lives in that function, usable without the command line. Each
module defines `register(subparsers)`, which adds its commands with their one-line help
from `COMMANDS`, and may list in `ERRORS` the exception types whose message the user
should see as the one-line error (exit status 3) instead of a traceback.

The table names each command's module rather than importing it, so that `coactive` imports
only the module of the command it runs: `coactive --help` and `coactive walk` do not pay
for librosa, USD or the gRPC server where they do not use them.
"""

from __future__ import annotations

import importlib
from types import ModuleType

# command: (its module in this package, its one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "dance": ("dance", "choreograph and perform a song; write a USD clip, a JSON report and a PNG"),
    "analyze": ("analyze", "print the music analysis of a song"),
    "demo-song": ("demo_song", "write the bundled demo song (generated, about 75 s)"),
    "characters": ("characters", "list the built-in characters"),
    "coactivations": ("gallery", "gallery of the top coactivations: a USD clip each and a filmstrip PNG"),
    "babble-map": ("gallery", "2-D t-SNE map of the babble poses, coloured by episode or dominant coactivation"),
    "moves": ("moves", "discover a character's dance moves (GAN or random exploration) and save the vocabulary"),
    "serve": ("service", "run the headless gRPC service"),
    "batch": ("service", "turn songs into USD clips through a running service"),
    "train-dance": ("train_dance", "train a character's dance controller (PPO) and write its policy file"),
    "walk": ("walk", "learn (or reuse) a gait in coactivation space and write it as a USD clip"),
    "gait-plot": ("walk", "draw the foot-contact diagram of a gait clip"),
    "addon": ("addon", "build the Blender add-on's installable zips, one per platform"),
}


def help_line(command: str) -> str:
    """The one-line help of a command, as `coactive --help` lists it."""
    return COMMANDS[command][1]


def module_of(command: str) -> ModuleType:
    """The module that registers and runs a command (imported now)."""
    return importlib.import_module(f"{__name__}.{COMMANDS[command][0]}")
