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


def _spherical(name, parent, child, origin, limits, angle=None, velocity=None, follow=False, dance=None) -> dict:
    """A spherical joint; `limits`, `angle` and `velocity` map roll/yaw/pitch to [lo, hi] (missing: no variance);
    `dance` the DOFs whose calm dance moves swing within less than their limits."""
    angle, velocity = angle or {}, velocity or {}
    joint = {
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
    if dance:
        joint["dance"] = {k: _rng(*v) for k, v in dance.items()}
    return joint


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
SNAKE_WIDTH, SNAKE_HEIGHT = 0.05, 0.035


def _chain(babble_axis: str) -> tuple[list[dict], list[dict]]:
    """Ten flat-bellied box segments in series, head first, nine spherical joints babbling about one axis.

    Round (capsule) segments rolled: on the demo song the snake flipped onto its back
    at the first change of move; a flat belly and a small roll range keep it upright.
    """
    links, joints = [], []
    for k in range(10):
        links.append(_box(f"seg{k + 1}", (SNAKE_SEGMENT - 0.01, SNAKE_WIDTH, SNAKE_HEIGHT), 0.2,
                          offset=(0 if k == 0 else -SNAKE_SEGMENT / 2, 0, 0)))
    for k in range(1, 10):
        origin = (-SNAKE_SEGMENT / 2 if k == 1 else -SNAKE_SEGMENT, 0, 0)
        joints.append(_spherical(
            f"joint_{k}", f"seg{k}", f"seg{k + 1}", origin,
            limits={"roll": (-0.15, 0.15), "yaw": (-1.2, 1.2), "pitch": (-1.2, 1.2)},
            angle={babble_axis: (-1, 1)}, velocity={babble_axis: (-3, 3)}, follow=True,
        ))
    # a softer position gain than the salamander's: at 0.7 the caterpillar's episodes lifting its body
    # blew past the babble's velocity cap far more often, for no better tracking (docs/design/body.md)
    tune_pd(links, joints, position_gain=0.3)
    return links, joints


def _lying_chain(name: str, description: str, babble_axis: str) -> dict:
    """A `_chain` character lying on the ground: no link is forbidden from touching it, and no mirror."""
    links, joints = _chain(babble_axis)
    return {
        "name": name,
        "description": description,
        "root_height": SNAKE_HEIGHT / 2,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": [],
        "mirror": {},
    }


def snake() -> dict:
    """The snake of the seed's §3.1.1.1: 10 segments, 9 spherical joints, 27 DOF, 1 m, 2 kg.

    Every joint babbles yaw in [-1, 1] with initial yaw velocity in [-3, 3]; roll and
    pitch have no variance; each target is uniform or its parent's with probability
    0.5. The whole body lies on the ground, so no link is forbidden from touching it.
    """
    return _lying_chain("snake", "Snake (seed §3.1.1.1): 10 segments, 9 spherical joints, 27 DOF, 1 m long.", "yaw")


def caterpillar() -> dict:
    """The snake turned 90 degrees so that its babble bends it vertically (seed §3.1.1.1, Figure 3.6).

    Turning the snake's joint frames 90 degrees about its spine carries the babbled
    axis, the snake's vertical one, onto the lateral axis. Character files keep joint
    frames aligned with the body, so the turn is written as its result: the snake's yaw
    ranges ([-1, 1], velocity [-3, 3]) sit on pitch, yaw has no variance. The body,
    limits and gains are the snake's (its yaw and pitch limits are the same), so this is
    exactly the snake babbled with the lateral preferred axis.
    """
    return _lying_chain(
        "caterpillar",
        "Caterpillar: the snake turned to babble vertical undulation (seed §3.1.1.1, Figure 3.6), 27 DOF.",
        "pitch",
    )


def cheetah() -> dict:
    """The cheetah of the seed's §3.1.1.3: 26 segments, 17 spherical + 8 revolute joints, 59 DOF, 37 kg.

    A trunk (the root) with three chest segments forward to the neck and head and two
    loin segments back to the pelvis, four legs (thigh, shin, metapodial, paw: shoulder
    or hip, knee, ankle, heel) and a three-segment tail. At rest the legs stand straight
    under the body, paws flat. Knees and ankles turn about the lateral axis.

    Babble ranges are Table 6.2 as the seed README puts it back together, but for the
    remodel that gaits need (docs/design/body.md): the table's shoulder and hip "yaw"
    (our vertical axis, which with joint frames aligned to the body would twist a
    standing leg about its length) is read as the fore-aft swing, our pitch, narrowed to
    ±0.7 rad with the table's swing velocity, and the spine pitch to ±0.3 rad (the table's
    ±1.0 flipped the body under its own coactivations); the README's first "HR Heel" row
    is the HL Heel. Tail-2 and Tail-3 print a roll velocity
    range [1, 0] (†): taken as no variance, as for every other roll velocity, since the
    babble keeps its episodes without it. Spine and thigh (shoulder, hip) joints follow
    their parent with probability 0.5; the rest, the neck included, are independent.

    Standing: the limits of the DOFs the table barely babbles (leg roll, paw tilt, spine
    roll, tail) are kept just outside their babble ranges, the legs stand 0.2 m either
    side of the spine and the paws are 0.1 m wide. The legs swing ±0.8 rad for gaits,
    but calm dance moves swing them within ±0.2 (their `dance` range), so that the legs
    hold the body while the spine, the leg twist and the neck dance (docs/design/body.md).
    """
    leg_x, leg_y = 0.2, 0.2  # shoulders and hips, from the chest3 and pelvis frames
    thigh, shin, meta, paw_h = 0.22, 0.19, 0.1, 0.03
    spine_len, spine_h = 0.15, 0.12
    height = thigh + shin + meta + paw_h
    links = [_box("trunk", (spine_len, 0.16, spine_h), 5.0, offset=(0, 0, 0))]
    joints = []
    spine_limits = {"roll": (-0.12, 0.12), "yaw": (-0.3, 0.3), "pitch": (-1.05, 1.05)}
    spine_babble = dict(angle={"yaw": (-0.1, 0.1), "pitch": (-0.3, 0.3)}, velocity={"pitch": (-4, 4)})
    parent = "trunk"
    for k, mass in zip((1, 2, 3), (3.0, 3.0, 3.0)):
        name = f"chest{k}"
        links.append(_box(name, (spine_len, 0.16, spine_h), mass, offset=(spine_len / 2, 0, 0)))
        origin = (spine_len / 2 if k == 1 else spine_len, 0, 0)
        joints.append(_spherical(f"spine_{k}", parent, name, origin, spine_limits, **spine_babble, follow=True))
        parent = name
    links.append(_box("head", (0.16, 0.1, 0.1), 2.0, offset=(0.08, 0, 0.04)))
    joints.append(_spherical("neck", "chest3", "head", (spine_len, 0, 0.03),
                             {"roll": (-0.3, 0.3), "yaw": (-0.5, 0.5), "pitch": (-0.5, 0.5)}))
    parent = "trunk"
    for k, name, mass in ((4, "loin", 4.0), (5, "pelvis", 4.0)):
        links.append(_box(name, (spine_len, 0.16, spine_h), mass, offset=(-spine_len / 2, 0, 0)))
        origin = (-spine_len / 2 if k == 4 else -spine_len, 0, 0)
        joints.append(_spherical(f"spine_{k}", parent, name, origin, spine_limits, **spine_babble, follow=True))
        parent = name
    hips = {"fl": ("chest3", leg_x - spine_len / 2 - 0.05, 1), "fr": ("chest3", leg_x - spine_len / 2 - 0.05, -1),
            "hl": ("pelvis", -spine_len / 2, 1), "hr": ("pelvis", -spine_len / 2, -1)}
    for side, (body, x, sign) in hips.items():
        front = side[0] == "f"
        links += [
            _capsule(f"{side}_thigh", 0.035, thigh - 0.07, "z", 1.5, offset=(0, 0, -thigh / 2)),
            _capsule(f"{side}_shin", 0.028, shin - 0.056, "z", 0.8, offset=(0, 0, -shin / 2)),
            _capsule(f"{side}_meta", 0.022, meta - 0.044, "z", 0.4, offset=(0, 0, -meta / 2)),
            _box(f"{side}_paw", (0.1, 0.1, paw_h), 0.3, offset=(0.02, 0, -paw_h / 2), friction=1.2),
        ]
        swing = dict(limits={"roll": (-0.12, 0.12), "yaw": (-1.3, 1.3), "pitch": (-0.8, 0.8)},
                     angle={"roll": (-0.1, 0.1), "yaw": (-0.1, 0.1), "pitch": (-0.7, 0.7)},
                     velocity={"pitch": (-4, 4)}, follow=True, dance={"pitch": (-0.2, 0.2)})
        if front:
            top = _spherical(f"{side}_shoulder", body, f"{side}_thigh", (x, sign * leg_y, 0), **swing)
            knee, ankle = ((-0.1, 2.1), (0, 2)), ((-1.6, 0.1), (-1.5, 0))
        else:
            top = _spherical(f"{side}_hip", body, f"{side}_thigh", (x, sign * leg_y, 0), **swing)
            knee, ankle = ((-2.1, 0.1), (-2, 0)), ((-0.5, 1.3), (-0.5, 1.2))
        joints += [
            top,
            _revolute(f"{side}_knee", f"{side}_thigh", f"{side}_shin", (0, 0, -thigh), (0, 1, 0),
                      knee[0], knee[1], (-2, 2)),
            _revolute(f"{side}_ankle", f"{side}_shin", f"{side}_meta", (0, 0, -shin), (0, 1, 0),
                      ankle[0], ankle[1], (-2, 2)),
            _spherical(f"{side}_heel", f"{side}_meta", f"{side}_paw", (0, 0, -meta),
                       {"roll": (-0.12, 0.12), "yaw": (-0.15, 0.15), "pitch": (-0.15, 0.15)},
                       angle={"yaw": (-0.1, 0.1), "pitch": (-0.1, 0.1)}),
        ]
    parent, origin = "pelvis", (-spine_len, 0, 0.02)
    for k, mass in zip((1, 2, 3), (0.6, 0.45, 0.3)):
        name = f"tail{k}"
        links.append(_capsule(name, 0.03, 0.12, "x", mass, offset=(-0.09, 0, 0)))
        velocity = {"yaw": (-1, 1), "pitch": (-1, 1)}  # Tail-2, Tail-3 roll velocity [1, 0] (†): no variance
        joints.append(_spherical(f"tail_{k}", parent, name, origin,
                                 {"roll": (-0.15, 0.15), "yaw": (-0.3, 0.3), "pitch": (-0.4, 0.4)},
                                 angle={"roll": (-0.1, 0.1), "yaw": (-0.1, 0.1), "pitch": (-0.1, 0.1)},
                                 velocity=velocity))
        parent, origin = name, (-0.18, 0, 0)
    support = {f"{side}_{j}": 0.25 for side in ("fl", "fr") for j in ("shoulder", "knee", "ankle", "heel")}
    support.update({f"{side}_{j}": 0.25 for side in ("hl", "hr") for j in ("hip", "knee", "ankle", "heel")})
    tune_pd(links, joints, support=support)
    for j in joints:
        if j["name"].startswith("tail"):
            j["kp"] = 0.3  # softer than 0.7, at which the light tail spun past the babble's velocity cap
    return {
        "name": "cheetah",
        "description": "Cheetah (seed §3.1.1.3, Table 6.2, its legs remodelled to swing fore and aft for gaits: docs/design/body.md): 26 segments, 17 spherical + 8 revolute joints, 59 DOF.",
        "root_height": height,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": ["trunk", "chest1", "chest2", "chest3", "loin", "pelvis", "head"],
        "mirror": {f"fl_{j}": f"fr_{j}" for j in ("shoulder", "knee", "ankle", "heel")}
        | {f"hl_{j}": f"hr_{j}" for j in ("hip", "knee", "ankle", "heel")},
    }


def kangaroo() -> dict:
    """The kangaroo of the seed's §3.1.1.4: 16 segments, 9 spherical + 6 revolute joints, 33 DOF, 13 kg.

    A pelvis (the root) over two legs (thigh, shin, long foot, toe: hip, knee, heel, toe
    joints), three spine segments leaning forward to the neck and head, and a
    three-segment tail stepping down behind to rest its tip on the ground: it stands on
    its two feet and its tail. Every joint turns about the lateral axis; the revolute
    ones (Leg, Heel, Toe) have the lateral axis as their axis.

    Babble ranges are Table 6.3; spine and tail targets follow their parent with
    probability 0.5, the neck and the legs are independent. Negative spine pitch raises
    the chest, negative thigh pitch swings a thigh forward, positive heel and toe angles
    lift the body onto the toes.

    Standing: the feet are 11 cm wide and 20 cm apart, the tail leans on the ground,
    and every limit off the lateral axis (roll, yaw) and the knee, heel and toe limits
    below zero are kept just outside their babble ranges, so dance moves move it about
    the lateral axis, as the seed babbles it (docs/design/body.md).
    """
    thigh, shin, foot_h = 0.2, 0.22, 0.03
    height = thigh + shin + foot_h
    links = [_box("pelvis", (0.2, 0.18, 0.14), 3.0)]
    joints = []
    spine_limits = {"roll": (-0.1, 0.1), "yaw": (-0.15, 0.15), "pitch": (-1.1, 0.35)}
    parent, origin = "pelvis", (0.1, 0, 0.04)
    for k, mass in zip((1, 2, 3), (1.2, 1.0, 0.8)):
        name = f"spine{k}"
        links.append(_box(name, (0.14, 0.16, 0.12), mass, offset=(0.07, 0, 0)))
        joints.append(_spherical(f"spine_{k}", parent, name, origin, spine_limits,
                                 angle={"yaw": (-0.1, 0.1), "pitch": (-1, 0.25)}, velocity={"pitch": (-2, 4)},
                                 follow=True))
        parent, origin = name, (0.14, 0, 0.03)
    links.append(_box("head", (0.14, 0.08, 0.08), 0.5, offset=(0.06, 0, 0.03)))
    joints.append(_spherical("neck", "spine3", "head", origin, {"roll": (-0.1, 0.1), "yaw": (-0.15, 0.15), "pitch": (-0.3, 0.3)},
                             angle={"yaw": (-0.1, 0.1), "pitch": (-0.1, 0.1)}))
    for side, sign in (("right", -1), ("left", 1)):
        links += [
            _capsule(f"{side}_thigh", 0.045, thigh - 0.09, "z", 1.2, offset=(0, 0, -thigh / 2)),
            _capsule(f"{side}_leg", 0.03, shin - 0.06, "z", 0.5, offset=(0, 0, -shin / 2)),
            _box(f"{side}_heel", (0.18, 0.11, foot_h), 0.4, offset=(0.07, 0, -foot_h / 2), friction=1.2),
            _box(f"{side}_toe", (0.08, 0.11, foot_h), 0.15, offset=(0.04, 0, -foot_h / 2), friction=1.2),
        ]
        joints += [
            _spherical(f"{side}_thigh", "pelvis", f"{side}_thigh", (0, sign * 0.1, 0),
                       {"roll": (-0.1, 0.1), "yaw": (-0.12, 0.12), "pitch": (-2.1, 0.6)},
                       angle={"yaw": (-0.1, 0.1), "pitch": (-2, 0.5)}, velocity={"pitch": (-1, 1)}),
            _revolute(f"{side}_leg", f"{side}_thigh", f"{side}_leg", (0, 0, -thigh), (0, 1, 0),
                      (-0.05, 0.8), (0, 0.5), (-1, 1)),
            _revolute(f"{side}_heel", f"{side}_leg", f"{side}_heel", (0, 0, -shin), (0, 1, 0),
                      (-0.05, 1.6), (0.5, 1.5), (-0.1, 0.1)),
            _revolute(f"{side}_toe", f"{side}_heel", f"{side}_toe", (0.16, 0, 0), (0, 1, 0),
                      (-0.05, 1.1), (0, 1), (-0.1, 0.1)),
        ]
    tail_r = 0.03
    parent, origin = "pelvis", (-0.1, 0, -0.08)
    drops = [(-0.15, 0, -0.15), (-0.15, 0, -(height - 0.08 - 0.15 - tail_r + 0.015))]  # tip 15 mm into the ground: it leans on it
    for k, mass in zip((1, 2, 3), (0.7, 0.5, 0.4)):
        name = f"tail{k}"
        links.append(_capsule(name, tail_r, 0.1, "x", mass, offset=(-0.08, 0, 0), friction=1.0))
        joints.append(_spherical(f"tail_{k}", parent, name, origin,
                                 {"roll": (-0.1, 0.1), "yaw": (-0.15, 0.15), "pitch": (-0.6, 0.6)},
                                 angle={"yaw": (-0.1, 0.1), "pitch": (-0.5, 0.5)}, velocity={"pitch": (-0.4, 0.4)},
                                 follow=True))
        parent = name
        origin = drops[k - 1] if k < 3 else origin
    support = {f"{side}_{j}": 0.45 for side in ("right", "left") for j in ("thigh", "leg", "heel", "toe")}
    support.update({f"tail_{k}": 0.3 for k in (1, 2, 3)})
    tune_pd(links, joints, support=support)
    return {
        "name": "kangaroo",
        "description": "Kangaroo (seed §3.1.1.4, Table 6.3): 16 segments, 9 spherical + 6 revolute joints, 33 DOF.",
        "root_height": height,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": ["pelvis", "spine1", "spine2", "spine3", "head"],
        "mirror": {f"left_{j}": f"right_{j}" for j in ("thigh", "leg", "heel", "toe")},
    }


BUILTINS = {"salamander": salamander, "snake": snake, "caterpillar": caterpillar, "cheetah": cheetah, "kangaroo": kangaroo}


def render(name: str) -> str:
    return json.dumps(BUILTINS[name](), indent=1) + "\n"


def main() -> None:
    for name in BUILTINS:
        (HERE / f"{name}.json").write_text(render(name))
        print(f"wrote characters/{name}.json")


if __name__ == "__main__":
    main()
