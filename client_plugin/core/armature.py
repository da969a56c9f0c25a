"""An armature as a Coactive character: bones become capsule links joined by spherical joints.

The add-on reads the bones out of Blender into plain `Bone`s; this module turns them into a
URDF and its NAME.coactive.json sidecar, which the server's importer checks and completes
exactly as it does any URDF (torque limits from the body's weight, babble ranges from the
limits, the rest height). The rules, stated in the UI too:

- each bone is a link whose frame is the bone's head; its capsule runs from head to tail,
  turned onto the nearest of x, y and z (the character model holds axis-aligned shapes),
  with a radius of `thickness` times the bone's length;
- the overall mass is shared among the bones by length;
- a bone's rotation limits (a Limit Rotation constraint, else its IK limits) become its joint's
  roll, pitch and yaw limits about the world x, y and z axes, each taken from the bone axis that
  lies nearest that world axis; an axis without a limit gets the importer's default for
  spherical joints, 45° either way.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

from .connection import CoactiveError

DEFAULT_LIMIT = math.pi / 4  # the importer's default for a spherical joint's unset DOF
DEFAULT_THICKNESS = 0.15  # capsule radius per metre of bone
DEFAULT_MASS = 1.0  # kg, the whole character
MIN_RADIUS = 0.002  # m
MIN_CAPSULE = 0.001  # m of cylinder between a capsule's caps
MAX_BONES = 128
# world axis of each spherical DOF (pybullet's R = Rz(yaw) Ry(pitch) Rx(roll))
DOF_AXES = {"roll": 0, "pitch": 1, "yaw": 2}
CAPSULE_RPY = {0: (0.0, math.pi / 2, 0.0), 1: (math.pi / 2, 0.0, 0.0), 2: (0.0, 0.0, 0.0)}


@dataclass(frozen=True)
class Bone:
    """A bone in world space at rest, as the add-on reads it.

    `axes` holds the bone's local x, y and z axes as world vectors (the columns of its rest
    rotation); `limits` maps a local axis ("x", "y", "z") to its (min, max) rotation in radians.
    """

    name: str
    parent: str | None
    head: tuple[float, float, float]
    tail: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], ...] = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class CharacterFiles:
    """What `UploadCharacter` takes, and what the conversion chose on the user's behalf."""

    filename: str
    urdf: bytes
    sidecar: bytes
    notes: tuple[str, ...]


def safe_name(name: str) -> str:
    """A name the importer takes (letters, digits, _ and -): every other character becomes _."""
    cleaned = re.sub(r"[^A-Za-z0-9_-]", "_", name).strip("_") or "bone"
    return cleaned[:64]


def _sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def joint_limits(bone: Bone) -> dict[str, list[float]]:
    """Roll, yaw and pitch limits of the bone's joint from its local-axis rotation limits."""
    out = {}
    for dof, world in DOF_AXES.items():
        alignment = [bone.axes[k][world] for k in range(3)]
        k = max(range(3), key=lambda i: abs(alignment[i]))
        lo, hi = bone.limits.get("xyz"[k], (-DEFAULT_LIMIT, DEFAULT_LIMIT))
        if alignment[k] < 0:
            lo, hi = -hi, -lo
        out[dof] = [float(min(lo, hi)), float(max(lo, hi))]
    return {k: out[k] for k in ("roll", "yaw", "pitch")}


def to_character(name: str, bones: list[Bone], total_mass: float = DEFAULT_MASS,
                 thickness: float = DEFAULT_THICKNESS) -> CharacterFiles:
    """The URDF and sidecar of a character made of `bones`.

    Parameters
    ----------
    name : str
        The character's name (cleaned to letters, digits, _ and -).
    bones : list of Bone
        One tree: exactly one bone without a parent.
    total_mass : float
        Kilograms, shared among the bones by length.
    thickness : float
        Capsule radius per unit of bone length.

    Returns
    -------
    CharacterFiles
        Raises CoactiveError naming the problem when the bones make no character.
    """
    if not bones:
        raise CoactiveError("the armature has no bones; add bones, or pick a built-in character", "INVALID_ARGUMENT")
    if len(bones) > MAX_BONES:
        raise CoactiveError(f"the armature has {len(bones)} bones; a character has at most {MAX_BONES}",
                            "INVALID_ARGUMENT")
    if not (total_mass > 0 and math.isfinite(total_mass)) or not (0 < thickness <= 1):
        raise CoactiveError("the overall mass must be positive and the thickness between 0 and 1", "INVALID_ARGUMENT")
    roots = [b.name for b in bones if b.parent is None]
    if len(roots) != 1:
        raise CoactiveError(f"the armature has {len(roots)} root bones ({', '.join(roots)}); a character is one "
                            "tree: parent them all under one bone", "INVALID_ARGUMENT")
    names: dict[str, str] = {}
    for b in bones:
        base, n = safe_name(b.name), 1
        candidate = base
        while candidate in names.values():
            n += 1
            candidate = f"{base}_{n}"
        names[b.name] = candidate
    lengths = {b.name: math.dist(b.head, b.tail) for b in bones}
    if min(lengths.values()) < 1e-4:
        short = [b.name for b in bones if lengths[b.name] < 1e-4]
        raise CoactiveError(f"bones {', '.join(short)} have no length", "INVALID_ARGUMENT")
    by_name = {b.name: b for b in bones}
    total_length = sum(lengths.values())
    links, joints, sidecar_joints, notes = [], [], {}, []
    for b in bones:
        length = lengths[b.name]
        direction = _sub(b.tail, b.head)
        axis = max(range(3), key=lambda i: abs(direction[i]))
        off = max(abs(direction[i]) for i in range(3) if i != axis) if length else 0.0
        if off > 0.1 * length:
            notes.append(f"bone {b.name}: its capsule is turned onto the {'xyz'[axis]} axis")
        radius = max(MIN_RADIUS, thickness * length)
        cylinder = max(MIN_CAPSULE, length - 2 * radius)
        mass = total_mass * length / total_length
        centre = " ".join(f"{0.5 * d:.6g}" for d in direction)
        rpy = " ".join(f"{a:.9g}" for a in CAPSULE_RPY[axis])
        geometry = f'<geometry><capsule radius="{radius:.6g}" length="{cylinder:.6g}"/></geometry>'
        links.append(f'  <link name="{names[b.name]}">\n'
                     f'    <inertial><origin xyz="{centre}"/><mass value="{mass:.6g}"/></inertial>\n'
                     f'    <collision><origin xyz="{centre}" rpy="{rpy}"/>{geometry}</collision>\n'
                     f'  </link>')
        if b.parent is None:
            continue
        if b.parent not in by_name:
            raise CoactiveError(f"bone {b.name}: its parent {b.parent} is not among the bones sent", "INVALID_ARGUMENT")
        origin = " ".join(f"{d:.6g}" for d in _sub(b.head, by_name[b.parent].head))
        joint = f"{names[b.name]}_joint"
        joints.append(f'  <joint name="{joint}" type="spherical">\n'
                      f'    <parent link="{names[b.parent]}"/><child link="{names[b.name]}"/>\n'
                      f'    <origin xyz="{origin}"/>\n'
                      f'  </joint>')
        sidecar_joints[joint] = {"limits": joint_limits(b)}
        if not b.limits:
            notes.append(f"bone {b.name}: no rotation limits; 45° either way per axis")
    character = safe_name(name)
    urdf = f'<?xml version="1.0"?>\n<robot name="{character}">\n' + "\n".join(links + joints) + "\n</robot>\n"
    sidecar = {"description": f"{character}: made from a Blender armature of {len(bones)} bones, "
                              f"{total_mass:g} kg", "joints": sidecar_joints}
    return CharacterFiles(f"{character}.urdf", urdf.encode(), json.dumps(sidecar, indent=1).encode(), tuple(notes))
