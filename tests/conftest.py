"""Fixtures every test folder shares. Folder-specific ones live in that folder's conftest.py."""

import fcntl
import os
import time
import warnings
from pathlib import Path

import pytest

# numba's cache for this checkout's test runs (and the servers and CLIs they start), not librosa's
# __pycache__ in site-packages: a cache written there by two processes at once stays corrupt and
# segfaults every later run in librosa.beat (seen on this venv). Set before anything imports numba.
NUMBA_CACHE = Path(os.environ.setdefault("NUMBA_CACHE_DIR",
                                         str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "numba")))


def pytest_configure(config):
    """Under pytest-xdist, compile librosa's numba functions once, here in the controller, before the
    workers start. On a cold numba cache two workers otherwise compile and write the same cache
    entries at once, and one segfaulted in librosa.beat's gufuncs. The header says how long it took.
    A file lock keeps two such runs in the same checkout from warming at once."""
    if getattr(config.option, "numprocesses", None) and "PYTEST_XDIST_WORKER" not in os.environ:
        start = time.monotonic()
        NUMBA_CACHE.mkdir(parents=True, exist_ok=True)
        try:
            with open(NUMBA_CACHE / ".warming.lock", "w") as lock, warnings.catch_warnings():
                fcntl.flock(lock, fcntl.LOCK_EX)
                warnings.simplefilter("ignore")
                _warm_librosa_numba()
        except Exception as e:  # a broken librosa shows up in the tests themselves
            warnings.warn(f"could not warm librosa's numba cache: {e!r}")
        config._numba_warm_s = time.monotonic() - start


def pytest_report_header(config):
    if hasattr(config, "_numba_warm_s"):
        return (f"librosa's numba cache ({NUMBA_CACHE}) warmed in {config._numba_warm_s:.1f} s "
                "before the workers started")


def _warm_librosa_numba():
    """Every numba function of librosa the service reaches (23 cache entries): beats, onsets, peak
    picking, the CQT, Viterbi, shear, in float32 and float64. Importing a librosa submodule compiles
    its gufuncs; the jitted functions compile on their first call with each dtype."""
    import librosa
    import numpy as np

    sr = 22050
    t = np.arange(sr * 4) / sr
    y = (np.sin(2 * np.pi * 220 * t) * (np.mod(t, 0.5) < 0.05)).astype(np.float32)
    envelope = librosa.onset.onset_strength(y=y, sr=sr)
    librosa.beat.beat_track(onset_envelope=envelope, sr=sr)
    librosa.beat.beat_track(y=y.astype(np.float64), sr=sr)
    librosa.onset.onset_detect(onset_envelope=envelope, sr=sr)
    librosa.feature.chroma_cqt(y=y, sr=sr)
    for dtype in (np.float64, np.float32):
        librosa.sequence.viterbi(np.full((2, 10), 0.5, dtype=dtype),
                                 librosa.sequence.transition_uniform(2).astype(dtype))
    for dtype in (np.float64, np.float32, bool):
        librosa.util.shear(np.eye(8, dtype=dtype), factor=1)


@pytest.fixture(autouse=True)
def coactive_home(tmp_path_factory, monkeypatch):
    """Every test gets its own artifact store, so none reads another's cache."""
    home = tmp_path_factory.mktemp("coactive-home")
    monkeypatch.setenv("COACTIVE_HOME", str(home))
    return home


@pytest.fixture(scope="session")
def repo_root(pytestconfig) -> Path:
    """The checkout's root (where pyproject.toml is), wherever the test file sits."""
    return Path(pytestconfig.rootpath)


@pytest.fixture(scope="session")
def salamander():
    from service.body.character import load

    return load("salamander")


@pytest.fixture(scope="session")
def salamander_moves(salamander):
    """A few valid moves found by random exploration (seeded), shared by the tests that need them."""
    from service.motion.moves import ExplorationConfig, random_exploration

    found = random_exploration(salamander, ExplorationConfig(count=4, seed=3))
    assert len(found.moves) == 4
    return found


@pytest.fixture(scope="session")
def random_vocabulary():
    """random_vocabulary(q, d=12, seed=0): q synthetic MoveFeatures for tests of the choreographer, the
    move graph and editing (no simulation)."""
    import numpy as np

    from service.motion.move_graph import MoveFeatures

    def make(q, d=12, seed=0):
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(q):
            profile = rng.uniform(0.5, 3.0) * (1 + np.sin(np.linspace(0, 2 * np.pi, 32) * rng.integers(1, 4)
                                                          + rng.uniform(0, 6)))
            out.append(MoveFeatures(profile, profile.mean(), rng.uniform(0.05, 0.3), rng.uniform(0, 0.01),
                                    str(rng.choice(["forward", "backward", "still"])), rng.random(d) < 0.4))
        return out

    return make


# -- a user's URDF character (texts in tests/support.py, which says why they are a module) --------


@pytest.fixture(scope="session")
def quadruped_urdf() -> str:
    from tests.support import QUADRUPED

    return QUADRUPED


@pytest.fixture(scope="session")
def quadruped_sidecar() -> dict:
    from tests.support import SIDECAR

    return SIDECAR


@pytest.fixture(scope="session")
def hostile_urdfs() -> dict:
    """Case name -> (file text, regex of the importer's message)."""
    from tests.support import HOSTILE

    return HOSTILE
