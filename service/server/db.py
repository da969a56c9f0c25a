"""The service's embedded store: SQLite for metadata, a folder of artifact files beside it.

Both live in COACTIVE_HOME/service. Every write is one transaction, so a committed row
survives a `kill -9` of the server; a row never points at half a file; two edits of the
same version cannot both be accepted. Why these hold: docs/design/server.md.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import threading
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from service import store
from service.server.names import is_id

SCHEMA = """
CREATE TABLE IF NOT EXISTS songs (
    id TEXT PRIMARY KEY, filename TEXT NOT NULL, size INTEGER NOT NULL, sha256 TEXT NOT NULL,
    path TEXT NOT NULL, created REAL NOT NULL);
CREATE INDEX IF NOT EXISTS songs_sha ON songs (sha256);
CREATE TABLE IF NOT EXISTS analyses (
    song_id TEXT PRIMARY KEY REFERENCES songs (id), path TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS choreographies (
    id TEXT PRIMARY KEY, song_id TEXT NOT NULL REFERENCES songs (id), character TEXT NOT NULL,
    options TEXT NOT NULL, session TEXT NOT NULL, version INTEGER NOT NULL,
    created REAL NOT NULL, updated REAL NOT NULL);
CREATE TABLE IF NOT EXISTS edits (
    choreography_id TEXT NOT NULL REFERENCES choreographies (id), version INTEGER NOT NULL,
    op TEXT NOT NULL, args TEXT NOT NULL, created REAL NOT NULL,
    PRIMARY KEY (choreography_id, version));
CREATE TABLE IF NOT EXISTS preferences (
    user TEXT NOT NULL, project TEXT NOT NULL, character TEXT NOT NULL, choreography_id TEXT NOT NULL,
    version INTEGER NOT NULL, data TEXT NOT NULL, created REAL NOT NULL);
CREATE INDEX IF NOT EXISTS preferences_user ON preferences (user, project);
CREATE TABLE IF NOT EXISTS characters (
    id TEXT PRIMARY KEY, name TEXT NOT NULL UNIQUE, filename TEXT NOT NULL, sha256 TEXT NOT NULL,
    path TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, character TEXT NOT NULL, state TEXT NOT NULL,
    stage TEXT NOT NULL DEFAULT '', done REAL NOT NULL DEFAULT 0, total REAL NOT NULL DEFAULT 0,
    message TEXT NOT NULL DEFAULT '', created REAL NOT NULL, updated REAL NOT NULL);
"""

class NameTaken(ValueError):
    """An upload whose name another stored upload already has."""


class QuotaExceeded(RuntimeError):
    """An upload that would take the store past its size limit."""


class InUse(RuntimeError):
    """A delete of something that a job or another stored row still uses."""


def folder_bytes(folder: Path) -> int:
    """Bytes of the files in `folder` (0 when it is gone)."""
    return sum(f.stat().st_size for f in folder.iterdir() if f.is_file()) if folder.is_dir() else 0


def new_id() -> str:
    return uuid.uuid4().hex[:16]


class Store:
    """One SQLite connection shared by the request threads behind a lock, and the artifact folder."""

    def __init__(self, root: Path | None = None, sync: str = "NORMAL"):
        self.root = Path(root or store.home() / "service")
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.root / "coactive.db", isolation_level=None, check_same_thread=False)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        if sync not in ("NORMAL", "FULL"):
            raise ValueError(f"sync must be NORMAL or FULL, got {sync!r}")
        self._db.execute(f"PRAGMA synchronous={sync}")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.execute("PRAGMA busy_timeout=5000")
        with self.transaction() as db:
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)

    @contextmanager
    def transaction(self):
        """BEGIN IMMEDIATE ... COMMIT, rolled back if the block raises."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _one(self, sql: str, *args) -> dict | None:
        with self._lock:
            row = self._db.execute(sql, args).fetchone()
        return dict(row) if row else None

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # ------------------------------------------------------------ artifacts

    def artifact(self, *parts: str) -> Path:
        return self.root.joinpath("artifacts", *parts)

    def temp_file(self, suffix: str = "") -> Path:
        """A fresh path in the artifact folder's tmp/ (same file system, so a rename is atomic)."""
        folder = self.artifact("tmp")
        folder.mkdir(parents=True, exist_ok=True)
        return folder / f"{new_id()}{suffix}"

    @contextmanager
    def staging(self) -> Iterator[Path]:
        """A fresh empty folder in tmp/ to build files in; whatever is left of it is removed on leaving."""
        folder = self.temp_file()
        folder.mkdir()
        try:
            yield folder
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    @staticmethod
    def link(source: str | Path, target: Path) -> Path:
        """`target` as a hard link to `source`, or a copy of it where the file system refuses links."""
        try:
            os.link(source, target)
        except OSError:
            shutil.copyfile(source, target)
        return target

    @staticmethod
    def publish(staged: Path, target: Path) -> bool:
        """Rename a staged folder to `target`; False when another one got there first (it stays)."""
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(staged, target)
        except OSError:
            return False
        return True

    @staticmethod
    def install(source: str | Path, target: Path) -> None:
        """Copy a file to `target`: a reader sees the old file or the whole new one, never half of it."""
        with store.atomic_path(target) as tmp:
            shutil.copyfile(source, tmp)

    # ------------------------------------------------------------ songs and analyses

    def stored_bytes(self) -> int:
        """Bytes of the songs and uploaded character files the store holds: what its quota counts."""
        with self._lock:
            songs = self._db.execute("SELECT COALESCE(SUM(size), 0) FROM songs").fetchone()[0]
            folders = [Path(r[0]).parent for r in self._db.execute("SELECT path FROM characters").fetchall()]
        return int(songs) + sum(folder_bytes(f) for f in folders)

    def check_quota(self, more: int, quota: int, what: str) -> None:
        """QuotaExceeded when storing `more` bytes would take the store past `quota` bytes."""
        used = self.stored_bytes()
        if used + more > quota:
            raise QuotaExceeded(f"{what} needs {more} bytes and the store holds {used} of its {quota}; delete songs "
                                "or characters you no longer need (Songs.DeleteSong, Characters.DeleteCharacter)")

    def add_song(self, filename: str, received: Path, size: int, sha256: str, quota: int | None = None) -> dict:
        """Move the fully received file into place and record it; the same bytes give the same song.

        The quota is checked in the transaction that records the song, so two uploads that
        each fit alone cannot both be stored past it; the file is renamed into place in the
        same transaction, so a refused song leaves no file and a stored one no half of one.
        """
        with open(received, "rb+") as f:
            os.fsync(f.fileno())
        with self.transaction() as db:
            same = db.execute("SELECT * FROM songs WHERE sha256 = ? AND size = ?", (sha256, size)).fetchone()
            if same:
                received.unlink(missing_ok=True)
                return dict(same)
            if quota is not None:
                self.check_quota(size, quota, filename)
            song_id = new_id()
            path = self.artifact("songs", song_id + Path(filename).suffix.lower())
            path.parent.mkdir(parents=True, exist_ok=True)
            row = {"id": song_id, "filename": filename, "size": size, "sha256": sha256, "path": str(path),
                   "created": time.time()}
            db.execute("INSERT INTO songs VALUES (:id, :filename, :size, :sha256, :path, :created)", row)
            os.replace(received, path)  # last: should it fail, the INSERT is rolled back
        return row

    def delete_song(self, song_id: str) -> int | None:
        """Remove a song's rows (the song, its analysis), then its files: the bytes freed, or None for no such id.

        InUse, and nothing removed, while a choreography uses the song.
        """
        with self.transaction() as db:
            row = db.execute("SELECT * FROM songs WHERE id = ?", (song_id,)).fetchone()
            if row is None:
                return None
            used = db.execute("SELECT COUNT(*) FROM choreographies WHERE song_id = ?", (song_id,)).fetchone()[0]
            if used:
                raise InUse(f"{used} choreographies use song {song_id}; delete them first "
                            "(Choreographies.DeleteChoreography)")
            analysis = db.execute("SELECT path FROM analyses WHERE song_id = ?", (song_id,)).fetchone()
            db.execute("DELETE FROM analyses WHERE song_id = ?", (song_id,))
            db.execute("DELETE FROM songs WHERE id = ?", (song_id,))
        for path in (row["path"], analysis["path"] if analysis else None):
            if path:
                Path(path).unlink(missing_ok=True)
        return int(row["size"])

    def delete_choreography(self, chor_id: str) -> int | None:
        """Remove a choreography and its edits, then its adjusted analyses and performances: the bytes
        freed, or None when there is no such id."""
        with self.transaction() as db:
            if db.execute("SELECT 1 FROM choreographies WHERE id = ?", (chor_id,)).fetchone() is None:
                return None
            db.execute("DELETE FROM edits WHERE choreography_id = ?", (chor_id,))
            db.execute("DELETE FROM choreographies WHERE id = ?", (chor_id,))
        freed = 0
        for path in self.artifact("analyses").glob(f"{chor_id}-v*.json"):
            freed += path.stat().st_size
            path.unlink(missing_ok=True)
        for folder in self.artifact("performances").glob(f"{chor_id}-v*"):
            freed += folder_bytes(folder)
            shutil.rmtree(folder, ignore_errors=True)
        return freed

    def song(self, song_id: str) -> dict | None:
        return self._one("SELECT * FROM songs WHERE id = ?", song_id)

    def save_analysis(self, song_id: str, analysis: dict) -> None:
        """Store a song's analysis; nothing when the song was deleted while it was analysed."""
        path = self.artifact("analyses", f"{song_id}.json")
        store.write_json(path, analysis)
        with self.transaction() as db:
            if db.execute("SELECT 1 FROM songs WHERE id = ?", (song_id,)).fetchone() is None:
                path.unlink(missing_ok=True)
                return
            db.execute("INSERT OR REPLACE INTO analyses VALUES (?, ?, ?)", (song_id, str(path), time.time()))

    def analysis_path(self, song_id: str) -> str | None:
        row = self._one("SELECT path FROM analyses WHERE song_id = ?", song_id)
        return row["path"] if row else None

    def analysis(self, song_id: str) -> dict | None:
        row = self._one("SELECT path FROM analyses WHERE song_id = ?", song_id)
        return store.read_json(row["path"]) if row else None

    # ------------------------------------------------------------ uploaded characters

    def add_character(self, name: str, filename: str, received: Path, sha256: str, quota: int | None = None) -> dict:
        """Move a checked character's folder (the file, maybe its sidecar) into place and record it.

        The same name with the same bytes gives the stored character; with other bytes, a NameTaken.
        Beyond `quota` bytes in the store, a QuotaExceeded and nothing stored.
        """
        for f in received.iterdir():
            with open(f, "rb+") as out:
                os.fsync(out.fileno())
        with self.transaction() as db:
            same = db.execute("SELECT * FROM characters WHERE name = ?", (name,)).fetchone()
            if same:
                if same["sha256"] != sha256:
                    raise NameTaken(f"a character named {name!r} is already uploaded (id {same['id']}) from other "
                                    "bytes; give yours another name (URDF robot name, MJCF model, or the JSON's name)")
                shutil.rmtree(received, ignore_errors=True)
                return dict(same)
            if quota is not None:
                self.check_quota(folder_bytes(received), quota, filename)
            char_id = new_id()
            folder = self.artifact("characters", char_id)
            folder.parent.mkdir(parents=True, exist_ok=True)
            row = {"id": char_id, "name": name, "filename": filename, "sha256": sha256,
                   "path": str(folder / filename), "created": time.time()}
            db.execute("INSERT INTO characters VALUES (:id, :name, :filename, :sha256, :path, :created)", row)
            os.replace(received, folder)  # last: should it fail, the INSERT is rolled back
        return row

    def character(self, ref: str) -> dict | None:
        """The uploaded character of this id, or of this name: ids and names are apart (names.is_id)."""
        column = "id" if is_id(ref) else "name"
        return self._one(f"SELECT * FROM characters WHERE {column} = ?", ref)

    def delete_character(self, char_id: str) -> int | None:
        """Remove an uploaded character's row, then its folder: the bytes freed, or None when there is no such id.

        InUse, and nothing removed, while a job of it is queued or running or a choreography
        names it. The row goes first, in one transaction: a `kill -9` after it leaves at most
        a folder no row names, never a row without its files.
        """
        with self.transaction() as db:
            row = db.execute("SELECT * FROM characters WHERE id = ?", (char_id,)).fetchone()
            if row is None:
                return None
            jobs = [r[0] for r in db.execute("SELECT id FROM jobs WHERE character = ? AND state IN ('queued', "
                                             "'running')", (row["name"],)).fetchall()]
            if jobs:
                raise InUse(f"{row['name']} has a job queued or running ({', '.join(jobs)}); wait for it to end or "
                            "cancel it (Jobs.CancelJob), then delete the character")
            used = db.execute("SELECT COUNT(*) FROM choreographies WHERE character = ?", (row["name"],)).fetchone()[0]
            if used:
                raise InUse(f"{used} choreographies dance {row['name']}; delete them first "
                            "(Choreographies.DeleteChoreography)")
            db.execute("DELETE FROM characters WHERE id = ?", (char_id,))
        folder = Path(row["path"]).parent
        freed = folder_bytes(folder)
        shutil.rmtree(folder, ignore_errors=True)
        return freed

    def characters(self) -> list[dict]:
        with self._lock:
            return [dict(r) for r in self._db.execute("SELECT * FROM characters ORDER BY name").fetchall()]

    # ------------------------------------------------------------ choreographies

    def add_choreography(self, song_id: str, character: str, options: dict, session: dict) -> dict:
        now = time.time()
        row = {"id": new_id(), "song_id": song_id, "character": character, "options": json.dumps(options),
               "session": json.dumps(session), "version": session["version"], "created": now, "updated": now}
        with self.transaction() as db:
            db.execute("INSERT INTO choreographies VALUES (:id, :song_id, :character, :options, :session, :version, "
                       ":created, :updated)", row)
            db.execute("INSERT INTO edits VALUES (?, ?, 'recommend', '{}', ?)", (row["id"], session["version"], now))
        return self._decode(row)

    @staticmethod
    def _decode(row: dict) -> dict:
        out = {**row, "options": json.loads(row["options"])}
        if "session" in row:
            out["session"] = json.loads(row["session"])
        return out

    def choreography(self, chor_id: str, session: bool = True) -> dict | None:
        """The row with options and session decoded; session=False leaves the session out (cheaper)."""
        columns = "*" if session else "id, song_id, character, options, version, created, updated"
        row = self._one(f"SELECT {columns} FROM choreographies WHERE id = ?", chor_id)
        return self._decode(row) if row else None

    def edit(self, chor_id: str, op: str, args: dict, change: Callable[[dict], dict]) -> dict | None:
        """Apply `change` (session dict -> new session dict, raising to refuse) in one transaction.

        Returns the updated choreography, or None when there is no such choreography.
        """
        with self.transaction() as db:
            row = db.execute("SELECT * FROM choreographies WHERE id = ?", (chor_id,)).fetchone()
            if row is None:
                return None
            new = change(json.loads(row["session"]))
            now = time.time()
            db.execute("UPDATE choreographies SET session = ?, version = ?, updated = ? WHERE id = ?",
                       (json.dumps(new), new["version"], now, chor_id))
            db.execute("INSERT INTO edits VALUES (?, ?, ?, ?, ?)", (chor_id, new["version"], op, json.dumps(args), now))
        return {**dict(row), "options": json.loads(row["options"]), "session": new, "version": new["version"],
                "updated": now}

    def commit_edit(self, chor_id: str, op: str, args: dict, version: int, session: dict,
                    preferences: tuple[str, str, str, list[dict]] | None = None) -> bool:
        """Store `session` as the edit of `version`, only if the choreography is still at `version`.

        One UPDATE guarded by the version and the edit's row, in one transaction: of two
        edits of the same version exactly one is committed; the other gets False. The
        preferences the edit expresses, (user, project, character, [preference dicts]), are
        stored in the same transaction, so a refused edit teaches nothing.
        """
        now = time.time()
        with self.transaction() as db:
            cur = db.execute("UPDATE choreographies SET session = ?, version = ?, updated = ? WHERE id = ? AND version = ?",
                             (json.dumps(session), session["version"], now, chor_id, version))
            if cur.rowcount == 0:
                return False
            db.execute("INSERT INTO edits VALUES (?, ?, ?, ?, ?)", (chor_id, session["version"], op, json.dumps(args), now))
            if preferences is not None:
                user, project, character, rows = preferences
                db.executemany("INSERT INTO preferences VALUES (?, ?, ?, ?, ?, ?, ?)",
                               [(user, project, character, chor_id, session["version"], json.dumps(r), now)
                                for r in rows])
        return True

    def preferences(self, user: str, project: str | None = None) -> list[tuple[str, dict]]:
        """(character, preference dict) learned from `user`'s edits, in `project` or in all when None, oldest first."""
        sql, args = "SELECT character, data FROM preferences WHERE user = ?", [user]
        if project is not None:
            sql, args = sql + " AND project = ?", args + [project]
        with self._lock:
            rows = self._db.execute(sql + " ORDER BY rowid", args).fetchall()
        return [(r["character"], json.loads(r["data"])) for r in rows]

    def reset_preferences(self, user: str, project: str | None = None) -> int:
        """Forget `user`'s preferences (in `project`, or all when None); how many were dropped."""
        sql, args = "DELETE FROM preferences WHERE user = ?", [user]
        if project is not None:
            sql, args = sql + " AND project = ?", args + [project]
        with self.transaction() as db:
            return db.execute(sql, args).rowcount

    def commit_grid(self, chor_id: str, version: int, session: dict, analysis_path: str) -> bool:
        """Store a choreography rebuilt on a new beat grid (its own analysis file), only if still at `version`."""
        now = time.time()
        with self.transaction() as db:
            row = db.execute("SELECT options FROM choreographies WHERE id = ? AND version = ?",
                             (chor_id, version)).fetchone()
            if row is None:
                return False
            options = {**json.loads(row["options"]), "analysis": analysis_path}
            db.execute("UPDATE choreographies SET session = ?, version = ?, options = ?, updated = ? WHERE id = ?",
                       (json.dumps(session), session["version"], json.dumps(options), now, chor_id))
            db.execute("INSERT INTO edits VALUES (?, ?, ?, ?, ?)",
                       (chor_id, session["version"], "adjust_beats", json.dumps({"analysis": analysis_path}), now))
        return True

    def edits(self, chor_id: str) -> list[dict]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM edits WHERE choreography_id = ? ORDER BY version", (chor_id,)).fetchall()
        return [dict(r) for r in rows]

    # ------------------------------------------------------------ jobs

    def add_job(self, kind: str, character: str) -> dict:
        now = time.time()
        row = {"id": new_id(), "kind": kind, "character": character, "state": "queued", "stage": "", "done": 0.0,
               "total": 0.0, "message": "", "created": now, "updated": now}
        with self.transaction() as db:
            db.execute("INSERT INTO jobs VALUES (:id, :kind, :character, :state, :stage, :done, :total, :message, "
                       ":created, :updated)", row)
        return row

    def update_job(self, job_id: str, **fields) -> None:
        fields["updated"] = time.time()
        names = ", ".join(f"{k} = :{k}" for k in fields)
        with self.transaction() as db:
            db.execute(f"UPDATE jobs SET {names} WHERE id = :id", {**fields, "id": job_id})

    def job_folder(self, job_id: str) -> Path:
        """The job's checkpoint folder, artifacts/jobs/JOB_ID/."""
        return self.artifact("jobs", job_id)

    def job_record(self, job_id: str) -> dict:
        """The job's parameters and result, kept in artifacts/jobs/JOB_ID.json ({} before any)."""
        path = self.artifact("jobs", f"{job_id}.json")
        return store.read_json(path) if path.exists() else {}

    def save_job_record(self, job_id: str, record: dict) -> None:
        store.write_json(self.artifact("jobs", f"{job_id}.json"), record)

    def job(self, job_id: str) -> dict | None:
        return self._one("SELECT * FROM jobs WHERE id = ?", job_id)

    def jobs(self) -> list[dict]:
        with self._lock:
            return [dict(r) for r in self._db.execute("SELECT * FROM jobs ORDER BY created").fetchall()]

    def interrupt_running_jobs(self) -> int:
        """On start: jobs left queued or running by a server that stopped are marked interrupted."""
        with self.transaction() as db:
            cur = db.execute("UPDATE jobs SET state = 'interrupted', message = 'the server stopped while the job ran; "
                             "resume it from its last checkpoint with Jobs.ResumeJob', updated = ? "
                             "WHERE state IN ('queued', 'running')", (time.time(),))
            return cur.rowcount

    def clear_temp(self) -> None:
        shutil.rmtree(self.artifact("tmp"), ignore_errors=True)
