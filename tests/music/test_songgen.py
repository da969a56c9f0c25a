"""The song synthesizer: exact beat grids, tempo changes, swing, sections, determinism."""

import librosa
import numpy as np
import pytest
import soundfile as sf

from service.music import songgen
from service.music.songgen import SongSpec, synthesize


@pytest.fixture(scope="module")
def song():
    return synthesize(SongSpec(bpm=120, duration=24, style="rock"), seed=3)


def test_same_seed_same_samples_and_other_seed_differs():
    spec = SongSpec(bpm=100, duration=8, style="funk", syncopation=0.5, humanize=0.003, noise=0.2)
    a, b, c = synthesize(spec, seed=1), synthesize(spec, seed=1), synthesize(spec, seed=2)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)
    np.testing.assert_array_equal(a.beats, c.beats)  # the grid does not depend on the seed


def test_constant_tempo_grid_is_exact(song):
    assert song.sr == 22050 and song.y.dtype == np.float32
    np.testing.assert_allclose(np.diff(song.beats), 0.5, atol=1e-9)
    assert song.beats[0] == pytest.approx(0.5)
    assert len(song.beats) % 4 == 0
    np.testing.assert_array_equal(song.downbeats, song.beats[::4])
    assert song.beats[-1] < song.duration <= 24.0 + 1e-9
    assert np.max(np.abs(song.y)) <= 1.0
    assert song.tempo == pytest.approx(120.0)


def test_ramp_and_step_changes_shape_the_grid():
    ramp = synthesize(SongSpec(bpm=90, bpm_end=130, duration=20), seed=0)
    periods = np.diff(ramp.beats)
    assert np.all(np.diff(periods) < 1e-12)  # strictly accelerating
    assert 60 / periods[0] == pytest.approx(90, rel=0.02)
    assert 60 / periods[-1] == pytest.approx(songgen.tempo_at(ramp.spec, ramp.beats[-2]), rel=1e-6)
    assert 60 / periods[-1] > 120

    step = synthesize(SongSpec(bpm=100, tempo_steps=((8.0, 140.0),), duration=16), seed=0)
    bpm = 60 / np.diff(step.beats)
    before, after = bpm[step.beats[:-1] < 8.0], bpm[step.beats[:-1] >= 8.0]
    np.testing.assert_allclose(before[:-1], 100.0)
    np.testing.assert_allclose(after, 140.0)


def test_every_bar_starts_with_a_kick_on_the_grid(song):
    """A low-band onset sits on every downbeat: the truth is what one hears."""
    S = np.abs(librosa.stft(song.y, n_fft=1024, hop_length=256, center=False))
    low = S[librosa.fft_frequencies(sr=song.sr, n_fft=1024) < 150]
    env = librosa.onset.onset_strength(S=librosa.amplitude_to_db(low), sr=song.sr, hop_length=256, center=False)
    onsets = librosa.onset.onset_detect(onset_envelope=env, sr=song.sr, hop_length=256, units="time")
    onsets = onsets + 512 / song.sr  # uncentred frames: move to the frame centre
    nearest = np.array([np.min(np.abs(onsets - t)) for t in song.downbeats])
    assert np.mean(nearest < 0.03) > 0.9


def _hat_phase(y, sr, beats):
    """Where between two beats the high band's off-beat onset sits (0..1)."""
    hi = librosa.onset.onset_strength(y=y, sr=sr, fmin=6000, n_mels=24, center=False)
    times = librosa.frames_to_time(np.arange(len(hi)), sr=sr) + 1024 / sr
    phase = np.interp(times, beats, np.arange(len(beats))) % 1.0
    inside = (times > beats[0]) & (times < beats[-1]) & (phase > 0.3) & (phase < 0.9)
    bins = np.linspace(0.3, 0.9, 25)
    hist, _ = np.histogram(phase[inside], bins=bins, weights=hi[inside])
    return 0.5 * (bins[np.argmax(hist)] + bins[np.argmax(hist) + 1])


def test_swing_delays_the_offbeat_eighths():
    straight = synthesize(SongSpec(bpm=100, duration=12, swing=0.0), seed=0)
    swung = synthesize(SongSpec(bpm=100, duration=12, swing=1.0), seed=0)
    assert _hat_phase(straight.y, straight.sr, straight.beats) == pytest.approx(0.5, abs=0.05)
    assert _hat_phase(swung.y, swung.sr, swung.beats) == pytest.approx(2 / 3, abs=0.05)


def test_default_arrangement_repeats_the_chorus(song):
    labels = [lab for _, _, lab in song.sections]
    assert labels == ["intro", "verse", "chorus", "verse", "chorus", "outro"]
    starts = [a for a, _, _ in song.sections]
    ends = [b for _, b, _ in song.sections]
    assert starts[0] == song.beats[0]
    np.testing.assert_allclose(starts[1:], ends[:-1])
    choruses = [b - a for a, b, lab in song.sections if lab == "chorus"]
    assert choruses[0] == pytest.approx(choruses[1])
    assert all(np.any(np.isclose(song.downbeats, a)) for a in starts)  # sections start on bars


def test_explicit_arrangement_sets_the_length():
    spec = SongSpec(bpm=90, arrangement=(("verse", 2), ("chorus", 2)), duration=1.0)
    s = synthesize(spec, seed=0)
    assert len(s.beats) == 16
    assert [lab for _, _, lab in s.sections] == ["verse", "chorus"]


@pytest.mark.parametrize("style", songgen.STYLES)
def test_every_style_renders_audible_music(style):
    s = synthesize(SongSpec(bpm=110, duration=6, style=style, reverb=0.2), seed=0)
    assert np.all(np.isfinite(s.y))
    assert np.sqrt(np.mean(s.y ** 2)) > 0.02
    chroma = librosa.feature.chroma_stft(y=s.y, sr=s.sr).mean(axis=1)
    assert chroma.max() > 1.5 * np.median(chroma)  # pitched content, not just noise and clicks


def test_unknown_style_is_rejected():
    with pytest.raises(ValueError, match="unknown style"):
        synthesize(SongSpec(style="polka"), seed=0)


def test_demo_song_is_a_75_second_wav_with_a_repeated_chorus(tmp_path):
    path = tmp_path / "demo" / "demo.wav"
    song = songgen.write_demo_song(path, seed=0)
    info = sf.info(str(path))
    assert info.samplerate == 22050 and info.format == "WAV"
    assert 70 <= info.duration <= 80
    assert [lab for _, _, lab in song.sections].count("chorus") == 2
    y, _ = sf.read(str(path), dtype="float32")
    np.testing.assert_allclose(y, song.y, atol=1 / 2 ** 14)
