"""Beat tracking: librosa's dynamic-programming tracker, fed a better onset envelope and tempo.

`track(y, sr)` returns a `BeatTrack`: band onset fluxes (`onset_bands`), a smooth local
tempo (`tempo_salience`, `tempo_curve`), its metrical level (`metrical_level`), then
librosa's DP places the beats (`dp_beats`). Why each step: docs/design/music.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import librosa
import numpy as np
import scipy.ndimage

HOP = 512
N_FFT = 1024
BANDS_HZ = ((0.0, 180.0), (180.0, 3000.0), (3000.0, 11025.0))
TEMPO_RANGE = (30.0, 320.0)
BEAT_RANGE = (50.0, 240.0)
BINS_PER_OCTAVE = 36
LAG_SECONDS = -0.005  # added to every beat: cancels the uncorrected tracker's mean bias on bench/bench_beats.py songs
COMPRESSION = 10.0
TIGHTNESS = 400.0


@dataclass
class BeatTrack:
    """Tracked beats (s), their median tempo (BPM) and the local tempo curve (BPM per frame)."""

    tempo: float
    beats: np.ndarray
    local_tempo: np.ndarray = field(repr=False)
    hop_length: int
    sr: int


def onset_bands(y: np.ndarray, sr: int, hop_length: int = HOP, n_fft: int = N_FFT) -> np.ndarray:
    """(3, T) spectral flux in the low, mid and high mel bands, each scaled to unit std.

    Frame t is at time t * hop_length. log1p compression (rather than dB) keeps quiet
    partials from counting as much as loud drums.
    """
    n_mels = 96
    if len(y) < n_fft:
        y = np.pad(y, (0, n_fft - len(y)))
    M = librosa.feature.melspectrogram(y=y, sr=sr, n_fft=n_fft, hop_length=hop_length, n_mels=n_mels,
                                       fmax=sr / 2, center=False)
    S = np.log1p(COMPRESSION * np.sqrt(M / (M.max() + 1e-12)))
    freqs = librosa.mel_frequencies(n_mels=n_mels, fmax=sr / 2)
    channels = [int(np.searchsorted(freqs, lo)) for lo, _ in BANDS_HZ] + [n_mels]
    env = librosa.onset.onset_strength_multi(S=S, sr=sr, hop_length=hop_length, n_fft=n_fft, center=False,
                                             channels=channels)
    # Uncentred frame t covers samples [t*hop, t*hop + n_fft): put the flux at the frame's centre.
    env = np.pad(env, ((0, 0), (n_fft // (2 * hop_length), 0)))
    floor = scipy.ndimage.median_filter(env, size=(1, int(round(0.5 * sr / hop_length)) | 1), mode="nearest")
    env = np.maximum(env - floor, 0.0)
    env /= env.std(axis=1, keepdims=True) + 1e-9
    return env


def accent(bands: np.ndarray, weights=(1.0, 1.0, 0.5)) -> np.ndarray:
    """One accent envelope from the band fluxes."""
    return np.tensordot(np.asarray(weights), bands, axes=1)


def tempo_axis(bins_per_octave: int = BINS_PER_OCTAVE, tempo_range=TEMPO_RANGE) -> np.ndarray:
    """Log-spaced tempo grid (BPM)."""
    lo, hi = tempo_range
    n = int(np.floor(bins_per_octave * np.log2(hi / lo))) + 1
    return lo * 2.0 ** (np.arange(n) / bins_per_octave)


def tempo_salience(envelope: np.ndarray, sr: int, hop_length: int = HOP, win_seconds: float = 6.0,
                   harmonics: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(tempi, salience[n_tempi, T]): local autocorrelation tempogram on a log-tempo axis.

    The salience of a tempo adds the autocorrelation at 1..`harmonics` times its period,
    so that a pulse whose multiples also repeat wins over a faster subdivision.
    """
    win = int(round(win_seconds * sr / hop_length))
    tg = librosa.feature.tempogram(onset_envelope=envelope, sr=sr, hop_length=hop_length, win_length=win, norm=None)
    tg = np.maximum(tg, 0.0)
    tempi = tempo_axis()
    lags = 60.0 * sr / (hop_length * tempi)
    sal = np.zeros((len(tempi), tg.shape[1]))
    for k in range(1, harmonics + 1):
        lag_k = np.minimum(k * lags, win - 1)
        lo = np.floor(lag_k).astype(int)
        frac = (lag_k - lo)[:, None]
        sal += (1 - frac) * tg[lo] + frac * tg[np.minimum(lo + 1, win - 1)]
    sal /= sal.max(axis=0, keepdims=True) + 1e-9
    return tempi, sal


def tempo_curve(tempi: np.ndarray, salience: np.ndarray, jump_prob: float = 1e-4, width: int = 3) -> np.ndarray:
    """The most likely smooth tempo path (BPM per frame) through the salience (Viterbi).

    Tempo moves by at most `width` log-tempo bins per frame, except for rare jumps
    (step changes) anywhere on the axis.
    """
    n = len(tempi)
    trans = librosa.sequence.transition_local(n, 2 * width + 1, window="triangle")
    trans = (1 - jump_prob) * trans + jump_prob / n
    prob = salience ** 2 + 1e-3
    prob /= prob.sum(axis=0, keepdims=True)
    path = librosa.sequence.viterbi(prob, trans)
    return tempi[path]


def octave_prior(tempi: np.ndarray, center: float, octaves: float) -> np.ndarray:
    """Log-normal weight of each tempo around `center` BPM, std in octaves."""
    return np.exp(-0.5 * (np.log2(tempi / center) / octaves) ** 2)


def dp_beats(envelope: np.ndarray, bpm: np.ndarray, sr: int, hop_length: int = HOP, tightness: float = TIGHTNESS) -> np.ndarray:
    """Beat frames from librosa's dynamic program, following a per-frame tempo."""
    _, frames = librosa.beat.beat_track(onset_envelope=envelope, sr=sr, hop_length=hop_length, bpm=bpm,
                                        tightness=tightness, units="frames")
    return frames


def _peak_near(envelope: np.ndarray, frames: np.ndarray, radius: int = 1) -> np.ndarray:
    """The envelope's maximum within `radius` frames of each frame."""
    idx = np.clip(frames[:, None] + np.arange(-radius, radius + 1)[None, :], 0, len(envelope) - 1)
    return envelope[idx].max(axis=1)


def midpoints(frames: np.ndarray) -> np.ndarray:
    """Frames halfway between consecutive beats."""
    return np.round(0.5 * (frames[1:] + frames[:-1])).astype(int)


def subdivision_ratio(bands: np.ndarray, frames: np.ndarray) -> float:
    """How strongly the points halfway between beats are accented, relative to the beats.

    The largest ratio over the bands: a backbeat snare or a four-on-the-floor kick
    between the beats of a candidate level makes it about 1, meaning the pulse is twice
    as fast; eighth-note hats and bass under the true beat give clearly less.
    """
    if len(frames) < 4:
        return 0.0
    on = np.array([_peak_near(b, frames[1:-1]).mean() for b in bands])
    mid = np.array([_peak_near(b, midpoints(frames)[1:]).mean() for b in bands])
    return float(np.max(mid / (on + 1e-3)))


def faster_threshold(bpm: float) -> float:
    """Subdivision ratio needed to prefer a level of this tempo over half of it.

    A tempo prior in disguise: up to 140 BPM the halfway points need 70% of the beats'
    accent; above, the bar rises with the square of the tempo, since a fast pulse is
    more often a subdivision than the beat one dances to.
    """
    return 0.7 * max(1.0, bpm / 140.0) ** 2


def tempo_segments(curve: np.ndarray, sr: int, hop_length: int = HOP, jump_octaves: float = 0.15,
                   min_seconds: float = 4.0) -> list[slice]:
    """Split the tempo curve where it jumps (a step change) into stretches of steady or gliding tempo."""
    w = max(1, int(round(0.5 * sr / hop_length)))
    lt = np.log2(curve)
    change = np.abs(lt[w:] - lt[:-w])
    cuts = []
    t = 0
    while t < len(change):
        if change[t] > jump_octaves:
            end = t
            while end < len(change) and change[end] > jump_octaves:
                end += 1
            cuts.append(t + w // 2 + int(np.argmax(change[t:end])))
            t = end
        else:
            t += 1
    min_frames = int(min_seconds * sr / hop_length)
    kept = [0]
    for e in cuts:
        if e - kept[-1] >= min_frames and len(curve) - e >= min_frames:
            kept.append(e)
    kept.append(len(curve))
    return [slice(a, b) for a, b in zip(kept[:-1], kept[1:])]


def metrical_level(bands: np.ndarray, envelope: np.ndarray, curve: np.ndarray, sr: int, hop_length: int = HOP,
                   tightness: float = TIGHTNESS) -> np.ndarray:
    """Scale each stretch of the tempo curve to the beat level (powers of two).

    Per stretch between step changes, start from the slowest level of at least 50 BPM
    and move to twice the tempo while the points between the beats are accented nearly
    as much as the beats themselves (`subdivision_ratio` above `faster_threshold`).
    """
    levels: dict[int, np.ndarray] = {}

    def frames_at(k: int) -> np.ndarray:
        if k not in levels:
            levels[k] = dp_beats(envelope, curve * 2.0 ** k, sr, hop_length, tightness)
        return levels[k]

    scaled = curve.copy()
    for seg in tempo_segments(curve, sr, hop_length):
        med = float(np.median(curve[seg]))
        k = 0
        while med * 2.0 ** (k - 1) >= BEAT_RANGE[0]:
            k -= 1
        while med * 2.0 ** k > BEAT_RANGE[1]:
            k -= 1
        while med * 2.0 ** (k + 1) <= BEAT_RANGE[1]:
            fr = frames_at(k)
            fr = fr[(fr >= seg.start) & (fr < seg.stop)]
            if subdivision_ratio(bands, fr) < faster_threshold(med * 2.0 ** (k + 1)):
                break
            k += 1
        scaled[seg] = curve[seg] * 2.0 ** k
    return scaled


def track(y: np.ndarray, sr: int, hop_length: int = HOP, tightness: float = TIGHTNESS) -> BeatTrack:
    """Beats of a mono signal and its tempo; the same input gives the same output.

    Parameters
    ----------
    y : np.ndarray
        (samples,) mono signal.
    sr : int
        Its sample rate; the tracker is calibrated at 22050 Hz.
    hop_length : int
        Samples between onset frames.
    tightness : float
        librosa's: how strongly the DP keeps to the local tempo (higher holds the phase
        through breaks and syncopated bars).

    Returns
    -------
    BeatTrack
        Beat times (s, increasing), the median tempo (BPM) and the local tempo curve; no
        beats and tempo 0 for a signal without onsets.
    """
    y = np.asarray(y, dtype=np.float32)
    bands = onset_bands(y, sr, hop_length)
    envelope = accent(bands)
    if not np.any(envelope > 0):
        return BeatTrack(tempo=0.0, beats=np.zeros(0), local_tempo=np.zeros(len(envelope)), hop_length=hop_length, sr=sr)
    tempi, sal = tempo_salience(envelope, sr, hop_length)
    # A broad prior finds the dominant pulse; a narrow one around it keeps the path on one level.
    curve = tempo_curve(tempi, sal * octave_prior(tempi, 120.0, 1.0)[:, None])
    curve = tempo_curve(tempi, sal * octave_prior(tempi, float(np.median(curve)), 0.4)[:, None])
    curve = metrical_level(bands, envelope, curve, sr, hop_length, tightness)
    frames = dp_beats(envelope, curve, sr, hop_length, tightness)
    mid = midpoints(frames)
    low_mid = bands[0] + bands[1]
    if len(mid) > 4 and _peak_near(low_mid, mid).mean() > _peak_near(low_mid, frames).mean():
        frames = mid
    times = np.maximum(librosa.frames_to_time(frames, sr=sr, hop_length=hop_length) + LAG_SECONDS, 0.0)
    span = min(4, len(times) - 1)
    tempo = float(60.0 * span / np.median(times[span:] - times[:-span])) if span > 0 else float(np.median(curve))
    return BeatTrack(tempo=tempo, beats=times, local_tempo=curve, hop_length=hop_length, sr=sr)
