"""BeatNet's network in numpy: the committed weights against its wheel's, the numpy network against its PyTorch
one on real features, and its activations averaged into the learned tracker's (real audio through madmom-infer)."""

import numpy as np
import pytest
import torch

from bench import beatnet
from bench.convert_beatnet import wheel_weights
from service.music import beat_model, beatnet_model
from service.music import beats as tracker
from service.music.songgen import SongSpec, synthesize

wheel = pytest.mark.skipif(not beatnet.available(), reason=f"BeatNet's wheel is not installed: {beatnet.INSTALL}")


@pytest.fixture(scope="module")
def song():
    return synthesize(SongSpec(bpm=120, duration=12, style="rock"), seed=3)


@pytest.fixture(scope="module")
def model():
    loaded = beatnet_model.load()
    assert loaded is not None, f"{beatnet_model.WEIGHTS} is missing: python -m bench.convert_beatnet"
    return loaded


def test_features_are_the_networks_input_at_fifty_frames_a_second(song):
    X = beatnet_model.features(song.y, song.sr)
    assert X.shape[1] == 272 and abs(X.shape[0] - 12 * beatnet_model.FPS) <= 2
    assert X.dtype == np.float32 and np.all(X[:, 136:] >= 0)  # the difference half is positive
    with pytest.raises(ValueError, match="resample"):
        beatnet_model.features(song.y, 44100)


@wheel
def test_the_committed_weights_are_the_wheels_model_1():
    committed = beatnet_model.load().weights
    shipped = wheel_weights(1)
    assert committed.keys() == shipped.keys()
    for name, value in shipped.items():
        np.testing.assert_array_equal(committed[name], value, err_msg=f"{name}: python -m bench.convert_beatnet")


@wheel
def test_numpy_inference_matches_beatnets_pytorch_network(model, song):
    from BeatNet.model import BDA

    net = BDA(272, 150, 2, "cpu")
    net.load_state_dict(torch.load(beatnet.weights_path(1), map_location="cpu"))
    net.eval()
    X = beatnet_model.features(song.y, song.sr)
    with torch.no_grad():
        expected = torch.softmax(net(torch.from_numpy(X)[None])[0], dim=0).numpy().T
    np.testing.assert_allclose(model.probabilities(X), expected, atol=1e-5)


def test_its_beat_activation_peaks_on_the_songs_beats_and_lands_on_the_tcns_frames(model, song):
    frames = int(12 * beat_model.FPS)
    act = model.activations(song.y, song.sr, frames, beat_model.FPS)
    assert act.shape == (frames, 3)
    np.testing.assert_allclose(act.sum(axis=1), 1.0, atol=1e-6)
    strength = act[:, 1:].sum(axis=1)
    peaks = np.flatnonzero((strength > 0.3) & (strength >= np.roll(strength, 1)) & (strength >= np.roll(strength, -1)))
    beats = np.asarray(song.beats)
    off = np.abs(peaks[:, None] / beat_model.FPS - beats[None, beats > 2.0]).min(axis=0)  # after its LSTM settles
    assert len(peaks) >= 10 and np.median(off) < 0.05


def test_the_learned_tracker_decodes_both_networks_and_the_tcn_alone_without_it(model, song, tmp_path):
    tcn = tracker.learned_model()
    assert tcn is not None
    both = tracker.track_learned(song.y, song.sr, tcn, partner=model)
    alone = tracker.track_learned(song.y, song.sr, tcn)
    assert tracker.track(song.y, song.sr).beats.tolist() == both.beats.tolist()  # the default hears both
    for track in (both, alone):
        beats = np.asarray(song.beats)
        hit = np.abs(track.beats[:, None] - beats[None]).min(axis=0) < 0.07
        assert hit[beats > 1.0].mean() > 0.9
    assert beatnet_model.load(tmp_path / "absent.npz") is None  # without the weights the TCN decodes alone
