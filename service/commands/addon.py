"""`coactive addon`: build the Blender extension's installable zips (client_plugin/build.py)."""

from __future__ import annotations

from client_plugin.build import BuildError, build
from service.commands import help_line

ERRORS = (BuildError,)


def register(sub) -> None:
    p = sub.add_parser("addon", help=help_line("addon"),
                       description="Stage client_plugin's add-on with the grpcio and protobuf wheels it needs and "
                                   "build it with Blender's extension CLI (from the bpy wheel); each zip is "
                                   "validated. Install one in Blender: Edit > Preferences > Get Extensions > "
                                   "Install from Disk.")
    p.add_argument("--output", "-o", default="out/addon", help="folder for the zips (default: out/addon)")
    p.set_defaults(func=run)


def run(args) -> int:
    for built in build(args.output):
        print(f"wrote {built.path} ({built.platform}, {built.path.stat().st_size / 1e6:.1f} MB)")
    return 0
