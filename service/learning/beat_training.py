"""Training the beat and downbeat TCN of `service.music.beat_model` (torch, CPU).

`train(songs, config)` fits the network to songs with known beats and downbeats and returns
its weights as the numpy arrays `beat_model.BeatModel` runs; `save` writes them. The targets
are three classes per frame (no beat, beat, downbeat), each annotation widened to its two
neighbouring frames at half weight, as the published TCN trackers train; every epoch sees
each song stretched in time by a random factor, so that the network learns tempi the
songs do not hold. `recorded` turns a clean render into something nearer a recording (soft
clipping, compression, a tilted spectrum, a low-pass, noise), so that a model trained on MIDI
renders meets distorted guitars and a noise floor before it meets them in real songs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.signal import butter, lfilter, sosfilt
from torch import nn

from service.music import beat_model


@dataclass(frozen=True)
class BeatTrainConfig:
    channels: int = 24
    blocks: int = 10  # dilations 1 .. 2**(blocks-1) frames
    epochs: int = 40
    chunk: int = 1024  # frames per training window
    batch: int = 16
    lr: float = 2e-3
    dropout: float = 0.1
    stretch: tuple[float, float] = (0.8, 1.25)
    seed: int = 0


class Block(nn.Module):
    def __init__(self, channels: int, dilation: int, dropout: float):
        super().__init__()
        self.dil = nn.Conv1d(channels, channels, 5, padding=2 * dilation, dilation=dilation)
        self.mix = nn.Conv1d(channels, channels, 1)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        return x + self.mix(self.drop(nn.functional.elu(self.dil(x))))


class TCN(nn.Module):
    """The network `beat_model.BeatModel.activations` runs in numpy, layer for layer."""

    def __init__(self, inputs: int, config: BeatTrainConfig):
        super().__init__()
        self.inp = nn.Conv1d(inputs, config.channels, 3, padding=1)
        self.blocks = nn.ModuleList(Block(config.channels, 2 ** i, config.dropout) for i in range(config.blocks))
        self.out = nn.Conv1d(config.channels, 3, 1)
        self.drop = nn.Dropout(config.dropout)

    def forward(self, x):  # (B, F, T) -> (B, 3, T) logits
        h = self.drop(nn.functional.elu(self.inp(x)))
        for block in self.blocks:
            h = block(h)
        return self.out(h)


def targets(beats: np.ndarray, downbeats: np.ndarray, frames: int, fps: float = beat_model.FPS) -> np.ndarray:
    """(3, frames) soft class targets: a (down)beat's frame 1, its two neighbours 0.5."""
    y = np.zeros((3, frames), np.float32)
    down = set(np.round(np.asarray(downbeats) * fps).astype(int).tolist())
    for t in beats:
        f = int(round(t * fps))
        cls = 2 if {f - 1, f, f + 1} & down else 1
        for g, v in ((f - 1, 0.5), (f + 1, 0.5), (f, 1.0)):
            if 0 <= g < frames:
                y[cls, g] = max(y[cls, g], v)
    y[0] = np.clip(1.0 - y[1] - y[2], 0.0, 1.0)
    return y


def recorded(y: np.ndarray, sr: int, rng: np.random.Generator) -> np.ndarray:
    """A clean render as if recorded and produced: each effect applied with probability 1/2.

    Soft clipping by tanh after 6 to 24 dB of drive (distorted guitars, loud masters); a
    compressor whose gain follows a 50 ms envelope (the pumping that smears onsets); a spectral
    tilt of -6 to +6 dB per octave (one-pole filters); a low-pass at 2 to 8 kHz (old or
    cheap recordings); white and brown noise 10 to 35 dB below the signal. The result is
    scaled to the input's peak, so the features' level normalisation sees the same range.

    Parameters
    ----------
    y : np.ndarray
        Mono samples.
    sr : int
        Their rate.
    rng : np.random.Generator
        Chooses the effects and their settings.

    Returns
    -------
    np.ndarray
        float32 samples of the same length.
    """
    x = np.asarray(y, np.float64)
    peak = max(float(np.abs(x).max()), 1e-9)
    x = x / peak
    if rng.random() < 0.5:
        drive = 10 ** (rng.uniform(6, 24) / 20)
        x = np.tanh(drive * x) / np.tanh(drive)
    if rng.random() < 0.5:
        window = max(1, int(0.05 * sr))
        env = np.sqrt(np.convolve(x * x, np.ones(window) / window, mode="same")) + 1e-4
        ratio = rng.uniform(2, 8)
        x = x * (env / env.max()) ** (1 / ratio - 1)
    if rng.random() < 0.5:
        b, a = butter(1, rng.uniform(200, 2000) / (sr / 2), btype="high" if rng.random() < 0.5 else "low")
        x = x + rng.uniform(0.3, 1.0) * (lfilter(b, a, x) - x)
    if rng.random() < 0.5:
        x = sosfilt(butter(4, rng.uniform(2000, 8000) / (sr / 2), output="sos"), x)
    if rng.random() < 0.5:
        rms = float(np.sqrt(np.mean(x * x))) + 1e-9
        noise = rng.standard_normal(len(x))
        if rng.random() < 0.5:
            noise = np.cumsum(noise)
            noise -= np.convolve(noise, np.ones(2048) / 2048, mode="same")
        noise *= rms / (float(np.sqrt(np.mean(noise * noise))) + 1e-9) * 10 ** (-rng.uniform(10, 35) / 20)
        x = x + noise
    return (x / max(float(np.abs(x).max()), 1e-9) * peak).astype(np.float32)


def stretch(X: np.ndarray, Y: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """Features and targets played `factor` times slower (linear interpolation of the frames)."""
    n = int(X.shape[1] * factor)
    src = np.arange(n) / factor
    Xs = np.stack([np.interp(src, np.arange(X.shape[1]), row) for row in X]).astype(np.float32)
    Ys = np.zeros((3, n), np.float32)
    for cls in (1, 2):  # move each annotation peak, do not blur it
        peaks = np.flatnonzero(Y[cls] == 1.0)
        for f in np.round(peaks * factor).astype(int):
            for g, v in ((f - 1, 0.5), (f + 1, 0.5), (f, 1.0)):
                if 0 <= g < n:
                    Ys[cls, g] = max(Ys[cls, g], v)
    Ys[0] = np.clip(1.0 - Ys[1] - Ys[2], 0.0, 1.0)
    return Xs, Ys


def train(songs, config: BeatTrainConfig = BeatTrainConfig(), progress=print) -> dict[str, np.ndarray]:
    """Fit the TCN to `songs`: (features (F, T), beats (s), downbeats (s)) triples.

    Parameters
    ----------
    songs : list of (np.ndarray, np.ndarray, np.ndarray)
        `beat_model.features` of each song with its beat and downbeat times.
    config : BeatTrainConfig
        Network size, epochs, windows, learning rate, augmentation and seed.
    progress : callable
        Called with one line per epoch.

    Returns
    -------
    dict of np.ndarray
        The weights by name, with "blocks", ready for `save`.
    """
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    data = [(X, targets(b, d, X.shape[1])) for X, b, d in songs]
    net = TCN(data[0][0].shape[0], config)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.epochs)
    weight = torch.tensor([1.0, 4.0, 8.0])  # beats are a few frames in a hundred
    for epoch in range(config.epochs):
        net.train()
        windows = []
        for X, Y in data:
            Xs, Ys = stretch(X, Y, float(rng.uniform(*config.stretch)))
            for start in range(int(rng.integers(0, config.chunk // 2)), Xs.shape[1] - config.chunk // 4,
                               config.chunk):
                windows.append((Xs[:, start:start + config.chunk], Ys[:, start:start + config.chunk]))
        order = rng.permutation(len(windows))
        total = 0.0
        for i in range(0, len(order), config.batch):
            chunk = [windows[j] for j in order[i:i + config.batch]]
            n = max(x.shape[1] for x, _ in chunk)
            xb = torch.zeros(len(chunk), chunk[0][0].shape[0], n)
            yb = torch.zeros(len(chunk), 3, n)
            mask = torch.zeros(len(chunk), n)
            for k, (x, y) in enumerate(chunk):
                xb[k, :, :x.shape[1]] = torch.from_numpy(x)
                yb[k, :, :y.shape[1]] = torch.from_numpy(y)
                mask[k, :x.shape[1]] = 1.0
            logp = torch.log_softmax(net(xb), dim=1)
            loss = -((yb * logp * weight[None, :, None]).sum(1) * mask).sum() / mask.sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(chunk)
        sched.step()
        progress(f"epoch {epoch + 1}/{config.epochs}: loss {total / len(windows):.4f} ({len(windows)} windows)")
    net.eval()
    weights = {k: v.detach().numpy().astype(np.float32) for k, v in net.state_dict().items()}
    weights["blocks"] = np.array(config.blocks)
    return weights


def save(weights: dict[str, np.ndarray], path: str | Path = beat_model.MODEL) -> Path:
    """Write the weights where `beat_model.load` finds them."""
    path = Path(path)
    np.savez_compressed(path, **weights)
    return path
