"""The one rule for every name a client gives (characters, songs, files), and the ids the store makes.

A name becomes part of files and folders on the server and of asset paths in USD clips,
so it must fit every one of them: at most `MAX_NAME` characters, letters (any script),
digits and a few punctuation marks, no control characters, no folders. Ids are 16
lowercase hex digits and no name may look like one, so a name can never reach another
upload by its id: `is_id` tells which namespace a reference is in.
"""

from __future__ import annotations

import re

MAX_NAME = 64
ID = re.compile(r"[0-9a-f]{16}")
NAME = re.compile(r"[^\W_]([\w .,+()'&!-]*[\w,+()'&!-])?")  # starts with a letter or digit, ends with no space or dot
SHOWN = 40  # characters of a refused name quoted back in a message


def shown(value: str) -> str:
    """`value` as a message quotes it: repr, cut to its first SHOWN characters (a long one would not fit)."""
    return repr(value) if len(value) <= SHOWN else repr(value[:SHOWN]) + f"... ({len(value)} characters)"


def is_id(ref: str) -> bool:
    """Whether `ref` is in the id namespace (16 lowercase hex digits) rather than the name one."""
    return bool(ID.fullmatch(ref))


def check_name(value: str, what: str, fix: str) -> str:
    """`value` if it is a valid name, else a ValueError that says what is wrong with it and `fix`.

    Parameters
    ----------
    value : str
        The name as the client gave it (a character's name, a file name).
    what : str
        What it names, for the message ("the character's name", "filename").
    fix : str
        Where the client changes it, for the message.
    """
    if not value:
        raise ValueError(f"{what} is empty; {fix}")
    if len(value) > MAX_NAME:
        raise ValueError(f"{what} {shown(value)} is longer than {MAX_NAME} characters; {fix}")
    if any(not c.isprintable() for c in value):
        raise ValueError(f"{what} {shown(value)} holds a control character; {fix}")
    if is_id(value):
        raise ValueError(f"{what} {shown(value)} looks like an id (16 hex digits), which names cannot; {fix}")
    if not NAME.fullmatch(value):
        raise ValueError(f"{what} {shown(value)} may hold only letters, digits, spaces and . , + ( ) ' & ! - _, "
                         f"start with a letter or digit and end with neither a space nor a dot; {fix}")
    return value


def check_filename(value: str, suffixes: tuple[str, ...], fix: str) -> str:
    """A file name as the client's disk has it: a valid name, no folders, ending in one of `suffixes`."""
    if "/" in value or "\\" in value:
        raise ValueError(f"filename {shown(value)}: name the file without folders; {fix}")
    check_name(value, "filename", fix)
    if not value.lower().endswith(tuple(suffixes)):
        raise ValueError(f"filename {shown(value)} must end in {', '.join(suffixes)}; {fix}")
    return value
