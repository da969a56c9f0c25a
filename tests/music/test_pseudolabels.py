"""The pseudo-labelled training recordings: which files count as music, which packages are refused."""

import hashlib
import json

import numpy as np
import pytest
import soundfile as sf

from bench import pseudolabels


def test_acceptance_and_benchmark_packages_are_refused():
    with pytest.raises(ValueError, match="nexuiz-music"):
        pseudolabels.label(["nexuiz-music"])
    with pytest.raises(ValueError, match="freedink-data"):  # a realmusic package, held out
        pseudolabels.label(["freedink-data"])


def test_tracks_are_the_music_folders_files_each_once(tmp_path):
    for rel in ("usr/share/game/music/a.ogg", "usr/share/game/music/sub/b.mp3", "usr/share/game/sounds/boom.ogg",
                "usr/share/scummvm/game/audio/track1.ogg", "usr/share/game/music/notes.txt"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"x")
    (tmp_path / "usr/share/game/music/link.ogg").symlink_to(tmp_path / "usr/share/game/music/a.ogg")
    names = [p.relative_to(tmp_path).as_posix() for p in pseudolabels._tracks(tmp_path)]
    assert names == ["usr/share/game/music/a.ogg", "usr/share/game/music/sub/b.mp3",
                     "usr/share/scummvm/game/audio/track1.ogg"]


def test_corpus_reads_labels_and_cached_audio(tmp_path, monkeypatch):
    monkeypatch.setattr(pseudolabels, "DATA", tmp_path)
    name = "hyperrogue-music/usr/share/hyperrogue/music/x.ogg"
    wav = tmp_path / "pseudo-v1" / "hyperrogue-music" / (hashlib.sha1(name.encode()).hexdigest()[:12] + ".wav")
    wav.parent.mkdir(parents=True)
    sf.write(wav, np.zeros(22050, np.float32), 22050)
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"version": 1, "songs": [{"name": name, "beats": [0.5, 1.0], "downbeats": [0.5]}]}))
    (song,) = pseudolabels.pseudo_corpus(labels)
    assert song.path == wav and song.split == "train" and song.source == "hyperrogue-music"
    assert np.array_equal(song.beats, [0.5, 1.0]) and song.kind == "recording (pseudo-labelled)"
