"""BeatNet 1.1.3 as a candidate tracker for the benchmarks (issue 24): on its own, and averaged with the TCN.

BeatNet (Heydari, Cwitkowitz & Duan, ISMIR 2021; code and weights CC BY 4.0) is the one tracker
on the package registries whose licence would let it ship. Its wheel carries its weights but
pins numba 0.54 and imports pyaudio, madmom and matplotlib from its main module, so it is
installed without its dependencies (`INSTALL`, which `make` does) and only its network
(`BeatNet.model.BDA`, torch) and weights are used. Its offline mode is rebuilt on madmom-infer
(BSD): the same log-filtered spectrogram and positive difference (24 bands an octave from 30 Hz
to 17 kHz, a 64 ms window every 20 ms at 22050 Hz), its softmax activations, and madmom's
downbeat DBN over bars of 2, 3 and 4 beats at 50 frames a second, as
`BeatNet(1, mode="offline", inference_model="DBN")` decodes (`track`). `Partner` gives its
activations on the TCN's frames, which `beats.track_learned(partner=...)` averages with the
TCN's: tried as the default and not adopted (docs/design/music.md).
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

import librosa
import numpy as np
from madmom_infer.audio.signal import FramedSignalProcessor, SignalProcessor
from madmom_infer.audio.spectrogram import (
    FilteredSpectrogramProcessor,
    LogarithmicSpectrogramProcessor,
    SpectrogramDifferenceProcessor,
)
from madmom_infer.audio.stft import ShortTimeFourierTransformProcessor
from madmom_infer.features.downbeats import DBNDownBeatTrackingProcessor
from madmom_infer.processors import SequentialProcessor

SR = 22050
HOP = int(0.020 * SR)  # 441 samples: 50 frames a second
WINDOW = int(0.064 * SR)
FPS = SR / HOP
MODELS = {1: "model_1_weights.pt", 2: "model_2_weights.pt", 3: "model_3_weights.pt"}  # the wheel's three
INSTALL = "pip install --no-deps BeatNet==1.1.3"


def available() -> bool:
    """Whether BeatNet's package is installed (its network and weights are all that is used)."""
    return importlib.util.find_spec("BeatNet") is not None


def weights_path(model: int = 1) -> Path:
    """The wheel's PyTorch weights of BeatNet's model `model` (1, 2 or 3)."""
    spec = importlib.util.find_spec("BeatNet")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(f"BeatNet is not installed: {INSTALL}")
    return Path(list(spec.submodule_search_locations)[0]) / "models" / MODELS[model]


def features(y: np.ndarray, sr: int) -> np.ndarray:
    """(T, 272) BeatNet's input at `FPS` frames a second: log-filtered magnitudes and their positive difference."""
    y = np.asarray(y, dtype=np.float32)
    if sr != SR:
        y = librosa.resample(y, orig_sr=sr, target_sr=SR)
    spectrum = SequentialProcessor((
        FramedSignalProcessor(frame_size=WINDOW, hop_size=HOP), ShortTimeFourierTransformProcessor(),
        FilteredSpectrogramProcessor(num_bands=24, fmin=30, fmax=17000, norm_filters=True),
        LogarithmicSpectrogramProcessor(mul=1, add=1),
        SpectrogramDifferenceProcessor(diff_ratio=0.5, positive_diffs=True, stack_diffs=np.hstack)))
    return np.asarray(spectrum(SignalProcessor(num_channels=1, sample_rate=SR)(y)), dtype=np.float32)


@lru_cache(maxsize=3)
def _network(model: int):
    import torch
    from BeatNet.model import BDA

    net = BDA(272, 150, 2, "cpu")
    net.load_state_dict(torch.load(weights_path(model), map_location="cpu"))
    return net.eval()


def probabilities(y: np.ndarray, sr: int, model: int = 1) -> np.ndarray:
    """(T, 3) softmax of (beat, downbeat, no beat) per 20 ms frame, the LSTM started from rest."""
    import torch

    net = _network(model)
    with torch.no_grad():
        net.hidden = torch.zeros(2, 1, net.dim_hd)  # the network keeps its LSTM state between calls
        net.cell = torch.zeros(2, 1, net.dim_hd)
        out = net(torch.from_numpy(features(y, sr))[None])[0]
        return torch.softmax(out, dim=0).numpy().T


class Partner:
    """BeatNet's activations on another network's frames, for `beats.track_learned(partner=...)`."""

    def __init__(self, model: int = 1):
        self.model = model

    def activations(self, y: np.ndarray, sr: int, frames: int, fps: float) -> np.ndarray:
        """(frames, 3) probabilities of (no beat, beat, downbeat), the TCN's order, at `fps` (linear interpolation;
        frame k of either centred at k hops)."""
        p = probabilities(y, sr, self.model)
        own, there = np.arange(len(p)) / FPS, np.arange(frames) / fps
        beat, down = (np.interp(there, own, p[:, k]) for k in (0, 1))
        return np.stack([np.clip(1.0 - beat - down, 0.0, 1.0), beat, down], axis=1)


@lru_cache(maxsize=1)
def _decoder() -> DBNDownBeatTrackingProcessor:
    return DBNDownBeatTrackingProcessor(beats_per_bar=[2, 3, 4], fps=FPS)


def track(y: np.ndarray, sr: int) -> tuple[np.ndarray, np.ndarray]:
    """Beat and downbeat times (s): BeatNet's model 1 decoded by madmom's downbeat DBN, as its offline mode does."""
    p = probabilities(y, sr)
    decoded = np.asarray(_decoder()(np.ascontiguousarray(p[:, :2], dtype=np.float64))).reshape(-1, 2)
    return decoded[:, 0], decoded[decoded[:, 1] == 1, 0]
