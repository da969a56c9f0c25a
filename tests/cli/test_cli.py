"""The main job end to end, through the real `coactive` command in a subprocess."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf

from service.music.songgen import SongSpec, synthesize

SMALL = ["--moves", "4", "--babble-episodes", "8", "--quiet"]


def coactive(*args, home, cwd=None):
    env = dict(os.environ, COACTIVE_HOME=str(home))
    return subprocess.run([sys.executable, "-m", "service.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    folder = tmp_path_factory.mktemp("songs")
    s = synthesize(SongSpec(bpm=124.0, duration=24.0, arrangement=(("verse", 4), ("chorus", 4), ("chorus", 4))), seed=7)
    path = folder / "groove.wav"
    sf.write(path, s.y, s.sr)
    return path, s


@pytest.fixture(scope="module")
def danced(song, tmp_path_factory):
    path, _ = song
    out = tmp_path_factory.mktemp("out") / "groove.usda"
    home = tmp_path_factory.mktemp("home")
    first = coactive("dance", path, "--character", "salamander", "-o", out, *SMALL, home=home)
    assert first.returncode == 0, first.stderr
    return out, home, first


def test_dance_writes_a_valid_usd_clip_spanning_the_song(danced, song):
    from pxr import Usd, UsdGeom, UsdMedia

    from exporters.usd import read_layer_data
    from exporters.validate import validate

    out, _, _ = danced
    assert validate(out) == []
    stage = Usd.Stage.Open(str(out))
    fps = stage.GetTimeCodesPerSecond()
    assert fps == 30
    assert (stage.GetEndTimeCode() - stage.GetStartTimeCode()) / fps == pytest.approx(song[1].duration, abs=0.1)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    prims = [p for p in stage.Traverse() if p.IsA(UsdGeom.Xform)]
    assert len(prims) >= 17
    audio = [p for p in stage.Traverse() if p.IsA(UsdMedia.SpatialAudio)]
    assert len(audio) == 1
    choreography = read_layer_data(out)["choreography"]
    report = json.loads(out.with_suffix(".json").read_text())
    assert [c["move"] for c in choreography] == [c["move"] for c in report["eight_counts"]]


def test_report_says_what_happened(danced, song):
    out, _, run = danced
    report = json.loads(out.with_suffix(".json").read_text())
    truth = song[1]
    assert report["tempo"] == pytest.approx(truth.tempo, rel=0.03)
    beats = np.array(report["beats"])
    hits = np.min(np.abs(beats[:, None] - truth.beats[None, :]), axis=1)
    assert np.mean(hits < 0.07) > 0.8
    assert len(report["eight_counts"]) >= 5
    assert report["fell"] is False, report["fall_reason"]
    assert report["character_warnings"] == [] and "warning" not in run.stderr
    assert report["beat_alignment_score"] >= 0.5
    # the dance plays from the grid's first beat to its last, pickup and tail beats included
    assert report["danced"]["start"] == pytest.approx(beats[0], abs=1e-3)
    assert report["danced"]["start"] <= report["eight_counts"][0]["start"] + 1e-3  # the report rounds to ms
    assert report["danced"]["end"] >= report["eight_counts"][-1]["start"]
    assert f"danced {report['danced']['start']:.1f}-{report['danced']['end']:.1f} s" in run.stdout
    measured = report["evaluation"]  # evaluation.evaluate of the dance and its performance, the one measure
    assert measured["beat_alignment"] == report["beat_alignment_score"]
    assert measured["distinct_moves"] == len({c["move"] for c in report["eight_counts"]})
    assert -1 <= measured["velocity_melody_correlation"] <= 1 and "distinct moves" in run.stdout
    for stage in ("music", "babble", "vocabulary", "choreography", "performance", "export"):
        assert stage in report["timings"]
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "stayed on its feet" in run.stdout and "eight-counts" in run.stdout
    # each count's move led by its own measured lag, which the report and the summary give
    leads = [c["lead"] for c in report["eight_counts"]]
    assert all(0.0 <= x < 0.3 for x in leads) and len(set(leads)) > 1
    assert f"each move its own: {1000 * min(leads):.0f}-{1000 * max(leads):.0f} ms" in run.stdout


@pytest.mark.slow
def test_second_dance_reuses_the_cached_artifacts(danced, song, tmp_path):
    path, _ = song
    _, home, _ = danced
    out = tmp_path / "again.usda"
    again = coactive("dance", path, "-o", out, *SMALL, home=home)
    assert again.returncode == 0, again.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["artifacts_cached"] is True
    assert "babble" not in report["timings"]
    first = json.loads(danced[0].with_suffix(".json").read_text())
    assert report["eight_counts"] == first["eight_counts"]  # same inputs and seed, same dance


def test_analyze_json(song, tmp_path):
    run = coactive("analyze", song[0], "--json", home=tmp_path)
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    for key in ("tempo", "beats", "eight_counts", "segments", "melody_line"):
        assert key in data


@pytest.mark.parametrize("make, message", [
    (lambda p: p.write_text("definitely not audio"), "audio"),
    (lambda p: p.write_bytes(b""), "empty"),
    (lambda p: sf.write(p, np.zeros(22050 * 5), 22050), "silen"),
    (lambda p: sf.write(p, np.sin(np.arange(22050) * 0.1) * 0.3, 22050), "eight-count"),
])
def test_bad_songs_fail_with_one_line_and_leave_nothing(tmp_path, make, message):
    song = tmp_path / "bad.wav"
    make(song)
    out = tmp_path / "o.usda"
    run = coactive("dance", song, "-o", out, *SMALL, home=tmp_path / "home")
    assert run.returncode != 0
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0].lower(), run.stderr
    assert list(tmp_path.glob("o.*")) == []


def test_unknown_character_and_unwritable_output(song, tmp_path):
    run = coactive("dance", song[0], "--character", "dragon", "-o", tmp_path / "o.usda", *SMALL, home=tmp_path)
    assert run.returncode != 0 and "unknown character 'dragon'" in run.stderr
    run = coactive("dance", song[0], "-o", tmp_path / "missing" / "o.usda", *SMALL, home=tmp_path)
    assert run.returncode != 0 and "does not exist" in run.stderr
    assert not (tmp_path / "missing").exists()


@pytest.mark.slow
def test_help_explains_every_command(tmp_path):
    for cmd in ([], ["dance"], ["analyze"], ["demo-song"]):
        run = coactive(*cmd, "--help", home=tmp_path)
        assert run.returncode == 0 and "usage: coactive" in run.stdout
        assert ("--character" in run.stdout) == (cmd == ["dance"])


def test_each_command_is_registered_by_its_module_with_the_help_the_list_shows():
    from service.cli import build_parser
    from service.commands import COMMANDS

    listed = build_parser()._subparsers._group_actions[0]
    every = build_parser(every=True)._subparsers._group_actions[0]
    assert list(listed.choices) == list(every.choices) == list(COMMANDS)
    assert [a.help for a in listed._choices_actions] == [a.help for a in every._choices_actions]
    assert all(callable(every.choices[name].get_default("func")) for name in COMMANDS)  # each runs something
    assert not any(listed.choices[name].get_default("func") for name in COMMANDS)  # the list alone loads none


def test_a_command_imports_only_what_it_runs(tmp_path):
    """`coactive --help` and `coactive characters` answer without importing USD, librosa or torch."""
    probe = ("import sys\nfrom service.cli import main\n"
             "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "print('LOADED', *sorted(m for m in ('pxr', 'librosa', 'torch', 'grpc') if m in sys.modules))")
    for args in (["--help"], ["characters"]):
        run = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True, timeout=120,
                             env=dict(os.environ, COACTIVE_HOME=str(tmp_path)))
        assert run.returncode == 0, run.stderr
        assert run.stdout.strip().splitlines()[-1] == "LOADED", run.stdout
    run = subprocess.run([sys.executable, "-c", probe, "analyze", "--help"], capture_output=True, text=True,
                         timeout=120, env=dict(os.environ, COACTIVE_HOME=str(tmp_path)))
    assert "librosa" in run.stdout.strip().splitlines()[-1]  # the probe sees what a command does load


def test_analyze_takes_the_animators_tempo_or_beats(song, tmp_path):
    hinted = json.loads(coactive("analyze", song[0], "--json", "--tempo", "60", home=tmp_path).stdout)
    assert hinted["tempo"] == pytest.approx(60, rel=0.05) and "tempo hint" in hinted["beat_source"]
    beats = tmp_path / "clicks.txt"
    beats.write_text("\n".join(f"{0.25 + 0.5 * i:.3f}\tclick" for i in range(30)))
    given = json.loads(coactive("analyze", song[0], "--json", "--beats", beats, home=tmp_path).stdout)
    assert given["beat_source"] == "file" and given["beats"][:2] == [0.25, 0.75]
    beats.write_text("0.5\n0.4\n0.9\n1.3\n1.7\n2.1\n")
    run = coactive("dance", song[0], "--beats", beats, "-o", tmp_path / "o.usda", *SMALL, home=tmp_path)
    assert run.returncode != 0 and "must increase" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.usda").exists()
    both = coactive("analyze", song[0], "--tempo", "90", "--beats", beats, home=tmp_path)
    assert both.returncode == 2 and "not allowed with" in both.stderr
