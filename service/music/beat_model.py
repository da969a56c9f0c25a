"""A learned beat and downbeat activation: a small temporal convolutional network (TCN) over a
log-mel spectrogram, run in numpy, decoded by a dynamic Bayesian network over tempo and bar
position (madmom-infer's, BSD).

`features(y, sr)` is the network's input, shared by training (`service.learning.beat_training`)
and inference; `load()` gives the committed `BeatModel` or None; `model.activations(X)` the
per-frame probabilities of (no beat, beat, downbeat); `decode` the beats and downbeats. The
architecture follows the TCN beat trackers of Davies & Böck (2019) and Böck & Davies (2020):
dilated non-causal convolutions see tens of seconds either side of each frame, which is what
lets a tracker hold the phase through syncopation and choose the bar. docs/design/music.md
has the design; BENCHMARKS.md what it achieves.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import librosa
import numba
import numpy as np
from madmom_infer.features.downbeats import DBNDownBeatTrackingProcessor

SR = 22050
HOP = 256
FPS = SR / HOP
N_FFT = 2048
N_MELS = 64
FMIN, FMAX = 30.0, 11000.0
MODEL = Path(__file__).with_name("beat_model.npz")
MIN_BPM, MAX_BPM = 55.0, 240.0  # the decoder's tempo range (docs/design/music.md says why)


def features(y: np.ndarray, sr: int = SR) -> np.ndarray:
    """(2 * N_MELS, T) log-mel magnitudes and their positive time difference at `FPS` frames a second.

    Parameters
    ----------
    y : np.ndarray
        Mono samples at `SR` (the caller resamples).
    sr : int
        Must be `SR`.

    Returns
    -------
    np.ndarray
        float32, scaled by the song's loudest frame so that the level of a recording does not matter.
    """
    if sr != SR:
        raise ValueError(f"beat features are computed at {SR} Hz, got {sr}; resample first")
    S = librosa.feature.melspectrogram(y=np.asarray(y, np.float32), sr=sr, n_fft=N_FFT, hop_length=HOP,
                                       n_mels=N_MELS, fmin=FMIN, fmax=FMAX, power=1.0)
    S = np.log1p(100.0 * S / max(float(S.max()), 1e-8))
    flux = np.maximum(0.0, np.diff(S, axis=1, prepend=S[:, :1]))
    return np.concatenate([S, flux]).astype(np.float32)


def _conv(x: np.ndarray, w: np.ndarray, b: np.ndarray, dilation: int = 1) -> np.ndarray:
    """Non-causal 'same' 1-D convolution: x (C_in, T), w (C_out, C_in, K) -> (C_out, T)."""
    k = w.shape[2]
    pad = dilation * (k - 1) // 2
    xp = np.pad(x, ((0, 0), (pad, pad)))
    t = x.shape[1]
    out = np.einsum("oi,it->ot", w[:, :, 0], xp[:, :t])
    for j in range(1, k):
        out += w[:, :, j] @ xp[:, j * dilation:j * dilation + t]
    return out + b[:, None]


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


@dataclass(frozen=True)
class BeatModel:
    """The TCN's weights: an input convolution, residual dilated blocks, a 3-class output."""

    weights: dict[str, np.ndarray]
    blocks: int

    def activations(self, X: np.ndarray) -> np.ndarray:
        """(T, 3) probabilities of no beat, beat (not the bar's first) and downbeat per frame of `features`."""
        w = self.weights
        h = _elu(_conv(X, w["inp.weight"], w["inp.bias"]))
        for i in range(self.blocks):
            z = _elu(_conv(h, w[f"blocks.{i}.dil.weight"], w[f"blocks.{i}.dil.bias"], dilation=2 ** i))
            h = h + _conv(z, w[f"blocks.{i}.mix.weight"], w[f"blocks.{i}.mix.bias"])
        logits = _conv(h, w["out.weight"], w["out.bias"]).T
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)


def load(path: str | Path = MODEL) -> BeatModel | None:
    """The committed beat model, or None where none was trained (the rule-based tracker then serves)."""
    path = Path(path)
    if not path.exists():
        return None
    with np.load(path) as f:
        weights = {k: f[k].astype(np.float32) for k in f.files if k != "blocks"}
        blocks = int(f["blocks"])
    return BeatModel(weights, blocks)


@numba.njit(cache=True)
def _viterbi(states, pointers, log_probs, densities, om_pointers, initial):  # pragma: no cover (compiled)
    """The best path through a sparse HMM (CSR predecessors per state); backpointers as uint8 offsets."""
    frames, n = densities.shape[0], len(pointers) - 1
    prev = initial.copy()
    cur = np.empty(n)
    back = np.empty((frames, n), np.uint8)
    for t in range(frames):
        for s in range(n):
            best, arg = -np.inf, 0
            for j in range(pointers[s], pointers[s + 1]):
                v = prev[states[j]] + log_probs[j]
                if v > best:
                    best, arg = v, j - pointers[s]
            cur[s] = best + densities[t, om_pointers[s]]
            back[t, s] = arg
        prev, cur = cur, prev
    state = int(np.argmax(prev))
    log_p = prev[state]
    path = np.empty(frames, np.int64)
    for t in range(frames - 1, -1, -1):
        path[t] = state
        state = states[pointers[state] + back[t, state]]
    return path, log_p


def _fast_viterbi(hmm, observations):
    """madmom-infer's `HiddenMarkovModel.viterbi`, the same path, with its loop compiled."""
    tm, om = hmm.transition_model, hmm.observation_model
    if np.diff(tm.pointers).max() > 255:
        return type(hmm).viterbi(hmm, observations)
    with np.errstate(divide="ignore"):
        initial = np.log(hmm.initial_distribution)
    path, log_p = _viterbi(np.asarray(tm.states, np.int64), np.asarray(tm.pointers, np.int64),
                           np.asarray(tm.log_probabilities, float), np.asarray(om.log_densities(observations), float),
                           np.asarray(om.pointers, np.int64), initial)
    return path.astype(np.uint32), float(log_p)


@functools.lru_cache(maxsize=8)
def _decoder(min_bpm: float, max_bpm: float) -> DBNDownBeatTrackingProcessor:
    """The bar-pointer DBN for this tempo range (built once: its state space takes a while)."""
    dbn = DBNDownBeatTrackingProcessor(beats_per_bar=[3, 4], min_bpm=min_bpm, max_bpm=max_bpm, fps=FPS)
    for hmm in dbn.hmms:
        hmm.viterbi = functools.partial(_fast_viterbi, hmm)
    return dbn


def decode(act: np.ndarray, min_bpm: float = MIN_BPM, max_bpm: float = MAX_BPM) -> tuple[np.ndarray, np.ndarray]:
    """Beats and downbeats (s) from activations, by Viterbi over tempo and bar position (3/4 and 4/4 bars)."""
    out = _decoder(float(min_bpm), float(max_bpm))(np.clip(act[:, 1:], 1e-6, 1.0).astype(np.float64))
    if len(out) == 0:
        return np.zeros(0), np.zeros(0)
    return out[:, 0], out[out[:, 1] == 1, 0]
