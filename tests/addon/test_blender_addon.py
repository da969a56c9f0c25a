"""The Blender extension built, installed into a clean real Blender (the bpy module) and used end to end.

The workflow runs in its own process (tests/addon/blender/check_workflow.py) under a hard timeout;
this test then checks what that process left with usd-core, which must not load beside Blender's
own USD: the baked keyframes against the server's clip, the exported take, and that the edits
made in Blender are what the server holds.
"""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from client_plugin.batch import Client
from client_plugin.build import build
from service.api import coactive_pb2 as pb

INNER = Path(__file__).parent / "blender" / "check_workflow.py"
TIMEOUT = 900  # seconds: a Blender that hangs on exit must not hang the suite


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    pytest.importorskip("bpy", reason="the add-on tests need bpy==4.5.* (the test extra, Python 3.11, x86_64)")
    return {b.platform: b.path for b in build(tmp_path_factory.mktemp("addon-zips"))}


def test_the_build_makes_one_valid_zip_per_platform_with_only_its_wheels(zips):
    assert set(zips) == {"linux-x64", "macos-arm64", "macos-x64", "windows-x64"}
    with zipfile.ZipFile(zips["linux-x64"]) as z:
        names = z.namelist()
        manifest = z.read("blender_manifest.toml").decode()
    wheels = [n for n in names if n.startswith("wheels/")]
    assert any("grpcio-" in w and "manylinux" in w for w in wheels) and any("protobuf-" in w for w in wheels)
    assert not any("win_amd64" in w or "macosx" in w for w in wheels)
    assert all(f"./{w}" in manifest for w in wheels)
    assert {"__init__.py", "core/api/coactive_pb2_grpc.py", "core/session.py", "blender/operators.py"} <= set(names)
    assert not any(n in names for n in ("batch.py", "build.py"))  # the service's clients stay out of Blender
    with zipfile.ZipFile(zips["windows-x64"]) as z:
        assert any("win_amd64" in n for n in z.namelist())


@pytest.mark.slow
def test_the_whole_workflow_in_real_blender(zips, server, song, tmp_path):
    out = tmp_path / "checked"
    out.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender-user"), COACTIVE_SERVER=server.address,
               COACTIVE_ADDON_ZIP=str(zips["linux-x64"]), COACTIVE_SONG=str(song), COACTIVE_CHECK_OUT=str(out))
    try:
        done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--noconftest",
                               "-o", "python_files=check_*.py", "-o", "addopts=", str(INNER)],
                              env=env, capture_output=True, text=True, timeout=TIMEOUT)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"Blender did not finish within {TIMEOUT} s (hung on exit?):\n{(e.stdout or b'')[-4000:]}")
    assert done.returncode == 0, done.stdout[-6000:] + done.stderr[-3000:]

    # the baked keyframes are the clip's transforms
    from pxr import Usd, UsdGeom

    from exporters.validate import validate

    baked = json.loads((out / "baked.json").read_text())
    stage = Usd.Stage.Open(baked["clip"])
    prims = {p.GetName(): p for p in stage.Traverse() if p.IsA(UsdGeom.Xformable)}
    for frame in baked["frames"]:
        for name, matrix in baked["baked"][str(frame)].items():
            usd = np.array(UsdGeom.Xformable(prims[name]).ComputeLocalToWorldTransform(frame)).T
            np.testing.assert_allclose(np.array(matrix), usd, atol=1e-5, err_msg=f"{name} at frame {frame}")

    # the exported take is valid USD with the animation over the song
    exported = out / "exported.usda"
    assert validate(baked["clip"]) == [] and validate(exported) == []  # the clip's song lies beside it
    take = Usd.Stage.Open(str(exported))
    assert take.GetEndTimeCode() == stage.GetEndTimeCode() and take.GetTimeCodesPerSecond() == 30
    animated = [p for p in take.Traverse() if p.IsA(UsdGeom.Xformable)
                and any(op.GetAttr().GetNumTimeSamples() > 1 for op in UsdGeom.Xformable(p).GetOrderedXformOps())]
    assert len(animated) >= 17

    # what Blender edited is what the server holds
    edited = json.loads((out / "edited.json").read_text())
    with server.channel() as channel:
        held = Client(channel).choreographies.GetChoreography(
            pb.GetChoreographyRequest(choreography_id=edited["id"]), timeout=30)
    assert list(held.moves) == edited["moves"] and held.version == edited["version"] + 1
    assert set(edited["locked"]) | {1} == set(held.locked)  # the other client's lock, made after
