"""`coactive characters`: the built-in characters, one line each."""

from __future__ import annotations

from service.body.character import builtin_names, load
from service.commands import help_line


def register(sub) -> None:
    p = sub.add_parser("characters", help=help_line("characters"))
    p.set_defaults(func=run)


def run(args) -> int:
    for name in builtin_names():
        ch = load(name)
        print(f"{name}: {len(ch.links)} links, {len(ch.joints)} joints, {ch.dof_count} DOF. {ch.description}")
    return 0
