"""BeatNet as the benchmarks' candidate (bench/beatnet.py): its features and network from its wheel, on real audio
through madmom-infer, and its activations averaged into the learned tracker's."""

import numpy as np
import pytest

from bench import beatnet
from service.music import beat_model
from service.music import beats as tracker
from service.music.songgen import SongSpec, synthesize

pytestmark = pytest.mark.skipif(not beatnet.available(), reason=f"BeatNet's wheel is not installed: {beatnet.INSTALL}")


@pytest.fixture(scope="module")
def song():
    return synthesize(SongSpec(bpm=120, duration=12, style="rock"), seed=3)


def test_features_are_beatnets_input_at_fifty_frames_a_second(song):
    X = beatnet.features(song.y, song.sr)
    assert X.shape[1] == 272 and abs(X.shape[0] - 12 * beatnet.FPS) <= 2
    assert X.dtype == np.float32 and np.all(X[:, 136:] >= 0)  # the difference half is positive


def test_its_beat_activation_peaks_on_the_songs_beats_on_the_tcns_frames(song):
    frames = int(12 * beat_model.FPS)
    act = beatnet.Partner().activations(song.y, song.sr, frames, beat_model.FPS)
    assert act.shape == (frames, 3)
    np.testing.assert_allclose(act.sum(axis=1), 1.0, atol=1e-6)
    strength = act[:, 1:].sum(axis=1)
    peaks = np.flatnonzero((strength > 0.3) & (strength >= np.roll(strength, 1)) & (strength >= np.roll(strength, -1)))
    beats = np.asarray(song.beats)
    off = np.abs(peaks[:, None] / beat_model.FPS - beats[None, beats > 2.0]).min(axis=0)  # after its LSTM settles
    assert len(peaks) >= 10 and np.median(off) < 0.05


class _Echo:
    """A partner that hears exactly what the TCN hears (averaging with it must change nothing), and says what it
    was asked for."""

    def __init__(self):
        self.asked = []

    def activations(self, y, sr, frames, fps):
        self.asked.append((frames, fps))
        return tracker.learned_model().activations(beat_model.features(y, sr))


def test_a_partners_activations_are_averaged_into_the_tcns_before_decoding(song):
    tcn = tracker.learned_model()
    alone = tracker.track_learned(song.y, song.sr, tcn)
    echo = _Echo()
    assert tracker.track_learned(song.y, song.sr, tcn, partner=echo).beats.tolist() == alone.beats.tolist()
    assert echo.asked == [(tcn.activations(beat_model.features(song.y, song.sr)).shape[0], beat_model.FPS)]
    both = tracker.track_learned(song.y, song.sr, tcn, partner=beatnet.Partner())
    assert tracker.track(song.y, song.sr).beats.tolist() == alone.beats.tolist()  # the default hears the TCN alone
    beats = np.asarray(song.beats)
    hit = np.abs(both.beats[:, None] - beats[None]).min(axis=0) < 0.07
    assert hit[beats > 1.0].mean() > 0.9
