"""The limits every reader of a character file keeps, and the error each of them raises.

Shared by `service.body.character` (JSON files) and `service.body.importer` (URDF, MJCF),
so that neither needs the other for them.
"""

SPHERICAL_AXES = ("roll", "yaw", "pitch")
MAX_LINKS = 128
MAX_FILE_BYTES = 2_000_000


class CharacterError(ValueError):
    """A character file that cannot be used; the message names the offending element."""
