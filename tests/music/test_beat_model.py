"""The learned beat tracker's parts: features, the numpy network against torch's, the DBN decoder."""

import numpy as np
import pytest
import torch

from service.learning.beat_training import TCN, BeatTrainConfig, recorded, stretch, targets
from service.music import beat_model
from service.music.songgen import SongSpec, synthesize


def test_features_are_log_mel_and_flux_at_the_model_rate():
    song = synthesize(SongSpec(bpm=120, duration=6, style="rock"), seed=0)
    X = beat_model.features(song.y, song.sr)
    assert X.shape[0] == 2 * beat_model.N_MELS
    assert abs(X.shape[1] - 6 * beat_model.FPS) <= 2
    assert X.dtype == np.float32 and np.all(X[beat_model.N_MELS:] >= 0)
    with pytest.raises(ValueError, match="resample"):
        beat_model.features(song.y, 44100)


def test_numpy_inference_matches_the_torch_network_it_was_trained_as():
    config = BeatTrainConfig(channels=8, blocks=4)
    torch.manual_seed(1)
    net = TCN(2 * beat_model.N_MELS, config).eval()
    weights = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    model = beat_model.BeatModel(weights, config.blocks)
    X = np.random.default_rng(0).random((2 * beat_model.N_MELS, 300), dtype=np.float32)
    with torch.no_grad():
        expected = torch.softmax(net(torch.from_numpy(X)[None]), dim=1)[0].numpy().T
    got = model.activations(X)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    np.testing.assert_allclose(got.sum(axis=1), 1.0, atol=1e-5)


def test_targets_mark_beats_and_downbeats_with_widened_neighbours():
    fps = beat_model.FPS
    beats = np.arange(8) * 0.5
    y = targets(beats, beats[::4], 400, fps)
    down = int(round(0.0 * fps)), int(round(2.0 * fps))
    assert y[2, down[1]] == 1.0 and y[2, down[1] + 1] == 0.5
    assert y[1, int(round(0.5 * fps))] == 1.0 and y[1, down[1]] == 0.0
    np.testing.assert_allclose(y.sum(axis=0)[y[0] > 0], 1.0)
    _, ys = stretch(np.zeros((2, 400), np.float32), y, 1.5)
    assert np.flatnonzero(ys[1] == 1.0)[0] == int(round(int(round(0.5 * fps)) * 1.5))


def test_the_decoder_follows_a_clean_activation_and_finds_its_bars():
    fps = beat_model.FPS
    frames = int(20 * fps)
    act = np.zeros((frames, 3))
    act[:, 0] = 1.0
    beats = np.arange(0.3, 19.5, 0.5)  # 120 BPM, bars of 4 from the first beat
    for i, t in enumerate(beats):
        f = int(round(t * fps))
        act[f, 0], act[f, 2 if i % 4 == 0 else 1] = 0.1, 0.9
    got, downbeats = beat_model.decode(act)
    assert len(got) == len(beats)
    assert np.max(np.abs(got - beats)) < 1.5 / fps
    np.testing.assert_allclose(downbeats, beats[::4], atol=1.5 / fps)


def test_the_decoder_reaches_fast_notated_tempi():
    """A clean 225 BPM pulse is decoded at 225, not at a slower level: songs are written that fast."""
    fps = beat_model.FPS
    act = np.zeros((int(20 * fps), 3))
    act[:, 0] = 1.0
    beats = np.arange(0.3, 19.5, 60 / 225)
    for i, t in enumerate(beats):
        f = int(round(t * fps))
        act[f, 0], act[f, 2 if i % 4 == 0 else 1] = 0.1, 0.9
    got, _ = beat_model.decode(act)
    assert 60 / np.median(np.diff(got)) == pytest.approx(225, rel=0.03)


def test_the_compiled_viterbi_finds_madmom_infers_path():
    rng = np.random.default_rng(0)
    fps = beat_model.FPS
    act = np.full((int(12 * fps), 3), 0.02)
    for i, t in enumerate(np.arange(0.2, 11.8, 0.45)):
        act[int(round(t * fps)), 2 if i % 3 == 0 else 1] = 0.7
    act += rng.uniform(0, 0.05, act.shape)
    reference = beat_model.DBNDownBeatTrackingProcessor(beats_per_bar=[3, 4], min_bpm=80.0, max_bpm=180.0, fps=fps)
    expected = reference(np.clip(act[:, 1:], 1e-6, 1.0))
    beats, downbeats = beat_model.decode(act, 80.0, 180.0)
    np.testing.assert_allclose(beats, expected[:, 0])
    np.testing.assert_allclose(downbeats, expected[expected[:, 1] == 1, 0])


def test_recorded_copies_are_seeded_keep_length_and_peak_and_change_the_sound():
    song = synthesize(SongSpec(bpm=120, duration=6), seed=0)
    copies = [recorded(song.y, song.sr, np.random.default_rng(seed)) for seed in range(6)]
    again = recorded(song.y, song.sr, np.random.default_rng(0))
    assert np.array_equal(copies[0], again)  # the same seed, the same copy
    for c in copies:
        assert c.dtype == np.float32 and c.shape == song.y.shape and np.isfinite(c).all()
        assert np.abs(c).max() == pytest.approx(np.abs(song.y).max(), rel=1e-4)
    changed = [not np.allclose(c, song.y, atol=1e-3) for c in copies]
    assert sum(changed) >= 5  # each effect is drawn with probability 1/2, so almost every copy differs
