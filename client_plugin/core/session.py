"""One animator's session with a server: the connection, the chosen character and song, the
choreography being edited and the last take, as plain data any client (the Blender add-on, a
script) drives. Each method does one user action and returns what changed; the long ones take
a `tasks.Work` for progress and cancel and are meant to run on a worker thread.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from . import characters, choreography, performance, song
from .armature import Bone, to_character
from .characters import CharacterSummary
from .choreography import Choice, Choreography, Row
from .connection import CoactiveError, Connection, ServerStatus, status
from .performance import Take
from .song import SongAnalysis
from .tasks import Work


@dataclass
class Session:
    conn: Connection | None = None
    server: ServerStatus | None = None
    characters: list[CharacterSummary] = field(default_factory=list)
    character: str = ""  # what the server takes: a built-in's name or an uploaded character's id
    song_path: str = ""
    song_id: str = ""
    analysis: SongAnalysis | None = None
    chor: Choreography | None = None
    alternatives: dict[int, list[Choice]] = field(default_factory=dict)  # per eight-count, for this version
    take: Take | None = None
    user: str = ""  # whose edits teach the recommender ("" learns nothing)
    project: str = ""

    # ------------------------------------------------------------ connection and character

    def connect(self, address: str, token: str = "", ca: str = "") -> ServerStatus:
        """Connect (replacing any earlier connection), check health and version, list the characters."""
        conn = Connection(address.strip(), token.strip(), ca)
        try:
            server = status(conn)
            found = characters.list_characters(conn)
        except CoactiveError:
            conn.close()
            raise
        if self.conn is not None:
            self.conn.close()
        self.conn, self.server, self.characters = conn, server, found
        if self.character not in [c.name for c in found]:
            self.character = found[0].name if found else ""
        return server

    def need(self) -> Connection:
        if self.conn is None:
            raise CoactiveError("not connected; press Connect first", "FAILED_PRECONDITION")
        return self.conn

    def choose_character(self, name: str) -> CharacterSummary:
        known = {c.name: c for c in self.characters}
        if name not in known:
            raise CoactiveError(f"no character {name!r} on this server; pick one of {', '.join(known)}", "NOT_FOUND")
        if name != self.character:
            self.chor, self.alternatives = None, {}
        self.character = name
        return known[name]

    def send_armature(self, name: str, bones: list[Bone], total_mass: float, thickness: float
                      ) -> tuple[CharacterSummary, tuple[str, ...]]:
        """Upload the armature as a new character and choose it; the importer's refusal is raised as it is."""
        files = to_character(name, bones, total_mass, thickness)
        made = characters.upload(self.need(), files.filename, files.urdf, files.sidecar)
        self.characters = characters.list_characters(self.need())
        self.choose_character(made.name)
        return made, files.notes

    # ------------------------------------------------------------ song

    def choose_song(self, path: str, work: Work | None = None) -> str:
        """Upload the song (the server keeps one copy per content); forgets the previous song's work."""
        uploaded = song.upload(self.need(), path, work)
        if uploaded.id != self.song_id:
            self.analysis, self.chor, self.alternatives, self.take = None, None, {}, None
        self.song_path, self.song_id = str(path), uploaded.id
        return uploaded.id

    def analyse(self, work: Work | None = None) -> SongAnalysis:
        if not self.song_id:
            raise CoactiveError("no song yet; choose an audio file first", "FAILED_PRECONDITION")
        self.analysis = song.analyse(self.need(), self.song_id, work)
        return self.analysis

    # ------------------------------------------------------------ choreography

    def rows(self) -> list[Row]:
        return self.chor.rows(self.analysis) if self.chor else []

    def _set(self, chor: Choreography) -> Choreography:
        if self.chor is None or chor.version != self.chor.version or chor.id != self.chor.id:
            self.alternatives = {}
        self.chor = chor
        return chor

    def _editing(self) -> Choreography:
        if self.chor is None:
            raise CoactiveError("no choreography yet; press Recommend first", "FAILED_PRECONDITION")
        return self.chor

    def recommend(self, seed: int = 0, work: Work | None = None, order: str = "left_to_right",
                  energy: str = "calm") -> Choreography:
        """A new choreography, scored with what the server learned from this user's edits in this project, of
        `energy`'s moves and calmer ones; builds the character's move vocabulary (the bold one for lively and
        bold) first when the server has none."""
        if not self.character:
            raise CoactiveError("no character chosen; pick one first", "FAILED_PRECONDITION")
        if self.analysis is None:
            self.analyse(work)
        characters.ensure_vocabulary(self.need(), self.character, work, energy)
        if work is not None:
            work.progress("choreography", 0, 1)
        return self._set(choreography.recommend(self.need(), self.song_id, self.character, seed, work=work,
                                                user=self.user, project=self.project, order=order, energy=energy))

    def learned(self, reset: bool = False) -> choreography.Learned:
        """What the server learned from this user's edits in this project (reset: forget it)."""
        if not self.user:
            raise CoactiveError("no user set; set one in the add-on's preferences to learn from your edits",
                                "FAILED_PRECONDITION")
        return choreography.learned(self.need(), self.user, self.project, reset)

    def _edit(self, fn, *args, **kwargs) -> Choreography:
        try:
            return self._set(fn(self.need(), self._editing(), *args, **kwargs))
        except choreography.StaleVersion:
            self._set(choreography.fetch(self.need(), self._editing().id))
            raise

    def set_move(self, count: int, move: int) -> Choreography:
        return self._edit(choreography.set_move, count, move)

    def set_lock(self, count: int, locked: bool) -> Choreography:
        return self._edit(choreography.lock, count, locked)

    def rerecommend(self, work: Work | None = None) -> Choreography:
        return self._edit(choreography.rerecommend, work=work)

    def undo(self) -> Choreography:
        return self._edit(choreography.undo)

    def redo(self) -> Choreography:
        return self._edit(choreography.redo)

    def refresh(self) -> Choreography:
        return self._set(choreography.fetch(self.need(), self._editing().id))

    def ranked(self, count: int, top: int = 5) -> list[Choice]:
        """The ranked alternatives of one eight-count, fetched once per version."""
        if count not in self.alternatives:
            self.alternatives[count] = choreography.alternatives(self.need(), self._editing(), count, top)
        return self.alternatives[count]

    # ------------------------------------------------------------ performance

    def perform(self, folder: str | Path, controller: str = "", work: Work | None = None,
                fall_retries: int = performance.FALL_RETRIES) -> Take:
        """Simulate the current version; the clip goes to FOLDER/SONG-vVERSION.usda. Where the server chose
        counts anew because the character fell (`fall_retries`), it kept that dance as a new version, which
        the session fetches so that the next edit applies to it."""
        chor = self._editing()
        name = Path(self.song_path).stem or "take"
        self.take = performance.perform(self.need(), chor.id, chor.version, folder, name, controller, work,
                                        self.song_path, fall_retries)
        if self.take.version != chor.version:
            self.refresh()
        return self.take

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.conn = None
