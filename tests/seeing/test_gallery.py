"""Seeing what babble found: rendering, the coactivation gallery, the babble map and their commands."""

import os
import subprocess
import sys

import numpy as np
import pytest

from service.dance.preparation import DanceOptions
from service.motion.babble import BabbleConfig
from service.motion.moves import ExplorationConfig

TINY = DanceOptions(babble=BabbleConfig(episodes=6), exploration=ExplorationConfig(count=2))
TINY_FLAGS = ["--babble-episodes", "6", "--moves", "2", "--quiet"]


@pytest.fixture(scope="module")
def shared_home(tmp_path_factory):
    """One artifact store for this module, so the tiny babble and vocabulary are made once."""
    return tmp_path_factory.mktemp("gallery-home")


@pytest.fixture
def home(shared_home, monkeypatch):
    monkeypatch.setenv("COACTIVE_HOME", str(shared_home))
    return shared_home


@pytest.fixture(scope="module")
def bent(salamander):
    """Link frames of the rest pose and of a pose with every joint bent."""
    from service.seeing.gallery import apply_kinematically

    poses = np.stack([np.zeros(salamander.dof_count), np.full(salamander.dof_count, 0.35)])
    return apply_kinematically(salamander, poses)


def coactive(*args, home):
    env = dict(os.environ, COACTIVE_HOME=str(home))
    return subprocess.run([sys.executable, "-m", "service.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=300)


def body_pixels(image):
    """Pixels of the warm-coloured body, which the grey and blue ground never has."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > b + 40) | (g > b + 40)


def test_render_draws_the_body_and_different_poses_differently(salamander, bent):
    from service.seeing.render import render_frames

    positions, orientations = bent
    frames = render_frames(salamander, positions, orientations, 160, 96)
    assert frames.shape == (2, 96, 160, 3) and frames.dtype == np.uint8
    for frame in frames:
        assert frame.std() > 10  # not blank
        assert body_pixels(frame).sum() > 100  # the body is in view
        assert not body_pixels(frame)[[0, -1]].any()  # and framed, off the top and bottom edges
    changed = np.abs(frames[0].astype(int) - frames[1].astype(int)).sum(axis=2) > 30
    assert changed.mean() > 0.01
    again = render_frames(salamander, positions, orientations, 160, 96)
    assert np.array_equal(frames, again)  # deterministic


def test_every_builtin_character_renders_over_the_ground():
    from service.body.character import builtin_names, load
    from service.seeing.render import TILE_DARK, render_frames, rest_frames

    for name in builtin_names():
        character = load(name)
        positions, orientations = rest_frames(character)
        frame = render_frames(character, positions[None], orientations[None], 96, 64)[0]
        assert body_pixels(frame).sum() > 20, name
        blue_tiles = (np.abs(frame.astype(int) - TILE_DARK.astype(int)).sum(axis=2) < 30).mean()
        assert blue_tiles > 0.05, name  # the ground is drawn, not the renderer's white background


def test_kinematic_clip_sits_on_the_ground_without_bobbing(salamander, bent):
    positions, _ = bent
    assert np.isfinite(positions).all()
    # the same lift for every frame: the root keeps its height while the joints move
    assert positions[0, 0, 2] == pytest.approx(positions[1, 0, 2])
    assert positions[..., 2].min() > 0


def test_follow_targets_track_the_body_at_one_height():
    from service.seeing.render import follow_targets

    positions = np.zeros((90, 3, 3))
    positions[:, :, 0] = np.linspace(0, 3, 90)[:, None]
    positions[:, :, 2] = 0.1 + 0.05 * np.sin(np.arange(90))[:, None]
    targets = follow_targets(positions, fps=30, seconds=0.5)
    assert np.ptp(targets[:, 2]) == 0
    assert targets[-1, 0] > targets[0, 0] + 2


def test_coactivation_excitation_is_a_multiple_of_its_row(salamander):
    from service.motion.coactivation import coactivations
    from service.seeing.gallery import GallerySettings, coactivation_motion, excitation

    rng = np.random.default_rng(0)
    coacts = coactivations(rng.normal(0, 0.2, (200, salamander.dof_count)))
    settings = GallerySettings(period=1.0, fps=10)
    a = excitation(settings, 200)
    assert len(a) == 10 and a[0] == 0
    assert np.abs(a).max() == pytest.approx(settings.amplitude / np.sqrt(200), rel=0.1)
    poses, positions, orientations = coactivation_motion(salamander, coacts, 2, settings, 200)
    assert np.allclose(poses, a[:, None] * coacts.basis[2])
    assert positions.shape == (10, len(salamander.links), 3) and orientations.shape == (10, len(salamander.links), 4)


def test_gallery_writes_valid_clips_and_a_filmstrip(salamander, home, tmp_path):
    import matplotlib.image
    from pxr import Usd

    from exporters.usd import read_layer_data
    from exporters.validate import validate
    from service.seeing.gallery import GallerySettings, coactivation_gallery

    settings = GallerySettings(k=3, period=1.0, fps=20, phases=4, tile=(64, 48))
    seen = []
    gallery = coactivation_gallery(salamander, tmp_path / "g", settings, TINY,
                                   progress=lambda stage, done, total: seen.append(stage))
    assert "gallery" in seen
    assert [p.name for p in gallery.clips] == ["coactivation_01.usda", "coactivation_02.usda", "coactivation_03.usda"]
    for i, clip in enumerate(gallery.clips):
        assert validate(clip) == []
        stage = Usd.Stage.Open(str(clip))
        assert stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1 == 20
        assert read_layer_data(clip)["coactivation"] == i + 1
    image = matplotlib.image.imread(gallery.png)
    assert image.ndim == 3 and image.shape[1] > image.shape[0]  # filmstrip and spectrum side by side
    assert gallery.singular_values[0] >= gallery.singular_values[-1]
    assert sorted(p.name for p in (tmp_path / "g").iterdir()) == sorted(p.name for p in gallery.paths)


def test_dominant_coactivation_picks_the_coactivation_a_pose_lies_along(salamander):
    from service.motion.coactivation import coactivations
    from service.seeing.babble_map import dominant_coactivation

    coacts = coactivations(np.random.default_rng(1).normal(0, 0.3, (300, salamander.dof_count)))
    poses = np.stack([coacts.basis[3], -2 * coacts.basis[0], 0.1 * coacts.basis[5]])
    assert dominant_coactivation(poses, coacts, 8).tolist() == [3, 0, 5]
    assert dominant_coactivation(poses, coacts, 2).max() <= 1


def test_babble_map_embeds_a_bounded_seeded_sample(salamander, home, tmp_path):
    import matplotlib.image

    from service.seeing.babble_map import MapSettings, babble_map

    settings = MapSettings(colour_by="episode", max_poses=60, k=4)
    first = babble_map(salamander, tmp_path / "a", settings, TINY)
    assert first.coords.shape == (60, 2) and np.isfinite(first.coords).all()
    assert len(np.unique(first.index)) == 60
    assert first.dominant.min() >= 0 and first.dominant.max() < 4
    assert np.ptp(first.coords, axis=0).min() > 0
    again = babble_map(salamander, tmp_path / "b", MapSettings(colour_by="coactivation", max_poses=60, k=4), TINY)
    assert np.allclose(first.coords, again.coords)  # same seed, same map
    for result in (first, again):
        assert matplotlib.image.imread(result.png).ndim == 3


def test_coactivations_and_babble_map_commands(home, tmp_path):
    from exporters.validate import validate

    run = coactive("coactivations", "salamander", "-k", "2", "--period", "1", "--phases", "3", "--tile-size", "64x48",
                   "-o", tmp_path / "gallery", *TINY_FLAGS, home=home)
    assert run.returncode == 0, run.stderr
    assert "top 2" in run.stdout and "coactivations.png" in run.stdout
    clips = sorted((tmp_path / "gallery").glob("*.usda"))
    assert len(clips) == 2 and all(validate(c) == [] for c in clips)
    assert (tmp_path / "gallery" / "coactivations.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    from service.body.character import resolve

    # a character named by its file's path shares the built-in's cache: the key is its content
    run = coactive("babble-map", resolve("salamander"), "--max-poses", "50", "-o", tmp_path / "map", *TINY_FLAGS,
                   home=home)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "map" / "babble_map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_commands_fail_with_one_line(home, tmp_path, capsys):
    from service.cli import main

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for args in (["coactivations", "salamander", "-o", blocker], ["babble-map", "salamander", "-o", blocker],
                 ["babble-map", "dragon"], ["coactivations", "salamander", "-k", "0", "-o", tmp_path / "g"]):
        assert main([*map(str, args), *TINY_FLAGS]) == 3
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("coactive: error:"), lines
    assert not (tmp_path / "g").exists()


def test_help_explains_every_option(capsys):
    from service.cli import main

    texts = {}
    for command in ("coactivations", "babble-map"):
        with pytest.raises(SystemExit) as done:
            main([command, "--help"])
        assert done.value.code == 0
        texts[command] = capsys.readouterr().out
        for option in ("--output-dir", "--k", "--babble-episodes", "--moves", "--seed", "--quiet"):
            assert option in texts[command]
    assert "--amplitude" in texts["coactivations"] and "--tile-size" in texts["coactivations"]
    assert "--colour-by" in texts["babble-map"] and "--max-poses" in texts["babble-map"]
