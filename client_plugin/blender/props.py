"""The add-on's preferences (server, token, local server) and its per-scene properties."""

from __future__ import annotations

import getpass

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.armature import DEFAULT_MASS, DEFAULT_THICKNESS
from ..core.performance import FALL_RETRIES
from . import runner

ADDON = __package__.rpartition(".")[0]  # the extension's module, e.g. bl_ext.user_default.coactive


def preferences(context=None):
    return (context or bpy.context).preferences.addons[ADDON].preferences


class CoactivePreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    address: StringProperty(name="Server", default="127.0.0.1:50051",
                            description="host:port of a running `coactive serve`")
    token: StringProperty(name="Token", subtype="PASSWORD", default="",
                          description="the server's token, when it was started with one")
    command: StringProperty(name="Coactive command", default="coactive",
                            description="the `coactive` program that Start Local Server runs")
    local_home: StringProperty(name="Local store", subtype="DIR_PATH", default="",
                               description="where a local server keeps its store (empty: ~/.coactive)")
    user: StringProperty(name="User", default=getpass.getuser(),
                         description="whose edits teach the recommender (empty: learn nothing, use the defaults)")

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "address")
        col.prop(self, "token")
        col.prop(self, "user")
        col.separator()
        col.label(text="A local server runs the coactive command on a free loopback port and stops with Blender.")
        col.prop(self, "command")
        col.prop(self, "local_home")


_ITEMS: dict[str, list] = {}  # Blender needs the strings of dynamic enum items kept alive


def _characters(self, context):
    _ITEMS["characters"] = [(c.name, f"{c.label} ({c.dofs} DOF, {c.segments} segments)", c.description or c.label)
                            for c in runner.SESSION.characters] or [("", "(connect first)", "")]
    return _ITEMS["characters"]


def _character_changed(self, context):
    if self.character and self.character != runner.SESSION.character:
        try:
            runner.SESSION.choose_character(self.character)
        except Exception as e:  # an EnumProperty update may not raise
            runner.report("ERROR", str(e))


def _alternatives(self, context):
    choices = runner.SESSION.alternatives.get(self.row_index, [])
    _ITEMS["alternatives"] = [(str(c.move), f"move {c.move}  {c.score:+.2f}",
                               ", ".join(f"{k} {v:+.2f}" for k, v in c.terms.items())) for c in choices
                              ] or [("", "(press Rank)", "")]
    return _ITEMS["alternatives"]


def _row_selected(self, context):
    if 0 <= self.row_index < len(self.rows):
        scene = context.scene
        fps = scene.render.fps / scene.render.fps_base
        scene.frame_current = round(self.rows[self.row_index].start * fps)


class CoactiveRow(bpy.types.PropertyGroup):
    index: IntProperty()
    start: FloatProperty(unit="TIME_ABSOLUTE")
    section: StringProperty()
    move: IntProperty()
    locked: BoolProperty()
    score: FloatProperty()
    why: StringProperty()


class CoactiveScene(bpy.types.PropertyGroup):
    status: StringProperty(default="Not connected")
    status_error: BoolProperty()
    server: StringProperty(description="the connected server's address and version")
    progress: FloatProperty(min=0, max=1, subtype="FACTOR")
    progress_text: StringProperty()
    character: EnumProperty(name="Character", items=_characters, update=_character_changed)
    armature_name: StringProperty(name="Name", default="my_rig", description="the new character's name")
    total_mass: FloatProperty(name="Mass", default=DEFAULT_MASS, min=1e-3, soft_max=200, unit="MASS",
                              description="the whole character's mass, shared among the bones by length")
    thickness: FloatProperty(name="Thickness", default=DEFAULT_THICKNESS, min=0.01, max=1,
                             description="capsule radius per unit of bone length")
    song_path: StringProperty(name="Song", subtype="FILE_PATH")
    song_id: StringProperty()
    tempo: FloatProperty()
    every_beat: BoolProperty(name="Every beat", description="a marker on every beat, not only every eight-count")
    seed: IntProperty(name="Seed", default=0, min=0)
    project: StringProperty(name="Project", default="",
                            description="the project your edits teach (empty: the .blend file's name)")
    order: EnumProperty(name="Order", items=[("left_to_right", "Left to right", "the beam search from the first count"),
                                             ("highlights_first", "Highlights first",
                                              "the song's strongest peaks first, then the counts around them")])
    energy: EnumProperty(name="Energy", items=[("calm", "Calm", "the character's calm moves only"),
                                               ("lively", "Lively", "calm and lively moves of its bold vocabulary"),
                                               ("bold", "Bold", "every move of its bold vocabulary the beat "
                                                                "clock holds")],
                         description="the liveliest moves the recommendation may use")
    learned: StringProperty(description="the learned score-term weights, as last read from the server")
    rows: CollectionProperty(type=CoactiveRow)
    row_index: IntProperty(update=_row_selected)
    alternative: EnumProperty(name="Alternative", items=_alternatives)
    version: IntProperty()
    can_undo: BoolProperty()
    can_redo: BoolProperty()
    controller: EnumProperty(name="Controller", items=[("", "Auto", "the trained policy when there is one, else the beat clock"),
                                                        ("policy", "Policy", "the trained dance policy"),
                                                        ("clock", "Clock", "the open-loop beat clock")])
    fall_retries: IntProperty(name="Fall retries", default=FALL_RETRIES, min=0, max=10,
                              description="where the character falls, choose the unlocked eight-count it fell in "
                                          "anew and dance again, up to this many times (kept as a new version, "
                                          "which Undo takes back); 0 performs the dance as it is")
    keep_previous: BoolProperty(name="Keep previous take", description="hide the previous take as an alternative "
                                                                       "instead of replacing it")
    take_folder: StringProperty(name="Takes", subtype="DIR_PATH", default="//coactive_takes",
                                description="where performed clips are written (// is the .blend's folder)")


CLASSES = (CoactivePreferences, CoactiveRow, CoactiveScene)


def register_properties():
    bpy.types.Scene.coactive = PointerProperty(type=CoactiveScene)


def unregister_properties():
    del bpy.types.Scene.coactive
