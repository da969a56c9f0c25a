"""The dance preview: rendered frames encoded to H.264 with the song muxed in, written atomically."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf

from service.music.songgen import SongSpec, synthesize


def probe(path):
    """Metadata of a video (imageio-ffmpeg's reader, the same ffmpeg binary) and its decoded frames."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader]
    return meta, frames


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    path = tmp_path_factory.mktemp("songs") / "song.wav"
    s = synthesize(SongSpec(bpm=120, duration=12))
    sf.write(path, s.y, s.sr)
    return path


@pytest.fixture(scope="module")
def performance(salamander):
    """Four seconds of a kinematic wave travelling through the body, drifting forward."""
    from service.dance.performance import Performance
    from service.seeing.gallery import apply_kinematically

    t = np.arange(0, 4 + 1e-9, 1 / 30)
    poses = 0.3 * np.sin(2 * np.pi * t[:, None] + np.arange(salamander.dof_count)[None, :])
    positions, orientations = apply_kinematically(salamander, poses)
    positions[..., 0] += 0.05 * t[:, None]
    return Performance(fps=30.0, frame_times=t, link_positions=positions, link_orientations=orientations,
                       speed_times=t, body_speed=np.zeros(len(t)), fell=False, fall_time=None, fall_reason="",
                       lead=0.0)


def test_preview_has_video_of_the_performance_and_the_song(salamander, performance, song, tmp_path):
    from service.seeing.preview import write_preview

    out = write_preview(tmp_path / "p.mp4", salamander, performance, song, fps=15, size=(160, 96))
    meta, frames = probe(out)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["audio_codec"] == "aac"
    assert meta["fps"] == 15 and meta["size"] == (160, 96)
    assert len(frames) == 60 and meta["duration"] == pytest.approx(4.0, abs=0.1)
    assert frames[0].std() > 10
    assert np.abs(frames[0].astype(int) - frames[7].astype(int)).mean() > 1  # the body moves
    assert sorted(os.listdir(tmp_path)) == ["p.mp4"]


def test_frames_are_picked_at_the_video_rate():
    from service.seeing.preview import frame_indices

    times = np.arange(0, 2 + 1e-9, 1 / 30)
    assert frame_indices(times, 15, 2.0).tolist() == list(range(0, 60, 2))
    assert len(frame_indices(times, 30, 2.0)) == 60


def test_failed_encode_leaves_no_file(salamander, performance, tmp_path):
    from service.seeing.preview import PreviewError, write_preview

    bad_song = tmp_path / "song.wav"
    bad_song.write_text("not audio at all")
    existing = tmp_path / "p.mp4"
    existing.write_bytes(b"old")
    with pytest.raises(PreviewError, match="ffmpeg"):
        write_preview(existing, salamander, performance, bad_song, fps=10, size=(64, 48))
    assert existing.read_bytes() == b"old"
    assert sorted(os.listdir(tmp_path)) == ["p.mp4", "song.wav"]


@pytest.mark.parametrize("name, size, message", [
    ("p.avi", (64, 48), "must end in"),
    ("missing/p.mp4", (64, 48), "does not exist"),
    ("p.mp4", (65, 48), "even"),
])
def test_bad_preview_settings_are_refused(salamander, performance, song, tmp_path, name, size, message):
    from service.seeing.preview import PreviewError, write_preview

    with pytest.raises(PreviewError, match=message):
        write_preview(tmp_path / name, salamander, performance, song, size=size)
    assert os.listdir(tmp_path) == []


def coactive(*args, home):
    env = dict(os.environ, COACTIVE_HOME=str(home))
    return subprocess.run([sys.executable, "-m", "service.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.mark.slow
def test_dance_preview_command(song, tmp_path):
    out = tmp_path / "d.usda"
    run = coactive("dance", song, "-o", out, "--moves", "2", "--babble-episodes", "6", "--quiet",
                   "--preview", tmp_path / "d.mp4", "--preview-size", "128x72", "--preview-fps", "10",
                   home=tmp_path / "home")
    assert run.returncode == 0, run.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["outputs"]["preview"] == str(tmp_path / "d.mp4") and "preview" in report["timings"]
    meta, frames = probe(tmp_path / "d.mp4")
    assert meta["audio_codec"] == "aac" and meta["fps"] == 10
    assert meta["duration"] == pytest.approx(12.0, abs=0.2) and len(frames) == pytest.approx(120, abs=2)
    assert "d.mp4" in run.stdout


def test_dance_refuses_a_bad_preview_path_before_any_work(song, tmp_path):
    home = tmp_path / "home"
    run = coactive("dance", song, "-o", tmp_path / "d.usda", "--quiet", "--preview", tmp_path / "no" / "d.mp4",
                   home=home)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 3 and len(lines) == 1 and "does not exist" in lines[0], run.stderr
    assert sorted(os.listdir(tmp_path)) == [] and not home.exists()
