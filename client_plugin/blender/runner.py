"""The add-on's one session and its tasks, and the timer that polls them on Blender's UI thread.

Operators start tasks and return at once; `tick` (a bpy.app.timers callback) shows their
progress, applies the finished ones to the scene and reports their errors. Background Blender
(scripts, tests) runs no timers: there `finish` does what the timer would, until all tasks end.
"""

from __future__ import annotations

import bpy

from ..core.connection import CoactiveError
from ..core.session import Session
from ..core.tasks import CANCELLED, DONE, Tasks

SESSION = Session()
TASKS = Tasks()
REPORTS: list[tuple[str, str]] = []  # (level, message) of every ended task, newest last
POLL = 0.1  # seconds between ticks while tasks run
IDLE = 0.5


ALWAYS: dict[str, object] = {}  # per task name: what runs on the UI thread however the task ended


def start(name: str, what: str, fn, apply=None, always=None):
    """Run `fn(work)` on a worker thread; on the UI thread, `apply(result)` when it succeeded (its return
    value is the message reported) and `always()` however it ended (e.g. showing a refreshed list)."""
    task = TASKS.start(name, what, fn, apply)
    ALWAYS[name] = always
    _show(what)
    return task


def report(level: str, message: str) -> None:
    """Keep the message, show it in the panel and the status bar, and in the Info log when Blender has a UI."""
    REPORTS.append((level, message))
    props = getattr(bpy.context.scene, "coactive", None)
    if props is not None:
        props.status = message[:1000]
        props.status_error = level == "ERROR"
    print(f"Coactive {level.lower()}: {message}")
    if not bpy.app.background:
        try:
            bpy.ops.coactive.report(level=level, message=message[:1000])
        except RuntimeError:  # no window to report into (Blender is quitting)
            pass


def _show(text: str | None) -> None:
    workspace = getattr(bpy.context, "workspace", None)
    if workspace is not None and not bpy.app.background:
        workspace.status_text_set(text)
    for window in getattr(bpy.context.window_manager, "windows", []):
        for area in window.screen.areas:
            area.tag_redraw()


def tick() -> float:
    """Update the progress shown, apply ended tasks; the seconds until the timer should tick again."""
    props = getattr(bpy.context.scene, "coactive", None)
    running = TASKS.running()
    if props is not None:
        if running:
            work = running[0].work
            props.progress = work.fraction
            props.progress_text = f"{work.what}: {work.stage} {work.done:.0f}/{work.total:.0f}" if work.total else work.what
        else:
            props.progress, props.progress_text = 0.0, ""
    for task in TASKS.poll():
        always = ALWAYS.pop(task.name, None)
        if always is not None:
            always()
        if task.state == DONE:
            try:
                message = task.apply(task.result) if task.apply else None
            except CoactiveError as e:
                report("ERROR", str(e))
                continue
            report("INFO", message or f"{task.work.what}: done")
        elif task.state == CANCELLED:
            report("WARNING", f"{task.work.what}: cancelled")
        else:
            report("ERROR", str(task.error))
    _show(f"Coactive: {running[0].work.what}…" if running else None)
    return POLL if running else IDLE


def finish(timeout: float = 600.0) -> None:
    """Wait for every task and apply them as the timer would (background Blender runs no timers)."""
    while TASKS.running():
        if not TASKS.wait(timeout):
            raise TimeoutError(f"Coactive tasks still running after {timeout:g} s")
        tick()
    tick()


def busy(name: str) -> bool:
    task = TASKS.get(name)
    return task is not None and task in TASKS.running()
