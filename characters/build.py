"""Writes the built-in character files of this folder.

The JSON files are the characters; this script is how their numbers were chosen.
Run `python -m characters.build` after changing it; a test fails when the committed
files drift from what it writes.
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).parent
GRAVITY = 9.81


def _rng(lo, hi):
    return [float(lo), float(hi)]


def _rest_frames(links: list[dict], joints: list[dict]) -> dict[str, list[float]]:
    """World position of every link frame in the rest pose, root at the origin."""
    frames = {links[0]["name"]: [0.0, 0.0, 0.0]}
    for j in joints:
        frames[j["child"]] = [a + b for a, b in zip(frames[j["parent"]], j["origin"])]
    return frames


def tune_pd(links: list[dict], joints: list[dict], support: dict[str, float] | None = None,
            torque_margin: float = 3.0, position_gain: float = 0.7, velocity_gain: float = 1.0) -> None:
    """Give each joint PD gains and a torque limit that suit the body it moves.

    The gains are pybullet's position-motor gains (the share of the position error and
    of the velocity error corrected per step). The torque limit holds the joint's
    subtree against gravity `torque_margin` times over; joints named in `support` also
    carry that share of the whole body's weight at their subtree's lowest point (a foot).
    """
    support = support or {}
    total_mass = sum(l["mass"] for l in links)
    frames = _rest_frames(links, joints)
    by_name = {l["name"]: l for l in links}
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j["parent"], []).append(j["child"])

    def subtree(name):
        out = [name]
        for c in children.get(name, []):
            out += subtree(c)
        return out

    def com(name):
        return [f + o for f, o in zip(frames[name], by_name[name].get("offset", [0, 0, 0]))]

    for j in joints:
        pivot = frames[j["child"]]
        moment = 0.0
        for name in subtree(j["child"]):
            r = [c - p for c, p in zip(com(name), pivot)]
            moment += by_name[name]["mass"] * GRAVITY * (r[0] ** 2 + r[1] ** 2) ** 0.5
        if j["name"] in support:
            foot = min(subtree(j["child"]), key=lambda n: com(n)[2])
            lever = sum((a - b) ** 2 for a, b in zip(com(foot), pivot)) ** 0.5
            moment += support[j["name"]] * total_mass * GRAVITY * lever
        j["kp"] = position_gain
        j["kd"] = velocity_gain
        j["max_torque"] = float(f"{torque_margin * moment:.4g}")


def salamander() -> dict:
    """The salamander of the seed's §3.1.1.2: 17 segments, 16 spherical joints, 48 DOF, about 40 cm.

    A head, twelve spine segments (six trunk, six tail) and four legs. Babble ranges are
    Table 6.1: spine yaw only (Spine-1 and Spine-2 narrow, without or with initial
    velocity), limbs yaw in [-1.57, 1.57] with no initial velocity; spine targets follow
    their parent with probability 0.5.
    """
    head_len = 0.045
    links = [
        {"name": "head", "shape": "box", "size": [head_len, 0.032, 0.022], "mass": 0.06},
    ]
    joints = []
    parent = "head"
    parent_front_to_joint = -head_len / 2
    spacing = [0.028] * 6 + [0.032] * 6
    radius = [0.013, 0.014, 0.014, 0.014, 0.014, 0.013, 0.011, 0.010, 0.009, 0.008, 0.006, 0.005]
    mass = [0.06, 0.07, 0.07, 0.07, 0.07, 0.065, 0.045, 0.035, 0.025, 0.018, 0.012, 0.008]
    for k in range(12):
        seg = f"spine{k + 1}"
        links.append(
            {
                "name": seg,
                "shape": "capsule",
                "axis": "x",
                "size": [radius[k], max(spacing[k] - 2 * radius[k], 0.004)],
                "offset": [-spacing[k] / 2, 0.0, 0.0],
                "mass": mass[k],
            }
        )
        if k == 0:
            yaw, yaw_vel = _rng(-0.2, 0.2), _rng(0, 0)
        elif k == 1:
            yaw, yaw_vel = _rng(-0.2, 0.2), _rng(-3, 3)
        else:
            yaw, yaw_vel = _rng(-1, 1), _rng(-3, 3)
        joints.append(
            {
                "name": f"spine_{k + 1}",
                "type": "spherical",
                "parent": parent,
                "child": seg,
                "origin": [parent_front_to_joint, 0.0, 0.0],
                "limits": {"roll": _rng(-0.5, 0.5), "yaw": _rng(-1.2, 1.2), "pitch": _rng(-0.5, 0.5)},
                "babble": {
                    "angle": {"roll": _rng(0, 0), "yaw": yaw, "pitch": _rng(0, 0)},
                    "velocity": {"roll": _rng(0, 0), "yaw": yaw_vel, "pitch": _rng(0, 0)},
                },
                "follow_parent": True,
            }
        )
        parent, parent_front_to_joint = seg, -spacing[k]
    for side, sign, seg in (("fl", 1, "spine2"), ("fr", -1, "spine2"), ("hl", 1, "spine6"), ("hr", -1, "spine6")):
        k = int(seg[5:]) - 1
        links.append(
            {
                "name": f"{side}_limb",
                "shape": "capsule",
                "axis": "z",
                "size": [0.007, 0.026],
                "offset": [0.0, sign * 0.024, -0.02],
                "mass": 0.05,
                "friction": 1.0,
            }
        )
        joints.append(
            {
                "name": f"{side}_limb",
                "type": "spherical",
                "parent": seg,
                "child": f"{side}_limb",
                "origin": [-spacing[k] / 2, sign * radius[k], 0.0],
                "limits": {"roll": _rng(-0.6, 0.6), "yaw": _rng(-1.6, 1.6), "pitch": _rng(-0.6, 0.6)},
                "babble": {
                    "angle": {"roll": _rng(0, 0), "yaw": _rng(-1.57, 1.57), "pitch": _rng(0, 0)},
                    "velocity": {"roll": _rng(0, 0), "yaw": _rng(0, 0), "pitch": _rng(0, 0)},
                },
                "follow_parent": False,
            }
        )
    # the legs carry the body; the trunk joints between the legs carry the span between them
    support = {f"{side}_limb": 0.25 for side in ("fl", "fr", "hl", "hr")}
    support.update({f"spine_{k}": 0.25 for k in range(1, 7)})
    tune_pd(links, joints, support=support)
    return {
        "name": "salamander",
        "description": "Iguana-sized salamander (seed §3.1.1.2, Table 6.1): 17 segments, 48 DOF, about 40 cm.",
        "root_height": 0.042,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": ["head"],
        "mirror": {"fl_limb": "fr_limb", "hl_limb": "hr_limb"},
    }



Z = [0.0, 0.0]


def _spherical(name, parent, child, origin, limits, angle=None, velocity=None, follow=False) -> dict:
    """A spherical joint; `limits`, `angle` and `velocity` map roll/yaw/pitch to [lo, hi] (missing: no variance)."""
    angle, velocity = angle or {}, velocity or {}
    return {
        "name": name,
        "type": "spherical",
        "parent": parent,
        "child": child,
        "origin": [float(x) for x in origin],
        "limits": {k: _rng(*limits[k]) for k in ("roll", "yaw", "pitch")},
        "babble": {
            "angle": {k: _rng(*angle.get(k, Z)) for k in ("roll", "yaw", "pitch")},
            "velocity": {k: _rng(*velocity.get(k, Z)) for k in ("roll", "yaw", "pitch")},
        },
        "follow_parent": follow,
    }


def _revolute(name, parent, child, origin, axis, limits, angle, velocity, follow=False) -> dict:
    return {
        "name": name,
        "type": "revolute",
        "parent": parent,
        "child": child,
        "origin": [float(x) for x in origin],
        "axis": [float(a) for a in axis],
        "limits": _rng(*limits),
        "babble": {"angle": _rng(*angle), "velocity": _rng(*velocity)},
        "follow_parent": follow,
    }


def _box(name, size, mass, offset=(0, 0, 0), friction=None) -> dict:
    out = {"name": name, "shape": "box", "size": [float(x) for x in size], "mass": mass,
           "offset": [float(x) for x in offset]}
    if friction is not None:
        out["friction"] = friction
    return out


def _capsule(name, radius, length, axis, mass, offset=(0, 0, 0), friction=None) -> dict:
    out = {"name": name, "shape": "capsule", "axis": axis, "size": [radius, length], "mass": mass,
           "offset": [float(x) for x in offset]}
    if friction is not None:
        out["friction"] = friction
    return out


SNAKE_SEGMENT = 0.1
SNAKE_RADIUS = 0.025


def _chain(babble_axis: str) -> tuple[list[dict], list[dict]]:
    """Ten capsule segments in series, head first, nine spherical joints babbling about one axis."""
    links, joints = [], []
    for k in range(10):
        links.append(_capsule(f"seg{k + 1}", SNAKE_RADIUS, SNAKE_SEGMENT - 2 * SNAKE_RADIUS, "x", 0.2,
                              offset=(-SNAKE_SEGMENT / 2, 0, 0)))
    links[0]["offset"] = [0.0, 0.0, 0.0]
    for k in range(1, 10):
        origin = (-SNAKE_SEGMENT / 2 if k == 1 else -SNAKE_SEGMENT, 0, 0)
        joints.append(_spherical(
            f"joint_{k}", f"seg{k}", f"seg{k + 1}", origin,
            limits={"roll": (-0.3, 0.3), "yaw": (-1.2, 1.2), "pitch": (-1.2, 1.2)},
            angle={babble_axis: (-1, 1)}, velocity={babble_axis: (-3, 3)}, follow=True,
        ))
    # at the salamander's position gain 0.7 a third of the caterpillar's episodes lifting its body blew
    # past 80 rad/s; at 0.3 one in 30 does, with the same tracking error (0.03 rad)
    tune_pd(links, joints, position_gain=0.3)
    return links, joints


def snake() -> dict:
    """The snake of the seed's §3.1.1.1: 10 segments, 9 spherical joints, 27 DOF, 1 m, 2 kg.

    Every joint babbles yaw in [-1, 1] with initial yaw velocity in [-3, 3]; roll and
    pitch have no variance; each target is uniform or its parent's with probability
    0.5. The whole body lies on the ground, so no link is forbidden from touching it.
    """
    links, joints = _chain("yaw")
    return {
        "name": "snake",
        "description": "Snake (seed §3.1.1.1): 10 segments, 9 spherical joints, 27 DOF, 1 m long.",
        "root_height": SNAKE_RADIUS,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": [],
        "mirror": {},
    }


def caterpillar() -> dict:
    """The snake turned 90 degrees so that its babble bends it vertically (seed §3.1.1.1, Figure 3.6).

    Turning the snake's joint frames 90 degrees about its spine carries the babbled
    axis, the snake's vertical one, onto the lateral axis. Character files keep joint
    frames aligned with the body, so the turn is written as its result: the snake's yaw
    ranges ([-1, 1], velocity [-3, 3]) sit on pitch, yaw has no variance. The body,
    limits and gains are the snake's (its yaw and pitch limits are the same), so this is
    exactly the snake babbled with the lateral preferred axis.
    """
    links, joints = _chain("pitch")
    return {
        "name": "caterpillar",
        "description": "Caterpillar: the snake turned to babble vertical undulation (seed §3.1.1.1, Figure 3.6), 27 DOF.",
        "root_height": SNAKE_RADIUS,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": [],
        "mirror": {},
    }


BUILTINS = {"salamander": salamander, "snake": snake, "caterpillar": caterpillar}


def render(name: str) -> str:
    return json.dumps(BUILTINS[name](), indent=1) + "\n"


def main() -> None:
    for name in BUILTINS:
        (HERE / f"{name}.json").write_text(render(name))
        print(f"wrote characters/{name}.json")


if __name__ == "__main__":
    main()
