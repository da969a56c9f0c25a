"""The embedded store: songs, analyses, versioned choreographies with their edit history, jobs."""

import pytest

from service.server.db import Store


def test_songs_are_stored_once_per_content(tmp_path):
    db = Store(tmp_path / "s")
    for _ in range(2):
        tmp = db.temp_file(".wav")
        tmp.write_bytes(b"abc")
        song = db.add_song("a.wav", tmp, 3, "sha")
    assert db.song(song["id"])["filename"] == "a.wav"
    assert open(song["path"], "rb").read() == b"abc"
    assert db.song("nope") is None
    db.save_analysis(song["id"], {"tempo": 120})
    assert Store(tmp_path / "s").analysis(song["id"]) == {"tempo": 120}


def test_an_edit_that_raises_changes_nothing_and_accepted_edits_are_kept(tmp_path):
    db = Store(tmp_path / "s")
    tmp = db.temp_file()
    tmp.write_bytes(b"x")
    song = db.add_song("a.wav", tmp, 1, "h")
    chor = db.add_choreography(song["id"], "salamander", {}, {"version": 1, "moves": [0]})
    db.edit(chor["id"], "set", {"m": 1}, lambda s: {**s, "version": 2, "moves": [1]})
    with pytest.raises(ValueError):
        db.edit(chor["id"], "set", {}, lambda s: (_ for _ in ()).throw(ValueError("stale")))
    again = Store(tmp_path / "s")
    assert again.choreography(chor["id"])["session"] == {"version": 2, "moves": [1]}
    assert [e["op"] for e in again.edits(chor["id"])] == ["recommend", "set"]
    assert again.edit("nope", "set", {}, lambda s: s) is None


def test_jobs_left_running_are_marked_interrupted_on_start(tmp_path):
    db = Store(tmp_path / "s")
    a, b = db.add_job("vocabulary", "salamander"), db.add_job("vocabulary", "salamander")
    db.update_job(a["id"], state="running", stage="babble", done=2, total=8)
    db.update_job(b["id"], state="succeeded")
    assert Store(tmp_path / "s").interrupt_running_jobs() == 1
    assert [j["state"] for j in db.jobs()] == ["interrupted", "succeeded"]


def test_sync_is_normal_or_full(tmp_path):
    assert Store(tmp_path / "a", sync="FULL")._db.execute("PRAGMA synchronous").fetchone()[0] == 2
    with pytest.raises(ValueError, match="NORMAL or FULL"):
        Store(tmp_path / "b", sync="OFF")


def test_atomic_writes_get_the_mode_an_ordinary_write_gets(tmp_path):
    """A policy, vocabulary or report written through the store is as readable as a plain `open(path, "w")`
    makes it (0666 less the umask), not private to its writer as mkstemp leaves it; nothing else is left."""
    import os

    from service.store import atomic_path, write_json

    old = os.umask(0o022)
    try:
        write_json(tmp_path / "report.json", {"moves": 3})
        with atomic_path(tmp_path / "policy.pt") as tmp:
            tmp.write_bytes(b"weights")
    finally:
        os.umask(old)
    assert sorted(os.listdir(tmp_path)) == ["policy.pt", "report.json"]
    for name in ("report.json", "policy.pt"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name
