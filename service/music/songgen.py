"""Deterministic songs with exactly known beats, for tests, benchmarks and the demo.

`synthesize(spec, seed)` renders a `SongSpec` to a `Song` whose beats, downbeats and
sections are the truth by construction; `write_demo_song` writes the bundled demo as a
wav file. Only numpy makes the sound, and every random choice comes from the seed. The
arrangement is described in docs/design/music.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import soundfile as sf

STYLES = ("rock", "disco", "funk", "ballad")
DEFAULT_ARRANGEMENT = (("intro", 2), ("verse", 4), ("chorus", 4), ("verse", 4), ("chorus", 4), ("outro", 2))

# Chords as semitone offsets from the key's tonic (natural minor): i, VI, III, VII, iv, v.
_CHORDS = {"i": (0, 3, 7), "VI": (-4, 0, 3), "III": (3, 7, 10), "VII": (-2, 2, 5), "iv": (5, 8, 12), "v": (7, 10, 14)}
_PROGRESSIONS = {
    "intro": ("i", "VI", "i", "VI"),
    "verse": ("i", "VII", "VI", "VII"),
    "chorus": ("VI", "III", "VII", "i"),
    "bridge": ("iv", "v", "VI", "v"),
    "outro": ("i", "VI", "i", "i"),
}
_PENTATONIC = (0, 3, 5, 7, 10, 12, 15)


@dataclass
class SongSpec:
    """What to synthesize.

    bpm: tempo at the start. bpm_end: tempo reached at the end by a linear ramp (None:
    no ramp). tempo_steps: sudden changes, (time s, bpm) pairs, applied on the first beat
    at or after that time (a ramp scales them). swing: 0 straight eighths, 1 full triplet
    swing. syncopation: chance per bar of pushed (anticipated) kicks, bass and chords.
    arrangement: (section label, bars) pairs; None stretches the default to `duration`.
    noise: noise level relative to the mix RMS; reverb: wet share of a synthetic room.
    humanize: standard deviation (s) of the hit timing around the exact grid.
    """

    bpm: float = 120.0
    duration: float = 30.0
    sr: int = 22050
    bpm_end: float | None = None
    tempo_steps: tuple[tuple[float, float], ...] = ()
    swing: float = 0.0
    syncopation: float = 0.0
    style: str = "rock"
    key: int = 57
    lead_in: float = 0.5
    arrangement: tuple[tuple[str, int], ...] | None = None
    noise: float = 0.0
    reverb: float = 0.0
    humanize: float = 0.0
    gain_db: float = -1.0


@dataclass
class Song:
    """A synthesized song and its truth: beats, downbeats (bar starts) and sections."""

    y: np.ndarray
    sr: int
    beats: np.ndarray
    downbeats: np.ndarray
    sections: list[tuple[float, float, str]]
    spec: SongSpec = field(repr=False)

    @property
    def duration(self) -> float:
        return len(self.y) / self.sr

    @property
    def tempo(self) -> float:
        """Median tempo (BPM) of the beat grid."""
        return float(60.0 / np.median(np.diff(self.beats)))


def tempo_at(spec: SongSpec, t: float) -> float:
    """The tempo (BPM) the spec asks for at time t (s)."""
    bpm = spec.bpm
    for when, step_bpm in sorted(spec.tempo_steps):
        if t >= when:
            bpm = step_bpm
    if spec.bpm_end is not None:
        bpm *= 1.0 + (spec.bpm_end / spec.bpm - 1.0) * min(max(t / max(spec.duration, 1e-9), 0.0), 1.0)
    return bpm


def beat_grid(spec: SongSpec) -> np.ndarray:
    """Beat times (s) of whole bars from the lead-in, plus the time that closes the last bar.

    With an explicit arrangement the song has exactly its bars; otherwise as many bars
    as fit `duration` (less the lead-in and a 1.5 s ring-out), and at least one.
    """
    n_bars = sum(n for _, n in spec.arrangement) if spec.arrangement is not None else None
    times = [spec.lead_in]
    while True:
        t = times[-1]
        nxt = t + 60.0 / tempo_at(spec, t)
        if len(times) % 4 == 1 and (len(times) - 1) // 4 == n_bars:
            break
        if n_bars is None and nxt > spec.duration - 1.5 and len(times) % 4 == 1 and len(times) > 1:
            break
        times.append(nxt)
    return np.asarray(times)


def arrangement(spec: SongSpec, n_bars: int) -> list[tuple[str, int]]:
    """Sections and their bar counts: the spec's, or the default stretched to n_bars.

    Verses and choruses get equal lengths; intro and outro take about a tenth each and
    the outro absorbs the remainder.
    """
    if spec.arrangement is not None:
        return list(spec.arrangement)
    edge = max(1, round(0.1 * n_bars))
    body = max(1, (n_bars - 2 * edge) // 4)
    outro = n_bars - edge - 4 * body
    sections = [("intro", edge), ("verse", body), ("chorus", body), ("verse", body), ("chorus", body), ("outro", outro)]
    out, left = [], n_bars
    for label, bars in sections:
        bars = min(bars, left)
        if bars > 0:
            out.append((label, bars))
        left -= bars
    return out


# ---------------------------------------------------------------- instruments


def _midi_hz(note: float) -> float:
    return 440.0 * 2.0 ** ((note - 69) / 12.0)


def _shaped_noise(rng: np.random.Generator, n: int, sr: int, lo: float, hi: float) -> np.ndarray:
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / sr)
    spec *= (f >= lo) & (f <= hi)
    x = np.fft.irfft(spec, n)
    return x / (np.abs(x).max() + 1e-12)


def _drum_kit(sr: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One sample per drum, synthesized once per song."""

    def t(seconds: float) -> np.ndarray:
        return np.arange(int(seconds * sr)) / sr

    tk = t(0.45)
    kick_f = 48.0 + 110.0 * np.exp(-tk / 0.03)
    kick = np.sin(2 * np.pi * np.cumsum(kick_f) / sr) * np.exp(-tk / 0.16)
    kick[: int(0.003 * sr)] += _shaped_noise(rng, int(0.003 * sr), sr, 1000, 6000) * 0.5

    ts = t(0.3)
    snare = 0.7 * _shaped_noise(rng, len(ts), sr, 250, 10000) * np.exp(-ts / 0.07)
    snare += 0.5 * np.sin(2 * np.pi * 185.0 * ts) * np.exp(-ts / 0.05) + 0.3 * np.sin(2 * np.pi * 330.0 * ts) * np.exp(-ts / 0.03)

    th = t(0.08)
    hat = _shaped_noise(rng, len(th), sr, 6000, 10500) * np.exp(-th / 0.018)
    to = t(0.35)
    open_hat = _shaped_noise(rng, len(to), sr, 5000, 10500) * np.exp(-to / 0.12)
    tc = t(1.6)
    crash = _shaped_noise(rng, len(tc), sr, 3000, 10500) * np.exp(-tc / 0.5)
    tr = t(0.12)
    rim = _shaped_noise(rng, len(tr), sr, 1800, 5000) * np.exp(-tr / 0.02) + 0.5 * np.sin(2 * np.pi * 420 * tr) * np.exp(-tr / 0.015)
    for x in (kick, snare, hat, open_hat, crash, rim):
        x[: int(0.001 * sr)] *= np.linspace(0, 1, int(0.001 * sr))
    return {"kick": kick, "snare": snare, "hat": hat, "open_hat": open_hat, "crash": crash, "rim": rim}


def _tone(freq: float, seconds: float, sr: int, harmonics: tuple[float, ...], attack: float, decay: float,
          release: float = 0.03, vibrato: float = 0.0) -> np.ndarray:
    """A harmonic note: amplitudes per partial, exponential decay, short release."""
    n = max(int(seconds * sr), 1)
    tt = np.arange(n) / sr
    phase = 2 * np.pi * freq * tt
    if vibrato:
        phase += vibrato * np.sin(2 * np.pi * 5.5 * tt) * (1 - np.exp(-tt / 0.3))
    x = sum(a * np.sin(k * phase) for k, a in enumerate(harmonics, start=1) if k * freq < sr / 2 - 500)
    env = np.exp(-tt / decay) * np.minimum(1.0, tt / max(attack, 1e-4))
    r = min(int(release * sr), n)
    env[n - r:] *= np.linspace(1, 0, r)
    return np.asarray(x) * env


class _Mix:
    """A mono bus that notes and hits are added into at sample positions."""

    def __init__(self, n: int, sr: int, rng: np.random.Generator, humanize: float):
        self.y = np.zeros(n)
        self.sr = sr
        self.rng = rng
        self.humanize = humanize

    def add(self, x: np.ndarray, t: float, gain: float = 1.0) -> None:
        if self.humanize:
            t += self.rng.normal(0.0, self.humanize)
        i = int(round(t * self.sr))
        if i >= len(self.y):
            return
        j = min(len(self.y), i + len(x))
        lo = max(0, -i)
        self.y[max(i, 0):j] += gain * x[lo: j - i]


# ---------------------------------------------------------------- arrangement


def _position(beats: np.ndarray, beat: float, swing: float) -> float:
    """Time of a metrical position in beats (e.g. 4.5 = the 'and' of beat 5), swung."""
    k = int(np.floor(beat))
    frac = beat - k
    mid = 0.5 + swing / 6.0
    frac = frac * 2 * mid if frac <= 0.5 else mid + (frac - 0.5) * 2 * (1 - mid)
    k = min(max(k, 0), len(beats) - 2)
    return float(beats[k] + frac * (beats[k + 1] - beats[k]))


def _drum_pattern(style: str, section: str, push: bool) -> list[tuple[str, float, float]]:
    """(drum, position in beats within the bar, gain) for one bar."""
    light = section in ("intro", "outro")
    hits: list[tuple[str, float, float]] = []
    if style == "disco":
        hits += [("kick", b, 1.0) for b in range(4)]
        if not light:
            hits += [("snare", 1, 0.8), ("snare", 3, 0.8)]
        hits += [("open_hat" if section == "chorus" else "hat", b + 0.5, 0.35) for b in range(4)]
    elif style == "funk":
        hits += [("kick", 0, 1.0), ("kick", 1.75 if push else 2.0, 0.9), ("kick", 2.5, 0.7)]
        if not light:
            hits += [("snare", 1, 0.85), ("snare", 3, 0.85), ("snare", 2.75, 0.15), ("snare", 3.75, 0.12)]
        hits += [("hat", b / 4, 0.22 if b % 2 else 0.32) for b in range(16)]
    elif style == "ballad":
        hits += [("kick", 0, 0.85), ("kick", 2.5 if push else 2.0, 0.7)]
        hits += [("rim" if section != "chorus" else "snare", b, 0.6) for b in (1, 3)]
        hits += [("hat", b / 2, 0.18) for b in range(8)]
    else:
        hits += [("kick", 0, 1.0), ("kick", 1.5 if push else 2.0, 0.9)]
        if push:
            hits += [("kick", 2.5, 0.6)]
        if not light:
            hits += [("snare", 1, 0.9), ("snare", 3, 0.9)]
        hat = "open_hat" if section == "chorus" else "hat"
        hits += [(hat, b / 2, 0.3 if b % 2 == 0 else 0.2) for b in range(8)]
    return hits


def _bass_pattern(style: str, push: bool) -> list[tuple[float, float, int]]:
    """(position in beats, length in beats, octave offset) of the bass notes of one bar."""
    if style == "disco":
        return [(b / 2, 0.45, 12 * (b % 2)) for b in range(8)]
    if style == "funk":
        return [(0, 0.7, 0), (0.75, 0.2, 12), (1.5, 0.4, 0), (1.75 if push else 2.0, 0.5, 0), (2.5, 0.4, 7), (3.5, 0.4, 12)]
    if style == "ballad":
        return [(0, 1.9, 0), (2.5 if push else 2.0, 1.9, 7)]
    return [(b / 2, 0.48, 0) for b in range(8)] if not push else \
        [(0, 0.48, 0), (0.5, 0.48, 0), (1.0, 0.48, 0), (1.5, 1.0, 0), (2.5, 0.48, 0), (3, 0.48, 0), (3.5, 0.48, 0)]


def synthesize(spec: SongSpec, seed: int = 0) -> Song:
    """Render a song spec to audio with its truth.

    Parameters
    ----------
    spec : SongSpec
        Tempo (with ramps and steps), duration or arrangement, style, key, swing,
        syncopation, noise, reverb, humanize and gain.
    seed : int
        Seed of every random choice (drum samples, motif, pushes, gains, timing).

    Returns
    -------
    Song
        Float32 mono samples at `spec.sr`, the beats, downbeats and sections; the same
        spec and seed always give the same samples.

    Raises
    ------
    ValueError
        For an unknown style.
    """
    if spec.style not in STYLES:
        raise ValueError(f"unknown style {spec.style!r}; choose one of {STYLES}")
    rng = np.random.default_rng(seed)
    sr = spec.sr
    grid = beat_grid(spec)
    n_bars = (len(grid) - 1) // 4
    sections = arrangement(spec, n_bars)
    # Extend the grid past the end so that positions in the last bar (and ring-outs) are defined.
    tail = grid[-1] + np.arange(1, 5) * (grid[-1] - grid[-2])
    ext = np.concatenate([grid, tail])
    n = int((grid[-1] + 1.5) * sr)
    kit = _drum_kit(sr, rng)
    drums = _Mix(n, sr, rng, spec.humanize)
    bass = _Mix(n, sr, rng, spec.humanize)
    keys = _Mix(n, sr, rng, spec.humanize * 0.5)
    lead = _Mix(n, sr, rng, spec.humanize * 0.5)

    motif = [(_PENTATONIC[i], d) for i, d in zip(rng.integers(0, len(_PENTATONIC), 16), rng.choice([1, 1, 2], 16))]
    pushes = rng.random(n_bars + 8) < spec.syncopation
    bar0 = 0
    bounds = []
    for label, bars in sections:
        prog = _PROGRESSIONS.get(label, _PROGRESSIONS["verse"])
        for b in range(bars):
            bar = bar0 + b
            if bar >= n_bars:
                break
            beat0 = 4 * bar
            pos = lambda x: _position(ext, beat0 + x, spec.swing)  # noqa: E731
            push = bool(pushes[bar])
            for drum, x, g in _drum_pattern(spec.style, label, push):
                drums.add(kit[drum], pos(x), g * (0.9 + 0.2 * rng.random()))
            if b == 0 and label in ("chorus", "verse", "bridge"):
                drums.add(kit["crash"], pos(0), 0.35)
            if label == "outro" and b == bars - 1:
                drums.add(kit["crash"], pos(4), 0.4)

            chord = _CHORDS[prog[b % len(prog)]]
            next_chord = _CHORDS[prog[(b + 1) % len(prog)]]
            for x, length, octave in _bass_pattern(spec.style, push):
                note_root = spec.key - 24 + (next_chord[0] if x >= 3.5 and push else chord[0])
                dur = pos(x + length) - pos(x)
                bass.add(_tone(_midi_hz(note_root + octave), dur, sr, (1.0, 0.5, 0.33, 0.2, 0.1), 0.005, 0.4), pos(x), 0.3)

            bar_len = pos(4) - pos(0)
            if label == "chorus" or spec.style == "ballad":
                start = pos(-0.5) if push and b > 0 else pos(0)
                for note in chord:
                    keys.add(_tone(_midi_hz(spec.key + note), pos(4) - start + 0.05, sr, (1.0, 0.4, 0.2, 0.1), 0.06, 3.0, 0.08), start, 0.12)
            if label != "chorus":
                for x in ((0, 1.5, 2.5) if spec.style != "ballad" else (0, 1, 2, 3)):
                    x = x - 0.5 if push and x == 0 and b > 0 else x
                    for note in chord:
                        keys.add(_tone(_midi_hz(spec.key + 12 + note), 0.35 * bar_len / 4 + 0.15, sr, (1.0, 0.6, 0.3, 0.15, 0.08), 0.008, 0.15), pos(x), 0.07)
            if label == "chorus":
                step = 0.0
                for i, (degree, dur8) in enumerate(motif[(b % 2) * 8:(b % 2) * 8 + 8]):
                    if step >= 4:
                        break
                    if i % 3 != 2 or dur8 == 2:
                        note = spec.key + 12 + degree
                        keys_dur = pos(step + dur8 / 2) - pos(step)
                        lead.add(_tone(_midi_hz(note), keys_dur, sr, (1.0, 0.3, 0.15, 0.05), 0.01, 0.6, 0.04, vibrato=0.15), pos(step), 0.22)
                    step += dur8 / 2
        start_t = float(ext[4 * bar0])
        bar0 += bars
        bounds.append((start_t, float(ext[4 * min(bar0, n_bars)]), label))
        if bar0 >= n_bars:
            break
    if bar0 < n_bars:
        bounds[-1] = (bounds[-1][0], float(grid[-1]), bounds[-1][2])

    y = 1.0 * drums.y + 0.9 * bass.y + 1.0 * keys.y + 0.9 * lead.y
    if spec.reverb > 0:
        y = _reverb(y, sr, spec.reverb, rng)
    if spec.noise > 0:
        rms = np.sqrt(np.mean(y ** 2))
        noise = np.cumsum(rng.standard_normal(len(y))) * 0.02
        noise = noise - np.convolve(noise, np.ones(2048) / 2048, mode="same")
        noise = 0.5 * noise / (noise.std() + 1e-12) + 0.5 * rng.standard_normal(len(y))
        y = y + spec.noise * rms * noise / noise.std()
    fade = int(1.0 * sr)
    y[-fade:] *= np.linspace(1, 0, fade)
    y = np.tanh(1.2 * y / (np.abs(y).max() + 1e-12)) / np.tanh(1.2)
    y *= 10 ** (spec.gain_db / 20)
    beats = grid[: 4 * n_bars]
    return Song(y=y.astype(np.float32), sr=sr, beats=beats, downbeats=beats[::4].copy(), sections=bounds, spec=spec)


def _reverb(y: np.ndarray, sr: int, wet: float, rng: np.random.Generator) -> np.ndarray:
    """A synthetic room: convolution with exponentially decaying noise (RT60 ~ 0.8 s)."""
    tt = np.arange(int(0.9 * sr)) / sr
    ir = rng.standard_normal(len(tt)) * np.exp(-tt / 0.12)
    ir[: int(0.01 * sr)] = 0.0
    ir /= np.sqrt(np.sum(ir ** 2))
    n = len(y) + len(ir) - 1
    nfft = 1 << (n - 1).bit_length()
    rev = np.fft.irfft(np.fft.rfft(y, nfft) * np.fft.rfft(ir, nfft), nfft)[: len(y)]
    rev *= np.sqrt(np.mean(y ** 2)) / (np.sqrt(np.mean(rev ** 2)) + 1e-12)
    return (1 - wet) * y + wet * rev


def demo_spec() -> SongSpec:
    """The bundled demo: about 76 s of pop-rock at 116 BPM with a repeated chorus."""
    return SongSpec(bpm=116.0, duration=76.0, style="rock", syncopation=0.25, swing=0.0, key=57,
                    arrangement=(("intro", 2), ("verse", 8), ("chorus", 8), ("verse", 8), ("chorus", 8), ("outro", 2)),
                    reverb=0.15, humanize=0.003)


def write_demo_song(path: str | Path, seed: int = 0) -> Song:
    """Write the demo song (`demo_spec`) as a 16-bit wav file.

    Parameters
    ----------
    path : str or Path
        The wav file; missing folders are created.
    seed : int
        Seed of `synthesize`.

    Returns
    -------
    Song
        The song written, with its truth.
    """
    song = synthesize(demo_spec(), seed=seed)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    sf.write(str(path), song.y, song.sr, subtype="PCM_16")
    return song
