"""The benchmark corpus' sequencer projects: their beats are read from the project file, or the project is refused."""

import struct
import zlib

import numpy as np
import pytest

from bench import realmusic

LMMS_HEAD = '<head timesig_numerator="{num}" bpm="{bpm}" timesig_denominator="{den}" masterpitch="0"{rest}'


def lmms_project(bpm=128, num=4, den=4, automated=False):
    rest = '><bpm id="42" value="128"/></head>' if automated else "/>"
    return (f'<?xml version="1.0"?><lmms-project version="1.0" type="song">'
            f'{LMMS_HEAD.format(num=num, bpm=bpm, den=den, rest=rest)}<song/></lmms-project>')


def hydrogen_song(bpm=115, sizes=(192, 192), timeline=False):
    patterns = "".join(f"<pattern><name>p{i}</name><size>{s}</size></pattern>" for i, s in enumerate(sizes))
    return (f"<song><version>1.2</version><bpm>{bpm}</bpm><isTimelineActivated>{str(timeline).lower()}"
            f"</isTimelineActivated><patternList>{patterns}</patternList></song>")


def test_lmms_projects_give_their_tempo_and_metre_compressed_or_not(tmp_path):
    plain = tmp_path / "a.mmp"
    plain.write_text(lmms_project(bpm=87, num=3))
    packed = tmp_path / "b.mmpz"
    data = lmms_project(bpm=140).encode()
    packed.write_bytes(struct.pack(">I", len(data)) + zlib.compress(data))  # Qt's qCompress: length, then zlib
    assert realmusic.project_tempo(plain) == (87.0, 3)
    assert realmusic.project_tempo(packed) == (140.0, 4)


@pytest.mark.parametrize("project", [
    lmms_project(automated=True),  # the tempo follows an automation track
    lmms_project(num=8),  # no bar of 3 or 4
    lmms_project(num=1, den=1),
])
def test_lmms_projects_without_one_constant_grid_are_refused(tmp_path, project):
    path = tmp_path / "x.mmp"
    path.write_text(project)
    assert realmusic.project_tempo(path) is None


def test_hydrogen_songs_of_whole_bars_give_their_tempo_and_others_are_refused(tmp_path):
    path = tmp_path / "s.h2song"
    path.write_text(hydrogen_song(bpm=98))
    assert realmusic.project_tempo(path) == (98.0, 4)
    path.write_text(hydrogen_song(timeline=True))  # tempo markers along the song
    assert realmusic.project_tempo(path) is None
    path.write_text(hydrogen_song(sizes=(192, 144)))  # a 3/4 pattern among 4/4 ones
    assert realmusic.project_tempo(path) is None


def test_an_excerpts_beats_are_the_songs_grid_from_its_first_tick():
    beats, downbeats = realmusic.grid_beats(120.0, 4, start=10.25, stop=14.0)
    assert beats == [0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.25, 3.75]  # 10.5 s is the song's 21st beat
    assert downbeats == [1.75, 3.75]  # the bar lines fall every 2 s of the song: at 12 and 14 s


def test_the_music_spans_from_its_first_to_its_last_loud_sample():
    y = np.zeros(1000)
    y[100], y[500], y[900] = 0.01, 1.0, -0.5  # the first is under 2% of the peak: hiss before the music
    assert realmusic.loud_span(y) == (500, 900)
    assert realmusic.loud_span(np.zeros(10)) is None
