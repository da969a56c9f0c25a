"""MJCF (`<mujoco>`) bodies, geoms, joints and actuators as character links and joints: `from_mjcf`."""

from __future__ import annotations

import math
from xml.etree.ElementTree import Element

import numpy as np

from service.body.importer.safe_xml import describe, walk
from service.body.importer.shapes import axis_angle_matrix, primitive_link, quat_matrix
from service.body.importer.values import (
    CONTINUOUS_LIMITS,
    SPHERICAL_LIMIT,
    element_name,
    floats,
    revolute_limits,
    scalar,
)
from service.body.rules import MAX_LINKS, SPHERICAL_AXES, CharacterError


def _mjcf_rotation(el: Element, where: str, eulerseq: str, to_rad: float) -> np.ndarray:
    given = [a for a in ("quat", "axisangle", "euler", "xyaxes", "zaxis") if el.get(a) is not None]
    if len(given) > 1:
        raise CharacterError(f"{where}: more than one orientation ({', '.join(given)})")
    if not given:
        return np.eye(3)
    a = given[0]
    if a == "quat":
        return quat_matrix(*floats(el.get(a), 4, where, "quat"), where)
    if a == "axisangle":
        *axis, angle = floats(el.get(a), 4, where, "axisangle")
        return axis_angle_matrix(axis, angle * to_rad)
    if a == "euler":
        if eulerseq != "xyz":
            raise CharacterError(f"compiler eulerseq {eulerseq!r}: only 'xyz' is supported")
        r, p, y = (v * to_rad for v in floats(el.get(a), 3, where, "euler"))
        return axis_angle_matrix((1, 0, 0), r) @ axis_angle_matrix((0, 1, 0), p) @ axis_angle_matrix((0, 0, 1), y)
    if a == "zaxis":
        z = np.array(floats(el.get(a), 3, where, "zaxis"))
        z = z / max(np.linalg.norm(z), 1e-12)
        axis = np.cross([0.0, 0.0, 1.0], z)
        if np.linalg.norm(axis) < 1e-9:
            return np.eye(3) if z[2] > 0 else axis_angle_matrix((1, 0, 0), math.pi)
        return axis_angle_matrix(axis, math.acos(max(-1.0, min(1.0, z[2]))))
    x, y = np.array(floats(el.get(a), 6, where, "xyaxes")).reshape(2, 3)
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
    part = f"{where} {describe(g) if g.get('name') else '<geom>'}"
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
        a, b = np.array(floats(fromto, 6, part, "fromto")).reshape(2, 3)
        size = (g.get("size") or "").split()
        radius = scalar(size[0] if size else None, part, "size radius", positive=True)
        length = float(np.linalg.norm(b - a))
        if length <= 0:
            raise CharacterError(f"{part}: fromto ends coincide")
        rotation = np.zeros((3, 3))
        rotation[:, 2] = (b - a) / length
        pos = (a + b) / 2
        dims = (radius, length)
    else:
        n = {"sphere": 1, "capsule": 2, "cylinder": 2, "box": 3}[kind]
        size = floats(g.get("size"), n, part, "size", at_least=True)
        if min(size) <= 0:
            raise CharacterError(f"{part}: size must be positive, got {g.get('size')!r}")
        dims = tuple(2 * s for s in size) if kind == "box" else (size if kind == "sphere" else (size[0], 2 * size[1]))
        rotation = _mjcf_rotation(g, part, eulerseq, to_rad)
        pos = np.array(floats(g.get("pos"), 3, part, "pos", (0, 0, 0)))
    mass = _mjcf_mass(body, g, kind, dims, where, part)
    return primitive_link(kind, dims, rotation, pos - shift, mass, part, warnings)


def _mjcf_mass(body: Element, g: Element, kind: str, dims, where: str, part: str) -> float:
    inertial = body.find("inertial")
    if inertial is not None:
        return scalar(inertial.get("mass"), f"{where} <inertial>", "mass", positive=True)
    if g.get("mass") is not None:
        return scalar(g.get("mass"), part, "mass", positive=True)
    density = scalar(g.get("density"), part, "density", positive=True, default=1000.0)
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
            lo, hi = floats(el.get("actuatorfrcrange"), 2, f"joint {el.get('name')!r}", "actuatorfrcrange")
            out[el.get("name")] = max(abs(lo), abs(hi))
    actuators = mj.find("actuator")
    for i, a in enumerate([] if actuators is None else list(actuators)):
        joint = a.get("joint")
        if joint is None:
            continue
        where = f"actuator {a.get('name') or f'#{i + 1}'!r} on joint {joint!r}"
        if a.get("forcerange") is not None and a.get("forcelimited") != "false":
            lo, hi = floats(a.get("forcerange"), 2, where, "forcerange")
            torque = max(abs(lo), abs(hi))
        elif a.tag == "motor" and a.get("ctrlrange") is not None and a.get("ctrllimited") != "false":
            lo, hi = floats(a.get("ctrlrange"), 2, where, "ctrlrange")
            gear = floats(a.get("gear"), 1, where, "gear", (1,), at_least=True)[0]
            torque = abs(gear) * max(abs(lo), abs(hi))
        else:
            continue
        if torque <= 0:
            raise CharacterError(f"{where}: its torque limit must be positive")
        out[joint] = min(torque, out.get(joint, torque))
    return out


def _mjcf_joint(el: Element, parent: str, child: str, origin, to_rad: float, warnings: list[str]) -> dict:
    name, where = element_name(el, "joint", 0, unnamed=f"joint in body {child!r}")
    jtype = el.get("type", "hinge")
    limited = el.get("limited", "auto")
    span = el.get("range") if limited != "false" else None
    if limited == "true" and span is None:
        raise CharacterError(f"{where}: limited but no range")
    joint = {"name": name, "parent": parent, "child": child, "origin": [float(v) for v in origin], "effort": None}
    if jtype == "hinge":
        joint["type"] = "revolute"
        joint["axis"] = list(floats(el.get("axis"), 3, where, "axis", (0, 0, 1)))
        if span is None:
            joint["limits"] = list(CONTINUOUS_LIMITS)
            joint["default_limits"] = "unlimited hinge limited to [-pi, pi]"
        else:
            joint["limits"] = revolute_limits(*floats(span, 2, where, "range"), where, warnings, to_rad)
    elif jtype == "ball":
        joint["type"] = "spherical"
        if span is None:
            cone = SPHERICAL_LIMIT
            joint["default_limits"] = "unlimited ball joint limited to [-pi/4, pi/4] per DOF"
        else:
            cone = floats(span, 2, where, "range")[1] * to_rad
            if cone <= 0:
                raise CharacterError(f"{where}: ball range must be '0 max' with max positive, got {span!r}")
        joint["limits"] = {k: [-cone, cone] for k in SPHERICAL_AXES}
    else:
        raise CharacterError(f"{where}: joint type {jtype!r} is not supported here (hinge, ball; free on the root body only)")
    return joint


def from_mjcf(mj: Element, warnings: list[str]):
    compilers = mj.findall("compiler")
    setting = {k: v for c in compilers for k, v in c.attrib.items()}
    angle = setting.get("angle", "degree")
    if angle not in ("degree", "radian"):
        raise CharacterError(f"compiler angle {angle!r}: must be 'degree' or 'radian'")
    to_rad = math.pi / 180 if angle == "degree" else 1.0
    eulerseq = setting.get("eulerseq", "xyz")
    if setting.get("coordinate", "local") != "local":
        raise CharacterError("compiler coordinate 'global' is not supported; use local coordinates")
    for el, where in walk(mj):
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
        name, where = element_name(body, "body", len(links))
        pos = np.array(floats(body.get("pos"), 3, where, "pos", (0, 0, 0)))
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
            shift = np.array(floats(joint_el.get("pos"), 3, f"joint {joint_el.get('name')!r}", "pos", (0, 0, 0)))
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
