"""Small songs and the server options of the service tests; the server itself is service.server.local_server's."""

from pathlib import Path

import soundfile as sf

from service.server.local_server import LocalServer as Server  # noqa: F401  (the tests' name for it)
from service.music.songgen import SongSpec, synthesize

SMALL = ["--babble-episodes", "6", "--moves", "2"]


def write_song(path: Path, bpm: float = 120.0, seed: int = 0) -> Path:
    s = synthesize(SongSpec(bpm=bpm, duration=12), seed=seed)
    sf.write(path, s.y, s.sr)
    return path
