import copy
import json

import numpy as np
import pybullet
import pytest

from characters import build
from service.body import character as C


def test_salamander_matches_the_seed(salamander):
    assert len(salamander.links) == 17
    assert len(salamander.joints) == 16
    assert all(j.type == "spherical" for j in salamander.joints)
    assert salamander.dof_count == 48
    pos = np.cumsum([j.origin for j in salamander.joints if j.name.startswith("spine")], axis=0)
    length = -pos[-1][0] + salamander.link("head").size[0] / 2 + salamander.link("spine12").size[0]
    assert 0.35 < length < 0.45  # about 40 cm


def test_salamander_babble_ranges_are_table_6_1(salamander):
    ranges = {j.name: (j.babble_angle, j.babble_velocity) for j in salamander.joints}
    zero = (0.0, 0.0)
    assert ranges["spine_1"] == ((zero, (-0.2, 0.2), zero), (zero, zero, zero))
    assert ranges["spine_2"] == ((zero, (-0.2, 0.2), zero), (zero, (-3.0, 3.0), zero))
    for k in range(3, 13):
        assert ranges[f"spine_{k}"] == ((zero, (-1.0, 1.0), zero), (zero, (-3.0, 3.0), zero))
    for limb in ("fl_limb", "fr_limb", "hl_limb", "hr_limb"):
        assert ranges[limb] == ((zero, (-1.57, 1.57), zero), (zero, zero, zero))
    assert all(j.follow_parent for j in salamander.joints if j.name.startswith("spine"))
    assert not any(j.follow_parent for j in salamander.joints if j.name.endswith("limb"))


def test_committed_files_match_their_builder():
    for name in build.BUILTINS:
        assert (build.HERE / f"{name}.json").read_text() == build.render(name), (
            f"characters/{name}.json drifted from characters/build.py: run python -m characters.build"
        )


def test_mirror_map_swaps_limbs_and_flips_yaw(salamander):
    index, sign = salamander.mirror_permutation()
    names = salamander.dof_names
    assert names[index[names.index("fl_limb.yaw")]] == "fr_limb.yaw"
    assert sign[names.index("spine_3.yaw")] == -1 and sign[names.index("spine_3.pitch")] == 1
    pose = np.random.default_rng(0).normal(size=48)
    twice = (pose[index] * sign)[index] * sign
    np.testing.assert_allclose(twice, pose)


def test_urdf_loads_in_pybullet_with_every_joint(salamander, tmp_path):
    path = tmp_path / "s.urdf"
    path.write_text(C.to_urdf(salamander))
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), physicsClientId=client)
        assert pybullet.getNumJoints(body, physicsClientId=client) == 16
        masses = [pybullet.getDynamicsInfo(body, i, physicsClientId=client)[0] for i in range(-1, 16)]
        assert sum(masses) == pytest.approx(salamander.total_mass)
    finally:
        pybullet.disconnect(client)


def _data():
    return json.loads(build.render("salamander"))


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["links"][3].update(mass=-1), "link 'spine3'.*mass: must be positive"),
        (lambda d: d["links"][3].update(mass=float("nan")), "spine3.*finite"),
        (lambda d: d["links"][2].update(shape="torus"), "link 'spine2': shape must be one of"),
        (lambda d: d["joints"][4].update(parent="nowhere"), "joint 'spine_5': unknown link 'nowhere'"),
        (lambda d: d["joints"][4]["limits"].update(yaw=[1, -1]), "joint 'spine_5'.*lower bound 1.0 is above"),
        (lambda d: d["joints"][4]["babble"]["angle"].update(yaw=[-3, 3]), "joint 'spine_5'.*outside its limits"),
        (lambda d: d["joints"][0].update(type="prismatic"), "joint 'spine_1': type must be one of"),
        (lambda d: d["joints"][5].update(child="spine3"), "already has a parent joint"),
        (lambda d: d.update(forbidden_ground_links=["tail"]), "forbidden_ground_links: unknown link 'tail'"),
        (lambda d: d.update(mirror={"fl_limb": "spine_3x"}), "mirror: unknown joint"),
        (lambda d: d["links"].extend(copy.deepcopy(d["links"][:1]) * 200), "at most 128"),
        (lambda d: d["links"][1].update(name="../../etc"), "name must be letters"),
        # JSON characters keep the physical ranges URDF and MJCF imports keep (issue 26)
        (lambda d: d["links"][3].update(mass=1e300), r"spine3'?\.mass: 1e\+300 kg lies outside 1e-06 to 100000 kg"),
        (lambda d: d["links"][3].update(size=[0.02, 1e9]), r"spine3'?\.size\[1\]: 1e\+09 m lies outside"),
        (lambda d: d["joints"][2].update(kp=1e300), r"\.kp: 1e\+300 lies outside 0 to 10"),
        (lambda d: d["joints"][2].update(max_torque=1e12), r"\.max_torque: 1e\+12 N m lies outside"),
        (lambda d: d["joints"][2].update(origin=[1e300, 0, 0]), r"\.origin\[0\]: 1e\+300 m lies outside"),
        (lambda d: d["joints"][4]["limits"].update(yaw=[-1e300, 1]), r"limits\.yaw\[0\].*lies outside -100 to 100"),
        (lambda d: d["joints"][4].update(dance={"yaw": [-3, 3]}), "joint 'spine_5'.*dance range .*within its limits"),
        (lambda d: d["joints"][4].update(dance={"yaw": [0.1, 0.2]}), "spine_5.*dance range .*hold the rest angle 0"),
        (lambda d: d["joints"][4].update(dance={"twist": [0, 0]}), r"spine_5'?\.dance: expected an object"),
    ],
)
def test_bad_character_files_name_the_offending_element(tmp_path, mutate, message):
    data = _data()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(C.CharacterError, match=message):
        C.load(path)


def test_not_json_and_unknown_names_are_refused(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"name": "x", "links": [')
    with pytest.raises(C.CharacterError, match="not valid JSON"):
        C.load(path)
    with pytest.raises(C.CharacterError, match="unknown character 'dragon'.*salamander"):
        C.load("dragon")


def test_missing_babble_range_defaults_and_says_so(tmp_path):
    data = _data()
    del data["joints"][6]["babble"]
    path = tmp_path / "user.json"
    path.write_text(json.dumps(data))
    ch = C.load(path)
    assert any("spine_7" in w and "half of its joint limits" in w for w in ch.warnings)
    assert ch.joints[6].babble_angle[1] == pytest.approx((-0.6, 0.6))


def test_a_dance_range_narrows_calm_moves_but_not_bold_ones_or_the_joint(tmp_path):
    """A joint may dance within less than its limits (the cheetah's legs swing ±0.8 for gaits, ±0.2 in a calm
    dance); the DOFs its dance range leaves out dance within their limits."""
    from service.motion.moves import MOVE_SPACES, space_limits

    data = _data()
    data["joints"][4]["dance"] = {"yaw": [-0.3, 0.5]}
    path = tmp_path / "narrow.json"
    path.write_text(json.dumps(data))
    narrow, plain = C.load(path), C.load("salamander")
    i = narrow.dof_names.index("spine_5.yaw")
    assert (narrow.dance_lower[i], narrow.dance_upper[i]) == (-0.3, 0.5)
    np.testing.assert_array_equal(narrow.lower, plain.lower)  # the joint itself keeps its range
    others = np.arange(narrow.dof_count) != i
    np.testing.assert_array_equal(narrow.dance_lower[others], plain.lower[others])
    calm, bold = MOVE_SPACES["calm"], MOVE_SPACES["bold"]
    assert space_limits(narrow, calm)[i] == pytest.approx(0.8 * 0.3)  # the smaller side of the dance range
    np.testing.assert_allclose(space_limits(narrow, calm)[others], space_limits(plain, calm)[others])
    np.testing.assert_allclose(space_limits(narrow, bold), space_limits(plain, bold))  # bold reaches the limits
