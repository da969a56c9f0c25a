"""The Coactive tab of the 3D viewport's sidebar: connection, character, song, choreography, perform."""

from __future__ import annotations

import bpy

from . import runner, scene
from .props import preferences


class Panel(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Coactive"


class COACTIVE_PT_connection(Panel):
    bl_idname = "COACTIVE_PT_connection"
    bl_label = "Connection"

    def draw(self, context):
        layout, props = self.layout, context.scene.coactive
        layout.prop(preferences(context), "address")
        row = layout.row(align=True)
        row.operator("coactive.connect", icon="LINKED")
        row.operator("coactive.start_server", icon="PLAY")
        row.operator("coactive.stop_server", text="", icon="X")
        layout.label(text=props.server or "Not connected", icon="CHECKMARK" if props.server else "UNLINKED")
        if props.progress_text:
            row = layout.row(align=True)
            row.progress(factor=props.progress, text=props.progress_text)
            row.operator("coactive.cancel", text="", icon="CANCEL")
        if props.status:
            layout.label(text=props.status, icon="ERROR" if props.status_error else "INFO")


class COACTIVE_PT_character(Panel):
    bl_idname = "COACTIVE_PT_character"
    bl_label = "Character"

    def draw(self, context):
        layout, props = self.layout, context.scene.coactive
        layout.prop(props, "character", text="")
        box = layout.box()
        box.label(text="New character from the selected armature")
        box.prop(props, "armature_name")
        row = box.row(align=True)
        row.prop(props, "total_mass")
        row.prop(props, "thickness")
        col = box.column(align=True)
        col.scale_y = 0.7
        col.label(text="Bones become capsules; mass shared by length.")
        col.label(text="Bone rotation limits become joint limits;")
        col.label(text="no limit: 45° either way. Torques from the body's weight.")
        box.operator("coactive.send_armature", icon="ARMATURE_DATA")


class COACTIVE_PT_song(Panel):
    bl_idname = "COACTIVE_PT_song"
    bl_label = "Song"

    def draw(self, context):
        layout, props = self.layout, context.scene.coactive
        layout.operator("coactive.choose_song", icon="FILE_SOUND")
        if props.song_path:
            layout.label(text=bpy.path.basename(props.song_path), icon="SOUND")
        row = layout.row(align=True)
        row.operator("coactive.analyse", icon="SEQ_HISTOGRAM")
        row.prop(props, "every_beat", toggle=True)
        if props.tempo:
            layout.label(text=f"{props.tempo:.0f} BPM")


class COACTIVE_UL_counts(bpy.types.UIList):
    """One row per eight-count: time, section, move, lock, score."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        minutes, seconds = divmod(item.start, 60)
        row.label(text=f"{int(minutes)}:{seconds:04.1f}")
        row.label(text=item.section or "–")
        row.label(text=f"move {item.move}")
        row.label(text=f"{item.score:+.2f}")
        op = row.operator("coactive.toggle_lock", text="", icon="LOCKED" if item.locked else "UNLOCKED", emboss=False)
        op.count = item.index


class COACTIVE_PT_choreography(Panel):
    bl_idname = "COACTIVE_PT_choreography"
    bl_label = "Choreography"

    def draw(self, context):
        layout, props = self.layout, context.scene.coactive
        row = layout.row(align=True)
        row.prop(props, "seed")
        row.prop(props, "order", text="")
        row.prop(props, "energy", text="")
        row.operator("coactive.recommend", icon="SHADERFX")
        layout.template_list("COACTIVE_UL_counts", "", props, "rows", props, "row_index", rows=6)
        if props.rows:
            row = layout.row(align=True)
            row.operator("coactive.rank", icon="SORTSIZE")
            row.prop(props, "alternative", text="")
            row.operator("coactive.set_move", text="Use", icon="CHECKMARK")
            if 0 <= props.row_index < len(props.rows) and props.rows[props.row_index].why:
                layout.label(text=props.rows[props.row_index].why)
        row = layout.row(align=True)
        row.operator("coactive.rerecommend", icon="FILE_REFRESH")
        sub = row.row(align=True)
        sub.enabled = props.can_undo
        sub.operator("coactive.undo", text="", icon="LOOP_BACK")
        sub = row.row(align=True)
        sub.enabled = props.can_redo
        sub.operator("coactive.redo", text="", icon="LOOP_FORWARDS")
        if props.version:
            layout.label(text=f"version {props.version}")
        box = layout.box()
        row = box.row(align=True)
        row.prop(props, "project")
        row.operator("coactive.learned", text="", icon="INFO")
        row.operator("coactive.learned", text="", icon="TRASH").reset = True
        if props.learned:
            box.label(text=props.learned)


class COACTIVE_PT_perform(Panel):
    bl_idname = "COACTIVE_PT_perform"
    bl_label = "Perform"

    def draw(self, context):
        layout, props = self.layout, context.scene.coactive
        layout.prop(props, "controller")
        layout.prop(props, "fall_retries")
        layout.prop(props, "take_folder")
        layout.prop(props, "keep_previous")
        row = layout.row(align=True)
        row.operator("coactive.perform", icon="PLAY")
        row.enabled = not runner.busy("performance")
        has_take = bpy.data.collections.get(scene.TAKE) is not None
        row = layout.row(align=True)
        row.enabled = has_take
        row.operator("coactive.bake", icon="KEYFRAME_HLT")
        row.operator("coactive.export", icon="EXPORT")


CLASSES = (COACTIVE_PT_connection, COACTIVE_PT_character, COACTIVE_PT_song, COACTIVE_UL_counts,
           COACTIVE_PT_choreography, COACTIVE_PT_perform)
