"""Beat tracking: a learned beat and bar tracker, and the rule-based one it falls back to.

`track(y, sr)` returns a `BeatTrack`. With a committed model (`service.music.beat_model`)
it decodes the network's beat and downbeat activations (`track_learned`) and moves the
tempo into the range a dancer steps to (`dancer_level`). Without one, `track_rules`:
band onset fluxes (`onset_bands`), a smooth local tempo (`tempo_salience`, `tempo_curve`),
its metrical level (`metrical_level`), then librosa's DP places the beats (`dp_beats`).
Why each step: docs/design/music.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import librosa
import numpy as np
import scipy.ndimage

from service.music import beat_model

HOP = 512
N_FFT = 1024
BANDS_HZ = ((0.0, 180.0), (180.0, 3000.0), (3000.0, 11025.0))
TEMPO_RANGE = (30.0, 320.0)
BEAT_RANGE = (50.0, 240.0)
BINS_PER_OCTAVE = 36
LAG_SECONDS = -0.005  # added to every beat: cancels the uncorrected tracker's mean bias on bench/bench_beats.py songs
COMPRESSION = 10.0
TIGHTNESS = 400.0


TEMPO_HINT_RANGE = (30.0, 300.0)
SILENT = 1e-4  # peak amplitude below which a signal has no beats (-80 dBFS)
WEAK_END = 0.4  # end beats weaker than this share of the median activation are not the song's
HINT_SLACK = 1.2  # a hinted tempo may drift this factor either way
DANCER_RANGE = (70.0, 185.0)  # BPM a dancer steps to; outside it the double or the half is danced


@dataclass
class BeatTrack:
    """Tracked beats (s), their median tempo (BPM) and the local tempo curve (BPM per frame).

    `downbeat_index` is the index of the first beat that starts a bar where the tracker
    knows it (None: the analysis finds it), `downbeats` its bar lines; `method` names the tracker.
    """

    tempo: float
    beats: np.ndarray
    local_tempo: np.ndarray = field(repr=False)
    hop_length: int
    sr: int
    downbeat_index: int | None = None
    method: str = "rules"
    downbeats: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # bar lines (s), if known


def median_tempo(times: np.ndarray) -> float:
    """BPM of a beat sequence, robust to a few missed or extra beats: over spans of four beats."""
    span = min(4, len(times) - 1)
    return float(60.0 * span / np.median(times[span:] - times[:-span])) if span > 0 else 0.0


def curve_of(times: np.ndarray, frames: int, sr: int, hop_length: int = HOP) -> np.ndarray:
    """The local tempo (BPM per frame) that a beat sequence implies, held flat beyond its ends."""
    if len(times) < 2:
        return np.zeros(frames)
    mid = (times[1:] + times[:-1]) / 2
    return np.interp(librosa.frames_to_time(np.arange(frames), sr=sr, hop_length=hop_length), mid,
                     60.0 / np.diff(times))


def given(times: np.ndarray, samples: int, sr: int, hop_length: int = HOP) -> BeatTrack:
    """A `BeatTrack` of beat times someone gave (a DAW's, a click track's), not tracked."""
    times = np.asarray(times, dtype=float)
    frames = 1 + samples // hop_length
    return BeatTrack(tempo=median_tempo(times), beats=times, local_tempo=curve_of(times, frames, sr, hop_length),
                     hop_length=hop_length, sr=sr, method="given")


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


@functools.lru_cache(maxsize=1)
def learned_model() -> beat_model.BeatModel | None:
    """The committed beat model, loaded once per process (None where none is committed)."""
    return beat_model.load()


def track(y: np.ndarray, sr: int, tempo: float | None = None, method: str = "auto",
          dancer_level: bool = True) -> BeatTrack:
    """Beats of a mono signal, its tempo and, from the learned tracker, its bars.

    Parameters
    ----------
    y : np.ndarray
        (samples,) mono signal.
    sr : int
        Its sample rate.
    tempo : float, optional
        A tempo hint (BPM): the beats keep to it.
    method : {"auto", "learned", "rules"}
        "learned": the TCN of `service.music.beat_model` decoded over tempo and bar
        position; "rules": `track_rules`; "auto": the learned one when a model is
        committed, else the rules.
    dancer_level : bool
        Without a hint, move a tempo outside `DANCER_RANGE` to its double or half (see
        `dancer_level`).

    Returns
    -------
    BeatTrack
        The same input gives the same output.
    """
    if method not in ("auto", "learned", "rules"):
        raise ValueError(f"method must be 'auto', 'learned' or 'rules', got {method!r}")
    model = learned_model() if method != "rules" else None
    if method == "learned" and model is None:
        raise ValueError(f"no beat model at {beat_model.MODEL}: train one (python -m bench.train_beat_model) "
                         "or use method='rules'")
    if model is None:
        return track_rules(y, sr, tempo=tempo)
    return track_learned(y, sr, model, tempo=tempo, dancer=dancer_level and tempo is None)


def track_learned(y: np.ndarray, sr: int, model: beat_model.BeatModel, tempo: float | None = None,
                  dancer: bool = True, partner=None) -> BeatTrack:
    """Beats and bars from the learned activations, decoded by Viterbi over tempo and bar position.

    A `partner` (an object whose activations(y, sr, frames, fps) gives (frames, 3) probabilities
    in the TCN's order) has its activations averaged with the TCN's frame by frame before
    decoding: the benchmarks' way of trying a second network (bench/beatnet.py, docs/design/music.md).
    """
    y = np.asarray(y, dtype=np.float32)
    if len(y) < beat_model.N_FFT or not np.any(np.abs(y) > SILENT):  # the decoder would find a pulse in silence
        return BeatTrack(tempo=0.0, beats=np.zeros(0), local_tempo=np.zeros(1 + len(y) // HOP), hop_length=HOP,
                         sr=sr, method="learned")
    if sr != beat_model.SR:
        y, sr = librosa.resample(y, orig_sr=sr, target_sr=beat_model.SR), beat_model.SR
    act = model.activations(beat_model.features(y, sr))
    if partner is not None:
        act = 0.5 * (act + partner.activations(y, sr, len(act), beat_model.FPS))
    lo, hi = (tempo / HINT_SLACK, tempo * HINT_SLACK) if tempo else (beat_model.MIN_BPM, beat_model.MAX_BPM)
    times, downbeats = decode_strong(act, lo, hi)
    if dancer:
        times, downbeats = dancer_level(times, downbeats, act)
    frames = 1 + len(y) // HOP
    return BeatTrack(tempo=median_tempo(times) if len(times) > 1 else 0.0, beats=times,
                     local_tempo=curve_of(times, frames, sr), hop_length=HOP, sr=sr,
                     downbeat_index=bar_phase(times, downbeats), method="learned", downbeats=downbeats)


def decode_strong(act: np.ndarray, min_bpm: float, max_bpm: float) -> tuple[np.ndarray, np.ndarray]:
    """Beats and bar lines decoded within a tempo range, without the weak beats at either end (`strong_ends`)."""
    times, downbeats = beat_model.decode(act, min_bpm, max_bpm)
    times = strong_ends(times, act)
    if not len(times):
        return times, downbeats[:0]
    return times, downbeats[(downbeats >= times[0] - 1e-6) & (downbeats <= times[-1] + 1e-6)]


def strong_ends(times: np.ndarray, act: np.ndarray, share: float = WEAK_END) -> np.ndarray:
    """The beats without the weak ones at either end: the decoder carries its pulse into an intro's
    silence or a chord's decay, where the network hears no beat (activation below `share` of the median)."""
    if len(times) < 3:
        return times
    frames = np.clip(np.round(times * beat_model.FPS).astype(int), 0, len(act) - 1)
    strength = np.array([act[max(0, f - 2):f + 3, 1:].sum(axis=1).max() for f in frames])
    strong = np.flatnonzero(strength >= share * np.median(strength))
    return times[strong[0]:strong[-1] + 1] if len(strong) else times[:0]


def on_bar_lines(times: np.ndarray, downbeats: np.ndarray) -> np.ndarray:
    """Which beats are bar lines (the decoder gives both from the same frames, so they match exactly)."""
    return np.isin(np.round(times, 6), np.round(downbeats, 6))


def doubled(times: np.ndarray) -> np.ndarray:
    """The beats at twice the tempo: each period's midpoint added."""
    times = np.asarray(times, dtype=float)
    return np.sort(np.concatenate([times, (times[1:] + times[:-1]) / 2]))


def bar_phase(times: np.ndarray, downbeats: np.ndarray, beats_per_count: int = 4) -> int | None:
    """The phase (0..beats_per_count-1) of the first beat that is a bar line; None without bar lines."""
    on_bar = np.flatnonzero(on_bar_lines(times, downbeats))
    return int(on_bar[0] % beats_per_count) if len(on_bar) else None


def dancer_level(times: np.ndarray, downbeats: np.ndarray, act: np.ndarray | None = None,
                 bpm_range: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The beats and bar lines at the level a dancer steps to: a tempo above the range halved, below it doubled.

    Halving decodes the activations `act` again within the half tempo's range, so that the
    decoder chooses which half of the beats the slower pulse keeps, and its bars, from all
    the evidence: where the network hears the slow pulse (every other beat stronger) the
    fast decode's bar lines may sit on the weak half. Without activations, or where that
    decode finds no pulse, the half holding the most bar lines is kept. Doubling adds the
    midpoints. A song written at 200 BPM is danced at 100, one at 50 at 100.

    Parameters
    ----------
    times, downbeats : np.ndarray
        Beats and bar lines (s) as decoded.
    act : np.ndarray, optional
        The network's (T, 3) activations they were decoded from.
    bpm_range : (float, float), optional
        The dancer's range; `DANCER_RANGE` by default.

    Returns
    -------
    (np.ndarray, np.ndarray)
        The beats and bar lines to dance to.
    """
    lo, hi = bpm_range or DANCER_RANGE
    if len(times) < 4:
        return times, downbeats
    bpm = median_tempo(times)
    if bpm > hi and bpm / 2 >= lo / 1.2:
        if act is not None:
            slow, bars = decode_strong(act, bpm / 2 / HINT_SLACK, bpm / 2 * HINT_SLACK)
            if len(slow) >= 4:
                return slow, bars
        on_bar = on_bar_lines(times, downbeats)
        phase = int(np.argmax([on_bar[0::2].sum(), on_bar[1::2].sum()]))
        return times[phase::2], downbeats
    if bpm < lo and bpm * 2 <= hi * 1.2:
        return doubled(times), downbeats
    return times, downbeats


def track_rules(y: np.ndarray, sr: int, hop_length: int = HOP, tightness: float = TIGHTNESS,
                tempo: float | None = None) -> BeatTrack:
    """Beats of a mono signal and its tempo by the rule-based tracker; the same input gives the same output.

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
    tempo : float, optional
        A tempo hint (BPM): the beats keep to it instead of choosing the metrical level.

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
    if tempo is None:
        # A broad prior finds the dominant pulse; a narrow one around it keeps the path on one level.
        curve = tempo_curve(tempi, sal * octave_prior(tempi, 120.0, 1.0)[:, None])
        curve = tempo_curve(tempi, sal * octave_prior(tempi, float(np.median(curve)), 0.4)[:, None])
        curve = metrical_level(bands, envelope, curve, sr, hop_length, tightness)
    else:  # the animator's tempo, free to drift a little with the song
        curve = tempo_curve(tempi, sal * octave_prior(tempi, float(tempo), 0.1)[:, None])
    frames = dp_beats(envelope, curve, sr, hop_length, tightness)
    mid = midpoints(frames)
    low_mid = bands[0] + bands[1]
    if len(mid) > 4 and _peak_near(low_mid, mid).mean() > _peak_near(low_mid, frames).mean():
        frames = mid
    times = np.maximum(librosa.frames_to_time(frames, sr=sr, hop_length=hop_length) + LAG_SECONDS, 0.0)
    bpm = median_tempo(times) if len(times) > 1 else float(np.median(curve))
    return BeatTrack(tempo=bpm, beats=times, local_tempo=curve, hop_length=hop_length, sr=sr)
