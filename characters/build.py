"""Writes the built-in character files of this folder.

The JSON files are the characters; this script is how their numbers were chosen.
Run `python -m characters.build` after changing it; a test fails when the committed
files drift from what it writes.
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).parent


def _rng(lo, hi):
    return [float(lo), float(hi)]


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
                "max_torque": 1.5 if k < 6 else 0.6,
                "kp": 4.0 if k < 6 else 1.5,
                "kd": 0.1 if k < 6 else 0.04,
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
                "size": [0.006, 0.018],
                "offset": [0.0, sign * 0.024, -0.014],
                "mass": 0.03,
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
                "max_torque": 1.0,
                "kp": 3.0,
                "kd": 0.08,
                "babble": {
                    "angle": {"roll": _rng(0, 0), "yaw": _rng(-1.57, 1.57), "pitch": _rng(0, 0)},
                    "velocity": {"roll": _rng(0, 0), "yaw": _rng(0, 0), "pitch": _rng(0, 0)},
                },
                "follow_parent": False,
            }
        )
    return {
        "name": "salamander",
        "description": "Iguana-sized salamander (seed §3.1.1.2, Table 6.1): 17 segments, 48 DOF, about 40 cm.",
        "root_height": 0.032,
        "links": links,
        "joints": joints,
        "forbidden_ground_links": ["head"],
        "mirror": {"fl_limb": "fr_limb", "hl_limb": "hr_limb"},
    }


BUILTINS = {"salamander": salamander}


def render(name: str) -> str:
    return json.dumps(BUILTINS[name](), indent=1) + "\n"


def main() -> None:
    for name in BUILTINS:
        (HERE / f"{name}.json").write_text(render(name))
        print(f"wrote characters/{name}.json")


if __name__ == "__main__":
    main()
