"""A user's own URDF or MJCF character: hostile and broken files are refused by name, good ones dance."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf

from service.body import character as C
from service.body.importer import sidecar_path
from service.body.physics import World
from tests.support import HOSTILE, KNEE_LIMIT, QUADRUPED, SHIN_MESH, SIDECAR, XXE, urdf

MJCF = """<mujoco model="lamp">
  <compiler angle="degree" meshdir="meshes"/>
  <asset><mesh name="shade" file="shade.stl"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="torso" pos="0 0 0.3">
      <freejoint/>
      <geom type="box" size="0.12 0.08 0.03" mass="1.2"/>
      <body name="fl" pos="0.1 0.07 -0.03"><joint name="fl_hip" type="hinge" axis="0 1 0" range="-30 30"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.018" mass="0.15"/>
        <body name="fl_foot" pos="0 0 -0.1"><joint name="fl_ankle" type="ball" range="0 20"/>
          <geom type="sphere" pos="0 0 -0.02" size="0.02" mass="0.05"/></body></body>
      <body name="fr" pos="0.1 -0.07 -0.03"><joint name="fr_hip" type="hinge" axis="0 1 0" range="-30 30"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.018" mass="0.15"/>
        <body name="fr_foot" pos="0 0 -0.1"><joint name="fr_ankle" type="ball" range="0 20"/>
          <geom type="sphere" pos="0 0 -0.02" size="0.02" mass="0.05"/></body></body>
      <body name="hl" pos="-0.1 0.07 -0.03"><joint name="hl_hip" axis="0 1 0" range="-30 30"/>
        <geom type="cylinder" pos="0 0 -0.06" size="0.018 0.06" density="800"/></body>
      <body name="hr" pos="-0.1 -0.07 -0.03"><joint name="hr_hip" axis="0 1 0" range="-30 30"/>
        <geom type="cylinder" pos="0 0 -0.06" size="0.018 0.06" density="800"/></body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="fl_hip" gear="20" ctrlrange="-1 1"/>
    <motor joint="fr_hip" gear="20" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""

def write(folder, name, text, sidecar=None):
    path = folder / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    if sidecar is not None:
        sidecar_path(path).write_text(json.dumps(sidecar))
    return path


def stands_for_a_second(ch):
    with World(ch) as w:
        w.set_pose(np.zeros(ch.dof_count))
        start = w.root_pose()[0]
        for _ in range(240):
            w.drive(np.zeros(ch.dof_count))
            w.step()
        pos, _ = w.root_pose()
        angles, velocities = w.joint_state()
        assert np.all(np.isfinite(angles)) and np.all(np.isfinite(velocities))
        assert np.abs(velocities).max() < 1.0
        assert w.root_up() > 0.95
        assert pos[2] > 0.7 * start[2]
        assert np.linalg.norm(pos[:2] - start[:2]) < 0.05


# -- good files ----------------------------------------------------------------------


def test_urdf_quadruped_imports_and_stands(tmp_path):
    ch = C.load(write(tmp_path, "quad.urdf", QUADRUPED, SIDECAR))
    assert ch.name == "quad" and ch.root == "base" and ch.dof_count == 8
    assert [j.name for j in ch.joints][:2] == ["fl_hip", "fl_knee"]  # parents first
    assert ch.link("fl_shin").shape == "capsule" and ch.link("fl_shin").axis == "z"
    assert ch.joints[0].max_torque == 10  # from effort
    assert ch.joints[0].babble_angle == ((-0.3, 0.3),)
    assert ch.forbidden_ground_links == ("base",) and ch.mirror_joints["fr_knee"] == "fl_knee"
    assert any("cylinder imported as a capsule" in w for w in ch.warnings)
    assert any("visual mesh 'meshes/shin.stl' ignored" in w for w in ch.warnings)
    assert not any("babble" in w for w in ch.warnings)
    stands_for_a_second(ch)


def test_mjcf_model_imports_and_stands(tmp_path):
    ch = C.load(write(tmp_path, "lamp.xml", MJCF))
    assert ch.name == "lamp" and ch.root == "torso"
    assert [j.type for j in ch.joints] == ["revolute", "spherical", "revolute", "spherical", "revolute", "revolute"]
    hip = ch.joints[0]
    assert hip.upper[0] == pytest.approx(np.radians(30)) and hip.max_torque == 20
    ankle = ch.joints[1]
    assert ankle.upper == pytest.approx((np.radians(20),) * 3)
    assert ch.link("fl").offset == pytest.approx((0, 0, -0.05)) and ch.link("fl").size == pytest.approx((0.018, 0.1))
    assert ch.link("hl").mass == pytest.approx(800 * np.pi * 0.018 ** 2 * 0.12)
    assert any("hl_hip" in w and "derived" in w for w in ch.warnings)
    assert any("floor" in w for w in ch.warnings)
    stands_for_a_second(ch)


def test_missing_babble_ranges_default_and_say_so(tmp_path):
    ch = C.load(write(tmp_path, "quad.urdf", QUADRUPED))
    for j in ch.joints:
        assert any(f"joint {j.name!r}: no babble angle range" in w for w in ch.warnings)
        assert j.babble_angle == ((-0.3, 0.3),)


def test_continuous_and_spherical_joints_get_finite_limits_and_say_so(tmp_path):
    text = QUADRUPED.replace('name="fl_hip" type="revolute"', 'name="fl_hip" type="continuous"')
    text = text.replace('name="fl_knee" type="revolute"', 'name="fl_knee" type="spherical"')
    ch = C.load(write(tmp_path, "quad.urdf", text))
    assert ch.joints[0].lower == (-np.pi,) and ch.joints[0].upper == (np.pi,)
    assert ch.joints[1].dof_count == 3 and np.isfinite(ch.joints[1].lower).all()
    assert any("fl_hip" in w and "continuous joint limited" in w for w in ch.warnings)
    assert any("fl_knee" in w and "spherical joint limited" in w for w in ch.warnings)


def test_wide_limits_are_clamped_and_rotated_shapes_line_up(tmp_path):
    text = urdf(KNEE_LIMIT, '<limit lower="-1e16" upper="1e16" effort="6"')
    text = text.replace('<collision><origin xyz="0 0 -0.04"/><geometry><capsule',
                        '<collision><origin xyz="0 0 -0.04" rpy="0 1.5707963267948966 0"/><geometry><capsule', 1)
    text = text.replace('<collision><geometry><box', '<collision><origin rpy="0 0 1.5707963267948966"/><geometry><box')
    ch = C.load(write(tmp_path, "quad.urdf", text))
    knee = next(j for j in ch.joints if j.name == "fl_knee")
    assert knee.lower == (-np.pi,) and knee.upper == (np.pi,)
    assert any("fl_knee" in w and "clamped" in w for w in ch.warnings)
    assert ch.link("fl_thigh").axis == "x"
    assert ch.link("base").size == pytest.approx((0.24, 0.36, 0.06))


def test_mjcf_visual_only_geoms_are_ignored(tmp_path):
    text = mjcf('<geom type="box" size="0.12 0.08 0.03" mass="1.2"/>',
                '<geom type="box" size="0.12 0.08 0.03" mass="1.2"/><geom type="mesh" mesh="shade" contype="0" conaffinity="0"/>')
    ch = C.load(write(tmp_path, "lamp.xml", text))
    assert ch.link("torso").shape == "box"
    assert any("torso" in w and "visual-only geom" in w for w in ch.warnings)


def test_source_hash_covers_the_file_and_its_sidecar(tmp_path):
    path = write(tmp_path, "quad.urdf", QUADRUPED, SIDECAR)
    first = C.load(path).source_hash
    sidecar_path(path).write_text(json.dumps({**SIDECAR, "description": "changed"}))
    second = C.load(path).source_hash
    path.write_text(QUADRUPED.replace('effort="6"', 'effort="7"'))
    third = C.load(path).source_hash
    assert len({first, second, third}) == 3


def test_builtin_names_still_resolve_and_a_path_never_means_a_builtin(tmp_path, monkeypatch):
    assert C.load("salamander").dof_count == 48
    monkeypatch.chdir(tmp_path)
    write(tmp_path, "salamander.urdf", QUADRUPED)
    assert C.load("salamander.urdf").name == "quad"
    with pytest.raises(C.CharacterError, match="unknown character 'nowhere/robot.urdf'"):
        C.load("nowhere/robot.urdf")


# -- hostile and broken files --------------------------------------------------------


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_and_broken_urdf_is_refused_by_name(tmp_path, case):
    text, message = HOSTILE[case]
    (tmp_path / "meshes").mkdir()
    path = write(tmp_path, "robot.urdf", text)
    with pytest.raises(C.CharacterError, match=message) as e:
        C.load(path)
    assert str(e.value).startswith(str(path))
    assert "root:" not in str(e.value)  # nothing of /etc/passwd


def test_symlink_out_of_the_folder_is_refused(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "shin.stl").write_text("solid")
    folder = tmp_path / "robot"
    folder.mkdir()
    os.symlink(outside, folder / "meshes")
    with pytest.raises(C.CharacterError, match=r"link 'fl_shin' <mesh> filename='meshes/shin.stl': leads outside"):
        C.load(write(folder, "robot.urdf", QUADRUPED))
    os.symlink(outside / "shin.stl", folder / "leg.stl")
    with pytest.raises(C.CharacterError, match=r"filename='leg.stl': leads outside"):
        C.load(write(folder, "robot.urdf", urdf(SHIN_MESH, 'filename="leg.stl"')))


def mjcf(old, new):
    assert old in MJCF
    return MJCF.replace(old, new, 1)


HOSTILE_MJCF = {
    "include escaping": (mjcf("<worldbody>", '<include file="../../etc/other.xml"/><worldbody>'),
                         r"<include> file='../../etc/other.xml': '\.\.' is not allowed"),
    "include": (mjcf("<worldbody>", '<include file="parts.xml"/><worldbody>'), r"<include>: not supported"),
    "absolute meshdir": (mjcf('meshdir="meshes"', 'meshdir="/etc"'), r"<compiler> meshdir='/etc': absolute"),
    "asset url": (mjcf('file="shade.stl"', 'file="http://example.com/shade.stl"'), r"mesh 'shade' file=.*URLs"),
    "mesh geom": (mjcf('<geom type="sphere" pos="0 0 -0.02" size="0.02" mass="0.05"/>', '<geom type="mesh" mesh="shade"/>'),
                  r"body 'fl_foot' <geom>: mesh geometry \('shade'\) is not supported"),
    "welded body": (mjcf('<joint name="fl_ankle" type="ball" range="0 20"/>', ""), r"body 'fl_foot': no joint, so it is welded to 'fl'"),
    "two joints": (mjcf('<joint name="fl_ankle" type="ball" range="0 20"/>', '<joint name="a1" axis="1 0 0"/><joint name="a2"/>'),
                   r"body 'fl_foot': 2 joints"),
    "slide joint": (mjcf('name="fl_ankle" type="ball"', 'name="fl_ankle" type="slide"'), r"joint 'fl_ankle': joint type 'slide'"),
    "nan range": (mjcf('range="-30 30"', 'range="nan 30"'), r"joint 'fl_hip': range is not finite"),
    "range reversed": (mjcf('range="-30 30"', 'range="30 -30"'), r"joint 'fl_hip': limit lower 30 is above upper -30"),
    "negative geom mass": (mjcf('mass="0.15"', 'mass="-0.15"'), r"body 'fl' <geom>: mass must be positive"),
    "two roots": (mjcf("</worldbody>", '<body name="rock"><geom size="0.1"/></body></worldbody>'), r"2 root bodies \(torso, rock\)"),
    "duplicate body": (mjcf('<body name="hr"', '<body name="hl"').replace('joint name="hr_hip"', 'joint name="hr2_hip"'),
                       r"body 'hl' is defined twice"),
    "rotated body": (mjcf('<body name="fl" pos="0.1 0.07 -0.03">', '<body name="fl" pos="0.1 0.07 -0.03" euler="0 0 45">'),
                     r"body 'fl': a rotated body frame is not supported"),
    "default class": (mjcf("<worldbody>", '<default><geom density="10"/></default><worldbody>'), r"<default>: not supported"),
    "unknown actuator joint": (mjcf('<motor joint="fr_hip"', '<motor joint="tail"'), r"actuator on joint 'tail': no such joint"),
    "xxe": (XXE.replace("robot", "mujoco"), r"external entity 'xxe'"),
}


@pytest.mark.parametrize("case", list(HOSTILE_MJCF))
def test_hostile_and_broken_mjcf_is_refused_by_name(tmp_path, case):
    text, message = HOSTILE_MJCF[case]
    with pytest.raises(C.CharacterError, match=message):
        C.load(write(tmp_path, "model.mjcf", text))


@pytest.mark.parametrize("sidecar, message", [
    ({"babble_ranges": {}}, r"sidecar quad.coactive.json: unknown key 'babble_ranges'"),
    ({"joints": {"tail": {"babble": {}}}}, r"sidecar quad.coactive.json: joints: unknown joint 'tail'"),
    ({"joints": {"fl_hip": {"gain": 3}}}, r"joints.fl_hip: unknown key 'gain'"),
    ({"joints": {"fl_hip": {"babble": {"angle": [-2, 2]}}}}, r"joint 'fl_hip'.*outside its limits"),
    ({"joints": {"fl_hip": {"limits": [float("nan"), 1]}}}, r"joint 'fl_hip'.limits\[0\]: expected a finite number"),
    ({"forbidden_ground_links": ["head"]}, r"forbidden_ground_links: unknown link 'head'"),
    ({"support": {"fl_hip": 7}}, r"'support' must map joint names to shares"),
])
def test_bad_sidecars_are_refused_by_name(tmp_path, sidecar, message):
    with pytest.raises(C.CharacterError, match=message):
        C.load(write(tmp_path, "quad.urdf", QUADRUPED, sidecar))


def test_sidecar_symlink_out_of_the_folder_is_refused(tmp_path):
    (tmp_path / "elsewhere.json").write_text(json.dumps(SIDECAR))
    folder = tmp_path / "robot"
    folder.mkdir()
    os.symlink(tmp_path / "elsewhere.json", folder / "quad.coactive.json")
    with pytest.raises(C.CharacterError, match=r"sidecar quad.coactive.json.*leads outside"):
        C.load(write(folder, "quad.urdf", QUADRUPED))


# -- the command line ----------------------------------------------------------------


def coactive(*args, home):
    env = dict(os.environ, COACTIVE_HOME=str(home))
    return subprocess.run([sys.executable, "-m", "service.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    from service.music.songgen import SongSpec, synthesize

    s = synthesize(SongSpec(bpm=120, duration=12))
    path = tmp_path_factory.mktemp("song") / "song.wav"
    sf.write(path, s.y, s.sr)
    return path


def test_cli_dances_a_users_urdf(tmp_path, song):
    robot = write(tmp_path, "robot.urdf", QUADRUPED, SIDECAR)
    out = tmp_path / "out.usda"
    run = coactive("dance", song, "--character", robot, "-o", out,
                   "--moves", "2", "--babble-episodes", "4", "-q", home=tmp_path / "home")
    assert run.returncode == 0, run.stderr
    assert out.exists() and json.loads(out.with_suffix(".json").read_text())["character"] == "quad"


def test_cli_refuses_a_hostile_file_in_one_line(tmp_path, song):
    robot = write(tmp_path, "robot.urdf", XXE)
    run = coactive("dance", song, "--character", robot, "-o", tmp_path / "o.usda", "-q",
                   home=tmp_path / "home")
    assert run.returncode == 3
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "external entity 'xxe'" in lines[0], run.stderr
    assert not list(tmp_path.glob("o.*"))
