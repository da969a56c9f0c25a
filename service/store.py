"""The embedded store: a folder of artifacts under COACTIVE_HOME, every write atomic.

Artifacts that cost minutes to make (babble corpus, coactivations, move vocabulary)
live under a key made of the character file's hash, the parameters and the code's
artifact version, so changing any of them makes a fresh entry instead of reusing a
stale one.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from contextlib import contextmanager
from pathlib import Path

ARTIFACT_VERSION = 4  # 2: moves switch on a count's first beat, and the lag is measured over every move;
# 3: a move is validated for a whole eight-count (four periods), not two periods;
# 4: the vocabulary holds each move's own lag, which leads it in a dance


def home() -> Path:
    return Path(os.environ.get("COACTIVE_HOME") or Path.home() / ".coactive")


def key(*parts) -> str:
    blob = json.dumps([ARTIFACT_VERSION, *parts], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def entry(kind: str, name: str, digest: str) -> Path:
    return home() / kind / f"{name}-{digest}"


def durable_replace(tmp: Path, path: Path) -> None:
    """Flush a finished temporary file to disk, then rename it over `path`."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


@contextmanager
def atomic_path(path: Path, suffix: str | None = None):
    """Yield a temporary path beside `path`; it replaces `path` only if the block succeeds.

    The file is created as an ordinary write creates one (0666 less the umask), not
    private to its writer as mkstemp makes it, so that policies, vocabularies and reports
    are as readable as the folder they land in.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}{suffix or path.suffix}")
    os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    try:
        yield tmp
        durable_replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: Path, data) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1))


def read_json(path: Path):
    return json.loads(Path(path).read_text())
