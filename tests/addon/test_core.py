"""The add-on's client core without Blender: plain pytest against a real `coactive serve` on loopback."""

import math
import sys
import time

import pytest

from client_plugin.core import armature
from client_plugin.core.connection import (
    CoactiveError,
    Connection,
    StaleVersion,
    status,
)
from client_plugin.core.local_server import LocalServer
from client_plugin.core.performance import FALL_RETRIES
from client_plugin.core.session import Session
from client_plugin.core.song import section_names
from client_plugin.core.tasks import CANCELLED, Tasks
from service.body import character, importer
from service.dance.steadying import RETRIES


def test_sections_are_named_by_letter_and_place_in_their_run():
    assert section_names([3, 3, 1, 1, 1, 3, 7]) == ["A1", "A2", "B1", "B2", "B3", "A1", "C1"]


def _import(tmp_path, files):
    (tmp_path / files.filename).write_bytes(files.urdf)
    (tmp_path / files.filename.replace(".urdf", ".coactive.json")).write_bytes(files.sidecar)
    made = importer.import_file(tmp_path / files.filename)
    return character.parse(made.data, made.source_hash)


def test_an_armature_becomes_a_character_the_importer_takes(tmp_path):
    # a leg bone pointing down, its local y along -z: its local x limit is the world-x (roll) limit,
    # its local y (twist) limit the world-z (yaw) limit with the sign turned
    down = ((1, 0, 0), (0, 0, -1), (0, 1, 0))
    bones = [armature.Bone("body", None, (0, 0, 0.2), (0.4, 0, 0.2)),
             armature.Bone("leg.L", "body", (0.1, 0.05, 0.2), (0.1, 0.05, 0.0), down, {"x": (-0.2, 0.5), "y": (-0.1, 0.3)}),
             armature.Bone("leg.L.001", "leg.L", (0.1, 0.05, 0.0), (0.2, 0.05, 0.0))]
    files = armature.to_character("my rig!", bones, total_mass=3.0, thickness=0.1)
    assert files.filename == "my_rig.urdf"
    ch = _import(tmp_path, files)
    assert [link.name for link in ch.links] == ["body", "leg_L", "leg_L_001"] and ch.dof_count == 6
    assert sum(link.mass for link in ch.links) == pytest.approx(3.0, rel=1e-5)
    leg = {j.name: j for j in ch.joints}["leg_L_joint"]
    assert leg.lower == (-0.2, -0.3, -math.pi / 4) and leg.upper == (0.5, 0.1, math.pi / 4)  # roll, yaw, pitch
    assert leg.origin == pytest.approx((0.1, 0.05, 0.0)) and leg.max_torque > 0
    assert any("no rotation limits" in n for n in files.notes)


def test_an_armature_that_is_not_one_tree_is_refused_by_name():
    bones = [armature.Bone("a", None, (0, 0, 0), (1, 0, 0)), armature.Bone("b", None, (0, 0, 0), (0, 1, 0))]
    with pytest.raises(CoactiveError, match=r"2 root bones \(a, b\).*parent them"):
        armature.to_character("x", bones)


def test_an_unreachable_server_is_a_clear_error():
    conn = Connection("127.0.0.1:1", retries=0)
    with pytest.raises(CoactiveError, match="not reachable") as e:
        status(conn)
    assert e.value.code == "UNAVAILABLE"


def test_a_local_server_starts_on_a_free_port_checks_the_token_and_stops(tmp_path):
    local = LocalServer(f"{sys.executable} -m service.cli", tmp_path / "home", "--token", "s3cret")
    try:
        address = local.start()
        with pytest.raises(CoactiveError, match="token") as e:
            status(Connection(address))
        assert e.value.code == "UNAUTHENTICATED"
        assert status(Connection(address, token="s3cret")).health == "SERVING"
    finally:
        local.stop()
    assert not local.running


def test_a_session_recommends_edits_and_refuses_to_overwrite_a_newer_version(server, song):
    s = Session()
    s.connect(server.address)
    s.choose_character("salamander")
    s.choose_song(str(song))
    analysis = s.analyse()
    tasks = Tasks()
    task = tasks.start("recommend", "recommending", lambda work: s.recommend(0, work))
    seen = set()
    while task.state == "running":
        seen.add(task.work.stage)
        time.sleep(0.05)
    assert task.state == "done", task.error
    assert {"babble", "moves"} & seen  # the vocabulary job's progress came through
    rows = s.rows()
    assert len(rows) == len(analysis.count_starts) and [r.section for r in rows] == list(analysis.count_sections)
    other = Session()
    other.connect(server.address)
    other.chor = s.chor
    other.set_lock(0, True)
    with pytest.raises(StaleVersion, match="edited elsewhere"):
        s.set_lock(1, True)
    assert s.chor.version == other.chor.version and s.rows()[0].locked  # refreshed, not overwritten
    s.undo()
    assert not s.rows()[0].locked and s.chor.can_redo
    other.close()
    s.close()


def test_a_performance_reports_progress_and_cancelling_it_writes_nothing(server, song, tmp_path):
    s = Session()
    s.connect(server.address)
    s.choose_character("salamander")
    s.choose_song(str(song))
    s.recommend(seed=5)
    tasks = Tasks()
    task = tasks.start("performance", "performing", lambda work: s.perform(tmp_path / "cancelled", "", work))
    while task.state == "running" and task.work.done <= 0:
        time.sleep(0.01)
    task.cancel()
    assert task.join(60) and task.state == CANCELLED, (task.state, task.error)
    assert not list((tmp_path / "cancelled").glob("*.usda"))
    done = tasks.start("performance", "performing", lambda work: s.perform(tmp_path / "takes", "", work))
    assert done.join(300) and done.state == "done", done.error
    take = done.result
    assert take.clip.is_file() and take.fps == 30 and take.frames >= 300
    assert done.work.stage == "performance" and done.work.done == pytest.approx(done.work.total, abs=1.0)
    assert (take.clip.parent / song.name).is_file()  # the clip's sound resolves
    s.close()


def test_the_add_on_asks_for_as_many_fall_retries_as_coactive_dance():
    """The add-on travels without the service, so its default is its own constant: it must not drift."""
    assert FALL_RETRIES == RETRIES
