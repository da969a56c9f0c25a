"""The add-on's operators: each checks its input, starts the core's call as a task, and applies the
result to the scene when it is done (runner.tick). Errors come back as Blender reports with the
server's own message."""

from __future__ import annotations

import atexit
from pathlib import Path

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core.connection import CoactiveError
from ..core.local_server import LocalServer
from . import runner, scene
from .props import preferences

LOCAL: list[LocalServer] = []  # the local server Blender started, if any


def _fail(op, e: Exception) -> set:
    op.report({"ERROR"}, str(e))
    runner.REPORTS.append(("ERROR", str(e)))
    return {"CANCELLED"}


class Operator(bpy.types.Operator):
    """An operator whose `run` may raise CoactiveError, reported as the user should read it."""

    bl_options = {"REGISTER"}

    def execute(self, context):
        try:
            return self.run(context) or {"FINISHED"}
        except CoactiveError as e:
            return _fail(self, e)

    def run(self, context):
        raise NotImplementedError


class COACTIVE_OT_report(bpy.types.Operator):
    """Show a finished task's message in Blender's status bar and Info log"""

    bl_idname = "coactive.report"
    bl_label = "Coactive Report"
    bl_options = {"INTERNAL"}
    level: StringProperty(default="INFO")
    message: StringProperty()

    def execute(self, context):
        self.report({self.level}, self.message)
        return {"FINISHED"}


class COACTIVE_OT_connect(Operator):
    """Connect to the server in the add-on's preferences: its health, its version and its characters"""

    bl_idname = "coactive.connect"
    bl_label = "Connect"

    def run(self, context):
        prefs = preferences(context)
        address = LOCAL[0].address if LOCAL and LOCAL[0].running else prefs.address
        props = context.scene.coactive

        def apply(server):
            props.server = f"{server.address} · Coactive {server.version} · {server.health}"
            if runner.SESSION.character:
                props.character = runner.SESSION.character
            return f"connected to {server.address}: Coactive {server.version}, {len(runner.SESSION.characters)} characters"

        runner.start("connect", f"connecting to {address}",
                     lambda work: runner.SESSION.connect(address, prefs.token), apply)


class COACTIVE_OT_start_server(Operator):
    """Start `coactive serve` on a free loopback port (stopped when Blender quits), then connect to it"""

    bl_idname = "coactive.start_server"
    bl_label = "Start Local Server"

    def run(self, context):
        prefs = preferences(context)
        if LOCAL and LOCAL[0].running:
            raise CoactiveError(f"a local server already runs at {LOCAL[0].address}", "ALREADY_EXISTS")
        home = bpy.path.abspath(prefs.local_home) if prefs.local_home else str(Path.home() / ".coactive")
        server = LocalServer(prefs.command, home)
        LOCAL[:] = [server]

        def work(work):
            address = server.start()
            return runner.SESSION.connect(address, prefs.token)

        def apply(status):
            context.scene.coactive.server = f"{status.address} (local) · Coactive {status.version} · {status.health}"
            if runner.SESSION.character:
                context.scene.coactive.character = runner.SESSION.character
            return f"local server started at {status.address}"

        runner.start("connect", "starting the local server", work, apply)


def stop_local_server() -> None:
    for server in LOCAL:
        server.stop()
    LOCAL.clear()


atexit.register(stop_local_server)


class COACTIVE_OT_stop_server(Operator):
    """Stop the local server this Blender started"""

    bl_idname = "coactive.stop_server"
    bl_label = "Stop Local Server"

    def run(self, context):
        if not LOCAL:
            raise CoactiveError("no local server was started from this Blender", "FAILED_PRECONDITION")
        runner.SESSION.close()
        stop_local_server()
        context.scene.coactive.server = ""
        self.report({"INFO"}, "local server stopped")


class COACTIVE_OT_send_armature(Operator):
    """Send the selected armature to the server as a new character: bones become capsule links"""

    bl_idname = "coactive.send_armature"
    bl_label = "Send Armature"

    def run(self, context):
        obj = context.active_object
        if obj is None or obj.type != "ARMATURE":
            raise CoactiveError("select an armature first (its bones become the character's links)", "INVALID_ARGUMENT")
        props = context.scene.coactive
        bones = scene.armature_bones(obj)
        name, mass, thickness = props.armature_name or obj.name, props.total_mass, props.thickness

        def apply(made):
            character, notes = made
            props.character = character.name
            warnings = list(character.warnings) + list(notes)
            return (f"sent {character.label}: {character.dofs} DOF, {character.segments} segments"
                    + (f" ({len(warnings)} notes: {'; '.join(warnings[:3])})" if warnings else ""))

        runner.start("character", f"sending {name}",
                     lambda work: runner.SESSION.send_armature(name, bones, mass, thickness), apply)


class COACTIVE_OT_choose_song(Operator, ImportHelper):
    """Choose an audio file: it is uploaded, placed in the sequencer at frame 0 and the scene fitted to it"""

    bl_idname = "coactive.choose_song"
    bl_label = "Choose Song"
    filter_glob: StringProperty(default="*.wav;*.flac;*.ogg;*.mp3", options={"HIDDEN"})

    def run(self, context):
        path = bpy.path.abspath(self.filepath)
        if not Path(path).is_file():
            raise CoactiveError(f"no audio file at {path}; choose a .wav, .flac, .ogg or .mp3", "INVALID_ARGUMENT")
        props = context.scene.coactive
        props.song_path = path
        scene.place_song(context.scene, path)

        def apply(song_id):
            props.song_id = song_id
            props.rows.clear()
            return f"uploaded {Path(path).name}"

        runner.start("song", f"uploading {Path(path).name}", lambda work: runner.SESSION.choose_song(path, work), apply)


class COACTIVE_OT_analyse(Operator):
    """Analyse the song on the server: beats, eight-counts and sections become timeline markers"""

    bl_idname = "coactive.analyse"
    bl_label = "Analyse"

    def run(self, context):
        props = context.scene.coactive

        def apply(analysis):
            props.tempo = analysis.tempo
            scene.place_song(context.scene, props.song_path, analysis.duration, context.scene.render.fps)
            n = scene.place_markers(context.scene, analysis, props.every_beat)
            return f"{analysis.tempo:.0f} BPM, {len(analysis.count_starts)} eight-counts, {n} markers"

        runner.start("analysis", "analysing the song", lambda work: runner.SESSION.analyse(work), apply)


def _rows_task(context, name: str, what: str, fn):
    props = context.scene.coactive

    def apply(chor):
        scene.fill_rows(props, runner.SESSION)
        return f"{what}: version {chor.version}, score {chor.total_score:.2f}"

    runner.start(name, what, fn, apply, always=lambda: scene.fill_rows(props, runner.SESSION))


class COACTIVE_OT_recommend(Operator):
    """Recommend a choreography: one move per eight-count (builds the character's moves first if needed)"""

    bl_idname = "coactive.recommend"
    bl_label = "Recommend"

    def run(self, context):
        props = context.scene.coactive
        seed, order, energy = props.seed, props.order, props.energy
        _who(context)
        _rows_task(context, "choreography", "recommending",
                   lambda work: runner.SESSION.recommend(seed, work, order, energy))


def _who(context) -> None:
    """The session's user (the add-on's preferences) and project (the scene's, else the .blend's name)."""
    project = context.scene.coactive.project.strip()
    if not project and bpy.data.filepath:
        project = Path(bpy.data.filepath).stem
    runner.SESSION.user, runner.SESSION.project = preferences(context).user.strip(), project


class COACTIVE_OT_learned(Operator):
    """Show the score-term weights the server learned from your edits in this project (or reset them)"""

    bl_idname = "coactive.learned"
    bl_label = "Learned Weights"
    reset: BoolProperty(default=False, description="forget what was learned: back to the default weights")

    def run(self, context):
        _who(context)
        learned = runner.SESSION.learned(self.reset)
        shown = ", ".join(f"{k} {v:.2f}" for k, v in sorted(learned.weights.items()))
        context.scene.coactive.learned = f"{shown} ({learned.preferences} preferences)"
        self.report({"INFO"}, ("reset: " if self.reset else "learned: ") + context.scene.coactive.learned)


class COACTIVE_OT_rerecommend(Operator):
    """Search again for the unlocked eight-counts; locked ones keep their moves"""

    bl_idname = "coactive.rerecommend"
    bl_label = "Re-recommend"

    def run(self, context):
        _rows_task(context, "choreography", "re-recommending", lambda work: runner.SESSION.rerecommend(work))


class _Edit(Operator):
    """A quick edit: done at once (a loopback call), so the list never shows a state the server lacks."""

    def edit(self, context, fn, what: str):
        props = context.scene.coactive
        try:
            chor = fn()
        finally:
            scene.fill_rows(props, runner.SESSION)  # a stale version refreshed the session: show it
        self.report({"INFO"}, f"{what}: version {chor.version}")


class COACTIVE_OT_set_move(_Edit):
    """Put a move on the selected eight-count (the chosen alternative unless a move is given)"""

    bl_idname = "coactive.set_move"
    bl_label = "Use Move"
    count: IntProperty(default=-1, description="eight-count index; -1: the selected row")
    move: IntProperty(default=-1, description="move index; -1: the chosen alternative")

    def run(self, context):
        props = context.scene.coactive
        count = self.count if self.count >= 0 else props.row_index
        move = self.move if self.move >= 0 else int(props.alternative or -1)
        if move < 0:
            raise CoactiveError("no move chosen: press Rank and pick an alternative", "INVALID_ARGUMENT")
        self.edit(context, lambda: runner.SESSION.set_move(count, move), f"count {count + 1} now dances move {move}")


class COACTIVE_OT_toggle_lock(_Edit):
    """Lock or unlock an eight-count: locked counts keep their moves when re-recommending"""

    bl_idname = "coactive.toggle_lock"
    bl_label = "Lock"
    count: IntProperty(default=-1)

    def run(self, context):
        props = context.scene.coactive
        count = self.count if self.count >= 0 else props.row_index
        if not 0 <= count < len(props.rows):
            raise CoactiveError("no such eight-count; recommend first", "INVALID_ARGUMENT")
        locked = not props.rows[count].locked
        self.edit(context, lambda: runner.SESSION.set_lock(count, locked),
                  f"count {count + 1} {'locked' if locked else 'unlocked'}")


class COACTIVE_OT_undo(_Edit):
    """Undo the last edit on the server"""

    bl_idname = "coactive.undo"
    bl_label = "Undo Edit"

    def run(self, context):
        self.edit(context, runner.SESSION.undo, "undone")


class COACTIVE_OT_redo(_Edit):
    """Redo the undone edit on the server"""

    bl_idname = "coactive.redo"
    bl_label = "Redo Edit"

    def run(self, context):
        self.edit(context, runner.SESSION.redo, "redone")


class COACTIVE_OT_rank(Operator):
    """Rank the moves for the selected eight-count, with the score terms that explain them"""

    bl_idname = "coactive.rank"
    bl_label = "Rank"

    def run(self, context):
        props = context.scene.coactive
        count = props.row_index
        choices = runner.SESSION.ranked(count)
        if choices:
            props.alternative = str(choices[0].move)
        self.report({"INFO"}, f"{len(choices)} alternatives for count {count + 1}")


class COACTIVE_OT_perform(Operator):
    """Simulate the choreography on the server and bring the take into the scene"""

    bl_idname = "coactive.perform"
    bl_label = "Perform"

    def run(self, context):
        props = context.scene.coactive
        folder = bpy.path.abspath(props.take_folder)
        if folder.startswith("//") or not folder:
            raise CoactiveError("save the .blend first, or set an absolute Takes folder", "FAILED_PRECONDITION")
        controller, keep, retries = props.controller, props.keep_previous, props.fall_retries

        def apply(take):
            collection = scene.import_take(context.scene, take, keep)
            report = take.report
            rechosen = report.get("rechosen") or []
            searched = report.get("searched_without_marks")
            if rechosen or searched:  # the server kept the dance it danced as a new version
                scene.fill_rows(props, runner.SESSION)
            return (f"take v{take.version}: {take.frames} frames at {take.fps:g} fps, {len(scene.links_of(collection))} "
                    f"links, BAS {report['beat_alignment_score']:.2f}, {report['controller']}"
                    + (", searched again without the beat marks' cut where it fell" if searched else "")
                    + (f", {len(rechosen)} counts chosen anew where it fell" if rechosen else "")
                    + (", fell" if report.get("fell") else ""))

        runner.start("performance", "performing",
                     lambda work: runner.SESSION.perform(folder, controller, work, retries), apply)


class COACTIVE_OT_cancel(Operator):
    """Cancel what the add-on is waiting for (the server stops the work too)"""

    bl_idname = "coactive.cancel"
    bl_label = "Cancel"

    def run(self, context):
        running = runner.TASKS.running()
        if not running:
            raise CoactiveError("nothing is running", "FAILED_PRECONDITION")
        for task in running:
            task.cancel()


class COACTIVE_OT_bake(Operator):
    """Bake the take's links to keyframes and remove the USD cache constraints"""

    bl_idname = "coactive.bake"
    bl_label = "Bake to Keyframes"

    def run(self, context):
        collection = bpy.data.collections.get(scene.TAKE)
        if collection is None:
            raise CoactiveError("no take in the scene; press Perform first", "FAILED_PRECONDITION")
        n = scene.bake(context.scene, collection)
        if not n:
            raise CoactiveError("the take has nothing left to bake (baked already?)", "FAILED_PRECONDITION")
        self.report({"INFO"}, f"baked {n} links over frames {context.scene.frame_start}-{context.scene.frame_end}")


class COACTIVE_OT_export(Operator, ExportHelper):
    """Export the take (baked or not) as USD with its animation"""

    bl_idname = "coactive.export"
    bl_label = "Export Take"
    filename_ext = ".usda"
    filter_glob: StringProperty(default="*.usd;*.usda;*.usdc", options={"HIDDEN"})

    def run(self, context):
        collection = bpy.data.collections.get(scene.TAKE)
        if collection is None:
            raise CoactiveError("no take in the scene; press Perform first", "FAILED_PRECONDITION")
        scene.export_take(collection, bpy.path.abspath(self.filepath))
        self.report({"INFO"}, f"exported the take to {self.filepath}")


CLASSES = (COACTIVE_OT_report, COACTIVE_OT_connect, COACTIVE_OT_start_server, COACTIVE_OT_stop_server,
           COACTIVE_OT_send_armature, COACTIVE_OT_choose_song, COACTIVE_OT_analyse, COACTIVE_OT_recommend,
           COACTIVE_OT_rerecommend, COACTIVE_OT_set_move, COACTIVE_OT_toggle_lock, COACTIVE_OT_undo,
           COACTIVE_OT_redo, COACTIVE_OT_rank, COACTIVE_OT_learned, COACTIVE_OT_perform, COACTIVE_OT_cancel, COACTIVE_OT_bake,
           COACTIVE_OT_export)
