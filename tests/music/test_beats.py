"""Both beat trackers (learned and rule-based) on generated songs with known beats (short clips)."""

import librosa
import mir_eval
import numpy as np
import pytest

from service.music import beat_model
from service.music import beats as beat_tracker
from service.music.songgen import SongSpec, synthesize


def f_measure(song, est):
    return mir_eval.beat.f_measure(song.beats, est, 0.07)


def bias(song, est):
    """Mean signed error (s) of the estimated beats within 70 ms of a true beat."""
    err = np.array([t - song.beats[np.argmin(np.abs(song.beats - t))] for t in est])
    return float(np.mean(err[np.abs(err) <= 0.07]))


CASES = {
    "rock-120": SongSpec(bpm=120, duration=14, style="rock", humanize=0.004),
    "ballad-72-not-doubled": SongSpec(bpm=72, duration=18, style="ballad"),
    "rock-172-not-halved": SongSpec(bpm=172, duration=12, style="rock"),
    "funk-swing-syncopated": SongSpec(bpm=104, duration=16, style="funk", swing=0.5, syncopation=0.4),
    "disco-noise-reverb": SongSpec(bpm=126, duration=14, style="disco", noise=0.6, reverb=0.3),
    "ramp-92-124": SongSpec(bpm=92, bpm_end=124, duration=20, style="rock"),
    "step-96-132": SongSpec(bpm=96, tempo_steps=((9.0, 132.0),), duration=20, style="disco"),
}


@pytest.fixture(scope="module", params=["rules", "learned"])
def tracked(request):
    if request.param == "learned" and beat_tracker.learned_model() is None:
        pytest.skip("no committed beat model (python -m bench.train_beat_model trains one)")
    out = {}
    for i, (name, spec) in enumerate(CASES.items()):
        song = synthesize(spec, seed=10 + i)
        out[name] = (song, beat_tracker.track(song.y, song.sr, method=request.param))
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_beats_match_the_truth(tracked, name):
    song, result = tracked[name]
    assert f_measure(song, result.beats) >= 0.85
    assert np.all(np.diff(result.beats) > 0)


@pytest.mark.parametrize("name", ["rock-120", "ballad-72-not-doubled", "rock-172-not-halved", "funk-swing-syncopated"])
def test_tempo_is_at_the_beat_level(tracked, name):
    song, result = tracked[name]
    assert result.tempo == pytest.approx(song.tempo, rel=0.04)


def test_beats_are_not_late_like_stock_librosa(tracked):
    song, result = tracked["rock-120"]
    ours = bias(song, result.beats)
    _, stock = librosa.beat.beat_track(y=song.y, sr=song.sr, units="time")
    assert abs(ours) < 0.012
    assert bias(song, stock) > 0.02  # the stock tracker's lag that the calibration removes
    assert abs(ours) < abs(bias(song, stock))


def test_beats_sit_on_the_beat_not_between(tracked):
    for song, result in tracked.values():
        phase = np.interp(result.beats, song.beats, np.arange(len(song.beats))) % 1.0
        on_beat = np.minimum(phase, 1.0 - phase) < 0.15
        assert np.mean(on_beat) > 0.9


def test_local_tempo_follows_ramp_and_step(tracked):
    song, result = tracked["ramp-92-124"]
    t = librosa.frames_to_time(np.arange(len(result.local_tempo)), sr=result.sr, hop_length=result.hop_length)
    early, late = result.local_tempo[(t > 3) & (t < 6)], result.local_tempo[(t > 15) & (t < 18)]
    assert np.median(early) == pytest.approx(96, rel=0.06)
    assert np.median(late) == pytest.approx(119, rel=0.06)

    song, result = tracked["step-96-132"]
    periods = np.diff(result.beats)
    mid = 0.5 * (result.beats[1:] + result.beats[:-1])
    assert 60 / np.median(periods[mid < 8]) == pytest.approx(96, rel=0.04)
    assert 60 / np.median(periods[mid > 11]) == pytest.approx(132, rel=0.04)


def test_tracking_is_deterministic(tracked):
    song, result = tracked["funk-swing-syncopated"]
    again = beat_tracker.track(song.y.copy(), song.sr, method=result.method)
    np.testing.assert_array_equal(result.beats, again.beats)
    assert result.tempo == again.tempo


def test_silence_and_tiny_inputs_give_no_beats():
    for method in ("rules", "auto"):
        for y in (np.zeros(22050 * 3, dtype=np.float32), np.zeros(500, dtype=np.float32)):
            result = beat_tracker.track(y, 22050, method=method)
            assert len(result.beats) == 0 and result.tempo == 0.0


def test_onset_bands_peak_at_a_click():
    """Frame t of the band envelopes is at time t * hop: an isolated click peaks there."""
    sr = 22050
    y = np.zeros(sr * 2, dtype=np.float32)
    at = int(1.0 * sr)
    y[at: at + 64] = np.hanning(64) * np.sign(np.random.default_rng(0).standard_normal(64))
    bands = beat_tracker.onset_bands(y, sr)
    peak_time = librosa.frames_to_time(np.argmax(bands.sum(axis=0)), sr=sr, hop_length=beat_tracker.HOP)
    assert abs(peak_time - 1.0) <= beat_tracker.HOP / sr


def test_a_tempo_hint_sets_the_level_and_bad_methods_are_refused():
    song = synthesize(CASES["rock-120"], seed=3)
    for method in ("rules", "auto"):
        halved = beat_tracker.track(song.y, song.sr, tempo=60.0, method=method)
        assert halved.tempo == pytest.approx(60.0, rel=0.04)
    with pytest.raises(ValueError, match="method"):
        beat_tracker.track(song.y, song.sr, method="madmom")


def test_dancer_level_halves_fast_and_doubles_slow_tempi_keeping_bar_lines():
    fast = np.arange(0.0, 10.0, 60 / 200)  # 200 BPM
    bars = fast[1::4]
    half, half_bars = beat_tracker.dancer_level(fast, bars)
    assert beat_tracker.median_tempo(half) == pytest.approx(100, rel=0.01)
    assert set(np.round(bars, 6)) <= set(np.round(half, 6))
    np.testing.assert_array_equal(half_bars, bars)
    slow = np.arange(0.0, 20.0, 60 / 50)  # 50 BPM
    doubled, _ = beat_tracker.dancer_level(slow, slow[::4])
    assert beat_tracker.median_tempo(doubled) == pytest.approx(100, rel=0.01)
    steady = np.arange(0.0, 10.0, 0.5)
    np.testing.assert_array_equal(beat_tracker.dancer_level(steady, steady[::4])[0], steady)


def test_halving_keeps_the_half_the_network_hears_as_the_slow_pulse():
    """Activations strong on every other beat of a 200 BPM grid: halving keeps that half, even where
    the fast decode's bar lines sit on the weak half (the rule before, which kept the bar lines' half)."""
    fps = beat_model.FPS
    fast = np.arange(1.0, 30.0, 60 / 200)
    act = np.zeros((int(31 * fps), 3))
    for i, t in enumerate(fast):
        f = int(round(t * fps))
        cls, p = (2, 0.9) if i % 8 == 0 else (1, 0.9) if i % 2 == 0 else (1, 0.45)
        act[f - 1:f + 2, cls] = [p / 2, p, p / 2]
    act[:, 0] = 1.0 - act[:, 1:].sum(axis=1)
    weak_bars = fast[1::4]  # bar lines on the weak half
    half, bars = beat_tracker.dancer_level(fast, weak_bars, act)
    assert beat_tracker.median_tempo(half) == pytest.approx(100, rel=0.02)
    strong = fast[0::2]
    matched = np.abs(half[:, None] - strong[None, :]).min(axis=1) < 0.03
    assert matched.mean() > 0.9
    assert len(bars) and np.abs(bars[:, None] - fast[0::8][None, :]).min(axis=1).max() < 0.03
