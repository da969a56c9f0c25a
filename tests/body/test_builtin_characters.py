"""The built-in characters against the seed (§3.1.1, Tables 6.1-6.3 as the seed README puts them back together)."""

import numpy as np
import pytest

from service.body.character import load
from service.body.physics import World
from service.motion.babble import BabbleConfig, babble

Z = (0.0, 0.0)

COUNTS = {  # segments, spherical joints, revolute joints, DOF
    "snake": (10, 9, 0, 27),
    "caterpillar": (10, 9, 0, 27),
    "salamander": (17, 16, 0, 48),
    "cheetah": (26, 17, 8, 59),
    "kangaroo": (16, 9, 6, 33),
}


def _sph(r, y, p, rv, yv, pv):
    return ((r, y, p), (rv, yv, pv))


def _rev(angle, velocity):
    return ((angle,), (velocity,))


SNAKE = {f"joint_{k}": _sph(Z, (-1.0, 1.0), Z, Z, (-3.0, 3.0), Z) for k in range(1, 10)}
CATERPILLAR = {f"joint_{k}": _sph(Z, Z, (-1.0, 1.0), Z, Z, (-3.0, 3.0)) for k in range(1, 10)}

T01 = (-0.1, 0.1)
CHEETAH = {  # Table 6.2; the first "HR Heel" row is HL Heel; Tail-2/3 roll velocity [1, 0] (†) taken as no variance
    **{f"spine_{k}": _sph(Z, T01, (-1.0, 1.0), Z, Z, (-4.0, 4.0)) for k in (1, 2, 3, 4, 5)},
    "neck": _sph(Z, Z, Z, Z, Z, Z),
    **{f"{s}_shoulder": _sph(T01, (-1.25, 1.25), T01, Z, Z, (-4.0, 4.0)) for s in ("fl", "fr")},
    **{f"{s}_hip": _sph(T01, (-1.25, 1.25), T01, Z, (-4.0, 4.0), Z) for s in ("hl", "hr")},
    **{f"{s}_heel": _sph(Z, T01, T01, Z, Z, Z) for s in ("fl", "fr", "hl", "hr")},
    "tail_1": _sph(T01, T01, T01, Z, (-1.0, 1.0), (-1.0, 1.0)),
    "tail_2": _sph(T01, T01, T01, Z, (-1.0, 1.0), (-1.0, 1.0)),
    "tail_3": _sph(T01, T01, T01, Z, (-1.0, 1.0), (-1.0, 1.0)),
    **{f"{s}_knee": _rev((0.0, 2.0), (-2.0, 2.0)) for s in ("fl", "fr")},
    **{f"{s}_ankle": _rev((-1.5, 0.0), (-2.0, 2.0)) for s in ("fl", "fr")},
    **{f"{s}_knee": _rev((-2.0, 0.0), (-2.0, 2.0)) for s in ("hl", "hr")},
    **{f"{s}_ankle": _rev((-0.5, 1.2), (-2.0, 2.0)) for s in ("hl", "hr")},
}
# The cheetah's remodel for gaits (docs/design/body.md): the table's shoulder and hip "yaw" (about our vertical
# axis, a twist of the leg) is read as the fore-aft swing, our pitch, narrowed to ±0.7 rad, with the table's swing
# velocity; the spine bends ±0.3 rad instead of ±1.0. Every other row is the table's.
CHEETAH_REMODEL = {
    **{f"spine_{k}": _sph(Z, T01, (-0.3, 0.3), Z, Z, (-4.0, 4.0)) for k in (1, 2, 3, 4, 5)},
    **{f"{s}_shoulder": _sph(T01, T01, (-0.7, 0.7), Z, Z, (-4.0, 4.0)) for s in ("fl", "fr")},
    **{f"{s}_hip": _sph(T01, T01, (-0.7, 0.7), Z, Z, (-4.0, 4.0)) for s in ("hl", "hr")},
}
KANGAROO = {  # Table 6.3
    **{f"spine_{k}": _sph(Z, T01, (-1.0, 0.25), Z, Z, (-2.0, 4.0)) for k in (1, 2, 3)},
    "neck": _sph(Z, T01, T01, Z, Z, Z),
    **{f"{s}_thigh": _sph(Z, T01, (-2.0, 0.5), Z, Z, (-1.0, 1.0)) for s in ("right", "left")},
    **{f"tail_{k}": _sph(Z, T01, (-0.5, 0.5), Z, Z, (-0.4, 0.4)) for k in (1, 2, 3)},
    **{f"{s}_leg": _rev((0.0, 0.5), (-1.0, 1.0)) for s in ("right", "left")},
    **{f"{s}_heel": _rev((0.5, 1.5), (-0.1, 0.1)) for s in ("right", "left")},
    **{f"{s}_toe": _rev((0.0, 1.0), (-0.1, 0.1)) for s in ("right", "left")},
}
TABLES = {"snake": SNAKE, "caterpillar": CATERPILLAR, "cheetah": {**CHEETAH, **CHEETAH_REMODEL}, "kangaroo": KANGAROO}

FOLLOWERS = {  # joints whose babble target follows the parent's with probability 0.5
    "snake": set(SNAKE),
    "caterpillar": set(CATERPILLAR),
    "cheetah": {f"spine_{k}" for k in range(1, 6)} | {"fl_shoulder", "fr_shoulder", "hl_hip", "hr_hip"},
    "kangaroo": {f"spine_{k}" for k in (1, 2, 3)} | {f"tail_{k}" for k in (1, 2, 3)},
}

MIRRORS = {
    "cheetah": [("fl_shoulder", "fr_shoulder"), ("hl_hip", "hr_hip"), ("fl_knee", "fr_knee"), ("hl_ankle", "hr_ankle")],
    "kangaroo": [("left_thigh", "right_thigh"), ("left_leg", "right_leg"), ("left_heel", "right_heel"),
                 ("left_toe", "right_toe")],
}


@pytest.fixture(scope="module", params=sorted(COUNTS))
def character(request):
    return load(request.param)


def test_segment_joint_and_dof_counts_are_the_seeds(character):
    segments, spherical, revolute, dof = COUNTS[character.name]
    assert len(character.links) == segments
    assert sum(j.type == "spherical" for j in character.joints) == spherical
    assert sum(j.type == "revolute" for j in character.joints) == revolute
    assert character.dof_count == dof
    assert not character.warnings


@pytest.mark.parametrize("name", sorted(TABLES))
def test_babble_ranges_are_the_seed_tables_but_for_the_cheetahs_remodel(name):
    ch = load(name)
    got = {j.name: (j.babble_angle, j.babble_velocity) for j in ch.joints}
    assert got == TABLES[name]


def test_follow_parent_flags_are_the_seeds(character):
    if character.name == "salamander":
        return  # tests/body/test_character.py checks Table 6.1
    assert {j.name for j in character.joints if j.follow_parent} == FOLLOWERS[character.name]


def test_revolute_joints_turn_about_the_lateral_axis(character):
    for j in character.joints:
        if j.type == "revolute":
            assert j.axis == (0.0, 1.0, 0.0)


def test_mirror_map_pairs_left_with_right(character):
    for a, b in MIRRORS.get(character.name, []):
        assert character.mirror_joints[a] == b
    index, sign = character.mirror_permutation()
    pose = np.random.default_rng(1).normal(size=character.dof_count)
    np.testing.assert_allclose((pose[index] * sign)[index] * sign, pose)


def test_stands_at_rest_for_two_seconds(character):
    d = character.dof_count
    with World(character) as w:
        w.set_pose(np.zeros(d))
        start = w.root_pose()[0]
        for _ in range(round(2.0 / w.dt)):
            w.drive(np.zeros(d))
            w.step()
            assert not w.forbidden_contact()
        assert w.root_up() > 0.95
        angles, velocities = w.joint_state()
        assert np.abs(angles).max() < 0.2  # holds its rest pose
        assert np.abs(velocities).mean() < 0.1  # light paws chatter on the ground a little, nothing moves
        assert np.linalg.norm(w.root_pose()[0][:2] - start[:2]) < 0.05
        assert w.ground_contacts().links  # resting on something, not floating


def test_a_short_babble_keeps_most_episodes(character):
    corpus = babble(character, BabbleConfig(episodes=12, seed=0))
    assert corpus.kept >= 6, f"{character.name}: kept {corpus.kept} of 12"  # at least half
    assert np.all(np.isfinite(corpus.poses))
    assert corpus.poses.shape == (2 * 15 * corpus.kept, character.dof_count)
