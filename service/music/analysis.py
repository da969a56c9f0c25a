"""Music analysis: from a song to beats, eight-counts, a melody line, octave power and sections.

`analyze(path_or_audio)` returns a `MusicAnalysis`; `load_audio` reads and checks a song
file; `read_beats` reads an animator's beat times. Following the thesis (§4.1.3): beats by dynamic programming (`service.music.beats`),
constant-Q power per octave, a melody line from the onset strength, Laplacian
segmentation into sections, and eight-counts. The recipe is in docs/design/music.md.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import librosa
import numpy as np
import scipy.linalg
import scipy.ndimage
import scipy.sparse.csgraph
import sklearn.cluster
import sklearn.metrics
import soundfile as sf

from service.music import beats as beat_tracker

SR = 22050
HOP = beat_tracker.HOP
FMIN = librosa.note_to_hz("C1")
N_OCTAVES = 7
# The project's one definition of an eight-count: 8 half-beats, so 4 beats (seed §4.1.3, "grouping 8
# half-beats into a count"); the melody line is sampled at half-beats, 8 per count.
BEATS_PER_COUNT = 4
HALF_BEATS_PER_COUNT = 2 * BEATS_PER_COUNT
SILENCE_PEAK = 1e-4  # -80 dBFS
MIN_SEGMENT_BEATS = 16
DOWNBEAT_LOW_WEIGHT = 0.25  # kicks also fall on beat 3 and off-beats; chord changes mark bars better
MAX_SECTIONS = 8
SILHOUETTE_SHARE = 0.9  # take the most section types whose silhouette is this close to the best
FORMATS = "wav, flac, ogg or mp3"


class AudioError(ValueError):
    """A song that cannot be analysed; the message names the problem and what to do."""


@dataclass
class MusicAnalysis:
    """Everything the dance layer needs to know about a song (times in seconds).

    `octave_power[o, b]` is the constant-Q power of octave o (C1-B1 up to C7-B7) over
    beat b, in dB relative to the loudest octave and beat, mapped from [-80, 0] dB to
    [0, 1]. `segments[b]` is the section label of beat b; equal labels mean similar
    sections (a repeated chorus shares its label).
    """

    duration: float
    tempo: float
    beats: np.ndarray
    downbeat_index: int
    eight_counts: np.ndarray
    count_beats: np.ndarray
    melody_line: np.ndarray
    octave_power: np.ndarray
    segments: np.ndarray
    segment_bounds: list[tuple[float, float, int]]
    half_beat_melody: np.ndarray = field(default=None, repr=False)  # (2B,) melody at beats and midpoints
    beat_source: str = "learned tracker"  # or "rule-based tracker", either with ", tempo hint N BPM", or "file"
    uncovered: list[tuple[float, float, str]] = field(default_factory=list)  # music with no count, and why

    def count_segment(self) -> np.ndarray:
        """(P,) section label of each eight-count: the label most of its beats have."""
        return np.array([np.bincount(self.segments[a:b]).argmax() for a, b in self.count_beats], dtype=int)

    def count_melody(self) -> np.ndarray:
        """(P, 8) melody line at each eight-count's 8 half-beats."""
        half = self.half_beat_melody
        if half is None:
            idx = np.arange(len(self.beats))
            half = np.interp(np.arange(2 * len(self.beats)) / 2.0, idx, self.melody_line)
        out = np.zeros((len(self.count_beats), HALF_BEATS_PER_COUNT))
        for p, (a, _) in enumerate(self.count_beats):
            out[p] = half[2 * a: 2 * a + HALF_BEATS_PER_COUNT]
        return out

    def to_dict(self) -> dict:
        """JSON-ready plain lists and numbers."""
        return {
            "duration": float(self.duration),
            "tempo": float(self.tempo),
            "beats": [float(t) for t in self.beats],
            "downbeat_index": int(self.downbeat_index),
            "eight_counts": [[float(a), float(b)] for a, b in self.eight_counts],
            "count_beats": [[int(a), int(b)] for a, b in self.count_beats],
            "melody_line": [float(m) for m in self.melody_line],
            "count_melody": [[float(m) for m in row] for row in self.count_melody()],
            "octave_power": [[float(v) for v in row] for row in self.octave_power],
            "segments": [int(s) for s in self.segments],
            "count_segments": [int(s) for s in self.count_segment()],
            "segment_bounds": [[float(a), float(b), int(lab)] for a, b, lab in self.segment_bounds],
            "beat_source": self.beat_source,
            "uncovered": [{"start": round(float(a), 3), "end": round(float(b), 3), "why": why}
                          for a, b, why in self.uncovered],
        }


# ---------------------------------------------------------------- loading


def wav_truncated(path: Path) -> bool:
    """True when a RIFF/WAVE file's data chunk claims more bytes than the file holds."""
    with open(path, "rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return False
        size = path.stat().st_size
        while True:
            chunk = f.read(8)
            if len(chunk) < 8:
                return True  # no data chunk before the end of the file
            cid, n = chunk[:4], struct.unpack("<I", chunk[4:])[0]
            if cid == b"data":
                return n not in (0, 0xFFFFFFFF) and f.tell() + n > size
            f.seek(n + (n & 1), 1)


def load_audio(path: str | Path, sr: int = SR) -> tuple[np.ndarray, int]:
    """Mono float32 samples at `sr` from a wav, flac, ogg or mp3 file.

    Raises AudioError for a missing file, a file that is not audio, an empty, truncated
    or corrupt file, and silence.
    """
    path = Path(path)
    if not path.exists():
        raise AudioError(f"audio file not found: {path}; check the path")
    if not path.is_file():
        raise AudioError(f"{path} is not a file; give the path of a {FORMATS} file")
    if path.stat().st_size == 0:
        raise AudioError(f"{path} is empty (0 bytes); export or copy the song again")
    try:
        info = sf.info(str(path))
        y, file_sr = sf.read(str(path), dtype="float32", always_2d=True)
    except (sf.LibsndfileError, RuntimeError) as e:
        raise AudioError(f"cannot decode {path} as audio ({e}); it must be a complete {FORMATS} file, "
                         "re-export or convert it") from None
    if wav_truncated(path) or (info.frames > 0 and len(y) < 0.99 * info.frames):
        raise AudioError(f"{path} is truncated: the file ends before the audio its header announces; "
                         "copy or export it again")
    if len(y) == 0:
        raise AudioError(f"{path} holds no audio samples; export the song again")
    return _prepare(y.T, file_sr, sr, str(path))


def _prepare(y: np.ndarray, sr_in: int, sr: int, name: str) -> tuple[np.ndarray, int]:
    """Mono, resampled, checked for non-finite samples and silence."""
    y = np.asarray(y, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=0)
    if y.ndim != 1 or len(y) == 0:
        raise AudioError(f"{name}: expected a 1-D (or channels x samples) signal, got shape {np.shape(y)}")
    if not np.all(np.isfinite(y)):
        raise AudioError(f"{name} contains NaN or infinite samples; the file is corrupt, export it again")
    if np.max(np.abs(y)) < SILENCE_PEAK:
        raise AudioError(f"{name} is silent (peak below -80 dBFS); check the export or the volume")
    if sr_in != sr:
        y = librosa.resample(y, orig_sr=sr_in, target_sr=sr)
    return y.astype(np.float32), sr


# ---------------------------------------------------------------- features


def beat_sync(X: np.ndarray, beat_frames: np.ndarray, aggregate=np.mean) -> np.ndarray:
    """(..., B) aggregate of X over each beat, from its frame to the next beat's (the last to the end)."""
    T = X.shape[-1]
    starts = np.clip(beat_frames, 0, T - 1)
    stops = np.append(starts[1:], T)
    slices = [slice(a, max(b, a + 1)) for a, b in zip(starts, stops)]
    return librosa.util.sync(X, slices, aggregate=aggregate)


def octave_power(C_power: np.ndarray, beat_frames: np.ndarray) -> np.ndarray:
    """(N_OCTAVES, B) constant-Q power per octave averaged over each beat, dB mapped to [0, 1]."""
    per_octave = C_power.reshape(N_OCTAVES, 12, -1).sum(axis=1)
    synced = beat_sync(per_octave, beat_frames)
    db = librosa.power_to_db(synced, ref=np.max(synced) + 1e-20, top_db=80.0)
    return np.clip((db + 80.0) / 80.0, 0.0, 1.0)


def melody_curve(onset: np.ndarray, beats: np.ndarray, sr: int, hop_length: int = HOP) -> np.ndarray:
    """(2B,) onset strength, Gaussian-smoothed over about a quarter beat, at beats and midpoints, in [0, 1]."""
    period = float(np.median(np.diff(beats))) if len(beats) > 1 else 0.5
    smooth = scipy.ndimage.gaussian_filter1d(onset.astype(float), sigma=max(1.0, 0.25 * period * sr / hop_length))
    times = np.empty(2 * len(beats))
    times[0::2] = beats
    times[1::2] = beats + 0.5 * np.diff(np.append(beats, beats[-1] + period))
    frame_times = librosa.frames_to_time(np.arange(len(smooth)), sr=sr, hop_length=hop_length)
    values = np.interp(times, frame_times, smooth)
    top = np.percentile(smooth, 99.5)
    return np.clip(values / top, 0.0, 1.0) if top > 0 else np.zeros_like(values)


def downbeat_phase(low_onset: np.ndarray, chroma: np.ndarray, beat_frames: np.ndarray) -> int:
    """Beat index (0-3) on which bars most likely start.

    Bar starts carry the chord changes and the kick: per phase of the 4-beat grouping,
    average the z-scored chroma change into each beat plus a quarter of its z-scored
    low-band onset (kicks alone cannot tell beat 1 from beat 3).
    """
    n = len(beat_frames)
    if n < 2 * BEATS_PER_COUNT:
        return 0
    low = low_onset[np.clip(beat_frames[:, None] + np.arange(-1, 2), 0, len(low_onset) - 1)].max(axis=1)
    synced = librosa.util.normalize(beat_sync(chroma, beat_frames, np.median), axis=0)
    change = np.concatenate([[0.0], 1.0 - np.sum(synced[:, 1:] * synced[:, :-1], axis=0)])

    def z(x):
        return (x - x.mean()) / (x.std() + 1e-9)

    evidence = DOWNBEAT_LOW_WEIGHT * z(low) + z(change)
    scores = [evidence[p::BEATS_PER_COUNT].mean() for p in range(BEATS_PER_COUNT)]
    return int(np.argmax(scores))


def laplacian_segments(C_db: np.ndarray, mfcc: np.ndarray, beat_frames: np.ndarray, seed: int = 0,
                       max_sections: int = MAX_SECTIONS) -> np.ndarray:
    """(B,) section label per beat by Laplacian segmentation (McFee & Ellis 2014, librosa's recipe).

    The number of section types (2..max_sections) is the largest whose clustering of the
    Laplacian eigenvectors has a silhouette within 10% of the best one (silhouette alone
    favours 2, which often lumps verse and chorus together). Beats that recur nowhere (an
    outro's decay) are left out of the clustering and join the nearest section: their
    eigenvector would otherwise set them apart and lump the rest together. Labels are
    numbered in order of first appearance.
    """
    n = len(beat_frames)
    if n < MIN_SEGMENT_BEATS:
        return np.zeros(n, dtype=int)
    Csync = beat_sync(C_db, beat_frames, np.median)
    R = librosa.segment.recurrence_matrix(Csync, width=3, mode="affinity", sym=True)
    Rf = librosa.segment.timelag_filter(scipy.ndimage.median_filter)(R, size=(1, 7))
    Msync = beat_sync(mfcc, beat_frames)
    path_distance = np.sum(np.diff(Msync, axis=1) ** 2, axis=0)
    path_sim = np.exp(-path_distance / (np.median(path_distance) + 1e-12))
    R_path = np.diag(path_sim, k=1) + np.diag(path_sim, k=-1)
    deg_path, deg_rec = R_path.sum(axis=1), Rf.sum(axis=1)
    mu = deg_path.dot(deg_path + deg_rec) / np.sum((deg_path + deg_rec) ** 2)
    A = mu * Rf + (1 - mu) * R_path
    recurs = deg_rec > 0
    if MIN_SEGMENT_BEATS <= recurs.sum() < n:  # beats that recur nowhere join the nearest section that does
        inner = _cluster(A[np.ix_(recurs, recurs)], seed, max_sections)
        kept = np.flatnonzero(recurs)
        return _first_appearance(inner[np.abs(np.arange(n)[:, None] - kept[None, :]).argmin(axis=1)])
    return _first_appearance(_cluster(A, seed, max_sections))


def _first_appearance(labels: np.ndarray) -> np.ndarray:
    _, first = np.unique(labels, return_index=True)
    order = {lab: i for i, lab in enumerate(labels[np.sort(first)])}
    return np.array([order[lab] for lab in labels], dtype=int)


def _cluster(A: np.ndarray, seed: int, max_sections: int) -> np.ndarray:
    """(B,) labels from a beat affinity matrix: its Laplacian's eigenvectors clustered (see `laplacian_segments`)."""
    n = len(A)
    L = scipy.sparse.csgraph.laplacian(A, normed=True)
    evals, evecs = scipy.linalg.eigh(L)
    evecs = scipy.ndimage.median_filter(evecs, size=(9, 1))
    norm = np.cumsum(evecs ** 2, axis=1) ** 0.5
    candidates = []
    for k in range(2, min(max_sections, n // 8) + 1):
        X = evecs[:, :k] / (norm[:, k - 1: k] + 1e-12)
        labels = sklearn.cluster.KMeans(n_clusters=k, n_init=10, random_state=seed).fit_predict(X)
        if len(np.unique(labels)) > 1:
            candidates.append((sklearn.metrics.silhouette_score(X, labels), labels))
    if not candidates:
        return np.zeros(n, dtype=int)
    top = max(score for score, _ in candidates)
    return [lab for score, lab in candidates if score >= SILHOUETTE_SHARE * top][-1]


def segment_bounds(segments: np.ndarray, beats: np.ndarray, end: float) -> list[tuple[float, float, int]]:
    """Runs of equal labels as (start s, end s, label); the last run ends at `end`."""
    starts = np.flatnonzero(np.diff(segments, prepend=-1))
    stops = list(starts[1:]) + [None]
    return [(float(beats[a]), float(beats[b]) if b is not None else float(end), int(segments[a]))
            for a, b in zip(starts, stops)]


def eight_counts(beats: np.ndarray, downbeat_index: int, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Whole counts of 4 beats from the downbeat: (P, 2) start/end times and (P, 2) beat ranges.

    A count ends where the next beat starts; the last one, with no next beat, ends one
    beat period after its fourth beat, and is kept only if that is within the song.
    """
    spans, ranges = [], []
    i = downbeat_index
    while i + BEATS_PER_COUNT <= len(beats):
        j = i + BEATS_PER_COUNT
        stop = beats[j] if j < len(beats) else beats[j - 1] + (beats[j - 1] - beats[j - 2])
        if stop > duration + 1e-6:
            break
        spans.append((beats[i], stop))
        ranges.append((i, j))
        i = j
    return np.array(spans, dtype=float).reshape(-1, 2), np.array(ranges, dtype=int).reshape(-1, 2)


def read_beats(path: str | Path) -> np.ndarray:
    """Beat times (s) from a file: a JSON list (or an object with "beats"), or one time a line.

    Lines may carry more after the time (a DAW's or Audacity's label export: the first
    number is taken); blank lines and lines starting with '#' are skipped.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise AudioError(f"cannot read the beats file {path}: {e}; give a text file of beat times in seconds") from None
    if text.lstrip().startswith(("[", "{")):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise AudioError(f"{path}: not valid JSON ({e}); give a list of beat times in seconds") from None
        data = data.get("beats") if isinstance(data, dict) else data
        if not isinstance(data, list) or not all(isinstance(t, (int, float)) and not isinstance(t, bool)
                                                 for t in data):
            raise AudioError(f"{path}: expected a JSON list of beat times in seconds (or {{\"beats\": [...]}})")
        return np.asarray(data, dtype=float)
    times = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            times.append(float(line.replace(",", " ").split()[0]))
        except ValueError:
            raise AudioError(f"{path}, line {n}: {line[:40]!r} does not start with a time in seconds") from None
    return np.asarray(times, dtype=float)


def check_beats(beats: np.ndarray, duration: float) -> np.ndarray:
    """Beats an animator gave: finite, increasing, inside the song and enough for one eight-count."""
    beats = np.asarray(beats, dtype=float).ravel()
    if not np.all(np.isfinite(beats)):
        raise AudioError("the beat times must be numbers of seconds; found NaN or infinity")
    if len(beats) < BEATS_PER_COUNT + 1:
        raise AudioError(f"{len(beats)} beat times are too few: one eight-count needs {BEATS_PER_COUNT + 1}")
    if np.any(np.diff(beats) <= 0):
        i = int(np.flatnonzero(np.diff(beats) <= 0)[0])
        raise AudioError(f"beat times must increase: beat {i + 2} ({beats[i + 1]:.3f} s) is not after beat {i + 1} "
                         f"({beats[i]:.3f} s)")
    if beats[0] < 0 or beats[-1] > duration + 0.5:
        raise AudioError(f"beat times must lie inside the song (0-{duration:.1f} s); "
                         f"they run from {beats[0]:.3f} to {beats[-1]:.3f} s")
    return beats


ADJUSTMENTS = ("shift_half_beat", "double_tempo", "halve_tempo", "replace")


def adjust_beats(beats: np.ndarray, adjustment: str, replacement=None, duration: float | None = None) -> np.ndarray:
    """The beat grid after an animator's correction.

    "shift_half_beat" moves every beat to the middle of its period (a tracker locked to
    the off-beat); "double_tempo" adds the midpoints; "halve_tempo" keeps every other
    beat from the first; "replace" takes `replacement` as it is (checked by `check_beats`).
    """
    beats = np.asarray(beats, dtype=float)
    if adjustment == "replace":
        return check_beats(np.asarray(replacement if replacement is not None else [], dtype=float),
                           duration if duration is not None else float("inf"))
    if adjustment not in ADJUSTMENTS:
        raise AudioError(f"unknown beat adjustment {adjustment!r}; use one of {', '.join(ADJUSTMENTS)}")
    if len(beats) < 2:
        raise AudioError("there are too few beats to adjust; replace them instead")
    mids = (beats[1:] + beats[:-1]) / 2
    if adjustment == "shift_half_beat":
        after = beats[-1] + (beats[-1] - beats[-2]) / 2
        out = np.concatenate([mids, [after]] if duration is None or after <= duration else [mids])
    elif adjustment == "double_tempo":
        out = beat_tracker.doubled(beats)
    else:
        out = beats[0::2]
    return out


def music_span(y: np.ndarray, sr: int, floor_db: float = -40.0) -> tuple[float, float]:
    """Where the music plays: from the first to the last 50 ms frame within `floor_db` of the loudest."""
    frame = max(1, int(0.05 * sr))
    rms = librosa.feature.rms(y=y, frame_length=frame, hop_length=frame, center=False)[0]
    if len(rms) == 0 or rms.max() <= 0:
        return 0.0, len(y) / sr
    loud = np.flatnonzero(rms >= rms.max() * 10 ** (floor_db / 20))
    return float(loud[0] * frame / sr), float(min(len(y) / sr, (loud[-1] + 1) * frame / sr))


def uncovered(spans: np.ndarray, beats: np.ndarray, music: tuple[float, float],
              min_seconds: float = 0.5) -> list[tuple[float, float, str]]:
    """The stretches of music that no eight-count covers (longer than `min_seconds`), each with its reason."""
    start, end = music
    out = []
    first, last = (spans[0, 0], spans[-1, 1]) if len(spans) else (end, end)
    if first - start > min_seconds:
        before = int(np.sum(beats < first - 1e-6))
        why = (f"{before} beat(s) before the first downbeat: too few for an eight-count" if before
               else "no beat before the first eight-count")
        out.append((start, float(first), why))
    if end - last > min_seconds:
        after = int(np.sum(beats >= last - 1e-6))
        why = (f"{after} beat(s) after the last whole eight-count: too few for another" if after
               else "no beat after the last eight-count")
        out.append((float(last), end, why))
    return out


# ---------------------------------------------------------------- analysis


def analyze(path_or_audio, sr: int | None = None, seed: int = 0, tempo: float | None = None,
            beats: np.ndarray | None = None, first_bar: float | None = None) -> MusicAnalysis:
    """Analyse a song file or samples; the same input and seed give the same analysis.

    Parameters
    ----------
    path_or_audio : str or Path or np.ndarray
        A wav, flac, ogg or mp3 file, or samples: (samples,), (channels, samples) or
        (samples, channels).
    sr : int, optional
        The samples' rate; required with samples, ignored with a path. Everything is
        computed at `SR` (22050 Hz); other rates are resampled.
    seed : int
        Seed of the segmentation's k-means.
    tempo : float, optional
        A tempo hint (BPM) from the animator: the tracker keeps to it (or to its half or
        double where that is what the song plays).
    beats : np.ndarray, optional
        Beat times (s) to use instead of tracking (a DAW's or a click track's); see `read_beats`.
    first_bar : float, optional
        With `beats`: a bar line (s) the eight-counts keep to, instead of finding the bars.

    Returns
    -------
    MusicAnalysis
        Beats, tempo, downbeat, eight-counts, melody line, octave power and sections.

    Raises
    ------
    AudioError
        For unreadable files, silence, and songs shorter than one eight-count.
    """
    if isinstance(path_or_audio, (str, Path)):
        y, sr = load_audio(path_or_audio, SR)
    else:
        if sr is None:
            raise AudioError("analyze() was given samples without a sample rate; pass sr=...")
        y = np.asarray(path_or_audio, dtype=np.float32)
        if y.ndim == 2 and y.shape[0] > y.shape[1]:
            y = y.T  # (samples, channels) as soundfile returns it
        y, sr = _prepare(y, int(sr), SR, "audio")
    duration = len(y) / sr

    if tempo is not None and beats is not None:
        raise AudioError("give a tempo hint or beat times, not both: the beat times already fix the tempo")
    if tempo is not None and not (beat_tracker.TEMPO_HINT_RANGE[0] <= tempo <= beat_tracker.TEMPO_HINT_RANGE[1]):
        lo, hi = beat_tracker.TEMPO_HINT_RANGE
        raise AudioError(f"tempo hint {tempo:g} BPM is outside {lo:g}-{hi:g} BPM; give the tempo you tap along to")
    span = music_span(y, sr)
    if beats is not None:
        track = beat_tracker.given(check_beats(beats, duration), len(y), sr)
        if first_bar is not None:
            track.downbeat_index = int(np.argmin(np.abs(track.beats - first_bar))) % BEATS_PER_COUNT
        source = "file"
    else:
        track = beat_tracker.track(y, sr, tempo=tempo)
        start, end = span  # a decoder keeps its pulse through a fade-out; dance only while music plays
        track.beats = track.beats[(track.beats >= start - 0.05) & (track.beats <= end + 0.05)]
        if len(track.downbeats):
            track.downbeat_index = beat_tracker.bar_phase(track.beats, track.downbeats, BEATS_PER_COUNT)
        source = {"learned": "learned tracker", "rules": "rule-based tracker"}[track.method]
        source += "" if tempo is None else f", tempo hint {tempo:g} BPM"
    beats = track.beats
    if len(beats) < BEATS_PER_COUNT + 1:
        raise AudioError(f"the song is too short or has no steady beat: {duration:.1f} s gave {len(beats)} beats, "
                         f"and one eight-count needs {BEATS_PER_COUNT}; use a longer, rhythmic song")
    frames = librosa.time_to_frames(beats, sr=sr, hop_length=HOP)

    C = np.abs(librosa.cqt(y, sr=sr, hop_length=HOP, fmin=FMIN, n_bins=12 * N_OCTAVES, bins_per_octave=12))
    C_power = C ** 2
    bands = beat_tracker.onset_bands(y, sr, HOP)
    chroma = librosa.feature.chroma_cqt(C=C, sr=sr, hop_length=HOP, bins_per_octave=12)
    downbeat = downbeat_phase(bands[0], chroma, frames) if track.downbeat_index is None else track.downbeat_index

    spans, ranges = eight_counts(beats, downbeat, duration)
    if len(spans) == 0 and downbeat > 0:
        downbeat = 0
        spans, ranges = eight_counts(beats, downbeat, duration)
    if len(spans) == 0:
        raise AudioError(f"the song is too short: {duration:.1f} s holds no whole eight-count "
                         f"({BEATS_PER_COUNT} beats, about {BEATS_PER_COUNT * 60 / max(track.tempo, 1):.1f} s here); use a longer song")

    half_melody = melody_curve(beat_tracker.accent(bands, (1.0, 1.0, 1.0)), beats, sr, HOP)
    mfcc = librosa.feature.mfcc(y=y, sr=sr, hop_length=HOP, n_mfcc=13)
    segments = laplacian_segments(librosa.amplitude_to_db(C, ref=np.max), mfcc, frames, seed=seed)
    return MusicAnalysis(
        duration=duration,
        tempo=track.tempo,
        beats=beats,
        downbeat_index=downbeat,
        eight_counts=spans,
        count_beats=ranges,
        melody_line=half_melody[0::2],
        octave_power=octave_power(C_power, frames),
        segments=segments,
        segment_bounds=segment_bounds(segments, beats, duration),
        half_beat_melody=half_melody,
        beat_source=source,
        uncovered=uncovered(spans, beats, span),
    )
