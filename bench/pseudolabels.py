"""Produced recordings with beats from two unlike trackers where they agree: training material only.

No package ships annotated recordings, and the Frets on Fire songs, the only recordings with
beats, are all held out. Debian's game soundtracks are produced recordings of many styles
(orchestral, rock, electronic, chiptune) without annotations. An excerpt of one becomes a
training song when the learned tracker (`service.music.beats.track_learned`, at the level it
decodes) and the rule-based one (`track_rules`), which share nothing but the audio, find the
same beats: F-measure at least `AGREE` (70 ms window). Its labels are the learned tracker's
beats and downbeats. Where the two disagree, the excerpt is left out rather than guessed.

The labels are written to `LABELS` (committed, a few hundred KB) with the teacher model's hash,
so that retraining reads the same labels whatever the model is by then; the audio comes from
the packages again (`apt-get download`, `dpkg-deb -x`, never installed). Nothing here is
evaluated on: every reported figure comes from bench/realmusic.py's held-out split.

    python -m bench.pseudolabels            # label the packages, write LABELS
    songs = pseudo_corpus()                 # -> list[realmusic.Song], audio rebuilt on first use
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import librosa
import mir_eval
import numpy as np
import soundfile as sf

from bench.realmusic import ACCEPTANCE, DATA, SECONDS, SOURCES, SR, Song, extract_package, loud_span
from service.music import beat_model
from service.music import beats as tracker

PACKAGES = ("asc-music", "drascula-music", "hyperrogue-music", "singularity-music", "colobot-common-sounds",
            "lincity-ng-data", "wesnoth-1.16-music", "supertux-data")
LABELS = Path(__file__).with_name("pseudolabels.json")
AGREE = 0.9  # F-measure between the two trackers' beats for an excerpt to be kept
PER_PACKAGE = 30  # excerpts at most, so that no soundtrack outweighs the others
MIN_TRACK = 20.0  # s: shorter files are jingles and effects
VERSION = 1


def _guard(packages) -> None:
    bad = [p for p in packages if p in ACCEPTANCE or p in SOURCES]
    if bad:
        raise ValueError(f"{bad} are acceptance or realmusic packages and may not be pseudo-labelled")


def _tracks(tree: Path) -> list[Path]:
    """The package's music files (under a folder named music, or a game's CD audio), each once."""
    found, seen = [], set()
    for p in sorted(tree.rglob("*")):
        if p.suffix.lower() not in (".ogg", ".flac", ".wav", ".mp3") or not p.is_file() or p.is_symlink():
            continue
        parts = [q.lower() for q in p.relative_to(tree).parts[:-1]]
        if ("music" in parts or parts[-1:] == ["audio"]) and p.resolve() not in seen:
            seen.add(p.resolve())
            found.append(p)
    return found


def _excerpt(path: Path) -> np.ndarray | None:
    """The first SECONDS of music of a track (from its first sample above 2% of its peak), mono at SR."""
    try:
        y, sr = sf.read(path, always_2d=True)
    except Exception as e:  # an unreadable file is skipped, and said
        print(f"pseudolabels: skipped {path.name}: {type(e).__name__}: {e}", file=sys.stderr)
        return None
    y = y.mean(axis=1)
    if len(y) < MIN_TRACK * sr or not np.any(y):
        return None
    start, _ = loud_span(y)
    y = y[start:start + int(SECONDS * sr)]
    y = librosa.resample(y.astype(np.float32), orig_sr=sr, target_sr=SR)
    return (0.9 * y / np.abs(y).max()).astype(np.float32)


def label(packages=PACKAGES, progress=print) -> dict:
    """Label each package's tracks where the trackers agree; returns what `LABELS` holds."""
    _guard(packages)
    model = beat_model.load()
    rows = []
    for package in packages:
        kept = 0
        with tempfile.TemporaryDirectory() as tmp:
            tree = Path(tmp) / "tree"
            extract_package(package, tree)
            for path in _tracks(tree):
                if kept >= PER_PACKAGE:
                    break
                y = _excerpt(path)
                if y is None:
                    continue
                learned = tracker.track_learned(y, SR, model, dancer=False)
                rules = tracker.track_rules(y, SR)
                agree = mir_eval.beat.f_measure(learned.beats, rules.beats, 0.07) if len(learned.beats) > 8 else 0.0
                name = f"{package}/{path.relative_to(tree)}"
                progress(f"{name[:60]:60s} agree {agree:.2f}{'  kept' if agree >= AGREE else ''}")
                if agree >= AGREE:
                    kept += 1
                    rows.append({"name": name, "beats": [round(float(t), 4) for t in learned.beats],
                                 "downbeats": [round(float(t), 4) for t in learned.downbeats]})
    teacher = hashlib.sha1(beat_model.MODEL.read_bytes()).hexdigest()[:12]
    return {"version": VERSION, "teacher": teacher, "agree": AGREE, "seconds": SECONDS, "songs": rows}


def pseudo_corpus(labels: Path = LABELS) -> list[Song]:
    """The pseudo-labelled excerpts as training songs (split "train", kind "recording (pseudo-labelled)")."""
    table = json.loads(labels.read_text())
    folder = DATA / f"pseudo-v{table['version']}"
    by_package: dict[str, list[dict]] = {}
    for row in table["songs"]:
        by_package.setdefault(row["name"].split("/", 1)[0], []).append(row)
    songs = []
    for package, rows in by_package.items():
        _guard([package])
        files = {r["name"]: folder / package / (hashlib.sha1(r["name"].encode()).hexdigest()[:12] + ".wav")
                 for r in rows}
        if not all(f.exists() for f in files.values()):
            (folder / package).mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory() as tmp:
                tree = Path(tmp) / "tree"
                extract_package(package, tree)
                for r in rows:
                    y = _excerpt(tree / r["name"].split("/", 1)[1])
                    if y is not None:
                        sf.write(files[r["name"]], y, SR)
        songs += [Song(r["name"], files[r["name"]], np.array(r["beats"]), np.array(r["downbeats"]), package,
                       "recording (pseudo-labelled)", "train") for r in rows if files[r["name"]].exists()]
    return songs


if __name__ == "__main__":
    table = label(sys.argv[1:] or PACKAGES)
    LABELS.write_text(json.dumps(table))
    print(f"wrote {LABELS}: {len(table['songs'])} excerpts", file=sys.stderr)
