"""The sidecar (`parse_sidecar`) and the assembly of links and joints into character data (`assemble`).

Links and joints are put parents first, checked to form one tree, given PD gains and
torque limits by `characters.build.tune_pd`, and merged with the sidecar's own data.
"""

from __future__ import annotations

import json
import math

import numpy as np

from characters.build import GRAVITY, tune_pd
from service.body.rules import MAX_LENGTH, MAX_TORQUE, CharacterError

SIDECAR_KEYS = ("description", "root_height", "forbidden_ground_links", "mirror", "support", "joints")
SIDECAR_JOINT_KEYS = ("babble", "limits", "follow_parent")
TORQUE_MARGIN = 3.0


def parse_sidecar(raw: bytes, name: str) -> dict:
    """The decoded sidecar `name`, its keys checked (`SIDECAR_KEYS`, `SIDECAR_JOINT_KEYS`)."""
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


def _rest_frames(links: list[dict], joints: list[dict]) -> dict[str, np.ndarray]:
    """Position of every link frame at rest, the root (the first link) at the origin; joints parents first."""
    frames = {links[0]["name"]: np.zeros(3)}
    for j in joints:
        frames[j["child"]] = frames[j["parent"]] + np.array(j["origin"])
    return frames


def _lift_torque(links: list[dict], joints: list[dict], joint: dict) -> float:
    """Torque that holds the joint's subtree out horizontally `TORQUE_MARGIN` times over."""
    frames = _rest_frames(links, joints)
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


def assemble(name: str, links: list[dict], joints: list[dict], link_kind: str, sidecar: dict, sidecar_name: str,
             warnings: list[str]) -> dict:
    """Character data (the dict `service.body.character.parse` takes) of a file's links and joints and its sidecar.

    `link_kind` ("link" or "body") names links in messages; warnings are appended to `warnings`.
    """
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
    frames = _rest_frames(links, joints)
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
