"""The music stage: loading (and refusing) audio files, and the MusicAnalysis of generated songs."""

import json

import mir_eval
import numpy as np
import pytest
import soundfile as sf

from service.music import analysis as music
from service.music.analysis import AudioError, analyze, load_audio
from service.music.songgen import SongSpec, synthesize

SR = 22050


@pytest.fixture(scope="module")
def song():
    """Intro, verse, chorus, verse, chorus, outro at 116 BPM, about 37 s."""
    spec = SongSpec(bpm=116, style="rock", syncopation=0.2,
                    arrangement=(("intro", 2), ("verse", 4), ("chorus", 4), ("verse", 4), ("chorus", 4), ("outro", 1)))
    return synthesize(spec, seed=5)


@pytest.fixture(scope="module")
def analysis(song):
    return analyze(song.y, sr=song.sr, seed=0)


@pytest.fixture(scope="module")
def clip():
    return synthesize(SongSpec(bpm=110, duration=6, style="disco"), seed=1)


# ---------------------------------------------------------------- loading


@pytest.mark.parametrize("fmt,ext,lossless", [("WAV", "wav", True), ("FLAC", "flac", True),
                                              ("OGG", "ogg", False), ("MP3", "mp3", False)])
def test_load_every_format(tmp_path, clip, fmt, ext, lossless):
    if fmt not in sf.available_formats():
        pytest.skip(f"this libsndfile ({sf.__libsndfile_version__}) cannot write {fmt}")
    path = tmp_path / f"clip.{ext}"
    stereo = np.stack([clip.y, 0.5 * clip.y], axis=1)
    sf.write(str(path), stereo, SR, format=fmt)
    y, sr = load_audio(path)
    assert sr == SR and y.dtype == np.float32 and y.ndim == 1
    assert len(y) == pytest.approx(len(clip.y), rel=0.02, abs=2048)
    n = min(len(y), len(clip.y))
    if lossless:
        np.testing.assert_allclose(y[:n], 0.75 * clip.y[:n], atol=1e-3)
    else:
        env = lambda x: np.sqrt(np.convolve(x[:n] ** 2, np.ones(2048) / 2048, mode="same"))  # noqa: E731
        assert np.corrcoef(env(y), env(0.75 * clip.y))[0, 1] > 0.9


def test_load_resamples_to_the_requested_rate(tmp_path, clip):
    path = tmp_path / "clip44k.wav"
    sf.write(str(path), np.repeat(clip.y, 2), 44100)
    y, sr = load_audio(path, sr=SR)
    assert sr == SR and len(y) == pytest.approx(len(clip.y), abs=4)
    y16, sr16 = load_audio(path, sr=16000)
    assert sr16 == 16000 and len(y16) == pytest.approx(len(clip.y) * 16000 / SR, abs=4)


def _wav_bytes(tmp_path, y):
    path = tmp_path / "full.wav"
    sf.write(str(path), y, SR, subtype="PCM_16")
    return path.read_bytes()


@pytest.mark.parametrize("problem,match", [
    ("missing", "not found"),
    ("directory", "not a file"),
    ("empty", "empty"),
    ("text", "cannot decode"),
    ("truncated-wav", "truncated"),
    ("header-only-wav", "truncated"),
    ("truncated-flac", "cannot decode|truncated"),
    ("truncated-mp3", "cannot decode|truncated"),
    ("silent", "silent"),
])
def test_bad_files_raise_a_clear_audio_error(tmp_path, clip, problem, match):
    path = tmp_path / "song.wav"
    if problem == "directory":
        path = tmp_path
    elif problem == "empty":
        path.write_bytes(b"")
    elif problem == "text":
        path = tmp_path / "song.mp3"
        path.write_text("this is a text file, not a song\n" * 20)
    elif problem == "truncated-wav":
        path.write_bytes(_wav_bytes(tmp_path, clip.y)[: 40_000])
    elif problem == "header-only-wav":
        path.write_bytes(_wav_bytes(tmp_path, clip.y)[:44])
    elif problem in ("truncated-flac", "truncated-mp3"):
        fmt = problem.split("-")[1]
        full = tmp_path / f"full.{fmt}"
        sf.write(str(full), clip.y, SR, format=fmt.upper())
        path = tmp_path / f"song.{fmt}"
        path.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    elif problem == "silent":
        sf.write(str(path), np.zeros(SR * 5, dtype=np.float32), SR)
    with pytest.raises(AudioError, match=match) as info:
        load_audio(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_analyze_refuses_short_silent_or_broken_audio():
    with pytest.raises(AudioError, match="too short"):
        analyze(synthesize(SongSpec(bpm=100, duration=2.0), seed=0).y[: SR], sr=SR)
    with pytest.raises(AudioError, match="silent"):
        analyze(np.zeros(SR * 10, dtype=np.float32), sr=SR)
    bad = np.ones(SR * 10, dtype=np.float32)
    bad[100] = np.nan
    with pytest.raises(AudioError, match="NaN"):
        analyze(bad, sr=SR)
    with pytest.raises(AudioError, match="sample rate"):
        analyze(np.ones(SR, dtype=np.float32))
    with pytest.raises(AudioError, match="not found"):
        analyze("/nonexistent/song.wav")


# ---------------------------------------------------------------- analysis


def test_beats_and_tempo_match_the_song(song, analysis):
    assert mir_eval.beat.f_measure(song.beats, analysis.beats, 0.07) >= 0.9
    assert analysis.tempo == pytest.approx(116, rel=0.03)
    assert analysis.duration == pytest.approx(song.duration, abs=1e-3)
    assert np.all(np.diff(analysis.beats) > 0)
    assert 0 <= analysis.beats[0] and analysis.beats[-1] < analysis.duration


def test_eight_counts_are_whole_groups_of_four_beats(analysis):
    a = analysis
    P = len(a.eight_counts)
    assert P >= 15 and a.eight_counts.shape == (P, 2) and a.count_beats.shape == (P, 2)
    assert 0 <= a.downbeat_index < 4
    assert a.count_beats[0, 0] == a.downbeat_index
    np.testing.assert_array_equal(a.count_beats[:, 1] - a.count_beats[:, 0], 4)
    np.testing.assert_array_equal(a.count_beats[1:, 0], a.count_beats[:-1, 1])
    np.testing.assert_allclose(a.eight_counts[:, 0], a.beats[a.count_beats[:, 0]])
    np.testing.assert_allclose(a.eight_counts[1:, 0], a.eight_counts[:-1, 1])
    assert a.count_beats[-1, 1] <= len(a.beats) and a.eight_counts[-1, 1] <= a.duration


def test_eight_counts_start_on_bar_lines(song, analysis):
    starts = analysis.eight_counts[:, 0]
    on_bar = [np.min(np.abs(song.downbeats - t)) < 0.07 for t in starts]
    assert np.mean(on_bar) >= 0.9


def test_melody_line_and_octave_power_are_per_beat_in_unit_range(analysis):
    a = analysis
    B, P = len(a.beats), len(a.eight_counts)
    assert a.melody_line.shape == (B,) and a.octave_power.shape == (music.N_OCTAVES, B)
    for x in (a.melody_line, a.octave_power, a.count_melody()):
        assert np.all((x >= 0) & (x <= 1))
    assert a.melody_line.std() > 0.05 and a.melody_line.max() > 0.5
    cm = a.count_melody()
    assert cm.shape == (P, 8)
    np.testing.assert_allclose(cm[:, 0], a.melody_line[a.count_beats[:, 0]])
    np.testing.assert_allclose(cm[:, 2], a.melody_line[a.count_beats[:, 0] + 1])


def test_a_beat_in_the_final_decay_does_not_lump_the_sections(song, analysis):
    """A beat placed in the decay after the outro recurs nowhere; it joins the last section
    instead of becoming a section of its own that leaves verse and chorus together."""
    beats = np.append(analysis.beats, analysis.beats[-1] + 0.25)
    a = analyze(song.y, sr=song.sr, seed=0, beats=beats)
    majority = {}
    for start, end, label in song.sections:
        inside = (a.beats >= start + 0.3) & (a.beats < end - 0.3)
        majority.setdefault(label, []).append(int(np.bincount(a.segments[inside]).argmax()))
    assert majority["chorus"][0] == majority["chorus"][1]
    assert majority["chorus"][0] not in majority["verse"]
    assert a.segments[-1] == a.segments[-2]


def test_octave_power_finds_a_bass_tone():
    """A 110 Hz tone (octave C2-B2, index 1) over a click track dominates that octave."""
    t = np.arange(SR * 12) / SR
    y = 0.3 * np.sin(2 * np.pi * 110.0 * t)
    for beat in np.arange(0.5, 11.5, 0.5):
        i = int(beat * SR)
        y[i: i + 200] += np.random.default_rng(int(beat * 10)).uniform(-0.8, 0.8, 200) * np.hanning(200)
    a = analyze(y.astype(np.float32), sr=SR)
    assert a.tempo == pytest.approx(120, rel=0.03)
    assert np.all(np.argmax(a.octave_power, axis=0)[1:-1] == 1)


def test_segments_find_the_repeated_chorus(song, analysis):
    a = analysis
    assert a.segments.shape == (len(a.beats),) and a.segments.min() == 0
    majority = {}
    for start, end, label in song.sections:
        inside = (a.beats >= start + 0.3) & (a.beats < end - 0.3)
        majority.setdefault(label, []).append(int(np.bincount(a.segments[inside]).argmax()))
    chorus, verse = majority["chorus"], majority["verse"]
    assert chorus[0] == chorus[1]
    assert chorus[0] not in verse
    labels = a.count_segment()
    assert labels.shape == (len(a.eight_counts),)
    assert set(labels) <= set(a.segments)


def test_segment_bounds_cover_the_beats_in_order(analysis):
    bounds = analysis.segment_bounds
    assert bounds[0][0] == analysis.beats[0] and bounds[-1][1] == analysis.duration
    for (s0, e0, l0), (s1, e1, l1) in zip(bounds[:-1], bounds[1:]):
        assert e0 == s1 and s0 < e0 and l0 != l1
    for start, end, label in bounds:
        inside = (analysis.beats >= start) & (analysis.beats < end)
        assert np.all(analysis.segments[inside] == label)


def test_to_dict_is_json_and_complete(analysis):
    d = json.loads(json.dumps(analysis.to_dict()))
    for key in ("tempo", "beats", "eight_counts", "segments", "melody_line", "octave_power", "count_melody"):
        assert key in d
    assert len(d["beats"]) == len(analysis.beats)
    assert len(d["eight_counts"]) == len(analysis.eight_counts)
    assert d["segments"] == analysis.segments.tolist()


def test_analysis_is_deterministic_and_file_equals_array(tmp_path, song, analysis):
    again = analyze(song.y.copy(), sr=song.sr, seed=0)
    assert again.to_dict() == analysis.to_dict()
    path = tmp_path / "song.flac"
    sf.write(str(path), song.y, song.sr, format="FLAC", subtype="PCM_24")
    from_file = analyze(path)
    assert mir_eval.beat.f_measure(analysis.beats, from_file.beats, 0.02) > 0.97
    assert from_file.downbeat_index == analysis.downbeat_index


@pytest.mark.parametrize("text", [
    "0.5\n1.0\n1.5\n2.0\n2.5\n3.0\n",
    "# clicks from the DAW\n0.5\tbeat\n1.0\tbeat\n\n1.5 x\n2.0\n2.5\n3.0\n",
    "[0.5, 1.0, 1.5, 2.0, 2.5, 3.0]",
    '{"beats": [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]}',
])
def test_read_beats_takes_lines_labels_or_json(tmp_path, text):
    path = tmp_path / "beats.txt"
    path.write_text(text)
    np.testing.assert_allclose(music.read_beats(path), [0.5, 1.0, 1.5, 2.0, 2.5, 3.0])


@pytest.mark.parametrize("text, match", [
    ("0.5\nabc\n", "line 2"),
    ("[0.5, \"x\"]", "JSON list"),
    ("[0.5, 1.0", "not valid JSON"),
])
def test_read_beats_names_the_bad_line(tmp_path, text, match):
    path = tmp_path / "beats.txt"
    path.write_text(text)
    with pytest.raises(AudioError, match=match):
        music.read_beats(path)


def test_given_beats_replace_tracking_and_bad_ones_are_refused(song):
    given = song.beats[2:-2]
    a = analyze(song.y, sr=song.sr, beats=given)
    np.testing.assert_allclose(a.beats, given)
    assert a.beat_source == "file" and a.tempo == pytest.approx(song.tempo, rel=0.02)
    assert a.eight_counts[0, 0] >= given[0] - 1e-9
    for bad, match in (([1.0, 2.0, 3.0], "too few"), ([0.0, 1.0, 1.0, 2.0, 3.0, 4.0], "increase"),
                       ([0.0, 1.0, 2.0, 3.0, 4.0, 1e4], "inside the song"), ([0.0, np.nan, 1, 2, 3], "NaN")):
        with pytest.raises(AudioError, match=match):
            analyze(song.y, sr=song.sr, beats=np.array(bad))
    with pytest.raises(AudioError, match="not both"):
        analyze(song.y, sr=song.sr, beats=given, tempo=120.0)
    with pytest.raises(AudioError, match="outside"):
        analyze(song.y, sr=song.sr, tempo=1000.0)


def test_a_tempo_hint_moves_the_beats_to_that_level(song):
    half = analyze(song.y, sr=song.sr, tempo=song.tempo / 2)
    assert half.tempo == pytest.approx(song.tempo / 2, rel=0.04)
    assert "tempo hint" in half.beat_source


def test_uncovered_music_is_reported_with_its_reason(song):
    silence = np.zeros(int(3.0 * song.sr), dtype=np.float32)
    a = analyze(np.concatenate([song.y, silence]), sr=song.sr)
    assert a.uncovered == [] or all(start >= a.eight_counts[-1, 1] - 1e-6 or end <= a.eight_counts[0, 0] + 1e-6
                                    for start, end, _ in a.uncovered)
    music_end = len(song.y) / song.sr
    assert all(end <= music_end + 0.1 for _, end, _ in a.uncovered)  # the silence after the music is not music
    gap = music.uncovered(np.array([[4.0, 8.0]]), np.arange(3.0, 9.0, 0.5), (0.0, 10.0))
    assert [g[:2] for g in gap] == [(0.0, 4.0), (8.0, 10.0)]
    assert "before the first downbeat" in gap[0][2] and "after the last whole eight-count" in gap[1][2]


def test_adjust_beats_shifts_doubles_halves_and_replaces():
    beats = np.arange(0.0, 4.01, 0.5)
    np.testing.assert_allclose(music.adjust_beats(beats, "shift_half_beat", duration=10.0), np.arange(0.25, 4.3, 0.5))
    np.testing.assert_allclose(music.adjust_beats(beats, "double_tempo"), np.arange(0.0, 4.01, 0.25))
    np.testing.assert_allclose(music.adjust_beats(beats, "halve_tempo"), np.arange(0.0, 4.01, 1.0))
    np.testing.assert_allclose(music.adjust_beats(beats, "replace", [1, 2, 3, 4, 5], duration=10.0), [1, 2, 3, 4, 5])
    with pytest.raises(AudioError, match="unknown beat adjustment"):
        music.adjust_beats(beats, "triple")
    with pytest.raises(AudioError, match="increase"):
        music.adjust_beats(beats, "replace", [1, 3, 2, 4, 5], duration=10.0)
