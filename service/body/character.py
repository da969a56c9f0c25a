"""Characters as data: parse, validate and turn a character file into a pybullet URDF.

`load(name_or_path)` gives a validated `Character` from a built-in name, a JSON character
file, or a URDF/MJCF file (through `service.body.importer`); `parse` validates decoded
data; `to_urdf` writes the URDF pybullet loads. Degrees of freedom are ordered joint by
joint in file order, a spherical joint giving three (roll, yaw, pitch), a revolute one;
everything downstream uses this order. The file format is in docs/design/body.md.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

import characters as _builtin
from service.body.importer import SUFFIXES, import_file
from service.body.rules import (
    MAX_FILE_BYTES,
    MAX_FRICTION,
    MAX_GAIN,
    MAX_LENGTH,
    MAX_LINKS,
    MAX_MASS,
    MAX_TORQUE,
    MIN_MASS,
    MIN_SIZE,
    SPHERICAL_AXES,
    CharacterError,
)

MAX_ANGLE = 100.0  # rad (or rad/s) at either end of a joint or babble range: past that it is a typo

__all__ = ["SPHERICAL_AXES", "SHAPES", "JOINT_TYPES", "MAX_LINKS", "MAX_FILE_BYTES", "CharacterError", "Link", "Joint",
           "Character", "CAPSULE_RPY", "builtin_names", "resolve", "load", "parse", "inertia", "to_urdf"]

SHAPES = ("box", "capsule", "sphere")
# roll, pitch, yaw that turn a capsule (pybullet's lie along z) onto the link's axis
CAPSULE_RPY = {"x": (0, math.pi / 2, 0), "y": (math.pi / 2, 0, 0), "z": (0, 0, 0)}
JOINT_TYPES = ("spherical", "revolute")


@dataclass(frozen=True)
class Link:
    name: str
    shape: str
    size: tuple[float, ...]  # box: full extents (x, y, z); capsule: (radius, length); sphere: (radius,)
    mass: float
    axis: str = "x"  # capsule axis in the link frame
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # geometry centre in the link frame
    friction: float = 0.8


@dataclass(frozen=True)
class Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float]  # revolute only
    lower: tuple[float, ...]  # per DOF
    upper: tuple[float, ...]
    max_torque: float
    kp: float
    kd: float
    babble_angle: tuple[tuple[float, float], ...]  # per DOF
    babble_velocity: tuple[tuple[float, float], ...]
    follow_parent: bool = False
    # per DOF, the range calm dance moves swing within; None: the joint limits (a gait may need more swing
    # than a standing dance keeps its balance with)
    dance: tuple[tuple[float, float], ...] | None = None

    @property
    def dof_count(self) -> int:
        return 3 if self.type == "spherical" else 1

    @property
    def dof_names(self) -> list[str]:
        if self.type == "spherical":
            return [f"{self.name}.{a}" for a in SPHERICAL_AXES]
        return [self.name]


@dataclass(frozen=True)
class Character:
    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    root: str
    root_height: float
    forbidden_ground_links: tuple[str, ...]
    mirror_joints: dict[str, str]
    source_hash: str
    description: str = ""
    warnings: tuple[str, ...] = field(default=())

    @property
    def dof_count(self) -> int:
        return sum(j.dof_count for j in self.joints)

    @property
    def dof_names(self) -> list[str]:
        return [n for j in self.joints for n in j.dof_names]

    @property
    def dof_slices(self) -> list[slice]:
        out, i = [], 0
        for j in self.joints:
            out.append(slice(i, i + j.dof_count))
            i += j.dof_count
        return out

    def per_dof(self, attr: str) -> np.ndarray:
        return np.array([v for j in self.joints for v in getattr(j, attr)], dtype=float)

    @property
    def lower(self) -> np.ndarray:
        return self.per_dof("lower")

    @property
    def upper(self) -> np.ndarray:
        return self.per_dof("upper")

    @property
    def dance_range(self) -> np.ndarray:
        """(d, 2) per DOF, the range calm dance moves swing within (the joint limits unless narrowed)."""
        return np.array([r for j in self.joints for r in (j.dance or zip(j.lower, j.upper))], dtype=float)

    @property
    def dance_lower(self) -> np.ndarray:
        return self.dance_range[:, 0]

    @property
    def dance_upper(self) -> np.ndarray:
        return self.dance_range[:, 1]

    @property
    def babble_angle(self) -> np.ndarray:
        """(d, 2) lower/upper of initial and target angles for babble."""
        return self.per_dof("babble_angle").reshape(-1, 2)

    @property
    def babble_velocity(self) -> np.ndarray:
        return self.per_dof("babble_velocity").reshape(-1, 2)

    @property
    def total_mass(self) -> float:
        return sum(l.mass for l in self.links)

    def link(self, name: str) -> Link:
        return next(l for l in self.links if l.name == name)

    def parent_joint(self, joint: Joint) -> Joint | None:
        return next((j for j in self.joints if j.child == joint.parent), None)

    def mirror_permutation(self) -> tuple[np.ndarray, np.ndarray]:
        """Index and sign per DOF that reflect a pose across the sagittal (x-z) plane.

        Reflection negates rotations about x and z and keeps rotations about y, and
        swaps each left joint with its right partner.
        """
        index, sign = [], []
        starts = dict(zip((j.name for j in self.joints), (s.start for s in self.dof_slices)))
        for j in self.joints:
            partner = self.mirror_joints.get(j.name, j.name)
            base = starts[partner]
            if j.type == "spherical":
                index += [base, base + 1, base + 2]
                sign += [-1.0, -1.0, 1.0]
            else:
                index.append(base)
                sign.append(1.0 if abs(j.axis[1]) > 0.5 else -1.0)
        return np.array(index), np.array(sign)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in Path(_builtin.__file__).parent.glob("*.json"))


def resolve(name_or_path: str | os.PathLike) -> Path:
    """A built-in character name or a path to the user's own file (.json, .urdf, .xml or .mjcf)."""
    text = str(name_or_path)
    builtin = Path(_builtin.__file__).parent / f"{text}.json"
    looks_like_path = "/" in text or os.sep in text or Path(text).suffix.lower() in (".json", *SUFFIXES)
    if not looks_like_path and builtin.exists():
        return builtin
    path = Path(text)
    if path.is_file():
        return path
    raise CharacterError(
        f"unknown character {text!r}: use a built-in name ({', '.join(builtin_names())}) "
        "or the path to a character file (.json, or URDF .urdf, or MJCF .xml/.mjcf)"
    )


def load(name_or_path: str | os.PathLike) -> Character:
    """A validated character from a built-in name or a character file.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A built-in name (see `builtin_names`) or the path of a JSON character file, or
        of a URDF (.urdf) or MJCF (.xml, .mjcf) file, which goes through
        `service.body.importer` first.

    Returns
    -------
    Character
        The validated character; its `warnings` say what was assumed or changed, and its
        `source_hash` covers the file (and an imported file's sidecar).

    Raises
    ------
    CharacterError
        For an unknown name or a file that breaks a rule; the message starts with the path.
    """
    path = resolve(name_or_path)
    if path.suffix.lower() in SUFFIXES:
        try:
            imported = import_file(path)
            ch = parse(imported.data, source_hash=imported.source_hash)
        except CharacterError as e:
            raise CharacterError(f"{path}: {e}") from None
        return replace(ch, warnings=imported.warnings + ch.warnings)
    if path.stat().st_size > MAX_FILE_BYTES:
        raise CharacterError(f"{path}: file is larger than {MAX_FILE_BYTES} bytes")
    raw = path.read_bytes()
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CharacterError(f"{path}: not valid JSON ({e})") from None
    try:
        return parse(data, source_hash=hashlib.sha256(raw).hexdigest()[:16])
    except CharacterError as e:
        raise CharacterError(f"{path}: {e}") from None


def _num(v, where: str, positive=False, within: tuple[float, float] | None = None, unit: str = "") -> float:
    """A finite number; with `within`, one inside that closed range (the ranges of rules.py)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CharacterError(f"{where}: expected a finite number, got {v!r}")
    if positive and v <= 0:
        raise CharacterError(f"{where}: must be positive, got {v!r}")
    if within is not None and not within[0] <= v <= within[1]:
        raise CharacterError(f"{where}: {v:g}{unit} lies outside {within[0]:g} to {within[1]:g}{unit}")
    return float(v)


def _vec(v, n: int, where: str, positive=False, within: tuple[float, float] | None = None,
         unit: str = "") -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise CharacterError(f"{where}: expected a list of {n} numbers, got {v!r}")
    return tuple(_num(x, f"{where}[{i}]", positive, within, unit) for i, x in enumerate(v))


def _range(v, where: str) -> tuple[float, float]:
    lo, hi = _vec(v, 2, where, within=(-MAX_ANGLE, MAX_ANGLE))
    if lo > hi:
        raise CharacterError(f"{where}: lower bound {lo} is above upper bound {hi}")
    return lo, hi


def _name(v, where: str) -> str:
    if not isinstance(v, str) or not v or not all(c.isalnum() or c in "_-" for c in v):
        raise CharacterError(f"{where}: name must be letters, digits, '_' or '-', got {v!r}")
    return v


def _element(d, kind: str, i: int) -> tuple[str, str]:
    """Name of the i-th link or joint, and how messages about it name it."""
    if not isinstance(d, dict):
        raise CharacterError(f"{kind}s[{i}]: expected an object")
    name = _name(d.get("name"), f"{kind}s[{i}].name")
    return name, f"{kind} {name!r}"


def _parse_link(d, i: int) -> Link:
    name, where = _element(d, "link", i)
    shape = d.get("shape")
    if shape not in SHAPES:
        raise CharacterError(f"{where}: shape must be one of {SHAPES}, got {shape!r}")
    n = {"box": 3, "capsule": 2, "sphere": 1}[shape]
    size = _vec(d.get("size"), n, f"{where}.size", positive=True, within=(MIN_SIZE, MAX_LENGTH), unit=" m")
    axis = d.get("axis", "x")
    if axis not in ("x", "y", "z"):
        raise CharacterError(f"{where}.axis: must be 'x', 'y' or 'z', got {axis!r}")
    return Link(
        name=name,
        shape=shape,
        size=size,
        mass=_num(d.get("mass"), f"{where}.mass", positive=True, within=(MIN_MASS, MAX_MASS), unit=" kg"),
        axis=axis,
        offset=_vec(d.get("offset", [0, 0, 0]), 3, f"{where}.offset", within=(-MAX_LENGTH, MAX_LENGTH), unit=" m"),
        friction=_num(d.get("friction", 0.8), f"{where}.friction", positive=True, within=(0, MAX_FRICTION)),
    )


def _parse_joint(d, i: int, warnings: list[str]) -> Joint:
    name, where = _element(d, "joint", i)
    jtype = d.get("type")
    if jtype not in JOINT_TYPES:
        raise CharacterError(f"{where}: type must be one of {JOINT_TYPES}, got {jtype!r}")
    n = 3 if jtype == "spherical" else 1
    axis = (0.0, 0.0, 0.0)
    if jtype == "revolute":
        axis = _vec(d.get("axis"), 3, f"{where}.axis")
        norm = math.sqrt(sum(a * a for a in axis))
        if norm < 1e-9:
            raise CharacterError(f"{where}.axis: must not be zero")
        axis = tuple(a / norm for a in axis)
    keys = SPHERICAL_AXES if jtype == "spherical" else ("angle",)

    def per_dof(block, what: str, default):
        if block is None:
            return None
        if jtype == "revolute":
            return (_range(block, f"{where}.{what}"),)
        if not isinstance(block, dict) or set(block) - set(keys):
            raise CharacterError(f"{where}.{what}: expected an object with keys {keys}, got {block!r}")
        return tuple(_range(block.get(k, default), f"{where}.{what}.{k}") for k in keys)

    limits = per_dof(d.get("limits"), "limits", None)
    if limits is None:
        raise CharacterError(f"{where}: missing 'limits' (joint-angle range per DOF, radians)")
    babble = d.get("babble") or {}
    angle = per_dof(babble.get("angle"), "babble.angle", [0, 0])
    velocity = per_dof(babble.get("velocity"), "babble.velocity", [0, 0])
    if angle is None:
        angle = tuple((0.5 * lo, 0.5 * hi) for lo, hi in limits)
        warnings.append(f"{where}: no babble angle range; using half of its joint limits")
    if velocity is None:
        velocity = tuple((0.0, 0.0) for _ in range(n))
    for k, ((lo, hi), (blo, bhi)) in enumerate(zip(limits, angle)):
        if blo < lo - 1e-9 or bhi > hi + 1e-9:
            raise CharacterError(
                f"{where}: babble angle range [{blo}, {bhi}] of DOF {keys[k]} lies outside its limits [{lo}, {hi}]"
            )
    dance = None
    if d.get("dance") is not None:  # the DOFs it leaves out dance within their limits
        block = d["dance"]
        if jtype == "spherical" and isinstance(block, dict) and not set(block) - set(keys):
            block = {k: block.get(k, list(limits[i])) for i, k in enumerate(keys)}
        dance = per_dof(block, "dance", None)
        for k, ((lo, hi), (dlo, dhi)) in enumerate(zip(limits, dance)):
            if dlo < lo - 1e-9 or dhi > hi + 1e-9 or not dlo <= 0 <= dhi:
                raise CharacterError(f"{where}: dance range [{dlo}, {dhi}] of DOF {keys[k]} must hold the rest "
                                     f"angle 0 and lie within its limits [{lo}, {hi}]")
    return Joint(
        name=name,
        type=jtype,
        parent=_name(d.get("parent"), f"{where}.parent"),
        child=_name(d.get("child"), f"{where}.child"),
        origin=_vec(d.get("origin"), 3, f"{where}.origin", within=(-MAX_LENGTH, MAX_LENGTH), unit=" m"),
        axis=axis,
        lower=tuple(lo for lo, _ in limits),
        upper=tuple(hi for _, hi in limits),
        max_torque=_num(d.get("max_torque"), f"{where}.max_torque", positive=True, within=(0, MAX_TORQUE),
                        unit=" N m"),
        kp=_num(d.get("kp"), f"{where}.kp", positive=True, within=(0, MAX_GAIN)),
        kd=_num(d.get("kd"), f"{where}.kd", positive=True, within=(0, MAX_GAIN)),
        babble_angle=angle,
        babble_velocity=velocity,
        follow_parent=bool(d.get("follow_parent", False)),
        dance=dance,
    )


def parse(data, source_hash: str = "") -> Character:
    """Validate a decoded character file; every rejection names the offending element."""
    if not isinstance(data, dict):
        raise CharacterError("top level must be an object")
    warnings: list[str] = []
    name = _name(data.get("name"), "name")
    raw_links, raw_joints = data.get("links"), data.get("joints")
    if not isinstance(raw_links, list) or not raw_links:
        raise CharacterError("'links' must be a non-empty list")
    if not isinstance(raw_joints, list) or not raw_joints:
        raise CharacterError("'joints' must be a non-empty list")
    if len(raw_links) > MAX_LINKS:
        raise CharacterError(f"'links': {len(raw_links)} links, at most {MAX_LINKS} are allowed")
    links = tuple(_parse_link(d, i) for i, d in enumerate(raw_links))
    joints = tuple(_parse_joint(d, i, warnings) for i, d in enumerate(raw_joints))
    names = [l.name for l in links]
    for n in set(names):
        if names.count(n) > 1:
            raise CharacterError(f"link {n!r} is defined twice")
    jnames = [j.name for j in joints]
    for n in set(jnames):
        if jnames.count(n) > 1:
            raise CharacterError(f"joint {n!r} is defined twice")
    children = set()
    for j in joints:
        for end in (j.parent, j.child):
            if end not in names:
                raise CharacterError(f"joint {j.name!r}: unknown link {end!r}")
        if j.child in children:
            raise CharacterError(f"joint {j.name!r}: link {j.child!r} already has a parent joint")
        children.add(j.child)
    roots = [n for n in names if n not in children]
    if len(roots) != 1:
        raise CharacterError(f"the joints must form one tree with one root link; roots found: {roots}")
    # every link reachable from the root, parents before children (URDF needs a tree)
    order, frontier = [], [roots[0]]
    while frontier:
        cur = frontier.pop(0)
        order.append(cur)
        frontier += [j.child for j in joints if j.parent == cur]
    if len(order) != len(links):
        raise CharacterError(f"links not connected to the root: {sorted(set(names) - set(order))}")
    forbidden = data.get("forbidden_ground_links", [])
    if not isinstance(forbidden, list):
        raise CharacterError("'forbidden_ground_links' must be a list of link names")
    for f in forbidden:
        if f not in names:
            raise CharacterError(f"forbidden_ground_links: unknown link {f!r}")
    mirror = data.get("mirror", {})
    if not isinstance(mirror, dict):
        raise CharacterError("'mirror' must map each left joint to its right partner")
    full_mirror = {}
    by_name = {j.name: j for j in joints}
    for a, b in mirror.items():
        if a not in by_name or b not in by_name:
            raise CharacterError(f"mirror: unknown joint in pair {a!r} -> {b!r}")
        if by_name[a].type != by_name[b].type:
            raise CharacterError(f"mirror: joints {a!r} and {b!r} are of different types")
        full_mirror[a], full_mirror[b] = b, a
    return Character(
        name=name,
        description=str(data.get("description", "")),
        links=links,
        joints=joints,
        root=roots[0],
        root_height=_num(data.get("root_height", 0.1), "root_height", positive=True, within=(0, MAX_LENGTH),
                         unit=" m"),
        forbidden_ground_links=tuple(forbidden),
        mirror_joints=full_mirror,
        source_hash=source_hash,
        warnings=tuple(warnings),
    )


def _geometry_xml(link: Link) -> tuple[str, str]:
    """URDF geometry and the rpy that points a capsule along the link's axis (pybullet capsules lie along z)."""
    if link.shape == "box":
        return f'<box size="{link.size[0]} {link.size[1]} {link.size[2]}"/>', "0 0 0"
    if link.shape == "sphere":
        return f'<sphere radius="{link.size[0]}"/>', "0 0 0"
    rpy = " ".join(str(a) for a in CAPSULE_RPY[link.axis])
    return f'<capsule radius="{link.size[0]}" length="{link.size[1]}"/>', rpy


def inertia(link: Link) -> tuple[float, float, float]:
    """Diagonal inertia about the link's centre (a capsule is taken as its cylinder)."""
    m = link.mass
    if link.shape == "box":
        x, y, z = link.size
        return m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12
    if link.shape == "sphere":
        i = 0.4 * m * link.size[0] ** 2
        return i, i, i
    r, length = link.size
    along = 0.5 * m * r * r
    across = m * (3 * r * r + length * length) / 12
    ax = "xyz".index(link.axis)
    out = [across, across, across]
    out[ax] = along
    return tuple(out)


def to_urdf(ch: Character) -> str:
    parts = [f'<?xml version="1.0"?>\n<robot name="{ch.name}">']
    for link in ch.links:
        geom, rpy = _geometry_xml(link)
        ox, oy, oz = link.offset
        ixx, iyy, izz = inertia(link)
        parts.append(
            f'<link name="{link.name}"><inertial><origin xyz="{ox} {oy} {oz}"/><mass value="{link.mass}"/>'
            f'<inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<visual><origin xyz="{ox} {oy} {oz}" rpy="{rpy}"/><geometry>{geom}</geometry></visual>'
            f'<collision><origin xyz="{ox} {oy} {oz}" rpy="{rpy}"/><geometry>{geom}</geometry></collision>'
            f'<contact><lateral_friction value="{link.friction}"/></contact></link>'
        )
    for j in ch.joints:
        x, y, z = j.origin
        body = f'<parent link="{j.parent}"/><child link="{j.child}"/><origin xyz="{x} {y} {z}"/>'
        if j.type == "spherical":
            body += '<axis xyz="0 0 1"/>'
        else:
            body += (
                f'<axis xyz="{j.axis[0]} {j.axis[1]} {j.axis[2]}"/>'
                f'<limit lower="{j.lower[0]}" upper="{j.upper[0]}" effort="{j.max_torque}" velocity="100"/>'
            )
        parts.append(f'<joint name="{j.name}" type="{j.type}">{body}</joint>')
    parts.append("</robot>\n")
    return "\n".join(parts)
