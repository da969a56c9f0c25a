"""A user's own URDF or MJCF file, checked and turned into Coactive character data.

`import_file(path)` returns the dict `service.body.character.parse` takes. The file is
treated as hostile until it has passed every check, and none of it reaches pybullet:
pybullet only ever sees the URDF that `character.to_urdf` writes from validated data.
A `.urdf`, `.xml` or `.mjcf` file is URDF when its root is `<robot>`, MJCF when it is
`<mujoco>`.

The rules, each rejection a `CharacterError` naming the offending element:

- The XML is parsed by defusedxml: no DTD, no entities (so no external entities and no
  entity expansion bombs), at most `character.MAX_FILE_BYTES`, not empty; namespaced
  elements (unexpanded xacro, XInclude) are refused.
- Every file reference (`filename`, `file`, `href`, `meshdir`, `texturedir`,
  `assetdir`, in any element; MJCF asset files also joined to their folder) is checked
  before anything else: relative, no URL or drive scheme, no `..`, and, symbolic links
  followed, inside the character file's own folder.
- Geometry: box, sphere, capsule; a cylinder becomes a capsule of the same radius and
  overall length (a warning says so). Meshes are refused where they would be simulated
  (a URDF collision, a colliding MJCF geom); a URDF visual mesh beside a primitive
  collision, or an MJCF geom with contype and conaffinity 0, is dropped with a warning,
  the link being drawn as its collision shape. One shape per link; its rotation must
  line the shape up with the link's axes. The centre of mass is the shape's centre and
  the inertia is the shape's (the file's inertia tensor is not used).
- Joints: URDF revolute, continuous (limits default to ±π, with a warning), spherical
  (pybullet's URDF extension; limits default to ±π/4 per DOF, with a warning); MJCF
  hinge (unlimited: ±π) and ball (`range="0 max"`: ±max per DOF; unlimited: ±π/4), a
  free joint only on the root body. Revolute limits wider than ±π are clamped to it,
  with a warning. Fixed joints and bodies without a joint are refused: a character
  link holds one shape, so the child cannot be merged into its parent. Joints may not
  rotate their child frame (URDF origin rpy, MJCF body orientation): the character
  model has no joint rotation. MJCF `<default>`, `<include>` and `<frame>` are refused.
- Positive finite masses and sizes within sane physical ranges (`MIN_SIZE` ..
  `MAX_LENGTH`, `MIN_MASS` .. `MAX_MASS`), finite limits with lower <= upper, at most
  `character.MAX_LINKS` links and joints, one tree with one root, unique names.
- Torque limits come from URDF `effort` or MJCF `actuatorfrcrange`/actuator ranges;
  without one it is derived from the body (with a warning). PD gains are
  `characters.build.tune_pd`'s.

Coactive's own data lives in a JSON sidecar next to the file, `NAME.coactive.json` for
`NAME.urdf` (see `SIDECAR_KEYS`): description, root height, forbidden ground links,
mirror pairs, support shares for `tune_pd`, and per joint its babble ranges, limits
(which replace the file's or the defaults) and whether its babble target follows its
parent. Joints without babble ranges babble within half their limits (`parse` warns).
The source hash covers the file, the sidecar and the data made of them.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path, PureWindowsPath
from xml.etree.ElementTree import Element, ParseError

import defusedxml.ElementTree as defused
from defusedxml import DTDForbidden, DefusedXmlException, EntitiesForbidden, ExternalReferenceForbidden

import numpy as np

from characters.build import GRAVITY, tune_pd
from service.body.character import MAX_FILE_BYTES, MAX_LINKS, SPHERICAL_AXES, CharacterError

SUFFIXES = (".urdf", ".xml", ".mjcf")
SIDECAR_SUFFIX = ".coactive.json"
SIDECAR_KEYS = ("description", "root_height", "forbidden_ground_links", "mirror", "support", "joints")
SIDECAR_JOINT_KEYS = ("babble", "limits", "follow_parent")
REFERENCE_ATTRIBUTES = ("filename", "file", "href", "meshdir", "texturedir", "assetdir")
CONTINUOUS_LIMITS = (-math.pi, math.pi)
SPHERICAL_LIMIT = math.pi / 4
MIN_CAPSULE_LENGTH = 1e-3
# sane physical ranges: finite values far outside them still break the simulation
MIN_SIZE, MAX_LENGTH = 1e-4, 100.0  # m
MIN_MASS, MAX_MASS = 1e-6, 1e5  # kg
MAX_TORQUE = 1e6  # N m
TORQUE_MARGIN = 3.0
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class Imported:
    data: dict
    warnings: tuple[str, ...]
    source_hash: str  # covers the file, its sidecar and the data made of them


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.name[: len(path.name) - len(path.suffix)] + SIDECAR_SUFFIX)


def import_file(path) -> Imported:
    """Check a URDF or MJCF file (and its sidecar) and convert it to character data."""
    path = Path(path)
    folder = path.absolute().parent.resolve()
    raw = _read(path, "")
    digest = hashlib.sha256(raw)
    side = sidecar_path(path)
    sidecar = {}
    if side.exists():
        _check_reference(side.name, folder, f"sidecar {side.name}")
        side_raw = _read(side, f"sidecar {side.name}: ")
        digest.update(b"\0sidecar\0" + side_raw)
        sidecar = _parse_sidecar(side_raw, side.name)
    root = parse_xml(raw)
    check_references(root, folder)
    for el, where in _walk(root):
        if el.tag.startswith("{"):
            raise CharacterError(f"{where}: namespaced elements (xacro? xinclude?) are not supported; expand the file first")
    warnings: list[str] = []
    if root.tag == "robot":
        name, links, joints = _from_urdf(root, warnings)
    elif root.tag == "mujoco":
        name, links, joints = _from_mjcf(root, warnings)
    else:
        raise CharacterError(f"root element <{root.tag}>: expected <robot> (URDF) or <mujoco> (MJCF)")
    name = re.sub(r"[^A-Za-z0-9_-]", "_", name or path.stem)[:64] or "character"
    data = _assemble(name, links, joints, "link" if root.tag == "robot" else "body", sidecar, side.name, warnings)
    data.setdefault("description", f"imported from {path.name}")
    digest.update(b"\0data\0" + json.dumps(data, sort_keys=True).encode())
    return Imported(data, tuple(warnings), digest.hexdigest()[:16])


def _read(path: Path, label: str) -> bytes:
    """At most MAX_FILE_BYTES of a regular file; `label` starts the messages."""
    try:
        if not path.is_file():
            raise CharacterError(f"{label}not a regular file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise CharacterError(f"{label}file is larger than {MAX_FILE_BYTES} bytes")
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise CharacterError(f"{label}cannot read it ({e.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise CharacterError(f"{label}file is larger than {MAX_FILE_BYTES} bytes")
    return raw


def parse_xml(raw: bytes) -> Element:
    """The document's root element; DTDs and entities of any kind are refused."""
    if not raw.strip():
        raise CharacterError("file is empty")
    try:
        # entities first, so the message names the entity; then no DTD at all
        root = defused.fromstring(raw, forbid_dtd=False, forbid_entities=True, forbid_external=True)
        defused.fromstring(raw, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except EntitiesForbidden as e:
        kind = f"external entity {e.name!r} (SYSTEM {e.sysid!r})" if e.sysid else f"entity {e.name!r}"
        raise CharacterError(
            f"<!ENTITY> {kind} is forbidden: a character file may declare no entities "
            "(no external entities, no entity expansion)"
        ) from None
    except ExternalReferenceForbidden as e:
        raise CharacterError(f"external reference {e.sysid!r} is forbidden") from None
    except DTDForbidden as e:
        raise CharacterError(f"<!DOCTYPE {e.name}> is forbidden: a character file may not have a DTD") from None
    except DefusedXmlException as e:
        raise CharacterError(f"forbidden XML construct: {e}") from None
    except ParseError as e:
        raise CharacterError(f"not well-formed XML ({e})") from None
    return root


def _describe(el: Element) -> str:
    name = el.get("name")
    return f"{el.tag} {name!r}" if name else f"<{el.tag}>"


def _walk(root: Element):
    """Every element with how messages name it: its own name, or its tag inside its nearest named ancestor.

    Iterative, so a deeply nested file cannot exhaust the recursion limit.
    """
    stack = [(root, "")]
    while stack:
        el, context = stack.pop()
        where = _describe(el) if el.get("name") else f"{context} <{el.tag}>".strip()
        yield el, where
        inner = _describe(el) if el.get("name") else context
        stack += [(child, inner) for child in reversed(list(el))]


def check_references(root: Element, folder: Path) -> None:
    """Every file reference, alone and joined to MJCF's asset folders, must stay inside the character's folder."""
    compiler = {}
    if root.tag == "mujoco":
        compiler = {k: v for c in root.findall("compiler") for k, v in c.attrib.items()}
    for el, where in _walk(root):
        for attr in REFERENCE_ATTRIBUTES:
            value = el.get(attr)
            if value is not None:
                _check_reference(value, folder, f"{where} {attr}={value!r}")
        if compiler and el.get("file") and el.tag in ("mesh", "skin", "texture", "hfield"):
            key = "meshdir" if el.tag in ("mesh", "skin") else "texturedir"
            base = compiler.get(key) or compiler.get("assetdir")
            if base:
                _check_reference(f"{base}/{el.get('file')}", folder, f"{where} file={el.get('file')!r} under {base!r}")


def _check_reference(value: str, folder: Path, where: str) -> None:
    if not value.strip() or "\0" in value:
        raise CharacterError(f"{where}: not a usable file reference")
    if _SCHEME.match(value):
        raise CharacterError(f"{where}: URLs and drive letters are not allowed; use a path relative to the character's folder")
    if value.startswith(("/", "\\", "~")) or PureWindowsPath(value).is_absolute():
        raise CharacterError(f"{where}: absolute paths are not allowed; use a path relative to the character's folder")
    if ".." in re.split(r"[\\/]+", value):
        raise CharacterError(f"{where}: '..' is not allowed; files must lie inside the character's folder")
    try:
        target = (folder / value).resolve()
    except (OSError, RuntimeError):
        raise CharacterError(f"{where}: cannot be resolved (a symbolic link loop?)") from None
    if not target.is_relative_to(folder):
        raise CharacterError(f"{where}: leads outside the character's folder (through a symbolic link)")


# -- numbers -------------------------------------------------------------------------


def _floats(text: str | None, n: int, where: str, what: str, default=None, at_least=False) -> tuple[float, ...]:
    if text is None:
        if default is None:
            raise CharacterError(f"{where}: missing {what}")
        return tuple(default)
    parts = text.split()
    if len(parts) < n or (len(parts) > n and not at_least):
        raise CharacterError(f"{where}: {what} must be {n} number{'s' if n > 1 else ''}, got {text!r}")
    try:
        values = tuple(float(p) for p in parts[:n])
    except ValueError:
        raise CharacterError(f"{where}: {what} is not a number: {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise CharacterError(f"{where}: {what} is not finite: {text!r}")
    return values


def _float(text: str | None, where: str, what: str, positive=False, default=None) -> float:
    value = _floats(text, 1, where, what, None if default is None else (default,))[0]
    if positive and value <= 0:
        raise CharacterError(f"{where}: {what} must be positive, got {text!r}")
    return value


def _limits(lo: float, hi: float, where: str, warnings: list[str], scale: float = 1.0) -> list[float]:
    """A revolute range in radians (the file's values times `scale`), clamped to [-pi, pi]."""
    if lo > hi:
        raise CharacterError(f"{where}: limit lower {lo:g} is above upper {hi:g}")
    lo, hi = lo * scale, hi * scale
    if lo < -math.pi or hi > math.pi:
        lo, hi = max(lo, -math.pi), min(hi, math.pi)
        if lo > hi:
            raise CharacterError(f"{where}: limits lie outside [-pi, pi]")
        warnings.append(f"{where}: limits wider than [-pi, pi] clamped to [{lo:.4g}, {hi:.4g}]")
    return [lo, hi]


def _required(el: Element, attr: str, where: str) -> str:
    value = el.get(attr)
    if value is None or not value.strip():
        raise CharacterError(f"{where}: missing required attribute {attr!r}")
    return value.strip()


def _element_name(el: Element, kind: str, index: int) -> tuple[str, str]:
    name = _required(el, "name", f"{kind} #{index + 1}")
    if not _NAME.match(name):
        raise CharacterError(f"{kind} {name!r}: names must be letters, digits, '_' or '-'")
    return name, f"{kind} {name!r}"


# -- rotations and shapes ------------------------------------------------------------


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle_matrix(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(a)
    if norm < 1e-12:
        return np.eye(3)
    x, y, z = a / norm
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _quat_matrix(w: float, x: float, y: float, z: float, where: str) -> np.ndarray:
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-12:
        raise CharacterError(f"{where}: quat must not be zero")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _aligned_axis(v: np.ndarray) -> int | None:
    """Index of the link axis that v lies along (either direction), or None."""
    v = np.asarray(v, dtype=float) / max(np.linalg.norm(v), 1e-12)
    i = int(np.argmax(np.abs(v)))
    return i if abs(abs(v[i]) - 1) < 1e-6 else None


def _shape(kind: str, dims: tuple[float, ...], rotation: np.ndarray, offset, mass: float,
           where: str, warnings: list[str]) -> dict:
    """A character link from a primitive: box full extents, sphere (r,), capsule/cylinder (r, length) along the geometry's z."""
    if not all(MIN_SIZE <= d <= MAX_LENGTH for d in dims):
        raise CharacterError(f"{where}: {kind} sizes must lie between {MIN_SIZE:g} and {MAX_LENGTH:g} m, "
                             f"got {', '.join(f'{d:g}' for d in dims)}")
    if any(abs(v) > MAX_LENGTH for v in offset):
        raise CharacterError(f"{where}: origin lies more than {MAX_LENGTH:g} m from the link frame")
    if not MIN_MASS <= mass <= MAX_MASS:
        raise CharacterError(f"{where}: mass {mass:g} kg must lie between {MIN_MASS:g} and {MAX_MASS:g} kg")
    link = {"mass": mass, "offset": [float(v) for v in offset]}
    if kind == "sphere":
        return {"shape": "sphere", "size": [dims[0]], **link}
    if kind == "box":
        axes = [_aligned_axis(rotation[:, k]) for k in range(3)]
        if None in axes:
            raise CharacterError(f"{where}: box is rotated off the link's axes; the character model holds axis-aligned boxes")
        size = [0.0, 0.0, 0.0]
        for k, i in enumerate(axes):
            size[i] = dims[k]
        return {"shape": "box", "size": size, **link}
    axis = _aligned_axis(rotation[:, 2])
    if axis is None:
        raise CharacterError(f"{where}: {kind} is rotated off the link's axes; it must lie along x, y or z")
    radius, length = dims
    if kind == "cylinder":
        capsule = max(length - 2 * radius, MIN_CAPSULE_LENGTH)
        warnings.append(f"{where}: cylinder imported as a capsule of radius {radius:g} and overall length {capsule + 2 * radius:g}")
        length = capsule
    return {"shape": "capsule", "axis": "xyz"[axis], "size": [radius, length], **link}


# -- URDF ----------------------------------------------------------------------------


def _urdf_origin(el: Element | None, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if el is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (_floats(el.get("xyz"), 3, where, "origin xyz", (0, 0, 0)),
            _floats(el.get("rpy"), 3, where, "origin rpy", (0, 0, 0)))


def _urdf_geometry(el: Element, where: str) -> tuple[str, tuple[float, ...]]:
    geometry = el.find("geometry")
    shapes = [] if geometry is None else list(geometry)
    if len(shapes) != 1:
        raise CharacterError(f"{where}: <geometry> must hold exactly one shape")
    g = shapes[0]
    if g.tag == "box":
        size = _floats(g.get("size"), 3, where, "box size")
        if min(size) <= 0:
            raise CharacterError(f"{where}: box size must be positive, got {g.get('size')!r}")
        return "box", size
    if g.tag == "sphere":
        return "sphere", (_float(g.get("radius"), where, "sphere radius", positive=True),)
    if g.tag in ("cylinder", "capsule"):
        return g.tag, (_float(g.get("radius"), where, f"{g.tag} radius", positive=True),
                       _float(g.get("length"), where, f"{g.tag} length", positive=True))
    if g.tag == "mesh":
        raise CharacterError(f"{where}: mesh geometry ({g.get('filename')!r}) is not supported: "
                             "a character is built of boxes, capsules, cylinders and spheres")
    raise CharacterError(f"{where}: geometry <{g.tag}> is not supported (box, capsule, cylinder, sphere)")


def _is_mesh(el: Element) -> bool:
    return el.find("geometry/mesh") is not None


def _urdf_link(el: Element, index: int, warnings: list[str]) -> dict:
    name, where = _element_name(el, "link", index)
    inertial = el.find("inertial")
    mass_el = None if inertial is None else inertial.find("mass")
    if mass_el is None:
        raise CharacterError(f"{where}: no <inertial><mass>; every link needs a positive mass")
    mass = _float(mass_el.get("value"), where, "mass value", positive=True)
    collisions, visuals = el.findall("collision"), el.findall("visual")
    if len(collisions) > 1:
        raise CharacterError(f"{where}: {len(collisions)} <collision> elements; a character link has one shape")
    if collisions:
        source = collisions[0]
        for v in visuals:
            if _is_mesh(v):
                warnings.append(f"{where}: visual mesh {v.find('geometry/mesh').get('filename')!r} ignored; "
                                "the link is drawn as its collision shape")
    else:
        primitive = [v for v in visuals if not _is_mesh(v)]
        if len(visuals) != 1 or not primitive:
            raise CharacterError(f"{where}: no <collision> geometry (and no single primitive <visual> to use instead)")
        source = primitive[0]
        warnings.append(f"{where}: no <collision>; its <visual> geometry is used")
    part = f"{where} <{source.tag}>"
    kind, dims = _urdf_geometry(source, part)
    xyz, rpy = _urdf_origin(source.find("origin"), part)
    link = {"name": name, **_shape(kind, dims, _rpy_matrix(*rpy), xyz, mass, part, warnings)}
    com, _ = _urdf_origin(inertial.find("origin"), f"{where} <inertial>")
    if max(abs(a - b) for a, b in zip(com, xyz)) > 1e-3:
        warnings.append(f"{where}: centre of mass moved to the centre of its shape (the character model puts it there)")
    return link


def _urdf_joint(el: Element, index: int, warnings: list[str]) -> dict:
    name, where = _element_name(el, "joint", index)
    jtype = _required(el, "type", where)
    ends = {}
    for end in ("parent", "child"):
        e = el.find(end)
        if e is None:
            raise CharacterError(f"{where}: missing <{end}>")
        ends[end] = _required(e, "link", f"{where} <{end}>")
    xyz, rpy = _urdf_origin(el.find("origin"), where)
    if any(abs(a) > 1e-9 for a in rpy):
        raise CharacterError(f"{where}: origin rpy {el.find('origin').get('rpy')!r} rotates the child frame; "
                             "the character model has no joint rotation (rotate the child's shape and axes instead)")
    joint = {"name": name, "parent": ends["parent"], "child": ends["child"], "origin": list(xyz), "effort": None}
    if jtype == "fixed":
        raise CharacterError(f"{where}: fixed joints are not supported; merge link {ends['child']!r} into "
                             f"{ends['parent']!r} (a character link holds one shape)")
    limit = el.find("limit")
    if limit is not None and limit.get("effort") is not None:
        joint["effort"] = _float(limit.get("effort"), where, "limit effort", positive=True)
    if jtype in ("revolute", "continuous"):
        axis_el = el.find("axis")
        joint["type"] = "revolute"
        joint["axis"] = list(_floats(None if axis_el is None else axis_el.get("xyz"), 3, where, "axis xyz", (1, 0, 0)))
        if jtype == "revolute":
            if limit is None:
                raise CharacterError(f"{where}: revolute joint without <limit>")
            joint["limits"] = _limits(_float(limit.get("lower"), where, "limit lower"),
                                      _float(limit.get("upper"), where, "limit upper"), where, warnings)
        else:
            joint["limits"] = list(CONTINUOUS_LIMITS)
            joint["default_limits"] = "continuous joint limited to [-pi, pi]"
    elif jtype == "spherical":
        joint["type"] = "spherical"
        joint["limits"] = {k: [-SPHERICAL_LIMIT, SPHERICAL_LIMIT] for k in SPHERICAL_AXES}
        joint["default_limits"] = "spherical joint limited to [-pi/4, pi/4] per DOF"
    else:
        raise CharacterError(f"{where}: joint type {jtype!r} is not supported (revolute, continuous, spherical)")
    if el.find("mimic") is not None:
        warnings.append(f"{where}: <mimic> ignored; the joint moves on its own")
    return joint


def _from_urdf(robot: Element, warnings: list[str]):
    link_els, joint_els = robot.findall("link"), robot.findall("joint")
    if len(link_els) > MAX_LINKS or len(joint_els) > MAX_LINKS:
        raise CharacterError(f"robot: {len(link_els)} links and {len(joint_els)} joints; at most {MAX_LINKS} of each")
    links = [_urdf_link(el, i, warnings) for i, el in enumerate(link_els)]
    joints = [_urdf_joint(el, i, warnings) for i, el in enumerate(joint_els)]
    return robot.get("name"), links, joints


# -- MJCF ----------------------------------------------------------------------------


def _mjcf_rotation(el: Element, where: str, eulerseq: str, to_rad: float) -> np.ndarray:
    given = [a for a in ("quat", "axisangle", "euler", "xyaxes", "zaxis") if el.get(a) is not None]
    if len(given) > 1:
        raise CharacterError(f"{where}: more than one orientation ({', '.join(given)})")
    if not given:
        return np.eye(3)
    a = given[0]
    if a == "quat":
        return _quat_matrix(*_floats(el.get(a), 4, where, "quat"), where)
    if a == "axisangle":
        *axis, angle = _floats(el.get(a), 4, where, "axisangle")
        return _axis_angle_matrix(axis, angle * to_rad)
    if a == "euler":
        if eulerseq != "xyz":
            raise CharacterError(f"compiler eulerseq {eulerseq!r}: only 'xyz' is supported")
        r, p, y = (v * to_rad for v in _floats(el.get(a), 3, where, "euler"))
        return _axis_angle_matrix((1, 0, 0), r) @ _axis_angle_matrix((0, 1, 0), p) @ _axis_angle_matrix((0, 0, 1), y)
    if a == "zaxis":
        z = np.array(_floats(el.get(a), 3, where, "zaxis"))
        z = z / max(np.linalg.norm(z), 1e-12)
        axis = np.cross([0.0, 0.0, 1.0], z)
        if np.linalg.norm(axis) < 1e-9:
            return np.eye(3) if z[2] > 0 else _axis_angle_matrix((1, 0, 0), math.pi)
        return _axis_angle_matrix(axis, math.acos(max(-1.0, min(1.0, z[2]))))
    x, y = np.array(_floats(el.get(a), 6, where, "xyaxes")).reshape(2, 3)
    x = x / max(np.linalg.norm(x), 1e-12)
    y = y - x * (x @ y)
    y = y / max(np.linalg.norm(y), 1e-12)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _mjcf_geom(body: Element, where: str, shift: np.ndarray, eulerseq: str, to_rad: float,
               warnings: list[str]) -> dict:
    geoms = []
    for g in body.findall("geom"):
        if g.get("contype") == "0" and g.get("conaffinity") == "0":
            warnings.append(f"{where}: visual-only geom {g.get('name') or g.get('type', 'sphere')!r} ignored; "
                            "the body is drawn as its colliding shape")
        else:
            geoms.append(g)
    if len(geoms) != 1:
        raise CharacterError(f"{where}: {len(geoms)} colliding geoms; a character link has exactly one shape")
    g = geoms[0]
    part = f"{where} {_describe(g) if g.get('name') else '<geom>'}"
    kind = g.get("type", "sphere")
    if kind == "mesh":
        raise CharacterError(f"{part}: mesh geometry ({g.get('mesh')!r}) is not supported: "
                             "a character is built of boxes, capsules, cylinders and spheres")
    if kind not in ("box", "sphere", "capsule", "cylinder"):
        raise CharacterError(f"{part}: geom type {kind!r} is not supported (box, capsule, cylinder, sphere)")
    fromto = g.get("fromto")
    if fromto is not None and kind not in ("capsule", "cylinder"):
        raise CharacterError(f"{part}: fromto is supported for capsules and cylinders only")
    if fromto is not None:
        a, b = np.array(_floats(fromto, 6, part, "fromto")).reshape(2, 3)
        size = (g.get("size") or "").split()
        radius = _float(size[0] if size else None, part, "size radius", positive=True)
        length = float(np.linalg.norm(b - a))
        if length <= 0:
            raise CharacterError(f"{part}: fromto ends coincide")
        rotation = np.zeros((3, 3))
        rotation[:, 2] = (b - a) / length
        pos = (a + b) / 2
        dims = (radius, length)
    else:
        n = {"sphere": 1, "capsule": 2, "cylinder": 2, "box": 3}[kind]
        size = _floats(g.get("size"), n, part, "size", at_least=True)
        if min(size) <= 0:
            raise CharacterError(f"{part}: size must be positive, got {g.get('size')!r}")
        dims = tuple(2 * s for s in size) if kind == "box" else (size if kind == "sphere" else (size[0], 2 * size[1]))
        rotation = _mjcf_rotation(g, part, eulerseq, to_rad)
        pos = np.array(_floats(g.get("pos"), 3, part, "pos", (0, 0, 0)))
    mass = _mjcf_mass(body, g, kind, dims, where, part)
    return _shape(kind, dims, rotation, pos - shift, mass, part, warnings)


def _mjcf_mass(body: Element, g: Element, kind: str, dims, where: str, part: str) -> float:
    inertial = body.find("inertial")
    if inertial is not None:
        return _float(inertial.get("mass"), f"{where} <inertial>", "mass", positive=True)
    if g.get("mass") is not None:
        return _float(g.get("mass"), part, "mass", positive=True)
    density = _float(g.get("density"), part, "density", positive=True, default=1000.0)
    if kind == "box":
        volume = dims[0] * dims[1] * dims[2]
    elif kind == "sphere":
        volume = 4 / 3 * math.pi * dims[0] ** 3
    elif kind == "capsule":
        volume = math.pi * dims[0] ** 2 * dims[1] + 4 / 3 * math.pi * dims[0] ** 3
    else:
        volume = math.pi * dims[0] ** 2 * dims[1]
    return density * volume


def _mjcf_torques(mj: Element) -> dict[str, float]:
    """Torque limit per joint from `actuatorfrcrange` and the actuators' force or control ranges."""
    out = {}
    for el in mj.iter("joint"):
        if el.get("actuatorfrcrange") and el.get("name"):
            lo, hi = _floats(el.get("actuatorfrcrange"), 2, f"joint {el.get('name')!r}", "actuatorfrcrange")
            out[el.get("name")] = max(abs(lo), abs(hi))
    actuators = mj.find("actuator")
    for i, a in enumerate([] if actuators is None else list(actuators)):
        joint = a.get("joint")
        if joint is None:
            continue
        where = f"actuator {a.get('name') or f'#{i + 1}'!r} on joint {joint!r}"
        if a.get("forcerange") is not None and a.get("forcelimited") != "false":
            lo, hi = _floats(a.get("forcerange"), 2, where, "forcerange")
            torque = max(abs(lo), abs(hi))
        elif a.tag == "motor" and a.get("ctrlrange") is not None and a.get("ctrllimited") != "false":
            lo, hi = _floats(a.get("ctrlrange"), 2, where, "ctrlrange")
            gear = _floats(a.get("gear"), 1, where, "gear", (1,), at_least=True)[0]
            torque = abs(gear) * max(abs(lo), abs(hi))
        else:
            continue
        if torque <= 0:
            raise CharacterError(f"{where}: its torque limit must be positive")
        out[joint] = min(torque, out.get(joint, torque))
    return out


def _mjcf_joint(el: Element, parent: str, child: str, origin, to_rad: float, warnings: list[str]) -> dict:
    name = _required(el, "name", f"joint in body {child!r}")
    if not _NAME.match(name):
        raise CharacterError(f"joint {name!r}: names must be letters, digits, '_' or '-'")
    where = f"joint {name!r}"
    jtype = el.get("type", "hinge")
    limited = el.get("limited", "auto")
    span = el.get("range") if limited != "false" else None
    if limited == "true" and span is None:
        raise CharacterError(f"{where}: limited but no range")
    joint = {"name": name, "parent": parent, "child": child, "origin": [float(v) for v in origin], "effort": None}
    if jtype == "hinge":
        joint["type"] = "revolute"
        joint["axis"] = list(_floats(el.get("axis"), 3, where, "axis", (0, 0, 1)))
        if span is None:
            joint["limits"] = list(CONTINUOUS_LIMITS)
            joint["default_limits"] = "unlimited hinge limited to [-pi, pi]"
        else:
            joint["limits"] = _limits(*_floats(span, 2, where, "range"), where, warnings, to_rad)
    elif jtype == "ball":
        joint["type"] = "spherical"
        if span is None:
            cone = SPHERICAL_LIMIT
            joint["default_limits"] = "unlimited ball joint limited to [-pi/4, pi/4] per DOF"
        else:
            cone = _floats(span, 2, where, "range")[1] * to_rad
            if cone <= 0:
                raise CharacterError(f"{where}: ball range must be '0 max' with max positive, got {span!r}")
        joint["limits"] = {k: [-cone, cone] for k in SPHERICAL_AXES}
    else:
        raise CharacterError(f"{where}: joint type {jtype!r} is not supported here (hinge, ball; free on the root body only)")
    return joint


def _from_mjcf(mj: Element, warnings: list[str]):
    compilers = mj.findall("compiler")
    setting = {k: v for c in compilers for k, v in c.attrib.items()}
    angle = setting.get("angle", "degree")
    if angle not in ("degree", "radian"):
        raise CharacterError(f"compiler angle {angle!r}: must be 'degree' or 'radian'")
    to_rad = math.pi / 180 if angle == "degree" else 1.0
    eulerseq = setting.get("eulerseq", "xyz")
    if setting.get("coordinate", "local") != "local":
        raise CharacterError("compiler coordinate 'global' is not supported; use local coordinates")
    for el, where in _walk(mj):
        if el.tag in ("default", "include", "frame", "replicate", "attach"):
            raise CharacterError(f"{where}: not supported; write the model out in one file without <{el.tag}>")
        if el.get("class") or el.get("childclass"):
            raise CharacterError(f"{where}: default classes are not supported; write the attributes out")
    for section in ("equality", "tendon"):
        if mj.find(section) is not None:
            warnings.append(f"<{section}> ignored: the character model has no such constraints")
    world = mj.find("worldbody")
    if world is None:
        raise CharacterError("<mujoco>: missing <worldbody>")
    count = sum(1 for _ in world.iter("body"))
    if count > MAX_LINKS:
        raise CharacterError(f"worldbody: {count} bodies; at most {MAX_LINKS} are allowed")
    tops = world.findall("body")
    if not tops:
        raise CharacterError("worldbody: no <body>")
    if len(tops) > 1:
        names = [b.get("name") or f"#{i + 1}" for i, b in enumerate(tops)]
        raise CharacterError(f"worldbody: {len(tops)} root bodies ({', '.join(names)}); a character is one tree")
    if world.findall("geom"):
        warnings.append("worldbody: its geoms (a floor?) are ignored; the character stands on Coactive's own ground")
    torques = _mjcf_torques(mj)
    links, joints = [], []
    stack = [(tops[0], None, np.zeros(3))]
    while stack:
        body, parent, parent_shift = stack.pop()
        name, where = _element_name(body, "body", len(links))
        pos = np.array(_floats(body.get("pos"), 3, where, "pos", (0, 0, 0)))
        rotation = _mjcf_rotation(body, where, eulerseq, to_rad)
        if not np.allclose(rotation, np.eye(3), atol=1e-9):
            raise CharacterError(f"{where}: a rotated body frame is not supported; the character model has no joint "
                                 "rotation (rotate its geom and joint axes instead)")
        found = [j for j in body if j.tag in ("joint", "freejoint")]
        free = [j for j in found if j.tag == "freejoint" or j.get("type") == "free"]
        shift = np.zeros(3)
        if parent is None:
            if len(free) != len(found):
                raise CharacterError(f"{where}: the root body may only have a free joint; a character's root always moves freely")
            if not free:
                warnings.append(f"{where}: no free joint; MuJoCo would weld it to the world, Coactive lets it move freely")
        else:
            if free:
                raise CharacterError(f"{where}: a free joint is allowed on the root body only")
            if not found:
                raise CharacterError(f"{where}: no joint, so it is welded to {parent!r}; welded bodies are not "
                                     "supported (merge it into its parent: a character link holds one shape)")
            if len(found) > 1:
                raise CharacterError(f"{where}: {len(found)} joints; a character link has one joint (use a ball joint)")
            joint_el = found[0]
            shift = np.array(_floats(joint_el.get("pos"), 3, f"joint {joint_el.get('name')!r}", "pos", (0, 0, 0)))
            joint = _mjcf_joint(joint_el, parent, name, pos + shift - parent_shift, to_rad, warnings)
            joint["effort"] = torques.get(joint["name"])
            joints.append(joint)
        links.append({"name": name, **_mjcf_geom(body, where, shift, eulerseq, to_rad, warnings)})
        stack += [(child, name, shift) for child in reversed(body.findall("body"))]
    known = {j["name"] for j in joints}
    for joint in torques:
        if joint not in known:
            raise CharacterError(f"actuator on joint {joint!r}: no such joint")
    return mj.get("model"), links, joints


# -- sidecar and assembly ------------------------------------------------------------


def _parse_sidecar(raw: bytes, name: str) -> dict:
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CharacterError(f"sidecar {name}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise CharacterError(f"sidecar {name}: top level must be an object")
    for key in data:
        if key not in SIDECAR_KEYS:
            raise CharacterError(f"sidecar {name}: unknown key {key!r} (known: {', '.join(SIDECAR_KEYS)})")
    joints = data.get("joints", {})
    if not isinstance(joints, dict):
        raise CharacterError(f"sidecar {name}: 'joints' must map joint names to objects")
    for joint, entry in joints.items():
        if not isinstance(entry, dict):
            raise CharacterError(f"sidecar {name}: joints.{joint} must be an object")
        for key in entry:
            if key not in SIDECAR_JOINT_KEYS:
                raise CharacterError(f"sidecar {name}: joints.{joint}: unknown key {key!r} "
                                     f"(known: {', '.join(SIDECAR_JOINT_KEYS)})")
    support = data.get("support", {})
    if not isinstance(support, dict) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= 1
        for v in support.values()
    ):
        raise CharacterError(f"sidecar {name}: 'support' must map joint names to shares between 0 and 1")
    return data


def _tree(links: list[dict], joints: list[dict], link_kind: str) -> tuple[list[dict], list[dict]]:
    """Links and joints parents first (what `tune_pd` and babble expect), after checking they form one tree."""
    for kind, items in ((link_kind, links), ("joint", joints)):
        seen = set()
        for item in items:
            if item["name"] in seen:
                raise CharacterError(f"{kind} {item['name']!r} is defined twice")
            seen.add(item["name"])
    names = {l["name"] for l in links}
    parent_joint: dict[str, str] = {}
    for j in joints:
        where = f"joint {j['name']!r}"
        for end in ("parent", "child"):
            if j[end] not in names:
                raise CharacterError(f"{where}: {end} link {j[end]!r} is not defined")
        if j["parent"] == j["child"]:
            raise CharacterError(f"{where}: link {j['child']!r} is its own parent")
        if j["child"] in parent_joint:
            raise CharacterError(f"link {j['child']!r} has two parent joints: {parent_joint[j['child']]!r} and {j['name']!r}")
        parent_joint[j["child"]] = j["name"]
    roots = [l["name"] for l in links if l["name"] not in parent_joint]
    if not roots:
        raise CharacterError("the joints form a cycle: every link has a parent joint, so there is no root")
    if len(roots) > 1:
        raise CharacterError(f"links {', '.join(map(repr, roots))} have no parent joint: a character is one tree "
                             "with one root (disconnected links?)")
    by_parent: dict[str, list[dict]] = {}
    for j in joints:
        by_parent.setdefault(j["parent"], []).append(j)
    order, ordered_joints, stack = [], [], [roots[0]]
    while stack:
        cur = stack.pop()
        order.append(cur)
        children = by_parent.get(cur, [])
        ordered_joints += children
        stack += [j["child"] for j in reversed(children)]
    if len(order) != len(links):
        cycle = sorted(names - set(order))
        raise CharacterError(f"the joints form a cycle through links {', '.join(map(repr, cycle))}: a character is a tree")
    by_name = {l["name"]: l for l in links}
    ordered_joints.sort(key=lambda j: order.index(j["child"]))
    return [by_name[n] for n in order], ordered_joints


def _lift_torque(links: list[dict], joints: list[dict], joint: dict) -> float:
    """Torque that holds the joint's subtree out horizontally `TORQUE_MARGIN` times over."""
    frames = {links[0]["name"]: np.zeros(3)}
    for j in joints:
        frames[j["child"]] = frames[j["parent"]] + np.array(j["origin"])
    below, stack = [], [joint["child"]]
    while stack:
        cur = stack.pop()
        below.append(cur)
        stack += [j["child"] for j in joints if j["parent"] == cur]
    by_name = {l["name"]: l for l in links}
    pivot = frames[joint["child"]]
    moment = sum(by_name[n]["mass"] * GRAVITY * np.linalg.norm(frames[n] + by_name[n]["offset"] - pivot) for n in below)
    return TORQUE_MARGIN * float(moment)


def _bottom(link: dict) -> float:
    """Lowest point of a link's shape below its frame (z)."""
    size = link["size"]
    if link["shape"] == "box":
        half = size[2] / 2
    elif link["shape"] == "sphere":
        half = size[0]
    else:
        half = size[0] + (size[1] / 2 if link["axis"] == "z" else 0.0)
    return link["offset"][2] - half


def _assemble(name: str, links: list[dict], joints: list[dict], link_kind: str, sidecar: dict, sidecar_name: str,
              warnings: list[str]) -> dict:
    if not joints:
        raise CharacterError("no movable joint: a character needs at least one")
    links, joints = _tree(links, joints, link_kind)
    by_name = {j["name"]: j for j in joints}
    for joint, entry in sidecar.get("joints", {}).items():
        if joint not in by_name:
            raise CharacterError(f"sidecar {sidecar_name}: joints: unknown joint {joint!r}")
        by_name[joint].update(entry)
        if "limits" in entry:
            by_name[joint].pop("default_limits", None)
    for j in joints:
        if "default_limits" in j:
            warnings.append(f"joint {j['name']!r}: {j.pop('default_limits')} (give 'limits' in the sidecar to change it)")
    support = sidecar.get("support", {})
    for joint in support:
        if joint not in by_name:
            raise CharacterError(f"sidecar {sidecar_name}: support: unknown joint {joint!r}")
    for j in joints:
        if any(abs(v) > MAX_LENGTH for v in j["origin"]):
            raise CharacterError(f"joint {j['name']!r}: origin lies more than {MAX_LENGTH:g} m from its parent")
        if j["effort"] is not None and j["effort"] > MAX_TORQUE:
            raise CharacterError(f"joint {j['name']!r}: torque limit {j['effort']:g} N m is above {MAX_TORQUE:g}")
    tune_pd(links, joints, support=support, torque_margin=TORQUE_MARGIN)
    for j in joints:
        effort = j.pop("effort")
        if effort is not None:
            j["max_torque"] = effort
        else:
            j["max_torque"] = float(f"{max(j['max_torque'], _lift_torque(links, joints, j), 1e-3):.4g}")
            warnings.append(f"joint {j['name']!r}: no effort limit; max_torque {j['max_torque']:g} N m derived from the body")
    frames = {links[0]["name"]: np.zeros(3)}
    for j in joints:
        frames[j["child"]] = frames[j["parent"]] + np.array(j["origin"])
    lowest = min(frames[l["name"]][2] + _bottom(l) for l in links)
    data = {
        "name": name,
        "root_height": round(max(-lowest, 0.0) + 0.005, 6),
        "links": links,
        "joints": joints,
    }
    for key in ("description", "root_height", "forbidden_ground_links", "mirror"):
        if key in sidecar:
            data[key] = sidecar[key]
    return data
