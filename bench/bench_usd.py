"""USD export benchmark: `write_clip` of a 3-minute, 30 fps salamander clip (5400 frames x 17 links).

The motion is synthetic (a travelling body wave while the root walks a circle), which
costs the writer the same as simulated motion: one translate and one orient sample per
link per frame. Reported per format: median and fastest of 5 writes, file size, and the
time `validate` takes on the result. For scale, the same samples authored through the
Usd-level `Attribute.Set`, one call per sample, are timed once (no file written).
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
import wave
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import write_section  # noqa: E402
from exporters.usd import Clip, write_clip  # noqa: E402
from exporters.validate import validate  # noqa: E402
from service.body.character import load  # noqa: E402

FPS = 30
SECONDS = 180
RUNS = 5


def synthetic_clip(character, fps=FPS, seconds=SECONDS) -> Clip:
    frames, links = int(fps * seconds), len(character.links)
    t = np.arange(frames)[:, None] / fps
    phase = np.arange(links)[None, :] * 0.4
    heading = 0.2 * t + 0.3 * np.sin(2 * np.pi * 2.0 * t - phase)
    radius = 1.0 + 0.02 * np.arange(links)[None, :]
    positions = np.stack(
        [radius * np.cos(0.2 * t), radius * np.sin(0.2 * t), 0.03 + 0.005 * np.sin(2 * np.pi * 4.0 * t - phase)],
        axis=-1,
    )
    half = heading / 2
    orientations = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], axis=-1)
    return Clip(fps=fps, link_names=[l.name for l in character.links], positions=positions, orientations=orientations)


def choreography(seconds=SECONDS, bpm=120.0) -> list[dict]:
    eight = 8 * 60.0 / bpm
    moves = ["sway", "tail whip", "head bob", "crawl"]
    return [
        {"start": round(i * eight, 3), "end": round((i + 1) * eight, 3), "move": moves[i % len(moves)]}
        for i in range(int(seconds / eight))
    ]


def usd_set_baseline(clip: Clip) -> float:
    """Seconds to author every sample through Usd.Attribute.Set, the slow path write_clip avoids."""
    from pxr import Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateInMemory()
    start = time.perf_counter()
    for k, name in enumerate(clip.link_names):
        xform = UsdGeom.Xform.Define(stage, f"/c/{name}")
        translate, orient = xform.AddTranslateOp().GetAttr(), xform.AddOrientOp().GetAttr()
        positions = Vt.Vec3dArray.FromNumpy(np.ascontiguousarray(clip.positions[:, k]))
        rotations = Vt.QuatfArray.FromNumpy(np.ascontiguousarray(clip.orientations[:, k], dtype=np.float32))
        for i, (v, q) in enumerate(zip(positions, rotations)):
            translate.Set(v, float(i))
            orient.Set(q, float(i))
    return time.perf_counter() - start


def main() -> None:
    character = load("salamander")
    clip = synthetic_clip(character)
    frames, links = clip.positions.shape[:2]
    layer_data = {"choreography": choreography(), "song": {"title": "benchmark", "bpm": 120.0}}
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        audio = Path(folder) / "song.wav"
        with wave.open(str(audio), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(8000)
            w.writeframes(b"\0\0" * 8000)
        for suffix in (".usda", ".usdc"):
            out = Path(folder) / f"dance{suffix}"
            times = []
            for _ in range(RUNS):
                start = time.perf_counter()
                write_clip(out, character, clip, audio_path=audio, layer_data=layer_data)
                times.append(time.perf_counter() - start)
            start = time.perf_counter()
            issues = validate(out)
            checked = time.perf_counter() - start
            rows.append((suffix, statistics.median(times), min(times), out.stat().st_size, checked, len(issues)))
            print(f"{suffix}: median {statistics.median(times):.3f} s over {RUNS} runs", flush=True)
    baseline = usd_set_baseline(clip)
    load1 = os.getloadavg()[0]

    lines = [
        f"`write_clip` of a {SECONDS // 60}-minute, {FPS} fps salamander clip: {frames} frames x {links} links "
        f"= {frames * links:,} translate + {frames * links:,} orient samples, with song and choreography "
        f"({len(layer_data['choreography'])} eight-counts). Median of {RUNS} writes; synthetic motion.",
        "",
        "| format | median write (s) | fastest (s) | file size (MB) | validate (s) | validator issues |",
        "|---|---|---|---|---|---|",
    ]
    for suffix, median, fastest, size, checked, issues in rows:
        lines.append(f"| {suffix} | {median:.3f} | {fastest:.3f} | {size / 1e6:.1f} | {checked:.3f} | {issues} |")
    lines += [
        "",
        f"For comparison, authoring the same samples with `Usd.Attribute.Set` per sample (no file written) "
        f"took {baseline:.2f} s; `write_clip` sets them on the Sdf layer inside one `Sdf.ChangeBlock`.",
        f"1-minute load average at the end of the run: {load1:.2f} (the machine is shared).",
    ]
    write_section("usd", "USD export", "\n".join(lines), command="python bench/bench_usd.py")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
