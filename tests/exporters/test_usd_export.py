"""USD export of a real pybullet simulation of the salamander: structure, transforms, audio, metadata, failures."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import wave
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdMedia

import exporters.usd as usd_module
from exporters import Clip, ExportError, read_layer_data, write_clip
from exporters.validate import validate
from service.body.character import load, parse, to_urdf

FPS = 30
SECONDS = 3.0
SUBSTEPS = 8  # 240 Hz physics, 30 fps recording
LAYER_DATA = {
    "choreography": [
        {"start": 0.0, "end": 1.6, "move": "sway"},
        {"start": 1.6, "end": 3.2, "move": "tail whip"},
    ],
    "song": {"title": "Test tone", "bpm": 150.0},
    "seed": 7,
    "mirrored": False,
    "beats": [0.4, 0.8, 1.2],
    "notes": None,
}


@pytest.fixture(scope="module")
def character():
    return load("salamander")


@pytest.fixture(scope="module")
def simulation(character):
    """A Clip of the salamander wriggling under position control for a few seconds, and each
    link's centre of mass per frame (pybullet puts it at the link's geometry offset)."""
    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        with tempfile.TemporaryDirectory() as folder:
            urdf = Path(folder) / "salamander.urdf"
            urdf.write_text(to_urdf(character))
            start = p.getQuaternionFromEuler((0.2, -0.1, 0.8))
            body = p.loadURDF(str(urdf), (0.1, -0.2, character.root_height + 0.05), start, physicsClientId=cid)
        joints = range(p.getNumJoints(body, physicsClientId=cid))
        names = [p.getBodyInfo(body, physicsClientId=cid)[0].decode()]
        names += [p.getJointInfo(body, j, physicsClientId=cid)[12].decode() for j in joints]
        positions, orientations, centres = [], [], []
        for step in range(int(SECONDS * 240)):
            t = step / 240
            for j in joints:
                target = p.getQuaternionFromEuler(
                    (0.4 * math.sin(8.2 * t + j), 0.5 * math.sin(5.7 * t + 0.5 * j), 0.3 * math.cos(6.9 * t + j))
                )
                p.setJointMotorControlMultiDof(
                    body, j, p.POSITION_CONTROL, targetPosition=target, force=[0.5] * 3, physicsClientId=cid
                )
            p.stepSimulation(physicsClientId=cid)
            if step % SUBSTEPS:
                continue
            base_pos, base_orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            states = [p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=cid) for j in joints]
            positions.append([base_pos] + [s[4] for s in states])
            orientations.append([base_orn] + [s[5] for s in states])
            centres.append([base_pos] + [s[0] for s in states])
    finally:
        p.disconnect(cid)
    clip = Clip(fps=FPS, link_names=names, positions=np.array(positions), orientations=np.array(orientations))
    return clip, np.array(centres)


def _song(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(8000)
        w.writeframes(b"\0\0" * 8000 * 4)
    return path


@pytest.fixture(scope="module", params=[".usda", ".usdc"])
def written(request, tmp_path_factory, character, simulation):
    """The simulation written to <tmp>/clips/dance.<ext>, its song in <tmp>/audio/song.wav."""
    clip, _ = simulation
    base = tmp_path_factory.mktemp("export" + request.param.replace(".", "_"))
    audio = _song(base / "audio" / "song.wav")
    (base / "clips").mkdir()
    out = write_clip(base / "clips" / f"dance{request.param}", character, clip, audio_path=audio, layer_data=LAYER_DATA)
    return out, audio


@pytest.fixture
def stage(written):
    return Usd.Stage.Open(str(written[0]))


def _matrix_from_quat(q) -> np.ndarray:
    """Rotation matrix (column vectors) from an (x, y, z, w) quaternion, by pybullet."""
    return np.array(p.getMatrixFromQuaternion(list(q))).reshape(3, 3)


def _world(prim, frame: float) -> tuple[np.ndarray, np.ndarray]:
    """World translation and rotation (column-vector convention) of a prim at a time code."""
    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(frame))
    rows = np.array([[m[i][j] for j in range(4)] for i in range(4)])
    return rows[3, :3], rows[:3, :3].T  # USD composes row vectors: p_world = p_local * M


def test_validators_report_nothing(written):
    assert validate(written[0]) == []


def test_stage_metadata(stage, written, simulation):
    clip, _ = simulation
    frames = len(clip.positions)
    assert written[0].is_absolute() and written[0].exists()
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/salamander")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == FPS
    assert stage.GetFramesPerSecond() == FPS
    assert stage.GetStartTimeCode() == 0
    assert stage.GetEndTimeCode() == frames - 1
    assert Usd.ModelAPI(stage.GetDefaultPrim()).GetKind() == "component"


def test_every_link_has_its_geometry(stage, character):
    for link in character.links:
        prim = stage.GetPrimAtPath(f"/salamander/{link.name}")
        assert prim.IsA(UsdGeom.Xform), link.name
        assert prim.GetCustomDataByKey("coactive:link") == link.name
        ops = [op.GetOpType() for op in UsdGeom.Xformable(prim).GetOrderedXformOps()]
        assert ops == [UsdGeom.XformOp.TypeTranslate, UsdGeom.XformOp.TypeOrient]
        geom = prim.GetChild("geom")
        local = UsdGeom.Xformable(geom).GetLocalTransformation(Usd.TimeCode.Default())
        np.testing.assert_allclose(local.ExtractTranslation(), link.offset, atol=1e-12)
        extent = np.array(geom.GetAttribute("extent").Get())
        if link.shape == "capsule":
            capsule = UsdGeom.Capsule(geom)
            assert capsule, link.name
            assert capsule.GetRadiusAttr().Get() == pytest.approx(link.size[0])
            assert capsule.GetHeightAttr().Get() == pytest.approx(link.size[1])
            assert capsule.GetAxisAttr().Get() == link.axis.upper()
            half = np.full(3, link.size[0])
            half["xyz".index(link.axis)] += link.size[1] / 2
            np.testing.assert_allclose(extent, [-half, half], rtol=1e-6)
        elif link.shape == "box":
            assert UsdGeom.Cube(geom), link.name
            assert UsdGeom.Cube(geom).GetSizeAttr().Get() == 1.0
            scale = [local.GetRow3(i).GetLength() for i in range(3)]
            np.testing.assert_allclose(scale, link.size, rtol=1e-6)
            np.testing.assert_allclose(extent, [[-0.5] * 3, [0.5] * 3])
        else:
            raise AssertionError(f"salamander has no {link.shape}")


def test_link_transforms_match_the_simulation(stage, simulation):
    clip, centres = simulation
    frames = len(clip.positions)
    moved = np.linalg.norm(clip.positions[-1] - clip.positions[0], axis=1)
    assert moved.max() > 0.01, "the simulation should move the body for this test to mean anything"
    for frame in (0, 1, frames // 2, frames - 1):
        for k, name in enumerate(clip.link_names):
            link = stage.GetPrimAtPath(f"/salamander/{name}")
            translation, rotation = _world(link, frame)
            np.testing.assert_allclose(translation, clip.positions[frame, k], atol=1e-9, err_msg=name)
            np.testing.assert_allclose(
                rotation, _matrix_from_quat(clip.orientations[frame, k]), atol=2e-6, err_msg=name
            )
            geom_centre, _ = _world(link.GetChild("geom"), frame)
            np.testing.assert_allclose(geom_centre, centres[frame, k], atol=1e-6, err_msg=name)


def test_song_is_attached_relative_to_the_usd_file(stage, written, simulation, tmp_path):
    out, audio = written
    clip, _ = simulation
    song = UsdMedia.SpatialAudio(stage.GetPrimAtPath("/salamander/song"))
    assert song
    asset = song.GetFilePathAttr().Get()
    assert asset.path == "../audio/song.wav"
    assert os.path.samefile(asset.resolvedPath, audio)
    assert song.GetAuralModeAttr().Get() == UsdMedia.Tokens.nonSpatial
    assert song.GetPlaybackModeAttr().Get() == UsdMedia.Tokens.onceFromStartToEnd
    assert song.GetStartTimeAttr().Get() == Sdf.TimeCode(0)
    assert song.GetEndTimeAttr().Get() == Sdf.TimeCode(len(clip.positions) - 1)
    assert song.GetMediaOffsetAttr().Get() == clip.start_time

    moved = tmp_path / "elsewhere"
    shutil.copytree(out.parent.parent, moved)
    copy = Usd.Stage.Open(str(moved / "clips" / out.name))
    resolved = copy.GetPrimAtPath("/salamander/song").GetAttribute("filePath").Get().resolvedPath
    assert os.path.samefile(resolved, moved / "audio" / "song.wav")


def test_layer_data_round_trips(written, character):
    out, _ = written
    assert read_layer_data(out) == LAYER_DATA
    raw = Sdf.Layer.FindOrOpen(str(out)).customLayerData
    assert raw["seed"] == 7 and raw["song"] == {"title": "Test tone", "bpm": 150.0}
    assert list(raw["beats"]) == [0.4, 0.8, 1.2]
    assert isinstance(raw["choreography"], str), "arrays of dictionaries are not a USD type: stored as JSON"
    assert raw["coactive"]["character"] == "salamander"
    assert raw["coactive"]["characterHash"] == character.source_hash


def test_numpy_values_are_accepted(tmp_path):
    clip = _tiny_clip()
    clip.fps, clip.start_time = np.int64(24), np.float32(1.5)
    data = {"bpm": np.float64(120.0), "seed": np.int64(3), "beats": np.array([0.5, 1.0]),
            "choreography": [{"start": np.float32(0.5), "count": np.int64(8)}]}
    out = write_clip(tmp_path / "np.usdc", _tiny_character(), clip, layer_data=data)
    assert read_layer_data(out) == {"bpm": 120.0, "seed": 3, "beats": [0.5, 1.0],
                                    "choreography": [{"start": 0.5, "count": 8}]}
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 24


def _tiny_character():
    """Three links covering every shape, one name USD must sanitise."""
    joint = {"type": "spherical", "max_torque": 1, "kp": 1, "kd": 0.1,
             "limits": {"roll": [-1, 1], "yaw": [-1, 1], "pitch": [-1, 1]}}
    return parse({
        "name": "tiny-bot",
        "links": [
            {"name": "body", "shape": "box", "size": [0.3, 0.2, 0.1], "mass": 1},
            {"name": "head-ball", "shape": "sphere", "size": [0.05], "mass": 0.2, "offset": [0.05, 0, 0]},
            {"name": "tail", "shape": "capsule", "size": [0.02, 0.1], "axis": "y", "mass": 0.1},
        ],
        "joints": [
            dict(joint, name="neck", parent="body", child="head-ball", origin=[0.15, 0, 0]),
            dict(joint, name="hip", parent="body", child="tail", origin=[-0.15, 0, 0]),
        ],
    })


def _tiny_clip(frames=4):
    s = math.sqrt(0.5)
    orientations = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 3, 1))
    orientations[:, 1] = [0.0, 0.0, s, s]  # head-ball: 90 degrees about z
    orientations[1::2, 1] *= -1  # the same rotation, sign flipped every other frame
    positions = np.zeros((frames, 3, 3))
    positions[:, 1] = [1.0, 2.0, 3.0]
    return Clip(fps=24, link_names=["body", "head-ball", "tail"], positions=positions,
                orientations=orientations, start_time=12.5)


def test_every_shape_and_quaternion_order(tmp_path):
    out = write_clip(tmp_path / "tiny.usda", _tiny_character(), _tiny_clip(), name="Tiny dance")
    assert validate(out) == []
    stage = Usd.Stage.Open(str(out))
    assert stage.GetDefaultPrim().GetName() == "Tiny_dance"
    assert stage.GetTimeCodesPerSecond() == 24 and stage.GetEndTimeCode() == 3
    assert UsdGeom.Sphere(stage.GetPrimAtPath("/Tiny_dance/head_ball/geom")).GetRadiusAttr().Get() == pytest.approx(0.05)
    assert UsdGeom.Capsule(stage.GetPrimAtPath("/Tiny_dance/tail/geom")).GetAxisAttr().Get() == "Y"
    ball = stage.GetPrimAtPath("/Tiny_dance/head_ball/geom")
    for frame in (0, 1, 0.5):
        # the ball's offset along local x ends up along world y after 90 degrees about z
        centre, _ = _world(ball, frame)
        np.testing.assert_allclose(centre, [1.0, 2.05, 3.0], atol=1e-6)
    assert not stage.GetPrimAtPath("/Tiny_dance/song")


def test_time_samples_cover_every_frame(stage, simulation):
    clip, _ = simulation
    attr = stage.GetPrimAtPath("/salamander/spine3").GetAttribute("xformOp:orient")
    assert attr.GetTimeSamples() == [float(i) for i in range(len(clip.positions))]


def test_validate_reports_problems(tmp_path, written):
    bad = tmp_path / "bad.usda"
    bad.write_text('#usda 1.0\ndef Xform "A" {\n    def Cube "c" {\n        def Sphere "s" {}\n    }\n}\n')
    issues = validate(bad)
    assert any("MissingUpAxisMetadata" in i for i in issues)
    assert any("MissingDefaultPrim" in i for i in issues)
    assert any("InvalidNestedGprims" in i for i in issues)
    assert validate(tmp_path / "missing.usda")[0].startswith("Error: cannot open")

    out, _ = written
    copy = tmp_path / "orphan" / "clips"
    copy.mkdir(parents=True)
    shutil.copy(out, copy / out.name)
    assert any("UnresolvableDependency" in i for i in validate(copy / out.name)), "missing song must be reported"


def test_validate_command_line(tmp_path, written, repo_root):
    good = str(written[0])
    bad = tmp_path / "bad.usda"
    bad.write_text('#usda 1.0\ndef Xform "A" {}\n')
    env = dict(os.environ, PYTHONPATH=str(repo_root))
    run = [sys.executable, "-m", "exporters.validate"]
    ok = subprocess.run(run + [good], capture_output=True, text=True, cwd=repo_root, env=env)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    failed = subprocess.run(run + [good, str(bad)], capture_output=True, text=True, cwd=repo_root, env=env)
    assert failed.returncode == 1
    assert f"{bad}: Error: " in failed.stdout and "MissingDefaultPrim" in failed.stdout


def _listing(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_bad_clip_leaves_nothing_and_keeps_the_old_file(tmp_path, suffix):
    character, clip = _tiny_character(), _tiny_clip()
    target = tmp_path / f"clip{suffix}"
    bad_shape = Clip(clip.fps, clip.link_names, clip.positions[:, :, :2], clip.orientations)
    with pytest.raises(ExportError, match="positions must have shape"):
        write_clip(target, character, bad_shape)
    assert _listing(tmp_path) == []

    write_clip(target, character, clip)
    before = target.read_bytes()
    bad_names = Clip(clip.fps, ["body", "head-ball", "nose"], clip.positions, clip.orientations)
    with pytest.raises(ExportError, match=r"missing \['tail'\], unknown \['nose'\]"):
        write_clip(target, character, bad_names)
    nan = Clip(clip.fps, clip.link_names, clip.positions * np.nan, clip.orientations)
    with pytest.raises(ExportError, match="finite"):
        write_clip(target, character, nan)
    with pytest.raises(ExportError, match="zero quaternion"):
        write_clip(target, character, Clip(clip.fps, clip.link_names, clip.positions, clip.orientations * 0))
    with pytest.raises(ExportError, match="fps"):
        write_clip(target, character, Clip(0, clip.link_names, clip.positions, clip.orientations))
    with pytest.raises(ExportError, match="reserved"):
        write_clip(target, character, clip, layer_data={"coactive": 1})
    with pytest.raises(ExportError, match="not JSON-like"):
        write_clip(target, character, clip, layer_data={"x": object()})
    with pytest.raises(ExportError, match="audio file"):
        write_clip(target, character, clip, audio_path=tmp_path / "no-song.wav")
    assert target.read_bytes() == before
    assert _listing(tmp_path) == [target.name]


def test_failure_while_writing_cleans_up(tmp_path, monkeypatch):
    character, clip = _tiny_character(), _tiny_clip()
    target = write_clip(tmp_path / "clip.usdc", character, clip)
    before = target.read_bytes()
    real_export = usd_module._export

    def disk_full(layer, tmp):
        real_export(layer, tmp)
        with open(tmp, "r+b") as f:
            f.truncate(100)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(usd_module, "_export", disk_full)
    with pytest.raises(OSError, match="No space left"):
        write_clip(target, character, _tiny_clip(frames=9))
    assert target.read_bytes() == before
    assert _listing(tmp_path) == ["clip.usdc"]
    assert Usd.Stage.Open(str(target)).GetEndTimeCode() == 3


def test_bad_destination_is_refused(tmp_path):
    character, clip = _tiny_character(), _tiny_clip()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_clip(tmp_path / "no" / "such" / "clip.usda", character, clip)
    assert _listing(tmp_path) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError):
        write_clip(tmp_path / "file" / "clip.usda", character, clip)
    with pytest.raises(ExportError, match="must end in"):
        write_clip(tmp_path / "clip.fbx", character, clip)
    (tmp_path / "dir.usda").mkdir()
    with pytest.raises(IsADirectoryError):
        write_clip(tmp_path / "dir.usda", character, clip)
    assert _listing(tmp_path) == ["dir.usda", "file"]


def test_unwritable_folder_is_refused(tmp_path):
    character, clip = _tiny_character(), _tiny_clip()
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        if not os.access(folder, os.W_OK):
            with pytest.raises(PermissionError, match="not writable"):
                write_clip(folder / "clip.usda", character, clip)
            assert _listing(folder) == []
            return
    finally:
        folder.chmod(0o700)
    # root ignores permission bits, but /proc takes no new files even from root
    if not Path("/proc/self").is_dir():
        pytest.skip("running as root without /proc: no folder is unwritable")
    with pytest.raises(OSError, match="could not write"):
        write_clip("/proc/coactive-test-clip.usda", character, clip)
    assert not [n for n in os.listdir("/proc") if "coactive-test-clip" in n]


def test_export_error_from_usd_becomes_oserror(tmp_path, monkeypatch):
    """A write USD itself refuses (here: a folder it cannot create a file in) surfaces as OSError, leaving nothing."""
    character, clip = _tiny_character(), _tiny_clip()
    monkeypatch.setattr(usd_module, "_check_destination", lambda path: None)
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    with pytest.raises(OSError, match="USD could not write"):
        write_clip(blocker / "sub" / "clip.usda", character, clip)
    assert blocker.read_text() == "not a folder"
    assert _listing(tmp_path) == ["blocker"]
