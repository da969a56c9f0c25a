"""Fixtures of the service tests: a real server process (service.server.local_server), small songs,
and `code_of`, the one way these tests read the gRPC status of a failed call."""

import grpc
import pytest

# Small budgets for a server whose jobs must finish within a test.
SMALL = ("--babble-episodes", "6", "--moves", "2")


@pytest.fixture(scope="session")
def local_server():
    """The LocalServer class: local_server(home, *args) starts `coactive serve` in a subprocess."""
    from service.server.local_server import LocalServer

    return LocalServer


@pytest.fixture(scope="session")
def small_server_args():
    """Server options with tiny job budgets (6 babble episodes, 2 moves)."""
    return list(SMALL)


@pytest.fixture(scope="session")
def write_song():
    """write_song(path, bpm=120.0, seed=0) -> path: a generated 12-second song written as a WAV."""
    import soundfile as sf

    from service.music.songgen import SongSpec, synthesize

    def write(path, bpm: float = 120.0, seed: int = 0):
        s = synthesize(SongSpec(bpm=bpm, duration=12), seed=seed)
        sf.write(path, s.y, s.sr)
        return path

    return write


def _code_of(call, *args, **kwargs) -> tuple[grpc.StatusCode, str]:
    with pytest.raises(grpc.RpcError) as e:
        result = call(*args, **kwargs)
        if hasattr(result, "__next__"):  # a server stream fails on its first read
            list(result)
    return e.value.code(), e.value.details()


@pytest.fixture(scope="session")
def code_of():
    """code_of(call, *args, **kwargs) -> (grpc.StatusCode, details): calls `call`, which must fail with
    an RpcError (a stream is read to its end), and returns the error's status code and details."""
    return _code_of
