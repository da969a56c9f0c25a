"""Fixtures of the add-on tests: one real `coactive serve` (small babble, three moves) and a song."""

import pytest

from service.server.local_server import LocalServer

SMALL = ("--babble-episodes", "6", "--moves", "3")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = LocalServer(tmp_path_factory.mktemp("addon-server"), *SMALL)
    yield s
    s.stop()


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    import soundfile as sf

    from service.music.songgen import SongSpec, synthesize

    s = synthesize(SongSpec(bpm=120, duration=12), seed=0)
    path = tmp_path_factory.mktemp("addon-song") / "groove.wav"
    sf.write(path, s.y, s.sr)
    return path
