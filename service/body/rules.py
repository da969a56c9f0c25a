"""The limits every reader of a character file keeps, and the error each of them raises.

Shared by `service.body.character` (JSON files) and `service.body.importer` (URDF, MJCF),
so that neither needs the other for them.
"""

SPHERICAL_AXES = ("roll", "yaw", "pitch")
MAX_LINKS = 128
MAX_FILE_BYTES = 2_000_000
# physical ranges: beyond them pybullet's solver blows up or the value is a typo
MIN_SIZE, MAX_LENGTH = 1e-4, 100.0  # m: a shape's dimensions, and how far any origin or offset may reach
MIN_MASS, MAX_MASS = 1e-6, 1e5  # kg per link
MAX_TORQUE = 1e6  # N m
MAX_GAIN = 10.0  # the PD motor's position and velocity gains (pybullet's positionGain/velocityGain)
MAX_FRICTION = 10.0


class CharacterError(ValueError):
    """A character file that cannot be used; the message names the offending element."""
