"""A song on the server: upload in chunks, the analysis as plain data, and its timeline markers."""

from __future__ import annotations

import json
import string
from dataclasses import dataclass
from pathlib import Path

from .api import coactive_pb2 as pb
from .connection import HEAVY_DEADLINE, CoactiveError, Connection
from .tasks import Work

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")
CHUNK = 256 * 1024


@dataclass(frozen=True)
class Marker:
    """A timeline marker: its name and where it stands (seconds)."""

    name: str
    time: float


@dataclass(frozen=True)
class SongAnalysis:
    """What the client needs of an analysis: the beats, the eight-counts and their sections."""

    song_id: str
    duration: float
    tempo: float
    beats: tuple[float, ...]
    count_starts: tuple[float, ...]
    count_ends: tuple[float, ...]
    count_sections: tuple[str, ...]  # "A1", "A2", "B1", ... per eight-count
    beat_source: str


def section_names(labels: list[int]) -> list[str]:
    """Name each eight-count by its section: a letter per section label in order of first appearance, and
    its place (from 1) in the run of counts of that section; a section that comes back counts from 1 again,
    so "B1" is the first count of every chorus."""
    letters: dict[int, str] = {}
    names, run = [], 0
    for i, label in enumerate(labels):
        if label not in letters:
            k = len(letters)
            letters[label] = string.ascii_uppercase[k % 26] + ("" if k < 26 else str(k // 26))
        run = run + 1 if i and labels[i - 1] == label else 1
        names.append(f"{letters[label]}{run}")
    return names


def analysis_of(message: pb.Analysis) -> SongAnalysis:
    extra = json.loads(message.json) if message.json else {}
    counts = list(message.eight_counts)
    return SongAnalysis(message.song_id, message.duration, message.tempo, tuple(message.beats),
                        tuple(c.start for c in counts), tuple(c.end for c in counts),
                        tuple(section_names([c.segment for c in counts])), extra.get("beat_source", ""))


def markers(analysis: SongAnalysis, every_beat: bool = False) -> list[Marker]:
    """One marker per eight-count named by its section ("A1", "B2", ...), and with `every_beat` one per
    other beat, named by its place in the count ("A1.2" ... "A1.8")."""
    out = [Marker(name, start) for name, start in zip(analysis.count_sections, analysis.count_starts)]
    if every_beat:
        for name, start, end in zip(analysis.count_sections, analysis.count_starts, analysis.count_ends):
            inside = [b for b in analysis.beats if start < b < end - 1e-6]
            out += [Marker(f"{name}.{k}", b) for k, b in enumerate(inside, start=2)]
    return sorted(out, key=lambda m: m.time)


def upload(conn: Connection, path: str | Path, work: Work | None = None) -> pb.Song:
    """Send an audio file to the server in chunks; the Song it was stored as."""
    path = Path(path)
    if not path.is_file():
        raise CoactiveError(f"the song {path} does not exist; choose an audio file", "INVALID_ARGUMENT")
    if path.suffix.lower() not in AUDIO_SUFFIXES:
        raise CoactiveError(f"{path.name} is not a song Coactive reads; choose a {', '.join(AUDIO_SUFFIXES)} file",
                            "INVALID_ARGUMENT")
    size = path.stat().st_size

    def requests():
        yield pb.UploadSongRequest(header=pb.UploadHeader(filename=path.name, size=size))
        sent = 0
        with open(path, "rb") as f:
            while chunk := f.read(CHUNK):
                if work is not None:
                    work.check()
                    work.progress("upload", sent, size)
                sent += len(chunk)
                yield pb.UploadSongRequest(chunk=chunk)

    return conn.call(conn.songs.UploadSong, requests, f"uploading {path.name}", timeout=HEAVY_DEADLINE, work=work)


def analyse(conn: Connection, song_id: str, work: Work | None = None) -> SongAnalysis:
    """The server's analysis of the song (made on the first request, stored after)."""
    return analysis_of(conn.call(conn.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id=song_id),
                                 "analysing the song", timeout=HEAVY_DEADLINE, work=work))
