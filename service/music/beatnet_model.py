"""BeatNet's beat and downbeat network, its published weights run in numpy: a second opinion for the TCN.

The TCN of `beat_model` learned from MIDI renders and copies made to sound recorded; BeatNet
(Heydari, Cwitkowitz & Duan, ISMIR 2021) learned from recordings its authors' datasets annotate. Their
activations, averaged frame by frame, are decoded as one (`beats.track_learned`), so each
covers where the other hears less (docs/design/music.md has the choice and its measurement).

The network (BeatNet's "BDA", model 1 of its 1.1.3 wheel): per 20 ms frame, a convolution of
10 taps over the frame's 272 spectral values (2 channels, ReLU, max-pooling by 2), a linear
layer to 150, two causal LSTM layers of 150 cells and a linear layer to (beat, downbeat, no
beat), softmax. Its input (`features`) is its own: a magnitude spectrogram of a 64 ms window
every 20 ms at 22050 Hz through 24 logarithmic bands an octave from 30 Hz to 17 kHz, log(1 + x),
and its positive difference, made here with madmom-infer's processors (BSD), as BeatNet's
offline mode makes them with madmom's. The weights (`beatnet_weights.npz`, CC BY 4.0; their
notice is `beatnet_weights.LICENSE.txt`) are the wheel's, converted by
`python -m bench.convert_beatnet`; none of BeatNet's code is used.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from madmom_infer.audio.signal import FramedSignalProcessor, SignalProcessor
from madmom_infer.audio.spectrogram import (
    FilteredSpectrogramProcessor,
    LogarithmicSpectrogramProcessor,
    SpectrogramDifferenceProcessor,
)
from madmom_infer.audio.stft import ShortTimeFourierTransformProcessor
from madmom_infer.processors import SequentialProcessor

SR = 22050
HOP = int(0.020 * SR)  # 441 samples: 50 frames a second
WINDOW = int(0.064 * SR)
FPS = SR / HOP
WEIGHTS = Path(__file__).with_name("beatnet_weights.npz")
LAYERS = 2  # LSTM layers


def features(y: np.ndarray, sr: int = SR) -> np.ndarray:
    """(T, 272) the network's input at `FPS` frames a second: log-filtered magnitudes and their positive difference.

    Parameters
    ----------
    y : np.ndarray
        Mono samples at `SR` (the caller resamples).
    sr : int
        Must be `SR`.
    """
    if sr != SR:
        raise ValueError(f"BeatNet's features are computed at {SR} Hz, got {sr}; resample first")
    spectrum = SequentialProcessor((
        FramedSignalProcessor(frame_size=WINDOW, hop_size=HOP), ShortTimeFourierTransformProcessor(),
        FilteredSpectrogramProcessor(num_bands=24, fmin=30, fmax=17000, norm_filters=True),
        LogarithmicSpectrogramProcessor(mul=1, add=1),
        SpectrogramDifferenceProcessor(diff_ratio=0.5, positive_diffs=True, stack_diffs=np.hstack)))
    signal = SignalProcessor(num_channels=1, sample_rate=SR)(np.asarray(y, dtype=np.float32))
    return np.asarray(spectrum(signal), dtype=np.float32)


@numba.njit(cache=True)
def _lstm(gates_in: np.ndarray, w_hh: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """One LSTM layer over time from rest, its input's gate terms given (T, 4H) in PyTorch's order i, f, g, o."""
    cells = w_hh.shape[1]
    h = np.zeros(cells)
    c = np.zeros(cells)
    out = np.empty((gates_in.shape[0], cells))
    for t in range(gates_in.shape[0]):
        g = gates_in[t] + w_hh @ h
        i = 1.0 / (1.0 + np.exp(-g[:cells]))
        f = 1.0 / (1.0 + np.exp(-g[cells:2 * cells]))
        z = np.tanh(g[2 * cells:3 * cells])
        o = 1.0 / (1.0 + np.exp(-g[3 * cells:]))
        c = f * c + i * z
        h = o * np.tanh(c)
        out[t] = h
    return out


@dataclass
class BeatNetModel:
    """BeatNet's weights, by their PyTorch names (conv1, linear0, lstm.*_l0/_l1, linear)."""

    weights: dict[str, np.ndarray]

    def probabilities(self, X: np.ndarray) -> np.ndarray:
        """(T, 3) softmax of (beat, downbeat, no beat) per frame of `features`, the LSTM started from rest."""
        w = self.weights
        x = np.asarray(X, dtype=np.float32)
        taps = w["conv1.weight"][:, 0, :]  # (2, 10)
        windows = np.lib.stride_tricks.sliding_window_view(x, taps.shape[1], axis=1)
        conv = np.maximum(np.einsum("tpk,ck->tcp", windows, taps) + w["conv1.bias"][None, :, None], 0.0)
        half = conv.shape[2] // 2
        pooled = conv[:, :, :2 * half].reshape(len(x), conv.shape[1], half, 2).max(axis=3)
        h = pooled.reshape(len(x), -1) @ w["linear0.weight"].T + w["linear0.bias"]
        for layer in range(LAYERS):
            gates = h @ w[f"lstm.weight_ih_l{layer}"].T + w[f"lstm.bias_ih_l{layer}"] + w[f"lstm.bias_hh_l{layer}"]
            h = _lstm(np.ascontiguousarray(gates, dtype=np.float64),
                      np.ascontiguousarray(w[f"lstm.weight_hh_l{layer}"], dtype=np.float64))
        logits = h @ w["linear.weight"].T + w["linear.bias"]
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)

    def activations(self, y: np.ndarray, sr: int, frames: int, fps: float) -> np.ndarray:
        """(frames, 3) probabilities of (no beat, beat, downbeat) on another network's frames at `fps`.

        The order is `beat_model.BeatModel.activations`' so that the two average frame by frame;
        BeatNet's 50 frames a second are interpolated linearly (frame k of either centred at k hops).
        """
        p = self.probabilities(features(y, sr))
        own = np.arange(len(p)) / FPS
        there = np.arange(frames) / fps
        beat, down = (np.interp(there, own, p[:, k]) for k in (0, 1))
        return np.stack([np.clip(1.0 - beat - down, 0.0, 1.0), beat, down], axis=1)


@functools.lru_cache(maxsize=2)
def load(path: str | Path = WEIGHTS) -> BeatNetModel | None:
    """BeatNet's converted weights, or None where the file is absent (the TCN then decodes alone)."""
    path = Path(path)
    if not path.exists():
        return None
    with np.load(path) as f:
        return BeatNetModel({k: f[k].astype(np.float32) for k in f.files})
