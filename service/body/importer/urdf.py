"""URDF (`<robot>`) links and joints as character links and joints: `from_urdf`."""

from __future__ import annotations

from xml.etree.ElementTree import Element

from service.body.importer.shapes import primitive_link, rpy_matrix
from service.body.importer.values import (
    CONTINUOUS_LIMITS,
    SPHERICAL_LIMIT,
    element_name,
    floats,
    required,
    revolute_limits,
    scalar,
)
from service.body.rules import MAX_LINKS, SPHERICAL_AXES, CharacterError


def _urdf_origin(el: Element | None, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if el is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (floats(el.get("xyz"), 3, where, "origin xyz", (0, 0, 0)),
            floats(el.get("rpy"), 3, where, "origin rpy", (0, 0, 0)))


def _urdf_geometry(el: Element, where: str) -> tuple[str, tuple[float, ...]]:
    geometry = el.find("geometry")
    shapes = [] if geometry is None else list(geometry)
    if len(shapes) != 1:
        raise CharacterError(f"{where}: <geometry> must hold exactly one shape")
    g = shapes[0]
    if g.tag == "box":
        size = floats(g.get("size"), 3, where, "box size")
        if min(size) <= 0:
            raise CharacterError(f"{where}: box size must be positive, got {g.get('size')!r}")
        return "box", size
    if g.tag == "sphere":
        return "sphere", (scalar(g.get("radius"), where, "sphere radius", positive=True),)
    if g.tag in ("cylinder", "capsule"):
        return g.tag, (scalar(g.get("radius"), where, f"{g.tag} radius", positive=True),
                       scalar(g.get("length"), where, f"{g.tag} length", positive=True))
    if g.tag == "mesh":
        raise CharacterError(f"{where}: mesh geometry ({g.get('filename')!r}) is not supported: "
                             "a character is built of boxes, capsules, cylinders and spheres")
    raise CharacterError(f"{where}: geometry <{g.tag}> is not supported (box, capsule, cylinder, sphere)")


def _is_mesh(el: Element) -> bool:
    return el.find("geometry/mesh") is not None


def _urdf_link(el: Element, index: int, warnings: list[str]) -> dict:
    name, where = element_name(el, "link", index)
    inertial = el.find("inertial")
    mass_el = None if inertial is None else inertial.find("mass")
    if mass_el is None:
        raise CharacterError(f"{where}: no <inertial><mass>; every link needs a positive mass")
    mass = scalar(mass_el.get("value"), where, "mass value", positive=True)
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
    link = {"name": name, **primitive_link(kind, dims, rpy_matrix(*rpy), xyz, mass, part, warnings)}
    com, _ = _urdf_origin(inertial.find("origin"), f"{where} <inertial>")
    if max(abs(a - b) for a, b in zip(com, xyz)) > 1e-3:
        warnings.append(f"{where}: centre of mass moved to the centre of its shape (the character model puts it there)")
    return link


def _urdf_joint(el: Element, index: int, warnings: list[str]) -> dict:
    name, where = element_name(el, "joint", index)
    jtype = required(el, "type", where)
    ends = {}
    for end in ("parent", "child"):
        e = el.find(end)
        if e is None:
            raise CharacterError(f"{where}: missing <{end}>")
        ends[end] = required(e, "link", f"{where} <{end}>")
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
        joint["effort"] = scalar(limit.get("effort"), where, "limit effort", positive=True)
    if jtype in ("revolute", "continuous"):
        axis_el = el.find("axis")
        joint["type"] = "revolute"
        joint["axis"] = list(floats(None if axis_el is None else axis_el.get("xyz"), 3, where, "axis xyz", (1, 0, 0)))
        if jtype == "revolute":
            if limit is None:
                raise CharacterError(f"{where}: revolute joint without <limit>")
            joint["limits"] = revolute_limits(scalar(limit.get("lower"), where, "limit lower"),
                                      scalar(limit.get("upper"), where, "limit upper"), where, warnings)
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


def from_urdf(robot: Element, warnings: list[str]):
    link_els, joint_els = robot.findall("link"), robot.findall("joint")
    if len(link_els) > MAX_LINKS or len(joint_els) > MAX_LINKS:
        raise CharacterError(f"robot: {len(link_els)} links and {len(joint_els)} joints; at most {MAX_LINKS} of each")
    links = [_urdf_link(el, i, warnings) for i, el in enumerate(link_els)]
    joints = [_urdf_joint(el, i, warnings) for i, el in enumerate(joint_els)]
    return robot.get("name"), links, joints
