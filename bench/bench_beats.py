"""Beat tracking benchmark: our tracker against librosa's stock `beat_track` on generated songs.

Every song comes from `service.music.songgen`, so its beats are known exactly. The set varies
tempo (70-180 BPM), ramps and step changes, swing, syncopation, style, length, noise
and reverb. Reported per tracker: mean F-measure (mir_eval, 70 ms window, no trimming
of the first seconds), mean timing bias of the matched beats, share of songs whose
tempo is off by a metrical factor (2, 3, 1/2, 1/3, 3/2, 2/3), and share of songs locked
to the off-beat. Then the time `music.analyze` takes on a 60 s and a 3-minute song.

    python -m bench.bench_beats            # full run, writes BENCHMARKS.md
    python -m bench.bench_beats --quick    # a few songs, prints only
"""

from __future__ import annotations

import argparse
import time

import librosa
import mir_eval
import numpy as np

from service.music import beats as beat_tracker
from service.music import analysis as music
from service.music import songgen

WINDOW = 0.07
OCTAVE_FACTORS = (2.0, 3.0, 0.5, 1 / 3, 1.5, 2 / 3)


def bench_specs() -> list[tuple[str, songgen.SongSpec]]:
    """The benchmark set: (name, spec) pairs, 26 songs."""
    S = songgen.SongSpec
    return [
        ("rock-70", S(bpm=70, duration=40, style="rock")),
        ("ballad-72", S(bpm=72, duration=45, style="ballad", reverb=0.3)),
        ("ballad-80-swing", S(bpm=80, duration=40, style="ballad", swing=0.6)),
        ("funk-88", S(bpm=88, duration=35, style="funk", syncopation=0.4)),
        ("rock-95-noise", S(bpm=95, duration=30, style="rock", noise=0.5)),
        ("disco-100", S(bpm=100, duration=30, style="disco")),
        ("funk-104-swing", S(bpm=104, duration=30, style="funk", swing=0.5, syncopation=0.3)),
        ("rock-110-sync", S(bpm=110, duration=30, style="rock", syncopation=0.6)),
        ("disco-118-reverb", S(bpm=118, duration=30, style="disco", reverb=0.4)),
        ("rock-120", S(bpm=120, duration=60, style="rock", humanize=0.005)),
        ("ballad-126", S(bpm=126, duration=30, style="ballad", syncopation=0.3)),
        ("funk-128", S(bpm=128, duration=30, style="funk", humanize=0.004)),
        ("disco-132-noise", S(bpm=132, duration=30, style="disco", noise=0.8, reverb=0.2)),
        ("rock-140-swing", S(bpm=140, duration=30, style="rock", swing=0.7)),
        ("rock-150", S(bpm=150, duration=25, style="rock", syncopation=0.3)),
        ("disco-160", S(bpm=160, duration=25, style="disco")),
        ("rock-172", S(bpm=172, duration=25, style="rock", syncopation=0.2)),
        ("rock-180-reverb", S(bpm=180, duration=25, style="rock", reverb=0.2)),
        ("ramp-90-130", S(bpm=90, bpm_end=130, duration=40, style="rock")),
        ("ramp-150-110", S(bpm=150, bpm_end=110, duration=40, style="disco", syncopation=0.3)),
        ("ramp-76-96-funk", S(bpm=76, bpm_end=96, duration=40, style="funk", swing=0.3)),
        ("step-100-140", S(bpm=100, tempo_steps=((15.0, 140.0),), duration=35, style="rock")),
        ("step-130-90", S(bpm=130, tempo_steps=((14.0, 90.0),), duration=35, style="disco")),
        ("step-84-112-96", S(bpm=84, tempo_steps=((12.0, 112.0), (24.0, 96.0)), duration=40, style="funk", syncopation=0.3)),
        ("short-115", S(bpm=115, duration=12, style="rock")),
        ("long-124-mix", S(bpm=124, bpm_end=118, duration=120, style="rock", syncopation=0.3, swing=0.2, noise=0.3, reverb=0.2, humanize=0.004)),
    ]


def stock_librosa(y: np.ndarray, sr: int) -> tuple[float, np.ndarray]:
    tempo, beats = librosa.beat.beat_track(y=y, sr=sr, units="time")
    return float(np.atleast_1d(tempo)[0]), beats


def ours(y: np.ndarray, sr: int) -> tuple[float, np.ndarray]:
    result = beat_tracker.track(y, sr)  # the default: the learned tracker when its model is committed
    return result.tempo, result.beats


def rules(y: np.ndarray, sr: int) -> tuple[float, np.ndarray]:
    result = beat_tracker.track_rules(y, sr)
    return result.tempo, result.beats


def evaluate(ref: np.ndarray, est: np.ndarray) -> dict:
    """F-measure, bias (s) of matched beats, and the metrical relation of est to ref."""
    f = mir_eval.beat.f_measure(ref, est, WINDOW) if len(est) else 0.0
    errors = []
    for b in est:
        d = b - ref[np.argmin(np.abs(ref - b))]
        if abs(d) <= WINDOW:
            errors.append(d)
    bias = float(np.mean(errors)) if errors else float("nan")
    ratio = (60 / np.median(np.diff(est))) / (60 / np.median(np.diff(ref))) if len(est) > 2 else float("nan")
    octave = any(abs(ratio / k - 1) < 0.08 for k in OCTAVE_FACTORS)
    # Off-beat: right tempo, but most beats near the middle between two true beats.
    phase = np.interp(est, ref, np.arange(len(ref))) % 1.0 if len(est) else np.array([])
    inside = (est > ref[0]) & (est < ref[-1]) if len(est) else np.array([], bool)
    off = bool(abs(ratio - 1) < 0.08 and inside.any() and np.mean(np.abs(phase[inside] - 0.5) < 0.25) > 0.5)
    return {"f": f, "bias": bias, "octave": octave, "off": off, "ratio": ratio}


def analysis_quality(song: songgen.Song) -> dict:
    """Share of eight-counts that start on a true bar line, and whether the repeated chorus was found."""
    a = music.analyze(song.y, sr=song.sr)
    on_bar = float(np.mean([np.min(np.abs(song.downbeats - t)) < WINDOW for t in a.eight_counts[:, 0]]))
    majority: dict[str, list[int]] = {}
    for start, end, label in song.sections:
        inside = (a.beats >= start) & (a.beats < end)
        if inside.any():
            majority.setdefault(label, []).append(int(np.bincount(a.segments[inside]).argmax()))
    chorus, verse = majority.get("chorus", []), majority.get("verse", [])
    found = len(chorus) == 2 and chorus[0] == chorus[1] and chorus[0] not in verse
    return {"on_bar": on_bar, "chorus": found if len(chorus) == 2 else None}


def run_trackers(specs, trackers, seed: int = 0, verbose: bool = True, analysis: bool = False) -> dict[str, list[dict]]:
    results = {name: [] for name in trackers}
    results["analysis"] = []
    for i, (song_name, spec) in enumerate(specs):
        song = songgen.synthesize(spec, seed=seed + i)
        line = f"{song_name:18s}"
        for name, fn in trackers.items():
            _, est = fn(song.y, song.sr)
            r = evaluate(song.beats, est)
            results[name].append(r)
            line += f"  {name}: F={r['f']:.2f} bias={1000 * r['bias']:+5.0f}ms x{r['ratio']:.2f}{' OFF' if r['off'] else ''}"
        if analysis:
            q = analysis_quality(song)
            results["analysis"].append(q)
            line += f"  counts on bars {q['on_bar']:.2f} chorus {q['chorus']}"
        if verbose:
            print(line, flush=True)
    return results


def summary(rows: list[dict]) -> dict:
    return {
        "f": float(np.mean([r["f"] for r in rows])),
        "bias_ms": 1000 * float(np.nanmean([r["bias"] for r in rows])),
        "octave": float(np.mean([r["octave"] for r in rows])),
        "off": float(np.mean([r["off"] for r in rows])),
    }


def time_analysis(seconds: float, runs: int = 5) -> float:
    song = songgen.synthesize(songgen.SongSpec(bpm=118, duration=seconds, style="rock", syncopation=0.2), seed=7)
    music.analyze(song.y, sr=song.sr)  # warm-up (numba compilation, caches)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        music.analyze(song.y, sr=song.sr)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="six songs, no timing, no BENCHMARKS.md")
    args = parser.parse_args()
    specs = bench_specs()
    if args.quick:
        specs = specs[::5]
    trackers = {"librosa": stock_librosa, "rules": rules, "ours": ours}
    results = run_trackers(specs, trackers, seed=0, analysis=not args.quick)
    base, new = summary(results["librosa"]), summary(results["ours"])
    rows = [("librosa `beat_track` (stock)", base), ("rule-based `track_rules` (tuned on these songs)",
                                                      summary(results["rules"])),
            ("`track`, the default (learned; never trained on generated songs)", new)]
    if not args.quick:
        # The rule tracker's constants were chosen on seed 0; other seeds re-draw every random choice.
        held = run_trackers(specs, trackers, seed=2000)
        rows += [("stock, held-out seeds", summary(held["librosa"])), ("rule-based, held-out seeds",
                                                                       summary(held["rules"])),
                 ("default (learned), held-out seeds", summary(held["ours"]))]
    body = [
        f"{len(specs)} generated songs with known beats (`bench_specs()` in bench/bench_beats.py: "
        "70-180 BPM, ramps, step changes, swing, syncopation, rock/disco/funk/ballad, 12-120 s, noise and reverb). "
        "The rule-based tracker's constants were tuned on these songs with seed 0 (the learned one never saw them); the held-out rows synthesize the same "
        "specs with seeds 2000+ (new humanization, syncopated bars, melody, noise), never looked at while tuning.",
        "F-measure: mir_eval, 70 ms window, first seconds not trimmed. Bias: mean signed error of matched beats "
        "(positive = late). Octave: tempo off by 2, 3, 1/2, 1/3, 3/2 or 2/3. Off-beat: right tempo, most beats "
        "between the true ones.",
        "",
        "| tracker | mean F-measure | mean bias (ms) | tempo-octave errors | off-beat locking |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name, sm in rows:
        body.append(f"| {name} | {sm['f']:.3f} | {sm['bias_ms']:+.1f} | {sm['octave']:.0%} | {sm['off']:.0%} |")
    body.append("")
    body.append(f"F-measure ratio (default / stock): {new['f'] / base['f']:.2f}x. Goal (F >= 0.80, |bias| <= 10 ms, "
                f"no systematic off-beat locking): {'met' if new['f'] >= 0.80 and abs(new['bias_ms']) <= 10 and new['off'] < 0.1 else 'not met'}.")
    print("\n".join(body[3:]))
    if args.quick:
        return
    quality = results["analysis"]
    on_bar = float(np.mean([q["on_bar"] for q in quality]))
    chorus = [q["chorus"] for q in quality if q["chorus"] is not None]
    body += ["", f"`music.analyze` on the same songs: {on_bar:.0%} of eight-counts start on a true bar line; "
             f"the repeated chorus gets one label, distinct from the verses', in {sum(chorus)} of {len(chorus)} songs "
             "that have two choruses."]
    t60, t180 = time_analysis(60.0), time_analysis(180.0)
    body += ["", "| `music.analyze` on a generated song (22050 Hz, median of 5 after a warm-up) | seconds |",
             "| --- | ---: |", f"| 60 s | {t60:.2f} |", f"| 3 min | {t180:.2f} |"]
    body += ["", "Per song (seed 0):", "",
             "| song | stock F | default F | default median-tempo ratio | counts on bar lines |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for (song_name, _), a, b, q in zip(specs, results["librosa"], results["ours"], quality):
        body.append(f"| {song_name} | {a['f']:.2f} | {b['f']:.2f} | {b['ratio']:.2f} | {q['on_bar']:.2f} |")
    print("\n".join(body[-(len(specs) + 12):]))
    from bench.report import write_section

    write_section("beats", "Beat tracking and music analysis", "\n".join(body), command="python -m bench.bench_beats")


if __name__ == "__main__":
    main()
