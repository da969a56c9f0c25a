"""A video of a performance with its song, so an animator can judge a dance without a DCC.

`write_preview(path, character, performance, audio_path)` renders frames with
`service.seeing.render` (headless, the camera following the body) and pipes them into
the ffmpeg binary of the imageio-ffmpeg wheel: H.264 (yuv420p) with the song as AAC,
written under a temporary name and renamed over `path` only once ffmpeg has finished.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
import uuid
from pathlib import Path
from typing import Callable

import imageio_ffmpeg
import numpy as np

from service.body.character import Character
from service.dance.performance import Performance
from service.seeing.render import follow_targets, iter_frames
from service.store import durable_replace

FORMATS = (".mp4", ".mov", ".mkv")


class PreviewError(RuntimeError):
    """A preview that cannot be written; the message says why."""


def check_preview_path(path: str | os.PathLike) -> Path:
    """Refuse early a preview path that cannot be written, with a one-line reason."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise PreviewError(f"preview {path} must end in one of {', '.join(FORMATS)}")
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise PreviewError(f"cannot write preview {path}: it is a folder")
    if not folder.is_dir():
        raise PreviewError(f"cannot write preview {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PreviewError(f"cannot write preview {path}: folder {folder} is not writable")
    return path


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    w, h = (int(v) for v in size)
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise PreviewError(f"preview size must be even and at least 16x16 (H.264 in yuv420p), got {w}x{h}")
    return w, h


def frame_indices(times: np.ndarray, fps: float, duration: float) -> np.ndarray:
    """Index of the performance frame nearest each video frame at `fps` over `duration` seconds."""
    wanted = np.arange(max(1, int(round(duration * fps)))) / fps
    return np.rint(np.interp(wanted, times, np.arange(len(times)))).astype(int)


def write_preview(path: str | os.PathLike, character: Character, performance: Performance,
                  audio_path: str | os.PathLike | None, fps: float = 30.0, size: tuple[int, int] = (640, 360),
                  progress: Callable[[int, int], None] | None = None) -> Path:
    """Render `performance` to an H.264 video with the song.

    Parameters
    ----------
    path : str or os.PathLike
        The video to write: .mp4, .mov or .mkv, in an existing, writable folder.
    character : Character
        The body that performed.
    performance : Performance
        The recorded link frames and their times.
    audio_path : str or os.PathLike or None
        The song, muxed as AAC; None for a silent video.
    fps : float
        Video frames per second; each takes the performance frame nearest its time.
    size : tuple of int
        (width, height) in pixels, even and at least 16x16.
    progress : callable, optional
        Called with (frames written, frames in all).

    Returns
    -------
    Path
        `path`, written in full; a failure leaves nothing half-written.

    Raises
    ------
    PreviewError
        For a path, size, fps or audio file that cannot be used, or when ffmpeg fails.
    """
    path = check_preview_path(path)
    width, height = check_size(size)
    if not (np.isfinite(fps) and fps > 0):
        raise PreviewError(f"preview fps must be positive, got {fps}")
    if audio_path is not None and not Path(audio_path).is_file():
        raise PreviewError(f"audio file {audio_path} does not exist")
    times = np.asarray(performance.frame_times, dtype=float)
    duration = float(times[-1]) if len(times) > 1 else 1.0 / fps
    pick = frame_indices(times, fps, duration)
    positions, orientations = performance.link_positions[pick], performance.link_orientations[pick]
    targets = follow_targets(positions, fps=fps)

    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:12]}.tmp{path.suffix}")
    command = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-y", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-"]
    if audio_path is not None:
        command += ["-i", str(audio_path), "-map", "0:v:0", "-map", "1:a:0", "-c:a", "aac", "-b:a", "160k",
                    "-t", f"{len(pick) / fps:.6f}"]
    command += ["-c:v", "libx264", "-preset", "veryfast", "-crf", "23", "-pix_fmt", "yuv420p",
                "-movflags", "+faststart", str(tmp)]
    try:
        with tempfile.TemporaryFile() as log:
            encoder = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log)
            try:
                for n, frame in enumerate(iter_frames(character, positions, orientations, width, height, targets)):
                    encoder.stdin.write(frame.tobytes())
                    if progress:
                        progress(n + 1, len(pick))
                encoder.stdin.close()
            except BrokenPipeError:  # ffmpeg gave up; its log says why
                pass
            except BaseException:
                encoder.kill()
                raise
            finally:
                rc = encoder.wait()
            if rc != 0:
                log.seek(0)
                reason = log.read().decode(errors="replace").strip().splitlines()
                raise PreviewError(f"ffmpeg could not write preview {path}: "
                                   f"{reason[-1] if reason else f'exit status {rc}'}")
        durable_replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
    return path
