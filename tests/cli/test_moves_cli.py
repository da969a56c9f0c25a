"""`coactive moves` end to end, and `coactive dance --vocabulary`, with tiny counts."""

import json

import numpy as np
import pytest
import soundfile as sf

from service.cli import main
from service.dance.vocabulary import Vocabulary
from service.motion.moves import is_unique


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """Vocabularies of two moves by each method, made through the command line."""
    out = {}
    for method in ("random", "gan"):
        folder = tmp_path_factory.mktemp(method)
        rc = main(["moves", "salamander", "--method", method, "--count", "2", "--budget", "12", "--workers", "1",
                   "--seed", "3", "-o", str(folder), "--quiet"])
        assert rc == 0
        out[method] = folder
    return out


@pytest.mark.parametrize("method", ["random", "gan"])
def test_moves_saves_a_vocabulary(saved, method, salamander):
    folder = saved[method]
    vocab = Vocabulary.load(folder)
    assert vocab.moves.shape == (2, salamander.dof_count, 2)
    assert len(vocab.features) == 2 and vocab.graph is not None and vocab.lag >= 0
    assert vocab.lags.shape == (2,) and (vocab.lags >= 0).all()
    score = vocab.score(np.arange(1, 20) * 0.5, [[0, 8], [8, 16]], [1, 0], 10.0)
    np.testing.assert_array_equal(score.moves[0], vocab.moves[1])
    np.testing.assert_allclose(score.leads, [vocab.lags[1] - vocab.lag, vocab.lags[0] - vocab.lag])
    assert is_unique(vocab.moves[0], [vocab.moves[1]])
    meta = json.loads((folder / "discovery.json").read_text())
    assert meta["method"] == method and meta["found"] == 2 and 2 <= meta["validations"] <= 12
    assert vocab.attempts == meta["validations"]
    assert (folder / "gan.pt").exists() == (method == "gan")


def test_dance_with_a_saved_vocabulary(saved, tmp_path):
    from service.music.songgen import SongSpec, synthesize

    s = synthesize(SongSpec(bpm=120.0, duration=10.0, arrangement=(("verse", 4),)), seed=1)
    song = tmp_path / "short.wav"
    sf.write(song, s.y, s.sr)
    out = tmp_path / "d.usda"
    rc = main(["dance", str(song), "--character", "salamander", "--vocabulary", str(saved["gan"]), "-o", str(out),
               "--controller", "clock", "--quiet"])
    assert rc == 0
    report = json.loads(out.with_suffix(".json").read_text())
    moves = np.load(saved["gan"] / "moves.npy")
    assert report["vocabulary_size"] == len(moves)
    assert {c["move"] for c in report["eight_counts"]} <= set(range(len(moves)))


def test_bad_input_is_one_clear_line(tmp_path, capsys, saved):
    cases = [
        (["moves", "dragon", "--count", "2"], "unknown character 'dragon'"),
        (["moves", "salamander", "--count", "0"], "--count must be at least 1"),
        (["moves", "salamander", "--count", "2", "--ray", "127.0.0.1:1"], "cannot reach the Ray cluster"),
        (["dance", str(tmp_path / "none.wav"), "--character", "snake", "--vocabulary", str(saved["gan"]),
          "-o", str(tmp_path / "x.usda")], "it was made for another character"),
        (["dance", str(tmp_path / "none.wav"), "--vocabulary", str(tmp_path), "-o", str(tmp_path / "x.usda")],
         "holds no saved vocabulary"),
    ]
    for argv, message in cases:
        assert main(argv) == 3, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "x.usda").exists()
    with pytest.raises(SystemExit) as e:
        main(["moves", "salamander", "--method", "annealing"])
    assert e.value.code == 2
    assert "invalid choice: 'annealing'" in capsys.readouterr().err
