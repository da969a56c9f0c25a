"""Beat tracking on real music: every tracker on songs nobody here generated (bench/realmusic.py).

Reported per tracker and split: mean beat F-measure (mir_eval, 70 ms, first seconds not
trimmed), CMLt and AMLt (continuity, AMLt forgiving octave and off-beat choices), mean
bias of matched beats, share of songs at a wrong metrical level, share locked to the
off-beat, downbeat F-measure, where the first beat lies against the music's start, and
the seconds `music.analyze` takes per 3 minutes of audio. The held-out split is never
used for tuning; the train split is where tuning may look.

    python -m bench.bench_realbeats           # both splits, writes BENCHMARKS.md
    python -m bench.bench_realbeats --quick   # the train split's validation pieces, prints only
    python -m bench.bench_realbeats --compare OLD.npz   # adds a row for another beat model
"""

from __future__ import annotations

import argparse
import json
import time

import librosa
import mir_eval
import numpy as np

from bench import beatnet, pseudolabels
from bench.bench_beats import WINDOW, evaluate
from bench.realmusic import corpus
from bench.report import write_section
from bench.train_beat_model import aside_for_validation
from service.music import analysis as music
from service.music import beat_model
from service.music import beats as tracker


def stock_librosa(y, sr):
    _, beats = librosa.beat.beat_track(y=y, sr=sr, units="time")
    return beats, np.array([])


def rules(y, sr):
    return tracker.track_rules(y, sr).beats, np.array([])


def learned_as_decoded(y, sr):
    t = tracker.track(y, sr, method="learned", dancer_level=False)
    return t.beats, t.downbeats


def with_beatnet(y, sr):
    """The committed TCN's activations averaged with BeatNet's before decoding (tried as the default, not adopted)."""
    t = tracker.track_learned(y, sr, tracker.learned_model(), dancer=False, partner=beatnet.Partner())
    return t.beats, t.downbeats


def other_model(path: str, label: str):
    """A tracker row for the beat model in `path`, at the level it decodes (for before/after rows)."""
    model = beat_model.load(path)

    def track(y, sr):
        t = tracker.track_learned(y, sr, model, dancer=False)
        return t.beats, t.downbeats

    return {f"learned TCN + DBN, {label}, level as decoded": track}


def bar_lines(beats, downbeat_index):
    return np.asarray(beats)[downbeat_index::4] if downbeat_index is not None else np.array([])


def service_analyze(y, sr):
    a = music.analyze(y, sr=sr)
    return np.asarray(a.beats), bar_lines(a.beats, a.downbeat_index)


LEARNED = "learned TCN + DBN, level as decoded"
TRACKERS = {
    "librosa beat_track (stock)": stock_librosa,
    "rule-based tracker (`track_rules`)": rules,
    **({"BeatNet 1.1.3 (CC BY 4.0), model 1, its offline DBN": beatnet.track,
        "learned TCN and BeatNet averaged + DBN, level as decoded (tried, not adopted)": with_beatnet}
       if beatnet.available() else {}),  # its wheel, installed without its dependencies (bench/beatnet.py)
    LEARNED: learned_as_decoded,
    "`music.analyze`: learned, dancer's level (the default)": service_analyze,
}


def score(song, beats, downbeats, seconds) -> dict:
    r = evaluate(song.beats, beats)
    if len(beats) > 1:
        _, cmlt, _, amlt = mir_eval.beat.continuity(song.beats, beats)
    else:
        cmlt = amlt = 0.0
    down = mir_eval.beat.f_measure(song.downbeats, downbeats, WINDOW) if len(downbeats) and len(song.downbeats) else 0.0
    return {**r, "cmlt": cmlt, "amlt": amlt, "down": down, "seconds": seconds,
            "late": float(beats[0] - song.beats[0]) if len(beats) else float("nan"),
            "length": float(song.beats[-1] - song.beats[0])}


def run(songs, verbose=True, trackers=TRACKERS) -> dict[str, list[dict]]:
    out = {name: [] for name in trackers}
    for song in songs:
        y, sr = music.load_audio(song.path)
        line = f"{song.name[:34]:34s}"
        for name, fn in trackers.items():
            t = time.perf_counter()
            beats, downbeats = fn(y, sr)
            r = score(song, beats, downbeats, time.perf_counter() - t)
            r["audio"] = len(y) / sr
            out[name].append(r)
            line += f" | F={r['f']:.2f} x{r['ratio']:.2f}{' OFF' if r['off'] else ''} late {r['late']:+.1f}s"
        if verbose:
            print(line, flush=True)
    return out


def table(results: dict[str, list[dict]]) -> str:
    rows = ["| tracker | songs | beat F | CMLt | AMLt | bias (ms) | metrical-level errors | off-beat | downbeat F "
            "| first beat late by > 1 s | s per 3 min |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, rs in results.items():
        per3 = 180 * sum(r["seconds"] for r in rs) / sum(r["audio"] for r in rs)
        rows.append(
            f"| {name} | {len(rs)} | {np.mean([r['f'] for r in rs]):.3f} | {np.mean([r['cmlt'] for r in rs]):.3f} "
            f"| {np.mean([r['amlt'] for r in rs]):.3f} | {1000 * np.nanmean([r['bias'] for r in rs]):+.1f} "
            f"| {np.mean([r['octave'] for r in rs]):.0%} | {np.mean([r['off'] for r in rs]):.0%} "
            f"| {np.mean([r['down'] for r in rs]):.3f} | {np.mean([r['late'] > 1.0 for r in rs]):.0%} | {per3:.2f} |")
    return "\n".join(rows)


def by_kind(results: dict[str, list[dict]], songs: list, split: str = "Held-out split", kinds=None) -> str:
    """The same table for each kind of song (a soundfont's renders, the recordings), so that where a tracker fails
    shows: the held-out split mixes renders and recordings, and a change can help one and hurt the other."""
    parts = []
    for kind in sorted({s.kind for s in songs}) if kinds is None else kinds:
        keep = [i for i, s in enumerate(songs) if s.kind == kind]
        parts.append(f"{split}, {kind} only ({len(keep)} songs):\n\n"
                     + table({name: [rs[i] for i in keep] for name, rs in results.items()}))
    return "\n\n".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="the train split's validation pieces only (never the held-out split), prints only")
    parser.add_argument("--compare", metavar="MODEL.npz", help="also measure this beat model (e.g. the one before)")
    parser.add_argument("--compare-label", default="the model before",
                        help="what the --compare row is called (default: %(default)s)")
    args = parser.parse_args()
    trackers = {}
    for name, fn in TRACKERS.items():  # the other model's row goes just above the learned one's
        if args.compare and name == LEARNED:
            trackers.update(other_model(args.compare, args.compare_label))
        trackers[name] = fn
    if args.quick:
        print(table(run([s for s in corpus("train") if aside_for_validation(s)], trackers=trackers)))
        return
    heldout = corpus("heldout")
    music.analyze(np.zeros(22050 * 5, np.float32) + 1e-3 * np.random.default_rng(0).standard_normal(22050 * 5),
                  sr=22050)  # warm-up: numba compilation is not the analysis' cost
    train = corpus("train")
    print(f"held-out: {len(heldout)} songs")
    held = run(heldout, trackers=trackers)
    print(f"train: {len(train)} songs")
    tr = run(train, trackers=trackers)
    kinds = sorted({s.kind for s in heldout})
    n_pseudo = len(json.loads(pseudolabels.LABELS.read_text())["songs"])
    compare_note = f" The '{args.compare_label}' row is measured in the same run." if args.compare else ""
    beatnet_note = ("BeatNet's network and weights from its wheel, its offline mode rebuilt on madmom-infer: "
                    "bench/beatnet.py" if beatnet.available() else f"BeatNet's rows need `{beatnet.INSTALL}`, "
                    "which this run lacked")
    sources = sorted({s.source for s in heldout})
    body = f"""
Songs nobody here generated (bench/realmusic.py): published MIDI from Debian packages rendered with
FluidSynth through General MIDI soundfonts (the held-out ones through two, the train ones through
three), Frets on Fire studio recordings with their charts' tempo maps, and in the train split songs made
in a sequencer (LMMS's and Hydrogen's demo projects, rendered by their own programs, cut into
excerpts of 60 s). Each song is its first {int(60)} s of music (time 0 is the first note); its beats
and downbeats come from the file's own tempo map. One package, one split. The held-out split
({', '.join(sources)}) is never used for tuning; kinds: {', '.join(kinds)}.
The acceptance packages (planetblupi-music-midi, openttd-openmsx, nexuiz-music) are not used.

**Held-out split** ({len(heldout)} songs):

{table(held)}

{by_kind(held, heldout)}

**Train split** ({len(train)} songs, where tuning may look):

{table(tr)}

{by_kind(tr, train, "Train split", sorted({s.kind for s in train if s.kind.startswith("production")}))}

Beat F: mir_eval's F-measure, 70 ms window, first seconds not trimmed. CMLt/AMLt: mir_eval's
continuity (AMLt accepts double, half and off-beat tempo). Metrical-level error: tempo off by 2, 3,
1/2, 1/3, 3/2 or 2/3. Off-beat: right tempo, most beats between the true ones. Downbeat F: the
analysis' bar lines (every fourth beat from its downbeat) against the true ones; 0 for a tracker
that gives none. Goal (issue 24): beat F >= 0.85 on real music, |bias| <= 10 ms, no off-beat locking,
a 3-minute song analysed in under 10 s.

Why a tracker of our own: the installable trackers that could be measured side by side on these
songs without breaking the licence rule are librosa's and BeatNet's (above; {beatnet_note}).
The others were ruled out before measuring: madmom's RNN+DBN (its weights are licensed for
non-commercial use only), Beat This! (MIT, but its wheel fetches its weights at run time, which
cannot work offline), essentia (AGPL), BTrack and aubio (GPL); issue 24 reports their F on other
renders (0.77, none, 0.69, 0.65, 0.57), not rerun here. The learned tracker uses madmom-infer
(BSD) for the DBN decoder only. It is trained (`make beat-model`) on the train split above with a
recorded-sounding copy of each render, and on {n_pseudo} excerpts of Debian game soundtracks
pseudo-labelled where two trackers agree (bench/pseudolabels.py), which are not benchmarked:
their beats are a tracker's, not the truth. Its activations averaged with BeatNet's passed the
rule set for them on a train package left out of the TCN's fitting, but not the held-out split,
so it is not the default (docs/design/music.md).{compare_note}
"""
    write_section("realbeats", "Beat tracking on real music", body)
    print(body)


if __name__ == "__main__":
    main()
